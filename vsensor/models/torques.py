"""Torque models: gas, mass, friction and auxiliaries (thesis §2.1–2.2, §4.1–4.2).

Sign convention of the torque balance Eq. (2.16)::

    J(θ) θ̈ = T_gas(θ) − f(θ) θ̇² − T_fric − T_load − T_aux

Gas and mass torques are signed (positive accelerates the crankshaft); friction, load and
auxiliary torques are returned as positive *resisting* magnitudes, as the thesis writes
them. Units: N m, rad, rad/s, Pa; engine speed ``rpm`` and oil temperature ``oil_degC``
only at the edges, said so in each signature. MEP model outputs are in bar, as the
thesis's models are (Eq. 4.1–4.13).
"""

from __future__ import annotations

import math

import numpy as np

from vsensor.conventions import rpm_to_rad_s
from vsensor.models.kinematics import (
    cylinder_angles,
    piston_acceleration,
    piston_velocity,
)
from vsensor.spec import EngineSpec

__all__ = [
    "gas_torque_cylinder",
    "gas_torque",
    "inertia",
    "inertia_derivative_factor",
    "mass_torque",
    "mass_torque_constant",
    "mass_torque_cylinder_input",
    "rigid_body_torque",
    "rigid_body_acceleration",
    "torque_from_mep",
    "mep_quadratic",
    "friction_mep",
    "friction_torque",
    "auxiliary_torques",
    "belt_side_torque",
    "transmission_side_torque",
    "auxiliary_torque",
]


# ----------------------------------------------------------------------------- gas torque
def gas_torque_cylinder(pressure, theta_i, spec: EngineSpec) -> np.ndarray:
    """Gas torque of one cylinder T_gas,i [N m], Eq. (2.1).

    (p(θ) − p0) A_p ds/dθ, with ``pressure`` p [Pa] and ``theta_i`` the cylinder's own
    angle [rad] (0 at its firing TDC); both broadcast.

    Parameters
    ----------
    pressure : float or ndarray
        Cylinder pressure p [Pa].
    theta_i : float or ndarray
        The cylinder's own crank angle [rad] (0 at its firing TDC); broadcasts with
        ``pressure``.
    spec : EngineSpec
        The engine: piston area A_p [m²], crankcase pressure p0 [Pa], crank geometry [m].

    Returns
    -------
    ndarray
        T_gas,i [N m], the broadcast shape of ``pressure`` and ``theta_i``.
    """
    p = np.asarray(pressure, dtype=float)
    return (p - spec.crankcase_pressure) * spec.piston_area * piston_velocity(theta_i, spec)


def gas_torque(pressures, theta, spec: EngineSpec, per_cylinder: bool = False) -> np.ndarray:
    """Total gas torque T_gas(θ) [N m], Eq. (2.17).

    ``pressures`` [Pa] has shape (n_cyl, N): each cylinder's pressure at engine crank
    angle ``theta`` [rad] (shape (N,)). With ``per_cylinder=True`` returns the (n_cyl, N)
    contributions T_gas,i instead of their sum.

    Parameters
    ----------
    pressures : ndarray, shape (n_cyl, N)
        Each cylinder's pressure [Pa] at the engine crank angles ``theta``.
    theta : ndarray, shape (N,)
        Engine crank angle [rad] (0 = cylinder 1 at its firing TDC).
    spec : EngineSpec
        The engine: piston area [m²], crankcase pressure [Pa], geometry, firing TDCs.
    per_cylinder : bool
        Return each cylinder's contribution instead of the sum.

    Returns
    -------
    ndarray, shape (N,) or (n_cyl, N)
        T_gas [N m] (the sum over cylinders), or T_gas,i per cylinder with
        ``per_cylinder=True``.
    """
    p = np.asarray(pressures, dtype=float)
    th_i = cylinder_angles(theta, spec)
    t = gas_torque_cylinder(p, th_i, spec)
    return t if per_cylinder else t.sum(axis=0)


