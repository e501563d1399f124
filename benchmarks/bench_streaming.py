"""Throughput and latency of the per-cycle path (issue 12): all six cylinders at 1900 RPM.

Prints the batch per-cycle path's time per engine cycle and its ratio to real time, the
streaming path's (chunks of 0.5 ms of edges, as a DAQ would deliver them; CPU time of the
whole feeding loop, beside the previous implementation that merged every chunk into its
buffer at once: ``StreamingPerCycle.batch_chunks = False``), and the latency
of a firing's result after its segment ends, beside the issue's targets (≥ 100× real time;
results no later than one cycle after the cycle ends). Run:

    PYTHONPATH=. python benchmarks/bench_streaming.py [--rpm 1900] [--load 0.5] [--repeat 5]
        [--chunk-ms 0.5,5] [--data-dir DIR]

``--data-dir DIR`` reads ``DIR/wp_<rpm>rpm_<load>pct.npz`` instead of the synthetic cache
(the benchmark needs no truth file).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vsensor.estimators.percycle import per_cycle_from_edges
from vsensor.io.bench import load_bench
from vsensor.pipeline.batch import bench_edges
from vsensor.pipeline.streaming import StreamingPerCycle
from vsensor.testcell.grid import bench_path


def main(rpm: int = 1900, load: float = 0.5, repeat: int = 5, chunk_ms: float = 0.5, data_dir=None) -> dict:
    """Time the batch and the streaming per-cycle path on one working point; returns the figures."""
    bench = load_bench(bench_path(rpm, load, data_dir=data_dir))
    t, a = bench_edges(bench)
    spec = bench.spec
    t_cycle = 120.0 / rpm
    mean = {c: 15e5 for c in range(1, spec.n_cyl + 1)}
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = per_cycle_from_edges(t, a, spec, mean_imep_pa=mean)
        best = min(best, time.perf_counter() - t0)
    n_cyc = res.imep_pa.size / spec.n_cyl
    chunk = max(1, int(round(chunk_ms * 1e-3 / (t_cycle / 1440))))  # chunk_ms of edges
    s = StreamingPerCycle(spec, res.calibration, first_edge_deg=bench.optical_first_edge_deg)
    lat, out = [], []
    t_stream = 0.0
    for i in range(0, t.size, chunk):
        c0 = time.perf_counter()
        got = s.feed(t[i:i + chunk])
        dt = time.perf_counter() - c0
        t_stream += dt
        for r in got:  # latency: arrival of the chunk's last edge + compute, after the segment end
            seg_end_t = np.interp(np.radians(r.end_angle_deg - res.calibration.window_deg / 2), a, t)
            lat.append(t[min(i + chunk, t.size) - 1] - seg_end_t + dt)
        out.extend(got)
    cpu = {}
    for batched in (True, False):  # CPU time of the whole feeding loop: now, and merging every chunk (previous)
        cpu[batched] = np.inf
        for _ in range(repeat):
            s2 = StreamingPerCycle(spec, res.calibration, first_edge_deg=bench.optical_first_edge_deg)
            s2.batch_chunks = batched
            c0 = time.process_time()
            for i in range(0, t.size, chunk):
                s2.feed(t[i:i + chunk])
            cpu[batched] = min(cpu[batched], time.process_time() - c0)
    t_stream = cpu[True]
    fig = {"batch_ms_per_cycle": 1e3 * best / n_cyc, "batch_x_real_time": t_cycle * n_cyc / best,
           "stream_ms_per_cycle": 1e3 * t_stream / n_cyc, "stream_x_real_time": t_cycle * n_cyc / t_stream,
           "stream_previous_x_real_time": t_cycle * n_cyc / cpu[False], "stream_previous_over_now": cpu[False] / t_stream,
           "latency_max_ms": 1e3 * max(lat), "latency_max_cycles": max(lat) / t_cycle,
           "max_buffer_edges": s.max_buffer, "cycle_ms": 1e3 * t_cycle}
    print(f"per-cycle path, all {spec.n_cyl} cylinders, {rpm:g} RPM (engine cycle {fig['cycle_ms']:.1f} ms)")
    print(f"  batch     {fig['batch_ms_per_cycle']:.3f} ms/cycle = {fig['batch_x_real_time']:.0f}x real time"
          "   (target >= 100x)")
    print(f"  streaming {fig['stream_ms_per_cycle']:.3f} ms/cycle = {fig['stream_x_real_time']:.0f}x real time"
          f"   (chunks of {chunk} edges = {chunk_ms:g} ms; CPU time; target >= 100x); previous (every chunk "
          f"merged) {fig['stream_previous_x_real_time']:.0f}x, previous/now {fig['stream_previous_over_now']:.2f}")
    print(f"  latency after the segment end: max {fig['latency_max_ms']:.2f} ms = "
          f"{fig['latency_max_cycles']:.3f} cycles   (target <= 1 cycle after the cycle ends)")
    print(f"  buffer: at most {fig['max_buffer_edges']} edges (bounded, any record length)")
    return fig


def cli(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rpm", type=float, default=1900.0)
    ap.add_argument("--load", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--chunk-ms", default="0.5,5", help="comma-separated chunk lengths [ms]")
    ap.add_argument("--data-dir", default=None)
    a = ap.parse_args(argv)
    for ms in (float(x) for x in a.chunk_ms.split(",")):
        main(rpm=a.rpm, load=a.load, repeat=a.repeat, chunk_ms=ms, data_dir=a.data_dir)


if __name__ == "__main__":
    cli()
