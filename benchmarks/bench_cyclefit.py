"""Throughput and latency of per-cycle combustion: all six cylinders, 1900 RPM.

Prints, beside the targets (the per-cycle inversion ≥ 1000× faster than real time on one
core, the streaming path ≥ 100× with results no later than one cycle after the cycle ends):

* the cycle-averaged combustion fit of the record (made once per working point), per cycle
  of the record it covers;
* the signal chain (tooth times → speed, sensor faults checked and repaired), shared by the
  mean fit and the per-cycle path;
* the record path (:func:`vsensor.estimators.cyclefit.per_cycle_combustion`: every cycle's
  IMEP, CA50, peak pressure and location from the whole record at once, given the speed):
  (a) per *additional* cycle, from sub-records of 12 and 48 of the record's cycles (the
  difference of their times over the 36 cycles between them), the whole path and the
  inversion alone with its model given, and the model's setup (made once per working point
  and record length) at 12 cycles as a per-record cost; (b) the total per cycle of the whole
  record, setup included. Each beside the previous implementation in the same run
  (``_per_cycle_combustion_reference`` / ``_ReferenceCycleModel`` with the flywheel
  response's previous frequency-major Thomas sweeps, ``_tridiagonal_response_columns``: every record's normal
  equations formed bin by bin from its equations, the metrics linearised key by key);
* the streaming path (:class:`vsensor.pipeline.streaming.StreamingCombustion`, blocks of 8
  cycles, the edges delivered in chunks of ``chunk_ms`` ms (0.5 and 5) as a DAQ would): CPU time
  per cycle of the whole feeding loop, beside the previous block model
  (``_ReferenceCycleModel``), and the latency of a cycle's results after the cycle's end.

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

from vsensor.estimators import combustion  # noqa: E402
from vsensor.estimators.combustion import (  # noqa: E402
    FitOptions,
    fit_working_point,
    measure,
    record_speed,
)
from vsensor.estimators.cyclefit import (  # noqa: E402
    PER_CYCLE_KEYS,
    CycleModel,
    CycleOptions,
    _per_cycle_combustion_reference,
    _ReferenceCycleModel,
    cycle_window,
    per_cycle_combustion,
    record_cycles,
)
from vsensor.io.bench import load_bench  # noqa: E402
from vsensor.pipeline.streaming import StreamingCombustion  # noqa: E402
from vsensor.signals.wheel import OPTICAL, edge_angles_from_times  # noqa: E402
from vsensor.spec import engine_with_load  # noqa: E402
from vsensor.testcell.grid import bench_path  # noqa: E402

_ROWS = combustion._tridiagonal_response  # the flywheel response's sweeps over node-major rows (now)


def _best(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _sub_record(speed, n_cycles: int, offset_deg: float):
    """The record's speed ``(theta_rad, omega, pitch_deg)`` cut after its first ``n_cycles``
    complete analysed cycles (the cut cycle is incomplete and dropped by record_cycles)."""
    th, om, pitch = speed
    c0 = int(np.floor((np.degrees(th[0]) - offset_deg) / 720.0)) + 1  # the first complete cycle
    keep = np.degrees(th) < 720.0 * (c0 + n_cycles + 0.5) + offset_deg
    return th[keep], om[keep], pitch


def _record_costs(meas, fit, spec, repeat: int, sizes=(12, 48)) -> dict:
    """Times [s] of the record path on sub-records of ``sizes`` cycles, now and previous:
    the whole path, the inversion with its model given, the model's setup."""
    opt = cycle_window(spec, CycleOptions())
    out = {}
    for name, whole, model_cls in (("now", per_cycle_combustion, CycleModel),
                                   ("previous", _per_cycle_combustion_reference, _ReferenceCycleModel)):
        # previous: the flywheel response's Thomas sweeps over strided columns too
        combustion._tridiagonal_response = _ROWS if name == "now" else combustion._tridiagonal_response_columns
        for n in sizes:
            sub = _sub_record(meas.speed, n, opt.offset_deg)
            cycles, per, pitch = record_cycles(sub, meas.wheel, opt.step_deg, opt.offset_deg)
            assert cycles.size == n, (cycles.size, n)
            t_whole, _ = _best(lambda: whole(sub, fit, spec, meas), repeat)
            t_setup, model = _best(lambda: model_cls(fit, spec, meas, n, pitch, opt), repeat)
            t_inv, _ = _best(lambda: (record_cycles(sub, meas.wheel, opt.step_deg, opt.offset_deg),
                                      model.estimate(cycles, per)), repeat)
            out[name, n] = {"whole": t_whole, "setup": t_setup, "inversion": t_inv}
    combustion._tridiagonal_response = _ROWS
    return out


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
    t_rec0, _ = _best(lambda: _per_cycle_combustion_reference(meas.speed, fit, spec, meas), repeat)  # previous
    sizes = (12, 48)
    costs = _record_costs(meas, fit, spec, max(repeat, 5), sizes)
    extra = {(name, part): (costs[name, sizes[1]][part] - costs[name, sizes[0]][part]) / (sizes[1] - sizes[0])
             for name in ("now", "previous") for part in ("whole", "inversion", "setup")}
    # streaming: a model prepared once for the block length, the noise of the record path
    cycles, per, pitch = record_cycles(bench, "optical")
    model = CycleModel(fit, spec, meas, block, pitch, CycleOptions(metrics=PER_CYCLE_KEYS), noise=cc.noise)
    model0 = _ReferenceCycleModel(fit, spec, meas, block, pitch, CycleOptions(metrics=PER_CYCLE_KEYS), noise=cc.noise)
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
        for m in (model, model0):  # CPU time of the feeding loop: now, and the previous block model
            cpu[m] = np.inf
            for _ in range(repeat):
                s = StreamingCombustion(m, pitch, bench.optical_first_edge_deg, mean_cycle=ref)
                c0 = time.process_time()
                for i in range(0, t.size, chunk):
                    s.feed(t[i:i + chunk])
                cpu[m] = min(cpu[m], time.process_time() - c0)
        streams.append((ms, chunk, cpu[model], lat_best, cpu[model0]))
    n_stream = cycles.size
    fig = {"cycle_ms": 1e3 * t_cycle, "n_cycles": n_cyc, "signal_ms_per_cycle": 1e3 * t_sig / n_cyc,
           "fit_ms_per_cycle": 1e3 * t_fit / n_cyc, "record_ms_per_cycle": 1e3 * t_rec / n_cyc,
           "record_x_real_time": t_cycle * n_cyc / t_rec,
           "record_with_fit_x_real_time": t_cycle * n_cyc / (t_rec + t_fit + t_sig),
           "record_previous_x_real_time": t_cycle * n_cyc / t_rec0, "record_previous_over_now": t_rec0 / t_rec,
           "extra_cycles": list(sizes),
           "extra_ms_per_cycle": 1e3 * extra["now", "whole"], "extra_x_real_time": t_cycle / extra["now", "whole"],
           "extra_previous_x_real_time": t_cycle / extra["previous", "whole"],
           "extra_inversion_ms_per_cycle": 1e3 * extra["now", "inversion"],
           "extra_inversion_x_real_time": t_cycle / extra["now", "inversion"],
           "extra_inversion_previous_x_real_time": t_cycle / extra["previous", "inversion"],
           "extra_setup_ms_per_cycle": 1e3 * extra["now", "setup"],
           "setup_ms_per_record": 1e3 * costs["now", sizes[0]]["setup"],
           "setup_previous_ms_per_record": 1e3 * costs["previous", sizes[0]]["setup"],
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
    a, b = fig["extra_cycles"]
    print(f"  record path, per additional cycle ({a} -> {b} cycles): {fig['extra_ms_per_cycle']:.4f} ms = "
          f"{fig['extra_x_real_time']:.0f}x real time   (target >= 1000x); previous "
          f"{fig['extra_previous_x_real_time']:.0f}x")
    print(f"    of which the inversion, model given  {fig['extra_inversion_ms_per_cycle']:.4f} ms = "
          f"{fig['extra_inversion_x_real_time']:.0f}x (grid and solve; previous "
          f"{fig['extra_inversion_previous_x_real_time']:.0f}x), the model's setup "
          f"{fig['extra_setup_ms_per_cycle']:.4f} ms")
    print(f"    model setup (once per record)       {fig['setup_ms_per_record']:.2f} ms at {a} cycles; previous "
          f"{fig['setup_previous_ms_per_record']:.2f} ms")
    print(f"  record path, total ({n_cyc} cycles)  {fig['record_ms_per_cycle']:.3f} ms/cycle = "
          f"{fig['record_x_real_time']:.0f}x real time (setup included); with the signal chain and mean fit "
          f"{fig['record_with_fit_x_real_time']:.0f}x; previous "
          f"{fig['record_previous_x_real_time']:.0f}x, previous/now {fig['record_previous_over_now']:.2f}")
    for st in fig["stream"]:
        print(f"  streaming ({block}-cycle blocks)    {st['ms_per_cycle']:.3f} ms/cycle = {st['x_real_time']:.0f}x real "
              f"time, latency after the cycle end max {st['latency_max_cycles']:.3f} cycles   (chunks of "
              f"{st['chunk_edges']} edges = {st['chunk_ms']:g} ms; target >= 100x, <= 1 cycle); previous "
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
