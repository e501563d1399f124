"""``vsensor import`` and ``vsensor identify``: a user's own recordings.

``vsensor import FILE --engine ENGINE -o OUT.npz [--format raw|edges|mdf] ...`` turns a
recording into the native bench format (:func:`vsensor.io.bench.save_bench`; never over an
existing file without ``--force``) with the user's engine file (JSON or TOML,
:mod:`vsensor.io.engine`):

* ``raw`` — text columns (CSV, TSV or whitespace; :func:`vsensor.io.tabular.read_columns`)
  of time [s], the sampled crank pickup voltage and optionally pressure transducer
  voltages and a cam sensor: edges, gap, firing revolution, TDC (a given gap position or
  a motored pressure peak), pressure scaled (``--gain``, ``--offset``), pegged and put
  on the 0.1° crank grid (:func:`vsensor.io.raw.import_raw`); the pickup's detection
  threshold is found from the signal unless ``--pickup-threshold FRACTION`` gives it (also
  for ``identify``);
* ``edges`` — a CSV of tooth edge times (:func:`vsensor.io.tabular.read_edge_times`), the
  firing revolution from a cam column or the engine's speed;
* ``mdf`` — an ASAM MDF4 file through ``asammdf`` with a channel map (``--map``,
  :mod:`vsensor.io.mdf`).

The format is sniffed by the table of readers (:mod:`vsensor.io.readers`): ``.mf4``/``.mdf``
→ mdf; a text file with one column (or an ``edge_time`` column and no pickup column) →
edges; other text columns → raw. The commands only parse their arguments: the import is
:func:`vsensor.io.read` (the library's entry point), the reading
:func:`vsensor.io.read_recording`, the engine :func:`vsensor.io.engine.load_engine`.

``vsensor identify FILE --engine ENGINE -o NEW_ENGINE (--rundown | --motored) ...`` reads
the same kinds of files and writes a *new* engine file (never over an input, nor over an
existing file without ``--force``); the engine file needs no inertia for it. From a
motored pressure trace: the polytropic exponent, the loss angle and the TDC offset, i.e.
the wheel's gap position (:func:`vsensor.calibration.rundown.fit_motored`), which
``vsensor import`` then uses. From an engine-off run-down with neither ``--inertia`` nor
``--friction-ref``: the inertia J_rot, the oscillating mass and the drag against speed
from the known compression torque of the unfired cylinders
(:func:`vsensor.calibration.unfired.identify_unfired`; it needs the gap in the engine
frame, ``--gap-end-deg`` or ``identified.wheel.gap_end_deg``; κ is the file's
``identified.motored.polytropic_exponent`` or the default, the intake pressure
``--intake-pressure`` or 1 atm); with one of them, the cycle-averaged fit
(:func:`vsensor.calibration.rundown.identify_rundown`). From 20 revolutions on, every mode
also learns the wheel's tooth offsets from the record's edges
(:func:`vsensor.calibration.teeth.learn_tooth_offsets`; ``identified.wheel``, the keys
``vsensor calibrate`` writes, applied by ``vsensor estimate --engine``; ``--no-learn-wheel``
skips it); a run-down's unfired fit uses them. Each identification prints and records
(``identified``) what it used and assumed, its windows, speed range, residual and 1-σ; a
fit the library refuses exits with status 2 and the library's message.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from vsensor.calibration.rundown import (
    CylinderGeometry,
    fit_motored,
    identify_rundown,
    rundown_curve,
    rundown_segment,
)
from vsensor.calibration.teeth import learn_tooth_offsets
from vsensor.calibration.unfired import identify_unfired
from vsensor.cli import check_number
from vsensor.cli.testcell import parse_load
from vsensor.errors import DataError, VsensorError
from vsensor.io.atomic import plan_outputs
from vsensor.io.bench import as_npz_path, load_bench, save_bench, summary
from vsensor.io.engine import engine_from_dict, load_engine, read_mapping, save_engine_file
from vsensor.io.raw import PhaseOptions, PickupOptions, PressureOptions, parse_wheel
from vsensor.io.readers import READERS, detect_format, read, read_recording
from vsensor.io.recording import Recording
from vsensor.signals.pickup import (
    DEFAULT_LOSS_ANGLE_DEG,
    decode_wheel,
    detect_edges,
    phase_from_cam,
    tdc_from_motored_peak,
)
from vsensor.signals.wheel import firing_revolution_from_speed, speed_phase_observable

__all__ = ["recording_from_args", "cmd_import", "cmd_identify", "register"]


# ----------------------------------------------------------------------------- reading
def _reader_options(args) -> tuple[str, dict]:
    """The format of ``args.file`` and the options of its reader, from the command line."""
    given = {"map": args.map, "time_col": args.time_col, "time_scale": args.time_scale,
             "pickup_col": args.pickup_col, "pickup_kind": args.pickup_kind, "edge_col": args.edge_col,
             "pressure_cols": args.pressure, "cam_col": args.cam_col, "angle_col": args.angle_col,
             "index_col": args.index_col, "intake_col": args.intake, "exhaust_col": args.exhaust,
             "torque_col": args.brake_torque}
    given = {k: v for k, v in given.items() if v is not None}
    fmt = detect_format(args.file, args.format, **given)
    if fmt == "bench":
        raise VsensorError(f"{args.file} is a bench file already (vsensor check it, or vsensor estimate it)")
    # an option the format does not take is refused, never silently dropped
    flags = {"pressure_cols": "--pressure", "cam_col": "--cam-col", "index_col": "--index-col",
             "intake_col": "--intake", "exhaust_col": "--exhaust", "torque_col": "--brake-torque",
             "edge_col": "--edge-col", "map": "--map"}
    unused = [flag for k, flag in flags.items() if k in given and k not in READERS[fmt].options]
    if unused:
        hint = " (an MDF file's channels are named in its --map)" if fmt == "mdf" else ""
        raise VsensorError(f"{args.file}: the {fmt} format takes no {', '.join(unused)}{hint}")
    return fmt, {k: v for k, v in given.items() if k in READERS[fmt].options}


def recording_from_args(args) -> Recording:
    """The recording named by ``args`` (see :func:`register`), read by
    :func:`vsensor.io.readers.read_recording`.

    Parameters
    ----------
    args : argparse.Namespace
        ``file``, ``format``, ``wheel`` and the reader options of :func:`register`.

    Returns
    -------
    Recording
    """
    fmt, opts = _reader_options(args)
    return read_recording(args.file, fmt, wheel=args.wheel, **opts)


# ----------------------------------------------------------------------------- import
def cmd_import(args) -> int:
    """Handler of ``vsensor import``."""
    out = as_npz_path(args.output)
    src = Path(args.file)
    plan = plan_outputs([out], inputs=[src, args.engine, getattr(args, "map", None)], force=args.force,
                        what="the bench file")  # the write rule of every output (vsensor.io.atomic)
    ef = load_engine(Path(args.engine))
    fmt, opts = _reader_options(args)
    bench = read(src, fmt, engine=str(args.engine), wheel=args.wheel, load=parse_load(args.load), rpm=args.rpm,
                 ambient=args.ambient,
                 phase=PhaseOptions(tdc_from=args.tdc_from, gap_end_deg=args.gap_end_deg,
                                    loss_angle_deg=args.loss_angle_deg, phase_from=args.phase_from,
                                    cam_pulse_deg=args.cam_pulse_deg, tdc_deg=args.tdc_deg),
                 pressure=PressureOptions(gain=args.gain, offset=args.offset, p_ref=args.p_ref),
                 pickup_threshold=getattr(args, "pickup_threshold", None), **opts)
    p = save_bench(bench, out, overwrite=plan)
    if not args.quiet:
        print(f"wrote {p}")
        print(summary(load_bench(p)))
        how = bench.meta["import"]["how"]
        print(f"  TDC: {how.get('tdc')}; firing revolution: {how.get('phase')}")
        if how.get("pickup"):
            print(f"  pickup: {how['pickup']}")
        if how.get("encoder"):
            print(f"  encoder: {how['encoder']}")
        if how.get("pegging"):
            print(f"  pegging: {how['pegging']}")
        for k, v in (how.get("channels") or {}).items():
            print(f"  {k.replace('_', ' ')}: {v}")
        for a in how.get("assumed", []):
            print(f"  assumed: {a}")
        if ef.defaulted:
            print(f"  engine {ef.source}: {len(ef.defaulted)} field(s) defaulted (vsensor check lists them)")
    return 0


# ----------------------------------------------------------------------------- identify
#: Fewest revolutions [-] of a record from which ``identify`` learns the wheel's tooth offsets.
LEARN_WHEEL_MIN_REVS = 20

#: Revolutions [-] per piece a run-down is cut into for the tooth learning. The run-down's
#: speed, and with it the size of the engine's own angle swing, changes too much over the
#: whole record for one record of :func:`vsensor.calibration.teeth.learn_tooth_offsets`
#: (its per-tooth variance then swamps every order: nothing is identified); pieces of six
#: revolutions are nearly stationary (measured on simulated run-downs with 0.05° rms tooth
#: errors: 24-25 of the 29 orders identified, the error of the offsets halved or better).
LEARN_CHUNK_REVS = 6

#: Inertia [kg m^2] put in for an engine file without one where only its layout (cylinders,
#: TDCs, geometry, masses) is read: none of those depends on it, and nothing of it is written.
_LAYOUT_INERTIA = 1.0e3


def _to_mep_bar_per_rpm(coef, spec_like_displacement: float) -> list:
    """T_f(ω) = Σ c_j ω^j [N m] → MEP = Σ k_j n^j [bar], n in RPM (Eq. 4.1 inverted)."""
    f = 4 * math.pi / spec_like_displacement / 1e5
    w = math.pi / 30.0
    return [float(c * f * w**j) for j, c in enumerate(coef)]


def _plain(obj):
    """``obj`` as plain JSON/TOML values: numpy scalars and arrays to numbers and lists,
    tuples to lists, dict entries that are None or not finite left out (TOML has no null)."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            v = _plain(v)
            if v is not None:
                out[str(k)] = v
        return out
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [("not determined" if x is None else x) for x in (_plain(v) for v in obj)]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _engine_layout(data: dict, source: str):
    """The engine file's cylinders, TDCs [deg], geometry [m] and masses [kg] as an
    EngineSpec, whether or not the file gives an inertia (``identify`` finds it)."""
    d = dict(data)
    if not d.get("preset") and "flywheel_inertia" not in d and "total_inertia" not in d:
        d["total_inertia"] = _LAYOUT_INERTIA
        return engine_from_dict(d, source, check=False).spec  # a placeholder inertia: no ranges on it
    return engine_from_dict(d, source).spec


