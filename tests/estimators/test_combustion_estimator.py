"""The model-based combustion estimator (vsensor.estimators.combustion): physics and behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsensor.analysis import combustion_metrics, imep
from vsensor.estimators.combustion import (
    WIEBE_A, FitOptions, Measurement, PressureSettings, Problem, fit_working_point,
    flywheel_response, make_grid, pressure_traces, throw_torque, engine_harmonics, wiebe,
)
from vsensor.models.kinematics import cylinder_volume
from vsensor.spec import dc13, engine_with_load

SPEC = dc13()
P_INT, P_EXH = 1.8e5, 1.6e5
TRUE_P = np.array([[-4.0, 50.0, 1.2, 3.0], [-2.5, 55.0, 1.0, 3.2], [-3.5, 52.0, 1.1, 2.9],
                   [-3.0, 48.0, 0.9, 3.1], [-5.0, 58.0, 1.3, 3.0], [-2.0, 53.0, 1.0, 2.8]])
TRUE_G = np.array([1.02, 1.37, 1.30, 0.15])


def synthetic(spec, P, gl, rpm=1200.0, loss=180.0, n_harm=24):
    """A Measurement whose flywheel harmonics come from the estimator's own forward model."""
    st = PressureSettings()
    g = make_grid(spec, st)
    om = rpm * math.pi / 30
    p = pressure_traces(P, gl, P_INT, P_EXH, spec, g, st)
    c = engine_harmonics(throw_torque(p, g, spec, om), g, spec, n_harm)[:, 1:]
    f = np.arange(1, n_harm + 1) * om / (4 * math.pi)
    h = np.concatenate([[om], np.sum(flywheel_response(spec, f) * c, axis=0)])
    im = np.sum(0.5 * (p + np.roll(p, -1, axis=1)) * (np.roll(g.V, -1) - g.V), axis=1) / spec.displacement_per_cylinder
    brake = np.sum(im) * spec.displacement_per_cylinder / (4 * math.pi) - loss
    return Measurement(rpm=rpm, omega_mean=om, speed_harm=h, p_int=P_INT, p_exh=P_EXH, brake_torque=float(brake),
                       oil_degC=90.0, grid_deg=np.arange(0, 720, 0.5), p_meas={}, n_cycles=50, wheel="synthetic")


def test_pressure_model_obeys_the_first_law():
    st = PressureSettings(step_deg=0.1)
    g = make_grid(SPEC, st)
    P, gl = TRUE_P[0], TRUE_G
    p = pressure_traces(P[None], gl, P_INT, P_EXH, SPEC, g, st)[0]

    def rhs(phi_deg, y):
        ph = np.deg2rad(phi_deg)
        V = cylinder_volume(ph, SPEC)
        dV = (cylinder_volume(ph + 1e-6, SPEC) - cylinder_volume(ph - 1e-6, SPEC)) / 2e-6
        xb, dxb = wiebe(phi_deg, P[0], P[1], P[2])
        gam = gl[1] + (gl[2] - gl[1]) * xb
        dq = P[3] * 1e3 * dxb * 180 / math.pi  # J/rad
        return np.deg2rad(1.0) * (-gam * y / V * dV + (gam - 1) * dq / V)  # per degree

    phi = g.phi_deg[g.i_ivc:g.i_evo + 1]
    sol = solve_ivp(rhs, (phi[0], phi[-1]), [gl[0] * P_INT], t_eval=phi, rtol=1e-8, atol=1.0, max_step=1.0)
    assert np.max(np.abs(sol.y[0] - p[g.i_ivc:g.i_evo + 1])) < 2e-3 * np.max(p)


