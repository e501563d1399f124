"""Inertia, oscillating mass and friction from an unfired record (engine-off run-down,
motored or fuel-cut stretch), with no transducer and no friction reference (beyond the
thesis, which takes J, m_osc and the friction models of §4.1 as known).

**Why the scale is identifiable.** A cycle-averaged energy balance
(:func:`vsensor.calibration.rundown.rundown_curve`) sees only T_f/J. *Within* a cycle the
unfired cylinders' compression and expansion exchange a *known* energy with the flywheel
(known given the geometry, the intake pressure and a polytropic exponent), and the
reciprocating masses exchange one ∝ ω². The size of the speed swing they cause fixes J,
their ω² scaling across the run-down separates m_osc, the smooth loss the friction.

**Model.** The rigid crankshaft, Eq. (2.16) with Eq. (2.18)–(2.19) and T_load = 0:
J(θ) θ̈ + f(θ) θ̇² = T_gas(θ) − T_f(ω), J(θ) = J_rot + m_osc S(θ), S = Σ_i (ds_i/dθ)²,
f = ½ dJ/dθ. Since J θ̈ + ½ J' ω² = d(½ J(θ) ω²)/dθ, integrating from the first edge to
edge k gives the *energy form*

    J_rot e_k + m_osc S(θ_k) e_k + Σ_j c_j ∫ ω^j dθ + C = W_gas(θ_k),   e = ½ω²,

linear in (J_rot, m_osc, c_0 … c_d, C) for a fixed gas model (C: the unknown initial
energy). T_f(ω) = Σ_j c_j ω^j (smooth in speed; c_j ≥ 0 not imposed). W_gas = ∫ T_gas dθ
with Eq. (2.1)/(2.17): T_gas,i = (p_i − p_0) A_p ds_i/dθ, each cylinder a polytrope
p = p_im (V_ivc/V)^κ between IVC and EVO and p_im otherwise (engine off: intake =
exhaust = ambient). The energy form needs the speed at the edges only, not the
acceleration (no second difference of quantised times): ω_k = 1/t'(θ_k) from a
least-squares quintic spline of edge time against edge angle with knots every two pitches
(a low-pass: the torques live below ≈ order 15); the two edges either side of a gap are
left out of the rows (their slopes are ≈ 50 times less accurate). Weighted least
squares: the timer's quantisation makes the noise of e_k grow ∝ ω_k³, so row k has
weight (ω_ref/ω_k)³.

**Refusals** (:class:`vsensor.errors.DataError` / :class:`vsensor.errors.VsensorError`):

* fewer than ``3·P`` windows for P unknowns — a *window* is one gas-torque period,
  720°/n_cyl, i.e. one compression event, the unit that carries independent information
  about J (three per parameter so that the residual, hence the 1-σ, means something);
* a speed span (of the window-mean speeds) below 20 % of the top speed when friction
  terms in ω or ω² are fitted: over a narrower span 1, ω, ω² are nearly collinear (the
  condition number of the Vandermonde columns grows as 1/span²) and only the mean
  friction is determined — fit ``friction_degree=0`` then;
* J_rot ≤ 0, m_osc ≤ 0, or m_osc below twice its 1-σ (give ``m_osc=`` to fix it);
* a gas-torque signal too weak against the noise: J_rot below 3 × its 1-σ.

**What the result rests on** (``used``): the intake pressure (default 1 atm, assumed),
κ (default 1.30, assumed; or fitted by a bounded 1-D search in 1.15–1.45 when the data
decide it), the valve events (default at BDC), the crankcase pressure and the geometry.
J scales with the assumed gas torque: roughly ∝ p_im, and ≈ +13 % per +0.05 in κ for a
DC13-class engine (reported as ``kappa_sensitivity``). The friction polynomial must fit
the drag over the fitted stretch: a misfit drag trend leaks into J through the energy's
run-down trend (a constant drag over a stretch where the true one varied by 13 % gave J
36 % low in a test). The 1-σ are the statistical part
only (LS covariance scaled by the weighted residual, inflated for its lag-1
autocorrelation); they do not contain the κ or p_im assumptions.

Entry points: :func:`identify_unfired` (an :class:`UnfiredFit`), :func:`unfired_gas_torque`
(the assumed gas torque).

Units: s, rad, rad/s, kg m², N m, Pa inside; degrees in ``..._deg`` names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import make_interp_spline, make_lsq_spline
from scipy.optimize import minimize_scalar

from vsensor.errors import DataError, VsensorError
from vsensor.models.kinematics import cylinder_angles, cylinder_volume, piston_velocity
from vsensor.signals.wheel import Wheel, edge_angles_from_times

__all__ = [
    "ATMOSPHERE",
    "KAPPA_BOUNDS",
    "UnfiredFit",
    "unfired_gas_torque",
    "identify_unfired",
]

#: Standard atmosphere [Pa]: the default intake pressure of an engine-off record (assumed).
ATMOSPHERE = 101325.0

#: Bounds [-] of the outer κ search (motored compression of a warm engine lies within).
KAPPA_BOUNDS = (1.15, 1.45)

_GRID_DEG = 0.02  # step [deg] of the gas-work table
KNOT_PITCHES = 2  # knots every 12° on a 60-2 wheel: J bias 0.05 % (1-cyl), < 0.01 % (6-cyl) at 1 µs
SPLINE_ORDER = 5  # quintic


def _geometry_facts(geometry):
    tdc = getattr(geometry, "tdc_rad", None)
    if tdc is None:
        tdc = np.zeros(1)
    tdc = np.asarray(tdc, float).ravel()
    return tdc, tdc.size


def _own_angle(theta, tdc):
    """Own angle of every cylinder [rad] in [−2π, 2π), shape (n_cyl, ...)."""
    th = np.asarray(theta, float)
    return np.mod(th[None, ...] - tdc.reshape((-1,) + (1,) * th.ndim) + 2 * math.pi,
                  4 * math.pi) - 2 * math.pi


def unfired_gas_torque(theta, geometry, intake_pressure: float = ATMOSPHERE, kappa: float = 1.30,
                       ivc_deg: float = -180.0, evo_deg: float = 180.0,
                       crankcase_pressure: float | None = None) -> np.ndarray:
    """Gas torque [N m] of the unfired engine, Eq. (2.1) summed as Eq. (2.17).

    Every cylinder: p = p_im (V_ivc/V(φ))^κ between IVC and EVO of its own angle φ, p_im
    outside (valves open, engine off: intake = exhaust pressure); T_gas,i =
    (p − p_0) A_p ds_i/dθ.

    Parameters
    ----------
    theta : array_like
        Engine crank angle θ [rad] (0 = cylinder 1 at its firing TDC), any shape.
    geometry : CylinderGeometry or EngineSpec
        Bore, stroke, rod length [m], compression ratio [-] and TDC angles (``tdc_rad``;
        a geometry without them is one cylinder at 0).
    intake_pressure : float
        p_im [Pa], the pressure at IVC.
    kappa : float
        Polytropic exponent κ [-] of compression and expansion.
    ivc_deg : float
        Inlet valve closing [deg own angle, −360…0].
    evo_deg : float
        Exhaust valve opening [deg own angle, 0…360].
    crankcase_pressure : float, optional
        p_0 [Pa] (default: the geometry's ``crankcase_pressure`` or ``intake_pressure``).

    Returns
    -------
    ndarray
        T_gas [N m], the shape of ``theta``.
    """
    tdc, _ = _geometry_facts(geometry)
    p0 = _p0(geometry, intake_pressure, crankcase_pressure)
    phi = _own_angle(theta, tdc)
    v_ivc = float(cylinder_volume(math.radians(ivc_deg), geometry))
    closed = (phi >= math.radians(ivc_deg)) & (phi <= math.radians(evo_deg))
    p = np.where(closed, intake_pressure * (v_ivc / cylinder_volume(phi, geometry)) ** kappa,
                 intake_pressure)
    return np.sum((p - p0) * geometry.piston_area * piston_velocity(phi, geometry), axis=0)


def _p0(geometry, intake_pressure, crankcase_pressure):
    if crankcase_pressure is not None:
        return float(crankcase_pressure)
    return float(getattr(geometry, "crankcase_pressure", intake_pressure))


class _GasWork:
    """W_gas(θ) = ∫₀^θ T_gas dθ' [J] from a 0.02° table over one 720° cycle."""

    def __init__(self, geometry, p_im, kappa, ivc_deg, evo_deg, p0):
        n = int(round(720.0 / _GRID_DEG))
        self.grid = np.radians(np.arange(n + 1) * _GRID_DEG)
        tq = unfired_gas_torque(self.grid, geometry, p_im, kappa, ivc_deg, evo_deg, p0)
        h = math.radians(_GRID_DEG)
        self.table = np.concatenate([[0.0], np.cumsum(0.5 * (tq[1:] + tq[:-1]) * h)])
        self.cycle = float(self.table[-1])
        self.torque = tq

    def __call__(self, theta):
        th = np.asarray(theta, float)
        k = np.floor(th / (4 * math.pi))
        return k * self.cycle + np.interp(th - 4 * math.pi * k, self.grid, self.table)

    @property
    def amplitude(self) -> float:
        return 0.5 * float(self.torque.max() - self.torque.min())


@dataclass(frozen=True)
class UnfiredFit:
    """Result of :func:`identify_unfired`: the rigid crankshaft's mechanics.

    Attributes
    ----------
    inertia : float
        J_rot [kg m²], the constant part of J(θ) (Eq. 2.18; what ``EngineSpec.rotating_inertia``
        means: damper, front end, flywheel, crankshaft and the rods' rotating part).
    m_osc : float
        Oscillating mass per cylinder [kg] (piston + the rod's oscillating share).
    coefficients : ndarray, shape (d + 1,)
        T_f(ω) = Σ_j c_j ω^j [N m, N m s/rad, N m s²/rad²], the motored drag.
    inertia_sigma : float
        1-σ of J_rot [kg m²] (statistical).
    m_osc_sigma : float
        1-σ of m_osc [kg] (0 when m_osc was given).
    coefficients_sigma : ndarray, shape (d + 1,)
        1-σ of the c_j.
    covariance : ndarray
        Covariance of (J_rot, [m_osc,] c_0 … c_d) [SI units].
    mean_inertia : float
        J_rot + m_osc · mean S(θ) [kg m²]: the cycle-mean inertia (what a cycle-averaged
        run-down calls J).
    kappa : float
        Polytropic exponent [-] used (assumed or fitted).
    kappa_fitted : bool
        The outer search over κ ran and the data decided κ (interior optimum, profile 1-σ
        below 0.03); if it ran and did not decide, the assumed κ was used.
    kappa_sigma : float
        Profile 1-σ of κ [-] when searched (NaN otherwise).
    kappa_sensitivity : dict
        d(J_rot)/dκ [kg m²], d(m_osc)/dκ [kg] and d(T_f at mid speed)/dκ [N m]: how the
        assumed κ moves the answer (keys ``inertia``, ``m_osc``, ``friction_mid``).
    rms_residual : float
        Rms torque residual [N m] of the energy balance over ≈ quarter-period intervals.
    relative_residual : float
        ``rms_residual`` over the gas-torque amplitude [-].
    gas_torque_amplitude : float
        Half the peak-to-peak of the assumed T_gas(θ) [N m].
    omega_range : (float, float)
        Lowest and highest window-mean speed [rad/s] of the fitted part.
    n_windows : int
        Gas-torque periods (720°/n_cyl) fitted [-].
    n_revolutions : float
        Revolutions fitted [-].
    n_parameters : int
        Unknowns of the linear fit [-] (including the initial energy).
    used : dict
        Every assumed or given input: intake and crankcase pressure [Pa], κ and how it was
        obtained, valve events [deg], geometry source, n_cyl, speed limits, weights.
    """

    inertia: float
    m_osc: float
    coefficients: np.ndarray
    inertia_sigma: float
    m_osc_sigma: float
    coefficients_sigma: np.ndarray
    covariance: np.ndarray
    mean_inertia: float
    kappa: float
    kappa_fitted: bool
    kappa_sigma: float
    kappa_sensitivity: dict
    rms_residual: float
    relative_residual: float
    gas_torque_amplitude: float
    omega_range: tuple
    n_windows: int
    n_revolutions: float
    n_parameters: int
    used: dict = field(default_factory=dict)

    def friction_torque(self, omega) -> np.ndarray:
        """The identified drag at given speeds.

        Parameters
        ----------
        omega : array_like
            Speed [rad/s] (any shape; within :attr:`omega_range`).

        Returns
        -------
        ndarray, same shape as ``omega``
            T_f(ω) [N m].
        """
        return np.polynomial.polynomial.polyval(np.asarray(omega, float), self.coefficients)

    def friction_sigma(self, omega) -> np.ndarray:
        """1-σ of the identified drag at given speeds (from the coefficients' covariance).

        Parameters
        ----------
        omega : array_like
            Speed [rad/s] (any shape).

        Returns
        -------
        ndarray, same shape as ``omega``
            1-σ of T_f(ω) [N m].
        """
        w = np.asarray(omega, float)
        d = self.coefficients.size
        cc = self.covariance[-d:, -d:]
        V = np.stack([w**j for j in range(d)], axis=-1)
        return np.sqrt(np.einsum("...i,ij,...j->...", V, cc, V))


def _time_spline(t, th):
    """Least-squares quintic spline of edge time against angle, knots every
    ``KNOT_PITCHES`` median pitches (a low-pass: the gas and mass torques live below
    ≈ order 15, the timer's quantisation noise is white up to the wheel's Nyquist order)."""
    k = SPLINE_ORDER
    if KNOT_PITCHES <= 1:
        return make_interp_spline(th, t, k=k)
    h = KNOT_PITCHES * float(np.median(np.diff(th)))
    n = max(int((th[-1] - th[0]) / h), 1)
    inner = np.linspace(th[0], th[-1], n + 1)[1:-1]
    knots = np.concatenate([[th[0]] * (k + 1), inner, [th[-1]] * (k + 1)])
    # time relative to a straight line, for conditioning
    return make_lsq_spline(th, t, knots, k=k)


def _speeds(t, th):
    """Speed [rad/s] at every edge, 1/t'(θ) of a cubic spline of time against angle, the
    per-interval integrals ∫ω^j dθ (j = 0…2, 3-point Gauss on the spline) and a mask of
    edges whose speed is trustworthy (not next to a gap: a spline knot interval several
    pitches long makes its end slopes ≈ 50 times less accurate; measured on a 60−2 wheel)."""
    sp = _time_spline(t, th)
    om = 1.0 / sp(th, 1)
    a, b = th[:-1], th[1:]
    xg = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
    wg = np.array([5.0, 8.0, 5.0]) / 18.0
    q = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * xg[None, :]
    wq = 1.0 / sp(q, 1)
    ints = [np.sum(wg * wq**j, axis=1) * (b - a) for j in range(3)]
    dth = np.diff(th)
    long = dth > 1.5 * np.median(dth)
    near = np.zeros(th.size, bool)
    for k in np.flatnonzero(long):  # interval k: edges k, k+1; drop two on each side
        near[max(k - 1, 0): k + 3] = True
    return om, ints, ~near


def _solve(A, y, wts):
    Aw = A * wts[:, None]
    yw = y * wts
    scale = np.sqrt(np.sum(Aw**2, axis=0))
    scale[scale == 0] = 1.0
    x, *_ = np.linalg.lstsq(Aw / scale, yw, rcond=None)
    x = x / scale
    r = y - A @ x
    return x, r, Aw, scale


def identify_unfired(edge_times, geometry, edge_angle=None, wheel: Wheel | None = None,
                     reference_deg: float = 0.0, intake_pressure: float | None = None,
                     kappa: float | None = None, fit_kappa: bool = False,
                     m_osc: float | None = None, friction_degree: int = 2,
                     speed_limits: tuple | None = None, ivc_deg: float = -180.0,
                     evo_deg: float = 180.0, crankcase_pressure: float | None = None,
                     min_windows_per_parameter: float = 3.0, min_relative_span: float = 0.2,
                     file: str = "signal", channel: str = "pickup") -> UnfiredFit:
    """J_rot, m_osc and the drag T_f(ω) from an unfired record's edge times, with no inertia,
    friction reference or pressure transducer (see the module docstring for the model).

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s] of the crank wheel over the unfired stretch (e.g. a
        :func:`vsensor.calibration.rundown.rundown_segment`).
    geometry : CylinderGeometry or EngineSpec
        Bore, stroke, rod length [m], compression ratio [-], TDC angles (``tdc_rad``);
        a geometry without TDC angles is one cylinder with TDC at 0.
    edge_angle : array_like, shape (K,), optional
        Unwrapped angle [rad] of every edge in the engine frame (0 = cylinder 1 firing
        TDC), e.g. ``decode_wheel(...).angle``. Give this or ``wheel``.
    wheel : vsensor.signals.wheel.Wheel, optional
        The wheel (its gap placed in the engine frame, ``gap_end_deg``): the angles come
        from :func:`vsensor.signals.wheel.edge_angles_from_times`. Without cam pulses
        the firing revolution is then the one containing ``reference_deg``.
    reference_deg : float
        Nominal start angle [deg] for ``wheel``.
    intake_pressure : float, optional
        p_im [Pa] at IVC (default 1 atm, :data:`ATMOSPHERE`, recorded as assumed).
    kappa : float, optional
        Polytropic exponent [-] (default 1.30, recorded as assumed; the start of the
        search with ``fit_kappa``).
    fit_kappa : bool
        Search κ within :data:`KAPPA_BOUNDS` (bounded 1-D search on the weighted residual);
        kept only if the data decide it (``UnfiredFit.kappa_fitted``).
    m_osc : float, optional
        Known oscillating mass per cylinder [kg] (fixed instead of fitted).
    friction_degree : int
        Degree d [-] of T_f(ω) (0: a constant drag; 2: c0 + c1 ω + c2 ω²).
    speed_limits : (float, float), optional
        Fit only where the window-mean speed lies within (low, high) [rad/s]. Default: from
        the top down to the first window whose lowest edge speed is below half its mean
        (the engine nearly stalls at each compression; leakage then matters).
    ivc_deg, evo_deg : float
        Valve events [deg own angle] of the gas model (default BDC, −180 and 180).
    crankcase_pressure : float, optional
        p_0 [Pa] (default the geometry's ``crankcase_pressure``, else the intake pressure).
    min_windows_per_parameter : float
        Windows [-] demanded per unknown (3).
    min_relative_span : float
        Smallest speed span [-] relative to the top speed for ``friction_degree ≥ 1`` (0.2).
    file, channel : str
        Named in error messages.

    Returns
    -------
    UnfiredFit
        J_rot [kg m²], m_osc [kg], T_f coefficients [N m, …], their 1-σ, residual [N m],
        speed range [rad/s], windows and everything assumed (``used``).

    Raises
    ------
    vsensor.errors.DataError
        Mismatched or too few edges, angles not increasing, too few windows for the
        unknowns, too small a speed span.
    vsensor.errors.VsensorError
        Neither or both of ``edge_angle`` and ``wheel``; a non-positive or unresolved
        J_rot or m_osc; a gas-torque signal too weak against the noise; κ bounds violated.
    """
    t = np.asarray(edge_times, float)
    if (edge_angle is None) == (wheel is None):
        raise VsensorError("identify_unfired needs the edge angles: give edge_angle= (rad, engine "
                           "frame) or wheel= (its gap placed in the engine frame), not both")
    if wheel is not None:
        th = edge_angles_from_times(t, wheel, reference_deg=reference_deg, file=file, channel=channel)
    else:
        th = np.asarray(edge_angle, float)
    if t.shape != th.shape or t.ndim != 1:
        raise DataError(file, channel, f"edge times and angles differ in shape: {t.shape}, {th.shape}")
    if t.size < 20 or np.any(np.diff(th) <= 0) or np.any(np.diff(t) <= 0):
        raise DataError(file, channel, "needs at least 20 edges with strictly increasing times and angles")
    tdc, n_cyl = _geometry_facts(geometry)
    p_im = ATMOSPHERE if intake_pressure is None else float(intake_pressure)
    k0 = 1.30 if kappa is None else float(kappa)
    p0 = _p0(geometry, p_im, crankcase_pressure)
    if not p_im > 0:
        raise VsensorError(f"intake_pressure must be positive, got {p_im!r} Pa")
    if fit_kappa and not KAPPA_BOUNDS[0] <= k0 <= KAPPA_BOUNDS[1]:
        raise VsensorError(f"kappa start {k0:.3g} outside the search bounds {KAPPA_BOUNDS}")
    if not 1.0 < k0 < 1.7:
        raise VsensorError(f"kappa {k0:.3g} is not a polytropic exponent of air (1.0-1.7)")

    om, ints_all, good_all = _speeds(t, th)
    if not (np.all(np.isfinite(om)) and np.all(om > 0)
            and all(np.all(np.isfinite(x)) for x in ints_all)):
        raise DataError(file, channel, "the speed from the edge times is not positive and finite "
                                       "everywhere: a timer too coarse for the tooth pitch, or lost edges")
    period = 4 * math.pi / n_cyl
    # windows: gas-torque periods from the first edge
    widx = np.floor((th - th[0]) / period).astype(int)
    n_full = int(widx[-1])  # the last, incomplete window is dropped
    wmean = np.array([np.mean(om[widx == w]) for w in range(n_full)])
    wmin = np.array([np.min(om[widx == w]) for w in range(n_full)])
    if speed_limits is not None:
        lo, hi = (float(x) for x in speed_limits)
        ok = (wmean >= lo) & (wmean <= hi)
        limits_used = (lo, hi)
    else:
        ok = np.ones(n_full, bool)
        bad = np.flatnonzero(wmin < 0.5 * wmean)
        if bad.size:
            ok[bad[0]:] = False
        limits_used = "default: down to the first window whose lowest speed < 0.5 x its mean"
    sel = np.flatnonzero(ok)
    if sel.size == 0:
        raise DataError(file, channel, "no complete gas-torque window within the speed limits")
    # one contiguous stretch: the longest run of accepted windows
    runs = np.split(sel, np.flatnonzero(np.diff(sel) > 1) + 1)
    run = max(runs, key=len)
    keep = (widx >= run[0]) & (widx <= run[-1])
    t_k, th_k, om_k = t[keep], th[keep], om[keep]
    ints = [x[keep[:-1] & keep[1:]] for x in ints_all]
    good = good_all[keep]
    n_win = len(run)
    w_lo, w_hi = float(wmean[run].min()), float(wmean[run].max())

    d = int(friction_degree)
    if d < 0:
        raise VsensorError(f"friction_degree must be >= 0, got {d}")
    n_par = 1 + (m_osc is None) + (d + 1) + 1
    need = int(math.ceil(min_windows_per_parameter * n_par))
    if n_win < need:
        raise DataError(file, channel,
                        f"{n_win} gas-torque windows (720/{n_cyl} deg each, {n_win / (n_cyl / 2):.1f} "
                        f"revolutions) in {w_lo:.3g}-{w_hi:.3g} rad/s: too few for {n_par} unknowns "
                        f"(J, {'m_osc, ' if m_osc is None else ''}{d + 1} friction coefficients, the "
                        f"initial energy); needs at least {need} (a longer record or fewer unknowns: "
                        f"m_osc=, friction_degree=)")
    if d >= 1 and (w_hi - w_lo) < min_relative_span * w_hi:
        raise DataError(file, channel,
                        f"the record spans {w_lo:.3g}-{w_hi:.3g} rad/s, {100 * (w_hi - w_lo) / w_hi:.0f} % "
                        f"of its top speed: friction in omega^{d} needs a span of at least "
                        f"{100 * min_relative_span:.0f} % (a longer run-down; friction_degree=0 is safe only "
                        "where the drag is nearly constant: a drag varying by 13 % over the stretch "
                        "biased J by 36 % in a test)")

    # rows: edges; columns: J_rot, m_osc, c_j, C
    e = 0.5 * om_k**2
    S = np.sum(piston_velocity(cylinder_angles(th_k, geometry), geometry) ** 2, axis=0)
    dth = np.diff(th_k)
    cols = [e]
    if m_osc is None:
        cols.append(S * e)
    if d > 2:
        raise VsensorError(f"friction_degree must be 0, 1 or 2, got {d}")
    for j in range(d + 1):
        cols.append(np.concatenate([[0.0], np.cumsum(ints[j])]))
    cols.append(np.ones_like(e))
    A = np.column_stack(cols)
    # weight ∝ 1/σ_e, σ_e ∝ ω³ (timer quantisation); edges next to a gap left out
    wts = np.where(good, (w_lo / om_k) ** 3, 0.0)

    def fit_for(kap):
        gw = _GasWork(geometry, p_im, kap, ivc_deg, evo_deg, p0)
        y = gw(th_k) - gw(th_k[0])
        if m_osc is not None:
            y = y - float(m_osc) * S * e
        x, r, Aw, scale = _solve(A, y, wts)
        return x, r, Aw, scale, gw

    def wrss(kap):
        r = fit_for(kap)[1]
        return float(np.sum((r * wts) ** 2))

    kap = k0
    kappa_fitted = False
    kappa_sigma = float("nan")
    kappa_how = "assumed (default 1.30)" if kappa is None else "given"
    if fit_kappa:
        res = minimize_scalar(wrss, bounds=KAPPA_BOUNDS, method="bounded", options={"xatol": 1e-4})
        kb = float(res.x)
        h = 0.005
        f0, fm, fp = wrss(kb), wrss(kb - h), wrss(kb + h)
        curv = (fp - 2 * f0 + fm) / h**2
        s2 = f0 / max(A.shape[0] - n_par - 1, 1)
        kappa_sigma = math.sqrt(2 * s2 / curv) if curv > 0 else float("inf")
        interior = KAPPA_BOUNDS[0] + 0.01 < kb < KAPPA_BOUNDS[1] - 0.01
        if interior and kappa_sigma < 0.03:
            kap, kappa_fitted = kb, True
            kappa_how = f"fitted (outer search {KAPPA_BOUNDS}, 1-sigma {kappa_sigma:.3f})"
        else:
            kappa_how += (f"; the search did not decide it (optimum {kb:.3f}, profile 1-sigma "
                          f"{kappa_sigma:.3g})")

    x, r, Aw, scale, gw = fit_for(kap)
    dof = int(np.count_nonzero(wts)) - n_par
    rw = (r * wts)[wts > 0]
    s2 = float(np.sum(rw**2)) / dof
    rho = float(np.sum(rw[1:] * rw[:-1]) / np.sum(rw**2)) if rw.size > 2 else 0.0
    infl = (1 + rho) / (1 - rho) if 0 < rho < 0.99 else (100.0 if rho >= 0.99 else 1.0)
    An = Aw / scale
    cov = np.linalg.pinv(An.T @ An) * s2 * infl / np.outer(scale, scale)
    cov = cov[:-1, :-1]  # drop the initial energy C
    sig = np.sqrt(np.diag(cov))
    J = float(x[0])
    m = float(x[1]) if m_osc is None else float(m_osc)
    c = np.asarray(x[1 + (m_osc is None): -1], float)
    sJ = float(sig[0])
    sm = float(sig[1]) if m_osc is None else 0.0
    sc = sig[1 + (m_osc is None):]

    # torque residual over ≈ quarter-period intervals
    step = max(1, int(round(0.25 * period / float(np.median(dth)))))
    idx = np.flatnonzero(good)[::step]
    tq_res = np.diff(r[idx]) / np.diff(th_k[idx])
    rms = float(np.sqrt(np.mean(tq_res**2))) if tq_res.size else float("nan")
    amp = gw.amplitude

    where = f"{n_win} windows, {w_lo:.3g}-{w_hi:.3g} rad/s"
    if not J > 0:
        raise VsensorError(f"the unfired record gives a non-positive inertia ({J:.3g} kg m^2; {where}): "
                           "check the angle frame (TDC of cylinder 1 at 0), the geometry and the record")
    if not J > 3 * sJ:
        raise VsensorError(f"the gas-torque signal is too weak against the noise: J = {J:.3g} +- "
                           f"{sJ:.2g} kg m^2 (below 3 sigma; {where}); a longer or slower record, "
                           "a finer timer")
    if m_osc is None and not m > 0:
        raise VsensorError(f"the unfired record gives a non-positive oscillating mass ({m:.3g} kg; "
                           f"{where}): give m_osc= (piston + rod share) or check the record")
    if m_osc is None and not m > 2 * sm:
        raise VsensorError(f"the oscillating mass is not resolved: {m:.3g} +- {sm:.2g} kg ({where}); "
                           "give m_osc= (piston + rod share) to fix it")

    # how the assumed κ moves the answer; a fitted κ's profile 1-σ enters the covariance
    xk = fit_for(kap + 0.01)[0]
    w_mid = 0.5 * (w_lo + w_hi)
    ck = np.asarray(xk[1 + (m_osc is None): -1], float)
    sens = {"inertia": float((xk[0] - J) / 0.01),
            "m_osc": float((xk[1] - m) / 0.01) if m_osc is None else 0.0,
            "friction_mid": float((np.polynomial.polynomial.polyval(w_mid, ck)
                                   - np.polynomial.polynomial.polyval(w_mid, c)) / 0.01)}
    if kappa_fitted:
        g = (xk[:-1] - x[:-1]) / 0.01
        cov = cov + np.outer(g, g) * kappa_sigma**2
        sig = np.sqrt(np.diag(cov))
        sJ = float(sig[0])
        sm = float(sig[1]) if m_osc is None else 0.0
        sc = sig[1 + (m_osc is None):]
    s_mean = float(np.mean(np.sum(piston_velocity(cylinder_angles(gw.grid, geometry), geometry) ** 2,
                                  axis=0)))
    used = {
        "intake_pressure_pa": p_im,
        "intake_pressure": "assumed (1 atm, engine off)" if intake_pressure is None else "given",
        "crankcase_pressure_pa": p0,
        "kappa": kap,
        "kappa_source": kappa_how,
        "ivc_deg": float(ivc_deg),
        "evo_deg": float(evo_deg),
        "valve_events": "assumed (BDC)" if (ivc_deg, evo_deg) == (-180.0, 180.0) else "given",
        "geometry": type(geometry).__name__ + (f" {geometry.name!r}" if hasattr(geometry, "name") else ""),
        "n_cyl": n_cyl,
        "tdc_deg": [float(x) for x in np.degrees(tdc)],
        "m_osc": "fitted" if m_osc is None else f"given {float(m_osc):.4g} kg",
        "friction_degree": d,
        "speed_limits": limits_used,
        "weights": "(omega_low/omega)^3 per edge (timer quantisation)",
        "angles": "wheel" if wheel is not None else "edge_angle",
        "residual_autocorrelation": rho,
    }
    return UnfiredFit(
        inertia=J, m_osc=m, coefficients=c, inertia_sigma=sJ, m_osc_sigma=sm,
        coefficients_sigma=np.asarray(sc, float), covariance=cov,
        mean_inertia=J + m * s_mean, kappa=float(kap), kappa_fitted=kappa_fitted,
        kappa_sigma=float(kappa_sigma), kappa_sensitivity=sens, rms_residual=rms,
        relative_residual=rms / amp if amp > 0 else float("nan"), gas_torque_amplitude=amp,
        omega_range=(w_lo, w_hi), n_windows=n_win,
        n_revolutions=float((th_k[-1] - th_k[0]) / (2 * math.pi)), n_parameters=n_par, used=used)