# ----------------------------------------------------------------------------- mass torque
def inertia(theta, spec: EngineSpec) -> np.ndarray:
    """Crank-angle dependent inertia of the rigid crankshaft J(θ) [kg m^2], Eq. (2.18).

    J(θ) = J_rot + m_osc Σ_i (ds_i/dθ)², where J_rot = damper + front end + flywheel +
    m_rot r² (Eq. 2.9–2.10; the thesis folds J_cs into m_rot and includes the flywheel in
    J_cs; here damper, front end and flywheel are named separately). θ [rad].

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle [rad], any shape.
    spec : EngineSpec
        The engine: rotating inertia [kg m²], oscillating mass m_osc [kg], geometry.

    Returns
    -------
    ndarray
        J(θ) [kg m²], the shape of ``theta``.
    """
    ds = piston_velocity(cylinder_angles(theta, spec), spec)
    return spec.rotating_inertia + spec.m_osc * np.sum(ds**2, axis=0)


def inertia_derivative_factor(theta, spec: EngineSpec) -> np.ndarray:
    """f(θ) = ½ dJ/dθ = m_osc Σ_i ds_i/dθ · d²s_i/dθ² [kg m²/rad], Eq. (2.19).

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle [rad], any shape.
    spec : EngineSpec
        The engine: oscillating mass m_osc [kg], geometry, firing TDCs.

    Returns
    -------
    ndarray
        f(θ) [kg m²/rad], the shape of ``theta``.
    """
    th_i = cylinder_angles(theta, spec)
    return spec.m_osc * np.sum(piston_velocity(th_i, spec) * piston_acceleration(th_i, spec), axis=0)


def mass_torque(theta, omega, alpha, spec: EngineSpec) -> np.ndarray:
    """Full mass torque T_mass = J(θ) θ̈ + f(θ) θ̇² [N m], Eq. (2.13) summed over cylinders.

    θ [rad], θ̇ = ``omega`` [rad/s], θ̈ = ``alpha`` [rad/s²].

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle θ [rad].
    omega : float or ndarray
        Crank speed θ̇ [rad/s] (broadcasts with ``theta``).
    alpha : float or ndarray
        Crank acceleration θ̈ [rad/s²] (broadcasts with ``theta``).
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry).

    Returns
    -------
    ndarray
        T_mass [N m], the broadcast shape of the inputs.
    """
    return inertia(theta, spec) * np.asarray(alpha) + inertia_derivative_factor(theta, spec) * np.asarray(omega) ** 2


def mass_torque_constant(theta, omega_mean, alpha, spec: EngineSpec) -> np.ndarray:
    """Constant-inertia-and-speed mass torque [N m], Eq. (2.14)–(2.15), summed over cylinders.

    (J̄_osc + m_rot/n r²) n θ̈ + ½ dJ_osc/dθ ω̄², with J̄_osc = m_osc r²/2 and ω̄ =
    ``omega_mean`` [rad/s]. Only the oscillating inertia is averaged; damper, front end
    and flywheel are included in the constant inertia as in :func:`inertia`.

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle θ [rad].
    omega_mean : float
        Mean crank speed ω̄ [rad/s].
    alpha : float or ndarray
        Crank acceleration θ̈ [rad/s²] (broadcasts with ``theta``).
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry).

    Returns
    -------
    ndarray
        The constant-inertia-and-speed mass torque [N m], the broadcast shape of
        ``theta`` and ``alpha``.
    """
    j_const = spec.rotating_inertia + spec.n_cyl * spec.m_osc * spec.crank_radius**2 / 2.0
    return j_const * np.asarray(alpha) + inertia_derivative_factor(theta, spec) * float(omega_mean) ** 2


def mass_torque_cylinder_input(theta, omega_mean, spec: EngineSpec) -> np.ndarray:
    """Per-throw mass-torque input T_p,i = −½ dJ_osc,i/dθ ω̄² [N m], Eq. (2.21), shape (n_cyl, N).

    Signed as a torque *on* the throw (it enters Eq. 2.22 with the gas torque); θ [rad] the
    engine crank angle, ω̄ [rad/s]. The thesis writes Eq. (2.21) without the sign; the
    energy balance (Eq. 2.16, where f θ̇² is subtracted) fixes it.

    Parameters
    ----------
    theta : ndarray, shape (N,)
        Engine crank angle [rad].
    omega_mean : float
        Mean crank speed ω̄ [rad/s].
    spec : EngineSpec
        The engine (oscillating mass [kg], geometry, firing TDCs).

    Returns
    -------
    ndarray, shape (n_cyl, N)
        T_p,i [N m] on each throw.
    """
    th_i = cylinder_angles(theta, spec)
    f_i = spec.m_osc * piston_velocity(th_i, spec) * piston_acceleration(th_i, spec)
    return -f_i * float(omega_mean) ** 2


