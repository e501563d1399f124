"""Cycle and angle conventions used everywhere in vsensor: one definition of each.

* Crank angle 0° = cylinder 1 at firing TDC; an engine cycle is :data:`CYCLE_DEG` = 720°
  (four-stroke). SI inside (rad, rad/s); degrees and RPM only at the edges, in arguments
  named ``..._deg`` and ``rpm``.
* A cylinder's **own angle** (:func:`own_angle_deg`) is 0 at its firing TDC and runs
  −360…360°: −360…−180° intake, −180…0° compression, 0…180° expansion, 180…360° exhaust.
* **One cycle average** (:func:`cycle_average` for a channel on a crank-angle axis [deg],
  built on :func:`per_cycle` for a signal on the unwrapped crank angle [rad]): the record's
  first and last cycles are dropped (filter and spline edge effects) and the complete
  cycles in between are averaged on a uniform 0–720° grid.
* **Named windows** (own angles [deg] unless stated): :data:`HIGH_PRESSURE_DEG` (compression
  and expansion, where a cylinder's gas torque carries pressure information),
  :data:`PEAK_WINDOW_DEG` (combustion-peak search), :data:`PEGGING_WINDOW_DEG`
  (transducer pegging around intake BDC), :data:`GAS_EXCHANGE_DEG` (exhaust and intake
  strokes, ``|own angle|`` in this range), :data:`COMBUSTION_WINDOW_DEG` (thesis §2.5) and
  :data:`PRESSURE_WINDOWS` (the thesis's error windows, engine angle for TDC at 360°).
* Unit conversions: :func:`rpm_to_rad_s`, :func:`rad_s_to_rpm`, :func:`wrap_deg`.
"""

from __future__ import annotations

import math

import numpy as np

from vsensor.errors import VsensorError
from vsensor.spec import EngineSpec

__all__ = [
    "CYCLE_DEG",
    "CYCLE_RAD",
    "TWO_PI",
    "HIGH_PRESSURE_DEG",
    "PEAK_WINDOW_DEG",
    "PEGGING_WINDOW_DEG",
    "GAS_EXCHANGE_DEG",
    "COMBUSTION_WINDOW_DEG",
    "PRESSURE_WINDOWS",
    "wrap_deg",
    "own_angle_deg",
    "reference_angle_deg",
    "rpm_to_rad_s",
    "rad_s_to_rpm",
    "per_cycle",
    "complete_cycles",
    "CyclePlan",
    "cycle_plan",
    "average_plan",
    "cycle_average",
    "cycle_mask",
    "shifted_window_mask",
    "combustion_windows",
    "overlapping_windows",
]

#: Length of an engine cycle [deg] (four-stroke).
CYCLE_DEG = 720.0
#: One revolution [rad].
TWO_PI = 2.0 * math.pi
#: Length of an engine cycle [rad].
CYCLE_RAD = 4.0 * math.pi

#: Own angles [deg] of the compression and expansion strokes: where the cylinder's gas
#: torque carries information about its pressure (the separation's ``valid`` range).
HIGH_PRESSURE_DEG = (-180.0, 180.0)
#: Where a combustion peak is searched, own angle relative to firing TDC [deg] (assumed:
#: keeps the gas-exchange oscillations of an estimate out of the peak search).
PEAK_WINDOW_DEG = (-60.0, 90.0)
#: Pegging window, own angle [deg]: around intake BDC with the inlet valve still open, where
#: the cylinder pressure equals the intake-manifold pressure (assumed procedure).
PEGGING_WINDOW_DEG = (-200.0, -160.0)
#: Exhaust and intake strokes away from the dead centres: ``|own angle|`` in this range [deg]
#: (the pressure is the manifold pressure; used to debias a separated torque).
GAS_EXCHANGE_DEG = (200.0, 340.0)
#: Combustion window, own angle [deg]: "starts at ~5° before TDC and finishes at ~40° after
#: TDC" (thesis §2.5).
COMBUSTION_WINDOW_DEG = (-5.0, 40.0)
#: The thesis's evaluation windows for cylinder 6 (TDC at 360°), engine angle [deg]:
#: compression 300–355°, expansion 370–490° (§5.4.1, fig-5-6). For another cylinder they
#: shift by its TDC − 360° (:func:`shifted_window_mask`).
PRESSURE_WINDOWS = {"compression": (300.0, 355.0), "expansion": (370.0, 490.0)}


def wrap_deg(theta_deg, period: float = 720.0) -> np.ndarray:
    """Crank angle [deg] wrapped to [0, period)."""
    return np.mod(np.asarray(theta_deg, dtype=float), period)


def rpm_to_rad_s(rpm):
    """Engine speed RPM → rad/s."""
    return np.asarray(rpm, dtype=float) * (2.0 * math.pi / 60.0)


