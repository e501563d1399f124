"""The plausibility checks scale with the engine: a 0.2 l single-cylinder gasoline engine at
3000 RPM, the test cell's 2 l four-cylinder diesel and the DC13 pass without a warning,
while values no engine has (a compression ratio of 1e6, a 10 m bore, a peak pressure above
300 bar, an IMEP of -37 bar) are still refused or warned about."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import vsensor
from vsensor.errors import DataError
from vsensor.io import plausibility
from vsensor.io.bench import FORMAT_VERSION, BenchData
from vsensor.io.engine import engine_from_dict
from vsensor.models.pressure import model_pressures
from vsensor.testcell.engines import four_cylinder

from tests.builders import bench_content

#: The book's own-recording engine (book chapter "Own recordings"): 0.196 l, spark ignition.
SMALL = {"name": "single-cylinder test engine", "n_cyl": 1, "bore": 0.068, "stroke": 0.054,
         "conrod_length": 0.085, "compression_ratio": 9.0, "total_inertia": 0.08}


def _small():
    return engine_from_dict(SMALL).spec


def _bench(spec, rpm, imep_pa, p_int=1.0e5, brake_torque=None, n_cycles=4, peak_pa=None) -> BenchData:
    """A constant-speed working point of ``spec``: optical disk, cam, the single-zone model's
    pressure of every cylinder at ``imep_pa`` (with ``peak_pa`` a narrow spike at firing TDC
    lifts the peak to it; symmetric about TDC, it leaves the IMEP nearly unchanged),
    manifold pressures, brake torque (default the indicated torque less 15 %) and
    temperatures."""
    deg_per_s = rpm * 6.0
    revs = 2 * n_cycles
    opt_deg = np.arange(0, 720 * revs + 1) * 0.5
    grid = np.arange(n_cycles * 7200) * 0.1
    cyc = np.arange(7200) * 0.1
    p, _ = model_pressures(cyc, spec, p_int, 1.05 * p_int, imep_target=imep_pa)
    if peak_pa is not None:
        for i, tdc in enumerate(spec.tdc_deg):
            own = np.mod(cyc - tdc + 360.0, 720.0) - 360.0
            p[i] = p[i] + (peak_pa - p[i].max()) * np.exp(-(own / 2.0) ** 2)
    pressure = {c: np.tile(p[c - 1], n_cycles) for c in range(1, spec.n_cyl + 1)}
    if brake_torque is None:
        brake_torque = 0.85 * imep_pa * spec.displacement / (4 * np.pi)
    meta = {"format_version": FORMAT_VERSION, "engine": spec.to_dict(), "setpoint": {"rpm": rpm, "load": 0.5},
            "n_cycles": n_cycles,
            "sensors": {"optical": {"edges_per_rev": 720}, "cam": {"pulse_deg": 700.0},
                        "pressure": {"cylinders": list(pressure), "step_deg": 0.1}}}
    return BenchData(meta=meta, optical_edge_times=opt_deg / deg_per_s, optical_first_edge_deg=0.0,
                     inductive_edge_times=np.empty(0), cam_pulse_times=(700.0 + 720.0 * np.arange(n_cycles)) / deg_per_s,
                     pressure_angle_deg=grid, pressure=pressure, intake_pressure=np.full(grid.size, p_int),
                     exhaust_pressure=np.full(grid.size, 1.05 * p_int), brake_torque=np.full(n_cycles, brake_torque),
                     oil_temp_degC=np.full(n_cycles, 90.0), coolant_temp_degC=np.full(n_cycles, 85.0))


def _check(bench):
    arrays, meta = bench_content(bench)
    return plausibility.check_bench(arrays, meta, "wp.npz")


# ----------------------------------------------------------------------------- three engines pass
@pytest.mark.parametrize("name,spec", [("small", _small()), ("four", four_cylinder().spec), ("dc13", vsensor.dc13())])
def test_every_engine_specification_passes_without_warnings(name, spec):
    assert plausibility.check_spec(spec) == []


def test_engine_type_and_scales():
    assert plausibility.engine_type(_small()) == "spark-ignition"
    assert plausibility.engine_type(vsensor.dc13()) == "compression-ignition"
    # the reference inertia: 2 V_D 1e6 Pa / (pi 10 m/s / S)^2
    dc13 = vsensor.dc13()
    assert plausibility.reference_inertia(dc13) == pytest.approx(2 * dc13.displacement * 1e6
                                                                 / (np.pi * 10 / dc13.stroke) ** 2)
    lim = plausibility.engine_limits(dc13)
    # speed by the mean piston speed: 25 m/s is 4690 RPM on the DC13's 160 mm stroke
    assert lim["rpm"][2] == pytest.approx(25.0 * 60 / (2 * 0.16))
    assert lim["bore"] == plausibility.LIMITS["bore"]


@pytest.mark.parametrize("name,spec,rpm,imep_pa,p_int", [
    ("small gasoline 0.2 l at 3000 RPM", _small(), 3000.0, 8e5, 0.9e5),
    ("small gasoline, throttled at idle", _small(), 1200.0, 2e5, 0.35e5),
    ("four-cylinder at 2000 RPM", four_cylinder().spec, 2000.0, 16e5, 2.0e5),
    ("DC13 at 1200 RPM", vsensor.dc13(), 1200.0, 14e5, 2.0e5),
    ("DC13 at 800 RPM, 10 %", vsensor.dc13(), 800.0, 3e5, 1.1e5),
])
def test_working_points_of_every_engine_pass_without_warnings(name, spec, rpm, imep_pa, p_int):
    assert _check(_bench(spec, rpm, imep_pa, p_int)) == []


def test_the_small_engine_used_to_get_heavy_duty_warnings():
    """What the heavy-duty ranges said about the book's own-recording engine: no longer."""
    assert not [w for w in plausibility.check_spec(_small()) if "heavy-duty" in w]