def _file_wheel(ident: dict, wheel) -> dict:
    """The engine file's ``identified.wheel`` if it describes ``wheel`` (same N−M), else {}."""
    w = ident.get("wheel")
    if not isinstance(w, dict):
        return {}
    if (w.get("teeth"), w.get("missing")) not in ((wheel.positions_per_rev, wheel.missing), (None, None)):
        return {}
    return dict(w)


def _learn_wheel(t, wheel, tdc_deg, pieces: bool, file: str, channel: str):
    """Tooth offsets of ``wheel`` learned from its edge times ``t`` [s] (a run-down cut into
    pieces of :data:`LEARN_CHUNK_REVS` revolutions): ``(ToothCalibration or None, how)``."""
    revs = t.size / wheel.edges_per_rev
    if revs < LEARN_WHEEL_MIN_REVS:
        return None, (f"not learned: {revs:.1f} revolutions, at least {LEARN_WHEEL_MIN_REVS} needed "
                      "(vsensor calibrate learns it from bench files)")
    if pieces:
        n = LEARN_CHUNK_REVS * wheel.edges_per_rev
        cuts = list(range(0, t.size, n))
        if t.size - cuts[-1] < 0.75 * n:  # a short last piece joins the one before
            cuts = cuts[:-1]
        records = [t[a:b] for a, b in zip(cuts, cuts[1:] + [t.size])]
        how = (f"{revs:.1f} revolutions of the run-down in {len(records)} pieces of about "
               f"{LEARN_CHUNK_REVS} (its speed changes too much for one)")
    else:
        records = [t]
        how = f"{revs:.1f} revolutions, one record"
    try:
        cal = learn_tooth_offsets(records, wheel, tdc_deg, file=file, channel=channel)
    except VsensorError as e:
        return None, f"not learned: {e}"
    if pieces:
        cal.quality.append({"flag": "one_recording",
                            "detail": f"the {len(records)} pieces are of one run-down: the engine's motion "
                                      "beside each order is judged within it; records at other working "
                                      "points (vsensor calibrate) make the teeth surer"})
    return cal, how


