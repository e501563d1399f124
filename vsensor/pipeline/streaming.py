"""Streaming per-cycle estimates: edge time stamps in, each firing's result out as soon as
its segment is complete (beyond the thesis).

:class:`StreamingPerCycle` consumes the edge times of a wheel without a gap (the optical
disk: edge k at ``first_edge_deg + k · pitch``) in chunks of any size, as a DAQ or an ECU
delivers them, and emits a :class:`FiringResult` for every firing once the crank has passed
its segment's end boundary plus half the speed window (own angle φ₀ + 120° + w/2 = 125° with
the defaults: the result of a firing is out while its own cycle, which ends at own angle
360°, is still running). The arithmetic is that of the batch path
(:func:`vsensor.estimators.percycle.per_cycle_from_edges`) on the same edges and calibration,
so the numbers are identical (tested). Memory is bounded: only the edges of the current
boundary's window are kept (a few hundred time stamps), whatever the recording's length.

Per-edge work is batched: a chunk that cannot complete anything yet is checked (strictly
increasing, after the previous one) and kept as it is; the chunks are merged and the
boundaries (or cycles) evaluated only once the stream has passed the next one. A small
chunk (0.5 ms of edges, 11 time stamps at 1900 RPM) so costs a few microseconds.
Memory bound: :class:`StreamingPerCycle` holds at most one boundary window plus one
segment plus one chunk of edges (w + 720°/n_cyl + chunk: under 300 + chunk time stamps for
the optical disk with the defaults, 8 bytes each); :class:`StreamingCombustion` one engine
cycle of edges plus one chunk (1 440 + chunk for the optical disk) and its block of cycles on
the model grid (block × 720°/step values); neither grows with the recording.

The cycle-averaged reference (:class:`vsensor.estimators.percycle.PerCycleCalibration`) is
given: the slow cycle-averaged fit is made once (from an earlier recording, or refreshed now
and then by the caller) and the stream tracks every firing around it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from vsensor.conventions import CYCLE_DEG
from vsensor.errors import VsensorError
from vsensor.estimators.cyclefit import (PER_CYCLE_KEYS, BlockEstimator, CycleModel, CycleOptions, cycle_window,
                                         record_cycles)
from vsensor.estimators.percycle import (
    PerCycleCalibration,
    firing_order,
    per_cycle_from_works,
)
from vsensor.models.torques import inertia
from vsensor.spec import EngineSpec, engine_with_load

__all__ = ["FiringResult", "StreamingPerCycle", "stream_edges", "StreamingCombustion", "stream_combustion",
           "combustion_stream"]


@dataclass(frozen=True)
class FiringResult:
    """One firing: ``cylinder``, ``cycle`` (TDC at tdc + 720·cycle deg), ``work`` [J],
    ``imep_pa`` and ``sigma_pa`` [Pa], ``end_angle_deg`` the angle at which it became
    available, ``available_time`` [s] the time stamp of the edge that completed it.

    Parameters
    ----------
    cylinder : int
        The cylinder (1-based).
    cycle : int
        The cycle index.
    work : float
        The segment's kinetic-energy change [J].
    imep_pa, sigma_pa : float
        The firing's net IMEP and its 1-σ [Pa].
    end_angle_deg : float
        Crank angle at which it became available [deg].
    available_time : float
        Time stamp of the edge that completed it [s].
    """

    cylinder: int
    cycle: int
    work: float
    imep_pa: float
    sigma_pa: float
    end_angle_deg: float
    available_time: float


def _checked_chunk(edge_times, last_t: float) -> np.ndarray:
    """A chunk of edge times [s] as a flat array of its own (a DAQ may reuse its buffer);
    refused unless strictly increasing and after the previous chunk's last edge ``last_t``."""
    t_new = np.array(edge_times, float)
    if t_new.ndim != 1:
        t_new = t_new.ravel()
    # count_nonzero: the cheapest test of a small chunk (a stream calls this for every chunk)
    if t_new.size and (t_new[0] <= last_t or np.count_nonzero(t_new[1:] <= t_new[:-1])):
        raise VsensorError("edge times must be strictly increasing across chunks")
    return t_new