# ----------------------------------------------------------------------------- what no engine has
@pytest.mark.parametrize("field,change", [
    ("compression_ratio", {"compression_ratio": 1e6}), ("compression_ratio", {"compression_ratio": 1.0001}),
    ("bore", {"bore": 10.0}), ("flywheel_inertia", {"flywheel_inertia": 1e-12}),
    ("stroke", {"stroke": 1.2, "conrod_length": 2.0}),  # 9 times the bore
    ("m_piston", {"m_piston": 1e4})])
def test_impossible_engines_are_refused(field, change):
    spec = dataclasses.replace(vsensor.dc13(), **change)
    with pytest.raises(DataError, match=field):
        plausibility.check_spec(spec)


def test_a_dc13_flywheel_on_the_small_engine_is_an_error_and_unusual_parts_are_warned():
    with pytest.raises(DataError, match="flywheel_inertia"):
        plausibility.check_spec(dataclasses.replace(_small(), flywheel_inertia=500.0))
    w = plausibility.check_spec(dataclasses.replace(_small(), flywheel_inertia=2.2))  # the DC13's
    assert len(w) == 1 and "flywheel_inertia" in w[0] and "spark-ignition" in w[0]
    w = plausibility.check_spec(dataclasses.replace(vsensor.dc13(), m_piston=0.2))  # a small engine's piston
    assert len(w) == 1 and "m_piston" in w[0]


def test_peak_pressure_above_300_bar_is_warned_and_above_600_refused():
    dc13 = vsensor.dc13()
    w = _check(_bench(dc13, 1200.0, 14e5, 2e5, peak_pa=320e5))
    assert len(w) == 6 and all("swing" in x and "unusual" in x for x in w), w
    with pytest.raises(DataError, match="beyond any engine"):
        _check(_bench(dc13, 1200.0, 14e5, 2e5, peak_pa=650e5))
    # a spark-ignition engine: 250 bar is already unusual, 150 bar is not
    small = _small()
    w = _check(_bench(small, 3000.0, 8e5, 0.9e5, peak_pa=250e5))
    assert len(w) == 1 and "swing" in w[0], w
    assert _check(_bench(small, 3000.0, 8e5, 0.9e5, peak_pa=150e5)) == []


