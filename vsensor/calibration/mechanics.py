"""Mechanical self-calibration of the engine + load-side chain from bench data (beyond the
thesis, whose crankshaft model of §2.4 takes the mechanical parameters as known).

The uncertain mechanical parameters (shaft stiffness scale, damper stiffness and damping,
shaft material damping, flywheel inertia, coupling stiffness and damping, dyno inertia) are
identified jointly over several working points, together with every working point's own
combustion parameters (:class:`vsensor.estimators.combustion.Problem`): one working point
alone cannot separate stiffness from inertia (a mode's frequency depends on their ratio),
several speeds put the excitation orders at different places relative to the modes. With
``use_transducers`` the measured cylinders act as a known input (strong residuals).

Parameterisation: log factors v_k relative to the base engine, value = base · exp(v_k),
with a weak prior v_k ~ N(0, σ²), σ = ``sigma_log`` (the data-sheet values are believed within
tens of per cent). Joint least squares over the working points. The Jacobian is
block-arrow shaped: each working point's combustion block (its own parameters only) and
the dense mechanics columns (forward differences), the points coupled only through those
columns. The default solver (``solver="schur"``, :func:`_joint_schur`) exploits that: a
Levenberg–Marquardt iteration whose normal equations are reduced to the mechanics by the
Schur complement of the per-point blocks, so an iteration costs O(points) — small solves
per point and one of the size of the mechanics — where the dense trust-region solve
(``solver="dense"``, :func:`scipy.optimize.least_squares` on the whole Jacobian, kept as
the reference) grows with the cube of the points. 1-σ of the log factors from s²(JᵀJ)⁻¹
as in the estimator (its blocks from the same Schur complement).

The Levenberg–Marquardt iteration can stall where the cost is not smooth: on noise-free
data the Wiebe trace's kink (a start of combustion with a shape below 1 crossing a grid
sample) makes a wall the iteration creeps along with an ever smaller trust region. A stall
is detected from the gradient, made dimensionless as the largest cosine between the
residual and a Jacobian column (0 at an interior minimum): it stays above
:data:`STALL_COSINE` while the cost no longer falls (by less than :data:`STALL_DECREASE`
over :data:`STALL_EVALUATIONS` evaluations), or the iteration stops with it above. The
dense solver then makes the result from the same start, and the result says so
(``MechanicsCalibration.solver``, a ``solver_fallback`` quality flag and a
:class:`CalibrationWarning`).

The mean loss torque is fitted per working point (speed dependent); a single factor on the
friction model's coefficients (Eq. 4.2–4.4) is then fitted to those by least squares and
written into the calibrated engine.

The per-point loss torques are also fitted as a **loss map** over speed and load
(:func:`fit_loss_map`, ``T_loss = a + b ω + c ω² + d T_brake``, as many terms as the points
support), which ``vsensor calibrate`` writes into the engine file and the combustion fit
then takes as its loss-torque prior (:func:`vsensor.estimators.combustion.loss_map_prior`).

Entry points: :func:`calibrate_mechanics` (the joint fit, returning a
:class:`MechanicsCalibration`), :func:`fit_loss_map` and :func:`apply_factors` (an engine
with given factors).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares

from vsensor.errors import VsensorError
from vsensor.estimators.combustion import LOSS_MAP_TERMS, FitOptions, Problem, nominal_loss_torque
from vsensor.models.crankshaft import TorsionalModel
from vsensor.models.torques import friction_torque
from vsensor.spec import EngineSpec, LoadSide, engine_with_load

__all__ = ["MECH_PARAMS", "LOAD_PARAMS", "LOSS_MAP_ORDER", "MechanicsCalibration", "apply_factors", "calibrate_mechanics",
           "minimal_load_side",
           "fit_loss_map", "loss_map_size", "CalibrationWarning", "STALL_COSINE", "STALL_DECREASE",
           "STALL_EVALUATIONS"]

#: The identifiable mechanical parameters (log factors), in vector order.
MECH_PARAMS = ("stiffness_scale", "damper_stiffness", "damper_damping", "coupling_stiffness",
               "coupling_damping", "dyno_inertia", "flywheel_inertia", "shaft_damping")

#: The parameters of :data:`MECH_PARAMS` (and the extra scalable ones) that belong to the load
#: side; an engine described without one identifies only the others.
LOAD_PARAMS = ("coupling_stiffness", "coupling_damping", "dyno_inertia", "coupling_inertia", "shaft_stiffness")

#: The Schur iteration has stalled (or stopped short of a minimum) while the residual keeps more
#: than this cosine [-] with the Jacobian column of a parameter free to move (converged fits
#: end below 1e-3, a stall at a kink near 0.5).
STALL_COSINE = 0.1
#: ... and the cost fell by less than this fraction [-] over the last :data:`STALL_EVALUATIONS`.
STALL_DECREASE = 0.01
#: The number of residual evaluations [-] over which a stall's cost decrease is judged.
STALL_EVALUATIONS = 6


class CalibrationWarning(UserWarning):
    """The joint calibration fell back to the dense solver (the result says why)."""


def minimal_load_side(spec: EngineSpec, coupling_hz: float, inertia_ratio: float = 1.0,
                      damping_ratio: float = 0.1, absolute_hz: float = 1.0) -> LoadSide:
    """A minimal load side for an engine described without one, scaled to the engine (beyond
    the thesis): a flexible coupling and one driven inertia, the start of its identification.

    Whatever the flywheel drives — a dynamometer through a rubber coupling, a gearbox, a
    generator — its lowest mode is the engine's rigid rotation against the driven inertia
    through the coupling. The half and low integer orders that separate the cylinders sit
    near it at some speed, so the shaft ending at the flywheel misreads them there. The
    minimal description of that mode: the driven inertia J_d = ``inertia_ratio`` · J_e (J_e
    the engine's rigid inertia, :attr:`vsensor.spec.EngineSpec.rotating_inertia`), the
    intermediate flange J_f of 5 % of the flywheel's inertia on a shaft 50 × stiffer than the
    coupling (far above the coupling mode, so that flange and driven inertia move as one
    there), the coupling stiffness that puts the two-inertia mode at ``coupling_hz``,

        k = (2π f_c)² J_eq,   J_eq = J_e (J_d + J_f) / (J_e + J_d + J_f),

    its damping c = 2 ζ √(k J_eq) (ζ = ``damping_ratio``), and an absolute damping
    J_d · 2π ``absolute_hz`` on the driven inertia (a speed controller's or a driveline's,
    no integral action). Every value is a start for
    :func:`calibrate_mechanics`, which identifies the coupling's stiffness and damping and
    the driven inertia (:data:`LOAD_PARAMS`); none comes from a particular test cell.

    Parameters
    ----------
    spec : EngineSpec
        The engine (inertias [kg m²]).
    coupling_hz : float
        The coupling mode's start frequency f_c [Hz], > 0.
    inertia_ratio : float
        Driven inertia over the engine's rigid inertia [-], > 0.
    damping_ratio : float
        The coupling mode's damping ratio ζ [-], ≥ 0.
    absolute_hz : float
        Absolute damping of the driven inertia as a corner frequency [Hz], ≥ 0.

    Returns
    -------
    vsensor.spec.LoadSide
        Stiffnesses [N m/rad], dampings [N m s/rad], inertias [kg m²]; ``kp = ki = 0``.

    Raises
    ------
    vsensor.errors.VsensorError
        A frequency or ratio out of its range.
    """
    if not (coupling_hz > 0 and inertia_ratio > 0 and damping_ratio >= 0 and absolute_hz >= 0) or not all(
            math.isfinite(x) for x in (coupling_hz, inertia_ratio, damping_ratio, absolute_hz)):
        raise VsensorError(f"minimal_load_side: coupling_hz {coupling_hz!r} and inertia_ratio {inertia_ratio!r} "
                           f"must be > 0, damping_ratio {damping_ratio!r} and absolute_hz {absolute_hz!r} >= 0")
    je = float(spec.rotating_inertia)
    jd = float(inertia_ratio) * je
    jf = 0.05 * float(spec.flywheel_inertia)
    jeq = je * (jd + jf) / (je + jd + jf)
    k = (2.0 * math.pi * float(coupling_hz)) ** 2 * jeq
    return LoadSide(coupling_stiffness=k, coupling_damping=2.0 * float(damping_ratio) * math.sqrt(k * jeq),
                    coupling_inertia=jf, shaft_stiffness=50.0 * k,
                    shaft_damping=0.0, dyno_inertia=jd, dyno_damping=2.0 * math.pi * float(absolute_hz) * jd,
                    kp=0.0, ki=0.0)


def apply_factors(spec: EngineSpec, names, v) -> EngineSpec:
    """An engine with the named mechanical parameters multiplied by exp(v).

    ``stiffness_scale`` scales the shaft sections (elements 1…, not the damper),
    ``shaft_damping`` their relative damping, ``damper_*`` element 0, ``flywheel_inertia``
    the flywheel node, the others the load side's fields of the same name.

    Parameters
    ----------
    spec : vsensor.spec.EngineSpec
        Base engine (without a load side: the DC13 preset gets its data sheet's, any other engine
        keeps none and only its own parameters are scaled).
    names : sequence of str
        Parameters to scale (of :data:`MECH_PARAMS`, or the load side's
        ``coupling_inertia`` and ``shaft_stiffness``).
    v : sequence of float
        Log factor [-] of each named parameter.

    Returns
    -------
    vsensor.spec.EngineSpec
        The scaled engine, with its load side.

    Raises
    ------
    vsensor.errors.VsensorError
        An unknown parameter name.
    """
    spec, _ = engine_with_load(spec)
    k = list(spec.stiffness)
    c = list(spec.relative_damping)
    kw, lkw = {}, {}
    for name, val in zip(names, v):
        f = math.exp(float(val))
        if name == "stiffness_scale":
            k[1:] = [x * f for x in k[1:]]
        elif name == "shaft_damping":
            c[1:] = [x * f for x in c[1:]]
        elif name == "damper_stiffness":
            k[0] *= f
        elif name == "damper_damping":
            c[0] *= f
        elif name == "flywheel_inertia":
            kw["flywheel_inertia"] = spec.flywheel_inertia * f
        elif name in LOAD_PARAMS:
            if spec.load is None:
                raise VsensorError(f"mechanical parameter {name!r} belongs to the load side, which this "
                                   "engine description does not have")
            lkw[name] = getattr(spec.load, name) * f
        else:
            raise VsensorError(f"unknown mechanical parameter {name!r}: one of {', '.join(MECH_PARAMS)}")
    if lkw:
        kw["load"] = dataclasses.replace(spec.load, **lkw)
    return spec.replace(stiffness=tuple(k), relative_damping=tuple(c), **kw)


@dataclass
class MechanicsCalibration:
    """Result of :func:`calibrate_mechanics`.

    Attributes
    ----------
    engine : vsensor.spec.EngineSpec
        The calibrated engine: mechanical factors applied, with its load side and the
        friction factor on the friction model's coefficients.
    names : tuple of str
        The identified parameters (:data:`MECH_PARAMS`), in the order of ``v``.
    v : ndarray, shape (P,)
        Log factor [-] of each parameter (value = base · exp(v)).
    sigma_log : ndarray, shape (P,)
        1-σ [-] of each log factor.
    loss_torques : list of float
        Fitted mean loss torque [N m] of each working point.
    friction_factor : float
        Factor [-] on the friction MEP coefficients (Eq. 4.2–4.4), clipped to 0.5…2.
    cost : float
        Final cost ½‖r‖² [-] of the joint least squares (weighted residuals and prior).
    nfev : int
        Residual evaluations [-] the least squares used.
    rpms : list of float
        Mean speed [rpm] of each working point.
    brake_torques : list of float
        Mean brake torque [N m] of each working point.
    oil_degC : list of float
        Mean oil temperature [°C] of each working point.
    loss_sigmas : list of float
        1-σ [N m] of each fitted loss torque (from the joint fit's covariance).
    solver : str
        The solver that produced the result: ``"schur"`` or ``"dense"`` (asked for, or the
        fallback after a stalled Schur iteration).
    quality : list of dict
        Quality flags ``{"flag", "detail"}``: ``solver_fallback`` when the Schur iteration
        stalled and the dense solver made the result (the detail says why).
    """

    engine: EngineSpec
    names: tuple
    v: np.ndarray
    sigma_log: np.ndarray
    loss_torques: list
    friction_factor: float
    cost: float
    nfev: int
    rpms: list = dataclasses.field(default_factory=list)
    brake_torques: list = dataclasses.field(default_factory=list)
    oil_degC: list = dataclasses.field(default_factory=list)
    loss_sigmas: list = dataclasses.field(default_factory=list)
    solver: str = "schur"
    quality: list = dataclasses.field(default_factory=list)

    def loss_map(self) -> dict | None:
        """The per-point loss torques fitted over speed and brake torque (:func:`fit_loss_map`).

        Returns
        -------
        dict or None
            The map as an engine file stores it (``identified.loss_map``: terms,
            coefficients [N m per regressor unit] with 1-σ, ranges [rpm, N m, °C], residual
            [N m], points), or None with fewer than two working points.
        """
        if len(self.rpms) < 2 or len(self.rpms) != len(self.loss_torques):
            return None
        return fit_loss_map(self.rpms, self.brake_torques, self.loss_torques, oil_degC=self.oil_degC or None,
                            point_sigma=self.loss_sigmas or None)

    def factors(self) -> dict:
        """The identified factors by name.

        Returns
        -------
        dict[str, (float, float)]
            {name: (factor exp(v) [-], 1-σ of its log [-])}.
        """
        return {n: (float(math.exp(x)), float(s)) for n, x, s in zip(self.names, self.v, self.sigma_log)}


def calibrate_mechanics(measurements, spec: EngineSpec, opt: FitOptions = FitOptions(), names=MECH_PARAMS,
                        sigma_log: float = 0.3, max_nfev: int = 40, low_band: float = 0.6,
                        solver: str = "schur") -> MechanicsCalibration:
    """Identify the mechanical parameters ``names`` jointly over several working points.

    Parameters
    ----------
    measurements : list of vsensor.estimators.combustion.Measurement
        One per bench file (:func:`vsensor.estimators.combustion.measure`).
    spec : EngineSpec
        Base engine (its load side, or the DC13 data sheet's if it has none).
    opt : FitOptions
        ``opt.use_transducers`` selects calibration with or without the transducers.
    names : tuple of str
        Parameters to identify (subset of :data:`MECH_PARAMS`).
    sigma_log : float
        Prior spread of every log factor [-].
    max_nfev : int
        Most residual evaluations [-] of the joint least squares.
    low_band : float
        The start's per-point fits use harmonics below ``low_band`` × the first torsional
        mode [Hz] of the base engine.
    solver : {"schur", "dense"}
        The joint least squares: ``"schur"`` (default) the Levenberg–Marquardt iteration on
        the block-arrow normal equations (:func:`_joint_schur`, linear in the points);
        ``"dense"`` :func:`scipy.optimize.least_squares` on the whole Jacobian (the
        previous implementation, kept as the reference). Where the Schur iteration stalls
        (module docstring) the dense solver makes the result from the same start, with up
        to ``max_nfev`` evaluations of its own.

    Returns
    -------
    MechanicsCalibration
        The calibrated engine, the log factors [-] with their 1-σ, the per-point loss
        torques [N m] and the friction factor [-]; ``solver`` the solver that produced them
        and ``quality`` a ``solver_fallback`` flag if that was the fallback.

    Raises
    ------
    vsensor.errors.VsensorError
        No measurement, an unknown parameter name or solver.

    Warns
    -----
    CalibrationWarning
        The Schur iteration stalled and the dense solver made the result.
    """
    if not measurements:
        raise VsensorError("calibrate_mechanics needs at least one measurement")
    if solver not in ("schur", "dense"):
        raise VsensorError(f"unknown joint solver {solver!r}: 'schur' or 'dense'")
    base, _ = engine_with_load(spec)
    # without a load side the shaft ends at the flywheel: only the engine's own parameters
    names = tuple(n for n in names if base.load is not None or n not in LOAD_PARAMS)
    if not names:
        raise VsensorError("no mechanical parameter left to identify: every one asked for belongs to the "
                           "load side, which this engine description does not have")
    nm = len(names)
    opt = dataclasses.replace(opt, uncertainty=False)
    probs = [Problem(m, base, opt) for m in measurements]
    # start: per-working-point fits on the harmonics well below the first torsional mode
    # (where a stiffness error barely matters), then refined on all harmonics (a fit on all
    # harmonics with wrong mechanics lands in a distant local minimum near the mode)
    f1 = TorsionalModel(base, with_load=base.load is not None).modes().frequencies_hz
    f1 = float(f1[f1 > 50.0][0])
    low = dataclasses.replace(opt, f_max_hz=low_band * f1)
    xs = [Problem(m, base, low).solve().x for m in measurements]
    sizes = [x.size for x in xs]
    lo = np.concatenate([np.full(nm, -1.5)] + [p.bounds()[0] for p in probs])
    hi = np.concatenate([np.full(nm, 1.5)] + [p.bounds()[1] for p in probs])

    def split(X):
        out, k = [], nm
        for s in sizes:
            out.append(X[k:k + s])
            k += s
        return X[:nm], out

    def set_engine(v):
        eng = apply_factors(base, names, v)
        for p in probs:
            p.set_engine(eng)

    def fun(X):
        v, parts = split(X)
        set_engine(v)
        return np.concatenate([p.residual(x) for p, x in zip(probs, parts)] + [v / sigma_log])

    def jac(X):
        v, parts = split(X)
        set_engine(v)
        blocks = [p.jacobian(x) for p, x in zip(probs, parts)]
        r0 = np.concatenate([p.residual(x) for p, x in zip(probs, parts)])
        nr = r0.size
        Jm = np.zeros((nr + nm, X.size))
        row, col = 0, nm
        for b in blocks:
            Jm[row:row + b.shape[0], col:col + b.shape[1]] = b
            row += b.shape[0]
            col += b.shape[1]
        for j in range(nm):
            v2 = v.copy()
            v2[j] += 1e-4
            set_engine(v2)
            Jm[:nr, j] = (np.concatenate([p.residual(x) for p, x in zip(probs, parts)]) - r0) / 1e-4
        set_engine(v)
        Jm[nr:, :nm] = np.eye(nm) / sigma_log
        return Jm

    X0 = np.clip(np.concatenate([np.zeros(nm)] + xs), lo + 1e-9, hi - 1e-9)
    quality, nfev_schur = [], 0
    if solver == "schur":
        X, cost, nfev, n_res, cov_diag, stall = _joint_schur(probs, set_engine, X0, lo, hi, nm, sizes, sigma_log,
                                                             max_nfev, xtol=1e-6, ftol=1e-8)
        if stall is not None:  # fall back to the dense trust region from the same start
            detail = (f"the block-arrow Levenberg-Marquardt iteration {stall} after {nfev} residual evaluations "
                      f"(cost {cost:.6g}); the dense trust-region solver (solver='dense') made the result from "
                      "the same start")
            quality.append({"flag": "solver_fallback", "detail": detail})
            warnings.warn(f"calibrate_mechanics: {detail}", CalibrationWarning, stacklevel=2)
            solver, nfev_schur = "dense", nfev
    if solver == "dense":
        sol = least_squares(fun, X0, jac=jac, bounds=(lo, hi), x_scale="jac", max_nfev=max_nfev, xtol=1e-6,
                            ftol=1e-8)
        X, cost, nfev, n_res = sol.x, float(sol.cost), nfev_schur + int(sol.nfev), sol.fun.size
        cov_diag = np.diag(np.linalg.pinv(sol.jac.T @ sol.jac))
    v, parts = split(X)
    s2 = 2 * cost / max(n_res - X.size, 1)
    cov_diag = cov_diag * s2
    sig = np.sqrt(np.maximum(cov_diag[:nm], 0.0))
    losses = [float(x[-1]) for x in parts]
    ends = nm + np.cumsum(sizes) - 1
    loss_sig = [float(math.sqrt(max(cov_diag[k], 0.0))) for k in ends]
    # one factor on the friction MEP coefficients (Eq. 4.2-4.4) so the nominal loss model
    # meets the fitted loss torques (least squares over the working points)
    eng = apply_factors(base, names, v)
    fr = np.array([float(friction_torque(m.rpm, m.oil_degC, eng)) for m in measurements])
    aux = np.array([nominal_loss_torque(m.rpm, m.oil_degC, eng) for m in measurements]) - fr
    target = np.asarray(losses) - aux
    ff = float(np.clip(fr @ target / (fr @ fr), 0.5, 2.0))
    f = eng.friction
    eng = eng.replace(friction=dataclasses.replace(
        f, crank=tuple(ff * x for x in f.crank), piston=tuple(ff * x for x in f.piston),
        valve=tuple(ff * x for x in f.valve)), name=eng.name + " (calibrated)")
    return MechanicsCalibration(engine=eng, names=names, v=v, sigma_log=sig, loss_torques=losses,
                                friction_factor=ff, cost=float(cost), nfev=int(nfev),
                                rpms=[float(m.rpm) for m in measurements],
                                brake_torques=[float(m.brake_torque) for m in measurements],
                                oil_degC=[float(m.oil_degC) for m in measurements], loss_sigmas=loss_sig,
                                solver=solver, quality=quality)


def _joint_schur(probs, set_engine, X0, lo, hi, nm: int, sizes, sigma_log: float, max_nfev: int,
                 xtol: float = 1e-6, ftol: float = 1e-8):
    """The joint least squares of :func:`calibrate_mechanics` by a trust-region
    Levenberg–Marquardt iteration (Moré 1978) that exploits its block-arrow Jacobian.

    X = [v (nm mechanics log factors); x_1; …; x_n (each point's own parameters)]; the
    residual is [r_1(v, x_1); …; r_n(v, x_n); v / σ]. The Jacobian has the point's own
    block J_i = ∂r_i/∂x_i (:meth:`~vsensor.estimators.combustion.Problem.jacobian`) and
    the mechanics columns W_i = ∂r_i/∂v (forward differences); the points are coupled only
    through v. Each iteration compresses every point's [J_i W_i r_i] by a QR factorisation
    to a square triangle; a damped step min ‖J s + r‖² + λ‖D s‖² (D the columns' norms,
    their running maximum, as ``x_scale="jac"``) eliminates each point's s_i by a small QR
    of its triangle with its damping rows — the Schur complement in orthogonal form, as
    stable as a QR of the whole Jacobian — leaves a least squares in s_v of the mechanics'
    size, and back-substitutes s_i. An iteration costs O(points): no factorisation of the
    whole Jacobian. λ makes ‖D s‖ meet the trust radius, which follows the ratio of the
    actual to the predicted decrease; the trust region is shaped by the columns' norms and,
    as in scipy's ``trf``, by each variable's distance to the bound it moves towards
    (Coleman–Li); the step is projected strictly inside the bounds. It stops when the
    actual and predicted decreases fall below ``ftol`` (relative to the cost), the step
    below ``xtol`` (relative to X), or after ``max_nfev`` residual evaluations.

    Parameters
    ----------
    probs : list of vsensor.estimators.combustion.Problem
        One per working point.
    set_engine : callable
        ``set_engine(v)`` puts the engine with the log factors v [-] into every problem.
    X0 : ndarray, shape (nm + Σ sizes,)
        The start, inside the bounds (log factors [-], then each point's parameters).
    lo, hi : ndarray
        The bounds, same shape.
    nm : int
        Number of mechanics log factors [-].
    sizes : sequence of int
        Each point's number of parameters [-].
    sigma_log : float
        Prior 1-σ of every log factor [-].
    max_nfev : int
        Most residual evaluations [-] (each evaluates every point once).
    xtol, ftol : float
        Relative step and cost tolerances [-].

    Returns
    -------
    X : ndarray
        The solution (same layout as ``X0``).
    cost : float
        ½‖r‖² at X [-].
    nfev : int
        Residual evaluations [-] (the forward differences of W not counted).
    n_res : int
        Number of residuals [-].
    cov_diag : ndarray
        diag((JᵀJ)⁻¹) at X (unscaled by the residual variance), same layout as X [-].
    stall : str or None
        None where the iteration converged; else why X is not a minimum (it stalled, or
        stopped, with the residual's cosine to a free parameter's column above
        :data:`STALL_COSINE`, :func:`_residual_cosine`).
    """
    n_pts = len(probs)
    ends = np.cumsum([nm] + list(sizes))
    sl = [slice(int(ends[i]), int(ends[i + 1])) for i in range(n_pts)]
    prior = np.eye(nm) / sigma_log

    def residuals(X):
        set_engine(X[:nm])
        return [p.residual(X[s]) for p, s in zip(probs, sl)]

    def cost_of(rs, v):
        return 0.5 * (sum(float(r @ r) for r in rs) + float(v @ v) / sigma_log**2)

    def linearise(X, rs):
        """Every point's J_i and W_i, and its [J_i W_i r_i] compressed to a triangle."""
        v = X[:nm]
        Js = [p.jacobian(X[s]) for p, s in zip(probs, sl)]
        Ws = [np.empty((r.size, nm)) for r in rs]
        h = 1e-4
        for j in range(nm):
            v2 = v.copy()
            v2[j] += h
            set_engine(v2)
            for p, s, r, W in zip(probs, sl, rs, Ws):
                W[:, j] = (p.residual(X[s]) - r) / h
        set_engine(v)
        tri = [np.linalg.qr(np.column_stack([J, W, r]), mode="r") for J, W, r in zip(Js, Ws, rs)]
        g = np.concatenate([sum(W.T @ r for W, r in zip(Ws, rs)) + v / sigma_log**2]
                           + [J.T @ r for J, r in zip(Js, rs)])
        col2 = np.concatenate([sum(np.sum(W * W, axis=0) for W in Ws) + 1.0 / sigma_log**2]
                              + [np.sum(J * J, axis=0) for J in Js])
        return Js, Ws, tri, g, col2

    def eliminate(tri, v, d, lam):
        """Each point's damped triangle with its own parameters eliminated: the blocks
        (R_xx, R_xv, r_x) and the rows in v left, stacked with the prior and v's damping."""
        blocks, rows = [], []
        for T, s in zip(tri, sl):
            k = s.stop - s.start
            M = T if lam == 0.0 else np.vstack([T, np.column_stack(
                [np.sqrt(lam) * np.diag(d[s]), np.zeros((k, nm + 1))])])
            R = np.linalg.qr(M, mode="r") if lam != 0.0 else M
            blocks.append((R[:k, :k], R[:k, k:k + nm], R[:k, -1]))
            rows.append(R[k:k + nm, k:])
        rows.append(np.column_stack([prior, v / sigma_log]))
        if lam != 0.0:
            rows.append(np.column_stack([np.sqrt(lam) * np.diag(d[:nm]), np.zeros(nm)]))
        return blocks, np.vstack(rows)

    def solve_step(tri, v, d, lam):
        blocks, Rv = eliminate(tri, v, d, lam)
        sv = np.linalg.lstsq(Rv[:, :nm], -Rv[:, nm], rcond=None)[0]
        parts = [sv]
        for Rxx, Rxv, rx in blocks:
            parts.append(np.linalg.lstsq(Rxx, -(rx + Rxv @ sv), rcond=None)[0] if lam == 0.0 else
                         _solve_upper(Rxx, -(rx + Rxv @ sv)))
        return np.concatenate(parts)

    lo_in, hi_in = lo + 1e-9, hi - 1e-9
    X = np.clip(np.asarray(X0, float), lo_in, hi_in)
    rs = residuals(X)
    cost = cost_of(rs, X[:nm])
    nfev = 1
    d2 = None
    delta = None
    done = False
    stall = None
    accepted = [(nfev, cost)]  # (evaluations, cost) after each accepted step
    while nfev < max_nfev and not done:
        Js, Ws, tri, g, col2 = linearise(X, rs)
        # a stall: the gradient is not small, yet the cost has hardly fallen over the last
        # STALL_EVALUATIONS evaluations (the trust region collapses against a kink)
        past = [(n_, c) for n_, c in accepted if n_ <= nfev - STALL_EVALUATIONS]
        if past and past[-1][1] - cost < STALL_DECREASE * past[-1][1]:
            cos = _residual_cosine(g, col2, cost, X, lo, hi)
            if cos > STALL_COSINE:
                stall = (f"stalled (the cost fell by {100 * (past[-1][1] - cost) / past[-1][1]:.2g} % over the "
                         f"last {nfev - past[-1][0]} evaluations while the residual's cosine to a parameter's "
                         f"column is {cos:.2g} > {STALL_COSINE:g})")
                break
        d2 = np.maximum(col2, 1e-24) if d2 is None else np.maximum(d2, col2)  # running maximum
        # Coleman-Li scaling as scipy's trf: a variable moving towards a bound is scaled by
        # its distance to it, so the steps stay inside and shrink near the bound
        cl = np.where(g < 0, hi - X, np.where(g > 0, X - lo, 1.0))
        d = np.sqrt(d2 / np.maximum(cl, 1e-300))
        if delta is None:
            delta = float(np.linalg.norm(d * X)) or 1.0
        while nfev < max_nfev:
            s = solve_step(tri, X[:nm], d, 0.0)
            if not np.all(np.isfinite(s)) or np.linalg.norm(d * s) > 1.1 * delta:
                lam_lo, lam_hi = 0.0, None  # outside the trust region: damp to its radius
                lam = float(np.linalg.norm(g / d)) / delta
                for _ in range(40):
                    s = solve_step(tri, X[:nm], d, lam)
                    ns = float(np.linalg.norm(d * s))
                    if 0.9 * delta <= ns <= 1.1 * delta:
                        break
                    if ns > delta:
                        lam_lo = lam
                    else:
                        lam_hi = lam
                    lam = 10.0 * lam if lam_hi is None else \
                        (math.sqrt(lam_lo * lam_hi) if lam_lo > 0 else 0.1 * lam_hi)
            step = np.clip(X + s, lo_in, hi_in) - X  # projected, strictly inside as scipy's trf
            Xn = X + step
            rn = residuals(Xn)
            nfev += 1
            cn = cost_of(rn, Xn[:nm])
            # the Gauss-Newton model's decrease for the step taken: -(g.s + |J s|^2 / 2)
            js2 = sum(float(np.sum((J @ step[si] + W @ step[:nm]) ** 2)) for J, W, si in zip(Js, Ws, sl)) \
                + float(step[:nm] @ step[:nm]) / sigma_log**2
            pred = -(float(g @ step) + 0.5 * js2)
            actual = cost - cn
            rho = actual / pred if pred > 0 else -1.0
            ns = float(np.linalg.norm(d * step))
            if rho < 0.25:
                delta = 0.25 * ns
            elif rho > 0.75 and ns >= 0.9 * delta:
                delta = 2.0 * delta
            # the tolerances on the plain step and cost, as scipy's least_squares
            small_x = float(np.linalg.norm(step)) <= xtol * (xtol + float(np.linalg.norm(X)))
            if actual > 0:
                small_f = actual <= ftol * cost and pred <= ftol * cost
                X, rs, cost = Xn, rn, cn
                accepted.append((nfev, cost))
                done = small_f or small_x
                break
            if small_x:
                done = True  # no shorter step lowers the cost: a minimum
                break
    # diag((J^T J)^-1) at the solution from the block triangle R of J (parameters ordered
    # x_1 ... x_n, v): (J^T J)^-1 = R^-1 R^-T, R^-1 = [[R_xx^-1, -R_xx^-1 R_xv R_v^-1], [0, R_v^-1]]
    Js, Ws, tri, g, col2 = linearise(X, rs)
    if stall is None:
        cos = _residual_cosine(g, col2, cost, X, lo, hi)
        if cos > STALL_COSINE:  # stopped (tolerances or max_nfev) where the gradient is not small
            why = f"reached max_nfev = {max_nfev}" if nfev >= max_nfev else "stopped on its tolerances"
            stall = (f"{why} short of a minimum (the residual's cosine to a parameter's column is {cos:.2g} "
                     f"> {STALL_COSINE:g})")
    blocks, Rv = eliminate(tri, X[:nm], None, 0.0)
    Rv_inv = np.linalg.pinv(np.linalg.qr(Rv[:, :nm], mode="r"))
    cov = [np.sum(Rv_inv**2, axis=1)]
    for Rxx, Rxv, _ in blocks:
        Ri = np.linalg.pinv(Rxx)
        T = Ri @ Rxv @ Rv_inv
        cov.append(np.sum(Ri**2, axis=1) + np.sum(T**2, axis=1))
    n_res = sum(r.size for r in rs) + nm
    return X, float(cost), int(nfev), int(n_res), np.concatenate(cov), stall


def _residual_cosine(g, col2, cost: float, X, lo, hi) -> float:
    """The gradient made dimensionless: max_j |g_j| / (‖J_j‖ ‖r‖) over the parameters free
    to move along −g (farther than 1e-6 of their range from the bound it points to): the
    largest cosine [-] between the residual and a Jacobian column (g = Jᵀr, ‖r‖² = 2 cost),
    0 at an interior minimum, 1 where the residual lies along one column.

    Parameters
    ----------
    g : ndarray
        The cost's gradient Jᵀr.
    col2 : ndarray
        The Jacobian columns' squared norms ‖J_j‖².
    cost : float
        ½‖r‖² [-].
    X, lo, hi : ndarray
        The parameters and their bounds.

    Returns
    -------
    float
        The largest cosine [-] (0 with no free parameter or a zero residual).
    """
    room = np.where(g < 0, hi - X, X - lo)
    free = room > 1e-6 * (hi - lo)
    if cost <= 0.0 or not np.any(free):
        return 0.0
    cos = np.abs(g[free]) / (np.sqrt(np.maximum(col2[free], 1e-300)) * math.sqrt(2.0 * cost))
    return float(np.max(cos))


def _solve_upper(R, b):
    """``R⁻¹ b`` for an upper-triangular ``R`` (least squares where it is singular)."""
    try:
        if np.all(np.abs(np.diag(R)) > 1e-300):
            return solve_triangular(R, b)
    except (ValueError, np.linalg.LinAlgError):
        pass
    return np.linalg.lstsq(R, b, rcond=None)[0]


#: The loss map's candidate terms: a constant, the speed, the speed squared (the friction
#: MEP is quadratic in speed, thesis Eq. 4.2-4.4, Heywood 1988 Eq. 13.19) and the brake
#: torque (gas-loaded ring friction grows with load).
LOSS_MAP_ORDER = ("1", "omega", "omega2", "brake_torque")

_TERM_UNITS = {"1": "N m", "omega": "N m/(rad/s)", "omega2": "N m/(rad/s)^2", "brake_torque": "N m/N m"}
_TERM_TEXT = {"1": "a", "omega": "b*omega", "omega2": "c*omega^2", "brake_torque": "d*T_brake"}
_TERM_NAME = {"1": "a", "omega": "b", "omega2": "c", "brake_torque": "d"}


def loss_map_size(n: int) -> int:
    """How many terms a loss map of ``n`` points has: ``n − 1`` for two or three points (one
    degree of freedom for the residual), ``n − 2`` from four on (two, so that the residual
    scale that becomes the prior's 1-σ rests on more than one), at most four.

    Parameters
    ----------
    n : int
        Number of calibrated working points [-].

    Returns
    -------
    int
        Number of terms [-] (0 below two points: no map).
    """
    return 0 if n < 2 else min(len(LOSS_MAP_ORDER), n - 1 if n <= 3 else n - 2)


def fit_loss_map(rpm, brake_torque, loss_torque, oil_degC=None, point_sigma=None, terms=None,
                 cond_max: float = 1e6) -> dict:
    """A loss map: the loss torque [N m] against the speed ω [rad/s] and the brake torque
    [N m], by least squares over calibrated working points.

    Model ``T_loss = a + b ω + c ω² + d T_brake`` with as many terms as the points support
    (:func:`loss_map_size`: 2 points a constant, 3 or 4 points two terms, 5 three, 6 or more
    all four): of the models with that many terms, the constant always among them, the one
    with the smallest residual on the calibrated points; a model whose column-scaled design
    has a condition number above ``cond_max`` (terms the points cannot tell apart, e.g.
    every point at one speed) is not considered.

    Parameters
    ----------
    rpm : sequence of float
        Mean speed [rpm] of each point.
    brake_torque : sequence of float
        Mean brake torque [N m] of each point.
    loss_torque : sequence of float
        Identified mean loss torque [N m] of each point.
    oil_degC : sequence of float, optional
        Oil temperature [°C] of each point (recorded as the map's oil range).
    point_sigma : sequence of float, optional
        1-σ [N m] of each identified loss torque: their RMS is the floor of the prior's 1-σ.
    terms : sequence of str, optional
        The terms to fit (of :data:`LOSS_MAP_ORDER`); default chosen as above.
    cond_max : float
        Largest condition number [-] of the column-scaled design.

    Returns
    -------
    dict
        ``model`` (text), ``terms``, ``coefficients`` {term: name a/b/c/d, value, sigma,
        unit}, ``covariance`` (of the coefficients, their units squared), ``sigma_nm``
        (residual scale s [N m], sqrt(RSS/(n − p))), ``sigma_floor_nm`` [N m],
        ``residual_rms_nm`` [N m], ``dof``, ``speed_range_rpm``, ``brake_torque_range_nm``,
        ``oil_range_degC``, ``points`` (rpm, brake torque [N m], loss torque [N m],
        residual [N m]), ``candidates`` (each model tried and its residual RMS [N m]) and
        ``note``.

    Raises
    ------
    VsensorError
        Fewer than two points, inputs of different lengths or an unknown term.
    """
    rpm = np.asarray(rpm, float)
    tb = np.asarray(brake_torque, float)
    y = np.asarray(loss_torque, float)
    n = y.size
    if n < 2 or rpm.size != n or tb.size != n:
        raise VsensorError(f"a loss map needs two or more points of speed, brake torque and loss torque "
                           f"(got {rpm.size}, {tb.size}, {n})")
    w = rpm * 2 * math.pi / 60.0
    if terms is not None:
        bad = [t for t in terms if t not in LOSS_MAP_TERMS]
        if bad:
            raise VsensorError(f"unknown loss-map terms {bad}: choose from {', '.join(LOSS_MAP_ORDER)}")
        if len(terms) > n:
            raise VsensorError(f"{len(terms)} loss-map terms from {n} points")

    def design(ts):
        return np.column_stack([np.broadcast_to(np.asarray(LOSS_MAP_TERMS[k](w, tb), float), w.shape) for k in ts])

    candidates = []
    if terms is not None:
        chosen = list(terms)
    else:
        p = loss_map_size(n)
        for extra in itertools.combinations(LOSS_MAP_ORDER[1:], p - 1):
            ts = ["1", *extra]
            X = design(ts)
            if np.linalg.cond(X / np.maximum(np.abs(X).max(axis=0), 1e-300)) > cond_max:
                continue
            r = y - X @ np.linalg.lstsq(X, y, rcond=None)[0]
            candidates.append({"terms": ts, "residual_rms_nm": float(np.sqrt(np.mean(r ** 2)))})
        if not candidates:
            candidates = [{"terms": ["1"], "residual_rms_nm": float(np.std(y))}]
        chosen = min(candidates, key=lambda c: c["residual_rms_nm"])["terms"]
    X = design(chosen)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    p = len(chosen)
    dof = n - p
    psig = None if point_sigma is None else np.asarray(point_sigma, float)
    floor = float(np.sqrt(np.mean(psig ** 2))) if psig is not None and psig.size == n else 0.0
    s = float(np.sqrt(res @ res / dof)) if dof > 0 else floor
    cov = np.linalg.pinv(X.T @ X) * s * s
    csig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    coefs = {t: {"name": _TERM_NAME[t], "value": float(c), "sigma": float(sg), "unit": _TERM_UNITS[t]}
             for t, c, sg in zip(chosen, coef, csig)}
    model = "T_loss = " + " + ".join(_TERM_TEXT[t] for t in chosen)
    oil = None if oil_degC is None else [float(np.min(oil_degC)), float(np.max(oil_degC))]
    return {"model": model, "terms": chosen, "coefficients": coefs, "covariance": cov.tolist(),
            "sigma_nm": s, "sigma_floor_nm": floor, "residual_rms_nm": float(np.sqrt(np.mean(res ** 2))),
            "dof": int(dof), "speed_range_rpm": [float(rpm.min()), float(rpm.max())],
            "brake_torque_range_nm": [float(tb.min()), float(tb.max())], "oil_range_degC": oil,
            "points": [{"rpm": float(r), "brake_torque_nm": float(b), "loss_torque_nm": float(v),
                        "residual_nm": float(e)} for r, b, v, e in zip(rpm, tb, y, res)],
            "candidates": candidates,
            "note": (f"loss torque [N m] of {n} calibrated working points against the speed omega [rad/s] and "
                     f"the brake torque [N m]; {p} terms, {dof} degree(s) of freedom left for the residual; "
                     "the combustion fit's loss-torque prior "
                     "(vsensor.estimators.combustion.loss_map_prior), 1-sigma widened outside the ranges")}
