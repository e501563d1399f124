"""Mechanical self-calibration (vsensor.calibration.mechanics) on data made by the linear model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsensor.calibration.mechanics import apply_factors, calibrate_mechanics
from vsensor.errors import VsensorError
from vsensor.estimators.combustion import FitOptions
from vsensor.spec import dc13

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimators"))
from test_combustion_estimator import TRUE_G, TRUE_P, synthetic  # noqa: E402  (the estimator tests' synthetic engine)

SPEC = dc13()


def test_apply_factors_scales_only_the_named_parts():
    s = apply_factors(SPEC, ("stiffness_scale", "coupling_stiffness"), [math.log(1.1), math.log(0.5)])
    assert s.stiffness[0] == SPEC.stiffness[0]
    assert s.stiffness[1] == pytest.approx(1.1 * SPEC.stiffness[1])
    assert s.load.coupling_stiffness == pytest.approx(0.5 * SPEC.load.coupling_stiffness)
    assert s.flywheel_inertia == SPEC.flywheel_inertia


@pytest.mark.parametrize("solver", ["schur", "dense"])
def test_calibration_recovers_a_known_stiffness_scale(solver):
    """With the default model error. (Without it — rel_harm 0 on noise-free harmonics — the
    cost is so sharp that the Wiebe trace's kink where a start of combustion with a shape
    below 1 crosses a grid sample stalls a local solver; the dense trust region happened to
    pass beside it, the Schur iteration does not.)"""
    true = apply_factors(SPEC, ("stiffness_scale",), [math.log(1.06)])
    meas = [synthetic(true, TRUE_P, TRUE_G, rpm=r) for r in (1000.0, 1500.0, 1900.0)]
    opt = FitOptions(sigma_loss=200.0)
    cal = calibrate_mechanics(meas, SPEC, opt, names=("stiffness_scale", "coupling_stiffness"), max_nfev=15,
                              solver=solver)
    f = cal.factors()
    assert f["stiffness_scale"][0] == pytest.approx(1.06, abs=0.01)
    assert f["coupling_stiffness"][0] == pytest.approx(1.0, abs=0.05)
    assert cal.engine.stiffness[2] == pytest.approx(1.06 * SPEC.stiffness[2], rel=0.01)
    assert all(np.isfinite(cal.sigma_log))
    assert cal.solver == solver and cal.quality == []  # converged: no fallback


@pytest.mark.parametrize("max_nfev, why", [(15, "reached max_nfev"), (40, "stalled")])
def test_a_stalled_schur_iteration_falls_back_to_the_dense_solver(max_nfev, why):
    """Without the model error (rel_harm 0 on noise-free harmonics) the Schur iteration
    creeps along the wall of the Wiebe trace's kink with a collapsing trust region (it ends
    near stiffness 1.055, coupling 1.11, a cost 1e4 times the minimum's) while the residual
    keeps a cosine of 0.5 with a column: the stall is detected — mid-iteration with enough
    evaluations, at the end with few — and the dense solver's result from the same start
    is returned, flagged, and recovers the parameters."""
    from vsensor.calibration.mechanics import CalibrationWarning

    true = apply_factors(SPEC, ("stiffness_scale",), [math.log(1.06)])
    meas = [synthetic(true, TRUE_P, TRUE_G, rpm=r) for r in (1000.0, 1500.0, 1900.0)]
    opt = FitOptions(rel_harm=0.0, sigma_harm=0.05, sigma_loss=200.0)
    names = ("stiffness_scale", "coupling_stiffness")
    with pytest.warns(CalibrationWarning, match=why):
        cal = calibrate_mechanics(meas, SPEC, opt, names=names, max_nfev=max_nfev)
    assert cal.solver == "dense"
    assert [q["flag"] for q in cal.quality] == ["solver_fallback"] and why in cal.quality[0]["detail"]
    f = cal.factors()
    assert f["stiffness_scale"][0] == pytest.approx(1.06, abs=0.002)
    assert f["coupling_stiffness"][0] == pytest.approx(1.0, abs=0.01)
    dense = calibrate_mechanics(meas, SPEC, opt, names=names, max_nfev=max_nfev, solver="dense")
    np.testing.assert_array_equal(cal.v, dense.v)  # the dense solver's own result, from the same start
    assert cal.cost == dense.cost and cal.nfev > dense.nfev  # the stalled evaluations are counted


def _agreement(a, b):
    """The largest difference of two calibrations' log factors and loss torques, each in
    units of the reference's own 1-sigma."""
    dv = np.abs(np.asarray(b.v) - np.asarray(a.v)) / np.asarray(a.sigma_log)
    dl = np.abs(np.asarray(b.loss_torques) - np.asarray(a.loss_torques)) / np.asarray(a.loss_sigmas)
    return float(max(dv.max(), dl.max()))


