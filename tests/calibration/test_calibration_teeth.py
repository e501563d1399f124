"""Self-calibration of a crank wheel's teeth from its own edge times
(:mod:`vsensor.calibration.teeth`): recovery of a known tooth pattern on analytic edge
records, the orders it must refuse, invariances, and agreement with the optical-disk
teach-in on the synthetic test cell."""

from __future__ import annotations

import numpy as np
import pytest

from vsensor.calibration.teeth import _order_basis, balanced_orders, learn_tooth_offsets
from vsensor.errors import DataError
from vsensor.signals.wheel import INDUCTIVE

TDC6 = (0.0, 480.0, 240.0, 600.0, 120.0, 360.0)  # inline six, firing order 1-5-3-6-2-4
WHEEL = INDUCTIVE.with_gap_end(84.0)


def true_offsets(seed: int = 3) -> np.ndarray:
    """A wheel's tooth errors [deg]: white pitch errors, a run-out, and the edges beside
    the gap displaced by a large fraction of a pitch."""
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 0.05, 60)
    e += 0.04 * np.sin(2 * np.pi * np.arange(60) / 60 + 0.7)  # run-out (order 1)
    e[0] += 0.4 * 6.0  # first edge after the gap: 0.4 pitch late
    e[57] -= 0.25 * 6.0  # last edge before it: 0.25 pitch early
    e[58:] = 0.0
    return e - e[:58].mean()


def edge_record(offs_deg, rpm: float, cycles: int, seed: int, imbalance: float = 0.0,
                jitter_s: float = 1e-6) -> np.ndarray:
    """Edge times [s] of a shaft turning at ``rpm`` with firing-order harmonics (orders 3, 6,
    9 and a little at half orders and, with ``imbalance``, at every order) read by a wheel
    with tooth errors ``offs_deg``."""
    rng = np.random.default_rng(seed)
    w = rpm * np.pi / 30
    k = np.arange(cycles * 120)
    slot = k % 60
    keep = slot < 58
    nom = np.radians(84.0 + 6.0 * k[keep])
    slot = slot[keep]
    true = nom + np.radians(offs_deg[slot])
    # time of angle: uniform rotation plus the engine's own fluctuation [s]
    amp = 2e-4 * (800.0 / rpm) ** 2
    tau = true / w
    for o, a, ph in ((3, 1.0, 0.3), (6, 0.3, 1.1), (9, 0.08, 2.0), (1.5, 0.05, 0.4), (4.5, 0.02, 1.7)):
        tau = tau + amp * a * np.sin(o * true + ph)
    if imbalance:
        for o in np.arange(0.5, 12.0, 0.5):
            tau = tau + amp * imbalance * np.sin(o * true + 0.37 * o * o) / o ** 2
    tau = tau + 0.02 * (true / true[-1]) ** 2  # a slow speed drift over the record
    return tau + rng.normal(0.0, jitter_s, tau.size)


def test_balanced_orders_of_an_inline_six_and_a_single_cylinder():
    assert balanced_orders(TDC6, 20) == (3, 6, 9, 12, 15, 18)
    assert balanced_orders((0.0,), 5) == (1, 2, 3, 4, 5)
    assert balanced_orders((0.0, 180.0, 540.0, 360.0), 8) == (2, 4, 6, 8)  # inline four


def test_known_tooth_pattern_is_recovered_from_edges_alone():
    offs = true_offsets()
    recs = [edge_record(offs, rpm, 40, seed) for rpm, seed in ((900, 1), (1300, 2), (1800, 3))]
    cal = learn_tooth_offsets(recs, WHEEL, TDC6)
    # the truth with what cannot be identified removed: mean and the balanced orders 3..12
    a = 2 * np.pi * np.arange(58) / 60
    cols = [np.ones(58)] + [f(o * a) for o in (3, 6, 9, 12) for f in (np.cos, np.sin)]
    q, _ = np.linalg.qr(np.column_stack(cols))
    ident = offs[:58] - q @ (q.T @ offs[:58])
    err = cal.offsets_deg[:58] - ident
    assert set(cal.unidentified_orders) >= {0, 3, 6, 9, 12}
    assert np.sqrt(np.mean(err ** 2)) < 0.05 * np.sqrt(np.mean(ident ** 2))
    # the displaced gap edges are learned, not just the small pitch errors
    assert abs(cal.offsets_deg[0] - ident[0]) < 0.05 * abs(ident[0])
    # the 1-sigma is honest: the errors lie within 4 sigma
    assert np.all(np.abs(err) < 4 * cal.sigma_deg[:58] + 1e-4)
    assert cal.wheel.tooth_offsets_deg is not None and cal.quality == []


