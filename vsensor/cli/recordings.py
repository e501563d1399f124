"""``vsensor import`` and ``vsensor identify``: a user's own recordings.

``vsensor import FILE --engine ENGINE -o OUT.npz [--format raw|edges|mdf] ...`` turns a
recording into the native bench format (:func:`vsensor.io.bench.save_bench`; never over an
existing file without ``--force``) with the user's engine file (JSON or TOML,
:mod:`vsensor.io.engine`):

* ``raw`` — text columns (CSV, TSV or whitespace; :func:`vsensor.io.tabular.read_columns`)
  of time [s], the sampled crank pickup voltage and optionally pressure transducer
  voltages and a cam sensor: edges, gap, firing revolution, TDC (a given gap position or
  a motored pressure peak), pressure scaled (``--gain``, ``--offset``), pegged and put
  on the 0.1° crank grid (:func:`vsensor.io.raw.import_raw`);
* ``edges`` — a CSV of tooth edge times (:func:`vsensor.io.tabular.read_edge_times`), the
  firing revolution from a cam column or the engine's speed;
* ``mdf`` — an ASAM MDF4 file through ``asammdf`` with a channel map (``--map``,
  :mod:`vsensor.io.mdf`).

The format is sniffed by the table of readers (:mod:`vsensor.io.readers`): ``.mf4``/``.mdf``
→ mdf; a text file with one column (or an ``edge_time`` column and no pickup column) →
edges; other text columns → raw. The commands only parse their arguments: the import is
:func:`vsensor.io.read` (the library's entry point), the reading
:func:`vsensor.io.read_recording`, the engine :func:`vsensor.io.engine.load_engine`.

``vsensor identify FILE --engine ENGINE -o NEW_ENGINE (--rundown | --motored) ...`` reads
the same kinds of files and writes a *new* engine file (never over the input): from an
engine-off run-down the total rotating inertia and the friction torque against speed
(:func:`vsensor.calibration.rundown.identify_rundown`), from a motored pressure trace the
polytropic exponent, the loss angle and the TDC offset, i.e. the wheel's gap position
(:func:`vsensor.calibration.rundown.fit_motored`), which ``vsensor import`` then uses.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from vsensor.calibration.rundown import fit_motored, identify_rundown, rundown_curve, rundown_segment
from vsensor.cli.testcell import parse_load
from vsensor.errors import DataError, VsensorError
from vsensor.io.bench import as_npz_path, load_bench, save_bench, summary
from vsensor.io.engine import engine_from_dict, geometry_from_dict, load_engine, read_mapping, save_engine_file
from vsensor.io.raw import PhaseOptions, PressureOptions, parse_wheel
from vsensor.io.readers import READERS, detect_format, read, read_recording
from vsensor.io.recording import Recording
from vsensor.signals.pickup import DEFAULT_LOSS_ANGLE_DEG, decode_wheel, detect_edges, tdc_from_motored_peak

__all__ = ["recording_from_args", "cmd_import", "cmd_identify", "register"]


# ----------------------------------------------------------------------------- reading
def _reader_options(args) -> tuple[str, dict]:
    """The format of ``args.file`` and the options of its reader, from the command line."""
    given = {"map": args.map, "time_col": args.time_col, "time_scale": args.time_scale,
             "pickup_col": args.pickup_col, "pickup_kind": args.pickup_kind, "edge_col": args.edge_col,
             "pressure_cols": args.pressure, "cam_col": args.cam_col}
    given = {k: v for k, v in given.items() if v is not None}
    fmt = detect_format(args.file, args.format, **given)
    if fmt == "bench":
        raise VsensorError(f"{args.file} is a bench file already (vsensor check it, or vsensor estimate it)")
    return fmt, {k: v for k, v in given.items() if k in READERS[fmt].options}


def recording_from_args(args) -> Recording:
    """The recording named by ``args`` (see :func:`register`), read by
    :func:`vsensor.io.readers.read_recording`.

    Parameters
    ----------
    args : argparse.Namespace
        ``file``, ``format``, ``wheel`` and the reader options of :func:`register`.

    Returns
    -------
    Recording
    """
    fmt, opts = _reader_options(args)
    return read_recording(args.file, fmt, wheel=args.wheel, **opts)


# ----------------------------------------------------------------------------- import
def cmd_import(args) -> int:
    """Handler of ``vsensor import``."""
    out = as_npz_path(args.output)
    src = Path(args.file)
    if out.exists() and not args.force:
        raise FileExistsError(f"{out} already exists; refusing to overwrite (pass --force)")
    if src.exists() and out.resolve() == src.resolve():
        raise VsensorError(f"refusing to write the bench file over the recording {src}")
    ef = load_engine(Path(args.engine))
    fmt, opts = _reader_options(args)
    bench = read(src, fmt, engine=str(args.engine), wheel=args.wheel, load=parse_load(args.load), rpm=args.rpm,
                 ambient=args.ambient,
                 phase=PhaseOptions(tdc_from=args.tdc_from, gap_end_deg=args.gap_end_deg,
                                    loss_angle_deg=args.loss_angle_deg, phase_from=args.phase_from,
                                    cam_pulse_deg=args.cam_pulse_deg),
                 pressure=PressureOptions(gain=args.gain, offset=args.offset, p_ref=args.p_ref), **opts)
    p = save_bench(bench, out, overwrite=args.force)
    if not args.quiet:
        print(f"wrote {p}")
        print(summary(load_bench(p)))
        how = bench.meta["import"]["how"]
        print(f"  TDC: {how.get('tdc')}; firing revolution: {how.get('phase')}")
        for a in how.get("assumed", []):
            print(f"  assumed: {a}")
        if ef.defaulted:
            print(f"  engine {ef.source}: {len(ef.defaulted)} field(s) defaulted (vsensor check lists them)")
    return 0


# ----------------------------------------------------------------------------- identify
def _to_mep_bar_per_rpm(coef, spec_like_displacement: float) -> list:
    """T_f(ω) = Σ c_j ω^j [N m] → MEP = Σ k_j n^j [bar], n in RPM (Eq. 4.1 inverted)."""
    f = 4 * math.pi / spec_like_displacement / 1e5
    w = math.pi / 30.0
    return [float(c * f * w**j) for j, c in enumerate(coef)]


def cmd_identify(args) -> int:
    """Handler of ``vsensor identify``."""
    src_engine = Path(args.engine)
    out = Path(args.output)
    if out.resolve() == src_engine.resolve() or out.resolve() == Path(args.file).resolve():
        raise VsensorError(f"refusing to write {out}: it is an input file (identify writes a new engine file)")
    if out.exists() and not args.force:
        raise FileExistsError(f"{out} already exists; refusing to overwrite (pass --force)")
    if not (args.rundown or args.motored):
        raise VsensorError("say what to identify: --rundown (inertia, friction) and/or --motored "
                           "(polytropic exponent, TDC offset)")
    data = read_mapping(src_engine)
    geom = geometry_from_dict(data, str(src_engine))
    rec = recording_from_args(args)
    wheel = parse_wheel(args.wheel, 0.0)
    crank = rec.crank
    if crank is None:
        raise DataError(rec.source, None, "no crank channel (pickup voltage or edge times)")
    if rec.pickup is None:
        edges = np.asarray(crank.values, float)
    else:
        edges = detect_edges(crank.time, crank.values, kind=rec.pickup_kind, file=rec.source,
                             channel=crank.name).times
    new = dict(data)
    ident = dict(new.get("identified") or {})
    report = {}
    if args.rundown:
        n_cyl = int(data.get("n_cyl", 6 if data.get("preset") else 1))
        v_d = n_cyl * math.pi * geom.bore**2 / 4 * geom.stroke
        seg = rundown_segment(edges, wheel.edges_per_rev, min_speed=args.min_rpm * math.pi / 30,
                              file=rec.source, channel=crank.name)
        dec = decode_wheel(edges[seg], wheel, file=rec.source, channel=crank.name)
        curve = rundown_curve(dec.edge_times, dec.angle, min_speed=args.min_rpm * math.pi / 30,
                              file=rec.source, channel=crank.name)
        kw = {}
        if args.inertia is not None:
            kw["inertia"] = args.inertia
        elif args.friction_ref is not None:
            try:
                rpm_ref, t_ref = (float(x) for x in args.friction_ref.split(","))
            except ValueError:
                raise VsensorError("--friction-ref RPM,TORQUE (e.g. 1500,2.4)") from None
            kw["friction_ref"] = (rpm_ref * math.pi / 30, t_ref)
        else:
            try:
                kw["inertia"] = float(engine_from_dict(data, str(src_engine)).spec.rotating_inertia)
            except VsensorError as e:
                raise VsensorError("a run-down identifies only friction/inertia: give --inertia J or "
                                   f"--friction-ref RPM,TORQUE (the engine file has no usable inertia: {e})") from None
        fit = identify_rundown(curve, **kw)
        mep = _to_mep_bar_per_rpm(list(fit.coefficients) + [0.0] * (3 - len(fit.coefficients)), v_d)
        if "inertia" not in kw:
            for k in ("flywheel_inertia",):
                new.pop(k, None)
            new["total_inertia"] = float(fit.inertia)
        fr = dict(new.get("friction") or {})
        fr.update(crank=mep[:3], piston=[0.0, 0.0, 0.0], valve=[0.0, 0.0, 0.0], oil=[0.0, 0.0, 0.0])
        new["friction"] = fr
        ident["rundown"] = {"source": str(rec.source), "inertia_kg_m2": float(fit.inertia),
                            "scale_from": fit.reference,
                            "friction_torque_coefficients_si": [float(c) for c in fit.coefficients],
                            "speed_range_rpm": [float(w * 30 / math.pi) for w in fit.omega_range],
                            "rms_residual_nm": float(fit.rms_residual),
                            "note": "motored drag (friction, pumping, compression losses) of the engine off; "
                                    "written as friction.crank MEP [bar] vs RPM"}
        report["rundown"] = ident["rundown"]
    if args.motored:
        if not rec.pressure:
            raise VsensorError("--motored needs a pressure channel (--pressure COL, or a map's pressure)")
        c, ch = next(iter(rec.pressure.items()))
        pt = ch.time
        p = np.asarray(ch.values, float)
        if args.gain is not None:
            p = args.gain * p + args.offset
        dec = decode_wheel(edges, wheel, file=rec.source, channel=crank.name)
        inside = (pt >= dec.edge_times[0]) & (pt <= dec.edge_times[-1])
        th = np.degrees(np.interp(pt[inside], dec.edge_times, dec.angle))
        guess = tdc_from_motored_peak(th, p[inside], loss_angle_deg=DEFAULT_LOSS_ANGLE_DEG, file=rec.source)
        fit = fit_motored(th, p[inside], geom, tdc_guess_deg=guess, period_deg=720.0, file=rec.source)
        engine = engine_from_dict(data, str(src_engine)) if "n_cyl" in data or data.get("preset") else None
        tdc_c = float(engine.spec.tdc_deg[c - 1]) if engine is not None else 0.0
        gap_end = float(np.mod(tdc_c - fit.tdc_deg, 360.0))
        ident["motored"] = {"source": str(rec.source), "cylinder": c, "polytropic_exponent": fit.exponent,
                            "loss_angle_deg": fit.loss_angle_deg, "n_compression": fit.n_compression,
                            "n_expansion": fit.n_expansion, "rms_residual_pa": fit.rms_residual,
                            "tdc_in_wheel_frame_deg": fit.tdc_deg}
        ident["wheel"] = {"teeth": wheel.positions_per_rev, "missing": wheel.missing, "gap_end_deg": gap_end,
                          "note": "crank angle of the first edge after the gap (cylinder 1 firing TDC = 0), "
                                  "mod 360: vsensor import uses it; the firing revolution comes from cam, "
                                  "pressure or speed"}
        report["motored"] = ident["motored"]
        report["wheel"] = ident["wheel"]
    new["identified"] = ident
    ef = engine_from_dict(new, str(out)) if ("n_cyl" in new or new.get("preset")) else None
    save_engine_file(out, new, overwrite=args.force)
    if not args.quiet:
        print(f"wrote {out}")
        print(json.dumps(report, indent=2))
        if ef is not None and ef.defaulted:
            print(f"  {len(ef.defaulted)} engine field(s) still defaulted (vsensor check {out} lists them)")
    return 0


# ----------------------------------------------------------------------------- parser
def _recording_args(p) -> None:
    p.add_argument("file", help="recording: raw text columns, tooth-edge CSV or MDF4 (.mf4)")
    p.add_argument("--engine", required=True, help="engine file (JSON or TOML, see vsensor.io.engine)")
    p.add_argument("--format", choices=("raw", "edges", "mdf"), default=None,
                   help="recording kind (default: .mf4 -> mdf; one column -> edges; else raw)")
    p.add_argument("--map", help="MDF channel map (TOML or JSON, see vsensor.io.mdf)")
    p.add_argument("--time-col", default="time", help="raw: time column (default time)")
    p.add_argument("--time-scale", type=float, default=1.0, help="factor of the file's time unit to s")
    p.add_argument("--pickup-col", default="pickup", help="raw: pickup voltage column (default pickup)")
    p.add_argument("--pickup-kind", choices=("pulse", "bipolar"), default="pulse",
                   help="pulse: conditioned pulse train (default); bipolar: raw inductive coil voltage")
    p.add_argument("--edge-col", default=None, help="edges: column of the edge times")
    p.add_argument("--pressure", action="append", metavar="COL[:CYL]",
                   help="raw: pressure transducer column and its cylinder (default 1); repeatable")
    p.add_argument("--gain", type=float, default=None, help="pressure scaling [Pa/V] (omit: already Pa)")
    p.add_argument("--offset", type=float, default=0.0, help="pressure offset [Pa] (pegging follows)")
    p.add_argument("--wheel", default="60-2", help="crank wheel N-M (default 60-2)")
    p.add_argument("--gap-end-deg", type=float, default=None,
                   help="crank angle [deg] of the first edge after the gap (cylinder 1 firing TDC = 0)")
    p.add_argument("--cam-col", default=None, help="raw: cam sensor column")
    p.add_argument("--cam-pulse-deg", type=float, default=None, help="crank angle [deg, 0-720] of the cam pulse")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--force", action="store_true", help="overwrite an existing output (never an input)")
    p.add_argument("-q", "--quiet", action="store_true")


def register(subparsers) -> None:
    """Add ``import`` and ``identify``."""
    p = subparsers.add_parser("import", help="import a recording (raw pickup, edge times, MDF4) into a bench file",
                              description=__doc__.split("\n\n")[1])
    _recording_args(p)
    p.add_argument("--tdc-from", choices=("offset", "motored-peak"), default="offset",
                   help="offset: the gap position is known (default); motored-peak: from a motored pressure peak")
    p.add_argument("--loss-angle-deg", type=float, default=DEFAULT_LOSS_ANGLE_DEG,
                   help=f"thermodynamic loss angle for --tdc-from motored-peak (default {DEFAULT_LOSS_ANGLE_DEG})")
    p.add_argument("--phase-from", choices=("auto", "cam", "pressure", "speed"), default="auto",
                   help="firing revolution: auto (cam, else pressure, else speed)")
    p.add_argument("--p-ref", type=float, default=1e5, help="pegging reference [Pa] (default 1e5, ambient)")
    p.add_argument("--ambient", type=float, default=None, help="ambient pressure [Pa] stored in the bench file")
    p.add_argument("--load", default="0", help="load setpoint, fraction or percent (the recording does not tell)")
    p.add_argument("--rpm", type=float, default=None, help="speed setpoint [RPM] (default: the record's mean)")
    p.set_defaults(func=cmd_import)

    q = subparsers.add_parser("identify", help="inertia, friction (run-down) and TDC offset, exponent (motored) "
                                               "into a new engine file")
    _recording_args(q)
    q.add_argument("--rundown", action="store_true", help="identify inertia and friction from an engine-off run-down")
    q.add_argument("--motored", action="store_true", help="identify exponent, loss angle and TDC from a motored trace")
    q.add_argument("--inertia", type=float, default=None, help="known total inertia [kg m^2] (run-down: friction only)")
    q.add_argument("--friction-ref", default=None, metavar="RPM,TORQUE",
                   help="a friction torque known at one speed (run-down: fixes the inertia)")
    q.add_argument("--min-rpm", type=float, default=300.0, help="run-down: lowest speed used [RPM]")
    q.set_defaults(func=cmd_identify)