# ----------------------------------------------------------------------------- rigid body
def rigid_body_torque(theta, omega, t_gas, spec: EngineSpec, *, t_fric, t_load, t_aux) -> np.ndarray:
    """Rigid-body model torque T_rbm [N m], Eq. (2.16) right-hand side / Eq. (4.16), (5.1).

    T_gas − f(θ) θ̇² − T_fric − T_load − T_aux; θ [rad], ω [rad/s], torques [N m]
    (friction, load and auxiliary torques as positive resisting magnitudes).

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle θ [rad].
    omega : float or ndarray
        Crank speed θ̇ [rad/s].
    t_gas : float or ndarray
        Total gas torque T_gas [N m] (:func:`gas_torque`).
    spec : EngineSpec
        The engine (oscillating mass [kg], geometry).
    t_fric, t_load, t_aux : float or ndarray
        Friction, load and auxiliary torques [N m], positive resisting magnitudes.

    Returns
    -------
    ndarray
        T_rbm [N m], the broadcast shape of the inputs.
    """
    return (
        np.asarray(t_gas) - inertia_derivative_factor(theta, spec) * np.asarray(omega) ** 2
        - np.asarray(t_fric) - np.asarray(t_load) - np.asarray(t_aux)
    )


def rigid_body_acceleration(theta, omega, t_gas, spec: EngineSpec, *, t_fric, t_load, t_aux) -> np.ndarray:
    """Crank angular acceleration θ̈ [rad/s²] of the rigid-body model, Eq. (2.16).

    θ̈ = T_rbm / J(θ) (:func:`rigid_body_torque`, :func:`inertia`).

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle θ [rad].
    omega : float or ndarray
        Crank speed θ̇ [rad/s].
    t_gas : float or ndarray
        Total gas torque T_gas [N m].
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry).
    t_fric, t_load, t_aux : float or ndarray
        Friction, load and auxiliary torques [N m], positive resisting magnitudes.

    Returns
    -------
    ndarray
        θ̈ [rad/s²], the broadcast shape of the inputs.
    """
    return rigid_body_torque(theta, omega, t_gas, spec, t_fric=t_fric, t_load=t_load, t_aux=t_aux) / inertia(theta, spec)


# ----------------------------------------------------------------------------- friction
def torque_from_mep(mep_bar, spec: EngineSpec, revolutions_per_cycle: int = 2) -> np.ndarray:
    """Mean torque from a mean effective pressure [N m], Eq. (4.1).

    T = MEP·10⁵·V_D / (2π n_r), ``mep_bar`` in bar, V_D the displaced volume [m³] and n_r
    crank revolutions per cycle (2 for a four-stroke).

    Parameters
    ----------
    mep_bar : float or ndarray
        Mean effective pressure [bar].
    spec : EngineSpec
        The engine: displaced volume V_D [m³] of all cylinders.
    revolutions_per_cycle : int
        Crank revolutions n_r per cycle [-] (2 for a four-stroke).

    Returns
    -------
    ndarray
        Mean torque [N m], the shape of ``mep_bar``.
    """
    return np.asarray(mep_bar, dtype=float) * 1e5 * spec.displacement / (2.0 * math.pi * revolutions_per_cycle)


def mep_quadratic(coeffs, x) -> np.ndarray:
    """k1 + k2 x + k3 x² — the common form of Eq. (4.2)–(4.5), (4.8), (4.12), (4.13).

    Parameters
    ----------
    coeffs : sequence of 3 float
        (k1, k2, k3) in the model's units: the result's unit, per unit of x, per unit of x².
    x : float or ndarray
        The model's argument (a speed [rpm] or an oil temperature [°C]).

    Returns
    -------
    ndarray
        The polynomial, in the unit of the model (bar for the MEP models, N m for the
        coolant pump and the fan), the shape of ``x``.
    """
    k1, k2, k3 = coeffs
    x = np.asarray(x, dtype=float)
    return k1 + k2 * x + k3 * x**2


