"""An angle encoder's recording made from a test-cell working point: one time stamp at every
step of crank angle (1°, 0.5°, 0.1° …) with the cylinder pressure, the intake-manifold
pressure and the brake torque sampled at the same steps — the time-per-degree file an
indicating system or an engine test bench exports (beyond the thesis, which used the
bench's own channels).

The time of each step is the bench's 0.5° optical disk's edge times interpolated at the
step's crank angle (a cubic spline of time over angle: the disk is the test cell's true
shaft angle sampled without a gap); the pressures are the bench's channels (the
transducer's trace with its offset, not pegged) at those angles. The angle column states
the engine's TDC convention: ``angle = crank angle + tdc_deg`` (crank angle 0 = cylinder 1's
firing TDC), wrapped at ``wrap_deg`` (720: a cycle counter, 360: a revolution counter reset
at the index, None: continuous).

Units: s, Pa (written in bar), N m; degrees only in ``..._deg`` names.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from vsensor.errors import DataError, VsensorError
from vsensor.io.atomic import atomic_write_text
from vsensor.signals.channels import complete_channels
from vsensor.signals.wheel import OPTICAL, edge_angles_from_times

__all__ = ["encoder_columns", "write_encoder_recording"]


def encoder_columns(bench, step_deg: float = 1.0, cylinder: int = 1, tdc_deg: float = 0.0,
                    wrap_deg: float | None = 720.0, index: bool = False) -> dict:
    """The columns of an angle encoder's recording of a bench file.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        A test-cell bench (its optical disk, a pressure of ``cylinder``, the intake pressure
        and the brake torque).
    step_deg : float
        The encoder's step [deg]; it must divide 360 and be at least the disk's 0.5° / 5.
    cylinder : int
        The cylinder whose pressure is written (one the bench records).
    tdc_deg : float
        The file's TDC convention: the angle column's value [deg] at cylinder 1's firing TDC.
    wrap_deg : float or None
        The angle column wraps at 720 or 360 [deg]; None: continuous.
    index : bool
        Also an ``index`` column: 1 at the step where the angle passes a whole revolution of
        the column's count (the index pulse), else 0.

    Returns
    -------
    dict[str, ndarray]
        ``angle`` [deg], ``time`` [s], ``p_cyl{cylinder}`` [Pa], ``p_int`` [Pa], ``torque``
        [N m] (the cycle's brake torque at each step) and, with ``index``, ``index`` [-].

    Raises
    ------
    VsensorError
        A step that does not divide 360°, a wrap other than 360 or 720.
    DataError
        The bench has no optical disk or no pressure of ``cylinder``.
    """
    n_pos = 360.0 / float(step_deg)
    if not (step_deg > 0 and abs(n_pos - round(n_pos)) < 1e-9 and step_deg >= 0.1):
        raise VsensorError(f"step_deg {step_deg!r}: give a step of at least 0.1 deg that divides 360 deg")
    if wrap_deg not in (None, 360.0, 720.0, 360, 720):
        raise VsensorError(f"wrap_deg {wrap_deg!r}: 360, 720 or None")
    file = bench.path or "bench"
    if len(bench.optical_edge_times) < 3:
        raise DataError(file, "optical_edge_times", "no optical disk: the encoder's time stamps come from it")
    if int(cylinder) not in {int(c) for c in bench.pressure}:
        raise DataError(file, f"pressure[{cylinder}]", f"not recorded (cylinders {sorted(bench.pressure)})")
    bench = complete_channels(bench)
    a = np.asarray(bench.pressure_angle_deg, float)
    t_opt = np.asarray(bench.optical_edge_times, float)
    th = np.degrees(edge_angles_from_times(t_opt, OPTICAL, first_edge_deg=bench.optical_first_edge_deg,
                                           reference_deg=float(a[0]), file=file))
    lo, hi = max(th[0], a[0]), min(th[-1], a[-1])
    k0, k1 = math.ceil(lo / step_deg), math.floor(hi / step_deg)
    ang = step_deg * np.arange(k0, k1 + 1)
    time = CubicSpline(th, t_opt)(ang)
    p = next(np.asarray(v, float) for c, v in bench.pressure.items() if int(c) == int(cylinder))
    cyc = np.clip(np.floor((ang - a[0]) / 720.0).astype(int), 0, len(bench.brake_torque) - 1)
    col = ang + float(tdc_deg)
    if wrap_deg is not None:
        col = np.mod(col, float(wrap_deg))
    out = {"angle": np.round(col, 9), "time": time, f"p_cyl{int(cylinder)}": np.interp(ang, a, p),
           "p_int": np.interp(ang, a, np.asarray(bench.intake_pressure, float)),
           "torque": np.asarray(bench.brake_torque, float)[cyc]}
    if index:
        rev = np.floor((ang + float(tdc_deg)) / 360.0 + 1e-9)
        out["index"] = np.concatenate([[0.0], (np.diff(rev) > 0).astype(float)])
    return out


def write_encoder_recording(bench, path, step_deg: float = 1.0, cylinder: int = 1, tdc_deg: float = 0.0,
                            wrap_deg: float | None = 720.0, index: bool = False,
                            overwrite: bool = False) -> Path:
    """Write an angle encoder's time-per-degree CSV of a bench file (:func:`encoder_columns`).

    The header names each column with its unit: ``angle [deg], time [s], p_cyl1 [bar],
    p_int [bar], torque [N m]`` (and ``index [-]``), one row per encoder step.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        A test-cell bench.
    path : str or Path
        The CSV to write (atomically; an existing file only with ``overwrite``).
    step_deg : float
        The encoder's step [deg].
    cylinder : int
        The cylinder whose pressure is written.
    tdc_deg : float
        The angle column's value [deg] at cylinder 1's firing TDC.
    wrap_deg : float or None
        The angle column wraps at 720 or 360 [deg]; None: continuous.
    index : bool
        Also an index pulse column.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    Path
        The file written.
    """
    cols = encoder_columns(bench, step_deg, cylinder, tdc_deg, wrap_deg, index)
    p = Path(path)
    if p.exists() and not overwrite:
        raise FileExistsError(f"{p} already exists; refusing to overwrite (overwrite=True)")
    pc = f"p_cyl{int(cylinder)}"
    names = ["angle [deg]", "time [s]", f"{pc} [bar]", "p_int [bar]", "torque [N m]"] + (["index [-]"] if index else [])
    data = [cols["angle"], cols["time"], cols[pc] / 1e5, cols["p_int"] / 1e5, cols["torque"]]
    fmts = ["%.6f", "%.9f", "%.6f", "%.6f", "%.4f"]
    if index:
        data.append(cols["index"])
        fmts.append("%d")
    rows = np.column_stack(data)
    body = "\n".join(", ".join(f % v for f, v in zip(fmts, r)) for r in rows)
    atomic_write_text(p, ", ".join(names) + "\n" + body + "\n", overwrite=overwrite)
    return p
