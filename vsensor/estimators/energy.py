"""Large speed swings: the rigid crankshaft's torque balance in the angle domain on kinetic
energy (beyond the thesis).

Eq. (2.16), J(θ) θ̈ + ½ J'(θ) θ̇² = T(θ), written with θ̈ = ½ d(θ̇²)/dθ is exactly::

    d/dθ [½ J(θ) ω²] = T(θ)          (ω = θ̇; T = T_gas − T_fric − T_load − T_aux)

— the change of kinetic energy per radian is the net torque, at any speed swing. The
combustion fit (:mod:`vsensor.estimators.combustion`) maps torque harmonics to flywheel-speed
harmonics through the *linear* model: constant inertia J̄, the mass torque at the mean
speed ω̄ (Eq. 2.14–2.15, 2.21), J̄ ω̄ dω/dθ = T_gas − ½ J'(θ) ω̄² − …. That is exact only
for a small swing; a one- to three-cylinder engine swings by ~10 % of its mean speed within a
cycle, and the linearised fit then reads its torque ~ (1 + swing) wrong. The energy form gives
the linear fit the speed it expects: the *energy-equivalent speed*

    ω_eq(θ) = J(θ) (ω² − ω̄²) / (2 J̄ ω̄) + ω̄

satisfies J̄ ω̄ dω_eq/dθ = d/dθ[½ J ω²] − ½ J' ω̄² exactly, so fitting its harmonics with the
linear rigid model is the exact rigid-shaft energy balance (for a small swing ω_eq → ω).
Only the engine's own rigid-body nonlinearity is removed; torsion and the load side stay
the linear chain's (their share of the swing is small where the swing is large).

Functions: :func:`speed_squared_from_edges` (tooth times → ω²(θ) and dω²/dθ),
:func:`rigid_torque_balance` (the net torque of the balance above), :func:`swing_ratio`,
:func:`energy_equivalent_speed`, :func:`energy_speed_harmonics` and
:func:`fit_speed_harmonics` (what the combustion fit uses, by its ``speed_form``).
Units: SI (rad, rad/s, N m, kg m², J).
"""

from __future__ import annotations

import numpy as np

from vsensor.errors import VsensorError
from vsensor.models.torques import inertia, inertia_derivative_factor
from vsensor.spec import EngineSpec

__all__ = [
    "LARGE_SWING",
    "AUTO_MAX_CYLINDERS",
    "SPEED_FORMS",
    "speed_squared_from_edges",
    "rigid_torque_balance",
    "kinetic_energy",
    "swing_ratio",
    "energy_equivalent_speed",
    "energy_speed_harmonics",
    "fit_speed_harmonics",
]

#: Peak-to-peak speed swing over the mean speed [-] from which ``speed_form="auto"`` fits
#: the energy form (on an engine of at most :data:`AUTO_MAX_CYLINDERS` cylinders): at 3 %
#: the linearisation's torque error (~ the swing) approaches the combustion fit's own model
#: error (``FitOptions.rel_harm`` = 5 %). The test cell's single cylinder swings by 9 % at
#: 1500 RPM full load, 3.5 % at 2200 RPM 75 % (measured).
LARGE_SWING = 0.03

#: Most cylinders on which ``speed_form="auto"`` switches to the energy form. Multi-cylinder
#: engines keep the linear form unless asked (``speed_form="energy"``), so their results stay
#: as they were: the DC13-class six at 800 RPM full load swings by 12 % too, and there the
#: energy form moved the crank-only CA50 error from −1.2…−1.7° to +0.0…+0.6° and the peak
#: pressure's from +4…+7 % to −0.8…−3.2 % (IMEP unchanged within 0.2 %, measured on one point).
AUTO_MAX_CYLINDERS = 3

#: The combustion fit's speed forms: the linear small-swing model, the energy form, or the
#: energy form where the swing is at least :data:`LARGE_SWING`.
SPEED_FORMS = ("linear", "energy", "auto")

_N_CYCLE = 1440  # samples of the 720 deg cycle (0.5 deg) the harmonics are transformed on


