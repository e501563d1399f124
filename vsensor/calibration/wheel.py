"""vsensor.calibration.wheel."""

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

    ``edge_times`` [s] of the wheel to calibrate; ``reference_times`` [s] and
    ``reference_angles`` [rad] of a finer encoder on the same shaft (the optical disk's edges
    and :func:`vsensor.signals.wheel.edge_angles_from_times` angles). The reference angle at each edge's time
    (cubic spline) minus the edge's nominal angle, averaged per tooth position over all
    revolutions, is the tooth's deviation; the mean deviation is removed (it is a
    synchronisation offset, not a pitch error). Returns the wheel with
    ``tooth_offsets_deg`` set; missing positions get 0.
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
    """The bench's inductive wheel calibrated against its optical disk (:func:`calibrate_wheel`)."""
    w = wheel_from_meta("inductive", bench.meta)
    ref = float(bench.pressure_angle_deg[0]) if len(bench.pressure_angle_deg) else 0.0
    ref_ang = edge_angles_from_times(bench.optical_edge_times, OPTICAL,
                                     first_edge_deg=bench.optical_first_edge_deg, reference_deg=ref)
    return calibrate_wheel(bench.inductive_edge_times, w, bench.optical_edge_times, ref_ang,
                           cam_pulse_times=bench.cam_pulse_times,
                           cam_pulse_deg=float(bench.meta["sensors"]["cam"]["pulse_deg"]),
                           reference_deg=ref)
