"""Running one working point of the synthetic test cell: conditions, combustion, driveline, sensors.

:func:`simulate_working_point` sizes the fuel for the target brake torque given the TRUE
losses (:mod:`vsensor.testcell.truth`), draws the cycle-to-cycle combustion variations and
computes every cylinder's pressure (:mod:`vsensor.testcell.combustion`), simulates the
true driveline with the dyno and its speed controller (:mod:`vsensor.testcell.driveline`),
and measures the result with the cell's sensors (:mod:`vsensor.testcell.sensors`): the
bench channels (:class:`~vsensor.io.bench.BenchData`) and, apart from them, the truth
(:class:`~vsensor.io.bench.TruthData`). :func:`without_channels` turns a bench into one
recorded without some sensors.

Every random draw comes from its own generator, seeded by the working point's seed and the
part of the cell it belongs to (:data:`RANDOM_STREAMS`), so one part never shifts another's
draws. Times in s, angles in deg (``_deg``) or rad, pressures in Pa, torques in N m.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
from tqdm.auto import tqdm

from vsensor.errors import VsensorError
from vsensor.io.bench import FORMAT_VERSION, BenchData, TruthData
from vsensor.spec import EngineSpec, dc13
from vsensor.testcell import combustion, sensors
from vsensor.testcell.driveline import Driveline
from vsensor.testcell.engines import testcell_engine
from vsensor.testcell.parts import TestCellParameters, true_shaft, wheel_pitch_errors
from vsensor.testcell.truth import TESTCELL_VERSION, true_engine

__all__ = [
    "simulate_working_point",
    "without_channels",
    "REMOVABLE_CHANNELS",
    "RANDOM_STREAMS",
    "json_copy",
]

#: The independent random streams of a working point, one per part of the test cell.
RANDOM_STREAMS = {"combustion": 1, "temperature": 2, "optical": 3, "inductive": 4, "cam": 5,
                  "pressure": 6, "manifold": 7, "brake": 8}


def _rng(seed: int, stream: str) -> np.random.Generator:
    """Independent generator for one part of the test cell (deterministic for ``seed``)."""
    return np.random.default_rng([int(seed), RANDOM_STREAMS[stream]])


def _check_inputs(rpm, load, n_cycles, seed, rpm_range=(500, 2300)):
    lo, hi = rpm_range
    if not (isinstance(rpm, (int, float, np.integer, np.floating)) and math.isfinite(rpm) and lo <= rpm <= hi):
        raise VsensorError(f"simulate_working_point: rpm must lie in [{lo:g}, {hi:g}], got {rpm!r}")
    if not (isinstance(load, (int, float, np.integer, np.floating)) and math.isfinite(load) and 0 <= load <= 1.0):
        raise VsensorError(f"simulate_working_point: load must be a fraction of full load in [0, 1], got {load!r}")
    if not (isinstance(n_cycles, (int, np.integer)) and n_cycles >= 1):
        raise VsensorError(f"simulate_working_point: n_cycles must be an integer >= 1, got {n_cycles!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise VsensorError(f"simulate_working_point: seed must be an integer >= 0, got {seed!r}")


def simulate_working_point(rpm: float, load: float, n_cycles: int = 50, seed: int = 0,
                           spec: EngineSpec | None = None, progress: bool = False,
                           cell: TestCellParameters | None = None, misfires=None,
                           imbalance: dict | None = None, engine=None) -> tuple[BenchData, TruthData]:
    """Simulate one stationary working point of the test cell.

    ``rpm`` speed setpoint [RPM], ``load`` fraction of the full-load torque at that speed
    [-], ``n_cycles`` recorded engine cycles (after ``cell.warmup_cycles`` discarded ones),
    ``seed`` makes every random draw deterministic, ``spec`` the NOMINAL engine (default
    :func:`~vsensor.spec.dc13`); the simulated engine is
    :func:`~vsensor.testcell.truth.true_engine` of it. ``cell`` overrides the test-cell
    parameters (default :class:`~vsensor.testcell.parts.TestCellParameters`);
    ``progress`` shows a tqdm bar over the four stages (conditions, combustion, driveline,
    sensors).

    Faults (:func:`vsensor.testcell.combustion.apply_faults`): ``misfires`` a list
    of ``(cylinder, cycle)`` whose injection is cut (cycle 0-based in the record);
    ``imbalance`` ``{cylinder: fraction}``, e.g. ``{3: 0.1, 5: -0.1}`` for ±10 % fuel. Both
    are recorded in ``truth.meta["faults"]`` (and in the variations' ``fuel_scale``).

    ``engine`` (:class:`~vsensor.testcell.engines.TestCellEngine`, or a preset name
    ``"single-cylinder"`` / ``"four-cylinder"``) simulates another engine: its data sheet
    replaces ``spec`` (give only one), and its true shaft, losses, as-built masses, air
    path, full-load curve and test cell (``cell`` default) are generated from its
    description; ``rpm`` must lie in its ``rpm_range`` widened by 10 %.

    Typical cost (test cell 2.0): ~15–30 % more CPU time than the 9-node v1.3 cell (same
    machine, 50 cycles: 8.5 vs 7.4 s CPU at 1900 RPM, 6.6 vs 5.0 s at 800 RPM on a loaded
    2-core host; v1.3 measured 3–4 s on an idle one), ~450 MiB peak RSS
    (benchmarks/bench_testcell.py).

    Returns ``(bench, truth)``. The bench's time base starts 1° of crank angle before the
    first recorded optical edge (cylinder 1 firing TDC = 0°); ``truth.time`` uses the same
    base. ``bench.meta["engine"]`` is the nominal spec; the true one is only in
    ``truth.meta["true_engine"]``.
    """
    if engine is not None:
        if spec is not None:
            raise VsensorError("simulate_working_point: give spec or engine, not both")
        engine = testcell_engine(engine) if isinstance(engine, str) else engine
        lo, hi = engine.rpm_range
        _check_inputs(rpm, load, n_cycles, seed, (0.9 * lo, 1.1 * hi))
        nominal = engine.spec
        cell = engine.cell() if cell is None else cell
        true = engine.true_engine()
        shaft, loss, air = engine.true_shaft(), engine.true_losses(), engine.air
        t_full = float(engine.full_load_torque(rpm))
    else:
        _check_inputs(rpm, load, n_cycles, seed)
        nominal = dc13() if spec is None else spec
        cell = TestCellParameters() if cell is None else cell
        true = true_engine(nominal)
        shaft, loss, air = true_shaft(nominal), None, None
        t_full = float(combustion.full_load_torque(rpm))
    rpm = float(rpm)
    load = float(load)
    n_cyl = true.n_cyl
    n_warm = int(cell.warmup_cycles)
    n_tot = n_cycles + n_warm
    w_ref = rpm * 2 * math.pi / 60.0
    t_cycle = 4 * math.pi / w_ref
    t_rec = n_tot * t_cycle
    steps = ["conditions", "combustion", "driveline", "sensors"]
    bar = None
    if progress:
        bar = tqdm(total=len(steps), desc=f"{rpm:.0f} RPM {100 * load:.0f} %", leave=False)

    def tick(name):
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(1)

    # ------------------------------------------------------------ temperatures (slow drift)
    rt = _rng(seed, "temperature")
    oil_off = rt.uniform(-cell.oil_offset_range_degC, cell.oil_offset_range_degC)
    cool_off = rt.uniform(-cell.coolant_offset_range_degC, cell.coolant_offset_range_degC)
    ph_oil, ph_cool = rt.uniform(0, 2 * math.pi, 2)
    oil_mean = cell.oil_mean_degC + oil_off

    def oil_fn(t):
        return oil_mean + cell.oil_drift_degC * np.sin(2 * math.pi * np.asarray(t) / t_rec + ph_oil)

    def coolant_fn(t):
        return (cell.coolant_mean_degC + cool_off
                + cell.coolant_drift_degC * np.sin(2 * math.pi * np.asarray(t) / t_rec + ph_cool))

    # ------------------------------------------------------------ operating conditions
    drive = Driveline(true, cell, shaft=shaft, loss=loss)
    t_target = load * t_full
    cond, t_fric, t_aux = _size_fuel(drive, rpm, load, true, oil_mean, t_target, air)
    tick("conditions")

    # ------------------------------------------------------------ cylinder pressures
    step_tab = cell.pressure_step_deg
    th_tab = np.arange(-360.0, 360.0, step_tab)
    n_tab = th_tab.size
    var = combustion.draw_variations(_rng(seed, "combustion"), n_cyl, n_tot, cond)
    if misfires or imbalance:  # injected faults, after the seeded draws
        var["fuel_scale"] = combustion.apply_faults(var["fuel_scale"], misfires, imbalance, n_warm)
    p_tab = combustion.cylinder_pressure(th_tab, cond, true, fuel_scale=var["fuel_scale"],
                                         timing_offset_deg=var["timing_offset_deg"])  # (n_cyl, n_tot, n_tab)
    # Periodic per-cylinder table over the cylinder's own unwrapped angle: cycle k covers
    # [-360, 360) + 720 (k − n_warm) deg.
    flat = np.concatenate([p_tab.reshape(n_cyl, -1), p_tab[:, :1, :1].reshape(n_cyl, 1)], axis=1)
    x0_deg = -360.0 - 720.0 * n_warm
    period_deg = 720.0 * n_tot
    n_flat = n_tot * n_tab
    inv_step = 1.0 / math.radians(step_tab)
    x0 = math.radians(x0_deg)
    period = math.radians(period_deg)

    def pressure_fn(c, psi):
        u = np.mod(psi - x0, period) * inv_step
        i = np.minimum(u.astype(np.int64), n_flat - 1)
        fr = u - i
        row = flat[c]
        return row[i] + fr * (row[i + 1] - row[i])

    tick("combustion")

    # ------------------------------------------------------------ driveline
    res = drive.solve(rpm, pressure_fn, n_tot, oil_fn, t_ff=t_target,
                      theta_start_deg=-720.0 * n_warm)
    tick("driveline")

    # ------------------------------------------------------------ sensors
    bench, truth = _measure(res, drive, cell, nominal, true, cond, var, pressure_fn, oil_fn, coolant_fn,
                            rpm, load, n_cycles, n_warm, seed)
    truth.meta["conditions"] = {k: v for k, v in cond.to_dict().items() if math.isfinite(v)}
    truth.meta["faults"] = {"misfires": [[int(c), int(j)] for c, j in (misfires or ())],
                            "imbalance": {str(int(c)): float(f) for c, f in (imbalance or {}).items()}}
    e = truth.meta["energy_J"]
    rot = 4 * math.pi * n_cycles
    truth.meta["mean_losses"] = {"friction_torque": t_fric, "auxiliary_torque": t_aux,
                                 "target_brake_torque": t_target,
                                 "friction_torque_simulated": e["friction"] / rot,
                                 "auxiliary_torque_simulated": e["auxiliary"] / rot,
                                 "note": "friction_torque: the true losses' mean at constant speed and the "
                                         "mean cycle (fuel sizing); *_simulated: work over the record / angle"}
    if engine is not None:
        truth.meta["testcell_engine"] = engine.to_dict()
        bench.meta["source"] += f", engine {engine.name!r}"
    tick("sensors")
    if bar is not None:
        bar.close()
    return bench, truth


#: Channels :func:`without_channels` can remove, and the BenchData fields they empty.
REMOVABLE_CHANNELS = {
    "optical": ("optical_edge_times",),
    "cam": ("cam_pulse_times",),
    "manifold": ("intake_pressure", "exhaust_pressure"),
    "brake": ("brake_torque",),
    "temperatures": ("oil_temp_degC", "coolant_temp_degC"),
}


def without_channels(bench: BenchData, channels) -> BenchData:
    """A copy of ``bench`` as a bench without some sensors records it (e.g. the
    production wheel alone). ``channels`` any of :data:`REMOVABLE_CHANNELS` (``optical``,
    ``cam``, ``manifold``, ``brake``, ``temperatures``); their arrays become empty and their
    ``meta["sensors"]`` entries are dropped (``meta["removed_channels"]`` lists them). The
    pressure samples keep their crank-angle grid."""
    chans = list(dict.fromkeys(channels))
    bad = [c for c in chans if c not in REMOVABLE_CHANNELS]
    if bad:
        raise VsensorError(f"without_channels: unknown channel(s) {bad}; choose from {sorted(REMOVABLE_CHANNELS)}")
    meta = json_copy(bench.meta)
    changes = {}
    for c in chans:
        for f in REMOVABLE_CHANNELS[c]:
            changes[f] = np.empty(0)
        meta.get("sensors", {}).pop(c, None)
    meta["removed_channels"] = sorted(set(meta.get("removed_channels", [])) | set(chans))
    return dataclasses.replace(bench, meta=meta, **changes)


def json_copy(d):
    """Deep copy of a JSON-like dict."""
    return json.loads(json.dumps(d))


def _size_fuel(drive, rpm, load, true, oil_degC, t_target, air=None):
    """Operating conditions whose mean brake torque meets ``t_target`` [N m] given the TRUE
    losses, which depend on the cylinder pressure (gas-loaded rings): the fuel is sized for
    the losses without gas loading, the gas loading is evaluated on that mean cycle's
    pressure, and the fuel is sized again (one fixed-point step; the gas-loading term
    changes by ~0.1 N m per 1 % of fuel, so the remaining brake-torque error is ~0.1 N m).
    Returns ``(conditions, mean loss torque, mean auxiliary torque)`` [N m]."""
    th = np.arange(-360.0, 360.0, 0.5)
    th_rad = np.deg2rad(th)
    t_fric, t_aux = drive.mean_losses(rpm, oil_degC)
    cond = combustion.operating_conditions(rpm, load, true, friction_torque=t_fric,
                                           auxiliary_torque=t_aux, target_brake_torque=t_target, air=air)
    p_cyc = combustion.cylinder_pressure(th, cond, true)
    t_fric, t_aux = drive.mean_losses(rpm, oil_degC, lambda psi: np.interp(psi, th_rad, p_cyc, period=4 * math.pi))
    cond = combustion.operating_conditions(rpm, load, true, friction_torque=t_fric,
                                           auxiliary_torque=t_aux, target_brake_torque=t_target, air=air)
    return cond, t_fric, t_aux


def _extend_periodic(res, n_extra: int):
    """Simulation arrays with ``n_extra`` samples appended from the periodic continuation."""
    n_t = res.t.size
    t_rec = n_t * res.dt
    adv = res.omega_ref * t_rec  # angle per record: the mean speed is the setpoint exactly
    t = np.concatenate([res.t, res.t[:n_extra] + t_rec])
    theta = np.concatenate([res.theta, res.theta[:, :n_extra] + adv], axis=1)
    omega = np.concatenate([res.omega, res.omega[:, :n_extra]], axis=1)
    return t, theta, omega


def _measure(res, drive, cell, nominal, true, cond, var, pressure_fn, oil_fn, coolant_fn,
             rpm, load, n_cycles, n_warm, seed):
    n_cyl = true.n_cyl
    i_fly = drive.i_fly
    t, theta, omega = _extend_periodic(res, n_extra=int(round(10.0 / cell.step_deg)) + 2)
    th_f, w_f = theta[i_fly], omega[i_fly]
    deg = math.pi / 180.0
    rec_end_deg = 720.0 * n_cycles
    # time base: zero when the flywheel passes -1 deg
    t0 = float(sensors.crossing_times(t, th_f, w_f, np.array([-1.0 * deg]))[0])

    # ---- optical encoder (720 edges/rev), one extra edge past the record for the DAQ
    epr = cell.optical_edges_per_rev
    pitch_opt = wheel_pitch_errors(epr, cell.optical_pitch_error_deg, cell.wheel_seed,
                                   cell.optical_eccentricity_deg)
    n_edges = 2 * epr * n_cycles
    nom_deg, act_deg = sensors.optical_edge_angles_deg(n_edges + 2, epr, pitch_opt)
    t_opt = sensors.crossing_times(t, th_f, w_f, act_deg * deg) - t0
    t_opt = t_opt + _rng(seed, "optical").normal(0.0, cell.optical_jitter_s, t_opt.size)
    optical = sensors.quantise(t_opt[:n_edges], cell.optical_clock_hz)

    # ---- inductive 60-2 wheel
    pitch_ind = wheel_pitch_errors(cell.inductive_teeth, cell.inductive_pitch_error_deg,
                                   cell.wheel_seed + 1, cell.inductive_eccentricity_deg)
    ind_pitch = 360.0 / cell.inductive_teeth
    before, after = cell.inductive_gap_edge_shift_pitch
    pitch_ind[cell.inductive_teeth - cell.inductive_missing - 1] += before * ind_pitch  # last edge before the gap
    pitch_ind[0] += after * ind_pitch  # first edge after it
    ind_deg = sensors.inductive_edge_angles_deg(0.0, rec_end_deg, cell.inductive_teeth,
                                                cell.inductive_missing, cell.inductive_gap_end_deg,
                                                pitch_ind)
    t_ind = sensors.crossing_times(t, th_f, w_f, ind_deg * deg) - t0
    t_ind = t_ind + _rng(seed, "inductive").normal(0.0, cell.inductive_jitter_s, t_ind.size)
    inductive = sensors.quantise(t_ind, cell.inductive_clock_hz)

    # ---- cam phase sensor
    cam_deg = cell.cam_pulse_deg + 720.0 * np.arange(n_cycles)
    t_cam = sensors.crossing_times(t, th_f, w_f, cam_deg * deg) - t0
    t_cam = t_cam + _rng(seed, "cam").normal(0.0, cell.cam_jitter_s, t_cam.size)
    cam = sensors.quantise(t_cam, cell.cam_clock_hz)

    # ---- pressure grid (0.1 deg) and the true pressures at the true flywheel angles
    step = cell.pressure_step_deg
    n_grid = int(round(rec_end_deg / step))
    grid_deg = np.arange(n_grid) * step
    t_true = sensors.crossing_times(t, th_f, w_f, grid_deg * deg)
    # the DAQ's sample times: linear interpolation between (jittered) encoder edges
    t_daq = np.interp(grid_deg, nom_deg, t_opt) + t0

    def throw_angles(tq):
        fly = sensors.hermite_eval(t, th_f, w_f, tq)
        out = np.empty((n_cyl, tq.size))
        for c in range(n_cyl):
            out[c] = fly + np.interp(tq, t, theta[drive.i_pin[c]] - th_f) - true.tdc_rad[c]
        return out

    psi_true = throw_angles(t_true)
    p_true = np.empty((n_cyl, n_grid))
    for c in range(n_cyl):
        p_true[c] = pressure_fn(c, psi_true[c])
    ds, _ = drive._slider(psi_true)
    gas = (p_true - true.crankcase_pressure) * true.piston_area * ds  # Eq. (2.1)

    rp = _rng(seed, "pressure")
    lo, hi = cell.pressure_offset_bar
    offsets = rp.uniform(lo, hi, len(cell.pressure_cylinders)) * 1e5
    psi_daq = throw_angles(t_daq)
    pressure = {}
    for k, cyl in enumerate(cell.pressure_cylinders):
        p = pressure_fn(cyl - 1, psi_daq[cyl - 1])
        gain = 1.0 + cell.pressure_gain_error[k]
        meas = gain * p + offsets[k] + rp.normal(0.0, cell.pressure_noise_bar * 1e5, n_grid)
        pressure[int(cyl)] = meas.astype(np.float32)
    p_in, p_ex = combustion.manifold_pressures(np.mod(grid_deg, 720.0), cond, true)
    rm = _rng(seed, "manifold")
    p_in = (p_in + rm.normal(0.0, cell.manifold_noise_bar * 1e5, n_grid)).astype(np.float32)
    p_ex = (p_ex + rm.normal(0.0, cell.manifold_noise_bar * 1e5, n_grid)).astype(np.float32)

    # ---- dyno load cell and temperatures, per recorded cycle
    cyc_bounds = sensors.crossing_times(t, th_f, w_f, 720.0 * deg * np.arange(n_cycles + 1))
    brake_series = np.concatenate([res.torques["brake"], res.torques["brake"][: t.size - res.t.size]])
    brake_true = sensors.cycle_means(t, brake_series, cyc_bounds)
    rb = _rng(seed, "brake")
    brake = brake_true * (1.0 + cell.brake_gain_error) + rb.normal(0.0, cell.brake_noise_nm, n_cycles)
    t_mid = 0.5 * (cyc_bounds[1:] + cyc_bounds[:-1])
    rtn = _rng(seed, "temperature")
    rtn.uniform(size=4)  # skip the draws used for the offsets and phases
    oil = oil_fn(t_mid) + rtn.normal(0.0, cell.temperature_noise_degC, n_cycles)
    coolant = coolant_fn(t_mid) + rtn.normal(0.0, cell.temperature_noise_degC, n_cycles)

    # ---- energy over the recorded cycles (sample indices of the simulation grid)
    i0 = int(np.searchsorted(res.t, cyc_bounds[0]))
    i1 = int(np.searchsorted(res.t, cyc_bounds[-1])) - 1
    energy = drive.energy(res, i0, min(i1, res.t.size - 1))

    # ---- truth node motion on the recorded part (decimated)
    dec = max(1, int(round(cell.output_step_deg / cell.step_deg)))
    j0 = max(0, i0 - 1)
    j1 = int(np.searchsorted(t, cyc_bounds[-1])) + dec  # past the end, periodic continuation
    sel = slice(j0, min(j1 + 1, t.size), dec)
    sensors_meta = {
        "optical": {"edges_per_rev": int(epr), "first_edge_deg": 0.0, "clock_hz": cell.optical_clock_hz,
                    "jitter_rms_s": cell.optical_jitter_s, "location": "flywheel marker disk",
                    "index": "edge 0 at cylinder 1 firing TDC"},
        "inductive": {"teeth": int(cell.inductive_teeth), "missing": int(cell.inductive_missing),
                      "gap_end_deg": float(cell.inductive_gap_end_deg), "clock_hz": cell.inductive_clock_hz,
                      "jitter_rms_s": cell.inductive_jitter_s, "location": f"flywheel holes, {360.0 / cell.inductive_teeth:g} deg"},
        "cam": {"pulse_deg": float(cell.cam_pulse_deg), "clock_hz": cell.cam_clock_hz,
                "pulses_per_cycle": 1},
        "pressure": {"cylinders": [int(c) for c in cell.pressure_cylinders], "step_deg": step,
                     "noise_rms_Pa": cell.pressure_noise_bar * 1e5,
                     "sampling": "0.1 deg grid interpolated between optical encoder edges",
                     "offset": "unknown transducer offset (pegging needed)"},
        "manifold": {"noise_rms_Pa": cell.manifold_noise_bar * 1e5},
        "brake": {"kind": "dynamometer load cell, cycle average", "noise_rms_Nm": cell.brake_noise_nm},
        "time_base": "s, zero 1 deg of crank angle before the first optical edge",
    }
    bench_meta = {
        "format_version": FORMAT_VERSION,
        "engine": nominal.without_load().to_dict(),  # the engine data sheet; the cell's driveline is not in the bench file
        "setpoint": {"rpm": rpm, "load": load},
        "n_cycles": int(n_cycles),
        "seed": int(seed),
        "sensors": sensors_meta,
        "source": f"vsensor synthetic test cell {TESTCELL_VERSION}",
    }
    bench = BenchData(
        meta=bench_meta,
        optical_edge_times=optical,
        optical_first_edge_deg=0.0,
        inductive_edge_times=inductive,
        cam_pulse_times=cam,
        pressure_angle_deg=grid_deg,
        pressure=pressure,
        intake_pressure=p_in,
        exhaust_pressure=p_ex,
        brake_torque=brake,
        oil_temp_degC=oil,
        coolant_temp_degC=coolant,
    )
    rec = slice(n_warm, n_warm + n_cycles)
    truth_meta = {
        "format_version": FORMAT_VERSION,
        "true_engine": true.to_dict(),
        "testcell": cell.to_dict(),
        "testcell_version": TESTCELL_VERSION,
        "seed": int(seed),
        "setpoint": {"rpm": rpm, "load": load},
        "n_cycles": int(n_cycles),
        "node_names": list(drive.names),
        "true_shaft": drive.shaft.to_dict(),
        "true_losses": dataclasses.asdict(drive.loss),
        "variations": {
            "fuel_scale": var["fuel_scale"][:, rec].tolist(),
            "timing_offset_deg": var["timing_offset_deg"][:, rec].tolist(),
            "note": "column j: the cylinder's firing at crank angle tdc_deg + 720 j of the record",
        },
        "transducers": {str(c): {"offset_Pa": float(offsets[k]), "gain_error": cell.pressure_gain_error[k]}
                        for k, c in enumerate(cell.pressure_cylinders)},
        "temperatures": {"oil_mean_degC": float(oil_fn(t_mid).mean()),
                         "coolant_mean_degC": float(coolant_fn(t_mid).mean())},
        "driveline": {"iterations": int(res.iterations), "residual_rad": float(res.residual),
                      "modes_hz": [float(x) for x in drive.modes_hz()],
                      "engine_modes_hz": [float(x) for x in drive.engine_modes_hz()],
                      "engine_damping_ratios": [float(x) for x in drive.engine_damping_ratios()],
                      "engine_modes_note": "damped, free engine (true shaft, Maxwell damper); [0] rigid body"},
        "energy_J": {k: float(v) for k, v in energy.items()},
        "time_base": sensors_meta["time_base"],
        "pressure_note": ("pressures and gas_torque at the exact flywheel angles of the grid; "
                          "each is the cylinder's value at its throw's own twisted angle"),
    }
    truth = TruthData(
        meta=truth_meta,
        pressure_angle_deg=grid_deg,
        pressures=np.round(p_true, -1).astype(np.float32),  # 10 Pa resolution (file size)
        time=t[sel] - t0,
        node_angle=np.round(theta[:, sel], 9),
        node_speed=omega[:, sel].astype(np.float32),
        gas_torque=np.round(gas, 1).astype(np.float32),  # 0.1 N m resolution
        extra={
            "brake_torque": brake_true,
            "cycle_start_time": cyc_bounds - t0,
            "fuel_scale": var["fuel_scale"][:, rec],
            "timing_offset_deg": var["timing_offset_deg"][:, rec],
        },
    )
    return bench, truth
