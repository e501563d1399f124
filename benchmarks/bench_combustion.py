"""Benchmark: accuracy and speed of the model-based combustion estimator (issue 9).

For every working point (default 800–1900 RPM × 25/50/100 % load) and wheel, the default
estimate (``estimate_bench(method="combustion")``) is scored against the test cell's truth
(the truth is read here, never by the estimator) and the **worst cylinder**'s errors are
printed next to the issue's targets (optical: IMEP ≤ 2 % (≤ 0.3 bar), CA50 ≤ 1°, Pmax ≤ 5 %,
location ≤ 1.5°, RMSE −60…+120° ≤ 5 % of Pmax; inductive: twice those). Then the time of
the estimate (signal chain + fit + metrics) per working point, per engine cycle of the
recording and as a real-time factor (record duration / compute time) at 1900 RPM.

    python benchmarks/bench_combustion.py [--points 800:0.25,...] [--wheels optical,inductive]
        [--no-transducers] [--engine ENGINE.json] [--calibrate] [--data-dir DIR]

``--data-dir DIR`` reads the bench files ``DIR/wp_<rpm>rpm_<load>pct.npz`` instead of the
synthetic cache; a working point without its truth file (a real recording) gets its times
only, its error columns show ``n/a``.

``--calibrate`` first runs the mechanical self-calibration jointly over the listed points
(with or without transducers as the estimates) and estimates with the calibrated engine.
Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small dense problems: threads only contend

import numpy as np  # noqa: E402

from vsensor.calibration.mechanics import calibrate_mechanics  # noqa: E402
from vsensor.estimators.combustion import FitOptions, measure  # noqa: E402
from vsensor.evaluation.metrics import combustion_errors  # noqa: E402
from vsensor.evaluation.scoring import true_cycle_averages  # noqa: E402
from vsensor.io.bench import load_bench, load_truth, truth_path_for  # noqa: E402
from vsensor.pipeline.bench import estimate_bench  # noqa: E402
from vsensor.spec import EngineSpec  # noqa: E402

KEYS = (("imep_error_pct", "IMEP%", 2.0), ("imep_error_bar", "IMEPbar", 0.3), ("ca50_error_deg", "CA50", 1.0),
        ("p_max_error_pct", "Pmax%", 5.0), ("theta_max_error_deg", "loc", 1.5), ("rmse_pct", "RMSE%", 5.0))
DEFAULT_POINTS = "800:0.25,800:0.5,800:1.0,1200:0.25,1200:0.5,1200:1.0,1600:0.25,1600:0.5,1600:1.0,1900:0.25,1900:0.5,1900:1.0"


def worst_errors(res, bench, truth):
    spec = bench.spec
    p_true, _ = true_cycle_averages(truth, res.grid_deg)
    rows = [combustion_errors(res.grid_deg, e.pressure, p_true[c - 1], spec, spec.tdc_deg[c - 1])
            for c, e in res.estimates.items()]
    out = {}
    for k, _, _ in KEYS:
        v = np.array([r[k] if r[k] is not None else np.nan for r in rows], float)
        out[k] = float(v[np.nanargmax(np.abs(v))]) if np.any(np.isfinite(v)) else float("nan")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", default=DEFAULT_POINTS)
    ap.add_argument("--wheels", default="optical,inductive")
    ap.add_argument("--no-transducers", action="store_true")
    ap.add_argument("--engine", default=None)
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--data-dir", default=None, help="folder of bench files (default: the synthetic cache)")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    from vsensor.testcell.grid import bench_path  # the benchmark may generate/load the cell's points

    pts = [(float(a), float(b)) for a, b in (s.split(":") for s in args.points.split(","))]
    benches = [(rpm, load, load_bench(bench_path(rpm, load, data_dir=args.data_dir))) for rpm, load in pts]
    engine = EngineSpec.from_dict(json.load(open(args.engine))["engine"]) if args.engine else None
    tr = not args.no_transducers
    all_rows = []
    for wheel in args.wheels.split(","):
        eng = engine
        if args.calibrate:
            t0 = time.perf_counter()
            meas = [measure(b, wheel=wheel) for _, _, b in benches]
            cal = calibrate_mechanics(meas, benches[0][2].spec, FitOptions(use_transducers=tr))
            eng = cal.engine
            print(f"calibration ({wheel}, {'with' if tr else 'without'} transducers, {len(meas)} points): "
                  f"{time.perf_counter() - t0:.1f} s; factors "
                  + ", ".join(f"{k} {f:.3f}" for k, (f, _) in cal.factors().items())
                  + f", friction x{cal.friction_factor:.3f}")
        print(f"\nwheel={wheel} transducers={tr} engine={'calibrated' if args.calibrate else (args.engine or 'nominal')}"
              " -- worst cylinder (targets: " + ", ".join(f"{n} {t * (1 if wheel == 'optical' else 2):g}"
                                                          for _, n, t in KEYS) + ")")
        print(f"{'rpm':>5} {'load':>5} | " + " ".join(f"{n:>7s}" for _, n, _ in KEYS) + f" | {'ms':>6} {'RTx':>6}")
        for rpm, load, b in benches:
            t0 = time.perf_counter()
            res = estimate_bench(b, wheel=wheel, engine=eng, transducers=tr)
            dt = time.perf_counter() - t0
            has_truth = truth_path_for(b.path).exists()
            w = worst_errors(res, b, load_truth(truth_path_for(b.path))) if has_truth else \
                {k: float("nan") for k, _, _ in KEYS}
            rec_s = res.calibration["fit"]["n_cycles"] * 120.0 / rpm
            rt = rec_s / dt
            flag = lambda k, t: "*" if abs(w[k]) > t * (1 if wheel == "optical" else 2) else " "  # noqa: E731
            print(f"{rpm:5.0f} {load:5.2f} | " + " ".join(f"{w[k]:6.2f}{flag(k, t)}" if has_truth else f"{'n/a':>7s}"
                                                         for k, _, t in KEYS)
                  + f" | {1e3 * dt:6.0f} {rt:6.1f}" + ("" if has_truth else "  (no truth file: time only)"))
            all_rows.append({"wheel": wheel, "speed_rpm": rpm, "load_frac": load, **w, "time_s": dt, "realtime_factor": rt,
                             "fit_time_s": res.calibration["fit"]["time_s"], "nfev": res.calibration["fit"]["nfev"]})
    fast = [r for r in all_rows if r["speed_rpm"] == max(p[0] for p in pts)]
    if fast:
        t = np.mean([r["time_s"] for r in fast])
        n_cyc = benches[-1][2].n_cycles - 2
        print(f"\nat {fast[0]['speed_rpm']:.0f} RPM: {1e3 * t:.0f} ms per working point ({n_cyc} cycles), "
              f"{1e3 * t / n_cyc:.2f} ms per cycle (an engine cycle lasts {120e3 / fast[0]['speed_rpm']:.1f} ms), "
              f"real-time factor {np.mean([r['realtime_factor'] for r in fast]):.1f}x (target 100x)")
    print("(* = above target)")
    if args.json:
        json.dump(all_rows, open(args.json, "w"), indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
