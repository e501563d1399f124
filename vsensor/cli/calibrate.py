"""``vsensor calibrate FILES... -o ENGINE.json [--engine BASE.json] [--no-transducers]
[--wheel optical|inductive] [--no-learn-wheel] [--params NAME,...] [--load-side always|missing|never]
[--force]``: the mechanical self-calibration
(:func:`vsensor.calibration.mechanics.calibrate_mechanics`) jointly over several bench
files, written as an engine JSON file (``EngineSpec.to_dict`` under ``"engine"``, with the
identified factors, their 1-σ and the inputs under ``"calibration"``) that
``vsensor estimate --engine ENGINE.json`` reads. Where the files record the inductive wheel
its tooth angles are learned from them too (``"identified"."wheel"``,
:mod:`vsensor.calibration.teeth`), and ``estimate --engine`` applies them. From two files on,
the identified loss torques [N m] are fitted over speed and brake torque
(``"identified"."loss_map"``), the combustion fit's loss-torque prior with that engine file; with the files' transducers, the
combustion fit's engine priors (Wiebe shape, trapping factor, exponents) are learned from their fits
(``"identified"."combustion_priors"``, :func:`vsensor.pipeline.calibrate.learn_combustion_priors`), the
harmonic limit up to which the calibrated shaft is trusted is chosen on them
(``"identified"."harmonics"``, :func:`vsensor.pipeline.calibrate.select_harmonic_limit`), and the
factors by which a crank-only estimate's 1-σ falls short of its error there are measured too
(``"identified"."sigma_scale"``, :func:`vsensor.pipeline.calibrate.sigma_scales`), and
``estimate --engine`` widens the crank-only 1-σ by them. A minimal load side (a coupling and one
driven inertia) is identified where it brings the crank-only estimates closer to the
transducers than the described load side, or than the shaft ending at the flywheel where none
is described (``"identified"."load_side"`` and the engine's ``load`` entry; ``--load-side
missing`` seeks one only where none is described, ``never`` not at all). The files must be at least two
different working points of one engine (and ``--engine`` of the same layout). The engine
file is written by the rule of every output: atomically, never over an input, an input's
truth file or the ``--engine`` file, never over an existing file without ``--force``, never
over a file another program created meanwhile."""

from __future__ import annotations

import hashlib
from pathlib import Path

from vsensor.calibration.mechanics import MECH_PARAMS
from vsensor.errors import VsensorError
from vsensor.io.atomic import plan_outputs, save_json
from vsensor.io.bench import load_bench
from vsensor.io.engine import load_engine
from vsensor.pipeline.calibrate import IDENTIFY_LOAD, calibrate_engine, load_side_text

__all__ = ["SAME_ENGINE", "check_inputs", "cmd_calibrate", "register"]


#: The engine fields every recording of one calibration must share (and a base --engine).
SAME_ENGINE = ("n_cyl", "bore", "stroke", "conrod_length", "compression_ratio", "firing_order", "tdc_deg")


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_inputs(srcs, benches, base=None) -> None:
    """Refuse inputs that cannot be one calibration: fewer than two working points, a file
    given twice (the same file by another name, or a copy of it), recordings of different
    engines, or a base engine of another layout.

    Parameters
    ----------
    srcs : list of Path
        The bench files as given.
    benches : list of BenchData
        Their content.
    base : vsensor.io.engine.EngineFile, optional
        ``--engine``.

    Raises
    ------
    VsensorError
        Naming the files and what differs.
    """
    if len(srcs) < 2:
        raise VsensorError(f"{srcs[0] if srcs else 'no file'}: calibrate identifies the mechanics jointly over "
                           "several working points; give at least two bench files")
    seen = {}
    for s in srcs:
        key = _digest(s)
        if key in seen:
            raise VsensorError(f"{s} and {seen[key]} are the same recording; give each working point once")
        seen[key] = s
    ref = {k: benches[0].spec.to_dict()[k] for k in SAME_ENGINE}
    for s, b in zip(srcs[1:], benches[1:]):
        d = b.spec.to_dict()
        diff = [k for k in SAME_ENGINE if d[k] != ref[k]]
        if diff:
            raise VsensorError(f"{s} and {srcs[0]} are recordings of different engines ({', '.join(diff)} "
                               "differ): calibrate one engine at a time")
    if base is not None:
        d = base.spec.to_dict()
        diff = [k for k in ("n_cyl", "firing_order", "tdc_deg") if d[k] != ref[k]]
        if diff:
            raise VsensorError(f"--engine {base.source}: its {', '.join(diff)} differ from the recordings' engine "
                               f"({base.spec.n_cyl} against {ref['n_cyl']} cylinders); give the engine they "
                               "were recorded on")


