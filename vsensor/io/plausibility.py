"""Plausibility checks of a bench file, as an indicating system makes them (book chapter
"Data", section "Plausibility checks").

The loader's format checks (:mod:`vsensor.io.bench`) make sure a file *can* be read; the
checks here ask whether its values *can be right* for the engine the file describes:

* **errors** (:class:`~vsensor.errors.DataError`) — the data cannot be right: pressures in
  bar or MPa instead of Pa, a dead or inverted transducer, a time base off by orders of
  magnitude, sensor metadata that contradicts the edge pattern, an engine specification
  outside any engine, a brake torque no engine of this displacement makes;
* **warnings** (strings ``"<channel>: <problem>"``) — suspicious but possible: shown by
  ``vsensor check`` and recorded in an estimate's metadata (``warnings``).

Every range scales with the engine (:func:`engine_limits`): geometry as ratios (stroke to
bore, connecting rod to crank radius), masses with the bore cubed, inertias with the
engine's size (:func:`reference_inertia`), speeds by the mean piston speed, pressures and
mean effective pressures by the engine type (:func:`engine_type`: spark or compression
ignition, told by the compression ratio) and the compression peak. A 0.2 l single-cylinder
gasoline engine, a 2 l four-cylinder diesel and a 13 l heavy-duty diesel all pass without
warnings; a compression ratio of 10⁶, a 10 m bore, a 600 bar peak or an IMEP of −37 bar
do not.

:func:`check_bench` runs all of them on the validated arrays of a bench file;
:func:`require_processable` adds what the signal chain needs beyond a readable file
(``vsensor check``, ``torque`` and ``estimate`` call it, so what ``check`` accepts the others
can process).
"""

from __future__ import annotations

import math

import numpy as np

from vsensor.analysis import imep as net_imep
from vsensor.conventions import average_plan
from vsensor.errors import DataError, VsensorError
from vsensor.signals.wheel import Wheel, edge_angles_from_times, repair_edges
from vsensor.spec import EngineSpec

__all__ = [
    "LIMITS",
    "MIN_CYCLES",
    "SI_MAX_COMPRESSION_RATIO",
    "engine_type",
    "reference_inertia",
    "engine_limits",
    "check_imep",
    "check_bench",
    "check_spec",
    "require_processable",
]


#: Engine cycles the signal chain needs: the first and the last complete cycle of a record
#: are dropped (filter and spline edge effects), so at least one is left with 3.
MIN_CYCLES = 3

#: Compression ratios [-] up to this are taken as a spark-ignition engine, above it as a
#: compression-ignition one (gasoline 8 … 14, diesel 14.5 … 23); the engine description
#: states no fuel.
SI_MAX_COMPRESSION_RATIO = 14.5

#: The relative ranges of the plausibility checks: name -> (error_low, warn_low, warn_high,
#: error_high) of a quantity made dimensionless by the engine's size (the comment says by
#: what); :func:`engine_limits` turns them into absolute ranges for one engine. Outside the
#: error range a value cannot be right; outside the warning range it is unusual for that
#: engine.
LIMITS = {
    "compression_ratio": (2.0, 6.0, 25.0, 40.0),  # -
    "bore": (0.01, 0.025, 1.0, 1.2),  # m: the size itself
    "stroke_to_bore": (0.2, 0.5, 4.5, 8.0),  # stroke / bore
    "rod_to_crank": (1.2, 2.2, 6.0, 12.0),  # conrod_length / (stroke / 2)
    "mass_density": (30.0, 300.0, 5000.0, 50000.0),  # m_piston, m_rod / bore^3 [kg/m^3]
    "crankshaft_inertia": (1e-4, 0.05, 50.0, 1e4),  # / reference_inertia
    "damper_inertia": (1e-6, 1e-3, 50.0, 1e4),  # / reference_inertia
    "front_inertia": (1e-6, 1e-3, 50.0, 1e4),  # / reference_inertia
    "flywheel_inertia": (1e-3, 0.3, 500.0, 1e5),  # / reference_inertia
    "piston_speed": (0.1, 1.5, 25.0, 40.0),  # mean piston speed 2 S n / 60 [m/s] (setpoint, measured)
    "load": (0.0, 0.0, 1.05, 1.5),  # fraction of full load
    "pressure_swing": (0.1, 0.25, None, 600.0),  # peak - min: low x 1 bar x CR^1.3 (compression peak); high [bar]
    "manifold_pa": (None, None, 6e5, 2e6),  # mean manifold pressure [Pa]; low by engine type
    "mep_pa": (-15e5, -5e5, None, None),  # brake and indicated mean effective pressure [Pa]; high by type
    "temp_degC": (-60.0, -30.0, 150.0, 250.0),  # oil and coolant, degC
}

