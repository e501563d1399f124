"""The chapters' accuracy maps, computed once and kept on disk.

The maps of the chapters *Beyond the thesis* and *Combustion from the crank* estimate every
cylinder at every working point, several times over (one map per method and option set):
most of the book's build. :func:`cached_map` runs a map function
(:func:`vsensor.evaluation.scoring.accuracy_map`, :func:`~vsensor.evaluation.scoring.combustion_accuracy_map`)
one working point at a time and keeps each point's rows in ``$VSENSOR_CACHE/maps/``
(:func:`vsensor.testcell.grid.cache_dir`), keyed on everything the rows depend on: the
function, its options, the bench file and its truth file (name, size, modification time)
and the source of the package's computing layers. A rebuild, or another chapter asking for
the same map, reads the rows instead of estimating again; a change to the code or the data
recomputes exactly what it touches.

The points not in the cache are computed in worker processes (:func:`map_workers`, the
machine's cores), and each working point prints a progress line (``map NAME: point 5/36,
1200 RPM 50 % ...``) on the builder's own terminal, not in the notebook
(:func:`vsensor._book.progress.say`), so a long build says where it is.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pickle
import signal
import time
from pathlib import Path

from vsensor._book.progress import say
from vsensor.io.bench import read_meta, truth_path_for
from vsensor.testcell.grid import cache_dir

__all__ = ["code_version", "map_workers", "cached_map"]

#: Subpackages whose source does not change a map's rows (the book, the command line, figures).
_NOT_COMPUTING = ("_book", "cli")
_CODE: list[str] = []


def code_version() -> str:
    """A hash of the source of the package's computing layers (every ``vsensor/**/*.py``
    but the book's helpers and the command line)."""
    if not _CODE:
        pkg = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for p in sorted(pkg.rglob("*.py")):
            rel = p.relative_to(pkg)
            if rel.parts[0] in _NOT_COMPUTING or rel.name == "plotting.py":
                continue
            h.update(str(rel).encode() + b"\0" + p.read_bytes())
        _CODE.append(h.hexdigest())
    return _CODE[0]


def _stat(p: Path) -> list:
    return [p.name, p.stat().st_size, p.stat().st_mtime_ns] if p.exists() else [p.name, None]


def _option(v):
    if hasattr(v, "to_dict"):  # an EngineSpec or an engine file's document
        return v.to_dict()
    return v


def _key(fn, path: Path, options: dict) -> str:
    doc = {"fn": f"{fn.__module__}.{fn.__qualname__}", "code": code_version(),
           "options": {k: _option(v) for k, v in sorted(options.items())},
           "bench": _stat(path), "truth": _stat(truth_path_for(path))}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()[:32]


def _compute(fn, path: str, options: dict) -> list[dict]:
    """One working point's rows (run in a worker process)."""
    return fn([path], progress=False, **options)


def _quiet_worker() -> None:
    """A map worker leaves Ctrl-C and a kernel's shutdown to its parent (no traceback of
    its own on the builder's terminal)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _no_interrupt_inherited():
    """SIGINT ignored while workers are started (the pool starts them as tasks arrive): a
    worker then starts with Ctrl-C ignored, even before its initializer runs (Python keeps
    an inherited ignore). Only the main thread may change it; elsewhere nothing changes."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


_POOL: list = []


def _pool(workers: int):
    """The map workers of this process (started once, ``spawn``, one BLAS thread each)."""
    if not _POOL:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
        os.environ.update({k: "1" for k in saved})
        try:
            _POOL.append(ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                             initializer=_quiet_worker))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    return _POOL[0]


def map_workers() -> int:
    """Processes that compute a map's missing points: ``$VSENSOR_BOOK_MAP_WORKERS``, default
    the machine's cores (at most 4); 1 computes them in this process."""
    try:
        n = int(os.environ.get("VSENSOR_BOOK_MAP_WORKERS", "0"))
    except ValueError:
        n = 0
    return n if n >= 1 else max(1, min(4, os.cpu_count() or 1))


def cached_map(fn, paths, name: str | None = None, **options) -> list[dict]:
    """``fn(paths, progress=False, **options)``, one working point at a time, each point's
    rows read from the disk cache when nothing it depends on has changed; the points not
    in the cache are computed :func:`map_workers` at a time in worker processes.

    Parameters
    ----------
    fn : callable
        A map function (importable by name: it runs in worker processes) taking a list of
        bench paths, ``progress`` and keyword options and returning rows (dicts), one per
        (working point, cylinder).
    paths : list of str or Path
        The bench files (each with its ``NAME.truth.npz``).
    name : str, optional
        The map's name in the progress lines (default the function's name).
    **options
        The function's keyword options (an engine given as an ``EngineSpec`` is keyed by
        its fields).

    Returns
    -------
    list of dict
        The rows of every point, in the order of ``paths`` — the same as one call of ``fn``.
    """
    name = name or fn.__name__
    store = cache_dir() / "maps"
    store.mkdir(parents=True, exist_ok=True)
    paths = [Path(p) for p in paths]
    files = [store / f"{fn.__name__}-{_key(fn, p, options)}.pkl" for p in paths]
    points: list = [None] * len(paths)
    t0, done = time.perf_counter(), 0

    def report(i: int, how: str) -> None:
        nonlocal done
        done += 1
        try:
            sp = read_meta(paths[i])["setpoint"]
            where = f"{float(sp['rpm']):.0f} RPM {100 * float(sp['load']):.0f} %"
        except Exception:  # noqa: BLE001 - the progress line only
            where = paths[i].name
        say(f"map {name}: point {done}/{len(paths)}, {where}: {how} ({time.perf_counter() - t0:.0f} s)")

    def keep(i: int, point: list) -> None:
        tmp = files[i].with_name(f"{files[i].name}.{os.getpid()}.part")
        tmp.write_bytes(pickle.dumps(point))
        tmp.replace(files[i])  # whole or not at all
        points[i] = point
        report(i, "computed")

    todo = []
    for i, f in enumerate(files):
        try:
            points[i] = pickle.loads(f.read_bytes())
            report(i, "cached")
        except (OSError, pickle.UnpicklingError, EOFError):
            todo.append(i)
    workers = min(map_workers(), len(todo))
    if workers <= 1:
        for i in todo:
            keep(i, _compute(fn, str(paths[i]), options))
    else:
        from concurrent.futures import as_completed

        with _no_interrupt_inherited():
            futures = {_pool(map_workers()).submit(_compute, fn, str(paths[i]), options): i for i in todo}
        for fut in as_completed(futures):
            keep(futures[fut], fut.result())
    say(f"map {name}: {len(paths)} points, {len(paths) - len(todo)} from the cache, "
        f"{time.perf_counter() - t0:.0f} s")
    return [row for point in points for row in point]