def test_imbalance_is_refused_rather_than_taken_for_teeth():
    """A strong cylinder imbalance puts engine motion at every order; with one record the
    orders it swamps are reported as not identified and flagged, not learned as teeth."""
    offs = true_offsets()
    clean = learn_tooth_offsets([edge_record(offs, 1200, 40, 5)], WHEEL, TDC6)
    dirty = learn_tooth_offsets([edge_record(offs, 1200, 40, 5, imbalance=2.0)], WHEEL, TDC6)
    assert len(dirty.unidentified_orders) > len(clean.unidentified_orders)
    assert any(q["flag"] == "single_record" for q in dirty.quality)
    # at the orders it does claim, it is right within its own stated uncertainty
    q, orders = _order_basis(60, np.arange(58), {3, 6, 9, 12})
    keep = ~np.isin(orders, dirty.unidentified_orders)
    ident = q @ ((q.T @ offs[:58]) * keep)
    err = np.sqrt(np.mean((dirty.offsets_deg[:58] - ident) ** 2))
    assert err < 0.35 * np.sqrt(np.mean(ident ** 2))
    assert err < 2.0 * np.median(dirty.sigma_deg[:58])


def test_time_origin_does_not_matter():
    offs = true_offsets()
    rec = edge_record(offs, 1500, 30, 7)
    a = learn_tooth_offsets([rec], WHEEL, TDC6).offsets_deg
    b = learn_tooth_offsets([rec + 123.456], WHEEL, TDC6).offsets_deg
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_too_short_a_record_is_refused():
    rec = edge_record(true_offsets(), 1500, 30, 7)[:200]
    with pytest.raises(DataError, match="four revolutions"):
        learn_tooth_offsets([rec], WHEEL, TDC6)


def test_test_cell_wheel_learned_without_the_optical_disk_agrees_with_its_teach_in():
    """On the synthetic test cell the 60-2 wheel learned from four fired working points,
    crank only, matches the optical-disk teach-in (an independent reference encoder) at
    the orders it identifies, and removes most of the wheel's error."""
    from vsensor.calibration.teeth import learn_wheel_from_benches
    from vsensor.calibration.wheel import calibrate_inductive
    from vsensor.io.bench import load_bench
    from vsensor.testcell.grid import bench_path

    benches = [load_bench(bench_path(r, l)) for r, l in ((800, 1.0), (1200, 0.5), (1600, 0.25), (1900, 0.75))]
    cal = learn_wheel_from_benches(benches)
    ref = np.asarray(calibrate_inductive(benches[1]).tooth_offsets_deg)[:58]
    before = np.sqrt(np.mean(ref ** 2))
    after = np.sqrt(np.mean((ref - cal.offsets_deg[:58]) ** 2))
    assert after < 0.5 * before


def test_learned_offsets_travel_in_the_bench_metadata():
    """What is learned is applied wherever the wheel is built from a bench's metadata, and a
    malformed entry is refused with the channel named."""
    from vsensor.signals.wheel import edge_angles_from_times, wheel_from_meta

    cal = learn_tooth_offsets([edge_record(true_offsets(), 1300, 30, 9)], WHEEL, TDC6)
    meta = {"path": "wp.npz", "sensors": {"inductive": {"gap_end_deg": 84.0,
                                                        "tooth_offsets_deg": list(cal.offsets_deg)}}}
    w = wheel_from_meta("inductive", meta)
    np.testing.assert_allclose(w.tooth_offsets_deg, cal.offsets_deg)
    rec = edge_record(true_offsets(), 1300, 30, 10)
    from vsensor.signals.wheel import repair_edges

    t, steps, quality = repair_edges(rec, WHEEL)
    assert [q["flag"] for q in quality] == ["displaced_teeth"]
    a0 = edge_angles_from_times(t, WHEEL, steps=steps)
    a1 = edge_angles_from_times(t, w, steps=steps)
    np.testing.assert_allclose(np.degrees(a1 - a0), cal.offsets_deg[WHEEL.slots(a0)], atol=1e-9)
    meta["sensors"]["inductive"]["tooth_offsets_deg"] = [0.0] * 59
    with pytest.raises(DataError, match="tooth_offsets_deg.*60 values"):
        wheel_from_meta("inductive", meta)
    meta["sensors"]["inductive"]["tooth_offsets_deg"] = [9.0] * 60
    with pytest.raises(DataError, match="three quarters of a pitch"):
        wheel_from_meta("inductive", meta)


def test_the_amplitude_left_at_unidentified_orders_is_that_of_the_identified_ones():
    """White pitch errors of rms σ on the 58 teeth have a sinusoid of expected amplitude
    2σ/√58 at every crank order; judged from the orders that were identified, that is the
    amplitude expected at the ones that were not. A wheel with every order identified has
    none left."""
    from vsensor.calibration.teeth import ToothCalibration, unidentified_order_amplitude

    sigma, amps = 0.05, []
    for seed in range(40):
        e = np.zeros(60)
        e[:58] = np.random.default_rng(seed).normal(0.0, sigma, 58)
        cal = ToothCalibration(WHEEL.with_offsets(e), e, np.zeros(60), (0, 3, 6, 9, 12))
        amps.append(unidentified_order_amplitude(cal))
    assert np.sqrt(np.mean(np.square(amps))) == pytest.approx(2 * sigma / np.sqrt(58), rel=0.1)
    assert unidentified_order_amplitude(ToothCalibration(WHEEL.with_offsets(e), e, np.zeros(60), (0,))) == 0.0
