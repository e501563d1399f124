"""Fault injection over the signal chain and the estimators (issue 11, item 5).

Every sensor fault ends either in an estimate whose quality flags say what was repaired —
with its accuracy measured here against the clean chain and the truth — or in one clear
:class:`~vsensor.errors.DataError`. The faults are injected into a cached synthetic working
point (1200 RPM, 50 % load), trimmed to a few cycles so the suite stays fast."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from vsensor.errors import DataError, VsensorError
from vsensor.io.bench import _bench_arrays, load_bench, load_truth
from vsensor.io import plausibility
from vsensor.pipeline.bench import estimate_bench
from vsensor.signals.cad import chain_from_edges, crank_torque
from vsensor.signals.wheel import OPTICAL, repair_edges, wheel_from_meta
from vsensor.calibration.wheel import calibrate_inductive
from vsensor.io.engine import apply_learned_wheel

N_CYC = 8


def _trim(bench, n):
    """The first ``n`` cycles of a bench recording (all channels consistent)."""
    grid = bench.pressure_angle_deg
    keep = grid < grid[0] + 720.0 * n
    t_end = np.interp(grid[keep][-1] + 2.0, bench.optical_first_edge_deg
                      + 0.5 * np.arange(bench.optical_edge_times.size), bench.optical_edge_times)
    meta = dict(bench.meta, n_cycles=n)
    return dataclasses.replace(
        bench, meta=meta,
        optical_edge_times=bench.optical_edge_times[bench.optical_edge_times <= t_end],
        inductive_edge_times=bench.inductive_edge_times[bench.inductive_edge_times <= t_end],
        cam_pulse_times=bench.cam_pulse_times[bench.cam_pulse_times <= t_end],
        pressure_angle_deg=grid[keep], pressure={c: p[keep] for c, p in bench.pressure.items()},
        intake_pressure=bench.intake_pressure[keep], exhaust_pressure=bench.exhaust_pressure[keep],
        brake_torque=bench.brake_torque[:n], oil_temp_degC=bench.oil_temp_degC[:n],
        coolant_temp_degC=bench.coolant_temp_degC[:n])


@pytest.fixture(scope="module")
def clean():
    from vsensor.testcell.grid import bench_path

    path = bench_path(1200, 0.5)
    nominal = _trim(load_bench(path), N_CYC)
    # the production wheel as the bench taught it (its edges beside the gap are displaced on
    # the wheel): what a calibrated engine file gives every later estimate
    taught = calibrate_inductive(nominal)
    bench = apply_learned_wheel(nominal, {"teeth": 60, "missing": 2,
                                          "tooth_offsets_deg": list(taught.tooth_offsets_deg)})
    truth = load_truth(path)
    cad = crank_torque(bench)
    return bench, truth, cad


def _torque_error(cad, ref):
    """RMS difference [N m] of two chains' per-cycle torque over their common cycles,
    relative to the reference's RMS torque."""
    g1, c1, t1 = cad.per_cycle()
    g2, c2, t2 = ref.per_cycle()
    common = sorted(set(c1.tolist()) & set(c2.tolist()))
    a = t1[[list(c1).index(c) for c in common]]
    b = t2[[list(c2).index(c) for c in common]]
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def _mean_torque_error(cad, ref):
    """As :func:`_torque_error`, of the cycle-averaged torque (what the estimators use)."""
    g1, c1, t1 = cad.per_cycle()
    g2, c2, t2 = ref.per_cycle()
    common = sorted(set(c1.tolist()) & set(c2.tolist()))
    a = t1[[list(c1).index(c) for c in common]].mean(axis=0)
    b = t2[[list(c2).index(c) for c in common]].mean(axis=0)
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def _chain(bench, t, wheel=OPTICAL):
    return chain_from_edges(t, wheel, bench.spec, first_edge_deg=bench.optical_first_edge_deg,
                            reference_deg=float(bench.pressure_angle_deg[0]))


def _flags(cad):
    return {q["flag"]: q["count"] for q in cad.quality}


# ----------------------------------------------------------------------------- the edges
def test_clean_record_has_no_flags(clean):
    bench, _, cad = clean
    assert cad.quality == []
    assert crank_torque(bench, wheel="inductive").quality == []
    # with the nominal wheel the displaced edges beside the gap are said, not passed on silently
    nominal = dataclasses.replace(bench, meta=json.loads(json.dumps(bench.meta)))
    del nominal.meta["sensors"]["inductive"]["tooth_offsets_deg"]
    assert _flags(crank_torque(nominal, wheel="inductive")) == {"displaced_teeth": 3}


