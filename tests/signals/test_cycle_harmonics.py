"""The mean cycle's speed harmonics fitted to the tooth intervals exactly
(:func:`vsensor.signals.cad.cycle_speed_harmonics`): exact for any interval width, blind to
a drift over the record, and honest about its noise."""

from __future__ import annotations

import numpy as np

from vsensor.signals.cad import cycle_speed_harmonics

U0 = 1.0 / 150.0  # s/rad: about 1430 RPM


def _edges(pitch_deg=6.0, missing=2, cycles=20, drift=0.0, jitter=0.0, seed=0, displaced=0.0):
    """Edge angles [rad] of a 60-2-like wheel (gap edges displaced by ``displaced`` pitch) and
    their exact times for the slowness u(θ) = U0 (1 + 0.01 cos 3θ + 0.004 sin 3.5θ) plus a
    linear drift of the mean slowness over the record."""
    n = int(round(360 / pitch_deg))
    k = np.arange(cycles * 2 * n)
    keep = (k % n) < n - missing
    ang = np.radians(pitch_deg) * k[keep].astype(float)
    slot = k[keep] % n
    ang = ang + np.radians(displaced * pitch_deg) * ((slot == 0).astype(float) - (slot == n - missing - 1))
    span = ang[-1]
    # t(θ) = ∫ u dθ, in closed form
    t = U0 * (ang + 0.01 * np.sin(3 * ang) / 3 - 0.004 * np.cos(3.5 * ang) / 3.5
              + drift * ang ** 2 / (2 * span))
    rng = np.random.default_rng(seed)
    return ang, t + rng.normal(0.0, jitter, t.size)


def _truth(n_harm=24, step_deg=0.5):
    th = np.radians(np.arange(0.0, 720.0, step_deg))
    om = 1.0 / (U0 * (1 + 0.01 * np.cos(3 * th) + 0.004 * np.sin(3.5 * th)))
    return np.fft.rfft(om)[:n_harm + 1] / om.size


def test_exact_for_a_gapped_wheel_with_displaced_edges():
    ang, t = _edges(displaced=0.35)
    c, sigma = cycle_speed_harmonics(ang, t, 24, 1, 18)
    ref = _truth()
    assert np.max(np.abs(c - ref)) < 1e-6 * abs(ref[0])
    assert np.all(sigma[1:] < 1e-6 * abs(ref[0]))  # no noise, no misfit


def test_a_drift_over_the_record_does_not_leak_into_the_harmonics():
    ref, _ = cycle_speed_harmonics(*_edges(), 24, 1, 18)
    c, _ = cycle_speed_harmonics(*_edges(drift=0.02), 24, 1, 18)  # the mean speed drifts by 2 %
    main = [6, 7]  # the two harmonics the speed has (orders 3 and 3.5); the drift scales them
    assert np.all(np.abs(c[main] - ref[main]) < 0.03 * np.abs(ref[main]))  # by the mean speed squared
    others = np.setdiff1d(np.arange(2, 25), main)
    assert np.max(np.abs(c[others] - ref[others])) < 1e-3 * np.min(np.abs(ref[main]))


def test_the_stated_noise_is_never_overconfident_for_timing_jitter():
    """Edge jitter makes neighbouring intervals' noise anti-correlated (one edge is shared),
    so the independent-residual 1-sigma is conservative at low orders and close at high ones,
    never too small."""
    ref = _truth()
    runs = [cycle_speed_harmonics(*_edges(jitter=1e-6, seed=s), 24, 1, 18) for s in range(30)]
    c = np.array([r[0] for r in runs])
    stated = np.median([r[1] for r in runs], axis=0)
    scatter = np.sqrt(np.mean(np.abs(c - ref) ** 2, axis=0))
    ratio = scatter[1:] / stated[1:]
    assert np.all(ratio < 1.3), ratio
    assert ratio[-4:].min() > 0.5, ratio  # high orders: close to the truth
