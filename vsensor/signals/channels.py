"""A bench file's pressure and per-cycle channels as the estimators use them, and what is
assumed in place of a channel the bench did not record.

The cylinder-pressure transducers are piezo-electric: their offset is unknown, so every
measured trace is pegged to the intake-manifold pressure around intake BDC
(:func:`vsensor.analysis.peg`; :func:`pegged_pressure` cycle by cycle,
:func:`bench_cycle_channels` on the cycle average, :class:`CycleChannels`).
:func:`cycle_channels` gives the per-cycle brake torque and oil temperature at any crank
angle (the load and friction inputs of the torque balance, thesis §2.2 and §4.1).

Partial channels: the manifold pressures, the brake torque and the temperatures may be
missing (empty arrays). :func:`complete_channels` returns a copy of the bench with each
missing channel replaced by a documented assumption (:data:`SUBSTITUTES`) and
``meta["assumed_channels"]`` saying which assumption replaced what; every consumer
(separation, pressure pipeline, torque comparison) calls it and copies that record into
its result.

Crank only: :func:`crank_only` is the bench as the crank-angle sensor alone sees it — no
cylinder pressure, no transducer metadata, no phase an import took from a cylinder
pressure, and every substitute re-made without them (the brake torque is then not derived
from a measured IMEP). The combustion estimator runs on it whenever no transducer is fitted.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import numpy as np

from vsensor.analysis import imep, peg
from vsensor.conventions import PEGGING_WINDOW_DEG, average_plan
from vsensor.errors import DataError
from vsensor.models.torques import auxiliary_torque, friction_torque
from vsensor.spec import EngineSpec

__all__ = [
    "CycleChannels",
    "bench_cycle_channels",
    "bench_pressure",
    "pegged_pressure",
    "cycle_channels",
    "SUBSTITUTES",
    "complete_channels",
    "crank_only",
    "PRESSURE_PHASES",
    "default_reference_cylinder",
]


#: What replaces each missing channel (the text recorded in ``meta["assumed_channels"]``;
#: ``{p}``, ``{t}`` … are filled in with the values used).
SUBSTITUTES = {
    "intake_pressure": "intake pressure = {p:.6g} Pa constant: {why}",
    "exhaust_pressure": "exhaust pressure = the intake pressure ({p:.6g} Pa; no pumping loop)",
    "oil_temp_degC": "oil temperature = the friction model's reference {t:g} degC (no oil-temperature "
                     "correction of friction and auxiliaries)",
    "coolant_temp_degC": "coolant temperature not used by the estimators (nothing assumed)",
    "brake_torque": "brake torque = {T:.6g} N m from the torque balance: {why}",
}


@dataclass
class CycleChannels:
    """A bench file's pressure channels, cycle-averaged onto one 0–720° grid.

    Attributes
    ----------
    grid_deg : ndarray, shape (N,)
        Engine crank angle [deg].
    intake : ndarray, shape (N,)
        Intake-manifold pressure [Pa].
    exhaust : ndarray, shape (N,)
        Exhaust-manifold pressure [Pa].
    pressure : dict[int, ndarray]
        Measured cylinder pressure [Pa], pegged to the intake pressure
        (:func:`vsensor.analysis.peg`), keyed by cylinder number (1-based).
    intake_cycles : ndarray, shape (n_cycles, N), or None
        The intake pressure [Pa] of every averaged cycle (the mean's input), kept so that a
        per-cycle analysis need not resample the 0.1° channel again; None if not kept.
    pressure_cycles : dict[int, ndarray] or None
        Each measured cylinder's raw (unpegged) pressure [Pa] of every averaged cycle,
        shape (n_cycles, N), keyed by cylinder number; None if not kept.
    """

    grid_deg: np.ndarray
    intake: np.ndarray
    exhaust: np.ndarray
    pressure: dict
    intake_cycles: np.ndarray | None = None
    pressure_cycles: dict | None = None


def bench_cycle_channels(bench, grid_deg) -> CycleChannels:
    """Cycle-averaged bench channels: the manifold pressures and every measured cylinder
    pressure, pegged to the intake pressure (:func:`vsensor.analysis.peg`).

    Missing manifold pressures are first replaced by :func:`complete_channels`. Where the
    channels lie on the cycles is found once for all of them
    (:func:`vsensor.conventions.average_plan`); the exhaust pressure is averaged without a
    copy of its cycles.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    grid_deg : array_like, shape (N,)
        The 0–720° crank-angle grid [deg] (uniform, starting at 0).

    Returns
    -------
    CycleChannels
        Intake and exhaust pressure [Pa] and each measured cylinder's pegged pressure [Pa]
        on ``grid_deg``, with the per-cycle intake and raw cylinder pressures they average.
    """
    if not (len(bench.intake_pressure) and len(bench.exhaust_pressure)):
        bench = complete_channels(bench)
    spec = bench.spec
    plan = average_plan(bench.pressure_angle_deg, grid_deg)
    per_int = plan.take(bench.intake_pressure)
    p_int = per_int.mean(axis=0)
    p_exh = plan.mean(bench.exhaust_pressure)
    press, per_cyl = {}, {}
    for cyl, trace in bench.pressure.items():
        cyl = int(cyl)
        per_cyl[cyl] = plan.take(trace)
        press[cyl] = peg(per_cyl[cyl].mean(axis=0), grid_deg, p_int, tdc_deg=spec.tdc_deg[cyl - 1])
    return CycleChannels(np.asarray(grid_deg, dtype=float), p_int, p_exh, press, per_int, per_cyl)


# ----------------------------------------------------------------------------- pressures
def bench_pressure(bench, cylinder: int) -> np.ndarray:
    """The bench's measured pressure of one cylinder, raw (with the transducer's offset).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    cylinder : int
        Cylinder number (1-based).

    Returns
    -------
    ndarray, shape (N,)
        Pressure [Pa] at ``bench.pressure_angle_deg``.

    Raises
    ------
    vsensor.errors.DataError
        The cylinder's pressure was not recorded.
    """
    for key, trace in bench.pressure.items():
        if int(key) == int(cylinder):
            return np.asarray(trace, dtype=float)
    raise DataError(bench.path or "bench", f"pressure[{cylinder}]",
                    f"not recorded (the bench has cylinders {sorted(int(k) for k in bench.pressure)})")


def pegged_pressure(bench, cylinder: int, spec: EngineSpec | None = None,
                    window_deg=PEGGING_WINDOW_DEG) -> np.ndarray:
    """Measured pressure of one cylinder pegged cycle by cycle to the intake manifold
    pressure around its intake BDC (:func:`vsensor.analysis.peg`; assumed procedure).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (a missing intake pressure is replaced by :func:`complete_channels`).
    cylinder : int
        Cylinder number (1-based).
    spec : vsensor.spec.EngineSpec, optional
        Engine (the cylinder's firing TDC); default ``bench.spec``.
    window_deg : (float, float)
        Own-angle pegging window [deg]; default
        :data:`vsensor.conventions.PEGGING_WINDOW_DEG`.

    Returns
    -------
    ndarray, shape (N,)
        Pegged pressure [Pa] at ``bench.pressure_angle_deg``.
    """
    spec = spec or bench.spec
    if not len(bench.intake_pressure):
        bench = complete_channels(bench, spec)
    a = np.asarray(bench.pressure_angle_deg, dtype=float)
    p = bench_pressure(bench, cylinder)
    p_int = np.asarray(bench.intake_pressure, dtype=float)
    out = np.empty_like(p)
    k = np.floor(a / 720.0 + 1e-9).astype(int)
    for c in np.unique(k):
        m = k == c
        out[m] = peg(p[m], a[m], p_int[m], tdc_deg=spec.tdc_deg[cylinder - 1], window_deg=window_deg)
    return out


def cycle_channels(bench, theta_deg):
    """Brake torque and oil temperature of the cycle holding each crank angle (missing
    channels replaced by :func:`complete_channels`).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (one brake torque and oil temperature per cycle).
    theta_deg : array_like, shape (N,)
        Continuous crank angle [deg], 0 at the record's first cycle; angles beyond the
        record take its first or last cycle.

    Returns
    -------
    brake_torque : ndarray, shape (N,)
        Brake torque [N m].
    oil_temp_degC : ndarray, shape (N,)
        Oil temperature [°C].
    """
    if not (len(bench.brake_torque) and len(bench.oil_temp_degC)):
        bench = complete_channels(bench)
    th = np.asarray(theta_deg, dtype=float)
    n = len(bench.brake_torque)
    k = np.clip(np.floor(th / 720.0).astype(int), 0, n - 1)
    return np.asarray(bench.brake_torque, float)[k], np.asarray(bench.oil_temp_degC, float)[k]


def default_reference_cylinder(bench):
    """The cylinder whose transducer stands in for the others when none is asked for.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.

    Returns
    -------
    int or None
        6 if it is measured (the thesis's choice), else the lowest measured cylinder
        (1-based), else None (no transducer).
    """
    cyls = sorted(int(c) for c in bench.pressure)
    if not cyls:
        return None
    return 6 if 6 in cyls else cyls[0]


def complete_channels(bench, spec: EngineSpec | None = None):
    """A copy of ``bench`` with every missing optional channel replaced by the assumption of
    :data:`SUBSTITUTES`; ``meta["assumed_channels"]`` = {channel: assumption}.

    * intake pressure: the pegging reference the import used
      (``meta.sensors.pressure.peg_reference_pa``) or else the ambient pressure
      (``meta.ambient_pressure_pa``, else the spec's ``crankcase_pressure``);
    * exhaust pressure: the intake pressure;
    * oil temperature: the friction model's ``oil_reference_degC`` (no correction);
    * brake torque: the torque balance T_b = V_D·IMEP/(4π) − T_fric − T_aux
      (Eq. 4.1) with the measured cylinders' mean net IMEP standing for every cylinder,
      friction and auxiliaries from the spec's models; 0 N m (an unloaded engine) when no
      cylinder pressure is measured either.

    A complete bench, or one already completed, is returned unchanged (the same object).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    spec : vsensor.spec.EngineSpec, optional
        Engine (friction and auxiliary models, crankcase pressure); default ``bench.spec``.

    Returns
    -------
    vsensor.io.bench.BenchData
        The bench with every missing channel filled in: intake and exhaust pressure [Pa]
        per sample, oil temperature [°C] and brake torque [N m] per cycle, and (when
        something was replaced) ``meta["assumed_channels"]`` = {channel: assumption}.
    """
    spec = spec or bench.spec
    if isinstance(bench.meta.get("assumed_channels"), dict):
        return bench
    empty = [k for k in ("intake_pressure", "exhaust_pressure", "oil_temp_degC",
                         "coolant_temp_degC", "brake_torque") if np.asarray(getattr(bench, k)).size == 0]
    if not empty:
        return bench
    meta = copy.deepcopy(bench.meta)
    changes, notes = {}, {}
    n_grid = len(bench.pressure_angle_deg)
    n_cyc = bench.n_cycles
    if "intake_pressure" in empty:
        ref = ((meta.get("sensors") or {}).get("pressure") or {}).get("peg_reference_pa")
        if ref is not None:
            p, why = float(ref), "the pegging reference of the cylinder pressures at import"
        elif meta.get("ambient_pressure_pa") is not None:
            p, why = float(meta["ambient_pressure_pa"]), "ambient (meta ambient_pressure_pa; naturally aspirated)"
        else:
            p, why = float(spec.crankcase_pressure), "ambient = the spec's crankcase_pressure (naturally aspirated)"
        changes["intake_pressure"] = np.full(n_grid, p)
        notes["intake_pressure"] = SUBSTITUTES["intake_pressure"].format(p=p, why=why)
    p_int = changes.get("intake_pressure", np.asarray(bench.intake_pressure, float))
    if "exhaust_pressure" in empty:
        changes["exhaust_pressure"] = p_int.copy()
        notes["exhaust_pressure"] = SUBSTITUTES["exhaust_pressure"].format(p=float(np.mean(p_int)))
    if "oil_temp_degC" in empty:
        t = float(spec.friction.oil_reference_degC)
        changes["oil_temp_degC"] = np.full(n_cyc, t)
        notes["oil_temp_degC"] = SUBSTITUTES["oil_temp_degC"].format(t=t)
    if "coolant_temp_degC" in empty:
        notes["coolant_temp_degC"] = SUBSTITUTES["coolant_temp_degC"]
    if "brake_torque" in empty:
        oil = changes.get("oil_temp_degC", np.asarray(bench.oil_temp_degC, float))
        rpm = bench.rpm
        t_fric = float(friction_torque(rpm, float(np.mean(oil)), spec))
        t_aux = float(auxiliary_torque(rpm, float(np.mean(oil)), spec))
        if bench.pressure:
            grid = np.arange(0.0, 720.0, 0.5)
            tmp = dataclasses.replace(bench, intake_pressure=p_int,
                                      exhaust_pressure=changes.get("exhaust_pressure", bench.exhaust_pressure))
            ch = bench_cycle_channels(tmp, grid)
            imeps = {c: float(imep(p, grid, spec, tdc_deg=spec.tdc_deg[c - 1])) for c, p in ch.pressure.items()}
            imep_mean = float(np.mean(list(imeps.values())))
            T = spec.displacement * imep_mean / (4.0 * np.pi) - t_fric - t_aux
            why = (f"indicated torque of the measured cylinders' mean net IMEP {imep_mean / 1e5:.4g} bar "
                   f"(cylinders {sorted(imeps)}, all cylinders alike) - friction {t_fric:.4g} N m - "
                   f"auxiliaries {t_aux:.4g} N m (the spec's models at {rpm:.0f} RPM)")
        else:
            T = 0.0
            why = "no dynamometer torque and no cylinder pressure: an unloaded engine is assumed"
        changes["brake_torque"] = np.full(n_cyc, T)
        notes["brake_torque"] = SUBSTITUTES["brake_torque"].format(T=T, why=why)
    meta["assumed_channels"] = notes
    return dataclasses.replace(bench, meta=meta, **changes)


#: ``meta.sensors.inductive.phase_from`` values of an import that fixed the inductive
#: wheel's 720° phase with a cylinder pressure (:mod:`vsensor.io.raw`). A TDC reference
#: found from a motored pressure peak (the wheel's ``gap_end_deg``) is an engine
#: calibration and stays; the 720° phase taken with it is dropped.
PRESSURE_PHASES = ("pressure", "motored pressure peak")


def crank_only(bench, spec: EngineSpec | None = None):
    """The bench as the crank-angle sensor alone sees it: every recorded cylinder pressure
    and everything taken from one removed, the missing channels completed again.

    * ``pressure`` emptied, ``meta.sensors.pressure`` (the transducers' metadata, with the
      pegging reference of the import) removed;
    * an inductive wheel's first-edge angle that an import took from a cylinder pressure
      (``meta.sensors.inductive.phase_from`` in :data:`PRESSURE_PHASES`) removed: the
      720° phase then comes from the cam pulses or the speed's compression dip
      (:func:`vsensor.signals.cad.inductive_phase`);
    * every channel :func:`complete_channels` had substituted (``meta["assumed_channels"]``)
      emptied again and substituted anew, now without the cylinder pressures (a missing
      brake torque is then 0 N m, an unloaded engine, instead of the torque balance of a
      measured IMEP).

    ``meta["crank_only"]`` records what was removed. Applied to a bench without cylinder
    pressures it gives the same channels as :func:`complete_channels`, so a bench and the
    same bench with its pressure channels removed give the same crank-only bench.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording, completed or not (never modified).
    spec : vsensor.spec.EngineSpec, optional
        Engine (friction and auxiliary models, crankcase pressure [Pa]); default
        ``bench.spec``.

    Returns
    -------
    vsensor.io.bench.BenchData
        A copy: no cylinder pressure, every missing channel substituted (intake and exhaust
        pressure [Pa] per sample, oil temperature [°C] and brake torque [N m] per cycle)
        and ``meta["crank_only"]`` = ``{"removed_cylinders": [...], "removed_phase": str or
        None}``.
    """
    spec = spec or bench.spec
    meta = copy.deepcopy(bench.meta)
    sensors = meta.get("sensors") if isinstance(meta.get("sensors"), dict) else {}
    sensors.pop("pressure", None)
    removed_phase = None
    ind = sensors.get("inductive")
    if isinstance(ind, dict) and str(ind.get("phase_from", "")) in PRESSURE_PHASES \
            and ind.get("first_edge_deg") is not None:
        ind.pop("first_edge_deg")
        removed_phase = (f"the inductive wheel's first-edge angle phased at import from a cylinder "
                         f"pressure ({ind['phase_from']})")
    empty = {}
    assumed = meta.pop("assumed_channels", None)
    if isinstance(assumed, dict):  # substitutes made with the pressures: made anew without them
        for k in assumed:
            if k != "coolant_temp_degC":
                empty[k] = np.empty(0)
    meta["crank_only"] = {"removed_cylinders": sorted(int(c) for c in bench.pressure),
                          "removed_phase": removed_phase}
    out = dataclasses.replace(bench, meta=meta, pressure={}, **empty)
    done = complete_channels(out, spec)
    if "assumed_channels" not in done.meta:
        done.meta["assumed_channels"] = {}
    return done