def _gas_tdc_phase(rec, dec, tdc_deg, cam_pulse_deg, file, channel):
    """Shift [deg] (0 or 360) putting the firing revolution right, and how it was found."""
    if not speed_phase_observable(tdc_deg):
        return 0.0, ("not needed: the firing TDCs pair 360 deg apart, so the unfired gas torque "
                     "repeats every revolution")
    cam_times = rec.cam_pulses.values if rec.cam_pulses is not None else None
    if rec.cam is not None and rec.cam.time is not None:
        cam_times = detect_edges(rec.cam.time, rec.cam.values, kind="pulse", file=file, channel="cam").times
    if cam_times is not None and len(cam_times) and cam_pulse_deg is not None:
        return phase_from_cam(dec, cam_times, cam_pulse_deg), f"cam pulses at {cam_pulse_deg:g} deg"
    sh = firing_revolution_from_speed(dec.edge_times, dec.angle, tdc_deg, file=file, channel=channel)
    return sh, "from the speed's compression dip (assumed: no cam pulse)"


def _set_inertia(new: dict, layout, source: str, rotating: float | None = None,
                 mean: float | None = None) -> dict:
    """Write an identified inertia into the engine file's fields ``new`` (in place).

    ``total_inertia`` is the assembly's *mean* inertia (:mod:`vsensor.io.engine`: the file's
    crank-slider share, n_cyl·(m_osc/2 + m_rod,rot)·r², is taken off for the flywheel), so
    J_rot (``rotating``, what ``EngineSpec.rotating_inertia`` means) is written as
    J_rot + n_cyl·m_osc·r²/2 with the file's own m_osc; a cycle-mean J (``mean``) as it is.
    With the preset, ``flywheel_inertia`` takes the difference instead.

    Returns
    -------
    dict
        What was written and why (for ``identified``).
    """
    r = 0.5 * layout.stroke
    osc_mean = layout.n_cyl * 0.5 * layout.m_osc * r * r  # [kg m^2] the file's m_osc share
    if rotating is not None:
        total = float(rotating) + osc_mean
        meaning = (f"total_inertia = J_rot + n_cyl m_osc r^2/2 with the engine file's m_osc "
                   f"{layout.m_osc:.4g} kg, so that the engine's rotating_inertia is the identified J_rot")
    else:
        total = float(mean)
        meaning = "total_inertia = the run-down's cycle-mean inertia"
    if new.get("preset"):
        rest = layout.rotating_inertia - layout.flywheel_inertia + osc_mean
        fw = total - rest
        if not fw > 0:
            raise VsensorError(f"{source}: the identified inertia {total:.4g} kg m^2 is smaller than the "
                               f"preset's crank train without its flywheel ({rest:.4g} kg m^2)")
        new["flywheel_inertia"] = fw
        return {"flywheel_inertia": fw, "meaning": meaning.replace("total_inertia =", "flywheel_inertia from")}
    new.pop("flywheel_inertia", None)
    new["total_inertia"] = total
    return {"total_inertia": total, "meaning": meaning}


def _rundown_reference(args):
    """identify_rundown's reference from --inertia / --friction-ref, or None."""
    if args.inertia is not None:
        return {"inertia": args.inertia}
    if args.friction_ref is not None:
        try:
            rpm_ref, t_ref = (float(x) for x in args.friction_ref.split(","))
            if not (math.isfinite(rpm_ref) and rpm_ref > 0 and math.isfinite(t_ref) and t_ref > 0):
                raise ValueError
        except ValueError:
            raise VsensorError("--friction-ref RPM,TORQUE: a speed [RPM] and a friction torque [N m], both "
                               "> 0 (e.g. 1500,2.4)") from None
        return {"friction_ref": (rpm_ref * math.pi / 30, t_ref)}
    return None


