"""Raw crank-pickup and pressure signals → vsensor channels.

A data logger samples the crank pickup as a voltage (e.g. 100 kHz). This module turns it
into what the rest of vsensor uses:

1. :func:`detect_edges` — tooth edge times by interpolated threshold crossings with
   hysteresis (a Schmitt trigger) on an **adaptive threshold** that follows the signal's
   envelope. The envelope is a peak hold with exponential decay (time constant
   ``envelope_tau``), run forwards *and* backwards, so the weak tooth next to the gap sees
   the strong neighbours' level and a low relative threshold keeps it:

   * ``kind="bipolar"`` (raw inductive coil voltage, amplitude ∝ speed): the edge is the
     zero crossing (``edge="falling"`` by default: the tooth centre) of the signal minus its
     baseline, armed when the signal leaves ± ``rel_hysteresis`` ·envelope;
   * ``kind="pulse"`` (conditioned pulse train): a pulse is detected between the
     ``rel_high`` and ``rel_low`` fractions of the envelope (above the baseline), and its
     edge is where the pulse crosses *half its own height* (``edge="rising"`` by default),
     linearly interpolated between samples. A pulse of a tenth of the others' height (the
     tooth after the gap on a conditioned pickup: 11 % on a no-load recording) is found and
     timed like the rest: a fixed threshold above it would miss it and the tooth count
     would drift by one per revolution. So by default the threshold is **found from the
     signal** (:func:`pulse_threshold`): half the weakest pulse class that recurs
     regularly, never below the noise floor (6 σ of the baseline noise); an explicit
     ``rel_high`` overrides it. The threshold used is reported on :class:`PulseEdges`.

2. :func:`decode_wheel` — the gap of an N−M wheel (through
   :func:`vsensor.signals.wheel.detect_gaps`), tooth slots, revolutions and an unwrapped angle.
3. The firing revolution (the 720° phase): :func:`phase_from_cam`,
   :func:`phase_from_pressure` or :func:`phase_from_speed` (the engine itself: the
   revolution whose TDC shows the compression dip in speed; one-cylinder engines and others
   whose compression pattern is not 360°-periodic).
4. Pressure: :func:`scale_pressure` (gain, offset), :func:`tdc_from_motored_peak` (with
   the thermodynamic loss angle), :func:`peg_cycles`, and :func:`resample_to_crank` onto a
   crank-angle grid (0.1°) starting at a firing TDC.

Every failure to decode raises :class:`~vsensor.errors.DataError` naming the file and the
channel. Units: s, V, Pa, rad inside; degrees in ``..._deg`` names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vsensor.errors import DataError
from vsensor.signals.wheel import Wheel, detect_gaps

# pulse_threshold and PulseThreshold are public but not listed here while the deprecated
# vsensor.io.pickup re-exports exactly this list
__all__ = [
    "DEFAULT_LOSS_ANGLE_DEG",
    "PulseEdges",
    "WheelDecode",
    "detect_edges",
    "decode_wheel",
    "phase_from_cam",
    "phase_from_pressure",
    "phase_from_speed",
    "scale_pressure",
    "tdc_from_motored_peak",
    "peg_cycles",
    "CrankResampled",
    "resample_to_crank",
]

#: Thermodynamic loss angle [deg]: a motored cylinder's pressure peaks this much *before*
#: TDC, because heat flows to the walls and gas leaks past the rings while the volume is
#: near its minimum. Reported values lie between about 0.4° and 1° crank angle (e.g.
#: Pipitone, Beccari & Beccari, SAE 2007-24-0052, and the literature reviewed there); it
#: grows at low speed and with small, hot-walled cylinders. 0.7° is an assumed middle
#: value: measure it for the engine (:func:`vsensor.calibration.rundown.fit_motored`
#: returns the loss angle of its fit) where 0.1° matters.
DEFAULT_LOSS_ANGLE_DEG = 0.7


# ----------------------------------------------------------------------------- edges
@dataclass(frozen=True)
class PulseEdges:
    """Edges found in a sampled pickup signal.

    Attributes
    ----------
    times : ndarray, shape (K,)
        Edge times [s], increasing.
    amplitude : ndarray, shape (K,)
        Height [V] above the baseline of the pulse (``pulse``) or of the positive lobe
        (``bipolar``) each edge belongs to.
    baseline : float
        Baseline [V] that was subtracted.
    kind : str
        How the edges were found: ``"pulse"`` or ``"bipolar"``.
    edge : str
        Which crossing was timed: ``"rising"`` or ``"falling"``.
    file : str
        The file the signal came from (for error messages).
    channel : str
        The signal's channel name (for error messages).
    threshold : float
        The detection threshold used [-], a fraction of the local envelope: ``rel_high``
        (``pulse``) or the arming level ``rel_hysteresis`` (``bipolar``); NaN for given
        edge times.
    threshold_low : float
        The reset (hysteresis) threshold [-] of a pulse, a fraction of the envelope (NaN
        for ``bipolar``).
    floor_v : float
        Absolute lower bound [V] of the threshold above the baseline.
    noise_v : float
        Baseline noise [V rms] estimated from the signal (NaN where not estimated).
    threshold_from : str
        How the threshold was chosen (``"given"``, ``"default"`` or the automatic choice
        in words).
    """

    times: np.ndarray
    amplitude: np.ndarray
    baseline: float
    kind: str
    edge: str
    file: str = "signal"
    channel: str = "pickup"
    threshold: float = float("nan")
    threshold_low: float = float("nan")
    floor_v: float = float("nan")
    noise_v: float = float("nan")
    threshold_from: str = ""


def _envelope(t, a, tau):
    """max over m of a(m)·exp(−|t_n − t_m|/τ): peak hold with exponential decay, both ways.

    Computed exactly in logs with a cumulative maximum (no Python loop)."""
    la = np.log(np.maximum(a, 1e-300))
    x = t / tau
    fwd = np.maximum.accumulate(la + x) - x
    bwd = (np.maximum.accumulate((la - x)[::-1]) + x[::-1])[::-1]
    return np.exp(np.maximum(fwd, bwd))


def _schmitt(above, below):
    """State (True = high) of a Schmitt trigger: set by ``above``, reset by ``below``,
    held otherwise (low before the first event)."""
    ev = np.where(above, 1, np.where(below, 0, -1))
    idx = np.where(ev >= 0, np.arange(ev.size), -1)
    last = np.maximum.accumulate(idx)
    state = np.where(last >= 0, ev[np.maximum(last, 0)], 0)
    return state.astype(bool)


#: Pulse threshold (``rel_high``) of the fixed-threshold decoder before the threshold was
#: found from the signal [-]; its reset level was ``FIXED_REL_LOW`` [-]. The ratio of the
#: two is kept as the hysteresis of every threshold.
FIXED_REL_HIGH = 0.15
FIXED_REL_LOW = 0.08
_HYSTERESIS = FIXED_REL_LOW / FIXED_REL_HIGH

#: The automatic threshold's noise floor: this many standard deviations [-] of the
#: baseline noise above the low level (Gaussian noise exceeds 6 σ once in 10⁹ samples).
NOISE_SIGMAS = 6.0

_Z01, _Z10 = -2.3263478740, -1.2815515655  # standard normal 1st and 10th percentiles


@dataclass(frozen=True)
class PulseThreshold:
    """The threshold :func:`pulse_threshold` found in a conditioned pulse train.

    Attributes
    ----------
    rel_high, rel_low : float
        Detection and reset thresholds [-] as fractions of the local envelope.
    floor_v : float
        Noise floor [V] above the baseline: no threshold goes below it.
    noise_v : float
        Baseline noise [V rms].
    weak_class : float
        Lowest normalised peak height [-] (pulse maximum over the envelope) of the weakest
        regularly recurring pulse class.
    period : int
        That class recurs every ``period`` pulses [-] (1: it is the bulk of the pulses).
    classes : tuple of (float, int, int)
        Every class of peak heights found above the floor: (median normalised height [-],
        pulses [-], recurrence period [-], 0 if irregular), weakest first.
    how : str
        The choice in words.
    """

    rel_high: float
    rel_low: float
    floor_v: float
    noise_v: float
    weak_class: float
    period: int
    classes: tuple
    how: str


def _noise_sigma(v) -> float:
    """Baseline noise [V rms] from the lower tail of the samples (1st–10th percentile
    spread): pulses only ever lie above the baseline, so the lower tail is the baseline's
    noise alone. Exact for pure Gaussian noise; 1.16 times too large with half the
    samples at the low level, 1.43 times with a quarter (conservative: the default
    baseline already needs a quarter of the samples low)."""
    q01, q10 = np.percentile(v, [1.0, 10.0])
    return float(max(q10 - q01, 0.0) / (_Z10 - _Z01))


def _rise_fall(state):
    """Indices of the rising and falling transitions of a Schmitt state, paired: each
    rise has its fall after it (a pulse still high at the record's end is dropped)."""
    d = np.diff(state.astype(np.int8))
    rise = np.flatnonzero(d == 1) + 1
    fall = np.flatnonzero(d == -1) + 1
    if rise.size == 0 or fall.size == 0:
        return rise[:0], fall[:0]
    fall = fall[fall > rise[0]]
    return rise[: fall.size], fall


def _period(idx, n_total: int) -> int:
    """Recurrence period [-] (in pulses) of a class at pulse indices ``idx``: 1 for the
    bulk of the pulses, P when (nearly) every spacing is a multiple of one P ≥ 2, 0 when
    irregular or too few to tell (one pulse)."""
    if idx.size >= 0.5 * n_total:
        return 1
    if idx.size < 2:
        return 0
    d = np.diff(idx)
    p = int(np.min(d)) if d.size < 3 else int(np.median(d))
    if p < 2:
        return 0
    tol = max(1, int(round(0.02 * p)))
    r = np.mod(d, p)
    ok = (np.minimum(r, p - r) <= tol) & (d >= p - tol)
    return p if ok.mean() >= 0.75 else 0


def pulse_threshold(t, s, env=None, floor_v: float | None = None, noise_sigmas: float = NOISE_SIGMAS,
                    envelope_tau: float = 0.02, file: str = "signal",
                    channel: str = "pickup") -> PulseThreshold:
    """The detection threshold of a conditioned pulse train, found from the signal.

    1. Noise: the baseline noise σ [V] from the signal's lower tail (:func:`_noise_sigma`);
       the noise floor is ``noise_sigmas`` ·σ above the low level (and at least
       ``floor_v``).
    2. Every excursion above the floor (with hysteresis, reset at half of it) is a
       candidate pulse; its normalised peak is its maximum over the envelope [-].
    3. The normalised peaks are split into classes where the sorted heights jump by more
       than 30 %; a class is *consistent* if it is the bulk of the pulses or recurs at a
       fixed pulse count (e.g. every 58 pulses: the weak tooth after the gap of a 60−2
       wheel; a spacing that is a multiple of it — a pulse lost in between — counts too),
       counted among the pulses at least as high as the class.
    4. ``rel_high`` is half the lowest peak of the weakest consistent class — or, when
       irregular excursions (glitches) reach above that, the geometric mean of their
       highest peak and the class's lowest (between the two classes) — and ``rel_low`` =
       ``rel_high`` ·8/15 (the hysteresis of the former fixed 0.15/0.08). In the detector
       the threshold never drops below the floor.

    Parameters
    ----------
    t : array_like, shape (S,)
        Sample times [s], strictly increasing.
    s : array_like, shape (S,)
        Voltage above the baseline [V] (the baseline is any level at or near the low one:
        the floor is measured from the low level's own noise).
    env : array_like, shape (S,), optional
        Envelope [V] of ``max(s, 0)`` (default computed with ``envelope_tau``).
    floor_v : float, optional
        Lower bound [V] of the floor (e.g. 2 % of the pulse height).
    noise_sigmas : float
        Noise floor in standard deviations of the baseline noise [-].
    envelope_tau : float
        Envelope time constant [s] when ``env`` is not given.
    file, channel : str
        Named in error messages.

    Returns
    -------
    PulseThreshold
        Thresholds [-] (fractions of the envelope), the floor [V], the noise [V rms] and
        the classes of peak heights.

    Raises
    ------
    DataError
        No threshold separates pulses from the noise: fewer than 3 excursions above the
        noise floor, or no class of them that recurs regularly.
    """
    t = np.asarray(t, float)
    s = np.asarray(s, float)
    if env is None:
        env = _envelope(t, np.maximum(s, 0.0), envelope_tau)
    env = np.asarray(env, float)
    sig = _noise_sigma(s)
    # from the low level's lower tail (1st percentile, about 2.3 sigma below it) up
    noise_floor = float(np.percentile(s, 1.0)) + (-_Z01 + noise_sigmas) * sig
    floor = max(noise_floor, 0.0 if floor_v is None else float(floor_v))
    tell = (f"the noise floor {floor:.3g} V above the baseline ({noise_sigmas:g} sigma of the "
            f"baseline noise, sigma {sig:.3g} V; highest sample {float(np.max(s)):.3g} V above it)")
    hint = "give the threshold (rel_high=, --pickup-threshold FRACTION) if this is a pulse signal"
    if not floor > 0:
        raise DataError(file, channel, f"no noise floor: the signal is flat at its low level; {hint}")
    rise, fall = _rise_fall(_schmitt(s > floor, s < 0.5 * floor))
    if rise.size < 3:
        raise DataError(file, channel, f"no pulses stand out of the noise: {rise.size} excursion(s) above "
                                       f"{tell}; {hint}")
    ratio = np.where(env > 0, s / np.where(env > 0, env, 1.0), 0.0)
    r = np.maximum.reduceat(ratio, rise)[: rise.size]  # [rise_k, rise_k+1): the pulse's maximum
    order = np.argsort(r)
    rs = r[order]
    cut = np.flatnonzero(rs[1:] > 1.3 * rs[:-1]) + 1
    classes, weak, period, below = [], None, 0, 0.0
    for members in np.split(order, cut):
        # counted among the pulses at least this high (weaker excursions fall under the threshold)
        keep = r >= np.min(r[members])
        pos = np.cumsum(keep) - 1
        idx = np.sort(members)
        p = _period(pos[idx], int(keep.sum()))
        classes.append((float(np.median(r[idx])), int(idx.size), int(p)))
        if weak is None and p > 0:
            weak, period = float(np.min(r[idx])), p
        elif weak is None:
            below = float(np.max(r[idx]))  # irregular excursions under the weakest class
    if weak is None:
        raise DataError(file, channel, f"no pulse class recurs regularly among the {rise.size} excursions "
                                       f"above {tell} (peak classes {[round(c[0], 3) for c in classes]}); "
                                       f"{hint}")
    rel_high = max(0.5 * weak, math.sqrt(below * weak))
    every = "the bulk of the pulses" if period == 1 else f"one pulse in {period}"
    how = (f"automatic: half the weakest regular pulse class ({weak:.3g} of the envelope, {every})"
           + (f", above irregular excursions up to {below:.3g}" if rel_high > 0.5 * weak else "")
           + f", never below {tell}")
    return PulseThreshold(rel_high, _HYSTERESIS * rel_high, float(floor), sig, weak, int(period),
                          tuple(classes), how)


def detect_edges(t, v, kind: str = "pulse", edge: str | None = None, rel_high: float | None = None,
                 rel_low: float | None = None, rel_hysteresis: float = 0.2, envelope_tau: float = 0.02,
                 floor_v: float | None = None, baseline_v: float | None = None,
                 file: str = "signal", channel: str = "pickup") -> PulseEdges:
    """Tooth edge times of a sampled pickup voltage.

    Parameters
    ----------
    t : array_like, shape (S,)
        Sample times [s], strictly increasing (uniform or not).
    v : array_like, shape (S,)
        Voltage [V].
    kind : {"pulse", "bipolar"}
        Conditioned pulse train, or raw inductive (variable-reluctance) coil voltage.
    edge : {"rising", "falling"}, optional
        Which flank is the edge; default ``"rising"`` for pulses (half own height),
        ``"falling"`` (zero crossing at the tooth centre) for bipolar signals.
    rel_high : float, optional
        Pulse detection threshold as a fraction of the local envelope [-], 0 < rel_high
        < 1: the pulse must exceed it. Default **found from the signal**
        (:func:`pulse_threshold`: half the weakest regularly recurring pulse class, never
        below 6 σ of the baseline noise); given, it is used as it is (above ``floor_v``).
    rel_low : float, optional
        Reset threshold [-]: the signal must drop below it before the next pulse counts;
        default ``rel_high`` ·8/15 (0.08 for 0.15).
    rel_hysteresis : float
        Bipolar arming level ± ``rel_hysteresis`` ·envelope [-].
    envelope_tau : float
        Decay time constant of the envelope's peak hold [s]; longer than the gap at the
        lowest speed of interest (20 ms: a 60−2 gap down to about 90 RPM), shorter than the
        time the amplitude takes to change (a run-down's speed halves in about a second).
    floor_v : float, optional
        Absolute lower bound [V] of the thresholds (default 2 % of the signal's 99.9th
        percentile height, and with the automatic pulse threshold at least the noise
        floor): noise below it never triggers.
    baseline_v : float, optional
        Baseline [V]; default the 25th percentile (pulse: the low level) or the median
        (bipolar).
    file, channel : str
        Named in error messages.

    Returns
    -------
    PulseEdges
        Edge times [s], each edge's amplitude [V], the baseline [V] subtracted and the
        threshold used (``threshold``, ``threshold_low`` [-], ``floor_v`` [V],
        ``noise_v`` [V rms], ``threshold_from``).

    Raises
    ------
    DataError
        Bad arrays, a flat signal, no threshold that separates pulses from the noise
        (automatic pulse threshold), or fewer than 3 edges.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    if kind not in ("pulse", "bipolar"):
        raise ValueError(f"kind must be 'pulse' or 'bipolar', got {kind!r}")
    edge = edge or ("rising" if kind == "pulse" else "falling")
    if edge not in ("rising", "falling"):
        raise ValueError(f"edge must be 'rising' or 'falling', got {edge!r}")
    if rel_high is not None and not 0.0 < rel_high < 1.0:
        raise ValueError(f"rel_high must be a fraction of the envelope in (0, 1), got {rel_high!r}")
    if rel_low is not None and not (0.0 < rel_low and (rel_high is None or rel_low < rel_high)):
        raise ValueError(f"rel_low must be in (0, rel_high), got {rel_low!r}")
    if t.ndim != 1 or v.shape != t.shape:
        raise DataError(file, channel, f"time and voltage must be 1-D of equal length, got "
                                       f"{t.shape} and {v.shape}")
    if t.size < 16:
        raise DataError(file, channel, f"only {t.size} samples: too few to find tooth edges")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        bad = int(np.flatnonzero(~(np.isfinite(t) & np.isfinite(v)))[0])
        raise DataError(file, channel, f"sample {bad} is not finite (NaN or inf)")
    if np.any(np.diff(t) <= 0):
        bad = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise DataError(file, channel, f"sample times must increase strictly (sample {bad + 1})")
    if baseline_v is None:
        baseline_v = float(np.percentile(v, 25.0) if kind == "pulse" else np.median(v))
    s = v - baseline_v
    a = np.maximum(s, 0.0) if kind == "pulse" else np.abs(s)
    top = float(np.percentile(a, 99.9))
    spread = float(np.percentile(v, 99.9) - np.percentile(v, 0.1))
    if not spread > 0 or not top > 0:
        raise DataError(file, channel, f"flat signal (range {spread:.3g} V): no tooth edges")
    floor = 0.02 * top if floor_v is None else float(floor_v)
    env = _envelope(t, a, envelope_tau)
    noise = float("nan")
    if kind == "pulse":
        if rel_high is None:
            th = pulse_threshold(t, s, env, floor_v=floor, file=file, channel=channel)
            rel_high, floor, noise, how = th.rel_high, th.floor_v, th.noise_v, th.how
            rel_low = th.rel_low if rel_low is None else min(rel_low, 0.99 * rel_high)
        else:
            how = "given"
            rel_low = _HYSTERESIS * rel_high if rel_low is None else rel_low
        times, amp = _pulse_edges(t, s, env, rel_high, rel_low, floor, edge)
        thr, thr_low = float(rel_high), float(rel_low)
    else:
        times, amp = _bipolar_edges(t, s, env, rel_hysteresis, floor, edge)
        thr, thr_low, how = float(rel_hysteresis), float("nan"), "given"
    if times.size < 3:
        raise DataError(file, channel, f"only {times.size} tooth edges found in {t.size} samples "
                                       f"(range {spread:.3g} V): not a pickup signal, or the "
                                       "thresholds do not fit it")
    return PulseEdges(times, amp, baseline_v, kind, edge, str(file), channel, thr, thr_low,
                      float(floor), noise, how)


def _interp_cross(t, s, j, level):
    """Time where s crosses ``level`` between samples j and j+1 (vectorised)."""
    s0, s1 = s[j], s[j + 1]
    d = s1 - s0
    u = np.where(d != 0, (level - s0) / np.where(d != 0, d, 1.0), 0.5)
    return t[j] + np.clip(u, 0.0, 1.0) * (t[j + 1] - t[j])


def _pulse_edges(t, s, env, rel_high, rel_low, floor, edge):
    hi = np.maximum(rel_high * env, floor)
    lo = np.maximum(rel_low * env, 0.5 * floor)
    rise, fall = _rise_fall(_schmitt(s > hi, s < lo))
    if rise.size == 0:
        return np.empty(0), np.empty(0)
    peaks = np.maximum.reduceat(s, rise)[: rise.size] if rise.size else np.empty(0)
    # the peak of each pulse lies in [rise, fall); reduceat over [rise_k, rise_{k+1}) would
    # include the low stretch, which is below every peak, so it gives the pulse's maximum
    times = np.empty(rise.size)
    prev_fall = np.concatenate([[0], fall[:-1]])
    next_rise = np.concatenate([rise[1:], [s.size - 1]])
    for k in range(rise.size):
        level = 0.5 * peaks[k]
        seg = s[prev_fall[k]: fall[k]]
        ipk = prev_fall[k] + int(np.argmax(seg))
        if edge == "rising":
            below = np.flatnonzero(s[prev_fall[k]: ipk] < level)
            j = prev_fall[k] + (below[-1] if below.size else 0)
        else:
            below = np.flatnonzero(s[ipk: next_rise[k]] < level)
            j = ipk + (below[0] if below.size else 0) - 1
        j = min(max(j, 0), s.size - 2)
        times[k] = _interp_cross(t, s, np.array([j]), level)[0]
    return times, peaks


def _bipolar_edges(t, s, env, rel_hyst, floor, edge):
    h = np.maximum(rel_hyst * env, floor)
    state = _schmitt(s > h, s < -h)
    d = np.diff(state.astype(np.int8))
    # falling zero crossing: high -> low transition; rising: low -> high
    trans = np.flatnonzero(d == (-1 if edge == "falling" else 1)) + 1
    if edge == "falling":
        trans = trans[trans > np.argmax(state)] if state.any() else trans[:0]
        ok = s >= 0
    else:
        ok = s <= 0
    idx = np.where(ok, np.arange(s.size), -1)
    last = np.maximum.accumulate(idx)
    j = last[trans]
    keep = (j >= 0) & (j < s.size - 1)
    trans, j = trans[keep], j[keep]
    times = _interp_cross(t, s, j, 0.0)
    # lobe height: maximum of |s| over the half-wave before the crossing
    starts = np.concatenate([[0], trans[:-1]]) if trans.size else trans
    amp = np.array([np.max(np.abs(s[a:b])) for a, b in zip(starts, trans)]) if trans.size else trans
    return times, amp.astype(float)


# ----------------------------------------------------------------------------- the wheel
@dataclass(frozen=True)
class WheelDecode:
    """Tooth edges with their place on the wheel.

    Attributes
    ----------
    edge_times : ndarray, shape (K,)
        Edge times [s].
    angle : ndarray, shape (K,)
        Unwrapped crank angle [rad] of every edge; the edge after each gap lies at
        ``wheel.gap_end_deg`` mod 360°, plus ``phase_deg``.
    gaps : ndarray of int
        Indices i [-] of the gap intervals (edge i → i+1).
    slot : ndarray of int, shape (K,)
        Tooth position on the wheel [-], 0 = first edge after the gap.
    revolution : ndarray of int, shape (K,)
        Revolution counter [-], 0 from the first edge after the first gap (edges before it:
        −1).
    wheel : Wheel
        The N−M wheel decoded (its ``gap_end_deg`` [deg] places the gap).
    phase_deg : float
        Shift [deg] applied for the 720° phase (0 or 360 after a ``phase_from_*``).
    file : str
        The file the edges came from (for error messages).
    channel : str
        The edges' channel name (for error messages).
    """

    edge_times: np.ndarray
    angle: np.ndarray
    gaps: np.ndarray
    slot: np.ndarray
    revolution: np.ndarray
    wheel: Wheel
    phase_deg: float = 0.0
    file: str = "signal"
    channel: str = "pickup"

    @property
    def cycle(self) -> np.ndarray:
        """Engine cycle index of every edge (floor of angle / 720°) [-]."""
        return np.floor(np.degrees(self.angle) / 720.0 + 1e-9).astype(int)

    def shifted(self, deg: float) -> "WheelDecode":
        """The same edges with every angle moved by ``deg`` [deg] (e.g. a TDC offset or the
        360° firing phase); ``phase_deg`` accumulates it.

        Parameters
        ----------
        deg : float
            Shift [deg].

        Returns
        -------
        WheelDecode
            A copy with ``angle`` [rad] and ``phase_deg`` [deg] shifted.
        """
        return replace(self, angle=self.angle + math.radians(deg), phase_deg=self.phase_deg + deg)


def decode_wheel(edge_times, wheel: Wheel, reference_deg: float = 0.0, file: str = "signal",
                 channel: str = "pickup") -> WheelDecode:
    """Find the gap, the tooth slots and revolutions of an N−M wheel's edge times.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s], strictly increasing (e.g. ``detect_edges(...).times``).
    wheel : Wheel
        ``positions_per_rev`` N, ``missing`` M ≥ 1, ``gap_end_deg`` the crank angle of the
        first edge after the gap (0 if not known yet: the angle is then in the wheel's own
        frame; shift it by a TDC offset later).
    reference_deg : float
        The first edge is put within ±180° of this angle [deg] (by whole revolutions).
    file, channel : str
        Named in error messages.

    Returns
    -------
    WheelDecode
        The edges with their unwrapped angle [rad], gap intervals, slots and revolutions.

    Raises
    ------
    DataError
        No gap, gaps not one revolution apart (lost or extra edges, or another wheel).
    """
    t = np.asarray(edge_times, dtype=float)
    if wheel.missing < 1:
        raise ValueError("decode_wheel needs a wheel with a gap (missing >= 1)")
    if t.ndim != 1 or t.size < 3 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise DataError(file, channel, "edge times must be a 1-D, finite, strictly increasing "
                                       "array of at least 3 values")
    threshold = 0.5 * (1.0 + (wheel.missing + 1))  # halfway between a tooth and a gap
    try:
        gaps = detect_gaps(t, wheel, threshold=threshold, file=file, channel=channel)
    except DataError as e:
        sp = np.diff(_candidate_gaps(t, threshold))
        if sp.size >= 2 and np.all(sp == sp[0]) and sp[0] != wheel.edges_per_rev:
            raise DataError(file, channel, f"{sp[0]} edges per revolution between the gaps, the "
                            f"wheel {wheel.positions_per_rev}-{wheel.missing} has "
                            f"{wheel.edges_per_rev}: wrong wheel, or wrong tooth count") from None
        if e.problem.startswith("no gap"):
            raise DataError(file, channel, f"no gap found: no interval is {wheel.missing + 1}x its "
                            f"neighbours ({t.size} edges; is the wheel "
                            f"{wheel.positions_per_rev}-{wheel.missing}?)") from None
        raise
    pitch = math.radians(wheel.pitch_deg)
    steps = np.ones(t.size - 1)
    steps[gaps] = wheel.missing + 1
    ang = np.concatenate([[0.0], np.cumsum(steps)]) * pitch
    ang += math.radians(wheel.gap_end_deg) - ang[gaps[0] + 1]
    ang += 2 * math.pi * math.floor((math.radians(reference_deg) - ang[0]) / (2 * math.pi) + 0.5)
    k = np.arange(t.size)
    rev = np.searchsorted(gaps + 1, k, side="right") - 1
    slot = np.mod(np.round((np.degrees(ang) - wheel.gap_end_deg) / wheel.pitch_deg),
                  wheel.positions_per_rev).astype(int)
    return WheelDecode(t, ang, gaps, slot, rev, wheel, 0.0, str(file), channel)


def _candidate_gaps(t, threshold):
    dt = np.diff(t)
    nb = np.empty_like(dt)
    nb[1:-1] = 0.5 * (dt[:-2] + dt[2:])
    nb[0], nb[-1] = dt[1], dt[-2]
    return np.flatnonzero(dt > threshold * nb)


# ----------------------------------------------------------------------------- 720° phase
def _choose(score0, score360, what, file, channel, min_ratio):
    lo, hi = sorted((score0, score360))
    if not (hi > 0 and (lo <= 0 or hi / lo >= min_ratio)):
        raise DataError(file, channel, f"cannot tell the firing revolution from {what} "
                        f"(scores {score0:.3g} and {score360:.3g} too close)")
    return 0.0 if score0 > score360 else 360.0


def phase_from_cam(dec: WheelDecode, cam_pulse_times, cam_pulse_deg: float,
                   channel: str = "cam") -> float:
    """Shift [deg] (0 or 360) that puts the cam pulses at ``cam_pulse_deg`` mod 720.

    Parameters
    ----------
    dec : WheelDecode
        The decoded wheel (:func:`decode_wheel`): angle [rad] in the engine's crank angle
        mod 360°, the 720° phase still open.
    cam_pulse_times : array_like
        Cam pulse times [s] (e.g. ``detect_edges`` on the cam channel).
    cam_pulse_deg : float
        Crank angle [deg, 0–720] of the cam pulse.
    channel : str
        The cam channel, for error messages.

    Returns
    -------
    float
        Shift [deg], 0 or 360; apply with ``dec.shifted(shift)``.
    """
    tc = np.asarray(cam_pulse_times, float)
    tc = tc[(tc > dec.edge_times[0]) & (tc < dec.edge_times[-1])]
    if tc.size == 0:
        raise DataError(dec.file, channel, "no cam pulse inside the crank record")
    th = np.degrees(np.interp(tc, dec.edge_times, dec.angle))
    r = np.mod(th - cam_pulse_deg, 720.0)
    off = np.abs(r - 360.0) < 180.0
    frac = float(off.mean())
    if 0.1 < frac < 0.9:
        raise DataError(dec.file, channel, "cam pulses disagree on the 720° phase "
                        f"({off.sum()} of {off.size} a revolution off)")
    return 360.0 if frac >= 0.9 else 0.0


def phase_from_pressure(dec: WheelDecode, sample_times, pressure, tdc_deg: float = 0.0,
                        half_width_deg: float = 30.0, min_ratio: float = 1.5,
                        channel: str = "pressure") -> float:
    """Shift [deg] (0 or 360) that puts the cylinder's high-pressure TDC at ``tdc_deg``
    mod 720: of the two candidate TDCs 360° apart, firing TDC is the one with the higher
    mean pressure within ± ``half_width_deg`` (compression), the other is gas exchange.

    Parameters
    ----------
    dec : WheelDecode
        The decoded wheel (:func:`decode_wheel`): angle [rad] in the engine's crank angle
        mod 360°, the 720° phase still open.
    sample_times : array_like
        Pressure sample times [s].
    pressure : array_like
        Pressure [Pa] (or volts: only the comparison matters).
    tdc_deg : float
        Firing TDC of the measured cylinder [deg] in the engine's crank angle.
    half_width_deg : float
        Window half width [deg].
    min_ratio : float
        Required ratio of the two windows' mean pressure above the record's minimum [-].
    channel : str
        Named in error messages.

    Returns
    -------
    float
        Shift [deg], 0 or 360; apply with ``dec.shifted(shift)``.
    """
    ts = np.asarray(sample_times, float)
    p = np.asarray(pressure, float)
    inside = (ts >= dec.edge_times[0]) & (ts <= dec.edge_times[-1])
    if inside.sum() < 10:
        raise DataError(dec.file, channel, "pressure samples do not overlap the crank record")
    th = np.degrees(np.interp(ts[inside], dec.edge_times, dec.angle))
    p = p[inside] - np.min(p[inside])
    phi = np.mod(th - tdc_deg + 180.0, 720.0) - 180.0  # −180 … 540
    s0 = p[np.abs(phi) < half_width_deg]
    s1 = p[np.abs(phi - 360.0) < half_width_deg]
    if s0.size == 0 or s1.size == 0:
        raise DataError(dec.file, channel, "record too short: needs both TDCs of a cycle")
    return _choose(float(s0.mean()), float(s1.mean()), "the pressure", dec.file, channel, min_ratio)


def phase_from_speed(dec: WheelDecode, tdc_deg: float = 0.0, half_width_deg: float = 90.0,
                     min_ratio: float = 1.3) -> float:
    """Shift [deg] (0 or 360) from the engine itself: the revolution whose TDC shows the
    compression dip in speed holds firing TDC.

    The dip at a candidate TDC φ is D(φ) = mean over cycles of
    ½(ω(φ−w) + ω(φ+w)) − ω(φ) with w = ``half_width_deg``. Compression slows the engine
    into TDC and expansion (and combustion) speeds it up after, so D is large at firing
    TDC; at gas-exchange TDC only the mass torques act, and those repeat every revolution,
    so they add the same to both candidates, as does a steady acceleration or run-down.
    Works for one cylinder (and engines whose cylinders' TDCs are not 360° apart in pairs);
    an even-firing multi-cylinder engine has the same pattern every revolution.

    Parameters
    ----------
    dec : WheelDecode
        The decoded wheel (:func:`decode_wheel`): angle [rad] in the engine's crank angle
        mod 360°, the 720° phase still open.
    tdc_deg : float
        A cylinder's firing TDC [deg] in the engine's crank angle (0: cylinder 1).
    half_width_deg : float
        w [deg].
    min_ratio : float
        Required ratio of the two dips [-] (the clearer must be this much larger).

    Returns
    -------
    float
        Shift [deg], 0 or 360; apply with ``dec.shifted(shift)``.

    Raises
    ------
    DataError
        The two revolutions look alike (names the file and the crank channel).
    """
    t = dec.edge_times
    om = np.diff(dec.angle) / np.diff(t)
    thm = np.degrees(0.5 * (dec.angle[1:] + dec.angle[:-1]))
    scores = []
    for cand in (tdc_deg, tdc_deg + 360.0):
        k0 = math.ceil((thm[0] + half_width_deg - cand) / 720.0)
        k1 = math.floor((thm[-1] - half_width_deg - cand) / 720.0)
        if k1 < k0:
            raise DataError(dec.file, dec.channel, "record too short to tell the firing revolution "
                                                   "from the speed (needs a whole cycle)")
        c = cand + 720.0 * np.arange(k0, k1 + 1)
        w = np.interp
        d = 0.5 * (w(c - half_width_deg, thm, om) + w(c + half_width_deg, thm, om)) - w(c, thm, om)
        scores.append(float(np.mean(d)))
    return _choose(scores[0], scores[1], "the speed (no compression dip)", dec.file, dec.channel,
                   min_ratio)


# ----------------------------------------------------------------------------- pressure
def scale_pressure(volts, gain: float, offset: float = 0.0) -> np.ndarray:
    """Transducer/amplifier scaling p = gain · u + offset.

    Parameters
    ----------
    volts : array_like
        Voltage [V].
    gain : float
        [Pa/V] (e.g. 1e6 Pa/V for 10 bar/V).
    offset : float
        [Pa]; a piezo-electric trace's absolute level is then set by :func:`peg_cycles`.

    Returns
    -------
    ndarray
        Pressure [Pa].
    """
    return gain * np.asarray(volts, dtype=float) + offset


def tdc_from_motored_peak(angle_deg, pressure, loss_angle_deg: float = DEFAULT_LOSS_ANGLE_DEG,
                          search_deg: tuple[float, float] | None = None, fit_half_width_deg: float = 3.0,
                          period_deg: float = 720.0, file: str = "signal",
                          channel: str = "pressure") -> float:
    """TDC [deg] of a motored cylinder from its pressure peak, corrected by the loss angle.

    Each cycle's peak is located by a least-squares parabola over ± ``fit_half_width_deg``
    around its highest sample (sub-sample accuracy); TDC = mean peak angle +
    ``loss_angle_deg`` (the peak comes before TDC, see :data:`DEFAULT_LOSS_ANGLE_DEG`).

    Parameters
    ----------
    angle_deg : array_like, shape (N,)
        Unwrapped crank angle [deg] of the samples (any frame, e.g. the wheel's).
    pressure : array_like, shape (N,)
        Motored pressure [Pa] (offset irrelevant).
    loss_angle_deg : float
        Thermodynamic loss angle [deg].
    search_deg : (float, float), optional
        Only peaks with angle mod ``period_deg`` in this range count.
    fit_half_width_deg : float
        Half width [deg] of the parabola fit (the motored peak is lopsided: ±3° biases it
        by < 0.01°, ±8° by 0.1° on a trace with a 0.4° loss angle).
    period_deg : float
        720 (four-stroke) or 360.
    file, channel : str
        Named in error messages.

    Returns
    -------
    float
        TDC angle [deg] in the frame of ``angle_deg``, reduced mod ``period_deg``.
    """
    th = np.asarray(angle_deg, float)
    p = np.asarray(pressure, float)
    if th.shape != p.shape or th.size < 10:
        raise DataError(file, channel, "needs matching angle and pressure arrays of >= 10 samples")
    # cycles centred on the record's highest peak, so no peak sits at a cycle boundary
    if search_deg is None:
        centre = th[int(np.argmax(p))]
    else:
        r = np.mod(th, period_deg)
        sel = (r >= search_deg[0]) & (r <= search_deg[1])
        if not sel.any():
            raise DataError(file, channel, f"no sample in the search range {search_deg} deg")
        centre = th[sel][int(np.argmax(p[sel]))]
    k = np.floor((th - centre) / period_deg + 0.5).astype(int)
    p_min, p_max = float(np.min(p)), float(np.max(p))
    peaks = []
    for c in np.unique(k):
        m = k == c
        thc, pc = th[m], p[m]
        if search_deg is not None:
            r = np.mod(thc, period_deg)
            sel = (r >= search_deg[0]) & (r <= search_deg[1])
            thc, pc = thc[sel], pc[sel]
            if thc.size < 5:
                continue
        i = int(np.argmax(pc))
        if pc[i] - p_min < 0.5 * (p_max - p_min):
            continue  # no compression peak in this (partial) cycle
        if thc[i] - thc[0] < fit_half_width_deg or thc[-1] - thc[i] < fit_half_width_deg:
            continue  # the peak at a (partial) cycle's end is not a compression peak
        w = np.abs(thc - thc[i]) <= fit_half_width_deg
        if w.sum() < 5:
            continue
        x = thc[w] - thc[i]
        c2, c1, _ = np.polyfit(x, pc[w], 2)
        if c2 >= 0:
            continue
        peaks.append(thc[i] - c1 / (2 * c2))
    if not peaks:
        raise DataError(file, channel, "no cycle with a pressure peak inside it: cannot find TDC")
    pk = np.asarray(peaks)
    ref = pk[0]
    pk = ref + np.mod(pk - ref + 0.5 * period_deg, period_deg) - 0.5 * period_deg
    return float(np.mod(pk.mean() + loss_angle_deg, period_deg))


def peg_cycles(angle_deg, pressure, p_ref, window_deg=(-200.0, -160.0), tdc_deg: float = 0.0,
               file: str = "signal", channel: str = "pressure") -> np.ndarray:
    """Peg a piezo-electric trace cycle by cycle: each cycle [0, 720°) from the cylinder's
    firing TDC is shifted so that its mean over ``window_deg`` (the cylinder's own angle,
    mod 720: default −200…−160° = 520…560°, intake BDC before the next compression;
    assumed) equals ``p_ref``. Per cycle, so a drifting charge amplifier is
    followed (:func:`vsensor.analysis.peg` fits one offset to a whole trace).

    Parameters
    ----------
    angle_deg : array_like, shape (N,)
        Crank angle [deg], increasing (0 = cylinder 1 firing TDC).
    pressure : array_like, shape (N,)
        Pressure [Pa] with an unknown offset.
    p_ref : float or array_like, shape (N,)
        Reference [Pa]: the intake-manifold pressure (or ambient for a naturally aspirated
        engine, 1e5 Pa, assumed).
    window_deg : (float, float)
        Pegging window [deg] of the cylinder's own angle.
    tdc_deg : float
        The cylinder's firing TDC [deg].
    file, channel : str
        Named in error messages.

    Returns
    -------
    ndarray
        Pegged pressure [Pa]. Samples of a cycle without a window sample are shifted by
        the neighbouring cycle's offset.
    """
    th = np.asarray(angle_deg, float)
    p = np.asarray(pressure, float)
    ref = np.broadcast_to(np.asarray(p_ref, float), p.shape)
    phi = th - tdc_deg
    cyc = np.floor(phi / 720.0).astype(int)  # cycles [0, 720) from the firing TDC
    ph = phi - 720.0 * cyc
    lo, hi = (float(np.mod(w, 720.0)) for w in window_deg)
    inw = (ph >= lo) & (ph <= hi) if lo <= hi else (ph >= lo) | (ph <= hi)
    if not inw.any():
        raise DataError(file, channel, f"pegging window {tuple(window_deg)} deg holds no sample")
    cycles = np.unique(cyc)
    off = np.full(cycles.size, np.nan)
    for i, c in enumerate(cycles):
        m = inw & (cyc == c)
        if m.any():
            off[i] = np.mean(ref[m]) - np.mean(p[m])
    good = np.isfinite(off)
    off = np.interp(cycles, cycles[good], off[good])
    return p + off[np.searchsorted(cycles, cyc)]


@dataclass(frozen=True)
class CrankResampled:
    """Values resampled onto a crank-angle grid.

    Attributes
    ----------
    angle_deg : ndarray, shape (G,)
        Grid [deg], 0, step, … over whole cycles (0 = the first firing TDC in the record).
    values : ndarray, shape (G,) or (M, G)
        Resampled values (unit of the input).
    start_deg : float
        Absolute crank angle [deg] of the grid's 0 in the input frame.
    start_time : float
        Time [s] at the grid's first point.
    n_cycles : int
        Number of whole engine cycles [-] the grid covers.
    """

    angle_deg: np.ndarray
    values: np.ndarray
    start_deg: float
    start_time: float
    n_cycles: int


def resample_to_crank(sample_times, values, dec: WheelDecode, step_deg: float = 0.1,
                      cycle_deg: float = 720.0, channel: str = "pressure") -> CrankResampled:
    """Time-sampled values (a pressure) onto a crank-angle grid from a firing TDC.

    The crank angle of every sample is a cubic spline of the edges' angles over their
    times (PCHIP where the spline would not be monotonic), and the values are linearly
    interpolated at the grid angles. The grid covers every complete cycle inside both
    records, starting at the first angle that is a multiple of ``cycle_deg`` (with the
    decode phased so that 0 mod 720 is cylinder 1's firing TDC).

    Parameters
    ----------
    sample_times : array_like, shape (S,)
        Sample times [s], increasing.
    values : array_like, shape (S,) or (M, S)
        Sampled values.
    dec : WheelDecode
        Phased wheel decode.
    step_deg : float
        Grid step [deg] (0.1 for the native format).
    cycle_deg : float
        Cycle length [deg].
    channel : str
        Named in error messages.

    Returns
    -------
    CrankResampled
        The grid [deg] from the first firing TDC in the record, the values on it and where
        the grid starts (crank angle [deg], time [s]).
    """
    from scipy.interpolate import CubicSpline, PchipInterpolator  # loaded when needed (start-up)
    ts = np.asarray(sample_times, float)
    vals = np.asarray(values, float)
    if vals.shape[-1] != ts.size:
        raise DataError(dec.file, channel, f"{vals.shape[-1]} values for {ts.size} sample times")
    spl = CubicSpline(dec.edge_times, dec.angle)
    inside = (ts >= dec.edge_times[0]) & (ts <= dec.edge_times[-1])
    th = spl(ts[inside])
    if np.any(np.diff(th) <= 0):
        th = PchipInterpolator(dec.edge_times, dec.angle)(ts[inside])
    th_deg = np.degrees(th)
    c0 = math.ceil(th_deg[0] / cycle_deg - 1e-9)
    c1 = math.floor(th_deg[-1] / cycle_deg + 1e-9)
    n = c1 - c0
    if n < 1:
        raise DataError(dec.file, channel, "no complete cycle inside the record")
    npts = int(round(n * cycle_deg / step_deg))
    grid = np.arange(npts) * step_deg
    absang = c0 * cycle_deg + grid
    v = vals[..., inside]
    if v.ndim == 1:
        out = np.interp(absang, th_deg, v)
    else:
        out = np.stack([np.interp(absang, th_deg, row) for row in v])
    t0 = float(np.interp(absang[0], th_deg, ts[inside]))
    return CrankResampled(grid, out, float(c0 * cycle_deg), t0, int(n))