def test_missing_pulses_are_bridged(clean):
    bench, _, ref = clean
    t = np.delete(bench.optical_edge_times, [3001, 6000, 9007])
    cad = _chain(bench, t)
    assert _flags(cad) == {"missing_pulse": 3}
    assert _torque_error(cad, ref) < 0.01


def test_dropout_of_several_teeth_is_bridged(clean):
    bench, _, ref = clean
    t = np.delete(bench.optical_edge_times, np.arange(6000, 6005))
    cad = _chain(bench, t)
    assert _flags(cad) == {"dropout": 1}
    assert _torque_error(cad, ref) < 0.02


def test_too_long_dropout_is_refused(clean):
    bench, _, _ = clean
    t = np.delete(bench.optical_edge_times, np.arange(6000, 6040))
    with pytest.raises(DataError, match="dropout of 40 consecutive edges"):
        _chain(bench, t)


def test_spurious_extra_pulses_are_dropped(clean):
    bench, _, ref = clean
    t0 = bench.optical_edge_times
    extra = [0.5 * (t0[i] + t0[i + 1]) + 0.1 * (t0[i + 1] - t0[i]) for i in (2000, 5001, 8002)]
    t = np.sort(np.concatenate([t0, extra]))
    cad = _chain(bench, t)
    assert _flags(cad) == {"extra_pulse": 3}
    assert _torque_error(cad, ref) < 1e-6


def test_counter_wrap_around_is_unwrapped(clean, tmp_path):
    bench, _, ref = clean
    t = bench.optical_edge_times.copy()
    period = 2.0 ** 23 / 20e6  # a 23-bit counter at 20 MHz wraps every 0.42 s
    t = np.mod(t, period)
    cad = _chain(bench, t)
    assert "counter_wrap" in _flags(cad)
    assert _torque_error(cad, ref) < 0.01
    # in a file, wrapped stamps stay one clear error of the loader (it refuses non-monotonic stamps)
    from vsensor.io.bench import save_bench

    with pytest.raises(DataError, match="optical_edge_times.*not monotonic"):
        save_bench(dataclasses.replace(bench, optical_edge_times=t), tmp_path / "wrap")


def test_jitter_burst_is_re_timed(clean):
    bench, _, ref = clean
    rng = np.random.default_rng(1)
    t = bench.optical_edge_times.copy()
    dt = np.median(np.diff(t))
    burst = np.arange(8000, 8040, 3)
    t[burst] += rng.choice([-1, 1], burst.size) * dt * rng.uniform(0.35, 0.45, burst.size)
    unrepaired = _torque_error(_chain_raw(bench, t), ref)
    cad = _chain(bench, t)
    assert _flags(cad) == {"jitter_burst": burst.size}
    err = _torque_error(cad, ref)
    assert err < 0.01 and err < 0.2 * unrepaired


def _chain_raw(bench, t):
    """The chain without repairs (what the thesis's chain would give)."""
    from unittest import mock

    import vsensor.signals.wheel as wheel_mod

    real = wheel_mod.repair_edges
    with mock.patch.object(wheel_mod, "repair_edges",
                           lambda tt, w, file="bench", channel=None: (np.asarray(tt, float), None, [])):
        out = _chain(bench, t)
    assert wheel_mod.repair_edges is real
    return out


# ----------------------------------------------------------------------------- the inductive 60-2 wheel
def _ind_wheel(bench):
    return wheel_from_meta("inductive", bench.meta)  # the 60-2 wheel with its taught teeth


def _ind_chain(bench, t):
    return chain_from_edges(t, _ind_wheel(bench), bench.spec, cam_pulse_times=bench.cam_pulse_times,
                            cam_pulse_deg=bench.meta["sensors"]["cam"]["pulse_deg"],
                            reference_deg=float(bench.pressure_angle_deg[0]))


def _gaps(t):
    dt = np.diff(t)
    return np.flatnonzero(dt > 2.0 * np.median(dt))


@pytest.fixture(scope="module")
def ind_ref(clean):
    bench = clean[0]
    cad = _ind_chain(bench, bench.inductive_edge_times)
    assert cad.quality == []
    return cad


def test_inductive_missing_pulses_are_bridged(clean, ind_ref):
    bench = clean[0]
    t0 = bench.inductive_edge_times
    g = _gaps(t0)
    # one in the middle of a revolution, the teeth right after and right before a gap
    t = np.delete(t0, [200, g[2] + 1, g[5]])
    cad = _ind_chain(bench, t)
    assert _flags(cad) == {"missing_pulse": 3}
    # measured: 0.009 for the tooth mid-revolution alone, 0.074 for all three: a lost tooth's
    # pitch error (~0.1 deg, ~13 us at 1200 RPM) is not recoverable, and next to the gap the
    # interpolation spans 24 deg; in the cycle average (what the estimators use) 0.030, and
    # 0.041 on test cell 2.1, whose edges beside the gap are displaced on the wheel
    assert _torque_error(cad, ind_ref) < 0.1
    assert _mean_torque_error(cad, ind_ref) < 0.05
    assert _torque_error(_ind_chain(bench, np.delete(t0, [200])), ind_ref) < 0.015