def _identify_motored(args, rec, crank, edges, wheel, geom, layout) -> dict:
    """``--motored``: exponent, loss angle, TDC → the gap's place (identified.motored)."""
    if not rec.pressure:
        raise VsensorError("--motored needs a pressure channel (--pressure COL, or a map's pressure)")
    c, ch = next(iter(rec.pressure.items()))
    if not 1 <= c <= layout.n_cyl:
        raise VsensorError(f"--pressure cylinder {c} is not in 1..{layout.n_cyl} (engine file {args.engine})")
    pt = ch.time
    p = np.asarray(ch.values, float)
    if args.gain is not None:
        p = args.gain * p + args.offset
    dec = decode_wheel(edges, wheel, file=rec.source, channel=crank.name)
    inside = (pt >= dec.edge_times[0]) & (pt <= dec.edge_times[-1])
    th = np.degrees(np.interp(pt[inside], dec.edge_times, dec.angle))
    guess = tdc_from_motored_peak(th, p[inside], loss_angle_deg=DEFAULT_LOSS_ANGLE_DEG, file=rec.source)
    fit = fit_motored(th, p[inside], geom, tdc_guess_deg=guess, period_deg=720.0, file=rec.source,
                      channel=ch.name)
    tdc_c = float(layout.tdc_deg[c - 1])
    gap_end = float(np.mod(tdc_c - fit.tdc_deg, 360.0))
    cycles = (dec.angle[-1] - dec.angle[0]) / (4 * math.pi)
    return {"source": str(rec.source), "cylinder": c, "polytropic_exponent": fit.exponent,
            "loss_angle_deg": fit.loss_angle_deg, "n_compression": fit.n_compression,
            "n_expansion": fit.n_expansion, "rms_residual_pa": fit.rms_residual,
            "tdc_in_wheel_frame_deg": fit.tdc_deg, "gap_end_deg": gap_end, "cycles": float(cycles),
            "pressure_offset_pa": fit.pressure_offset,
            "used": {"pressure_channel": ch.name,
                     "pressure_scaling": (f"given: {args.gain:g} Pa/V, offset {args.offset:g} Pa"
                                          if args.gain is not None else "the channel taken as Pa"),
                     "tdc_guess_deg": float(guess),
                     "tdc_guess": f"pressure peak + the default loss angle {DEFAULT_LOSS_ANGLE_DEG:g} deg",
                     "window_deg": 40.0, "loss_model": "wall (Newton heat transfer, flat head assumed)",
                     "exponent_range": [1.1, 1.45], "firing_tdc_of_cylinder_deg": tdc_c},
            "samples": fit.samples,
            "sigma": {"tdc_deg": fit.tdc_sigma_deg, "gap_end_deg": fit.tdc_sigma_deg,
                      "polytropic_exponent": fit.exponent_sigma, "pressure_offset_pa": fit.offset_sigma_pa,
                      "meaning": "1-sigma from the fit's Jacobian and residual, widened for the residual's "
                                 "sample-to-sample correlation"}}


def _identify_rundown_reference(curve, ref, layout, new, src) -> dict:
    """The run-down with a known inertia or friction reference (identify_rundown)."""
    fit = identify_rundown(curve, **ref)
    out = {"method": "cycle-averaged run-down energy with a reference "
                     "(vsensor.calibration.rundown.identify_rundown)",
           "inertia_kg_m2": float(fit.inertia), "inertia_sigma_kg_m2": float(fit.inertia_sigma),
           "inertia_meaning": "cycle-mean inertia (J_rot plus the oscillating masses' mean share)",
           "scale_from": fit.reference,
           "friction_torque_coefficients_si": [float(c) for c in fit.coefficients],
           "friction_torque_coefficients_sigma_si": [float(c) for c in fit.coefficients_sigma],
           "speed_range_rpm": [float(w * 30 / math.pi) for w in fit.omega_range],
           "n_windows": int(fit.n_windows), "rms_residual_nm": float(fit.rms_residual),
           "used": dict(fit.used or {})}
    if "inertia" not in ref:
        out["written"] = _set_inertia(new, layout, src, mean=fit.inertia)
    elif new.get("preset") or "flywheel_inertia" in new or "total_inertia" in new:
        out["written"] = {"inertia": "given (--inertia): the engine file's inertia left as it was"}
    else:
        out["written"] = _set_inertia(new, layout, src, mean=fit.inertia)
        out["written"]["meaning"] = "total_inertia = the given --inertia (the engine file had none)"
    return out, fit.coefficients


