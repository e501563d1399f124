"""Cylinder separation with the rigid-body model, Eq. (5.3) (thesis §2.5, §5.3).

Unit tests build a rigid-body engine by hand: pressures from the transducer-free model
(per cylinder slightly different), θ̈ from Eq. (2.16), so Eq. (5.3) must give back each
cylinder's gas torque exactly. The test-cell tests (flexible crankshaft, sensors) check the
stated bound and the thesis's claims on the synthetic grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsensor.errors import VsensorError
from vsensor.estimators.separation import separate_cylinder_arrays
from vsensor.models.pressure import (
    model_pressures,
    PressureModel,
    shifted_pressures,
    torque_balance_imep,
)
from vsensor.spec import dc13
from vsensor.conventions import rpm_to_rad_s
from vsensor.models.torques import (
    auxiliary_torque,
    friction_torque,
    gas_torque,
    inertia,
    rigid_body_torque,
    torque_from_mep,
)

SPEC = dc13()
GRID = np.arange(0.0, 720.0, 0.5)


def _rigid_engine(rpm=800.0, spread=0.04, n_cycles=1):
    """θ, θ̇, θ̈ of a rigid crankshaft obeying Eq. (2.16) exactly, with cylinder pressures
    that differ a little from cylinder to cylinder."""
    p, _ = model_pressures(GRID, SPEC, 1.8e5, 2.0e5, imep_target=12e5)
    p = p * (1.0 + spread * np.linspace(-1, 1, SPEC.n_cyl))[:, None]
    th = np.deg2rad(GRID)
    om = rpm_to_rad_s(rpm) * (1.0 + 0.01 * np.sin(3.0 * th + 0.2))[None, :] * np.linspace(
        0.99, 1.01, n_cycles)[:, None]
    t_fric, t_aux, t_load = 80.0, 40.0, 900.0
    t_gas = gas_torque(p, th, SPEC)
    alpha = rigid_body_torque(th, om, t_gas, SPEC, t_fric=t_fric, t_load=t_load, t_aux=t_aux) / inertia(th, SPEC)  # Eq. (2.16)
    return th, om, alpha, p, (t_fric, t_aux, t_load)


@pytest.mark.parametrize("cyl", range(1, 7))
def test_separation_is_exact_for_a_rigid_engine_with_known_other_pressures(cyl):
    th, om, al, p, (tf, ta, tl) = _rigid_engine(n_cycles=3)
    sep = separate_cylinder_arrays(GRID, om, al, SPEC, cyl, p, t_fric=tf, t_aux=ta, t_load=tl)
    true = gas_torque(p, th, SPEC, per_cylinder=True)[cyl - 1]
    np.testing.assert_allclose(sep.t_gas, true, rtol=0, atol=1e-8 * np.max(np.abs(true)))
    assert sep.per_cycle.shape == (3, GRID.size)
    # fig-5-3's decomposition: T_CAD − T_rbm without cylinder k is the separated torque
    np.testing.assert_allclose(sep.t_cad - sep.t_rbm_without, sep.t_gas, atol=1e-8 * np.max(np.abs(true)))
    assert sep.valid.sum() == GRID.size // 2


def test_separation_with_wrong_other_pressures_is_wrong_where_they_matter():
    th, om, al, p, (tf, ta, tl) = _rigid_engine()
    p_bad = p.copy()
    p_bad[2] *= 1.3  # cylinder 3 fires 120° before cylinder 6
    sep = separate_cylinder_arrays(GRID, om[0], al[0], SPEC, 6, p_bad, t_fric=tf, t_aux=ta, t_load=tl)
    true = gas_torque(p, th, SPEC, per_cylinder=True)[5]
    err = np.abs(sep.t_gas - true)
    assert np.max(err) > 100.0


def test_measured_variant_is_exact_when_all_cylinders_burn_alike():
    th, om, al, p, (tf, ta, tl) = _rigid_engine(spread=0.0)
    p_shift = shifted_pressures(p[5], GRID, SPEC, reference_cylinder=6)
    np.testing.assert_allclose(p_shift, p, rtol=1e-12)
    sep = separate_cylinder_arrays(GRID, om[0], al[0], SPEC, 1, p_shift, t_fric=tf, t_aux=ta, t_load=tl, others="measured")
    true = gas_torque(p, th, SPEC, per_cylinder=True)[0]
    np.testing.assert_allclose(sep.t_gas, true, atol=1e-8 * np.max(np.abs(true)))
    assert "reference" in sep.assumption


def test_model_pressures_meet_their_imep_target_and_manifold_pressures():
    from vsensor.analysis import imep
    from vsensor.conventions import own_angle_deg

    p_int, p_exh = 1.7e5, 1.9e5
    p, amp = model_pressures(GRID, SPEC, p_int, p_exh, imep_target=10e5)
    assert amp > 0
    for i, tdc in enumerate(SPEC.tdc_deg):
        assert imep(p[i], GRID, SPEC, tdc_deg=tdc) == pytest.approx(10e5, rel=1e-6)
        phi = own_angle_deg(GRID, tdc)
        np.testing.assert_allclose(p[i][(phi > -350) & (phi < -200)], p_int)
        np.testing.assert_allclose(p[i][(phi > 300) & (phi < 355)], p_exh, rtol=1e-3)
        assert abs(phi[np.argmax(p[i])]) < 30.0
    mot, amp0 = model_pressures(GRID, SPEC, p_int, p_exh)
    assert amp0 == 0 and np.max(mot) < np.max(p)
    assert imep(mot[0], GRID, SPEC) < 0.1e5  # motored: little or negative work


def test_torque_balance_imep_inverts_eq_4_1():
    mep = torque_balance_imep(1500.0, SPEC, t_fric=90.0, t_aux=45.0)
    assert float(torque_from_mep(mep / 1e5, SPEC)) == pytest.approx(1635.0)


def test_separation_rejects_bad_input():
    th, om, al, p, (tf, ta, tl) = _rigid_engine()
    with pytest.raises(VsensorError):
        separate_cylinder_arrays(GRID, om, al, SPEC, 7, p, t_fric=tf, t_aux=ta, t_load=tl)
    with pytest.raises(VsensorError):
        separate_cylinder_arrays(GRID, om, al, SPEC, 1, p[:5], t_fric=tf, t_aux=ta, t_load=tl)
    bad = al.copy()
    bad[0, 3] = np.nan
    with pytest.raises(VsensorError):
        separate_cylinder_arrays(GRID, om, bad, SPEC, 1, p, t_fric=tf, t_aux=ta, t_load=tl)


def test_pressure_model_is_continuous_through_the_closed_part():
    m = PressureModel()
    phi = np.deg2rad(np.arange(-180.0, 139.0, 0.1))
    base, shape = m.parts(phi, SPEC, 2e5, 2e5)
    assert np.max(np.abs(np.diff(base))) < 0.02 * base.max()
    assert np.all(shape >= 0) and np.all(np.isfinite(shape))


# ----------------------------------------------------------------------------- the test cell
#: Stated bound of the separation on a noise-free 800 RPM working point (flexible
#: crankshaft, true flywheel speed, true pressures of the other cylinders): outside ±10° of
#: TDC on the cylinder's compression and expansion strokes, RMS error ≤ 6 % and largest
#: error ≤ 12 % of the cylinder's peak gas torque. What remains is what the rigid-body
#: model cannot know: crankshaft torsion, auxiliary pulsations, friction model error.
RMS_BOUND_PCT, MAX_BOUND_PCT = 6.0, 12.0


@pytest.fixture(scope="module")
def wp800():
    from vsensor.io.bench import load_bench, load_truth, truth_path_for
    from vsensor.testcell.grid import bench_path

    p = bench_path(800, 1.0)
    return load_bench(p), load_truth(truth_path_for(p))


def test_noise_free_separation_of_every_cylinder_within_the_stated_bound(wp800):
    """T_CAD from the truth's (noise-free) flywheel speed, the other cylinders' true
    pressures: Eq. (5.3) recovers each cylinder's true gas torque within the bound."""
    from vsensor.evaluation.metrics import separation_errors
    from vsensor.evaluation.scoring import true_cycle_averages
    from vsensor.conventions import per_cycle

    bench, truth = wp800
    fly = list(truth.meta["node_names"]).index("flywheel") if "node_names" in truth.meta else SPEC.n_cyl + 2
    ang, om = truth.node_angle[fly], truth.node_speed[fly]
    grid, _, om_c = per_cycle(ang, om)
    _, _, al_c = per_cycle(ang, np.gradient(om, truth.time))
    p_true, t_true = true_cycle_averages(truth, grid)
    rpm = float(np.mean(om)) * 30.0 / math.pi
    oil = float(np.mean(bench.oil_temp_degC))
    tf, ta = float(friction_torque(rpm, oil, SPEC)), float(auxiliary_torque(rpm, oil, SPEC))
    for cyl in range(1, SPEC.n_cyl + 1):
        sep = separate_cylinder_arrays(grid, om_c, al_c, SPEC, cyl, p_true, t_fric=tf, t_aux=ta,
                                       t_load=float(np.mean(bench.brake_torque)))
        e = separation_errors(grid, sep.t_gas, t_true[cyl - 1], SPEC.tdc_deg[cyl - 1], exclude_deg=10.0)
        peak = np.max(np.abs(t_true[cyl - 1]))
        assert e["rmse_nm"] <= RMS_BOUND_PCT / 100 * peak, (cyl, e)
        assert e["max_abs_nm"] <= MAX_BOUND_PCT / 100 * peak, (cyl, e)


