"""``vsensor estimate`` and ``vsensor score``: every cylinder's pressure and combustion
parameters from a bench file, and their errors against the measured (and, for synthetic
files, the true) pressures.

``vsensor estimate FILE -o OUT [--cylinder N|all] [--method combustion|rts|kalman|inverse]
[--engine ENGINE.json|.toml] [--no-transducers] [--others measured|model|motored] [--reference-cylinder N]
[--wheel optical|inductive] [--debias] [--crankshaft rigid|dynamic] [--per-cycle] [--force]`` writes OUT,
an ``.npz`` estimate file (format: book, "The estimate file"): the estimated pressure trace
of each cylinder with its 1-σ uncertainty and validity mask, and a per-cylinder summary
(net and gross IMEP, peak pressure and its location, CA10/CA50/CA90, burn duration; with
the default ``combustion`` method each with its 1-σ, and the Wiebe parameters). OUT is written atomically,
never over an existing file without ``--force``, and never over an input: the bench file
or its truth file or the ``--engine`` file (refused even with ``--force``), never over a
file another program created while it ran. FILE may also be a folder or a glob
pattern: every bench file in it is estimated in parallel (``--workers``, or a Dask cluster
with ``--scheduler``, as ``vsensor batch``), with every option above, and ``-o NAME.csv``
gets one summary row per file and cylinder (the per-cycle columns always), a failed file
one row with its error.

``vsensor score FILE OUT [--json] [--any-source]`` prints the errors of OUT against FILE's measured
pressures (cylinders with a transducer; for a ``--per-cycle`` estimate also per cycle:
IMEP, CA50, Pmax and its location against each firing of the recorded trace, pegged) and, if FILE has a truth file beside it, against
the true pressures (RMSE in the compression 300–355° and expansion 370–490° windows of
cylinder 6, shifted for other cylinders; peak pressure and its location) and the combustion
errors (net IMEP in % and bar, CA50, Pmax in %, its location, RMSE −60…+120° in % of the
reference peak). The JSON has no NaN: a value that cannot be computed is null, with the
reason under ``null_reasons``. FILE must be the bench file OUT was made from (the
estimate's ``source_sha256``), unless ``--any-source``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

from vsensor._book.views import pressure_table
from vsensor.cli import check_scheduler, check_workers
from vsensor.cli.batch import estimate_options, parse_cylinder_list, run_many, summary_plan
from vsensor.errors import VsensorError
from vsensor.estimators import registry
from vsensor.estimators.separation import CRANKSHAFTS, OTHERS
from vsensor.evaluation.scoring import score_estimate
from vsensor.io import engine as engine_files
from vsensor.io.atomic import plan_outputs
from vsensor.io.bench import load_bench_sha256
from vsensor.io.estimate import load_estimate, save_estimate
from vsensor.io.plausibility import require_processable
from vsensor.pipeline.batch import find_recordings, per_cycle_arrays
from vsensor.pipeline.bench import default_method, estimate_bench
from vsensor.spec import EngineSpec

#: The method choices as the module docstring spells them (the registered names replace them).
_BUILTIN_CHOICES = "combustion|rts|kalman|inverse"

__all__ = [
    "parse_cylinders",
    "inputs_text",
    "assumed_line",
    "cmd_estimate",
    "cmd_score",
    "register",
]


def parse_cylinders(text, n_cyl: int):
    """``--cylinder`` value: ``all`` or a comma-separated list of cylinder numbers."""
    if text is None or str(text).lower() == "all":
        return list(range(1, n_cyl + 1))
    try:
        cyls = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise VsensorError(f"--cylinder must be 'all' or cylinder numbers like 6 or 1,6; got {text!r}") from None
    bad = [c for c in cyls if not 1 <= c <= n_cyl]
    if bad or not cyls:
        raise VsensorError(f"--cylinder {text!r}: cylinders must lie in 1..{n_cyl}")
    return sorted(set(cyls))


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _estimate_many(args) -> int:
    """``vsensor estimate DIR|GLOB -o SUMMARY.csv``: every bench file, as ``vsensor batch``,
    with every option of ``estimate FILE`` (``--per-cycle`` is the default here: the summary
    always has the per-cycle columns)."""
    check_workers(args.workers)
    check_scheduler(args.scheduler)
    parse_cylinder_list(args.cylinder)
    paths = find_recordings(args.file)
    if not paths:
        raise VsensorError(f"{args.file}: no bench files (*.npz) found")
    plan = summary_plan(args.output, paths, args.engine, args.force)
    engine = engine_file(args.engine) if args.engine else None  # one engine for every file
    return run_many(paths, Path(args.output), args.workers, args.scheduler, args.quiet, plan=plan,
                    per_cycle=True, **estimate_options(args, engine))


def cmd_estimate(args) -> int:
    if Path(args.file).is_dir() or any(ch in args.file for ch in "*?["):  # many recordings
        return _estimate_many(args)
    src = Path(args.file)
    out = Path(args.output)
    if not out.name.endswith(".npz"):
        out = out.with_name(out.name + ".npz")
    if args.workers is not None or args.scheduler is not None:
        raise VsensorError("--workers and --scheduler spread many recordings (a folder or glob); "
                           f"{src} is one file")
    # the write rule (vsensor.io.atomic): never over an input or its truth file, never over an
    # existing file without --force, never over a file created meanwhile
    plan = plan_outputs([out], inputs=[src, args.engine], force=args.force, what="the estimate")
    bench, digest = load_bench_sha256(src)  # the file read once: its SHA-256 from the same bytes
    require_processable(bench, args.wheel)
    engine = engine_file(args.engine) if args.engine else None  # its spec and learned wheel
    cyls = parse_cylinders(args.cylinder, bench.spec.n_cyl)
    method = args.method or default_method(engine.spec if engine is not None else bench.spec)
    ref = args.reference_cylinder
    if ref is not None and ref not in bench.pressure:
        raise VsensorError(f"--reference-cylinder {ref}: {src} has cylinder pressures "
                           f"{sorted(bench.pressure) or 'none'} (without a transducer use --others model)")
    result = estimate_bench(bench, cylinders=cyls, method=method, others=args.others, wheel=args.wheel,
                            progress=not args.quiet, debias=args.debias, crankshaft=args.crankshaft,
                            reference_cylinder=ref, engine=engine,
                            transducers=False if args.no_transducers else None)
    registry.with_engine_defaults(result, engine, bench)  # the given engine file's defaulted fields
    a = result.assumptions
    quality = list(result.quality)
    meta = {"method": result.method, "wheel": a["wheel"],
            "engine_file": str(args.engine) if args.engine else None,
            "assumed_channels": a["channels"],
            "inputs_used": a.get("inputs_used") or {}, "assumed": a.get("assumed") or [],
            "engine_defaults": bench.meta.get("engine_defaults") or {},
            "source": str(src), "source_sha256": digest,
            "setpoint": {"speed_rpm": bench.rpm, "load_frac": bench.load},
            "warnings": list(bench.warnings), "quality": quality}
    meta.update(registry.options_meta(result))  # the method's own keys (others, transducers …)
    extra = None
    if getattr(args, "per_cycle", False):  # per-cycle IMEP, misfires, imbalance
        extra, meta["per_cycle"] = per_cycle_arrays(bench, result, wheel=a["wheel"])
    save_estimate(out, result, meta, overwrite=plan, **({"extra_arrays": extra} if extra else {}))
    if not args.quiet:
        print(f"wrote {out}: method {result.method}, wheel {a['wheel']}"
              + (f", others {meta['others']}" if "others" in meta else "")
              + (f", reference cylinder {a['reference_cylinder']}" if a.get("reference_cylinder") else ""))
        print(inputs_text(a.get("inputs_used") or {}))
        if not a.get("assumed"):  # an estimator that does not describe its assumptions
            for ch, text in a["channels"].items():
                print(f"assumed ({ch} not recorded): {text}")
        for entry in a.get("assumed") or []:
            print(assumed_line(entry))
        for w in bench.warnings:
            print(f"warning: {w}")
        for q in quality:
            if q.get("flag") != "uncertain":
                print(f"quality: {q['flag']}: {q['detail']}")
        print(combustion_table(result.summary))
        for q in quality:
            if q.get("flag") == "uncertain":
                print(f"warning: {q['detail']}")
        if result.calibration:
            cal = result.calibration
            ident = cal["identified_from_this_recording"]
            print(f"calibrated from this recording ({cal['inputs']}): loss torque "
                  f"{ident['loss_torque_nm']:.1f} N m (nominal model {ident['loss_torque_nominal_nm']:.1f}), "
                  f"p_IVC factor {ident['c_ivc']:.3f}, gamma_c {ident['gamma_c']:.3f}, gamma_e {ident['gamma_e']:.3f}; "
                  f"load side {cal['load_side']}")
    return 0


def engine_file(path) -> engine_files.EngineFile:
    """The engine file of ``--engine``, through the one loader :func:`vsensor.io.engine.load_engine`.

    Parameters
    ----------
    path : str or Path
        A JSON or TOML engine file: a user's description (nothing taken from the DC13
        preset unless asked for) or a complete ``EngineSpec.to_dict`` (e.g. written by
        ``vsensor calibrate``, possibly under an ``"engine"`` key beside its report, with the
        wheel it learned); or a bench file (``.npz``) whose engine is taken.

    Returns
    -------
    vsensor.io.engine.EngineFile
        The engine (SI units) and what the file says was identified.

    Raises
    ------
    VsensorError
        A missing or invalid engine file (naming the file and the field).
    """
    return engine_files.load_engine(Path(path))


def load_engine(path) -> EngineSpec:
    """The engine of ``--engine`` (:func:`engine_file`), its spec only.

    Parameters
    ----------
    path : str or Path
        As :func:`engine_file`.

    Returns
    -------
    EngineSpec
        The engine (SI units).
    """
    return engine_file(path).spec


def _pm(v, s, scale=1.0, fmt="{:.2f}"):
    if v is None:
        return "n/a"
    txt = fmt.format(v / scale)
    if s is not None:
        txt += " ±" + fmt.format(s / scale)
    return txt


def combustion_table(summary: dict) -> str:
    """The per-cylinder table of ``vsensor estimate`` (values ± 1-σ where known)."""
    head = (f"{'cyl':>3s} {'IMEP net [bar]':>15s} {'IMEP gross':>13s} {'p_max [bar]':>13s} {'at [deg]':>12s} "
            f"{'CA10':>6s} {'CA50 [deg]':>12s} {'CA90':>6s} {'burn [deg]':>10s}  Wiebe start/dur/shape/kJ")
    lines = [head]
    for c, s in summary.items():
        sg = s.get("sigma") or {}
        w = s.get("wiebe")
        wt = " ".join(f"{w[k]:.2f}" for k in w) if w else ""
        lines.append(f"{c:3d} {_pm(s['imep_pa'], sg.get('imep_net_pa'), 1e5):>15s} "
                     f"{_pm(s.get('imep_gross_pa'), sg.get('imep_gross_pa'), 1e5):>13s} "
                     f"{_pm(s['p_max_pa'], sg.get('p_max_pa'), 1e5, '{:.1f}'):>13s} "
                     f"{_pm(s['theta_max_deg'], sg.get('theta_max_deg'), 1.0, '{:.1f}'):>12s} "
                     f"{_pm(s.get('ca10_deg'), None, 1.0, '{:.1f}'):>6s} "
                     f"{_pm(s.get('ca50_deg'), sg.get('ca50_deg'), 1.0, '{:.1f}'):>12s} "
                     f"{_pm(s.get('ca90_deg'), None, 1.0, '{:.1f}'):>6s} "
                     f"{_pm(s.get('burn_duration_deg'), None, 1.0, '{:.1f}'):>10s}  {wt}")
    return "\n".join(lines)


def inputs_text(inputs: dict) -> str:
    """The ``inputs used`` lines of ``vsensor estimate``: one per input of
    ``BenchEstimate.assumptions["inputs_used"]``.

    Parameters
    ----------
    inputs : dict
        Input → ``{"used", "source", "detail", ...}``
        (:func:`vsensor.estimators.registry.describe_inputs`).

    Returns
    -------
    str
        ``"inputs used:"`` and one indented line per input (what it is, whether it was used,
        where it came from); empty for no inputs.
    """
    if not inputs:
        return ""
    lines = ["inputs used:"]
    for name, d in inputs.items():
        state = "used" if d.get("used") else "not used"
        text = f"  {name}: {state}, {d.get('source', '')}"
        if d.get("detail") and d.get("detail") != d.get("source"):
            text += f" — {d['detail']}"
        if name == "crank_wheel" and d.get("phase_from"):
            text += f"; 720 deg phase from {d['phase_from']}"
        lines.append(text)
    return "\n".join(lines)


def assumed_line(entry: dict) -> str:
    """One printed line of an assumed value
    (:func:`vsensor.estimators.registry.assumed_entry`).

    Parameters
    ----------
    entry : dict
        ``{"what", "value", "source"}`` (value as text with its unit).

    Returns
    -------
    str
        ``"assumed (CHANNEL not recorded): …"`` for a substituted channel, else
        ``"assumed: WHAT = VALUE (SOURCE)"``.
    """
    src = str(entry.get("source", ""))
    if src.startswith(f"assumed ({entry.get('what')} not recorded)"):
        return src
    return f"assumed: {entry.get('what')} = {entry.get('value')} ({src})"


def _no_nan(obj):
    """JSON-safe copy: NaN/inf (an empty window) become null."""
    if isinstance(obj, dict):
        return {str(k): _no_nan(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_no_nan(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def check_source(bench_path, estimate_path) -> None:
    """Refuse to score an estimate against a bench file it was not made from: the estimate
    file's ``source_sha256`` against the bench file's SHA-256 (an estimate file without one
    is not checked).

    Parameters
    ----------
    bench_path : str or Path
        The bench file given to ``vsensor score``.
    estimate_path : str or Path
        The estimate file.

    Raises
    ------
    VsensorError
        The digests differ.
    """
    meta = load_estimate(estimate_path)["meta"] or {}
    want = meta.get("source_sha256")
    if not isinstance(want, str) or not want:
        return
    got = _sha256(Path(bench_path))
    if got != want:
        raise VsensorError(f"{estimate_path} was estimated from {meta.get('source', 'another file')} "
                           f"(sha256 {want[:12]}...), not from {bench_path} (sha256 {got[:12]}...): score it "
                           "against the bench file it was made from, or pass --any-source")


def cmd_score(args) -> int:
    if not getattr(args, "any_source", False):
        check_source(args.file, args.estimate)
    res = score_estimate(args.file, args.estimate)
    if args.json:
        json.dump(_no_nan(res), sys.stdout, indent=2, default=float)
        print()
        return 0
    print(f"estimate {res['estimate']} (method {res['method']}) vs {res['bench']}")
    for key, ref, cov in (("per_cycle", "the truth", "COV true"),
                          ("per_cycle_measured", "the measured pressure (pegged transducer)", "COV meas")):
        if not res.get(key):
            continue
        print(f"\nper-cycle IMEP against {ref} (% of its mean IMEP; COV in %)")
        print(f"{'cyl':>3s} {'n':>4s} {'rms %':>6s} {'max %':>6s} {'COV est':>7s} {cov:>8s}")
        for c, e in res[key].items():
            print(f"{c:>3} {e['n']:4d} {e['rms_pct']:6.2f} {e['max_pct']:6.2f} {e['cov_est_pct']:7.2f} "
                  f"{e['cov_true_pct']:8.2f}")
        rows = [(c, e) for c, e in res[key].items() if "ca50_rms_deg" in e]
        if rows:  # the combustion path: CA50, peak pressure and its location per cycle too
            print(f"\nper-cycle combustion against {ref} (rms over the cycles)")
            print(f"{'cyl':>3s} {'CA50 [deg]':>10s} {'Pmax [%]':>9s} {'loc [deg]':>9s} {'r IMEP':>7s} {'r CA50':>7s}")
            for c, e in rows:
                print(f"{c:>3} {e['ca50_rms_deg']:10.2f} {e.get('p_max_rms_pct', math.nan):9.2f} "
                      f"{e.get('theta_max_rms_deg', math.nan):9.2f} {e.get('imep_corr', math.nan):7.2f} "
                      f"{e['ca50_corr']:7.2f}")
    for ref in ("measured", "truth"):
        rows = [(f"cylinder {c}", r[ref]) for c, r in res["cylinders"].items() if r[ref] is not None]
        if rows:
            print()
            print(pressure_table(rows, title=f"against the {ref} pressure "
                                 + ("(pegged transducer)" if ref == "measured" else f"({res['truth']})")))
    for ref in ("measured", "truth"):
        rows = [(c, r[ref]["combustion"]) for c, r in res["cylinders"].items() if r[ref] is not None]
        if rows:
            print()
            print(f"combustion errors against the {ref} pressure (estimate - reference)")
            print(f"{'cyl':>3s} {'IMEP [%]':>9s} {'IMEP [bar]':>10s} {'CA50 [deg]':>10s} {'Pmax [%]':>9s} "
                  f"{'loc [deg]':>9s} {'RMSE [%]':>9s}")
            f = lambda v, fmt: "n/a" if v is None else fmt.format(v)  # noqa: E731
            for c, e in rows:
                print(f"{c:>3} {f(e['imep_error_pct'], '{:.2f}'):>9s} {f(e['imep_error_bar'], '{:.3f}'):>10s} "
                      f"{f(e['ca50_error_deg'], '{:.2f}'):>10s} {f(e['p_max_error_pct'], '{:.2f}'):>9s} "
                      f"{f(e['theta_max_error_deg'], '{:.2f}'):>9s} {f(e['rmse_pct'], '{:.2f}'):>9s}")
    if all(r["measured"] is None and r["truth"] is None for r in res["cylinders"].values()):
        print("no reference pressure for the estimated cylinders (no transducer, no truth file)")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("estimate", help="estimate cylinder pressures from the crank-angle sensor",
                              description=__doc__.split("\n\n")[1].replace(_BUILTIN_CHOICES, "|".join(registry.names())))
    p.add_argument("file", help="bench file (.npz); or a folder or glob pattern of them (then -o NAME.csv: one "
                                "summary row per file and cylinder, as 'vsensor batch')")
    p.add_argument("-o", "--output", required=True, help="estimate file to write (.npz), or the summary (.csv)")
    p.add_argument("--workers", type=int, default=None,
                   help="folder/glob: local processes (default: all cores)")
    p.add_argument("--scheduler", default=None,
                   help="folder/glob: a Dask scheduler address instead of local processes (pip install vsensor[dask])")
    p.add_argument("--cylinder", default="all", help="'all' (default) or cylinder numbers, e.g. 6 or 1,6")
    p.add_argument("--method", default=None, choices=registry.names(), help=registry.describe_methods())
    p.add_argument("--engine", default=None, metavar="ENGINE",
                   help="engine file to use, JSON or TOML (a user's engine file, or one written by 'vsensor "
                        "calibrate'); default the bench file's")
    p.add_argument("--no-transducers", action="store_true",
                   help="combustion: do not use the recorded cylinder pressures (crank-angle sensor only)")
    p.add_argument("--others", default=None, choices=OTHERS,
                   help="thesis methods: what the separation assumes about the other cylinders' pressures "
                        "(measured: the reference cylinder's transducer shifted, the thesis; model: "
                        "transducer-free; motored: transducer-free without combustion; default measured if a "
                        "transducer is recorded, else model)")
    p.add_argument("--reference-cylinder", type=int, default=None,
                   help="measured cylinder that stands in for the others with --others measured "
                        "(default 6 if measured, else the lowest measured)")
    p.add_argument("--wheel", default=None, choices=("optical", "inductive"),
                   help="crank-angle sensor (default: optical if recorded, else inductive)")
    p.add_argument("--debias", action="store_true", default=None,
                   help="thesis methods: remove the separated torque's constant bias found on the gas exchange (beyond the thesis)")
    p.add_argument("--crankshaft", default=None, choices=CRANKSHAFTS,
                   help="thesis methods: separation model, 'rigid' (the thesis, Eq. 5.3, default) or 'dynamic' "
                        "(harmonic inversion of the 9-DOF model, beyond the thesis)")
    p.add_argument("--per-cycle", action="store_true",
                   help="also per-cycle results of every cylinder (percycle_* keys): with the combustion method "
                        "IMEP, CA50, peak pressure and its location with 1-sigma, else IMEP; COV, misfire and "
                        "imbalance flags")
    p.add_argument("--force", action="store_true", help="overwrite an existing OUT (never an input)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_estimate)

    s = subparsers.add_parser("score", help="errors of an estimate file against measured / true pressures")
    s.add_argument("file", help="bench file the estimate was made from")
    s.add_argument("estimate", help="estimate file written by 'vsensor estimate'")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("--any-source", action="store_true",
                   help="score even if FILE is not the bench file the estimate was made from (its SHA-256 "
                        "differs from the estimate's source_sha256)")
    s.set_defaults(func=cmd_score)
