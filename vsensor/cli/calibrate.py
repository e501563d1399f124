"""``vsensor calibrate FILES... -o ENGINE.json [--engine BASE.json] [--no-transducers]
[--wheel optical|inductive] [--params NAME,...] [--force]``: the mechanical self-calibration
(:func:`vsensor.calibration.mechanics.calibrate_mechanics`) jointly over several bench
files, written as an engine JSON file (``EngineSpec.to_dict`` under ``"engine"``, with the
identified factors, their 1-σ and the inputs under ``"calibration"``) that
``vsensor estimate --engine ENGINE.json`` reads. Never overwrites without ``--force``."""

from __future__ import annotations

import time
from pathlib import Path

from vsensor.calibration.mechanics import MECH_PARAMS, calibrate_mechanics
from vsensor.errors import VsensorError
from vsensor.estimators.combustion import FitOptions, measure
from vsensor.io.atomic import save_json
from vsensor.io.bench import load_bench
from vsensor.io.engine import load_engine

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
    if args.engine:
        spec = load_engine(args.engine).spec
    else:
        spec = benches[0].spec
    t0 = time.perf_counter()
    meas = [measure(b, wheel=args.wheel) for b in benches]
    cal = calibrate_mechanics(meas, spec, FitOptions(use_transducers=not args.no_transducers), names=names)
    dt = time.perf_counter() - t0
    doc = {"engine": cal.engine.to_dict(),
           "calibration": {"files": [str(s) for s in srcs], "transducers": not args.no_transducers,
                           "wheel": args.wheel, "factors": {k: {"factor": f, "sigma_log": s}
                                                            for k, (f, s) in cal.factors().items()},
                           "friction_factor": cal.friction_factor,
                           "loss_torques_nm": {f"{b.rpm:g} RPM {100 * b.load:g} %": L
                                               for b, L in zip(benches, cal.loss_torques)},
                           "time_s": dt, "nfev": cal.nfev}}
    save_json(out, doc, overwrite=args.force)
    if not args.quiet:
        print(f"wrote {out}: {len(srcs)} working points, {'with' if not args.no_transducers else 'without'} "
              f"transducers, {dt:.1f} s")
        for k, (f, s) in cal.factors().items():
            print(f"  {k:20s} x {f:.4f}  (1-sigma of the log {s:.4f})")
        print(f"  friction factor      x {cal.friction_factor:.3f}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="identify the engine's mechanics from several bench files",
                              description=__doc__)
    p.add_argument("files", nargs="+", help="bench files (.npz), several working points")
    p.add_argument("-o", "--output", required=True, help="engine JSON file to write")
    p.add_argument("--engine", default=None, help="base engine JSON (default: the first bench file's)")
    p.add_argument("--no-transducers", action="store_true", help="do not use the recorded cylinder pressures")
    p.add_argument("--wheel", default="optical", choices=("optical", "inductive"))
    p.add_argument("--params", default=None, help=f"comma-separated subset of {','.join(MECH_PARAMS)}")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_calibrate)