def rad_s_to_rpm(omega):
    """Angular speed rad/s → RPM."""
    return np.asarray(omega, dtype=float) * (60.0 / (2.0 * math.pi))


# ----------------------------------------------------------------------------- per cycle
def per_cycle(theta, values, step_deg: float = 0.5, skip_start: int = 1, skip_end: int = 1):
    """Values on a fixed crank-angle grid for every complete engine cycle.

    ``theta`` unwrapped crank angle [rad], increasing; ``values`` shape (N,) or (M, N).
    Cycle k spans [720k, 720(k+1)) deg. The record's first ``skip_start`` and last
    ``skip_end`` cycles (counting partial ones: a bench record spans cycles 0 … n−1 and its
    resampled grid starts 0.25° in) are dropped for the filtfilt/spline edge effects, and
    of the rest only complete cycles are kept (cycles 1 … n−2 of an n-cycle bench record).
    Returns ``(grid_deg, cycles, out)``: grid 0 … 720−step [deg], the kept cycle indices k,
    and the values, shape (n_cycles, G) (or (M, n_cycles, G)).
    """
    return _per_cycle_deg(np.degrees(np.asarray(theta, dtype=float)), values, step_deg, skip_start, skip_end)


def complete_cycles(theta_deg, skip_start: int = 1, skip_end: int = 1) -> np.ndarray:
    """The complete engine cycles of a record that :func:`per_cycle` keeps.

    Cycle k spans [720k, 720(k+1)) deg; the record's first ``skip_start`` and last
    ``skip_end`` cycles (partial ones counted) are dropped, and of the rest only those the
    record covers whole are kept.

    Parameters
    ----------
    theta_deg : array_like, shape (N,)
        Unwrapped crank angle [deg], increasing.
    skip_start, skip_end : int
        Cycles [-] dropped at the record's start and end.

    Returns
    -------
    ndarray of int
        The kept cycles' indices k (consecutive, possibly none).
    """
    th = np.asarray(theta_deg, dtype=float)
    first, last = float(th[0]), float(th[-1])
    k0 = math.floor(first / 720.0 + 1e-9)  # the record's first (often partial) cycle
    k1 = math.ceil(last / 720.0 - 1e-9)  # one past the record's last cycle
    cycles = np.arange(k0 + skip_start, k1 - skip_end)
    return cycles[(cycles * 720.0 >= first - 1e-9) & ((cycles + 1) * 720.0 <= last + 1e-9)]


#: Cycles [-] of grid angles :func:`_on_samples` compares at a time (its temporaries stay in
#: the core's cache).
_BLOCK_CYCLES = 8


def _on_samples(th, cycles, grid):
    """``(start, stride)`` if every angle of ``cycles`` x ``grid`` [deg] is a sample of the
    increasing ``th`` [deg] (within 1e-8 of its step): the cycles are then read as strided
    slices, which is what :func:`numpy.interp` gives there, without the search. Else None.
    The angles are compared :data:`_BLOCK_CYCLES` cycles at a time."""
    n = th.size
    if n < 2 or grid.size < 1:
        return None
    s = (th[-1] - th[0]) / (n - 1)
    step = grid[1] - grid[0] if grid.size > 1 else 720.0
    if not s > 0:
        return None
    r = int(round(step / s))
    per = int(round(720.0 / s))
    i0 = int(round((cycles[0] * 720.0 - th[0]) / s))
    m = cycles.size * grid.size
    if r < 1 or per != r * grid.size or abs(per * s - 720.0) > 1e-8 * s or i0 < 0 \
            or i0 + r * (m - 1) > n - 1 or np.any(np.diff(cycles) != 1):
        return None
    on = th[i0: i0 + r * (m - 1) + 1: r].reshape(cycles.size, grid.size)
    tol = 1e-8 * s
    for b in range(0, cycles.size, _BLOCK_CYCLES):
        d = on[b:b + _BLOCK_CYCLES] - grid
        d -= (cycles[b:b + _BLOCK_CYCLES] * 720.0)[:, None]
        if d.max() > tol or d.min() < -tol:
            return None
    return i0, r