def test_jacobian_matches_finite_differences():
    meas = synthetic(SPEC, TRUE_P, TRUE_G)
    pr = Problem(meas, SPEC, FitOptions())
    x = pr.x0()
    J = pr.jacobian(x)
    Jn = np.zeros_like(J)
    steps = np.tile([0.01, 0.02, 0.002, 0.001], 6).tolist() + [1e-5, 1e-5, 1e-5, 1e-4, 1e-3]
    for j, h in enumerate(steps):
        e = np.zeros_like(x)
        e[j] = h
        Jn[:, j] = (pr.residual(x + e) - pr.residual(x - e)) / (2 * h)
    scale = np.max(np.abs(Jn), axis=0) + 1e-9
    assert np.max(np.abs(J - Jn) / scale) < 0.05


def test_round_trip_recovers_known_parameters():
    meas = synthetic(SPEC, TRUE_P, TRUE_G)
    opt = FitOptions(rel_harm=0.0, sigma_harm=0.05, sigma_loss=200.0, max_nfev=100)
    fit = fit_working_point(meas, SPEC, opt)
    assert np.max(np.abs(fit.params[:, 0] - TRUE_P[:, 0])) < 0.5  # start of combustion [deg]
    assert np.max(np.abs(fit.params[:, 3] / TRUE_P[:, 3] - 1)) < 0.02  # energy
    g = make_grid(SPEC, PressureSettings(step_deg=0.5))
    pt = pressure_traces(TRUE_P, TRUE_G, P_INT, P_EXH, SPEC, g, PressureSettings(step_deg=0.5))
    for i in range(6):
        mt = combustion_metrics(pt[i], g.phi_deg, SPEC)
        assert fit.metrics[i]["imep_net_pa"] == pytest.approx(mt["imep_net_pa"], rel=0.01)
        assert fit.metrics[i]["ca50_deg"] == pytest.approx(mt["ca50_deg"], abs=0.3)
        assert fit.metrics[i]["p_max_pa"] == pytest.approx(mt["p_max_pa"], rel=0.01)
        assert np.isfinite(fit.sigma[i]["ca50_deg"]) and fit.sigma[i]["imep_net_pa"] > 0
    assert fit.loss_torque == pytest.approx(180.0, abs=5.0)


def test_heat_release_metrics_on_a_known_wiebe_trace():
    st = PressureSettings(step_deg=0.1)
    g = make_grid(SPEC, st)
    soc, dur, m = -6.0, 50.0, 1.5
    p = pressure_traces([[soc, dur, m, 3.0]], [1.0, 1.35, 1.35, 0.0], P_INT, P_EXH, SPEC, g, st)[0]
    met = combustion_metrics(p, g.phi_deg, SPEC)
    for lvl in (10, 50, 90):
        exact = soc + dur * (-math.log(1 - lvl / 100) / WIEBE_A) ** (1 / (m + 1))
        assert met[f"ca{lvl}_deg"] == pytest.approx(exact, abs=0.05)
    assert met["q_apparent_j"] == pytest.approx(3000.0, rel=0.01)
    assert met["imep_net_pa"] == pytest.approx(float(imep(p, g.phi_deg, SPEC)))
    # engine-angle axis with the cylinder's TDC elsewhere: the same numbers
    th = np.mod(g.phi_deg + 240.0, 720.0)
    o = np.argsort(th)
    met2 = combustion_metrics(p[o], th[o], SPEC, tdc_deg=240.0)
    assert met2["ca50_deg"] == pytest.approx(met["ca50_deg"], abs=1e-6)


def test_engine_without_load_side_gets_the_assumed_data_sheet():
    spec, assumed = engine_with_load(SPEC.without_load())
    assert assumed and spec.load == SPEC.load
    assert engine_with_load(SPEC) == (SPEC, False)
    assert SPEC.without_load().with_assumed_load() == (spec, True)
    other = SPEC.without_load().replace(flywheel_inertia=SPEC.flywheel_inertia * 1.1)
    assert engine_with_load(other) == (other, True)  # never a DC13 value on another engine


