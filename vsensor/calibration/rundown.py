"""Identification from engine-off run-downs and motored pressure (beyond the thesis, which
takes the inertia of Eq. (2.18) and the friction models of §4.1 as known).

**Run-down (coast-down).** With the engine switched off the crankshaft decelerates under
its drag alone, J dω/dt = −T_f(ω), where T_f is everything that takes energy out of the
rotating assembly (friction, pumping and heat loss of the compressions, driven
auxiliaries). In angle form, d(½ω²)/dθ = −T_f(ω)/J. The compression "gas spring" and the
mass torques exchange energy with the flywheel but return it over each cycle, so the
kinetic energy is taken as a *cycle average*: e_k = mean of ½ω² over 720° (the
angle-weighted mean over the tooth intervals, ω_i = Δθ_i/Δt_i) for a window starting at
every revolution, and the deceleration at window k is
d_k = −(e_{k+1} − e_{k−1})/(θ_{k+1} − θ_{k−1}) [rad/s²] at the cycle's rms speed √(2e_k)
(:func:`rundown_curve`). A polynomial d(ω) = (a + bω + cω²)/J is fitted by least squares.

What is identifiable: from one run-down only the *ratio* T_f/J — scaling J and T_f by the
same factor gives the same motion. One more fact fixes the scale
(:func:`identify_rundown`):

* ``inertia`` — J known (e.g. the nominal spec's ``rotating_inertia``, a documented
  assumption, or a CAD value): T_f = J·d(ω);
* ``friction_ref=(ω_ref, T_ref)`` — a friction torque known at one speed (the torque a
  dynamometer needs to motor the engine at ω_ref, with the same oil temperature):
  J = T_ref/d(ω_ref);
* ``added_inertia=ΔJ`` with a second run-down with a known inertia added (a disk on the
  flywheel; the drag must be unchanged): J d₀(ω) = (J+ΔJ) d₁(ω) at every speed, solved
  jointly with the friction coefficients by linear least squares.

The identified J is the assembly's mean inertia (the crank-slider's angle-dependent part,
Eq. 2.18, averages into it), and T_f is the *motored* drag: friction under firing differs
(thesis §4.1, "motoring vs firing").

**Motored pressure.** :func:`fit_motored` fits, over a window around TDC,
d ln(p − Δp)/dφ = −n d ln V/dφ − Σ_j k_j g_j(φ), φ = θ − δ, i.e.
ln(p − Δp) = ln K − n ln V(φ) − Σ_j k_j G_j(φ) with G_j = ∫₀^φ g_j: a polytropic exponent
n and relative loss rates k_j [1/rad] with fixed shapes g_j. ``loss_model="wall"``
(default) has the shapes of Newton heat transfer to a wall, q ∝ A_wall(φ)(T − T_w):
g₁ = A_wall/A_wall,TDC · (V_c/V)^(n₀−1) (gas temperature along a polytrope, n₀ = 1.3) and
g₂ = A_wall/A_wall,TDC (the wall-temperature part); ``"constant"`` has g = 1 (blow-by
through the ring gap is ∝ p, a fixed fraction of the charge per degree). Flat head and
piston crown assumed for A_wall. The loss term puts the pressure peak before TDC: the
*loss angle* comes out of the fit. δ is the TDC offset [deg] in the frame of the given angles, Δp the
transducer offset. For fixed (δ, Δp) the model is linear in (ln K, n, k); the outer two
are found by nonlinear least squares on the pressure residual.
:func:`polytropic_exponents` gives the apparent exponents of compression and expansion
(slopes of ln p over ln V in two windows).

Without a known J or friction reference, :mod:`vsensor.calibration.unfired` identifies J,
m_osc and the drag from the *within-cycle* speed swing of the same record.

Every fit refuses an exact or under-determined problem: at least
:data:`MIN_WINDOWS_PER_PARAMETER` windows per unknown and, for a drag depending on speed, a
speed span of :data:`MIN_RELATIVE_SPAN` of the top speed.

Entry points: :func:`rundown_segment` → :func:`rundown_curve` → :func:`identify_rundown`
(a :class:`RundownFit`) for the run-down; :func:`fit_motored` (a :class:`MotoredFit`) for
the motored pressure.

Units: s, rad, rad/s, kg m², N m, Pa inside; degrees in ``..._deg`` names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.models.kinematics import cylinder_volume

__all__ = [
    "RundownCurve",
    "RundownFit",
    "rundown_segment",
    "rundown_curve",
    "fit_deceleration",
    "identify_rundown",
    "CylinderGeometry",
    "MotoredFit",
    "fit_motored",
    "polytropic_exponents",
    "MIN_WINDOWS_PER_PARAMETER",
    "MIN_RELATIVE_SPAN",
]


# ----------------------------------------------------------------------------- run-down
@dataclass(frozen=True)
class RundownCurve:
    """Cycle-averaged deceleration of a run-down.

    Attributes
    ----------
    omega : ndarray, shape (W,)
        Cycle rms speed √(2e_k) [rad/s].
    decel : ndarray, shape (W,)
        −d(½ω²)/dθ = T_f/J [rad/s²].
    time : ndarray, shape (W,)
        Time [s] at the window centre.
    window_rev : int
        Window length in revolutions (2 for a four-stroke).
    """

    omega: np.ndarray
    decel: np.ndarray
    time: np.ndarray
    window_rev: int


def rundown_segment(edge_times, edges_per_rev: int, min_speed: float, revs_per_window: int = 2,
                    start_time: float | None = None, steady_tol: float = 0.01,
                    file: str = "signal", channel: str = "pickup") -> slice:
    """The engine-off part of a recording's edges, for :func:`rundown_curve`.

    A real record starts with the engine running and ends with it rocking to a stop; the
    gap detection and the energy balance need the clean coast between. The mean speed over
    ``revs_per_window`` revolutions (``revs_per_window·edges_per_rev`` intervals: exactly
    that many revolutions whatever the gap) is computed at every edge; the segment starts
    one window after the last window within ``steady_tol`` of the highest mean speed (the
    end of the steady running before switch-off; or at ``start_time``) and ends where the
    mean speed first falls below ``min_speed``.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s].
    edges_per_rev : int
        Edges per revolution (58 for 60−2).
    min_speed : float
        Lowest mean speed kept [rad/s].
    revs_per_window : int
        Window [revolutions].
    start_time : float, optional
        Switch-off time [s] if known.
    steady_tol : float
        Relative speed band [-] counted as steady running.
    file, channel : str
        Named in error messages.

    Returns
    -------
    slice
        The engine-off run-down's edges, an index range into ``edge_times``.

    Raises
    ------
    vsensor.errors.DataError
        Too few edges, or a run-down shorter than three windows above ``min_speed``.
    """
    t = np.asarray(edge_times, float)
    n = revs_per_window * edges_per_rev
    if t.size <= 3 * n:
        raise DataError(file, channel, f"{t.size} edges: too few for a run-down")
    s = 2 * math.pi * revs_per_window / (t[n:] - t[:-n])  # mean speed of the window from edge i
    if start_time is not None:
        i0 = int(np.searchsorted(t, start_time))
    else:  # one window after the last window within `steady_tol` of the top speed
        i0 = int(np.flatnonzero(s >= (1.0 - steady_tol) * s.max())[-1]) + n
    below = np.flatnonzero(s[i0:] < min_speed) if i0 < s.size else np.empty(0, int)
    i1 = i0 + int(below[0]) if below.size else t.size
    if i1 - i0 < 3 * n:
        raise DataError(file, channel, f"the run-down above {min_speed:.3g} rad/s spans only "
                                       f"{(i1 - i0) / edges_per_rev:.1f} revolutions")
    return slice(i0, i1)


def rundown_curve(edge_times, edge_angle, window_rev: int = 2, rev_starts=None,
                  min_speed: float = 0.0, file: str = "signal",
                  channel: str = "pickup") -> RundownCurve:
    """Cycle-averaged kinetic energy → deceleration of an engine-off run-down.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s] of the crank wheel.
    edge_angle : array_like, shape (K,)
        Unwrapped angle [rad] of every edge (e.g. ``decode_wheel(...).angle``).
    window_rev : int
        Window length [revolutions]: 2 for a four-stroke (the gas spring repeats every
        720°), 1 for a two-stroke.
    rev_starts : array_like of int, optional
        Indices of the edges that start each revolution (default: the edges at whole
        revolutions from the first edge's angle).
    min_speed : float
        Windows below this rms speed [rad/s] are dropped (the last revolutions before
        standstill rock back and forth).
    file, channel : str
        Named in error messages.

    Returns
    -------
    RundownCurve
        Rms speed [rad/s], deceleration T_f/J [rad/s²] and time [s] of every window.

    Raises
    ------
    vsensor.errors.DataError
        Mismatched edge times and angles, or too few revolutions or windows.
    """
    t = np.asarray(edge_times, float)
    th = np.asarray(edge_angle, float)
    if t.shape != th.shape or t.size < 3:
        raise DataError(file, channel, "needs matching edge times and angles")
    if rev_starts is None:
        rev = np.floor((th - th[0]) / (2 * math.pi) + 1e-9)
        rev_starts = np.flatnonzero(np.diff(np.concatenate([[-1.0], rev])) > 0)
    rs = np.asarray(rev_starts, int)
    om = np.diff(th) / np.diff(t)
    dth = np.diff(th)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * om**2 * dth)])  # ∫ ½ω² dθ over intervals
    a, b = rs[:-window_rev], rs[window_rev:]
    if a.size < 3:
        raise DataError(file, channel, f"run-down too short: {rs.size} revolutions, needs at least "
                                       f"{window_rev + 3}")
    e = (cum[b] - cum[a]) / (th[b] - th[a])
    thc = 0.5 * (th[a] + th[b])
    tc = 0.5 * (t[a] + t[b])
    k = np.arange(window_rev, e.size - window_rev)
    d = -(e[k + window_rev] - e[k - window_rev]) / (thc[k + window_rev] - thc[k - window_rev])
    w = np.sqrt(2.0 * e[k])
    keep = w >= min_speed
    if keep.sum() < 3:
        raise DataError(file, channel, "fewer than 3 run-down windows above the minimum speed")
    return RundownCurve(w[keep], d[keep], tc[k][keep], int(window_rev))


#: Windows demanded per fitted coefficient: an exact (windows = coefficients) or nearly exact
#: fit has no residual to judge it by (three run-downs of 3 windows each once fitted a
#: friction anywhere between 0.2 and 8.8 N m, silently).
MIN_WINDOWS_PER_PARAMETER = 3

#: Smallest speed span, relative to the top speed, for friction terms in ω and ω²: over a
#: narrower span the columns 1, ω, ω² are nearly collinear (the condition number grows as
#: 1/span²) and only the mean drag is determined.
MIN_RELATIVE_SPAN = 0.2


def _check_identifiable(omega, n_par, degree, what="run-down"):
    """Refuse an exact or under-determined fit (see :data:`MIN_WINDOWS_PER_PARAMETER`,
    :data:`MIN_RELATIVE_SPAN`)."""
    w = np.asarray(omega, float)
    need = MIN_WINDOWS_PER_PARAMETER * n_par
    if w.size < need:
        raise VsensorError(f"the {what} has {w.size} windows ({w.min():.3g}-{w.max():.3g} rad/s): too few "
                           f"for {n_par} unknowns, needs at least {need} ({MIN_WINDOWS_PER_PARAMETER} per "
                           "unknown; an exact fit is no identification): a longer run-down, a lower "
                           "min_speed, or a lower friction degree")
    if degree >= 1 and (w.max() - w.min()) < MIN_RELATIVE_SPAN * w.max():
        raise VsensorError(f"the {what} spans {w.min():.3g}-{w.max():.3g} rad/s, "
                           f"{100 * (w.max() - w.min()) / w.max():.0f} % of its top speed: a friction "
                           f"polynomial of degree {degree} needs at least {100 * MIN_RELATIVE_SPAN:.0f} % "
                           "(a longer run-down, or degree=0 for the mean drag)")


def _lstsq_cov(A, y):
    """Least squares with the covariance scaled by the residual (dof = rows − columns)."""
    x, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ x
    dof = max(A.shape[0] - A.shape[1], 1)
    cov = np.linalg.pinv(A.T @ A) * float(r @ r) / dof
    return x, cov, r


def fit_deceleration(curve: RundownCurve, degree: int = 2) -> np.ndarray:
    """The deceleration polynomial T_f(ω)/J = Σ_j q_j ω^j (j = 0…degree) by least squares:
    the identifiable part of a single run-down.

    Parameters
    ----------
    curve : RundownCurve
        The run-down (:func:`rundown_curve`).
    degree : int
        Polynomial degree [-].

    Returns
    -------
    ndarray, shape (degree + 1,)
        Coefficients q_j, lowest power first [rad/s², 1/s, 1/rad, …].

    Raises
    ------
    vsensor.errors.VsensorError
        Fewer than :data:`MIN_WINDOWS_PER_PARAMETER` × (degree + 1) windows, or (degree ≥ 1)
        a speed span below :data:`MIN_RELATIVE_SPAN` of the top speed.
    """
    _check_identifiable(curve.omega, degree + 1, degree)
    A = np.vander(curve.omega, degree + 1, increasing=True)
    q, *_ = np.linalg.lstsq(A, curve.decel, rcond=None)
    return q


@dataclass(frozen=True)
class RundownFit:
    """Identified inertia and drag.

    Attributes
    ----------
    inertia : float
        J [kg m²].
    coefficients : ndarray
        T_f(ω) = Σ_j c_j ω^j [N m, N m s/rad, N m s²/rad², …].
    omega_range : (float, float)
        Speeds [rad/s] the fit covers (do not extrapolate far).
    reference : str
        What fixed the scale (``"inertia"``, ``"friction_ref"``, ``"added_inertia"``).
    rms_residual : float
        Rms of the fit's residual in torque [N m].
    n_windows : int
        Run-down windows fitted [-] (both run-downs with ``added_inertia``).
    inertia_sigma : float
        1-σ of J [kg m²] (0 when J was given).
    coefficients_sigma : ndarray
        1-σ of the c_j (LS covariance scaled by the residual; J given or propagated).
    used : dict
        What the identification rested on: the reference and its value, degree, windows.
    """

    inertia: float
    coefficients: np.ndarray
    omega_range: tuple
    reference: str
    rms_residual: float
    n_windows: int = 0
    inertia_sigma: float = float("nan")
    coefficients_sigma: np.ndarray = None
    used: dict = None

    def friction_torque(self, omega) -> np.ndarray:
        """The identified drag at given speeds.

        Parameters
        ----------
        omega : array_like
            Speed [rad/s] (any shape; within :attr:`omega_range`).

        Returns
        -------
        ndarray, same shape as ``omega``
            Friction torque T_f(ω) [N m].
        """
        return np.polynomial.polynomial.polyval(np.asarray(omega, float), self.coefficients)


def identify_rundown(curve: RundownCurve, inertia: float | None = None,
                     friction_ref: tuple[float, float] | None = None,
                     added_inertia: float | None = None,
                     curve_added: RundownCurve | None = None, degree: int = 2) -> RundownFit:
    """Inertia and friction torque against speed from run-downs and one reference.

    Parameters
    ----------
    curve : RundownCurve
        The engine's run-down.
    inertia : float, optional
        Known J [kg m²].
    friction_ref : (float, float), optional
        (ω_ref [rad/s], T_ref [N m]): a friction torque known at one speed.
    added_inertia : float, optional
        ΔJ [kg m²] added for the run-down ``curve_added``.
    curve_added : RundownCurve, optional
        Run-down with ``added_inertia`` on the shaft.
    degree : int
        Polynomial degree of T_f(ω) (2: a + bω + cω²).

    Returns
    -------
    RundownFit
        Inertia J [kg m²], the drag polynomial T_f(ω) [N m] and the speed range [rad/s] it
        covers.

    Raises
    ------
    vsensor.errors.VsensorError
        Not exactly one reference given (one run-down identifies only T_f/J), or a
        reference the run-down cannot use (no deceleration or outside the speed range at
        ``friction_ref``, a non-positive inertia from ``added_inertia``).
    """
    given = [n for n, v in (("inertia", inertia), ("friction_ref", friction_ref),
                            ("added_inertia", added_inertia)) if v is not None]
    if len(given) != 1:
        raise VsensorError("a run-down identifies only the ratio T_f/J: give exactly one of "
                           "inertia= (J known or assumed, e.g. the spec's rotating_inertia), "
                           "friction_ref=(omega, torque), or added_inertia= with curve_added="
                           + (f" (got {', '.join(given)})" if given else ""))
    lo = float(curve.omega.min())
    hi = float(curve.omega.max())
    if given[0] == "added_inertia":
        if curve_added is None:
            raise VsensorError("added_inertia needs the second run-down, curve_added=")
        _check_identifiable(np.concatenate([curve.omega, curve_added.omega]), degree + 2, degree,
                            "pair of run-downs")
        # J d0 - P(ω) = 0 ;  J d1 - P(ω) = -ΔJ d1
        A0 = np.column_stack([curve.decel, -np.vander(curve.omega, degree + 1, increasing=True)])
        A1 = np.column_stack([curve_added.decel,
                              -np.vander(curve_added.omega, degree + 1, increasing=True)])
        A = np.vstack([A0, A1])
        y = np.concatenate([np.zeros(curve.omega.size), -added_inertia * curve_added.decel])
        x, cov, res = _lstsq_cov(A, y)
        J, coef = float(x[0]), x[1:]
        if not J > 0:
            raise VsensorError(f"the two run-downs give a non-positive inertia ({J:.3g} kg m^2): is "
                               "the added inertia large enough to change the deceleration?")
        sig = np.sqrt(np.diag(cov))
        lo = min(lo, float(curve_added.omega.min()))
        hi = max(hi, float(curve_added.omega.max()))
        n = curve.omega.size + curve_added.omega.size
        return RundownFit(J, coef, (lo, hi), "added_inertia", float(np.sqrt(np.mean(res**2))), n,
                          float(sig[0]), sig[1:], {"reference": "added_inertia",
                                                   "added_inertia_kg_m2": float(added_inertia),
                                                   "degree": degree, "windows": n})
    _check_identifiable(curve.omega, degree + 1, degree)
    A = np.vander(curve.omega, degree + 1, increasing=True)
    q, cq, _ = _lstsq_cov(A, curve.decel)
    if given[0] == "inertia":
        J = float(inertia)
        sJ = 0.0
        cc = J**2 * cq
        used = {"reference": "inertia", "inertia_kg_m2": J}
    else:
        w_ref, T_ref = friction_ref
        v = np.vander(np.atleast_1d(float(w_ref)), degree + 1, increasing=True)[0]
        d_ref = float(v @ q)
        if not d_ref > 0:
            raise VsensorError(f"the run-down shows no deceleration at {w_ref:.3g} rad/s")
        if not lo <= w_ref <= hi:
            raise VsensorError(f"friction_ref speed {w_ref:.3g} rad/s lies outside the run-down's "
                               f"{lo:.3g}-{hi:.3g} rad/s")
        J = float(T_ref) / d_ref
        # c = J q = T_ref q / (v·q): Jacobian wrt q
        G = J * (np.eye(q.size) - np.outer(q, v) / d_ref)
        cc = G @ cq @ G.T
        sJ = J * math.sqrt(float(v @ cq @ v)) / d_ref
        used = {"reference": "friction_ref", "friction_ref_rad_s": float(w_ref),
                "friction_ref_nm": float(T_ref)}
    used.update(degree=degree, windows=int(curve.omega.size))
    res = J * (A @ q - curve.decel)
    return RundownFit(J, J * q, (lo, hi), given[0], float(np.sqrt(np.mean(res**2))),
                      int(curve.omega.size), float(sJ), np.sqrt(np.diag(cc)), used)


# ----------------------------------------------------------------------------- motored
@dataclass(frozen=True)
class CylinderGeometry:
    """The geometry :func:`fit_motored` needs (an :class:`~vsensor.spec.EngineSpec` works
    too), for the cylinder volume of Eq. (2.2).

    Attributes
    ----------
    bore : float
        Cylinder bore [m].
    stroke : float
        Piston stroke [m].
    conrod_length : float
        Connecting-rod length l [m].
    compression_ratio : float
        Compression ratio [-].
    tdc_deg : tuple of float
        Firing TDC [deg] of each cylinder in the engine frame (default one cylinder at 0;
        :func:`vsensor.calibration.unfired.identify_unfired` sums over them).
    """

    bore: float
    stroke: float
    conrod_length: float
    compression_ratio: float
    tdc_deg: tuple = (0.0,)

    @property
    def n_cyl(self) -> int:
        """Number of cylinders [-] (one per TDC angle)."""
        return len(self.tdc_deg)

    @property
    def tdc_rad(self) -> np.ndarray:
        """Firing TDC of each cylinder [rad], shape (n_cyl,)."""
        return np.radians(np.asarray(self.tdc_deg, float))

    @property
    def crank_radius(self) -> float:
        """Crank radius r = stroke/2 [m]."""
        return 0.5 * self.stroke

    @property
    def piston_area(self) -> float:
        """Piston area A_p = π bore²/4 [m²]."""
        return math.pi * self.bore**2 / 4.0

    @property
    def clearance_volume(self) -> float:
        """Clearance volume V_c = A_p · stroke/(compression ratio − 1) [m³]."""
        return self.piston_area * self.stroke / (self.compression_ratio - 1.0)


@dataclass(frozen=True)
class MotoredFit:
    """Result of :func:`fit_motored`.

    Attributes
    ----------
    tdc_deg : float
        TDC [deg] in the frame of the given angles (the TDC offset δ).
    exponent : float
        Polytropic exponent n [-].
    loss_rate : tuple of float
        Relative loss rates k_j [1/rad] of the loss model's shapes.
    pressure_offset : float
        Δp [Pa] (the measured trace minus the model's absolute pressure).
    loss_angle_deg : float
        How far the model's peak lies before TDC [deg].
    n_compression : float
        Apparent exponent of compression [-] (:func:`polytropic_exponents`) about the
        fitted TDC.
    n_expansion : float
        Apparent exponent of expansion [-], likewise.
    rms_residual : float
        Rms of the fit's pressure residual [Pa].
    tdc_sigma_deg : float
        1-σ of the TDC [deg] (:func:`fit_motored`: from the fit's Jacobian, the residual's
        variance and its correlation from sample to sample).
    exponent_sigma : float
        1-σ of the polytropic exponent [-], likewise.
    offset_sigma_pa : float
        1-σ of the transducer offset [Pa] (0 where it was not fitted).
    samples : int
        Samples inside the fitted window [-].
    """

    tdc_deg: float
    exponent: float
    loss_rate: float
    pressure_offset: float
    loss_angle_deg: float
    n_compression: float
    n_expansion: float
    rms_residual: float
    tdc_sigma_deg: float = float("nan")
    exponent_sigma: float = float("nan")
    offset_sigma_pa: float = float("nan")
    samples: int = 0


def _lnV(phi_deg, geom):
    return np.log(cylinder_volume(np.radians(phi_deg), geom))


#: Exponent used only to shape the wall heat-loss term's gas temperature, T ∝ V^(1−n₀)
#: (assumed; the fitted exponent is free).
_N0_SHAPE = 1.3


def _loss_rates(phi_deg, geom, loss_model):
    """Shapes g_j(φ) [-] of the relative loss rate −d ln p/dφ = Σ k_j g_j(φ)."""
    ph = np.asarray(phi_deg, float)
    if loss_model == "constant":
        return [np.ones_like(ph)]
    if loss_model == "wall":
        v = cylinder_volume(np.radians(ph), geom)
        vc = geom.clearance_volume
        x = v / geom.piston_area  # distance piston crown - head [m] (flat head, assumed)
        area = (2 * geom.piston_area + math.pi * geom.bore * x)
        area0 = 2 * geom.piston_area + math.pi * geom.bore * vc / geom.piston_area
        a = area / area0
        return [a * (vc / v) ** (_N0_SHAPE - 1.0), a]
    raise ValueError(f"loss_model must be 'constant' or 'wall', got {loss_model!r}")


def _loss_integrals(phi_deg, geom, loss_model):
    """G_j(φ) = ∫₀^φ g_j dφ' [rad] at ``phi_deg`` (fine trapezoid grid, interpolated)."""
    grid = np.arange(-370.0, 370.0 + 1e-9, 0.05)
    out = []
    for g in _loss_rates(grid, geom, loss_model):
        G = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.radians(0.05))])
        G -= np.interp(0.0, grid, G)
        out.append(np.interp(phi_deg, grid, G))
    return out


