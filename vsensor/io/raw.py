"""From a raw recording's channels to the native bench format.

:func:`decode_raw` runs the raw path of :mod:`vsensor.signals.pickup` in order — edges,
gap, TDC, firing revolution, pressure scaling, pegging, crank grid — and records how each
step was decided; its choices come in three small option sets (:class:`PickupOptions`,
:class:`PhaseOptions`, :class:`PressureOptions`). :func:`import_raw` is the same with every
option as a keyword. :func:`decode_recording` decodes a whole ``Recording``
(``vsensor.io.recording``) with the user's engine (the gap position and the cylinders'
TDCs), from a sampled pickup or from tooth edge times (:func:`import_edges`), and
:func:`build_bench` assembles a :class:`~vsensor.io.bench.BenchData` from the result.

Channels a raw recording does not have (the optical disk, manifold pressures, brake
torque, temperatures) are left as empty arrays and listed in
``meta["import"]["missing_channels"]``; the bench loader accepts them (they are optional).

Time base of the bench file: 0 s at the first firing TDC of the crank grid (angle 0).
Units: s, Pa, V; degrees in ``..._deg`` names.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.io.bench import FORMAT_VERSION, BenchData
from vsensor.io.engine import EngineFile, load_engine
from vsensor.io.recording import Recording
from vsensor.signals.pickup import (
    DEFAULT_LOSS_ANGLE_DEG,
    CrankResampled,
    PulseEdges,
    WheelDecode,
    decode_wheel,
    detect_edges,
    peg_cycles,
    phase_from_cam,
    phase_from_pressure,
    phase_from_speed,
    resample_to_crank,
    scale_pressure,
    tdc_from_motored_peak,
)
from vsensor.signals.wheel import Wheel, firing_revolution_from_speed, require_speed_phase_observable

__all__ = ["RawImport", "PickupOptions", "PhaseOptions", "PressureOptions", "decode_raw", "import_raw",
           "import_edges", "decode_recording", "parse_wheel", "build_bench"]


@dataclass(frozen=True)
class PickupOptions:
    """How the crank pickup voltage is read.

    Parameters
    ----------
    kind : {"pulse", "bipolar"}
        Conditioned pulse train or raw inductive coil voltage (see
        :func:`~vsensor.signals.pickup.detect_edges`).
    channel : str
        The pickup's channel name, for messages.
    threshold : float, optional
        Detection threshold [-] as a fraction of the signal's envelope, 0 < threshold < 1:
        a pulse's ``rel_high`` (``pulse``) or the arming level ``rel_hysteresis``
        (``bipolar``). Default None: a pulse train's threshold is found from the signal
        (half its weakest regular pulse class, above the noise), a bipolar signal's is 0.2.
    """

    kind: str = "pulse"
    channel: str = "pickup"
    threshold: float | None = None

    def __post_init__(self) -> None:
        if self.threshold is not None and not 0.0 < float(self.threshold) < 1.0:
            raise VsensorError(f"pickup threshold must be a fraction of the envelope between 0 and 1, "
                               f"got {self.threshold!r}")

    def edge_options(self) -> dict:
        """The keywords of :func:`~vsensor.signals.pickup.detect_edges` these options set.

        Returns
        -------
        dict
            ``kind``, ``channel`` and, given a threshold [-], ``rel_high`` (pulse) or
            ``rel_hysteresis`` (bipolar).
        """
        out = {"kind": self.kind, "channel": self.channel}
        if self.threshold is not None:
            out["rel_high" if self.kind == "pulse" else "rel_hysteresis"] = float(self.threshold)
        return out


@dataclass(frozen=True)
class PhaseOptions:
    """How the crank angle is tied to the engine: TDC and the firing revolution.

    Parameters
    ----------
    tdc_from : {"offset", "motored_peak"}
        ``"offset"``: the gap position is known (``gap_end_deg``, or the wheel's);
        ``"motored_peak"``: found from the first pressure cylinder's peak (a motored
        record) plus ``loss_angle_deg``; this also fixes the firing revolution.
    gap_end_deg : float, optional
        Crank angle [deg] of the first edge after the gap (cylinder 1 firing TDC = 0).
    loss_angle_deg : float
        Thermodynamic loss angle [deg] for ``"motored_peak"``
        (:data:`~vsensor.signals.pickup.DEFAULT_LOSS_ANGLE_DEG`).
    phase_from : {"auto", "cam", "pressure", "speed"}
        How the firing revolution is decided; ``"auto"``: cam if given, else pressure if
        given, else the engine's speed.
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse.
    cam_channel : str
        The cam's channel name, for messages.
    """

    tdc_from: str = "offset"
    gap_end_deg: float | None = None
    loss_angle_deg: float = DEFAULT_LOSS_ANGLE_DEG
    phase_from: str = "auto"
    cam_pulse_deg: float | None = None
    cam_channel: str = "cam"


@dataclass(frozen=True)
class PressureOptions:
    """How cylinder pressure transducer signals are scaled, pegged and gridded.

    Parameters
    ----------
    gain : float, optional
        Scaling p = gain·u + offset [Pa/V]; None: the channel is already in Pa.
    offset : float
        Scaling offset [Pa] (pegging follows).
    tdc_deg_of : dict[int, float], optional
        Firing TDC [deg] of each pressure cylinder (default {1: 0}).
    p_ref : float
        Pegging reference [Pa] (ambient or intake pressure; 1e5 Pa assumed by default).
    peg_window_deg : (float, float)
        Pegging window [deg] of each cylinder's own angle.
    step_deg : float
        Crank grid step [deg].
    """

    gain: float | None = None
    offset: float = 0.0
    tdc_deg_of: dict | None = None
    p_ref: float = 1e5
    peg_window_deg: tuple = (-200.0, -160.0)
    step_deg: float = 0.1



@dataclass(frozen=True)
class RawImport:
    """The decoded channels of a raw recording.

    Attributes
    ----------
    edges : PulseEdges
        Pickup edges.
    decode : WheelDecode
        Phased: angle 0 mod 720° = cylinder 1's firing TDC.
    cam_pulse_times : ndarray
        Cam pulse times [s] (empty without a cam channel).
    pressure : CrankResampled or None
        Pegged pressures [Pa] on the crank grid, rows in ``cylinders`` order.
    cylinders : tuple of int
        Cylinders of ``pressure``'s rows.
    gap_end_deg : float
        Crank angle [deg] of the first edge after the gap (given or found from TDC).
    cam_pulse_deg : float or None
        Crank angle [deg] of the cam pulse.
    how : dict
        How TDC and the firing revolution were decided, and any assumption made.
    """

    edges: PulseEdges
    decode: WheelDecode
    cam_pulse_times: np.ndarray
    pressure: CrankResampled | None
    cylinders: tuple
    gap_end_deg: float
    cam_pulse_deg: float | None = None
    how: dict = field(default_factory=dict)


def decode_raw(t, pickup_v, wheel: Wheel, pressure_v=None, pressure_t=None, cam_t=None, cam_v=None,
               pickup: PickupOptions = PickupOptions(), phase: PhaseOptions = PhaseOptions(),
               pressure: PressureOptions = PressureOptions(), file: str = "signal") -> RawImport:
    """Decode a raw recording: pickup voltage, optional pressure voltages and cam.

    Parameters
    ----------
    t : array_like, shape (S,)
        Sample times [s] of the pickup (and, unless ``pressure_t``, the pressures).
    pickup_v : array_like, shape (S,)
        Pickup voltage [V].
    wheel : Wheel
        The N−M wheel; its ``gap_end_deg`` [deg] is used unless ``phase.gap_end_deg`` is
        given or ``phase.tdc_from="motored_peak"``.
    pressure_v : dict[int, array_like], optional
        Cylinder → pressure transducer voltage [V] (or pressure [Pa] with ``gain=None``).
    pressure_t : array_like, optional
        Pressure sample times [s] if they differ from ``t``.
    cam_t, cam_v : array_like, optional
        Cam sensor samples: times [s] (default ``t``) and voltage [V] (a pulse train; its
        rising edges are the pulses).
    pickup : PickupOptions
        The pickup's kind, channel name and detection threshold [-] (default found from
        the signal; the one used is in ``how["pickup"]``).
    phase : PhaseOptions
        TDC and firing revolution.
    pressure : PressureOptions
        Scaling, pegging and crank grid of the pressures.
    file : str
        Named in error messages.

    Returns
    -------
    RawImport
        Edges, the phased wheel decode (0 mod 720° = cylinder 1's firing TDC), the cam
        pulse times [s] and, given pressure channels, the pegged pressures [Pa] on the
        crank grid [deg].
    """
    pickup_channel = pickup.channel
    tdc_from, gap_end_deg, loss_angle_deg = phase.tdc_from, phase.gap_end_deg, phase.loss_angle_deg
    phase_from, cam_pulse_deg, cam_channel = phase.phase_from, phase.cam_pulse_deg, phase.cam_channel
    gain, offset, tdc_deg_of, p_ref = pressure.gain, pressure.offset, pressure.tdc_deg_of, pressure.p_ref
    peg_window_deg, step_deg = pressure.peg_window_deg, pressure.step_deg
    how: dict = {"assumed": []}
    edges = detect_edges(t, pickup_v, file=file, **pickup.edge_options())
    how["pickup"] = (f"threshold {edges.threshold:.3g} of the envelope: "
                     + ("given" if pickup.threshold is not None else edges.threshold_from))
    how["pickup_threshold"] = float(edges.threshold)
    tdc_of = dict(tdc_deg_of or {1: 0.0})
    pres_t = np.asarray(t if pressure_t is None else pressure_t, float)
    pressures = {}
    for cyl, u in (pressure_v or {}).items():
        u = np.asarray(u, float)
        if u.shape != pres_t.shape:
            raise DataError(file, f"pressure[{cyl}]", f"{u.size} samples for {pres_t.size} times")
        pressures[int(cyl)] = u if gain is None else scale_pressure(u, gain, offset)
        if int(cyl) not in tdc_of:
            raise VsensorError(f"no firing TDC given for pressure cylinder {cyl} (tdc_deg_of)")
    cylinders = tuple(sorted(pressures))
    if tdc_from not in ("offset", "motored_peak"):
        raise ValueError("tdc_from must be 'offset' or 'motored_peak'")
    cam_times = np.empty(0)
    if cam_v is not None:
        if cam_pulse_deg is None:
            raise VsensorError("a cam channel needs cam_pulse_deg (its crank angle, 0-720 deg)")
        cam_times = detect_edges(cam_t if cam_t is not None else t, cam_v, kind="pulse",
                                 file=file, channel=cam_channel).times

    if tdc_from == "motored_peak":
        if not cylinders:
            raise VsensorError("tdc_from='motored_peak' needs a pressure channel")
        dec0 = decode_wheel(edges.times, wheel.with_gap_end(0.0), file=file, channel=pickup_channel)
        c = cylinders[0]
        th = np.degrees(np.interp(pres_t, dec0.edge_times, dec0.angle))
        inside = (pres_t >= dec0.edge_times[0]) & (pres_t <= dec0.edge_times[-1])
        tdc_w = tdc_from_motored_peak(th[inside], pressures[c][inside], loss_angle_deg=loss_angle_deg,
                                      file=file, channel=f"pressure[{c}]")
        shift = tdc_of[c] - tdc_w  # wheel frame -> engine frame, exact over 720°
        gap_end = float(np.mod(shift, 360.0))
        dec = dec0.shifted(shift)
        how.update(tdc="motored pressure peak of cylinder %d + loss angle %.3g deg" % (c, loss_angle_deg),
                   phase="motored pressure peak")
        if loss_angle_deg == DEFAULT_LOSS_ANGLE_DEG:
            how["assumed"].append(f"loss angle {DEFAULT_LOSS_ANGLE_DEG} deg (typical value)")
    else:
        gap_end = float(wheel.gap_end_deg if gap_end_deg is None else gap_end_deg)
        dec = decode_wheel(edges.times, wheel.with_gap_end(gap_end), file=file,
                           channel=pickup_channel)
        how["tdc"] = f"given: first edge after the gap at {gap_end:g} deg"
        method = phase_from
        if method == "auto":
            method = "cam" if cam_times.size else ("pressure" if cylinders else "speed")
        if method == "cam":
            if not cam_times.size:
                raise VsensorError("phase_from='cam' needs a cam channel")
            sh = phase_from_cam(dec, cam_times, cam_pulse_deg, channel=cam_channel)
        elif method == "pressure":
            if not cylinders:
                raise VsensorError("phase_from='pressure' needs a pressure channel")
            c = cylinders[0]
            sh = phase_from_pressure(dec, pres_t, pressures[c], tdc_deg=tdc_of[c],
                                     channel=f"pressure[{c}]")
        elif method == "speed":
            require_speed_phase_observable(list(tdc_of.values()), file=file, channel=pickup_channel)
            sh = phase_from_speed(dec, tdc_deg=0.0)
            how["assumed"].append("firing revolution from the speed's compression dip "
                                  "(one cylinder, or TDCs not 360 deg apart)")
        else:
            raise ValueError(f"phase_from must be auto, cam, pressure or speed, got {phase_from!r}")
        dec = dec.shifted(sh)
        how["phase"] = method
    # the record starts near angle 0 … by whole cycles: keep the decode's own numbering
    grid = None
    if cylinders:
        raw = np.stack([pressures[c] for c in cylinders])
        grid = resample_to_crank(pres_t, raw, dec, step_deg=step_deg)
        pegged = np.stack([peg_cycles(grid.start_deg + grid.angle_deg, row, p_ref,
                                      window_deg=peg_window_deg, tdc_deg=tdc_of[c],
                                      file=file, channel=f"pressure[{c}]")
                           for c, row in zip(cylinders, grid.values)])
        grid = CrankResampled(grid.angle_deg, pegged, grid.start_deg, grid.start_time, grid.n_cycles)
        how["pegging"] = f"per cycle to {p_ref:g} Pa over {tuple(peg_window_deg)} deg"
        how["peg_reference_pa"] = float(p_ref)
        if p_ref == 1e5:
            how["assumed"].append("pegging reference 1e5 Pa (ambient)")
    return RawImport(edges, dec, cam_times, grid, cylinders, gap_end,
                     None if cam_pulse_deg is None else float(cam_pulse_deg), how)


def import_raw(t, pickup_v, wheel: Wheel, pickup_kind: str = "pulse", pressure_v=None,
               pressure_t=None, gain: float | None = None, offset: float = 0.0,
               tdc_deg_of: dict | None = None, gap_end_deg: float | None = None,
               tdc_from: str = "offset", loss_angle_deg: float = DEFAULT_LOSS_ANGLE_DEG,
               phase_from: str = "auto", cam_t=None, cam_v=None, cam_pulse_deg: float | None = None,
               p_ref: float = 1e5, peg_window_deg=(-200.0, -160.0), step_deg: float = 0.1,
               file: str = "signal", pickup_channel: str = "pickup",
               cam_channel: str = "cam", pickup_threshold: float | None = None) -> RawImport:
    """Decode a raw recording: pickup voltage, optional pressure voltages and cam.

    Parameters
    ----------
    t : array_like, shape (S,)
        Sample times [s] of the pickup (and, unless ``pressure_t``, the pressures).
    pickup_v : array_like, shape (S,)
        Pickup voltage [V].
    wheel : Wheel
        The N−M wheel; its ``gap_end_deg`` is used unless ``gap_end_deg`` is given or
        ``tdc_from="motored_peak"``.
    pickup_kind : {"pulse", "bipolar"}
        See :func:`~vsensor.signals.pickup.detect_edges`.
    pressure_v : dict[int, array_like], optional
        Cylinder → pressure transducer voltage [V] (or pressure [Pa] with ``gain=None``).
    pressure_t : array_like, optional
        Pressure sample times [s] if they differ from ``t``.
    gain, offset : float
        Pressure scaling p = gain·u + offset [Pa/V, Pa]; ``gain=None``: already in Pa.
    tdc_deg_of : dict[int, float], optional
        Firing TDC [deg] of each pressure cylinder (default {1: 0}).
    gap_end_deg : float, optional
        Crank angle [deg] of the first edge after the gap (a known TDC offset).
    tdc_from : {"offset", "motored_peak"}
        ``"offset"``: the wheel's (or ``gap_end_deg``) position is known; ``"motored_peak"``:
        found from the first pressure cylinder's peak (a motored record) plus
        ``loss_angle_deg``; this also fixes the firing revolution.
    loss_angle_deg : float
        Thermodynamic loss angle [deg] (:data:`~vsensor.signals.pickup.DEFAULT_LOSS_ANGLE_DEG`).
    phase_from : {"auto", "cam", "pressure", "speed"}
        How the firing revolution is decided; ``"auto"``: cam if given, else pressure if
        given, else the engine's speed (one cylinder).
    cam_t, cam_v : array_like, optional
        Cam sensor samples [s], [V] (pulse train; its rising edges are the pulses).
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse.
    p_ref : float
        Pegging reference [Pa] (ambient or intake pressure; 1e5 Pa assumed by default).
    peg_window_deg : (float, float)
        Pegging window [deg] of each cylinder's own angle.
    step_deg : float
        Crank grid step [deg].
    file, pickup_channel, cam_channel : str
        Named in error messages.
    pickup_threshold : float, optional
        Pickup detection threshold [-], a fraction of the envelope (``PickupOptions.threshold``);
        default found from the signal.

    Returns
    -------
    RawImport
        As :func:`decode_raw` returns it.

    Notes
    -----
    The keywords are :func:`decode_raw`'s option sets spelt out; both give the same result.
    """
    return decode_raw(
        t, pickup_v, wheel, pressure_v=pressure_v, pressure_t=pressure_t, cam_t=cam_t, cam_v=cam_v,
        pickup=PickupOptions(kind=pickup_kind, channel=pickup_channel, threshold=pickup_threshold),
        phase=PhaseOptions(tdc_from=tdc_from, gap_end_deg=gap_end_deg, loss_angle_deg=loss_angle_deg,
                           phase_from=phase_from, cam_pulse_deg=cam_pulse_deg, cam_channel=cam_channel),
        pressure=PressureOptions(gain=gain, offset=offset, tdc_deg_of=tdc_deg_of, p_ref=p_ref,
                                 peg_window_deg=tuple(peg_window_deg), step_deg=step_deg),
        file=file)


def parse_wheel(text: str, gap_end_deg: float = 0.0) -> Wheel:
    """A wheel from ``"N-M"`` (positions per revolution, missing teeth), e.g. ``"60-2"``.

    Parameters
    ----------
    text : str
        ``"N-M"``: N ≥ 3 tooth positions per revolution, 1 ≤ M < N of them missing.
    gap_end_deg : float
        Crank angle [deg] of the first edge after the gap.

    Returns
    -------
    Wheel
        N positions, M missing, the gap at ``gap_end_deg`` [deg].

    Raises
    ------
    VsensorError
        Not of the form N-M, or impossible numbers.
    """
    try:
        n, m = (int(x) for x in str(text).replace("\u2212", "-").split("-"))
    except ValueError:
        raise VsensorError(f"wheel {text!r}: give it as N-M, e.g. 60-2 or 36-1") from None
    if not (n >= 3 and 1 <= m < n):
        raise VsensorError(f"wheel {text!r}: needs N >= 3 positions and 1 <= M < N missing teeth")
    return Wheel(f"{n}-{m}", n, m, float(gap_end_deg))


def import_edges(edge_times, wheel: Wheel, tdc_deg=(0.0,), gap_end_deg: float | None = None,
                 phase_from: str = "auto", cam_times=None, cam_pulse_deg: float | None = None,
                 file: str = "signal", channel: str = "edge_times") -> RawImport:
    """Tooth edge times (no pressure) → a phased :class:`RawImport` without pressure.

    Parameters
    ----------
    edge_times : array_like
        Edge times [s], strictly increasing.
    wheel : Wheel
        The N−M wheel (``gap_end_deg`` used unless given here).
    tdc_deg : sequence of float
        Firing TDCs [deg] of the engine's cylinders (the spec's ``tdc_deg``), for the
        phase from the speed.
    phase_from : {"auto", "cam", "speed"}
        ``"auto"``: the cam pulses if given, else the speed (the engine itself,
        :func:`vsensor.signals.wheel.firing_revolution_from_speed`).
    gap_end_deg : float, optional
        Crank angle [deg] of the first edge after the gap (default the wheel's).
    cam_times : array_like, optional
        Cam pulse times [s].
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse.
    file, channel : str
        Named in error messages.

    Returns
    -------
    RawImport
        Phased edges, no pressure.
    """
    t = np.asarray(edge_times, float)
    gap = float(wheel.gap_end_deg if gap_end_deg is None else gap_end_deg)
    dec = decode_wheel(t, wheel.with_gap_end(gap), file=file, channel=channel)
    cam = np.asarray(cam_times if cam_times is not None else [], float)
    how = {"assumed": [], "tdc": f"given: first edge after the gap at {gap:g} deg"}
    method = phase_from if phase_from != "auto" else ("cam" if cam.size else "speed")
    if method == "cam":
        if cam_pulse_deg is None or not cam.size:
            raise VsensorError("phase_from='cam' needs cam pulse times and cam_pulse_deg")
        sh = phase_from_cam(dec, cam, cam_pulse_deg)
    elif method == "speed":
        sh = firing_revolution_from_speed(dec.edge_times, dec.angle, tdc_deg, file=file, channel=channel)
        how["assumed"].append("firing revolution from the speed's compression dip")
    else:
        raise VsensorError(f"phase_from must be auto, cam or speed for edge times, got {phase_from!r}")
    how["phase"] = method
    return RawImport(PulseEdges(t, np.ones(t.size), 0.0, "edges", "given", file, channel),
                     dec.shifted(sh), cam, None, (), gap,
                     None if cam_pulse_deg is None else float(cam_pulse_deg), how)


def _identified_gap(ef: EngineFile) -> float | None:
    """The gap position [deg] ``vsensor identify --motored`` wrote into the engine file."""
    ident = (ef.data.get("identified") or {}).get("wheel") or {}
    return None if ident.get("gap_end_deg") is None else float(ident["gap_end_deg"])


def decode_recording(rec: Recording, engine, phase: PhaseOptions = PhaseOptions(),
                     pressure: PressureOptions = PressureOptions(),
                     pickup_threshold: float | None = None) -> RawImport:
    """Decode a recording's channels with its engine: the raw step of an import.

    A sampled pickup voltage goes through :func:`decode_raw` (with the pressures and the
    cam); tooth edge times (and no pickup) through :func:`import_edges`, the firing
    revolution then from the cam or the engine's speed.

    Parameters
    ----------
    rec : Recording
        From a reader (``vsensor.io.readers``); its ``wheel`` gives N−M (default 60−2).
    engine : EngineFile, EngineSpec, dict, str or Path
        The engine (any source :func:`vsensor.io.engine.load_engine` reads): the
        cylinders' firing TDCs [deg], and the gap position ``identified.wheel.gap_end_deg``
        [deg] when ``phase.gap_end_deg`` is not given.
    phase : PhaseOptions
        TDC and firing revolution (``tdc_from`` also accepts ``"motored-peak"``).
    pressure : PressureOptions
        Scaling, pegging and crank grid; ``tdc_deg_of`` defaults to the engine's TDCs.
    pickup_threshold : float, optional
        Pickup detection threshold [-], a fraction of the envelope
        (:class:`PickupOptions` ``threshold``); default found from the signal.

    Returns
    -------
    RawImport
        The phased decode; pressures [Pa] on the crank grid [deg] when the recording has
        any.

    Raises
    ------
    VsensorError
        A pressure cylinder the engine does not have, no gap position where one is needed,
        pressure with edge times only.
    DataError
        No crank channel, or a channel that does not decode (naming file and channel).
    """
    ef = load_engine(engine)
    spec = ef.spec
    gap = phase.gap_end_deg if phase.gap_end_deg is not None else _identified_gap(ef)
    wheel = (rec.wheel or parse_wheel("60-2")).with_gap_end(gap or 0.0)
    tdc_of = {c: float(spec.tdc_deg[c - 1]) for c in range(1, spec.n_cyl + 1)}
    pres = rec.pressure
    for c in pres:
        if not 1 <= c <= spec.n_cyl:
            raise VsensorError(f"pressure cylinder {c} is not in 1..{spec.n_cyl} (engine file {ef.source})")
    pickup, edges, cam = rec.pickup, rec.edges, rec.cam
    if pickup is None and edges is not None:
        if pres:
            raise VsensorError("pressure with edge times only is not supported: import the sampled pickup")
        if gap is None:
            raise VsensorError("edge times need the wheel's gap position: gap_end_deg (--gap-end-deg DEG: crank "
                               "angle of the first edge after the gap, cylinder 1 firing TDC = 0), or "
                               "identified.wheel in the engine file (vsensor identify --motored)")
        cam_times = rec.cam_pulses.values if rec.cam_pulses is not None else None
        if cam is not None:
            if cam.time is None:
                raise DataError(rec.source, cam.name, "a sampled cam channel needs its sample times")
            cam_times = detect_edges(cam.time, cam.values, kind="pulse", file=rec.source, channel="cam").times
        how = phase.phase_from if phase.phase_from in ("auto", "cam", "speed") else "speed"
        return import_edges(edges.values, wheel, tdc_deg=spec.tdc_deg, phase_from=how, cam_times=cam_times,
                            cam_pulse_deg=phase.cam_pulse_deg, file=rec.source, channel=edges.name)
    if pickup is None:
        raise DataError(rec.source, None, "no crank channel (pickup voltage or edge times)")
    tdc_from = "motored_peak" if phase.tdc_from in ("motored-peak", "motored_peak") else phase.tdc_from
    if tdc_from == "offset" and gap is None:
        raise VsensorError("give the wheel's gap position (gap_end_deg, --gap-end-deg DEG), or tdc_from "
                           "motored-peak with a motored pressure record, or run vsensor identify --motored first")
    pressure_t = None
    for ch in pres.values():
        pressure_t = ch.time
    return decode_raw(
        pickup.time, pickup.values, wheel,
        pressure_v={c: ch.values for c, ch in pres.items()} or None, pressure_t=pressure_t,
        cam_t=None if cam is None else cam.time, cam_v=None if cam is None else cam.values,
        pickup=PickupOptions(kind=rec.pickup_kind, channel=pickup.name, threshold=pickup_threshold),
        phase=dataclasses.replace(phase, tdc_from=tdc_from, gap_end_deg=gap),
        pressure=dataclasses.replace(pressure, tdc_deg_of=pressure.tdc_deg_of or tdc_of),
        file=rec.source)


def _grid_of(dec: WheelDecode, step_deg: float = 0.1) -> CrankResampled:
    """An empty crank grid over the decode's complete cycles (no pressure channel)."""
    a = np.degrees(dec.angle)
    c0 = math.ceil(a[0] / 720.0 - 1e-9)
    c1 = math.floor(a[-1] / 720.0 + 1e-9)
    n = c1 - c0
    if n < 1:
        raise DataError(dec.file, dec.channel, "no complete engine cycle in the record")
    grid = np.arange(int(round(n * 720.0 / step_deg))) * step_deg
    t0 = float(np.interp(math.radians(c0 * 720.0), dec.angle, dec.edge_times))
    return CrankResampled(grid, np.empty((0, grid.size)), float(c0 * 720.0), t0, int(n))


def build_bench(raw: RawImport, spec, load: float, rpm: float | None = None, source: str = "",
                engine_file: str | None = None, engine_defaults: dict | None = None):
    """A :class:`~vsensor.io.bench.BenchData` from an imported raw recording.

    Parameters
    ----------
    raw : RawImport
        From :func:`import_raw` or :func:`import_edges`. A pressure channel sets the crank
        grid and ``n_cycles``; without one the grid spans the record's complete cycles.
    spec : EngineSpec
        The user's engine (from their engine file).
    load : float
        Load setpoint as a fraction of full load [-] (the recording does not tell).
    rpm : float, optional
        Speed setpoint [RPM]; default the record's mean speed over the grid's cycles.
    source : str
        Description stored in ``meta["source"]`` (e.g. the raw file's name).
    engine_file : str, optional
        Path of the engine file, stored in ``meta["import"]``.
    engine_defaults : dict, optional
        Engine fields the engine file left out and how they were filled in
        (:attr:`vsensor.io.engine.EngineFile.defaulted`), stored in
        ``meta["engine_defaults"]`` for ``vsensor check``.

    Returns
    -------
    BenchData
        Not yet validated: channels the recording lacks are empty arrays (see the module
        docstring).
    """
    g = raw.pressure if raw.pressure is not None else _grid_of(raw.decode)
    t0 = g.start_time
    dec = raw.decode
    th_end = np.radians(g.start_deg + g.n_cycles * 720.0)
    t_end = float(np.interp(th_end, dec.angle, dec.edge_times))
    if rpm is None:
        rpm = g.n_cycles * 2 * 60.0 / (t_end - t0)
    missing = ["optical_edge_times", "intake_pressure", "exhaust_pressure", "brake_torque",
               "oil_temp_degC", "coolant_temp_degC"] + ([] if raw.cam_pulse_times.size else
                                                        ["cam_pulse_times"])
    if not raw.cylinders:
        missing.append("pressure")
    w = dec.wheel
    keep = (dec.edge_times >= t0 - 1e-12) & (dec.edge_times <= t_end + 1e-12)
    first_edge_deg = float(np.degrees(dec.angle[keep][0]) - g.start_deg)
    sensors = {
        "inductive": {"teeth": int(w.positions_per_rev), "missing": int(w.missing),
                      "gap_end_deg": float(raw.gap_end_deg), "clock_hz": None,
                      "first_edge_deg": first_edge_deg,
                      "phase_from": str(raw.how.get("phase", "")),
                      "location": ("crank wheel, decoded from the sampled pickup voltage"
                                   if raw.edges.kind != "edges" else "crank wheel, edge times given")},
        "pressure": {"cylinders": [int(c) for c in raw.cylinders], "step_deg": float(g.angle_deg[1] - g.angle_deg[0]),
                     "sampling": "time-sampled, resampled onto the crank grid by the wheel's angle",
                     "offset": "pegged per cycle at import"},
        "time_base": "s, zero at the crank grid's first firing TDC",
    }
    if "peg_reference_pa" in raw.how:
        sensors["pressure"]["peg_reference_pa"] = float(raw.how["peg_reference_pa"])
    if raw.cam_pulse_times.size:
        sensors["cam"] = {"pulse_deg": raw.cam_pulse_deg, "pulses_per_cycle": 1}
    meta = {
        "format_version": FORMAT_VERSION,
        "engine": spec.to_dict(),
        "setpoint": {"rpm": float(rpm), "load": float(load)},
        "n_cycles": int(g.n_cycles),
        "sensors": sensors,
        "source": source or "vsensor import (raw pickup signal)",
        "import": {"how": raw.how, "missing_channels": missing, "engine_file": engine_file,
                   "record_start_time_s": float(t0)},
        "engine_defaults": dict(engine_defaults or {}),
    }
    return BenchData(
        meta=meta,
        optical_edge_times=np.empty(0),
        optical_first_edge_deg=0.0,
        inductive_edge_times=dec.edge_times[keep] - t0,
        cam_pulse_times=raw.cam_pulse_times[(raw.cam_pulse_times >= t0) & (raw.cam_pulse_times <= t_end)] - t0,
        pressure_angle_deg=g.angle_deg.copy(),
        pressure={c: g.values[i] for i, c in enumerate(raw.cylinders)},
        intake_pressure=np.empty(0),
        exhaust_pressure=np.empty(0),
        brake_torque=np.empty(0),
        oil_temp_degC=np.empty(0),
        coolant_temp_degC=np.empty(0),
    )
