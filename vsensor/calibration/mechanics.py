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
tens of per cent). Joint least squares (:func:`scipy.optimize.least_squares`); the Jacobian
is block-sparse (each working point's combustion block) plus dense mechanics columns by
forward differences. 1-σ of the log factors from s²(JᵀJ)⁻¹ as in the estimator.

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
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from vsensor.errors import VsensorError
from vsensor.estimators.combustion import LOSS_MAP_TERMS, FitOptions, Problem, nominal_loss_torque
from vsensor.models.crankshaft import TorsionalModel
from vsensor.models.torques import friction_torque
from vsensor.spec import EngineSpec, engine_with_load

__all__ = ["MECH_PARAMS", "LOAD_PARAMS", "LOSS_MAP_ORDER", "MechanicsCalibration", "apply_factors", "calibrate_mechanics",
           "fit_loss_map", "loss_map_size"]

#: The identifiable mechanical parameters (log factors), in vector order.
MECH_PARAMS = ("stiffness_scale", "damper_stiffness", "damper_damping", "coupling_stiffness",
               "coupling_damping", "dyno_inertia", "flywheel_inertia", "shaft_damping")

#: The parameters of :data:`MECH_PARAMS` (and the extra scalable ones) that belong to the load
#: side; an engine described without one identifies only the others.
LOAD_PARAMS = ("coupling_stiffness", "coupling_damping", "dyno_inertia", "coupling_inertia", "shaft_stiffness")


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
                        sigma_log: float = 0.3, max_nfev: int = 40, low_band: float = 0.6) -> MechanicsCalibration:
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

    Returns
    -------
    MechanicsCalibration
        The calibrated engine, the log factors [-] with their 1-σ, the per-point loss
        torques [N m] and the friction factor [-].

    Raises
    ------
    vsensor.errors.VsensorError
        No measurement, or an unknown parameter name.
    """
    if not measurements:
        raise VsensorError("calibrate_mechanics needs at least one measurement")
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

    X0 = np.concatenate([np.zeros(nm)] + xs)
    sol = least_squares(fun, np.clip(X0, lo + 1e-9, hi - 1e-9), jac=jac, bounds=(lo, hi), x_scale="jac",
                        max_nfev=max_nfev, xtol=1e-6, ftol=1e-8)
    v, parts = split(sol.x)
    s2 = 2 * sol.cost / max(sol.fun.size - sol.x.size, 1)
    sig = np.sqrt(np.maximum(np.diag(np.linalg.pinv(sol.jac.T @ sol.jac))[:nm] * s2, 0.0))
    losses = [float(x[-1]) for x in parts]
    cov_diag = np.diag(np.linalg.pinv(sol.jac.T @ sol.jac)) * s2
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
                                friction_factor=ff, cost=float(sol.cost), nfev=int(sol.nfev),
                                rpms=[float(m.rpm) for m in measurements],
                                brake_torques=[float(m.brake_torque) for m in measurements],
                                oil_degC=[float(m.oil_degC) for m in measurements], loss_sigmas=loss_sig)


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
