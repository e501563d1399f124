"""The stationary working-point grid (fig-3-2), its disk cache and the parallel runner.

Thirty-six working points (six speeds × six loads, :data:`GRID`) of about
50 cycles each, as the thesis's bench campaign (§3.2). Generation is deterministic: the
working point's own seed is derived from the grid seed and its setpoint
(:func:`working_point_seed`). Results are cached on disk under :func:`cache_dir`, keyed by
every input (:func:`cache_key`: setpoint, cycles, seed, the nominal engine, the test-cell
parameters, the test-cell version :data:`~vsensor.testcell.truth.TESTCELL_VERSION` and the
file-format version — bump ``TESTCELL_VERSION`` whenever the physics changes), and written
atomically (:func:`vsensor.io.bench.save_working_point`), so parallel runs never see
half-written files.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm.auto import tqdm

from vsensor.errors import DataError, VsensorError
from vsensor.io.bench import FORMAT_VERSION, save_working_point, working_point_name
from vsensor.spec import EngineSpec, dc13
from vsensor.testcell.parts import TestCellParameters
from vsensor.testcell.simulate import simulate_working_point
from vsensor.testcell.truth import TESTCELL_VERSION

__all__ = [
    "GRID_RPM",
    "GRID_LOAD",
    "GRID",
    "cache_dir",
    "cache_key",
    "working_point_seed",
    "cached_working_point",
    "simulate_grid",
    "bench_path",
]

#: Speeds [RPM] of the stationary working-point grid (fig-3-2; includes the thesis's
#: 800, 1000, 1200, 1600 and 1900 RPM; 1400 RPM assumed to complete six speeds).
GRID_RPM = (800, 1000, 1200, 1400, 1600, 1900)
#: Loads [-] as fractions of the full-load torque at each speed (fig-3-2; includes 50 %
#: and 100 %; the other four assumed).
GRID_LOAD = (0.10, 0.25, 0.50, 0.75, 0.90, 1.00)
#: The 36 working points (rpm, load), highest speed and load first, as the thesis ran them
#: (§3.2: speed decremented at each load, then the load one step down).
GRID = tuple((rpm, load) for load in reversed(GRID_LOAD) for rpm in reversed(GRID_RPM))


def cache_dir() -> Path:
    """Cache directory: ``$VSENSOR_CACHE`` if set, else ``~/.cache/vsensor`` (created)."""
    d = Path(os.environ.get("VSENSOR_CACHE") or Path.home() / ".cache" / "vsensor")
    d.mkdir(parents=True, exist_ok=True)
    return d


def working_point_seed(seed: int, rpm: float, load: float) -> int:
    """The seed of one working point [-], derived deterministically from the grid ``seed``
    and the setpoint (``rpm`` [RPM], ``load`` [-])."""
    text = f"{int(seed)}:{float(rpm):.6f}:{float(load):.6f}"
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16)


def cache_key(rpm: float, load: float, n_cycles: int = 50, seed: int = 0, spec: EngineSpec | None = None) -> str:
    """Hex key of a working point: hashes setpoint, ``n_cycles``, grid ``seed``, the nominal
    ``spec`` (default dc13()), the test-cell parameters, the test-cell version and the
    file-format version. The nominal load side (``spec.load``) is left out: the test cell
    drives its own driveline (:class:`~vsensor.testcell.truth.TestCellParameters`), so the
    recording does not depend on it."""
    spec = dc13() if spec is None else spec
    payload = {
        "rpm": float(rpm), "load": float(load), "n_cycles": int(n_cycles), "seed": int(seed),
        "engine": spec.without_load().to_dict(), "testcell": TestCellParameters().to_dict(),
        "testcell_version": TESTCELL_VERSION, "format_version": FORMAT_VERSION,
    }
    text = json.dumps(payload, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _cache_path(rpm, load, n_cycles, seed, spec) -> Path:
    return cache_dir() / f"{working_point_name(rpm, load)}_{n_cycles}c_{cache_key(rpm, load, n_cycles, seed, spec)}.npz"


def _generate(rpm: float, load: float, n_cycles: int, seed: int, spec_dict: dict | None, path: str,
              overwrite: bool) -> str:
    """Worker: simulate one working point and write it atomically to ``path``."""
    p = Path(path)
    if p.exists() and not overwrite:
        return str(p)
    spec = EngineSpec.from_dict(spec_dict) if spec_dict is not None else None
    bench, truth = simulate_working_point(rpm, load, n_cycles=n_cycles,
                                          seed=working_point_seed(seed, rpm, load), spec=spec)
    bench.meta["grid_seed"] = int(seed)
    try:
        save_working_point(bench, truth, p, overwrite=overwrite)
    except FileExistsError:  # another process finished the same point first
        pass
    return str(p)


def cached_working_point(rpm: float, load: float, n_cycles: int = 50, seed: int = 0,
                         spec: EngineSpec | None = None) -> Path:
    """Bench-file path of a cached synthetic working point, generated (atomically) if missing.

    ``seed`` is the grid seed (the working point's own seed is :func:`working_point_seed`).
    """
    path = _cache_path(rpm, load, n_cycles, seed, spec)
    if not path.exists():
        _generate(rpm, load, n_cycles, seed, None if spec is None else spec.to_dict(), str(path), False)
    return path


def simulate_grid(out_dir=None, n_cycles: int = 50, seed: int = 0, workers: int = 2, force: bool = False,
                  points=None, spec: EngineSpec | None = None, progress: bool = True) -> list[Path]:
    """Generate the working points ``points`` (default the 36 of :data:`GRID`) in parallel.

    ``out_dir`` given: write ``out_dir/NAME.npz`` (+ ``NAME.truth.npz``) with NAME from
    :func:`vsensor.io.bench.working_point_name`; existing files are kept unless ``force`` (then
    replaced atomically). ``out_dir=None``: fill the cache. ``workers`` processes
    (``concurrent.futures.ProcessPoolExecutor``), a tqdm progress bar. Returns the bench
    paths in the order of ``points``.
    """
    pts = [(float(r), float(l)) for r, l in (GRID if points is None else points)]
    if workers < 1:
        raise VsensorError(f"simulate_grid: workers must be >= 1, got {workers!r}")
    spec_dict = None if spec is None else spec.to_dict()
    if out_dir is None:
        paths = [_cache_path(r, l, n_cycles, seed, spec) for r, l in pts]
        overwrite = bool(force)
    else:
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        paths = [d / f"{working_point_name(r, l)}.npz" for r, l in pts]
        overwrite = bool(force)
    todo = [i for i, p in enumerate(paths) if overwrite or not p.exists()]
    bar = None
    if progress:
        bar = tqdm(total=len(pts), initial=len(pts) - len(todo), desc="working points", unit="wp")
    try:
        if workers == 1 or len(todo) <= 1:
            for i in todo:
                _generate(*pts[i], n_cycles, seed, spec_dict, str(paths[i]), overwrite)
                if bar is not None:
                    bar.update(1)
        else:
            # one BLAS thread per worker process: the processes already fill the cores
            saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
            for k in saved:
                os.environ[k] = "1"
            try:
                with ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                         mp_context=mp.get_context("spawn")) as ex:
                    futs = [ex.submit(_generate, *pts[i], n_cycles, seed, spec_dict, str(paths[i]), overwrite)
                            for i in todo]
                    for fut in as_completed(futs):
                        fut.result()
                        if bar is not None:
                            bar.update(1)
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
    finally:
        if bar is not None:
            bar.close()
    return paths


def bench_path(rpm: float, load: float, data_dir=None, n_cycles: int = 50, seed: int = 0) -> Path:
    """Bench file of a working point: ``data_dir/NAME.npz`` (must exist) or, with
    ``data_dir=None``, the cached synthetic one (generated on demand).

    Notebooks use ``load_bench(bench_path(rpm, load, data_dir))``.
    """
    if data_dir is None:
        return cached_working_point(rpm, load, n_cycles=n_cycles, seed=seed)
    p = Path(data_dir) / f"{working_point_name(rpm, load)}.npz"
    if not p.exists():
        raise DataError(p, None, f"no working-point file for {float(rpm):g} RPM, {100 * float(load):g} % load "
                                 f"in {data_dir} (generate it with `vsensor simulate` or "
                                 f"vsensor.testcell.grid.simulate_grid(out_dir=...))")
    return p
