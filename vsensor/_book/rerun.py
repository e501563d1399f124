"""Rerunning the book's chapters on other data: working points from a folder of
bench files, an engine file, and cells that need the test cell's truth stepping aside.

A notebook's ``parameters`` cell takes ``data_dir`` (None: the built-in synthetic DC13 grid),
``engine_file`` (None: the engine each bench file carries) and any subset of working points
(``rpms``, ``loads`` lists or ``points`` pairs; papermill ``-p`` / ``-y``). With
``data_dir=None`` :func:`select_working_points` gives exactly the grid files the chapters
always used; with a folder it reads every bench file's setpoint (a user's files need not be
named like the test cell's). Real recordings have no ``NAME.truth.npz``:
:func:`truths_for` returns None for those and :func:`have_truth` prints which cell steps
aside and why, so a chapter runs to its end on bench files alone.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from vsensor._book import progress
from vsensor.errors import VsensorError
from vsensor.evaluation.scoring import true_cycle_averages
from vsensor.io.bench import load_bench, load_truth, read_meta, truth_path_for
from vsensor.io.engine import load_engine
from vsensor.testcell.grid import GRID, GRID_LOAD, GRID_RPM, bench_path

__all__ = [
    "select_working_points",
    "load_benches",
    "truths_for",
    "have_truth",
    "nearest_point",
    "measured_cylinder",
    "thesis_grid_present",
    "truth_files",
    "wheel_for",
]


def _keep(value: float, wanted) -> bool:
    return wanted is None or any(abs(float(value) - float(w)) < 1e-9 for w in wanted)


def select_working_points(data_dir=None, rpms=None, loads=None, points=None, n_cycles: int = 50,
                          seed: int = 0) -> dict:
    """``{(rpm, load): bench path}`` of the chosen working points, sorted by speed and load.

    ``data_dir`` None: the test cell's cached grid points ``rpms`` × ``loads`` [RPM, -]
    (None: the grid's; both None: the 36-point grid in its order; generated on demand with
    ``n_cycles`` and the grid ``seed``, as every chapter always did). A folder: every bench file in it (``NAME.truth.npz`` skipped) whose
    setpoint is among ``rpms`` and ``loads`` (None: any); ``points`` a list of
    ``[rpm, load]`` pairs selects exactly those instead. Raises
    :class:`~vsensor.errors.VsensorError` naming the folder when nothing matches.
    """
    if data_dir is None:
        if points:
            pairs = [tuple(p) for p in points]
        elif rpms is None and loads is None:
            pairs = list(GRID)  # the thesis's order
        else:
            pairs = [(r, l) for r in (GRID_RPM if rpms is None else rpms) for l in (GRID_LOAD if loads is None else loads)]
        # a point the test cell must simulate first (not yet in the cache) says so on the
        # builder's terminal; cached points pass silently
        return {(r, l): bench_path(r, l, data_dir=None, n_cycles=n_cycles, seed=seed)
                for r, l in progress.each(pairs, "test cell: simulated", min_seconds=1.0)}
    d = Path(data_dir)
    if not d.is_dir():
        raise VsensorError(f"{d}: data_dir is not a folder of bench files")
    found = {}
    for p in sorted(d.glob("*.npz")):
        if p.name.endswith((".truth.npz", ".est.npz")):
            continue
        try:
            meta = read_meta(p)
            sp = meta["setpoint"]
            key = (float(sp["rpm"]), float(sp["load"]))
        except (VsensorError, KeyError, TypeError, ValueError):
            continue  # not a bench file (e.g. an estimate file)
        if points:
            if not any(abs(key[0] - float(r)) < 1e-9 and abs(key[1] - float(l)) < 1e-9 for r, l in points):
                continue
        elif not (_keep(key[0], rpms) and _keep(key[1], loads)):
            continue
        key = tuple(int(x) if float(x).is_integer() else x for x in key)
        found.setdefault(key, p)
    if not found:
        sel = f"points {points}" if points else f"rpms {rpms}, loads {loads}"
        raise VsensorError(f"{d}: no bench file with a setpoint among {sel}")
    return dict(sorted(found.items()))


def load_benches(paths: dict, engine_file=None) -> dict:
    """``{key: BenchData}`` of :func:`select_working_points`'s paths; ``engine_file`` (a
    path or None) replaces every bench's engine in memory (the files are not changed)."""
    benches = {k: load_bench(p) for k, p in paths.items()}
    if engine_file is None:
        return benches
    eng = load_engine(engine_file).spec.to_dict()
    return {k: dataclasses.replace(b, meta={**b.meta, "engine": eng}) for k, b in benches.items()}