def _identify_unfired_cli(args, rec, crank, edges, seg, wheel, gap, gap_from, geom, layout, data,
                          offsets, offsets_from, kappa, kappa_from, new, src) -> tuple:
    """The run-down with no inertia or friction reference (identify_unfired)."""
    if gap is None:
        raise DataError(rec.source, crank.name,
                        "the run-down without --inertia or --friction-ref needs the wheel's gap in the "
                        "engine frame: --gap-end-deg DEG (crank angle of the first edge after the gap, "
                        "cylinder 1 firing TDC = 0) or identified.wheel.gap_end_deg in the engine file "
                        "(vsensor identify --motored)")
    t = edges[seg]
    dec = decode_wheel(t, wheel.with_gap_end(gap), file=rec.source, channel=crank.name)
    sh, phase_how = _gas_tdc_phase(rec, dec, layout.tdc_deg, args.cam_pulse_deg, rec.source, crank.name)
    ang = dec.angle + math.radians(sh)
    if offsets is not None:
        ang = ang + np.radians(np.asarray(offsets, float))[dec.slot]
    fit = identify_unfired(dec.edge_times, geom, edge_angle=ang, intake_pressure=args.intake_pressure,
                           kappa=kappa, fit_kappa=args.fit_kappa,
                           crankcase_pressure=data.get("crankcase_pressure"),
                           file=rec.source, channel=crank.name)
    used = dict(fit.used)
    used["tdc_deg"] = [round(float(x), 6) for x in used.get("tdc_deg", [])]
    used.update({
        "geometry": f"the engine file {src} (bore, stroke, conrod_length, compression_ratio)",
        "kappa_source": (f"{kappa_from}; " if kappa is not None else "") + str(fit.used["kappa_source"]),
        "intake_pressure": ("given (--intake-pressure)" if args.intake_pressure is not None
                            else fit.used["intake_pressure"]),
        "gap_end_deg": float(gap), "gap_end_from": gap_from, "firing_revolution": phase_how,
        "tooth_offsets": offsets_from,
        "record": f"edges {seg.start}-{seg.stop} of {edges.size} ({t.size / wheel.edges_per_rev:.1f} "
                  f"revolutions, {t[0]:.4g}-{t[-1]:.4g} s): the engine-off coast above --min-rpm "
                  f"{args.min_rpm:g}",
    })
    sens = fit.kappa_sensitivity
    out = {"method": "compression torque of the unfired cylinders, no inertia or friction reference "
                     "(vsensor.calibration.unfired.identify_unfired)",
           "inertia_kg_m2": fit.inertia, "inertia_sigma_kg_m2": fit.inertia_sigma,
           "inertia_meaning": "J_rot: the angle-independent inertia, EngineSpec.rotating_inertia",
           "m_osc_kg": fit.m_osc, "m_osc_sigma_kg": fit.m_osc_sigma,
           "m_osc_meaning": "oscillating mass per cylinder (piston + the rod's oscillating share, Eq. 2.8)",
           "engine_file_m_osc_kg": layout.m_osc,
           "mean_inertia_kg_m2": fit.mean_inertia,
           "friction_torque_coefficients_si": [float(c) for c in fit.coefficients],
           "friction_torque_coefficients_sigma_si": [float(c) for c in fit.coefficients_sigma],
           "speed_range_rpm": [float(w * 30 / math.pi) for w in fit.omega_range],
           "n_windows": fit.n_windows, "window_deg": 720.0 / layout.n_cyl,
           "n_revolutions": fit.n_revolutions, "n_parameters": fit.n_parameters,
           "rms_residual_nm": fit.rms_residual, "relative_residual": fit.relative_residual,
           "gas_torque_amplitude_nm": fit.gas_torque_amplitude,
           "kappa": fit.kappa, "kappa_fitted": fit.kappa_fitted, "kappa_sigma": fit.kappa_sigma,
           "kappa_sensitivity": {"inertia_kg_m2_per_kappa": sens["inertia"],
                                 "m_osc_kg_per_kappa": sens["m_osc"],
                                 "friction_mid_nm_per_kappa": sens["friction_mid"]},
           "sigma": "statistical only: the assumed kappa and intake pressure are not in it "
                    "(J scales about with p_im; kappa_sensitivity gives the kappa part)",
           "used": used}
    layout, out["m_osc_written"] = _set_oscillating_mass(new, layout, fit.m_osc, fit.m_osc_sigma)
    out["written"] = _set_inertia(new, layout, src, rotating=fit.inertia)
    return out, fit.coefficients


#: Largest relative 1-σ [-] of an identified oscillating mass that ``identify`` writes into
#: the engine file (a less certain one is reported only).
M_OSC_MAX_REL_SIGMA = 0.25


def _set_oscillating_mass(new: dict, layout, m_osc: float, sigma: float):
    """Write an identified oscillating mass per cylinder [kg] into ``new`` (in place) as the
    piston mass that gives it with the file's rod (Eq. 2.8: m_osc = m_piston + m_rod l_osc/l),
    where it is certain enough (1-σ within :data:`M_OSC_MAX_REL_SIGMA`) and leaves a positive
    piston mass. Returns the engine layout with it and what was done (for ``identified``)."""
    share = layout.m_rod * layout.rod_cg_to_big_end / layout.conrod_length  # [kg] the rod's oscillating share
    m_piston = float(m_osc) - share
    if not (np.isfinite(m_osc) and np.isfinite(sigma) and sigma <= M_OSC_MAX_REL_SIGMA * abs(m_osc)):
        return layout, {"written": False, "why": f"1-sigma {sigma:.3g} kg is more than "
                                                  f"{100 * M_OSC_MAX_REL_SIGMA:.0f} % of {m_osc:.4g} kg: reported only"}
    if m_piston <= 0.0:
        return layout, {"written": False, "why": f"{m_osc:.4g} kg is less than the file's rod share "
                                                  f"{share:.4g} kg (m_rod l_osc/l): reported only"}
    new["m_piston"] = m_piston
    new["m_rod"] = layout.m_rod  # kept as it was (a defaulted rod mass would follow the piston's)
    return layout.replace(m_piston=m_piston), {
        "written": True, "m_piston_kg": m_piston,
        "meaning": f"m_piston = m_osc - m_rod l_osc/l with the file's rod share {share:.4g} kg (Eq. 2.8)"}


