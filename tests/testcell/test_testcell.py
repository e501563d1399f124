"""Physics and behaviour of the synthetic test cell (vsensor.testcell: driveline, sensors, grid).

Short runs (8 cycles, a few working points) keep the file fast; each test asserts something
that a broken simulation would violate.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vsensor.io.bench import (
    load_bench,
    load_truth,
    save_working_point,
    validate_bench,
    validate_truth,
)
from vsensor.errors import DataError, VsensorError
from vsensor.models.kinematics import cylinder_volume
from vsensor.spec import dc13
from vsensor.testcell import GRID, GRID_LOAD, GRID_RPM, simulate_working_point
from vsensor.testcell.driveline import Driveline
from vsensor.testcell.truth import TestCellParameters, true_engine

N_CYC = 8
_CACHE: dict = {}


def wp(rpm, load, n_cycles=N_CYC, seed=3):
    """Simulated (bench, truth) of a working point, computed once per test session."""
    key = (rpm, load, n_cycles, seed)
    if key not in _CACHE:
        _CACHE[key] = simulate_working_point(rpm, load, n_cycles=n_cycles, seed=seed)
    return _CACHE[key]


# ----------------------------------------------------------------------------- grid
def test_grid_covers_the_thesis_working_points():
    assert len(GRID) == 36 and len(set(GRID)) == 36
    for rpm in (800, 1000, 1200, 1600, 1900):
        assert rpm in GRID_RPM
    for load in (0.5, 1.0):
        assert load in GRID_LOAD
    assert set(GRID) == {(r, l) for r in GRID_RPM for l in GRID_LOAD}


# ----------------------------------------------------------------------------- true engine
def test_true_engine_deviates_from_nominal_deterministically():
    """The as-built masses deviate by a few per cent; the data-sheet-format projection of
    the true shaft (tests/test_testcell_structure.py for the structure itself) differs
    from the data sheet section by section, and its friction fit is not the data sheet's."""
    nom = dc13()
    a, b = true_engine(nom), true_engine(nom)
    assert a == b  # no random draw
    assert a.bore == nom.bore and a.tdc_deg == nom.tdc_deg
    ratio = np.asarray(a.node_inertias) / np.asarray(nom.node_inertias)
    assert np.all(ratio > 1.0) and np.all(ratio < 1.07)
    ks = np.asarray(a.stiffness) / np.asarray(nom.stiffness)
    assert np.all(ks[1:] > 0.95) and np.all(ks[1:] < 1.25) and np.ptp(ks[1:]) > 0.05
    assert a.friction.crank != nom.friction.crank and a.friction.piston != nom.friction.piston


def test_linear_chain_modes():
    """Coupling mode among the low half orders; first engine mode near the thesis's ~200 Hz."""
    cell = TestCellParameters()
    d = Driveline(true_engine(dc13()), cell)
    f = d.modes_hz()
    assert 8.0 < f[0] < 15.0  # coupling + dyno mode
    assert 150.0 < d.engine_modes_hz()[1] < 250.0
    assert np.all(d.lam.real < 0)  # the PI-controlled chain is stable


# ----------------------------------------------------------------------------- physics
def test_energy_balance_over_cycles():
    """Σ indicated work (∮p dV of the true pressures) = brake + friction + auxiliary work."""
    bench, truth = wp(1200, 0.75)
    spec = true_engine(dc13())
    phi = np.deg2rad(truth.pressure_angle_deg)
    w_ind = 0.0
    for c in range(spec.n_cyl):
        v = cylinder_volume(phi - spec.tdc_rad[c], spec)
        p = truth.pressures[c].astype(float)
        w_ind += np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(v))
    e = truth.meta["energy_J"]
    w_brake = np.sum(bench.brake_torque) * 4 * math.pi  # measured by the dyno
    w_out = w_brake + e["friction"] + e["auxiliary"]
    assert w_out == pytest.approx(w_ind, rel=0.03)
    # inside the simulation the balance closes to rounding (damping and stored energy included)
    closed = e["brake"] + e["friction"] + e["auxiliary"] + e["relative_damping"] + e["kinetic"] + e["potential"]
    assert closed == pytest.approx(e["gas"], rel=1e-4)
    assert e["gas"] == pytest.approx(w_ind, rel=0.01)


@pytest.mark.parametrize("rpm,load", [(800, 1.0), (1900, 0.25)])
def test_mean_speed_holds_the_setpoint(rpm, load):
    bench, _ = wp(rpm, load)
    t = bench.optical_edge_times
    mean_rpm = (t.size - 1) * 0.5 / 360.0 / (t[-1] - t[0]) * 60.0
    assert abs(mean_rpm / rpm - 1.0) < 0.01


def test_brake_torque_rises_with_load_and_hits_the_setpoint():
    from vsensor.testcell.combustion import full_load_torque

    lo, _ = wp(1200, 0.25)
    hi, _ = wp(1200, 0.75)
    assert hi.brake_torque.mean() > lo.brake_torque.mean() + 500.0
    for b, load in ((lo, 0.25), (hi, 0.75)):
        assert b.brake_torque.mean() == pytest.approx(load * full_load_torque(1200), rel=0.05)


