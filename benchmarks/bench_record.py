"""Record path: CPU time of ``vsensor estimate`` per additional engine cycle, now and before.

Simulates a 1900 RPM, 50 % load working point of the test cell twice, with ``--long`` and
``--short`` cycles (default 60 and 12), into a temporary folder, then runs the command line
``vsensor estimate`` (the default combustion method, all six cylinders) on each, in this
process after a warm-up run, for the optical disk and the 60−2 wheel, with and without
``--per-cycle``. The CPU time (best of ``--repeat``) of the long record minus the short
one, divided by the cycles between them, is what one more engine cycle costs the command:
reading and checking the file, the signal chain and its repairs, the mean fit, the
per-cycle step and writing the estimate, the input's SHA-256 included (the imports and the
start-up do not grow with the record). Its ratio to the engine cycle (63 ms at 1900 RPM)
is the real-time factor (target >= 100x).

The mean fit works on the cycle's harmonics: its cost does not grow with the record, but
its number of evaluations differs from one record to another (the solver's path). The
fit's own CPU time on the short and the long record (best of ``--repeat``, the arguments
the estimator gave it) is printed, and the figure without that difference beside it.

The previous implementation is measured in the same run and printed as previous / now:
the same records written deflated, as ``simulate`` wrote them before (the reader inflates
them), with the functions ``previous.py`` swaps back in (the dense least-squares speed
harmonics, a recorded cylinder's metrics one cycle at a time, its 0.1° channel resampled a
second time, every cycle resampled by interpolation, the file read again for its SHA-256,
every wheel record through all of the repair's checks, the loader's full-pass checks, each
channel in an allocation of its own, each 0.1° channel's cycles found and copied on its
own, the speed record resampled to find its cycles, the mean fit's previous traces,
residual and Jacobian, the misfire medians one cycle at a time; the list is in
``previous.py``).
``load_bench`` alone is printed for both files: reading a stored member and checking its CRC
against inflating it; and reading with hashing: ``load_bench_sha256``'s one pass against
``load_bench`` followed by a second pass for the SHA-256. One core:
``OPENBLAS_NUM_THREADS=1`` (set here before numpy is imported). Run:

    PYTHONPATH=. python benchmarks/bench_record.py [--repeat 3] [--long 60] [--short 12]
        [--wheels optical,inductive] [--no-previous]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as an ECU has

sys.path.insert(0, str(Path(__file__).resolve().parent))  # previous.py beside this file

from previous import previous_implementation  # noqa: E402

from vsensor.cli import main as vsensor_main  # noqa: E402
from vsensor.cli.estimate import _sha256  # noqa: E402
from vsensor.io.bench import load_bench, load_bench_sha256  # noqa: E402
from vsensor.pipeline.bench import estimate_bench  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def estimate_seconds(bench: Path, out: Path, wheel: str, per_cycle: bool, repeat: int = 3) -> float:
    """CPU time of one ``vsensor estimate`` command in this process, best of ``repeat`` [s].

    Parameters
    ----------
    bench, out : Path
        The bench file and the estimate file to write (overwritten).
    wheel : str
        ``"optical"`` or ``"inductive"``.
    per_cycle : bool
        Also the per-cycle results (``--per-cycle``).
    repeat : int
        Runs [-].

    Returns
    -------
    float
        CPU seconds of the command [s].
    """
    argv = ["estimate", str(bench), "-o", str(out), "--force", "-q", "--wheel", wheel] + ["--per-cycle"] * per_cycle
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        if vsensor_main(argv) != 0:
            raise RuntimeError(f"vsensor {' '.join(argv)} failed")
        best = min(best, time.process_time() - t0)
    return best


def fit_seconds(bench_file: Path, wheel: str, repeat: int = 3) -> tuple[float, int]:
    """CPU time of the mean fit (:func:`vsensor.estimators.combustion.fit_working_point`)
    with the arguments ``vsensor estimate`` gives it on ``bench_file`` (best of ``repeat``)
    [s], and its number of evaluations [-].

    Parameters
    ----------
    bench_file : Path
        The bench file.
    wheel : str
        ``"optical"`` or ``"inductive"``.
    repeat : int
        Runs [-].

    Returns
    -------
    (float, int)
        CPU seconds [s] and evaluations [-].
    """
    from vsensor.estimators import builtin, combustion

    calls = []
    fit = builtin.fit_working_point

    def capture(*args, **kwargs):
        calls.append((args, kwargs))
        return fit(*args, **kwargs)

    builtin.fit_working_point = capture
    try:
        estimate_bench(load_bench(bench_file), wheel=wheel)
    finally:
        builtin.fit_working_point = fit
    args, kwargs = calls[0]
    best, nfev = float("inf"), 0
    for _ in range(repeat):
        t0 = time.process_time()
        nfev = combustion.fit_working_point(*args, **kwargs).nfev
        best = min(best, time.process_time() - t0)
    return best, int(nfev)


def load_seconds(path: Path, repeat: int = 3, read=load_bench) -> float:
    """CPU time of :func:`vsensor.io.bench.load_bench` (or ``read``) on a bench file (best of
    ``repeat``) [s].

    Parameters
    ----------
    path : Path
        The ``.npz`` bench file.
    repeat : int
        Runs [-].
    read : callable
        What reads the file (default :func:`vsensor.io.bench.load_bench`).

    Returns
    -------
    float
        CPU seconds [s].
    """
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        read(path)
        best = min(best, time.process_time() - t0)
    return best


def deflated_copy(src: Path, dst: Path) -> Path:
    """The bench file ``src`` re-written with every member deflated (zlib level 1), as the
    test cell wrote bench files before.

    Parameters
    ----------
    src, dst : Path
        The stored file and the copy to write.

    Returns
    -------
    Path
        ``dst``.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, zin.read(info.filename))
    return dst


