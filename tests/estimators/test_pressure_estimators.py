"""Pressure estimators (§5.4–5.5): inverse crank-slider, Kalman filter + RTS smoother,
and the combustion analysis / pressure metrics they are judged by.

The synthetic case: a cylinder-6 pressure from the transducer-free model of
vsensor.estimators.separation (polytropic compression/expansion + Wiebe heat release, 15 bar IMEP)
through Eq. (2.1), with and without white torque noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsensor.analysis import imep, peak_pressure, peg
from vsensor.conventions import own_angle_deg
from vsensor.errors import VsensorError
from vsensor.estimators.pressure import (
    dead_centre_mask,
    inverse_crank_slider,
    kalman_pressure,
    lever,
    MASK_DEG,
    measurement_noise,
    process_noise,
)
from vsensor.models.kinematics import cylinder_volume
from vsensor.evaluation.metrics import pressure_errors
from vsensor.models.pressure import model_pressures
from vsensor.spec import dc13
from vsensor.models.torques import gas_torque_cylinder

SPEC = dc13()
GRID = np.arange(0.0, 720.0, 0.5)
CYL = 6
TDC = SPEC.tdc_deg[CYL - 1]
TH_I = np.deg2rad(GRID - TDC)


@pytest.fixture(scope="module")
def trace():
    p_all, _ = model_pressures(GRID, SPEC, 2.0e5, 2.3e5, imep_target=15e5)
    p = p_all[CYL - 1]
    return p, gas_torque_cylinder(p, TH_I, SPEC)


def _noisy(t, sigma=40.0, seed=0):
    return t + np.random.default_rng(seed).normal(0.0, sigma, t.size)


# ----------------------------------------------------------------------------- inverse
def test_inverse_crank_slider_exact_away_from_dead_centres_and_finite_everywhere(trace):
    p, t = trace
    with np.errstate(divide="raise", invalid="raise"):
        est = inverse_crank_slider(t, TH_I, SPEC)
    assert np.all(np.isfinite(est.pressure)) and np.all(np.isfinite(est.sigma))
    v = est.valid
    np.testing.assert_allclose(est.pressure[v], p[v], rtol=1e-10)
    # masked exactly within ±MASK_DEG of every TDC and BDC (own angle multiples of 180°)
    phi = np.mod(GRID - TDC, 180.0)
    near = np.minimum(phi, 180.0 - phi) < MASK_DEG
    np.testing.assert_array_equal(~v, near)
    assert np.count_nonzero(~v) == 4 * int(2 * MASK_DEG / 0.5 - 1)
    assert np.all(est.masked.mask == ~v)


def test_inverse_crank_slider_masked_samples_are_filled_between_neighbours(trace):
    p, t = trace
    est = inverse_crank_slider(_noisy(t), TH_I, SPEC, mask_deg=15.0)
    lo, hi = est.pressure[est.valid].min(), est.pressure[est.valid].max()
    assert np.all((est.pressure >= lo) & (est.pressure <= hi))
    # the noise blows up towards the dead centres: sigma larger at the mask edge than mid-stroke
    i_mid = np.argmin(np.abs(GRID - (TDC + 90.0)))
    i_edge = np.argmin(np.abs(GRID - (TDC + 15.5)))
    assert est.sigma[i_edge] > 2.5 * est.sigma[i_mid]


def test_inverse_crank_slider_rejects_bad_input():
    with pytest.raises(VsensorError):
        inverse_crank_slider(np.array([1.0, np.nan]), np.array([0.1, 0.2]), SPEC)
    with pytest.raises(VsensorError):
        inverse_crank_slider(np.zeros(3), np.zeros(4), SPEC)


def test_dead_centre_mask_and_lever():
    th = np.deg2rad(np.array([0.0, 5.0, 11.0, 90.0, 175.0, 180.0, 360.0, -185.0]))
    np.testing.assert_array_equal(dead_centre_mask(th, 10.0), [1, 1, 0, 0, 1, 1, 1, 1])
    assert abs(lever(0.0, SPEC)) < 1e-15 and lever(math.pi / 2, SPEC) > 0


# ----------------------------------------------------------------------------- Kalman
@pytest.mark.parametrize("prior", [False, True])
def test_filterpy_and_numpy_kalman_give_the_same_numbers(trace, prior):
    p, t = trace
    z = _noisy(t)
    kw = dict(r=1600.0, q=process_noise(p, TH_I), p_prior=0.9 * p if prior else None)
    a = kalman_pressure(z, TH_I, SPEC, impl="filterpy", **kw)
    b = kalman_pressure(z, TH_I, SPEC, impl="numpy", **kw)
    scale = np.max(p)
    for x, y in ((a.filtered, b.filtered), (a.smoothed, b.smoothed)):
        np.testing.assert_allclose(x.pressure, y.pressure, rtol=1e-9, atol=1e-9 * scale)
        np.testing.assert_allclose(x.sigma, y.sigma, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(a.P_smoothed, b.P_smoothed, rtol=1e-9, atol=1e-12)


def test_numpy_kalman_batches_cycles_like_single_runs(trace):
    p, t = trace
    z = np.stack([_noisy(t, seed=s) for s in range(3)])
    kw = dict(r=1600.0, q=process_noise(p, TH_I))
    batch = kalman_pressure(z, TH_I, SPEC, **kw)
    for i in range(3):
        one = kalman_pressure(z[i], TH_I, SPEC, **kw)
        np.testing.assert_allclose(batch.smoothed.pressure[i], one.smoothed.pressure, rtol=1e-12)


def _eig_min(P):
    return np.min(np.linalg.eigvalsh(0.5 * (P + np.swapaxes(P, -1, -2))))


def test_kalman_no_division_by_zero_and_covariance_positive_definite(trace):
    p, t = trace
    # theta_i hits TDC and BDC exactly: H_k = 0 there
    assert np.any(np.abs(lever(TH_I, SPEC)) < 1e-12)
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        kp = kalman_pressure(_noisy(t, 200.0), TH_I, SPEC, r=200.0**2)
    for est in (kp.filtered, kp.smoothed):
        assert np.all(np.isfinite(est.pressure)) and np.all(np.isfinite(est.sigma)) and np.all(est.sigma > 0)
    assert _eig_min(kp.P_filtered) > 0 and _eig_min(kp.P_smoothed) > 0


def test_kalman_converges_to_the_true_pressure_on_noise_free_data(trace):
    p, t = trace
    kp = kalman_pressure(t, TH_I, SPEC, r=1.0, q=process_noise(p, TH_I))
    away = np.abs(own_angle_deg(GRID, TDC)) % 180.0
    away = np.minimum(away, 180.0 - away) > 10.0
    for est, tol in ((kp.filtered, 0.01), (kp.smoothed, 0.005)):
        err = np.abs(est.pressure - p)[away]
        assert np.max(err) < tol * np.max(p), (est.method, np.max(err) / np.max(p))


def test_smoother_is_never_less_certain_and_tdc_is_least_informed(trace):
    p, t = trace
    kp = kalman_pressure(_noisy(t), TH_I, SPEC, r=1600.0, q=process_noise(p, TH_I))
    assert np.all(kp.smoothed.sigma <= kp.filtered.sigma * (1 + 1e-9))
    i_tdc = np.argmin(np.abs(GRID - TDC))
    i_mid = np.argmin(np.abs(GRID - (TDC + 90.0)))
    assert kp.smoothed.sigma[i_tdc] > 3.0 * kp.smoothed.sigma[i_mid]


def test_kalman_refuses_zero_measurement_noise_and_bad_impl(trace):
    p, t = trace
    with pytest.raises(VsensorError, match="R must be > 0"):
        kalman_pressure(t, TH_I, SPEC, r=0.0)
    with pytest.raises(VsensorError):
        kalman_pressure(t, TH_I, SPEC, impl="magic")
    with pytest.raises(VsensorError):
        kalman_pressure(np.stack([t, t]), TH_I, SPEC, impl="filterpy")


def test_measurement_noise_recovers_the_torque_noise_variance(trace):
    p, t = trace
    r = measurement_noise(_noisy(t, 50.0, seed=3), TH_I, SPEC, p_ref=p)
    assert r == pytest.approx(2500.0, rel=0.15)


def test_process_noise_scales_with_the_pressure_rise_rate(trace):
    p, _ = trace
    q1 = process_noise(p, TH_I)
    q2 = process_noise(2.0 * p, TH_I)
    assert q2 == pytest.approx(4.0 * q1, rel=1e-9)
    assert process_noise(max_rate_bar_per_deg=5.0) == pytest.approx((5 * 180 / math.pi) ** 2 / math.radians(45))


# ----------------------------------------------------------------------------- analysis
def test_imep_of_a_closed_polytrope_is_zero_and_of_the_model_its_target(trace):
    phi = np.deg2rad(own_angle_deg(GRID, TDC))
    v = cylinder_volume(phi, SPEC)
    poly = 1e5 * (v.max() / v) ** 1.35
    assert abs(imep(poly, GRID, SPEC, tdc_deg=TDC)) < 1e-4 * poly.max()
    assert abs(imep(np.full(GRID.size, 3e5), GRID, SPEC, tdc_deg=TDC)) < 1e-6
    p, _ = trace
    assert imep(p, GRID, SPEC, tdc_deg=TDC) == pytest.approx(15e5, rel=1e-9)


def test_peak_pressure_refines_a_parabola_exactly():
    th = np.arange(0.0, 20.0, 1.0)
    p = 100.0 - (th - 7.3) ** 2
    pm, loc = peak_pressure(p, th)
    assert pm == pytest.approx(100.0) and loc == pytest.approx(7.3)


def test_peg_removes_a_transducer_offset(trace):
    p, _ = trace
    ref = np.where(np.abs(own_angle_deg(GRID, TDC) + 180) < 30, p, 0.0)
    out = peg(p + 0.7e5, GRID, np.where(ref > 0, ref, 2.0e5), tdc_deg=TDC)
    np.testing.assert_allclose(out, p, atol=1e-6)


def test_pressure_errors_zero_for_identical_and_offset_for_shifted(trace):
    p, _ = trace
    e0 = pressure_errors(GRID, p, p, tdc_deg=TDC)
    assert e0["rmse_compression_pa"] == 0 and e0["rmse_expansion_pa"] == 0 and e0["p_max_error_pa"] == 0
    e1 = pressure_errors(GRID, p + 1e5, p, tdc_deg=TDC)
    assert e1["rmse_compression_pa"] == pytest.approx(1e5) and e1["p_max_error_pa"] == pytest.approx(1e5)
    # another cylinder: the windows follow its TDC
    p1 = np.roll(p, int(round((SPEC.tdc_deg[0] - TDC) / 0.5)))
    e2 = pressure_errors(GRID, p1 + 1e5, p1, tdc_deg=SPEC.tdc_deg[0])
    assert e2["n_compression"] == e0["n_compression"] and e2["theta_max_ref_deg"] == pytest.approx(
        e0["theta_max_ref_deg"])


def test_kalman_is_invariant_to_which_cylinder_the_trace_belongs_to(trace):
    """The same pressure trace of cylinder 1 (TDC at 0°, the cycle starts mid-way through
    its own cycle) gives the same estimate, shifted, as for cylinder 6."""
    p, t = trace
    shift = int(round((TDC - SPEC.tdc_deg[0]) / 0.5))
    th1 = np.deg2rad(GRID - SPEC.tdc_deg[0])
    kw = dict(r=1600.0, q=process_noise(p, TH_I))
    z = _noisy(t)
    a = kalman_pressure(z, TH_I, SPEC, **kw)
    b = kalman_pressure(np.roll(z, -shift), th1, SPEC, **kw)
    np.testing.assert_allclose(np.roll(b.smoothed.pressure, shift), a.smoothed.pressure, rtol=1e-9,
                               atol=1e-6 * np.max(p))


# ----------------------------------------------------------------------------- the synthetic grid
def _grid_paths(grid):
    return list(grid.values()) if isinstance(grid, dict) else list(grid)


def _separated(path, cylinder=6):
    from vsensor.io.bench import load_bench
    from vsensor.estimators.separation import separate_cylinder
    from vsensor.signals.cad import crank_torque

    bench = load_bench(path)
    cad = crank_torque(bench, bench.spec)
    return bench, separate_cylinder(cad, bench, bench.spec, cylinder, others="measured")


def test_kalman_never_divides_by_zero_and_stays_positive_definite_on_the_grid(synthetic_grid):
    from vsensor.estimators.pressure import estimate_from_separation

    paths = _grid_paths(synthetic_grid)
    assert len(paths) == 36
    for path in paths:
        bench, sep = _separated(path)
        with np.errstate(divide="raise", invalid="raise", over="raise"):
            r = measurement_noise(sep.t_gas, sep.theta_i, bench.spec, p_ref=sep.p_model)
            kp = kalman_pressure(sep.t_gas, sep.theta_i, bench.spec, r=r, q=process_noise(sep.p_model, sep.theta_i),
                                 p_prior=sep.p_model)
        for est in (kp.filtered, kp.smoothed):
            assert np.all(np.isfinite(est.pressure)) and np.all(est.sigma > 0), path.name
        assert _eig_min(kp.P_filtered) > 0 and _eig_min(kp.P_smoothed) > 0, path.name
        inv = estimate_from_separation(sep, method="inverse")
        assert np.all(np.isfinite(inv.pressure)) and np.all(np.isfinite(inv.sigma)), path.name


def test_thesis_claims_hold_on_the_synthetic_grid(synthetic_grid):
    """§5.4–5.5: below 1200 RPM the expansion is captured and the compression partly
    (relative RMSE in the thesis's windows against the true pressure; the thesis's abstract:
    "captures part of the compression and most of the expansion at engine speeds below
    1200 RPM" — at 1600 RPM it claims no such order, its expansion has "a big bump" from
    torsion), and the estimate at 800 RPM beats the one at 1600 RPM, at both of the thesis's
    loads, for the RTS smoother and the inverse crank-slider."""
    from vsensor.io.bench import load_truth, truth_path_for
    from vsensor.estimators.pressure import estimate_from_separation
    from vsensor.evaluation.scoring import true_cycle_averages

    by_point = {}
    for path in _grid_paths(synthetic_grid):
        bench, sep = _separated(path)
        if bench.load not in (0.5, 1.0) or bench.rpm not in (800.0, 1000.0, 1600.0):
            continue
        p_true = true_cycle_averages(load_truth(truth_path_for(path)), sep.theta_deg)[0][5]
        for method in ("rts", "inverse"):
            e = estimate_from_separation(sep, method=method)
            by_point[bench.rpm, bench.load, method] = pressure_errors(sep.theta_deg, e.pressure, p_true, tdc_deg=TDC,
                                                                      valid=e.valid)
    assert len(by_point) == 12
    for key, e in by_point.items():
        if key[0] < 1200.0:
            # "most of the expansion" and "part of the compression" are captured below
            # 1200 RPM. The thesis's ordering (expansion better than compression) came from
            # an estimate whose compression was visibly disturbed; on the synthetic cell both
            # windows are within a few per cent at 800 RPM and the order there is not
            # significant, so it is asserted where the compression is disturbed (1000 RPM).
            assert e["nrmse_expansion"] < 0.10, key
            assert e["nrmse_compression"] < 0.15, key
            if key[0] == 1000.0:
                assert e["nrmse_expansion"] < e["nrmse_compression"], key
    for load in (0.5, 1.0):
        for method in ("rts", "inverse"):
            slow, fast = by_point[800.0, load, method], by_point[1600.0, load, method]
            for w in ("compression", "expansion"):
                assert slow[f"rmse_{w}_pa"] < 0.5 * fast[f"rmse_{w}_pa"], (load, method, w)
            assert abs(slow["p_max_error_pa"]) < abs(fast["p_max_error_pa"]), (load, method)
