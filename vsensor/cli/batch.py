"""``vsensor batch``: estimate many recordings (a folder, globs or files) in parallel.

``vsensor batch PATH [PATH ...] -o SUMMARY.csv [--workers N] [--scheduler ADDRESS]
[--method combustion|rts|kalman|inverse] [--others measured|model|motored] [--wheel optical|inductive]
[--no-per-cycle]`` runs the estimate (default: the engine's default method, as ``vsensor
estimate``) and, by default, the per-cycle estimates (IMEP, COV, the spread of CA50 over
the cycles after the combustion fit, misfire and imbalance detection) on every bench file, in local processes (``--workers``, default
all cores) or on a Dask distributed cluster (``--scheduler tcp://host:8786``, needs
``pip install vsensor[dask]``), with a progress bar, and writes one CSV row per file and
cylinder. A file that fails gets one row with its one-line error; the others go on.
"""

from __future__ import annotations

from vsensor.estimators import registry
from vsensor.estimators.separation import OTHERS
from vsensor.pipeline.batch import estimate_many, find_recordings, write_summary_csv

#: The method choices as the module docstring spells them (the registered names replace them).
_BUILTIN_CHOICES = "combustion|rts|kalman|inverse"

__all__ = ["cmd_batch", "run_many", "register"]


def run_many(paths, output, workers=None, scheduler=None, quiet: bool = False, **kwargs) -> int:
    """Estimate ``paths`` (``vsensor.pipeline.batch.estimate_many`` with ``kwargs``), write the
    summary CSV ``output``, list the failed files; exit status 1 if any failed (shared by
    ``vsensor batch`` and ``vsensor estimate DIR``)."""
    rows = estimate_many([str(p) for p in paths], workers=workers, scheduler=scheduler, progress=not quiet, **kwargs)
    write_summary_csv(rows, output)
    failed = [r for r in rows if r["status"] == "failed"]
    if not quiet:
        print(f"wrote {output}: {len(paths) - len(failed)} of {len(paths)} files estimated "
              "(one row per file and cylinder)")
        for r in failed:
            print(f"failed: {r['file']}: {r['error']}")
    return 1 if failed else 0


def cmd_batch(args) -> int:
    paths = [p for spec in args.paths for p in find_recordings(spec)]
    return run_many(paths, args.output, args.workers, args.scheduler, args.quiet, method=args.method,
                    others=args.others, wheel=args.wheel, per_cycle=not args.no_per_cycle)


def register(subparsers) -> None:
    p = subparsers.add_parser("batch", help="estimate many recordings in parallel (local or Dask)",
                              description=__doc__.split("\n\n")[1].replace(_BUILTIN_CHOICES, "|".join(registry.names())))
    p.add_argument("paths", nargs="+", help="bench files, folders or glob patterns")
    p.add_argument("-o", "--output", required=True, help="summary CSV to write")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (default: local processes)")
    p.add_argument("--method", default=None, choices=registry.names(),
                   help=registry.describe_methods("default: the engine's default, the combustion fit for the DC13"))
    p.add_argument("--others", default=None, choices=OTHERS,
                   help="thesis methods: the other cylinders' pressures (default measured if a transducer is "
                        "recorded, else model, as 'vsensor estimate')")
    p.add_argument("--wheel", default=None, choices=("optical", "inductive"),
                   help="crank-angle sensor (default: optical if recorded, else inductive, as 'vsensor estimate')")
    p.add_argument("--no-per-cycle", action="store_true", help="skip the per-cycle estimates")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_batch)
