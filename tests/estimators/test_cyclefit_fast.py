"""The batched per-cycle inversion (vsensor.estimators.cyclefit.CycleModel) against the
previous implementation kept as the reference (_ReferenceCycleModel: the bins' normal
equations formed from their equations for every record, the metrics linearised key by key):
the same firings, metrics, 1-σ and noise to rounding, whatever the record length, the noise
(estimated or given), the reference cycle, the trend removal or the reported columns."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from vsensor.estimators.cyclefit import (PER_CYCLE_KEYS, CycleModel, CycleOptions, _bin_layout, _bin_layout_loop,
                                         _ReferenceCycleModel)
from vsensor.spec import dc13, engine_with_load

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_cyclefit import STEP, _fit_and_meas, _synthetic_record  # noqa: E402  (the forward model of those tests)

OPT = CycleOptions(step_deg=STEP)


def _assert_same(a, b, rtol=1e-9):
    """Two CycleCombustion results equal within ``rtol`` of each quantity's largest value,
    with NaN at the same places."""
    pairs = [("delta", a.delta, b.delta), ("delta_sigma", a.delta_sigma, b.delta_sigma), ("noise", a.noise, b.noise)]
    pairs += [(k, a.metrics[k], b.metrics[k]) for k in b.metrics] + [(f"sigma {k}", a.sigma[k], b.sigma[k])
                                                                     for k in b.sigma]
    assert set(a.metrics) == set(b.metrics)
    np.testing.assert_array_equal(a.cycles, b.cycles)
    for name, x, y in pairs:
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape, name
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=name)
        scale = max(float(np.nanmax(np.abs(y))), 1e-300) if np.any(np.isfinite(y)) else 1.0
        assert np.nanmax(np.abs(x - y), initial=0.0) <= rtol * scale, name


@pytest.fixture(scope="module")
def engine():
    spec, _ = engine_with_load(dc13().without_load())
    fit, meas, _ = _fit_and_meas(spec)
    return spec, fit, meas


def _record(spec, fit, meas, n_cycles, noise, seed):
    rng = np.random.default_rng(seed)
    d_soc = rng.normal(0.0, 1.0, (spec.n_cyl, n_cycles))
    d_q = rng.normal(0.0, 0.2, (spec.n_cyl, n_cycles))
    d_q[2, n_cycles // 2] = -fit.params[2, 3]  # a misfire: no CA50, peak or its location
    return _synthetic_record(spec, fit, meas, d_soc, d_q, noise=noise, seed=seed)


@pytest.mark.parametrize("n_cycles, noise", [(9, 0.0), (12, 0.02), (13, 0.05)])
def test_batched_inversion_equals_the_previous_one(engine, n_cycles, noise):
    """Record path (noise estimated per band, two passes): odd and even record lengths."""
    spec, fit, meas = engine
    per = _record(spec, fit, meas, n_cycles, noise, seed=n_cycles)
    cyc = np.arange(n_cycles) + 100
    fast = CycleModel(fit, spec, meas, n_cycles, 0.5, OPT).estimate(cyc, per)
    ref = _ReferenceCycleModel(fit, spec, meas, n_cycles, 0.5, OPT).estimate(cyc, per)
    _assert_same(fast, ref)
    assert np.any(np.isnan(fast.metrics["ca50_deg"])) and np.all(np.isfinite(fast.noise))  # the misfire's NaN


def test_batched_inversion_with_a_given_noise_and_reference_cycle_equals_the_previous_one(engine):
    """Block path (the streaming path's model): given noise, a reference cycle, the trend
    removed, a few columns, the per-cycle metrics only."""
    spec, fit, meas = engine
    per = _record(spec, fit, meas, 8, 0.02, seed=3)
    opt = CycleOptions(step_deg=STEP, metrics=PER_CYCLE_KEYS)
    noise = CycleModel(fit, spec, meas, 8, 0.5, opt).estimate(np.arange(8), per).noise
    ref_cycle = per.mean(axis=0) + 0.01
    args = (np.arange(8), per, ref_cycle, True, [3, 5, 6])
    fast = CycleModel(fit, spec, meas, 8, 0.5, opt, noise=noise)
    ref = _ReferenceCycleModel(fit, spec, meas, 8, 0.5, opt, noise=noise)
    for _ in range(2):  # the gains made on first use, then reused
        _assert_same(fast.estimate(*args), ref.estimate(*args))


def test_exact_metrics_equal_the_previous_ones(engine):
    spec, fit, meas = engine
    per = _record(spec, fit, meas, 8, 0.01, seed=5)
    opt = CycleOptions(step_deg=STEP, exact_metrics=True)
    _assert_same(CycleModel(fit, spec, meas, 8, 0.5, opt).estimate(np.arange(8), per),
                 _ReferenceCycleModel(fit, spec, meas, 8, 0.5, opt).estimate(np.arange(8), per))


@pytest.mark.parametrize("n_cycles, r0, r1", [(4, 2, 48), (5, 3, 60), (49, 49, 1176), (8, 4, 2879), (16, 8, 11)])
def test_vectorised_bin_layout_equals_the_loop(n_cycles, r0, r1):
    """Every harmonic in exactly one bin, the same rows as the loop over the bins."""
    s = np.mod(np.arange(r0, r1 + 1), n_cycles)
    got = _bin_layout(s, n_cycles)
    np.testing.assert_array_equal(got, _bin_layout_loop(s, n_cycles))
    used = got[got < 2 * s.size]
    np.testing.assert_array_equal(np.sort(used % s.size), np.arange(s.size))