class CyclePlan:
    """Where a record's complete cycles lie on a 0–720° grid: made once for an angle axis
    (:func:`cycle_plan`), applied to every channel sampled on it.

    Attributes
    ----------
    grid_deg : ndarray, shape (G,)
        The 0–720° grid [deg].
    cycles : ndarray of int, shape (n_cycles,)
        The kept cycles' indices k (:func:`complete_cycles`).
    on_samples : tuple of int or None
        ``(start, stride)`` [-] where every grid angle of every kept cycle is a sample of the
        axis (the cycles are then strided slices of a channel), else None (interpolated).
    angles_deg : ndarray or None
        The continuous angles [deg] interpolated at, shape (n_cycles · G,), where
        ``on_samples`` is None.
    theta_deg : ndarray, shape (N,)
        The record's angle axis [deg].
    """

    def __init__(self, theta_deg, grid_deg, cycles, on_samples):
        self.theta_deg = theta_deg
        self.grid_deg = grid_deg
        self.cycles = cycles
        self.on_samples = on_samples
        self.angles_deg = None if on_samples is not None else \
            (cycles[:, None] * 720.0 + grid_deg[None, :]).ravel()

    def _view(self, v):
        i0, r = self.on_samples
        stop = i0 + r * (self.cycles.size * self.grid_deg.size - 1) + 1
        return v[..., i0:stop:r].reshape(v.shape[:-1] + (self.cycles.size, self.grid_deg.size))

    def take(self, values) -> np.ndarray:
        """Every kept cycle of a channel on the grid (a new array).

        Parameters
        ----------
        values : array_like, shape (N,) or (M, N)
            The channel on the plan's angle axis.

        Returns
        -------
        ndarray, shape (n_cycles, G) or (M, n_cycles, G)
            The channel's values at the grid angles of every kept cycle.
        """
        v = np.asarray(values, dtype=float)
        if self.on_samples is not None:  # the grid's angles are samples: a strided copy, as interp there
            return self._view(v).copy()
        shape = (self.cycles.size, self.grid_deg.size)
        if v.ndim == 1:
            return np.interp(self.angles_deg, self.theta_deg, v).reshape(shape)
        return np.stack([np.interp(self.angles_deg, self.theta_deg, row).reshape(shape) for row in v])

    def mean(self, values) -> np.ndarray:
        """The cycle average of a channel: ``take(values).mean(axis=-2)``, without the copy
        where the grid's angles are samples.

        Parameters
        ----------
        values : array_like, shape (N,) or (M, N)
            The channel on the plan's angle axis.

        Returns
        -------
        ndarray, shape (G,) or (M, G)
            Its mean over the kept cycles on the grid.
        """
        v = np.asarray(values, dtype=float)
        if self.on_samples is not None:
            return self._view(v).mean(axis=-2)
        return self.take(v).mean(axis=-2)


def cycle_plan(theta_deg, grid_deg, skip_start: int = 1, skip_end: int = 1) -> CyclePlan:
    """The :class:`CyclePlan` of an angle axis and a 0–720° grid: the complete cycles kept
    (:func:`complete_cycles`) and whether the grid's angles are samples of the axis, found
    once for every channel on that axis.

    Parameters
    ----------
    theta_deg : array_like, shape (N,)
        Unwrapped crank angle [deg] of the samples, increasing.
    grid_deg : array_like, shape (G,)
        The uniform 0–720° grid [deg], starting at 0.
    skip_start, skip_end : int
        Cycles [-] dropped at the record's start and end.

    Returns
    -------
    CyclePlan
        The cycles and how to read them.

    Raises
    ------
    vsensor.errors.VsensorError
        No complete cycle is left after dropping the edges.
    """
    th = np.asarray(theta_deg, dtype=float)
    grid = np.asarray(grid_deg, dtype=float)
    cycles = complete_cycles(th, skip_start, skip_end)
    if cycles.size == 0:
        raise VsensorError("record too short: no complete cycle left after dropping the edges")
    return CyclePlan(th, grid, cycles, _on_samples(th, cycles, grid))


def _per_cycle_deg(th, values, step_deg, skip_start, skip_end):
    """:func:`per_cycle` with the crank angle ``th`` in degrees."""
    plan = cycle_plan(th, np.arange(0.0, 720.0 - 1e-9, step_deg), skip_start, skip_end)
    return plan.grid_deg, plan.cycles, plan.take(values)


def cycle_mask(angle_deg, cycle: int = 0) -> np.ndarray:
    """Boolean mask of the samples of ``angle_deg`` [deg] in engine cycle ``cycle``
    (``cycle*720 <= angle < (cycle+1)*720``)."""
    a = np.asarray(angle_deg, dtype=float)
    return (a >= 720.0 * cycle) & (a < 720.0 * (cycle + 1))


def combustion_windows(spec: EngineSpec, cylinders=None, start_deg: float = COMBUSTION_WINDOW_DEG[0],
                       stop_deg: float = COMBUSTION_WINDOW_DEG[1]) -> dict[int, tuple[float, float]]:
    """Combustion window of each cylinder in engine crank angle [deg] (thesis §2.5).

    "A combustion starts at ~5° before TDC and finishes at ~40° after TDC": the window of
    cylinder ``c`` is ``(tdc_c + start_deg, tdc_c + stop_deg)``, with the cylinder-1 window
    placed at 715–760° so that every window lies inside one 0–760° span. For the DC13
    firing order this gives 115–160° (cyl 5), 235–280° (cyl 3), 355–400° (cyl 6).
    """
    cylinders = range(1, spec.n_cyl + 1) if cylinders is None else cylinders
    out = {}
    for c in cylinders:
        start = (spec.tdc_deg[c - 1] + start_deg) % 720.0
        out[int(c)] = (start, start + (stop_deg - start_deg))
    return out


