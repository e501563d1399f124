"""A fleet's files on a Dask cluster: ``vsensor batch`` scaling on 1 and 2 workers.

Copies ``--files`` working points of the test cell's cache (default 4: 1900 RPM at 50 and
100 % load, 1600 RPM at 50 and 100 %) into a temporary folder, estimates them serially in
this process (``estimate_many(..., workers=1)``, what ``vsensor batch DIR --workers 1``
does) and then on a local Dask cluster started the way a user would start one
(``distributed.LocalCluster(n_workers=N, threads_per_worker=1)``, the same as ``dask
scheduler`` plus N ``dask worker --nthreads 1`` processes) with N = 1 and 2, passing its
scheduler address as ``vsensor batch DIR --scheduler ADDRESS`` does. Prints the wall time
of each, the speed-up over one worker, the parallel efficiency (speed-up / N) and whether
the summary rows are identical to the serial run's. One BLAS thread per worker. Run:

    PYTHONPATH=. python benchmarks/bench_dask.py [--files 4] [--workers 1,2]

Needs the ``dask`` extra (``pip install vsensor[dask]``); without it, prints why and exits.
The previous implementation is the serial run itself (the cluster adds the scheduling).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from vsensor.pipeline.batch import estimate_file, estimate_many  # noqa: E402
from vsensor.testcell.grid import bench_path  # noqa: E402

POINTS = ((1900, 0.5), (1900, 1.0), (1600, 0.5), (1600, 1.0), (1200, 0.5), (1200, 1.0), (800, 0.5), (800, 1.0))


def _same(rows_a, rows_b) -> bool:
    """Summary rows equal field by field (the file paths aside: the same files)."""
    if len(rows_a) != len(rows_b):
        return False
    for a, b in zip(rows_a, rows_b):
        if {k: v for k, v in a.items() if k != "file"} != {k: v for k, v in b.items() if k != "file"}:
            return False
    return True


def main(n_files: int = 4, workers=(1, 2)) -> dict:
    """Time the serial run and the cluster runs; print and return the figures.

    Parameters
    ----------
    n_files : int
        Working points to estimate (at most 8) [-].
    workers : sequence of int
        Cluster sizes to time [-].

    Returns
    -------
    dict
        ``serial_s`` [s], ``{N: wall_s}`` under ``cluster_s``, ``efficiency`` {N: [-]} and
        ``identical`` {N: bool}; empty if Dask is not installed.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        print("bench_dask: dask.distributed is not installed (pip install 'vsensor[dask]'); nothing measured")
        return {}
    fig = {"cluster_s": {}, "efficiency": {}, "identical": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for rpm, load in POINTS[:n_files]:
            src = bench_path(rpm, load)
            shutil.copy(src, Path(tmp) / src.name)
        t0 = time.perf_counter()
        serial = estimate_many(tmp, workers=1, progress=False)
        fig["serial_s"] = time.perf_counter() - t0
        for n in workers:
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                              env={"OPENBLAS_NUM_THREADS": "1"}) as cluster, Client(cluster) as client:
                first = str(sorted(Path(tmp).glob("*.npz"))[0])
                client.run(estimate_file, first)  # warm-up on every worker: imports and caches once
                t0 = time.perf_counter()
                rows = estimate_many(tmp, scheduler=cluster.scheduler_address, progress=False)
                fig["cluster_s"][n] = time.perf_counter() - t0
            fig["identical"][n] = _same(rows, serial)
        one = fig["cluster_s"].get(1, fig["serial_s"])
        for n, t in fig["cluster_s"].items():
            fig["efficiency"][n] = one / t / n
    print(f"vsensor batch of {n_files} working points (combustion estimate each), wall time")
    print(f"  serial (this process)   {fig['serial_s']:6.2f} s")
    for n, t in fig["cluster_s"].items():
        print(f"  Dask, {n} worker(s)       {t:6.2f} s   speed-up over 1 worker {one / t:4.2f}, parallel efficiency "
              f"{fig['efficiency'][n]:4.2f}, x serial {fig['serial_s'] / t:4.2f}; rows identical to the serial run: "
              f"{fig['identical'][n]}")
    return fig


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=4)
    ap.add_argument("--workers", default="1,2")
    a = ap.parse_args()
    main(a.files, tuple(int(w) for w in a.workers.split(",")))
