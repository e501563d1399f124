"""Small sample files for the README's and the book's commands (``vsensor simulate --example``).

Every file a documented command reads is made here, from the synthetic test cell, so that a
reader on a fresh clone can run the commands exactly as written. The recordings are of the
test cell's single-cylinder diesel (:func:`vsensor.testcell.engines.testcell_engine`,
``single-cylinder``: 86 mm bore, 75 mm stroke, a 36−1 wheel whose first tooth after the gap
sits at 57° after firing TDC), simulated at 1500 RPM and 75 % load — its true shaft, losses
and test cell drive the crank, so the pressures and the speed belong together. The
working points for ``vsensor calibrate`` are the DC13-class engine's.

=================  ==============================================================================
example            files written
=================  ==============================================================================
``recording``      ``engine.toml`` (the engine's data sheet) and ``run.tsv``: a 100 kHz logger's
                   raw text file — time [s], the conditioned crank pickup [V], the cylinder
                   pressure transducer ``p_cyl`` [V] at 10 bar/V with an amplifier offset
``edges``          ``engine.toml`` and ``teeth.csv``: the same run's tooth edge times [s], one
                   ``edge_time`` column
``encoder``        ``engine.toml`` and ``encoder.csv``: the same run on a 1° angle encoder — angle
                   [deg] (0 at firing TDC, wrapping at 720), time [s], ``p_cyl1``, ``p_int`` [bar],
                   ``torque`` [N m], one row per degree
``mdf``            ``engine.toml``, ``run.mf4`` (ASAM MDF4: ``Crank_V``, ``P1_V``; needs
                   ``asammdf``) and ``channels.toml``, the channel map naming them
``motored``        ``engine.toml`` and ``motored.tsv``: the engine motored (no fuel), the same
                   columns as ``run.tsv``, a polytrope of exponent 1.32 as its pressure
``rundown``        ``engine_geometry.toml`` (geometry only, no inertia) and ``rundown.csv``: the
                   engine coasting from 2500 to 600 RPM with the fuel cut, its edge times
``calibration``    ``wp1.npz``, ``wp2.npz`` (+ ``.truth.npz``): two DC13 bench working points
                   (800 RPM 100 %, 1900 RPM 10 %) as the grid simulates them
``all``            every file above
=================  ==============================================================================
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vsensor.calibration.unfired import unfired_gas_torque
from vsensor.errors import VsensorError
from vsensor.io.atomic import atomic_write_text
from vsensor.io.bench import save_working_point, truth_path_for
from vsensor.io.engine import engine_file_text
from vsensor.models.kinematics import cylinder_volume
from vsensor.models.torques import inertia, inertia_derivative_factor
from vsensor.signals.wheel import Wheel, edge_angles
from vsensor.testcell.encoder import write_encoder_recording
from vsensor.testcell.engines import testcell_engine
from vsensor.testcell.grid import working_point_seed
from vsensor.testcell.pickup import PickupModel, pickup_voltage
from vsensor.testcell.simulate import simulate_working_point

__all__ = ["EXAMPLES", "RPM", "LOAD", "GAP_END_DEG", "GAIN", "example_files", "write_example"]

#: The recordings' working point: speed [RPM] and load [-].
RPM, LOAD = 1500.0, 0.75
#: Angle of the first tooth edge after the wheel's gap, after firing TDC [deg].
GAP_END_DEG = 57.0
#: Transducer chain gain of the raw files [Pa/V] (10 bar/V) and its amplifier offset [V].
GAIN, OFFSET_V = 1e6, -0.04
#: The calibration example's working points ((speed [RPM], load [-]) → file name).
CALIBRATION_POINTS = {(800.0, 1.0): "wp1.npz", (1900.0, 0.1): "wp2.npz"}

#: Every example and the files it writes.
EXAMPLES = {
    "recording": ("engine.toml", "run.tsv"),
    "edges": ("engine.toml", "teeth.csv"),
    "encoder": ("engine.toml", "encoder.csv"),
    "mdf": ("engine.toml", "run.mf4", "channels.toml"),
    "motored": ("engine.toml", "motored.tsv"),
    "rundown": ("engine_geometry.toml", "rundown.csv"),
    "calibration": ("wp1.npz", "wp1.truth.npz", "wp2.npz", "wp2.truth.npz"),
}

CHANNEL_MAP = """\
# which MDF channel holds what (vsensor import run.mf4 --map channels.toml)
pickup = "Crank_V"          # the crank pickup voltage, sampled [V]
pickup_kind = "pulse"       # a conditioned pickup: one pulse per tooth
[pressure]                  # pressure transducer voltage per cylinder [V]
1 = "P1_V"
"""


def example_files(name: str) -> tuple[str, ...]:
    """The file names an example writes.

    Parameters
    ----------
    name : str
        An example of :data:`EXAMPLES`, or ``"all"``.

    Returns
    -------
    tuple of str
        The file names, without a folder, each once.
    """
    if name == "all":
        return tuple(dict.fromkeys(f for files in EXAMPLES.values() for f in files))
    if name not in EXAMPLES:
        raise VsensorError(f"--example {name!r}: no such example; choose one of {', '.join([*EXAMPLES, 'all'])}")
    return EXAMPLES[name]


def _engine():
    return testcell_engine("single-cylinder")


def _run(engine, n_cycles: int = 8, seed: int = 1):
    """The simulated recording: bench, truth, sample times [s], pickup [V], angle [deg]."""
    bench, truth = simulate_working_point(RPM, LOAD, n_cycles=n_cycles, seed=seed, engine=engine)
    ind = bench.meta["sensors"]["inductive"]
    model = PickupModel(kind="conditioned", teeth=int(ind["teeth"]), missing=int(ind["missing"]),
                        gap_end_deg=float(ind["gap_end_deg"]))
    i_fly = list(truth.meta["node_names"]).index("flywheel")
    t_sim = np.asarray(truth.time, float)
    th_sim = np.asarray(truth.node_angle[i_fly], float)
    keep = th_sim <= math.radians(float(bench.pressure_angle_deg[-1]) + 2.0)
    ts, volts = pickup_voltage(model, t_sim[keep], th_sim[keep], 100e3, t_start=float(t_sim[0]), seed=seed)
    ang = np.degrees(np.interp(ts, t_sim, th_sim))
    return bench, ts, volts, ang


def _logger_text(title: str, ts, volts, p_pa) -> str:
    rows = np.column_stack([ts, volts, np.asarray(p_pa) / GAIN + OFFSET_V])
    body = "\n".join(f"{a:.7f}\t{b:.5f}\t{c:.5f}" for a, b, c in rows)
    return f"# {title}\ntime\tpickup\tp_cyl\ns\tV\tV\n{body}\n"


def _rundown_edges(spec, rpm_from: float = 2500.0, rpm_to: float = 600.0) -> np.ndarray:
    """Tooth edge times [s] of the rigid crankshaft coasting under its unfired compressions
    (the gas torque ``identify --rundown`` assumes: κ = 1.3, 1 atm) and a drag."""
    grid = np.radians(np.arange(0.0, 720.0, 0.25))  # RK4 in angle, 0.5 deg steps
    tg, fj, jj = (list(x) for x in (unfired_gas_torque(grid, spec), inertia_derivative_factor(grid, spec),
                                    inertia(grid, spec)))

    def dw(w, k):  # d(omega)/d(theta) [1/s]
        k %= len(tg)
        return (tg[k] - fj[k] * w * w - (0.5 + 0.003 * w + 1e-5 * w * w)) / (jj[k] * w)

    h, w, t, ts = math.radians(0.5), rpm_from * math.pi / 30, 0.0, [0.0]
    while w > rpm_to * math.pi / 30:
        k = 2 * (len(ts) - 1)
        k1 = dw(w, k)
        k2 = dw(w + 0.5 * h * k1, k + 1)
        k3 = dw(w + 0.5 * h * k2, k + 1)
        k4 = dw(w + h * k3, k + 2)
        t += h / 6 * (1 / w + 2 / (w + 0.5 * h * k1) + 2 / (w + 0.5 * h * k2) + 1 / (w + h * k3))
        w += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts.append(t)
    theta_deg = 0.5 * np.arange(len(ts))
    wheel = Wheel("36-1", 36, 1, GAP_END_DEG)
    return np.round(np.interp(edge_angles(wheel, 1.0, theta_deg[-1] - 1.0), theta_deg, ts), 6)


def _write_mdf(path: Path, ts, volts, p_volts) -> None:
    try:
        import asammdf
    except ImportError:
        raise VsensorError("--example mdf writes an MDF4 file with asammdf: pip install \"vsensor[mdf]\"") from None
    mdf = asammdf.MDF(version="4.10")
    mdf.append([asammdf.Signal(np.asarray(volts, np.float32), ts, name="Crank_V", unit="V"),
                asammdf.Signal(np.asarray(p_volts, np.float32), ts, name="P1_V", unit="V")])
    tmp = path.with_name(path.name + ".part.mf4")
    try:
        mdf.save(tmp, overwrite=True)
    finally:
        mdf.close()
    tmp.replace(path)


def write_example(name: str, out_dir=".", force: bool = False, progress=print) -> list[Path]:
    """Write an example's sample files (see the module's table).

    Parameters
    ----------
    name : str
        An example of :data:`EXAMPLES`, or ``"all"``.
    out_dir : str or Path
        The folder to write into (made if missing).
    force : bool
        Replace existing files; otherwise nothing is written when any of them exists.
    progress : callable or None
        Called with one line per file written (default ``print``).

    Returns
    -------
    list of Path
        The files written, in the order of :func:`example_files`.
    """
    files = example_files(name)
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise VsensorError(f"{d}: --example writes into a folder, this is a file")
    engine = _engine()
    spec = engine.spec
    geometry = {k: spec.to_dict()[k] for k in ("n_cyl", "bore", "stroke", "conrod_length", "compression_ratio")}
    # the small text files every example shares: kept when already there as they would be written
    fixed = {"engine.toml": engine_file_text(spec.to_dict(), "toml"), "channels.toml": CHANNEL_MAP,
             "engine_geometry.toml": "".join(f"{k} = {v!r}\n" for k, v in geometry.items())}
    existing = [str(d / f) for f in files if (d / f).exists()
                and not (f in fixed and (d / f).read_text() == fixed[f])]
    if existing and not force:  # checked before anything is simulated or written
        raise FileExistsError(f"{', '.join(existing[:3])} already exist{'s' if len(existing) == 1 else ''}; "
                              "refusing to overwrite (use --force, or -o another folder)")
    d.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda line: None)
    written: list[Path] = []

    def put(fname: str, text: str, what: str) -> None:
        p = d / fname
        if not (fname in fixed and p.exists() and p.read_text() == text):
            atomic_write_text(p, text, overwrite=True)
        written.append(p)
        say(f"{p}: {what}")

    if set(files) & {"engine.toml", "run.tsv", "teeth.csv", "run.mf4", "motored.tsv", "encoder.csv"}:
        put("engine.toml", fixed["engine.toml"],
            f"engine file of {spec.name!r} (its data sheet)")
    if set(files) & {"run.tsv", "teeth.csv", "run.mf4", "encoder.csv"}:
        bench, ts, volts, ang = _run(engine)
        p = np.interp(ang, bench.pressure_angle_deg, np.asarray(bench.pressure[1], float))
        if "run.tsv" in files:
            put("run.tsv", _logger_text(f"100 kHz logger, {RPM:.0f} RPM {100 * LOAD:.0f} % load", ts, volts, p),
                f"raw logger file, 100 kHz: time [s], pickup [V], p_cyl [V] ({GAIN / 1e5:g} bar/V)")
        if "teeth.csv" in files:
            e = np.asarray(bench.inductive_edge_times, float)
            put("teeth.csv", "edge_time\n" + "\n".join(f"{x:.9f}" for x in e) + "\n",
                f"{e.size} tooth edge times [s] of the 36-1 wheel")
        if "encoder.csv" in files:
            write_encoder_recording(bench, d / "encoder.csv", step_deg=1.0, overwrite=True)
            written.append(d / "encoder.csv")
            say(f"{d / 'encoder.csv'}: 1° angle encoder: angle [deg], time [s], p_cyl1, p_int [bar], torque [N m]")
        if "run.mf4" in files:
            _write_mdf(d / "run.mf4", ts, volts, p / GAIN + OFFSET_V)
            written.append(d / "run.mf4")
            say(f"{d / 'run.mf4'}: MDF4 file, channels Crank_V, P1_V [V]")
            put("channels.toml", fixed["channels.toml"], "the MDF file's channel map")
    if "motored.tsv" in files:
        _, ts, volts, ang = _run(engine, seed=2)
        phi = np.mod(ang + 360.0, 720.0) - 360.0  # deg, 0 = firing TDC
        v = cylinder_volume(np.radians(phi), spec)
        p_mot = np.where(np.abs(phi) < 180.0, 1e5 * (cylinder_volume(-math.pi, spec) / v) ** 1.32, 1e5)
        put("motored.tsv", _logger_text("100 kHz logger, motored (no fuel)", ts, volts, p_mot),
            "raw logger file of the engine motored: time [s], pickup [V], p_cyl [V]")
    if "rundown.csv" in files:
        put("engine_geometry.toml", fixed["engine_geometry.toml"],
            "engine file with the geometry only (no inertia)")
        e = _rundown_edges(spec)  # the engine's own data sheet: its inertia is what identify finds
        put("rundown.csv", "edge_time\n" + "\n".join(f"{x:.6f}" for x in e) + "\n",
            f"{e.size} edge times [s] of an engine-off run-down, 2500 to 600 RPM")
    if "wp1.npz" in files:
        for (rpm, load), fname in CALIBRATION_POINTS.items():
            bench, truth = simulate_working_point(rpm, load, seed=working_point_seed(0, rpm, load))
            bp, _ = save_working_point(bench, truth, d / fname, overwrite=True)
            written += [bp, truth_path_for(bp)]
            say(f"{bp}: DC13 working point {rpm:.0f} RPM {100 * load:.0f} % (+ {truth_path_for(bp).name})")
    return written
