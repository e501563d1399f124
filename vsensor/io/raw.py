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
           "import_edges", "decode_edges", "encoder_frame", "pressure_to_pa", "decode_recording", "parse_wheel",
           "build_bench"]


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
    tdc_deg : float, optional
        An angle encoder's TDC convention: the angle [deg] of cylinder 1's firing TDC in
        the recording's angle column (counted from the index pulse with an index channel,
        from the first time stamp without angle column or index). Wheels with a gap take
        ``gap_end_deg`` instead.
    """

    tdc_from: str = "offset"
    gap_end_deg: float | None = None
    loss_angle_deg: float = DEFAULT_LOSS_ANGLE_DEG
    phase_from: str = "auto"
    cam_pulse_deg: float | None = None
    cam_channel: str = "cam"
    tdc_deg: float | None = None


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
    channels : dict
        Recorded manifold pressures and brake torque put on the crank grid of
        ``pressure`` (or of the record's complete cycles): ``intake_pressure`` and
        ``exhaust_pressure`` [Pa] per grid point, ``brake_torque`` [N m] per cycle; only
        those recorded (:func:`decode_recording` fills them).
    """

    edges: PulseEdges
    decode: WheelDecode
    cam_pulse_times: np.ndarray
    pressure: CrankResampled | None
    cylinders: tuple
    gap_end_deg: float
    cam_pulse_deg: float | None = None
    how: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)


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
        ``"N-M"``: N ≥ 3 tooth positions per revolution, 0 ≤ M < N of them missing
        (``"360-0"``: a gapless angle encoder, one edge per degree).
    gap_end_deg : float
        Crank angle [deg] of the first edge after the gap (gapless: of the first edge).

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
    if not (n >= 3 and 0 <= m < n):
        raise VsensorError(f"wheel {text!r}: needs N >= 3 positions and 0 <= M < N missing teeth "
                           "(M = 0: a gapless encoder)")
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


#: Factors [Pa per unit] of the pressure units a recording may state ("" = Pa).
PRESSURE_UNITS = {"": 1.0, "pa": 1.0, "hpa": 1e2, "mbar": 1e2, "kpa": 1e3, "bar": 1e5, "mpa": 1e6,
                  "psi": 6894.757}
#: Factors [N m per unit] of the torque units a recording may state ("" = N m).
TORQUE_UNITS = {"": 1.0, "nm": 1.0, "n m": 1.0, "n*m": 1.0, "n.m": 1.0, "knm": 1e3, "kn m": 1e3}


def pressure_to_pa(values, unit: str, file: str = "signal", channel: str = "pressure") -> np.ndarray:
    """A pressure channel in Pa from the unit the recording states.

    Parameters
    ----------
    values : array_like
        The samples, in ``unit``.
    unit : str
        As the file gives it: ``Pa`` (or empty), ``hPa``, ``mbar``, ``kPa``, ``bar``, ``MPa``,
        ``psi``.
    file, channel : str
        Named in error messages.

    Returns
    -------
    ndarray
        Pressure [Pa].

    Raises
    ------
    DataError
        A unit that is not a pressure (e.g. ``V``: scale the channel first).
    """
    u = str(unit or "").strip().lower()
    if u not in PRESSURE_UNITS:
        raise DataError(file, channel, f"unit {unit!r} is not a pressure unit (Pa, kPa, bar, mbar, MPa, psi); "
                                       "give the channel in a pressure unit")
    return np.asarray(values, float) * PRESSURE_UNITS[u]


def _torque_to_nm(values, unit: str, file: str, channel: str) -> np.ndarray:
    u = " ".join(str(unit or "").strip().lower().split())
    if u not in TORQUE_UNITS:
        raise DataError(file, channel, f"unit {unit!r} is not a torque unit (N m, kN m)")
    return np.asarray(values, float) * TORQUE_UNITS[u]