def fit_motored(angle_deg, pressure, geometry, tdc_guess_deg: float = 0.0,
                window_deg: float = 40.0, fit_offset: bool = True, period_deg: float = 720.0,
                loss_model: str = "wall", exponent_range: tuple = (1.1, 1.45),
                file: str = "signal", channel: str = "pressure") -> MotoredFit:
    """TDC offset, polytropic exponent and loss angle from a motored pressure trace.

    Parameters
    ----------
    angle_deg : array_like, shape (N,)
        Crank angle [deg] of the samples (the frame in which the TDC is wanted; e.g. the
        decoded wheel angle); several cycles are fitted together.
    pressure : array_like, shape (N,)
        Motored cylinder pressure [Pa].
    geometry : CylinderGeometry or EngineSpec
        Bore, stroke, rod length, compression ratio.
    tdc_guess_deg : float
        Start value of TDC [deg] (mod ``period_deg``), within a few degrees.
    window_deg : float
        Fitted window ± ``window_deg`` around the guess [deg] (valves closed).
    fit_offset : bool
        Fit the transducer offset Δp too (else 0: a pegged or absolute trace).
    period_deg : float
        Cycle length [deg].
    loss_model : {"wall", "constant"}
        Shapes of the loss term (see the module docstring).
    exponent_range : (float, float)
        Physical range [-] of the polytropic exponent of a motored compression (air, with
        heat loss: 1.1–1.45); a fit outside it is refused.
    file, channel : str
        Named in error messages.

    Returns
    -------
    MotoredFit
        TDC [deg], polytropic exponent [-], loss rates [1/rad], transducer offset [Pa],
        loss angle [deg], the apparent exponents [-], and the 1-σ of TDC [deg], exponent [-]
        and offset [Pa].

    Raises
    ------
    vsensor.errors.DataError
        Angle and pressure shapes differ, fewer than 20 samples in the window, or a fitted
        exponent outside ``exponent_range``.
    ValueError
        An unknown ``loss_model``.
    """
    th = np.asarray(angle_deg, float)
    p = np.asarray(pressure, float)
    if th.shape != p.shape:
        raise DataError(file, channel, f"angle and pressure shapes differ: {th.shape}, {p.shape}")
    rel = np.mod(th - tdc_guess_deg + 0.5 * period_deg, period_deg) - 0.5 * period_deg
    m = np.abs(rel) <= window_deg
    if m.sum() < 20:
        raise DataError(file, channel, f"fewer than 20 samples within ±{window_deg}° of TDC")
    x, y = rel[m], p[m]
    scale = float(np.max(np.abs(y)))

    def inner(delta, dp):
        z = y - dp
        if np.any(z <= 0):
            return None
        phi = x - delta
        A = np.column_stack([np.ones_like(phi), -_lnV(phi, geometry)]
                            + [-G for G in _loss_integrals(phi, geometry, loss_model)])
        wts = z / scale  # log residual ≈ relative: weight by p for absolute residuals
        coef, *_ = np.linalg.lstsq(A * wts[:, None], np.log(z) * wts, rcond=None)
        return coef, A

    def resid(v):
        delta, dp = v[0], (v[1] * scale if fit_offset else 0.0)
        r = inner(delta, dp)
        if r is None:
            return np.full(y.size, 1e3)
        coef, A = r
        return (np.exp(A @ coef) + dp - y) / scale

    from scipy.optimize import least_squares  # 0.3 s to import: loaded when needed

    v0 = np.zeros(2 if fit_offset else 1)
    sol = least_squares(resid, v0, x_scale=np.array([1.0, 0.01])[: v0.size], method="trf")
    delta = float(sol.x[0])
    dp = float(sol.x[1] * scale) if fit_offset else 0.0
    coef, _ = inner(delta, dp)
    n, k = float(coef[1]), tuple(float(c) for c in coef[2:])
    if not exponent_range[0] <= n <= exponent_range[1]:
        raise DataError(file, channel,
                        f"the motored fit gives a polytropic exponent of {n:.3g}, outside the physical "
                        f"{exponent_range[0]:g}-{exponent_range[1]:g}: check the pressure gain and offset "
                        f"(a wrongly scaled or pegged trace), the TDC guess ({tdc_guess_deg:.4g} deg) and "
                        f"the window (+-{window_deg:g} deg, valves closed)")
    # model peak: d ln p/dφ = −n V'/V − Σ k_j g_j = 0 near TDC
    phi = np.linspace(-10.0, 10.0, 20001)
    dl = -n * np.gradient(_lnV(phi, geometry), np.radians(phi))
    for kj, g in zip(k, _loss_rates(phi, geometry, loss_model)):
        dl = dl - kj * g
    i = int(np.argmin(np.abs(dl)))
    loss = -float(phi[i])
    nc, ne = polytropic_exponents(x - delta, y - dp, geometry)
    tdc = float(np.mod(tdc_guess_deg + delta, period_deg))
    sig = _motored_sigma(x, y, geometry, loss_model, delta, dp / scale if fit_offset else None, coef, scale)
    return MotoredFit(tdc, n, k, dp, loss, nc, ne, float(np.sqrt(np.mean(sol.fun**2)) * scale),
                      tdc_sigma_deg=sig[0], exponent_sigma=sig[2],
                      offset_sigma_pa=sig[1] * scale if fit_offset else 0.0, samples=int(y.size))