def cmd_calibrate(args) -> int:
    out = Path(args.output)
    srcs = [Path(f) for f in args.files]
    # the write rule (vsensor.io.atomic): never over an input, its truth file or --engine,
    # never over an existing file without --force, never over a file created meanwhile
    plan = plan_outputs([out], inputs=[*srcs, args.engine], force=args.force, what="the engine file")
    names = tuple(x.strip() for x in args.params.split(",") if x.strip()) if args.params else MECH_PARAMS
    bad = [n for n in names if n not in MECH_PARAMS]
    if bad:
        raise VsensorError(f"--params: unknown {bad}; choose from {', '.join(MECH_PARAMS)}")
    if len(srcs) < 2:
        check_inputs(srcs, [])
    benches = [load_bench(s) for s in srcs]
    base = load_engine(args.engine) if args.engine else None
    check_inputs(srcs, benches, base)
    res = calibrate_engine(benches, engine=base, wheel=args.wheel, transducers=not args.no_transducers,
                           names=names, learn_wheel=not args.no_learn_wheel, sources=srcs,
                           identify_load=args.load_side)
    doc = res.document(benches)
    save_json(out, doc, overwrite=plan)
    cal, dt, identified = res.mechanics, res.time_s, res.learned_wheel()
    if not args.quiet:
        print(f"wrote {out}: {len(srcs)} working points, {'with' if not args.no_transducers else 'without'} "
              f"transducers, {dt:.1f} s")
        for k, (f, s) in cal.factors().items():
            print(f"  {k:20s} x {f:.4f}  (1-sigma of the log {s:.4f})")
        print(f"  friction factor      x {cal.friction_factor:.3f}")
        if identified:
            rms = (sum(x * x for x in identified["tooth_offsets_deg"]) / len(identified["tooth_offsets_deg"])) ** 0.5
            print(f"  inductive wheel      {identified['teeth']}-{identified['missing']} teeth learned: rms offset "
                  f"{rms:.3f} deg, orders not identified {identified['unidentified_orders']}")
            for q in identified["quality"]:
                print(f"  quality: {q['flag']}: {q['detail']}")
        lmap = (doc.get("identified") or {}).get("loss_map")
        if lmap:
            coefs = ", ".join(f"{c['name']} = {c['value']:.4g} +/- {c['sigma']:.2g} {c['unit']}"
                              for c in lmap["coefficients"].values())
            print(f"  loss map             {lmap['model']}: {coefs}")
            print(f"                       residual rms {lmap['residual_rms_nm']:.1f} N m, prior 1-sigma "
                  f"{max(lmap['sigma_nm'], lmap['sigma_floor_nm']):.1f} N m, {lmap['speed_range_rpm'][0]:.0f}-"
                  f"{lmap['speed_range_rpm'][1]:.0f} RPM, {lmap['brake_torque_range_nm'][0]:.0f}-"
                  f"{lmap['brake_torque_range_nm'][1]:.0f} N m, {len(lmap['points'])} points")
        else:
            print("  loss map             none (the nominal loss models stay the prior)")
        pri = (doc.get("identified") or {}).get("combustion_priors")
        if pri:
            print("  combustion priors    " + ", ".join(f"{k} {m:.3g} +/- {sd:.2g}" for k, (m, sd) in pri["priors"].items())
                  + f" (learned on {len(pri['points'])} points' transducers)")
        hl = (doc.get("identified") or {}).get("harmonics")
        if hl:
            lim = "every harmonic" if hl["f_max_hz"] is None else \
                f"harmonics up to {hl['f_max_hz']:.0f} Hz ({hl['ratio']:g} x the first mode, {hl['first_mode_hz']:.0f} Hz)"
            every = next((r for r in hl["scores"] if r["ratio"] is None), None)  # a lower limit may fit them all
            against = "" if every is None else f" against {every['score']:.3f} with every harmonic"
            print(f"  harmonic limit       {lim}: score {min(r['score'] for r in hl['scores']):.3f}{against}")
        ls = (doc.get("identified") or {}).get("load_side")
        if ls:
            print(f"  load side            {load_side_text(ls)}")
        scales = (doc.get("identified") or {}).get("sigma_scale") or {}
        for wheel, entry in scales.items():
            fac = ", ".join(f"{k} x {f:.2f}" for k, f in entry["scale"].items())
            print(f"  crank-only 1-sigma   {wheel}: {fac} ({entry['n']} instrumented cylinders)")
        if not scales:
            print("  crank-only 1-sigma   not widened (no transducers to measure the model error with)")
    return 0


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
    p.add_argument("--load-side", default="always", choices=IDENTIFY_LOAD,
                   help="seek a minimal load side (a coupling and one driven inertia) on the transducers: for every "
                        "engine, also against a described one (always, the default), only where the engine file "
                        "describes none (missing), or never")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_calibrate)