def _print_identified(report: dict, out: Path) -> None:
    """What each identification found, used and assumed, in a few lines."""
    print(f"wrote {out}")
    m = report.get("motored")
    if m:
        print(f"motored (cylinder {m['cylinder']}, {m['cycles']:.1f} cycles): polytropic exponent "
              f"{m['polytropic_exponent']:.3f}, loss angle {m['loss_angle_deg']:.2f} deg, gap end "
              f"{m['gap_end_deg']:.2f} deg; rms residual {m['rms_residual_pa']:.3g} Pa; 1-sigma {m['sigma']}")
        print("  used: " + "; ".join(f"{k} {v}" for k, v in m["used"].items()))
    r = report.get("rundown")
    if r:
        lo, hi = r["speed_range_rpm"]
        print(f"run-down: {r['method']}")
        print(f"  inertia {r['inertia_kg_m2']:.4g} +- {r['inertia_sigma_kg_m2']:.2g} kg m^2 "
              f"({r['inertia_meaning']})")
        if "m_osc_kg" in r:
            print(f"  oscillating mass {r['m_osc_kg']:.4g} +- {r['m_osc_sigma_kg']:.2g} kg per cylinder "
                  f"(engine file: {r['engine_file_m_osc_kg']:.4g} kg; recorded under identified only); "
                  f"cycle-mean inertia {r['mean_inertia_kg_m2']:.4g} kg m^2")
        coef = " + ".join(f"{c:.4g}{'' if j == 0 else ' w' if j == 1 else f' w^{j}'}"
                          for j, c in enumerate(r["friction_torque_coefficients_si"]))
        sig = ", ".join(f"{s:.2g}" for s in r["friction_torque_coefficients_sigma_si"])
        print(f"  drag T_f = {coef} N m (w in rad/s; 1-sigma {sig})")
        win = f"{r['n_windows']} windows"
        if "window_deg" in r:
            win += f" of {r['window_deg']:g} deg, {r['n_revolutions']:.1f} revolutions"
        res = f"rms residual {r['rms_residual_nm']:.3g} N m"
        if "relative_residual" in r:
            res += f" ({100 * r['relative_residual']:.2g} % of the gas-torque amplitude)"
        print(f"  {win}, {lo:.0f}-{hi:.0f} RPM; {res}")
        if "kappa_sensitivity" in r:
            print(f"  kappa {r['kappa']:.3f}: +0.01 moves J_rot by "
                  f"{r['kappa_sensitivity']['inertia_kg_m2_per_kappa'] * 0.01:+.3g} kg m^2; {r['sigma']}")
        print("  used: " + "; ".join(f"{k} {v}" for k, v in r["used"].items()))
        print("  written: " + "; ".join(f"{k} {v}" for k, v in r["written"].items()))
    if report.get("wheel_not_learned"):
        print(report["wheel_not_learned"])
    w = report.get("wheel")
    if w:
        if w.get("tooth_offsets_deg") is not None and w.get("learned"):
            offs = w["tooth_offsets_deg"]
            rms = math.sqrt(sum(x * x for x in offs) / len(offs))
            print(f"wheel {w['teeth']}-{w['missing']}: tooth offsets learned from {w['learned']}: rms "
                  f"{rms:.3f} deg, orders not identified {w['unidentified_orders']}")
            for q in w.get("quality", []):
                print("  quality: " + (f"{q['flag']}: {q['detail']}" if isinstance(q, dict) else str(q)))
        if w.get("gap_end_deg") is not None:
            print(f"  gap end {w['gap_end_deg']:.3f} deg ({w.get('gap_end_from', 'identified')})")