def test_inductive_spurious_extra_pulses_are_dropped(clean, ind_ref):
    bench = clean[0]
    t0 = bench.inductive_edge_times
    dt = np.diff(t0)
    g = _gaps(t0)
    extra = [t0[300] + 0.5 * dt[300], t0[g[3]] + 0.4 * dt[g[3]],  # between two teeth; inside the gap
             t0[700] + 0.03 * dt[700], t0[900] + 0.97 * dt[900]]  # right after / before a real edge
    cad = _ind_chain(bench, np.sort(np.concatenate([t0, extra])))
    assert _flags(cad) == {"extra_pulse": 4}
    assert _torque_error(cad, ind_ref) < 1e-9


def test_inductive_dropout_of_several_teeth_is_bridged(clean, ind_ref):
    bench = clean[0]
    t0 = bench.inductive_edge_times
    g = _gaps(t0)
    t = np.delete(t0, np.r_[600:605, g[4] - 1:g[4] + 3])  # five teeth; four around a gap
    cad = _ind_chain(bench, t)
    assert _flags(cad) == {"dropout": 2}
    assert _torque_error(cad, ind_ref) < 0.12  # measured 0.100 (cycle average 0.041)
    assert _mean_torque_error(cad, ind_ref) < 0.05


def test_inductive_too_long_dropout_and_a_broken_pattern_are_one_clear_error(clean):
    bench = clean[0]
    t0 = bench.inductive_edge_times
    with pytest.raises(DataError, match="dropout of 30 consecutive edges"):
        _ind_chain(bench, np.delete(t0, np.arange(600, 630)))
    g = _gaps(t0)
    # an edge where the wheel has its missing teeth (another wheel than the metadata says)
    with pytest.raises(DataError, match="missing tooth"):
        _ind_chain(bench, np.sort(np.r_[t0, t0[g[3]] + np.diff(t0)[g[3]] / 3.0]))


def test_inductive_faults_in_a_whole_estimate(clean):
    bench, truth, _ = clean
    t0 = bench.inductive_edge_times
    g = _gaps(t0)
    dt = np.diff(t0)
    t = np.sort(np.r_[np.delete(t0, np.r_[250, g[3] + 1, 600:604]), t0[900] + 0.5 * dt[900]])
    b2 = dataclasses.replace(bench, inductive_edge_times=t)
    cad = crank_torque(b2, wheel="inductive")
    assert _flags(cad) == {"missing_pulse": 2, "dropout": 1, "extra_pulse": 1}
    _, err_clean = _estimate(bench, truth, wheel="inductive")
    res, err = _estimate(b2, truth, wheel="inductive", cad=cad)
    assert {q["flag"]: q["count"] for q in res.quality} == _flags(cad)  # recorded in the estimate
    assert err < err_clean + 0.01, (err, err_clean)  # net IMEP against the truth
    # the inductive wheel alone (no optical disk): the chain phases it and repairs it the same way
    b3 = dataclasses.replace(b2, optical_edge_times=np.array([]))
    cad3 = crank_torque(b3)
    assert cad3.wheel == "inductive" and _flags(cad3) == _flags(cad)


def test_inductive_gap_not_where_the_metadata_says_is_one_clear_error(clean):
    """The wheel alone: the gap's position is checked against the cam pulses."""
    bench, _, _ = clean
    meta = dict(bench.meta, sensors=dict(bench.meta["sensors"]))
    meta["sensors"]["inductive"] = dict(meta["sensors"]["inductive"], gap_end_deg=
                                        (meta["sensors"]["inductive"]["gap_end_deg"] - 12.0) % 360)
    arrays = {k: np.asarray(v, float) for k, v in _bench_arrays(bench).items()}
    arrays["optical_edge_times"] = np.array([])
    assert not plausibility.check_bench(arrays, bench.meta, "wp.npz")  # the true gap passes
    with pytest.raises(DataError, match="gap_end_deg.*\\+2 teeth"):
        plausibility.check_bench(arrays, meta, "wp.npz")


