"""Model-based combustion estimator: every cylinder's heat release from the flywheel speed
(beyond the thesis).

Every cylinder's pressure is a physically parameterised single-zone trace of its own
(:func:`pressure_traces`); the parameters of *all* cylinders (Wiebe start, duration, shape,
released energy per cylinder, four engine-wide thermodynamic parameters and the mean loss
torque) are fitted jointly with :func:`scipy.optimize.least_squares` so that the
flywheel-speed harmonics they cause through the *linear* torsional model of the engine and
its load side (:func:`flywheel_response`, the chain of
:func:`vsensor.models.crankshaft.torsional_matrices` with ``with_load=True``; on an engine
described without a load side the engine's own chain, ending at the flywheel) match the
measured harmonics at all engine orders m/2, m = 1..M (half orders included: they carry
each cylinder's signature). Nothing here imports ``vsensor.testcell``; the combustion model
is the estimator's own, simpler than the test cell's.

Units: SI inside (Pa, m³, J, rad, rad/s, N m, kg m², s); angles in degrees in names ending
``_deg`` and in the Wiebe parameters (degrees of the cylinder's own crank angle, 0 = its
firing TDC); released energy in kJ.

Equations
---------
*Closed part (IVC → EVO)*, first law with the apparent (net) heat release Q(φ) and a ratio
of specific heats moving linearly with the burned fraction, γ(φ) = γ_c + (γ_e − γ_c) x_b(φ)
(Heywood 1988, ch. 9)::

    dp/dφ = −γ p V'/V + (γ − 1) Q'/V

linear in p with known coefficients, solved exactly by an integrating factor (cumulative
trapezoids, vectorised over cylinders)::

    ln E(φ) = ∫_IVC^φ γ dlnV,      p(φ) = [p_IVC + ∫_IVC^φ E (γ − 1) Q'/V dφ'] / E(φ)

γ_e is an *effective* expansion exponent that absorbs the wall-heat loss. Single Wiebe
(Vibe 1970): x_b = 1 − exp(−a ((φ − φ_s)/Δφ)^(m+1)), a = 6.908, Q = Q_tot x_b.

*Gas exchange*: held by the measured manifold channels. Intake stroke at the measured
intake-manifold pressure minus a valve-flow loss, p_int − dp (s'/r)², trapping ramp to
p_IVC = c_ivc p_int at IVC (c_ivc absorbs the data sheet's uncertain IVC timing); after EVO
an exponential blow-down to the exhaust stroke at the measured exhaust-manifold pressure
plus the loss, p_exh + dp (s'/r)². The loss dp [bar] (at peak piston speed) has a tight
prior about the quasi-steady throttling drop of the valves (:func:`throttling_dp_bar`,
Heywood 1988 §6.3: ½ ρ (A_p S̄_p / (C_i A_v))², so ∝ ρ S̄_p²), so that it cannot carry a
mismatch of the assumed loss torque: the pumping loop is then ≈ −(p_exh − p_int) − 4/3 dp
plus the blow-down past BDC, the manifold channels' difference, not a free parameter.

*Throw torque*, thesis Eq. (2.1) with the oscillating-mass term of Eq. (2.21)::

    T_i = (p_i − p0) A_p s'(φ_i) − m_osc s'(φ_i) s''(φ_i) ω̄²

*Torsional model*: thesis Eq. (2.26) extended by the load side (``spec.load``), 11 nodes
for the inline six. Without a load side (``spec.load`` None, an engine other than the DC13
preset described without one) the chain is the engine's own n_cyl + 3 nodes
(:class:`vsensor.models.crankshaft.TorsionalModel` with ``with_load=False``): it ends at the
flywheel, where the brake torque acts as a constant (it moves no harmonic m ≥ 1), with no
coupling or dynamometer dynamics; a real load side's inertia and compliance are then not
modelled, so the harmonics near the coupling/driveline resonance are misread. At a
stationary working point harmonic m of the 720° cycle (f_m = m ω̄/4π) maps linearly::

    ω̂_fw(m) = Σ_i G_i(j2πf_m) T̂_i(m),   G = e_fwᵀ (−ω² J + jω C + K)⁻¹ e_throw,i · jω

The residual is J_tot · jω_m (ω̂_model − ω̂_meas) / σ_m ("equivalent torque" units, so low
and high orders weigh alike), real and imaginary parts; plus hierarchical priors (each
cylinder's parameters about the engine mean), weak priors on the engine means and the
global parameters, the mean loss torque's prior about the nominal friction and auxiliary
models (Eq. 4.1–4.13), the IMEP/brake-torque balance, and optionally the pegged measured
pressures of the instrumented cylinders.

*Uncertainty*: Cov = s² (JᵀJ)⁻¹ at the solution with s² = ‖r‖²/(n_r − n_p) (the residual
variance, priors included), propagated to every metric and to the pressure trace by the
delta method, σ_g² = ∇g Cov ∇gᵀ (∇g by forward differences with respect to the cylinder's
own four parameters and the four global ones).

Why no TDC gap: the inversions divide by the crank lever s'(φ), which vanishes at the dead
centres, so the pressure is unobservable there. Here the pressure is never reconstructed
sample by sample: the few parameters of a physical trace are fitted to the whole cycle's
harmonics, and the trace at TDC follows from compression and the heat release.

References: thesis Eq. 2.1–2.4, 2.21, 2.26 (Gustafsson 2015); J. B. Heywood, *Internal
Combustion Engine Fundamentals*, 1988, ch. 9; I. I. Vibe, 1970.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import least_squares

from vsensor.analysis import HEAT_RELEASE_GAMMA, HEAT_RELEASE_WINDOW_DEG
from vsensor.conventions import complete_cycles
from vsensor.errors import VsensorError
from vsensor.models.crankshaft import torsional_matrices
from vsensor.models.kinematics import cylinder_volume, piston_acceleration, piston_velocity
from vsensor.models.torques import auxiliary_torque, friction_torque
from vsensor.estimators.energy import fit_speed_harmonics
from vsensor.signals.cad import cycle_speed_harmonics, default_wheel, inductive_phase
from vsensor.signals.channels import bench_cycle_channels, complete_channels
from vsensor.signals.wheel import OPTICAL, Wheel, speed_from_edges_repaired, wheel_from_meta
from vsensor.spec import EngineSpec
from vsensor.spec import engine_with_load as _spec_engine_with_load

__all__ = [
    "NG",
    "WIEBE_A",
    "PressureSettings",
    "FitOptions",
    "Measurement",
    "CombustionFit",
    "engine_with_load",
    "flywheel_response",
    "nominal_loss_torque",
    "throttling_dp_bar",
    "loss_map_prior",
    "LEARNABLE_PRIORS",
    "with_learned_priors",
    "make_grid",
    "dp_pump_prior",
    "wiebe",
    "pressure_traces",
    "intake_inputs",
    "first_elastic_mode_hz",
    "below_mode_check",
    "BELOW_MODE_RATIO",
    "MODE_CHECK_LIMITS",
    "intake_from_compression",
    "COMPRESSION_WINDOW_DEG",
    "ignition_priors",
    "SPARK_PRIORS",
    "INTAKE_BOUNDS_PA",
    "throw_torque",
    "engine_harmonics",
    "measure",
    "record_speed",
    "Problem",
    "fit_working_point",
    "traces_on_engine_grid",
    "metrics_batch",
    "METRIC_KEYS",
]

NG = 4  # engine-wide thermodynamic parameters: c_ivc, gamma_c, gamma_e, dp_pump
WIEBE_A = 6.908  # -, 99.9 % burned at the end of the Wiebe duration
PARAM_NAMES = ("soc_deg", "duration_deg", "shape", "energy_kj")
GLOBAL_NAMES = ("c_ivc", "gamma_c", "gamma_e", "dp_pump_bar")


# ============================================================================ mechanics
def engine_with_load(spec: EngineSpec) -> tuple[EngineSpec, bool]:
    """Deprecated alias of :func:`vsensor.spec.engine_with_load` (the load-side default
    lives beside the engine description now); warns ``DeprecationWarning``, removed in the
    next release.

    Parameters
    ----------
    spec : EngineSpec
        The engine description.

    Returns
    -------
    (EngineSpec, bool)
        The engine with a load side (its own, or the DC13 preset's assumed data sheet) and
        whether the load side was assumed.
    """
    warnings.warn("vsensor.estimators.combustion.engine_with_load is deprecated: use "
                  "vsensor.spec.engine_with_load (or EngineSpec.with_assumed_load)", DeprecationWarning, stacklevel=2)
    return _spec_engine_with_load(spec)


def flywheel_response(spec: EngineSpec, f_hz) -> np.ndarray:
    """G_i(f) [rad/s per N m]: throw-i torque → flywheel *speed*, shape (n_cyl, len(f)), of
    the engine + load-side chain (Eq. 2.26 with ``spec.load``), one complex solve per
    frequency (the impedance is symmetric: row ``fw`` of Z⁻¹ = Z⁻¹ e_fw).

    Without a load side (``spec.load`` None) the chain is the engine's own n_cyl + 3 nodes
    (:func:`vsensor.models.crankshaft.torsional_matrices` with ``with_load=False``) and the
    flywheel node is its last one: the shaft ends at the flywheel, the brake torque acting
    there is a constant (no harmonic at f > 0) and no coupling or dynamometer dynamics are
    modelled. Its stiffness matrix is singular (the rigid rotation), but the impedance
    −ω²J + jωC + K is regular for every f > 0, where the rigid mode gives
    G_i ≈ 1 / (jω J_tot + Σ c_abs) well below the first elastic mode (J_tot [kg m²], the
    bearings' absolute damping c_abs [N m s/rad]).

    Parameters
    ----------
    spec : EngineSpec
        The engine, with its load side if ``spec.load`` is set (else the shaft ends at the
        flywheel).
    f_hz : float or array_like
        Frequencies f [Hz], all > 0 (at f = 0 the chain without a load side is singular).

    Returns
    -------
    ndarray, complex, shape (n_cyl, len(f))
        G_i(j2πf) [rad/s per N m] of every throw.
    """
    J, C, K = torsional_matrices(spec, with_load=spec.load is not None)
    fw = spec.n_throws + 2  # the flywheel: the last node without a load side, else the load side follows
    throws = 2 + spec.throw_index  # each cylinder's throw node (a V engine's pairs share one)
    w = 2.0 * math.pi * np.atleast_1d(np.asarray(f_hz, float))
    if np.any(w <= 0.0) and spec.load is None:
        raise VsensorError("flywheel_response: without a load side the shaft's rigid rotation has no "
                           "stiffness, so the response is defined for f > 0 only")
    n = J.shape[0]
    banded = all(np.all(np.triu(M, 2) == 0) and np.all(np.tril(M, -2) == 0) for M in (J, C, K))
    if banded:  # a chain: the tridiagonal impedance, solved for all frequencies at once
        x = _tridiagonal_response(J, C, K, w, fw)
    else:
        Z = -w[:, None, None] ** 2 * J[None] + 1j * w[:, None, None] * C[None] + K[None]
        e = np.zeros((w.size, n, 1))
        e[:, fw, 0] = 1.0
        x = np.linalg.solve(Z, e)[..., 0]
    return (1j * w[:, None] * x[:, throws]).T


def _tridiagonal_response(J, C, K, w, node: int) -> np.ndarray:
    """x(ω) = Z(ω)⁻¹ e_node for a tridiagonal impedance Z = −ω²J + jωC + K (a chain of
    inertias), every ω at once by the Thomas algorithm: (len(w), n) complex. Without
    pivoting; the damping keeps the pivots away from zero (checked against a dense solve in
    the tests). The sweeps run node by node over rows of all frequencies (node-major
    arrays, each row contiguous)."""
    n = J.shape[0]
    w = np.asarray(w, float)[None, :]
    d = -w**2 * np.diag(J)[:, None] + 1j * w * np.diag(C)[:, None] + np.diag(K)[:, None]  # (n, F)
    off = -w**2 * np.diag(J, 1)[:, None] + 1j * w * np.diag(C, 1)[:, None] + np.diag(K, 1)[:, None]  # (n-1, F)
    cp = np.empty((max(n - 1, 1), w.shape[1]), complex)
    bp = np.zeros((n, w.shape[1]), complex)  # e_node: zero before the node, so is its sweep
    piv = d[0]
    if n > 1:
        cp[0] = off[0] / piv
    if node == 0:
        bp[0] = 1.0 / piv
    for i in range(1, n):
        piv = d[i] - off[i - 1] * cp[i - 1]
        if i < n - 1:
            cp[i] = off[i] / piv
        if i >= node:
            bp[i] = ((1.0 if i == node else 0.0) - off[i - 1] * bp[i - 1]) / piv
    x = np.empty_like(bp)
    x[-1] = bp[-1]
    for i in range(n - 2, -1, -1):
        x[i] = bp[i] - cp[i] * x[i + 1]
    return x.T


def _tridiagonal_response_columns(J, C, K, w, node: int) -> np.ndarray:
    """x(ω) = Z(ω)⁻¹ e_node for a tridiagonal impedance Z = −ω²J + jωC + K (a chain of
    inertias), every ω at once by the Thomas algorithm: (len(w), n) complex. Without
    pivoting; the damping keeps the pivots away from zero (checked against a dense solve in
    the tests). The previous layout (frequency-major, each node a strided column), kept for
    the benchmarks' same-run comparison and the tests."""
    n = J.shape[0]
    w = np.asarray(w, float)[:, None]
    d = -w**2 * np.diag(J)[None] + 1j * w * np.diag(C)[None] + np.diag(K)[None]  # (F, n)
    off = -w**2 * np.diag(J, 1)[None] + 1j * w * np.diag(C, 1)[None] + np.diag(K, 1)[None]  # (F, n-1), symmetric
    b = np.zeros(d.shape, complex)
    b[:, node] = 1.0
    cp = np.empty((w.shape[0], max(n - 1, 1)), complex)
    bp = np.empty_like(b)
    piv = d[:, 0]
    if n > 1:
        cp[:, 0] = off[:, 0] / piv
    bp[:, 0] = b[:, 0] / piv
    for i in range(1, n):
        piv = d[:, i] - off[:, i - 1] * cp[:, i - 1]
        if i < n - 1:
            cp[:, i] = off[:, i] / piv
        bp[:, i] = (b[:, i] - off[:, i - 1] * bp[:, i - 1]) / piv
    x = np.empty_like(b)
    x[:, -1] = bp[:, -1]
    for i in range(n - 2, -1, -1):
        x[:, i] = bp[:, i] - cp[:, i] * x[:, i + 1]
    return x


def nominal_loss_torque(rpm: float, oil_degC: float, spec: EngineSpec) -> float:
    """Mean friction + auxiliary torque [N m] of the nominal models (Eq. 4.1–4.13).

    Parameters
    ----------
    rpm : float
        Engine speed [rpm].
    oil_degC : float
        Oil temperature [°C].
    spec : EngineSpec
        The engine (friction and auxiliary data, displaced volume [m³]).

    Returns
    -------
    float
        T_fric + T_aux [N m] (positive, resisting).
    """
    return float(friction_torque(rpm, oil_degC, spec) + auxiliary_torque(rpm, oil_degC, spec))


#: Regressors of a loss map (``identified.loss_map.terms``) as functions of the crank speed
#: ω [rad/s] and the brake torque T_b [N m]; the coefficient of each has the unit N m over
#: the regressor's unit.
LOSS_MAP_TERMS = {"1": lambda w, tb: 1.0, "omega": lambda w, tb: w, "omega2": lambda w, tb: w * w,
                  "brake_torque": lambda w, tb: tb}


def loss_map_prior(loss_map: dict, rpm: float, brake_torque: float, oil_degC: float | None = None) -> dict:
    """The loss-torque prior a loss map gives at one working point.

    Mean: Σ c_k φ_k(ω, T_b) over the map's ``terms`` (``LOSS_MAP_TERMS``). 1-σ inside
    the map's speed and brake-torque range: ``sqrt(s² + φᵀ C φ)`` (s the map's residual
    scale ``sigma_nm`` [N m], C the coefficients' covariance), at least ``sigma_floor_nm``.
    Outside the range — beyond 5 % of its width (the calibrated points' own speeds and
    torques scatter about their setpoints), or 5 °C of its oil-temperature range — that 1-σ
    is multiplied by 1 + 2 d, d the largest excursion beyond that margin as a fraction of
    the range's width (of 10 % of the bound for a range of zero width).

    Parameters
    ----------
    loss_map : dict
        The map as an engine file stores it (``identified.loss_map``, written by
        :func:`vsensor.calibration.mechanics.fit_loss_map`).
    rpm : float
        Engine speed [rpm].
    brake_torque : float
        Mean brake torque [N m].
    oil_degC : float, optional
        Oil temperature [°C] (only checked against the map's range).

    Returns
    -------
    dict
        ``mean_nm`` [N m], ``sigma_nm`` [N m], ``in_range`` (bool), ``excursion`` [-]
        (d above, 0 inside) and ``note`` (text: the map, the point and any widening).
    """
    w = rpm * 2 * math.pi / 60.0
    terms = list(loss_map["terms"])
    phi = np.array([LOSS_MAP_TERMS[t](w, brake_torque) for t in terms], float)
    coef = np.array([float(loss_map["coefficients"][t]["value"]) for t in terms], float)
    cov = np.asarray(loss_map.get("covariance") or np.zeros((len(terms), len(terms))), float)
    s = float(loss_map["sigma_nm"])
    sigma = max(math.sqrt(s * s + max(float(phi @ cov @ phi), 0.0)), float(loss_map.get("sigma_floor_nm", 0.0)))

    def excursion(x, rng, tol=None):
        lo, hi = float(rng[0]), float(rng[1])
        width = (hi - lo) if hi > lo else 0.1 * max(abs(hi), 1.0)
        tol = 0.05 * width if tol is None else tol
        return max(lo - tol - x, x - hi - tol, 0.0) / width

    d = max(excursion(rpm, loss_map["speed_range_rpm"]), excursion(brake_torque, loss_map["brake_torque_range_nm"]))
    if oil_degC is not None and loss_map.get("oil_range_degC") is not None:
        d = max(d, excursion(oil_degC, loss_map["oil_range_degC"], tol=5.0))
    mean = float(coef @ phi)
    note = (f"loss map {loss_map.get('model', '')} at {rpm:.0f} RPM, brake torque {brake_torque:.1f} N m: "
            f"{mean:.1f} N m, 1-sigma {sigma:.1f} N m")
    if d > 0:
        note += (f"; outside the map's range ({loss_map['speed_range_rpm'][0]:g}-{loss_map['speed_range_rpm'][1]:g} "
                 f"RPM, {loss_map['brake_torque_range_nm'][0]:.0f}-{loss_map['brake_torque_range_nm'][1]:.0f} N m) "
                 f"by {d:.2f} of its width: 1-sigma widened x{1 + 2 * d:.2f} to {sigma * (1 + 2 * d):.1f} N m")
        sigma *= 1 + 2 * d
    return {"mean_nm": mean, "sigma_nm": float(sigma), "in_range": d == 0, "excursion": float(d), "note": note}


# ============================================================================ pressure model
@dataclass(frozen=True)
class PressureSettings:
    """Fixed (not fitted) parts of the single-zone trace, assumed data-sheet values.
    Angles [deg] of the cylinder's own crank angle.

    Attributes
    ----------
    ivc_deg : float
        Inlet valve closing [deg own angle] (25° after BDC, assumed; c_ivc absorbs its
        error).
    evo_deg : float
        Exhaust valve opening [deg own angle] (thesis §2.1.1: about 140° after TDC).
    blowdown_deg : float
        Decay angle [deg] of the exponential blow-down after EVO (assumed).
    step_deg : float
        Step [deg] of the own-angle grid of the fit.
    """

    ivc_deg: float = -155.0  # inlet valve closing (25 deg aBDC), assumed; c_ivc absorbs its error
    evo_deg: float = 140.0  # exhaust valve opening (thesis §2.1.1)
    blowdown_deg: float = 25.0  # decay constant of the blow-down after EVO, assumed
    step_deg: float = 2.0  # own-angle grid of the fit


@dataclass
class Grid:
    """Own-angle grid [deg] over [−360, 360) with the geometry of one engine (:func:`make_grid`).

    Attributes
    ----------
    phi_deg : ndarray, shape (N,)
        Own crank angle φ [deg], −360 … 360 − step.
    V : ndarray, shape (N,)
        Cylinder volume [m³].
    lnV : ndarray, shape (N,)
        ln V (V in m³).
    ds : ndarray, shape (N,)
        s'(φ) [m/rad].
    dds : ndarray, shape (N,)
        s''(φ) [m/rad²].
    i_ivc : int
        Index [-] of the first sample at or after IVC.
    i_evo : int
        Index [-] of the first sample at or after EVO.
    step_rad : float
        Grid step [rad].
    gas_shape : ndarray, shape (N,)
        (s'/r)² [-], the shape of the valve-flow pressure drop.
    derived : dict
        What :func:`pressure_traces` derives from the grid and its
        :class:`PressureSettings` once (the closed part's volumes, the gas-exchange shapes),
        keyed by the settings; filled when first needed.
    """

    phi_deg: np.ndarray
    V: np.ndarray  # m^3
    lnV: np.ndarray
    ds: np.ndarray  # s'(phi) [m/rad]
    dds: np.ndarray  # s''(phi) [m/rad^2]
    i_ivc: int
    i_evo: int
    step_rad: float
    gas_shape: np.ndarray  # (s'/r)^2 [-]
    derived: dict = field(default_factory=dict, repr=False, compare=False)


_GRIDS: dict = {}


def make_grid(spec: EngineSpec, settings: PressureSettings) -> Grid:
    """The (cached) own-angle :class:`Grid` of ``spec`` with ``settings.step_deg``.

    Parameters
    ----------
    spec : EngineSpec
        The engine geometry (bore, stroke, connecting rod [m], compression ratio [-]).
    settings : PressureSettings
        Grid step [deg] and the IVC and EVO angles [deg own angle].

    Returns
    -------
    Grid
        Own angle [deg], volume [m³], s' [m/rad], s'' [m/rad²] and the IVC/EVO indices.
    """
    key = (spec.bore, spec.stroke, spec.conrod_length, spec.compression_ratio, getattr(spec, "pin_offset", 0.0), settings)
    g = _GRIDS.get(key)
    if g is None:
        phi = np.arange(-360.0, 360.0 - 1e-9, settings.step_deg)
        ph = np.deg2rad(phi)
        V = cylinder_volume(ph, spec)
        ds = piston_velocity(ph, spec)
        g = Grid(phi, V, np.log(V), ds, piston_acceleration(ph, spec),
                 int(np.searchsorted(phi, settings.ivc_deg)), int(np.searchsorted(phi, settings.evo_deg)),
                 math.radians(settings.step_deg), (ds / spec.crank_radius) ** 2)
        _GRIDS[key] = g
    return g


def wiebe(phi_deg, soc_deg, duration_deg, shape):
    """Single Wiebe burned fraction x_b [-] and dx_b/dφ [1/deg] (broadcasting).

    x_b = 1 − exp(−a ((φ − φ_s)/Δφ)^(m+1)), a = ``WIEBE_A`` = 6.908 (Vibe 1970).

    Parameters
    ----------
    phi_deg : float or ndarray
        Own crank angle φ [deg].
    soc_deg : float or ndarray
        Start of combustion φ_s [deg own angle].
    duration_deg : float or ndarray
        Combustion duration Δφ [deg].
    shape : float or ndarray
        Wiebe shape factor m [-].

    Returns
    -------
    x_b : ndarray
        Burned fraction [-], the broadcast shape of the inputs.
    dx_b : ndarray
        dx_b/dφ [1/deg], same shape.
    """
    x = np.clip((phi_deg - soc_deg) / duration_deg, 0.0, None)
    xm = x ** shape
    e = np.exp(-WIEBE_A * xm * x)
    return 1.0 - e, WIEBE_A * (shape + 1.0) * xm * e / duration_deg


R_AIR = 287.0  # J/(kg K), gas constant of air and of the lean burned gas (assumed equal)


def throttling_dp_bar(rpm: float, p_int: float, p_exh: float, spec: EngineSpec, opt: FitOptions) -> float:
    """Quasi-steady valve-throttling pressure drop [bar], the centre of the ``dp_pump`` prior.

    Incompressible quasi-steady flow through the open valves (Heywood 1988, §6.3, the
    velocity of Taylor's mean inlet Mach index Z = (B/D_v)² S̄_p / (C_i a)): the gas
    passes the valves at v = A_p S̄_p / (C_i A_v) and loses Δp = ½ ρ v², ρ = p / (R T) of
    the manifold it comes from (intake stroke) or goes to (exhaust stroke). The mean of the
    intake and exhaust drops is returned: one loss ``dp_pump`` acts on both strokes.
    Scales with the mean piston speed squared S̄_p² = (2 S n)² and with the manifold
    densities (boost).

    Parameters
    ----------
    rpm : float
        Engine speed [rpm].
    p_int, p_exh : float
        Mean measured intake- and exhaust-manifold pressures [Pa].
    spec : EngineSpec
        The engine (bore and stroke [m]).
    opt : FitOptions
        Valve sizing (``valve_diameter_ratio`` [-], ``valves_per_side`` [-]), mean flow
        coefficient ``valve_flow_coefficient`` [-] and gas temperatures
        ``gas_temperature_K`` [K], all assumed.

    Returns
    -------
    float
        ½ (Δp_intake + Δp_exhaust) [bar].
    """
    sp = 2.0 * spec.stroke * rpm / 60.0  # mean piston speed [m/s]
    out = 0.0
    for k, p in enumerate((p_int, p_exh)):
        area_ratio = 1.0 / (opt.valves_per_side * opt.valve_diameter_ratio[k] ** 2)  # A_p / A_v [-]
        v = area_ratio * sp / opt.valve_flow_coefficient  # m/s
        out += 0.25 * p / (R_AIR * opt.gas_temperature_K[k]) * v * v  # ½ of ½ ρ v² [Pa]
    return out / 1e5


def pressure_traces(params, glob, p_int: float, p_exh: float, spec: EngineSpec, grid: Grid,
                    settings: PressureSettings) -> np.ndarray:
    """Cylinder pressures [Pa] on ``grid.phi_deg`` (own angle), shape (B, N).

    See the module docstring for the equations (integrating-factor solution of the first
    law, gas exchange, blow-down).

    Parameters
    ----------
    params : array_like, shape (B, 4)
        Wiebe start φ_s [deg], duration Δφ [deg], shape m [-], released apparent energy Q [kJ].
    glob : array_like, shape (4,) or (B, 4)
        c_ivc [-] (p_IVC = c_ivc p_int), γ_c [-], γ_e [-], dp_pump [bar] (valve-flow pressure
        drop at peak piston speed).
    p_int : float or array_like, shape (B,)
        Mean intake-manifold pressure [Pa], one for all traces or one per trace
        (:func:`intake_inputs`).
    p_exh : float
        Mean exhaust-manifold pressure [Pa].
    spec : EngineSpec
        The engine (geometry).
    grid : Grid
        The own-angle grid (:func:`make_grid` of ``spec`` and ``settings``).
    settings : PressureSettings
        IVC and EVO angles [deg own angle] and the blow-down decay angle [deg].

    Returns
    -------
    ndarray, shape (B, N)
        Each parameter set's pressure [Pa] on ``grid.phi_deg``.
    """
    params = np.atleast_2d(np.asarray(params, float))
    B = params.shape[0]
    glob = np.broadcast_to(np.asarray(glob, float), (B, NG))
    p_int = np.asarray(p_int, float)
    if p_int.ndim:  # one intake pressure per trace
        p_int = np.broadcast_to(p_int.reshape(-1), (B,))[:, None]
    return _traces_from_burn(params, glob, p_int, p_exh, grid, settings, _burn(params, grid, settings))


def _burn(params, grid: Grid, settings: PressureSettings) -> tuple[np.ndarray, np.ndarray]:
    """The Wiebe burned fraction x_b [-] and dx_b/dφ [1/deg] of parameter sets (B, 4) on the
    closed part of the grid (IVC … EVO), shape (B, n_closed) each: :func:`wiebe` where any
    of them burns. Before the earliest start both are 0 exactly ((φ − φ_s)/Δφ clipped to
    0), so they are only evaluated from there on."""
    d = _trace_pieces(grid, settings)
    B = params.shape[0]
    soc, dur, m = (params[:, k:k + 1] for k in range(3))
    ph = d["ph"]
    first = float(np.min(soc)) if B else 0.0
    j0 = max(int(np.searchsorted(ph[0], first)) - 1, 0) if math.isfinite(first) else 0
    xb = np.zeros((B, ph.shape[1]))
    dxb = np.zeros((B, ph.shape[1]))
    xb[:, j0:], dxb[:, j0:] = wiebe(ph[:, j0:], soc, dur, m)
    return xb, dxb


def _traces_from_burn(params, glob, p_int, p_exh: float, grid: Grid, settings: PressureSettings,
                      burn: tuple) -> np.ndarray:
    """:func:`pressure_traces` of parameter sets (B, 4) whose burn ``(x_b, dx_b)``
    (:func:`_burn`) is known; ``glob`` (B, 4) and ``p_int`` (float, or (B, 1)) as there
    after broadcasting."""
    d = _trace_pieces(grid, settings)
    B = params.shape[0]
    i0, i1 = grid.i_ivc, grid.i_evo
    q = params[:, 3:4]
    c_ivc, g_c, g_e, dp_pump = (glob[:, k:k + 1] for k in range(NG))
    xb, dxb = burn
    gam = g_c + (g_e - g_c) * xb
    lnE = np.zeros((B, i1 + 1 - i0))
    np.cumsum(0.5 * (gam[:, 1:] + gam[:, :-1]) * d["dlnV"], axis=1, out=lnE[:, 1:])
    E = np.exp(lnE)
    integrand = E * (gam - 1.0) * (q * (1e3 * 180.0 / math.pi)) * dxb / d["V"]  # J/rad / m^3 * E
    I = np.zeros_like(lnE)
    np.cumsum(0.5 * (integrand[:, 1:] + integrand[:, :-1]) * grid.step_rad, axis=1, out=I[:, 1:])
    p_ivc = c_ivc * p_int
    p_closed = (p_ivc + I) / E
    out = np.empty((B, grid.phi_deg.size))
    out[:, :i0] = p_int - 1e5 * dp_pump * d["intake_shape"]
    out[:, :i0] += (p_ivc - p_int) * d["ramp"]
    out[:, i0:i1 + 1] = p_closed
    exh = p_exh + 1e5 * dp_pump * d["exhaust_shape"]
    out[:, i1 + 1:] = exh + (p_closed[:, -1:] - exh) * d["decay"]
    return out


def _trace_pieces(grid: Grid, settings: PressureSettings) -> dict:
    """The parts of :func:`pressure_traces` that depend on the grid and the settings only,
    made once per grid and settings (``grid.derived``): the closed part's angles [deg],
    ln V steps and volumes [m³], the valve-flow shapes of the intake and exhaust strokes
    [-], the trapping ramp [-] and the blow-down decay [-]."""
    d = grid.derived.get(settings)
    if d is None:
        phi = grid.phi_deg
        i0, i1 = grid.i_ivc, grid.i_evo
        shape = grid.gas_shape
        pre = phi[:i0]
        post = phi[i1 + 1:]
        d = {"ph": phi[i0:i1 + 1][None, :], "dlnV": np.diff(grid.lnV[i0:i1 + 1])[None, :],
             "V": grid.V[i0:i1 + 1][None, :],
             "intake_shape": (shape[:i0] * (pre < -180.0))[None, :],
             "ramp": np.clip((pre + 180.0) / (settings.ivc_deg + 180.0), 0.0, 1.0)[None, :],
             "exhaust_shape": (shape[i1 + 1:] * (post > 180.0))[None, :],
             "decay": np.exp(-(post - settings.evo_deg) / settings.blowdown_deg)[None, :]}
        grid.derived[settings] = d
    return d


def intake_inputs(glob, p_ref: float, identify: bool):
    """The globals and intake pressure :func:`pressure_traces` takes for a parameter set.

    With a recorded intake channel (``identify`` False) they are ``glob`` and ``p_ref``
    as they are: p_IVC = c_ivc p_int. Where the intake pressure is identified from the
    compression (``FitOptions.identify_intake``), the first global is the intake pressure
    over the assumed reference, s = p_int / p_ref: the intake stroke sits at s p_ref and
    p_IVC = s p_ref (the trapping factor is 1; its prior's spread goes into the reported
    1-σ, :func:`fit_working_point`).

    Parameters
    ----------
    glob : array_like, shape (4,) or (B, 4)
        c_ivc [-] (or s [-]), γ_c [-], γ_e [-], dp_pump [bar].
    p_ref : float
        The measured intake pressure [Pa], or the assumed reference where identified.
    identify : bool
        Whether the first global is s (identified intake pressure).

    Returns
    -------
    glob : ndarray, shape as ``glob``
        The globals with c_ivc [-] (1 where identified).
    p_int : float or ndarray, shape (B,)
        Intake pressure [Pa] of each parameter set.
    """
    if not identify:
        return glob, p_ref
    g = np.array(glob, float)
    p = p_ref * g[..., 0]
    g[..., 0] = 1.0
    return g, p


#: Own-angle window [deg] of the polytropic compression that pegs a transducer without an
#: intake channel (:func:`intake_from_compression`): after the inlet valve has closed, before
#: any burn starts (the combustion fit's starts reach back to −45°).
COMPRESSION_WINDOW_DEG = (-120.0, -55.0)


def intake_from_compression(p_meas: dict, grid_deg, spec: EngineSpec, n_poly: tuple = (1.37, 0.02),
                            window_deg: tuple = COMPRESSION_WINDOW_DEG) -> dict:
    """The intake-manifold pressure from the recorded compression of pegged transducers.

    A piezo trace pegged to an assumed intake pressure p_ref is the true pressure minus an
    unknown offset Δ. Before combustion the compression is polytropic, p + Δ = K V^(−n),
    linear in (K, Δ) for a given n: one least-squares fit per cylinder over
    ``window_deg``. The pegging window's true mean pressure, the intake pressure, is then
    p_ref + Δ (the pegging's own convention). The 1-σ combines the fits' residual and
    the spread of Δ over n ± σ_n (the exponent of a cooled compression, assumed), and the
    cylinders' scatter, averaged over the cylinders.

    Parameters
    ----------
    p_meas : dict of int to ndarray
        {cylinder: pegged pressure [Pa] on ``grid_deg``}.
    grid_deg : array_like, shape (N,)
        Engine crank angle [deg], 0–720°.
    spec : EngineSpec
        The engine (volumes [m³], firing TDCs [deg]).
    n_poly : tuple of float
        (mean, σ) [-] of the polytropic exponent of the compression.
    window_deg : tuple of float
        Own-angle window [deg] of the fit.

    Returns
    -------
    dict
        ``offset_pa`` Δ [Pa] to add to the pegged traces, ``sigma_pa`` [Pa] its 1-σ,
        ``per_cylinder`` {cylinder: Δ [Pa]}, ``n_poly`` and ``window_deg`` as used.
    """
    g = np.asarray(grid_deg, float)
    per, var = {}, []
    for cyl, p in sorted(p_meas.items()):
        own = np.mod(g - spec.tdc_deg[int(cyl) - 1] + 360.0, 720.0) - 360.0
        m = (own >= window_deg[0]) & (own <= window_deg[1])
        V = cylinder_volume(np.deg2rad(own[m]), spec)
        y = np.asarray(p, float)[m]
        d = []
        for n_ in (n_poly[0], n_poly[0] - n_poly[1], n_poly[0] + n_poly[1]):
            A = np.column_stack([V ** (-n_), -np.ones(V.size)])
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            if n_ == n_poly[0]:
                r = y - A @ coef
                cov = np.linalg.pinv(A.T @ A) * float(r @ r) / max(y.size - 2, 1)
            d.append(float(coef[1]))
        per[int(cyl)] = d[0]
        var.append(float(cov[1, 1]) + (0.5 * (d[2] - d[1])) ** 2)
    vals = np.array(list(per.values()))
    spread = float(np.std(vals, ddof=1) / math.sqrt(vals.size)) if vals.size > 1 else 0.0
    sigma = math.sqrt(float(np.mean(var)) / vals.size + spread**2) if vals.size else float("nan")
    return {"offset_pa": float(np.mean(vals)) if vals.size else float("nan"), "sigma_pa": sigma,
            "per_cylinder": per, "n_poly": tuple(float(x) for x in n_poly), "window_deg": tuple(window_deg)}


def ignition_priors(spec: EngineSpec, opt: "FitOptions") -> "FitOptions":
    """The fit's options with the Wiebe priors of the engine's kind of ignition.

    A compression-ignition engine (``spec.ignition`` ``"compression"``, the default)
    keeps ``opt`` unchanged. A spark-ignition engine gets :data:`SPARK_PRIORS` in every
    field the caller left at its (diesel) default: a premixed flame burns in one phase
    that starts, after the spark, some 10–30° before TDC and takes 15–40° from 10 to
    90 % burned (Heywood 1988, §9.2–9.3), a single Wiebe function fits it with shape
    m ≈ 2 (Heywood 1988, Fig. 9-13: a = 5, m = 2), where the diesel's premixed spike and
    long diffusion tail give m ≈ 1 and durations of 40–80°. With m = 2 the 10–90 % span
    is 0.445 of the 0–99.9 % Wiebe duration, so 15–40° are durations of 35–90°: the
    duration prior (45 ± 20)° covers the fast-burning half of that range within 1σ and
    the slow half within 2σ; the shape prior (2.0 ± 0.8) allows the 1–3 of measured SI
    burns; the start begins at −15° (its box bounds, −45…25°, are the same for both).

    Parameters
    ----------
    spec : EngineSpec
        The engine (its ``ignition``).
    opt : FitOptions
        The fit's options.

    Returns
    -------
    FitOptions
        ``opt``, or a copy with the spark-ignition priors where they were left at the defaults.
    """
    if getattr(spec, "ignition", "compression") != "spark":
        return opt
    defaults = {f.name: f.default for f in dataclasses.fields(FitOptions)}
    changes = {k: v for k, v in SPARK_PRIORS.items() if getattr(opt, k) == defaults[k]}
    return dataclasses.replace(opt, **changes) if changes else opt


#: The :class:`FitOptions` priors an engine's own calibration may replace
#: (:func:`with_learned_priors`): properties of the engine, not of the working point — the
#: engine-mean Wiebe shape, the trapping factor and the two exponents.
LEARNABLE_PRIORS = ("prior_m", "prior_c_ivc", "prior_gamma_c", "prior_gamma_e")


def with_learned_priors(opt: "FitOptions", priors: dict | None, where: str = "learned priors") -> "FitOptions":
    """The fit's options with the priors an engine's calibration identified (beyond the thesis).

    The defaults of :data:`LEARNABLE_PRIORS` are assumed values for any diesel. Fitted with
    the pressure transducers of a few calibration points, the same single-zone model finds
    the engine's own values (``vsensor calibrate``,
    :func:`vsensor.pipeline.calibrate.learn_combustion_priors`): on the test cell's three
    engines a trapping factor of 1.05–1.08 (ram and heating of the charge the model does not
    describe) and an effective Wiebe shape of 1.1–1.7 (one Wiebe standing for the pilot and
    the main burn), where the defaults say 1.0 ± 0.05 and 1.0 ± 0.5. Every field still at its
    default is replaced; a field the caller set to another value is kept (as
    :func:`ignition_priors` does).

    Parameters
    ----------
    opt : FitOptions
        The fit's options.
    priors : dict or None
        ``{field: (mean, σ)}`` for fields of :data:`LEARNABLE_PRIORS` (units of the field:
        all dimensionless), e.g. an engine file's ``identified.combustion_priors.priors``;
        None or empty: ``opt`` unchanged.
    where : str
        Where the table came from, for the error message.

    Returns
    -------
    FitOptions
        ``opt``, or a copy with the learned priors in the fields left at their defaults.

    Raises
    ------
    VsensorError
        An unknown field, or a prior that is not a finite (mean, σ > 0) pair.
    """
    if not priors:
        return opt
    defaults = {f.name: f.default for f in dataclasses.fields(FitOptions)}
    changes = {}
    for k, v in priors.items():
        if k not in LEARNABLE_PRIORS:
            raise VsensorError(f"{where}: unknown prior {k!r}; learnable are {', '.join(LEARNABLE_PRIORS)}")
        try:
            mean, sig = (float(x) for x in v)
        except (TypeError, ValueError):
            raise VsensorError(f"{where}: prior {k!r} must be a pair (mean, sigma), got {v!r}") from None
        if not (math.isfinite(mean) and math.isfinite(sig) and sig > 0):
            raise VsensorError(f"{where}: prior {k!r} must be finite with a positive sigma, got {v!r}")
        if tuple(getattr(opt, k)) == tuple(defaults[k]):
            changes[k] = (mean, sig)
    return dataclasses.replace(opt, **changes) if changes else opt


def throw_torque(p, grid: Grid, spec: EngineSpec, omega_mean: float) -> np.ndarray:
    """Throw torque on the own-angle grid [N m], Eq. (2.1) + (2.21): shape (B, N).

    T = (p − p0) A_p s'(φ) − m_osc s'(φ) s''(φ) ω̄².

    Parameters
    ----------
    p : ndarray, shape (B, N)
        Cylinder pressures [Pa] on ``grid.phi_deg``.
    grid : Grid
        The own-angle grid.
    spec : EngineSpec
        The engine (crankcase pressure [Pa], piston area [m²], oscillating mass [kg]).
    omega_mean : float
        Mean crank speed ω̄ [rad/s].

    Returns
    -------
    ndarray, shape (B, N)
        Throw torque [N m].
    """
    gas = (p - spec.crankcase_pressure) * (spec.piston_area * grid.ds)[None, :]
    return gas - (spec.m_osc * omega_mean**2 * grid.ds * grid.dds)[None, :]


def engine_harmonics(t_own, grid: Grid, spec: EngineSpec, n_harm: int, cylinders=None) -> np.ndarray:
    """Fourier coefficients c_m, m = 0..n_harm, of each throw torque as a function of the
    *engine* angle θ (x(θ) = Σ c_m e^{j m θ 2π/720}, one-sided rfft / N), shape (B, M+1).
    The own grid starts at −360°: cylinder i's torque at θ is its own trace at θ − θ_TDC,i.

    Parameters
    ----------
    t_own : ndarray, shape (B, N)
        Throw torques [N m] on the own-angle grid (:func:`throw_torque`), one row per
        cylinder of ``cylinders``.
    grid : Grid
        The own-angle grid (starting at −360°).
    spec : EngineSpec
        The engine (firing TDC angles [deg]).
    n_harm : int
        Highest harmonic M [-] of the 720° cycle.
    cylinders : array_like of int, optional
        The cylinder (0-based index) of each row; default all, in order.

    Returns
    -------
    ndarray, complex, shape (B, M + 1)
        c_m [N m], m = 0 … M, against the engine angle.
    """
    n = t_own.shape[1]
    c = np.fft.rfft(t_own, axis=1)[:, :n_harm + 1] / n
    cyl = np.arange(spec.n_cyl) if cylinders is None else np.asarray(cylinders)
    return c * _phase(spec, n_harm)[cyl]


_PHASES: dict = {}


def _phase(spec, n_harm):
    key = (tuple(spec.tdc_deg), n_harm)
    ph = _PHASES.get(key)
    if ph is None:
        m = np.arange(n_harm + 1)
        shift = -360.0 + np.asarray(spec.tdc_deg, float)  # own sample 0 at engine angle tdc − 360
        ph = np.exp(-2j * np.pi * m[None, :] * shift[:, None] / 720.0)
        _PHASES[key] = ph
    return ph


# ============================================================================ measurement
@dataclass
class Measurement:
    """Cycle-averaged bench quantities of one working point (estimator inputs only, :func:`measure`).

    Attributes
    ----------
    rpm : float
        Mean engine speed [rpm].
    omega_mean : float
        Mean crank speed ω̄ [rad/s].
    speed_harm : ndarray, complex, shape (M + 1,)
        c_m of the flywheel speed [rad/s] against the engine angle (0 = cylinder 1's
        firing TDC), tooth-averaging corrected.
    p_int : float
        Mean intake-manifold pressure [Pa].
    p_exh : float
        Mean exhaust-manifold pressure [Pa].
    brake_torque : float
        Mean brake torque [N m].
    oil_degC : float
        Mean oil temperature [°C].
    grid_deg : ndarray, shape (N,)
        The 0–720° engine crank-angle grid [deg] of ``p_meas``.
    p_meas : dict of int to ndarray
        {cylinder: pegged measured pressure [Pa] on ``grid_deg``} (empty without
        transducers).
    n_cycles : int
        Number of complete cycles [-] averaged.
    wheel : str
        Name of the wheel the speed came from (``"optical"`` or ``"inductive"``).
    channels : vsensor.signals.channels.CycleChannels or None
        The cycle-averaged bench channels on ``grid_deg``.
    quality : list of dict
        The sensor faults repaired (:func:`vsensor.signals.wheel.repair_edges`).
    speed : tuple or None
        The whole record's ``(theta [rad], omega [rad/s], pitch [deg])`` per tooth
        interval (:func:`record_speed`: the per-cycle estimator reuses it).
    speed_harm_sigma : ndarray, shape (M + 1,), or None
        1-σ of each harmonic [rad/s] (:func:`vsensor.signals.cad.cycle_speed_harmonics`):
        the wheel's timing noise and the cycle-to-cycle variation; the fit's weights add it
        to their floor.
    """

    rpm: float
    omega_mean: float
    speed_harm: np.ndarray
    p_int: float
    p_exh: float
    brake_torque: float
    oil_degC: float
    grid_deg: np.ndarray
    p_meas: dict
    n_cycles: int
    wheel: str
    channels: object = None  # the vsensor.signals.channels.CycleChannels on grid_deg
    quality: list = field(default_factory=list)  # sensor faults repaired (signals.wheel.repair_edges)
    speed: tuple | None = None  # the whole record's (theta [rad], omega [rad/s], pitch [deg]), for the per-cycle path
    speed_harm_sigma: np.ndarray | None = None  # 1-sigma of each harmonic [rad/s]


def _wheel_speed(bench, wheel):
    """``(wheel, name, theta [rad], omega [rad/s], quality)`` of the chosen wheel, Eq. (4.14),
    sensor faults repaired and flagged as in the CAD chain (:func:`vsensor.signals.wheel.repair_edges`)."""
    spec = bench.spec
    if wheel is None:
        wheel = default_wheel(bench)
    if isinstance(wheel, Wheel) and wheel.name != OPTICAL.name:
        w, name = wheel, wheel.name
    elif wheel == "optical" or (isinstance(wheel, Wheel) and wheel.name == OPTICAL.name):
        w, name = OPTICAL, "optical"
    elif wheel == "inductive":
        w, name = wheel_from_meta("inductive", bench.meta), "inductive"
    else:
        raise VsensorError(f"unknown wheel {wheel!r}: 'optical', 'inductive' or a Wheel")
    file = bench.path or "bench"
    if w is OPTICAL:
        te, ang, _, th, om, quality = speed_from_edges_repaired(
            bench.optical_edge_times, OPTICAL, first_edge_deg=bench.optical_first_edge_deg,
            reference_deg=float(bench.pressure_angle_deg[0]) if len(bench.pressure_angle_deg) else 0.0, file=file)
    else:
        kw = inductive_phase(bench, w, spec)  # cam pulses, the imported first-edge angle or the engine itself
        kw.pop("phase_from", None)
        te, ang, _, th, om, quality = speed_from_edges_repaired(bench.inductive_edge_times, w, file=file, **kw)
    return w, name, th, om, quality, te, ang


def record_speed(bench, wheel=None) -> tuple[np.ndarray, np.ndarray, float]:
    """The whole record's flywheel speed: ``(theta [rad], omega [rad/s], pitch [deg])`` per
    tooth interval of the chosen wheel (Eq. 4.14, faults repaired; ``wheel`` as in
    :func:`measure`), for the per-cycle estimator (:mod:`vsensor.estimators.cyclefit`).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        The crank-angle wheel; default the optical disk if recorded, else the inductive
        wheel (:func:`vsensor.signals.cad.default_wheel`).

    Returns
    -------
    theta : ndarray, shape (K,)
        Engine crank angle [rad] of each tooth interval.
    omega : ndarray, shape (K,)
        Mean speed over the interval [rad/s].
    pitch : float
        The wheel's tooth pitch [deg].
    """
    w, _, th, om, _, _, _ = _wheel_speed(bench, wheel)
    return th, om, float(w.pitch_deg)


def measure(bench, n_harm: int = 24, wheel="optical", step_deg: float = 0.5) -> Measurement:
    """Flywheel-speed harmonics and the cycle-averaged manifold pressures, brake torque and
    pegged transducer traces of a bench recording.

    Speed: the mean cycle's harmonics fitted to the tooth intervals of the complete cycles
    (first and last cycles dropped, :func:`vsensor.conventions.per_cycle`) by
    :func:`vsensor.signals.cad.cycle_speed_harmonics` — Eq. (4.14)'s Δθ/Δt of every interval
    taken as the exact interval mean of dt/dθ, so the pitch, the gap and a drift over the
    record do not filter or bias the harmonics — with each harmonic's noise. ``wheel``: ``"optical"``,
    ``"inductive"`` (the nominal 60−2 wheel of the bench metadata) or a
    :class:`~vsensor.signals.wheel.Wheel` (e.g. a calibrated inductive wheel).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (bench channels only).
    n_harm : int
        Highest speed harmonic M [-] of the 720° cycle (order M/2).
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        The crank-angle wheel; None: the optical disk if recorded, else the inductive wheel.
    step_deg : float
        Step [deg] of the crank-angle grid the cycles are averaged on.

    Returns
    -------
    Measurement
        Speed harmonics [rad/s], manifold pressures [Pa], brake torque [N m], oil
        temperature [°C] and the pegged transducer traces [Pa].
    """
    spec = bench.spec
    w, name, th, om, quality, te, ang = _wheel_speed(bench, wheel)
    # the complete cycles of vsensor.conventions.per_cycle (only which: the speed is not resampled)
    cycles = _speed_cycles(th)
    if cycles.size == 0:
        raise VsensorError("record too short: no complete cycle left after dropping the edges")
    grid = np.arange(0.0, 720.0 - 1e-9, step_deg)
    # the mean cycle's harmonics fitted to the tooth intervals themselves (no interpolation
    # between teeth, the gap's width exact, the record's drift removed), with their noise
    c, c_sigma = cycle_speed_harmonics(ang, te, n_harm, int(cycles[0]), int(cycles.size), step_deg=step_deg)
    bench = complete_channels(bench, spec)  # channels a recording lacks: documented substitutes
    ch = bench_cycle_channels(bench, grid)
    nb = len(bench.brake_torque)
    om_mean = float(np.real(c[0]))
    if name == "inductive":
        c_sigma = _with_unknown_teeth(c_sigma, om_mean, bench.meta)
    return Measurement(rpm=om_mean * 60 / (2 * math.pi), omega_mean=om_mean, speed_harm=c,
                       p_int=float(np.mean(ch.intake)), p_exh=float(np.mean(ch.exhaust)),
                       brake_torque=float(np.mean(np.asarray(bench.brake_torque, float)[1:nb - 1])),
                       oil_degC=float(np.mean(bench.oil_temp_degC)), grid_deg=grid, p_meas=dict(ch.pressure),
                       n_cycles=int(cycles.size), wheel=name, channels=ch, quality=quality,
                       speed=(th, om, float(w.pitch_deg)), speed_harm_sigma=c_sigma)


def _speed_cycles(theta) -> np.ndarray:
    """The complete cycles of the speed record at the tooth intervals' angles ``theta``
    [rad] that :func:`vsensor.conventions.per_cycle` keeps, from the record's two ends (the
    speed itself is not resampled)."""
    return complete_cycles(np.degrees(np.asarray(theta, float)[[0, -1]]))


def _with_unknown_teeth(c_sigma, omega_mean: float, meta) -> np.ndarray:
    """The speed harmonics' 1-σ [rad/s] widened where the wheel's tooth pattern is unknown.

    A learned wheel whose tooth errors are unknown, or known only roughly, at some integer
    crank orders k (``sensors.inductive.order_sigma_deg``, {k: σ_k [deg]}, e.g. a six's
    balanced orders 3, 6, 9, 12 when the wheel learned itself from fired records,
    :func:`vsensor.pipeline.calibrate.order_sigmas`) leaves those errors in the speed: an angle
    error A cos(kθ + φ) reads as a speed error ω̄ k A at order k, i.e. ω̄ k A / 2 in the
    harmonic c_m, m = 2k, of the 720° cycle. With A = σ_k it is added to the harmonic's
    noise in quadrature, so the fit leans on what the wheel does tell and the estimate's
    1-σ says what it does not."""
    ind = ((meta or {}).get("sensors") or {}).get("inductive") or {}
    sig = ind.get("order_sigma_deg")
    if not sig:
        return c_sigma
    out = np.array(c_sigma, float)
    for k, s_deg in sig.items():
        m = 2 * int(k)
        if 1 <= m < out.size:
            out[m] = math.hypot(out[m], 0.5 * omega_mean * int(k) * math.radians(float(s_deg)))
    return out


# ============================================================================ the fit
@dataclass(frozen=True)
class FitOptions:
    """Options of :func:`fit_working_point` (all priors assumed; σ = 1-σ spreads).

    Priors are ``(mean, σ)`` pairs.

    Attributes
    ----------
    n_harm : int
        Harmonics m = 1 … n_harm [-] of the 720° cycle fitted (orders 0.5 … n_harm/2).
    f_max_hz : float or None
        Harmonics above this frequency [Hz] get zero weight (None: all).
    sigma_harm : float
        Residual floor of one harmonic [N m] (equivalent torque).
    rel_harm : float
        Relative model error [-]: σ_m² = sigma_harm² + (rel_harm · abs(measured_m))², the
        measured harmonic in equivalent torque [N m].
    use_transducers : bool
        Fit the measured cylinders' pegged pressures too (if recorded).
    sigma_p : float
        Residual scale of one transducer sample [Pa].
    transducer_window_deg : tuple of float
        Own-angle window (start, end) [deg] of the transducer samples fitted; (−360, 360)
        fits the whole cycle, gas exchange included (on the synthetic grid that moves the
        mean net IMEP bias from −0.02 to +0.01 bar but the worst cylinder's CA50 from a mean
        of 1.23° to 1.32°, so the default stays around TDC).
    transducer_step_deg : float
        Spacing [deg] of the transducer samples fitted.
    sigma_soc : float
        Spread [deg] of each cylinder's Wiebe start about the engine mean.
    sigma_dur : float
        Spread [deg] of each cylinder's duration about the engine mean.
    sigma_m : float
        Spread [-] of each cylinder's Wiebe shape about the engine mean.
    sigma_q : float
        Relative spread [-] of each cylinder's released energy about the engine mean.
    prior_m : tuple of float
        Engine-mean Wiebe shape [-].
    prior_dur : tuple of float
        Engine-mean combustion duration [deg].
    prior_gamma_c : tuple of float
        Ratio of specific heats γ_c [-] of the unburned charge.
    prior_gamma_e : tuple of float
        Effective expansion exponent γ_e [-] of the burned gas.
    prior_c_ivc : tuple of float
        Trapping factor c_ivc [-] (p_IVC = c_ivc p_int).
    prior_dp_pump : tuple of float
        Valve-flow pressure drop at peak piston speed [bar], (mean, σ): used only with
        ``pump_from_flow`` False.
    pump_from_flow : bool
        Centre the valve-flow loss's prior on the working point's throttling drop
        (:func:`throttling_dp_bar`) with the 1-σ of ``sigma_dp_pump`` instead of
        ``prior_dp_pump``.
    sigma_dp_pump : tuple of float
        (floor [bar], relative [-]) of that prior's 1-σ: σ² = floor² + (relative · centre)².
    valve_diameter_ratio : tuple of float
        Valve head diameter over the bore [-], (intake, exhaust) (assumed, a four-valve
        heavy-duty head).
    valves_per_side : int
        Intake (and exhaust) valves per cylinder [-].
    valve_flow_coefficient : float
        Mean flow coefficient C_i [-] of the valves over their open period, based on the
        valve head area (assumed; Heywood 1988, §6.3).
    gas_temperature_K : tuple of float
        Gas temperatures [K] of the throttling density, (intake manifold, exhaust
        stroke) (assumed).
    sigma_loss : float
        Spread [N m] of the mean loss torque about the nominal friction and auxiliary
        models.
    use_balance : bool
        Include the IMEP / brake-torque balance with the fitted loss torque.
    sigma_balance : float
        Residual scale of that balance [N m].
    uncertainty : bool
        Compute the covariance and the delta-method 1-σ of every result.
    max_nfev : int
        Maximum number of residual evaluations [-] of the least-squares solver.
    ftol : float
        Relative cost tolerance [-] of :func:`scipy.optimize.least_squares`.
    xtol : float
        Relative step tolerance [-] of :func:`scipy.optimize.least_squares`.
    settings : PressureSettings
        The fixed parts of the single-zone trace (valve timing [deg], grid step [deg]).
    metrics_step_deg : float
        Own-angle step [deg] of the reported traces and metrics.
    loss_map : dict or None
        A loss map identified by ``vsensor calibrate`` (an engine file's
        ``identified.loss_map``): the loss-torque prior's mean [N m] and 1-σ [N m] then come
        from it at the record's speed and brake torque (:func:`loss_map_prior`) in place of
        the nominal models and ``sigma_loss``; None: the nominal models.
    start_soc_deg : float
        Every cylinder's Wiebe start [deg own angle] where the solver begins.
    identify_intake : bool
        Identify the intake-manifold pressure from the compression (crank speed only:
        the compression torque before combustion scales with p_IVC): for a recording
        without an intake channel, whose ``Measurement.p_int`` is then only the assumed
        reference (:func:`intake_inputs`); the trapping factor c_ivc is then 1.
    prior_intake_pa : tuple of float
        (mean, σ) [Pa] of the identified intake pressure: wide, from a throttled engine's
        0.3 bar to a turbocharged one's 2.5 bar within 2σ (its box bounds 0.12–4.5 bar).
    speed_form : {"linear", "energy", "auto"}
        The speed harmonics fitted (:func:`vsensor.estimators.energy.fit_speed_harmonics`):
        the measured ones (small-swing linearisation), those of the rigid shaft's
        energy-equivalent speed (exact at any swing), or the energy form where the mean
        cycle's swing is at least ``energy.LARGE_SWING`` (3 %) of the mean speed on an
        engine of at most ``energy.AUTO_MAX_CYLINDERS`` (3) cylinders.
    mode_check : bool
        After a crank-only fit, check it against the fit below the first torsional mode
        (:func:`below_mode_check`, a second fit) and flag it where they disagree; off only
        where nothing reads the flag (the calibration's own scoring).
    """

    n_harm: int = 24  # harmonics m = 1..n_harm of the 720 deg cycle (orders 0.5..12)
    f_max_hz: float | None = None  # harmonics above this frequency get zero weight (None: all)
    sigma_harm: float = 5.0  # N m, residual floor of one harmonic (equivalent torque)
    rel_harm: float = 0.05  # -, relative model error: sigma_m^2 = sigma_harm^2 + (rel |meas_m|)^2
    use_transducers: bool = True  # fit the measured cylinders' pressures too (if recorded)
    sigma_p: float = 0.5e5  # Pa, residual scale of one transducer sample
    transducer_window_deg: tuple = (-60.0, 120.0)  # (-360, 360): the whole cycle, gas exchange included
    transducer_step_deg: float = 2.0
    sigma_soc: float = 3.0  # deg, each cylinder's start about the engine mean
    sigma_dur: float = 8.0  # deg
    sigma_m: float = 0.3  # -
    sigma_q: float = 0.15  # -, relative
    prior_m: tuple = (1.0, 0.5)  # engine-mean Wiebe shape: mean, sigma
    prior_dur: tuple = (55.0, 20.0)  # deg
    prior_gamma_c: tuple = (1.37, 0.01)
    prior_gamma_e: tuple = (1.31, 0.02)
    prior_c_ivc: tuple = (1.0, 0.05)
    prior_dp_pump: tuple = (0.1, 0.3)  # bar, only with pump_from_flow=False
    pump_from_flow: bool = True  # dp_pump prior about the throttling drop of the valves
    sigma_dp_pump: tuple = (0.03, 0.3)  # bar floor, relative
    valve_diameter_ratio: tuple = (0.33, 0.30)  # D_v / B, intake, exhaust (assumed)
    valves_per_side: int = 2
    valve_flow_coefficient: float = 0.35  # mean C_i over the open period (assumed)
    gas_temperature_K: tuple = (320.0, 750.0)  # intake manifold, exhaust stroke (assumed)
    sigma_loss: float = 40.0  # N m, mean loss torque about the nominal models
    use_balance: bool = True  # IMEP / brake-torque balance with the fitted loss torque
    sigma_balance: float = 5.0  # N m
    uncertainty: bool = True
    max_nfev: int = 60
    ftol: float = 1e-5  # least_squares tolerances (tighter changes no figure of the benchmark, costs ~50 % more)
    xtol: float = 1e-4
    settings: PressureSettings = field(default_factory=PressureSettings)
    metrics_step_deg: float = 0.5  # grid of the reported traces and metrics
    loss_map: dict | None = None  # identified.loss_map of an engine file: the loss-torque prior (loss_map_prior)
    speed_form: str = "auto"  # "linear" | "energy" | "auto" (energy: swing >= 3 % on <= 3 cylinders)
    start_soc_deg: float = -3.0  # deg, the solver's start of every Wiebe start
    identify_intake: bool = False  # intake pressure from the compression (no intake channel recorded)
    prior_intake_pa: tuple = (1.0e5, 0.8e5)  # Pa, mean, sigma of the identified intake pressure
    mode_check: bool = True  # a crank-only result's below-mode self-check (below_mode_check)


#: The Wiebe priors of a spark-ignition engine (:func:`ignition_priors`: Heywood 1988 §9.2–9.3).
SPARK_PRIORS = {"prior_m": (2.0, 0.8), "prior_dur": (45.0, 20.0), "start_soc_deg": -15.0}

#: Box bounds [Pa] of an identified intake-manifold pressure (``FitOptions.identify_intake``).
INTAKE_BOUNDS_PA = (0.12e5, 4.5e5)


@dataclass
class CombustionFit:
    """Result of :func:`fit_working_point`.

    Attributes
    ----------
    params : ndarray, shape (n_cyl, 4)
        Per cylinder: Wiebe start [deg own angle], duration [deg], shape [-], released
        apparent energy [kJ].
    params_sigma : ndarray, shape (n_cyl, 4)
        Their 1-σ, same units (NaN without ``FitOptions.uncertainty``).
    glob : ndarray, shape (4,)
        c_ivc [-], γ_c [-], γ_e [-], dp_pump [bar].
    loss_torque : float
        Fitted mean friction + auxiliary torque [N m].
    loss_torque_nominal : float
        The nominal models' loss torque [N m] (the prior's centre).
    metrics : list of dict
        Per cylinder, :func:`vsensor.analysis.combustion_metrics` of the fitted trace
        (keys ``METRIC_KEYS``: Pa, deg, J).
    sigma : list of dict
        Their 1-σ, same keys and units (empty dicts without uncertainty).
    phi_deg : ndarray, shape (N,)
        Own-angle grid [deg] of ``pressure`` and ``pressure_sigma``.
    pressure : ndarray, shape (n_cyl, N)
        Fitted pressure traces [Pa].
    pressure_sigma : ndarray, shape (n_cyl, N)
        Their 1-σ per sample [Pa].
    cost : float
        Final cost ½‖r‖² [-] of the least-squares problem.
    nfev : int
        Number of residual evaluations [-].
    time_s : float
        Wall-clock time of the fit [s].
    residual_rms : float
        RMS of the weighted residual [-].
    x : ndarray, shape (4 n_cyl + 5,)
        The solution vector (:class:`Problem`).
    cov : ndarray, shape (4 n_cyl + 5, 4 n_cyl + 5) or None
        Its covariance (units of ``x`` squared; None without uncertainty).
    transducers : tuple of int
        The cylinders whose measured pressures were fitted.
    dp_pump_prior : tuple of float or None
        The valve-flow loss's prior (mean, σ) [bar] at this working point
        (:func:`dp_pump_prior`).
    p_int : float or None
        The intake-manifold pressure [Pa] the traces were computed with: the measured one,
        or where ``FitOptions.identify_intake`` the identified one (``glob[0]`` is then 1
        and ``x`` holds the ratio s of :func:`intake_inputs`).
    p_int_sigma : float or None
        Its 1-σ [Pa] where identified (the trapping factor's prior spread included), else None.
    p_int_prior : tuple of float or None
        The identified intake pressure's prior (mean, σ) [Pa], else None.
    """

    params: np.ndarray
    params_sigma: np.ndarray
    glob: np.ndarray
    loss_torque: float
    loss_torque_nominal: float
    metrics: list
    sigma: list
    phi_deg: np.ndarray
    pressure: np.ndarray
    pressure_sigma: np.ndarray
    cost: float
    nfev: int
    time_s: float
    residual_rms: float
    x: np.ndarray
    cov: np.ndarray | None
    transducers: tuple
    dp_pump_prior: tuple | None = None
    p_int: float | None = None
    p_int_sigma: float | None = None
    p_int_prior: tuple | None = None


def dp_pump_prior(meas: Measurement, spec: EngineSpec, opt: FitOptions) -> tuple[float, float]:
    """The prior (mean, 1-σ) [bar] of the valve-flow loss ``dp_pump`` at a working point.

    With ``opt.pump_from_flow``: the throttling drop of :func:`throttling_dp_bar` at the
    measured speed and manifold pressures, 1-σ from ``opt.sigma_dp_pump``; otherwise
    ``opt.prior_dp_pump``.

    Parameters
    ----------
    meas : Measurement
        Mean speed [rpm] and manifold pressures [Pa].
    spec : EngineSpec
        The engine (bore and stroke [m]).
    opt : FitOptions
        The prior's options.

    Returns
    -------
    tuple of float
        (mean [bar], σ [bar]).
    """
    if not opt.pump_from_flow:
        return float(opt.prior_dp_pump[0]), float(opt.prior_dp_pump[1])
    c = throttling_dp_bar(meas.rpm, meas.p_int, meas.p_exh, spec, opt)
    floor, rel = opt.sigma_dp_pump
    return float(c), float(math.hypot(floor, rel * c))


class Problem:
    """Residuals and Jacobian of one working point, parameter vector
    x = [(φ_s, Δφ, m, Q[kJ]) × n_cyl, (c_ivc, γ_c, γ_e, dp_pump), T_loss [N m]].

    ``spec`` is the engine with its load side (:func:`vsensor.spec.engine_with_load`) or,
    described without one (``spec.load`` None), the engine whose shaft ends at the flywheel
    (:func:`flywheel_response`). Residuals are
    dimensionless (each divided by its 1-σ); the parameter vector has
    ``4 n_cyl + 5`` entries in the units above (deg, deg, -, kJ; -, -, -, bar; N m).

    Parameters
    ----------
    meas : Measurement
        The working point's measurement (:func:`measure`).
    spec : EngineSpec
        The engine with its load side, or without one (``spec.load`` None: the shaft ends
        at the flywheel).
    opt : FitOptions
        Priors, harmonics and weights.
    loss_nominal : float, optional
        The loss-torque prior's centre [N m]; default ``opt.loss_map`` at the measured speed
        and brake torque (:func:`loss_map_prior`, whose 1-σ [N m] then replaces
        ``opt.sigma_loss``; recorded in ``loss_prior``) where given, else
        :func:`nominal_loss_torque` at the measured speed and oil temperature.
    """

    def __init__(self, meas: Measurement, spec: EngineSpec, opt: FitOptions, loss_nominal: float | None = None):
        opt = ignition_priors(spec, opt)  # a spark-ignition engine's Wiebe priors
        self.meas, self.spec, self.opt = meas, spec, opt
        self.identify = bool(opt.identify_intake)
        # the first global's prior: the trapping factor, or the identified intake pressure over the reference
        self.glob0_prior = (opt.prior_c_ivc if not self.identify else
                            (opt.prior_intake_pa[0] / meas.p_int, opt.prior_intake_pa[1] / meas.p_int))
        self.n = spec.n_cyl
        self.grid = make_grid(spec, opt.settings)
        m = np.arange(1, opt.n_harm + 1)
        self.w = 2 * math.pi * m * meas.omega_mean / (4 * math.pi)
        self.J_tot = float(np.sum(spec.node_inertias))
        # the harmonics fitted: the energy form where the swing is large (vsensor.estimators.energy)
        speed_harm, self.speed_form = fit_speed_harmonics(meas.speed_harm, spec, meas.omega_mean, opt.speed_form)
        eq_meas = np.abs(speed_harm[1:opt.n_harm + 1] * self.w * self.J_tot)
        noise = 0.0 if meas.speed_harm_sigma is None else \
            np.asarray(meas.speed_harm_sigma)[1:opt.n_harm + 1] * self.w * self.J_tot  # measured, equivalent torque
        self.sig_m = np.sqrt(opt.sigma_harm**2 + (opt.rel_harm * eq_meas) ** 2 + noise ** 2)
        self.scale = 1j * self.w * self.J_tot / self.sig_m
        if opt.f_max_hz is not None:
            self.scale = np.where(self.w / (2 * math.pi) <= opt.f_max_hz, self.scale, 0.0)
        self.meas_h = speed_harm[1:opt.n_harm + 1]
        self.loss_prior = None  # loss_map_prior's result where the map gives the prior
        if loss_nominal is None and opt.loss_map is not None:
            self.loss_prior = loss_map_prior(opt.loss_map, meas.rpm, meas.brake_torque, meas.oil_degC)
            loss_nominal = self.loss_prior["mean_nm"]
            self.opt = opt = dataclasses.replace(opt, sigma_loss=self.loss_prior["sigma_nm"])
        self.loss_nominal = nominal_loss_torque(meas.rpm, meas.oil_degC, spec) if loss_nominal is None else loss_nominal
        self.set_engine(spec)
        g = self.grid
        self.dv = np.roll(g.V, -1) - g.V
        self.tr = {}
        if opt.use_transducers and meas.p_meas:
            lo, hi = opt.transducer_window_deg
            for cyl, p in sorted(meas.p_meas.items()):
                own = np.mod(meas.grid_deg - spec.tdc_deg[cyl - 1] + 360.0, 720.0) - 360.0
                gi_all = np.arange(np.ceil((lo + 360.0) / opt.settings.step_deg),
                                   np.floor((hi + 360.0) / opt.settings.step_deg) + 1).astype(int)
                gi_all = gi_all[(gi_all >= 0) & (gi_all < g.phi_deg.size)]  # +360° is −360° again
                keep = gi_all[(np.arange(gi_all.size) * opt.settings.step_deg) % opt.transducer_step_deg < 1e-9]
                order = np.argsort(own)
                pm = np.interp(g.phi_deg[keep], own[order], np.asarray(p, float)[order])
                self.tr[int(cyl)] = (keep, pm)
        self.n_data = 2 * opt.n_harm + (1 if opt.use_balance else 0) + sum(v[0].size for v in self.tr.values())
        self.dp_pump_prior = dp_pump_prior(meas, spec, opt)

    def set_engine(self, spec: EngineSpec) -> None:
        """Re-compute the throw → flywheel responses for other mechanics (calibration).

        Parameters
        ----------
        spec : EngineSpec
            The engine with its load side, or without one (the shaft ends at the flywheel)
            (inertias [kg m²], springs [N m/rad], dampers [N m s/rad]).
        """
        self.spec = spec
        self.G = flywheel_response(spec, self.w / (2 * math.pi))
        self.GS = self.G * self.scale[None, :]

    # ---------------------------------------------------------------- pieces
    def unpack(self, x):
        """Split a parameter vector into its parts.

        Parameters
        ----------
        x : ndarray, shape (4 n_cyl + 5,)
            The parameter vector.

        Returns
        -------
        P : ndarray, shape (n_cyl, 4)
            Per cylinder: Wiebe start [deg], duration [deg], shape [-], energy [kJ].
        glob : ndarray, shape (4,)
            c_ivc [-], γ_c [-], γ_e [-], dp_pump [bar].
        loss : float
            Mean loss torque [N m].
        """
        n = self.n
        return x[:4 * n].reshape(n, 4), x[4 * n:4 * n + NG], x[4 * n + NG]

    def traces(self, P, gl):
        """Pressure traces of parameter sets on the fit's own-angle grid (:func:`pressure_traces`).

        Parameters
        ----------
        P : ndarray, shape (B, 4)
            Wiebe start [deg], duration [deg], shape [-], energy [kJ] of each trace.
        gl : ndarray, shape (4,) or (B, 4)
            c_ivc [-], γ_c [-], γ_e [-], dp_pump [bar].

        Returns
        -------
        ndarray, shape (B, N)
            Pressure [Pa].
        """
        gl, p_int = intake_inputs(gl, self.meas.p_int, self.identify)
        return pressure_traces(P, gl, p_int, self.meas.p_exh, self.spec, self.grid, self.opt.settings)

    def harmonics(self, p):
        """Throw-torque harmonics m = 1 … n_harm of every cylinder's trace.

        Parameters
        ----------
        p : ndarray, shape (n_cyl, N)
            Each cylinder's pressure [Pa] on the fit's own-angle grid.

        Returns
        -------
        ndarray, complex, shape (n_cyl, n_harm)
            c_m [N m] against the engine angle (:func:`engine_harmonics`).
        """
        t = throw_torque(p, self.grid, self.spec, self.meas.omega_mean)
        return engine_harmonics(t, self.grid, self.spec, self.opt.n_harm)[:, 1:]

    def imeps(self, p):
        """Net IMEP of traces on the fit's own-angle grid (trapezoidal, periodic).

        Parameters
        ----------
        p : ndarray, shape (B, N)
            Pressures [Pa].

        Returns
        -------
        ndarray, shape (B,)
            Net IMEP [Pa].
        """
        pn = np.empty_like(p)  # the next sample, periodic (np.roll(p, -1, axis=1))
        pn[:, :-1] = p[:, 1:]
        pn[:, -1] = p[:, 0]
        return np.sum(0.5 * (p + pn) * self.dv[None, :], axis=1) / self.spec.displacement_per_cylinder

    def prior_residual(self, x):
        """The prior residuals [-]: each cylinder's parameters about the engine mean, the
        engine means and globals about their priors, the loss torque about the nominal.

        Parameters
        ----------
        x : ndarray, shape (4 n_cyl + 5,)
            The parameter vector.

        Returns
        -------
        ndarray, shape (4 n_cyl + 7,)
            Residuals [-], each divided by its prior's σ.
        """
        opt = self.opt
        P, gl, loss = self.unpack(x)
        mean = P.mean(axis=0)
        return np.concatenate([
            (P[:, 0] - mean[0]) / opt.sigma_soc, (P[:, 1] - mean[1]) / opt.sigma_dur,
            (P[:, 2] - mean[2]) / opt.sigma_m, (P[:, 3] / mean[3] - 1.0) / opt.sigma_q,
            [(mean[2] - opt.prior_m[0]) / opt.prior_m[1], (mean[1] - opt.prior_dur[0]) / opt.prior_dur[1],
             (gl[0] - self.glob0_prior[0]) / self.glob0_prior[1], (gl[1] - opt.prior_gamma_c[0]) / opt.prior_gamma_c[1],
             (gl[2] - opt.prior_gamma_e[0]) / opt.prior_gamma_e[1],
             (gl[3] - self.dp_pump_prior[0]) / self.dp_pump_prior[1], (loss - self.loss_nominal) / opt.sigma_loss]])

    def data_residual(self, loss, p, c, im):
        """The data residuals [-]: speed harmonics, torque balance, transducer samples.

        Parameters
        ----------
        loss : float
            Mean loss torque [N m].
        p : ndarray, shape (n_cyl, N)
            The cylinders' pressures [Pa] on the fit's grid.
        c : ndarray, complex, shape (n_cyl, n_harm)
            Their throw-torque harmonics [N m] (:meth:`harmonics`).
        im : ndarray, shape (n_cyl,)
            Their net IMEP [Pa] (:meth:`imeps`).

        Returns
        -------
        ndarray, shape (n_data,)
            Real and imaginary parts of the harmonic residuals (equivalent torque over
            σ_m), then the balance residual (with ``use_balance``), then the transducer
            samples, all divided by their 1-σ [-].
        """
        opt = self.opt
        d = np.sum(self.GS * c, axis=0) - self.meas_h * self.scale
        r = [d.real, d.imag]
        if opt.use_balance:
            t_ind = np.sum(im) * self.spec.displacement_per_cylinder / (4 * math.pi)
            r.append(np.array([(t_ind - self.meas.brake_torque - loss) / opt.sigma_balance]))
        for cyl, (gi, pm) in self.tr.items():
            r.append((p[cyl - 1, gi] - pm) / opt.sigma_p)
        return np.concatenate(r)

    def residual(self, x):
        """The whole residual vector [-] (data, then priors) of a parameter vector.

        The traces, harmonics and IMEPs are kept for :meth:`jacobian` at the same ``x``
        (the solver asks for the Jacobian where it has just evaluated the residual).

        Parameters
        ----------
        x : ndarray, shape (4 n_cyl + 5,)
            The parameter vector.

        Returns
        -------
        ndarray, shape (n_data + 4 n_cyl + 7,)
            Residuals [-].
        """
        P, gl, loss = self.unpack(x)
        p, burn = self._traces_burn(P, gl)
        c, im = self.harmonics(p), self.imeps(p)
        self._at = (np.array(x, float), self.spec, p, c, im, burn)
        return np.concatenate([self.data_residual(loss, p, c, im), self.prior_residual(x)])

    def _traces_burn(self, P, gl):
        """:meth:`traces` of the cylinders' parameters ``P`` (n_cyl, 4) and the globals, with
        their burn (:func:`_burn`)."""
        P = np.asarray(P, float)
        burn = _burn(P, self.grid, self.opt.settings)
        g, p_int = intake_inputs(gl, self.meas.p_int, self.identify)
        g = np.broadcast_to(np.asarray(g, float), (P.shape[0], NG))
        p_int = np.asarray(p_int, float)
        if p_int.ndim:
            p_int = np.broadcast_to(p_int.reshape(-1), (P.shape[0],))[:, None]
        return _traces_from_burn(P, g, p_int, self.meas.p_exh, self.grid, self.opt.settings, burn), burn

    def _model_at(self, x):
        """Traces, harmonics, IMEPs and burn at ``x``: those :meth:`residual` kept if it
        was evaluated at this ``x`` (and engine) last, else computed."""
        at = getattr(self, "_at", None)
        if at is not None and at[1] is self.spec and at[0].shape == np.shape(x) and np.array_equal(at[0], x):
            return at[2:]
        P, gl, _ = self.unpack(x)
        p, burn = self._traces_burn(P, gl)
        return p, self.harmonics(p), self.imeps(p), burn

    def jacobian(self, x):
        """Forward differences, batched where the model is linear: each per-cylinder
        parameter moves only its own trace and the harmonic residual is linear in each
        throw's torque harmonics, so the 4 n_cyl cylinder columns cost 4 trace evaluations
        (all cylinders at once) and the 4 global columns 4 more; priors analytically cheap.
        The unperturbed traces are those of :meth:`residual` at the same ``x``; the columns
        are filled for all eight perturbations at once.

        Parameters
        ----------
        x : ndarray, shape (4 n_cyl + 5,)
            The parameter vector.

        Returns
        -------
        ndarray, shape (n_data + 4 n_cyl + 7, 4 n_cyl + 5)
            ∂r/∂x [1 per unit of each parameter].
        """
        opt, n, M = self.opt, self.n, self.opt.n_harm
        P, gl, loss = self.unpack(x)
        p0, c0, im0, burn0 = self._model_at(x)
        nd = self.n_data
        Jm = np.zeros((nd + 4 * n + 7, x.size))
        kb = 2 * M
        vfac = self.spec.displacement_per_cylinder / (4 * math.pi) / opt.sigma_balance
        steps = [0.05, 0.1, 0.01, 0.005 * max(1.0, abs(P[:, 3].mean())), 1e-4, 1e-4, 1e-4, 1e-3]
        # all eight perturbations in one batched trace evaluation
        PP = np.repeat(P[None], 8, axis=0)
        GG = np.repeat(gl[None, None, :], 8, axis=0).repeat(n, axis=1)
        for k, h in enumerate(steps):
            if k < 4:
                PP[k, :, k] += h
            else:
                GG[k, :, k - 4] += h
        g1, p_int1 = intake_inputs(GG.reshape(8 * n, NG), self.meas.p_int, self.identify)
        g1 = np.broadcast_to(np.asarray(g1, float), (8 * n, NG))
        p_int1 = np.asarray(p_int1, float)
        if p_int1.ndim:
            p_int1 = p_int1.reshape(-1)[:, None]
        # the burn moves with the start, duration and shape only: the energy's and the
        # globals' perturbations burn as x does
        xb3, dxb3 = _burn(PP[:3].reshape(3 * n, 4), self.grid, opt.settings)
        burn1 = (np.concatenate([xb3, np.tile(burn0[0], (5, 1))]), np.concatenate([dxb3, np.tile(burn0[1], (5, 1))]))
        p1 = _traces_from_burn(PP.reshape(8 * n, 4), g1, p_int1, self.meas.p_exh, self.grid, opt.settings,
                               burn1).reshape(8, n, -1)
        t1 = throw_torque(p1.reshape(8 * n, -1), self.grid, self.spec, self.meas.omega_mean)
        c1 = (np.fft.rfft(t1, axis=1)[:, 1:M + 1] / t1.shape[1]).reshape(8, n, M) * _phase(self.spec, M)[None, :, 1:]
        im1 = self.imeps(p1.reshape(8 * n, -1)).reshape(8, n)
        H = np.asarray(steps)
        dh = self.GS[None] * ((c1 - c0[None]) / H[:, None, None])  # (8, n, M)
        dim = (im1 - im0[None]) / H[:, None]  # (8, n)
        # the cylinder columns 4 i + k (k < 4): each cylinder's own harmonics
        cyl = dh[:4].transpose(2, 1, 0).reshape(M, 4 * n)
        Jm[:M, :4 * n] = cyl.real
        Jm[M:2 * M, :4 * n] = cyl.imag
        # the global columns: every cylinder's harmonics summed
        glob = np.sum(dh[4:], axis=1).T  # (M, NG)
        Jm[:M, 4 * n:4 * n + NG] = glob.real
        Jm[M:2 * M, 4 * n:4 * n + NG] = glob.imag
        if opt.use_balance:
            Jm[kb, :4 * n] = (dim[:4] * vfac).T.reshape(-1)
            Jm[kb, 4 * n:4 * n + NG] = np.sum(dim[4:], axis=1) * vfac
            Jm[kb, 4 * n + NG] = -1.0 / opt.sigma_balance
        row = kb + (1 if opt.use_balance else 0)
        for c, (gi, _) in self.tr.items():
            dp = (p1[:, c - 1, gi] - p0[c - 1, gi][None, :]) / H[:, None]  # (8, len(gi))
            rows = slice(row, row + gi.size)
            Jm[rows, 4 * (c - 1):4 * c] = (dp[:4] / opt.sigma_p).T
            Jm[rows, 4 * n:4 * n + NG] = (dp[4:] / opt.sigma_p).T
            row += gi.size
        Jm[nd:] = self._prior_jacobian(P)
        return Jm

    def _prior_jacobian(self, P):
        opt, n = self.opt, self.n
        nx = 4 * n + NG + 1
        Jp = np.zeros((4 * n + 7, nx))
        sig = (opt.sigma_soc, opt.sigma_dur, opt.sigma_m)
        C = np.eye(n) - 1.0 / n  # d(P_i − mean)/dP_j
        for k in range(3):
            Jp[k * n:(k + 1) * n, k:4 * n:4] = C / sig[k]
        q = P[:, 3]
        qm = q.mean()
        # d(q_i/qm)/dq_j = δ_ij/qm − q_i/(n qm²)
        Jp[3 * n:4 * n, 3:4 * n:4] = (np.eye(n) / qm - q[:, None] / (n * qm**2)) / opt.sigma_q
        r = 4 * n
        Jp[r, 2:4 * n:4] = 1.0 / (n * opt.prior_m[1])
        Jp[r + 1, 1:4 * n:4] = 1.0 / (n * opt.prior_dur[1])
        for k, pr in enumerate((self.glob0_prior, opt.prior_gamma_c, opt.prior_gamma_e, self.dp_pump_prior)):
            Jp[r + 2 + k, 4 * n + k] = 1.0 / pr[1]
        Jp[r + 6, 4 * n + NG] = 1.0 / opt.sigma_loss
        return Jp

    def x0(self):
        """Start: every cylinder alike, the energy that meets the torque balance (the trace
        is affine in Q, so two evaluations give it).

        Returns
        -------
        ndarray, shape (4 n_cyl + 5,)
            The start vector (deg, deg, -, kJ per cylinder; globals; loss torque [N m]).
        """
        n, opt = self.n, self.opt
        t_ind = self.meas.brake_torque + self.loss_nominal
        imep_target = 4 * math.pi * t_ind / self.spec.displacement
        start = [opt.start_soc_deg, opt.prior_dur[0], opt.prior_m[0]]  # the diesel's -3 deg, 55 deg, 1
        P = np.tile(start + [1.0], (n, 1))
        gl = np.array([self.glob0_prior[0], 1.37, 1.31, self.dp_pump_prior[0]])
        PP = np.array([start + [1.0], start + [2.0]])
        ia, ib = self.imeps(self.traces(PP, gl))
        P[:, 3] = max(1.0 + (imep_target - ia) / (ib - ia), 0.2)
        return np.concatenate([P.ravel(), gl, [self.loss_nominal]])

    def bounds(self):
        """Box bounds of the parameter vector.

        Returns
        -------
        lo, hi : ndarray, shape (4 n_cyl + 5,)
            Lower and upper bounds in the parameters' units (deg, deg, -, kJ; -, -, -,
            bar; N m).
        """
        n = self.n
        # wide enough for spark-ignition burns too (spark advance to -45 deg, 10-90 % in 20-40 deg: a
        # Wiebe duration from 10 deg, shape to 6); on the diesel grid no bound is active
        lo = np.concatenate([np.tile([-45.0, 10.0, 0.05, 0.0], n), [0.7, 1.25, 1.15, -1.0, -500.0]])
        hi = np.concatenate([np.tile([25.0, 140.0, 6.0, 60.0], n), [1.4, 1.45, 1.45, 2.0, 1500.0]])
        if self.identify:  # the first global is the intake pressure over its assumed reference
            lo[4 * n], hi[4 * n] = (b / self.meas.p_int for b in INTAKE_BOUNDS_PA)
        return lo, hi

    def solve(self, x0=None, max_nfev=None):
        """``scipy.optimize.least_squares`` (trust region reflective, bounds) from ``x0``.

        Parameters
        ----------
        x0 : ndarray, shape (4 n_cyl + 5,), optional
            Start vector; default :meth:`x0` (clipped inside the bounds).
        max_nfev : int, optional
            Maximum number of residual evaluations [-]; default ``FitOptions.max_nfev``.

        Returns
        -------
        scipy.optimize.OptimizeResult
            The solver's result (``x``, ``fun`` [-], ``jac``, ``cost``, ``nfev``).
        """
        lo, hi = self.bounds()
        x_init = np.clip(self.x0() if x0 is None else x0, lo + 1e-9, hi - 1e-9)
        return least_squares(self.residual, x_init, jac=self.jacobian, bounds=(lo, hi), x_scale="jac",
                             method="trf", max_nfev=max_nfev or self.opt.max_nfev, xtol=self.opt.xtol,
                             ftol=self.opt.ftol)


#: The harmonics of the below-mode check (:func:`below_mode_check`) stop at this fraction of
#: the data sheet's first elastic torsional mode [-]: below it the modelled response of every
#: throw is the rigid shaft's within a few %, whatever the true shaft's finer structure.
BELOW_MODE_RATIO = 0.8

#: Differences between the full fit and the below-mode fit that flag a result ``uncertain``
#: (:func:`below_mode_check`): CA50 [deg], peak pressure and net IMEP [relative].
MODE_CHECK_LIMITS = {"ca50_deg": 3.0, "p_max_rel": 0.10, "imep_rel": 0.05}


def first_elastic_mode_hz(spec: EngineSpec) -> float:
    """The data sheet's first elastic torsional mode [Hz] of the engine's own shaft.

    The undamped modes of the engine's n_throws + 3 node chain without its load side
    (:meth:`vsensor.models.crankshaft.TorsionalModel.modes`): the load side's coupling
    modes lie far below the firing orders and are left out.

    Parameters
    ----------
    spec : EngineSpec
        The engine (inertias [kg m²], stiffnesses [N m/rad]).

    Returns
    -------
    float
        The lowest non-zero natural frequency [Hz].
    """
    J, _, K = torsional_matrices(spec.without_load(), with_load=False)
    w2 = eigh(K, J, eigvals_only=True)
    w2 = w2[w2 > 1e-9 * w2.max()]
    return float(math.sqrt(w2.min()) / (2 * math.pi))


def below_mode_check(meas: Measurement, spec: EngineSpec, opt: FitOptions, fit: "CombustionFit",
                     ratio: float = BELOW_MODE_RATIO) -> dict | None:
    """Whether the fit's harmonics above the data sheet's first torsional mode agree with those below.

    Above the first elastic mode the flywheel's response to each throw depends on the
    shaft's stiffness distribution and mode shapes, which a data sheet states only
    approximately; where the engine's strong firing harmonics lie there (a V8's 8th order
    near 200 Hz at 1700 RPM) a wrong response moves the burn. The fit is repeated with the
    harmonics below ``ratio`` × the first mode only (``FitOptions.f_max_hz``); where any
    cylinder's CA50, peak pressure or net IMEP then differs by more than
    :data:`MODE_CHECK_LIMITS` and by more than twice that fit's own 1-σ (so that a
    below-mode fit the few harmonics cannot determine does not raise a false alarm), the
    result is not trustworthy.

    Parameters
    ----------
    meas : Measurement
        The working point's measurement.
    spec : EngineSpec
        The engine as fitted.
    opt : FitOptions
        The fit's options.
    fit : CombustionFit
        The full fit.
    ratio : float
        Fraction [-] of the first elastic mode the check's harmonics stop at.

    Returns
    -------
    dict or None
        None where no fitted harmonic lies above that frequency (nothing to check, or
        ``opt.f_max_hz`` already below it); else ``f_mode_hz``, ``f_max_hz`` [Hz],
        ``differences`` per cylinder (``ca50_deg`` [deg], ``p_max_rel``, ``imep_rel``
        [-], full minus below-mode), ``below_mode`` (that fit's metrics), ``below_mode_sigma``
        (their 1-σ) and
        ``consistent`` (bool).
    """
    f1 = first_elastic_mode_hz(spec)
    f_cut = ratio * f1
    f_top = opt.n_harm * meas.omega_mean / (4 * math.pi)
    if f_top <= f_cut or (opt.f_max_hz is not None and opt.f_max_hz <= f_cut):
        return None
    low = fit_working_point(meas, spec, dataclasses.replace(opt, f_max_hz=f_cut, uncertainty=True), x0=fit.x)
    diffs, ok = {}, True
    for i, (a, b) in enumerate(zip(fit.metrics, low.metrics)):
        sb = low.sigma[i]
        d = {"ca50_deg": a["ca50_deg"] - b["ca50_deg"], "p_max_rel": a["p_max_pa"] / b["p_max_pa"] - 1.0,
             "imep_rel": a["imep_net_pa"] / b["imep_net_pa"] - 1.0 if b["imep_net_pa"] else float("nan")}
        s = {"ca50_deg": sb.get("ca50_deg", 0.0), "p_max_rel": sb.get("p_max_pa", 0.0) / abs(b["p_max_pa"]),
             "imep_rel": sb.get("imep_net_pa", 0.0) / abs(b["imep_net_pa"]) if b["imep_net_pa"] else float("nan")}
        diffs[i + 1] = d
        ok &= all(not math.isfinite(v) or abs(v) <= MODE_CHECK_LIMITS[k]
                  or (math.isfinite(s[k]) and abs(v) <= 2.0 * s[k]) for k, v in d.items())
    return {"f_mode_hz": f1, "f_max_hz": f_cut, "differences": diffs, "below_mode": low.metrics,
            "below_mode_sigma": low.sigma,
            "consistent": bool(ok)}


def fit_working_point(meas: Measurement, spec: EngineSpec, opt: FitOptions = FitOptions(), x0=None,
                      problem: Problem | None = None, loss_nominal: float | None = None) -> CombustionFit:
    """Fit all cylinders' heat-release parameters jointly to the flywheel-speed harmonics.

    Parameters
    ----------
    meas : Measurement
        From :func:`measure`: speed harmonics [rad/s], manifold pressures [Pa], brake
        torque [N m].
    spec : EngineSpec
        The engine with its load side (nominal or calibrated,
        :func:`vsensor.spec.engine_with_load`), or without one (``spec.load`` None: the
        shaft ends at the flywheel, :func:`flywheel_response`).
    opt : FitOptions
        Priors, harmonics, whether the measured cylinders enter as residuals.
    x0 : ndarray, optional
        Start vector (default :meth:`Problem.x0`).
    problem : Problem, optional
        A prepared problem of this measurement and engine to reuse; default one is made
        here (with ``loss_nominal``).
    loss_nominal : float, optional
        The loss-torque prior's centre [N m] (default the nominal friction and auxiliary
        models at this speed).

    Returns
    -------
    CombustionFit
        Parameters with 1-σ, traces on a ``opt.metrics_step_deg`` own-angle grid with 1-σ
        per sample, and the metrics of :func:`vsensor.analysis.combustion_metrics` per
        cylinder with 1-σ (delta method, module docstring).
    """
    t0 = time.perf_counter()
    pr = problem or Problem(meas, spec, opt, loss_nominal)
    sol = pr.solve(x0)
    x = sol.x
    n = spec.n_cyl
    P, gl, loss = pr.unpack(x)
    npar = x.size
    s2 = 2 * sol.cost / max(sol.fun.size - npar, 1)
    cov = None
    if opt.uncertainty:
        cov = np.linalg.pinv(sol.jac.T @ sol.jac) * s2
    fine = dataclasses.replace(opt.settings, step_deg=opt.metrics_step_deg)
    g_fine = make_grid(spec, fine)
    hs = [0.05, 0.2, 0.02, 0.01, 1e-3, 1e-3, 1e-3, 1e-2]
    PP = np.repeat(P[None], 9, axis=0)
    GG = np.repeat(gl[None, None, :], 9, axis=0).repeat(n, axis=1)
    for k, h in enumerate(hs):
        if k < 4:
            PP[k + 1, :, k] += h
        else:
            GG[k + 1, :, k - 4] += h
    nb = 9 if cov is not None else 1
    g_in, p_in = intake_inputs(GG[:nb].reshape(nb * n, NG), meas.p_int, pr.identify)
    pf = pressure_traces(PP[:nb].reshape(nb * n, 4), g_in, p_in, meas.p_exh, spec, g_fine, fine).reshape(nb, n, -1)
    p_fine = pf[0]
    phi = g_fine.phi_deg
    mb = metrics_batch(pf.reshape(nb * n, -1), g_fine, spec)
    mb = {k: v.reshape(nb, n) for k, v in mb.items()}
    metrics = [{k: float(mb[k][0, i]) for k in METRIC_KEYS} for i in range(n)]
    sig = [dict() for _ in range(n)]
    psig = np.zeros_like(p_fine)
    par_sig = np.full((n, 4), np.nan)
    if cov is not None:
        for i in range(n):
            cols = [4 * i + k for k in range(4)] + [4 * n + j for j in range(NG)]
            C = cov[np.ix_(cols, cols)]
            par_sig[i] = np.sqrt(np.maximum(np.diag(C)[:4], 0.0))
            for key in METRIC_KEYS:
                g = (mb[key][1:, i] - mb[key][0, i]) / np.asarray(hs)
                v = g @ C @ g
                sig[i][key] = float(np.sqrt(v)) if np.isfinite(v) and v >= 0 else float("nan")
            D = (pf[1:, i] - p_fine[i][None, :]) / np.asarray(hs)[:, None]  # (8, N)
            psig[i] = np.sqrt(np.maximum(np.einsum("kn,kl,ln->n", D, C, D), 0.0))
    glob, p_int_fit = intake_inputs(gl.copy(), meas.p_int, pr.identify)
    p_int_sigma = p_int_prior = None
    if pr.identify:  # s = p_int / p_ref fitted; the trapping factor's spread (c_ivc = 1) added
        p_int_prior = tuple(float(v) for v in opt.prior_intake_pa)
        if cov is not None:
            v = float(cov[4 * n, 4 * n])
            p_int_sigma = float(math.hypot(math.sqrt(max(v, 0.0)) * meas.p_int, pr.opt.prior_c_ivc[1] * p_int_fit))
    return CombustionFit(params=P.copy(), params_sigma=par_sig, glob=glob, loss_torque=float(loss),
                         loss_torque_nominal=float(pr.loss_nominal), metrics=metrics, sigma=sig, phi_deg=phi,
                         pressure=p_fine, pressure_sigma=psig, cost=float(sol.cost), nfev=int(sol.nfev),
                         time_s=time.perf_counter() - t0, residual_rms=float(np.sqrt(np.mean(sol.fun**2))), x=x,
                         cov=cov, transducers=tuple(sorted(pr.tr)), dp_pump_prior=pr.dp_pump_prior,
                         p_int=float(p_int_fit), p_int_sigma=p_int_sigma, p_int_prior=p_int_prior)


METRIC_KEYS = ("imep_net_pa", "imep_gross_pa", "p_max_pa", "theta_max_deg", "ca10_deg", "ca50_deg", "ca90_deg",
               "burn_duration_deg", "q_apparent_j")


def metrics_batch(p, grid: Grid, spec: EngineSpec, gamma: float = HEAT_RELEASE_GAMMA) -> dict:
    """:func:`vsensor.analysis.combustion_metrics` of many own-angle traces at once.

    ``p`` (B, N) [Pa] on ``grid.phi_deg`` (uniform, −360…360°). Same definitions and
    discretisation as the shared analysis (checked in the tests), vectorised over the
    traces for the delta method.

    Parameters
    ----------
    p : ndarray, shape (B, N)
        Pressure traces [Pa] on ``grid.phi_deg``.
    grid : Grid
        The uniform own-angle grid (−360 … 360°).
    spec : EngineSpec
        The engine (displacement per cylinder [m³]).
    gamma : float
        Ratio of specific heats [-] of the apparent heat release.

    Returns
    -------
    dict of str to ndarray
        {key: (B,)} for every key of ``METRIC_KEYS``: ``imep_net_pa``,
        ``imep_gross_pa``, ``p_max_pa`` [Pa]; ``theta_max_deg``, ``ca10_deg``,
        ``ca50_deg``, ``ca90_deg`` [deg own angle], ``burn_duration_deg`` [deg];
        ``q_apparent_j`` [J]. The burn angles are NaN where no heat is released.
    """
    p = np.atleast_2d(p)
    B = p.shape[0]
    phi = grid.phi_deg
    V = grid.V
    vd = spec.displacement_per_cylinder
    pn = np.roll(p, -1, axis=1)
    seg = 0.5 * (p + pn) * (np.roll(V, -1) - V)[None, :]
    out = {"imep_net_pa": seg.sum(axis=1) / vd}
    mid = phi + 0.5 * (phi[1] - phi[0])
    out["imep_gross_pa"] = seg[:, np.abs(mid) < 180.0].sum(axis=1) / vd
    w = (phi >= HEAT_RELEASE_WINDOW_DEG[0]) & (phi <= HEAT_RELEASE_WINDOW_DEG[1])
    iw = np.flatnonzero(w)
    ph, pw, Vw = phi[iw], p[:, iw], V[iw]
    i = np.argmax(pw, axis=1)
    ii = np.clip(i, 1, iw.size - 2)
    r = np.arange(B)
    y0, y1, y2 = pw[r, ii - 1], pw[r, ii], pw[r, ii + 1]
    den = y0 - 2 * y1 + y2
    inner = (i > 0) & (i < iw.size - 1) & (den < 0)
    d = np.where(inner, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    step = phi[1] - phi[0]
    out["p_max_pa"] = np.where(inner, y1 - 0.25 * (y0 - y2) * d, pw[r, i])
    out["theta_max_deg"] = np.where(inner, ph[ii] + d * step, ph[i])
    dq = (gamma / (gamma - 1.0) * 0.5 * (pw[:, 1:] + pw[:, :-1]) * np.diff(Vw)[None, :]
          + (0.5 * (Vw[1:] + Vw[:-1]))[None, :] * np.diff(pw, axis=1) / (gamma - 1.0))
    q = np.zeros((B, iw.size))
    np.cumsum(dq, axis=1, out=q[:, 1:])
    n0 = int(np.searchsorted(ph, 0.0)) + 1
    # the burn from the cumulative heat's minimum before TDC (i0) to its maximum after it (i1),
    # normalised and made non-decreasing; every trace at once (the same operations per trace)
    i0 = np.argmin(q[:, :n0], axis=1)
    col = np.arange(iw.size)[None, :]
    i1 = np.argmax(np.where(col >= i0[:, None], q, -np.inf), axis=1)
    q0 = q[r, i0]
    rise = q[r, i1] - q0
    burn = rise > 0
    for key in ("ca10_deg", "ca50_deg", "ca90_deg", "burn_duration_deg"):
        out[key] = np.full(B, np.nan)
    out["q_apparent_j"] = np.where(burn, rise, 0.0)
    if burn.any():
        rb, a0, a1 = r[burn], i0[burn], i1[burn]
        with np.errstate(invalid="ignore", divide="ignore"):
            qn = (q[burn] - q0[burn, None]) / rise[burn, None]
        qn = np.where(col < a0[:, None], -np.inf, np.where(col > a1[:, None], np.inf, qn))
        np.maximum.accumulate(qn, axis=1, out=qn)
        size = a1 - a0 + 1
        rr = np.arange(rb.size)
        for lvl in (10, 50, 90):
            k = np.count_nonzero(qn < lvl / 100.0, axis=1) - a0  # the first sample at or above the level
            k = np.minimum(np.maximum(k, 1), size - 1)
            j = a0 + k
            a, c = qn[rr, j - 1], qn[rr, j]
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = np.where(c > a, (lvl / 100.0 - a) / np.where(c > a, c - a, 1.0), 0.0)
            out[f"ca{lvl}_deg"][rb] = ph[j - 1] + (ph[j] - ph[j - 1]) * frac
        out["burn_duration_deg"][rb] = out["ca90_deg"][rb] - out["ca10_deg"][rb]
    return out


def traces_on_engine_grid(fit: CombustionFit, spec: EngineSpec, grid_deg) -> tuple[np.ndarray, np.ndarray]:
    """The fitted pressures and their 1-σ [Pa] on the engine's 0–720° ``grid_deg`` [deg]:
    two arrays (n_cyl, N), cylinder i's own trace shifted by its TDC angle.

    Parameters
    ----------
    fit : CombustionFit
        The fit (own-angle traces [Pa] with 1-σ).
    spec : EngineSpec
        The engine (firing TDC angles [deg]).
    grid_deg : ndarray, shape (N,)
        Engine crank angle [deg], 0–720°.

    Returns
    -------
    pressure : ndarray, shape (n_cyl, N)
        Fitted pressure [Pa] of every cylinder on ``grid_deg``.
    sigma : ndarray, shape (n_cyl, N)
        Its 1-σ [Pa].
    """
    g = np.asarray(grid_deg, float)
    out_p, out_s = [], []
    for i in range(spec.n_cyl):
        own = np.mod(g - spec.tdc_deg[i] + 360.0, 720.0) - 360.0
        out_p.append(np.interp(own, fit.phi_deg, fit.pressure[i], period=720.0))
        out_s.append(np.interp(own, fit.phi_deg, fit.pressure_sigma[i], period=720.0))
    return np.array(out_p), np.array(out_s)