def main(repeat: int = 3, n_long: int = 60, n_short: int = 12, wheels=("optical", "inductive"),
         previous: bool = True, rpm: float = 1900.0, load: float = 0.5) -> dict:
    """Measure and print the record path's CPU time per additional cycle.

    Parameters
    ----------
    repeat : int
        Runs per command; the best is taken [-].
    n_long, n_short : int
        Engine cycles of the two records [-].
    wheels : sequence of str
        Wheels to measure.
    previous : bool
        Also measure the previous implementation.
    rpm, load : float
        The working point [RPM], [-].

    Returns
    -------
    dict
        ``{(wheel, per_cycle, impl): ms_per_cycle}``, ``"load_ms_per_cycle"`` and
        ``"load_deflated_ms_per_cycle"`` (load_bench alone), ``"hashed_ms_per_cycle"`` and
        ``"hashed_twice_ms_per_cycle"`` (reading with the SHA-256 in one pass and in two),
        ``("fit", wheel)``: ((CPU s, evaluations) of the short record's mean fit, of the
        long one's), ``"cycle_ms"`` [ms].
    """
    t_cycle = 120.0 / rpm
    fig = {"cycle_ms": 1e3 * t_cycle}
    per = 1.0 / (n_long - n_short)
    with tempfile.TemporaryDirectory() as tmp:
        paths, old = {}, {}
        for n in (n_short, n_long):
            paths[n] = Path(tmp) / f"wp{n}.npz"
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
            subprocess.run([sys.executable, "-m", "vsensor", "simulate", "--rpm", str(rpm), "--load", str(load),
                            "--cycles", str(n), "-o", str(paths[n])], env=env, check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            old[n] = deflated_copy(paths[n], Path(tmp) / "deflated" / f"wp{n}.npz")
        out = Path(tmp) / "est.npz"
        for key, files, read in (("load_ms_per_cycle", paths, load_bench),
                                 ("load_deflated_ms_per_cycle", old, load_bench),
                                 ("hashed_ms_per_cycle", paths, load_bench_sha256),
                                 ("hashed_twice_ms_per_cycle", paths, lambda p: (load_bench(p), _sha256(p)))):
            fig[key] = 1e3 * per * (load_seconds(files[n_long], repeat, read) - load_seconds(files[n_short], repeat, read))
        for wheel in wheels:  # the mean fit: its cost and evaluations on either record
            fig[("fit", wheel)] = tuple(fit_seconds(paths[n], wheel, repeat) for n in (n_short, n_long))
        impls = ("now", "previous") if previous else ("now",)
        estimate_seconds(paths[n_short], out, wheels[0], True, 1)  # warm-up: imports, caches
        for wheel in wheels:
            for pc in (False, True):
                for impl in impls:
                    files = old if impl == "previous" else paths
                    with previous_implementation() if impl == "previous" else contextlib.nullcontext():
                        t = {n: estimate_seconds(files[n], out, wheel, pc, repeat) for n in (n_short, n_long)}
                    fig[(wheel, pc, impl)] = 1e3 * per * (t[n_long] - t[n_short])
    print(f"record path, 'vsensor estimate' (combustion, 6 cylinders, {rpm:g} RPM, {100 * load:g} % load): "
          f"CPU per additional engine cycle ({n_long} against {n_short} cycles, best of {repeat}); "
          f"an engine cycle lasts {fig['cycle_ms']:.1f} ms; target <= {fig['cycle_ms'] / 100:.2f} ms/cycle "
          "= 100x real time")
    print(f"  {'wheel':<10} {'per-cycle':<10} {'ms/cycle':>9} {'x real time':>12} {'w/o fit':>8}"
          + (f" {'previous ms':>12} {'previous x':>11} {'previous/now':>13}" if previous else ""))
    for wheel in wheels:
        (ta, _), (tb, _) = fig[("fit", wheel)]
        for pc in (False, True):
            ms = fig[(wheel, pc, "now")]
            line = (f"  {wheel:<10} {('yes' if pc else 'no'):<10} {ms:9.2f} {fig['cycle_ms'] / ms:12.0f} "
                    f"{ms - 1e3 * (tb - ta) * per:8.2f}")
            if previous:
                ms0 = fig[(wheel, pc, "previous")]
                line += f" {ms0:12.2f} {fig['cycle_ms'] / ms0:11.0f} {ms0 / ms:13.1f}"
            print(line)
    for wheel in wheels:
        (ta, a), (tb, b) = fig[("fit", wheel)]
        print(f"  {wheel}: the mean fit took {a} and {b} evaluations, {1e3 * ta:.1f} and {1e3 * tb:.1f} ms of CPU, "
              f"on the short and the long record ({1e3 * ta / a:.2f} and {1e3 * tb / b:.2f} ms per evaluation; "
              f"the difference is {1e3 * (tb - ta) * per:+.3f} ms/cycle of the figure, 'w/o fit' the figure without it)")
    ld, ld0 = fig["load_ms_per_cycle"], fig["load_deflated_ms_per_cycle"]
    print(f"  of which load_bench: {ld:.3f} ms/cycle from the stored file ({fig['cycle_ms'] / ld:.0f}x real time), "
          f"{ld0:.3f} ms/cycle from the deflated one (previous/now {ld0 / ld:.1f})")
    h, h0 = fig["hashed_ms_per_cycle"], fig["hashed_twice_ms_per_cycle"]
    print(f"  reading with the SHA-256: {h:.3f} ms/cycle in one pass (load_bench_sha256), {h0:.3f} ms/cycle "
          f"read, then hashed (previous/now {h0 / h:.1f})")
    return fig


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--long", type=int, default=60)
    ap.add_argument("--short", type=int, default=12)
    ap.add_argument("--wheels", default="optical,inductive")
    ap.add_argument("--no-previous", action="store_true", help="do not measure the previous implementation")
    a = ap.parse_args()
    main(a.repeat, a.long, a.short, tuple(a.wheels.split(",")), not a.no_previous)