def speed_squared_from_edges(edge_angle, edge_times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ω²(θ) and its angle derivative from tooth (edge) times.

    Each interval gives the mean slowness Δt/Δθ; ω² = (Δθ/Δt)² at the interval's middle
    angle (exact to second order in the pitch), and d(ω²)/dθ by central differences of
    ω² between neighbouring interval midpoints (one-sided at the ends).

    Parameters
    ----------
    edge_angle : ndarray, shape (K,)
        Unwrapped crank angle of every edge [rad], increasing.
    edge_times : ndarray, shape (K,)
        Its time stamps [s], increasing.

    Returns
    -------
    theta : ndarray, shape (K − 1,)
        Interval midpoint angles [rad].
    omega2 : ndarray, shape (K − 1,)
        ω² [rad²/s²].
    domega2 : ndarray, shape (K − 1,)
        d(ω²)/dθ [rad/s²] (rad²/s² per rad).

    Raises
    ------
    vsensor.errors.VsensorError
        Fewer than three edges, or angles or times not increasing.
    """
    a = np.asarray(edge_angle, float)
    t = np.asarray(edge_times, float)
    if a.shape != t.shape or a.ndim != 1 or a.size < 3:
        raise VsensorError("speed_squared_from_edges: needs matching 1-D edge angles and times, at least 3")
    da, dt = np.diff(a), np.diff(t)
    if np.any(da <= 0) or np.any(dt <= 0):
        raise VsensorError("speed_squared_from_edges: edge angles and times must increase")
    theta = 0.5 * (a[1:] + a[:-1])
    omega2 = (da / dt) ** 2
    return theta, omega2, np.gradient(omega2, theta)


def rigid_torque_balance(theta, omega2, domega2, spec: EngineSpec) -> np.ndarray:
    """Net torque of the rigid crankshaft from its kinetic energy [N m], Eq. (2.16) in the
    angle domain: d/dθ[½ J(θ) ω²] = ½ J(θ) dω²/dθ + f(θ) ω² (f = ½ dJ/dθ, Eq. 2.18–2.19).

    Exact at any swing: it equals T_gas − T_fric − T_load − T_aux.

    Parameters
    ----------
    theta : ndarray
        Engine crank angle [rad].
    omega2 : ndarray
        ω² [rad²/s²] at ``theta``.
    domega2 : ndarray
        d(ω²)/dθ [rad/s²] at ``theta``.
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry, firing TDCs).

    Returns
    -------
    ndarray
        The net torque [N m], the shape of ``theta``.
    """
    return 0.5 * inertia(theta, spec) * np.asarray(domega2) + inertia_derivative_factor(theta, spec) * np.asarray(omega2)


def kinetic_energy(theta, omega, spec: EngineSpec) -> np.ndarray:
    """Kinetic energy of the rigid crank train ½ J(θ) ω² [J] (Eq. 2.6 with Eq. 2.18).

    Parameters
    ----------
    theta : ndarray
        Engine crank angle [rad].
    omega : ndarray
        Crank speed [rad/s] at ``theta``.
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry).

    Returns
    -------
    ndarray
        ½ J(θ) ω² [J].
    """
    return 0.5 * inertia(theta, spec) * np.asarray(omega, float) ** 2


def _cycle(speed_harm) -> tuple[np.ndarray, np.ndarray]:
    """The mean cycle ω(θ) [rad/s] on the 0.5° grid from its harmonics c_m (rfft / N)."""
    c = np.asarray(speed_harm, complex)
    full = np.zeros(_N_CYCLE // 2 + 1, complex)
    full[:c.size] = c
    theta = np.arange(_N_CYCLE) * (4.0 * np.pi / _N_CYCLE)
    return theta, np.fft.irfft(full * _N_CYCLE, _N_CYCLE)


def swing_ratio(speed_harm) -> float:
    """Peak-to-peak speed swing of the mean cycle over its mean speed [-].

    Parameters
    ----------
    speed_harm : ndarray, complex, shape (M + 1,)
        Harmonics c_m [rad/s] of the mean cycle's speed against the engine angle
        (``Measurement.speed_harm``: rfft / N, c_0 the mean).

    Returns
    -------
    float
        (ω_max − ω_min) / ω̄ [-].
    """
    _, om = _cycle(speed_harm)
    return float((om.max() - om.min()) / np.mean(om))


def energy_equivalent_speed(theta, omega, spec: EngineSpec, omega_mean: float) -> np.ndarray:
    """The speed the linear model should see: ω_eq = J(θ)(ω² − ω̄²)/(2 J̄ ω̄) + ω̄ [rad/s].

    J̄ = Σ of the torsional model's node inertias (the linear model's rigid-body inertia).
    J̄ ω̄ dω_eq/dθ = d/dθ[½ J ω²] − ½ J'(θ) ω̄² exactly (module docstring).

    Parameters
    ----------
    theta : ndarray
        Engine crank angle [rad].
    omega : ndarray
        Crank speed [rad/s] at ``theta``.
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry, firing TDCs).
    omega_mean : float
        The mean speed ω̄ [rad/s] of the linear model's mass torque (the fit's).

    Returns
    -------
    ndarray
        ω_eq [rad/s], the shape of ``theta``.
    """
    j_lin = float(np.sum(spec.node_inertias))
    w = np.asarray(omega, float)
    return inertia(theta, spec) * (w * w - omega_mean**2) / (2.0 * j_lin * omega_mean) + omega_mean


def energy_speed_harmonics(speed_harm, spec: EngineSpec, omega_mean: float) -> np.ndarray:
    """Harmonics of the energy-equivalent speed (:func:`energy_equivalent_speed`) of a mean
    cycle given by its speed harmonics.

    Parameters
    ----------
    speed_harm : ndarray, complex, shape (M + 1,)
        Harmonics c_m [rad/s] of the mean cycle's speed against the engine angle (rfft / N).
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry, firing TDCs).
    omega_mean : float
        The linear model's mean speed ω̄ [rad/s].

    Returns
    -------
    ndarray, complex, shape (M + 1,)
        Harmonics [rad/s] of ω_eq, same convention.
    """
    c = np.asarray(speed_harm, complex)
    theta, om = _cycle(c)
    w_eq = energy_equivalent_speed(theta, om, spec, float(omega_mean))
    return np.fft.rfft(w_eq)[:c.size] / _N_CYCLE


def fit_speed_harmonics(speed_harm, spec: EngineSpec, omega_mean: float, speed_form: str = "auto"
                        ) -> tuple[np.ndarray, str]:
    """The speed harmonics the combustion fit matches, by ``speed_form``.

    Parameters
    ----------
    speed_harm : ndarray, complex, shape (M + 1,)
        Measured harmonics c_m [rad/s] of the mean cycle's flywheel speed.
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry, firing TDCs).
    omega_mean : float
        Mean speed ω̄ [rad/s] of the fit.
    speed_form : {"linear", "energy", "auto"}
        ``"linear"``: the measured harmonics (small-swing linearisation); ``"energy"``:
        :func:`energy_speed_harmonics`; ``"auto"``: the energy form where
        :func:`swing_ratio` ≥ :data:`LARGE_SWING` on an engine of at most
        :data:`AUTO_MAX_CYLINDERS` cylinders, else the measured ones unchanged.

    Returns
    -------
    harmonics : ndarray, complex, shape (M + 1,)
        The harmonics [rad/s] to fit.
    form : str
        ``"linear"`` or ``"energy"``, the form used.

    Raises
    ------
    vsensor.errors.VsensorError
        An unknown ``speed_form``.
    """
    if speed_form not in SPEED_FORMS:
        raise VsensorError(f"speed_form {speed_form!r}: use one of {', '.join(SPEED_FORMS)}")
    if speed_form == "linear" or (speed_form == "auto" and (spec.n_cyl > AUTO_MAX_CYLINDERS
                                                           or swing_ratio(speed_harm) < LARGE_SWING)):
        return speed_harm, "linear"
    return energy_speed_harmonics(speed_harm, spec, omega_mean), "energy"
