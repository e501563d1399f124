"""Engines other than the DC13 in the synthetic test cell: a small single-cylinder
and an inline-four diesel, or any engine file.

A :class:`TestCellEngine` is an engine *description*: the nominal data sheet
(:class:`~vsensor.spec.EngineSpec`, what the estimators get, with its data-sheet load side)
plus what a test cell needs beyond it — the working speed range, the full-load BMEP curve,
the air path (:class:`~vsensor.testcell.combustion.AirPath`), the crank wheel, the cam
pulse and the instrumented cylinders. Everything the test cell *simulates* is generated from
that description by fixed rules, never tuned to the estimators, and differs from the data
sheet in structure as the DC13's truth does (:mod:`vsensor.testcell.truth`):

* :meth:`TestCellEngine.true_shaft` — a network of ``2 n_cyl + 9`` nodes (damper ring, hub,
  nose, a main journal and a crank pin per throw joined by crank webs, rear flange with the
  crank gear, flywheel, timing drive with idler, camshaft and pump drive) where the data
  sheet has the ``n_cyl + 3``-node chain; a torsional damper with a spring (``stiffness[0]
  > 0``) is a rubber damper, a standard linear solid (static spring ∥ Maxwell branch), a
  purely viscous one a Maxwell element as the DC13's (:data:`~vsensor.testcell.parts.DAMPER_MAXWELL`
  scaled with the ring inertia); joints and webs are stiffer than the data sheet's lumped
  sections by the DC13 truth's ratios; gear-train inertias and mesh stiffnesses scale with
  the flywheel so their modes stay at the DC13's kHz frequencies;
* :meth:`TestCellEngine.true_losses` — the distributed loss models of
  :mod:`vsensor.testcell.losses` with their constants scaled to the engine (bearing shear
  ∝ D³ and seals ∝ D² of the journal diameter D ∝ stroke, skirt ∝ B², rings ∝ B, valve
  train ∝ n_cyl B²), not the data sheet's MEP polynomials;
* :meth:`TestCellEngine.true_engine` — the as-built masses and auxiliaries
  (:func:`vsensor.testcell.parts.as_built`: the DC13's deviations, e.g. piston +1.5 %);
* :meth:`TestCellEngine.cell` — the test cell around it: the true coupling, shaft, dyno
  and controller are the data-sheet load side times the DC13 test cell's true/data-sheet
  ratios (:data:`LOAD_SIDE_TRUTH_RATIOS`: the rubber coupling dynamically 1.56 × stiffer
  than its catalogue value, the dyno rotor 11 % heavier, ...); sensors as the DC13 cell's,
  the wheel and cam pulse from the description, the load-cell noise scaled with the
  full-load torque.

:func:`single_cylinder` and :func:`four_cylinder` are the two presets;
:func:`engine_from_file` makes a description from any engine file by the rules of
:data:`DESCRIPTION_RULES`; :func:`testcell_engine` takes a preset name or a file.
Every number is **assumed** (plausible for the engine class, no source).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator

from vsensor.errors import VsensorError
from vsensor.io.engine import GENERIC_FRICTION, EngineFile, load_engine_file
from vsensor.spec import AuxiliaryParameters, EngineSpec, FrictionCoefficients, LoadSide, DC13_LOAD
from vsensor.testcell.combustion import AirPath
from vsensor.testcell.losses import LossParameters
from vsensor.testcell.parts import (
    DAMPER_MAXWELL,
    PIN_SHARE,
    WEB_STIFFNESS_FACTOR,
    ShaftElement,
    TestCellParameters,
    TrueShaft,
    as_built,
)

__all__ = [
    "TestCellEngine",
    "single_cylinder",
    "four_cylinder",
    "v8",
    "v6",
    "spark_four",
    "PRESETS",
    "testcell_engine",
    "engine_from_file",
    "DESCRIPTION_RULES",
    "LOAD_SIDE_TRUTH_RATIOS",
    "generic_true_shaft",
    "scaled_losses",
]

_CELL = TestCellParameters()
#: True / data-sheet ratio of every load-side value in the DC13 test cell
#: (:class:`~vsensor.testcell.parts.TestCellParameters` over :data:`~vsensor.spec.DC13_LOAD`);
#: the other engines' test cells are their data-sheet load sides times these.
LOAD_SIDE_TRUTH_RATIOS = {
    "coupling_stiffness": _CELL.coupling_stiffness / DC13_LOAD.coupling_stiffness,
    "coupling_damping": _CELL.coupling_damping / DC13_LOAD.coupling_damping,
    "coupling_inertia": _CELL.coupling_inertia / DC13_LOAD.coupling_inertia,
    "shaft_stiffness": _CELL.shaft_stiffness / DC13_LOAD.shaft_stiffness,
    "shaft_damping": _CELL.shaft_damping / DC13_LOAD.shaft_damping,
    "dyno_inertia": _CELL.dyno_inertia / DC13_LOAD.dyno_inertia,
    "dyno_damping": _CELL.dyno_bearing_damping / DC13_LOAD.dyno_damping,
    "kp": _CELL.kp / DC13_LOAD.kp,
    "ki": _CELL.ki / DC13_LOAD.ki,
}

#: How :func:`engine_from_file` fills in a description from an engine file (all assumed).
DESCRIPTION_RULES = {
    "rpm_range": "rated speed at a mean piston speed of 11 m/s (rounded to 100 RPM), lowest "
                 "working speed 35 % of it",
    "full_load": "BMEP 13 / 18 / 18 / 15 bar at 35 / 55 / 70 / 100 % of rated speed with a "
                 "turbocharger (n_cyl >= 3), 6.5 / 7.5 / 7.5 / 7 bar naturally aspirated",
    "air": "boost 1.6 bar at full load (n_cyl >= 3) spooling up between 35 and 52 % of rated "
           "speed, else naturally aspirated; injection maps between 35 and 85 % of rated speed",
    "wheel": "60-2, first tooth after the gap at 84 deg; cam pulse at 650 deg",
    "pressure_cylinders": "cylinder 1 (and the last cylinder when n_cyl > 1)",
    "load": "the engine file's load side, else a dyno of twice the engine's inertia on a "
            "rubber coupling whose mode lies at 30 % of the firing frequency at the lowest "
            "speed (relative damping 0.16), a shaft 30 x stiffer, controller kp = 70 J_dyno, "
            "ki = 6 kp",
}


@functools.lru_cache(maxsize=32)
def _pchip(rpm: tuple, bmep: tuple):
    return PchipInterpolator(np.asarray(rpm, float), np.asarray(bmep, float), extrapolate=False)


@dataclass(frozen=True)
class TestCellEngine:
    """An engine as the test cell simulates it (see the module docstring).

    ``spec`` the nominal data sheet (with its data-sheet ``load`` side); ``rpm_range``
    (lowest, rated) [RPM]; ``full_load_rpm`` [RPM] and ``full_load_bmep`` [Pa] the
    full-load curve (monotone cubic between the points); ``air`` the air-path maps;
    ``wheel`` (positions per revolution, missing, first edge after the gap [deg]);
    ``cam_pulse_deg`` [deg]; ``pressure_cylinders`` (1-based); ``grid_rpm`` [RPM] and
    ``grid_load`` [-] the working points of a grid run; ``auxiliaries_true`` whether the
    as-built auxiliaries deviate from the data sheet's (the DC13 rule); ``true_pin_offset``
    [m] the piston-pin offset the engine is built with (None: the data sheet's
    ``spec.pin_offset``), so that a data sheet may state it wrongly (e.g. 0).
    """

    __test__ = False

    name: str
    spec: EngineSpec
    rpm_range: tuple
    full_load_rpm: tuple
    full_load_bmep: tuple
    air: AirPath
    wheel: tuple = (60, 2, 84.0)
    cam_pulse_deg: float = 650.0
    pressure_cylinders: tuple = (1,)
    grid_rpm: tuple = ()
    grid_load: tuple = (0.25, 0.5, 0.75, 1.0)
    true_pin_offset: float | None = None

    def __post_init__(self):
        lo, hi = (float(x) for x in self.rpm_range)
        if not (0 < lo < hi):
            raise VsensorError(f"test-cell engine {self.name!r}: rpm_range must be (low, rated) with "
                               f"0 < low < rated, got {self.rpm_range}")
        if len(self.full_load_rpm) != len(self.full_load_bmep) or len(self.full_load_rpm) < 2:
            raise VsensorError(f"test-cell engine {self.name!r}: full_load_rpm and full_load_bmep need "
                               "the same number (>= 2) of points")
        if min(self.full_load_rpm) > lo or max(self.full_load_rpm) < hi:
            raise VsensorError(f"test-cell engine {self.name!r}: the full-load curve must cover "
                               f"{lo:g}-{hi:g} RPM")
        bad = [c for c in self.pressure_cylinders if not 1 <= int(c) <= self.spec.n_cyl]
        if bad or not self.pressure_cylinders:
            raise VsensorError(f"test-cell engine {self.name!r}: pressure_cylinders {self.pressure_cylinders} "
                               f"must be cylinders of 1..{self.spec.n_cyl}")
        if self.spec.load is None:
            raise VsensorError(f"test-cell engine {self.name!r}: the data sheet needs a load side "
                               "(EngineSpec.load)")

    # ------------------------------------------------------------------ description
    def full_load_torque(self, rpm):
        """Full-load brake torque [N m] at ``rpm`` [RPM]: BMEP V_D / (4π)."""
        n = np.asarray(rpm, float)
        lo, hi = min(self.full_load_rpm), max(self.full_load_rpm)
        if np.any(~np.isfinite(n)) or np.any(n < lo) or np.any(n > hi):
            raise VsensorError(f"{self.name}: full-load torque defined for {lo:g}-{hi:g} RPM, got {rpm!r}")
        out = _pchip(tuple(self.full_load_rpm), tuple(self.full_load_bmep))(n) * self.spec.displacement / (4 * math.pi)
        return out if out.ndim else float(out)

    def working_points(self) -> tuple:
        """The (rpm, load) grid of this engine, highest load and speed first."""
        rpms = self.grid_rpm or tuple(float(x) for x in np.round(np.linspace(*self.rpm_range, 4), -1))
        return tuple((r, l) for l in sorted(self.grid_load, reverse=True) for r in sorted(rpms, reverse=True))

    def to_dict(self) -> dict:
        """Plain-JSON dictionary (for the truth file's metadata)."""
        d = dataclasses.asdict(self)
        d["spec"] = self.spec.to_dict()
        return json.loads(json.dumps(d))

    # ------------------------------------------------------------------ truth
    def true_engine(self) -> EngineSpec:
        """As-built masses and auxiliaries (the DC13's deviation rules) and piston-pin offset
        (``true_pin_offset`` where given)."""
        true = as_built(self.spec)
        return true if self.true_pin_offset is None else true.replace(pin_offset=float(self.true_pin_offset))

    def true_shaft(self) -> TrueShaft:
        """The true torsional network, :func:`generic_true_shaft` of the data sheet."""
        return generic_true_shaft(self.spec)

    def true_losses(self):
        """The true loss constants, :func:`scaled_losses` of the data sheet."""
        return scaled_losses(self.spec)

    def cell(self) -> TestCellParameters:
        """The test cell around this engine (see the module docstring)."""
        ld, r = self.spec.load, LOAD_SIDE_TRUTH_RATIOS
        n_p = len(self.pressure_cylinders)
        gains = tuple(float(x) for x in np.resize(np.array([0.008, -0.006, 0.005, -0.004]), n_p))
        t_ref = float(self.full_load_torque(0.5 * sum(self.rpm_range)))
        teeth, missing, gap = self.wheel
        return dataclasses.replace(
            _CELL,
            coupling_inertia=ld.coupling_inertia * r["coupling_inertia"],
            coupling_stiffness=ld.coupling_stiffness * r["coupling_stiffness"],
            coupling_damping=ld.coupling_damping * r["coupling_damping"],
            shaft_stiffness=ld.shaft_stiffness * r["shaft_stiffness"],
            shaft_damping=ld.shaft_damping * r["shaft_damping"],
            dyno_inertia=ld.dyno_inertia * r["dyno_inertia"],
            dyno_bearing_damping=ld.dyno_damping * r["dyno_damping"],
            kp=ld.kp * r["kp"], ki=ld.ki * r["ki"],
            inductive_teeth=int(teeth), inductive_missing=int(missing), inductive_gap_end_deg=float(gap),
            cam_pulse_deg=float(self.cam_pulse_deg),
            pressure_cylinders=tuple(int(c) for c in self.pressure_cylinders),
            pressure_gain_error=gains,
            brake_noise_nm=_CELL.brake_noise_nm * t_ref / 2400.0,  # the DC13's 2 N m per 2400 N m
        )


# ============================================================================ true structure
def generic_true_shaft(nominal: EngineSpec) -> TrueShaft:
    """The true shaft generated from any data sheet (rules in the module docstring).

    Nodes: ``damper_ring, damper_hub, nose, main1, pin1, …, pin n, main n+1, crank_gear,
    flywheel, idler, camshaft, pump_drive``. Element stiffnesses are the data sheet's
    lumped sections times the DC13 truth's ratios (hub joint 8.3 × and nose 4.2 × the
    front section, webs :data:`~vsensor.testcell.truth.WEB_STIFFNESS_FACTOR` × the mean
    throw section, rear flange 9.1 × and flywheel joint 12.1 × the rear section); element
    damping 1.4 % of critical on the adjacent node inertia; gear inertias 1.3 / 0.55 / 0.73
    / 0.45 % of the flywheel's, mesh stiffnesses for 3.5, 2.5, 2.7 kHz (the DC13's).
    """
    true = as_built(nominal)
    n = true.n_throws  # one crank pin per throw; a V engine's two rods share it
    r = true.crank_radius
    k = tuple(float(x) for x in nominal.stiffness)
    j_fly = true.flywheel_inertia
    j_cs_throw = true.crankshaft_inertia / n
    j_rod_rot = true.cylinders_per_throw * true.m_rod * (true.conrod_length - true.rod_cg_to_big_end) \
        / true.conrod_length * r**2
    c_bear = float(np.mean(nominal.absolute_damping[2:2 + n]))
    names, inertia, absd = [], [], []

    def node(name, j, c_abs=0.0):
        names.append(name)
        inertia.append(float(j))
        absd.append(float(c_abs))
        return len(names) - 1

    ring = node("damper_ring", true.damper_inertia)
    hub = node("damper_hub", 0.835 * true.front_inertia, float(nominal.absolute_damping[1]))
    nose = node("nose", 0.20 * true.front_inertia)
    j_main = (1.0 - PIN_SHARE) * j_cs_throw * n / (n + 1)
    mains, pins = [], []
    for i in range(n):
        mains.append(node(f"main{i + 1}", j_main, 1.2 * c_bear * n / (n + 1)))
        pins.append(node(f"pin{i + 1}", PIN_SHARE * j_cs_throw + j_rod_rot))
    mains.append(node(f"main{n + 1}", j_main, 1.2 * c_bear * n / (n + 1)))
    gear = node("crank_gear", 0.0127 * j_fly)
    fly = node("flywheel", (1.0 - 0.0227) * j_fly, float(nominal.absolute_damping[-1]))
    idler = node("idler", 0.0055 * j_fly)
    cam = node("camshaft", 0.0073 * j_fly)
    pump = node("pump_drive", 0.0045 * j_fly)
    J = np.asarray(inertia)

    def kv(name, a, b, kind, stiff):
        j_red = J[a] * J[b] / (J[a] + J[b])
        return ShaftElement(name, a, b, kind, float(stiff), float(2 * 0.014 * math.sqrt(stiff * j_red)))

    els = []
    if k[0] > 0:  # rubber damper: standard linear solid (the data sheet: a Kelvin-Voigt spring)
        els.append(kv("damper rubber", hub, ring, "damper", 0.7 * k[0]))
        els.append(ShaftElement("damper rubber (viscoelastic)", hub, ring, "damper",
                                maxwell=((0.6 * k[0], 0.6 * k[0] * 4e-4),)))
    else:  # viscous damper as the DC13's, scaled with the ring inertia
        s = true.damper_inertia / 0.103
        els.append(ShaftElement("damper fluid", hub, ring, "damper",
                                maxwell=tuple((kj * s, cj * s) for kj, cj in DAMPER_MAXWELL)))
    els.append(kv("hub joint", hub, nose, "hub", 8.33 * k[1]))
    els.append(kv("nose", nose, mains[0], "nose", 4.17 * k[1]))
    k_throw = float(np.mean(k[2:-1])) if n > 1 else float(np.mean(k[1:]))
    k_web = WEB_STIFFNESS_FACTOR * k_throw
    for i in range(n):
        els.append(kv(f"web {i + 1}a", mains[i], pins[i], "web", k_web))
        els.append(kv(f"web {i + 1}b", pins[i], mains[i + 1], "web", k_web))
    els.append(kv("rear flange", mains[-1], gear, "flange", 9.09 * k[-1]))
    els.append(kv("flywheel joint", gear, fly, "flange", 12.1 * k[-1]))
    for name, a, b, f_hz in (("crank gear-idler mesh", gear, idler, 3.5e3), ("idler-cam gear mesh", idler, cam, 2.5e3),
                             ("idler-pump gear mesh", idler, pump, 2.7e3)):
        j_red = J[a] * J[b] / (J[a] + J[b])
        els.append(kv(name, a, b, "gear", j_red * (2 * math.pi * f_hz) ** 2))
    return TrueShaft(names=tuple(names), inertia=tuple(inertia), absolute_damping=tuple(absd),
                     elements=tuple(els), pins=tuple(pins), mains=tuple(mains), ring=ring, hub=hub,
                     nose=nose, crank_gear=gear, flywheel=fly, idler=idler, camshaft=cam, pump_drive=pump)


def scaled_losses(nominal: EngineSpec):
    """The true loss constants of :mod:`vsensor.testcell.losses` scaled from the DC13's to
    this engine's size: the crank bearings and seals with the journal diameter, taken ∝ the
    stroke (d = stroke / 0.160; journals of 45–110 mm follow the stroke more closely than
    the bore): bearings d³ (Petroff: ∝ D³ L / c), seals d²; the piston group with the bore
    (s = bore / 0.130): skirt s², ring tension and ring height s; cam bearings
    s³ (n_cyl + 1)/7, valve train s² n_cyl/6."""
    p = LossParameters()
    s = nominal.bore / 0.130
    d = nominal.stroke / 0.160
    n = nominal.n_cyl
    return dataclasses.replace(
        p, main_bearing=p.main_bearing * d**3, big_end=p.big_end * d**3, seal_front=p.seal_front * d**2,
        seal_rear=p.seal_rear * d**2, skirt=p.skirt * s**2, ring_tension=p.ring_tension * s,
        ring_height=p.ring_height * s, cam_bearings=p.cam_bearings * s**3 * (n + 1) / 7.0,
        valve_mixed=p.valve_mixed * s**2 * n / 6.0)


# ============================================================================ presets
def _heywood_friction() -> FrictionCoefficients:
    """The generic data-sheet friction of an engine file (Heywood 1988, Eq. 13.19)."""
    return GENERIC_FRICTION


def single_cylinder() -> TestCellEngine:
    """A small air-cooled single-cylinder four-stroke diesel, 0.44 l (86 × 75 mm), naturally
    aspirated, 1500–3600 RPM, a heavy flywheel and a fan wheel at the front, a 36−1 wheel,
    a transducer in its one cylinder, an eddy-current dyno on a soft rubber coupling. All
    values assumed (class of the Yanmar L100 / Hatz 1B engines)."""
    spec = EngineSpec(
        name="single-cylinder 0.44 l diesel (test cell)", n_cyl=1, bore=0.086, stroke=0.075,
        conrod_length=0.118, compression_ratio=21.0, firing_order=(1,), tdc_deg=(0.0,),
        m_piston=0.75, m_rod=0.55, rod_cg_to_big_end=0.038, crankshaft_inertia=0.012,
        damper_inertia=0.020, front_inertia=0.004, flywheel_inertia=0.25,
        stiffness=(0.25e6, 0.9e6, 1.2e6), relative_damping=(30.0, 1.0, 1.0),
        absolute_damping=(0.0, 0.005, 0.01, 0.01),
        friction=_heywood_friction(),
        auxiliaries=AuxiliaryParameters(
            alternator_torque_crank=0.3, alternator_current=0.0, ac_torque_crank=0.0, coolant=(0.0, 0.0, 0.0),
            fan=(0.2, 0.0, 1.5e-7), oil_pump_volume=0.004, oil_pump_dp=(1.0, 2.0e-4, 0.0),
            air=(0.0, 0.0, 0.0), fuel_pump_mean_torque=0.2, fuel_pump_amplitude=0.6,
            fuel_pump_pulses_per_rev=1, gr_fuel_pump=0.5, camshaft_mean_torque=0.3, camshaft_amplitude=1.5,
            camshaft_pulses_per_cam_rev=2, air_compressor_amplitude=0.0, hydraulic_torque_crank=0.0),
        load=LoadSide(coupling_stiffness=400.0, coupling_damping=1.2, coupling_inertia=0.02,
                      shaft_stiffness=2.0e4, shaft_damping=0.3, dyno_inertia=0.30, dyno_damping=0.01,
                      kp=20.0, ki=120.0),
    )
    return TestCellEngine(
        name="single-cylinder", spec=spec, rpm_range=(1500.0, 3600.0),
        full_load_rpm=(1200.0, 2000.0, 2800.0, 3800.0), full_load_bmep=(6.5e5, 7.5e5, 7.5e5, 6.8e5),
        air=AirPath(boost_max=0.0, spool_rpm=(1300.0, 1900.0), map_rpm=(1300.0, 3100.0), back_pressure=0.08e5),
        wheel=(36, 1, 57.0), cam_pulse_deg=650.0, pressure_cylinders=(1,),
        grid_rpm=(1500.0, 2200.0, 2900.0, 3600.0))


def four_cylinder() -> TestCellEngine:
    """An inline-four 2.0 l turbo diesel (84 × 90 mm), firing order 1-3-4-2, 1000–3800 RPM,
    a rubber torsional damper at the front, a 60−2 wheel, transducers in cylinders 1 and 4,
    an asynchronous dyno. Cylinders 1 and 4 (and 2 and 3) reach firing TDC 360° apart: the
    crank speed cannot tell which revolution fires. All values assumed (class of 2-litre
    passenger-car and light-duty diesels)."""
    spec = EngineSpec(
        name="inline-four 2.0 l diesel (test cell)", n_cyl=4, bore=0.084, stroke=0.090,
        conrod_length=0.145, compression_ratio=16.5, firing_order=(1, 3, 4, 2),
        tdc_deg=(0.0, 540.0, 180.0, 360.0), m_piston=0.62, m_rod=0.60, rod_cg_to_big_end=0.045,
        crankshaft_inertia=0.025, damper_inertia=0.010, front_inertia=0.005, flywheel_inertia=0.16,
        stiffness=(0.12e6, 1.1e6, 0.85e6, 0.85e6, 0.85e6, 1.5e6),
        relative_damping=(60.0, 1.5, 1.5, 1.5, 1.5, 1.5), absolute_damping=(0.0, 0.01, 0.03, 0.03, 0.03, 0.03, 0.02),
        friction=_heywood_friction(),
        auxiliaries=AuxiliaryParameters(
            alternator_torque_crank=1.5, alternator_current=0.0, ac_torque_crank=0.0, coolant=(0.3, 3e-4, 1e-7),
            fan=(0.0, 0.0, 0.0), oil_pump_volume=0.010, oil_pump_dp=(1.5, 5e-4, -5e-8),
            air=(0.0, 0.0, 0.0), fuel_pump_mean_torque=1.5, fuel_pump_amplitude=2.0, fuel_pump_pulses_per_rev=3,
            camshaft_mean_torque=1.0, camshaft_amplitude=4.0, camshaft_pulses_per_cam_rev=8,
            air_compressor_amplitude=0.0, hydraulic_torque_crank=0.0),
        load=LoadSide(coupling_stiffness=1500.0, coupling_damping=2.5, coupling_inertia=0.05,
                      shaft_stiffness=6.0e4, shaft_damping=0.6, dyno_inertia=0.50, dyno_damping=0.02,
                      kp=35.0, ki=210.0),
    )
    return TestCellEngine(
        name="four-cylinder", spec=spec, rpm_range=(1000.0, 3800.0),
        full_load_rpm=(900.0, 1500.0, 2000.0, 2750.0, 4000.0), full_load_bmep=(11e5, 17e5, 19e5, 18e5, 14e5),
        air=AirPath(boost_max=1.6e5, spool_rpm=(1000.0, 1700.0), map_rpm=(1000.0, 3500.0), back_pressure=0.25e5),
        wheel=(60, 2, 84.0), cam_pulse_deg=650.0, pressure_cylinders=(1, 4),
        grid_rpm=(1000.0, 1800.0, 2600.0, 3400.0))


def v8() -> TestCellEngine:
    """A heavy-duty 16.4 l V8 diesel (130 × 154 mm), 90° between the banks, two connecting
    rods side by side on each of four throws, a cross-plane crank (throws at 0°, 270°,
    90°, 180°), firing order 1-5-4-2-6-3-7-8 (bank-by-bank numbering: 1–4 in bank A, 5–8 in
    bank B), even firing every 90°; 800–1900 RPM, a viscous-rubber damper at the front, a
    60−2 wheel, transducers in cylinders 1 (bank A) and 5 (bank B, the same throw), an
    asynchronous dyno. The data sheet's shaft has four throw nodes (7 nodes), the true
    shaft 17 (:func:`generic_true_shaft`). Its pistons are built with a 0.8 mm pin offset
    that the data sheet leaves out (``pin_offset`` 0: a realistic error). All values
    assumed (class of the 16-litre truck and marine V8s)."""
    spec = EngineSpec(
        name="V8 16.4 l diesel (test cell)", n_cyl=8, bore=0.130, stroke=0.154, conrod_length=0.255,
        compression_ratio=17.5, bank_angle_deg=90.0, cylinders_per_throw=2, throw_angles_deg=(0.0, 270.0, 90.0, 180.0),
        firing_order=(1, 5, 4, 2, 6, 3, 7, 8), tdc_deg=(), m_piston=4.4, m_rod=3.9, rod_cg_to_big_end=0.080,
        crankshaft_inertia=0.50, damper_inertia=0.12, front_inertia=0.07, flywheel_inertia=2.6,
        stiffness=(0.35e6, 4.5e6, 3.2e6, 3.2e6, 3.2e6, 6.0e6), relative_damping=(230.0, 4.0, 4.0, 4.0, 4.0, 4.0),
        absolute_damping=(0.0, 0.05, 0.22, 0.22, 0.22, 0.22, 0.10),
        load=LoadSide(coupling_stiffness=1.2e4, coupling_damping=22.0, coupling_inertia=0.35, shaft_stiffness=3.0e5,
                      shaft_damping=5.0, dyno_inertia=4.2, dyno_damping=0.35, kp=290.0, ki=1750.0),
    )
    return TestCellEngine(
        name="v8", spec=spec, rpm_range=(800.0, 1900.0),
        full_load_rpm=(600.0, 1000.0, 1300.0, 1600.0, 2100.0), full_load_bmep=(14e5, 24e5, 24e5, 21e5, 15e5),
        air=AirPath(boost_max=2.3e5, spool_rpm=(800.0, 1200.0), map_rpm=(800.0, 1900.0), back_pressure=0.30e5),
        wheel=(60, 2, 84.0), cam_pulse_deg=650.0, pressure_cylinders=(1, 5),
        grid_rpm=(800.0, 1170.0, 1530.0, 1900.0), true_pin_offset=0.0008)


def v6() -> TestCellEngine:
    """A 6.0 l V6 diesel (112 × 100 mm) with 90° between the banks and split crank pins: the
    bank-B pin of each of the three throws (0°, 240°, 120°) trails its bank-A pin by 30°, so
    the engine fires evenly every 120° (firing order 1-4-2-5-3-6, bank-by-bank numbering);
    900–2500 RPM, a rubber damper, a 60−2 wheel, transducers in cylinders 1 and 4, an
    asynchronous dyno. Data sheet 6 nodes, true shaft 15. A 0.9 mm piston-pin offset,
    stated on the data sheet (``pin_offset``). All values assumed (class of the
    off-highway and medium-duty V6 diesels)."""
    spec = EngineSpec(
        name="V6 6.0 l diesel (test cell)", n_cyl=6, bore=0.112, stroke=0.100, conrod_length=0.185,
        compression_ratio=17.0, bank_angle_deg=90.0, cylinders_per_throw=2, split_pin_deg=30.0, pin_offset=0.0009,
        throw_angles_deg=(0.0, 240.0, 120.0), firing_order=(1, 4, 2, 5, 3, 6), tdc_deg=(),
        m_piston=1.9, m_rod=1.7, rod_cg_to_big_end=0.058, crankshaft_inertia=0.11, damper_inertia=0.04,
        front_inertia=0.02, flywheel_inertia=0.95,
        stiffness=(0.15e6, 2.2e6, 1.6e6, 1.6e6, 3.0e6), relative_damping=(90.0, 2.0, 2.0, 2.0, 2.0),
        absolute_damping=(0.0, 0.02, 0.08, 0.08, 0.08, 0.05),
        auxiliaries=AuxiliaryParameters(
            alternator_torque_crank=3.0, ac_torque_crank=1.0, coolant=(0.5, 8e-4, 6e-7), fan=(1.0, 0.0, 7e-6),
            oil_pump_volume=0.03, air=(0.01, 5e-6, 1e-9), fuel_pump_mean_torque=4.0, fuel_pump_amplitude=5.0,
            fuel_pump_pulses_per_rev=3, camshaft_mean_torque=3.0, camshaft_amplitude=12.0,
            air_compressor_amplitude=2.0, hydraulic_torque_crank=1.5),
        load=LoadSide(coupling_stiffness=5.0e3, coupling_damping=10.0, coupling_inertia=0.15, shaft_stiffness=1.5e5,
                      shaft_damping=2.5, dyno_inertia=1.8, dyno_damping=0.10, kp=120.0, ki=720.0),
    )
    return TestCellEngine(
        name="v6", spec=spec, rpm_range=(900.0, 2500.0),
        full_load_rpm=(700.0, 1200.0, 1600.0, 2000.0, 2700.0), full_load_bmep=(12e5, 20e5, 20e5, 18e5, 14e5),
        air=AirPath(boost_max=1.9e5, spool_rpm=(900.0, 1400.0), map_rpm=(900.0, 2500.0), back_pressure=0.28e5),
        wheel=(60, 2, 84.0), cam_pulse_deg=650.0, pressure_cylinders=(1, 4),
        grid_rpm=(900.0, 1430.0, 1970.0, 2500.0))


def spark_four() -> TestCellEngine:
    """A naturally aspirated 2.0 l inline-four gasoline engine (86 × 86 mm, compression
    ratio 10.5), spark-ignited (``ignition="spark"``) and throttled: the intake manifold
    sits at 0.22 bar at zero load rising linearly to 0.97 bar at wide-open throttle
    (0.41 bar at 25 % load, :class:`~vsensor.testcell.combustion.AirPath`
    ``throttle_min``); one premixed Wiebe burn of 26–39° with CA50 7–13° after TDC
    (:func:`vsensor.testcell.combustion.operating_conditions`). Firing order 1-3-4-2,
    1000–5000 RPM, a rubber damper, a 60−2 wheel, transducers in cylinders 1 and 4, an
    asynchronous dyno. Light pistons and rods (0.33 / 0.42 kg). All values assumed (class of
    the 2-litre passenger-car gasoline engines)."""
    spec = EngineSpec(
        name="inline-four 2.0 l gasoline (test cell)", n_cyl=4, bore=0.086, stroke=0.086,
        conrod_length=0.143, compression_ratio=10.5, firing_order=(1, 3, 4, 2),
        tdc_deg=(0.0, 540.0, 180.0, 360.0), m_piston=0.33, m_rod=0.42, rod_cg_to_big_end=0.040,
        crankshaft_inertia=0.020, damper_inertia=0.008, front_inertia=0.004, flywheel_inertia=0.12,
        stiffness=(0.10e6, 1.0e6, 0.80e6, 0.80e6, 0.80e6, 1.4e6),
        relative_damping=(50.0, 1.2, 1.2, 1.2, 1.2, 1.2), absolute_damping=(0.0, 0.01, 0.02, 0.02, 0.02, 0.02, 0.02),
        friction=_heywood_friction(), ignition="spark",
        auxiliaries=AuxiliaryParameters(
            alternator_torque_crank=1.5, alternator_current=0.0, ac_torque_crank=0.0, coolant=(0.3, 3e-4, 1e-7),
            fan=(0.0, 0.0, 0.0), oil_pump_volume=0.008, oil_pump_dp=(1.5, 4e-4, -4e-8),
            air=(0.0, 0.0, 0.0), fuel_pump_mean_torque=0.5, fuel_pump_amplitude=0.8, fuel_pump_pulses_per_rev=2,
            camshaft_mean_torque=1.0, camshaft_amplitude=3.0, camshaft_pulses_per_cam_rev=8,
            air_compressor_amplitude=0.0, hydraulic_torque_crank=0.0),
        load=LoadSide(coupling_stiffness=1200.0, coupling_damping=2.0, coupling_inertia=0.04,
                      shaft_stiffness=5.0e4, shaft_damping=0.5, dyno_inertia=0.40, dyno_damping=0.02,
                      kp=30.0, ki=180.0),
    )
    return TestCellEngine(
        name="spark-four", spec=spec, rpm_range=(1000.0, 5000.0),
        full_load_rpm=(900.0, 2000.0, 3000.0, 4000.0, 5200.0), full_load_bmep=(9.5e5, 10.8e5, 11.5e5, 11.2e5, 10.0e5),
        air=AirPath(boost_max=0.0, spool_rpm=(1000.0, 2000.0), map_rpm=(1000.0, 5000.0), back_pressure=0.25e5,
                    throttle_min=0.22e5, wot_pressure=0.97e5),
        wheel=(60, 2, 84.0), cam_pulse_deg=650.0, pressure_cylinders=(1, 4),
        grid_rpm=(1500.0, 2500.0, 3500.0, 4500.0))


#: The preset test-cell engines by name.
PRESETS = {"single-cylinder": single_cylinder, "four-cylinder": four_cylinder, "v8": v8, "v6": v6,
           "spark-four": spark_four}


def engine_from_file(path_or_file, **overrides) -> TestCellEngine:
    """A test-cell description of an engine file by the rules of :data:`DESCRIPTION_RULES`;
    ``overrides`` replace any field of :class:`TestCellEngine`."""
    ef = path_or_file if isinstance(path_or_file, EngineFile) else load_engine_file(path_or_file)
    spec = ef.spec
    n = spec.n_cyl
    rated = max(1000.0, round(60.0 * 11.0 / (2.0 * spec.stroke), -2))
    lo = round(0.35 * rated, -1)
    turbo = n >= 3
    bmep = (13e5, 18e5, 18e5, 15e5) if turbo else (6.5e5, 7.5e5, 7.5e5, 7.0e5)
    fl_rpm = (0.3 * rated, 0.55 * rated, 0.7 * rated, 1.05 * rated)
    if spec.load is None:
        j_e = float(spec.rotating_inertia + n * spec.m_osc * spec.crank_radius**2 / 2)
        j_d = 2.0 * j_e
        f_c = 0.3 * (n / 2.0) * lo / 60.0
        j_red = j_e * j_d / (j_e + j_d)
        k_c = j_red * (2 * math.pi * f_c) ** 2
        spec = spec.replace(load=LoadSide(
            coupling_stiffness=k_c, coupling_damping=0.16 * math.sqrt(k_c * j_red), coupling_inertia=0.1 * j_d,
            shaft_stiffness=30.0 * k_c, shaft_damping=0.05 * math.sqrt(30 * k_c * 0.1 * j_d),
            dyno_inertia=j_d, dyno_damping=0.0, kp=70.0 * j_d, ki=420.0 * j_d))
    desc = dict(
        name=spec.name, spec=spec, rpm_range=(lo, rated), full_load_rpm=fl_rpm, full_load_bmep=bmep,
        air=AirPath(boost_max=1.6e5 if turbo else 0.0, spool_rpm=(0.35 * rated, 0.52 * rated),
                    map_rpm=(0.35 * rated, 0.85 * rated), back_pressure=0.25e5 if turbo else 0.08e5),
        pressure_cylinders=(1,) if n == 1 else (1, n))
    desc.update(overrides)
    return TestCellEngine(**desc)


def testcell_engine(name_or_path) -> TestCellEngine:
    """A preset by name (``single-cylinder``, ``four-cylinder``, ``v8``, ``v6``, ``spark-four``; :data:`PRESETS`)
    or an engine file's description."""
    key = str(name_or_path)
    if key in PRESETS:
        return PRESETS[key]()
    if not Path(key).suffix.lower() in (".json", ".toml"):
        raise VsensorError(f"--engine {key!r}: not a preset ({', '.join(PRESETS)}) nor an engine file "
                           "(.json, .toml)")
    return engine_from_file(key)
