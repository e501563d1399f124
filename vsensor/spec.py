"""Engine specification: the one value object every model reads (thesis Table 3.1).

All quantities are SI (m, kg, kg m^2, N m/rad, N m s/rad, Pa, s) except where a field
name says otherwise (``..._deg`` in degrees, ``..._rpm`` in revolutions per minute,
MEP model coefficients in bar, as the thesis's MEP models are written, Eq. 4.1–4.13).

The thesis gives only the firing order, the TDC angles and the displacement of the
Scania DC13 (Table 3.1); every other number here is a physically plausible value for a
13-litre heavy-duty inline six, recorded in :data:`SOURCES` as ``"assumed"`` or with
its source. Users copy and change the specification with ``dataclasses.replace``
(or :meth:`EngineSpec.replace`); every construction is validated and a bad value raises
one :class:`SpecError` that names the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, fields

import numpy as np

from vsensor.errors import VsensorError

__all__ = [
    "SpecError",
    "FrictionCoefficients",
    "AuxiliaryParameters",
    "LoadSide",
    "EngineSpec",
    "DC13_LOAD",
    "dc13",
    "engine_with_load",
    "SOURCES",
    "LAYOUT_DEFAULTS",
    "IGNITION_KINDS",
]


class SpecError(VsensorError, ValueError):
    """A bad engine-specification value. ``field`` names the offending field."""

    def __init__(self, field_name: str, problem: str):
        self.field = field_name
        self.problem = problem
        super().__init__(f"EngineSpec.{field_name}: {problem}")


def _positive(name: str, value: float) -> None:
    if isinstance(value, (bool, np.bool_)):
        raise SpecError(name, f"must be a number, got the boolean {value!r}")
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
        raise SpecError(name, f"must be a finite number, got {value!r}")
    if value <= 0:
        raise SpecError(name, f"must be > 0, got {value!r}")


def _nonnegative(name: str, value: float) -> None:
    if isinstance(value, (bool, np.bool_)):
        raise SpecError(name, f"must be a number, got the boolean {value!r}")
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
        raise SpecError(name, f"must be a finite number, got {value!r}")
    if value < 0:
        raise SpecError(name, f"must be >= 0, got {value!r}")


@dataclass(frozen=True)
class FrictionCoefficients:
    """MEP friction model coefficients (thesis §4.1, Eq. 4.2–4.5), all assumed.

    ``MEP = k1 + k2*n + k3*n**2`` in **bar**, with engine speed ``n`` in RPM
    (Eq. 4.2–4.4); the oil-temperature compensation Eq. 4.5 uses the oil temperature
    in °C and is zero at ``oil_reference_degC``.
    """

    crank: tuple[float, float, float] = (0.25, 1.0e-4, 4.0e-8)  # Eq. 4.2, bar, assumed
    piston: tuple[float, float, float] = (0.30, 1.5e-4, 5.0e-8)  # Eq. 4.3, bar, assumed
    valve: tuple[float, float, float] = (0.10, 3.0e-5, 0.0)  # Eq. 4.4, bar, assumed
    oil: tuple[float, float, float] = (0.702, -0.0132, 6.0e-5)  # Eq. 4.5, bar vs degC, assumed
    oil_reference_degC: float = 90.0


@dataclass(frozen=True)
class AuxiliaryParameters:
    """Auxiliary-unit parameters (thesis §4.2, Eq. 4.6–4.13), all assumed.

    Torques in N m at the unit's own shaft unless the name says ``crank``; speeds in RPM;
    gear ratios are unit speed / crank speed.
    """

    # Drive-belt side (node 2 of the torsional model, §4.2.4)
    alternator_torque_crank: float = 6.0  # N m, disengaged but driven (I = 0), assumed
    alternator_voltage: float = 28.0  # V, Eq. 4.6
    alternator_current: float = 0.0  # A, disengaged in the test cell
    alternator_efficiency: float = 0.6  # -, Eq. 4.6
    gr_alternator: float = 3.2  # -, Eq. 4.7
    ac_torque_crank: float = 2.0  # N m, disengaged AC compressor, constant, assumed
    coolant: tuple[float, float, float] = (1.0, 1.5e-3, 1.2e-6)  # Eq. 4.8, N m vs pump RPM
    gr_coolant: float = 1.4  # -, Eq. 4.8–4.9
    fan: tuple[float, float, float] = (2.0, 0.0, 1.4e-5)  # Eq. 4.13, N m vs engine RPM
    # Transmission side (node 9 of the torsional model, §4.2.4)
    gr_oil_pump: float = 1.3  # -, Eq. 4.10
    oil_pump_volume: float = 0.060  # l/rev (V_pump in Eq. 4.10; its 600 is l/min*bar -> W)
    oil_pump_dp: tuple[float, float, float] = (1.5, 1.6e-3, -2.0e-7)  # bar vs pump RPM
    oil_pump_dp_per_degC: float = -0.01  # bar/degC about 90 degC (thinner oil, lower dp)
    oil_pump_vol_eff: float = 0.85  # -, eta_vol in Eq. 4.10
    air: tuple[float, float, float] = (0.02, 1.0e-5, 2.0e-9)  # Eq. 4.12, bar vs compressor RPM
    gr_air: float = 1.2  # -, Eq. 4.12
    fuel_pump_mean_torque: float = 8.0  # N m at the crank, mean value (fuel pump GR = 1)
    fuel_pump_amplitude: float = 10.0  # N m, pulsation amplitude (test cell only)
    fuel_pump_pulses_per_rev: int = 4  # two pistons, two strokes each per revolution
    fuel_pump_phase_deg: float = 17.0  # deg, unknown to estimators (test cell only)
    gr_fuel_pump: float = 1.0
    camshaft_mean_torque: float = 6.0  # N m at the crank, mean value
    camshaft_amplitude: float = 25.0  # N m at the crank, pulsation (test cell only)
    camshaft_pulses_per_cam_rev: int = 6  # six gas-exchange strokes per cam revolution
    gr_camshaft: float = 0.5
    air_compressor_amplitude: float = 4.0  # N m, two pulses per compressor rev (test cell)
    hydraulic_torque_crank: float = 3.0  # N m, only dragged in the test cell


@dataclass(frozen=True)
class LoadSide:
    """What the flywheel drives (beyond the thesis): a flexible coupling, an
    intermediate flange, a shaft and a dynamometer (or a driveline inertia) under a PI speed
    controller. Units: kg m^2, N m/rad, N m s/rad.

    Node order behind the flywheel: coupling flange (``coupling_inertia``), dynamometer
    (``dyno_inertia``). Elements: flywheel → flange (``coupling_stiffness``,
    ``coupling_damping``), flange → dyno (``shaft_stiffness``, ``shaft_damping``). The dyno
    has an absolute damper ``dyno_damping + kp`` and an "integral spring" ``ki`` to ground
    (the PI controller's dyno torque −kp (ω − ω_ref) − ki ∫(ω − ω_ref) dt, linear about the
    set speed). ``kp = ki = 0`` describes a free driveline inertia.
    """

    coupling_stiffness: float = 9.0e3  # N m/rad
    coupling_damping: float = 18.0  # N m s/rad
    coupling_inertia: float = 0.30  # kg m^2
    shaft_stiffness: float = 2.5e5  # N m/rad
    shaft_damping: float = 4.0  # N m s/rad
    dyno_inertia: float = 3.6  # kg m^2
    dyno_damping: float = 0.3  # N m s/rad
    kp: float = 250.0  # N m s/rad
    ki: float = 1500.0  # N m/rad

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            check = _positive if f.name in ("coupling_stiffness", "coupling_inertia", "shaft_stiffness",
                                            "dyno_inertia") else _nonnegative
            try:
                check(f.name, v)
            except SpecError as e:
                raise SpecError(f"load.{f.name}", e.problem) from None


#: The DC13 preset's load side: a data-sheet description of an engine test cell (a highly
#: flexible rubber coupling at its catalogue *static* stiffness, a cardan shaft and an
#: asynchronous dynamometer at its data-sheet rotor inertia, the cell's controller gains as
#: configured). All values **assumed**, and deliberately *not* the project's test cell's
#: true values (its coupling is dynamically stiffer, its dyno heavier, its gains higher).
DC13_LOAD = LoadSide()


@dataclass(frozen=True)
class EngineSpec:
    """A validated inline-engine specification (thesis Table 3.1 plus assumed values).

    Geometry in m, masses in kg, inertias in kg m^2, stiffnesses in N m/rad, dampings in
    N m s/rad. ``firing_order`` lists cylinder numbers (1-based) in firing sequence;
    ``tdc_deg[i]`` is the crank angle [deg] at which cylinder ``i+1`` is at firing TDC
    (crank angle 0 deg = cylinder 1 at firing TDC, the cycle is 0–720 deg).

    The torsional model (Fig. 2.6) has ``n_cyl + 3`` nodes: damper wheel, front end,
    one node per crank throw (cylinder 1 nearest the front), flywheel.
    ``stiffness[k]`` and ``relative_damping[k]`` connect node ``k`` and ``k+1``
    (0-based), ``absolute_damping[k]`` connects node ``k`` to the engine block.
    ``stiffness[0]`` (the damper element) may be 0: a purely viscous damper ring.

    ``load`` (:class:`LoadSide` or None = not described) is what the flywheel drives; the
    dynamic models that use it (:class:`vsensor.models.crankshaft.TorsionalModel` with
    ``with_load=True``, the combustion estimator, the mechanical calibration) append its
    nodes behind the flywheel.

    **Layout** (beyond the thesis; the defaults describe an inline engine, one cylinder per
    throw, and leave every inline result unchanged). A V engine has two banks, bank B
    ``bank_angle_deg`` after bank A in the direction of rotation, and
    ``cylinders_per_throw`` = 2 connecting rods on each crank throw (one per bank); split
    pins put a throw's bank-B crank pin ``split_pin_deg`` behind its bank-A pin.
    ``throw_angles_deg[t]`` is the crank angle [deg] at which throw ``t+1``'s (bank-A) pin
    points along bank A's cylinder axis, throw 1 first. Cylinder ``c`` sits on throw
    ``cylinder_throws[c-1]`` (1-based) in bank ``cylinder_banks[c-1]`` (0 = A, 1 = B);
    left empty they follow the bank-by-bank numbering of ISO 1204 / DIN 73021: cylinders
    1 … n/2 in bank A front to back, n/2 + 1 … n in bank B. Each cylinder's crank reaches
    its own TDC at ``throw angle + bank × (bank_angle_deg + split_pin_deg)`` (mod 360);
    the firing order decides the revolution. With ``tdc_deg`` empty the firing TDCs are
    derived from that geometry and the firing order (each cylinder fires at the first
    such angle after the one before it); given, they are checked against it. An inline
    engine described by its ``tdc_deg`` alone (no ``throw_angles_deg``) keeps the rule
    of equal spacing 720/n in the firing order. The torsional model has one node per
    *throw* (``n_throws + 3`` nodes), each carrying its cylinders' torques.

    ``pin_offset`` [m] is the piston-pin (wrist-pin) offset from the cylinder axis
    (désaxé), positive towards the major thrust side (the side the piston is pressed
    against during expansion); 0 = a centred pin. Each cylinder's own angle stays 0 at its
    piston's TDC (crank and rod in line), which an offset moves off the cylinder axis by
    asin(e/(l + r)).

    ``ignition`` is ``"compression"`` (a diesel, the default) or ``"spark"`` (a
    spark-ignition engine): the model-based combustion estimator then centres its Wiebe
    priors on a premixed flame's burn (shorter, later-peaking, later start) instead of a
    diesel's (:func:`vsensor.estimators.combustion.ignition_priors`).
    """

    name: str = "DC13-class inline six"
    n_cyl: int = 6
    bore: float = 0.130  # m, Scania DC13 data sheet (12.74 dm3 with the stroke)
    stroke: float = 0.160  # m, Scania DC13 data sheet
    conrod_length: float = 0.255  # m, assumed (l/r = 3.19, typical HD diesel)
    compression_ratio: float = 17.3  # -, assumed (DC13 class)
    firing_order: tuple[int, ...] = (1, 5, 3, 6, 2, 4)  # Table 3.1
    tdc_deg: tuple[float, ...] = (0.0, 480.0, 240.0, 600.0, 120.0, 360.0)  # Sec. 2.1.2
    crankcase_pressure: float = 1.0e5  # Pa, p0 in Eq. 2.1, ambient (assumed)
    m_piston: float = 4.6  # kg, piston + pin + rings, assumed
    m_rod: float = 4.1  # kg, assumed
    rod_cg_to_big_end: float = 0.080  # m, l_osc in Eq. 2.8 (CG distance from crank pin), assumed
    crankshaft_inertia: float = 0.42  # kg m^2, J_cs of the bare crankshaft, Eq. 2.10, assumed
    damper_inertia: float = 0.10  # kg m^2, damper-wheel ring, node 1, assumed
    front_inertia: float = 0.06  # kg m^2, pulley + gear hub + damper hub, node 2, assumed
    flywheel_inertia: float = 2.2  # kg m^2, flywheel + ring gear + marker disk, node 9, assumed
    stiffness: tuple[float, ...] = (
        0.30e6,  # damper ring - front end (rubber/viscous damper), assumed; with the damping
        # below it damps the first mode by ~6 % (0.60e6 / 40 gave 0.4 %)
        4.8e6,  # front end - throw 1
        3.7e6, 3.7e6, 3.7e6, 3.7e6, 3.7e6,  # throw - throw
        6.6e6,  # throw 6 - flywheel
    )  # N m/rad
    relative_damping: tuple[float, ...] = (
        200.0,  # damper element, assumed (a working damper: first-mode damping ratio ~0.044)
        4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0,  # shaft material damping, assumed
    )  # N m s/rad
    absolute_damping: tuple[float, ...] = (
        0.0,  # damper ring: no bearing (Eq. 2.23 has no absolute term for node 1)
        0.05,  # front end
        0.15, 0.15, 0.15, 0.15, 0.15, 0.15,  # main bearings
        0.10,  # flywheel
    )  # N m s/rad
    friction: FrictionCoefficients = field(default_factory=FrictionCoefficients)
    auxiliaries: AuxiliaryParameters = field(default_factory=AuxiliaryParameters)
    load: LoadSide | None = None
    bank_angle_deg: float = 0.0  # deg, angle of bank B after bank A (0: inline)
    cylinders_per_throw: int = 1  # connecting rods per crank throw (2: a V engine's pairs)
    split_pin_deg: float = 0.0  # deg, bank-B crank pin behind the bank-A pin of its throw (0: common pin)
    throw_angles_deg: tuple[float, ...] = ()  # deg, each throw's crank angle at bank A's TDC (empty: from tdc_deg)
    cylinder_banks: tuple[int, ...] = ()  # bank of each cylinder, 0 = A, 1 = B (empty: bank-by-bank numbering)
    cylinder_throws: tuple[int, ...] = ()  # 1-based throw of each cylinder (empty: bank-by-bank numbering)
    pin_offset: float = 0.0  # m, piston-pin offset towards the major thrust side (desaxe)
    ignition: str = "compression"  # "compression" (diesel) or "spark": the combustion fit's Wiebe priors

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        n = self.n_cyl
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
            raise SpecError("n_cyl", f"must be a positive integer, got {n!r}")
        for name in (
            "bore", "stroke", "conrod_length", "compression_ratio", "m_piston", "m_rod",
            "crankshaft_inertia", "damper_inertia", "front_inertia", "flywheel_inertia",
        ):
            _positive(name, getattr(self, name))
        _nonnegative("crankcase_pressure", self.crankcase_pressure)
        _nonnegative("rod_cg_to_big_end", self.rod_cg_to_big_end)
        if self.compression_ratio <= 1:
            raise SpecError("compression_ratio", f"must be > 1, got {self.compression_ratio!r}")
        if self.conrod_length <= self.crank_radius:
            raise SpecError(
                "conrod_length",
                f"{self.conrod_length} m is not longer than the crank radius "
                f"{self.crank_radius} m (stroke/2): the crank-slider cannot turn",
            )
        if self.rod_cg_to_big_end > self.conrod_length:
            raise SpecError(
                "rod_cg_to_big_end",
                f"{self.rod_cg_to_big_end} m lies beyond the rod length {self.conrod_length} m",
            )
        fo = tuple(self.firing_order)
        if len(fo) != n or sorted(fo) != list(range(1, n + 1)):
            raise SpecError(
                "firing_order",
                f"{fo} is not a permutation of cylinders 1..{n}",
            )
        for name in ("firing_order", "tdc_deg", "stiffness", "relative_damping", "absolute_damping",
                     "throw_angles_deg", "cylinder_banks", "cylinder_throws"):
            vals = getattr(self, name)
            if isinstance(vals, (str, bytes)) or not isinstance(vals, (tuple, list, np.ndarray)):
                raise SpecError(name, f"must be a list of numbers, got {vals!r}")
            for v in vals:
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.floating, np.integer)):
                    raise SpecError(name, f"must be a list of numbers, got {list(vals)!r}")
        if not isinstance(self.friction, FrictionCoefficients):
            raise SpecError("friction", f"must be an object of friction coefficients, got {self.friction!r}")
        if not isinstance(self.auxiliaries, AuxiliaryParameters):
            raise SpecError("auxiliaries", f"must be an object of auxiliary parameters, got {self.auxiliaries!r}")
        for sub_name in ("friction", "auxiliaries"):
            sub = getattr(self, sub_name)
            for f in fields(sub):
                v = getattr(sub, f.name)
                vals = v if isinstance(v, (tuple, list)) else (v,)
                if not all(isinstance(x, (int, float, np.floating, np.integer))
                           and not isinstance(x, (bool, np.bool_)) and math.isfinite(x) for x in vals):
                    raise SpecError(f"{sub_name}.{f.name}", f"must be finite number(s), got {v!r}")
        if self.ignition not in IGNITION_KINDS:
            raise SpecError("ignition", f"must be one of {', '.join(map(repr, IGNITION_KINDS))}, got {self.ignition!r}")
        self._check_layout()
        if self._geometric_layout():
            self._check_geometric_tdc(fo)
        tdc = tuple(float(x) for x in self.tdc_deg)
        if len(tdc) != n:
            raise SpecError("tdc_deg", f"needs {n} angles (one per cylinder), got {len(tdc)}")
        if not all(math.isfinite(x) and 0.0 <= x < 720.0 for x in tdc):
            raise SpecError("tdc_deg", f"angles must lie in [0, 720) deg, got {tdc}")
        if not self._geometric_layout():
            # The TDC angles must follow the firing order at equal spacing 720/n.
            spacing = 720.0 / n
            first = tdc[fo[0] - 1]
            for k, cyl in enumerate(fo):
                expected = (first + k * spacing) % 720.0
                got = tdc[cyl - 1]
                if abs(((got - expected + 360.0) % 720.0) - 360.0) > 1e-6:
                    raise SpecError(
                        "tdc_deg",
                        f"cylinder {cyl} is {k + 1}. in the firing order {fo}, so its TDC should be "
                        f"{expected:g} deg ({spacing:g} deg spacing), got {got:g} deg",
                    )
        n_nodes = self.n_throws + 3
        if self.load is not None and not isinstance(self.load, LoadSide):
            raise SpecError("load", f"must be a LoadSide or None, got {type(self.load).__name__}")
        for name, length, check in (
            ("stiffness", n_nodes - 1, _positive),
            ("relative_damping", n_nodes - 1, _nonnegative),
            ("absolute_damping", n_nodes, _nonnegative),
        ):
            vals = tuple(getattr(self, name))
            if len(vals) != length:
                raise SpecError(name, f"needs {length} values for {n_nodes} nodes, got {len(vals)}")
            for i, v in enumerate(vals):
                try:
                    (_nonnegative if (name, i) == ("stiffness", 0) else check)(name, v)
                except SpecError as e:
                    raise SpecError(f"{name}[{i}]", e.problem) from None

    # ------------------------------------------------------------------ layout
    def _geometric_layout(self) -> bool:
        """True where the TDCs come from (or are checked against) the crank geometry: a V
        engine, or an inline engine described by its throw angles."""
        return bool(self.throw_angles_deg) or self.cylinders_per_throw != 1 or self.bank_angle_deg != 0.0

    def _check_layout(self) -> None:
        """Validate the layout fields (bank angle, rods per throw, split pins, throw angles,
        cylinder positions, pin offset)."""
        n = self.n_cyl
        cpt = self.cylinders_per_throw
        if not isinstance(cpt, (int, np.integer)) or isinstance(cpt, bool) or cpt not in (1, 2):
            raise SpecError("cylinders_per_throw", f"must be 1 (inline) or 2 (a V engine's rod pair), got {cpt!r}")
        if n % cpt:
            raise SpecError("cylinders_per_throw", f"{n} cylinders do not share {cpt} to a throw")
        for name, lo, hi in (("bank_angle_deg", 0.0, 180.0), ("split_pin_deg", -180.0, 180.0)):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v) or not lo <= v < hi:
                raise SpecError(name, f"must be a number in [{lo:g}, {hi:g}) deg, got {v!r}")
        e = self.pin_offset
        if isinstance(e, (bool, np.bool_)) or not isinstance(e, (int, float, np.floating, np.integer)) \
                or not math.isfinite(e):
            raise SpecError("pin_offset", f"must be a finite number [m], got {self.pin_offset!r}")
        if abs(self.pin_offset) >= self.conrod_length - self.crank_radius:
            raise SpecError("pin_offset", f"{self.pin_offset} m is not smaller than conrod_length - stroke/2 = "
                            f"{self.conrod_length - self.crank_radius:g} m: the crank-slider cannot turn")
        if cpt == 2 and self.bank_angle_deg <= 0.0:
            raise SpecError("bank_angle_deg", "two rods per throw need two banks: give the V angle (> 0 deg)")
        if cpt == 1 and self.split_pin_deg != 0.0:
            raise SpecError("split_pin_deg", "split pins need two rods per throw (cylinders_per_throw = 2)")
        nt = n // cpt
        if self._geometric_layout():
            ta = tuple(self.throw_angles_deg)
            if len(ta) != nt:
                raise SpecError("throw_angles_deg", f"needs {nt} angles (one per crank throw) for this layout, "
                                f"got {len(ta)}")
            if not all(math.isfinite(float(x)) and 0.0 <= float(x) < 360.0 for x in ta):
                raise SpecError("throw_angles_deg", f"angles must lie in [0, 360) deg, got {ta}")
        for name, lo, hi in (("cylinder_banks", 0, cpt - 1), ("cylinder_throws", 1, nt)):
            vals = tuple(getattr(self, name))
            if not vals:
                continue
            if len(vals) != n:
                raise SpecError(name, f"needs {n} entries (one per cylinder) or none, got {len(vals)}")
            if not all(float(v) == int(v) and lo <= int(v) <= hi for v in vals):
                raise SpecError(name, f"entries must be whole numbers in {lo}..{hi}, got {vals}")
        if bool(self.cylinder_banks) != bool(self.cylinder_throws):
            raise SpecError("cylinder_throws" if self.cylinder_banks else "cylinder_banks",
                            "give cylinder_banks and cylinder_throws together (or neither)")
        pairs = list(zip(self.bank_index.tolist(), self.throw_index.tolist()))
        if len(set(pairs)) != n:
            dup = sorted({p for p in pairs if pairs.count(p) > 1})[0]
            raise SpecError("cylinder_throws", f"two cylinders sit on throw {dup[1] + 1} in bank {'AB'[dup[0]]}")

    def geometric_tdc_deg(self) -> np.ndarray:
        """Each cylinder's TDC angle [deg] modulo 360 from the crank geometry, cylinder 1 at 0.

        Throw angle + bank × (bank angle + split-pin angle), relative to cylinder 1's
        (see the class docstring). For an inline engine described by ``tdc_deg`` alone,
        ``tdc_deg`` mod 360.

        Returns
        -------
        ndarray, shape (n_cyl,)
            Angles [deg] in [0, 360).
        """
        if not self._geometric_layout():
            return np.mod(np.asarray(self.tdc_deg, float), 360.0)
        ta = np.asarray(self.throw_angles_deg, float)
        g = ta[self.throw_index] + self.bank_index * (float(self.bank_angle_deg) + float(self.split_pin_deg))
        return np.mod(g - g[0], 360.0)

    def _check_geometric_tdc(self, fo: tuple) -> None:
        """Derive the firing TDCs from the geometry and the firing order (``tdc_deg`` empty)
        or check the given ones against them."""
        n = self.n_cyl
        g = self.geometric_tdc_deg()
        k1 = fo.index(1)
        order = fo[k1:] + fo[:k1]  # the firing order from cylinder 1 (at 0 deg)
        derived = np.zeros(n)
        prev = 0.0
        for k, cyl in enumerate(order[1:], start=1):
            a = float(g[cyl - 1])
            step = (a - prev) % 360.0
            ang = prev + (step if step > 1e-9 else 360.0)  # the next time its crank reaches TDC
            if ang >= 720.0 - 1e-9:
                raise SpecError(
                    "firing_order",
                    f"{fo} does not match the crank geometry: cylinder {cyl} follows cylinder {order[k - 1]} "
                    f"(TDC {prev:g} deg) but its crank reaches TDC at {a:g} deg (mod 360), so it would fire at "
                    f"{ang:g} deg, beyond the 720 deg cycle (each cylinder's TDC = throw angle + bank x "
                    f"(bank angle + split-pin angle), bank-by-bank numbering unless cylinder_throws are given)")
            derived[cyl - 1] = prev = ang
        if not tuple(self.tdc_deg):
            object.__setattr__(self, "tdc_deg", tuple(float(round(x, 9)) for x in derived))
            return
        tdc = tuple(float(x) for x in self.tdc_deg)
        if len(tdc) != n:
            raise SpecError("tdc_deg", f"needs {n} angles (one per cylinder) or none (derived), got {len(tdc)}")
        for c in range(n):
            if abs(((tdc[c] - g[c] + 180.0) % 360.0) - 180.0) > 1e-6:
                raise SpecError("tdc_deg", f"cylinder {c + 1} at {tdc[c]:g} deg does not match the crank geometry, "
                                f"whose TDC for it lies at {g[c]:g} deg (mod 360); leave tdc_deg empty to derive it")
        seq = [(tdc[c - 1] - tdc[0]) % 720.0 for c in order]
        if any(b <= a for a, b in zip(seq, seq[1:])):
            raise SpecError("tdc_deg", f"{tdc} does not follow the firing order {fo}")

    @property
    def n_throws(self) -> int:
        """Number of crank throws [-] (n_cyl / cylinders_per_throw)."""
        return self.n_cyl // self.cylinders_per_throw

    @property
    def throw_index(self) -> np.ndarray:
        """0-based crank throw of each cylinder, shape (n_cyl,) (bank-by-bank numbering by default)."""
        if self.cylinder_throws:
            return np.asarray(self.cylinder_throws, int) - 1
        return np.arange(self.n_cyl) % self.n_throws

    @property
    def bank_index(self) -> np.ndarray:
        """Bank of each cylinder, shape (n_cyl,): 0 = bank A, 1 = bank B."""
        if self.cylinder_banks:
            return np.asarray(self.cylinder_banks, int)
        return np.arange(self.n_cyl) // self.n_throws

    # ------------------------------------------------------------------ derived values
    @property
    def crank_radius(self) -> float:
        """Crank radius r = stroke/2 [m]."""
        return self.stroke / 2.0

    @property
    def piston_area(self) -> float:
        """Piston cross-section area A_p [m^2]."""
        return math.pi * self.bore**2 / 4.0

    @property
    def displacement_per_cylinder(self) -> float:
        """Swept volume of one cylinder [m^3]."""
        return self.piston_area * self.stroke

    @property
    def displacement(self) -> float:
        """Total displaced volume per cycle V_D [m^3] (12.74 dm^3 for the DC13)."""
        return self.n_cyl * self.displacement_per_cylinder

    @property
    def clearance_volume(self) -> float:
        """Clearance volume of one cylinder V_c = V_d/(r_c - 1) [m^3]."""
        return self.displacement_per_cylinder / (self.compression_ratio - 1.0)

    @property
    def m_osc(self) -> float:
        """Oscillating mass per cylinder, Eq. (2.8) [kg]: m_piston + m_rod*l_osc/l."""
        return self.m_piston + self.m_rod * self.rod_cg_to_big_end / self.conrod_length

    @property
    def m_rot_per_cyl(self) -> float:
        """Rotating mass per cylinder m_rot/n_cyl, Eq. (2.9)–(2.10) [kg].

        m_cs/n_cyl + m_rod*l_rot/l with m_cs = J_cs/r^2 and l_rot = l - l_osc.
        """
        r = self.crank_radius
        l_rot = self.conrod_length - self.rod_cg_to_big_end
        return self.crankshaft_inertia / r**2 / self.n_cyl + self.m_rod * l_rot / self.conrod_length

    @property
    def throw_inertia(self) -> float:
        """Constant inertia of one crank-throw node, Eq. (2.20) [kg m^2].

        J_i = J_osc_mean + m_rot/n_cyl * r^2 with J_osc_mean = m_osc r^2 / 2 (Eq. 2.14).
        A throw carrying ``cylinders_per_throw`` rods has that many times this inertia.
        """
        r = self.crank_radius
        j = self.m_osc * r**2 / 2.0 + self.m_rot_per_cyl * r**2
        return j if self.cylinders_per_throw == 1 else self.cylinders_per_throw * j

    @property
    def node_names(self) -> tuple[str, ...]:
        """Names of the torsional-model nodes, front to back (Fig. 2.6): one per throw."""
        return ("damper", "front") + tuple(f"throw{i}" for i in range(1, self.n_throws + 1)) + (
            "flywheel",
        )

    @property
    def node_inertias(self) -> np.ndarray:
        """Constant node inertias J_1..J_{n+3} of the torsional model [kg m^2] (Eq. 2.20),
        one node per throw."""
        return np.array(
            [self.damper_inertia, self.front_inertia]
            + [self.throw_inertia] * self.n_throws
            + [self.flywheel_inertia]
        )

    @property
    def rotating_inertia(self) -> float:
        """Angle-independent inertia of the whole rigid crankshaft assembly [kg m^2].

        Damper wheel + front end + flywheel + n_cyl * m_rot/n_cyl * r^2 (the m_rot r^2 term of
        Eq. 2.18; the crankshaft's own J_cs is inside m_rot through Eq. 2.10).
        """
        r = self.crank_radius
        return (
            self.damper_inertia + self.front_inertia + self.flywheel_inertia
            + self.n_cyl * self.m_rot_per_cyl * r**2
        )

    @property
    def tdc_rad(self) -> np.ndarray:
        """TDC angle of each cylinder [rad]."""
        return np.deg2rad(np.asarray(self.tdc_deg, dtype=float))

    def replace(self, **changes) -> "EngineSpec":
        """A validated copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-JSON dictionary of every field (nested dataclasses as dicts); ``load`` is
        left out when None (not described), so older engine files read the same."""
        d = json.loads(json.dumps(dataclasses.asdict(self)))
        if d.get("load") is None:
            d.pop("load", None)
        for key, default in LAYOUT_DEFAULTS.items():  # an inline engine's file reads as before
            if d.get(key) == default:
                d.pop(key, None)
        return d

    def without_load(self) -> "EngineSpec":
        """The engine alone (``load=None``)."""
        return dataclasses.replace(self, load=None)

    def with_assumed_load(self) -> tuple["EngineSpec", bool]:
        """The engine with the load side the model-based estimators use, and whether it
        was assumed: :func:`engine_with_load` of this engine.

        Returns
        -------
        spec : EngineSpec
            This engine, with the DC13 preset's assumed load side where it is the preset
            without one.
        assumed : bool
            False if this description has a load side of its own.
        """
        return engine_with_load(self)

    @classmethod
    def from_dict(cls, data: dict) -> "EngineSpec":
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`SpecError`."""
        data = dict(data)
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise SpecError(key, "is not a field of EngineSpec")
        for key, sub in (("friction", FrictionCoefficients), ("auxiliaries", AuxiliaryParameters),
                         ("load", LoadSide)):
            if key in data and isinstance(data[key], dict):
                sub_known = {f.name for f in fields(sub)}
                for k in data[key]:
                    if k not in sub_known:
                        raise SpecError(f"{key}.{k}", f"is not a field of {sub.__name__}")
                data[key] = sub(**{k: tuple(v) if isinstance(v, list) else v for k, v in data[key].items()})
        for key in ("firing_order", "tdc_deg", "stiffness", "relative_damping", "absolute_damping",
                    "throw_angles_deg", "cylinder_banks", "cylinder_throws"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)


#: The layout fields of :class:`EngineSpec` and their inline defaults (left out of
#: :meth:`EngineSpec.to_dict` at these values).
LAYOUT_DEFAULTS: dict = {"bank_angle_deg": 0.0, "cylinders_per_throw": 1, "split_pin_deg": 0.0,
                         "throw_angles_deg": [], "cylinder_banks": [], "cylinder_throws": [], "pin_offset": 0.0,
                         "ignition": "compression"}

#: The kinds of ignition an engine description names (``EngineSpec.ignition``).
IGNITION_KINDS = ("compression", "spark")


def dc13() -> EngineSpec:
    """The DC13-class inline-six preset used throughout the book (Table 3.1), with the
    assumed data-sheet load side :data:`DC13_LOAD` (not the test cell's true one)."""
    return EngineSpec(load=DC13_LOAD)


def engine_with_load(spec: EngineSpec) -> tuple[EngineSpec, bool]:
    """The engine with the load side the model-based estimators use (the one home of the
    load-side default).

    An engine description with a load side is used as it is (``assumed=False``). Without
    one (``spec.load is None``, as in the test cell's bench files), the DC13 preset engine
    gets the preset's assumed data-sheet load side :data:`DC13_LOAD`; any other engine is
    returned unchanged (never a DC13 value), both with ``assumed=True``. The combustion
    estimator runs on such an engine with its shaft ending at the flywheel: the flywheel
    is the last node of the engine's own n_cyl + 3 node chain, the brake torque [N m]
    acts there as a constant, and no coupling or dynamometer dynamics are modelled, so
    the speed harmonics near a real load side's coupling/driveline resonance are misread
    (the result says so; describe the load side in the engine file to model it).

    Parameters
    ----------
    spec : EngineSpec
        The engine description (SI units, see the module docstring).

    Returns
    -------
    spec : EngineSpec
        The engine with its load side (``spec.load`` None only for a non-DC13 engine
        described without one).
    assumed : bool
        True where the description had no load side of its own.
    """
    if spec.load is not None:
        return spec, False
    if spec == dc13().without_load():
        return spec.replace(load=DC13_LOAD), True
    return spec, True


#: Where each value of the preset comes from ("assumed" = chosen as physically plausible
#: for a 13-litre heavy-duty diesel; the thesis gives no number).
SOURCES: dict[str, str] = {
    "n_cyl": "Table 3.1 (inline six)",
    "bore": "Scania DC13 data sheet: 130 mm (gives 12.74 dm3 with the stroke, Table 3.1)",
    "stroke": "Scania DC13 data sheet: 160 mm",
    "conrod_length": "assumed (l/r = 3.19, typical of HD diesels)",
    "compression_ratio": "assumed (DC13 class)",
    "firing_order": "Table 3.1",
    "tdc_deg": "Sec. 2.1.2",
    "crankcase_pressure": "assumed (ambient, Eq. 2.1 p0)",
    "m_piston": "assumed",
    "m_rod": "assumed",
    "rod_cg_to_big_end": "assumed (CG about 1/3 of l from the crank pin)",
    "crankshaft_inertia": "assumed",
    "damper_inertia": "assumed",
    "front_inertia": "assumed",
    "flywheel_inertia": "assumed",
    "stiffness": "assumed, tuned so the first elastic mode lies near the thesis's ~200 Hz (Sec. 5.1.1)",
    "relative_damping": "assumed; the damper element is chosen so the first torsional mode is damped ~4 % (the damper's purpose, Sec. 5.1.1)",
    "absolute_damping": "assumed",
    "friction": "assumed coefficients of the MEP models Eq. 4.2-4.5 (Scania's are confidential)",
    "auxiliaries": "assumed coefficients of Eq. 4.6-4.13 and of the pulsating units",
    "bank_angle_deg": "layout (0: inline)",
    "cylinders_per_throw": "layout (1: inline)",
    "split_pin_deg": "layout (0: a common crank pin)",
    "throw_angles_deg": "layout (empty: the inline engine's throws from tdc_deg)",
    "cylinder_banks": "layout (empty: bank-by-bank numbering, ISO 1204)",
    "cylinder_throws": "layout (empty: bank-by-bank numbering, ISO 1204)",
    "pin_offset": "assumed (0: a centred piston pin)",
    "ignition": "Table 3.1 (a diesel: compression ignition)",
    "load": "assumed data sheet of a test-cell driveline (rubber coupling at its catalogue static stiffness, "
            "cardan shaft, dyno rotor, controller gains); deliberately not the test cell's true values",
}


# ----------------------------------------------------------------------------- tables
#: Unit of every EngineSpec field (book tab-3-1).
FIELD_UNITS: dict[str, str] = {
    "name": "-", "n_cyl": "-", "bore": "m", "stroke": "m", "conrod_length": "m",
    "compression_ratio": "-", "firing_order": "-", "tdc_deg": "deg", "crankcase_pressure": "Pa",
    "m_piston": "kg", "m_rod": "kg", "rod_cg_to_big_end": "m", "crankshaft_inertia": "kg m^2",
    "damper_inertia": "kg m^2", "front_inertia": "kg m^2", "flywheel_inertia": "kg m^2",
    "stiffness": "N m/rad", "relative_damping": "N m s/rad", "absolute_damping": "N m s/rad",
    "bank_angle_deg": "deg", "cylinders_per_throw": "-", "split_pin_deg": "deg", "throw_angles_deg": "deg",
    "cylinder_banks": "-", "cylinder_throws": "-", "pin_offset": "m", "ignition": "-",
}


#: Units of the friction and auxiliary coefficients, by ``group.field`` (book tab-3-1).
SUB_FIELD_UNITS: dict[str, str] = {
    "friction.crank": "bar, bar/RPM, bar/RPM^2", "friction.piston": "bar, bar/RPM, bar/RPM^2",
    "friction.valve": "bar, bar/RPM, bar/RPM^2", "friction.oil": "bar, bar/degC, bar/degC^2",
    "friction.oil_reference_degC": "degC",
    "auxiliaries.alternator_voltage": "V", "auxiliaries.alternator_current": "A",
    "auxiliaries.coolant": "N m, N m/RPM, N m/RPM^2", "auxiliaries.fan": "N m, N m/RPM, N m/RPM^2",
    "auxiliaries.oil_pump_volume": "l/rev", "auxiliaries.oil_pump_dp": "bar, bar/RPM, bar/RPM^2",
    "auxiliaries.oil_pump_dp_per_degC": "bar/degC", "auxiliaries.air": "bar, bar/RPM, bar/RPM^2",
}


#: The thesis equation of each friction and auxiliary coefficient, by ``group.field`` prefix.
SUB_FIELD_EQUATIONS: dict[str, str] = {
    "friction.crank": "Eq. 4.2", "friction.piston": "Eq. 4.3", "friction.valve": "Eq. 4.4",
    "friction.oil": "Eq. 4.5", "friction.oil_reference_degC": "Eq. 4.5",
    "auxiliaries.alternator": "Eq. 4.6-4.7", "auxiliaries.coolant": "Eq. 4.8-4.9",
    "auxiliaries.gr_coolant": "Eq. 4.8-4.9", "auxiliaries.oil_pump": "Eq. 4.10-4.11",
    "auxiliaries.gr_oil_pump": "Eq. 4.10", "auxiliaries.air": "Eq. 4.12",
    "auxiliaries.gr_air": "Eq. 4.12", "auxiliaries.fan": "Eq. 4.13",
}