def friction_mep(rpm, oil_degC, spec: EngineSpec) -> dict:
    """Friction MEPs [bar] of each group (Eq. 4.2–4.5); ``rpm`` engine speed, ``oil_degC`` °C.

    Keys: ``crank`` (Eq. 4.2), ``piston`` (Eq. 4.3), ``valve`` (Eq. 4.4), ``oil`` (Eq. 4.5,
    oil-temperature compensation, 0 at the reference temperature, positive when colder).

    Parameters
    ----------
    rpm : float or ndarray
        Engine speed [rpm].
    oil_degC : float or ndarray
        Oil temperature [°C].
    spec : EngineSpec
        The engine: friction coefficients ``spec.friction``.

    Returns
    -------
    dict of str to ndarray
        ``{"crank", "piston", "valve", "oil"}``: each group's friction MEP [bar].
    """
    fc = spec.friction
    t_oil = np.asarray(oil_degC, dtype=float)
    return {
        "crank": mep_quadratic(fc.crank, rpm),  # Eq. (4.2)
        "piston": mep_quadratic(fc.piston, rpm),  # Eq. (4.3)
        "valve": mep_quadratic(fc.valve, rpm),  # Eq. (4.4)
        "oil": mep_quadratic(fc.oil, t_oil) - mep_quadratic(fc.oil, fc.oil_reference_degC),  # Eq. (4.5)
    }


def friction_torque(rpm, oil_degC, spec: EngineSpec) -> np.ndarray:
    """Total mean friction torque [N m] (positive, resisting): Eq. (4.2)–(4.5) through Eq. (4.1).

    Parameters
    ----------
    rpm : float or ndarray
        Engine speed [rpm].
    oil_degC : float or ndarray
        Oil temperature [°C].
    spec : EngineSpec
        The engine: friction coefficients, displaced volume [m³].

    Returns
    -------
    ndarray
        T_fric [N m], the broadcast shape of ``rpm`` and ``oil_degC``.
    """
    return torque_from_mep(sum(friction_mep(rpm, oil_degC, spec).values()), spec)


# ----------------------------------------------------------------------------- auxiliaries
def _oil_pump_mep(rpm, oil_degC, spec: EngineSpec) -> np.ndarray:
    """Oil-pump MEP [bar], Eq. (4.10)–(4.11): E = n GR V η Δp / 600 [kW], MEP = 1200 E/(n V_eng)."""
    a = spec.auxiliaries
    n = np.asarray(rpm, dtype=float)
    n_pump = a.gr_oil_pump * n
    dp = mep_quadratic(a.oil_pump_dp, n_pump) + a.oil_pump_dp_per_degC * (np.asarray(oil_degC) - 90.0)
    dp = np.maximum(dp, 0.0)
    e_kw = n * a.gr_oil_pump * a.oil_pump_volume * a.oil_pump_vol_eff * dp / 600.0  # Eq. (4.10)
    v_dm3 = spec.displacement * 1e3
    with np.errstate(divide="ignore", invalid="ignore"):
        mep = np.where(n > 0, 1200.0 * e_kw / (np.where(n > 0, n, 1.0) * v_dm3), 0.0)  # Eq. (4.11)
    return mep