def cmd_identify(args) -> int:
    """Handler of ``vsensor identify``: identify what the recording tells and write it into a
    new engine file (never over an input).

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`register` (``identify``).

    Returns
    -------
    int
        0 (a refused fit raises :class:`~vsensor.errors.VsensorError`, exit status 2).
    """
    src_engine = Path(args.engine)
    out = Path(args.output)
    inputs = [src_engine, Path(args.file)] + ([Path(args.map)] if args.map else [])
    check_number(args.inertia, "--inertia", positive=True)
    check_number(args.intake_pressure, "--intake-pressure", positive=True)
    check_number(args.min_rpm, "--min-rpm", positive=True)
    plan = plan_outputs([out], inputs=inputs, force=args.force, what="the engine file")  # identify writes a new one
    if not (args.rundown or args.motored):
        raise VsensorError("say what to identify: --rundown (inertia, friction) and/or --motored "
                           "(polytropic exponent, TDC offset)")
    data = read_mapping(src_engine)
    src = str(src_engine)
    layout = _engine_layout(data, src)
    geom = CylinderGeometry(layout.bore, layout.stroke, layout.conrod_length, layout.compression_ratio,
                            tuple(float(x) for x in layout.tdc_deg))
    rec = recording_from_args(args)
    wheel = parse_wheel(args.wheel or "60-2", 0.0)
    crank = rec.crank
    if crank is None:
        raise DataError(rec.source, None, "no crank channel (pickup voltage or edge times)")
    if rec.pickup is None:
        edges = np.asarray(crank.values, float)
    else:
        pick = PickupOptions(kind=rec.pickup_kind, channel=crank.name,
                             threshold=getattr(args, "pickup_threshold", None))
        edges = detect_edges(crank.time, crank.values, file=rec.source, **pick.edge_options()).times
    new = dict(data)
    ident = dict(new.get("identified") or {})
    old_wheel = _file_wheel(ident, wheel)
    wheel_out = {"teeth": wheel.positions_per_rev, "missing": wheel.missing}
    for k in ("gap_end_deg", "gap_end_from", "tooth_offsets_deg", "sigma_deg", "unidentified_orders",
              "quality", "learned", "source"):
        if k in old_wheel:
            wheel_out[k] = old_wheel[k]
    if "gap_end_deg" in old_wheel and "gap_end_from" not in old_wheel:
        wheel_out["gap_end_from"] = f"identified before ({src})"
    report = {}
    if args.gap_end_deg is not None:
        wheel_out["gap_end_deg"] = float(args.gap_end_deg)
        wheel_out["gap_end_from"] = "given (--gap-end-deg)"
    if args.motored:
        ident["motored"] = _identify_motored(args, rec, crank, edges, wheel, geom, layout)
        report["motored"] = ident["motored"]
        if args.gap_end_deg is None:
            wheel_out["gap_end_deg"] = ident["motored"]["gap_end_deg"]
            wheel_out["gap_end_from"] = f"vsensor identify --motored ({rec.source})"
    seg = None
    if args.rundown:
        seg = rundown_segment(edges, wheel.edges_per_rev, min_speed=args.min_rpm * math.pi / 30,
                              file=rec.source, channel=crank.name)
    # the wheel's tooth errors, learned from the record's own edges
    cal = None
    not_learned = "not learned (--no-learn-wheel)" if args.no_learn_wheel else None
    if not args.no_learn_wheel:
        t_learn = edges[seg] if seg is not None else edges
        cal, how = _learn_wheel(t_learn, wheel, layout.tdc_deg, seg is not None, rec.source, crank.name)
        if cal is not None:
            wheel_out.update({
                "tooth_offsets_deg": [round(float(x), 6) for x in cal.offsets_deg],
                "sigma_deg": [round(float(x), 6) for x in cal.sigma_deg],
                "unidentified_orders": [int(o) for o in cal.unidentified_orders],
                "quality": [dict(q) for q in cal.quality], "learned": how, "source": str(rec.source)})
        else:
            not_learned = how
    if "tooth_offsets_deg" in wheel_out:
        offsets = wheel_out["tooth_offsets_deg"]
        offsets_from = (f"learned from this record ({wheel_out['learned']})" if cal is not None
                        else f"the engine file's identified.wheel ({src})")
    else:
        offsets, offsets_from = None, "none: nominal pitch (no learned wheel)"
    if args.rundown:
        ref = _rundown_reference(args)
        if ref is None:
            mot = ident.get("motored") if isinstance(ident.get("motored"), dict) else {}
            kappa = mot.get("polytropic_exponent")
            kappa_from = (f"identified.motored.polytropic_exponent ({mot.get('source', src)})"
                          if kappa is not None else None)
            res, coef = _identify_unfired_cli(
                args, rec, crank, edges, seg, wheel, wheel_out.get("gap_end_deg"),
                wheel_out.get("gap_end_from"), geom, layout, data, offsets, offsets_from,
                None if kappa is None else float(kappa), kappa_from, new, src)
        else:
            dec = decode_wheel(edges[seg], wheel, file=rec.source, channel=crank.name)
            curve = rundown_curve(dec.edge_times, dec.angle, min_speed=args.min_rpm * math.pi / 30,
                                  file=rec.source, channel=crank.name)
            res, coef = _identify_rundown_reference(curve, ref, layout, new, src)
        res = {"source": str(rec.source), **res}
        v_d = layout.n_cyl * layout.piston_area * layout.stroke
        mep = _to_mep_bar_per_rpm(list(coef) + [0.0] * (3 - len(coef)), v_d)
        fr = dict(new.get("friction") or {})
        fr.update(crank=mep[:3], piston=[0.0, 0.0, 0.0], valve=[0.0, 0.0, 0.0], oil=[0.0, 0.0, 0.0])
        new["friction"] = fr
        res["written"]["friction.crank"] = ("the drag as MEP [bar] vs RPM (motored drag: friction, pumping, "
                                            "compression losses of the engine off)")
        ident["rundown"] = res
        report["rundown"] = res
    if not_learned is not None:
        report["wheel_not_learned"] = f"wheel {wheel.positions_per_rev}-{wheel.missing}: tooth offsets {not_learned}"
    if len(wheel_out) > 2:
        wheel_out["note"] = ("gap_end_deg: crank angle of the first edge after the gap (cylinder 1 firing "
                             "TDC = 0), mod 360, used by vsensor import; tooth_offsets_deg: each tooth's angle "
                             "error [deg] (0 = first edge after the gap), applied by vsensor estimate --engine")
        ident["wheel"] = wheel_out
        report["wheel"] = wheel_out
    new["identified"] = ident
    new = _plain(new)
    wq = (new["identified"].get("wheel") or {}).get("quality")
    if out.suffix.lower() == ".toml" and wq:  # the TOML writer has no arrays of tables
        new["identified"]["wheel"]["quality"] = [f"{q['flag']}: {q['detail']}" if isinstance(q, dict) else q
                                                 for q in wq]
    has_inertia = bool(new.get("preset")) or "flywheel_inertia" in new or "total_inertia" in new
    ef = engine_from_dict(new, str(out)) if has_inertia else None
    if not has_inertia:
        _engine_layout(new, str(out))  # still a valid engine description
    save_engine_file(out, new, overwrite=plan)
    if not args.quiet:
        _print_identified(_plain(report), out)
        if ef is None:
            print(f"  {out} has no inertia yet: vsensor identify --rundown finds it from an engine-off run-down")
        elif ef.defaulted:
            print(f"  {len(ef.defaulted)} engine field(s) still defaulted (vsensor check {out} lists them)")
    return 0