#: What depends on the engine type: peak-pressure swing warned above [Pa], manifold
#: pressure error and warning low [Pa], mean effective pressure warned and refused above
#: [Pa] (a turbocharged gasoline engine reaches 30 bar BMEP and 150 bar peak; a
#: heavy-duty diesel 35 bar and 250 bar; a throttled gasoline engine idles at 0.2–0.3 bar).
TYPE_LIMITS = {
    "spark-ignition": {"swing_warn_pa": 200e5, "manifold_pa": (5e3, 1.5e4), "mep_pa": (30e5, 45e5)},
    "compression-ignition": {"swing_warn_pa": 300e5, "manifold_pa": (2e4, 5e4), "mep_pa": (35e5, 60e5)},
}


def engine_type(spec: EngineSpec) -> str:
    """Spark or compression ignition, by the compression ratio
    (:data:`SI_MAX_COMPRESSION_RATIO`).

    Parameters
    ----------
    spec : EngineSpec
        The engine (compression ratio [-]).

    Returns
    -------
    str
        ``"spark-ignition"`` or ``"compression-ignition"``.
    """
    return "spark-ignition" if spec.compression_ratio <= SI_MAX_COMPRESSION_RATIO else "compression-ignition"


def reference_inertia(spec: EngineSpec) -> float:
    """The inertia [kg m²] whose kinetic energy at a mean piston speed of 10 m/s equals the
    indicated work of one cycle at 10 bar IMEP: ``2 V_D · 1e6 Pa / ω²`` with
    ``ω = π · 10 m/s / S``. A running engine's parts are of this order (the DC13's
    flywheel 3.3 of it, a single cylinder's about 50: it needs a heavier flywheel).

    Parameters
    ----------
    spec : EngineSpec
        The engine (displacement [m³], stroke [m]).

    Returns
    -------
    float
        The reference inertia [kg m²].
    """
    omega = math.pi * 10.0 / spec.stroke
    return 2.0 * spec.displacement * 1e6 / omega**2


def _scaled(lo_e, lo_w, hi_w, hi_e, f):
    return tuple(None if v is None else v * f for v in (lo_e, lo_w, hi_w, hi_e))


def engine_limits(spec: EngineSpec) -> dict:
    """The absolute ranges of the plausibility checks for one engine (:data:`LIMITS` scaled
    by its size and type).

    Parameters
    ----------
    spec : EngineSpec
        The engine (SI units).

    Returns
    -------
    dict
        Name -> ``(error_low, warn_low, warn_high, error_high)`` in the quantity's own unit:
        ``compression_ratio`` [-], ``bore``, ``stroke``, ``conrod_length`` [m], ``m_piston``,
        ``m_rod`` [kg], the four inertias [kg m²], ``rpm`` [RPM], ``load`` [-],
        ``peak_pressure_pa`` (the swing of a cylinder pressure) [Pa], ``manifold_pa`` [Pa],
        ``bmep_pa`` and ``imep_pa`` [Pa], ``temp_degC`` [°C].
    """
    kind = engine_type(spec)
    t = TYPE_LIMITS[kind]
    b, s = float(spec.bore), float(spec.stroke)
    j_ref = reference_inertia(spec)
    out = {"compression_ratio": LIMITS["compression_ratio"], "bore": LIMITS["bore"],
           "stroke": _scaled(*LIMITS["stroke_to_bore"], b),
           "conrod_length": _scaled(*LIMITS["rod_to_crank"], s / 2.0),
           "m_piston": _scaled(*LIMITS["mass_density"], b**3), "m_rod": _scaled(*LIMITS["mass_density"], b**3),
           "rpm": _scaled(*LIMITS["piston_speed"], 60.0 / (2.0 * s)),
           "load": LIMITS["load"], "temp_degC": LIMITS["temp_degC"]}
    for k in ("crankshaft_inertia", "damper_inertia", "front_inertia", "flywheel_inertia"):
        out[k] = _scaled(*LIMITS[k], j_ref)
    peak = 1e5 * max(float(spec.compression_ratio), 1.0) ** 1.3  # compression peak from 1 bar
    lo_e, lo_w, _, hi_e = LIMITS["pressure_swing"]
    out["peak_pressure_pa"] = (lo_e * peak, lo_w * peak, t["swing_warn_pa"], hi_e * 1e5)
    out["manifold_pa"] = (t["manifold_pa"][0], t["manifold_pa"][1], LIMITS["manifold_pa"][2], LIMITS["manifold_pa"][3])
    mep = (LIMITS["mep_pa"][0], LIMITS["mep_pa"][1], t["mep_pa"][0], t["mep_pa"][1])
    out["bmep_pa"] = out["imep_pa"] = mep
    return out


def _what(spec: EngineSpec) -> str:
    """The engine named in a warning: ``a 0.196 l/cylinder, 68 mm bore spark-ignition engine``."""
    return (f"a {spec.displacement_per_cylinder * 1e3:.3g} l/cylinder, {spec.bore * 1e3:.0f} mm bore "
            f"{engine_type(spec)} engine")


