"""``vsensor batch``: estimate many recordings (a folder, globs or files) in parallel.

``vsensor batch PATH [PATH ...] -o SUMMARY.csv [--workers N] [--scheduler ADDRESS]
[--method combustion|rts|kalman|inverse] [--engine ENGINE.json|.toml] [--cylinder N|all]
[--others measured|model|motored] [--reference-cylinder N] [--wheel optical|inductive]
[--no-transducers] [--debias] [--crankshaft rigid|dynamic] [--no-per-cycle] [--force]``
runs the estimate (default: the engine's default method, as ``vsensor estimate``) and, by
default, the per-cycle estimates (IMEP, COV, the spread of CA50 over the cycles after the
combustion fit, misfire and imbalance detection) on every bench file, in local processes
(``--workers``, default all cores) or on a Dask distributed cluster (``--scheduler
tcp://host:8786``, needs ``pip install vsensor[dask]``), with a progress bar, and writes one
CSV row per file and cylinder. Every option means what it means for ``vsensor estimate
FILE``. A file that fails gets one row with its one-line error, and a file too short for
the per-cycle step keeps its cycle-averaged row with a ``quality`` note; the others go on.
The summary is written by the rule of every output: atomically, never over an input or an
input's truth file, never over an existing file without ``--force``, never over a file
another program created meanwhile.
"""

from __future__ import annotations

from pathlib import Path

from vsensor.cli import check_scheduler, check_workers
from vsensor.errors import VsensorError
from vsensor.estimators import registry
from vsensor.estimators.separation import CRANKSHAFTS, OTHERS
from vsensor.io.atomic import OutputPlan, plan_outputs
from vsensor.io.engine import load_engine
from vsensor.pipeline.batch import estimate_many, find_recordings, write_summary_csv

#: The method choices as the module docstring spells them (the registered names replace them).
_BUILTIN_CHOICES = "combustion|rts|kalman|inverse"

#: Most cylinders a ``--cylinder`` list may name (as the engine files' bound).
MAX_CYLINDER = 24

__all__ = ["cmd_batch", "run_many", "estimate_options", "register"]


def parse_cylinder_list(text):
    """``--cylinder`` of many recordings: None for ``all``, else the sorted cylinder numbers
    (each file's range is checked on that file)."""
    if text is None or str(text).strip().lower() == "all":
        return None
    try:
        cyls = sorted({int(x) for x in str(text).split(",") if x.strip()})
    except ValueError:
        raise VsensorError(f"--cylinder must be 'all' or cylinder numbers like 6 or 1,6; got {text!r}") from None
    if not cyls or any(not 1 <= c <= MAX_CYLINDER for c in cyls):
        raise VsensorError(f"--cylinder {text!r}: cylinders are numbered 1..n_cyl (at most {MAX_CYLINDER})")
    return cyls


def estimate_options(args, engine=None) -> dict:
    """The keyword arguments of :func:`vsensor.pipeline.batch.estimate_file` from the options
    of ``vsensor batch`` / ``vsensor estimate DIR`` (every option of ``estimate FILE``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.
    engine : vsensor.io.engine.EngineFile, optional
        The loaded ``--engine`` (its cylinder count bounds ``--cylinder``).

    Returns
    -------
    dict
        ``method``, ``others``, ``wheel``, ``engine``, ``cylinders``, ``reference_cylinder``,
        ``debias``, ``crankshaft``, ``transducers``.
    """
    cyls = parse_cylinder_list(getattr(args, "cylinder", None))
    if engine is not None and cyls is not None and max(cyls) > engine.spec.n_cyl:
        raise VsensorError(f"--cylinder {args.cylinder}: the engine of {engine.source} has cylinders "
                           f"1..{engine.spec.n_cyl}")
    ref = getattr(args, "reference_cylinder", None)
    if ref is not None and not 1 <= ref <= MAX_CYLINDER:
        raise VsensorError(f"--reference-cylinder {ref}: a cylinder number (1..n_cyl)")
    return {"method": args.method, "others": args.others, "wheel": args.wheel, "engine": engine,
            "cylinders": cyls, "reference_cylinder": ref, "debias": getattr(args, "debias", None),
            "crankshaft": getattr(args, "crankshaft", None),
            "transducers": False if getattr(args, "no_transducers", False) else None}


