"""Engine simulations of thesis §4.4: the rigid-body model T_rbm (Eq. 4.16 / 5.1) and the
dynamic-crankshaft model T_dcm (Eq. 4.17), evaluated on the CAD chain's own time and
crank-angle grid so that they can be compared sample by sample with T_CAD (Eq. 4.15).

Inputs are the bench channels only (:class:`vsensor.io.bench.BenchData`): the measured
cylinder pressure(s), the intake manifold pressure (for pegging), the dynamometer's brake
torque (T_load, §2.2.3), the oil temperature (friction and oil-pump models) and the CAD
signal (speed θ̇ in the mass torque, crank angle for the phasing). The nominal
:class:`~vsensor.spec.EngineSpec` supplies geometry, masses and the torsional model.

Cylinder pressures, ``others`` (the same vocabulary, the same default rule and the same
implementation as the cylinder separation: :mod:`vsensor.estimators.separation`,
:func:`~vsensor.estimators.separation.other_pressures_at`):

* ``"measured"`` (the thesis's choice, §5.1.1): the measured pressure of the reference
  cylinder (6 by default, ``reference_cylinder``), pegged, applied to every cylinder
  shifted by its TDC angle (firing order), so the total gas torque is 120°-periodic. Pegging (assumed procedure): in every cycle the trace is
  shifted so that its mean over −200…−160° of its own angle (around intake BDC, inlet
  valve open) equals the measured intake manifold pressure there
  (:func:`vsensor.analysis.peg`).
* ``"model"``: transducer-free model pressures of every cylinder (a bench with no
  transducer); ``"motored"``: the same without combustion.
* an array (n_cyl, N) [Pa] on the bench's 0.1° grid (``"explicit"``): each cylinder its
  own pressure. The bench records only cylinders 1 and 6, so this is an
  **oracle** variant for the book (pass the test cell's true pressures there), impossible
  on a real bench; this module never opens a truth file itself.

Friction (Eq. 4.2–4.5), auxiliaries (Eq. 4.6–4.13, mean-value models) and load are
constant over a cycle: evaluated at the record's mean speed and at each cycle's oil
temperature and brake torque.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsensor.analysis import oscillation_frequency, window_errors
from vsensor.conventions import per_cycle, rpm_to_rad_s
from vsensor.estimators.separation import default_others, other_pressures_at, others_name
from vsensor.models.crankshaft import TorsionalModel, assemble_inputs
from vsensor.models.torques import (
    auxiliary_torque,
    auxiliary_torques,
    belt_side_torque,
    friction_mep,
    friction_torque,
    gas_torque,
    inertia,
    inertia_derivative_factor,
    mass_torque_cylinder_input,
    rigid_body_torque,
    torque_from_mep,
    transmission_side_torque,
)
from vsensor.signals.cad import (
    CadTorque,
    central_difference,
    crank_torque,
    lowpass_orders,
)
from vsensor.signals.channels import (
    complete_channels,
    cycle_channels,
    default_reference_cylinder,
)
from vsensor.spec import EngineSpec

__all__ = [
    "ModelTorque",
    "cylinder_pressures",
    "rigid_body_model",
    "dynamic_model_inputs",
    "dynamic_model",
    "loss_torques",
]


@dataclass
class ModelTorque:
    """A simulated torque on the CAD chain's grid.

    ``name`` (``"rigid"`` for T_rbm or ``"dynamic"`` for T_dcm), ``t`` [s], ``theta`` [rad] (the CAD grid), ``torque``
    [N m], ``rpm``, ``parts`` (named components [N m], e.g. ``gas``, ``mass``, ``friction``,
    ``aux``, ``load`` for the rigid model; ``omega_flywheel``, ``alpha`` for the dynamic
    one), ``others`` (``"measured"``, ``"model"``, ``"motored"`` or ``"explicit"``).

    Parameters
    ----------
    name : str
        ``"rigid"`` or ``"dynamic"``.
    t : ndarray
        Time [s].
    theta : ndarray
        Crank angle [rad].
    torque : ndarray
        The simulated torque [N m].
    rpm : float
        Mean engine speed [rev/min].
    others : str
        The pressure assumption used.
    parts : dict
        Named components [N m] (speeds [rad/s], accelerations [rad/s²]).
    """

    name: str
    t: np.ndarray
    theta: np.ndarray
    torque: np.ndarray
    rpm: float
    others: str
    parts: dict = field(default_factory=dict, repr=False)

    def per_cycle(self, values=None, step_deg: float = 0.5, skip_start: int = 1, skip_end: int = 1):
        """``values`` (default: the torque [N m]) per complete cycle, see
        :func:`vsensor.conventions.per_cycle`.

        Parameters
        ----------
        values : ndarray, optional
            Values on the time grid (default the torque).
        step_deg : float
            Grid step [deg].
        skip_start, skip_end : int
            Cycles dropped at either end.

        Returns
        -------
        tuple
            ``(grid_deg, cycles, values (n_cycles, G))``.
        """
        return per_cycle(self.theta, self.torque if values is None else values, step_deg,
                         skip_start, skip_end)


def cylinder_pressures(bench, theta_deg, spec: EngineSpec | None = None,
                       others="measured", reference_cylinder: int | None = None) -> np.ndarray:
    """Pressure of every cylinder at the crank angles ``theta_deg`` (unwrapped), the input
    of T_rbm and T_dcm: :func:`vsensor.estimators.separation.other_pressures_at` (the one
    implementation of every ``others`` assumption).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    theta_deg : array_like, shape (N,)
        Unwrapped engine crank angles [deg].
    spec : EngineSpec, optional
        The nominal engine; default the bench file's.
    others : {"measured", "model", "motored"} or ndarray
        ``"measured"``: the pegged reference-cylinder pressure at the same own angle, from
        the same cycle; ``"model"`` / ``"motored"``: the transducer-free model pressures
        (with / without combustion), the same every cycle; an array (n_cyl, N_bench) [Pa] on
        the bench's 0.1° grid: each cylinder its own pressure (the oracle variant, see the
        module docstring).
    reference_cylinder : int, optional
        ``"measured"``: default 6 if measured, else the lowest measured one.

    Returns
    -------
    ndarray, shape (n_cyl, N)
        Every cylinder's pressure [Pa] at ``theta_deg``.
    """
    return other_pressures_at(bench, theta_deg, spec, others, reference_cylinder)


# ----------------------------------------------------------------------------- Eq. (4.16)
def rigid_body_model(bench, spec: EngineSpec | None = None, cad: CadTorque | None = None,
                     others="measured",
                     reference_cylinder: int | None = None, wheel: str | None = None,
                     cutoff_order: float = 15.0) -> ModelTorque:
    """T_rbm = T_gas − f(θ) θ̇² − T_fric − T_load − T_aux, Eq. (4.16) / (5.1), on the CAD grid.

    θ and θ̇ are the measured (CAD chain, filtered) crank angle and speed; T_gas from
    :func:`cylinder_pressures`; T_fric Eq. (4.2–4.5) and T_aux (sum of the mean-value
    auxiliary models) at the record's mean speed and the cycle's oil temperature; T_load the
    cycle's measured brake torque. ``cad`` defaults to :func:`vsensor.signals.cad.crank_torque` of the bench.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    spec : EngineSpec, optional
        The nominal engine (default the bench file's).
    cad : vsensor.signals.cad.CadTorque, optional
        A precomputed CAD chain result.
    others : {"measured", "model", "motored"} or ndarray
        The cylinder pressures (:func:`cylinder_pressures`).
    reference_cylinder : int, optional
        ``others="measured"``: the reference cylinder.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        The crank-angle sensor for the CAD chain.
    cutoff_order : float
        The CAD chain's low-pass cut-off [engine orders].

    Returns
    -------
    ModelTorque
        T_rbm [N m] on the CAD grid with its parts.
    """
    spec = spec or bench.spec
    cad = cad or crank_torque(bench, spec, wheel=wheel, cutoff_order=cutoff_order)
    th_deg = cad.theta_deg
    p = cylinder_pressures(bench, th_deg, spec, others, reference_cylinder)
    t_gas = gas_torque(p, cad.theta, spec)  # Eq. (2.17)
    t_load, oil = cycle_channels(bench, th_deg)
    t_fric = friction_torque(cad.rpm, oil, spec)  # Eq. (4.1)-(4.5)
    t_aux = auxiliary_torque(cad.rpm, oil, spec)  # Eq. (4.6)-(4.13)
    torque = rigid_body_torque(cad.theta, cad.omega, t_gas, spec, t_fric=t_fric, t_load=t_load, t_aux=t_aux)  # Eq. (4.16)
    parts = {"gas": t_gas, "mass": -inertia_derivative_factor(cad.theta, spec) * cad.omega**2,
             "friction": t_fric, "aux": t_aux, "load": t_load}
    return ModelTorque("rigid", cad.t, cad.theta, torque, cad.rpm, others_name(others), parts)


# ----------------------------------------------------------------------------- Eq. (4.17)
def dynamic_model_inputs(bench, cad: CadTorque, spec: EngineSpec,
                         others="measured",
                         reference_cylinder: int | None = None) -> np.ndarray:
    """The 9 node torques [N m] of the torsional model on the CAD grid, (n_throws + 3, N).

    Damper: 0. Front end: −T_aux,2 (belt side + fan, §4.2.4). Throws: T_i = T_gas,i +
    T_p,i (Eq. 2.21–2.22, mass-torque input at the mean speed ω̄). Flywheel: −(T_load +
    T_aux,9 + T_fric) (transmission-side auxiliaries and the whole friction at node 9,
    §4.1.1, §4.2.4). Inputs follow the *measured* crank angle, which makes them independent
    of the model's states (§2.4.1).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    cad : vsensor.signals.cad.CadTorque
        The CAD chain's result (grid, speed).
    spec : EngineSpec
        The nominal engine.
    others : {"measured", "model", "motored"} or ndarray
        The cylinder pressures (:func:`cylinder_pressures`).
    reference_cylinder : int, optional
        ``others="measured"``: the reference cylinder.

    Returns
    -------
    ndarray, shape (n_cyl + 3, N)
        Node torques [N m].
    """

    th_deg = cad.theta_deg
    p = cylinder_pressures(bench, th_deg, spec, others, reference_cylinder)
    omega_mean = float(rpm_to_rad_s(cad.rpm))
    throws = gas_torque(p, cad.theta, spec, per_cylinder=True)  # Eq. (2.1)
    throws = throws + mass_torque_cylinder_input(cad.theta, omega_mean, spec)  # Eq. (2.21)-(2.22)
    t_load, oil = cycle_channels(bench, th_deg)
    front = -belt_side_torque(cad.rpm, oil, spec)
    flywheel = -(t_load + transmission_side_torque(cad.rpm, oil, spec) + friction_torque(cad.rpm, oil, spec))
    return assemble_inputs(spec, throws, damper=0.0, front=front, flywheel=flywheel)


def dynamic_model(bench, spec: EngineSpec | None = None, cad: CadTorque | None = None,
                  others="measured",
                  reference_cylinder: int | None = None, wheel: str | None = None,
                  cutoff_order: float = 15.0, warmup_cycles: int = 1) -> ModelTorque:
    """T_dcm = J(θ) θ̈_dcm, Eq. (4.17): the 9-DOF torsional model (nominal spec) driven by
    :func:`dynamic_model_inputs`, its flywheel speed passed through the same zero-phase
    low-pass (cut-off in engine orders) and central difference as T_CAD, and J(θ) phased
    with the measured crank angle.

    The simulation runs on the CAD chain's uniform time grid (step t_360/720) starting with
    every node at the mean speed and no twist; ``warmup_cycles`` copies of the first cycle's
    inputs are simulated first so that the start transient (first mode ≈ 195 Hz, decay
    time ≈ 20 ms for the preset) has died out. Like T_CAD, the first and last cycle are
    dropped by the per-cycle views.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    spec : EngineSpec, optional
        The nominal engine (default the bench file's).
    cad : vsensor.signals.cad.CadTorque, optional
        A precomputed CAD chain result.
    others : {"measured", "model", "motored"} or ndarray
        The cylinder pressures (:func:`cylinder_pressures`).
    reference_cylinder : int, optional
        ``others="measured"``: the reference cylinder.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        The crank-angle sensor for the CAD chain.
    cutoff_order : float
        The low-pass cut-off [engine orders].
    warmup_cycles : int
        Cycles simulated before the record to let the start transient die out.

    Returns
    -------
    ModelTorque
        T_dcm [N m] on the CAD grid with the flywheel speed [rad/s] and acceleration
        [rad/s²] in ``parts``.
    """

    spec = spec or bench.spec
    cad = cad or crank_torque(bench, spec, wheel=wheel, cutoff_order=cutoff_order)
    u = dynamic_model_inputs(bench, cad, spec, others, reference_cylinder)
    n_cyc = 1440  # samples per cycle at t_s = t_360/720
    n_pre = min(n_cyc * warmup_cycles, u.shape[1])
    u_all = np.hstack([u[:, :n_pre], u]) if n_pre else u
    t_all = cad.t[0] + cad.ts * (np.arange(u_all.shape[1]) - n_pre)
    omega0 = float(rpm_to_rad_s(cad.rpm))
    sim = TorsionalModel(spec).simulate(t_all, u_all, omega0=omega0, theta0=float(cad.theta[0]))
    om_fw = sim.omega[-1, n_pre:]
    om_f = lowpass_orders(om_fw, cad.fs, cad.rpm, cad.cutoff_order)
    alpha = central_difference(om_f, cad.ts)
    torque = inertia(cad.theta, spec) * alpha  # Eq. (4.17)
    parts = {"omega_flywheel": om_fw, "omega_filtered": om_f, "alpha": alpha}
    return ModelTorque("dynamic", cad.t, cad.theta, torque, cad.rpm, others_name(others), parts)


# ----------------------------------------------------------------------------- §4.1-4.2
def loss_torques(rpm, oil_degC, spec: EngineSpec) -> dict:
    """Mean torque [N m] (positive, resisting) of every friction group (Eq. 4.2–4.5 through
    Eq. 4.1, keys ``friction_crank``, ``friction_piston``, ``friction_valve``,
    ``friction_oil``) and every auxiliary unit (Eq. 4.6–4.13 and the mean-value models,
    keys ``aux_<unit>``), plus ``friction_total``, ``aux_total``; ``rpm`` engine speed (array),
    ``oil_degC`` [°C]. All coefficients are the spec's assumed values (spec.SOURCES).

    Parameters
    ----------
    rpm : float or array_like
        Engine speed [rev/min].
    oil_degC : float
        Oil temperature [°C].
    spec : EngineSpec
        The engine.

    Returns
    -------
    dict
        Torque [N m] of every group, shaped like ``rpm``.
    """
    rpm = np.asarray(rpm, dtype=float)
    out = {f"friction_{k}": np.broadcast_to(torque_from_mep(v, spec), rpm.shape).copy()
           for k, v in friction_mep(rpm, oil_degC, spec).items()}
    out["friction_total"] = friction_torque(rpm, oil_degC, spec)
    for k, v in auxiliary_torques(rpm, oil_degC, spec).items():
        out[f"aux_{k}"] = np.broadcast_to(v, rpm.shape).copy()
    out["aux_total"] = auxiliary_torque(rpm, oil_degC, spec)
    return out


@dataclass
class TorqueComparison:
    """T_CAD against T_rbm and T_dcm at one working point (thesis §5.1–5.2).

    ``cad`` (:class:`vsensor.signals.cad.CadTorque`), ``rbm`` and ``dcm``
    (:class:`vsensor.pipeline.torque.ModelTorque`); ``grid_deg`` (G,), ``cycles`` (kept cycle
    indices), per-cycle traces ``t_cad``, ``t_rbm``, ``t_dcm`` (n_cycles, G) [N m];
    ``errors_rbm``, ``errors_dcm`` {cylinder: mean |error| [N m]}; ``freq_rbm``,
    ``freq_dcm`` [Hz] (oscillation frequency of the error, extrema method over the
    decreasing-torque parts of T_CAD), ``rpm``,
    ``load``, ``wheel``, ``cutoff_order``.

    Parameters
    ----------
    cad, rbm, dcm : object
        T_CAD and the two model torques (``dcm`` None without the dynamic model).
    grid_deg : ndarray
        Per-cycle grid [deg].
    cycles : ndarray
        Kept cycle indices.
    t_cad, t_rbm, t_dcm : ndarray, shape (n_cycles, G)
        Per-cycle torques [N m].
    errors_rbm, errors_dcm : dict
        {cylinder: mean abs error [N m]}.
    freq_rbm, freq_dcm : float
        Oscillation frequency of the errors [Hz].
    rpm : float
        Mean speed [rev/min].
    load : float
        Load fraction [-].
    wheel : str or vsensor.signals.wheel.Wheel
        The wheel used.
    cutoff_order : float
        Low-pass cut-off [engine orders].
    spec : EngineSpec, optional
        The engine.
    assumptions : dict
        The choices made (channels, wheel, phase, others, reference cylinder).
    """

    cad: object
    rbm: object
    dcm: object
    grid_deg: np.ndarray
    cycles: np.ndarray
    t_cad: np.ndarray
    t_rbm: np.ndarray
    t_dcm: np.ndarray
    errors_rbm: dict
    errors_dcm: dict
    freq_rbm: float
    freq_dcm: float
    rpm: float
    load: float
    wheel: str
    cutoff_order: float
    spec: object = None
    assumptions: dict = field(default_factory=dict)

    def error_signal(self, model: str = "rigid"):
        """T_CAD − T_model on the CAD chain's uniform time grid (step ``cad.ts``), restricted
        to the kept cycles.

        Parameters
        ----------
        model : {"rigid", "dynamic"}
            The model.

        Returns
        -------
        error : ndarray
            T_CAD − T_model [N m].
        theta : ndarray
            Crank angle [rad].
        """
        keep = _kept_samples(self.cad.theta, self.cycles)
        other = {"rigid": self.rbm, "dynamic": self.dcm}[model]
        return (self.cad.torque - other.torque)[keep], self.cad.theta[keep]

    def frequency(self, model: str = "rigid", **kw) -> float:
        """:func:`oscillation_frequency` of the error with other settings (``kw``) [Hz]; by
        default restricted to the decreasing-torque parts of T_CAD (``reference``).

        Parameters
        ----------
        model : {"rigid", "dynamic"}
            The model.
        **kw
            Passed to :func:`vsensor.evaluation.metrics.oscillation_frequency`.

        Returns
        -------
        float
            The error's oscillation frequency [Hz].
        """
        e, th = self.error_signal(model)
        kw.setdefault("reference", self.cad.torque[_kept_samples(self.cad.theta, self.cycles)])
        return oscillation_frequency(e, self.cad.ts, self.cad.rpm, theta=th, **kw)

    def to_dict(self) -> dict:
        """JSON-ready summary (what ``vsensor torque --json`` prints).

        Returns
        -------
        dict
            Speed [rev/min], load [-], errors [N m], frequencies [Hz], assumptions.
        """
        wheel = getattr(self.wheel, "name", self.wheel)
        if getattr(self.wheel, "tooth_offsets_deg", None) is not None:
            wheel += " (calibrated pitch)"
        return {"speed_rpm": round(self.rpm, 3), "load_frac": self.load, "wheel": wheel,
                "cutoff_order": self.cutoff_order, "n_cycles_used": int(len(self.cycles)),
                "mean_abs_error_rbm_nm": {str(k): round(v, 2) for k, v in self.errors_rbm.items()},
                "mean_abs_error_dcm_nm": {str(k): round(v, 2) for k, v in self.errors_dcm.items()},
                "oscillation_frequency_rbm_hz": round(self.freq_rbm, 2),
                "oscillation_frequency_dcm_hz": round(self.freq_dcm, 2),
                "assumptions": dict(self.assumptions)}


def compare_torques(bench, spec=None, wheel: str | None = None, cutoff_order: float = 15.0,
                    others=None,
                    with_dynamic: bool = True, reference_cylinder: int | None = None) -> TorqueComparison:
    """Run the CAD chain, the rigid-body and the dynamic model on one bench recording and
    compute the error tables' entries (uses the bench only, unless ``others`` is an array of
    every cylinder's pressure — the oracle variant). Edge cycles (first and last) are dropped. ``wheel``:
    ``"optical"``, ``"inductive"`` or a :class:`vsensor.signals.wheel.Wheel` (e.g. a calibrated
    inductive wheel; default the optical disk if recorded, else the inductive wheel).
    ``reference_cylinder``: the measured cylinder whose pressure stands in for the others
    (default 6 if measured, else the lowest measured one); ``others`` defaults to
    ``"measured"`` (that reference shifted) with a transducer and ``"model"`` without.
    Channels the bench lacks are replaced by
    :func:`vsensor.signals.channels.complete_channels`; ``assumptions`` records which
    assumption replaced what and the choices made.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    spec : EngineSpec, optional
        The nominal engine (default the bench file's).
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        The crank-angle sensor.
    cutoff_order : float
        The CAD chain's low-pass cut-off [engine orders].
    others : {"measured", "model", "motored"} or ndarray, optional
        The cylinder pressures; default
        :func:`vsensor.estimators.separation.default_others` (the same rule as
        ``vsensor estimate``).
    with_dynamic : bool
        Also run the dynamic model.
    reference_cylinder : int, optional
        ``others="measured"``: the reference cylinder.

    Returns
    -------
    TorqueComparison
        The traces [N m], per-cylinder errors [N m] and frequencies [Hz].
    """

    spec = spec or bench.spec
    bench = complete_channels(bench, spec)
    if reference_cylinder is None:
        reference_cylinder = default_reference_cylinder(bench)
    if others is None:
        others = default_others(bench)
    cad = crank_torque(bench, spec, wheel=wheel, cutoff_order=cutoff_order)
    rbm = rigid_body_model(bench, spec, cad=cad, others=others,
                           reference_cylinder=reference_cylinder)
    dcm = dynamic_model(bench, spec, cad=cad, others=others,
                        reference_cylinder=reference_cylinder) if with_dynamic else None
    grid, cycles, t_cad = cad.per_cycle()
    _, _, t_rbm = rbm.per_cycle()
    t_dcm = dcm.per_cycle()[2] if dcm is not None else np.full_like(t_cad, np.nan)
    keep = _kept_samples(cad.theta, cycles)
    th = cad.theta[keep]
    ref = cad.torque[keep]  # the decreasing parts of T_CAD after each peak (§5.1.1)
    f_r = oscillation_frequency((cad.torque - rbm.torque)[keep], cad.ts, cad.rpm, theta=th, reference=ref)
    f_d = oscillation_frequency((cad.torque - dcm.torque)[keep], cad.ts, cad.rpm, theta=th, reference=ref) \
        if dcm else float("nan")
    e_d = window_errors(grid, t_cad, t_dcm, spec) if dcm else {c: float("nan") for c in range(1, spec.n_cyl + 1)}
    assumptions = {"channels": dict(bench.meta.get("assumed_channels") or {}),
                   "wheel": cad.wheel, "phase_from": cad.phase_from or None,
                   "others": others_name(others),
                   "reference_cylinder": reference_cylinder if others_name(others) == "measured" else None}
    return TorqueComparison(cad, rbm, dcm, grid, cycles, t_cad, t_rbm, t_dcm,
                            window_errors(grid, t_cad, t_rbm, spec), e_d, f_r, f_d,
                            cad.rpm, bench.load, wheel if wheel is not None else cad.wheel, cutoff_order, spec,
                            assumptions)


def _kept_samples(theta, cycles):
    """Boolean mask of the time samples inside the kept cycles."""
    th = np.degrees(np.asarray(theta, float))
    return (th >= cycles[0] * 720.0) & (th < (cycles[-1] + 1) * 720.0)