def test_bench_separation_variants_from_the_cad_sensor(wp800):
    """From the bench's optical wheel: the thesis's variant and the transducer-free model
    both stay near the oracle; motoring the other cylinders does not."""
    from vsensor.evaluation.metrics import separation_errors
    from vsensor.evaluation.scoring import true_cycle_averages
    from vsensor.estimators.separation import cad_cycle_arrays, separate_cylinder
    from vsensor.signals.channels import bench_cycle_channels
    from vsensor.signals.cad import crank_torque

    bench, truth = wp800
    cad = crank_torque(bench, SPEC)
    grid, _, _ = cad_cycle_arrays(cad)
    ch = bench_cycle_channels(bench, grid)
    p_true, t_true = true_cycle_averages(truth, grid)
    for cyl in (1, 6):
        err = {}
        for others in ("measured", "model", "motored", p_true):
            sep = separate_cylinder(cad, bench, SPEC, cyl, others=others, channels=ch)
            err[sep.others] = separation_errors(grid, sep.t_gas, t_true[cyl - 1], SPEC.tdc_deg[cyl - 1])["rmse_pct"]
        assert err["explicit"] < 8.0 and err["measured"] < 8.0 and err["model"] < 8.0, (cyl, err)
        assert err["motored"] > 3.0 * err["model"], (cyl, err)
    with pytest.raises(Exception, match="transducer"):
        separate_cylinder(cad, bench, SPEC, 6, others="measured", reference_cylinder=3, channels=ch)


