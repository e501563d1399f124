"""``vsensor check``: validate working-point and engine files (book chapter "Data").

``vsensor check FILE...`` loads each bench file with the validating loader and prints a
one-line summary (exit 0), or the loader's error naming file, channel and problem
(exit 2, no traceback). Truth files (``NAME.truth.npz``, e.g. from ``DIR/*.npz``) are
skipped with a note; engine files (``.json``, ``.toml``) are read; for either an engine
file or a bench file imported with one, every engine field the file left out is listed
with how it was filled in.

The command needs neither the test cell nor an estimator: it loads the file layer only, so
checking many files costs little more than reading them.
"""

from __future__ import annotations

import sys
from pathlib import Path

from vsensor.cli import os_error_message
from vsensor.errors import VsensorError
from vsensor.io.bench import load_bench, load_truth, summary
from vsensor.io.engine import load_engine
from vsensor.io.plausibility import require_processable

__all__ = [
    "cmd_check",
    "register",
]


def cmd_check(args) -> int:
    """Handler of ``vsensor check``: every file is checked; one summary line per valid
    file (plus its plausibility warnings and the engine fields it defaulted), one error line
    per bad file; exit 2 if any is bad."""

    status = 0
    for name in args.files:
        try:
            if str(name).lower().endswith((".json", ".toml")):
                ef = load_engine(name)
                print(f"{name}: engine file, {ef.spec.name!r}, {ef.spec.n_cyl} cylinder(s), "
                      f"{ef.spec.displacement * 1e3:.4g} dm3" + (", preset dc13" if ef.preset else ""))
                _print_defaults(ef.defaulted)
                for w in ef.warnings:
                    print(f"vsensor check: warning: {Path(name).name}: {w}", file=sys.stderr)
                continue
            if str(name).endswith(".truth.npz"):
                print(f"{name}: skipped (a truth file; check it with --truth on its bench file)")
                continue
            bench = load_bench(name)
            require_processable(bench)
            line = summary(bench)
            if args.truth:
                t = load_truth(name)
                line += f"; truth ok ({t.pressures.shape[0]} cylinders, {t.time.size} time samples)"
            print(line)
            _print_defaults(bench.meta.get("engine_defaults") or {})
            for w in bench.warnings:
                print(f"vsensor check: warning: {Path(name).name}: {w}", file=sys.stderr)
        except VsensorError as e:
            print(f"vsensor check: error: {' '.join(str(e).splitlines())}", file=sys.stderr)
            status = 2
        except BrokenPipeError:
            raise
        except OSError as e:
            print(f"vsensor check: error: {name}: {os_error_message(e)}", file=sys.stderr)
            status = 2
        except (RecursionError, MemoryError) as e:
            print(f"vsensor check: error: {name}: cannot be read ({type(e).__name__})", file=sys.stderr)
            status = 2
    return status


def _print_defaults(defaulted: dict) -> None:
    """List every engine field the engine file left out and how it was filled in."""
    if not defaulted:
        return
    print(f"  engine: {len(defaulted)} field(s) not given in the engine file, defaulted:")
    for k, why in defaulted.items():
        print(f"    {k}: {why}")


def register(subparsers) -> None:
    """Add ``check`` to the ``vsensor`` command line."""
    c = subparsers.add_parser(
        "check",
        help="validate working-point files",
        description="Load bench files with the validating loader; print a one-line summary "
                    "of each, or the error naming file, channel and problem (exit 2).",
    )
    c.add_argument("files", nargs="+", metavar="FILE",
                   help="bench file(s) NAME.npz (truth files are skipped), or engine files (.json, .toml)")
    c.add_argument("--truth", action="store_true", help="also validate NAME.truth.npz")
    c.set_defaults(func=cmd_check)