def overlapping_windows(windows: dict[int, tuple[float, float]], period_deg: float = 720.0):
    """Pairs of cylinders whose windows [deg] overlap (modulo ``period_deg``); [] if none."""
    pairs = []
    items = sorted(windows.items())
    for i, (a, (a0, a1)) in enumerate(items):
        for b, (b0, b1) in items[i + 1:]:
            for shift in (-period_deg, 0.0, period_deg):
                if a0 < b1 + shift and b0 + shift < a1:
                    pairs.append((a, b))
                    break
    return pairs


def shifted_window_mask(theta_deg, window, tdc_deg):
    """Samples of ``theta_deg`` [deg] inside ``window`` (given for TDC at 360°), shifted to a
    cylinder whose firing TDC is at ``tdc_deg`` (mod 720)."""
    rel = np.mod(np.asarray(theta_deg, float) - (tdc_deg - 360.0), 720.0)
    return (rel >= window[0]) & (rel <= window[1])


def own_angle_deg(theta_deg, tdc_deg: float = 0.0) -> np.ndarray:
    """The cylinder's own crank angle [deg] wrapped to [-360, 360): 0 at its firing TDC."""
    rel = np.round(np.asarray(theta_deg, dtype=float) - tdc_deg, 9)  # no 0/720 flip from rounding
    return np.mod(rel + 360.0, 720.0) - 360.0


def _average_grid(grid_deg) -> tuple[np.ndarray, float]:
    grid = np.asarray(grid_deg, dtype=float)
    step = float(grid[1] - grid[0]) if grid.size > 1 else 720.0
    if abs(grid[0]) > 1e-9 or abs(grid.size * step - 720.0) > 1e-6 * step:
        raise VsensorError("cycle_average: grid_deg must be the uniform 0-720 deg grid starting at 0")
    return grid, step


def average_plan(angle_deg, grid_deg) -> CyclePlan:
    """The :class:`CyclePlan` :func:`cycle_average` uses: the record's first and last cycles
    dropped, the uniform 0–720° ``grid_deg`` checked; for several channels on one angle axis.

    Parameters
    ----------
    angle_deg : array_like, shape (N,)
        Continuous crank angle [deg] of the samples (0 at cylinder 1's TDC of the first cycle).
    grid_deg : array_like, shape (G,)
        The uniform 0–720° grid [deg], starting at 0.

    Returns
    -------
    CyclePlan
        Its :meth:`CyclePlan.mean` and :meth:`CyclePlan.take` give what :func:`cycle_average` gives.

    Raises
    ------
    vsensor.errors.VsensorError
        ``grid_deg`` is not that grid, or no complete cycle is left.
    """
    _, step = _average_grid(grid_deg)
    try:  # the grid as per_cycle makes it from its step
        return cycle_plan(np.asarray(angle_deg, dtype=float), np.arange(0.0, 720.0 - 1e-9, step), 1, 1)
    except VsensorError as e:
        raise VsensorError(f"cycle_average: {e}") from None


def cycle_average(values, angle_deg, grid_deg):
    """Cycle-average a channel sampled at the continuous crank angle ``angle_deg`` [deg]
    (0 at cylinder 1's TDC of the first cycle) onto the 0–720° ``grid_deg`` (uniform,
    starting at 0), with the record's first and last cycles dropped exactly as the CAD
    torque's (:func:`vsensor.conventions.per_cycle`). Returns ``(mean, per_cycle)`` with shapes
    (N,) and (n_used, N). Several channels on one axis: :func:`average_plan` once, then its
    :meth:`CyclePlan.take` and :meth:`CyclePlan.mean` per channel."""
    per = average_plan(angle_deg, grid_deg).take(values)
    return per.mean(axis=0), per


def reference_angle_deg(theta_deg, tdc_deg: float, reference_tdc_deg: float) -> np.ndarray:
    """The angle [deg, 0–720) at which a reference cylinder (firing TDC at
    ``reference_tdc_deg``) is where a cylinder with firing TDC at ``tdc_deg`` is at the
    engine angle ``theta_deg`` [deg]: θ − θ_TDC + θ_TDC,ref (mod 720°). The shift behind
    the thesis's "all cylinders burn like the measured one" assumption (§5.1.1)."""
    return np.mod(np.asarray(theta_deg, dtype=float) - tdc_deg + reference_tdc_deg, CYCLE_DEG)
