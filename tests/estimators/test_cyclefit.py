"""Per-cycle combustion from the record spectrum (issue 12, vsensor.estimators.cyclefit).

The quick tests synthesise a record with the estimator's own forward model (the fitted
single-zone trace of every firing, nonlinear in its parameters, through the engine's
flywheel response) and check that the inversion gives back each firing's start of
combustion and energy; the slow ones check the claims on the test cell, whose combustion,
shaft and load side are not the estimator's.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from vsensor.errors import VsensorError
from vsensor.estimators.combustion import (
    CombustionFit,
    PressureSettings,
    flywheel_response,
    make_grid,
    metrics_batch,
    pressure_traces,
    throw_torque,
)
from vsensor.estimators.cyclefit import (
    PER_CYCLE_KEYS,
    BlockEstimator,
    CycleModel,
    CycleOptions,
    per_cycle_blocks,
    record_spectrum,
    tukey,
)
from vsensor.spec import dc13, engine_with_load

RPM = 1500.0
N_CYC = 16
STEP = 0.5
OPT = CycleOptions(step_deg=STEP)  # the synthetic records' grid


def _fit_and_meas(spec):
    """A stand-in for a cycle-averaged fit: typical Wiebe parameters of every cylinder."""
    settings = PressureSettings(step_deg=STEP)
    grid = make_grid(spec, settings)
    P = np.tile([-4.0, 50.0, 1.2, 6.0], (spec.n_cyl, 1))
    P[:, 0] += np.linspace(-1.0, 1.0, spec.n_cyl)
    glob = np.array([1.0, 1.37, 1.31, 0.1])
    p = pressure_traces(P, glob, 2.0e5, 2.2e5, spec, grid, settings)
    mb = metrics_batch(p, grid, spec)
    metrics = [{k: float(v[i]) for k, v in mb.items()} for i in range(spec.n_cyl)]
    fit = CombustionFit(params=P, params_sigma=np.zeros_like(P), glob=glob, loss_torque=0.0, loss_torque_nominal=0.0,
                        metrics=metrics, sigma=[{} for _ in range(spec.n_cyl)], phi_deg=grid.phi_deg, pressure=p,
                        pressure_sigma=np.zeros_like(p), cost=0.0, nfev=0, time_s=0.0, residual_rms=0.0, x=None,
                        cov=None, transducers=())
    omega = RPM * math.pi / 30.0
    meas = SimpleNamespace(omega_mean=omega, p_int=2.0e5, p_exh=2.2e5, wheel="optical")
    return fit, meas, settings


def _synthetic_record(spec, fit, meas, d_soc, d_q, noise=0.0, seed=0):
    """Speed per cycle (N, 1440) [rad/s] of firings with start shifts ``d_soc`` [deg] and
    energy changes ``d_q`` [kJ] (n_cyl, N): each firing's own trace, its throw torque placed at
    its TDC, the record (periodic over N cycles) through the flywheel response."""
    n, N = d_soc.shape
    settings = PressureSettings(step_deg=STEP)
    grid = make_grid(spec, settings)
    P = np.repeat(fit.params[:, None, :], N, axis=1).copy()
    P[..., 0] += d_soc
    P[..., 3] += d_q
    p = pressure_traces(P.reshape(-1, 4), fit.glob, meas.p_int, meas.p_exh, spec, grid, settings)
    t = throw_torque(p, grid, spec, meas.omega_mean).reshape(n, N, -1)  # own angle -360..360
    n_per = int(720 / STEP)
    rec = np.zeros((n, N * n_per))
    for k in range(n):
        # the analysed cycles start CycleOptions.offset_deg from the engine cycle
        start = int(round((spec.tdc_deg[k] - CycleOptions().offset_deg - 360.0) / STEP))
        for j in range(N):
            idx = (start + j * n_per + np.arange(n_per)) % rec.shape[1]
            rec[k, idx] += t[k, j]
    T = np.fft.rfft(rec, axis=1)
    r = np.arange(T.shape[1])
    f = r / N * meas.omega_mean / (4 * math.pi)
    G = np.zeros((n, r.size), complex)
    G[:, 1:] = flywheel_response(spec, f[1:])
    speed = meas.omega_mean + np.fft.irfft(np.sum(G * T, axis=0), n=rec.shape[1])
    speed += noise * np.random.default_rng(seed).standard_normal(speed.size)
    return speed.reshape(N, n_per)


@pytest.fixture(scope="module")
def engine():
    spec, _ = engine_with_load(dc13().without_load())
    fit, meas, _ = _fit_and_meas(spec)
    rng = np.random.default_rng(1)
    d_soc = rng.normal(0.0, 1.0, (spec.n_cyl, N_CYC))
    d_q = rng.normal(0.0, 0.03 * 6.0, (spec.n_cyl, N_CYC))
    d_soc -= d_soc.mean(axis=1, keepdims=True)  # deviations from the record's mean firing
    d_q -= d_q.mean(axis=1, keepdims=True)
    per = _synthetic_record(spec, fit, meas, d_soc, d_q)
    return spec, fit, meas, d_soc, d_q, per


def test_tukey_window_is_one_inside_and_symmetric():
    w = tukey(6, 100, 1.0)
    assert w.size == 600 and np.allclose(w[150:450], 1.0) and np.allclose(w, w[::-1])
    assert w[0] < 0.01 and 0.0 <= w.min() and w.max() <= 1.0


def test_record_spectrum_of_the_mean_cycle_is_zero():
    per = np.tile(100.0 + np.sin(np.linspace(0, 12 * np.pi, 1440, endpoint=False)), (8, 1))
    D, _ = record_spectrum(per, 0.5)
    assert np.max(np.abs(D)) < 1e-12


def test_inversion_recovers_every_firing(engine):
    """The estimator's own forward model, inverted: every firing's start and energy back
    (away from the tapered ends), and the metrics of the perturbed traces."""
    spec, fit, meas, d_soc, d_q, per = engine
    model = CycleModel(fit, spec, meas, N_CYC, 0.5, CycleOptions(sigma_soc_deg=3.0, sigma_energy_rel=0.2, step_deg=STEP))
    cc = model.estimate(np.arange(N_CYC), per)
    inner = slice(2, N_CYC - 2)
    assert np.max(np.abs(cc.delta[:, inner, 0] - d_soc[:, inner])) < 0.15  # deg
    assert np.max(np.abs(cc.delta[:, inner, 1] - d_q[:, inner])) < 0.02 * 6.0  # kJ
    # metrics of the true perturbed traces
    settings = PressureSettings(step_deg=STEP)
    grid = make_grid(spec, settings)
    P = np.repeat(fit.params[:, None, :], N_CYC, axis=1).copy()
    P[..., 0] += d_soc
    P[..., 3] += d_q
    true = metrics_batch(pressure_traces(P.reshape(-1, 4), fit.glob, meas.p_int, meas.p_exh, spec, grid, settings),
                         grid, spec)
    imep_true = true["imep_net_pa"].reshape(spec.n_cyl, N_CYC)[:, inner]
    ca50_true = true["ca50_deg"].reshape(spec.n_cyl, N_CYC)[:, inner]
    assert np.max(np.abs(cc.metrics["imep_net_pa"][:, inner] / imep_true - 1)) < 0.01
    assert np.max(np.abs(cc.metrics["ca50_deg"][:, inner] - ca50_true)) < 0.3
    assert np.all(cc.sigma["ca50_deg"][:, inner] > 0)


def test_no_variation_gives_the_mean(engine):
    spec, fit, meas, d_soc, d_q, _ = engine
    per = _synthetic_record(spec, fit, meas, 0 * d_soc, 0 * d_q)
    cc = CycleModel(fit, spec, meas, N_CYC, 0.5, OPT).estimate(np.arange(N_CYC), per)
    ok = np.isfinite(cc.delta[..., 0])
    assert ok.sum() > spec.n_cyl * (N_CYC - 4)
    assert np.max(np.abs(cc.delta[ok])) < 1e-6
    mean_imep = np.array([m["imep_net_pa"] for m in fit.metrics])
    np.testing.assert_allclose(np.nanmean(cc.metrics["imep_net_pa"], axis=1), mean_imep, rtol=1e-9)


def test_exact_and_linearised_metrics_agree(engine):
    spec, fit, meas, _, _, per = engine
    lin = CycleModel(fit, spec, meas, N_CYC, 0.5, OPT).estimate(np.arange(N_CYC), per)
    ex = CycleModel(fit, spec, meas, N_CYC, 0.5, CycleOptions(exact_metrics=True, step_deg=STEP)).estimate(np.arange(N_CYC), per)
    ok = np.isfinite(lin.delta[..., 0])
    assert np.max(np.abs(lin.metrics["ca50_deg"][ok] - ex.metrics["ca50_deg"][ok])) < 0.1
    assert np.max(np.abs(lin.metrics["imep_net_pa"][ok] / ex.metrics["imep_net_pa"][ok] - 1)) < 2e-3


def test_noise_widens_the_uncertainty(engine):
    spec, fit, meas, d_soc, d_q, per = engine
    clean = CycleModel(fit, spec, meas, N_CYC, 0.5, OPT).estimate(np.arange(N_CYC), per)
    noisy_per = _synthetic_record(spec, fit, meas, d_soc, d_q, noise=0.05)
    noisy = CycleModel(fit, spec, meas, N_CYC, 0.5, OPT).estimate(np.arange(N_CYC), noisy_per)
    assert np.nanmedian(noisy.delta_sigma[..., 0]) > 3 * np.nanmedian(clean.delta_sigma[..., 0])
    assert np.all(noisy.noise > clean.noise)


def test_block_estimator_reports_each_cycle_once_one_cycle_late(engine):
    spec, fit, meas, _, _, per = engine
    model = CycleModel(fit, spec, meas, 8, 0.5, CycleOptions(metrics=PER_CYCLE_KEYS, step_deg=STEP))
    be = BlockEstimator(model)
    seen = []
    for j in range(N_CYC):
        got = be.push(j, per[j])
        assert all(r["cycle"] <= j - 1 for r in got)  # a cycle is out once the next one is complete
        seen += [r["cycle"] for r in got]
    assert seen == sorted(set(seen)) and seen[-1] == N_CYC - 2
    res = per_cycle_blocks(np.arange(N_CYC), per, model)
    assert list(res["cycles"]) == seen and set(res) >= {"imep_net_pa", "sigma_ca50_deg"}
    with pytest.raises(VsensorError, match="consecutive"):
        be.push(N_CYC + 5, per[0])


def test_bad_inputs_are_refused(engine):
    spec, fit, meas, _, _, per = engine
    with pytest.raises(VsensorError, match="at least 4"):
        CycleModel(fit, spec, meas, 3, 0.5, OPT)
    model = CycleModel(fit, spec, meas, 8, 0.5, OPT)
    with pytest.raises(VsensorError, match="shape"):
        model.estimate(np.arange(8), per[:7])
    with pytest.raises(VsensorError, match="unknown per-cycle metrics"):
        CycleModel(fit, spec, meas, 8, 0.5, CycleOptions(metrics=("ca51_deg",), step_deg=STEP))


# ---------------------------------------------------------------------------- test cell
@pytest.fixture(scope="module")
def cell_point():
    from vsensor.estimators.combustion import FitOptions, fit_working_point, measure
    from vsensor.io.bench import load_bench, load_truth
    from vsensor.testcell.grid import bench_path

    path = bench_path(1200, 0.5)
    bench, truth = load_bench(path), load_truth(path)
    spec, _ = engine_with_load(bench.spec)
    meas = measure(bench, wheel="optical")
    fit = fit_working_point(meas, spec, FitOptions(use_transducers=False))
    return bench, truth, spec, meas, fit


def test_test_cell_cycle_to_cycle_variation_is_tracked(cell_point):
    """Claim of the cycle-by-cycle chapter: without a transducer, every cylinder's per-cycle
    IMEP and CA50 deviations follow the truth's (correlation > 0.8) and the COV of IMEP is
    within 1 percentage point of the true COV."""
    from vsensor.estimators.cyclefit import per_cycle_combustion
    from vsensor.evaluation.percycle import cycle_metric_errors, true_cycle_metrics

    bench, truth, spec, meas, fit = cell_point
    cc = per_cycle_combustion(bench, fit, spec, meas)
    err = cycle_metric_errors(cc.metrics, true_cycle_metrics(truth, bench.spec, cc.cycles))
    assert set(err) == set(range(1, 7))
    for c, e in err.items():
        assert e["imep_net_pa"]["corr"] > 0.8 and e["ca50_deg"]["corr"] > 0.8, (c, e)
        assert abs(e["imep_net_pa"]["cov_error_pp"]) < 1.0, (c, e)


def test_streaming_combustion_equals_the_blocks(cell_point):
    from vsensor.estimators.cyclefit import record_cycles
    from vsensor.pipeline.streaming import StreamingCombustion, stream_combustion

    bench, _, spec, meas, fit = cell_point
    cycles, per, pitch = record_cycles(bench, "optical")
    model = CycleModel(fit, spec, meas, 8, pitch, CycleOptions(metrics=PER_CYCLE_KEYS))
    ref = per.mean(axis=0)
    off = per_cycle_blocks(cycles, per, model, mean_cycle=ref)
    t = np.asarray(bench.optical_edge_times)
    for chunk in (97, 5000):
        s = StreamingCombustion(model, pitch, bench.optical_first_edge_deg, mean_cycle=ref)
        out = []
        for i in range(0, t.size, chunk):
            out.extend(s.feed(t[i:i + chunk]))
        got = {r["cycle"]: r for r in out}
        assert set(off["cycles"]) <= set(got)
        for i, c in enumerate(off["cycles"]):
            np.testing.assert_allclose(got[c]["imep_net_pa"], off["imep_net_pa"][:, i], rtol=1e-9)
            np.testing.assert_allclose(got[c]["ca50_deg"], off["ca50_deg"][:, i], atol=1e-9)
        assert s.max_buffer < 2 * 1440 + chunk  # two cycles of edges at most (the start), not the record
    # latency: engine cycle c's results are out before engine cycle c + 1 has ended
    out = stream_combustion(t, model, chunk=50, pitch_deg=pitch, first_edge_deg=bench.optical_first_edge_deg,
                            mean_cycle=ref)
    from vsensor.signals.wheel import OPTICAL, edge_angles_from_times

    ang = np.degrees(edge_angles_from_times(t, OPTICAL, first_edge_deg=bench.optical_first_edge_deg))
    first = out[0]["available_time"]  # the first full block reports its earlier cycles at once
    lag = [np.interp(r["available_time"], t, ang) - 720.0 * (r["cycle"] + 1) for r in out if r["available_time"] > first]
    assert len(lag) > 30 and max(lag) <= 720.0 - 85.0 + 0.5 * 50


def test_combustion_stream_from_an_estimate(cell_point):
    """The prepared stream of a combustion estimate follows the record path's per-cycle CA50
    (same mean fit; the 8-cycle blocks differ from the whole record by a little)."""
    from vsensor.estimators.cyclefit import per_cycle_combustion
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.pipeline.streaming import combustion_stream

    bench = cell_point[0]
    base = estimate_bench(bench, method="combustion", transducers=False)
    whole = per_cycle_combustion(bench, base.combustion, cell_point[2], base.measurement)
    stream = combustion_stream(bench, base)
    got = {}
    for chunk in np.array_split(np.asarray(bench.optical_edge_times), 300):
        for r in stream.feed(chunk):
            got[r["cycle"]] = r
    common = [j for j, c in enumerate(whole.cycles) if c in got and np.all(np.isfinite(whole.metrics["ca50_deg"][:, j]))]
    assert len(common) > 30
    d = np.array([got[whole.cycles[j]]["ca50_deg"] - whole.metrics["ca50_deg"][:, j] for j in common])
    assert np.max(np.abs(d)) < 0.5 and np.sqrt(np.mean(d**2)) < 0.15
    with pytest.raises(VsensorError, match="method='combustion'"):
        combustion_stream(bench, SimpleNamespace(combustion=None, measurement=None))


def test_stream_refuses_edges_out_of_order(engine):
    from vsensor.pipeline.streaming import StreamingCombustion

    spec, fit, meas, _, _, _ = engine
    s = StreamingCombustion(CycleModel(fit, spec, meas, 8, 0.5, OPT))
    assert s.feed([]) == [] and s.feed([0.001, 0.002, 0.003]) == []
    with pytest.raises(VsensorError, match="strictly increasing"):
        s.feed([0.0025, 0.004])
    with pytest.raises(VsensorError, match="strictly increasing"):
        s.feed([0.005, 0.005])