def test_old_home_of_the_load_side_default_warns_and_agrees():
    from vsensor.estimators import combustion

    with pytest.warns(DeprecationWarning, match="vsensor.spec.engine_with_load"):
        assert combustion.engine_with_load(SPEC.without_load()) == engine_with_load(SPEC.without_load())


def test_batched_metrics_equal_the_shared_analysis():
    from vsensor.estimators.combustion import METRIC_KEYS, metrics_batch

    st = PressureSettings(step_deg=0.5)
    g = make_grid(SPEC, st)
    p = pressure_traces(TRUE_P, TRUE_G, P_INT, P_EXH, SPEC, g, st)
    mb = metrics_batch(p, g, SPEC)
    for i in range(6):
        m = combustion_metrics(p[i], g.phi_deg, SPEC)
        for k in METRIC_KEYS:
            assert mb[k][i] == pytest.approx(m[k], rel=1e-9, abs=1e-9), k


def test_batched_metrics_equal_the_shared_analysis_over_many_burns_and_none():
    """The burn angles of every trace at once: early, late, short, long and weak burns, a
    motored trace (no heat released: NaN burn angles, zero heat) and a trace that only loses
    heat, each against the shared analysis of that trace alone."""
    from vsensor.estimators.combustion import METRIC_KEYS, metrics_batch

    st = PressureSettings(step_deg=0.5)
    g = make_grid(SPEC, st)
    rng = np.random.default_rng(5)
    P = np.repeat(TRUE_P[:1], 40, axis=0).copy()
    P[:, 0] += rng.uniform(-12, 15, 40)       # start of combustion [deg]
    P[:, 1] *= rng.uniform(0.4, 2.5, 40)      # duration
    P[:, 2] = rng.uniform(0.3, 3.0, 40)       # shape
    P[:, 3] *= rng.uniform(0.05, 1.5, 40)     # energy
    P[-1, 3] = 0.0                            # motored
    p = pressure_traces(P, np.repeat(TRUE_G[None], 40, axis=0), P_INT, P_EXH, SPEC, g, st)
    from vsensor.analysis import HEAT_RELEASE_GAMMA

    # polytropic below the heat-release exponent before TDC and above it after: loses heat throughout
    lossy = 60e5 * (g.V.min() / g.V) ** np.where(g.phi_deg < 0, HEAT_RELEASE_GAMMA - 0.1, HEAT_RELEASE_GAMMA + 0.1)
    p = np.vstack([p, p[-1:] * np.where(g.phi_deg > 0, 0.97, 1.0), lossy[None]])
    mb = metrics_batch(p, g, SPEC)
    assert np.isnan(mb["ca50_deg"][-1]) and mb["q_apparent_j"][-1] == 0.0  # no heat released
    for i in range(p.shape[0]):
        m = combustion_metrics(p[i], g.phi_deg, SPEC)
        for k in METRIC_KEYS:
            if np.isnan(m[k]):
                assert np.isnan(mb[k][i]), (i, k)
            else:
                assert mb[k][i] == pytest.approx(m[k], rel=1e-9, abs=1e-9), (i, k)
    assert mb["q_apparent_j"][-1] == combustion_metrics(p[-1], g.phi_deg, SPEC)["q_apparent_j"]


# ---------------------------------------------------------------------------- on the test cell
#: Stated bounds of the default estimate on the test cell (every cylinder). Measured on test
#: cell 2.0 (21-node true shaft, distributed losses), worst cylinder at 800 RPM 50 % / 1900 RPM
#: 100 %: IMEP 1.8 / 2.5 %, CA50 1.2 / 1.1 deg, Pmax 3.9 / 10.2 %, its location 1.2 / 2.6 deg,
#: RMSE 1.5 / 3.2 % (the issue's targets 2 %, 1 deg, 5 %, 1.5 deg, 5 % are missed at 1900 RPM).
CELL_BOUNDS = {"imep_error_pct": 3.5, "ca50_error_deg": 2.0, "p_max_error_pct": 12.0, "theta_max_error_deg": 3.5,
               "rmse_pct": 4.5}


