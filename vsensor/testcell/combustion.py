r"""Single-zone combustion model of the synthetic test cell: cylinder pressure per cylinder and cycle.

This is the *truth* generator for cylinder pressure (thesis §2.1.1, §2.5, ch. 3). It is
deliberately of higher fidelity than anything an estimator knows (estimators only get the
nominal :class:`~vsensor.spec.EngineSpec` and a motored/polytropic picture). Only the test
cell may import it.

Model
-----
One thermodynamic zone per cylinder, ideal gas with gas constant :data:`R_GAS`, marched over
the cylinder's own crank angle θ (0 = firing TDC; −360…−180 intake, −180…0 compression,
0…180 expansion, 180…360 exhaust). Geometry V(θ), dV/dθ from the crank-slider
(:mod:`vsensor.models.kinematics`, Eq. 2.2–2.3). The cycle has two parts.

**Closed part (IVC → EVO).** First law for a closed system with the specific internal energy
*u* as state (the single-zone first law, e.g. Heywood 1988, ch. 14)::

    m du/dθ = dQ_c/dθ − dQ_w/dθ − p dV/dθ,        p = m R T / V

with temperature-dependent specific heat, a linear fit to air/lean burned-gas tables
(assumed fit to air-table values, cf. Heywood 1988, ch. 4 and App. D)::

    c_v(T) = C_V0 + K_CV (T − 300 K),   u(T) = C_V0 (T − 300) + K_CV/2 (T − 300)²,
    γ(T) = 1 + R / c_v(T)   (1.40 at 300 K, 1.34 at 1000 K, 1.28 at 2000 K)

and T recovered from *u* in closed form. The march uses Heun's method (explicit trapezoid)
on the caller's grid; the combustion heat release and the motored reference pressure do
not depend on the state and are evaluated for the whole batch at once.

*Heat release* — pilot + main double Wiebe function (Vibe 1970; Heywood 1988, ch. 9)::

    x_b(θ) = f_p W(θ; θ_soc,p, Δθ_p, m_p) + (1 − f_p) W(θ; θ_soc,m, Δθ_m, m_m)
    W = 1 − exp(−a ((θ − θ_soc)/Δθ)^(m+1))   for θ > θ_soc, else 0,   a = 6.908 (99.9 %)
    Q_c(θ) = η_c m_f LHV x_b(θ)

with start of combustion θ_soc = SOI + ignition delay (+ the per-cycle timing offset), and
the ignition delays [ms → deg], durations and shape factors depending on speed and load
(:func:`operating_conditions`).

*Wall heat transfer* — Woschni (1967, SAE 670931; Heywood 1988, ch. 12)::

    h = 3.26 B^−0.2 p[kPa]^0.8 T^−0.55 w^0.8                      [W/(m² K)]
    w = C1 S̄p + C2 (V_d T_r / (p_r V_r)) (p − p_mot),   C1 = 2.28, C2 = 3.24e-3 m/(s K)
    dQ_w/dθ = h A_w (T − T_w) / ω

with the reference state r at IVC, p_mot the motored (polytropic, n = 1.36, assumed) pressure
from IVC, the combustion term only from the start of (pilot) combustion and where
p > p_mot, wall area A_w = head + piston crown
(bowl, :data:`PISTON_AREA_FACTOR` × bore area) + the exposed liner, and a multiplier
``woschni_scale`` (0 disables heat transfer).

**Gas exchange (EVO → IVC).** Filling and emptying of the cylinder through the exhaust and
intake valves (Heywood 1988, ch. 14; orifice flow App. C), single zone, pressure as state::

    dp/dt = −γ p V̇/V + (γ R / V) Σ_valves ± T_up ṁ
    ṁ = C_d A(θ) sqrt(2 ρ_up Δp)   (incompressible orifice, choked above Δp = 0.47 p_up,
                                     regularised below 2 kPa so the flow is smooth at Δp → 0)

against constant manifold pressures ``p_intake`` and ``p_exhaust`` (the means of
:func:`manifold_pressures`). The valve areas follow half-sine lift profiles between the
events (EVO 140° aTDC as the thesis says, §2.1.1; EVC 10° after gas-exchange TDC; IVO 10°
before it; IVC 30° aBDC = −150°); all assumed. The cylinder gas during the exhaust stroke
expands isentropically from its EVO state (blowdown). Each step is integrated with an
exponential (Rosenbrock–Euler) step in p with the valve conductances frozen over the step, which
is unconditionally stable when the valves are wide open and the volume is small.

**Trapped mass and residual gas.** At IVC the cylinder holds fresh charge at
``T_intake`` + :data:`INTAKE_HEATING` and residual gas ``p_exhaust V_c / (R T_residual)``;
the ideal-gas law with the pressure at IVC gives the mixture temperature in closed form.

**Periodicity.** The gas-exchange part "forgets" its initial state during the exhaust and
intake strokes, so the cycle is computed as: (A) a gas-exchange march from 300° (late
exhaust stroke, p = p_exhaust, T = T_residual) to IVC — independent of fuel and timing, so
one trace serves the whole batch; (B) the closed march IVC → EVO from that pressure; (C) the
gas-exchange march from the EVO state through the exhaust and intake strokes back to IVC.
The remaining mismatch at IVC (a few Pa) is removed by a linear blend over the intake
stroke, so the trace is continuous around the cycle: p(−360°) ≈ p(360°).

Cylinder-to-cylinder and cycle-to-cycle variation (:func:`draw_variations`) act through
``fuel_scale`` (multiplies the fuel mass) and ``timing_offset_deg`` (shifts both starts of
combustion); their standard deviations are the module constants ``SIGMA_...``.

Simplifications (known, accepted): gas properties do not depend on composition (burned
fraction, λ); the injected fuel mass is not added to the zone; no blow-by, no crevices; the
gas exchange has no wave or inertia (ram) effects and sees the mean manifold pressures; the
exhaust-stroke gas does not lose heat.

Usage
-----
``cond = operating_conditions(rpm, load, spec, friction_torque, auxiliary_torque)`` once per
working point (calibrates the fuel mass; cached), ``var = draw_variations(rng, n_cyl,
n_cycles, cond)``, then ONE batched call ``cylinder_pressure(theta_own_deg, cond, spec,
var["fuel_scale"], var["timing_offset_deg"])`` → (n_cyl, n_cycles, N), or
:func:`engine_pressures` to get all cylinders directly on the engine crank-angle grid.
A (6, 50) batch at 0.2° takes about 0.4 s (0.8 s at 0.1°) on one core.

Magnitudes are those of a 13-litre heavy-duty diesel: full-load BMEP 20–24 bar, peak pressures
up to ≈ 195 bar, combustion from about 5° before to 40° after TDC (thesis §2.1.1, §2.5).
Every number below that is not cited is "assumed" (plausible for a DC13-class engine).

References: J. B. Heywood, *Internal Combustion Engine Fundamentals*, McGraw-Hill, 1988.
G. Woschni, "A universally applicable equation for the instantaneous heat transfer
coefficient in the internal combustion engine", SAE 670931, 1967. I. I. Vibe (Wiebe),
*Brennverlauf und Kreisprozess von Verbrennungsmotoren*, VEB Verlag Technik, 1970.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.special import exprel

from vsensor.errors import VsensorError
from vsensor.models import torques
from vsensor.models.kinematics import cylinder_volume, cylinder_volume_derivative, piston_position
from vsensor.spec import EngineSpec

__all__ = [
    "LHV_DIESEL",
    "R_GAS",
    "SIGMA_FUEL_CYL",
    "SIGMA_TIMING_CYL_DEG",
    "SIGMA_FUEL_CYCLE",
    "SIGMA_TIMING_CYCLE_DEG",
    "P_MAX_LIMIT",
    "OperatingConditions",
    "CycleResult",
    "full_load_torque",
    "boost_pressure",
    "AirPath",
    "operating_conditions",
    "cylinder_pressure",
    "engine_pressures",
    "simulate_cycle",
    "heat_release_rate",
    "mass_fraction_burned",
    "draw_variations",
    "manifold_pressures",
    "imep",
    "brake_torque_from_imep",
    "specific_heat_cv",
    "internal_energy",
    "gamma",
]

# ----------------------------------------------------------------------------- constants
LHV_DIESEL = 42.8e6  # J/kg, lower heating value of diesel (assumed typical value, cf. Heywood 1988, App. D)
R_GAS = 287.0  # J/(kg K), air; lean burned gas differs by < 1 % (assumed equal)
C_V0 = 718.0  # J/(kg K), c_v of air at 300 K (standard air tables)
K_CV = 0.19  # J/(kg K^2), slope of the linear c_v(T) fit, air/lean burned gas 300-2500 K (assumed fit)
T_CV_REF = 300.0  # K, reference temperature of the c_v fit
WIEBE_A = 6.908  # -, Wiebe efficiency parameter: 99.9 % burned at the end of the duration
WOSCHNI_C1 = 2.28  # -, Woschni 1967, compression/combustion/expansion
WOSCHNI_C2 = 3.24e-3  # m/(s K), Woschni 1967, combustion/expansion (DI engine)
N_MOTORED_REF = 1.36  # -, polytropic exponent of the Woschni motored reference (assumed)
PISTON_AREA_FACTOR = 1.45  # -, piston crown + bowl area / bore area (assumed)
HEAD_AREA_FACTOR = 1.05  # -, cylinder head (fire deck + valves) / bore area (assumed)
INTAKE_HEATING = 12.0  # K, fresh-charge heating in port and cylinder before IVC (assumed)
# Valve events, cylinder's own crank angle [deg]; all assumed except EVO (thesis §2.1.1).
EVO_DEG = 140.0  # exhaust valve opens "appr. 140 deg after TDC" (thesis §2.1.1)
EVC_DEG = 370.0  # exhaust valve closes 10 deg after gas-exchange TDC (assumed)
IVO_DEG = 350.0  # intake valve opens 10 deg before gas-exchange TDC (assumed)
IVC_DEG = -150.0  # intake valve closes 30 deg after BDC (assumed)
# Effective (C_d A) maximum flow areas, 2 valves each (assumed: intake 2 x 44 mm, exhaust
# 2 x 40 mm valves, 14 mm lift, discharge coefficient 0.6, seat-area limited).
CDA_INTAKE = 0.6 * 2 * math.pi * 0.044**2 / 4.0  # m^2
CDA_EXHAUST = 0.6 * 2 * math.pi * 0.040**2 / 4.0  # m^2
DP_REGULARISE = 2.0e3  # Pa, orifice flow linearised below this pressure difference (numerical)
CHOKE_FRACTION = 0.47  # -, Delta p / p_up above which the valve flow is choked (1 - 0.53)
PASS_A_START_DEG = 300.0  # deg, start of the periodicity pre-pass (exhaust stroke)
P_MAX_LIMIT = 195.0e5  # Pa, peak-pressure limit the "ECU" keeps by retarding the main SOI (assumed)

# Variation standard deviations (assumed, typical of a common-rail HD diesel). Cylinder to
# cylinder (v1.3 of the test cell, was 2 % / 0.3 deg): injector quantity tolerances, the
# intake manifold's uneven air distribution and the cooler front end (thesis §5.1.1) give a
# few % IMEP spread and ~±0.5 deg in combustion phasing between cylinders.
SIGMA_FUEL_CYL = 0.03  # -, cylinder-to-cylinder fuel amount (relative std, fixed per cylinder)
SIGMA_TIMING_CYL_DEG = 0.5  # deg, cylinder-to-cylinder combustion timing (fixed per cylinder)
SIGMA_FUEL_CYCLE = 0.01  # -, cycle-to-cycle fuel amount (relative std) at full load
SIGMA_TIMING_CYCLE_DEG = 0.2  # deg, cycle-to-cycle combustion timing at full load
LOW_LOAD_CCV_GAIN = 1.0  # -, cycle-to-cycle stds grow by (1 + gain (1 - load)) at part load

# Full-load brake torque curve of a DC13-class engine (assumed; BMEP 23.7 bar at the peak).
_FULL_LOAD_RPM = np.array([500.0, 800.0, 900.0, 1000.0, 1300.0, 1500.0, 1700.0, 1900.0, 2100.0, 2300.0])
_FULL_LOAD_NM = np.array([1150.0, 1700.0, 2100.0, 2400.0, 2400.0, 2300.0, 2150.0, 1950.0, 1700.0, 1400.0])
_FULL_LOAD = PchipInterpolator(_FULL_LOAD_RPM, _FULL_LOAD_NM, extrapolate=False)


# ----------------------------------------------------------------------------- gas properties
def specific_heat_cv(T) -> np.ndarray:
    """c_v(T) [J/(kg K)], linear fit C_V0 + K_CV (T − 300 K) (assumed fit to air tables)."""
    return C_V0 + K_CV * (np.asarray(T, dtype=float) - T_CV_REF)


def gamma(T) -> np.ndarray:
    """Ratio of specific heats γ(T) = 1 + R/c_v(T) [-] of the single-zone gas."""
    return 1.0 + R_GAS / specific_heat_cv(T)


def internal_energy(T) -> np.ndarray:
    """Specific internal energy u(T) [J/kg] relative to 300 K of the c_v(T) fit (∫c_v dT)."""
    return _u_of_T(T)


def _u_of_T(T):
    d = np.asarray(T, dtype=float) - T_CV_REF
    return C_V0 * d + 0.5 * K_CV * d * d


# ----------------------------------------------------------------------------- torque curve
def full_load_torque(rpm) -> np.ndarray:
    """Full-load brake torque of a DC13-class engine [N m] vs engine speed ``rpm`` (vectorised).

    Monotone cubic (PCHIP) through assumed points: 1700 N m at 800 RPM, 2400 N m from 1000 to
    1300 RPM (BMEP = 4π T / V_D = 23.7 bar), 1950 N m at 1900 RPM. Valid 500–2300 RPM.
    """
    n = np.asarray(rpm, dtype=float)
    if np.any(~np.isfinite(n)) or np.any(n < _FULL_LOAD_RPM[0]) or np.any(n > _FULL_LOAD_RPM[-1]):
        raise VsensorError(
            f"full_load_torque: rpm must lie in [{_FULL_LOAD_RPM[0]:g}, {_FULL_LOAD_RPM[-1]:g}], got {rpm!r}"
        )
    out = _FULL_LOAD(n)
    return out if out.ndim else float(out)


@dataclass(frozen=True)
class AirPath:
    """Speed and load maps of an engine's air path and injection (all assumed; the defaults
    are the DC13-class engine's, and reproduce its maps exactly).

    ``boost_max`` [Pa] boost above ambient at full load once the turbocharger has spooled
    up (0: naturally aspirated), ``spool_rpm`` (start, full) [RPM] of the spool-up (the
    boost share rises from 0.6 to 1 between them); ``map_rpm`` (low, high) [RPM] the speeds
    the injection-timing and burn-duration maps are written between (the engine's low and
    rated working speeds), the exhaust back pressure grows with (rpm / high)²;
    ``back_pressure`` [Pa] the exhaust restriction at full load and that speed.
    ``throttle_min`` [Pa abs] > 0 makes the engine throttled (a spark-ignition engine's
    load control): the intake-manifold pressure then rises linearly with the load from
    ``throttle_min`` at zero load to ``wot_pressure`` [Pa abs] (wide-open throttle, the
    air filter's and throttle body's loss below ambient) plus the boost; 0 (the default) is
    the diesel's unthrottled intake.
    """

    boost_max: float = 2.2e5
    spool_rpm: tuple = (800.0, 1200.0)
    map_rpm: tuple = (800.0, 1900.0)
    back_pressure: float = 0.30e5
    throttle_min: float = 0.0
    wot_pressure: float = 0.97e5


#: The DC13-class engine's air path.
DC13_AIR = AirPath()


def boost_pressure(rpm, load, air: AirPath | None = None) -> np.ndarray:
    """Intake-manifold (boost) pressure [Pa abs] vs speed [RPM] and load [-] (assumed map).

    1.0 bar + 2.2 bar · load^1.2 · s(rpm), where s rises from 0.6 at 800 RPM to 1 at 1200 RPM
    and above (turbocharger spool-up): 3.2 bar at full load from 1200 RPM (DC13 class;
    another engine's ``air`` gives its own boost and spool-up speeds).
    """
    a = DC13_AIR if air is None else air
    lo, hi = float(a.spool_rpm[0]), float(a.spool_rpm[1])
    n = np.asarray(rpm, dtype=float)
    s = np.clip(0.6 + 0.4 * (n - lo) / (hi - lo), 0.45, 1.0)
    ld = np.asarray(load, dtype=float)
    if a.throttle_min > 0:  # throttled: the manifold pressure follows the load (trapped air ~ torque)
        return a.throttle_min + (a.wot_pressure - a.throttle_min) * np.clip(ld, 0.0, 1.0) \
            + a.boost_max * ld ** 1.2 * s
    return 1.0e5 + a.boost_max * ld ** 1.2 * s


# ----------------------------------------------------------------------------- conditions
@dataclass(frozen=True)
class OperatingConditions:
    """Combustion and gas-exchange settings of one working point (all SI unless ``_deg``).

    Attributes
    ----------
    rpm : engine speed [RPM]; load : fraction of full-load brake torque [-].
    p_intake, p_exhaust : mean intake / exhaust manifold pressure [Pa abs].
    T_intake : intake-manifold temperature [K] (after the charge-air cooler).
    fuel_mass : injected fuel per cylinder and cycle [kg] (pilot + main).
    pilot_fraction : share of the fuel in the pilot injection [-].
    soi_pilot_deg, soi_main_deg : starts of injection [deg], the cylinder's own angle
        relative to its firing TDC (negative before TDC).
    ignition_delay_pilot_deg, ignition_delay_main_deg : SOI → start of combustion [deg].
    duration_pilot_deg, duration_main_deg : Wiebe durations (0 → 99.9 % burned) [deg].
    wiebe_m_pilot, wiebe_m_main, wiebe_a : Wiebe shape factors m and efficiency a [-].
    combustion_efficiency : η_c, fraction of the fuel energy released [-].
    T_wall : mean combustion-chamber wall temperature [K] (Woschni heat loss).
    T_residual : residual-gas temperature at IVC [K].
    woschni_scale : multiplier of the Woschni coefficient [-] (0 = adiabatic).
    target_brake_torque, friction_torque, auxiliary_torque : what the fuel mass was
        calibrated against [N m] (brake = indicated net − friction − auxiliaries); NaN when
        the conditions were built by hand.
    """

    rpm: float
    load: float
    p_intake: float  # Pa abs
    T_intake: float  # K
    p_exhaust: float  # Pa abs
    fuel_mass: float  # kg per cylinder per cycle
    pilot_fraction: float = 0.05
    soi_pilot_deg: float = -14.0
    soi_main_deg: float = -4.0
    ignition_delay_pilot_deg: float = 6.0
    ignition_delay_main_deg: float = 2.0
    duration_pilot_deg: float = 10.0
    duration_main_deg: float = 60.0
    wiebe_m_pilot: float = 2.0
    wiebe_m_main: float = 1.0
    wiebe_a: float = WIEBE_A
    combustion_efficiency: float = 0.98
    T_wall: float = 450.0  # K
    T_residual: float = 800.0  # K, residual-gas temperature at IVC
    woschni_scale: float = 1.0
    target_brake_torque: float = float("nan")
    friction_torque: float = float("nan")
    auxiliary_torque: float = float("nan")

    def __post_init__(self) -> None:
        for fld in dataclasses.fields(self):  # store plain floats (JSON-friendly, hashable)
            v = getattr(self, fld.name)
            try:
                object.__setattr__(self, fld.name, float(v))
            except (TypeError, ValueError):
                raise VsensorError(f"OperatingConditions.{fld.name}: must be a number, got {v!r}") from None
        for name in ("rpm", "p_intake", "T_intake", "p_exhaust", "duration_pilot_deg",
                     "duration_main_deg", "wiebe_a", "T_wall", "T_residual"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise VsensorError(f"OperatingConditions.{name}: must be a finite number > 0, got {v!r}")
        for name in ("fuel_mass", "woschni_scale", "wiebe_m_pilot", "wiebe_m_main"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise VsensorError(f"OperatingConditions.{name}: must be a finite number >= 0, got {v!r}")
        for name in ("pilot_fraction", "combustion_efficiency"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 1):
                raise VsensorError(f"OperatingConditions.{name}: must lie in [0, 1], got {v!r}")

    @property
    def soc_pilot_deg(self) -> float:
        """Start of pilot combustion [deg] = SOI + ignition delay."""
        return self.soi_pilot_deg + self.ignition_delay_pilot_deg

    @property
    def soc_main_deg(self) -> float:
        """Start of main combustion [deg] = SOI + ignition delay."""
        return self.soi_main_deg + self.ignition_delay_main_deg

    def replace(self, **changes) -> "OperatingConditions":
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-JSON dictionary of every field (NaN stays float('nan'))."""
        return {k: float(v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "OperatingConditions":
        """Inverse of :meth:`to_dict`."""
        known = {f.name for f in dataclasses.fields(cls)}
        bad = set(data) - known
        if bad:
            raise VsensorError(f"OperatingConditions: unknown keys {sorted(bad)}")
        return cls(**{k: float(v) for k, v in data.items()})


def _spark_conditions(rpm: float, load: float, fuel_mass: float, a: AirPath, p_in: float,
                      retard_deg: float) -> OperatingConditions:
    """Speed/load map of a spark-ignition engine (all assumed, typical of a port-injected
    or direct-injected gasoline engine, Heywood 1988 ch. 9): one premixed burn (a single
    Wiebe, no pilot) of 26–39° (0 → 99.9 %; longer at part load, where the throttled
    charge carries more residual gas, and at high speed), shape m = 2 (Heywood's fit of
    SI burns), phased for CA50 7–13° after TDC (MBT timing near 8°, retarded towards
    full load as a knock limit would), spark 0.3 ms before the start of the burn."""
    n_lo, n_hi = float(a.map_rpm[0]), float(a.map_rpm[1])
    x = min(max((rpm - n_lo) / (n_hi - n_lo), 0.0), 1.0)
    deg_per_ms = 6.0 * rpm / 1000.0
    dur = 26.0 + 8.0 * (1.0 - load) + 5.0 * x
    m = 2.0
    ca50 = 7.0 + 6.0 * load**2 + retard_deg
    soc = ca50 - dur * (math.log(2.0) / WIEBE_A) ** (1.0 / (m + 1.0))  # Wiebe: x_b = 1/2 there
    delay = 0.3 * deg_per_ms
    p_ex = 1.0e5 + 0.04e5 + a.back_pressure * load * (rpm / n_hi) ** 2 + max(p_in - 1.0e5, 0.0)
    return OperatingConditions(
        rpm=rpm, load=load, p_intake=p_in, T_intake=315.0 + 10.0 * load, p_exhaust=p_ex, fuel_mass=float(fuel_mass),
        pilot_fraction=0.0, soi_pilot_deg=soc - delay - 10.0, soi_main_deg=soc - delay,
        ignition_delay_pilot_deg=delay, ignition_delay_main_deg=delay, duration_pilot_deg=10.0,
        duration_main_deg=dur, wiebe_m_pilot=2.0, wiebe_m_main=m, combustion_efficiency=0.95 + 0.02 * load,
        T_wall=420.0 + 50.0 * load, T_residual=700.0 + 300.0 * load)


def _base_conditions(rpm: float, load: float, fuel_mass: float, soi_retard_deg: float = 0.0,
                     air: AirPath | None = None, ignition: str = "compression") -> OperatingConditions:
    """Speed/load map of everything except the fuel mass (all maps assumed); ``ignition``
    ``"spark"`` takes :func:`_spark_conditions`."""
    load = float(load)
    rpm = float(rpm)
    a = DC13_AIR if air is None else air
    n_lo, n_hi = float(a.map_rpm[0]), float(a.map_rpm[1])
    span = n_hi - n_lo
    deg_per_ms = 6.0 * rpm / 1000.0  # crank degrees per millisecond
    p_in = float(boost_pressure(rpm, load, a))
    if ignition == "spark":
        return _spark_conditions(rpm, load, fuel_mass, a, p_in, soi_retard_deg)
    # Exhaust back pressure: above boost, more so at high speed and load (turbine restriction).
    p_ex = p_in + 0.10e5 + a.back_pressure * load * (rpm / n_hi) ** 2
    T_in = 300.0 + 25.0 * load  # charge-air cooled intake (assumed)
    # Ignition delays in ms, shorter at high load (hotter charge, higher pressure).
    id_pilot_ms = 0.75 - 0.30 * load
    id_main_ms = 0.35 - 0.15 * load  # short: the main fuel enters the burning pilot
    soi_main = -7.0 + 1.5 * load - 3.0 * (rpm - n_lo) / span + soi_retard_deg
    soi_pilot = soi_main - 8.0 - 4.0 * (rpm - n_lo) / span
    # Durations in deg: longer with more fuel (diffusion burning) and with speed.
    dur_main = 38.0 + 24.0 * load + 8.0 * (rpm - n_lo) / span
    dur_pilot = 8.0 + 2.0 * (rpm - n_lo) / span
    return OperatingConditions(
        rpm=rpm, load=load, p_intake=p_in, T_intake=T_in, p_exhaust=p_ex, fuel_mass=float(fuel_mass),
        pilot_fraction=0.02 + 0.06 * (1.0 - load),
        soi_pilot_deg=soi_pilot, soi_main_deg=soi_main,
        ignition_delay_pilot_deg=id_pilot_ms * deg_per_ms,
        ignition_delay_main_deg=id_main_ms * deg_per_ms,
        duration_pilot_deg=dur_pilot, duration_main_deg=dur_main,
        wiebe_m_pilot=2.0, wiebe_m_main=0.9 + 0.3 * load,
        combustion_efficiency=0.97 + 0.015 * load,
        T_wall=430.0 + 60.0 * load,
        T_residual=440.0 + 420.0 * load,  # fits the model's own exhaust-stroke temperature (±40 K)
    )


def _calibration_grid() -> np.ndarray:
    return np.arange(-360.0, 360.0, 0.5)  # IMEP within 0.05 % of the 0.1-deg value


def brake_torque_from_imep(imep_net, friction_torque, auxiliary_torque, spec: EngineSpec) -> np.ndarray:
    """Mean brake torque [N m] = IMEP_net V_D / (4π) − T_fric − T_aux (Eq. 4.1 with n_r = 2)."""
    return np.asarray(imep_net) * spec.displacement / (4.0 * math.pi) - friction_torque - auxiliary_torque


@functools.lru_cache(maxsize=512)
def _calibrated(rpm: float, load: float, spec: EngineSpec, t_fric: float, t_aux: float,
                t_target: float, air: AirPath | None = None) -> OperatingConditions:
    grid = _calibration_grid()
    t_ind_target = t_target + t_fric + t_aux  # indicated (net) torque the cylinders must give
    w_cyl = t_ind_target * 4.0 * math.pi / spec.n_cyl  # net work per cylinder and cycle [J]
    vd = spec.displacement_per_cylinder
    retard = 0.0
    for _ in range(4):  # peak-pressure limiter loop (rarely more than one pass)
        m0 = max(w_cyl, 50.0) / (0.45 * LHV_DIESEL)
        cond = _base_conditions(rpm, load, m0, retard, air, spec.ignition)
        # net work vs fuel scale: quadratic through three points, then one local secant step
        s3 = np.array([0.8, 1.0, 1.2])
        w3 = imep(cylinder_pressure(grid, cond, spec, fuel_scale=s3), grid, spec)[1] * vd
        c2, c1, c0 = np.polyfit(s3, w3, 2)
        roots = np.roots([c2, c1, c0 - w_cyl])
        roots = roots[np.isreal(roots)].real
        s_new = float(roots[np.argmin(np.abs(roots - 1.0))]) if roots.size else float((w_cyl - c0) / c1)
        s2 = np.array([s_new, s_new * 1.01])
        p2 = cylinder_pressure(grid, cond, spec, fuel_scale=s2)
        w2 = imep(p2, grid, spec)[1] * vd
        s_new = s2[0] + (w_cyl - w2[0]) * (s2[1] - s2[0]) / (w2[1] - w2[0])
        if not (math.isfinite(s_new) and s_new > 0):
            raise VsensorError(
                f"operating_conditions: no positive fuel mass gives {t_target:.1f} N m brake torque "
                f"at {rpm:g} RPM (friction {t_fric:.1f} N m, auxiliaries {t_aux:.1f} N m)"
            )
        cond = cond.replace(fuel_mass=m0 * s_new)
        p_max = float(p2[0].max()) + (s_new - s2[0]) / (s2[1] - s2[0]) * float(p2[1].max() - p2[0].max())
        if p_max <= P_MAX_LIMIT:
            break
        retard += (p_max - P_MAX_LIMIT) / 2.5e5 + 0.2  # about 2.5 bar per deg of main SOI (assumed)
    return cond.replace(target_brake_torque=t_target, friction_torque=t_fric, auxiliary_torque=t_aux)


def operating_conditions(rpm, load, spec: EngineSpec, friction_torque=None, auxiliary_torque=None,
                         target_brake_torque=None, air: AirPath | None = None) -> OperatingConditions:
    """Map speed [RPM] and load [-, fraction of full-load torque] to combustion settings.

    Boost (:func:`boost_pressure`), exhaust back pressure, ignition delays (ms, so degrees
    grow with speed), durations and SOI depend on speed and load (assumed maps). The fuel mass
    [kg/cyl/cycle] is calibrated with secant steps (net IMEP is nearly linear in fuel) so that

        IMEP_net V_D / (4π) − friction_torque − auxiliary_torque = target_brake_torque

    (default target ``load · full_load_torque(rpm)``). ``friction_torque`` and
    ``auxiliary_torque`` [N m] default to the nominal mean models at 90 °C oil
    (:func:`vsensor.models.torques.friction_torque`, :func:`vsensor.models.torques.auxiliary_torque`); the
    test cell passes its true ones. If the peak pressure exceeds :data:`P_MAX_LIMIT` the main
    injection is retarded and the fuel recalibrated (as an ECU's peak-pressure limiter).
    ``air`` (:class:`AirPath`) the engine's air-path and injection maps (default: the
    DC13 class's). Results are cached.
    """
    rpm = float(rpm)
    load = float(load)
    if not (math.isfinite(load) and 0.0 <= load <= 1.1):
        raise VsensorError(f"operating_conditions: load must lie in [0, 1.1], got {load!r}")
    if target_brake_torque is None:  # the DC13 class's full-load curve
        t_target = load * float(full_load_torque(rpm))
    else:
        t_target = float(target_brake_torque)
    t_fric = float(torques.friction_torque(rpm, 90.0, spec)) if friction_torque is None else float(friction_torque)
    t_aux = float(torques.auxiliary_torque(rpm, 90.0, spec)) if auxiliary_torque is None else float(auxiliary_torque)
    if air is None:
        return _calibrated(rpm, load, spec, t_fric, t_aux, t_target)
    return _calibrated(rpm, load, spec, t_fric, t_aux, t_target, air)


# ----------------------------------------------------------------------------- heat release
def _wiebe(theta_deg, soc_deg, dur_deg, m, a):
    """Wiebe burned fraction W and dW/dθ [1/deg]; broadcasting."""
    y = np.maximum((theta_deg - soc_deg) / dur_deg, 0.0)
    ym = y**m
    e = np.exp(-a * ym * y)
    w = 1.0 - e
    dw = a * (m + 1.0) / dur_deg * ym * e
    return w, dw


def mass_fraction_burned(theta_deg, cond: OperatingConditions, timing_offset_deg=0.0):
    """Double-Wiebe mass fraction burned x_b(θ) [-] and dx_b/dθ [1/deg], shape B + (N,).

    ``theta_deg`` the cylinder's own angle [deg]; ``timing_offset_deg`` shifts both starts of
    combustion (broadcast to a batch shape B).
    """
    th = np.asarray(theta_deg, dtype=float)
    off = np.asarray(timing_offset_deg, dtype=float)[..., None]
    wp, dwp = _wiebe(th, cond.soc_pilot_deg + off, cond.duration_pilot_deg, cond.wiebe_m_pilot, cond.wiebe_a)
    wm, dwm = _wiebe(th, cond.soc_main_deg + off, cond.duration_main_deg, cond.wiebe_m_main, cond.wiebe_a)
    f = cond.pilot_fraction
    return f * wp + (1 - f) * wm, f * dwp + (1 - f) * dwm


def heat_release_rate(theta_deg, cond: OperatingConditions, fuel_scale=1.0, timing_offset_deg=0.0):
    """Combustion heat-release rate dQ_c/dθ [J/deg], shape B + (N,) (double Wiebe × η_c m_f LHV)."""
    fs = np.asarray(fuel_scale, dtype=float)
    _, dx = mass_fraction_burned(theta_deg, cond, timing_offset_deg)
    return (cond.combustion_efficiency * cond.fuel_mass * LHV_DIESEL) * fs[..., None] * dx


# ----------------------------------------------------------------------------- valves
def _valve_area(theta_deg, open_deg, close_deg, cda_max):
    """Effective flow area C_d A [m^2], half-sine lift between open and close (cyclic, 720 deg)."""
    dur = close_deg - open_deg
    psi = np.mod(np.asarray(theta_deg, dtype=float) - open_deg, 720.0)
    return np.where(psi < dur, cda_max * np.sin(np.pi * np.minimum(psi, dur) / dur), 0.0)


# ----------------------------------------------------------------------------- simulation
@dataclass
class CycleResult:
    """Full state of :func:`simulate_cycle` (batch shape B, grid N).

    p [Pa] and T [K] of shape B + (N,); ``closed`` (N,) bool mask of the closed part
    (IVC ≤ θ < EVO); ``mass`` [kg] trapped mass B; ``residual_fraction`` [-] B;
    ``q_released`` [J] cumulative combustion heat B + (N,) (zero outside the closed part,
    constant after EVO); ``q_wall`` [J] cumulative wall heat loss over the closed part;
    ``fuel_energy`` [J] m_f fuel_scale LHV, B.
    """

    theta_deg: np.ndarray
    p: np.ndarray
    T: np.ndarray
    closed: np.ndarray
    mass: np.ndarray
    residual_fraction: np.ndarray
    q_released: np.ndarray
    q_wall: np.ndarray
    fuel_energy: np.ndarray
    i_ivc: int
    i_evo: int


def _check_grid(theta_deg) -> np.ndarray:
    th = np.asarray(theta_deg, dtype=float)
    if th.ndim != 1 or th.size < 720:
        raise VsensorError(f"cylinder_pressure: theta_deg must be a 1-D grid of >= 720 points, got shape {th.shape}")
    d = np.diff(th)
    if not np.all(np.isfinite(th)) or np.any(d <= 0):
        raise VsensorError("cylinder_pressure: theta_deg must be finite and strictly increasing")
    if th[0] < -360.0 - 1e-9 or th[-1] >= 360.0 or th[0] > -359.0 or th[-1] < 359.0 or d.max() > 1.0:
        raise VsensorError(
            "cylinder_pressure: theta_deg must cover one cycle [-360, 360) deg with steps <= 1 deg, "
            f"got [{th[0]:g}, {th[-1]:g}] with max step {d.max():g}"
        )
    return th


def _open_march(th, V, dV, h, Ai, Ae, seq, p0, T_exh, T_intake_phase, cond, omega, out_p=None, out_T=None):
    """Gas-exchange march over the grid indices ``seq`` (exponential step in p, see module doc).

    ``T_exh(p)`` the cylinder gas temperature [K] during the exhaust phase (θ ≥ IVC),
    ``T_intake_phase`` [K] during the intake phase (θ < IVC). Returns p after the last step.
    """
    p_in, p_ex = cond.p_intake, cond.p_exhaust
    s_in = math.sqrt(cond.T_intake * p_in)
    c_flow = math.sqrt(2.0 * R_GAS) / omega  # ṁ R T_up / (V ω) = C_d A sqrt(2 R T_up p_up Δp) / (V ω)
    p = p0.copy()
    for i in seq:
        if out_p is not None:
            out_p[i] = p
        Tc = T_intake_phase if th[i] < IVC_DEG else T_exh(p)
        if out_T is not None:
            out_T[i] = Tc
        g = 1.0 + R_GAS / (C_V0 + K_CV * (Tc - T_CV_REF))
        k = g * (dV[i] / V[i])
        rhs = -k * p
        ai, ae = Ai[i], Ae[i]
        if ai > 0.0:
            dp = p_in - p
            adp = np.abs(dp)
            p_up = np.maximum(p, p_in)
            s_up = np.where(dp > 0, s_in, np.sqrt(Tc * p))
            geff = np.sqrt(np.minimum(adp, CHOKE_FRACTION * p_up) + DP_REGULARISE) / (adp + DP_REGULARISE)
            b = (g * (c_flow * ai / V[i])) * s_up * geff
            k = k + b
            rhs = rhs + b * dp
        if ae > 0.0:
            dp = p_ex - p
            adp = np.abs(dp)
            p_up = np.maximum(p, p_ex)
            # exhaust back-flow gas is taken at the cylinder gas temperature (assumed)
            geff = np.sqrt((np.minimum(adp, CHOKE_FRACTION * p_up) + DP_REGULARISE) * Tc * p_up) / (adp + DP_REGULARISE)
            b = (g * (c_flow * ae / V[i])) * geff
            k = k + b
            rhs = rhs + b * dp
        hi = h[i]
        p = p + rhs * (hi * exprel(-k * hi))
    return p


def simulate_cycle(theta_deg, cond: OperatingConditions, spec: EngineSpec, fuel_scale=1.0,
                   timing_offset_deg=0.0, heat_transfer: bool = True, _pressure_only: bool = False) -> CycleResult:
    """Run the single-zone cycle model (see the module docstring) and return the full state.

    ``theta_deg`` (N,) the cylinder's own crank-angle grid [deg] covering [-360, 360);
    ``fuel_scale`` [-] and ``timing_offset_deg`` [deg] broadcast to a batch shape B. The batch
    is the vectorised axis of one sequential march, so a (6, 50) batch costs little more
    than one trace. ``heat_transfer=False`` sets the Woschni heat transfer to zero.
    """
    th = _check_grid(theta_deg)
    N = th.size
    fs_b, to_b = np.broadcast_arrays(np.asarray(fuel_scale, dtype=float), np.asarray(timing_offset_deg, dtype=float))
    bshape = fs_b.shape
    fs = np.ascontiguousarray(fs_b, dtype=float).reshape(-1)
    to = np.ascontiguousarray(to_b, dtype=float).reshape(-1)
    if np.any(~np.isfinite(fs)) or np.any(fs < 0) or np.any(~np.isfinite(to)):
        raise VsensorError("cylinder_pressure: fuel_scale must be finite >= 0 and timing_offset_deg finite")
    B = fs.size

    rad = np.deg2rad(th)
    V = cylinder_volume(rad, spec)
    dV = cylinder_volume_derivative(rad, spec)  # m^3/rad
    h = np.diff(rad, append=rad[0] + 4.0 * math.pi)  # rad, step i -> i+1 (cyclic)
    omega = cond.rpm * 2.0 * math.pi / 60.0
    # Wall area: head + piston crown/bowl + exposed liner (m^2).
    Aw = (HEAD_AREA_FACTOR + PISTON_AREA_FACTOR) * spec.piston_area + math.pi * spec.bore * (
        spec.clearance_volume / spec.piston_area + piston_position(rad, spec))
    sp_mean = 2.0 * spec.stroke * cond.rpm / 60.0

    i_ivc = int(np.searchsorted(th, IVC_DEG))
    i_evo = int(np.searchsorted(th, EVO_DEG))
    closed = np.zeros(N, dtype=bool)
    closed[i_ivc:i_evo] = True
    # valve flow areas scale with the bore area (the constants are the 130-mm DC13 bore's)
    size = (spec.bore / 0.130) ** 2
    Ai = _valve_area(th, IVO_DEG, IVC_DEG + 720.0, CDA_INTAKE * size)
    Ae = _valve_area(th, EVO_DEG, EVC_DEG, CDA_EXHAUST * size)

    p_out = np.empty((N, B))
    T_out = None if _pressure_only else np.empty((N, B))

    # Trapped mixture at IVC (given p_ivc), closed form: residual in the clearance volume.
    m_res = cond.p_exhaust * spec.clearance_volume / (R_GAS * cond.T_residual)
    T_fresh = cond.T_intake + INTAKE_HEATING
    V_ivc = V[i_ivc]

    def ivc_state(p_ivc):
        pv_r = p_ivc * V_ivc / R_GAS  # = m_tot T_ivc
        m_fresh = np.maximum(pv_r - m_res * cond.T_residual, 1e-12) / T_fresh
        m_tot = m_fresh + m_res
        return m_tot, pv_r / m_tot, m_res / m_tot

    # Pass A: from late in the exhaust stroke (p = p_exhaust, T = T_residual) to IVC on the
    # same grid. It does not depend on fuel or timing, so one trace serves the whole batch.
    _, T_ivc_guess, _ = ivc_state(np.array([cond.p_intake]))
    T_res = np.array([cond.T_residual])
    seq_a = list(range(int(np.searchsorted(th, PASS_A_START_DEG)), N)) + list(range(0, i_ivc))
    p_ivc = np.broadcast_to(_open_march(th, V, dV, h, Ai, Ae, seq_a, np.array([cond.p_exhaust]),
                                        lambda p: T_res, T_ivc_guess, cond, omega), (B,))
    m, T_ivc, x_res = ivc_state(p_ivc)

    # ---- closed part: Heun in u (specific internal energy) ------------------------------
    dq_c = heat_release_rate(th[i_ivc:i_evo + 1], cond, fs, to).T * (180.0 / math.pi)  # J/rad, (Nc+1, B)
    wscale = cond.woschni_scale if heat_transfer else 0.0
    kw = wscale * 3.26 * spec.bore**-0.2 * 1e-3**0.8 / omega  # Woschni with p in Pa -> kPa; per rad
    # Woschni combustion term from the start of (pilot) combustion on, per trace
    burning = th[i_ivc:i_evo + 1, None] >= (cond.soc_pilot_deg + to)[None, :]  # (Nc+1, B)
    c2 = burning * (WOSCHNI_C2 * spec.displacement_per_cylinder / V_ivc * (T_ivc / p_ivc))[None, :]
    p_mot = p_ivc[None, :] * ((V_ivc / V[i_ivc:i_evo + 1]) ** N_MOTORED_REF)[:, None]  # (Nc+1, B)
    Tw = cond.T_wall
    inv_m = 1.0 / m
    mR = m * R_GAS
    c1w = WOSCHNI_C1 * sp_mean
    sq0 = C_V0 * C_V0
    k2 = 2.0 * K_CV

    def f(j, u):
        i = i_ivc + j
        T = T_CV_REF + (np.sqrt(sq0 + k2 * u) - C_V0) / K_CV
        p = mR * T / V[i]
        if wscale > 0:
            w = c1w + c2[j] * np.maximum(p - p_mot[j], 0.0)
            hq = (kw * Aw[i]) * (p * w) ** 0.8 * T**-0.55 * (T - Tw)
            return (dq_c[j] - hq - p * dV[i]) * inv_m, p, T, hq
        return (dq_c[j] - p * dV[i]) * inv_m, p, T, 0.0

    u = _u_of_T(T_ivc)
    qw = np.zeros(B)
    qw_out = None if _pressure_only else np.zeros((N, B))
    fk, p, T, hq = f(0, u)
    for j in range(i_evo - i_ivc):
        i = i_ivc + j
        p_out[i] = p
        if T_out is not None:
            T_out[i] = T
            qw_out[i] = qw
        hh = h[i]
        f1, _, _, hq1 = f(j + 1, u + hh * fk)
        u = u + 0.5 * hh * (fk + f1)
        qw = qw + 0.5 * hh * (hq + hq1)
        fk, p, T, hq = f(j + 1, u)
    p_evo, T_evo = p, T  # state at i_evo (the first open point)

    # Pass C: EVO -> exhaust -> intake -> IVC from the EVO state (isentropic blowdown).
    g_evo = 1.0 + R_GAS / (C_V0 + K_CV * (T_evo - T_CV_REF))
    expo = (g_evo - 1.0) / g_evo

    def T_exh(pp):
        return T_evo * (pp / p_evo) ** expo

    seq_c = list(range(i_evo, N)) + list(range(0, i_ivc))
    p_ivc_c = _open_march(th, V, dV, h, Ai, Ae, seq_c, p_evo, T_exh, T_ivc, cond, omega, p_out, T_out)
    # Blend the small mismatch at IVC over the intake stroke so the trace is continuous.
    mismatch = p_ivc_c - p_ivc
    sel = th < IVC_DEG
    w_blend = (th[sel] + 360.0) / (IVC_DEG + 360.0)
    p_out[sel] -= w_blend[:, None] * mismatch[None, :]

    def shape(a):
        return np.ascontiguousarray(a.T).reshape(bshape + (N,))

    if _pressure_only:
        return shape(p_out)
    cum = np.concatenate([np.zeros((1, B)), np.cumsum(0.5 * (dq_c[1:] + dq_c[:-1]) * h[i_ivc:i_evo, None], axis=0)])
    q_rel = np.zeros((N, B))
    q_rel[i_ivc:i_evo + 1] = cum
    q_rel[i_evo + 1:] = cum[-1]
    qw_out[i_evo:] = qw
    return CycleResult(
        theta_deg=th, p=shape(p_out), T=shape(T_out), closed=closed, mass=m.reshape(bshape),
        residual_fraction=x_res.reshape(bshape), q_released=shape(q_rel), q_wall=shape(qw_out),
        fuel_energy=(cond.fuel_mass * LHV_DIESEL * fs).reshape(bshape), i_ivc=i_ivc, i_evo=i_evo,
    )


def cylinder_pressure(theta_deg, cond: OperatingConditions, spec: EngineSpec, fuel_scale=1.0,
                      timing_offset_deg=0.0, heat_transfer: bool = True) -> np.ndarray:
    """Cylinder pressure p(θ) [Pa], shape B + (N,), from the single-zone model (module docstring).

    ``theta_deg`` (N,) the cylinder's own crank angle [deg], one full cycle [-360, 360)
    (0 = firing TDC), steps <= 1 deg (0.1–0.25 deg recommended). ``fuel_scale`` [-]
    (multiplies ``cond.fuel_mass``) and ``timing_offset_deg`` [deg] (shifts both starts of
    combustion) broadcast to a batch shape B, e.g. (n_cyl, n_cycles); all traces are marched
    together. ``heat_transfer=False`` makes the closed part adiabatic.
    """
    return simulate_cycle(theta_deg, cond, spec, fuel_scale, timing_offset_deg, heat_transfer, _pressure_only=True)


def engine_pressures(theta_deg, cond: OperatingConditions, spec: EngineSpec, fuel_scale=None,
                     timing_offset_deg=None, own_step_deg: float = 0.2, heat_transfer: bool = True):
    """All cylinders' pressures [Pa] on the ENGINE crank-angle grid, shape (n_cyl, N).

    ``theta_deg`` (N,) engine crank angle [deg] (0 = cylinder 1 at firing TDC), increasing,
    e.g. the bench's 0.1-deg grid from 0 over ``n_cycles`` cycles. ``fuel_scale`` and
    ``timing_offset_deg`` have shape (n_cyl, n_cycles) (e.g. from :func:`draw_variations`;
    default: no variation, one cycle per 720 deg of the grid). Cylinder ``c``'s cycle ``k`` is
    its own angle θ − tdc_c − 720 k in [−360, 360), i.e. it runs from the gas-exchange TDC
    before its k-th firing TDC (tdc_c + 720 k) to the one after; angles before the first or
    after the last cycle use the first / last cycle's trace (periodic continuation). Traces
    are computed in one batched call on a ``own_step_deg`` grid and interpolated linearly.
    """
    th = np.asarray(theta_deg, dtype=float)
    if th.ndim != 1 or th.size < 2 or np.any(np.diff(th) <= 0):
        raise VsensorError("engine_pressures: theta_deg must be a 1-D increasing grid [deg]")
    n_cyl = spec.n_cyl
    n_cycles = max(1, int(math.ceil((th[-1] - th[0]) / 720.0 - 1e-9)))
    if fuel_scale is None:
        fuel_scale = np.ones((n_cyl, n_cycles))
    if timing_offset_deg is None:
        timing_offset_deg = np.zeros_like(np.asarray(fuel_scale, dtype=float))
    fs, to = np.broadcast_arrays(np.asarray(fuel_scale, dtype=float), np.asarray(timing_offset_deg, dtype=float))
    if fs.ndim != 2 or fs.shape[0] != n_cyl:
        raise VsensorError(f"engine_pressures: fuel_scale/timing_offset_deg must have shape ({n_cyl}, n_cycles), got {fs.shape}")
    n_cyc = fs.shape[1]
    own = np.arange(-360.0, 360.0, own_step_deg)
    traces = cylinder_pressure(own, cond, spec, fs, to, heat_transfer=heat_transfer)  # (n_cyl, n_cyc, M)
    M = own.size
    out = np.empty((n_cyl, th.size))
    for c in range(n_cyl):
        rel = th - spec.tdc_deg[c]
        k = np.clip(np.floor((rel + 360.0) / 720.0).astype(int), 0, n_cyc - 1)
        phi = np.mod(rel + 360.0, 720.0)  # own angle + 360, in [0, 720)
        x = phi / own_step_deg
        j0 = np.floor(x).astype(int) % M
        frac = x - np.floor(x)
        j1 = j0 + 1
        # the sample after the last own-grid point is the next cycle's first point
        k1 = np.where(j1 >= M, np.minimum(k + 1, n_cyc - 1), k)
        j1 = np.where(j1 >= M, 0, j1)
        out[c] = (1.0 - frac) * traces[c, k, j0] + frac * traces[c, k1, j1]
    return out


# ----------------------------------------------------------------------------- IMEP
def imep(p, theta_deg, spec: EngineSpec):
    """Gross and net indicated mean effective pressure [Pa] of pressure traces ``p`` [Pa].

    ``p`` shape (..., N) on the cylinder's own grid ``theta_deg`` (N,) [deg] covering one cycle
    [-360, 360). Gross: ∫p dV over compression and expansion (−180…180°) / V_d; net: ∮p dV
    over the whole 720° cycle / V_d (gross − pumping). Trapezoid in V (segments
    (p_i + p_{i+1})/2 (V_{i+1} − V_i), closed around the cycle for the net value).
    """
    th = np.asarray(theta_deg, dtype=float)
    p = np.asarray(p, dtype=float)
    V = cylinder_volume(np.deg2rad(th), spec)
    dV = np.roll(V, -1) - V
    pm = 0.5 * (p + np.roll(p, -1, axis=-1))
    seg = pm * dV
    nxt = np.roll(th, -1)
    gross_mask = (th >= -180.0) & (nxt <= 180.0) & (nxt > th)
    vd = spec.displacement_per_cylinder
    return (seg * gross_mask).sum(axis=-1) / vd, seg.sum(axis=-1) / vd


# ----------------------------------------------------------------------------- variation
def draw_variations(rng: np.random.Generator, n_cyl: int, n_cycles: int, cond: OperatingConditions | None = None) -> dict:
    """Seeded cylinder-to-cylinder and cycle-to-cycle variation, each shape (n_cyl, n_cycles).

    ``fuel_scale`` = 1 + δ_cyl + δ_cycle, ``timing_offset_deg`` = τ_cyl + τ_cycle [deg]: δ_cyl
    ~ N(0, SIGMA_FUEL_CYL) and τ_cyl ~ N(0, SIGMA_TIMING_CYL_DEG) fixed per cylinder (their
    mean over the cylinders removed: the governor keeps the total fuel), δ_cycle ~
    N(0, SIGMA_FUEL_CYCLE·g) and τ_cycle ~ N(0, SIGMA_TIMING_CYCLE_DEG·g) per cylinder and cycle,
    with g = 1 + LOW_LOAD_CCV_GAIN (1 − load) when ``cond`` is given (more cyclic variation at
    part load), else g = 1. Draw order: cylinder fuel, cylinder timing, cycle fuel, cycle timing.
    """
    if not isinstance(rng, np.random.Generator):
        raise VsensorError("draw_variations: rng must be a numpy.random.Generator (use np.random.default_rng(seed))")
    n_cyl, n_cycles = int(n_cyl), int(n_cycles)
    if n_cyl < 1 or n_cycles < 1:
        raise VsensorError(f"draw_variations: n_cyl and n_cycles must be >= 1, got {n_cyl}, {n_cycles}")
    g = 1.0 if cond is None else 1.0 + LOW_LOAD_CCV_GAIN * (1.0 - min(max(cond.load, 0.0), 1.0))
    d_cyl = rng.normal(0.0, SIGMA_FUEL_CYL, n_cyl)
    t_cyl = rng.normal(0.0, SIGMA_TIMING_CYL_DEG, n_cyl)
    if n_cyl > 1:
        d_cyl = d_cyl - d_cyl.mean()
        t_cyl = t_cyl - t_cyl.mean()
    d_cyc = rng.normal(0.0, SIGMA_FUEL_CYCLE * g, (n_cyl, n_cycles))
    t_cyc = rng.normal(0.0, SIGMA_TIMING_CYCLE_DEG * g, (n_cyl, n_cycles))
    fuel = np.maximum(1.0 + d_cyl[:, None] + d_cyc, 0.0)
    return {"fuel_scale": fuel, "timing_offset_deg": t_cyl[:, None] + t_cyc}


# ----------------------------------------------------------------------------- manifolds
def manifold_pressures(theta_deg, cond: OperatingConditions, spec: EngineSpec):
    """Intake and exhaust manifold pressures [Pa] on the ENGINE crank-angle grid [deg].

    ``theta_deg`` engine crank angle (0 = cylinder 1 at firing TDC), any shape. Mean values
    are ``cond.p_intake`` and ``cond.p_exhaust`` exactly over a cycle; the pulsation is at
    the firing frequency (n_cyl/2 per revolution = 3rd engine order for six cylinders) plus
    its 2nd harmonic. Exhaust pulses peak ≈ 50° after each cylinder's EVO (blowdown,
    amplitude 3–8 % of the mean rising with load); the intake dips during each intake
    stroke (1–2 %). Amplitudes and phases assumed.
    """
    th = np.deg2rad(np.asarray(theta_deg, dtype=float))
    order = spec.n_cyl / 2.0
    ph_ex = np.deg2rad(EVO_DEG + 50.0)
    ph_in = np.deg2rad(360.0 + 90.0)  # mid intake stroke of each cylinder: suction dip
    a_ex = 0.03 + 0.05 * cond.load
    a_in = 0.01 + 0.01 * cond.load
    x_ex = order * (th - ph_ex)
    x_in = order * (th - ph_in)
    p_ex = cond.p_exhaust * (1.0 + a_ex * np.cos(x_ex) + 0.3 * a_ex * np.cos(2 * x_ex + 0.5))
    p_in = cond.p_intake * (1.0 - a_in * np.cos(x_in) + 0.2 * a_in * np.cos(2 * x_in))
    return p_in, p_ex


# ----------------------------------------------------------------------------- faults
def apply_faults(fuel_scale, misfires=None, imbalance=None, n_warm: int = 0) -> np.ndarray:
    """Injected faults on a ``fuel_scale`` array (n_cyl, n_cycles incl. ``n_warm`` warm-up
    cycles), returned as a new array.

    ``misfires``: iterable of ``(cylinder, cycle)`` — the cylinder's injection is cut (fuel
    scale 0: a motored cycle) for that recorded cycle (0-based, firing at the cylinder's TDC
    + 720·cycle deg of the record). ``imbalance``: ``{cylinder: fraction}`` — the cylinder's
    fuel is scaled by 1 + fraction in every cycle (e.g. ``{3: 0.10, 5: -0.10}`` for ±10 %),
    on top of the seeded variations; the other cylinders are not compensated.
    """
    out = np.array(fuel_scale, dtype=float, copy=True)
    n_cyl, n_tot = out.shape
    for cyl, frac in (imbalance or {}).items():
        if not 1 <= int(cyl) <= n_cyl or not -1.0 < float(frac) < 1.0:
            raise VsensorError(f"imbalance {{{cyl!r}: {frac!r}}}: cylinder in 1..{n_cyl}, fraction in (-1, 1)")
        out[int(cyl) - 1] *= 1.0 + float(frac)
    for cyl, cyc in (misfires or ()):
        j = int(cyc) + int(n_warm)
        if not 1 <= int(cyl) <= n_cyl or not n_warm <= j < n_tot:
            raise VsensorError(f"misfire ({cyl!r}, {cyc!r}): cylinder in 1..{n_cyl}, cycle in 0..{n_tot - n_warm - 1}")
        out[int(cyl) - 1, j] = 0.0
    return out
