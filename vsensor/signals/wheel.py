"""Crank-angle sensor wheels and the first step of the crank-angle signal chain: tooth
(edge) times → crank angle of every edge → instantaneous speed, Eq. (4.14) (thesis §2.1.3
and §4.3).

A :class:`Wheel` describes a sensor wheel: the bench's 0.5° optical marker disk
(:data:`OPTICAL`) or the production 6° inductive wheel with two missing teeth
(:data:`INDUCTIVE`, its gap position from the bench metadata, :func:`wheel_from_meta`).
:func:`edge_angles_from_times` finds the gap (:func:`detect_gaps`), synchronises to it and
resolves the 720° ambiguity with the camshaft pulses; :func:`speed_from_edges` applies
Eq. (4.14) generalised to the actual pitch. :func:`repair_edges` detects and repairs sensor
faults (lost, extra or duplicated edges, counter wrap-around, jitter) before that
(:func:`speed_from_edges_repaired`). Without cam pulses the firing revolution can come from
the engine's own compression dip (:func:`firing_revolution_from_speed`) when the firing
order allows it (:func:`speed_phase_observable`).

Units: s, rad, rad/s inside; degrees only in names ending ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsensor.conventions import CYCLE_RAD, TWO_PI
from vsensor.errors import DataError, VsensorError

__all__ = [
    "Wheel",
    "OPTICAL",
    "INDUCTIVE",
    "wheel_from_meta",
    "edge_angles",
    "detect_gaps",
    "edge_angles_from_times",
    "nominal_edge_angles",
    "speed_from_edges",
    "firing_revolution_from_speed",
    "speed_phase_observable",
    "speed_phase_pairs",
    "require_speed_phase_observable",
    "PHASE_ALTERNATIVES",
    "repair_edges",
    "gap_phase",
    "MAX_BRIDGED_PITCHES",
    "speed_from_edges_repaired",
]


# ----------------------------------------------------------------------------- wheels
@dataclass(frozen=True)
class Wheel:
    """A crank-angle sensor wheel.

    Attributes
    ----------
    name : str
        Wheel name (``"optical"``, ``"inductive"`` or e.g. ``"inductive 36-1"``); also names
        its channel, ``<name>_edge_times``, in error messages.
    positions_per_rev : int
        Tooth (hole) positions per revolution, including missing ones (720 for the 0.5°
        optical disk, 60 for the 6° inductive wheel).
    missing : int
        Consecutive missing teeth forming the synchronisation gap (0: no gap).
    gap_end_deg : float
        Crank angle [deg, mod 360] of the first edge after the gap (for a wheel without a
        gap: of any edge, 0 by default).
    tooth_offsets_deg : tuple of float or None
        Learned deviation [deg] of each tooth position from its nominal angle (index 0 = the
        first edge after the gap, i.e. at ``gap_end_deg``), see :func:`vsensor.calibration.wheel.calibrate_wheel`;
        ``None``: nominal pitch.
    """

    name: str
    positions_per_rev: int
    missing: int = 0
    gap_end_deg: float = 0.0
    tooth_offsets_deg: tuple | None = None

    def __post_init__(self) -> None:
        if self.tooth_offsets_deg is not None and len(self.tooth_offsets_deg) != self.positions_per_rev:
            raise VsensorError(f"tooth_offsets_deg needs {self.positions_per_rev} values (one per tooth "
                             f"position, 0 = first edge after the gap), got {len(self.tooth_offsets_deg)}")

    @property
    def pitch_deg(self) -> float:
        """Angular pitch between tooth positions [deg]."""
        return 360.0 / self.positions_per_rev

    @property
    def edges_per_rev(self) -> int:
        """Edges actually present per revolution [-] (720 optical, 58 inductive)."""
        return self.positions_per_rev - self.missing

    def with_gap_end(self, gap_end_deg: float) -> "Wheel":
        """The same wheel with another gap position.

        Parameters
        ----------
        gap_end_deg : float
            Crank angle [deg, mod 360] of the first edge after the gap.

        Returns
        -------
        Wheel
            A copy with ``gap_end_deg`` replaced (tooth offsets kept).
        """
        return Wheel(self.name, self.positions_per_rev, self.missing, float(gap_end_deg),
                     self.tooth_offsets_deg)

    def with_offsets(self, tooth_offsets_deg) -> "Wheel":
        """The same wheel with learned tooth-angle deviations.

        Parameters
        ----------
        tooth_offsets_deg : sequence of float or None
            Deviation [deg] of each of the ``positions_per_rev`` tooth positions (index 0 =
            the first edge after the gap); ``None``: nominal pitch.

        Returns
        -------
        Wheel
            A copy with ``tooth_offsets_deg`` replaced.

        Raises
        ------
        vsensor.errors.VsensorError
            Not one offset per tooth position.
        """
        offs = None if tooth_offsets_deg is None else tuple(float(x) for x in tooth_offsets_deg)
        return Wheel(self.name, self.positions_per_rev, self.missing, self.gap_end_deg, offs)

    def slots(self, angles_rad) -> np.ndarray:
        """Tooth-position index of edges at nominal angles.

        Parameters
        ----------
        angles_rad : array_like
            Nominal crank angles [rad] of edges (any shape).

        Returns
        -------
        ndarray of int, same shape as ``angles_rad``
            Tooth position 0 … ``positions_per_rev`` − 1 [-], 0 at ``gap_end_deg``.
        """
        k = np.round((np.degrees(np.asarray(angles_rad, float)) - self.gap_end_deg) / self.pitch_deg)
        return np.mod(k, self.positions_per_rev).astype(int)


#: The 0.5° optical marker disk of the test bench (720 edges per revolution).
OPTICAL = Wheel("optical", 720, 0, 0.0)


#: The production 6° inductive wheel with two missing holes (58 edges per revolution);
#: the gap position of a given engine comes from the bench metadata.
INDUCTIVE = Wheel("inductive", 60, 2, 0.0)


def wheel_from_meta(name: str, meta: dict | None = None) -> Wheel:
    """The named wheel, with the inductive gap position from a bench's metadata.

    Parameters
    ----------
    name : {"optical", "inductive"}
        Which wheel.
    meta : dict, optional
        Bench metadata: ``meta["sensors"]["inductive"]["gap_end_deg"]`` [deg] places the
        inductive wheel's gap; ``teeth`` and ``missing`` there describe a wheel other than
        60−2. Without it the inductive gap is at 0°. ``meta["sensors"][name]["tooth_offsets_deg"]``
        [deg], where present, are the wheel's learned tooth offsets
        (:func:`vsensor.calibration.teeth.learn_tooth_offsets`).

    Returns
    -------
    Wheel
        :data:`OPTICAL`, or the inductive wheel with its gap position; with the learned tooth
        offsets where the metadata has them.

    Raises
    ------
    vsensor.errors.DataError
        ``meta`` lacks the inductive wheel's gap position.
    vsensor.errors.VsensorError
        An unknown wheel name.
    """
    if name == "optical":
        return _learned(OPTICAL, meta, "optical")
    if name == "inductive":
        gap = 0.0
        if meta is not None:
            try:
                ind = meta["sensors"]["inductive"]
                gap = float(ind["gap_end_deg"])
            except (KeyError, TypeError):
                raise DataError(meta.get("path", "bench") if isinstance(meta, dict) else "bench",
                                "meta.sensors.inductive.gap_end_deg",
                                "missing: the inductive wheel's gap position is needed") from None
            teeth, missing = ind.get("teeth"), ind.get("missing")
            if teeth is not None and missing is not None and (int(teeth), int(missing)) != (60, 2):
                w = Wheel(f"inductive {int(teeth)}-{int(missing)}", int(teeth), int(missing), gap)
                return _learned(w, meta, "inductive")
        return _learned(INDUCTIVE.with_gap_end(gap), meta, "inductive")
    raise VsensorError(f"unknown wheel {name!r} (use 'optical' or 'inductive')")


def _learned(wheel: Wheel, meta: dict | None, key: str) -> Wheel:
    """``wheel`` with the tooth offsets [deg] learned for it, where the metadata has them
    (``meta["sensors"][key]["tooth_offsets_deg"]``, one per tooth position, 0 = the first edge
    after the gap; :mod:`vsensor.calibration.teeth` learns them)."""
    try:
        offs = meta["sensors"][key].get("tooth_offsets_deg")
    except (KeyError, TypeError, AttributeError):
        return wheel
    if offs is None:
        return wheel
    where = meta.get("path", "bench") if isinstance(meta, dict) else "bench"
    chan = f"meta.sensors.{key}.tooth_offsets_deg"
    try:
        arr = np.asarray(offs, dtype=float)
    except (TypeError, ValueError):
        raise DataError(where, chan, "not a list of numbers") from None
    if arr.shape != (wheel.positions_per_rev,):
        raise DataError(where, chan, f"needs {wheel.positions_per_rev} values (one per tooth position of "
                                     f"the {wheel.name} wheel), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.max(np.abs(arr)) > 0.75 * wheel.pitch_deg:
        raise DataError(where, chan, f"offsets must be finite and within ±{0.75 * wheel.pitch_deg:.3g} deg "
                                     "(three quarters of a pitch)")
    return wheel.with_offsets(arr)


def edge_angles(wheel: Wheel, start_deg: float, stop_deg: float) -> np.ndarray:
    """Crank angles of every edge of a wheel in an angle range, skipping the missing teeth
    (the pattern repeats every 360°). Used by sensor models and tests.

    Parameters
    ----------
    wheel : Wheel
        The sensor wheel (its nominal pitch; tooth offsets are not applied).
    start_deg, stop_deg : float
        The half-open range [start_deg, stop_deg) of crank angle [deg].

    Returns
    -------
    ndarray, shape (K,)
        Crank angle [deg] of every edge in the range, increasing.
    """
    p = wheel.pitch_deg
    k0 = math.floor((start_deg - wheel.gap_end_deg) / p)
    k1 = math.ceil((stop_deg - wheel.gap_end_deg) / p)
    k = np.arange(k0, k1 + 1)
    ang = wheel.gap_end_deg + k * p
    if wheel.missing:
        pos = np.mod(k, wheel.positions_per_rev)  # 0 = first edge after the gap
        ang = ang[pos < wheel.edges_per_rev]
    return ang[(ang >= start_deg - 1e-9) & (ang < stop_deg - 1e-9)]


# ----------------------------------------------------------------------------- Eq. (4.14)
def detect_gaps(edge_times, wheel: Wheel, threshold: float = 2.0, file: str = "bench",
                channel: str = "inductive_edge_times") -> np.ndarray:
    """Indices of the gap intervals of a wheel with missing teeth.

    An interval is a gap when it is more than ``threshold`` times the mean of its two
    neighbours (nominally ``missing + 1`` = 3 times). The gaps must be exactly one
    revolution apart (``edges_per_rev`` intervals).

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s].
    wheel : Wheel
        The wheel (its ``edges_per_rev``).
    threshold : float
        Ratio [-] of an interval to its neighbours' mean above which it is a gap.
    file, channel : str
        Named in error messages.

    Returns
    -------
    ndarray of int, shape (G,)
        Index i of every gap interval (edge i → i+1).

    Raises
    ------
    vsensor.errors.DataError
        Too few edges, no gap, or gaps not one revolution apart (lost or extra edges).
    """
    t = np.asarray(edge_times, dtype=float)
    dt = np.diff(t)
    if dt.size < 3:
        raise DataError(file, channel, f"only {t.size} edges: too few to find the gap")
    nb = np.empty_like(dt)
    nb[1:-1] = 0.5 * (dt[:-2] + dt[2:])
    nb[0], nb[-1] = dt[1], dt[-2]
    gaps = np.flatnonzero(dt > threshold * nb)
    if gaps.size == 0:
        raise DataError(file, channel, "no gap found (no interval is 3x its neighbours)")
    spacing = np.diff(gaps)
    if np.any(spacing != wheel.edges_per_rev):
        bad = int(np.flatnonzero(spacing != wheel.edges_per_rev)[0])
        raise DataError(file, channel,
                        f"gaps at edges {gaps[bad]} and {gaps[bad + 1]} are {spacing[bad]} intervals "
                        f"apart, expected {wheel.edges_per_rev}: lost or extra edges")
    return gaps


def edge_angles_from_times(edge_times, wheel: Wheel, first_edge_deg: float | None = None,
                           cam_pulse_times=None, cam_pulse_deg: float | None = None,
                           reference_deg: float = 0.0, file: str = "bench",
                           channel: str | None = None, steps=None) -> np.ndarray:
    """Unwrapped crank angle [rad] of every edge.

    Without a gap (optical disk): edge k is at ``first_edge_deg + k·pitch``.
    With a gap: the gap intervals are found (:func:`detect_gaps`) and span
    ``missing + 1`` pitches; the edge after the first gap gets ``gap_end_deg`` (mod 360).
    The 720° ambiguity is resolved with the camshaft pulses (``cam_pulse_times`` at crank
    angle ``cam_pulse_deg``, 0–720): the revolution is chosen that puts the pulses at
    ``cam_pulse_deg`` mod 720. Without cam pulses the phase is only known mod 360° and the
    revolution containing ``reference_deg`` is assumed. Finally the whole record is moved
    by a multiple of 720° so that its first edge lies within ±360° of ``reference_deg``
    (the recording's nominal start angle; 0 on the bench). Learned tooth offsets of the
    wheel (:func:`vsensor.calibration.wheel.calibrate_wheel`) are added to the nominal angles.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s], strictly increasing.
    wheel : Wheel
        The wheel the edges come from.
    first_edge_deg : float, optional
        Crank angle [deg] of the first edge; needed for a wheel without a gap.
    cam_pulse_times : array_like, optional
        Camshaft pulse times [s].
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse; needed with ``cam_pulse_times``.
    reference_deg : float
        The recording's nominal start angle [deg] (0 on the bench).
    file : str
        Named in error messages.
    channel : str, optional
        Named in error messages; default ``<wheel name>_edge_times``.
    steps : array_like, shape (K-1,), optional
        Pitches spanned by each interval, from :func:`repair_edges` (bridged missing
        pulses; on a wheel with a gap the gap is then found by :func:`gap_phase`); default
        one each and, with a gap, the gaps from :func:`detect_gaps`.

    Returns
    -------
    ndarray, shape (K,)
        Unwrapped crank angle [rad] of every edge.

    Raises
    ------
    vsensor.errors.DataError
        Bad edge times, no gap, or cam pulses that disagree on the 720° phase.
    vsensor.errors.VsensorError
        ``first_edge_deg`` or ``cam_pulse_deg`` missing where needed.
    """
    t = np.asarray(edge_times, dtype=float)
    channel = channel or f"{wheel.name}_edge_times"
    if t.ndim != 1 or t.size < 3:
        raise DataError(file, channel, "needs a 1-D array of at least 3 edge times")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise DataError(file, channel, "edge times must be finite and strictly increasing")
    ang = nominal_edge_angles(t, wheel, first_edge_deg, cam_pulse_times, cam_pulse_deg,
                               reference_deg, file, channel, steps)
    if wheel.tooth_offsets_deg is not None:
        ang = ang + np.radians(np.asarray(wheel.tooth_offsets_deg))[wheel.slots(ang)]
    return ang


def nominal_edge_angles(t, wheel, first_edge_deg, cam_pulse_times, cam_pulse_deg, reference_deg,
                        file, channel, steps=None) -> np.ndarray:
    """Unwrapped crank angle [rad] of every edge of a wheel taken as perfect (no tooth offsets).

    The rule of :func:`edge_angles_from_times` before the learned tooth offsets are added
    (what a wheel calibration compares the measured edges with); the edge times are not
    checked again.

    Parameters
    ----------
    t : numpy.ndarray, shape (N,)
        Edge times [s], finite and strictly increasing.
    wheel : Wheel
        The wheel (pitch, gap; its ``tooth_offsets_deg`` are ignored).
    first_edge_deg : float or None
        Crank angle of the first edge of a wheel without a gap [deg].
    cam_pulse_times : array_like or None
        Camshaft pulse times [s] that resolve the 720 deg ambiguity.
    cam_pulse_deg : float or None
        Crank angle of the cam pulse within the 0–720 deg cycle [deg].
    reference_deg : float
        Nominal start angle of the record [deg]: the first edge ends within ±360 deg of it.
    file, channel : str
        Names for the error messages (:class:`~vsensor.errors.DataError`).
    steps : array_like, shape (N - 1,), optional
        Pitches spanned by each interval (from :func:`repair_edges`).

    Returns
    -------
    numpy.ndarray, shape (N,)
        Crank angle of every edge [rad].
    """
    pitch = math.radians(wheel.pitch_deg)
    if wheel.missing == 0:
        if first_edge_deg is None:
            raise VsensorError("first_edge_deg is needed for a wheel without a gap")
        if not (math.isfinite(first_edge_deg) and abs(first_edge_deg) <= 1e6):
            raise DataError(file, "optical_first_edge_deg", f"{first_edge_deg!r} deg is not a crank angle")
        if steps is None:
            return math.radians(first_edge_deg) + pitch * np.arange(t.size)
        return math.radians(first_edge_deg) + pitch * np.concatenate([[0.0], np.cumsum(steps)])
    if steps is None:
        gaps = detect_gaps(t, wheel, file=file, channel=channel)
        steps = np.ones(t.size - 1)
        steps[gaps] = wheel.missing + 1
        ang = np.concatenate([[0.0], np.cumsum(steps)]) * pitch
        ang += math.radians(wheel.gap_end_deg) - ang[gaps[0] + 1]  # synchronise to the gap
    else:  # repaired intervals (repair_edges): the gap's tooth position from the pattern
        phase = gap_phase(steps, wheel, file, channel)
        ang = (np.concatenate([[0.0], np.cumsum(steps)]) - phase) * pitch + math.radians(wheel.gap_end_deg)
    if cam_pulse_times is not None and len(cam_pulse_times) > 0:
        if cam_pulse_deg is None:
            raise VsensorError("cam_pulse_deg is needed with cam_pulse_times")
        tc = np.asarray(cam_pulse_times, dtype=float)
        tc = tc[(tc > t[0]) & (tc < t[-1])]
        if tc.size == 0:
            raise DataError(file, "cam_pulse_times", "no camshaft pulse inside the edge record")
        th_c = np.degrees(np.interp(tc, t, ang))
        r = np.mod(th_c - cam_pulse_deg, 720.0)  # ~0 (or ~720) if in phase, ~360 if not
        off = np.abs(r - 360.0) < 180.0
        frac = float(off.mean())
        if 0.1 < frac < 0.9:
            raise DataError(file, "cam_pulse_times", "camshaft pulses disagree on the 720° phase")
        if frac >= 0.9:
            ang -= TWO_PI
    else:
        ang += TWO_PI * math.floor((math.radians(reference_deg) - ang[0]) / TWO_PI + 0.5)
    # place the record near the reference angle by whole cycles
    ang += CYCLE_RAD * math.floor((math.radians(reference_deg) - ang[0]) / CYCLE_RAD + 0.5)
    return ang


# ----------------------------------------------------------------------------- sensor faults
#: Longest run of consecutive missing pulses bridged by the expected pitch (a longer dropout
#: is refused: the speed inside it is unknown).
MAX_BRIDGED_PITCHES = 12


#: The last running median's (width, input, output): the fault checks of a clean record ask
#: for the median of the same intervals up to four times (nothing repaired in between).
_MEDIAN_MEMO = [None]


def _running_median(x: np.ndarray, width: int = 31) -> np.ndarray:
    # "mirror", not "nearest": a last (or first) value repeated would be its own median, and a
    # lost edge at the very end of the record would go unnoticed
    x = np.asarray(x, dtype=float)
    memo = _MEDIAN_MEMO[0]  # one read: another thread may replace it, never half
    if memo is not None and memo[0] == width and memo[1].shape == x.shape and np.array_equal(memo[1], x):
        return memo[2].copy()
    from scipy.ndimage import median_filter  # loaded when needed (start-up)
    out = median_filter(x, size=min(width, max(1, x.size)), mode="mirror")
    _MEDIAN_MEMO[0] = (width, x.copy(), out.copy())
    return out


def repair_edges(edge_times, wheel: Wheel, file: str = "bench", channel: str | None = None,
                 retime_displaced: bool = True):
    """Detect and repair sensor faults in one wheel's edge times, by the expected pitch.

    The faults repaired, each reported by a quality flag:

    * ``counter_wrap`` — time stamps that jump back (a counter wrapped around): every later
      stamp is moved on so that the interval equals its neighbours';
    * ``duplicate_edge`` — a stamp repeated (double-counted edge): dropped;
    * ``extra_pulse`` — two short intervals summing to one pitch (or, on a wheel with a gap,
      to the gap's ``missing + 1`` pitches): the spurious edge between them is dropped;
    * ``missing_pulse`` / ``dropout`` — an interval spanning k ≥ 2 pitches (on a wheel with
      a gap: beyond the gap's missing teeth) is bridged as k pitches (a dropout: more than
      one edge lost); more than :data:`MAX_BRIDGED_PITCHES` is refused; on a wheel with a
      gap the gap is found by the tooth position most gap-sized intervals end at
      (:func:`gap_phase`), so a lost edge next to the gap is bridged too, the lost edges'
      times are interpolated (cubic spline of time over tooth position: a 6° wheel would
      otherwise show a second gap in its speed), and an edge where the wheel has a missing
      tooth is refused;
    * ``jitter_burst`` — (wheel without a gap) edges displaced by more than a quarter of a
      pitch from their neighbours' speed: re-timed from the surrounding edges.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Recorded edge times [s].
    wheel : Wheel
        The wheel the edges come from.
    file : str
        Named in error messages.
    channel : str, optional
        Named in error messages; default ``<wheel name>_edge_times``.
    retime_displaced : bool
        Re-time the edges beside the gap that the wheel's learned offsets do not explain
        (``displaced_teeth``) by their mean shift; False keeps them as recorded (what the
        wheel's self-calibration must see).

    Returns
    -------
    t : ndarray, shape (M,)
        Repaired edge times [s].
    steps : ndarray, shape (M-1,)
        Pitches [-] each interval spans (for a wheel with a gap the gap intervals span
        ``missing + 1``, see :func:`gap_phase`).
    quality : list of dict
        Quality flags ``{"flag", "detail", "count"}`` saying what was repaired; empty for a
        clean record.

    Raises
    ------
    vsensor.errors.DataError
        Anything not repairable (NaN, too few edges, a long dropout).
    """
    from scipy.interpolate import CubicSpline  # loaded when needed (start-up)
    channel = channel or f"{wheel.name}_edge_times"
    t = np.array(edge_times, dtype=float, copy=True).ravel()
    if t.size < 3:
        raise DataError(file, channel, f"only {t.size} edge times: too few")
    if not np.all(np.isfinite(t)):
        raise DataError(file, channel, "edge times contain NaN or Inf")
    quality = []
    # counter wrap-around: a large step back
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0)
    if back.size:
        pos = dt[dt > 0]
        if pos.size < 2 or back.size > max(3, t.size // 100):
            raise DataError(file, channel, f"time stamps go back {back.size} times: not a "
                                           "counter wrap-around")
        for i in back:
            d = np.diff(t)
            lo, hi = max(0, i - 8), min(d.size, i + 9)
            near = d[lo:hi][d[lo:hi] > 0]
            typical = float(np.median(near)) if near.size else float(np.median(pos))
            t[i + 1:] += t[i] - t[i + 1] + typical
        quality.append({"flag": "counter_wrap", "count": int(back.size),
                        "detail": f"{back.size} counter wrap-around(s) unwrapped"})
    dup = np.flatnonzero(np.diff(t) == 0)
    if dup.size:
        if dup.size > t.size // 10:
            raise DataError(file, channel, f"{dup.size} repeated time stamps: not a valid edge record")
        t = np.delete(t, dup + 1)
        quality.append({"flag": "duplicate_edge", "count": int(dup.size),
                        "detail": f"{dup.size} repeated edge time(s) dropped"})
    if t.size < 3:
        raise DataError(file, channel, "too few distinct edge times")
    if wheel.missing:
        t, steps = _repair_gapped(t, wheel, file, channel, quality, retime_displaced)
        return t, steps, quality
    if not quality and _clean_pitches(t):  # nothing below would repair or refuse anything
        return t, np.ones(t.size - 1), quality
    # extra pulses: off-pitch intervals that together make one tooth interval
    t = _drop_spurious(t, (1,), file, channel, quality)
    # missing pulses and dropouts: an interval spanning k pitches
    dt = np.diff(t)
    ref = _running_median(dt)
    r = dt / ref
    k = np.round(r)
    long = (k >= 2) & (np.abs(r - k) < 0.3 * np.sqrt(k))
    steps = np.ones(dt.size)
    if long.any():
        if k[long].max() > MAX_BRIDGED_PITCHES:
            i = int(np.flatnonzero(long & (k > MAX_BRIDGED_PITCHES))[0])
            raise DataError(file, channel, f"dropout of {int(k[i]) - 1} consecutive edges after "
                                           f"edge {i}: too long to bridge (at most "
                                           f"{MAX_BRIDGED_PITCHES - 1})")
        steps[long] = k[long]
        n_single = int(np.sum(long & (k == 2)))
        n_drop = int(np.sum(long & (k > 2)))
        if n_single:
            quality.append({"flag": "missing_pulse", "count": n_single,
                            "detail": f"{n_single} missing edge(s) bridged by the expected pitch"})
        if n_drop:
            lost = int(np.sum(k[long & (k > 2)] - 1))
            quality.append({"flag": "dropout", "count": n_drop,
                            "detail": f"{n_drop} dropout(s) of several teeth ({lost} edges) "
                                      "bridged by the expected pitch"})
    elif np.any(r > 1.7):
        i = int(np.flatnonzero(r > 1.7)[0])
        raise DataError(file, channel, f"interval after edge {i} is {r[i]:.2f} pitches: neither "
                                       "one tooth nor a whole number of missing teeth")
    # jitter bursts: edges displaced against their neighbours' speed
    per_pitch = dt / steps
    q = per_pitch / _running_median(per_pitch)
    bad_iv = np.abs(q - 1.0) > 0.25
    if bad_iv.any():
        edge_bad = np.zeros(t.size, bool)
        edge_bad[1:-1] = bad_iv[:-1] & bad_iv[1:]
        # one displaced edge spoils the intervals on both sides
        if edge_bad.sum() > t.size // 5:
            raise DataError(file, channel, f"{int(edge_bad.sum())} edges displaced: the timing "
                                           "is too noisy to repair")
        if edge_bad.any():
            ang = np.concatenate([[0.0], np.cumsum(steps)])
            good = ~edge_bad
            t = t.copy()
            t[edge_bad] = CubicSpline(ang[good], t[good])(ang[edge_bad])
            if np.any(np.diff(t) <= 0):
                raise DataError(file, channel, "edge times could not be repaired (jitter burst)")
            n = int(edge_bad.sum())
            quality.append({"flag": "jitter_burst", "count": n,
                            "detail": f"{n} edge(s) displaced by timing jitter re-timed from "
                                      "their neighbours"})
    # what is left must be whole pitches: else lost and spurious edges are mixed up beyond repair
    per_pitch = np.diff(t) / steps
    q = per_pitch / _running_median(per_pitch)
    if np.any(np.abs(q - 1.0) > 0.3):
        i = int(np.flatnonzero(np.abs(q - 1.0) > 0.3)[0])
        raise DataError(file, channel, f"interval after edge {i} is {q[i] * steps[i]:.2f} pitches after "
                                       "repair: lost and spurious edges too close together to repair")
    return t, steps, quality


#: A wheel without a gap whose every interval lies within this fraction of a pitch of its
#: running median (:func:`_clean_pitches`) holds no fault :func:`repair_edges` looks for.
CLEAN_PITCH_TOL = 0.25


def _clean_pitches(t) -> bool:
    """Whether the edge times ``t`` [s] of a wheel without a gap are clean: every interval
    within :data:`CLEAN_PITCH_TOL` of its running median. Then no check of
    :func:`repair_edges` fires — no spurious edge (two intervals that are each at most a
    quarter pitch off one pitch cannot merge into one: their sum is 1.5 … 2.5 pitches), no
    missing pulse (every interval rounds to one pitch), no jitter burst (the same test) — and
    its result is the edges unchanged, one pitch per interval, no flag: one pass instead of
    the repair's dozens. Where the longest interval is within the tolerance of the shortest,
    no running median is needed: it lies between them."""
    dt = np.diff(t)
    if not dt.size:
        return False
    lo, hi = dt.min(), dt.max()
    if not lo > 0:
        return False
    # every running median lies between the shortest and the longest interval: where those
    # are within the tolerance of each other (a margin for the rounding of the ratios), so
    # is every interval of its median, without the filter
    if hi <= lo * (1.0 + CLEAN_PITCH_TOL) * (1.0 - 1e-12):
        return True
    r = dt / _running_median(dt)
    return bool(np.abs(r - 1.0).max() <= CLEAN_PITCH_TOL)


def _pitch_cost(r):
    """Distance [pitches] of interval ratios ``r`` from a whole number of at least one pitch."""
    return np.abs(r - np.maximum(1.0, np.round(r)))


def _drop_spurious(t, allowed, file, channel, quality, max_rounds: int = 10, tooth_in_gap=()):
    """Drop spurious edges: the edge between two intervals that are each off a whole
    number of pitches and together make one of the ``allowed`` interval sizes [pitches] (one
    tooth; on a wheel with a gap also the gap as the wheel shows it). Several spurious edges
    in one interval are merged shortest-first. An edge inside the gap where a missing tooth
    would be (``tooth_in_gap``: pitches from the edge before the gap) is not taken as
    spurious: it is left for the missing-tooth check (another wheel than the metadata says).
    An interval shorter than half a pitch that is left is refused (:class:`DataError`)."""
    n_extra = 0
    for _ in range(max_rounds):
        dt = np.diff(t)
        if dt.size < 2:
            break
        r = dt / _running_median(dt)
        c = _pitch_cost(r)
        merged = r[:-1] + r[1:]
        mc = np.min(np.abs(merged[:, None] - np.asarray(allowed, float)[None, :]), axis=1)
        ok_k = mc < 0.5
        cand = np.flatnonzero((c[:-1] + c[1:] > 0.4) & (mc < 0.2) & ok_k)
        if len(tooth_in_gap) and cand.size:  # an edge at a missing tooth's place is no spurious pulse
            gap_size = max(allowed)
            at_tooth = [i for i in cand if abs(merged[i] - gap_size) < 0.2
                        and min(abs(r[i] - p) for p in tooth_in_gap) < 0.1]
            cand = np.setdiff1d(cand, at_tooth)
        if cand.size == 0:  # several spurious edges in one interval: merge the shortest first
            short = np.flatnonzero(r < 0.35)
            if short.size == 0:
                break
            cand = np.array([i - 1 if i == r.size - 1 or (i > 0 and r[i - 1] < r[i + 1]) else i
                             for i in short])
            mc = np.zeros(r.size)
        chosen: list[int] = []
        for i in cand[np.argsort(mc[cand], kind="stable")]:
            if all(abs(int(i) - j) > 1 for j in chosen):
                chosen.append(int(i))
        n_extra += len(chosen)
        if n_extra > t.size // 10:
            raise DataError(file, channel, f"{n_extra} spurious edges: too many to repair")
        t = np.delete(t, np.asarray(chosen) + 1)
    dt = np.diff(t)
    if dt.size:
        r = dt / _running_median(dt)
        if np.any(r < 0.5):
            i = int(np.flatnonzero(r < 0.5)[0])
            raise DataError(file, channel, f"interval after edge {i} is {r[i]:.2f} pitches: spurious "
                                           "edges that cannot be told from the real ones")
    if n_extra:
        quality.append({"flag": "extra_pulse", "count": int(n_extra),
                        "detail": f"{n_extra} spurious edge(s) dropped"})
    return t


#: Intervals beside the gap (relative to the gap interval) where a displaced tooth is
#: looked for: the two before it, the gap itself and the two after it.
DISPLACED_NEAR_GAP = (-2, -1, 0, 1, 2)


def _unless_displaced_teeth(r, off, k, wheel: Wheel, quality, shifts=None):
    """Off-pitch intervals beside the gap that repeat at every gap with the same size are the
    wheel's own geometry — its edges beside the gap displaced (the flux of a tooth next to
    the missing ones is lopsided), up to about half a pitch — not sensor faults.

    The gap intervals (longer than two pitches) anchor the search, so a lost or extra edge
    elsewhere does not hide the pattern: at each place of :data:`DISPLACED_NEAR_GAP`
    relative to the gap, intervals whose median over the gaps is more than 0.15 pitch off a
    whole number, with at least 80 % of them within 0.15 pitch of that median, are taken as
    displaced teeth. They are rounded to whole pitches (the gap to ``missing + 1``, ``k``
    set in place) and reported as a quality flag ``displaced_teeth``, unless the wheel's
    learned tooth offsets (:mod:`vsensor.calibration.teeth`) already explain them within
    0.1 pitch once the shaft's own speed change there (:func:`_motion_beside_gap`, from the
    ordinary teeth on either side) is taken off, the tolerance widened by that change's size.
    Where they do not, the displaced edges are found from the pattern (the
    running sum of the intervals' deviations across the gap) and their shift [pitch] is
    put in ``shifts`` ({edge index: shift}) for the caller to re-time them. Returns the
    remaining faults (``off`` without the displaced teeth)."""
    gaps = np.flatnonzero(r > 2.0)
    if gaps.size < 2:
        return off
    systematic = np.zeros_like(off)
    found = []
    per = wheel.edges_per_rev
    anchors = np.concatenate([[gaps[0] - per], gaps, [gaps[-1] + per]])  # and the record's ends
    for j in DISPLACED_NEAR_GAP:
        idx = anchors + j
        idx = idx[(idx >= 0) & (idx < r.size)]
        idx = idx[r[idx] < 2.0] if j != 0 else idx[r[idx] > 2.0]  # the gap where it is one
        if idx.size < 2:
            continue
        med = float(np.median(r[idx]))
        whole = wheel.missing + 1 if j == 0 else max(1.0, round(med))
        near = np.abs(r[idx] - med) < 0.15
        if abs(med - whole) > 0.15 and near.mean() >= 0.8:
            systematic[idx[near]] = True
            k[idx[near]] = whole
            found.append((j, med - whole))
    if not found:
        return off
    expected = _learned_interval_deviations(wheel)
    motion = _motion_beside_gap(r, anchors, wheel.missing + 1)
    # the engine's own motion repeats at every gap too (an even-firing engine whose firing
    # interval divides 360° meets the gap at the same phase of its cycle every revolution):
    # it is taken off before the learned offsets are compared, and it widens the tolerance
    # by its own size (a straight line through the neighbouring teeth is only an estimate).
    # The gap's own interval spans several pitches of that motion; where both its
    # neighbours are judged, it adds nothing (its deviation is the difference of the two
    # displaced edges they measure) and is left out.
    places = {j for j, _ in found}
    judged = [(j, d) for j, d in found if not (j == 0 and {-1, 1} <= places)]
    explained = expected is not None and all(
        abs(d - motion.get(j, 0.0) - expected.get(j, 0.0)) < 0.1 + abs(motion.get(j, 0.0)) for j, d in judged)
    if not explained and shifts is not None:
        dev = dict(found)
        x = 0.0
        for j in DISPLACED_NEAR_GAP[:-1]:  # the edge after interval j, beside each gap
            x += dev.get(j, 0.0)
            if abs(x) > 0.1:
                for g in gaps:
                    e = g + j + 1
                    if 0 < e < r.size:
                        shifts[int(e)] = x
    if not explained:
        sizes = ", ".join(f"{'gap' if j == 0 else f'{j:+d}'}: {d:+.2f}" for j, d in found)
        quality.append({"flag": "displaced_teeth", "count": len(found),
                        "detail": f"intervals beside the gap consistently off the whole pitches ({sizes} "
                                  "pitch): the wheel's edges there are displaced; taken as whole pitches"
                                  + ("" if expected is None else ", and not as the wheel's learned offsets say")
                                  + ("; the displaced edges re-timed by their mean shift" if shifts is not None else "")
                                  + "; learn the wheel (vsensor.calibration.teeth, vsensor calibrate) for every tooth"})
    return off & ~systematic


#: Places relative to the gap whose intervals show the engine's own motion there (outside
#: :data:`DISPLACED_NEAR_GAP`, where no tooth is displaced).
MOTION_NEAR_GAP = (-5, -4, -3, 3, 4, 5)


def _motion_beside_gap(r, anchors, gap: int) -> dict:
    """{place relative to the gap: the interval's deviation from whole pitches [pitch] that
    the shaft's own speed change explains}: a straight line in angle through the median
    deviation per pitch of the ordinary intervals at :data:`MOTION_NEAR_GAP`, integrated
    over each interval of :data:`DISPLACED_NEAR_GAP` (the gap ``gap`` pitches long)."""
    x, y = [], []
    for j in MOTION_NEAR_GAP:
        idx = anchors + j
        idx = idx[(idx >= 0) & (idx < r.size)]
        idx = idx[r[idx] < 2.0]
        if idx.size >= 2:
            x.append(j + 0.5 if j < 0 else gap + j - 0.5)  # interval centre [pitch from the gap's start]
            y.append(float(np.median(r[idx])) - 1.0)
    if len(x) < 4 or min(x) > 0 or max(x) < gap:
        return {}
    slope, icept = np.polyfit(x, y, 1)
    out = {}
    for j in DISPLACED_NEAR_GAP:
        centre, width = (j + 0.5, 1.0) if j < 0 else ((gap / 2, float(gap)) if j == 0 else (gap + j - 0.5, 1.0))
        out[j] = float((icept + slope * centre) * width)
    return out


def _learned_interval_deviations(wheel: Wheel) -> dict | None:
    """{place relative to the gap: the interval's deviation from whole pitches [pitch]} that
    the wheel's learned tooth offsets predict (:data:`DISPLACED_NEAR_GAP`), or None."""
    if wheel.tooth_offsets_deg is None:
        return None
    o = np.asarray(wheel.tooth_offsets_deg, float) / wheel.pitch_deg
    e = wheel.edges_per_rev  # present positions 0 … e−1; the gap runs from e−1 to 0
    pos = {j: (j - 1, j) if j > 0 else (e - 1 + j, e + j) for j in (-2, -1, 1, 2)}
    out = {j: float(o[b] - o[a]) for j, (a, b) in pos.items()}
    out[0] = float(o[0] - o[e - 1])
    return out


def _repair_gapped(t, wheel: Wheel, file, channel, quality, retime_displaced: bool = True):
    """Extra and lost edges of a wheel with a gap (:func:`repair_edges`): returns the edge
    times without the spurious ones and the pitches each interval spans."""
    from scipy.interpolate import CubicSpline  # loaded when needed (start-up)
    gap = wheel.missing + 1
    # the gap as this wheel shows it (its edges beside the gap may be displaced on the wheel)
    r0 = np.diff(t) / _running_median(np.diff(t))
    seen = r0[(r0 > 2.0) & (np.abs(r0 - gap) < 0.75)]
    before = 0.0 if wheel.tooth_offsets_deg is None else wheel.tooth_offsets_deg[wheel.edges_per_rev - 1] / wheel.pitch_deg
    tooth_in_gap = [j - before for j in range(1, wheel.missing + 1)]  # where its missing teeth would be
    t = _drop_spurious(t, (1, float(np.median(seen)) if seen.size >= 2 else gap), file, channel, quality,
                       tooth_in_gap=tooth_in_gap)
    dt = np.diff(t)
    r = dt / _running_median(dt)
    k = np.maximum(1.0, np.round(r))
    off = np.abs(r - k) >= 0.3 * np.sqrt(k)
    shifts: dict = {}
    off = _unless_displaced_teeth(r, off, k, wheel, quality, shifts if retime_displaced else None)
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise DataError(file, channel, f"interval after edge {i} is {r[i]:.2f} pitches: neither "
                                       "one tooth, the gap nor a whole number of lost teeth")
    if shifts:  # edges displaced on the wheel, read early or late: back to where their tooth is
        per_pitch = _running_median(dt)
        idx = np.fromiter(shifts, int)
        t = t.copy()
        t[idx] -= np.fromiter(shifts.values(), float) * per_pitch[np.minimum(idx, per_pitch.size - 1)]
    steps = k
    phase = gap_phase(steps, wheel, file, channel)
    n = wheel.positions_per_rev
    pos = np.concatenate([[0.0], np.cumsum(steps)]).astype(np.int64)
    absent = {(phase - j) % n for j in range(1, wheel.missing + 1)}  # the wheel's missing teeth
    at_absent = [j for j, q in enumerate(pos % n) if q in absent]
    if at_absent:
        raise DataError(file, channel, f"edge {at_absent[0]} falls on a missing tooth of the "
                                       f"{wheel.positions_per_rev}-{wheel.missing} wheel "
                                       f"({len(at_absent)} such edges): lost or extra edges, or "
                                       "another wheel than the metadata says")
    lost = np.zeros(steps.size, np.int64)
    for i in np.flatnonzero(steps > 1):
        inner = np.arange(pos[i] + 1, pos[i + 1]) % n
        lost[i] = sum(1 for q in inner if q not in absent)
    if lost.max(initial=0) > MAX_BRIDGED_PITCHES - 1:
        i = int(np.argmax(lost))
        raise DataError(file, channel, f"dropout of {int(lost[i])} consecutive edges after edge {i}: too "
                                       f"long to bridge (at most {MAX_BRIDGED_PITCHES - 1})")
    n_single, n_drop = int(np.sum(lost == 1)), int(np.sum(lost > 1))
    if n_single:
        quality.append({"flag": "missing_pulse", "count": n_single,
                        "detail": f"{n_single} missing edge(s) re-inserted at the expected pitch"})
    if n_drop:
        quality.append({"flag": "dropout", "count": n_drop,
                        "detail": f"{n_drop} dropout(s) of several teeth ({int(lost[lost > 1].sum())} "
                                  "edges) re-inserted at the expected pitch"})
    if n_single or n_drop:
        # a lost tooth of a 6 deg wheel would leave a second, unplanned gap in the speed: its
        # edge time is interpolated instead (cubic spline of time over tooth position)
        new = np.array([q for i in np.flatnonzero(lost) for q in range(pos[i] + 1, pos[i + 1])
                        if q % n not in absent], float)
        x = pos.astype(float)
        if wheel.tooth_offsets_deg is not None:  # a calibrated wheel: its teeth where they are
            offs = np.asarray(wheel.tooth_offsets_deg, float) / wheel.pitch_deg
            x = x + offs[(pos - phase) % n]
            t_new = CubicSpline(x, t)(new + offs[(new.astype(np.int64) - phase) % n])
        else:
            t_new = CubicSpline(x, t)(new)
        allpos = np.concatenate([pos.astype(float), new])
        order = np.argsort(allpos, kind="stable")
        t = np.concatenate([t, t_new])[order]
        steps = np.diff(allpos[order])
        if np.any(np.diff(t) <= 0):
            raise DataError(file, channel, "lost edges could not be re-inserted (time stamps not "
                                           "increasing)")
    return t, steps


def gap_phase(steps, wheel: Wheel, file: str = "bench", channel: str | None = None) -> int:
    """Tooth position of the first edge after the gap, from the pitches each interval spans
    (:func:`repair_edges`): the position most intervals of exactly ``missing + 1`` pitches
    end at.

    Parameters
    ----------
    steps : array_like of int, shape (K-1,)
        Pitches [-] spanned by each interval.
    wheel : Wheel
        The wheel (its ``positions_per_rev`` and ``missing``).
    file : str
        Named in error messages.
    channel : str, optional
        Named in error messages; default ``<wheel name>_edge_times``.

    Returns
    -------
    int
        Pitches [-] from edge 0 to the first edge after the gap, mod ``positions_per_rev``.

    Raises
    ------
    vsensor.errors.DataError
        No gap-sized interval, or the gap-sized intervals disagree (fewer than half of the
        revolutions show the gap at one position).
    """
    channel = channel or f"{wheel.name}_edge_times"
    steps = np.asarray(steps)
    n = wheel.positions_per_rev
    end = (np.cumsum(steps).astype(np.int64) % n)[steps == wheel.missing + 1]
    if end.size == 0:
        raise DataError(file, channel, f"no gap found (no interval spans {wheel.missing + 1} pitches)")
    vals, counts = np.unique(end, return_counts=True)
    best = int(np.argmax(counts))
    revs = max(1, int(np.sum(steps)) // n)
    if counts[best] < 0.5 * min(revs, end.size) or (counts.size > 1 and counts[best] <= np.sort(counts)[-2]):
        raise DataError(file, channel, f"the gap-sized intervals end at {vals.size} different tooth "
                                       "positions: no repeating gap (lost or extra edges)")
    return int(vals[best])


def speed_ramp_flag(t, ang) -> dict | None:
    """Quality flag ``speed_ramp`` when the mean speed of the first and the last tenth of
    the record differ by more than 3 % (a "stationary" point that is not).

    Parameters
    ----------
    t : ndarray, shape (K,)
        Edge times [s].
    ang : ndarray, shape (K,)
        Unwrapped crank angle [rad] of every edge.

    Returns
    -------
    dict or None
        The flag ``{"flag": "speed_ramp", "count", "detail"}``, or None for a steady record.
    """
    n = max(2, t.size // 10)
    w0 = (ang[n - 1] - ang[0]) / (t[n - 1] - t[0])
    w1 = (ang[-1] - ang[-n]) / (t[-1] - t[-n])
    w = (ang[-1] - ang[0]) / (t[-1] - t[0])
    d = (w1 - w0) / w
    if abs(d) > 0.03:
        return {"flag": "speed_ramp", "count": 1,
                "detail": f"speed changes {d * 100:+.1f} % over the record: not stationary; "
                          "cycle averages mix speeds"}
    return None


def speed_from_edges_repaired(edge_times, wheel: Wheel, first_edge_deg: float | None = None,
                              cam_pulse_times=None, cam_pulse_deg: float | None = None,
                              reference_deg: float = 0.0, file: str = "bench"):
    """:func:`speed_from_edges` after :func:`repair_edges`, Eq. (4.14) on the repaired edges.

    A ``speed_ramp`` quality flag is added when the record's speed drifts by more than 3 %.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Recorded edge times [s].
    wheel : Wheel
        The wheel the edges come from.
    first_edge_deg : float, optional
        Crank angle [deg] of the first edge (a wheel without a gap).
    cam_pulse_times : array_like, optional
        Camshaft pulse times [s].
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse.
    reference_deg : float
        The recording's nominal start angle [deg].
    file : str
        Named in error messages.

    Returns
    -------
    t : ndarray, shape (M,)
        Repaired edge times [s].
    edge_theta : ndarray, shape (M,)
        Unwrapped crank angle [rad] of every edge.
    t_mid : ndarray, shape (M-1,)
        Midpoint time [s] of every interval.
    theta_mid : ndarray, shape (M-1,)
        Midpoint angle [rad] of every interval.
    omega : ndarray, shape (M-1,)
        Speed [rad/s] of every interval.
    quality : list of dict
        Quality flags ``{"flag", "detail", "count"}`` of what was repaired.

    References
    ----------
    Gustafsson (2015), §4.3, Eq. (4.14).
    """
    t, steps, quality = repair_edges(edge_times, wheel, file=file)
    ang = edge_angles_from_times(t, wheel, first_edge_deg, cam_pulse_times, cam_pulse_deg,
                                 reference_deg, file=file, steps=steps)
    ramp = speed_ramp_flag(t, ang)
    if ramp:
        quality.append(ramp)
    dt = np.diff(t)
    omega = np.diff(ang) / dt
    return t, ang, 0.5 * (t[1:] + t[:-1]), 0.5 * (ang[1:] + ang[:-1]), omega, quality


def speed_from_edges(edge_times, wheel: Wheel, first_edge_deg: float | None = None,
                     cam_pulse_times=None, cam_pulse_deg: float | None = None,
                     reference_deg: float = 0.0, file: str = "bench"):
    """Instantaneous speed from tooth times, Eq. (4.14) generalised to the actual pitch.

    θ̇_i = Δθ_i / T_i with T_i = t_{i+1} − t_i and Δθ_i the angle between the two edges
    (2π/720 for the optical disk, as Eq. 4.14; 18° across the inductive wheel's gap, so the
    gap is bridged by the average speed over the gap). The value is assigned to the
    interval's midpoint in time and angle.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s], strictly increasing (no repair; see
        :func:`speed_from_edges_repaired`).
    wheel : Wheel
        The wheel the edges come from.
    first_edge_deg : float, optional
        Crank angle [deg] of the first edge (a wheel without a gap).
    cam_pulse_times : array_like, optional
        Camshaft pulse times [s].
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse.
    reference_deg : float
        The recording's nominal start angle [deg].
    file : str
        Named in error messages.

    Returns
    -------
    edge_theta : ndarray, shape (K,)
        Unwrapped crank angle [rad] of every edge (:func:`edge_angles_from_times`).
    t_mid : ndarray, shape (K-1,)
        Midpoint time [s] of every interval.
    theta_mid : ndarray, shape (K-1,)
        Midpoint angle [rad] of every interval.
    omega : ndarray, shape (K-1,)
        Speed θ̇_i [rad/s] of every interval.

    References
    ----------
    Gustafsson (2015), §4.3, Eq. (4.14).
    """
    t = np.asarray(edge_times, dtype=float)
    ang = edge_angles_from_times(t, wheel, first_edge_deg, cam_pulse_times, cam_pulse_deg,
                                 reference_deg, file=file)
    dt = np.diff(t)
    omega = np.diff(ang) / dt  # Eq. (4.14)
    return ang, 0.5 * (t[1:] + t[:-1]), 0.5 * (ang[1:] + ang[:-1]), omega


def firing_revolution_from_speed(edge_times, angle, tdc_deg, half_width_deg: float = 90.0,
                                 min_ratio: float = 1.3, file: str = "bench",
                                 channel: str = "inductive_edge_times") -> float:
    """Shift [deg] (0 or 360) that puts the firing TDCs where the engine itself shows them:
    the compression dip in speed (without a cam pulse or a known first-edge angle).

    The dip at a candidate TDC φ is D(φ) = ½(ω(φ−w) + ω(φ+w)) − ω(φ), w = ``half_width_deg``,
    averaged over the cycles and over the cylinders' firing TDCs ``tdc_deg`` [deg].
    Compression slows the engine into each firing TDC; at the gas-exchange TDCs 360° away
    only the mass torques act, which repeat every revolution. An engine whose firing TDCs
    come in pairs 360° apart (every even-firing four-stroke with an even number of
    cylinders) looks the same in both revolutions: that raises :class:`DataError`, as does a
    record whose two revolutions differ by less than ``min_ratio``.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s].
    angle : array_like, shape (K,)
        Unwrapped angle [rad] of every edge, known mod 360° (gap-synchronised).
    tdc_deg : sequence of float
        Firing TDC [deg] of every cylinder (the spec's ``tdc_deg``).
    half_width_deg : float
        Half width w [deg] of the dip measure.
    min_ratio : float
        Least ratio [-] of the two revolutions' dips that decides.
    file, channel : str
        Named in error messages.

    Returns
    -------
    float
        0.0 or 360.0 [deg], to add to ``angle``.

    Raises
    ------
    vsensor.errors.DataError
        The firing order makes the revolutions indistinguishable, the record is shorter
        than a cycle, or the dips are too alike.
    """
    require_speed_phase_observable(tdc_deg, file=file, channel=channel)
    tdc = np.mod(np.asarray(tdc_deg, float), 720.0)
    t = np.asarray(edge_times, float)
    th = np.asarray(angle, float)
    om = np.diff(th) / np.diff(t)
    thm = np.degrees(0.5 * (th[1:] + th[:-1]))
    scores = []
    for extra in (0.0, 360.0):
        vals = []
        for c0 in tdc + extra:
            k0 = math.ceil((thm[0] + half_width_deg - c0) / 720.0)
            k1 = math.floor((thm[-1] - half_width_deg - c0) / 720.0)
            if k1 < k0:
                continue
            c = c0 + 720.0 * np.arange(k0, k1 + 1)
            d = 0.5 * (np.interp(c - half_width_deg, thm, om) + np.interp(c + half_width_deg, thm, om)) \
                - np.interp(c, thm, om)
            vals.append(np.mean(d))
        if not vals:
            raise DataError(file, channel, "record too short to tell the firing revolution from the "
                            "speed (needs a whole cycle)")
        scores.append(float(np.mean(vals)))
    lo, hi = sorted(scores)
    if not (hi > 0 and (lo <= 0 or hi / lo >= min_ratio)):
        raise DataError(file, channel, f"cannot tell the firing revolution from the speed (dips "
                        f"{scores[0]:.3g} and {scores[1]:.3g} rad/s too alike); " + PHASE_ALTERNATIVES)
    return 0.0 if scores[0] > scores[1] else 360.0


# ----------------------------------------------------------------------------- phase from speed
#: What fixes the 720° phase when the speed cannot (named in the errors below).
PHASE_ALTERNATIVES = ("give cam pulses (a cam channel with meta.sensors.cam.pulse_deg; vsensor import "
                      "--cam-col/--cam-pulse-deg), a measured cylinder pressure (vsensor import "
                      "--phase-from pressure), or sensors.inductive.first_edge_deg")


def speed_phase_pairs(tdc_deg, tol_deg: float = 1e-6) -> list[tuple[int, int]]:
    """Cylinder pairs whose firing TDCs lie 360° apart.

    When *every* cylinder has such a partner (every even-firing four-stroke with an even
    number of cylinders, e.g. the inline four 1-3-4-2: cylinders 1 & 4 and 2 & 3), the gas
    and mass torques of the whole engine repeat every revolution, so the crank speed is
    360°-periodic and cannot tell which revolution holds cylinder 1's firing TDC
    (:func:`speed_phase_observable`).

    Parameters
    ----------
    tdc_deg : sequence of float
        Firing TDC [deg] of every cylinder, cylinder 1 first (the spec's ``tdc_deg``).
    tol_deg : float
        Tolerance [deg] on the 360° spacing.

    Returns
    -------
    list of (int, int)
        The pairs of cylinder numbers (1-based), lower first.
    """
    tdc = np.mod(np.asarray(tdc_deg, float), 720.0)
    pairs = []
    for i in range(tdc.size):
        for j in range(i + 1, tdc.size):
            d = abs(np.mod(tdc[j] - tdc[i], 720.0) - 360.0)
            if d <= tol_deg:
                pairs.append((i + 1, j + 1))
    return pairs


def speed_phase_observable(tdc_deg, tol_deg: float = 1e-6) -> bool:
    """Whether the firing revolution can be told from the crank speed alone [bool].

    False when the set of firing TDCs ``tdc_deg`` [deg] maps onto itself under a 360° shift
    (every cylinder pairs with one 360° away, :func:`speed_phase_pairs`): then the two
    revolutions of a cycle carry the same compression and expansion strokes of identical
    cylinders, and only cylinder-to-cylinder differences (of unknown sign) or the
    720°-periodic valve train tell them apart — too weak and of unknown sign to decide on.
    True for one cylinder and for odd cylinder counts (e.g. 1, 3, 5 cylinders).

    Parameters
    ----------
    tdc_deg : sequence of float
        Firing TDC [deg] of every cylinder (the spec's ``tdc_deg``).
    tol_deg : float
        Tolerance [deg] on the 360° shift.

    Returns
    -------
    bool
        Whether the speed tells the firing revolution.
    """
    tdc = np.sort(np.mod(np.asarray(tdc_deg, float), 720.0))
    if tdc.size < 2:
        return True
    shifted = np.sort(np.mod(tdc + 360.0, 720.0))
    d = np.abs(np.mod(tdc - shifted + 360.0, 720.0) - 360.0)
    return not bool(np.all(d <= tol_deg))


def require_speed_phase_observable(tdc_deg, file: str = "bench", channel: str = "inductive_edge_times") -> None:
    """Raise :class:`~vsensor.errors.DataError` when the firing revolution cannot come from
    the speed (:func:`speed_phase_observable`); return None otherwise.

    Parameters
    ----------
    tdc_deg : sequence of float
        Firing TDC [deg] of every cylinder (the spec's ``tdc_deg``).
    file, channel : str
        Named in the error, with the TDC pairs 360° apart and what else fixes the phase
        (:data:`PHASE_ALTERNATIVES`).

    Raises
    ------
    vsensor.errors.DataError
        Every cylinder's firing TDC pairs with another's 360° away.
    """
    if speed_phase_observable(tdc_deg):
        return
    pairs = speed_phase_pairs(tdc_deg)
    shown = ", ".join(f"{a} & {b}" for a, b in pairs)
    raise DataError(file, channel, "cannot tell the firing revolution from the speed: cylinders "
                    f"{shown} reach firing TDC 360 deg apart (TDCs {[float(x) for x in tdc_deg]} deg), "
                    "so the crank speed repeats every revolution; " + PHASE_ALTERNATIVES)