def test_schur_solver_matches_the_dense_joint_fit():
    """The block-arrow Levenberg-Marquardt solve (default) lands where the dense trust-region
    fit over the whole Jacobian (the previous implementation) does: factors and loss torques
    within a small fraction of their 1-sigma, the same 1-sigma, the same cost."""
    true = apply_factors(SPEC, ("stiffness_scale", "damper_stiffness"), [math.log(1.06), math.log(0.9)])
    meas = [synthetic(true, TRUE_P, TRUE_G, rpm=r) for r in (1000.0, 1500.0, 1900.0)]
    opt = FitOptions(sigma_loss=200.0)  # the default model error: a noise-free fit's cost is too sharp to compare
    names = ("stiffness_scale", "damper_stiffness", "coupling_stiffness")
    dense = calibrate_mechanics(meas, SPEC, opt, names=names, solver="dense")
    schur = calibrate_mechanics(meas, SPEC, opt, names=names)
    assert _agreement(dense, schur) < 0.05
    np.testing.assert_allclose(schur.sigma_log, dense.sigma_log, rtol=0.02)
    np.testing.assert_allclose(schur.loss_sigmas, dense.loss_sigmas, rtol=0.02)
    assert schur.cost == pytest.approx(dense.cost, rel=1e-4, abs=1e-6)
    assert schur.factors()["stiffness_scale"][0] == pytest.approx(1.06, abs=0.01)
    assert schur.factors()["damper_stiffness"][0] == pytest.approx(0.9, abs=0.02)


def test_unknown_joint_solver_is_refused():
    from vsensor.errors import VsensorError

    with pytest.raises(VsensorError, match="joint solver"):
        calibrate_mechanics([synthetic(SPEC, TRUE_P, TRUE_G)], SPEC, solver="sparse")


def test_schur_solver_matches_the_dense_fit_on_the_test_cell():
    """Four working points of the test cell with their transducers, every mechanical
    parameter: the default solver within 1-sigma of the previous dense fit (in practice
    within 0.01 sigma)."""
    from vsensor.estimators.combustion import measure
    from vsensor.io.bench import load_bench
    from vsensor.testcell.grid import bench_path

    meas = [measure(load_bench(bench_path(r, l)), wheel="optical")
            for r, l in ((800, 1.0), (1900, 0.25), (1200, 0.5), (1600, 0.75))]
    opt = FitOptions(use_transducers=True)
    dense = calibrate_mechanics(meas, SPEC, opt, solver="dense")
    schur = calibrate_mechanics(meas, SPEC, opt)
    assert _agreement(dense, schur) < 1.0
    assert _agreement(dense, schur) < 0.05
    np.testing.assert_allclose(schur.sigma_log, dense.sigma_log, rtol=0.02)


@pytest.mark.parametrize("f_c, ratio", [(4.0, 1.0), (8.0, 0.5), (16.0, 1.0), (32.0, 3.0)])
def test_a_minimal_load_side_puts_the_coupling_mode_where_asked(f_c, ratio):
    """The minimal load side's two-inertia mode: k = (2π f_c)² J_e J_d / (J_e + J_d) with the
    engine's rigid inertia J_e and the driven inertia J_d with its flange. The engine's own shaft (first elastic mode near 200 Hz) and
    the stiff flange move the chain's lowest elastic mode by under 3 %; the chain keeps its
    rigid rotation (no speed controller's integral action)."""
    from vsensor.calibration.mechanics import minimal_load_side
    from vsensor.models.crankshaft import TorsionalModel
    from vsensor.spec import dc13

    spec = dc13().without_load()
    load = minimal_load_side(spec, f_c, inertia_ratio=ratio)
    je, jd = spec.rotating_inertia, load.dyno_inertia
    assert jd == pytest.approx(ratio * je)
    jd += load.coupling_inertia  # the flange moves with the driven inertia at the coupling mode
    jeq = je * jd / (je + jd)
    assert math.sqrt(load.coupling_stiffness / jeq) / (2 * math.pi) == pytest.approx(f_c, rel=1e-12)
    assert load.coupling_damping == pytest.approx(2 * 0.1 * math.sqrt(load.coupling_stiffness * jeq))
    f = TorsionalModel(spec.replace(load=load), with_load=True).modes().frequencies_hz
    assert f[0] == 0.0 and f[1] == pytest.approx(f_c, rel=0.03)
    assert load.kp == load.ki == 0.0


@pytest.mark.parametrize("kw", [{"coupling_hz": 0.0}, {"coupling_hz": float("nan")}, {"coupling_hz": 8.0, "inertia_ratio": -1.0},
                                {"coupling_hz": 8.0, "damping_ratio": -0.1}])
def test_a_minimal_load_side_refuses_values_out_of_range(kw):
    from vsensor.calibration.mechanics import minimal_load_side
    from vsensor.spec import dc13

    with pytest.raises(VsensorError, match="minimal_load_side"):
        minimal_load_side(dc13().without_load(), **kw)