def auxiliary_torques(rpm, oil_degC, spec: EngineSpec) -> dict:
    """Mean torque of each auxiliary unit at the crankshaft [N m] (positive, resisting), §4.2.

    ``rpm`` engine speed, ``oil_degC`` oil temperature [°C]. These are the *mean-value*
    models the estimators know; the test cell adds the pulsations of camshaft, fuel pump
    and air compressor on top (thesis §4.2.2).

    Parameters
    ----------
    rpm : float or ndarray
        Engine speed [rpm].
    oil_degC : float or ndarray
        Oil temperature [°C] (broadcasts with ``rpm``).
    spec : EngineSpec
        The engine (auxiliary-unit data ``spec.auxiliaries``, displaced volume [m³]).

    Returns
    -------
    dict of str to ndarray
        Each unit's mean torque at the crankshaft [N m]: ``alternator`` (Eq. 4.6–4.7),
        ``ac_compressor``, ``coolant_pump`` (Eq. 4.8–4.9), ``fan`` (Eq. 4.13),
        ``oil_pump`` (Eq. 4.10–4.11), ``air_compressor`` (Eq. 4.12), ``fuel_pump``,
        ``camshaft``, ``hydraulic_pump``.
    """
    a = spec.auxiliaries
    n = np.asarray(rpm, dtype=float)
    ones = np.ones_like(n)
    omega_alt = rpm_to_rad_s(a.gr_alternator * n)
    if a.alternator_current > 0:
        with np.errstate(divide="ignore"):
            t_alt = a.alternator_voltage * a.alternator_current / (a.alternator_efficiency * omega_alt)  # Eq. (4.6)
        alt = a.gr_alternator * t_alt  # Eq. (4.7)
    else:
        alt = a.alternator_torque_crank * ones  # disengaged, constant (§4.2.1)
    return {
        "alternator": alt,
        "ac_compressor": a.ac_torque_crank * ones,
        "coolant_pump": a.gr_coolant * mep_quadratic(a.coolant, a.gr_coolant * n),  # Eq. (4.8)-(4.9)
        "fan": mep_quadratic(a.fan, n),  # Eq. (4.13)
        "oil_pump": torque_from_mep(_oil_pump_mep(n, oil_degC, spec), spec),  # Eq. (4.10)-(4.11), (4.1)
        "air_compressor": torque_from_mep(mep_quadratic(a.air, a.gr_air * n), spec),  # Eq. (4.12), (4.1)
        "fuel_pump": a.fuel_pump_mean_torque * ones,
        "camshaft": a.camshaft_mean_torque * ones,
        "hydraulic_pump": a.hydraulic_torque_crank * ones,
    }


BELT_SIDE = ("alternator", "ac_compressor", "coolant_pump", "fan")


TRANSMISSION_SIDE = ("oil_pump", "air_compressor", "fuel_pump", "camshaft", "hydraulic_pump")


def belt_side_torque(rpm, oil_degC, spec: EngineSpec) -> np.ndarray:
    """Summed belt-side + fan auxiliary torque T_aux,2 at the front end [N m] (§4.2.4).

    Parameters
    ----------
    rpm : float or ndarray
        Engine speed [rpm].
    oil_degC : float or ndarray
        Oil temperature [°C] (broadcasts with ``rpm``).
    spec : EngineSpec
        The engine (auxiliary-unit data ``spec.auxiliaries``, displaced volume [m³]).

    Returns
    -------
    ndarray
        T_aux,2 [N m] (positive, resisting): alternator, AC compressor, coolant pump, fan.
    """
    t = auxiliary_torques(rpm, oil_degC, spec)
    return sum(t[k] for k in BELT_SIDE)


def transmission_side_torque(rpm, oil_degC, spec: EngineSpec) -> np.ndarray:
    """Summed transmission-side auxiliary torque T_aux,9 at the flywheel [N m] (§4.2.4).

    Parameters
    ----------
    rpm : float or ndarray
        Engine speed [rpm].
    oil_degC : float or ndarray
        Oil temperature [°C] (broadcasts with ``rpm``).
    spec : EngineSpec
        The engine (auxiliary-unit data ``spec.auxiliaries``, displaced volume [m³]).

    Returns
    -------
    ndarray
        T_aux,9 [N m] (positive, resisting): oil pump, air compressor, fuel pump, camshaft,
        hydraulic pump.
    """
    t = auxiliary_torques(rpm, oil_degC, spec)
    return sum(t[k] for k in TRANSMISSION_SIDE)


def auxiliary_torque(rpm, oil_degC, spec: EngineSpec) -> np.ndarray:
    """Total mean auxiliary torque T_aux [N m] (positive, resisting), §4.2.

    Parameters
    ----------
    rpm : float or ndarray
        Engine speed [rpm].
    oil_degC : float or ndarray
        Oil temperature [°C] (broadcasts with ``rpm``).
    spec : EngineSpec
        The engine (auxiliary-unit data ``spec.auxiliaries``, displaced volume [m³]).

    Returns
    -------
    ndarray
        T_aux [N m], the sum of :func:`auxiliary_torques`.
    """
    return sum(auxiliary_torques(rpm, oil_degC, spec).values())