# ----------------------------------------------------------------------------- parser
def _fraction(text: str) -> float:
    """``--pickup-threshold``: a number strictly between 0 and 1 [-]."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < x < 1.0:
        raise argparse.ArgumentTypeError(f"{text}: give a fraction of the envelope between 0 and 1, e.g. 0.05")
    return x


def _recording_args(p) -> None:
    p.add_argument("file", help="recording: raw text columns, tooth-edge CSV, angle-encoder file (CSV, text, "
                                "MATLAB .mat) or MDF4 (.mf4)")
    p.add_argument("--engine", required=True, help="engine file (JSON or TOML, see vsensor.io.engine)")
    p.add_argument("--format", choices=("raw", "edges", "encoder", "mdf"), default=None,
                   help="recording kind (default: .mf4 -> mdf; .mat or an angle column -> encoder; one column "
                        "-> edges; else raw)")
    p.add_argument("--map", help="MDF channel map (TOML or JSON, see vsensor.io.mdf)")
    p.add_argument("--time-col", default="time", help="raw: time column (default time)")
    p.add_argument("--time-scale", type=float, default=1.0, help="factor of the file's time unit to s")
    p.add_argument("--pickup-col", default="pickup", help="raw: pickup voltage column (default pickup)")
    p.add_argument("--pickup-kind", choices=("pulse", "bipolar"), default="pulse",
                   help="pulse: conditioned pulse train (default); bipolar: raw inductive coil voltage")
    p.add_argument("--pickup-threshold", type=_fraction, default=None, metavar="FRACTION",
                   help="pickup detection threshold as a fraction of the signal's envelope (0-1; pulse: "
                        "the high threshold, bipolar: the arming level); default found from the signal "
                        "(half the weakest regular pulse class, above the noise)")
    p.add_argument("--edge-col", default=None, help="edges: column of the edge times")
    p.add_argument("--pressure", action="append", metavar="COL[:CYL]",
                   help="raw, edges, encoder: pressure transducer column and its cylinder (default 1); repeatable")
    p.add_argument("--intake", default=None, metavar="COL",
                   help="raw, edges, encoder: intake-manifold pressure column (Pa, kPa, bar by its unit); the "
                        "cylinder pressures are then pegged to it")
    p.add_argument("--exhaust", default=None, metavar="COL", help="exhaust-manifold pressure column")
    p.add_argument("--brake-torque", default=None, metavar="COL", help="brake torque column [N m]")
    p.add_argument("--angle-col", default=None, metavar="COL",
                   help="encoder: crank angle column [deg] (default angle; may wrap at 360 or 720)")
    p.add_argument("--index-col", default=None, metavar="COL",
                   help="encoder: index pulse column (once per revolution; the angle then counts from it)")
    p.add_argument("--gain", type=float, default=None, help="pressure scaling [Pa/V] (omit: already Pa)")
    p.add_argument("--offset", type=float, default=0.0, help="pressure offset [Pa] (pegging follows)")
    p.add_argument("--wheel", default=None,
                   help="crank wheel N-M (default 60-2; an encoder's N-0 from its angle column, e.g. 360-0)")
    p.add_argument("--gap-end-deg", type=float, default=None,
                   help="crank angle [deg] of the first edge after the gap (cylinder 1 firing TDC = 0)")
    p.add_argument("--cam-col", default=None, help="raw: cam sensor column")
    p.add_argument("--cam-pulse-deg", type=float, default=None, help="crank angle [deg, 0-720] of the cam pulse")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--force", action="store_true", help="overwrite an existing output (never an input)")
    p.add_argument("-q", "--quiet", action="store_true")


def register(subparsers) -> None:
    """Add ``import`` and ``identify``."""
    p = subparsers.add_parser("import", help="import a recording (raw pickup, edge times, MDF4) into a bench file",
                              description=__doc__.split("\n\n")[1])
    _recording_args(p)
    p.add_argument("--tdc-from", choices=("offset", "motored-peak"), default="offset",
                   help="offset: the gap position (an encoder: --tdc-deg) is known (default); motored-peak: from a "
                        "motored pressure peak")
    p.add_argument("--tdc-deg", type=float, default=None, metavar="DEG",
                   help="encoder: angle of cylinder 1's firing TDC in the file's angle column (from the index "
                        "with --index-col; from the first time stamp without angle column)")
    p.add_argument("--loss-angle-deg", type=float, default=DEFAULT_LOSS_ANGLE_DEG,
                   help=f"thermodynamic loss angle for --tdc-from motored-peak (default {DEFAULT_LOSS_ANGLE_DEG})")
    p.add_argument("--phase-from", choices=("auto", "angle", "cam", "pressure", "speed"), default="auto",
                   help="firing revolution: auto (an encoder's 720-deg angle column, else cam, else pressure, "
                        "else speed)")
    p.add_argument("--p-ref", type=float, default=1e5, help="pegging reference [Pa] (default 1e5, ambient)")
    p.add_argument("--ambient", type=float, default=None, help="ambient pressure [Pa] stored in the bench file")
    p.add_argument("--load", default="0", help="load setpoint, fraction or percent (the recording does not tell)")
    p.add_argument("--rpm", type=float, default=None, help="speed setpoint [RPM] (default: the record's mean)")
    p.set_defaults(func=cmd_import)

    q = subparsers.add_parser("identify", help="inertia, friction (run-down), TDC offset, exponent (motored) "
                                               "and the wheel's tooth offsets into a new engine file",
                              description=__doc__.split("\n\n")[4])
    _recording_args(q)
    q.add_argument("--rundown", action="store_true",
                   help="identify inertia, oscillating mass and friction from an engine-off run-down (no "
                        "inertia needed: the compression torque fixes the scale; needs the gap position)")
    q.add_argument("--motored", action="store_true", help="identify exponent, loss angle and TDC from a motored trace")
    q.add_argument("--inertia", type=float, default=None,
                   help="known total inertia [kg m^2] (run-down: friction only, cycle-averaged)")
    q.add_argument("--friction-ref", default=None, metavar="RPM,TORQUE",
                   help="a friction torque known at one speed (run-down: fixes the inertia, cycle-averaged)")
    q.add_argument("--intake-pressure", type=float, default=None, metavar="PA",
                   help="run-down: intake (and exhaust) pressure of the engine off [Pa] (default 1 atm, "
                        "recorded as assumed)")
    q.add_argument("--fit-kappa", action="store_true",
                   help="run-down: search the polytropic exponent (1.15-1.45) instead of assuming it")
    q.add_argument("--min-rpm", type=float, default=300.0, help="run-down: lowest speed used [RPM]")
    q.add_argument("--no-learn-wheel", action="store_true",
                   help=f"do not learn the wheel's tooth offsets from the record (learned from "
                        f"{LEARN_WHEEL_MIN_REVS} revolutions on)")
    q.set_defaults(func=cmd_identify)