def _check_times(t, file: str, channel: str) -> np.ndarray:
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < 3:
        raise DataError(file, channel, f"needs a 1-D series of at least 3 time stamps, got shape {t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(file, channel, f"sample {bad[0] + 1}: time stamp is not finite")
    dec = np.flatnonzero(np.diff(t) <= 0)
    if dec.size:
        i = dec[0] + 1
        raise DataError(file, channel, f"sample {i + 1}: time stamp {t[i]:.9g} s does not increase "
                                       f"(previous {t[i - 1]:.9g} s)")
    return t


def encoder_frame(n: int, angle_deg=None, index=None, step_deg: float | None = None,
                  file: str = "signal", channel: str = "angle") -> tuple:
    """The angle of every time stamp of a gapless angle encoder in the recording's own frame.

    With an angle column: its values, unwrapped where they wrap at 360° or 720° (a
    revolution or a cycle counter); every step must be the encoder's step (a lost or
    repeated time stamp is refused). With an index channel (a pulse once per revolution):
    the frame is counted from the first index pulse, and every index pulse must lie a whole
    revolution from it. Without either: the frame counts ``step_deg`` per time stamp from
    the first one.

    Parameters
    ----------
    n : int
        Number of time stamps [-].
    angle_deg : array_like, shape (n,), optional
        The recording's angle column [deg].
    index : array_like, shape (n,), optional
        The index channel at the same time stamps (a pulse: its rising edges are the
        index).
    step_deg : float, optional
        The encoder's step [deg] (360/N of a wheel ``"N-0"``); needed without an angle
        column, checked against it with one.
    file, channel : str
        Named in error messages.

    Returns
    -------
    frame_deg : ndarray, shape (n,)
        Angle [deg] of every time stamp, ``frame_deg[0] + k·step``.
    step_deg : float
        The encoder's step [deg].
    period_deg : float or None
        360 or 720 when the frame is known only modulo that (an angle column that wraps,
        or an index), None for a continuous angle column (or none).
    origin : str
        What the frame counts from (for messages and the import record).
    """
    if angle_deg is None:
        if step_deg is None:
            raise VsensorError(f"{file}: an encoder without an angle column needs its step (wheel N-0)")
        step = float(step_deg)
        frame = step * np.arange(n)
        period, origin = None, "count from the first time stamp"
    else:
        a = np.asarray(angle_deg, float)
        if a.shape != (n,):
            raise DataError(file, channel, f"{a.size} angles for {n} time stamps")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise DataError(file, channel, f"sample {bad[0] + 1}: angle is not finite")
        d = np.diff(a)
        pos = d[d > 0]
        if pos.size == 0:
            raise DataError(file, channel, "the angle never increases")
        step = float(np.median(pos))
        wraps = np.flatnonzero(d < -0.5 * step)
        periods = set()
        for i in wraps:
            p = step - d[i]
            pr = 360.0 * round(p / 360.0)
            if pr not in (360.0, 720.0) or abs(p - pr) > 0.5 * step:
                raise DataError(file, channel, f"sample {i + 2}: the angle goes back from {a[i]:g} to "
                                               f"{a[i + 1]:g} deg (not a wrap at 360 or 720 deg)")
            periods.add(pr)
        if len(periods) > 1:
            raise DataError(file, channel, "the angle wraps at both 360 and 720 deg")
        period = periods.pop() if periods else None
        u = a.copy()
        if wraps.size:
            u[1:] += np.cumsum(np.where(d < -0.5 * step, period, 0.0))
        du = np.diff(u)
        off = np.flatnonzero(np.abs(du - step) > 0.25 * step)
        if off.size:
            i = off[0]
            raise DataError(file, channel, f"sample {i + 2}: the angle steps {du[i]:g} deg, the encoder "
                                           f"{step:g} deg (a lost or repeated time stamp)")
        n_pos = 360.0 / step
        if abs(n_pos - round(n_pos)) > 1e-6 * n_pos:
            raise DataError(file, channel, f"the encoder step {step:g} deg does not divide 360 deg")
        step = 360.0 / round(n_pos)
        frame = u[0] + step * np.arange(n)
        origin = "file's angle column"
        if step_deg is not None and abs(step - float(step_deg)) > 1e-6 * step:
            raise DataError(file, channel, f"the angle column steps {step:g} deg, the wheel "
                                           f"{360.0 / float(step_deg):.0f}-0 {float(step_deg):g} deg")
    if index is not None:
        x = np.asarray(index, float)
        if x.shape != (n,):
            raise DataError(file, "index", f"{x.size} index samples for {n} time stamps")
        hi = x > 0.5 * (np.nanmax(x) + np.nanmin(x))
        rise = np.flatnonzero(hi[1:] & ~hi[:-1]) + 1
        if rise.size == 0:
            raise DataError(file, "index", "no index pulse in the record")
        frame = frame - frame[rise[0]]
        r = np.mod(frame[rise] + 180.0, 360.0) - 180.0
        bad = np.flatnonzero(np.abs(r) > 0.5 * step)
        if bad.size:
            raise DataError(file, "index", f"sample {rise[bad[0]] + 1}: index pulse {frame[rise[bad[0]]]:g} deg "
                                           "after the first, not a whole revolution (lost time stamps?)")
        period, origin = 360.0, "index pulse"
    return frame, step, period, origin


def _cycles_inside(lo_deg: float, hi_deg: float, file: str, channel: str) -> tuple[int, int]:
    """First engine cycle and number of complete cycles [-] inside ``lo``…``hi`` [deg]."""
    c0 = math.ceil(lo_deg / 720.0 - 1e-9)
    n = math.floor(hi_deg / 720.0 + 1e-9) - c0
    if n < 1:
        raise DataError(file, channel, "no complete engine cycle in the record")
    return c0, n


def _sample_angles(dec: WheelDecode, ts, values, file: str, channel: str):
    """Crank angle [deg] of samples at times ``ts`` [s] (the decode's own edges exactly,
    else a cubic spline of the edges' angles over their times) and the values inside."""
    ts = np.asarray(ts, float)
    v = np.asarray(values, float)
    if v.shape != ts.shape:
        raise DataError(file, channel, f"{v.size} samples for {ts.size} time stamps")
    if ts.shape == dec.edge_times.shape and np.array_equal(ts, dec.edge_times):
        return np.degrees(dec.angle), v, True
    inside = (ts >= dec.edge_times[0]) & (ts <= dec.edge_times[-1])
    if inside.sum() < 2:
        raise DataError(file, channel, "samples do not overlap the crank record")
    from scipy.interpolate import CubicSpline, PchipInterpolator  # only an import needs it

    th = CubicSpline(dec.edge_times, dec.angle)(ts[inside])
    if np.any(np.diff(th) <= 0):
        th = PchipInterpolator(dec.edge_times, dec.angle)(ts[inside])
    return np.degrees(th), v[inside], False


def _on_grid(absang, th_deg, v, cubic: bool, file: str, channel: str) -> np.ndarray:
    """Values ``v`` at angles ``th_deg`` [deg] interpolated at ``absang`` [deg]."""
    if absang[0] < th_deg[0] - 1e-6 or absang[-1] > th_deg[-1] + 1e-6:
        raise DataError(file, channel, f"covers {th_deg[0]:.1f}…{th_deg[-1]:.1f} deg of crank angle, "
                                       f"less than the record's complete cycles "
                                       f"({absang[0]:.1f}…{absang[-1]:.1f} deg)")
    if cubic:
        from scipy.interpolate import CubicSpline  # only an import needs it

        return CubicSpline(th_deg, v)(absang)
    return np.interp(absang, th_deg, v)


def decode_edges(edge_times, wheel: Wheel, phase: PhaseOptions = PhaseOptions(),
                 pressure: PressureOptions = PressureOptions(), pressure_v=None, pressure_t=None,
                 cam_times=None, angle_deg=None, index=None, tdc_deg_of: dict | None = None,
                 file: str = "signal", channel: str = "edge_times") -> RawImport:
    """Crank time stamps — a toothed wheel's edge times or an angle encoder's time per
    step — with their pressures and cam: phased, pressures pegged on the crank grid.

    A wheel with a gap (``"60-2"``) is decoded at its gap (``vsensor.signals.pickup.decode_wheel``), TDC from
    ``phase.gap_end_deg``. A gapless encoder (``"360-0"``, ``"720-0"``, …; or any step when
    ``angle_deg`` gives it) takes the angle of every time stamp from the recording's angle
    column, an index pulse or the count of steps (:func:`encoder_frame`) and TDC from the
    stated convention ``phase.tdc_deg`` (the angle of cylinder 1's firing TDC in that
    frame). Either may take TDC from a motored pressure peak instead
    (``phase.tdc_from="motored_peak"``). The firing revolution: an angle column that counts
    the whole cycle (continuous, or wrapping at 720°) fixes it with the stated TDC;
    otherwise the cam pulses, a cylinder pressure or the engine's speed
    (``phase.phase_from``, ``"auto"`` in that order).

    Pressures sampled at the time stamps themselves (angle-sampled) are put on the crank
    grid by a cubic spline in angle; pressures at other times through the crank angle of
    their times. Every cylinder pressure is pegged per cycle to ``pressure.p_ref``.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Time stamps [s], strictly increasing.
    wheel : Wheel
        ``"N-M"``; M = 0 for an encoder (its step 360/N [deg] is checked against an angle
        column).
    phase : PhaseOptions
        TDC and firing revolution (``tdc_from`` ``"offset"`` or ``"motored_peak"``;
        ``phase_from`` also ``"angle"``: the angle column).
    pressure : PressureOptions
        Scaling, pegging and crank grid of the pressures.
    pressure_v : dict[int, array_like], optional
        Cylinder → pressure [Pa] (or [V] with ``pressure.gain``).
    pressure_t : array_like, optional
        The pressures' sample times [s] (default ``edge_times``: angle-sampled).
    cam_times : array_like, optional
        Cam pulse times [s].
    angle_deg : array_like, shape (K,), optional
        An encoder's angle column [deg].
    index : array_like, shape (K,), optional
        An encoder's index channel at the time stamps.
    tdc_deg_of : dict[int, float], optional
        Firing TDC [deg] of every cylinder of the engine (default {1: 0}).
    file, channel : str
        Named in error messages.

    Returns
    -------
    RawImport
        The phased decode (0 mod 720° = cylinder 1's firing TDC), cam pulses [s] and the
        pegged pressures [Pa] on the crank grid [deg].

    Raises
    ------
    VsensorError
        No TDC convention where one is needed, an option that does not fit the wheel.
    DataError
        Time stamps or angles that do not decode, a phase that cannot be told (naming the
        file and the channel).
    """
    t = _check_times(edge_times, file, channel)
    how: dict = {"assumed": []}
    tdc_of = dict(tdc_deg_of or {1: 0.0})
    pres_t = t if pressure_t is None else np.asarray(pressure_t, float)
    pressures = {}
    for cyl, u in (pressure_v or {}).items():
        u = np.asarray(u, float)
        if u.shape != pres_t.shape:
            raise DataError(file, f"pressure[{cyl}]", f"{u.size} samples for {pres_t.size} times")
        if int(cyl) not in tdc_of:
            raise VsensorError(f"no firing TDC given for pressure cylinder {cyl} (tdc_deg_of)")
        pressures[int(cyl)] = u if pressure.gain is None else scale_pressure(u, pressure.gain, pressure.offset)
    cylinders = tuple(sorted(pressures))
    tdc_from = "motored_peak" if phase.tdc_from in ("motored-peak", "motored_peak") else phase.tdc_from
    if tdc_from not in ("offset", "motored_peak"):
        raise VsensorError(f"tdc_from must be 'offset' or 'motored-peak', got {phase.tdc_from!r}")
    cam = np.asarray(cam_times if cam_times is not None else [], float)
    if wheel.missing:
        if phase.tdc_deg is not None:
            raise VsensorError(f"{file}: tdc_deg (--tdc-deg) is an angle encoder's TDC convention; the wheel "
                               f"{wheel.positions_per_rev}-{wheel.missing} has a gap: give gap_end_deg "
                               "(--gap-end-deg)")
        if angle_deg is not None or index is not None:
            raise VsensorError(f"{file}: an angle or index channel belongs to a gapless encoder (wheel N-0), "
                               f"not to the wheel {wheel.positions_per_rev}-{wheel.missing}")
        dec0 = decode_wheel(t, wheel.with_gap_end(0.0), file=file, channel=channel)
        cycle_known, origin = False, "wheel"
    else:
        frame, step, period, origin = encoder_frame(t.size, angle_deg, index, wheel.pitch_deg, file,
                                                    "angle" if angle_deg is not None else channel)
        n_pos = int(round(360.0 / step))
        wheel = Wheel(f"encoder {n_pos}-0", n_pos, 0, 0.0)
        slot = np.mod(np.round(frame / step), n_pos).astype(int)
        dec0 = WheelDecode(t, np.radians(frame), np.empty(0, int), slot,
                           np.floor((frame - frame[0]) / 360.0 + 1e-9).astype(int), wheel, 0.0, str(file), channel)
        cycle_known = angle_deg is not None and period != 360.0
        how["encoder"] = (f"{n_pos} steps of {step:g} deg per revolution, no gap; angle from the {origin}"
                          + (f" (wrapping at {period:g} deg)" if period else ""))
    if tdc_from == "motored_peak":
        if not cylinders:
            raise VsensorError(f"{file}: tdc_from='motored_peak' needs a pressure channel")
        c = cylinders[0]
        th, pc, _ = _sample_angles(dec0, pres_t, pressures[c], file, f"pressure[{c}]")
        tdc_w = tdc_from_motored_peak(th, pc, loss_angle_deg=phase.loss_angle_deg, file=file,
                                      channel=f"pressure[{c}]")
        dec = dec0.shifted(tdc_of[c] - tdc_w)
        how.update(tdc="motored pressure peak of cylinder %d + loss angle %.3g deg" % (c, phase.loss_angle_deg),
                   phase="motored pressure peak")
        if phase.loss_angle_deg == DEFAULT_LOSS_ANGLE_DEG:
            how["assumed"].append(f"loss angle {DEFAULT_LOSS_ANGLE_DEG} deg (typical value)")
    else:
        if wheel.missing:
            if phase.gap_end_deg is None:
                raise VsensorError("edge times need the wheel's gap position: gap_end_deg (--gap-end-deg DEG: "
                                   "crank angle of the first edge after the gap, cylinder 1 firing TDC = 0), or "
                                   "identified.wheel in the engine file (vsensor identify --motored)")
            dec = dec0.shifted(float(phase.gap_end_deg))
            how["tdc"] = f"given: first edge after the gap at {float(phase.gap_end_deg):g} deg"
        else:
            if phase.tdc_deg is None:
                raise VsensorError(f"{file}: an angle encoder needs its TDC convention: tdc_deg (--tdc-deg DEG: the "
                                   f"angle of cylinder 1's firing TDC in the {origin}), or tdc_from motored-peak "
                                   "(--tdc-from motored-peak, a motored pressure trace)")
            dec = dec0.shifted(-float(phase.tdc_deg))
            how["tdc"] = f"given: cylinder 1 firing TDC at {float(phase.tdc_deg):g} deg of the {origin}"
        method = phase.phase_from
        if method == "auto":
            method = "angle" if cycle_known else ("cam" if cam.size else ("pressure" if cylinders else "speed"))
        if method == "angle":
            if not cycle_known:
                raise VsensorError(f"{file}: phase_from='angle' needs an angle column that counts the 720 deg "
                                   "cycle (continuous or wrapping at 720 deg, no index)")
            sh = 0.0
        elif method == "cam":
            if not cam.size or phase.cam_pulse_deg is None:
                raise VsensorError(f"{file}: phase_from='cam' needs cam pulses and cam_pulse_deg (--cam-pulse-deg)")
            sh = phase_from_cam(dec, cam, phase.cam_pulse_deg, channel=phase.cam_channel)
        elif method == "pressure":
            if not cylinders:
                raise VsensorError(f"{file}: phase_from='pressure' needs a pressure channel (--pressure COLUMN)")
            c = cylinders[0]
            sh = phase_from_pressure(dec, pres_t, pressures[c], tdc_deg=tdc_of[c], channel=f"pressure[{c}]")
        elif method == "speed":
            tdcs = [tdc_of[k] for k in sorted(tdc_of)]
            sh = firing_revolution_from_speed(dec.edge_times, dec.angle, tdcs, file=file, channel=channel)
            how["assumed"].append("firing revolution from the speed's compression dip")
        else:
            raise VsensorError(f"phase_from must be auto, angle, cam, pressure or speed, got {phase.phase_from!r}")
        dec = dec.shifted(sh)
        how["phase"] = "angle column" if method == "angle" else method
    grid = None
    if cylinders:
        samp = {c: _sample_angles(dec, pres_t, pressures[c], file, f"pressure[{c}]") for c in cylinders}
        th0 = samp[cylinders[0]][0]
        c0, n = _cycles_inside(th0[0], th0[-1], file, f"pressure[{cylinders[0]}]")
        step = pressure.step_deg
        g = np.arange(int(round(n * 720.0 / step))) * step
        absang = c0 * 720.0 + g
        rows = []
        for c in cylinders:
            th, v, on_edges = samp[c]
            cubic = on_edges and float(np.median(np.diff(th))) > step
            row = _on_grid(absang, th, v, cubic, file, f"pressure[{c}]")
            rows.append(peg_cycles(absang, row, pressure.p_ref, window_deg=pressure.peg_window_deg,
                                   tdc_deg=tdc_of[c], file=file, channel=f"pressure[{c}]"))
        t0 = float(np.interp(math.radians(absang[0]), dec.angle, dec.edge_times))
        grid = CrankResampled(g, np.stack(rows), float(c0 * 720.0), t0, int(n))
        how["pressure_sampling"] = "angle-sampled (at the time stamps)" if samp[cylinders[0]][2] else "time-sampled"
        how["pegging"] = f"per cycle to {pressure.p_ref:g} Pa over {tuple(pressure.peg_window_deg)} deg"
        how["peg_reference_pa"] = float(pressure.p_ref)
        if pressure.p_ref == 1e5:
            how["assumed"].append("pegging reference 1e5 Pa (ambient)")
    # the gap's (a gapless encoder's: the first time stamp's) crank angle, mod 360
    gap_end = float(np.mod(dec.phase_deg if wheel.missing else np.degrees(dec.angle[0]), 360.0))
    return RawImport(PulseEdges(t, np.ones(t.size), 0.0, "edges", "given", file, channel), dec, cam, grid,
                     cylinders, gap_end, None if phase.cam_pulse_deg is None else float(phase.cam_pulse_deg), how)


def _with_channels(raw: RawImport, rec: Recording, step_deg: float, window_deg, tdc_of: dict) -> RawImport:
    """``raw`` with the recording's manifold pressures and brake torque on its crank grid
    (``channels``), and its cylinder pressures pegged to a recorded intake pressure."""
    dec = raw.decode
    g = raw.pressure if raw.pressure is not None else _grid_of(dec, step_deg)
    absang = g.start_deg + g.angle_deg
    out = {"grid": g}
    for kind in ("intake_pressure", "exhaust_pressure", "brake_torque"):
        ch = rec.get(kind)
        if ch is None:
            continue
        if ch.time is None:
            raise DataError(rec.source, ch.name, f"the {kind.replace('_', ' ')} channel needs its sample times")
        conv = _torque_to_nm if kind == "brake_torque" else pressure_to_pa
        vals = conv(ch.values, ch.unit, rec.source, ch.name)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            raise DataError(rec.source, ch.name, f"sample {bad[0] + 1}: not a finite value")
        th, v, _ = _sample_angles(dec, ch.time, vals, rec.source, ch.name)
        on = _on_grid(absang, th, v, False, rec.source, ch.name)
        out[kind] = on.reshape(g.n_cycles, -1).mean(axis=1) if kind == "brake_torque" else on
    how = dict(raw.how)
    pressure = raw.pressure
    if "intake_pressure" in out and raw.cylinders:
        p_int = out["intake_pressure"]
        rows = np.stack([peg_cycles(absang, row, p_int, window_deg=window_deg, tdc_deg=tdc_of[c],
                                    file=rec.source, channel=f"pressure[{c}]")
                         for c, row in zip(raw.cylinders, pressure.values)])
        pressure = CrankResampled(g.angle_deg, rows, g.start_deg, g.start_time, g.n_cycles)
        name = rec.get("intake_pressure").name
        how["pegging"] = f"per cycle to the recorded intake-manifold pressure ({name}) over {tuple(window_deg)} deg"
        how["peg_reference_pa"] = float(np.mean(p_int))
        how["assumed"] = [a for a in how.get("assumed", []) if not a.startswith("pegging reference")]
    for kind in ("intake_pressure", "exhaust_pressure", "brake_torque"):
        if kind in out:
            how.setdefault("channels", {})[kind] = f"recorded ({rec.get(kind).name})"
    return dataclasses.replace(raw, pressure=pressure, how=how, channels=out)


def _identified_gap(ef: EngineFile) -> float | None:
    """The gap position [deg] ``vsensor identify --motored`` wrote into the engine file."""
    ident = (ef.data.get("identified") or {}).get("wheel") or {}
    return None if ident.get("gap_end_deg") is None else float(ident["gap_end_deg"])


def decode_recording(rec: Recording, engine, phase: PhaseOptions = PhaseOptions(),
                     pressure: PressureOptions = PressureOptions(),
                     pickup_threshold: float | None = None) -> RawImport:
    """Decode a recording's channels with its engine: the raw step of an import.

    A sampled pickup voltage goes through :func:`decode_raw` (with the pressures and the
    cam); tooth edge times or an angle encoder's time stamps (and no pickup) through
    :func:`decode_edges`, with their pressures, the firing revolution from the angle
    column, the cam, a pressure or the engine's speed. Recorded intake/exhaust-manifold
    pressures and brake torque go onto the crank grid (``RawImport.channels``), and a
    recorded intake pressure is the cylinder pressures' pegging reference.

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
        A pressure cylinder the engine does not have, no gap position (or, for an angle
        encoder, no TDC convention) where one is needed.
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
    enc, idx = rec.get("encoder_angle"), rec.get("index_pulse")
    tdc_from = "motored_peak" if phase.tdc_from in ("motored-peak", "motored_peak") else phase.tdc_from
    pres_times = [ch.time for ch in pres.values()]
    pressure_t = pres_times[0] if pres_times else None
    if any(pt is None or pt.shape != pressure_t.shape or not np.array_equal(pt, pressure_t) for pt in pres_times):
        raise DataError(rec.source, ", ".join(ch.name for ch in pres.values()),
                        "the pressure channels need one common time base")
    pres_v = {c: _cylinder_pa(ch, pressure, rec.source) for c, ch in pres.items()} or None
    if pickup is None and (edges is not None or enc is not None):
        t = enc.time if enc is not None else edges.values
        name = enc.name if enc is not None else edges.name
        if enc is not None and enc.time is None:
            raise DataError(rec.source, enc.name, "an angle channel needs its time stamps")
        if enc is not None and wheel.missing:
            raise VsensorError(f"{rec.source}: an angle encoder has no gap: give the wheel as N-0 (e.g. 360-0) or "
                               f"leave it out, not {wheel.positions_per_rev}-{wheel.missing}")
        if idx is not None and (idx.time is None or not np.array_equal(idx.time, t)):
            raise DataError(rec.source, idx.name, "the index channel needs the encoder's time stamps")
        if wheel.missing and gap is None and tdc_from == "offset":
            raise VsensorError("edge times need the wheel's gap position: gap_end_deg (--gap-end-deg DEG: crank "
                               "angle of the first edge after the gap, cylinder 1 firing TDC = 0), or "
                               "identified.wheel in the engine file (vsensor identify --motored)")
        cam_times = rec.cam_pulses.values if rec.cam_pulses is not None else None
        if cam is not None:
            if cam.time is None:
                raise DataError(rec.source, cam.name, "a sampled cam channel needs its sample times")
            cam_times = detect_edges(cam.time, cam.values, kind="pulse", file=rec.source, channel="cam").times
        raw = decode_edges(t, wheel, dataclasses.replace(phase, tdc_from=tdc_from, gap_end_deg=gap),
                           dataclasses.replace(pressure, gain=None, offset=0.0), pressure_v=pres_v, pressure_t=pressure_t, cam_times=cam_times,
                           angle_deg=None if enc is None else enc.values, index=None if idx is None else idx.values,
                           tdc_deg_of=tdc_of, file=rec.source, channel=name)
        return _with_channels(raw, rec, pressure.step_deg, pressure.peg_window_deg, tdc_of)
    if pickup is None:
        raise DataError(rec.source, None, "no crank channel (pickup voltage, edge times or an encoder's angle)")
    if phase.tdc_deg is not None:
        raise VsensorError(f"{rec.source}: tdc_deg (--tdc-deg) is an angle encoder's TDC convention; a sampled "
                           "pickup takes gap_end_deg (--gap-end-deg)")
    if tdc_from == "offset" and gap is None:
        raise VsensorError("give the wheel's gap position (gap_end_deg, --gap-end-deg DEG), or tdc_from "
                           "motored-peak with a motored pressure record, or run vsensor identify --motored first")
    raw = decode_raw(
        pickup.time, pickup.values, wheel,
        pressure_v=pres_v, pressure_t=pressure_t,
        cam_t=None if cam is None else cam.time, cam_v=None if cam is None else cam.values,
        pickup=PickupOptions(kind=rec.pickup_kind, channel=pickup.name, threshold=pickup_threshold),
        phase=dataclasses.replace(phase, tdc_from=tdc_from, gap_end_deg=gap),
        pressure=dataclasses.replace(pressure, tdc_deg_of=pressure.tdc_deg_of or tdc_of, gain=None, offset=0.0),
        file=rec.source)
    return _with_channels(raw, rec, pressure.step_deg, pressure.peg_window_deg, pressure.tdc_deg_of or tdc_of)


def _cylinder_pa(ch, pressure: PressureOptions, file: str) -> np.ndarray:
    """A cylinder pressure channel [Pa]: scaled by the gain [Pa/V] when given, else in the
    unit the recording states (Pa when it states none or an unknown one)."""
    if pressure.gain is not None:
        return scale_pressure(ch.values, pressure.gain, pressure.offset)
    u = str(ch.unit or "").strip().lower()
    return np.asarray(ch.values, float) * PRESSURE_UNITS.get(u, 1.0)


def _grid_of(dec: WheelDecode, step_deg: float = 0.1) -> CrankResampled:  # noqa: D401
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
    g = raw.pressure if raw.pressure is not None else raw.channels.get("grid") or _grid_of(raw.decode)
    t0 = g.start_time
    dec = raw.decode
    th_end = np.radians(g.start_deg + g.n_cycles * 720.0)
    t_end = float(np.interp(th_end, dec.angle, dec.edge_times))
    if rpm is None:
        rpm = g.n_cycles * 2 * 60.0 / (t_end - t0)
    missing = ["optical_edge_times"] + [k for k in ("intake_pressure", "exhaust_pressure", "brake_torque")
                                        if k not in raw.channels] + ["oil_temp_degC", "coolant_temp_degC"] + ([] if raw.cam_pulse_times.size else
                                                        ["cam_pulse_times"])
    if not raw.cylinders:
        missing.append("pressure")
    w = dec.wheel
    keep = (dec.edge_times >= t0 - 1e-12) & (dec.edge_times <= t_end + 1e-12)
    first_edge_deg = float(np.degrees(dec.angle[keep][0]) - g.start_deg)
    # a gapless encoder's "gap": the crank angle of the first edge kept, mod 360 (an engine
    # calibration that stays when the 720 deg phase is dropped, signals.channels.crank_only)
    gap_end = float(raw.gap_end_deg) if w.missing else float(np.mod(first_edge_deg, 360.0))
    sensors = {
        "inductive": {"teeth": int(w.positions_per_rev), "missing": int(w.missing),
                      "gap_end_deg": gap_end, "clock_hz": None,
                      "first_edge_deg": first_edge_deg,
                      "phase_from": str(raw.how.get("phase", "")),
                      "location": ("crank wheel, decoded from the sampled pickup voltage"
                                   if raw.edges.kind != "edges" else "crank wheel, edge times given"
                                   if w.missing else "angle encoder (no gap), its time stamps given")},
        "pressure": {"cylinders": [int(c) for c in raw.cylinders], "step_deg": float(g.angle_deg[1] - g.angle_deg[0]),
                     "sampling": ("angle-sampled at the encoder's steps, put on the crank grid by a cubic "
                                  "spline in angle" if str(raw.how.get("pressure_sampling", "")).startswith("angle")
                                  else "time-sampled, resampled onto the crank grid by the wheel's angle"),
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
        intake_pressure=np.asarray(raw.channels.get("intake_pressure", np.empty(0)), float),
        exhaust_pressure=np.asarray(raw.channels.get("exhaust_pressure", np.empty(0)), float),
        brake_torque=np.asarray(raw.channels.get("brake_torque", np.empty(0)), float),
        oil_temp_degC=np.empty(0),
        coolant_temp_degC=np.empty(0),
    )
