"""Crank-slider kinematics (thesis §2.1.2, Eq. 2.2–2.4) and cylinder angles.

Angles are radians inside; functions that take degrees say so in the argument name
(``..._deg``). Lengths in m. All functions are vectorised over the crank angle.

Every function takes a cylinder's *own* angle (0 at its piston's TDC). A V engine's bank B
is rotated by the bank angle: its cylinders' own angles start at their own TDCs, which
:class:`~vsensor.spec.EngineSpec` derives from the throw, the bank angle and a split pin
(:func:`cylinder_angles` uses them; :func:`bank_cylinder_angles` computes the same angles
from the geometry directly). With a piston-pin offset e = ``spec.pin_offset`` (désaxé,
positive towards the major thrust side) the crank-slider is no longer symmetric about
TDC: the exact offset crank-slider (beyond the thesis, which has e = 0) replaces
Eq. (2.2)–(2.4); with e = 0 the thesis's expressions are evaluated as they are.

Offset crank-slider: with φ the crank angle from the cylinder axis and q = r sin φ + e,
the pin lies x = r cos φ + sqrt(l² − q²) above the crank centre; TDC (crank and rod in
line) is at φ₀ = −asin(e/(l + r)), x_TDC = sqrt((l + r)² − e²), and with φ = θ + φ₀::

    s = x_TDC − r cos φ − sqrt(l² − q²)
    ds/dθ = r sin φ + q r cos φ / sqrt(l² − q²)
    d²s/dθ² = r cos φ + (r² cos² φ − q r sin φ)/sqrt(l² − q²) + q² r² cos² φ/(l² − q²)^{3/2}
"""

from __future__ import annotations

import math

import numpy as np

from vsensor.spec import EngineSpec

__all__ = [
    "piston_position",
    "piston_velocity",
    "piston_acceleration",
    "cylinder_angles",
    "bank_cylinder_angles",
    "cylinder_volume",
    "cylinder_volume_derivative",
]


def _lam(spec: EngineSpec) -> float:
    return spec.crank_radius / spec.conrod_length


def _offset_slider(th: np.ndarray, spec: EngineSpec):
    """φ, q, sqrt(l² − q²) of the offset crank-slider at own angle θ [rad] (module docstring)."""
    r, l, e = spec.crank_radius, spec.conrod_length, float(spec.pin_offset)
    phi = th - np.arcsin(e / (l + r))
    q = r * np.sin(phi) + e
    return phi, q, np.sqrt(l * l - q * q)


def piston_position(theta, spec: EngineSpec) -> np.ndarray:
    """Piston distance from TDC s(θ) [m], Eq. (2.2).

    s = r (1 - cos θ + (l/r)(1 - sqrt(1 - (r/l)^2 sin^2 θ))), θ [rad] the cylinder's own
    angle (0 at its TDC); with a pin offset the offset crank-slider (module docstring).

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius r [m], connecting-rod length l [m], pin offset e [m].

    Returns
    -------
    ndarray
        s(θ) [m], the shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    r, lam = spec.crank_radius, _lam(spec)
    if getattr(spec, "pin_offset", 0.0):  # offset crank-slider (module docstring)
        phi, q, root = _offset_slider(th, spec)
        return math.sqrt((spec.conrod_length + r) ** 2 - spec.pin_offset**2) - r * np.cos(phi) - root
    root = np.sqrt(1.0 - lam**2 * np.sin(th) ** 2)
    return r * (1.0 - np.cos(th) + (1.0 - root) / lam)  # Eq. (2.2)


def piston_velocity(theta, spec: EngineSpec) -> np.ndarray:
    """Piston velocity in the crank-angle domain ds/dθ [m/rad], Eq. (2.3).

    ds/dθ = r (sin θ + (r/l) sin θ cos θ / sqrt(1 - (r/l)^2 sin^2 θ)); with a pin offset the
    offset crank-slider (module docstring).

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius r [m], connecting-rod length l [m], pin offset e [m].

    Returns
    -------
    ndarray
        ds/dθ [m/rad], the shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    r, lam = spec.crank_radius, _lam(spec)
    if getattr(spec, "pin_offset", 0.0):  # offset crank-slider (module docstring)
        phi, q, root = _offset_slider(th, spec)
        return r * np.sin(phi) + q * r * np.cos(phi) / root
    s, c = np.sin(th), np.cos(th)
    return r * (s + lam * s * c / np.sqrt(1.0 - lam**2 * s**2))  # Eq. (2.3)


def piston_acceleration(theta, spec: EngineSpec) -> np.ndarray:
    """d²s/dθ² [m/rad²], Eq. (2.4).

    r (cos θ + ((r/l)(cos²θ - sin²θ) + (r/l)^3 sin^4 θ) / (1 - (r/l)^2 sin^2 θ)^{3/2}); with a
    pin offset the offset crank-slider (module docstring).

    Note: the thesis prints the last numerator term as (r²/l²) sin⁴θ; differentiating
    Eq. (2.3) gives (r/l)³ sin⁴θ, which is what is implemented (the test suite checks it
    against a numerical derivative of Eq. 2.3).

    Parameters
    ----------
    theta : float or ndarray
        The cylinder's own crank angle θ [rad] (0 at its TDC), any shape.
    spec : EngineSpec
        Engine geometry: crank radius r [m], connecting-rod length l [m], pin offset e [m].

    Returns
    -------
    ndarray
        d²s/dθ² [m/rad²], the shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    r, lam = spec.crank_radius, _lam(spec)
    if getattr(spec, "pin_offset", 0.0):  # offset crank-slider (module docstring)
        phi, q, root = _offset_slider(th, spec)
        c = np.cos(phi)
        return r * c + (r * r * c * c - q * r * np.sin(phi)) / root + (q * r * c) ** 2 / root**3
    s, c = np.sin(th), np.cos(th)
    den = (1.0 - lam**2 * s**2) ** 1.5
    return r * (c + (lam * (c**2 - s**2) + lam**3 * s**4) / den)  # Eq. (2.4)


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


def bank_cylinder_angles(theta, spec: EngineSpec) -> np.ndarray:
    """Each cylinder's own angle [rad] from the crank geometry, shape (n_cyl, ...).

    The crank of cylinder c (throw t, bank b) points along its bank's axis at engine angle
    θ_t + b (β + δ) (throw angle θ_t, bank angle β, split-pin angle δ, EngineSpec's layout
    fields), relative to cylinder 1; the own angle is θ minus that, wrapped to the firing
    revolution of ``spec.tdc_deg`` (which the firing order decides). Equal to
    :func:`cylinder_angles` for every layout (the tests check it): a V engine's bank-B
    crank-slider is bank A's rotated by the bank angle.

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle θ [rad] (0 = cylinder 1 at its firing TDC), any shape.
    spec : EngineSpec
        The engine: throw angles [deg], bank angle [deg], split-pin angle [deg], each
        cylinder's throw and bank, firing TDCs [deg].

    Returns
    -------
    ndarray, shape (n_cyl, ...)
        θ_i [rad], one row per cylinder.
    """
    th = np.asarray(theta, dtype=float)
    g = spec.geometric_tdc_deg()  # the crank in line with the cylinder's axis, mod 360
    rev = np.round((np.asarray(spec.tdc_deg, float) - g) / 360.0)  # the firing revolution (0 or 1)
    tdc = np.deg2rad(g + 360.0 * rev)
    return th[None, ...] - tdc.reshape((-1,) + (1,) * th.ndim)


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