def test_debias_removes_a_mean_friction_error_exactly_on_a_rigid_engine():
    th, om, al, p, (tf, ta, tl) = _rigid_engine(spread=0.0)
    true = gas_torque(p, th, SPEC, per_cylinder=True)[5]
    wrong_fric = tf - 100.0  # the friction model is 100 N m too low
    plain = separate_cylinder_arrays(GRID, om[0], al[0], SPEC, 6, p, t_fric=wrong_fric, t_aux=ta, t_load=tl, p_model=p[5])
    fixed = separate_cylinder_arrays(GRID, om[0], al[0], SPEC, 6, p, t_fric=wrong_fric, t_aux=ta, t_load=tl, p_model=p[5], debias=True)
    np.testing.assert_allclose(plain.t_gas - true, -100.0, atol=1e-6)
    np.testing.assert_allclose(fixed.t_gas, true, atol=1e-6)
    assert fixed.info["torque_bias"] == pytest.approx(-100.0)


def test_imep_of_the_estimate_is_close_to_the_truth_with_and_without_debias(wp800):
    """800 RPM full load: the whole chain (CAD → separation → RTS) gives the IMEP of
    cylinder 6 within 10 % of the truth, with and without the gas-exchange debias (whose
    exactness on a known friction error is asserted above; on the test cell the friction
    model is only ~10 % off, so the debias has little to remove)."""
    from vsensor.analysis import imep
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.evaluation.scoring import true_cycle_averages

    bench, truth = wp800
    i = {}
    for debias in (False, True):
        res = estimate_bench(bench, cylinders=[6], debias=debias, method="rts")
        grid = res.grid_deg
        i[debias] = imep(res.estimates[6].pressure, grid, SPEC, tdc_deg=360.0)
    i_true = imep(true_cycle_averages(truth, grid)[0][5], grid, SPEC, tdc_deg=360.0)
    for debias in (False, True):
        assert abs(i[debias] - i_true) < 0.10 * i_true, (debias, i[debias], i_true)


