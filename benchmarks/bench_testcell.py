"""Time and peak memory of the synthetic test cell (vsensor.testcell).

Prints, for one working point of ``--cycles`` cycles (default 50), the wall time of
``simulate_working_point`` split into its stages, the peak traced Python memory
(tracemalloc) and the process's peak resident set size, plus the file sizes written.
With ``--grid`` it also generates the whole 36-point grid into a temporary directory with
``--workers`` processes (default 2) and prints the wall time and the peak RSS of the
worker processes. ``--grid-points N`` times only N working points spread over the grid
(same workers) and scales their CPU time to all 36 points shared by the workers: a
cheaper estimate, labelled as one.
``--no-tracemalloc`` skips the second, traced run (the peak RSS is still printed). Targets
(issue 3): one working point < 10 s, the grid < 3 min on two cores, peak memory < 2 GiB.

    python benchmarks/bench_testcell.py [--rpm 1900] [--load 1.0] [--cycles 50] [--grid]
        [--grid-points N] [--workers 2] [--no-tracemalloc]
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
import tracemalloc
from pathlib import Path


def _rss_mib(who=resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0  # Linux: kB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rpm", type=float, default=1900.0)
    ap.add_argument("--load", type=float, default=1.0)
    ap.add_argument("--cycles", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", action="store_true", help="also time the whole 36-point grid")
    ap.add_argument("--grid-points", type=int, default=None,
                    help="time N points spread over the grid and scale to all 36 (implies --grid)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-tracemalloc", action="store_true", help="skip the traced-memory run")
    args = ap.parse_args()

    import vsensor.testcell as tc
    import vsensor.testcell.driveline as dl
    from vsensor.io.bench import save_working_point

    # stage timing through thin wrappers
    stages = {}
    orig_solve = dl.Driveline.solve

    def timed_solve(self, *a, **k):
        t0 = time.perf_counter()
        r = orig_solve(self, *a, **k)
        stages["driveline"] = time.perf_counter() - t0
        stages["iterations"] = r.iterations
        return r

    orig_p = tc.combustion.cylinder_pressure

    def timed_p(*a, **k):
        t0 = time.perf_counter()
        r = orig_p(*a, **k)
        stages["combustion"] = stages.get("combustion", 0.0) + time.perf_counter() - t0
        return r

    dl.Driveline.solve = timed_solve
    tc.combustion.cylinder_pressure = timed_p
    tc.simulate_working_point(args.rpm, args.load, n_cycles=2, seed=args.seed)  # warm imports/caches
    stages.clear()
    t0 = time.perf_counter()
    bench, truth = tc.simulate_working_point(args.rpm, args.load, n_cycles=args.cycles, seed=args.seed)
    wall = time.perf_counter() - t0
    cpu = resource.getrusage(resource.RUSAGE_SELF)
    dl.Driveline.solve = orig_solve
    tc.combustion.cylinder_pressure = orig_p
    peak = float("nan")
    if not args.no_tracemalloc:  # memory in a second run (tracemalloc slows numpy down: not timed)
        tracemalloc.start()
        tc.simulate_working_point(args.rpm, args.load, n_cycles=args.cycles, seed=args.seed)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    print(f"one working point: {args.rpm:g} RPM, {100 * args.load:g} % load, {args.cycles} cycles")
    print(f"  wall time            {wall:8.2f} s   (target < 10 s)")
    print(f"    combustion         {stages.get('combustion', float('nan')):8.2f} s")
    print(f"    driveline          {stages.get('driveline', float('nan')):8.2f} s   "
          f"({stages.get('iterations')} fixed-point iterations)")
    print(f"    rest (conditions, sensors) {wall - stages.get('combustion', 0) - stages.get('driveline', 0):6.2f} s")
    print(f"  process CPU time so far {cpu.ru_utime + cpu.ru_stime:6.2f} s (incl. imports and warm-up)")
    if not args.no_tracemalloc:
        print(f"  peak traced memory   {peak / 2**20:8.1f} MiB")
    print(f"  peak RSS (process)   {_rss_mib():8.1f} MiB   (target < 2048 MiB)")
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        bp, tp = save_working_point(bench, truth, Path(d) / "wp")
        t_save = time.perf_counter() - t0
        print(f"  save (bench stored, truth deflated) {t_save:5.2f} s;  bench {bp.stat().st_size / 1e6:.1f} MB, "
              f"truth {tp.stat().st_size / 1e6:.1f} MB")

    if args.grid or args.grid_points:
        from vsensor.testcell import GRID
        from vsensor.testcell.grid import simulate_grid

        n = len(GRID) if not args.grid_points else max(1, min(args.grid_points, len(GRID)))
        points = [GRID[round(i * (len(GRID) - 1) / max(n - 1, 1))] for i in range(n)]
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            paths = simulate_grid(d, n_cycles=args.cycles, seed=args.seed, workers=args.workers,
                                  points=points, progress=False)
            wall = time.perf_counter() - t0
            size = sum(p.stat().st_size + p.with_name(p.name[:-4] + ".truth.npz").stat().st_size for p in paths)
        scale = len(GRID) / len(paths)
        if len(paths) == len(GRID):
            print(f"whole grid: {len(paths)} working points x {args.cycles} cycles, {args.workers} workers")
            print(f"  wall time            {wall:8.1f} s   (target < 180 s)")
        else:
            print(f"grid estimate: {len(paths)} of {len(GRID)} working points x {args.cycles} cycles "
                  f"({', '.join(f'{r} RPM/{100 * l:g} %' for r, l in points)}), {args.workers} workers")
            ch = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = ch.ru_utime + ch.ru_stime  # all worker processes, imports included
            print(f"  wall time            {wall:8.1f} s;  worker CPU time {cpu:.1f} s -> whole grid about "
                  f"{cpu * scale / args.workers:.0f} s on {args.workers} workers   (target < 180 s)")
        print(f"  peak RSS (largest worker) {_rss_mib(resource.RUSAGE_CHILDREN):6.1f} MiB")
        print(f"  files                {size / 1e6:8.1f} MB" + (f" -> whole grid about {size * scale / 1e6:.0f} MB"
                                                             if scale > 1 else ""))


if __name__ == "__main__":
    main()