@pytest.mark.slow
@pytest.mark.parametrize("rpm, load", [(800, 0.5), (1900, 1.0)])
def test_default_estimate_on_the_test_cell_is_within_stated_bounds(rpm, load):
    from vsensor.evaluation.metrics import combustion_errors
    from vsensor.evaluation.scoring import true_cycle_averages
    from vsensor.io.bench import load_bench, load_truth, truth_path_for
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.testcell.grid import bench_path

    path = bench_path(rpm, load)
    bench = load_bench(path)
    res = estimate_bench(bench)  # the defaults: method="combustion", optical, transducers
    assert res.combustion is not None and res.cad is None
    p_true, _ = true_cycle_averages(load_truth(truth_path_for(path)), res.grid_deg)
    spec = bench.spec
    for c, est in res.estimates.items():
        e = combustion_errors(res.grid_deg, est.pressure, p_true[c - 1], spec, spec.tdc_deg[c - 1])
        for k, bound in CELL_BOUNDS.items():
            assert abs(e[k]) < bound, (rpm, load, c, k, e[k])
    # identified from the recording: the mean loss torque within 12 % of the cell's true losses
    truth = load_truth(truth_path_for(path))
    lt = truth.meta["mean_losses"]
    true_loss = lt["friction_torque"] + lt["auxiliary_torque"]
    assert res.combustion.loss_torque == pytest.approx(true_loss, rel=0.12)


def test_flywheel_response_chain_solve_equals_a_dense_solve():
    """The tridiagonal (Thomas) solve of the engine + load-side chain gives the dense
    solve's throw → flywheel-speed responses at every frequency, resonances included."""
    import math

    from vsensor.estimators.combustion import flywheel_response
    from vsensor.models.crankshaft import torsional_matrices
    from vsensor.spec import dc13

    spec, _ = engine_with_load(dc13().without_load())
    J, C, K = torsional_matrices(spec, with_load=True)
    f = np.linspace(0.05, 600.0, 2001)
    w = 2 * math.pi * f
    Z = -w[:, None, None] ** 2 * J[None] + 1j * w[:, None, None] * C[None] + K[None]
    e = np.zeros((w.size, J.shape[0], 1))
    e[:, spec.n_cyl + 2, 0] = 1.0
    dense = (1j * w[:, None] * np.linalg.solve(Z, e)[..., 0][:, 2:2 + spec.n_cyl]).T
    np.testing.assert_allclose(flywheel_response(spec, f), dense, rtol=1e-9, atol=0)


@pytest.mark.parametrize("node", [0, 4, 10])
def test_tridiagonal_response_rows_equal_the_dense_solve_and_the_previous_layout(node):
    """The flywheel response's Thomas sweeps over node-major rows: x = Z⁻¹ e_node of the
    chain's impedance at every frequency, whichever node is driven (the first, one inside,
    the last), equal to a dense solve and to the previous frequency-major sweeps."""
    from vsensor.estimators.combustion import _tridiagonal_response, _tridiagonal_response_columns
    from vsensor.models.crankshaft import torsional_matrices

    J, C, K = torsional_matrices(SPEC, with_load=True)
    w = 2 * np.pi * np.linspace(2.0, 600.0, 257)
    Z = -w[:, None, None] ** 2 * J[None] + 1j * w[:, None, None] * C[None] + K[None]
    e = np.zeros((w.size, J.shape[0], 1))
    e[:, node, 0] = 1.0
    dense = np.linalg.solve(Z, e)[..., 0]
    rows = _tridiagonal_response(J, C, K, w, node)
    assert rows.shape == dense.shape
    np.testing.assert_allclose(rows, dense, rtol=1e-9, atol=1e-12 * np.abs(dense).max())
    np.testing.assert_allclose(rows, _tridiagonal_response_columns(J, C, K, w, node), rtol=1e-12,
                               atol=1e-14 * np.abs(dense).max())