# ----------------------------------------------------------------------------- dynamic separation
def _linear_engine_alpha(p, rpm, cutoff_order=15.0):
    """Flywheel acceleration [rad/s²] of the nominal 9-DOF model (Eq. 2.29) in periodic
    steady state, harmonic by harmonic, for the gas torques of pressures ``p`` plus the
    mass-torque inputs (Eq. 2.21), seen through the CAD chain's zero-phase low-pass."""
    from scipy.signal import sosfreqz

    from vsensor.models.crankshaft import TorsionalModel
    from vsensor.signals.cad import butterworth_orders
    from vsensor.models.torques import mass_torque_cylinder_input

    th = np.deg2rad(GRID)
    w = rpm_to_rad_s(rpm)
    u = gas_torque(p, th, SPEC, per_cylinder=True) + mass_torque_cylinder_input(th, w, SPEC)
    m = np.arange(GRID.size // 2 + 1)
    f = m * w / (4 * math.pi)
    fs = 720 * rpm / 60
    sos, _ = butterworth_orders(fs, rpm, cutoff_order)
    b = np.abs(sosfreqz(sos, worN=f, fs=fs)[1]) ** 2
    g = TorsionalModel(SPEC).frequency_response(f[1:], input_rows=np.arange(2, 8), output="acceleration")[-1]
    a_hat = np.zeros(m.size, complex)
    a_hat[1:] = b[1:] * np.sum(g * np.fft.rfft(u, axis=1)[:, 1:], axis=0)
    return np.fft.irfft(a_hat, n=GRID.size), u, b


@pytest.mark.parametrize("cyl", [1, 4, 6])
def test_dynamic_separation_inverts_the_linear_crankshaft_exactly_in_band(cyl):
    """Round trip: torques → nominal 9-DOF model → filtered flywheel acceleration →
    harmonic inversion gives back the cylinder's gas torque in every harmonic the CAD
    low-pass passes (B ≥ 0.3), at 1600 RPM where the rigid separation is far off."""
    from vsensor.estimators.separation import separate_cylinder_dynamic

    rpm = 1600.0
    p, _ = model_pressures(GRID, SPEC, 2.5e5, 2.7e5, imep_target=18e5)
    p = p * (1.0 + 0.04 * np.linspace(-1, 1, SPEC.n_cyl))[:, None]
    alpha, _, b = _linear_engine_alpha(p, rpm)
    om = np.full(GRID.size, rpm_to_rad_s(rpm))
    rigid = separate_cylinder_arrays(GRID, om, alpha, SPEC, cyl, p, t_fric=0.0, t_aux=0.0, t_load=0.0)
    dyn = separate_cylinder_dynamic(rigid, SPEC, regularisation=1e-10)
    true_hat = np.fft.rfft(gas_torque(p, np.deg2rad(GRID), SPEC, per_cylinder=True)[cyl - 1])
    band = (np.arange(b.size) > 0) & (b >= 0.3)
    got = np.fft.rfft(dyn.t_gas)
    scale = np.max(np.abs(true_hat[band]))
    np.testing.assert_allclose(got[band], true_hat[band], atol=1e-6 * scale)
    # the rigid separation of the same data is visibly wrong in that band
    assert np.max(np.abs(np.fft.rfft(rigid.t_gas)[band] - true_hat[band])) > 0.05 * scale
    # outside the band and at the mean the dynamic result is the rigid one
    np.testing.assert_allclose(got[~band], np.fft.rfft(rigid.t_gas)[~band], atol=1e-9 * scale)
    assert dyn.info["crankshaft"] == "dynamic"


def test_dynamic_separation_beats_the_rigid_one_where_torsion_dominates():
    """On the synthetic test cell (whose shaft differs from the nominal model), the harmonic
    inversion cuts the separated-torque error of cylinder 1 — the farthest from the
    flywheel — at 1600 and 1900 RPM full load by more than half, transducer-free."""
    from vsensor.conventions import own_angle_deg
    from vsensor.io.bench import load_bench, load_truth, truth_path_for
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.evaluation.scoring import true_cycle_averages
    from vsensor.estimators.separation import separate_cylinder_dynamic
    from vsensor.testcell.grid import bench_path

    for rpm in (1600, 1900):
        path = bench_path(rpm, 1.0)
        bench = load_bench(path)
        res = estimate_bench(bench, cylinders=[1], others="model", method="rts")
        grid = res.grid_deg
        t_true = true_cycle_averages(load_truth(truth_path_for(path)), grid)[1][0]
        rigid = res.separations[1]
        dyn = separate_cylinder_dynamic(rigid, bench.spec)
        w = np.abs(own_angle_deg(grid, bench.spec.tdc_deg[0])) > 10.0
        err = {name: np.sqrt(np.mean((s.t_gas - t_true)[w] ** 2)) for name, s in (("rigid", rigid), ("dynamic", dyn))}
        assert err["dynamic"] < 0.5 * err["rigid"], (rpm, err)
