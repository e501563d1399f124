"""The pickup decoder finds its threshold from the signal (``detect_edges`` without
``rel_high``): on a conditioned 60−2 pulse train whose tooth after the gap is only 10 % of
the pulse height — under the former fixed 15 % threshold, which lost it once per
revolution and made no-load files fail to import — every edge is found, at the truth's
time; noise alone is refused; an explicit ``rel_high`` (``--pickup-threshold`` on the
command line) overrides the automatic choice.

Signal: the test cell's conditioned pickup model (:class:`vsensor.testcell.pickup.PickupModel`,
5 V pulses, 20 µs raised-cosine flanks, 0.02 V rms white noise, 0.3 V offset) sampled at
100 kHz, on a motion with a ±5 % speed swing once per cycle. Measured (seed 1): edge error
max 0.0022° at 300 RPM, 0.017° at 1500 RPM, 0.088° at 6000 RPM (the weak tooth's 0.5 V
flank against the noise: 1.5 % of the 6° pitch); threshold 0.051–0.063 of the envelope,
noise estimate 0.022–0.024 V rms. Asserted with margin: every edge within 3 % of a pitch.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.errors import DataError
from vsensor.io.bench import load_bench
from vsensor.signals.pickup import (
    FIXED_REL_HIGH,
    FIXED_REL_LOW,
    NOISE_SIGMAS,
    decode_wheel,
    detect_edges,
    pulse_threshold,
)
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import PickupModel, pickup_voltage, tooth_times

FS = 100e3
W602 = Wheel("60-2", 60, 2, 0.0)
WEAK = 0.10  # the weak tooth after the gap, of the pulse height
NOISE = 0.02  # V rms


def motion(rpm, dur, s=0.05, th0_deg=17.0, dt=1e-6):
    w0 = rpm * math.pi / 30
    t = np.arange(0.0, dur, dt)
    return t, math.radians(th0_deg) + w0 * t - 2 * s * np.sin(w0 * t / 2), w0


def weak_train(rpm, dur=None, seed=1, gap_end_deg=0.0):
    """Sampled pulse train with the 10 % tooth after each gap, and its true edges [s]."""
    m = PickupModel(kind="conditioned", weak_factor=WEAK, noise_v=NOISE, offset_v=0.3,
                    gap_end_deg=gap_end_deg)
    t, th, w0 = motion(rpm, dur or (1.0 if rpm < 1000 else 0.4))
    ts, v = pickup_voltage(m, t, th, FS, seed=seed)
    true, ang = tooth_times(m, t, th)
    return ts, v, true, ang, w0, m


def test_the_test_cells_pickup_has_the_weak_tooth_by_default():
    assert PickupModel().weak_factor == pytest.approx(WEAK)
    assert WEAK < FIXED_REL_HIGH  # the reason the fixed threshold failed


@pytest.mark.parametrize("rpm", [300, 1500, 6000])
def test_every_edge_of_a_weak_tooth_train_is_found_at_its_time(rpm):
    ts, v, true, ang, w0, m = weak_train(rpm)
    e = detect_edges(ts, v, file="noload.tsv", channel="pickup")
    # count: teeth − missing per revolution, each true edge exactly once
    assert e.times.size == true.size
    i = np.clip(np.searchsorted(true, e.times), 1, true.size - 1)
    j = np.where(np.abs(true[i] - e.times) < np.abs(true[i - 1] - e.times), i, i - 1)
    assert np.unique(j).size == true.size
    pitch_s = (2 * math.pi / 60) / w0
    assert np.max(np.abs(e.times - true[j])) < 0.03 * pitch_s
    dec = decode_wheel(e.times, W602, file="noload.tsv", channel="pickup")
    assert np.all(np.diff(dec.gaps) == 58)
    assert np.median(e.amplitude[dec.slot == 0]) == pytest.approx(WEAK * m.pulse_v, rel=0.1)
    # the threshold used is reported: half the weak class, above the noise floor
    assert e.threshold_from.startswith("automatic") and "one pulse in 58" in e.threshold_from
    assert 0.3 * WEAK < e.threshold < 0.8 * WEAK
    assert e.threshold_low == pytest.approx(e.threshold * FIXED_REL_LOW / FIXED_REL_HIGH)
    assert e.noise_v == pytest.approx(NOISE, rel=0.3)
    assert e.floor_v >= NOISE_SIGMAS * NOISE
    assert e.floor_v < WEAK * m.pulse_v


@pytest.mark.parametrize("rpm", [300, 1500])
def test_the_old_fixed_threshold_loses_the_weak_tooth(rpm):
    """The reason for the change: the fixed 15 % (0.15/0.08) misses the tooth after every
    gap, one edge short per revolution, and the wheel does not decode."""
    ts, v, true, ang, w0, m = weak_train(rpm)
    old = detect_edges(ts, v, rel_high=FIXED_REL_HIGH, rel_low=FIXED_REL_LOW)
    slot = np.mod(np.round((ang - m.gap_end_deg) / 6.0), 60).astype(int)
    assert old.times.size == true.size - np.count_nonzero(slot == 0)
    assert old.threshold == FIXED_REL_HIGH and old.threshold_from == "given"
    with pytest.raises(DataError, match="57 edges per revolution"):
        decode_wheel(old.times, W602, file="noload.tsv", channel="pickup")
    # given only rel_high, the reset level keeps the former ratio
    assert detect_edges(ts, v, rel_high=0.15).threshold_low == pytest.approx(0.08)


def test_pure_noise_is_refused_with_a_clear_message():
    ts = np.arange(0.0, 0.5, 1.0 / FS)
    rng = np.random.default_rng(0)
    for noise in (rng.normal(0.0, 1e-3, ts.size), 2.0 + rng.normal(0.0, 0.05, ts.size),
                  np.round(rng.normal(0.0, 0.8, ts.size)) * 1e-3):  # and a quantised one
        with pytest.raises(DataError, match=r"^run\.csv: channel 'pickup_V': no pulses stand out of "
                                            r"the noise.*6 sigma.*--pickup-threshold"):
            detect_edges(ts, noise, file="run.csv", channel="pickup_V")
    # the same noise with an explicit threshold is taken as asked (the user's call)
    assert detect_edges(ts, rng.normal(0.0, 1e-3, ts.size), rel_high=0.5).times.size > 3


def test_a_weak_tooth_under_the_noise_floor_is_not_mistaken_for_noise():
    """Noise larger than allowed for the weak tooth (6 sigma above it): the automatic
    threshold never goes below the floor, so the weak tooth is lost and the decode says so
    (rather than taking noise for teeth)."""
    m = PickupModel(kind="conditioned", weak_factor=WEAK, noise_v=0.1, offset_v=0.3)
    t, th, w0 = motion(1500, 0.4)
    ts, v = pickup_voltage(m, t, th, FS, seed=1)
    e = detect_edges(ts, v)
    assert e.floor_v > WEAK * m.pulse_v and "bulk of the pulses" in e.threshold_from
    with pytest.raises(DataError, match="57 edges per revolution"):
        decode_wheel(e.times, W602)


def test_irregular_glitches_below_the_weak_tooth_are_not_a_pulse_class():
    """Spurious pulses of 6 % at random times (not once per revolution) form a class of
    their own below the weak tooth's: the threshold goes between the two."""
    ts, v, true, ang, w0, m = weak_train(1500)
    rng = np.random.default_rng(5)
    v = v.copy()
    # glitches in the low stretches only: half a pitch after a tooth
    pick = rng.choice(np.flatnonzero(np.mod(np.arange(true.size), 7) == 3), 25, replace=False)
    for k in pick:
        i0 = int(np.searchsorted(ts, true[k] + 0.7 * (true[k + 1] - true[k])))
        v[i0: i0 + 3] += 0.06 * m.pulse_v
    th = pulse_threshold(ts, v - np.percentile(v, 25.0))
    assert th.classes[0][1] == 25 and th.classes[0][2] == 0  # irregular: not consistent
    assert th.period == 58
    e = detect_edges(ts, v)
    assert e.times.size == true.size  # the glitches are not edges, the weak tooth is
    assert np.all(np.diff(decode_wheel(e.times, W602).gaps) == 58)


