"""The optimised record path gives the numbers of the implementation it replaced.

* The speed harmonics from the normal equations summed per position in the cycle
  (:func:`vsensor.signals.cad.cycle_speed_harmonics`) equal the dense least squares of one
  row per tooth interval (``_cycle_speed_harmonics_reference``) to 1e-9 relative, for a
  regular disk, a gapped wheel with displaced edges and a record whose intervals are not
  periodic (a repaired spurious edge, jittered angles: the grouping by rounded position).
* A recorded cylinder's per-cycle metrics computed all at once
  (:func:`vsensor.estimators.builtin.cycle_metrics`) equal
  :func:`vsensor.analysis.combustion_metrics` cycle by cycle (1e-9 relative for the
  integrals, 1e-9 deg for the angles), a cycle with a NaN refused as before.
* The running median's memo gives what a fresh filter gives and never aliases its result.
* Cycles read as strided slices where the grid's angles are samples
  (:func:`vsensor.conventions.per_cycle`) equal the interpolated ones to 1e-12 relative; an
  angle array that is not such a grid is interpolated as before.
* A whole combustion estimate of a test-cell working point with the optimised functions
  (the above, and a clean gapless record taken past ``repair_edges``'s checks at once)
  equals the estimate with the previous ones within 1e-6 of each value (IMEP, peak
  pressure, CA50 and the traces; the fit's own tolerance is coarser); the loader's one
  pass (``tests/io/test_bench_read_pass.py``) gives the arrays of the previous reader
  exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vsensor import conventions
from vsensor.analysis import combustion_metrics
from vsensor.errors import VsensorError
from vsensor.estimators import builtin, combustion
from vsensor.estimators.builtin import cycle_metrics
from vsensor.estimators.combustion import METRIC_KEYS
from vsensor.signals import cad, channels, wheel
from vsensor.signals.cad import _cycle_positions, _cycle_speed_harmonics_reference, cycle_speed_harmonics
from vsensor.spec import dc13

U0 = 1.0 / 190.0  # s/rad: about 1800 RPM


def _edges(pitch_deg, missing=0, cycles=12, jitter_rad=0.0, drop=(), seed=0):
    """Edge angles [rad] of a wheel and their times (20 ns noise) for a slowness with 1.5th
    and 3rd order content and a drift; ``drop`` removes edges (the interval then spans two
    pitches)."""
    n = int(round(360 / pitch_deg))
    k = np.arange(cycles * 2 * n)
    k = k[(k % n) < n - missing]
    ang = np.radians(pitch_deg) * k.astype(float)
    rng = np.random.default_rng(seed)
    ang = ang + rng.normal(0.0, jitter_rad, ang.size)
    ang = np.delete(ang, list(drop))
    t = U0 * (ang + 0.02 * np.sin(3 * ang) / 3 + 0.01 * np.cos(1.5 * ang) / 1.5 + 0.002 * ang ** 2 / ang[-1])
    return ang, t + rng.normal(0.0, 20e-9, t.size)  # 20 ns timing noise: a residual to scale the 1-sigma


@pytest.mark.parametrize("case", ["optical", "gapped", "dropped edge", "jittered angles"])
def test_grouped_harmonics_equal_the_dense_least_squares(case):
    ang, t = {"optical": lambda: _edges(0.5),
              "gapped": lambda: _edges(6.0, missing=2),
              "dropped edge": lambda: _edges(6.0, missing=2, drop=(500, 777)),
              "jittered angles": lambda: _edges(6.0, jitter_rad=1e-6)}[case]()
    c, s = cycle_speed_harmonics(ang, t, 24, 1, 10)
    c0, s0 = _cycle_speed_harmonics_reference(ang, t, 24, 1, 10)
    assert np.max(np.abs(c - c0)) <= 1e-9 * abs(c0[0])
    np.testing.assert_allclose(s, s0, rtol=1e-9)
    # the grouping found: one row per position of a periodic record, else per distinct interval
    a = ang[:-1]
    _, first = _cycle_positions(a, ang[1:])
    per_cycle = np.count_nonzero((a >= 4 * np.pi) & (a < 8 * np.pi))
    if case in ("optical", "gapped"):
        assert first.size == per_cycle
    elif case == "dropped edge":
        assert per_cycle < first.size < a.size // 2
    else:
        assert first.size == a.size  # no two jittered intervals alike: the dense rows again


def test_grouped_harmonics_recover_the_speed_of_a_regular_disk():
    """Not only equal to the reference: right (the mean speed and the 3rd order amplitude)."""
    ang, t = _edges(0.5)
    c, _ = cycle_speed_harmonics(ang, t, 24, 1, 10)
    assert np.real(c[0]) == pytest.approx(1 / U0, rel=2e-3)  # the drift's mean slowness aside
    assert abs(c[6]) == pytest.approx(0.5 * 0.02 / U0, rel=0.05)  # order 3 = harmonic 6 of 720°


def _cycles(n=8, seed=1):
    spec = dc13()
    grid = np.arange(0.0, 720.0, 0.5)
    rng = np.random.default_rng(seed)
    own = np.mod(grid - spec.tdc_deg[2] + 360.0, 720.0) - 360.0
    rows = [1e5 + (40e5 + 2e5 * rng.standard_normal()) * np.exp(-((own - 8.0 - rng.normal()) / 25.0) ** 2)
            + 1e3 * rng.standard_normal(grid.size) for _ in range(n)]
    return spec, grid, np.array(rows)


def test_batched_cycle_metrics_equal_the_analysis_cycle_by_cycle():
    spec, grid, cyc = _cycles()
    cyc[3, 100] = np.nan  # a cycle the analysis refuses
    tdc = spec.tdc_deg[2]
    got = cycle_metrics(cyc, grid, spec, tdc)
    for i, row in enumerate(cyc):
        try:
            ref = combustion_metrics(row, grid, spec, tdc_deg=tdc)
        except VsensorError:
            assert all(np.isnan(got[k][i]) for k in METRIC_KEYS)
            continue
        for k in METRIC_KEYS:
            tol = 1e-9 if k.endswith("_deg") else 1e-9 * max(1.0, abs(ref[k]))
            assert got[k][i] == pytest.approx(ref[k], abs=tol, nan_ok=True), (i, k)
    assert np.isfinite(got["ca50_deg"][[0, 1, 2, 4]]).all() and 0 < np.nanmean(got["ca50_deg"]) < 30


def test_cycle_metrics_on_a_grid_it_cannot_rotate_use_the_analysis():
    spec, grid, cyc = _cycles(3)
    sub = np.arange(0, grid.size, 3)  # 1.5 deg: the fit's own-angle grid has no such step
    g = grid[sub]
    got = cycle_metrics(cyc[:, sub], g, spec, spec.tdc_deg[2])
    ref = combustion_metrics(cyc[1, sub], g, spec, tdc_deg=spec.tdc_deg[2])
    assert got["imep_net_pa"][1] == pytest.approx(ref["imep_net_pa"], rel=1e-12)


def test_running_median_memo_gives_a_fresh_filters_result():
    from scipy.ndimage import median_filter

    x = np.random.default_rng(0).normal(1.0, 0.1, 500)
    first = wheel._running_median(x)
    again = wheel._running_median(x.copy())
    np.testing.assert_array_equal(first, again)
    again[:] = 0.0  # the caller's array is its own
    np.testing.assert_array_equal(wheel._running_median(x), median_filter(x, size=31, mode="mirror"))
    y = x.copy()
    y[10] = 5.0  # another input: computed, not remembered
    np.testing.assert_array_equal(wheel._running_median(y), median_filter(y, size=31, mode="mirror"))


def _previous(monkeypatch):
    """The previous implementation (as benchmarks/previous.py swaps it in)."""
    plain = channels.bench_cycle_channels

    def without_cycles(bench, grid_deg):
        return dataclasses.replace(plain(bench, grid_deg), intake_cycles=None, pressure_cycles=None)

    def loop(cycles, grid_deg, spec, tdc_deg):
        out = {k: np.full(len(cycles), np.nan) for k in METRIC_KEYS}
        for i, row in enumerate(cycles):
            m = combustion_metrics(row, grid_deg, spec, tdc_deg=tdc_deg)
            for k in METRIC_KEYS:
                out[k][i] = m[k]
        return out

    monkeypatch.setattr(cad, "cycle_speed_harmonics", _cycle_speed_harmonics_reference)
    monkeypatch.setattr(combustion, "cycle_speed_harmonics", _cycle_speed_harmonics_reference)
    monkeypatch.setattr(combustion, "bench_cycle_channels", without_cycles)
    monkeypatch.setattr(builtin, "bench_cycle_channels", without_cycles)
    monkeypatch.setattr(builtin, "cycle_metrics", loop)
    monkeypatch.setattr(conventions, "_on_samples", lambda th, cycles, grid: None)
    monkeypatch.setattr(wheel, "_clean_pitches", lambda t: False)  # every gapless record through all checks


@pytest.mark.parametrize("wheel_name", ["optical", "inductive"])
def test_the_optimised_estimate_equals_the_previous_one(synthetic_grid, monkeypatch, wheel_name):
    from vsensor.io.bench import load_bench
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.testcell.grid import bench_path

    bench = load_bench(bench_path(1900, 0.5))
    now = estimate_bench(bench, wheel=wheel_name)
    with monkeypatch.context() as m:
        _previous(m)
        before = estimate_bench(bench, wheel=wheel_name)
    assert set(now.estimates) == set(before.estimates) == set(range(1, 7))
    for c, e in now.estimates.items():
        p0 = before.estimates[c].pressure
        assert np.max(np.abs(e.pressure - p0)) <= 1e-6 * np.max(p0), c
        s_now, s_before = now.summary[c], before.summary[c]
        for k in ("imep_pa", "p_max_pa", "ca50_deg"):
            assert s_now[k] == pytest.approx(s_before[k], rel=1e-6, abs=1e-6), (c, k)
        for k, v in (s_before.get("sigma") or {}).items():
            if v is not None:
                assert s_now["sigma"][k] == pytest.approx(v, rel=1e-6, abs=1e-9), (c, k)


def _interpolated(th_deg, values, step_deg):
    """per_cycle as before the strided read: np.interp at every grid angle of the kept cycles."""
    with pytest.MonkeyPatch.context() as m:
        m.setattr(conventions, "_on_samples", lambda th, cycles, grid: None)
        return conventions.per_cycle(np.radians(th_deg), values, step_deg=step_deg)


@pytest.mark.parametrize("step_deg", [0.1, 0.5, 1.0, 0.3, 0.25])
@pytest.mark.parametrize("start_deg", [0.0, 0.05, -0.25])
def test_strided_cycles_equal_interpolation(step_deg, start_deg):
    rng = np.random.default_rng(3)
    n_cyc = 7
    th = start_deg + 0.05 * np.arange(int(n_cyc * 720 / 0.05))  # a 0.05 deg grid, as a bench's 0.1 deg
    v = np.vstack([np.sin(np.radians(th) * 3.0) * 1e6 + 1e5, rng.normal(size=th.size)])
    g, cyc, out = conventions.per_cycle(np.radians(th), v, step_deg=step_deg)
    g0, cyc0, out0 = _interpolated(th, v, step_deg)
    np.testing.assert_array_equal(g, g0)
    np.testing.assert_array_equal(cyc, cyc0)
    assert np.max(np.abs(out - out0)) <= 1e-12 * np.max(np.abs(out0))
    assert conventions._on_samples(th, cyc, g) is not None  # every grid angle is a sample here
    out[0, 0, 0] += 1.0  # a copy: the input is not aliased
    assert v[0].max() <= 1.1e6 + 1e5
    mean, per = conventions.cycle_average(v[1], th, np.arange(0.0, 720.0 - 1e-9, step_deg))
    np.testing.assert_allclose(per, out0[1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(mean, out0[1].mean(axis=0), rtol=0, atol=1e-9)


def test_angles_that_are_not_the_grid_are_interpolated():
    rng = np.random.default_rng(4)
    th = 0.1 * np.arange(6 * 7200) + rng.uniform(-0.02, 0.02, 6 * 7200)
    v = np.cos(np.radians(th) * 2.5)
    g, cyc, out = conventions.per_cycle(np.radians(th), v, step_deg=0.5)
    assert conventions._on_samples(th, cyc, g) is None
    g0, cyc0, out0 = _interpolated(th, v, 0.5)
    np.testing.assert_array_equal(out, out0)


@pytest.mark.parametrize("g, n_cycles, k0, m", [(360, 49, 49, 1128), (360, 4, 4, 93), (7, 5, 0, 12), (180, 11, 3, 200)])
def test_chirp_z_bins_equal_the_zero_padded_fft(g, n_cycles, k0, m):
    """The per-cycle model's torque-sensitivity spectrum by the chirp z-transform equals the
    zero-padded FFT it replaced, bin for bin (1e-12 of the largest)."""
    from vsensor.estimators.cyclefit import _zero_padded_dft

    x = np.random.default_rng(g + m).normal(size=(3, 2, g))
    n_total = n_cycles * g
    ref = np.fft.rfft(x, n=n_total, axis=-1)[..., k0:k0 + m]
    got = _zero_padded_dft(x, n_total, k0, m)
    assert got.shape == ref.shape
    assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref))
