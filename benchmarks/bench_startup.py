"""Start-up cost of the command line: CPU seconds of whole ``vsensor`` processes.

Runs ``vsensor --help``, ``vsensor spec`` and ``vsensor check FILE`` (a 3-cycle bench file
that ``vsensor simulate`` writes into a temporary directory) as separate processes of this
interpreter, ``--repeat`` times each, and prints the median CPU time (user + system) of
each, the same for the bare interpreter (``python -c pass``), the difference (what the
command costs on top of the interpreter) and the ratio to the interpreter. Run:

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
        ``{name: cpu_seconds}`` [s] for ``python``, ``--help``, ``spec`` and ``check``.
    """
    with tempfile.TemporaryDirectory() as tmp:
        bench = Path(tmp) / "wp.npz"
        subprocess.run([sys.executable, "-m", "vsensor", "simulate", "--rpm", "1200", "--load", "0.5",
                        "--cycles", "3", "-o", str(bench)], env=_env(), check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        figures = {"python": cpu_seconds(["-c", "pass"], repeat)}
        for name, args in (("--help", ["--help"]), ("spec", ["spec"]), ("check", ["check", str(bench)])):
            figures[name] = cpu_seconds(["-m", "vsensor", *args], repeat)
    base = figures["python"]
    print(f"CPU seconds of whole processes, median of {repeat} (interpreter alone {base:.3f} s)")
    print(f"  {'command':<24} {'CPU [s]':>8} {'on top [s]':>11} {'x interpreter':>14}")
    for name in ("--help", "spec", "check"):
        t = figures[name]
        print(f"  {'vsensor ' + name:<24} {t:8.3f} {t - base:11.3f} {t / base:14.1f}")
    return figures


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per command; the median is printed (default 3)")
    main(ap.parse_args().repeat)