def test_nan_and_hopeless_edges_are_clear_errors():
    with pytest.raises(DataError, match="NaN"):
        repair_edges([0.0, np.nan, 1.0, 2.0], OPTICAL)
    with pytest.raises(DataError):
        repair_edges([3.0, 2.0, 1.0, 0.5, 0.1], OPTICAL)


# ----------------------------------------------------------------------------- whole file
def _estimate(bench, truth, **kw):
    res = estimate_bench(bench, cylinders=[6], **kw)
    from vsensor.analysis import imep
    from vsensor.conventions import cycle_average

    p_true, _ = cycle_average(truth.pressures[5], truth.pressure_angle_deg, res.grid_deg)
    spec = bench.spec
    tdc = spec.tdc_deg[5]
    i_true = imep(p_true, res.grid_deg, spec, tdc_deg=tdc)
    return res, abs(res.summary[6]["imep_pa"] - i_true) / abs(i_true)


def test_gap_not_where_the_metadata_says_is_one_clear_error(clean):
    bench, _, _ = clean
    meta = dict(bench.meta, sensors=dict(bench.meta["sensors"]))
    meta["sensors"]["inductive"] = dict(meta["sensors"]["inductive"], gap_end_deg=
                                        (meta["sensors"]["inductive"]["gap_end_deg"] + 30.0) % 360)
    arrays = {k: np.asarray(v, float) for k, v in _bench_arrays(bench).items()}
    with pytest.raises(DataError, match="gap_end_deg"):
        plausibility.check_bench(arrays, meta, "wp.npz")


def test_speed_ramp_is_flagged_and_still_estimated(clean):
    bench, truth, ref = clean
    t = bench.optical_edge_times
    t0, span = t[0], t[-1] - t[0]

    def ramp(x):  # a 6 % speed ramp over the record: time runs slower and slower
        return t0 + (x - t0) * (1.0 + 0.06 * (x - t0) / span)

    b2 = dataclasses.replace(bench, optical_edge_times=ramp(t),
                             inductive_edge_times=ramp(bench.inductive_edge_times),
                             cam_pulse_times=ramp(bench.cam_pulse_times))
    arrays = {k: np.asarray(v, float) for k, v in _bench_arrays(b2).items()}
    warnings = plausibility.check_bench(arrays, b2.meta, "wp.npz")
    assert any("not a stationary" in w for w in warnings)
    cad = crank_torque(b2)
    assert "speed_ramp" in _flags(cad)
    res, err = _estimate(b2, truth, cad=cad)
    assert np.isfinite(res.summary[6]["imep_pa"]) and err < 0.5


def test_missing_pulses_in_a_whole_estimate(clean):
    bench, truth, _ = clean
    b2 = dataclasses.replace(bench, optical_edge_times=np.delete(bench.optical_edge_times,
                                                                 [4000, 4001, 9000]))
    cad = crank_torque(b2)
    assert _flags(cad) == {"missing_pulse": 1, "dropout": 1}
    _, err_clean = _estimate(bench, truth)
    res, err = _estimate(b2, truth, cad=cad)
    assert {q["flag"]: q["count"] for q in res.quality} == _flags(cad)
    assert err < err_clean + 0.02


def test_pressure_offset_drift_is_a_warning_and_estimated(clean):
    bench, truth, _ = clean
    p6 = bench.pressure[6] + np.linspace(0.0, 1.5e5, bench.pressure[6].size)  # 1.5 bar drift
    b2 = dataclasses.replace(bench, pressure={**bench.pressure, 6: p6})
    arrays = {k: np.asarray(v, float) for k, v in _bench_arrays(b2).items()}
    warnings = plausibility.check_bench(arrays, b2.meta, "wp.npz")
    assert any("pressure_cyl6" in w and "drifts" in w for w in warnings)
    _, err_clean = _estimate(bench, truth)
    _, err = _estimate(b2, truth)
    assert err < err_clean + 0.05


@pytest.mark.parametrize("value", [0.0, 1e5])
def test_dead_transducer_is_one_clear_error(clean, value):
    bench, _, _ = clean
    b2 = dataclasses.replace(bench, pressure={**bench.pressure, 6: np.full_like(bench.pressure[6], value)})
    arrays = {k: np.asarray(v, float) for k, v in _bench_arrays(b2).items()}
    with pytest.raises(DataError, match="pressure_cyl6.*dead transducer"):
        plausibility.check_bench(arrays, b2.meta, "wp.npz")


def test_too_short_record_is_one_clear_error(clean):
    bench, _, _ = clean
    short = _trim(bench, 1)
    with pytest.raises(DataError, match="n_cycles"):
        plausibility.require_processable(short)
    with pytest.raises(VsensorError):
        crank_torque(short)