def test_explicit_threshold_must_be_a_fraction():
    ts, v, *_ = weak_train(1500, dur=0.1)
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="rel_high"):
            detect_edges(ts, v, rel_high=bad)
    with pytest.raises(ValueError, match="rel_low"):
        detect_edges(ts, v, rel_high=0.1, rel_low=0.2)


ENGINE = {"name": "single-cylinder test engine", "n_cyl": 1, "bore": 0.068, "stroke": 0.054,
          "conrod_length": 0.085, "compression_ratio": 9.0, "total_inertia": 0.08}
GAP_END = 57.0  # deg


@pytest.fixture(scope="module")
def noload(tmp_path_factory):
    """A no-load raw logger file: the weak tooth at 10 % and a pressure column (imported
    without it: the firing revolution from the speed's dip, one cylinder)."""
    d = tmp_path_factory.mktemp("noload")
    eng = d / "engine.toml"
    eng.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in ENGINE.items()) + "\n")
    ts, v, *_ = weak_train(1500, dur=0.6, gap_end_deg=GAP_END)
    pv = 0.1 + 1.5 * np.exp(-0.5 * ((np.mod(ts * 9000.0 + 180.0, 720.0) - 360.0) / 25.0) ** 2)
    raw = d / "noload.tsv"
    with open(raw, "w") as fh:
        fh.write("# 100 kHz logger, no load\ntime\tpickup\tp_cyl\ns\tV\tV\n")
        np.savetxt(fh, np.column_stack([ts, v, pv]), delimiter="\t", fmt="%.7f")
    return d, eng, raw


