"""The test cell's true parameters: the engine as built and the bench around it.

Nothing in this module is known to the estimators. The engine that actually sits in the
test cell differs from the nominal :class:`~vsensor.spec.EngineSpec` (the data-sheet
values the estimators get) in values AND in structure: its true shaft
(:func:`~vsensor.testcell.parts.true_shaft`) is a 21-node network (silicone viscous damper
as a Maxwell element without static stiffness, main journals and crank pins, flange, rear
timing-gear train) where the data sheet has a 9-node chain, and the losses are the
distributed models of :mod:`vsensor.testcell.losses`, not the MEP polynomials.
:func:`true_engine` gives the as-built masses and auxiliaries, and a data-sheet-format
projection of the rest for comparison; :func:`datasheet_differences` tabulates how the data
sheet differs from the truth (for the book). The cell around the engine (dyno, coupling,
controller, auxiliary pulsations, temperatures, sensors) is
:class:`~vsensor.testcell.parts.TestCellParameters`.

The parts themselves (cell parameters, true shaft, true losses, wheel pitch errors) are
defined in :mod:`vsensor.testcell.parts`, which the driveline imports too, and are
re-exported here: ``from vsensor.testcell.truth import TestCellParameters`` keeps working.
:data:`TESTCELL_VERSION` is part of every cache key.

Every number here is **assumed** (the thesis gives none of them); the comments say why a
value is plausible. Units SI unless the name says otherwise (``_deg``, ``_degC``, ``_hz``,
``_bar``).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from vsensor.models.crankshaft import TorsionalModel
from vsensor.models.torques import friction_torque, torque_from_mep
from vsensor.spec import EngineSpec, FrictionCoefficients, dc13
from vsensor.testcell.driveline import Driveline
# The parts the driveline is built from live in vsensor.testcell.parts (so that the
# driveline and this module do not import each other); they are part of the truth and
# stay importable from here.
from vsensor.testcell.parts import (
    DAMPER_MAXWELL,
    INERTIA_DEVIATION,
    PIN_SHARE,
    WEB_SCATTER,
    WEB_STIFFNESS_FACTOR,
    ShaftElement,
    TestCellParameters,
    TrueShaft,
    as_built,
    true_losses,
    true_shaft,
    wheel_pitch_errors,
)

__all__ = [
    "true_engine",
    "datasheet_differences",
    "TestCellParameters",
    "TESTCELL_VERSION",
    "INERTIA_DEVIATION",
    "WEB_SCATTER",
    "WEB_STIFFNESS_FACTOR",
    "PIN_SHARE",
    "DAMPER_MAXWELL",
    "ShaftElement",
    "TrueShaft",
    "as_built",
    "true_shaft",
    "true_losses",
    "wheel_pitch_errors",
]

#: Version of the test-cell model; part of every cache key. Bump when the physics changes.
TESTCELL_VERSION = "2.1"

# Test-cell version history (physics): 1.3 — the estimators' nine-node chain with other
# values (sections +5 % ± 5 %, damper −12 % stiffness, ×2.25 damping) and the estimators'
# MEP friction ×1.1; 2.0 — the true shaft is a different STRUCTURE (:func:`~vsensor.testcell.parts.true_shaft`) and
# the losses a different MODEL (:mod:`vsensor.testcell.losses`); the first mode is kept at
# ~220 Hz damped (v1.3: 222 Hz), which reproduced the thesis's 1600-RPM ranking; 2.1 — the
# production wheel as a real one: a run-out (0.03 deg) and the edges beside its gap displaced
# by −0.2 and +0.35 pitch, which the estimators are not told (they learn them, or not).

@functools.lru_cache(maxsize=16)
def true_engine(nominal: EngineSpec) -> EngineSpec:
    """The engine as built in the test cell, written in the data-sheet format (an EngineSpec).

    Geometry (bore, stroke, rod, compression ratio, TDC angles) is the nominal one. Masses
    and auxiliaries deviate deterministically (see :func:`~vsensor.testcell.parts.as_built`); these ARE what the
    test cell simulates.

    The torsional and friction fields are only a *projection* of the truth onto the data
    sheet's nine-node, MEP-polynomial format, for comparison tables: the test cell does not
    simulate them. It simulates :func:`~vsensor.testcell.parts.true_shaft` (21 nodes, Maxwell viscous damper,
    gear train) and the losses of :mod:`vsensor.testcell.losses`. The projection:

    * inertias: damper = the viscous damper's ring; front = damper hub + nose; flywheel =
      flywheel + crank gear and flange + the crank-referred gear train; crankshaft as built;
    * ``stiffness[0]`` / ``relative_damping[0]``: the damper fluid's storage stiffness and
      loss / ω at the true first mode (its static stiffness is zero); the shaft sections:
      the static series equivalents of the true elements between the data sheet's node
      positions; section damping: series equivalents;
    * friction: least-squares fits of the true mean losses (90 °C oil, constant speed, no
      gas loading of the rings, 600–2300 RPM) as crank (bearings, seals), piston (skirt,
      ring tension) and valve-train MEP polynomials; the oil polynomial is the nominal one.
      The truth also has gas-loaded ring friction growing with load, a viscosity
      dependence on oil temperature, and crank-angle-resolved pulsations — none of which
      the format can hold.
    """
    built = as_built(nominal)
    try:
        return _project(nominal, built)
    except Exception:  # pragma: no cover - a non-six-cylinder spec without a true shaft projection
        return built


def _series(*x):
    return 1.0 / sum(1.0 / v for v in x)


def _project(nominal: EngineSpec, built: EngineSpec) -> EngineSpec:
    """Data-sheet-format projection of the true shaft and losses (see :func:`true_engine`)."""
    shaft = true_shaft(nominal)
    drive = Driveline(built, TestCellParameters(), shaft=shaft)
    n_cyl = built.n_cyl
    el = {e.name: e for e in shaft.elements}
    f1 = float(drive.engine_modes_hz()[1])
    k_d = complex(shaft.elements[0].dynamic_stiffness(f1))
    chains = [("hub joint", "nose", "web 1a")] + [(f"web {i}b", f"web {i + 1}a") for i in range(1, n_cyl)] \
        + [(f"web {n_cyl}b", "rear flange", "flywheel joint")]
    stiff = (k_d.real,) + tuple(_series(*(el[x].stiffness for x in ch)) for ch in chains)
    rel = (k_d.imag / (2 * math.pi * f1),) + tuple(_series(*(el[x].damping for x in ch)) for ch in chains)
    J = shaft.inertia
    gear_side = J[shaft.crank_gear] + J[shaft.idler] + J[shaft.camshaft] + J[shaft.pump_drive]
    # friction fits (no gas loading, 90 degC) per group, MEP [bar] vs RPM
    rpms = np.linspace(600.0, 2300.0, 18)
    groups = {"crank": ("main_bearings", "big_ends", "seals"), "piston": ("skirt", "ring_tension"),
              "valve": ("valve_train",)}
    conv = float(torque_from_mep(1.0, built))
    mep = {g: [] for g in groups}
    for n in rpms:
        _, _, parts = drive.mean_losses(float(n), 90.0, parts=True)
        for g, keys in groups.items():
            mep[g].append(sum(parts[k] for k in keys) / conv)
    fit = {g: tuple(float(c) for c in np.polyfit(rpms, mep[g], 2)[::-1]) for g in groups}
    fric = FrictionCoefficients(crank=fit["crank"], piston=fit["piston"], valve=fit["valve"],
                                oil=tuple(nominal.friction.oil),
                                oil_reference_degC=nominal.friction.oil_reference_degC)
    absd = tuple(float(c * 1.2) for c in nominal.absolute_damping)
    return built.replace(
        damper_inertia=J[shaft.ring],
        front_inertia=J[shaft.hub] + J[shaft.nose],
        flywheel_inertia=J[shaft.flywheel] + gear_side,
        stiffness=tuple(float(x) for x in stiff),
        relative_damping=tuple(float(x) for x in rel),
        absolute_damping=absd,
        friction=fric,
    )


# ============================================================================ data sheet vs truth
def datasheet_differences(nominal: EngineSpec | None = None, rpms=(800, 1200, 1600, 1900),
                          oil_degC: float = 90.0, cell: "TestCellParameters | None" = None) -> list[dict]:
    """How the nominal data sheet (what the estimators get) differs from the test cell's truth.

    Returns rows ``{"item", "data_sheet", "truth", "unit", "note"}`` (strings and numbers,
    ready for a table in the book): structure (nodes, damper, gear train, loss model),
    total inertia, the equivalent section stiffnesses, the first torsional modes (free
    engine, damped) and the mean losses at ``rpms`` [RPM] and ``oil_degC`` [°C] at
    constant speed without the gas loading of the rings (which needs the cylinder
    pressure: a working point's realised mean loss is in its truth file,
    ``meta["mean_losses"]``).
    """
    nominal = dc13() if nominal is None else nominal
    cell = TestCellParameters() if cell is None else cell
    true = true_engine(nominal)
    shaft = true_shaft(nominal)
    drive = Driveline(true, cell, shaft=shaft)
    nm = TorsionalModel(nominal).modes()
    f_nom = [float(x) for x in nm.frequencies_hz if x > 1.0][:3]
    f_true = [float(x) for x in drive.engine_modes_hz()[1:4]]
    z_true = drive.engine_damping_ratios()[1]
    rows = []

    def row(item, ds, tr, unit="", note=""):
        rows.append({"item": item, "data_sheet": ds, "truth": tr, "unit": unit, "note": note})

    row("torsional nodes", f"{len(nominal.node_names)} (damper, front, 6 throws, flywheel)",
        f"{len(shaft.names)} ({', '.join(shaft.names)})", "",
        "each throw a main journal and a crank pin; nose, flange, rear gear train as own nodes")
    row("damper", f"Kelvin–Voigt spring {nominal.stiffness[0]:.3g} N m/rad ∥ {nominal.relative_damping[0]:.0f} N m s/rad",
        "silicone fluid, generalised Maxwell " + ", ".join(f"(k {k:.3g}, c {c:.0f})" for k, c in DAMPER_MAXWELL)
        + "; static stiffness 0", "", "frequency-dependent stiffness and damping")
    k_dyn = shaft.elements[0].dynamic_stiffness(f_true[0])
    row("damper dynamic stiffness at the true first mode", f"{nominal.stiffness[0]:.3g} + i {2 * np.pi * f_true[0] * nominal.relative_damping[0]:.3g}",
        f"{k_dyn.real:.3g} + i {k_dyn.imag:.3g}", "N m/rad", f"at {f_true[0]:.0f} Hz")
    row("gear train", "none (valve train and pumps as mean torques at the flywheel)",
        "rear timing gears: crank gear → idler → camshaft (1/2) and pump drive (1/1), mesh stiffness "
        + ", ".join(f"{e.stiffness:.2g}" for e in shaft.elements if e.kind == "gear") + " N m/rad (crank-referred)")
    j_nom = float(np.sum(nominal.node_inertias))
    j_true = float(drive.J[: drive.n_engine].sum())
    row("total engine inertia (mean)", round(j_nom, 4), round(j_true, 4), "kg m^2", f"{100 * (j_true / j_nom - 1):+.1f} %")
    row("flywheel inertia", nominal.flywheel_inertia, round(shaft.inertia[shaft.flywheel], 4), "kg m^2",
        "crank gear and flange are separate nodes in the truth")
    # equivalent static pin-to-pin and end stiffnesses (springs in series along the shaft)
    el = {e.name: e for e in shaft.elements}
    n_cyl = nominal.n_cyl

    def series(*names):
        return 1.0 / sum(1.0 / el[x].stiffness for x in names)

    eq = [series("hub joint", "nose", "web 1a")]
    eq += [series(f"web {i}b", f"web {i + 1}a") for i in range(1, n_cyl)]
    eq += [series(f"web {n_cyl}b", "rear flange", "flywheel joint")]
    for k, (kn, kt) in enumerate(zip(nominal.stiffness[1:], eq)):
        row(f"section stiffness {nominal.node_names[k + 1]}–{nominal.node_names[k + 2]}", kn, round(kt, -3),
            "N m/rad", f"truth: static series equivalent, {100 * (kt / kn - 1):+.1f} %")
    row("first torsional mode", round(f_nom[0], 1), round(f_true[0], 1), "Hz",
        f"data sheet: undamped 9-DOF model; truth: damped free engine, ζ = {100 * z_true:.1f} %")
    row("second torsional mode", round(f_nom[1], 1), round(f_true[1], 1), "Hz", "truth: damper-ring mode, heavily damped")
    row("loss model", "FMEP = quadratic in speed per group (Eq. 4.2–4.4) + oil polynomial (Eq. 4.5), mean torque",
        "per-bearing Petroff shear ∝ μ(T_oil) ω, piston skirt ∝ μ|v|, rings ∝ √(μ|v|) and gas-loaded "
        "(∝ p_cyl, Stribeck), lobe-pulsed valve train on the camshaft, seals; instantaneous, per node",
        "", "vsensor.testcell.losses")
    for rpm in rpms:
        t_nom = float(friction_torque(rpm, oil_degC, nominal))
        t_true, _, parts = drive.mean_losses(rpm, oil_degC, parts=True)
        row(f"mean friction at {rpm} RPM (no gas loading)", round(t_nom, 1), round(t_true, 1), "N m",
            f"{t_true - t_nom:+.1f} N m; the gas-loaded rings add ~5 N m at 10 % load to ~11–16 N m at full load")
    return rows
