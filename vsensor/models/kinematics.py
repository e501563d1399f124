"""Crank-slider kinematics (thesis §2.1.2, Eq. 2.2–2.4) and cylinder angles.

Angles are radians inside; functions that take degrees say so in the argument name
(``..._deg``). Lengths in m. All functions are vectorised over the crank angle.
"""

from __future__ import annotations

import numpy as np

from vsensor.spec import EngineSpec

__all__ = [
    "piston_position",
    "piston_velocity",
    "piston_acceleration",
    "cylinder_angles",
    "cylinder_volume",
    "cylinder_volume_derivative",
]


def _lam(spec: EngineSpec) -> float:
    return spec.crank_radius / spec.conrod_length


def piston_position(theta, spec: EngineSpec) -> np.ndarray:
    """Piston distance from TDC s(θ) [m], Eq. (2.2).

    s = r (1 - cos θ + (l/r)(1 - sqrt(1 - (r/l)^2 sin^2 θ))), θ [rad] the cylinder's own
    angle (0 at its TDC).

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius r [m] and connecting-rod length l [m].

    Returns
    -------
    ndarray
        s(θ) [m], the shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    r, lam = spec.crank_radius, _lam(spec)
    root = np.sqrt(1.0 - lam**2 * np.sin(th) ** 2)
    return r * (1.0 - np.cos(th) + (1.0 - root) / lam)


def piston_velocity(theta, spec: EngineSpec) -> np.ndarray:
    """Piston velocity in the crank-angle domain ds/dθ [m/rad], Eq. (2.3).

    ds/dθ = r (sin θ + (r/l) sin θ cos θ / sqrt(1 - (r/l)^2 sin^2 θ)).

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius r [m] and connecting-rod length l [m].

    Returns
    -------
    ndarray
        ds/dθ [m/rad], the shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    r, lam = spec.crank_radius, _lam(spec)
    s, c = np.sin(th), np.cos(th)
    return r * (s + lam * s * c / np.sqrt(1.0 - lam**2 * s**2))


def piston_acceleration(theta, spec: EngineSpec) -> np.ndarray:
    """d²s/dθ² [m/rad²], Eq. (2.4).

    r (cos θ + ((r/l)(cos²θ - sin²θ) + (r/l)^3 sin^4 θ) / (1 - (r/l)^2 sin^2 θ)^{3/2}).

    Note: the thesis prints the last numerator term as (r²/l²) sin⁴θ; differentiating
    Eq. (2.3) gives (r/l)³ sin⁴θ, which is what is implemented (the test suite checks it
    against a numerical derivative of Eq. 2.3).

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius r [m] and connecting-rod length l [m].

    Returns
    -------
    ndarray
        d²s/dθ² [m/rad²], the shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    r, lam = spec.crank_radius, _lam(spec)
    s, c = np.sin(th), np.cos(th)
    den = (1.0 - lam**2 * s**2) ** 1.5
    return r * (c + (lam * (c**2 - s**2) + lam**3 * s**4) / den)


def cylinder_angles(theta, spec: EngineSpec) -> np.ndarray:
    """Each cylinder's own angle θ_i = θ - θ_TDC,i [rad] (§2.1.2), shape (n_cyl, ...).

    θ [rad] is the engine crank angle (0 = cylinder 1 at firing TDC). The result is not
    wrapped; trigonometric functions do not need it. Use
    :func:`vsensor.conventions.wrap_deg` for the 0–720° cycle position.

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle θ [rad] (0 = cylinder 1 at its firing TDC), any shape.
    spec : EngineSpec
        The engine: firing TDC angles ``spec.tdc_rad`` (n_cyl,) [rad].

    Returns
    -------
    ndarray, shape (n_cyl, ...)
        θ_i [rad], one row per cylinder (1-based cylinder i in row i − 1), followed by the
        shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    return th[None, ...] - spec.tdc_rad.reshape((-1,) + (1,) * th.ndim)


def cylinder_volume(theta, spec: EngineSpec) -> np.ndarray:
    """Cylinder volume V(θ) = V_c + A_p s(θ) [m³], Eq. (2.2) scaled by the piston area.

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius [m], connecting-rod length [m], piston area A_p [m²]
        and clearance volume V_c [m³].

    Returns
    -------
    ndarray
        V(θ) [m³], the shape of ``theta``.
    """
    return spec.clearance_volume + spec.piston_area * piston_position(theta, spec)


def cylinder_volume_derivative(theta, spec: EngineSpec) -> np.ndarray:
    """Volume change per crank angle dV/dθ = A_p ds/dθ [m³/rad], Eq. (2.3) times A_p.

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius [m], connecting-rod length [m] and piston area
        A_p [m²].

    Returns
    -------
    ndarray
        dV/dθ [m³/rad], the shape of ``theta`` (equal to the crank lever A_p ds/dθ in
        N m/Pa).
    """
    return spec.piston_area * piston_velocity(theta, spec)