def truths_for(paths: dict, grids) -> dict:
    """``{key: (pressures, gas torques) or None}``: the truth file's cycle averages on each
    working point's grid (``grids`` a dict of grids [deg], or one grid for all), None
    where the bench file has no ``NAME.truth.npz`` (a real recording)."""
    out = {}
    for k, p in paths.items():
        tp = truth_path_for(p)
        grid = grids[k] if isinstance(grids, dict) else grids
        out[k] = true_cycle_averages(load_truth(tp), grid) if tp.exists() else None
    return out


def have_truth(truth: dict, what: str, keys=None) -> bool:
    """True when every working point in ``keys`` (default all) has its truth; otherwise
    prints that ``what`` needs the test cell's truth and steps aside, and returns False."""
    keys = list(truth) if keys is None else list(keys)
    missing = [k for k in keys if truth.get(k) is None]
    if not missing:
        return True
    shown = ", ".join(f"{k[0]:g} RPM {100 * k[1]:.0f} %" for k in missing[:4]) + (" ..." if len(missing) > 4 else "")
    print(f"no truth file for {shown}: {what} needs the test cell's truth (NAME.truth.npz beside the bench "
          "file) and is left out; a recording has only its measured channels")
    return False


def nearest_point(keys, rpm: float, load: float):
    """The working point among ``keys`` nearest to (``rpm`` [RPM], ``load`` [-]) (the
    point itself when present): speed first, then load."""
    keys = list(keys)
    if not keys:
        raise VsensorError("nearest_point: no working points")
    return min(keys, key=lambda k: (abs(float(k[0]) - rpm), abs(float(k[1]) - load)))


def measured_cylinder(bench, cylinder: int) -> int:
    """``cylinder`` if the bench records its pressure, else the highest measured cylinder
    (printed), or ``cylinder`` itself when none is measured."""
    have = sorted(int(c) for c in bench.pressure)
    if cylinder in have or not have:
        return int(cylinder)
    print(f"cylinder {cylinder} has no pressure transducer in this recording; using cylinder {have[-1]} "
          f"(measured: {have})")
    return have[-1]


def thesis_grid_present(keys, spec, rpms=(800, 1600, 1900), loads=(0.5, 1.0)) -> bool:
    """Whether the thesis's comparison tables apply: a six-cylinder engine with every
    working point ``rpms`` × ``loads``; otherwise prints why those cells step aside."""
    keys = set(keys)
    need = [(r, l) for r in rpms for l in loads]
    missing = [k for k in need if k not in keys]
    if spec.n_cyl == 6 and not missing:
        return True
    why = (f"the engine has {spec.n_cyl} cylinders, the thesis's tables 6" if spec.n_cyl != 6
           else "missing working points " + ", ".join(f"{r} RPM {100 * l:.0f} %" for r, l in missing))
    print(f"the thesis's comparison is left out: {why}")
    return False


def truth_files(paths: dict) -> dict:
    """``{key: truth path or None}`` (None: the bench file has no ``NAME.truth.npz``), for
    :func:`have_truth` where a cell reads the truth file itself."""
    return {k: (truth_path_for(p) if truth_path_for(p).exists() else None) for k, p in paths.items()}


def wheel_for(bench, wheel: str) -> str:
    """``wheel`` (``"optical"`` / ``"inductive"``), or ``"inductive"`` when the bench has no
    optical disk (a production engine's wheel alone)."""
    return wheel if wheel != "optical" or len(bench.optical_edge_times) else "inductive"