def _node(truth, name):
    """Index of a named node of the truth file (the true shaft has more nodes than the model)."""
    return list(truth.meta["node_names"]).index(name)


def _flywheel_order_spectrum(truth):
    fly = _node(truth, "flywheel")
    th = truth.node_angle[fly].astype(float)
    w = truth.node_speed[fly].astype(float)
    step = np.pi / 360.0
    grid = np.arange(np.ceil(th[0] / step), np.floor(th[-1] / step)) * step
    n = (grid.size // 1440) * 1440  # whole revolutions
    ws = np.interp(grid[:n], th, w)
    spec = np.abs(np.fft.rfft(ws - ws.mean())) / n
    orders = np.arange(spec.size) / (n / 720.0)
    return orders, spec


def test_flywheel_spectrum_third_order_and_first_mode_resonance():
    """3rd order dominates the flywheel speed; the speed/gas-torque ratio of the firing
    harmonics peaks at the order nearest the first torsional mode (rigid body: flat)."""
    rpm = 1200
    _, truth = wp(rpm, 0.5)
    orders, W = _flywheel_order_spectrum(truth)
    assert orders[np.argmax(W)] == pytest.approx(3.0, abs=0.01)
    T = truth.gas_torque.sum(axis=0).astype(float)
    G = np.abs(np.fft.rfft(T - T.mean())) / T.size
    ord_t = np.arange(G.size) / (T.size / 3600.0)
    ks = np.arange(3, 31, 3)
    ratio = np.array([W[np.argmin(np.abs(orders - k))] * k / G[np.argmin(np.abs(ord_t - k))] for k in ks])
    f1 = truth.meta["driveline"]["engine_modes_hz"][1]
    k_mode = f1 / (rpm / 60.0)
    k_peak = ks[np.argmax(ratio)]
    assert abs(k_peak - k_mode) <= 3.0
    assert ratio.max() > 2.0 * ratio[0]


def test_throws_twist_against_the_flywheel():
    """The nonlinear chain really twists: front throws lead the flywheel under load."""
    _, truth = wp(800, 1.0)
    twist = truth.node_angle[_node(truth, "pin1")] - truth.node_angle[_node(truth, "flywheel")]
    assert np.mean(twist) > 0.0  # torque flows from the throws to the flywheel
    assert np.ptp(np.rad2deg(twist)) > 0.05


# ----------------------------------------------------------------------------- sensors
def test_edges_strictly_increasing_and_quantised():
    bench, _ = wp(1900, 0.25)
    s = bench.meta["sensors"]
    for key, clock in (("optical_edge_times", s["optical"]["clock_hz"]),
                       ("inductive_edge_times", s["inductive"]["clock_hz"]),
                       ("cam_pulse_times", s["cam"]["clock_hz"])):
        t = getattr(bench, key)
        assert t.dtype == np.float64
        assert np.all(np.diff(t) > 0), key
        ticks = t * clock
        assert np.max(np.abs(ticks - np.round(ticks))) < 1e-6, key
    assert bench.optical_edge_times.size == 2 * 720 * N_CYC
    assert bench.cam_pulse_times.size == N_CYC


def test_inductive_wheel_gap():
    bench, _ = wp(1900, 0.25)
    info = bench.meta["sensors"]["inductive"]
    t = bench.inductive_edge_times
    assert t.size == (info["teeth"] - info["missing"]) * 2 * N_CYC
    dt = np.diff(t)
    big = np.nonzero(dt > 2.0 * np.median(dt))[0]
    assert big.size == 2 * N_CYC - 1 or big.size == 2 * N_CYC  # one gap per revolution
    # the edges beside the gap are displaced on the wheel (test cell 2.1): the gap is
    # missing + 1 pitches plus both displacements
    before, after = TestCellParameters().inductive_gap_edge_shift_pitch
    assert np.median(dt[big] / np.median(dt)) == pytest.approx(info["missing"] + 1 - before + after, rel=0.03)
    # the edge after the first gap sits at gap_end_deg plus its displacement: compare with
    # the optical encoder
    opt = bench.optical_edge_times
    ang = np.interp(t[big[0] + 1], opt, np.arange(opt.size) * 0.5)
    pitch = 360.0 / info["teeth"]
    assert ang % 360.0 == pytest.approx(info["gap_end_deg"] + after * pitch, abs=0.3)


def test_pressure_transducers_have_offset_and_noise():
    bench, truth = wp(1200, 0.5)
    assert sorted(bench.pressure) == [1, 6]
    for cyl in (1, 6):
        meas = bench.pressure[cyl].astype(float)
        true = truth.pressures[cyl - 1].astype(float)
        off = truth.meta["transducers"][str(cyl)]["offset_Pa"]
        assert -0.3e5 <= off <= 0.5e5
        # low pressure (gas exchange): difference is the offset, within noise
        low = true < 3e5
        assert np.median(meas[low] - true[low]) == pytest.approx(off, abs=0.03e5)
        assert 0.05e5 < np.std(np.diff(meas[low] - true[low])) / math.sqrt(2) < 0.3e5
    assert np.max(truth.pressures) > 80e5  # firing


def test_truth_stays_out_of_the_bench():
    bench, truth = wp(1200, 0.5)
    assert bench.meta["engine"] == dc13().without_load().to_dict()  # nominal engine, not true; no load side
    text = json.dumps(bench.meta)
    assert "true_engine" not in text
    true_fly = truth.meta["true_engine"]["flywheel_inertia"]
    assert true_fly != dc13().flywheel_inertia and repr(true_fly) not in text
    assert "variations" not in bench.meta and "transducers" not in bench.meta
    assert not np.allclose(bench.pressure[1], truth.pressures[0])
    validate_bench(bench)
    validate_truth(truth)


def test_same_seed_same_file_other_seed_differs(tmp_path):
    a = simulate_working_point(1000, 0.5, n_cycles=2, seed=11)
    b = simulate_working_point(1000, 0.5, n_cycles=2, seed=11)
    c = simulate_working_point(1000, 0.5, n_cycles=2, seed=12)
    pa, _ = save_working_point(*a, tmp_path / "a")
    pb, _ = save_working_point(*b, tmp_path / "b")
    ba, bb = load_bench(pa), load_bench(pb)
    assert ba.meta == bb.meta
    for key in ("optical_edge_times", "inductive_edge_times", "cam_pulse_times", "intake_pressure",
                "brake_torque", "oil_temp_degC"):
        assert np.array_equal(getattr(ba, key), getattr(bb, key)), key
    assert np.array_equal(ba.pressure[6], bb.pressure[6])
    ta, tb = load_truth(pa), load_truth(pb)
    assert np.array_equal(ta.pressures, tb.pressures) and np.array_equal(ta.node_angle, tb.node_angle)
    assert not np.array_equal(a[0].pressure[1], c[0].pressure[1])


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(VsensorError, match="rpm"):
        simulate_working_point(100, 0.5, n_cycles=1)
    with pytest.raises(VsensorError, match="load"):
        simulate_working_point(1200, 1.5, n_cycles=1)
    with pytest.raises(VsensorError, match="n_cycles"):
        simulate_working_point(1200, 0.5, n_cycles=0)


# ----------------------------------------------------------------------------- cache / grid
def test_cache_and_bench_path(tmp_path, monkeypatch):
    import vsensor.testcell.grid as grid

    monkeypatch.setenv("VSENSOR_CACHE", str(tmp_path / "cache"))
    assert grid.cache_dir() == tmp_path / "cache"
    k = grid.cache_key(1200, 0.5, 2, 0)
    assert k == grid.cache_key(1200, 0.5, 2, 0)
    assert len({k, grid.cache_key(1200, 0.5, 3, 0), grid.cache_key(1200, 0.5, 2, 1),
                grid.cache_key(1200, 0.25, 2, 0), grid.cache_key(1000, 0.5, 2, 0),
                grid.cache_key(1200, 0.5, 2, 0, dc13().replace(flywheel_inertia=2.0))}) == 6
    assert grid.working_point_seed(0, 1200, 0.5) != grid.working_point_seed(0, 1200, 0.25)
    p = grid.cached_working_point(1200, 0.5, n_cycles=2)
    assert p.exists() and p.parent == tmp_path / "cache"
    mtime = p.stat().st_mtime_ns
    assert grid.bench_path(1200, 0.5, n_cycles=2) == p and p.stat().st_mtime_ns == mtime
    assert load_bench(p).n_cycles == 2
    with pytest.raises(DataError, match="1200 RPM"):
        grid.bench_path(1200, 0.5, data_dir=tmp_path / "nowhere")


def test_simulate_grid_writes_named_files_and_never_overwrites(tmp_path):
    import vsensor.testcell.grid as grid

    pts = [(800, 0.5), (1900, 1.0)]
    paths = grid.simulate_grid(tmp_path, n_cycles=1, points=pts, workers=2, progress=False)
    assert [p.name for p in paths] == ["wp_0800rpm_050pct.npz", "wp_1900rpm_100pct.npz"]
    assert all(p.exists() and p.with_name(p.name.replace(".npz", ".truth.npz")).exists() for p in paths)
    before = [p.stat().st_mtime_ns for p in paths]
    again = grid.simulate_grid(tmp_path, n_cycles=1, points=pts, workers=2, progress=False)
    assert again == paths and [p.stat().st_mtime_ns for p in paths] == before
    b = load_bench(paths[1])
    assert b.rpm == 1900 and b.load == 1.0
    assert b.meta["seed"] == grid.working_point_seed(0, 1900, 1.0)
    assert grid.bench_path(800, 0.5, data_dir=tmp_path) == paths[0]