def _rng(value, name, label, file, channel, warnings, unit="", limits=None, spec=None):
    lo_e, lo_w, hi_w, hi_e = (limits or LIMITS)[name]
    u = f" {unit}" if unit else ""
    if not (lo_e <= value <= hi_e):
        raise DataError(file, channel, f"{label} {value:.6g}{u} cannot be right "
                                       f"(plausible {lo_e:.3g} .. {hi_e:.3g}{u})")
    if not (lo_w <= value <= hi_w):
        what = _what(spec) if spec is not None else "this engine"
        warnings.append(f"{channel}: {label} {value:.6g}{u} is unusual for {what} "
                        f"(typical {lo_w:.3g} .. {hi_w:.3g}{u})")


# ----------------------------------------------------------------------------- engine
def check_spec(spec, file="<spec>", channel="meta") -> list[str]:
    """Ranges of an :class:`~vsensor.spec.EngineSpec`: errors outside any engine, warnings
    outside what is usual for an engine of its size and type (:func:`engine_limits`).

    Parameters
    ----------
    spec : EngineSpec
        The engine (SI units).
    file, channel : str
        Named in messages.

    Returns
    -------
    list of str
        The warnings.
    """
    warnings: list[str] = []
    units = {"compression_ratio": "", "bore": "m", "stroke": "m", "conrod_length": "m", "m_piston": "kg",
             "m_rod": "kg", "crankshaft_inertia": "kg m^2", "damper_inertia": "kg m^2", "front_inertia": "kg m^2",
             "flywheel_inertia": "kg m^2"}
    # the size first: every other range scales with the bore and the stroke
    for name in ("compression_ratio", "bore"):
        _spec_range(spec, name, LIMITS[name], units[name], file, channel, warnings)
    if not (0.01 <= float(spec.stroke) <= 3.0):
        raise DataError(file, channel, f"'engine.stroke' = {float(spec.stroke):.6g} m cannot be right "
                                       "(plausible 0.01 .. 3 m)")
    lim = engine_limits(spec)
    for name in ("stroke", "conrod_length", "m_piston", "m_rod", "crankshaft_inertia", "damper_inertia",
                 "front_inertia", "flywheel_inertia"):
        _spec_range(spec, name, lim[name], units[name], file, channel, warnings)
    return warnings


def _spec_range(spec, name, limits, unit, file, channel, warnings) -> None:
    value = float(getattr(spec, name))
    lo_e, lo_w, hi_w, hi_e = limits
    u = f" {unit}" if unit else ""
    if not (lo_e <= value <= hi_e):
        raise DataError(file, channel, f"'engine.{name}' = {value:.6g}{u} cannot be right "
                                       f"(plausible {lo_e:.3g} .. {hi_e:.3g}{u})")
    if not (lo_w <= value <= hi_w):
        warnings.append(f"meta: 'engine.{name}' = {value:.6g}{u} is unusual for {_what(spec)} "
                        f"(typical {lo_w:.3g} .. {hi_w:.3g}{u})")


def check_imep(imep_pa, spec: EngineSpec, where: str, file="<estimate>", warnings=None, refuse: bool = True) -> list:
    """A net IMEP against what an engine of this type can make (:func:`engine_limits`,
    ``imep_pa``).

    Parameters
    ----------
    imep_pa : float
        The net indicated mean effective pressure [Pa].
    spec : EngineSpec
        The engine (its type by the compression ratio).
    where : str
        What the value is (the channel, or ``"cylinder 3"``), named in the message.
    file : str
        Named in an error.
    warnings : list of str, optional
        Appended to (and returned); default a new list.
    refuse : bool
        Raise for a value no engine makes; False: warn about it instead.

    Returns
    -------
    list of str
        The warnings.

    Raises
    ------
    DataError
        ``refuse`` and an IMEP outside any engine of this type.
    """
    warnings = [] if warnings is None else warnings
    lo_e, lo_w, hi_w, hi_e = engine_limits(spec)["imep_pa"]
    v = float(imep_pa)
    if not math.isfinite(v) or not (lo_e <= v <= hi_e):
        msg = (f"net IMEP {v / 1e5:.4g} bar cannot be right for {_what(spec)} "
               f"(plausible {lo_e / 1e5:.3g} .. {hi_e / 1e5:.3g} bar)")
        if refuse:
            raise DataError(file, where, msg)
        warnings.append(f"{where}: {msg}")
    elif not (lo_w <= v <= hi_w):
        warnings.append(f"{where}: net IMEP {v / 1e5:.4g} bar is unusual for {_what(spec)} "
                        f"(typical {lo_w / 1e5:.3g} .. {hi_w / 1e5:.3g} bar)")
    return warnings


# ----------------------------------------------------------------------------- helpers
def _sensor(meta, name) -> dict:
    s = meta.get("sensors", {}).get(name) if isinstance(meta.get("sensors"), dict) else None
    return s if isinstance(s, dict) else {}