def test_cli_threshold_option_overrides_the_automatic_one(noload, capsys):
    d, eng, raw = noload
    common = ["import", str(raw), "--engine", str(eng), "--gap-end-deg", str(GAP_END)]
    capsys.readouterr()
    assert main(common + ["-o", str(d / "auto.npz")]) == 0
    out = capsys.readouterr().out
    assert "pickup: threshold 0.0" in out and "automatic" in out
    how = load_bench(d / "auto.npz").meta["import"]["how"]
    assert how["pickup_threshold"] < FIXED_REL_HIGH and "one pulse in 58" in how["pickup"]
    # the former fixed threshold, given: the weak tooth is lost and the import refused
    assert main(common + ["--pickup-threshold", "0.15", "-o", str(d / "fixed.npz")]) == 2
    err = capsys.readouterr().err
    assert "noload.tsv" in err and "pickup" in err and "57 edges per revolution" in err
    assert not (d / "fixed.npz").exists()
    # a given threshold that keeps it is used as given
    assert main(common + ["--pickup-threshold", "0.04", "-o", str(d / "given.npz"), "-q"]) == 0
    how = load_bench(d / "given.npz").meta["import"]["how"]
    assert how["pickup_threshold"] == 0.04 and how["pickup"].endswith("given")
    a, b = load_bench(d / "auto.npz"), load_bench(d / "given.npz")
    assert np.array_equal(a.inductive_edge_times, b.inductive_edge_times)  # same edges
    # identify takes the option too
    ident = ["identify", str(raw), "--engine", str(eng), "--motored", "--pressure", "p_cyl",
             "-o", str(d / "e.json")]
    assert main(ident + ["--pickup-threshold", "0.15"]) == 2
    assert "57 edges per revolution" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(common + ["--pickup-threshold", "1.5", "-o", str(d / "bad.npz")])
    assert "between 0 and 1" in capsys.readouterr().err