def _motored_sigma(x, y, geometry, loss_model, delta, dp_scaled, coef, scale):
    """1-σ of (TDC shift [deg], offset [Pa/scale], ln C, n, loss rates…) of the motored fit:
    the Gauss–Newton covariance s²(JᵀJ)⁻¹ of every parameter jointly (central differences),
    s² the residual variance, inflated by (1 + ρ)/(1 − ρ) for the residual's correlation ρ
    from one sample to the next (a trace sampled finely is not as many independent
    samples as it has). NaN where the Jacobian is singular."""
    fit_offset = dp_scaled is not None
    theta0 = np.concatenate([[delta], [dp_scaled] if fit_offset else [], coef])

    def resid(theta):
        d = theta[0]
        off = theta[1] * scale if fit_offset else 0.0
        c = theta[2:] if fit_offset else theta[1:]
        phi = x - d
        A = np.column_stack([np.ones_like(phi), -_lnV(phi, geometry)]
                            + [-G for G in _loss_integrals(phi, geometry, loss_model)])
        return (np.exp(A @ c) + off - y) / scale

    r0 = resid(theta0)
    steps = np.maximum(1e-6, 1e-4 * np.abs(theta0))
    steps[0] = 1e-3  # deg
    J = np.column_stack([(resid(theta0 + h * e) - resid(theta0 - h * e)) / (2 * h)
                         for h, e in zip(steps, np.eye(theta0.size))])
    dof = max(1, r0.size - theta0.size)
    s2 = float(r0 @ r0) / dof
    rho = float(np.clip(np.corrcoef(r0[:-1], r0[1:])[0, 1], 0.0, 0.99)) if r0.size > 3 else 0.0
    try:
        cov = np.linalg.inv(J.T @ J) * s2 * (1.0 + rho) / (1.0 - rho)
    except np.linalg.LinAlgError:
        nan = float("nan")
        return (nan, nan, nan)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # (TDC, offset, exponent): the exponent is the second coefficient
    i_n = 3 if fit_offset else 2
    return (float(sd[0]), float(sd[1]) if fit_offset else 0.0, float(sd[i_n]))


