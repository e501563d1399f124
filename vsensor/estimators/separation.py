"""Cylinder separation with the rigid-body crankshaft model (thesis §2.5, §5.3, Eq. 5.3,
Fig. 2.9 with every transfer function H_i set to 1).

From the torque balance Eq. (2.16), J(θ)θ̈ = T_gas − f(θ)θ̇² − T_fric − T_load − T_aux,
the gas torque of cylinder k is what remains of T_CAD = J(θ)θ̈_CAD (Eq. 4.15) when the
modelled contributions of everything else are removed, Eq. (5.3)::

    T̂_gas,k = J(θ) θ̈_CAD − T_gas,−k + f(θ) θ̇² + T_fric + T_aux + T_load

with T_gas,−k = Σ_{i≠k} T_gas,i (Eq. 2.1 for each other cylinder). Friction, auxiliary and
load torques are positive resisting magnitudes (vsensor.models.torques convention): T_fric and
T_aux are the mean-value models of §4.1–4.2 at the measured speed and oil temperature,
T_load is the dynamometer's cycle-averaged brake torque.

What the separation needs to know is the other cylinders' pressures. The variants
(argument ``others``) and what each assumes:

``"measured"`` (the thesis, §2.5/§5.3)
    every other cylinder has the same pressure trace as the reference cylinder with a
    transducer (cylinder 6 by default), shifted by the firing interval: p_i(θ_i) =
    p_ref(θ_ref). The measured trace is pegged to the intake manifold pressure and
    cycle-averaged. Assumes all cylinders burn alike (no cylinder-to-cylinder variation)
    and needs one pressure transducer.
``"model"`` (transducer-free)
    §2.5's suggestion: the non-firing cylinders are polytropic (adiabatic-like) during
    compression and expansion, at the intake/exhaust manifold pressures during gas
    exchange; the cylinder that fired before gets a simple combustion term. The
    polytrope starts from the measured intake manifold pressure at IVC; the combustion
    term's amplitude is set so the cycle's net IMEP matches the torque balance
    IMEP = 4π (T_load + T_fric + T_aux)/V_D (Eq. 4.1 inverted). Needs no cylinder-pressure
    transducer: only the manifold pressures, the dynamometer torque and the oil
    temperature. Assumes all cylinders alike, a fixed combustion shape (Wiebe, start
    5° before TDC, 45° long, thesis §2.5) and assumed polytropic exponents.
``"motored"``
    as ``"model"`` but without combustion in the other cylinders: the crudest
    transducer-free variant (wrong whenever the previous cylinder's expansion overlaps).
an array (n_cyl, N) [Pa] (``"explicit"``)
    the other cylinders' pressures given explicitly on the torque grid, e.g. the test
    cell's true pressures as an oracle for the book's comparison. Assumes nothing.

This module is the one home of that assumption for every entry point (``vsensor estimate``
on a file or a folder, :func:`vsensor.pipeline.bench.estimate_bench`, the torque models of
:mod:`vsensor.pipeline.torque`): :func:`default_others` is the one default rule,
:func:`other_pressures` evaluates every assumption on the cycle-averaged 0–720° grid (the
separation) and :func:`other_pressures_at` on unwrapped crank angles, cycle by cycle (the
models T_rbm and T_dcm of thesis §4.4). :class:`SeparationOptions` holds the options of the
thesis's estimator chain (separation + pressure estimator).

Nothing here reads a truth file.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import sosfreqz

from vsensor.conventions import (
    CYCLE_DEG,
    GAS_EXCHANGE_DEG,
    HIGH_PRESSURE_DEG,
    own_angle_deg,
    rad_s_to_rpm,
    reference_angle_deg,
)
from vsensor.errors import DataError, VsensorError
from vsensor.models.crankshaft import TorsionalModel
from vsensor.models.pressure import (
    PressureModel,
    model_pressures,
    shifted_pressures,
    torque_balance_imep,
)
from vsensor.models.torques import (
    auxiliary_torque,
    friction_torque,
    gas_torque_cylinder,
    inertia,
    inertia_derivative_factor,
    mass_torque_cylinder_input,
)
from vsensor.signals.cad import butterworth_orders
from vsensor.signals.channels import (
    bench_cycle_channels,
    complete_channels,
    default_reference_cylinder,
    pegged_pressure,
)
from vsensor.spec import EngineSpec

__all__ = [
    "ASSUMPTIONS",
    "OTHERS",
    "SeparationOptions",
    "default_others",
    "others_name",
    "transducer_free_pressures",
    "other_pressures",
    "other_pressures_at",
    "require_reference_transducer",
    "SeparatedTorque",
    "separate_cylinder_arrays",
    "cad_cycle_arrays",
    "separate_cylinder",
    "separate_cylinder_dynamic",
]


#: What each variant of ``others`` assumes of the other cylinders' pressures.
ASSUMPTIONS = {
    "measured": "other cylinders' pressure = the pegged, cycle-averaged measured trace of the reference "
                "cylinder shifted by the firing interval (all cylinders burn alike; one transducer)",
    "model": "transducer-free: other cylinders polytropic from the intake manifold pressure at IVC, manifold "
             "pressures during gas exchange, a Wiebe-shaped combustion term whose amplitude makes the net IMEP "
             "match the torque balance 4*pi*(T_load+T_fric+T_aux)/V_D (all cylinders alike)",
    "motored": "transducer-free: other cylinders motored (polytropic, no combustion), manifold pressures during "
               "gas exchange",
    "explicit": "other cylinders' pressures given explicitly (e.g. the truth as an oracle)",
}

#: The named variants of ``others`` (an array of every cylinder's pressure is the fourth,
#: ``"explicit"``).
OTHERS = ("measured", "model", "motored")

#: The crankshaft models of the separation: rigid body (Eq. 5.3) or the 9-DOF harmonic inversion.
CRANKSHAFTS = ("rigid", "dynamic")


# ----------------------------------------------------------------------------- policy
def default_others(bench) -> str:
    """The one default of ``others`` for every entry point.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.

    Returns
    -------
    str
        ``"measured"`` if the bench has a cylinder-pressure transducer (the thesis's
        choice), else ``"model"`` (transducer-free).
    """
    return "measured" if bench.pressure else "model"


def others_name(others) -> str:
    """The name of a pressure assumption.

    Parameters
    ----------
    others : str or array_like
        A variant of :data:`OTHERS`, or an array of every cylinder's pressure [Pa].

    Returns
    -------
    str
        The string itself, ``"explicit"`` for an array.
    """
    return others if isinstance(others, str) else "explicit"


def _unknown_others(others) -> VsensorError:
    return VsensorError(f"unknown others={others!r}: use 'measured', 'model', 'motored' or an array (n_cyl, N) [Pa] "
                        "of every cylinder's pressure (an oracle: a bench records only its instrumented cylinders)")


@dataclass(frozen=True)
class SeparationOptions:
    """Options of the thesis's estimator chain (T_CAD → separation Eq. 5.3 → pressure
    estimator), the ``"rts"``, ``"kalman"`` and ``"inverse"`` methods.

    Parameters
    ----------
    others : {"measured", "model", "motored"} or ndarray or None
        What the separation assumes of the other cylinders' pressures (module docstring);
        an array (n_cyl, N) [Pa] on the CAD grid gives them explicitly. None:
        :func:`default_others` of the recording.
    crankshaft : {"rigid", "dynamic"}
        ``"dynamic"`` (beyond the thesis) replaces the rigid-body separation by the harmonic
        inversion of the nominal 9-DOF model (:func:`separate_cylinder_dynamic`).
    debias : bool
        Remove the separation's constant torque bias [N m] found on the gas exchange
        (:func:`separate_cylinder_arrays`; beyond the thesis).
    reference_cylinder : int or None
        The measured cylinder (1-based) that stands in for the others with
        ``others="measured"``; None: 6 if measured, else the lowest measured one.
    impl : {"numpy", "filterpy"}
        Kalman filter implementation (same numbers).
    """

    others: object = None
    crankshaft: str = "rigid"
    debias: bool = False
    reference_cylinder: int | None = None
    impl: str = "numpy"

    def __post_init__(self):
        if isinstance(self.others, str) and self.others not in OTHERS:
            raise _unknown_others(self.others)
        if self.crankshaft not in CRANKSHAFTS:
            raise VsensorError(f"unknown crankshaft model {self.crankshaft!r}: 'rigid' or 'dynamic'")
        if self.impl not in ("numpy", "filterpy"):
            raise VsensorError(f"unknown Kalman implementation {self.impl!r}: 'numpy' or 'filterpy'")


def transducer_free_pressures(bench, spec: EngineSpec, grid_deg, rpm: float, *, channels=None,
                              combustion: bool = True, model: PressureModel = PressureModel()):
    """The transducer-free model pressures of every cylinder and the working point they use
    (the ``"model"`` and ``"motored"`` assumptions, thesis §2.5).

    The polytrope starts from the measured intake manifold pressure; with ``combustion``
    the Wiebe term's amplitude makes the net IMEP match the torque balance
    IMEP = 4π (T_load + T_fric + T_aux)/V_D (Eq. 4.1 inverted).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording, its missing channels completed
        (:func:`vsensor.signals.channels.complete_channels`).
    spec : EngineSpec
        The nominal engine.
    grid_deg : ndarray, shape (N,)
        The 0–720° engine crank-angle grid [deg].
    rpm : float
        The mean engine speed [rev/min] the friction and auxiliary models are evaluated at.
    channels : vsensor.signals.channels.CycleChannels, optional
        Precomputed :func:`vsensor.signals.channels.bench_cycle_channels` on ``grid_deg``.
    combustion : bool
        False: motored pressures (no combustion term).
    model : vsensor.models.pressure.PressureModel
        The single-zone model's assumed parameters.

    Returns
    -------
    p : ndarray, shape (n_cyl, N)
        Every cylinder's pressure [Pa] on ``grid_deg``.
    point : dict
        ``rpm`` [rev/min], ``oil_degC`` [°C], ``t_fric``, ``t_aux``, ``t_load`` [N m]
        (positive resisting means), ``p_intake``, ``p_exhaust`` [Pa] (means),
        ``imep_target`` [Pa] and ``combustion_amplitude`` (of the model with combustion;
        None when motored).
    """
    grid = np.asarray(grid_deg, float)
    ch = channels if channels is not None else bench_cycle_channels(bench, grid)
    oil = float(np.mean(bench.oil_temp_degC))
    t_fric = float(friction_torque(rpm, oil, spec))
    t_aux = float(auxiliary_torque(rpm, oil, spec))
    t_load = float(np.mean(bench.brake_torque))
    p_int, p_exh = float(np.mean(ch.intake)), float(np.mean(ch.exhaust))
    target = torque_balance_imep(t_load, spec, t_fric=t_fric, t_aux=t_aux)
    p, amp = model_pressures(grid, spec, p_int, p_exh, imep_target=target if combustion else None, model=model)
    point = {"rpm": float(rpm), "oil_degC": oil, "t_fric": t_fric, "t_aux": t_aux, "t_load": t_load,
             "p_intake": p_int, "p_exhaust": p_exh, "imep_target": target,
             "combustion_amplitude": amp if combustion else None}
    return p, point


def require_reference_transducer(bench, reference_cylinder, measured) -> None:
    """``others="measured"`` needs the reference cylinder's transducer: a clear error if absent.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (its path names the file in the error).
    reference_cylinder : int or None
        The reference cylinder (1-based).
    measured : collection of int
        The cylinders with a transducer.

    Returns
    -------
    None
        Raises :class:`~vsensor.errors.DataError` naming the file and the channel.
    """
    if reference_cylinder not in measured:
        raise DataError(bench.path or "<bench>", f"pressure[{reference_cylinder}]",
                        f"others='measured' needs cylinder {reference_cylinder}'s transducer; the file "
                        f"has cylinders {sorted(measured)} (choose one with --reference-cylinder, "
                        "or others='model' without a transducer)")


def other_pressures(bench, spec: EngineSpec, grid_deg, others, *, rpm: float, reference_cylinder: int | None = None,
                    channels=None, model: PressureModel = PressureModel()):
    """Every cylinder's pressure under the assumption ``others``, cycle-averaged on the
    0–720° grid: what the separation (Eq. 5.3) subtracts as T_gas,−k.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording, its missing channels completed.
    spec : EngineSpec
        The nominal engine.
    grid_deg : ndarray, shape (N,)
        The 0–720° crank-angle grid [deg].
    others : {"measured", "model", "motored"} or ndarray
        The assumption (module docstring); an array (n_cyl, N) [Pa] on ``grid_deg`` is
        returned as it is (``"explicit"``).
    rpm : float
        Mean engine speed [rev/min] (friction and auxiliaries of the model pressures).
    reference_cylinder : int, optional
        ``"measured"``: the cylinder whose pegged, cycle-averaged trace stands in for the
        others; default 6 if measured, else the lowest measured one.
    channels : vsensor.signals.channels.CycleChannels, optional
        Precomputed cycle-averaged channels on ``grid_deg``.
    model : vsensor.models.pressure.PressureModel
        The transducer-free model's assumed parameters.

    Returns
    -------
    p_all : ndarray, shape (n_cyl, N)
        Every cylinder's pressure [Pa] (the separated cylinder's row is not used).
    kind : str
        ``"measured"``, ``"model"``, ``"motored"`` or ``"explicit"``.
    point : dict
        :func:`transducer_free_pressures`'s working point, plus ``p_model`` (n_cyl, N) [Pa]
        the model pressures with combustion (each cylinder's own prior) and
        ``reference_cylinder`` (the one used with ``"measured"``, else None).
    """
    grid = np.asarray(grid_deg, float)
    ch = channels if channels is not None else bench_cycle_channels(bench, grid)
    if reference_cylinder is None:
        reference_cylinder = default_reference_cylinder(bench)
    p_mod, point = transducer_free_pressures(bench, spec, grid, rpm, channels=ch, model=model)
    kind = others_name(others)
    if kind == "measured":
        require_reference_transducer(bench, reference_cylinder, ch.pressure)
        p_all = shifted_pressures(ch.pressure[reference_cylinder], grid, spec, reference_cylinder)
    elif kind == "model":
        p_all = p_mod
    elif kind == "motored":
        p_all, _ = transducer_free_pressures(bench, spec, grid, rpm, channels=ch, combustion=False, model=model)
    elif kind == "explicit":
        p_all = np.asarray(others, dtype=float)
    else:
        raise _unknown_others(others)
    point.update(p_model=p_mod, reference_cylinder=reference_cylinder if kind == "measured" else None)
    return p_all, kind, point


def other_pressures_at(bench, theta_deg, spec: EngineSpec | None = None, others="measured",
                       reference_cylinder: int | None = None) -> np.ndarray:
    """Every cylinder's pressure under the assumption ``others`` at the unwrapped crank
    angles ``theta_deg``, cycle by cycle: what the torque models T_rbm (Eq. 4.16) and T_dcm
    (Eq. 4.17) are driven by.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    theta_deg : array_like, shape (N,)
        Unwrapped engine crank angles [deg] (the CAD chain's grid).
    spec : EngineSpec, optional
        The nominal engine; default the bench file's.
    others : {"measured", "model", "motored"} or ndarray
        ``"measured"``: cylinder i at engine angle θ gets the pegged reference-cylinder
        pressure at the same own angle, θ − θ_TDC,i + θ_TDC,ref taken (mod 720°) from the
        same cycle (:func:`vsensor.conventions.reference_angle_deg`). ``"model"`` /
        ``"motored"``: :func:`transducer_free_pressures` at the bench's set speed, the same
        every cycle. An array (n_cyl, N_bench) [Pa] on the bench's 0.1° grid is interpolated
        at θ (each cylinder its own pressure: an oracle, a bench records only its
        instrumented cylinders).
    reference_cylinder : int, optional
        ``"measured"``: default 6 if measured, else the lowest measured cylinder.

    Returns
    -------
    ndarray, shape (n_cyl, N)
        Every cylinder's pressure [Pa] at ``theta_deg``.
    """
    spec = spec or bench.spec
    th = np.asarray(theta_deg, dtype=float)
    a = np.asarray(bench.pressure_angle_deg, dtype=float)
    if reference_cylinder is None:
        reference_cylinder = default_reference_cylinder(bench)
    kind = others_name(others)
    if kind in ("model", "motored"):
        bench = complete_channels(bench, spec)
        grid = np.arange(0.0, 720.0, 0.5)
        p_mod, _ = transducer_free_pressures(bench, spec, grid, float(bench.rpm), combustion=kind == "model")
        return np.stack([np.interp(np.mod(th, 720.0), grid, row, period=720.0) for row in p_mod])
    if kind == "measured":
        if reference_cylinder is None:
            raise DataError(bench.path or "bench", "pressure", "no cylinder pressure recorded: the "
                            "torque models need others='model' (transducer-free)")
        p_ref = pegged_pressure(bench, reference_cylinder, spec)
        k = np.clip(np.floor(th / 720.0), math.floor(a[0] / 720.0), math.floor(a[-1] / 720.0))
        tdc_ref = spec.tdc_deg[reference_cylinder - 1]
        out = np.empty((spec.n_cyl, th.size))
        for i, tdc in enumerate(spec.tdc_deg):
            ang = k * CYCLE_DEG + reference_angle_deg(th, tdc, tdc_ref)
            out[i] = np.interp(ang, a, p_ref)
        return out
    if kind == "explicit":
        p = np.asarray(others, dtype=float)
        if p.shape != (spec.n_cyl, a.size):
            raise VsensorError(f"pressures must have shape ({spec.n_cyl}, {a.size}), got {p.shape}")
        return np.stack([np.interp(th, a, row) for row in p])
    raise _unknown_others(others)


# ----------------------------------------------------------------------------- result
@dataclass
class SeparatedTorque:
    """Result of the cylinder separation, Eq. (5.3), on the 0–720° grid.

    Attributes (torques [N m], pressures [Pa], angles [deg]):
    ``theta_deg`` the engine crank-angle grid; ``cylinder`` the separated cylinder;
    ``t_gas`` the estimate T̂_gas,k; ``t_cad`` = J(θ)θ̈_CAD (Eq. 4.15); ``t_gas_others``
    T_gas,−k; ``mass`` f(θ)θ̇²; ``t_fric``, ``t_aux``, ``t_load`` (means, resisting);
    ``t_rbm_without`` T_rbm with cylinder k switched off (fig-5-3's model curve);
    ``others`` the variant and ``assumption`` what it assumes; ``p_others`` the pressures
    used (n_cyl, N; row k unused); ``p_model`` the transducer-free model pressure of
    cylinder k itself (a prior for the Kalman filter, equal to the manifold pressures
    during gas exchange); ``valid`` True on the cylinder's compression and expansion
    strokes (own angle −180…180°), where its gas torque carries pressure information;
    ``omega_mean`` [rad/s]; ``per_cycle`` optional (n_cycles, N) separated torques.

    Parameters
    ----------
    theta_deg : ndarray, shape (N,)
        Engine crank-angle grid [deg].
    cylinder : int
        The separated cylinder (1-based).
    t_gas, t_cad, t_gas_others, mass : ndarray, shape (N,)
        T̂_gas,k, J(θ)θ̈_CAD, T_gas,−k and f(θ)θ̇² [N m].
    t_fric, t_aux, t_load : float
        Mean friction, auxiliary and load torques [N m] (positive, resisting).
    t_rbm_without : ndarray, shape (N,)
        T_rbm with cylinder k switched off [N m].
    others : str
        The variant (``"measured"``, ``"model"``, ``"motored"``, ``"explicit"``).
    assumption : str
        What the variant assumes (:data:`ASSUMPTIONS`).
    p_others : ndarray, shape (n_cyl, N)
        The pressures used [Pa].
    p_model : ndarray, shape (N,)
        The transducer-free model pressure of cylinder k [Pa].
    valid : ndarray of bool, shape (N,)
        The cylinder's compression and expansion strokes.
    omega_mean : float
        Mean crank speed [rad/s].
    per_cycle : ndarray, shape (n_cycles, N), optional
        Per-cycle separated torques [N m].
    info : dict
        Details: ``tdc_deg`` [deg], ``spec``, ``torque_bias`` [N m], working point.
    """

    theta_deg: np.ndarray
    cylinder: int
    t_gas: np.ndarray
    t_cad: np.ndarray
    t_gas_others: np.ndarray
    mass: np.ndarray
    t_fric: float
    t_aux: float
    t_load: float
    t_rbm_without: np.ndarray
    others: str
    assumption: str
    p_others: np.ndarray
    p_model: np.ndarray
    valid: np.ndarray
    omega_mean: float
    per_cycle: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def theta_i(self) -> np.ndarray:
        """The separated cylinder's own angle on the grid [rad].

        Returns
        -------
        ndarray, shape (N,)
            Own angle [rad], 0 at its firing TDC.
        """
        return np.deg2rad(self.theta_deg) - math.radians(self.tdc_deg)

    @property
    def tdc_deg(self) -> float:
        """The separated cylinder's firing TDC [deg].

        Returns
        -------
        float
            Engine crank angle [deg] of the firing TDC.
        """
        return float(self.info["tdc_deg"])


def separate_cylinder_arrays(theta_deg, omega, alpha, spec: EngineSpec, cylinder: int, p_all, *,
                             t_fric: float, t_aux: float, t_load: float, others: str = "explicit",
                             p_model=None, debias: bool = False) -> SeparatedTorque:
    """Eq. (5.3) on arrays: the separated gas torque of ``cylinder`` (1-based).

    ``theta_deg`` (N,) engine crank angle [deg]; ``omega`` [rad/s] and ``alpha`` [rad/s²]
    the crank speed and acceleration from the CAD sensor, shape (N,) or (n_cycles, N)
    (the first row set is averaged into the result, per-cycle values kept);
    ``p_all`` (n_cyl, N) pressures [Pa] of all cylinders (row ``cylinder-1`` ignored);
    ``t_fric``, ``t_aux``, ``t_load`` [N m] positive resisting means; ``p_model`` [Pa] (N,)
    the transducer-free model pressure of the cylinder itself (manifold pressures during
    its gas exchange). ``debias`` (beyond the thesis): remove a constant torque bias,
    estimated as the mean of T̂_gas,k − A_p s'(p_model − p0) over the cylinder's exhaust and
    intake strokes (own angle 200–340° either side of TDC), where its pressure is known to
    be the manifold pressure. Any error of the *mean* friction, auxiliary or load torque
    enters Eq. (5.3) 1:1 as such a constant and would otherwise land in the cylinder's IMEP.

    Parameters
    ----------
    theta_deg : array_like, shape (N,)
        Engine crank angle [deg].
    omega : array_like, shape (N,) or (n_cycles, N)
        Crank speed [rad/s] from the CAD sensor.
    alpha : array_like, shape (N,) or (n_cycles, N)
        Crank acceleration [rad/s²].
    spec : EngineSpec
        The nominal engine.
    cylinder : int
        The cylinder to separate (1-based).
    p_all : array_like, shape (n_cyl, N)
        Pressures of all cylinders [Pa] (row ``cylinder-1`` ignored).
    t_fric, t_aux, t_load : float
        Mean friction, auxiliary and load torques [N m], positive resisting.
    others : str
        Name of the pressure assumption behind ``p_all`` (for the record).
    p_model : array_like, shape (N,), optional
        Transducer-free model pressure of the cylinder itself [Pa]; default the crankcase
        pressure.
    debias : bool
        Remove the constant torque bias found on the gas exchange (beyond the thesis).

    Returns
    -------
    SeparatedTorque
        The separated gas torque [N m] and its parts.
    """
    if not (1 <= int(cylinder) <= spec.n_cyl):
        raise VsensorError(f"cylinder {cylinder!r} is not in 1..{spec.n_cyl}")
    k = int(cylinder) - 1
    th_deg = np.asarray(theta_deg, dtype=float)
    th = np.deg2rad(th_deg)
    om = np.asarray(omega, dtype=float)
    al = np.asarray(alpha, dtype=float)
    p_all = np.asarray(p_all, dtype=float)
    if p_all.shape != (spec.n_cyl, th.size):
        raise VsensorError(f"pressures of the other cylinders must have shape {(spec.n_cyl, th.size)}, "
                           f"got {p_all.shape}")
    for name, arr in (("omega", om), ("alpha", al), ("pressures", p_all)):
        if not np.all(np.isfinite(arr)):
            raise VsensorError(f"separation input '{name}' contains inf or NaN")
    theta_i = th[None, :] - spec.tdc_rad[:, None]
    t_i = gas_torque_cylinder(p_all, theta_i, spec)  # Eq. (2.1) per cylinder
    t_others = t_i.sum(axis=0) - t_i[k]  # T_gas,-k
    j = inertia(th, spec)  # Eq. (2.18)
    f = inertia_derivative_factor(th, spec)  # Eq. (2.19)
    t_cad_all = j * al  # Eq. (4.15)
    mass_all = f * om**2
    est_all = t_cad_all - t_others + mass_all + t_fric + t_aux + t_load  # Eq. (5.3)
    phi = own_angle_deg(th_deg, spec.tdc_deg[k])
    p_own = np.full(th.size, spec.crankcase_pressure) if p_model is None else np.asarray(p_model, float)
    bias = 0.0
    if debias:
        w = (np.abs(phi) > GAS_EXCHANGE_DEG[0]) & (np.abs(phi) < GAS_EXCHANGE_DEG[1])
        expected = gas_torque_cylinder(p_own, theta_i[k], spec)
        est_mean = est_all.mean(axis=0) if est_all.ndim == 2 else est_all
        bias = float(np.mean(est_mean[w] - expected[w]))
        est_all = est_all - bias
    per_cycle = est_all if est_all.ndim == 2 else None

    def mean(a):
        return a.mean(axis=0) if a.ndim == 2 else a

    mass = mean(mass_all)
    t_rbm_without = t_others - mass - t_fric - t_load - t_aux  # Eq. (4.16) with cylinder k off
    kind = others if others in ASSUMPTIONS else "explicit"
    return SeparatedTorque(
        theta_deg=th_deg, cylinder=k + 1, t_gas=mean(est_all), t_cad=mean(t_cad_all),
        t_gas_others=t_others, mass=mass, t_fric=float(t_fric), t_aux=float(t_aux), t_load=float(t_load),
        t_rbm_without=t_rbm_without, others=kind, assumption=ASSUMPTIONS[kind], p_others=p_all,
        p_model=p_own,
        valid=(phi >= HIGH_PRESSURE_DEG[0]) & (phi < HIGH_PRESSURE_DEG[1]), omega_mean=float(np.mean(om)), per_cycle=per_cycle,
        info={"tdc_deg": float(spec.tdc_deg[k]), "spec": spec, "torque_bias": bias, "debias": bool(debias)},
    )


# ----------------------------------------------------------------------------- adapters
def cad_cycle_arrays(cad, step_deg: float = 0.5):
    """A CAD torque's per-cycle speed and acceleration on the fixed 0–720° grid (first and
    last cycles dropped, :meth:`vsensor.signals.cad.CadTorque.per_cycle`).

    Parameters
    ----------
    cad : vsensor.signals.cad.CadTorque
        The crank-angle signal chain's result.
    step_deg : float
        Grid step [deg].

    Returns
    -------
    grid_deg : ndarray, shape (N,)
        The grid [deg].
    omega : ndarray, shape (n_cycles, N)
        Crank speed [rad/s].
    alpha : ndarray, shape (n_cycles, N)
        Crank acceleration [rad/s²].
    """
    if not hasattr(cad, "per_cycle"):
        raise VsensorError("separation needs a vsensor.signals.cad.CadTorque (with per_cycle)")
    grid, _, om = cad.per_cycle(cad.omega, step_deg=step_deg)
    _, _, al = cad.per_cycle(cad.alpha, step_deg=step_deg)
    return np.asarray(grid, float), np.atleast_2d(om), np.atleast_2d(al)


def separate_cylinder(cad, bench, spec: EngineSpec, cylinder: int, others="measured",
                      reference_cylinder: int | None = None, model: PressureModel = PressureModel(),
                      channels: dict | None = None, debias: bool = False) -> SeparatedTorque:
    """Cylinder separation, Eq. (5.3), of ``cylinder`` from a CAD torque and a bench file.

    ``cad`` is :func:`vsensor.signals.cad.crank_torque`'s result, ``bench`` the
    :class:`~vsensor.io.bench.BenchData` (manifold pressures, brake torque, oil temperature and,
    for ``others="measured"``, the reference cylinder's transducer), ``spec`` the nominal
    engine. ``others``: ``"measured"`` | ``"model"`` | ``"motored"`` | array (n_cyl, N) [Pa]
    on the CAD grid (see the module docstring for what each assumes).
    ``channels`` may pass a precomputed :func:`vsensor.signals.channels.bench_cycle_channels` result; ``debias``
    removes a constant torque bias found on the gas exchange (see
    :func:`separate_cylinder_arrays`; beyond the thesis, off by default).
    ``reference_cylinder`` defaults to 6 if measured, else the lowest measured cylinder
    (:func:`vsensor.signals.channels.default_reference_cylinder`). Channels the bench
    lacks are replaced by :func:`vsensor.signals.channels.complete_channels`; the result's
    ``info["assumptions"]`` says which assumption replaced what.

    Parameters
    ----------
    cad : vsensor.signals.cad.CadTorque
        T_CAD of the recording (Eq. 4.15).
    bench : vsensor.io.bench.BenchData
        The recording.
    spec : EngineSpec
        The nominal engine.
    cylinder : int
        The cylinder to separate (1-based).
    others : {"measured", "model", "motored"} or ndarray
        The other cylinders' pressure assumption (:func:`other_pressures`); an array
        (n_cyl, N) [Pa] on the CAD grid gives them explicitly.
    reference_cylinder : int, optional
        ``others="measured"``: the cylinder whose trace stands in for the others.
    model : vsensor.models.pressure.PressureModel
        The transducer-free model's assumed parameters.
    channels : vsensor.signals.channels.CycleChannels, optional
        Precomputed cycle-averaged channels on the CAD grid.
    debias : bool
        Remove a constant torque bias found on the gas exchange.

    Returns
    -------
    SeparatedTorque
        The separated gas torque [N m] with the working point in ``info`` (``rpm``
        [rev/min], ``oil_degC`` [°C], ``p_intake``/``p_exhaust`` [Pa], ``imep_target`` [Pa]).
    """
    bench = complete_channels(bench, spec)
    grid, om, al = cad_cycle_arrays(cad)
    ch = channels if channels is not None else bench_cycle_channels(bench, grid)
    rpm = float(rad_s_to_rpm(np.mean(om)))
    p_all, kind, wp = other_pressures(bench, spec, grid, others, rpm=rpm, reference_cylinder=reference_cylinder,
                                      channels=ch, model=model)
    sep = separate_cylinder_arrays(grid, om, al, spec, cylinder, p_all, t_fric=wp["t_fric"], t_aux=wp["t_aux"],
                                   t_load=wp["t_load"], others=kind, p_model=wp["p_model"][int(cylinder) - 1],
                                   debias=debias)
    sep.info.update({"rpm": rpm, "oil_degC": wp["oil_degC"], "p_intake": wp["p_intake"], "p_exhaust": wp["p_exhaust"],
                     "imep_target": wp["imep_target"], "combustion_amplitude": wp["combustion_amplitude"],
                     "reference_cylinder": wp["reference_cylinder"],
                     "assumptions": dict(bench.meta.get("assumed_channels") or {})})
    return sep


# ----------------------------------------------------------------------------- dynamic separation
@functools.lru_cache(maxsize=16)
def _throw_to_flywheel_acceleration(spec: EngineSpec, f_hz: tuple, with_load: bool = False) -> tuple[np.ndarray, float]:
    """Nominal 9-DOF responses throw torque → flywheel acceleration at ``f_hz`` [Hz],
    (n_cyl, len(f)) [rad/s² / N m], and J_total [kg m²]. Cached: every cylinder of a working
    point is separated at the same harmonics, and solving the model per frequency is the
    dynamic separation's main cost."""

    model = TorsionalModel(spec, with_load=with_load)
    g = model.frequency_response(np.asarray(f_hz), input_rows=2 + spec.throw_index,
                                 output="acceleration")[model.flywheel_index]
    g.setflags(write=False)
    return g, float(model.J_total)


def separate_cylinder_dynamic(sep: SeparatedTorque, spec: EngineSpec, cutoff_order: float = 15.0,
                              filter_order: int = 5, min_gain: float = 0.3,
                              regularisation: float = 1e-2, with_load: bool = False) -> SeparatedTorque:
    """Beyond the thesis: the separation of Fig. 2.9 with the 9-DOF crankshaft's transfer
    functions H_i instead of H_i = 1, inverted harmonic by harmonic (``with_load=True``:
    the chain extended by ``spec.load``, see :class:`vsensor.models.crankshaft.TorsionalModel`).

    The thesis found the inverse H_k⁻¹ of its dynamic model unstable as a (causal) filter
    and fell back to the rigid body (§5.3). At a stationary working point the cycle-averaged
    signals are periodic in 720°, and the LTI model of Eq. (2.29) maps each harmonic of the
    node torques to the same harmonic of the flywheel acceleration. The separation can
    therefore be done per harmonic m (frequency f_m = m ω̄/4π), where "inverting" H_k is a
    complex division that needs no stability:

        T_gas,k(m) = [θ̈_CAD(m)/B(m) − Σ_{i≠k} G_i(m) T_i(m) − G_k(m) T_p,k(m)] / G_k(m)

    with G_i the throw-i-torque → flywheel-acceleration response of the nominal model
    (:meth:`vsensor.models.crankshaft.TorsionalModel.frequency_response`), T_i = T_gas,i + T_p,i
    the other cylinders' modelled gas torque (from ``sep.p_others``, Eq. 2.1) plus every
    throw's mass-torque input T_p,i (Eq. 2.21, constant speed ω̄), and B(m) the CAD chain's
    zero-phase low-pass (5th-order Butterworth, ``cutoff_order`` engine orders, abs(H)²) which
    the measured θ̈_CAD = T_CAD/J(θ) carries. The division is Tikhonov-regularised,
    G*·R / (abs(G)² + ε abs(G_rigid)²) with ε = ``regularisation``, because a throw's path to the
    flywheel has anti-resonances (the damper ring's local mode). Harmonics where B < ``min_gain``
    (above the filter, where the sensor chain has removed the signal) and the mean (m = 0)
    are taken from the rigid separation ``sep`` unchanged, so both estimates agree on
    everything the dynamic model cannot add.

    ``sep`` is the rigid result of :func:`separate_cylinder` (its ``t_cad``, ``p_others``,
    ``omega_mean`` are reused); ``spec`` the nominal engine. Returns a copy of ``sep`` with
    ``t_gas`` replaced and ``info["crankshaft"] = "dynamic"``. Units: N m, rad/s, Hz.

    Parameters
    ----------
    sep : SeparatedTorque
        The rigid separation of the cylinder.
    spec : EngineSpec
        The nominal engine.
    cutoff_order : float
        The CAD chain's low-pass cut-off [engine orders].
    filter_order : int
        The Butterworth filter's order.
    min_gain : float
        Harmonics where the chain's gain abs(H)² is below this keep the rigid result [-].
    regularisation : float
        Tikhonov weight ε [-] relative to the rigid-body response.
    with_load : bool
        Extend the chain by ``spec.load``.

    Returns
    -------
    SeparatedTorque
        A copy of ``sep`` with the dynamic ``t_gas`` [N m].
    """



    th_deg = np.asarray(sep.theta_deg, float)
    n = th_deg.size
    step = float(np.median(np.diff(th_deg)))
    if not np.allclose(np.diff(th_deg), step) or abs(step * n - 720.0) > 1e-6 * 720.0:
        raise VsensorError("dynamic separation needs a uniform grid covering exactly one 720° cycle")
    k = sep.cylinder - 1
    w_mean = float(sep.omega_mean)
    rpm = float(rad_s_to_rpm(w_mean))
    th = np.deg2rad(th_deg)
    alpha = sep.t_cad / inertia(th, spec)  # θ̈_CAD from Eq. (4.15)
    theta_i = th[None, :] - spec.tdc_rad[:, None]
    t_p = mass_torque_cylinder_input(th, w_mean, spec)  # Eq. (2.21), (n_cyl, N)
    t_gas = gas_torque_cylinder(sep.p_others, theta_i, spec)  # Eq. (2.1), row k unused
    u = t_p + t_gas
    u[k] = t_p[k]
    m = np.arange(n // 2 + 1)
    f_m = m * w_mean / (4.0 * math.pi)  # Hz: harmonic m of the 720° cycle
    fs = 720.0 * rpm / 60.0  # the CAD chain's resampling rate, t_s = t_360/720 (§4.3.1)
    sos, _ = butterworth_orders(fs, rpm, cutoff_order, filter_order)
    gain = np.zeros(m.size)
    inside = f_m < 0.5 * fs
    gain[inside] = np.abs(sosfreqz(sos, worN=f_m[inside], fs=fs)[1]) ** 2  # filtfilt: |H|²
    band = (m > 0) & (gain >= min_gain)
    g, j_total = _throw_to_flywheel_acceleration(spec, tuple(f_m[band]), bool(with_load))  # (n_cyl, M)
    a_hat = np.fft.rfft(alpha)
    u_hat = np.fft.rfft(u, axis=1)[:, band]
    rhs = a_hat[band] / gain[band] - np.sum(g * u_hat, axis=0)
    g_k = g[k]
    g_rigid = 1.0 / j_total
    t_hat = np.fft.rfft(sep.t_gas)
    t_hat[band] = np.conj(g_k) * rhs / (np.abs(g_k) ** 2 + regularisation * g_rigid**2)
    t_new = np.fft.irfft(t_hat, n=n)
    info = dict(sep.info)
    info.update(crankshaft="dynamic", band_orders=float(f_m[band].max() * 60.0 / rpm) if band.any() else 0.0,
                regularisation=regularisation)
    return dataclasses.replace(sep, t_gas=t_new, per_cycle=None, info=info)
