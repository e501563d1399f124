"""The raw pickup path end to end: a simulated pickup voltage (``testcell.pickup``) is
decoded (``signals.pickup``) and the edges, gap, revolutions, 720° phase, TDC and crank-grid
pressure are compared with what the simulation knows.

Motion: θ(t) = θ0 + ω0 t − 2 s sin(ω0 t / 2), so ω = ω0 (1 − s cos(θ/2)) roughly: a
once-per-cycle swing of ±s (10 % peak to peak at s = 0.05, the issue-10 recording's full
load), with the speed minimum at θ ≡ 0 (mod 720°), like a firing TDC.

Tolerances (measured at 100 kHz sampling, 0.02 V rms noise, seed 1): inductive 300 RPM
max 0.09°, rms 0.023°; 1500 RPM max 0.015°; 6000 RPM max 0.006°; conditioned pulse train
(with the quarter-height tooth) max 0.002° at 300 RPM, 0.042° (1.2 µs: the 20 µs flank
sampled every 10 µs) at 6000 RPM. Asserted with margin below. The test cell's default
conditioned pickup has the weak tooth at 10 % (under the former fixed 15 % threshold): the
decodes from it use the threshold found from the signal (tests/signals/test_pickup_threshold.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsensor.errors import DataError
from vsensor.signals.pickup import (
    DEFAULT_LOSS_ANGLE_DEG,
    decode_wheel,
    detect_edges,
    peg_cycles,
    phase_from_cam,
    phase_from_pressure,
    phase_from_speed,
    resample_to_crank,
    scale_pressure,
    tdc_from_motored_peak,
)
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import PickupModel, pickup_voltage, tooth_times, zero_crossing_shift_deg

FS = 100e3
W602 = Wheel("60-2", 60, 2, 0.0)


def motion(rpm, dur, s=0.05, th0_deg=17.0, dt=1e-6):
    w0 = rpm * math.pi / 30
    t = np.arange(0.0, dur, dt)
    return t, math.radians(th0_deg) + w0 * t - 2 * s * np.sin(w0 * t / 2), w0


def matched_errors_deg(found, true, w0):
    i = np.clip(np.searchsorted(true, found), 1, true.size - 1)
    j = np.where(np.abs(true[i] - found) < np.abs(true[i - 1] - found), i, i - 1)
    return np.degrees((found - true[j]) * w0), j


@pytest.mark.parametrize("rpm, max_deg, rms_deg", [(300, 0.15, 0.035), (1500, 0.03, 0.01),
                                                   (6000, 0.02, 0.005)])
def test_inductive_round_trip(rpm, max_deg, rms_deg):
    m = PickupModel(kind="inductive", noise_v=0.02)
    t, th, w0 = motion(rpm, 1.0 if rpm < 1000 else 0.4)
    ts, v = pickup_voltage(m, t, th, FS, seed=1)
    true, ang = tooth_times(m, t, th)
    slot = np.mod(np.round((ang - m.gap_end_deg) / 6.0), 60).astype(int)
    true = true + np.radians(zero_crossing_shift_deg(m)[slot]) / w0  # the gap's lopsided flux
    e = detect_edges(ts, v, kind="bipolar", file="run.csv", channel="pickup_V")
    err, j = matched_errors_deg(e.times, true, w0)
    assert e.times.size == true.size and np.unique(j).size == true.size  # every tooth, once
    assert np.max(np.abs(err)) < max_deg and np.std(err) < rms_deg
    # amplitude grows with speed; the teeth beside the gap swing more
    assert np.median(e.amplitude) == pytest.approx(m.volts_per_rad_s * w0, rel=0.15)


@pytest.mark.parametrize("rpm", [300, 1500, 6000])
def test_conditioned_pulse_train_keeps_the_weak_tooth(rpm):
    m = PickupModel(kind="conditioned", weak_factor=0.25, noise_v=0.02, offset_v=0.3)
    t, th, w0 = motion(rpm, 1.0 if rpm < 1000 else 0.4)
    ts, v = pickup_voltage(m, t, th, FS, seed=1)
    true, ang = tooth_times(m, t, th)
    e = detect_edges(ts, v, kind="pulse")
    err, j = matched_errors_deg(e.times, true, w0)
    assert e.times.size == true.size and np.unique(j).size == true.size
    assert np.max(np.abs(err)) < max(0.02, math.degrees(1.5e-6 * w0))  # 1.5 µs, 0.054° at 6000 RPM
    dec = decode_wheel(e.times, W602)
    assert np.all(np.diff(dec.gaps) == 58)
    weak = e.amplitude[dec.slot == 0]
    assert np.median(weak) == pytest.approx(0.25 * m.pulse_v, rel=0.1)
    # a fixed mid-level threshold misses the weak tooth: one tooth short per revolution
    e_mid = detect_edges(ts, v, kind="pulse", rel_high=0.5, rel_low=0.4)
    assert e_mid.times.size < true.size
    with pytest.raises(DataError, match="57 edges per revolution"):
        decode_wheel(e_mid.times, W602, file="run.csv", channel="pickup_V")


def test_decode_revolutions_slots_and_angles_against_the_truth():
    m = PickupModel(kind="conditioned", gap_end_deg=0.0)
    t, th, w0 = motion(1500, 0.4)
    ts, v = pickup_voltage(m, t, th, FS, seed=2)
    true, ang = tooth_times(m, t, th)
    e = detect_edges(ts, v)
    assert e.threshold < m.weak_factor < 0.15 and e.threshold_from.startswith("automatic")  # 10 % tooth kept
    dec = decode_wheel(e.times, W602, reference_deg=ang[0])
    assert np.allclose(np.degrees(dec.angle), ang, atol=1e-9)
    assert np.all(dec.slot[dec.gaps + 1] == 0)
    assert dec.revolution[dec.gaps[0] + 1] == 0 and dec.revolution.max() == dec.gaps.size - 1


def _phased_decode(true_gap_end_deg=0.0, rpm=1500, s=0.05, dur=0.6):
    """Edges of a wheel whose gap ends at ``true_gap_end_deg``, decoded with the right gap
    position but without the 720° phase (first edge put near 360°: the wrong revolution)."""
    m = PickupModel(kind="conditioned", gap_end_deg=true_gap_end_deg)
    t, th, w0 = motion(rpm, dur, s=s)
    true, ang = tooth_times(m, t, th)
    dec = decode_wheel(true, W602.with_gap_end(true_gap_end_deg), reference_deg=ang[0] + 360.0)
    return dec, t, th, ang


def test_firing_revolution_from_cam_pressure_and_speed():
    dec, t, th, ang = _phased_decode()
    assert np.allclose(np.degrees(dec.angle) - ang, 360.0)
    cam_deg = 90.0
    k = np.arange(0, 5)
    cam_t = np.interp(np.radians(cam_deg + 720.0 * k), th, t)
    assert phase_from_cam(dec, cam_t, cam_deg) == 360.0
    assert phase_from_cam(dec.shifted(360.0), cam_t, cam_deg) == 0.0
    # a motored pressure peaking at 0 mod 720
    phi = np.mod(np.degrees(th[::20]) + 360.0, 720.0) - 360.0
    p = 1e5 + 3e6 * np.exp(-0.5 * (phi / 25.0) ** 2)
    assert phase_from_pressure(dec, t[::20], p) == 360.0
    # the engine itself: the speed dip of compression is at 0 mod 720
    assert phase_from_speed(dec) == 360.0
    assert phase_from_speed(dec.shifted(360.0)) == 0.0


def test_phase_errors_name_the_channel():
    dec, t, th, ang = _phased_decode(s=0.0)  # constant speed: no dip to find
    with pytest.raises(DataError, match="pickup.*firing revolution"):
        phase_from_speed(dec)
    with pytest.raises(DataError, match="'cam'.*no cam pulse"):
        phase_from_cam(dec, [100.0], 90.0)


def test_tdc_from_motored_peak_with_the_loss_angle():
    th = np.arange(0.0, 4 * 720.0, 0.1)
    tdc_true, loss = 123.4, 0.8
    phi = np.mod(th - tdc_true + 360.0, 720.0) - 360.0
    p = 1e5 + 2.5e6 * np.exp(-0.5 * ((phi + loss) / 30.0) ** 2)  # peak `loss` before TDC
    p += np.random.default_rng(0).normal(0.0, 2e3, p.size)
    # a symmetric (Gaussian) peak: a wide parabola window averages the noise without bias
    got = tdc_from_motored_peak(th, p, loss_angle_deg=loss, fit_half_width_deg=8.0)
    assert got == pytest.approx(tdc_true, abs=0.02)
    assert tdc_from_motored_peak(th, p, loss_angle_deg=loss) == pytest.approx(tdc_true, abs=0.1)
    assert 0.4 <= DEFAULT_LOSS_ANGLE_DEG <= 1.0


def test_scale_peg_and_resample_onto_the_crank_grid():
    m = PickupModel(kind="conditioned", gap_end_deg=0.0)
    t, th, w0 = motion(1200, 0.6, th0_deg=-250.0)
    true, ang = tooth_times(m, t, th)
    dec = decode_wheel(true, W602, reference_deg=ang[0])
    ts = np.arange(t[0], t[-1], 1.0 / FS)
    th_s = np.interp(ts, t, th)

    def p_of(theta_deg):  # an absolute pressure trace as a function of crank angle
        phi = np.mod(theta_deg + 360.0, 720.0) - 360.0
        return 1e5 + 4e6 * np.exp(-0.5 * (phi / 20.0) ** 2)

    volts = (p_of(np.degrees(th_s)) - 2e5) / 1e6  # 10 bar/V with a -2 bar offset
    p = scale_pressure(volts, 1e6, 2e5)
    assert np.allclose(p, p_of(np.degrees(th_s)))
    res = resample_to_crank(ts, p, dec, step_deg=0.1)
    assert res.start_deg == 0.0 and res.angle_deg[0] == 0.0
    assert res.values.size == res.n_cycles * 7200
    want = p_of(res.start_deg + res.angle_deg)
    assert np.max(np.abs(res.values - want)) < 0.002 * 4e6  # 0.2 % of the peak
    # pegging removes a per-cycle drift
    drift = 5e4 * np.floor(res.angle_deg / 720.0) + 3e4
    pegged = peg_cycles(res.angle_deg, res.values + drift, 1e5)
    assert np.max(np.abs(pegged - res.values)) < 200.0


def test_flat_signal_names_file_and_channel():
    ts = np.arange(0.0, 0.1, 1.0 / FS)
    with pytest.raises(DataError, match=r"^run\.csv: channel 'pickup_V': flat signal"):
        detect_edges(ts, np.full(ts.size, 0.7), file="run.csv", channel="pickup_V")
    noise = np.random.default_rng(0).normal(0.0, 1e-3, ts.size)
    with pytest.raises(DataError, match="pickup_V"):
        decode_wheel(detect_edges(ts, noise, file="run.csv", channel="pickup_V").times, W602,
                     file="run.csv", channel="pickup_V")


def test_gap_missing_and_wrong_tooth_count():
    t, th, w0 = motion(1500, 0.3)
    no_gap = PickupModel(kind="conditioned", teeth=60, missing=0)
    e = detect_edges(*pickup_voltage(no_gap, t, th, FS), kind="pulse")
    with pytest.raises(DataError, match=r"run\.mf4: channel 'crank': no gap found"):
        decode_wheel(e.times, W602, file="run.mf4", channel="crank")
    w362 = PickupModel(kind="conditioned", teeth=36, missing=2)
    e = detect_edges(*pickup_voltage(w362, t, th, FS), kind="pulse")
    with pytest.raises(DataError, match="34 edges per revolution.*60-2 has 58"):
        decode_wheel(e.times, W602, file="run.mf4", channel="crank")
    # the same signal decodes with its own wheel, and N-1 wheels work too
    assert np.all(np.diff(decode_wheel(e.times, Wheel("36-2", 36, 2)).gaps) == 34)
    w361 = PickupModel(kind="conditioned", teeth=36, missing=1)
    e = detect_edges(*pickup_voltage(w361, t, th, FS), kind="pulse")
    assert np.all(np.diff(decode_wheel(e.times, Wheel("36-1", 36, 1)).gaps) == 35)
    # a lost edge inside the record
    true, _ = tooth_times(PickupModel(kind="conditioned"), t, th)
    with pytest.raises(DataError, match="lost or extra edges"):
        decode_wheel(np.delete(true, 200), W602, file="run.mf4", channel="crank")
