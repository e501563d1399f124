"""Tooth-pitch calibration of a crank-angle sensor wheel (beyond the thesis).

A production wheel's teeth are not exactly where its nominal pitch puts them: a tooth
that sits off its nominal angle makes the speed of Eq. (4.14) on its two intervals wrong by
the relative pitch error (0.05° on a 6° pitch is almost 1 %), repeating every revolution.
On the bench a finer encoder
on the same shaft (the 0.5° optical disk, thesis §2.1.3) measures the angle of every
edge, and the deviation of each tooth position, averaged over the revolutions, is learned
once ("teach-in"). :func:`calibrate_wheel` does this for any wheel against any reference
angle record; :func:`calibrate_inductive` for a bench's inductive wheel against its
optical disk. The result is a :class:`vsensor.signals.wheel.Wheel` with
``tooth_offsets_deg`` set, which the signal chain
(:func:`vsensor.signals.wheel.edge_angles_from_times`) then applies.

The reference encoder has edge errors of its own (an optical disk's marks sit a few
thousandths of a degree off, and the same marks fall beside the same teeth at every
working point, so averaging over revolutions or recordings does not remove them). Read
through an interpolating spline they would be copied onto the taught wheel, where 0.005°
on a 6° pitch is a 0.1 % speed error at exactly the integer crank orders the cylinders'
combustion excites. The reference's edge times are therefore smoothed over a short angle
window first (:func:`smooth_reference_times`): its edge errors are independent from edge to
edge and average out, while the engine's motion, smooth over a few degrees, passes.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from vsensor.signals.wheel import (
    OPTICAL,
    Wheel,
    edge_angles_from_times,
    nominal_edge_angles,
    wheel_from_meta,
)

__all__ = [
    "REFERENCE_SMOOTHING_DEG",
    "smooth_reference_times",
    "calibrate_wheel",
    "calibrate_inductive",
]


# ----------------------------------------------------------------------------- calibration
#: Angle window [deg] over which a reference encoder's edge times are smoothed before the
#: teach-in (:func:`smooth_reference_times`): long enough to average a few dozen optical
#: marks, short against the period of the highest engine order the estimators use (order 12,
#: 30°).
REFERENCE_SMOOTHING_DEG = 12.0


def smooth_reference_times(reference_times, reference_angles, window_deg: float = REFERENCE_SMOOTHING_DEG):
    """A reference encoder's edge times with its own edge errors averaged out.

    Each edge time is replaced by a local cubic in angle fitted over ``window_deg`` of edges
    around it (a Savitzky–Golay filter over the edges, which are equally spaced in nominal
    angle). An edge that sits ε off its nominal angle is read ε/ω late or early; over a
    window of n edges these independent errors shrink by about √n, while the shaft's motion,
    a smooth function of angle over a few degrees, is kept (the filter is exact for a cubic).

    Parameters
    ----------
    reference_times : array_like, shape (R,)
        Edge times [s] of the reference encoder.
    reference_angles : array_like, shape (R,)
        Their unwrapped nominal crank angles [rad], equally spaced.
    window_deg : float
        Smoothing window [deg]; 0 (or a window of fewer than five edges) leaves the times as
        they are.

    Returns
    -------
    ndarray, shape (R,)
        Smoothed edge times [s].
    """
    t = np.asarray(reference_times, float)
    a = np.asarray(reference_angles, float)
    if t.size < 8:
        return t
    pitch = float(np.degrees(np.median(np.diff(a))))
    n = int(round(window_deg / pitch)) if pitch > 0 else 0
    n += 1 - n % 2  # odd
    n = min(n, t.size - (1 - t.size % 2))
    if n < 5:
        return t
    from scipy.signal import savgol_filter  # only the teach-in needs it

    return savgol_filter(t, n, 3, mode="interp")


def calibrate_wheel(edge_times, wheel: Wheel, reference_times, reference_angles,
                    cam_pulse_times=None, cam_pulse_deg: float | None = None,
                    first_edge_deg: float | None = None, reference_deg: float = 0.0,
                    smoothing_deg: float = REFERENCE_SMOOTHING_DEG) -> Wheel:
    """Learn a wheel's tooth-angle deviations against a reference angle measurement
    (beyond the thesis; an end-of-line "teach-in" of the production wheel on the bench).

    The reference angle at each edge's time (cubic spline through the reference's edges,
    their own edge errors first smoothed out over ``smoothing_deg``,
    :func:`smooth_reference_times`) minus the edge's nominal angle, averaged per tooth
    position over all revolutions, is the tooth's deviation; the mean
    deviation is removed (it is a synchronisation offset, not a pitch error). Only edges
    inside the reference record are used.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s] of the wheel to calibrate.
    wheel : vsensor.signals.wheel.Wheel
        The wheel to calibrate (any learned offsets it has are ignored).
    reference_times : array_like, shape (R,)
        Edge times [s] of a finer encoder on the same shaft (the optical disk).
    reference_angles : array_like, shape (R,)
        Unwrapped crank angle [rad] of those edges
        (:func:`vsensor.signals.wheel.edge_angles_from_times`).
    cam_pulse_times : array_like, optional
        Camshaft pulse times [s] (the 720° phase of ``edge_times``).
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse; needed with ``cam_pulse_times``.
    first_edge_deg : float, optional
        Crank angle [deg] of the first edge (a wheel without a gap).
    reference_deg : float
        The recording's nominal start angle [deg], the same as for the reference angles.
    smoothing_deg : float
        Window [deg] over which the reference's edge times are smoothed
        (:data:`REFERENCE_SMOOTHING_DEG`; 0: the reference's edges taken as exact).

    Returns
    -------
    vsensor.signals.wheel.Wheel
        ``wheel`` with ``tooth_offsets_deg`` [deg] set (one per tooth position; positions
        never seen, such as the missing teeth, get 0).
    """
    t = np.asarray(edge_times, dtype=float)
    nominal = nominal_edge_angles(t, wheel.with_offsets(None), first_edge_deg, cam_pulse_times,
                                  cam_pulse_deg, reference_deg, "calibration", None)
    ref_t = smooth_reference_times(reference_times, reference_angles, smoothing_deg)
    ref = CubicSpline(ref_t, np.asarray(reference_angles, float))
    inside = (t > reference_times[0]) & (t < reference_times[-1])
    dev = np.degrees(ref(t[inside]) - nominal[inside])
    slots = wheel.slots(nominal[inside])
    n = np.bincount(slots, minlength=wheel.positions_per_rev)
    s = np.bincount(slots, weights=dev, minlength=wheel.positions_per_rev)
    offs = np.where(n > 0, s / np.maximum(n, 1), 0.0)
    offs[n > 0] -= offs[n > 0].mean()
    return wheel.with_offsets(offs)


def calibrate_inductive(bench) -> Wheel:
    """The bench's inductive wheel calibrated against its optical disk (:func:`calibrate_wheel`).

    The optical disk's edge angles (its recorded first-edge angle) are the reference; the
    inductive edges are phased by the bench's cam pulses.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        A recording with both the optical and the inductive edge times, cam pulses and
        ``meta.sensors.cam.pulse_deg``.

    Returns
    -------
    vsensor.signals.wheel.Wheel
        The inductive wheel (gap position from the metadata) with its learned
        ``tooth_offsets_deg`` [deg].
    """
    w = wheel_from_meta("inductive", bench.meta)
    ref = float(bench.pressure_angle_deg[0]) if len(bench.pressure_angle_deg) else 0.0
    ref_ang = edge_angles_from_times(bench.optical_edge_times, OPTICAL,
                                     first_edge_deg=bench.optical_first_edge_deg, reference_deg=ref)
    return calibrate_wheel(bench.inductive_edge_times, w, bench.optical_edge_times, ref_ang,
                           cam_pulse_times=bench.cam_pulse_times,
                           cam_pulse_deg=float(bench.meta["sensors"]["cam"]["pulse_deg"]),
                           reference_deg=ref)
