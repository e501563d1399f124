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

Each working point prints a progress line (``map NAME: point 5/36, 1200 RPM 50 % ...``) on
the builder's own terminal (the kernel's inherited standard error, not the notebook's
output), so a long build says where it is.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import time
from pathlib import Path

from vsensor._book.progress import say
from vsensor.io.bench import read_meta, truth_path_for
from vsensor.testcell.grid import cache_dir

__all__ = ["code_version", "cached_map"]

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


def cached_map(fn, paths, name: str | None = None, **options) -> list[dict]:
    """``fn(paths, progress=False, **options)``, one working point at a time, each point's
    rows read from the disk cache when nothing it depends on has changed.

    Parameters
    ----------
    fn : callable
        A map function taking a list of bench paths, ``progress`` and keyword options and
        returning rows (dicts), one per (working point, cylinder).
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
    rows: list[dict] = []
    t0, hits = time.perf_counter(), 0
    for i, p in enumerate(map(Path, paths), 1):
        f = store / f"{fn.__name__}-{_key(fn, p, options)}.pkl"
        try:
            point = pickle.loads(f.read_bytes())
            hits += 1
            how = "cached"
        except (OSError, pickle.UnpicklingError, EOFError):
            point = fn([p], progress=False, **options)
            tmp = f.with_name(f"{f.name}.{os.getpid()}.part")
            tmp.write_bytes(pickle.dumps(point))
            tmp.replace(f)  # whole or not at all
            how = "computed"
        rows.extend(point)
        try:
            sp = read_meta(p)["setpoint"]
            where = f"{float(sp['rpm']):.0f} RPM {100 * float(sp['load']):.0f} %"
        except Exception:  # noqa: BLE001 - the progress line only
            where = p.name
        say(f"map {name}: point {i}/{len(paths)}, {where}: {how} ({time.perf_counter() - t0:.0f} s)")
    say(f"map {name}: {len(paths)} points, {hits} from the cache, {time.perf_counter() - t0:.0f} s")
    return rows
