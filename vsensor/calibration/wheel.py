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
    "calibrate_wheel",
    "calibrate_inductive",
]


# ----------------------------------------------------------------------------- calibration
def calibrate_wheel(edge_times, wheel: Wheel, reference_times, reference_angles,
                    cam_pulse_times=None, cam_pulse_deg: float | None = None,
                    first_edge_deg: float | None = None, reference_deg: float = 0.0) -> Wheel:
    """Learn a wheel's tooth-angle deviations against a reference angle measurement
    (beyond the thesis; an end-of-line "teach-in" of the production wheel on the bench).

    The reference angle at each edge's time (cubic spline) minus the edge's nominal angle,
    averaged per tooth position over all revolutions, is the tooth's deviation; the mean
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

    Returns
    -------
    vsensor.signals.wheel.Wheel
        ``wheel`` with ``tooth_offsets_deg`` [deg] set (one per tooth position; positions
        never seen, such as the missing teeth, get 0).
    """
    t = np.asarray(edge_times, dtype=float)
    nominal = nominal_edge_angles(t, wheel.with_offsets(None), first_edge_deg, cam_pulse_times,
                                  cam_pulse_deg, reference_deg, "calibration", None)
    ref = CubicSpline(np.asarray(reference_times, float), np.asarray(reference_angles, float))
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