def polytropic_exponents(phi_deg, pressure, geometry, compression_deg=(-60.0, -20.0),
                         expansion_deg=(20.0, 60.0)) -> tuple[float, float]:
    """Apparent polytropic exponents: −slope of ln p over ln V in a compression and an
    expansion window of the cylinder's own angle.

    Parameters
    ----------
    phi_deg : array_like
        Own crank angle [deg] (0 = TDC, −360…360).
    pressure : array_like
        Absolute (pegged) pressure [Pa].
    geometry : CylinderGeometry or EngineSpec
        Bore, stroke, rod length [m] and compression ratio [-] (the volume, Eq. 2.2).
    compression_deg, expansion_deg : (float, float)
        Own-angle windows [deg] of compression and expansion.

    Returns
    -------
    n_compression : float
        Apparent exponent of compression [-] (NaN where the window holds fewer than 5
        samples of positive pressure).
    n_expansion : float
        Apparent exponent of expansion [-], likewise.
    """
    ph = np.asarray(phi_deg, float)
    p = np.asarray(pressure, float)
    out = []
    for lo, hi in (compression_deg, expansion_deg):
        m = (ph >= lo) & (ph <= hi) & (p > 0)
        if m.sum() < 5:
            out.append(float("nan"))
            continue
        slope = np.polyfit(_lnV(ph[m], geometry), np.log(p[m]), 1)[0]
        out.append(float(-slope))
    return out[0], out[1]