def _number(d: dict, key, file, dotted):
    if d.get(key) is None:  # absent or null: not stated (e.g. an imported recording's clock)
        return None
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DataError(file, "meta", f"'{dotted}' must be a finite number, got {v!r}")
    return float(v)


def _measured_rpm(t: np.ndarray, edges_per_rev: float) -> float:
    return 60.0 * (t.size - 1) / edges_per_rev / (t[-1] - t[0])


def _clock_warning(t: np.ndarray, clock_hz: float, channel: str, warnings: list) -> None:
    """A counter clock far coarser than the metadata says: every stamp a multiple of 10
    ticks (or more) of the stated clock."""
    if t.size < 50 or clock_hz <= 0:
        return
    ticks = t[: 2000] * clock_hz
    if np.max(np.abs(ticks - np.round(ticks))) > 0.05:
        return  # not quantised to the stated clock (interpolated stamps): nothing to say
    for k in (1000, 100, 10):
        r = ticks / k
        if np.max(np.abs(r - np.round(r))) < 1e-3:
            warnings.append(f"{channel}: time stamps are multiples of {k} ticks of the "
                            f"{clock_hz:g} Hz clock in the metadata: the counter is at least "
                            f"{k}x coarser than stated")
            return


# ----------------------------------------------------------------------------- bench
def check_bench(arrays: dict, meta: dict, file) -> list[str]:
    """All plausibility checks of a bench file's validated channels (float arrays) and
    metadata.

    Parameters
    ----------
    arrays : dict[str, ndarray]
        The bench channels (times [s], pressures [Pa], torque [N m], temperatures [degC]).
    meta : dict
        The validated metadata (engine, setpoint, sensors).
    file : str or Path
        Named in messages.

    Returns
    -------
    list of str
        The warnings (what may be right but looks odd).

    Raises
    ------
    DataError
        What cannot be right, naming the file and the channel.
    """
    warnings: list[str] = []
    spec = EngineSpec.from_dict(meta["engine"])
    warnings += check_spec(spec, file)
    rpm = float(meta["setpoint"]["rpm"])
    load = float(meta["setpoint"]["load"])
    lim = engine_limits(spec)
    _rng(rpm, "rpm", "speed setpoint", file, "meta", warnings, "RPM", lim, spec)
    lo_e, lo_w, hi_w, hi_e = LIMITS["load"]
    if load > hi_e:
        raise DataError(file, "meta", f"'setpoint.load' = {load:g} cannot be right: it is a "
                                      f"fraction of full load (0.5 = 50 %), not percent")
    if load > hi_w:
        warnings.append(f"meta: 'setpoint.load' = {load:g} is above full load")

    # time base and speed: the optical disk against the setpoint and its own metadata
    opt = _sensor(meta, "optical")
    epr = float(opt.get("edges_per_rev", 720))
    t = arrays["optical_edge_times"]
    wheel_t, wheel_ch, wheel_epr = t, "optical_edge_times", epr
    if t.size < 2:  # the production wheel alone: its edges give the time base
        ind = _sensor(meta, "inductive")
        teeth, missing = ind.get("teeth", 60), ind.get("missing", 2)
        if isinstance(teeth, int) and isinstance(missing, int) and not isinstance(teeth, bool):
            wheel_t, wheel_ch, wheel_epr = arrays["inductive_edge_times"], "inductive_edge_times", float(teeth - missing)
    if wheel_t.size >= 2:
        _check_time_base(wheel_t, wheel_ch, wheel_epr, rpm, opt if wheel_ch == "optical_edge_times"
                         else _sensor(meta, "inductive"), file, warnings, spec)
    grid = arrays["pressure_angle_deg"]
    first = float(arrays["optical_first_edge_deg"])
    if t.size >= 2:
        _check_optical_cover(t, epr, first, grid, file)

    # the inductive wheel: its metadata against its edge pattern and the optical disk
    ind_t = arrays["inductive_edge_times"]
    cam = arrays["cam_pulse_times"]
    if ind_t.size:  # also on a bench with the production wheel alone
        _check_inductive(ind_t, t, first, epr, meta, file, warnings, cam)
    if cam.size and wheel_t.size >= 2:
        pulse = _number(_sensor(meta, "cam"), "pulse_deg", file, "sensors.cam.pulse_deg")
        if pulse is not None and not (0.0 <= pulse < 720.0):
            raise DataError(file, "meta", f"'sensors.cam.pulse_deg' = {pulse:g} must lie in "
                                          "[0, 720) deg")
        span = (wheel_t[-1] - wheel_t[0])
        if cam.size > 2 * span * rpm / 120.0 + 3:
            raise DataError(file, "cam_pulse_times", f"{cam.size} pulses in {span:.3g} s: more "
                            "than one per engine cycle")
    return _check_channels(arrays, grid, spec, file, warnings)