class _EdgeBuffer:
    """The edges a stream holds: the processed buffer ``t`` (global index of its first edge
    ``k0``) and the chunks received since (kept as a list until enough edges have arrived to
    complete something: a small chunk then costs an append, not a copy of the buffer)."""

    def __init__(self):
        self.t = np.empty(0)
        self.k0 = 0
        self.pending = []
        self.n_total = 0  # edges received so far
        self.last_t = -math.inf

    def add(self, edge_times) -> int:
        """Check and keep a chunk; returns the global index of the last edge received (−1: none)."""
        t_new = _checked_chunk(edge_times, self.last_t)
        if t_new.size:
            self.last_t = float(t_new[-1])
            self.pending.append(t_new)
            self.n_total += t_new.size
        return self.n_total - 1

    def merge(self) -> np.ndarray:
        """Append the pending chunks to the buffer; returns it."""
        if self.pending:
            self.t = np.concatenate([self.t, *self.pending]) if self.t.size else np.concatenate(self.pending)
            self.pending = []
        return self.t

    def drop(self, n: int) -> None:
        """Forget the buffer's first ``n`` edges."""
        if n > 0:
            self.t = self.t[n:]
            self.k0 += n


class StreamingPerCycle:
    """Incremental per-firing IMEP from edge time stamps (module docstring).

    Parameters: ``spec`` the nominal engine; ``calibration`` the cycle-averaged reference;
    ``pitch_deg`` the wheel's edge pitch [deg] (0.5 for the optical disk);
    ``first_edge_deg`` the crank angle of the first edge [deg]. :meth:`StreamingPerCycle.feed` takes a chunk
    of edge times [s] (increasing, continuing the previous chunk) and returns the firings
    completed by it.

    Parameters
    ----------
    spec : EngineSpec
        The nominal engine.
    calibration : vsensor.estimators.percycle.PerCycleCalibration
        The cycle-averaged reference.
    pitch_deg : float
        The wheel's edge pitch [deg].
    first_edge_deg : float
        Crank angle of the first edge [deg].
    """

    #: Keep a chunk that cannot complete a firing as it is and merge the chunks only when one
    #: can (False: merge every chunk into the buffer at once, the previous implementation,
    #: kept for the benchmarks; the results are the same).
    batch_chunks = True

    def __init__(self, spec: EngineSpec, calibration: PerCycleCalibration, pitch_deg: float = 0.5,
                 first_edge_deg: float = 0.0):
        self.spec = spec
        self.cal = calibration
        self.pitch = math.radians(pitch_deg)
        self.a0 = math.radians(first_edge_deg)
        self.seg = CYCLE_DEG / spec.n_cyl
        self.order = firing_order(spec)
        self.tdc0 = float(np.mod(spec.tdc_deg[self.order[0] - 1], CYCLE_DEG))
        self.h = calibration.window_deg / 2.0
        self._buf = _EdgeBuffer()  # buffered edge times
        self._need = -1  # global index of the last edge below which no boundary can complete
        self._next = None  # index of the next boundary to evaluate
        self._e_prev = None  # energy of the previous boundary
        self._state = None  # δA of the two previous firings
        self.max_buffer = 0  # largest number of buffered edges so far (memory check)
        # J(θ) at the boundaries: one value per boundary phase (n_cyl of them per cycle)
        b = np.deg2rad(self._bdeg(0) + self.seg * np.arange(spec.n_cyl))
        self._j = inertia(b, spec)
        self._hr = math.radians(self.h)

    def _bdeg(self, i: int) -> float:
        return self.tdc0 + self.cal.start_deg + self.seg * i

    def _need_next(self) -> None:
        # the next boundary needs the edge at its end angle: with fewer edges, feed only keeps
        # the chunk (one edge of margin below the exact test feed then makes)
        end = math.radians(self._bdeg(self._next) + self.h)
        self._need = math.floor((end - self.a0) / self.pitch) - 1

    def feed(self, edge_times) -> list[FiringResult]:
        """Consume a chunk of edge times.

        Parameters
        ----------
        edge_times : array_like
            Edge time stamps [s], increasing, continuing the previous chunk.

        Returns
        -------
        list of FiringResult
            The firings completed by this chunk.
        """
        buf = self._buf
        if buf.add(edge_times) < self._need and self.batch_chunks:  # no boundary can be complete yet: just keep the chunk
            return []
        self._t = buf.merge()
        if self._t.size == 0:
            return []
        self._k0 = buf.k0
        if self._next is None:  # the batch path's first boundary for this record
            lo = math.degrees(self.a0) + self.h
            self._next = math.ceil((lo - self.tdc0 - self.cal.start_deg) / self.seg - 1e-9)
        top = math.degrees(self.a0 + self.pitch * (self._k0 + self._t.size - 1))
        self.max_buffer = max(self.max_buffer, self._t.size)
        if self._bdeg(self._next) + self.h > top + 1e-9:  # no boundary complete yet: just buffer
            self._need_next()
            return []
        angles = self.a0 + self.pitch * (self._k0 + np.arange(self._t.size))
        cyl, cyc, works, ends, times = [], [], [], [], []
        while self._bdeg(self._next) + self.h <= top + 1e-9:
            b = math.radians(self._bdeg(self._next))
            # the batch path's arithmetic (boundary_energies), J(θ_b) from the per-phase table
            t_lo, t_hi = np.interp([b - self._hr, b + self._hr], angles, self._t)
            e = 0.5 * float(self._j[self._next % self.spec.n_cyl]) * (2.0 * self._hr / (t_hi - t_lo)) ** 2
            if self._e_prev is not None:
                fi = self._next - 1
                cyl.append(int(self.order[fi % self.spec.n_cyl]))
                cyc.append(int(fi // self.spec.n_cyl))
                works.append(e - self._e_prev)
                ends.append(self._bdeg(self._next) + self.h)
                j = int(np.searchsorted(angles, math.radians(ends[-1]) - 1e-12))
                times.append(float(self._t[min(j, self._t.size - 1)]))
            self._e_prev = e
            self._next += 1
        # keep only the edges the next boundary's window can need
        keep_from = math.radians(self._bdeg(self._next) - self.h) - 2 * self.pitch
        buf.drop(int(np.searchsorted(angles, keep_from)) - 1)
        self._t, self._k0 = buf.t, buf.k0
        self.max_buffer = max(self.max_buffer, self._t.size)
        self._need_next()
        if not works:
            return []
        imep_pa, sigma, self._state = per_cycle_from_works(cyl, cyc, works, self.cal, self.spec, state=self._state)
        return [FiringResult(c, j, float(w), float(i), float(s), float(a), float(tt))
                for c, j, w, i, s, a, tt in zip(cyl, cyc, works, imep_pa, sigma, ends, times)]


def stream_edges(edge_times, spec: EngineSpec, calibration: PerCycleCalibration, chunk: int = 1000,
                 pitch_deg: float = 0.5, first_edge_deg: float = 0.0) -> list[FiringResult]:
    """Feed a recorded edge sequence through :class:`StreamingPerCycle` in chunks of
    ``chunk`` edges (a replay of a recording as a live stream).

    Parameters
    ----------
    edge_times : array_like
        The record's edge time stamps [s].
    spec : EngineSpec
        The nominal engine.
    calibration : vsensor.estimators.percycle.PerCycleCalibration
        The cycle-averaged reference.
    chunk : int
        Edges per chunk.
    pitch_deg : float
        The wheel's edge pitch [deg].
    first_edge_deg : float
        Crank angle of the first edge [deg].

    Returns
    -------
    list of FiringResult
        Every firing, in order.
    """
    s = StreamingPerCycle(spec, calibration, pitch_deg, first_edge_deg)
    t = np.asarray(edge_times, float)
    out = []
    for i in range(0, t.size, chunk):
        out.extend(s.feed(t[i:i + chunk]))
    return out


# ============================================================================ combustion
class StreamingCombustion:
    """Per-cycle IMEP, CA50, peak pressure and location of every cylinder from edge time
    stamps as they arrive (:mod:`vsensor.estimators.cyclefit`).

    Consumes the edges of a wheel without a gap (edge k at ``first_edge_deg + k · pitch``)
    in chunks of any size; the speed of each tooth interval (Eq. 4.14, at the interval's
    mid-angle) is resampled onto the model's grid once a cycle is complete (two pitches
    past its end), and the cycle goes to a :class:`~vsensor.estimators.cyclefit.BlockEstimator`.
    A cycle's results are emitted when the next cycle is complete; the analysed cycles start
    ``CycleOptions.offset_deg`` (−90°) before the engine cycle, so the results of engine cycle
    c are out about 89° (plus the computing time) before engine cycle c + 1 ends.
    The arithmetic is that of :func:`vsensor.estimators.cyclefit.per_cycle_blocks` on the
    batch path's speed (:func:`vsensor.conventions.per_cycle`), so the numbers are the same
    (tested). Memory: the block's cycles and one cycle of edges.

    ``model`` a :class:`~vsensor.estimators.cyclefit.CycleModel` prepared for the block
    length (from a cycle-averaged fit made once, e.g. of an earlier recording);
    ``mean_cycle`` the reference speed cycle (default each block's mean); ``detrend`` as
    in :class:`~vsensor.estimators.cyclefit.BlockEstimator`.

    Parameters
    ----------
    model : vsensor.estimators.cyclefit.CycleModel
        The block model.
    pitch_deg : float
        The wheel's edge pitch [deg].
    first_edge_deg : float
        Crank angle of the first edge [deg].
    mean_cycle : ndarray, optional
        Reference speed cycle [rad/s] on the model's grid.
    detrend : bool
        Remove each block's speed trend.
    """

    #: As :attr:`StreamingPerCycle.batch_chunks`: merge the chunks only when a cycle can be complete.
    batch_chunks = True

    def __init__(self, model, pitch_deg: float = 0.5, first_edge_deg: float = 0.0, mean_cycle=None,
                 detrend: bool = True):
        self.block = BlockEstimator(model, mean_cycle, detrend)
        self.step = model.opt.step_deg
        self.grid = np.arange(0.0, 720.0 - 1e-9, self.step)
        self.pitch = math.radians(pitch_deg)
        self.a0 = math.radians(first_edge_deg)
        self.off = math.radians(model.opt.offset_deg)  # the analysed cycles' start
        self._buf = _EdgeBuffer()  # buffered edge times
        self._need = -1  # global index of the last edge below which no cycle can complete
        self._next_cycle = None
        self.max_buffer = 0

    def feed(self, edge_times) -> list[dict]:
        """Consume a chunk of edge times.

        Parameters
        ----------
        edge_times : array_like
            Edge time stamps [s], increasing, continuing the previous chunk.

        Returns
        -------
        list of dict
            The results completed by it (:meth:`~vsensor.estimators.cyclefit.BlockEstimator.push`),
            each with ``available_time`` [s], the time stamp of the edge that completed it.
        """
        buf = self._buf
        if buf.add(edge_times) < self._need and self.batch_chunks:  # no cycle can be complete yet: just keep the chunk
            return []
        self._t = buf.merge()
        self._k0 = buf.k0
        self.max_buffer = max(self.max_buffer, self._t.size)
        out = []
        while self._t.size >= 3:
            if self._next_cycle is None:
                # the batch path's first kept cycle: the first complete one after the record's first
                mid0 = self.a0 + self.pitch * (self._k0 + 0.5) - self.off
                self._next_cycle = math.floor(math.degrees(mid0) / 720.0 + 1e-9) + 1
            c = self._next_cycle
            end = math.radians(720.0 * (c + 1) - self.step) + self.off + 2 * self.pitch
            top = self.a0 + self.pitch * (self._k0 + self._t.size - 1.5)  # the last interval's mid-angle
            if top < end:  # the cycle is not complete yet: just buffer (cheap)
                # the edge index whose interval mid-angle reaches ``end``, one edge of margin
                self._need = math.floor((end - self.a0) / self.pitch + 1.5) - 1
                return out
            mid = self.a0 + self.pitch * (self._k0 + 0.5 + np.arange(self._t.size - 1))
            omega = self.pitch / np.diff(self._t)  # Eq. (4.14)
            row = np.interp(np.deg2rad(720.0 * c + self.grid) + self.off, mid, omega)
            j = int(np.searchsorted(mid, end))
            when = float(self._t[min(j + 1, self._t.size - 1)])
            for res in self.block.push(c, row):
                res["available_time"] = when
                out.append(res)
            self._next_cycle = c + 1
            # keep the edges the next cycle needs (from two pitches before its start)
            buf.drop(int(np.searchsorted(mid, math.radians(720.0 * (c + 1)) + self.off - 2 * self.pitch)) - 1)
            self._t, self._k0 = buf.t, buf.k0
        return out


def stream_combustion(edge_times, model, chunk: int = 1000, pitch_deg: float = 0.5, first_edge_deg: float = 0.0,
                      mean_cycle=None, detrend: bool = True) -> list[dict]:
    """Feed a recorded edge sequence through :class:`StreamingCombustion` in chunks of
    ``chunk`` edges (a replay of a recording as a live stream).

    Parameters
    ----------
    edge_times : array_like
        The record's edge time stamps [s].
    model : vsensor.estimators.cyclefit.CycleModel
        The block model.
    chunk : int
        Edges per chunk.
    pitch_deg : float
        The wheel's edge pitch [deg].
    first_edge_deg : float
        Crank angle of the first edge [deg].
    mean_cycle : ndarray, optional
        Reference speed cycle [rad/s].
    detrend : bool
        Remove each block's speed trend.

    Returns
    -------
    list of dict
        Every cycle's results (IMEP [Pa], CA50 [deg], peak pressure [Pa] …, with
        ``available_time`` [s]).
    """
    s = StreamingCombustion(model, pitch_deg, first_edge_deg, mean_cycle, detrend)
    t = np.asarray(edge_times, float)
    out = []
    for i in range(0, t.size, chunk):
        out.extend(s.feed(t[i:i + chunk]))
    return out


def combustion_stream(bench, base, block: int = 8, engine=None, options=None, first_edge_deg=None):
    """A :class:`StreamingCombustion` prepared from a recording and its combustion estimate
    (``base``: :func:`vsensor.pipeline.bench.estimate_bench` with ``method="combustion"``):
    the block model of the estimate's mean fit, the residual scale and the reference speed
    cycle of that recording's whole-record solve. Feed it the same engine's optical-disk edge
    times as they arrive (this recording's, replayed, or a later one at the same working
    point). ``engine`` the engine description the estimate used (default the bench file's);
    ``options`` a :class:`~vsensor.estimators.cyclefit.CycleOptions` (default: the per-cycle
    metrics only, :data:`~vsensor.estimators.cyclefit.PER_CYCLE_KEYS`).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    base : vsensor.estimators.registry.BenchEstimate
        Its estimate with ``method == "combustion"``.
    block : int
        Cycles per block.
    engine : EngineSpec, optional
        The engine description the estimate used (its load side from
        :func:`vsensor.spec.engine_with_load`).
    options : vsensor.estimators.cyclefit.CycleOptions, optional
        Per-cycle options.
    first_edge_deg : float, optional
        Crank angle of the stream's first edge [deg]; default the bench's.

    Returns
    -------
    StreamingCombustion
        The prepared stream.
    """
    if getattr(base, "method", None) != "combustion" or base.combustion is None or base.measurement is None:
        raise VsensorError(f"combustion_stream needs an estimate made with method='combustion', got "
                           f"method={getattr(base, 'method', None)!r}")
    opt = options or dataclasses.replace(CycleOptions(), metrics=PER_CYCLE_KEYS)
    spec, _ = engine_with_load(bench.spec if engine is None else engine)
    opt = cycle_window(spec, opt)  # every firing inside the analysed cycle (a V8 fires at 630 deg)
    meas = base.measurement
    src = meas.speed if (meas.speed is not None and meas.wheel == "optical") else bench
    cycles, per, pitch = record_cycles(src, "optical", opt.step_deg, opt.offset_deg)
    noise = CycleModel(base.combustion, spec, base.measurement, cycles.size, pitch, opt).estimate(cycles, per).noise
    model = CycleModel(base.combustion, spec, base.measurement, block, pitch, opt, noise=noise)
    first = bench.optical_first_edge_deg if first_edge_deg is None else first_edge_deg
    return StreamingCombustion(model, pitch, first, mean_cycle=per.mean(axis=0))

