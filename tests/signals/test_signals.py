"""The CAD signal chain (thesis §4.3, Eq. 4.14–4.15) on analytic crank motions.

θ(t) = ω0 t + Σ a_k sin(k ω0 t / 2 + φ_k) (harmonics at half engine orders k/2) has exact
edge times found by Newton's method; quantising them to a counter clock gives what a
bench records. The recovered speed must match the true θ̇ at the interval midpoints
within the bound of quantisation plus the midpoint rule, for both wheels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsensor.errors import DataError
from vsensor.conventions import cycle_average, per_cycle
from vsensor.signals.cad import (
    butterworth_orders,
    central_difference,
    chain_from_edges,
    lowpass_orders,
    resample_uniform,
)
from vsensor.signals.wheel import detect_gaps, edge_angles, INDUCTIVE, OPTICAL, speed_from_edges
from vsensor.spec import dc13
from vsensor.models.torques import inertia

CLOCK = 20e6  # Hz, counter clock of the synthetic tests (assumed)


class Motion:
    """θ(t) = θ0 + ω0 t + Σ a_k sin(h_k ω0 t + φ_k), h_k in engine orders (per revolution)."""

    def __init__(self, rpm, harmonics, theta0_deg=0.0):
        self.w0 = rpm * 2 * math.pi / 60
        self.h = np.array([h for h, _, _ in harmonics], float)
        self.a = np.array([a for _, a, _ in harmonics], float)
        self.p = np.array([p for _, _, p in harmonics], float)
        self.th0 = math.radians(theta0_deg)

    def theta(self, t):
        t = np.asarray(t, float)[..., None]
        return self.th0 + self.w0 * t[..., 0] + np.sum(self.a * np.sin(self.h * self.w0 * t + self.p), -1)

    def omega(self, t):
        t = np.asarray(t, float)[..., None]
        return self.w0 + np.sum(self.a * self.h * self.w0 * np.cos(self.h * self.w0 * t + self.p), -1)

    def alpha(self, t):
        t = np.asarray(t, float)[..., None]
        return -np.sum(self.a * (self.h * self.w0) ** 2 * np.sin(self.h * self.w0 * t + self.p), -1)

    def jerk_max(self):
        return float(np.sum(np.abs(self.a) * (self.h * self.w0) ** 3))

    def times_of(self, theta_rad):
        """Exact times at which θ(t) = theta_rad (Newton; θ is monotone)."""
        t = (np.asarray(theta_rad) - self.th0) / self.w0
        for _ in range(30):
            t = t - (self.theta(t) - theta_rad) / self.omega(t)
        return t

    def edges(self, wheel, stop_deg, start_deg=0.0, clock=CLOCK):
        ang = np.radians(edge_angles(wheel, start_deg, stop_deg))
        t = self.times_of(ang)
        return np.round(t * clock) / clock, ang


# Harmonics: mean 1600 RPM, 1.5, 3rd (firing) and 6th order, a few mrad (a DC13-like ripple)
HARM = [(0.5, 0.002, 0.3), (1.5, 0.004, 1.0), (3.0, 0.006, -0.4), (6.0, 0.0015, 2.0)]


def _speed_bound(motion, dt, dtheta):
    """|Eq. 4.14 − θ̇(t_mid)| bound: counter quantisation (each stamp ±1/(2 clock)) plus the
    midpoint rule (average over an interval vs the midpoint value ≤ max|θ'''| T²/24)."""
    q = (dtheta / dt) * (1.0 / CLOCK) / (dt - 1.0 / CLOCK)
    return q + motion.jerk_max() * dt**2 / 24.0 + 2 * motion.jerk_max() * dt * (1 / CLOCK)


@pytest.mark.parametrize("rpm", [800.0, 1900.0])
def test_optical_speed_within_quantisation_bound(rpm):
    m = Motion(rpm, HARM, theta0_deg=0.0)
    t, ang = m.edges(OPTICAL, 720.0 * 4)
    ang_est, t_mid, th_mid, om = speed_from_edges(t, OPTICAL, first_edge_deg=0.0)
    np.testing.assert_allclose(ang_est, ang, atol=1e-12)
    dt = np.diff(t)
    err = np.abs(om - m.omega(t_mid))
    bound = _speed_bound(m, dt, math.radians(0.5))
    assert np.all(err <= bound), float(np.max(err / bound))
    # the bound is not vacuous: it is below 0.3 % of the speed
    assert np.max(bound) < 3e-3 * m.w0


@pytest.mark.parametrize("gap_end_deg", [0.0, 87.0])
def test_inductive_gap_found_bridged_and_synchronised(gap_end_deg):
    wheel = INDUCTIVE.with_gap_end(gap_end_deg)
    m = Motion(1200.0, HARM, theta0_deg=-40.0)
    t, ang = m.edges(wheel, 720.0 * 4, start_deg=-40.0)
    # camshaft pulse once per cycle at 700 deg
    cam = m.times_of(np.radians(700.0 + 720.0 * np.arange(-1, 4)))
    cam = cam[(cam > t[0]) & (cam < t[-1])]
    ang_est, t_mid, th_mid, om = speed_from_edges(t, wheel, cam_pulse_times=cam, cam_pulse_deg=700.0)
    np.testing.assert_allclose(ang_est, ang, atol=1e-9)  # angles right, 720° phase right
    gaps = detect_gaps(t, wheel)
    assert gaps.size >= 3
    dt = np.diff(t)
    dth = np.diff(ang)
    err = np.abs(om - m.omega(t_mid))
    assert np.all(err <= _speed_bound(m, dt, dth))
    # bridged, not a spike: the gap's speed is the neighbours' speed to < 0.5 %
    for g in gaps:
        assert abs(om[g] / (0.5 * (om[g - 1] + om[g + 1])) - 1) < 5e-3


def test_inductive_without_cam_is_only_known_mod_360():
    m = Motion(1200.0, HARM, theta0_deg=330.0)
    t, ang = m.edges(INDUCTIVE, 720.0 * 3 + 330.0, start_deg=330.0)
    ang_est, *_ = speed_from_edges(t, INDUCTIVE, reference_deg=330.0)
    d = np.degrees(ang_est - ang)
    assert np.allclose(np.mod(d + 1, 360.0) - 1, 0.0, atol=1e-6)


def test_lost_edge_is_reported():
    m = Motion(1200.0, HARM)
    t, _ = m.edges(INDUCTIVE, 720.0 * 3)
    t = np.delete(t, 100)
    with pytest.raises(DataError, match="lost or extra edges"):
        speed_from_edges(t, INDUCTIVE, cam_pulse_times=None)
    with pytest.raises(DataError, match="strictly increasing"):
        speed_from_edges(t[::-1], OPTICAL, first_edge_deg=0.0)


def test_edge_angles_pattern():
    ang = edge_angles(INDUCTIVE.with_gap_end(10.0), 0.0, 720.0)
    assert ang.size == 2 * 58
    d = np.diff(ang)
    assert ang[0] == 10.0 and np.isclose(ang[-1], 712.0)  # 712 -> 730 is the next gap
    assert np.sum(np.isclose(d, 18.0)) == 1 and np.sum(np.isclose(d, 6.0)) == ang.size - 2
    assert edge_angles(OPTICAL, 0.0, 360.0).size == 720


@pytest.mark.parametrize("rpm", [800.0, 1900.0])
def test_cutoff_follows_engine_speed(rpm):
    fs = 20000.0
    sos, fc = butterworth_orders(fs, rpm, cutoff_order=15)
    assert fc == pytest.approx(15 * rpm / 60)
    t = np.arange(0, 2.0, 1 / fs)
    for order, gain in ((5.0, 1.0), (15.0, 0.5), (40.0, 0.0)):
        f = order * rpm / 60
        y = lowpass_orders(np.sin(2 * np.pi * f * t), fs, rpm, 15)
        mid = slice(len(t) // 4, 3 * len(t) // 4)
        amp = np.sqrt(2 * np.mean(y[mid] ** 2))
        assert amp == pytest.approx(gain, abs=0.02)  # zero-phase: |H|² (−6 dB at f_c)


def test_filter_has_no_phase_lag():
    fs, rpm = 9600.0, 800.0
    t = np.arange(0, 3.0, 1 / fs)
    f = 4 * rpm / 60
    x = np.sin(2 * np.pi * f * t) + 0.3 * np.sin(2 * np.pi * 3 * f * t + 0.7)
    y = lowpass_orders(x, fs, rpm, 40)
    mid = slice(len(t) // 4, 3 * len(t) // 4)
    lags = np.arange(-20, 21)
    xc = [np.dot(y[mid], np.roll(x, k)[mid]) for k in lags]
    assert lags[int(np.argmax(xc))] == 0
    np.testing.assert_allclose(y[mid], x[mid], atol=2e-3)


def test_central_difference_exact_on_quadratic():
    t = np.linspace(0, 1, 101)
    np.testing.assert_allclose(central_difference(3 * t**2, t[1] - t[0])[1:-1], 6 * t[1:-1], rtol=1e-12)


def test_resample_uniform_reproduces_smooth_signal():
    t = np.sort(np.random.default_rng(0).uniform(0, 1, 400))
    tu, xu = resample_uniform(t, np.sin(6 * t), 1e-3)
    assert np.allclose(np.diff(tu), 1e-3)
    np.testing.assert_allclose(xu, np.sin(6 * tu), atol=1e-6)
    with pytest.raises(ValueError):
        resample_uniform(t, t, -1.0)


@pytest.mark.parametrize("wheel", [OPTICAL, INDUCTIVE.with_gap_end(30.0)], ids=["optical", "inductive"])
def test_chain_recovers_acceleration_and_torque(wheel):
    spec = dc13()
    m = Motion(1200.0, [(1.5, 0.004, 1.0), (3.0, 0.006, -0.4), (6.0, 0.0015, 2.0)])
    t, _ = m.edges(wheel, 720.0 * 6)
    cam = m.times_of(np.radians(100.0 + 720.0 * np.arange(6)))
    cad = chain_from_edges(t, wheel, spec, first_edge_deg=0.0, cam_pulse_times=cam[1:],
                           cam_pulse_deg=100.0, cutoff_order=15)
    assert cad.rpm == pytest.approx(1200.0, rel=1e-3)
    assert cad.ts == pytest.approx(60 / 1200 / 720, rel=1e-3)
    # θ at the resampled times from the spline through the edges: within 0.006 deg
    np.testing.assert_allclose(cad.theta, m.theta(cad.t), atol=1e-4)
    grid, cyc, alpha = per_cycle(cad.theta, cad.alpha)
    _, _, true = per_cycle(cad.theta, m.alpha(cad.t))
    assert list(cyc) == [1, 2, 3, 4]  # first and last complete cycle dropped
    rms = np.sqrt(np.mean(true**2))
    assert np.sqrt(np.mean((alpha - true) ** 2)) < 0.02 * rms
    # T_CAD = J(θ) θ̈ phased at the sample's own crank angle (Eq. 4.15)
    np.testing.assert_allclose(cad.torque, inertia(cad.theta, spec) * cad.alpha)
    avg, per = cycle_average(cad.torque, np.degrees(cad.theta), np.arange(0.0, 720.0, 0.5))
    assert avg.shape == (1440,) and per.shape == (4, 1440)
    np.testing.assert_allclose(avg, per_cycle(cad.theta, cad.torque)[2].mean(axis=0))


def test_filter_cutoff_removes_orders_above():
    """A 30th-order ripple is removed by the 15th-order filter, a 6th-order one is kept."""
    spec = dc13()
    m = Motion(1600.0, [(6.0, 0.002, 0.0), (30.0, 0.0002, 0.0)])
    t, _ = m.edges(OPTICAL, 720.0 * 5)
    cad = chain_from_edges(t, OPTICAL, spec, first_edge_deg=0.0, cutoff_order=15)
    _, _, a = per_cycle(cad.theta, cad.alpha)
    m6 = Motion(1600.0, [(6.0, 0.002, 0.0)])
    _, _, a6 = per_cycle(cad.theta, m6.alpha(cad.t))
    assert np.sqrt(np.mean((a - a6) ** 2)) < 0.03 * np.sqrt(np.mean(a6**2))


def test_inductive_pitch_calibration_against_optical_reference():
    """Tooth-pitch errors (0.05° rms) spoil the speed; learned against the optical disk on
    one motion, the tooth offsets fix the speed of another motion (teach-in)."""
    from vsensor.calibration.wheel import calibrate_wheel
    from vsensor.signals.wheel import edge_angles_from_times

    wheel = INDUCTIVE.with_gap_end(84.0)
    err = np.random.default_rng(3).normal(0.0, 0.05, 60)
    err -= err[:58].mean()

    def edges(m):
        nom = edge_angles(wheel, 0.0, 720.0 * 5)
        slot = wheel.slots(np.radians(nom))
        t = m.times_of(np.radians(nom + err[slot]))
        cam = m.times_of(np.radians(650.0 + 720.0 * np.arange(5)))
        return np.round(t * CLOCK) / CLOCK, cam

    m1, m2 = Motion(800.0, HARM), Motion(1600.0, HARM[::-1])
    t1, cam1 = edges(m1)
    t_opt, _ = m1.edges(OPTICAL, 720.0 * 5)
    ref = edge_angles_from_times(t_opt, OPTICAL, first_edge_deg=0.0)
    cal = calibrate_wheel(t1, wheel, t_opt, ref, cam_pulse_times=cam1, cam_pulse_deg=650.0)
    np.testing.assert_allclose(np.array(cal.tooth_offsets_deg)[:58], err[:58], atol=2e-3)
    t2, cam2 = edges(m2)
    for w, ok in ((wheel, False), (cal, True)):
        ang, t_mid, _, om = speed_from_edges(t2, w, cam_pulse_times=cam2, cam_pulse_deg=650.0)
        dt = np.diff(t2)
        # bound: quantisation + midpoint rule + the calibration residual (2e-3 deg per edge)
        bound = _speed_bound(m2, dt, np.diff(ang)) + 2 * np.radians(2e-3) / dt
        within = np.all(np.abs(om - m2.omega(t_mid)) <= bound)
        assert within == ok


def test_teach_in_does_not_copy_the_reference_encoders_own_mark_errors():
    """The optical disk's marks sit a few thousandths of a degree off (the same marks beside
    the same teeth in every revolution, so averaging revolutions cannot remove them). Read
    through an interpolating spline they are copied onto the taught wheel; smoothed over a
    short window first (:func:`vsensor.calibration.wheel.smooth_reference_times`) they
    average out, and the teeth are learned several times better."""
    from vsensor.calibration.wheel import calibrate_wheel
    from vsensor.signals.wheel import edge_angles_from_times

    wheel = INDUCTIVE.with_gap_end(84.0)
    rng = np.random.default_rng(11)
    err = rng.normal(0.0, 0.05, 60)
    err -= err[:58].mean()
    marks = rng.normal(0.0, 0.005, 720)  # the optical disk's own mark errors [deg]
    m = Motion(1200.0, HARM)
    nom = edge_angles(wheel, 0.0, 720.0 * 6)
    t = m.times_of(np.radians(nom + err[wheel.slots(np.radians(nom))]))
    cam = m.times_of(np.radians(650.0 + 720.0 * np.arange(6)))
    opt_nom = np.arange(0.0, 720.0 * 6, 0.5)
    t_opt = m.times_of(np.radians(opt_nom + marks[np.arange(opt_nom.size) % 720]))
    ref = edge_angles_from_times(t_opt, OPTICAL, first_edge_deg=0.0)

    def learned_error(smoothing_deg):
        cal = calibrate_wheel(t, wheel, t_opt, ref, cam_pulse_times=cam, cam_pulse_deg=650.0,
                              smoothing_deg=smoothing_deg)
        e = np.array(cal.tooth_offsets_deg)[:58] - err[:58]
        return float(np.sqrt(np.mean((e - e.mean()) ** 2)))

    raw, smoothed = learned_error(0.0), learned_error(12.0)
    assert raw > 0.6 * 0.005  # the spline hands the mark errors on (about their full rms)
    assert smoothed < 0.35 * raw  # 24 marks averaged: about 1/√24 of them is left


@pytest.mark.parametrize("phase", [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
def test_learned_gap_edges_hold_under_a_large_speed_swing(phase):
    """The edges beside the gap sit 0.2 pitch early and 0.35 pitch late on the wheel. With the
    learned offsets they are explained at every phase of a large firing-order swing (the
    shaft's own speed change across the gap repeats at every gap too, and is taken off);
    with the nominal wheel they are flagged."""
    from vsensor.signals.wheel import repair_edges

    wheel = INDUCTIVE.with_gap_end(84.0)
    err = np.zeros(60)
    err[57], err[0] = -0.2 * 6.0, 0.35 * 6.0
    err -= err[:58].mean()
    m = Motion(800.0, [(3.0, 0.012, phase), (6.0, 0.002, 0.5)])  # a 3.6 % swing at order 3
    nom = edge_angles(wheel, 0.0, 720.0 * 20)
    t = m.times_of(np.radians(nom + err[wheel.slots(np.radians(nom))]))
    t = np.round(t * 1e6) / 1e6

    def flags(w):
        return [q["flag"] for q in repair_edges(t, w)[2]]

    assert "displaced_teeth" not in flags(wheel.with_offsets(err))
    assert "displaced_teeth" in flags(wheel)
    wrong = err.copy()
    wrong[0] = 0.0  # a wheel learned elsewhere: its first edge after the gap not displaced
    assert "displaced_teeth" in flags(wheel.with_offsets(wrong - wrong[:58].mean()))