def _check_time_base(t, channel, epr, rpm, sensor, file, warnings, spec) -> None:
    """The wheel's edges against the speed setpoint, stationarity and the counter clock."""
    measured = _measured_rpm(t, epr)
    ratio = measured / rpm
    if not (0.55 <= ratio <= 1.8):
        hint = ""
        for f, what in ((1e3, "ms instead of s"), (1e-3, "s instead of ms"), (1e6, "µs instead of s")):
            if 0.8 <= ratio / f <= 1.25:
                hint = f" (time stamps in {what}?)"
        raise DataError(file, channel, f"the edges give {measured:.6g} RPM but the "
                        f"setpoint is {rpm:g} RPM at {epr:g} edges/rev: time base or "
                        f"{'sensors.optical.edges_per_rev' if channel.startswith('optical') else 'sensors.inductive.teeth/missing'!r} wrong{hint}")
    if abs(ratio - 1.0) > 0.05:
        warnings.append(f"{channel}: measured mean speed {measured:.1f} RPM is "
                        f"{(ratio - 1) * 100:+.1f} % off the setpoint {rpm:g} RPM")
    _rng(measured, "rpm", "measured speed", file, channel, warnings, "RPM", engine_limits(spec), spec)
    # stationarity: mean speed of whole engine cycles (about a tenth of the record, at least
    # one) at its start and its end. Whole cycles, not a tenth of the edges: a partial
    # revolution holds the production wheel's gap (three pitches taken for one) or not, and
    # catches a part of the firing pattern's speed swing (the four-cylinder rerun example's
    # 4-cycle record read +4.0 % from a stationary 2002 RPM); under two whole cycles: not judged.
    per_cycle = int(round(2.0 * epr))
    n_cyc = (t.size - 1) // per_cycle
    drift = 0.0
    if n_cyc >= 2:
        k = per_cycle * max(1, n_cyc // 10)
        r0 = _measured_rpm(t[:k + 1], epr)
        r1 = _measured_rpm(t[-k - 1:], epr)
        drift = (r1 - r0) / measured
    if abs(drift) > 0.03:
        warnings.append(f"{channel}: speed changes {drift * 100:+.1f} % over the record "
                        f"({r0:.0f} -> {r1:.0f} RPM): not a stationary working point")
    clock = _number(sensor, "clock_hz", file, f"sensors.{channel.split('_')[0]}.clock_hz")
    if clock:
        _clock_warning(t, clock, channel, warnings)


def _check_optical_cover(t, epr, first, grid, file) -> None:
    """The optical edges must cover the pressure grid, starting near the index angle."""
    if abs(first - grid[0]) > 360.0:
        raise DataError(file, "optical_first_edge_deg", f"{first:.6g} deg is more than one "
                        f"revolution from the pressure grid's start {grid[0]:.6g} deg")
    opt_end = first + (t.size - 1) * 360.0 / epr
    if opt_end < grid[-1] - 1.0 or first > grid[0] + 1.0:
        raise DataError(file, "optical_edge_times", f"the optical edges cover {first:.6g} .. "
                        f"{opt_end:.6g} deg but the pressure grid spans {grid[0]:.6g} .. "
                        f"{grid[-1]:.6g} deg")


def _check_channels(arrays, grid, spec, file, warnings) -> list[str]:
    """Pressures, per-cycle channels and temperatures (each only if recorded)."""
    lim = engine_limits(spec)
    # pressures: units, dead or inverted transducers; where their cycles lie found once for all
    keys = sorted(k for k in arrays if k.startswith("pressure_cyl"))
    try:
        plan = average_plan(grid, _IMEP_GRID) if keys else None
    except VsensorError:  # fewer cycles than the average needs: require_processable says so
        plan = None
    for key in keys:
        _check_cylinder_pressure(arrays[key], key, grid, spec, file, warnings, lim, plan)
    for key in ("intake_pressure", "exhaust_pressure"):
        p = arrays[key]
        if p.size == 0:
            continue
        mean = float(np.mean(p))
        lo_e, lo_w, hi_w, hi_e = lim["manifold_pa"]
        if mean < lo_e or mean > hi_e:
            unit = " (in bar or MPa instead of Pa?)" if abs(mean) < 100 else ""
            raise DataError(file, key, f"mean {mean:.6g} Pa cannot be a manifold pressure{unit}")
        if not (lo_w <= mean <= hi_w):
            warnings.append(f"{key}: mean {mean:.6g} Pa is unusual for a manifold pressure of {_what(spec)} "
                            f"(typical {lo_w:.3g} .. {hi_w:.3g} Pa)")

    # per-cycle channels against physics
    bt = arrays["brake_torque"]
    vd = spec.displacement
    bmep = bt * 4.0 * math.pi / vd
    i = int(np.argmax(np.abs(bmep))) if bmep.size else 0
    lo_e, lo_w, hi_w, hi_e = lim["bmep_pa"]
    if bmep.size and not (lo_e <= bmep[i] <= hi_e):
        raise DataError(file, "brake_torque", f"{bt[i]:.6g} N m (cycle {i}) cannot be right for "
                        f"{vd * 1e3:.3g} l displacement (brake mean effective pressure "
                        f"{bmep[i] / 1e5:.4g} bar)")
    if bmep.size and not (lo_w <= bmep[i] <= hi_w):
        warnings.append(f"brake_torque: {bt[i]:.6g} N m is a brake mean effective pressure of "
                        f"{bmep[i] / 1e5:.3g} bar, unusual for {_what(spec)} (typical {lo_w / 1e5:.3g} .. "
                        f"{hi_w / 1e5:.3g} bar)")
    for key in ("oil_temp_degC", "coolant_temp_degC"):
        v = arrays[key]
        if v.size == 0:
            continue
        lo_e, lo_w, hi_w, hi_e = LIMITS["temp_degC"]
        j = int(np.argmax(np.abs(v - 60.0)))
        if not (lo_e <= v[j] <= hi_e):
            hint = " (kelvin instead of degC?)" if 230 <= v[j] <= 520 else ""
            raise DataError(file, key, f"{v[j]:.6g} degC cannot be right{hint}")
        if not (lo_w <= v[j] <= hi_w):
            warnings.append(f"{key}: {v[j]:.6g} degC is unusual")
    return warnings


#: The 0–720° grid [deg] of the cycle average whose net IMEP is checked.
_IMEP_GRID = np.arange(0.0, 720.0, 0.5)


def _check_cylinder_pressure(p, key, grid, spec, file, warnings, lim, plan=None) -> None:
    """One cylinder's pressure: units, a dead or inverted transducer, its swing against the
    engine's compression peak and type, its net IMEP (:func:`check_imep`) and the offset
    drift. ``plan``: the :func:`vsensor.conventions.average_plan` of ``grid`` on
    :data:`_IMEP_GRID` (None: no complete cycle to average)."""
    lo_e, lo_w, hi_w, hi_e = lim["peak_pressure_pa"]
    pmax = float(np.max(p))
    pmin = float(np.min(p))
    swing = pmax - pmin
    if swing == 0.0:
        raise DataError(file, key, f"constant {pmax:.6g} Pa: dead transducer (all "
                                   f"{'zero' if pmax == 0 else 'equal'})")
    if pmax <= 0.0:
        raise DataError(file, key, f"never positive (max {pmax:.6g} Pa): inverted or dead "
                                   "transducer")
    if swing < lo_e:
        unit = " (in bar or MPa instead of Pa?)" if swing < 1000.0 else ""
        raise DataError(file, key, f"swings only {swing:.6g} Pa over the record: no combustion "
                                   f"engine's cylinder pressure{unit}")
    if swing > hi_e:
        raise DataError(file, key, f"swings {swing:.6g} Pa: beyond any engine's peak pressure")
    if not (lo_w <= swing <= hi_w):
        warnings.append(f"{key}: swing {swing / 1e5:.4g} bar is unusual for a cylinder pressure of "
                        f"{_what(spec)} (typical {lo_w / 1e5:.3g} .. {hi_w / 1e5:.3g} bar)")
    n = p.size
    step = (grid[-1] - grid[0]) / (n - 1) if n > 1 else 0.1
    cyl = int(key[len("pressure_cyl"):])
    tdc = spec.tdc_deg[cyl - 1] if 1 <= cyl <= spec.n_cyl else 0.0
    # net IMEP of the cycle average (a constant transducer offset does not change it)
    mean = plan.mean(p) if plan is not None else None
    if mean is not None and np.all(np.isfinite(mean)):
        check_imep(float(net_imep(mean, _IMEP_GRID, spec, tdc_deg=tdc)), spec, key, file, warnings)
    # offset drift: the pressure at the start of compression (own angle -180 deg) per cycle
    k0 = math.ceil((grid[0] - tdc + 180.0) / 720.0)
    k = np.arange(k0, max(k0, math.floor((grid[-1] - tdc + 180.0) / 720.0) + 2))
    ang = tdc - 180.0 + 720.0 * k
    ang = ang[ang <= grid[-1]]
    if ang.size >= 3 and step > 0:
        idx = np.clip(np.round((ang - grid[0]) / step).astype(int), 0, n - 1)
        w = max(1, int(round(10.0 / step)))
        inner = (idx >= w) & (idx + w < n)  # whole windows: one median over all of them
        lows = np.empty(idx.size)
        if inner.any():
            lows[inner] = _window_medians(p[idx[inner, None] + np.arange(-w, w + 1)], w)
        for j in np.flatnonzero(~inner):
            lows[j] = np.median(p[max(0, idx[j] - w): idx[j] + w + 1])
        trend = np.polyfit(np.arange(lows.size), lows, 1)[0] * (lows.size - 1)
        if abs(trend) > 0.3e5:
            warnings.append(f"{key}: transducer offset drifts {trend / 1e5:+.2f} bar over the "
                            "record (pegging per cycle needed)")


# ----------------------------------------------------------------------------- inductive
def _check_inductive(ind_t, opt_t, first_deg, epr, meta, file, warnings, cam=None) -> None:
    """The inductive wheel's metadata (teeth, missing teeth, gap position, clock) against its
    edge pattern; against the optical disk where one is recorded, else the gap position
    against the cam pulses (:func:`_check_gap_against_cam`)."""
    ind = _sensor(meta, "inductive")
    teeth = ind.get("teeth")
    missing = ind.get("missing")
    for name, v in (("teeth", teeth), ("missing", missing)):
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int):
            raise DataError(file, "meta", f"'sensors.inductive.{name}' must be an integer, got {v!r}")
    if teeth is None or missing is None:
        return
    if not (3 <= teeth <= 1000) or not (0 <= missing <= teeth - 2):
        raise DataError(file, "meta", f"'sensors.inductive' teeth={teeth}, missing={missing} "
                                      "is not a wheel (3..1000 teeth, fewer missing)")
    gap_end = _number(ind, "gap_end_deg", file, "sensors.inductive.gap_end_deg")
    if ind_t.size < 3 * teeth:
        return
    dt = np.diff(ind_t)
    nb = np.empty_like(dt)
    nb[1:-1] = 0.5 * (dt[:-2] + dt[2:])
    nb[0], nb[-1] = dt[1], dt[-2]
    r = dt / nb
    gaps = np.flatnonzero(r > 1.0 + 0.5 * missing) if missing else np.array([], int)
    per_rev = teeth - missing
    if not missing:
        big = np.flatnonzero(r > 2.0)
        if big.size >= 2 and big.size >= 0.5 * ind_t.size / teeth:
            raise DataError(file, "inductive_edge_times", f"the edges show a gap every "
                            f"{int(np.median(np.diff(big)))} edges (missing teeth), but the metadata "
                            f"says {teeth}-0 (no gap)")
    if missing:
        if gaps.size < 2:
            raise DataError(file, "inductive_edge_times", f"no repeating gap found, but the "
                            f"metadata says {missing} missing teeth of {teeth}")
        spacing = int(np.median(np.diff(gaps)))
        if spacing != per_rev:
            raise DataError(file, "inductive_edge_times", f"the gaps are {spacing} edges apart "
                            f"but the metadata says {teeth}-{missing} ({per_rev} edges/rev)")
        ratio = float(np.median(dt[gaps] / np.median(dt)))
        # a real wheel's edges beside the gap may sit up to about half a pitch off (learned as
        # tooth offsets): the gap is told from one tooth more or less by three quarters of a pitch
        if abs(ratio - (missing + 1)) > 0.75:
            raise DataError(file, "inductive_edge_times", f"the gap spans {ratio:.2f} pitches "
                            f"but the metadata says {missing} missing teeth ({missing + 1} pitches)")
        if gap_end is not None and opt_t.size <= 2 and cam is not None and cam.size:
            _check_gap_against_cam(ind_t, cam, teeth, missing, gap_end, meta, file, warnings)
        # the gap's position against the optical disk (same crank, exact angles)
        if gap_end is not None and opt_t.size > 2:
            te = ind_t[gaps + 1]
            te = te[(te > opt_t[0]) & (te < opt_t[-1])]
            inside = ind_t[(ind_t > opt_t[0]) & (ind_t < opt_t[-1])]
            if te.size and inside.size:
                pitch = 360.0 / teeth
                ang = first_deg + _edge_position(te, opt_t) * 360.0 / epr
                dev = ((ang - gap_end + 180.0) % 360.0) - 180.0
                # the wheel's frame from all its edges (a displaced edge beside the gap moves
                # only itself), the whole pitches from the first edge after the gap
                every = first_deg + _edge_position(inside, opt_t) * 360.0 / epr
                frame = float(np.median(((every - gap_end + 0.5 * pitch) % pitch) - 0.5 * pitch))
                d = frame + pitch * round((float(np.median(dev)) - frame) / pitch)
                if abs(d) > 0.5 * pitch:
                    raise DataError(file, "meta", f"'sensors.inductive.gap_end_deg' = {gap_end:g} "
                                    f"but the optical disk puts the first edge after the gap at "
                                    f"{(gap_end + d) % 360.0:.2f} deg")
                if abs(d) > 0.1 * pitch:
                    warnings.append(f"inductive_edge_times: the wheel's edges sit {d:+.2f} deg from "
                                    "where 'sensors.inductive.gap_end_deg' puts them")
    clock = _number(ind, "clock_hz", file, "sensors.inductive.clock_hz")
    if clock:
        _clock_warning(ind_t, clock, "inductive_edge_times", warnings)
    if opt_t.size < 2:
        return
    # both wheels record the same crank: their speeds must agree
    measured = 60.0 * (ind_t.size - 1) / per_rev / (ind_t[-1] - ind_t[0])
    opt_rpm = _measured_rpm(opt_t, epr)
    if not (0.8 <= measured / opt_rpm <= 1.25):
        raise DataError(file, "inductive_edge_times", f"the inductive edges give {measured:.6g} "
                        f"RPM, the optical {opt_rpm:.6g} RPM: time base or wheel metadata wrong")
    cover = (min(ind_t[-1], opt_t[-1]) - max(ind_t[0], opt_t[0])) / (ind_t[-1] - ind_t[0])
    if cover < 0.9:
        warnings.append(f"optical_edge_times: the optical edges cover {max(cover, 0) * 100:.0f} % "
                        "of the inductive record")


