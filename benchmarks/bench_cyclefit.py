"""Throughput and latency of per-cycle combustion (issue 12): all six cylinders, 1900 RPM.

Prints, beside the issue's targets (the per-cycle path ≥ 100× faster than real time on one
core; results no later than one cycle after the cycle ends):

* the cycle-averaged combustion fit of the record (made once per working point), per cycle
  of the record it covers;
* the signal chain (tooth times → speed, sensor faults checked and repaired), shared by the
  mean fit and the per-cycle path;
* the record path (:func:`vsensor.estimators.cyclefit.per_cycle_combustion`: every cycle's
  IMEP, CA50, peak pressure and location from the whole record at once, given the speed),
  beside the previous implementation in the same run (the torque sensitivities' spectrum
  from one FFT of the whole zero-padded record instead of the chirp z-transform);
* the streaming path (:class:`vsensor.pipeline.streaming.StreamingCombustion`, blocks of 8
  cycles, the edges delivered in chunks of ``chunk_ms`` ms (0.5 and 5) as a DAQ would): CPU time
  per cycle of the whole feeding loop, beside the previous implementation that merged every
  chunk into its buffer (``StreamingCombustion.batch_chunks = False``), and the latency of a
  cycle's results after the cycle's end.

Run: ``PYTHONPATH=. python benchmarks/bench_cyclefit.py [--rpm 1900] [--load 0.5]``. One
core: set ``OPENBLAS_NUM_THREADS=1`` (done here before numpy is imported), as an ECU would
have; BLAS threads only slow these small solves.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from vsensor.estimators.combustion import (  # noqa: E402
    FitOptions,
    fit_working_point,
    measure,
    record_speed,
)
from vsensor.estimators import cyclefit  # noqa: E402
from vsensor.estimators.cyclefit import (  # noqa: E402
    PER_CYCLE_KEYS,
    CycleModel,
    CycleOptions,
    per_cycle_combustion,
    record_cycles,
)
from vsensor.io.bench import load_bench  # noqa: E402
from vsensor.pipeline.streaming import StreamingCombustion  # noqa: E402
from vsensor.signals.wheel import OPTICAL, edge_angles_from_times  # noqa: E402
from vsensor.spec import engine_with_load  # noqa: E402
from vsensor.testcell.grid import bench_path  # noqa: E402


def _best(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(rpm: float = 1900, load: float = 0.5, repeat: int = 3, chunk_ms=(0.5, 5.0), block: int = 8,
         quiet: bool = False) -> dict:
    bench = load_bench(bench_path(rpm, load))
    spec, _ = engine_with_load(bench.spec)
    t_cycle = 120.0 / rpm
    t_sig, _ = _best(lambda: record_speed(bench, "optical"), repeat)  # the signal chain (faults repaired)
    meas = measure(bench, wheel="optical")
    t_fit, fit = _best(lambda: fit_working_point(meas, spec, FitOptions(use_transducers=False)), repeat)
    t_rec, cc = _best(lambda: per_cycle_combustion(meas.speed, fit, spec, meas), repeat)
    n_cyc = int(cc.cycles.size)
    # previous: the torque sensitivities' spectrum from one FFT of the whole zero-padded record
    fast = cyclefit._zero_padded_dft
    cyclefit._zero_padded_dft = lambda x, n_total, k0, m: np.fft.rfft(x, n=n_total, axis=-1)[..., k0:k0 + m]
    try:
        t_rec0, _ = _best(lambda: per_cycle_combustion(meas.speed, fit, spec, meas), repeat)
    finally:
        cyclefit._zero_padded_dft = fast
    # streaming: a model prepared once for the block length, the noise of the record path
    cycles, per, pitch = record_cycles(bench, "optical")
    model = CycleModel(fit, spec, meas, block, pitch, CycleOptions(metrics=PER_CYCLE_KEYS), noise=cc.noise)
    ref = per.mean(axis=0)
    t = np.asarray(bench.optical_edge_times, float)
    ang = edge_angles_from_times(t, OPTICAL, first_edge_deg=bench.optical_first_edge_deg)
    streams = []
    for ms in chunk_ms:
        chunk = max(1, int(round(ms * 1e-3 / (t_cycle / 1440))))
        best, lat_best = np.inf, []
        for _ in range(repeat):
            s = StreamingCombustion(model, pitch, bench.optical_first_edge_deg, mean_cycle=ref)
            lat, n_out, t_stream = [], 0, 0.0
            for i in range(0, t.size, chunk):
                c0 = time.perf_counter()
                got = s.feed(t[i:i + chunk])
                dt = time.perf_counter() - c0
                t_stream += dt
                t_arr = t[min(i + chunk, t.size) - 1]
                for r in got:
                    if n_out >= 1:  # after the first block (which reports its earlier cycles at once)
                        end_t = np.interp(np.radians(720.0 * (r["cycle"] + 1)), ang, t)
                        lat.append(t_arr - end_t + dt)
                n_out += len(got) and 1
            if t_stream < best:
                best, lat_best = t_stream, lat
        cpu = {}
        for batched in (True, False):  # CPU time of the feeding loop: now, and every chunk merged (previous)
            cpu[batched] = np.inf
            for _ in range(repeat):
                s = StreamingCombustion(model, pitch, bench.optical_first_edge_deg, mean_cycle=ref)
                s.batch_chunks = batched
                c0 = time.process_time()
                for i in range(0, t.size, chunk):
                    s.feed(t[i:i + chunk])
                cpu[batched] = min(cpu[batched], time.process_time() - c0)
        streams.append((ms, chunk, cpu[True], lat_best, cpu[False]))
    n_stream = cycles.size
    fig = {"cycle_ms": 1e3 * t_cycle, "n_cycles": n_cyc, "signal_ms_per_cycle": 1e3 * t_sig / n_cyc,
           "fit_ms_per_cycle": 1e3 * t_fit / n_cyc, "record_ms_per_cycle": 1e3 * t_rec / n_cyc,
           "record_x_real_time": t_cycle * n_cyc / t_rec,
           "record_with_fit_x_real_time": t_cycle * n_cyc / (t_rec + t_fit + t_sig),
           "record_previous_x_real_time": t_cycle * n_cyc / t_rec0, "record_previous_over_now": t_rec0 / t_rec,
           "stream": [{"chunk_ms": ms, "chunk_edges": ch, "ms_per_cycle": 1e3 * b / n_stream,
                       "x_real_time": t_cycle * n_stream / b, "previous_x_real_time": t_cycle * n_stream / b0,
                       "previous_over_now": b0 / b,
                       "latency_max_cycles": max(lt) / t_cycle if lt else float("nan")}
                      for ms, ch, b, lt, b0 in streams],
           "max_buffer_edges": s.max_buffer, "block_cycles": block}
    if quiet:
        return fig
    print(f"per-cycle combustion, all {spec.n_cyl} cylinders, {rpm:g} RPM {100 * load:g} % load "
          f"(engine cycle {fig['cycle_ms']:.1f} ms, {n_cyc} cycles), one core")
    print(f"  signal chain (edges->speed)  {fig['signal_ms_per_cycle']:.3f} ms per cycle (tooth faults checked, shared)")
    print(f"  mean fit (once per record)   {fig['fit_ms_per_cycle']:.3f} ms per cycle of the record")
    print(f"  record path                  {fig['record_ms_per_cycle']:.3f} ms/cycle = "
          f"{fig['record_x_real_time']:.0f}x real time   (target >= 1000x); with the signal chain and mean fit "
          f"{fig['record_with_fit_x_real_time']:.0f}x; previous (one long FFT of the sensitivities) "
          f"{fig['record_previous_x_real_time']:.0f}x, previous/now {fig['record_previous_over_now']:.2f}")
    for st in fig["stream"]:
        print(f"  streaming ({block}-cycle blocks)    {st['ms_per_cycle']:.3f} ms/cycle = {st['x_real_time']:.0f}x real "
              f"time, latency after the cycle end max {st['latency_max_cycles']:.3f} cycles   (chunks of "
              f"{st['chunk_edges']} edges = {st['chunk_ms']:g} ms; target <= 1 cycle); previous (every chunk merged) "
              f"{st['previous_x_real_time']:.0f}x, previous/now {st['previous_over_now']:.2f}")
    print(f"  buffer                       at most {fig['max_buffer_edges']} edges (bounded, any record length)")
    return fig


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rpm", type=float, default=1900)
    ap.add_argument("--load", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--chunk-ms", type=float, nargs="+", default=[0.5, 5.0])
    ap.add_argument("--json", action="store_true", help="print the figures as JSON only")
    a = ap.parse_args()
    out = main(a.rpm, a.load, a.repeat, a.chunk_ms, quiet=a.json)
    if a.json:
        import json

        print(json.dumps(out))