def test_an_imep_of_minus_37_bar_is_refused():
    for spec in (_small(), vsensor.dc13()):
        with pytest.raises(DataError, match="cannot be right"):
            plausibility.check_imep(-37e5, spec, "cylinder 1")
        assert plausibility.check_imep(-37e5, spec, "cylinder 1", refuse=False)
        assert plausibility.check_imep(8e5, spec, "cylinder 1") == []
    # 40 bar: beyond a gasoline engine, unusual but possible for a diesel
    with pytest.raises(DataError):
        plausibility.check_imep(50e5, _small(), "cylinder 1")
    assert plausibility.check_imep(40e5, vsensor.dc13(), "cylinder 1")
    # as a brake torque: BMEP -37 bar
    small = _small()
    with pytest.raises(DataError, match="brake_torque"):
        _check(_bench(small, 3000.0, 8e5, 0.9e5, brake_torque=-37e5 * small.displacement / (4 * np.pi)))


def test_a_speed_no_piston_makes_is_refused_and_one_beyond_25_m_s_warned():
    small = _small()  # 54 mm stroke: 25 m/s is 13 900 RPM
    b = _bench(small, 3000.0, 8e5, 0.9e5)
    arrays, meta = bench_content(b)
    meta["setpoint"]["rpm"] = 40000.0
    with pytest.raises(DataError, match="setpoint"):
        plausibility.check_bench(arrays, meta, "wp.npz")
    dc13 = vsensor.dc13()  # 160 mm stroke: 5000 RPM is 26.7 m/s
    w = _check(_bench(dc13, 5000.0, 14e5, 2e5))
    assert any("speed setpoint" in x and "unusual" in x for x in w)


def _production_wheel_only(bench, swing=0.0, ramp=0.0, gap_end_deg=84.0):
    """``bench`` with its optical disk taken off and a 60-2 wheel's edges (gap ending at
    ``gap_end_deg``) at its speed, the crank speed swinging by ``swing`` (a fraction, twice
    per revolution: a four-cylinder's firing pattern) and ramping by ``ramp`` over the record."""
    rpm = bench.meta["setpoint"]["rpm"]
    revs = 2 * bench.meta["n_cycles"]
    teeth = gap_end_deg + 6.0 * np.arange(58)
    # the record starts 20 teeth before the gap, as a record cut at a firing TDC does
    theta = np.radians((teeth[None, :] + 360.0 * np.arange(revs + 1)[:, None]).ravel()[38:38 + 58 * revs + 1])
    w = rpm * np.pi / 30.0
    t = theta / w + 0.5 * swing * np.sin(2.0 * theta) / (2.0 * w)  # dt/dtheta = (1 + swing cos 2 theta) / w
    t = t[0] + (t - t[0]) * (1.0 + ramp * (t - t[0]) / (t[-1] - t[0]))
    meta = {**bench.meta, "sensors": {k: v for k, v in bench.meta["sensors"].items() if k not in ("optical", "cam")}}
    meta["sensors"]["inductive"] = {"teeth": 60, "missing": 2, "gap_end_deg": gap_end_deg}
    return dataclasses.replace(bench, meta=meta, optical_edge_times=np.empty(0), inductive_edge_times=t,
                               cam_pulse_times=np.empty(0))


@pytest.mark.parametrize("n_cycles", [3, 4, 12])
def test_stationarity_on_the_production_wheel_counts_whole_cycles(n_cycles):
    """A stationary record on the 60-2 wheel alone passes however its tenth falls on the gap
    and on the firing pattern's speed swing (the four-cylinder rerun example's 4-cycle record
    read +4.0 %), and a 6 % speed ramp over the record is still warned about."""
    base = _bench(four_cylinder().spec, 2000.0, 16e5, 2.0e5, n_cycles=n_cycles)
    steady = _check(_production_wheel_only(base, swing=0.04))
    assert not [w for w in steady if "stationary" in w], steady
    ramped = _check(_production_wheel_only(base, swing=0.04, ramp=0.06))
    assert [w for w in ramped if "not a stationary working point" in w], ramped
