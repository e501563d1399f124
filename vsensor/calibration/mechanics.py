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

Entry points: :func:`calibrate_mechanics` (the joint fit, returning a
:class:`MechanicsCalibration`) and :func:`apply_factors` (an engine with given factors).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from vsensor.errors import VsensorError
from vsensor.estimators.combustion import FitOptions, Problem, nominal_loss_torque
from vsensor.models.crankshaft import TorsionalModel
from vsensor.models.torques import friction_torque
from vsensor.spec import EngineSpec, engine_with_load

__all__ = ["MECH_PARAMS", "MechanicsCalibration", "apply_factors", "calibrate_mechanics"]

#: The identifiable mechanical parameters (log factors), in vector order.
MECH_PARAMS = ("stiffness_scale", "damper_stiffness", "damper_damping", "coupling_stiffness",
               "coupling_damping", "dyno_inertia", "flywheel_inertia", "shaft_damping")


def apply_factors(spec: EngineSpec, names, v) -> EngineSpec:
    """An engine with the named mechanical parameters multiplied by exp(v).

    ``stiffness_scale`` scales the shaft sections (elements 1…, not the damper),
    ``shaft_damping`` their relative damping, ``damper_*`` element 0, ``flywheel_inertia``
    the flywheel node, the others the load side's fields of the same name.

    Parameters
    ----------
    spec : vsensor.spec.EngineSpec
        Base engine (without a load side the DC13 data sheet's is used).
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
        elif name in ("coupling_stiffness", "coupling_damping", "dyno_inertia", "coupling_inertia", "shaft_stiffness"):
            lkw[name] = getattr(spec.load, name) * f
        else:
            raise VsensorError(f"unknown mechanical parameter {name!r}: one of {', '.join(MECH_PARAMS)}")
    return spec.replace(stiffness=tuple(k), relative_damping=tuple(c),
                        load=dataclasses.replace(spec.load, **lkw), **kw)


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
    """

    engine: EngineSpec
    names: tuple
    v: np.ndarray
    sigma_log: np.ndarray
    loss_torques: list
    friction_factor: float
    cost: float
    nfev: int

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
    names = tuple(names)
    nm = len(names)
    opt = dataclasses.replace(opt, uncertainty=False)
    probs = [Problem(m, base, opt) for m in measurements]
    # start: per-working-point fits on the harmonics well below the first torsional mode
    # (where a stiffness error barely matters), then refined on all harmonics (a fit on all
    # harmonics with wrong mechanics lands in a distant local minimum near the mode)
    f1 = TorsionalModel(base, with_load=True).modes().frequencies_hz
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
                                friction_factor=ff, cost=float(sol.cost), nfev=int(sol.nfev))
