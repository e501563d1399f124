"""Mechanical calibration: CPU time of the joint fit over 2, 4, 8 working points, now and before.

``vsensor calibrate`` identifies the mechanics jointly over its working points
(:func:`vsensor.calibration.mechanics.calibrate_mechanics`, with the transducers). This
script measures, on working points of the synthetic test cell (its cache; made if
missing), the CPU time of that joint fit — the per-point start fits included — with the
default block-arrow solver (``solver="schur"``) and the previous dense trust-region solve
over the whole Jacobian (``solver="dense"``) in the same run, for each number of points:
the time per working point (target <= 5 s, and flat in the number of points: linear), its
ratio to the recorded time (50 engine cycles per point) and previous / now, and the largest
difference of the two results in units of the previous result's own 1-sigma, and which
solver produced the default result (``schur``, or ``dense`` where the block-arrow iteration
stalled and fell back to it). One core:
``OPENBLAS_NUM_THREADS=1`` (set here before numpy is imported; with threaded BLAS on a busy
machine the dense solve's SVD costs far more). Run:

    PYTHONPATH=. python benchmarks/bench_calibrate.py [--points 2,4,8] [--no-transducers] [--no-engine]

Then (with the transducers, unless ``--no-engine``) the whole engine calibration
(:func:`engine_calibration`) on 2 and 4 points, beside the previous one without the learned
priors, harmonic limit, 1-σ factors and load-side search.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core

import time  # noqa: E402

import numpy as np  # noqa: E402

from vsensor.calibration.mechanics import calibrate_mechanics  # noqa: E402
from vsensor.estimators.combustion import FitOptions, measure  # noqa: E402
from vsensor.io.bench import load_bench  # noqa: E402

#: Working points (rpm, load) in the order they are added: both ends of speed and load first.
POINTS = ((800, 1.0), (1900, 0.25), (1200, 0.5), (1600, 0.75), (1000, 0.25), (1400, 1.0), (1900, 1.0),
          (800, 0.25), (1200, 1.0), (1600, 0.25), (1000, 0.75), (1400, 0.5))


def agreement(a, b) -> float:
    """The largest difference of two calibrations' log factors and loss torques [-], in
    units of ``a``'s own 1-σ.

    Parameters
    ----------
    a, b : vsensor.calibration.mechanics.MechanicsCalibration
        The reference and the other result.

    Returns
    -------
    float
        max |b − a| / σ_a over every log factor and loss torque [-].
    """
    dv = np.abs(np.asarray(b.v) - np.asarray(a.v)) / np.asarray(a.sigma_log)
    dl = np.abs(np.subtract(b.loss_torques, a.loss_torques)) / np.asarray(a.loss_sigmas)
    return float(max(dv.max(), dl.max()))


def main(counts=(2, 4, 8), transducers: bool = True, data_dir=None) -> list:
    """Measure and print the joint calibration's CPU time per working point.

    Parameters
    ----------
    counts : sequence of int
        Numbers of working points (at most ``len(POINTS)``).
    transducers : bool
        Calibrate with the recorded cylinder pressures.
    data_dir : str, optional
        A folder of test-cell files (default the test cell's cache).

    Returns
    -------
    list of dict
        Per count: ``points``, ``now_s``, ``previous_s`` [s CPU], ``recorded_s`` [s],
        ``nfev`` and ``previous_nfev`` [-], ``max_diff_sigma`` [-], ``solver`` (the one
        that produced the default result).
    """
    from vsensor.testcell.grid import bench_path  # the benchmark may generate the cell's points

    n_max = max(counts)
    benches = [load_bench(bench_path(r, l, data_dir=data_dir)) for r, l in POINTS[:n_max]]
    meas = [measure(b, wheel="optical") for b in benches]
    opt = FitOptions(use_transducers=transducers)
    spec = benches[0].spec
    calibrate_mechanics(meas[:2], spec, opt)  # warm-up: caches, lazy imports
    rows = []
    for n in counts:
        t, cal = {}, {}
        for solver in ("schur", "dense"):
            t0 = time.process_time()
            cal[solver] = calibrate_mechanics(meas[:n], spec, opt, solver=solver)
            t[solver] = time.process_time() - t0
        recorded = sum(b.n_cycles * 120.0 / b.rpm for b in benches[:n])
        rows.append({"points": n, "now_s": t["schur"], "previous_s": t["dense"], "recorded_s": recorded,
                     "nfev": cal["schur"].nfev, "previous_nfev": cal["dense"].nfev,
                     "max_diff_sigma": agreement(cal["dense"], cal["schur"]), "solver": cal["schur"].solver})
    print(f"mechanical calibration (calibrate_mechanics, {'with' if transducers else 'without'} transducers, "
          "every mechanical parameter), CPU time on one core; target <= 5 s per working point, linear")
    print(f"  {'points':>6} {'s/point':>8} {'x real time':>12} {'previous s/point':>17} {'previous/now':>13} "
          f"{'nfev':>5} {'prev nfev':>9} {'max diff [1-sigma]':>19} {'solver':>7}")
    for r in rows:
        n = r["points"]
        print(f"  {n:6d} {r['now_s'] / n:8.3f} {r['recorded_s'] / r['now_s']:12.1f} {r['previous_s'] / n:17.3f} "
              f"{r['previous_s'] / r['now_s']:13.1f} {r['nfev']:5d} {r['previous_nfev']:9d} "
              f"{r['max_diff_sigma']:19.4f} {r['solver']:>7}")
    return rows


def engine_calibration(counts=(2, 4), data_dir=None) -> list:
    """Measure and print the whole engine calibration's CPU time per working point.

    :func:`vsensor.pipeline.calibrate.calibrate_engine` is what ``vsensor calibrate`` runs:
    the wheel's teach-in and the mechanics as before, and now also, on the recordings'
    transducers, the learned combustion priors, the harmonic limit, the crank-only 1-σ
    factors (each a few crank-only estimates of every calibration point) and the search for
    a minimal load side against the described one (four more mechanical calibrations, each
    scored like the harmonic limit). Beside it the same call without those four
    (``learn_priors``, ``select_harmonics``, ``measure_sigma_scale`` off, ``identify_load``
    ``"never"``: the previous calibration) in the same run, and the same
    files calibrated as an engine described without a load side (the minimal load sides of
    :data:`vsensor.pipeline.calibrate.LOAD_SIDE_MODES_HZ` tried and scored too).

    Parameters
    ----------
    counts : sequence of int
        Numbers of working points (at most ``len(POINTS)``).
    data_dir : str, optional
        A folder of test-cell files (default the test cell's cache).

    Returns
    -------
    list of dict
        Per count: ``points``, ``now_s``, ``previous_s``, ``no_load_side_s`` [s CPU] and
        ``load_side_identified``.
    """
    from vsensor.pipeline.calibrate import calibrate_engine
    from vsensor.testcell.grid import bench_path

    benches = [load_bench(bench_path(r, l, data_dir=data_dir)) for r, l in POINTS[:max(counts)]]
    # the same engine as a description without its load side (not the preset, which has one)
    bare = benches[0].spec.without_load().replace(name=benches[0].spec.name + " (no load side described)")
    rows = []
    for n in counts:
        t0 = time.process_time()
        calibrate_engine(benches[:n])
        now = time.process_time() - t0
        t0 = time.process_time()
        calibrate_engine(benches[:n], learn_priors=False, select_harmonics=False, measure_sigma_scale=False,
                         identify_load="never")
        previous = time.process_time() - t0
        t0 = time.process_time()
        found = calibrate_engine(benches[:n], engine=bare)
        rows.append({"points": n, "now_s": now, "previous_s": previous, "no_load_side_s": time.process_time() - t0,
                     "load_side_identified": bool(found.load_side and found.load_side["identified"])})
    print("engine calibration (calibrate_engine = vsensor calibrate: wheel, mechanics, learned priors, harmonic "
          "limit, 1-sigma factors, load-side search), CPU time on one core; target <= 5 s per working point, linear")
    print("  (no load side described: the same files with the engine described without its load side, so that "
          "the minimal load sides are tried too)")
    print(f"  {'points':>6} {'s/point':>8} {'previous s/point':>17} {'now/previous':>13} "
          f"{'no load side described s/point':>31} {'identified':>10}")
    for r in rows:
        n = r["points"]
        print(f"  {n:6d} {r['now_s'] / n:8.3f} {r['previous_s'] / n:17.3f} {r['now_s'] / r['previous_s']:13.1f} "
              f"{r['no_load_side_s'] / n:31.3f} {str(r['load_side_identified']):>10}")
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", default="2,4,8", help="comma-separated numbers of working points")
    ap.add_argument("--no-transducers", action="store_true")
    ap.add_argument("--no-engine", action="store_true", help="skip the whole engine calibration's timing")
    ap.add_argument("--data-dir", default=None, help="folder of test-cell files (default: the cache)")
    a = ap.parse_args()
    main(tuple(int(x) for x in a.points.split(",")), not a.no_transducers, a.data_dir)
    if not a.no_transducers and not a.no_engine:
        engine_calibration(tuple(n for n in (2, 4) if n <= len(POINTS)), a.data_dir)
