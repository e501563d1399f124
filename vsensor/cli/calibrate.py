"""``vsensor calibrate FILES... -o ENGINE.json [--engine BASE.json] [--no-transducers]
[--wheel optical|inductive] [--no-learn-wheel] [--params NAME,...] [--force]``: the mechanical self-calibration
(:func:`vsensor.calibration.mechanics.calibrate_mechanics`) jointly over several bench
files, written as an engine JSON file (``EngineSpec.to_dict`` under ``"engine"``, with the
identified factors, their 1-σ and the inputs under ``"calibration"``) that
``vsensor estimate --engine ENGINE.json`` reads. Where the files record the inductive wheel
its tooth angles are learned from them too (``"identified"."wheel"``,
:mod:`vsensor.calibration.teeth`), and ``estimate --engine`` applies them. Never overwrites without ``--force``."""

from __future__ import annotations

import time
from pathlib import Path

from vsensor.calibration.mechanics import MECH_PARAMS, calibrate_mechanics
from vsensor.calibration.teeth import learn_wheel_from_benches
from vsensor.errors import VsensorError
from vsensor.estimators.combustion import FitOptions, measure
from vsensor.io.atomic import save_json
from vsensor.io.bench import load_bench
from vsensor.io.engine import apply_learned_wheel, load_engine
from vsensor.signals.cad import default_wheel

__all__ = ["cmd_calibrate", "register"]


def cmd_calibrate(args) -> int:
    out = Path(args.output)
    if out.exists() and not args.force:
        raise FileExistsError(f"{out} already exists; refusing to overwrite (pass --force)")
    srcs = [Path(f) for f in args.files]
    if any(out.resolve() == s.resolve() for s in srcs):
        raise VsensorError(f"refusing to write the engine file to {out}: it is an input file")
    names = tuple(x.strip() for x in args.params.split(",") if x.strip()) if args.params else MECH_PARAMS
    bad = [n for n in names if n not in MECH_PARAMS]
    if bad:
        raise VsensorError(f"--params: unknown {bad}; choose from {', '.join(MECH_PARAMS)}")
    benches = [load_bench(s) for s in srcs]
    base = load_engine(args.engine) if args.engine else None
    spec = base.spec if base is not None else benches[0].spec
    wheel = args.wheel or _files_wheel(benches, srcs)
    t0 = time.perf_counter()
    identified = {}
    if not args.no_learn_wheel and all(len(b.inductive_edge_times) for b in benches):
        # the production wheel's teeth, learned from the crank signal of every file
        teeth = learn_wheel_from_benches(benches, "inductive")
        w = teeth.wheel
        identified["wheel"] = {
            "teeth": w.positions_per_rev, "missing": w.missing, "gap_end_deg": w.gap_end_deg,
            "tooth_offsets_deg": [round(float(x), 6) for x in teeth.offsets_deg],
            "sigma_deg": [round(float(x), 6) for x in teeth.sigma_deg],
            "unidentified_orders": list(teeth.unidentified_orders),
            "files": [str(s) for s in srcs], "quality": teeth.quality,
            "note": "tooth angle errors of the inductive wheel learned from its own edge times "
                    "(vsensor.calibration.teeth); applied by vsensor estimate --engine"}
        benches = [apply_learned_wheel(b, identified["wheel"], "the files") for b in benches]
    meas = [measure(b, wheel=wheel) for b in benches]
    cal = calibrate_mechanics(meas, spec, FitOptions(use_transducers=not args.no_transducers), names=names)
    dt = time.perf_counter() - t0
    doc = {"engine": cal.engine.to_dict(),
           "calibration": {"files": [str(s) for s in srcs], "transducers": not args.no_transducers,
                           "wheel": wheel, "factors": {k: {"factor": f, "sigma_log": s}
                                                       for k, (f, s) in cal.factors().items()},
                           "friction_factor": cal.friction_factor,
                           "loss_torques_nm": {f"{b.rpm:g} RPM {100 * b.load:g} %": L
                                               for b, L in zip(benches, cal.loss_torques)},
                           "time_s": dt, "nfev": cal.nfev}}
    if identified:
        doc["identified"] = identified
    save_json(out, doc, overwrite=args.force)
    if not args.quiet:
        print(f"wrote {out}: {len(srcs)} working points, {'with' if not args.no_transducers else 'without'} "
              f"transducers, {dt:.1f} s")
        for k, (f, s) in cal.factors().items():
            print(f"  {k:20s} x {f:.4f}  (1-sigma of the log {s:.4f})")
        print(f"  friction factor      x {cal.friction_factor:.3f}")
        if identified:
            wd = identified["wheel"]
            rms = (sum(x * x for x in wd["tooth_offsets_deg"]) / len(wd["tooth_offsets_deg"])) ** 0.5
            print(f"  inductive wheel      {wd['teeth']}-{wd['missing']} teeth learned: rms offset {rms:.3f} deg, "
                  f"orders not identified {wd['unidentified_orders']}")
            for q in wd["quality"]:
                print(f"  quality: {q['flag']}: {q['detail']}")
    return 0


def _files_wheel(benches, srcs) -> str:
    """The wheel every file has: the optical disk where all have it, else the inductive wheel."""
    kinds = {default_wheel(b) for b in benches}
    if len(kinds) == 1:
        return kinds.pop()
    if all(len(b.inductive_edge_times) for b in benches):
        return "inductive"
    raise VsensorError(f"the files do not share a wheel ({', '.join(str(s) for s in srcs)}): give --wheel")


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="identify the engine's mechanics from several bench files",
                              description=__doc__)
    p.add_argument("files", nargs="+", help="bench files (.npz), several working points")
    p.add_argument("-o", "--output", required=True, help="engine JSON file to write")
    p.add_argument("--engine", default=None, help="base engine JSON (default: the first bench file's)")
    p.add_argument("--no-transducers", action="store_true", help="do not use the recorded cylinder pressures")
    p.add_argument("--wheel", default=None, choices=("optical", "inductive"),
                   help="the wheel whose speed the mechanics are fitted to (default: the optical disk "
                        "where every file has it, else the inductive wheel)")
    p.add_argument("--no-learn-wheel", action="store_true",
                   help="do not learn the inductive wheel's tooth angles from the files")
    p.add_argument("--params", default=None, help=f"comma-separated subset of {','.join(MECH_PARAMS)}")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_calibrate)
