"""Start-up cost of the command line: CPU seconds of whole ``vsensor`` processes.

Runs ``vsensor --help``, ``vsensor spec`` and ``vsensor check FILE`` (a 3-cycle bench file
that ``vsensor simulate`` writes into a temporary directory) as separate processes of this
interpreter, ``--repeat`` times each, and prints the median CPU time (user + system) of
each, the same for the bare interpreter (``python -c pass``), the difference (what the
command costs on top of the interpreter; target <= 0.3 s) and the ratio to the interpreter.

The previous implementation is measured in the same run: before the quick commands were
made light, every engine-file and bench-file module imported SciPy's signal, optimize,
interpolate, ndimage and linalg at module level, and ``check`` lived beside ``simulate``
with the whole test cell (and tqdm). :data:`EAGER` imports exactly those modules first, then
runs the same command, so "previous / now" is the saving of the lazy imports. Run:

    PYTHONPATH=. python benchmarks/bench_startup.py [--repeat 3]

The package is the one this file sits beside (its parent directory goes first on
``PYTHONPATH`` of every child process).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: What the previous implementation imported before any quick command ran (module level of
#: vsensor.analysis, signals.wheel / pickup, calibration.rundown, models.crankshaft), and
#: what ``check`` loaded as well when it lived in the test cell's command module.
EAGER = ("scipy.signal", "scipy.optimize", "scipy.interpolate", "scipy.ndimage", "scipy.linalg")
EAGER_CHECK = EAGER + ("tqdm.auto", "vsensor.testcell")


def eager_args(argv, modules) -> list:
    """Interpreter arguments that import ``modules`` and then run ``vsensor ARGV``.

    Parameters
    ----------
    argv : list of str
        The command line after ``vsensor``.
    modules : tuple of str
        Modules imported before the command runs (the previous implementation's imports).

    Returns
    -------
    list of str
        Arguments after the interpreter (``["-c", "..."]``).
    """
    code = (f"import sys, importlib; [importlib.import_module(m) for m in {tuple(modules)!r}]; "
            f"from vsensor.cli import main; sys.exit(main({list(argv)!r}))")
    return ["-c", code]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def cpu_seconds(args, repeat: int = 3) -> float:
    """Median CPU time of a child process, user + system [s].

    Parameters
    ----------
    args : list of str
        Arguments after the interpreter (``["-m", "vsensor", "spec"]``).
    repeat : int
        Runs to take the median of [-].

    Returns
    -------
    float
        Median CPU seconds of the whole process (interpreter start-up included) [s].
    """
    times = []
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, *args], env=_env(), check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        times.append((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
    return statistics.median(times)


def main(repeat: int = 3) -> dict:
    """Time the interpreter alone and the three commands; print and return the figures.

    Parameters
    ----------
    repeat : int
        Runs per command; the median is reported [-].

    Returns
    -------
    dict
        ``{name: cpu_seconds}`` [s] for ``python``, ``--help``, ``spec`` and ``check``, and
        ``"<name> (previous)"`` for the previous implementation's imports.
    """
    with tempfile.TemporaryDirectory() as tmp:
        bench = Path(tmp) / "wp.npz"
        subprocess.run([sys.executable, "-m", "vsensor", "simulate", "--rpm", "1200", "--load", "0.5",
                        "--cycles", "3", "-o", str(bench)], env=_env(), check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        figures = {"python": cpu_seconds(["-c", "pass"], repeat)}
        for name, args, eager in (("--help", ["--help"], ()), ("spec", ["spec"], EAGER),
                                  ("check", ["check", str(bench)], EAGER_CHECK)):
            figures[name] = cpu_seconds(["-m", "vsensor", *args], repeat)
            figures[name + " (previous)"] = cpu_seconds(eager_args(args, eager), repeat)
    base = figures["python"]
    print(f"CPU seconds of whole processes, median of {repeat} (interpreter alone {base:.3f} s)")
    print(f"  {'command':<18} {'CPU [s]':>8} {'on top [s]':>11} {'x interpreter':>14} {'previous on top [s]':>20}"
          f" {'previous/now':>13}")
    for name in ("--help", "spec", "check"):
        t, t0 = figures[name], figures[name + " (previous)"]
        print(f"  {'vsensor ' + name:<18} {t:8.3f} {t - base:11.3f} {t / base:14.1f} {t0 - base:20.3f}"
              f" {(t0 - base) / max(t - base, 1e-3):13.1f}")
    print("  target: <= 0.3 s on top of the interpreter; 'previous' imports what the commands imported "
          "before the lazy imports (--help was already lazy)")
    return figures


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per command; the median is printed (default 3)")
    main(ap.parse_args().repeat)