def _window_medians(windows, w: int) -> np.ndarray:
    """The median of each row of ``windows`` (rows of 2w + 1 finite samples): its middle
    value, by one partition (``np.median(windows, axis=1)``)."""
    return np.partition(windows, w, axis=1)[:, w]


def _edge_position(t, edges) -> np.ndarray:
    """Where the times ``t`` [s] fall between the increasing ``edges`` [s], in edges [-]
    (``np.interp(t, edges, np.arange(edges.size))``, by a search of the sorted edges, without
    the index array)."""
    j = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, edges.size - 2)
    e0 = edges[j]
    return j + (t - e0) / (edges[j + 1] - e0)


def _check_gap_against_cam(ind_t, cam, teeth, missing, gap_end, meta, file, warnings) -> None:
    """Without an optical disk: the crank angle the wheel (its gap at ``gap_end_deg``) gives
    the cam pulses against ``sensors.cam.pulse_deg``. The gap sits at a tooth, so a wrong
    ``gap_end_deg`` moves every angle by whole pitches: more than 1.5 pitches is an error,
    more than half a pitch a warning (a cam pulse is less exact than an optical disk)."""
    pulse = _number(_sensor(meta, "cam"), "pulse_deg", file, "sensors.cam.pulse_deg")
    if pulse is None or not (0.0 <= pulse < 720.0):
        return
    wheel = Wheel("inductive", int(teeth), int(missing), float(gap_end))
    t, steps, _ = repair_edges(ind_t, wheel, file=file, channel="inductive_edge_times")
    ang = edge_angles_from_times(t, wheel, cam_pulse_times=cam, cam_pulse_deg=pulse, file=file,
                                 channel="inductive_edge_times", steps=steps)
    tc = cam[(cam > t[0]) & (cam < t[-1])]
    if tc.size == 0:
        return
    dev = float(np.median(((np.degrees(np.interp(tc, t, ang)) - pulse + 360.0) % 720.0) - 360.0))
    pitch = 360.0 / teeth
    if abs(dev) > 1.5 * pitch:
        raise DataError(file, "meta", f"'sensors.inductive.gap_end_deg' = {gap_end:g} puts the cam "
                        f"pulses at {pulse + dev:.1f} deg, but 'sensors.cam.pulse_deg' says {pulse:g}: "
                        f"the gap is {round(-dev / pitch):+d} teeth from where the metadata says "
                        f"(gap_end_deg {(gap_end - dev) % 360.0:.1f}?), or pulse_deg is wrong")
    if abs(dev) > 0.5 * pitch:
        warnings.append(f"inductive_edge_times: the wheel puts the cam pulses {dev:+.1f} deg from "
                        "'sensors.cam.pulse_deg' (gap_end_deg or pulse_deg off by a tooth?)")