def run_many(paths, output, workers=None, scheduler=None, quiet: bool = False, plan=None, **kwargs) -> int:
    """Estimate ``paths`` (``vsensor.pipeline.batch.estimate_many`` with ``kwargs``), write the
    summary CSV ``output``, list the failed files; exit status 1 if any failed (shared by
    ``vsensor batch`` and ``vsensor estimate DIR``).

    Parameters
    ----------
    paths : list of Path
        The bench files.
    output : str or Path
        The summary CSV.
    workers : int, optional
        Local processes (1..256; default all cores).
    scheduler : str, optional
        A Dask scheduler address ``[tcp://]HOST:PORT``.
    quiet : bool
        Print nothing.
    plan : vsensor.io.atomic.OutputPlan, optional
        The write rule's plan made before the work (default: made here, without ``--force``).
    **kwargs
        Passed to :func:`vsensor.pipeline.batch.estimate_file`.

    Returns
    -------
    int
        0, or 1 if any file failed.
    """
    check_workers(workers)
    check_scheduler(scheduler)
    if not isinstance(plan, OutputPlan):
        plan = plan_outputs([output], inputs=paths, force=False, what="the summary")
    rows = estimate_many([str(p) for p in paths], workers=workers, scheduler=scheduler, progress=not quiet, **kwargs)
    write_summary_csv(rows, output, overwrite=plan)
    failed = [r for r in rows if r["status"] == "failed"]
    if not quiet:
        print(f"wrote {output}: {len(paths) - len(failed)} of {len(paths)} files estimated "
              "(one row per file and cylinder)")
        noted = {}
        for r in rows:
            if r.get("quality") and r["file"] not in noted:
                noted[r["file"]] = r["quality"]
        for f, q in noted.items():
            print(f"quality: {f}: {q}")
        for r in failed:
            print(f"failed: {r['file']}: {r['error']}")
    return 1 if failed else 0


def summary_plan(output, paths, engine_path, force: bool):
    """Check ``-o SUMMARY.csv`` before the work: a CSV name, not an input, not an existing
    file without ``force`` (:func:`vsensor.io.atomic.plan_outputs`).

    Parameters
    ----------
    output : str or Path
        The summary CSV.
    paths : list of Path
        The bench files (their truth files are inputs too).
    engine_path : str or None
        ``--engine``.
    force : bool
        ``--force``.

    Returns
    -------
    vsensor.io.atomic.OutputPlan
        The plan to write the summary with.
    """
    out = Path(output)
    if out.suffix.lower() != ".csv":
        raise VsensorError(f"-o {out}: many recordings write a summary table; give -o NAME.csv")
    return plan_outputs([out], inputs=[*paths, engine_path], force=force, what="the summary")


def cmd_batch(args) -> int:
    check_workers(args.workers)
    check_scheduler(args.scheduler)
    parse_cylinder_list(args.cylinder)  # every option checked before any file is looked at
    paths = [p for spec in args.paths for p in find_recordings(spec)]
    if not paths:
        raise VsensorError(f"{' '.join(args.paths)}: no bench files (*.npz) found")
    plan = summary_plan(args.output, paths, args.engine, args.force)
    engine = load_engine(args.engine) if args.engine else None  # one engine for every file
    return run_many(paths, args.output, args.workers, args.scheduler, args.quiet, plan=plan,
                    per_cycle=not args.no_per_cycle, **estimate_options(args, engine))


def add_estimate_options(p) -> None:
    """The options ``vsensor batch`` shares with ``vsensor estimate FILE``."""
    p.add_argument("--cylinder", default="all", help="'all' (default) or cylinder numbers, e.g. 6 or 1,6")
    p.add_argument("--engine", default=None, metavar="ENGINE",
                   help="engine file for every file (JSON or TOML, e.g. written by 'vsensor calibrate'); "
                        "default each bench file's")
    p.add_argument("--no-transducers", action="store_true",
                   help="combustion: do not use the recorded cylinder pressures (crank-angle sensor only)")
    p.add_argument("--reference-cylinder", type=int, default=None,
                   help="thesis methods with --others measured: the measured cylinder standing in for the others")
    p.add_argument("--debias", action="store_true", default=None,
                   help="thesis methods: remove the separated torque's constant bias (beyond the thesis)")
    p.add_argument("--crankshaft", default=None, choices=CRANKSHAFTS,
                   help="thesis methods: separation model, 'rigid' (Eq. 5.3, default) or 'dynamic'")


def register(subparsers) -> None:
    p = subparsers.add_parser("batch", help="estimate many recordings in parallel (local or Dask)",
                              description=__doc__.split("\n\n")[1].replace(_BUILTIN_CHOICES, "|".join(registry.names())))
    p.add_argument("paths", nargs="+", help="bench files, folders or glob patterns")
    p.add_argument("-o", "--output", required=True, help="summary CSV to write (NAME.csv)")
    p.add_argument("--workers", type=int, default=None, help="local processes, 1..256 (default: all cores)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address [tcp://]HOST:PORT (default: local processes)")
    p.add_argument("--method", default=None, choices=registry.names(),
                   help=registry.describe_methods("default: the engine's default, the combustion fit for the DC13"))
    p.add_argument("--others", default=None, choices=OTHERS,
                   help="thesis methods: the other cylinders' pressures (default measured if a transducer is "
                        "recorded, else model, as 'vsensor estimate')")
    p.add_argument("--wheel", default=None, choices=("optical", "inductive"),
                   help="crank-angle sensor (default: optical if recorded, else inductive, as 'vsensor estimate')")
    add_estimate_options(p)
    p.add_argument("--no-per-cycle", action="store_true", help="skip the per-cycle estimates")
    p.add_argument("--force", action="store_true", help="overwrite an existing summary (never an input)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_batch)