# ----------------------------------------------------------------------------- processing
def require_processable(bench, wheel=None) -> None:
    """What the signal chain needs beyond a valid file; raises :class:`~vsensor.errors.DataError`.

    At least :data:`MIN_CYCLES` engine cycles (the first and the last are dropped), and the
    edges of the wheel asked for (``None``: the optical disk if recorded, else the inductive
    wheel). The inductive wheel is phased over 720° by the cam pulses when there are any,
    else by the imported first-edge angle or the engine's own compression dip
    (:func:`vsensor.signals.cad.crank_torque`).

    Parameters
    ----------
    bench : BenchData
        A validated bench.
    wheel : {"optical", "inductive"}, optional
        The wheel the chain will use.

    Returns
    -------
    None
    """
    file = bench.path or "<memory>"
    if bench.n_cycles < MIN_CYCLES:
        raise DataError(file, "meta", f"'n_cycles' = {bench.n_cycles}: the signal chain needs at "
                                      f"least {MIN_CYCLES} engine cycles (the first and the last "
                                      "are dropped)")
    if wheel == "optical" and bench.optical_edge_times.size == 0:
        raise DataError(file, "optical_edge_times", "empty: this bench has no optical disk "
                                                   "(use --wheel inductive)")
    if (wheel == "inductive" or not isinstance(wheel, (str, type(None)))) \
            and bench.inductive_edge_times.size == 0:
        raise DataError(file, "inductive_edge_times", "empty: this bench has no inductive "
                                                     "wheel (use --wheel optical)")
