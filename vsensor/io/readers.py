"""Recording formats: a table of readers, and the library's entry point :func:`read`.

Each format is one reader object with

* ``name`` — the format's name (``format=`` of :func:`read`, ``--format`` of the CLI);
* ``options`` — the keyword options its ``read`` takes;
* ``sniff(path, **options) -> bool`` — cheap: the file's extension and/or its first bytes
  or header line, never the whole file;
* ``read(path, **options) -> Recording`` — the file's channels, typed
  (:class:`~vsensor.io.recording.Recording`).

:data:`READERS` holds them by name; a new format is one module with a reader and one
:func:`register_reader` line. The built-in readers:

* ``bench`` — the native bench file (``.npz``, :func:`vsensor.io.bench.load_bench`);
* ``raw`` — text columns (CSV, TSV or whitespace, :func:`vsensor.io.tabular.read_columns`)
  of time [s], the sampled crank pickup voltage [V] and optionally pressure transducer
  voltages and a cam sensor (a fallback: asked only when no other reader recognises a file);
* ``edges`` — a CSV of tooth edge times [s] (:func:`vsensor.io.tabular.read_edge_times`):
  a text file with one column, or an ``edge_time`` column and no pickup column;
* ``mdf`` — an ASAM MDF4 file (``.mf4``, ``.mdf``, or starting with ``MDF``) through the
  optional ``asammdf`` with a channel map (:mod:`vsensor.io.mdf`), crank pickup, edge times
  or an angle encoder's angle channel;
* ``encoder`` — an angle encoder's time-per-degree file: columns of the crank angle [deg]
  and its time stamp [s] at every step (1°, 0.5°, 0.1° …), with the cylinder pressure and
  the manifold pressures sampled at the same steps; CSV or whitespace text with an
  ``angle`` column, or a MATLAB ``.mat`` file (v4–v7.2) of such vectors.

Every column reader (``raw``, ``edges``, ``encoder``) takes pressure columns by cylinder
(``pressure_cols``) and the intake-/exhaust-manifold pressure and brake torque columns
(``intake_col``, ``exhaust_col``, ``torque_col``), in the units the file states.

:func:`read_recording` reads a file (format sniffed unless given) into a ``Recording``;
:func:`read` goes on to bench data: it decodes the recording with the engine
(:func:`vsensor.io.raw.decode_recording`) and assembles and validates a
:class:`~vsensor.io.bench.BenchData` (:func:`vsensor.io.raw.build_bench`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.io.bench import BenchData, load_bench, validate_bench
from vsensor.io.engine import load_engine
from vsensor.io.mdf import read_mdf
from vsensor.io.raw import PhaseOptions, PressureOptions, build_bench, decode_recording, parse_wheel
from vsensor.io.recording import Channel, Recording
from vsensor.io.tabular import MAT_SUFFIX, edge_times_of, read_columns, read_header, read_mat_columns
from vsensor.signals.wheel import Wheel

__all__ = ["READERS", "register_reader", "pressure_columns", "BenchReader", "RawReader", "EdgesReader", "MdfReader",
           "EncoderReader", "detect_format", "read_recording", "read"]

#: Column names that hold tooth edge times in an edge-time CSV.
EDGE_COLUMNS = ("edge_time", "edge_times")
#: Names no text reader takes (binary formats of their own).
BINARY_SUFFIXES = (".mf4", ".mdf", ".npz", MAT_SUFFIX)
#: Options of the manifold-pressure and brake-torque columns every column reader takes.
SIDE_OPTIONS = ("intake_col", "exhaust_col", "torque_col")


def _head(path: Path, n: int = 8) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(n)
    except OSError:
        return b""


def _is_binary(path: Path) -> bool:
    head = _head(path)
    return head.startswith(b"PK") or head.startswith(b"MDF") or b"\0" in head


def pressure_columns(spec) -> dict:
    """Pressure columns of a raw text file by cylinder.

    Parameters
    ----------
    spec : dict, str or sequence of str, optional
        ``{cylinder: column}``, or ``"COLUMN[:CYLINDER]"`` items (cylinder 1 by default),
        as ``--pressure`` takes them.

    Returns
    -------
    dict[int, str]
        Cylinder → column name.
    """
    if spec is None:
        return {}
    if isinstance(spec, dict):
        return {int(c): str(col) for c, col in spec.items()}
    out = {}
    for it in [spec] if isinstance(spec, str) else spec:
        col, _, cyl = str(it).rpartition(":") if ":" in str(it) else (str(it), "", "1")
        try:
            c = int(cyl)
        except ValueError:
            raise VsensorError(f"--pressure {it!r}: give COLUMN or COLUMN:CYLINDER") from None
        out[c] = col
    return out


def _side_channels(table, t, intake_col=None, exhaust_col=None, torque_col=None, index_col=None) -> list:
    """The manifold pressure, brake torque and index columns of ``table`` at the times ``t`` [s]."""
    out = []
    for col, kind in ((intake_col, "intake_pressure"), (exhaust_col, "exhaust_pressure"),
                      (torque_col, "brake_torque"), (index_col, "index_pulse")):
        if col:
            v = table.column(col)
            if v.size != t.size:
                raise DataError(table.path, col, f"{v.size} samples, the time column {t.size}")
            out.append(Channel(col, v, table.units.get(col, ""), kind, time=t))
    return out


def _pressure_channels(table, t, pressure_cols) -> list:
    out = []
    for c, col in pressure_columns(pressure_cols).items():
        v = table.column(col)
        if v.size != t.size:
            raise DataError(table.path, col, f"{v.size} samples, the time column {t.size}")
        out.append(Channel(col, v, table.units.get(col, ""), "pressure", time=t, cylinder=c))
    return out


class BenchReader:
    """The native bench file (``.npz``): already decoded, read with the validating loader."""

    name = "bench"
    options = ()

    def sniff(self, path, **options) -> bool:
        """Whether ``path`` looks like a bench file.

        Parameters
        ----------
        path : str or Path
            The file.
        **options
            Ignored.

        Returns
        -------
        bool
            True for a ``.npz`` name holding a zip archive.
        """
        p = Path(path)
        return p.suffix.lower() == ".npz" and _head(p, 2) == b"PK"

    def read(self, path) -> Recording:
        """Load a bench file.

        Parameters
        ----------
        path : str or Path
            The ``.npz`` file.

        Returns
        -------
        Recording
            Format ``"bench"``: ``bench`` the loaded data, ``engine`` its engine, channels the
            inductive edge times [s] and cam pulse times [s].
        """
        bench = load_bench(path)
        chans = [Channel("inductive_edge_times", bench.inductive_edge_times, "s", "edge_times")]
        if bench.cam_pulse_times.size:
            chans.append(Channel("cam_pulse_times", bench.cam_pulse_times, "s", "cam_pulse_times"))
        ind = (bench.meta.get("sensors") or {}).get("inductive") or {}
        wheel = None
        if ind.get("teeth") and ind.get("missing") is not None:
            wheel = parse_wheel(f"{int(ind['teeth'])}-{int(ind['missing'])}", float(ind.get("gap_end_deg") or 0.0))
        return Recording(str(path), self.name, tuple(chans), wheel=wheel, engine=load_engine(Path(path)),
                         bench=bench)


class RawReader:
    """Text columns of a data logger: time, the crank pickup voltage, pressures, a cam."""

    name = "raw"
    #: Claims any text file of columns: asked only when no other reader recognises a file.
    fallback = True
    options = ("time_col", "time_scale", "pickup_col", "pickup_kind", "pressure_cols", "cam_col") + SIDE_OPTIONS

    def sniff(self, path, pickup_col: str = "pickup", **options) -> bool:
        """Whether ``path`` is a text file of columns that is not an edge-time CSV.

        Parameters
        ----------
        path : str or Path
            The file.
        pickup_col : str
            The pickup column's name.
        **options
            Ignored.

        Returns
        -------
        bool
            True if this reader takes the file.
        """
        p = Path(path)
        if p.suffix.lower() in BINARY_SUFFIXES or _is_binary(p):
            return False
        names = read_header(p)
        return names is not None and not _edge_layout(names, pickup_col)

    def read(self, path, time_col: str = "time", time_scale: float = 1.0, pickup_col: str = "pickup",
             pickup_kind: str = "pulse", pressure_cols=None, cam_col: str | None = None,
             intake_col: str | None = None, exhaust_col: str | None = None,
             torque_col: str | None = None) -> Recording:
        """Read the columns of a raw logger file.

        Parameters
        ----------
        path : str or Path
            The text file.
        time_col : str
            The time column.
        time_scale : float
            Factor from the file's time unit to s [s per unit].
        pickup_col : str
            The pickup voltage column [V].
        pickup_kind : {"pulse", "bipolar"}
            Conditioned pulse train or raw inductive coil voltage.
        pressure_cols : dict or sequence of str, optional
            Pressure columns by cylinder (:func:`pressure_columns`), voltage [V] or Pa.
        cam_col : str, optional
            The cam sensor voltage column [V].
        intake_col, exhaust_col : str, optional
            Intake-/exhaust-manifold pressure columns (Pa, kPa, bar … as the file states).
        torque_col : str, optional
            Brake torque column [N m].

        Returns
        -------
        Recording
            Format ``"raw"``: the pickup voltage [V] with its sample times [s], pressures by
            cylinder, the cam voltage [V], manifold pressures and brake torque where given.
        """
        table = read_columns(path)
        t = table.column(time_col) * time_scale
        chans = [Channel(pickup_col, table.column(pickup_col), table.units.get(pickup_col, ""),
                         "pickup_voltage", time=t)]
        chans += _pressure_channels(table, t, pressure_cols)
        chans += _side_channels(table, t, intake_col, exhaust_col, torque_col)
        if cam_col:
            chans.append(Channel(cam_col, table.column(cam_col), table.units.get(cam_col, ""), "cam_voltage", time=t))
        return Recording(str(path), self.name, tuple(chans), pickup_kind=pickup_kind)


def _edge_layout(names, pickup_col: str) -> bool:
    return len(names) == 1 or (pickup_col not in names and any(n in names for n in EDGE_COLUMNS))


class EdgesReader:
    """A CSV of crank tooth edge times."""

    name = "edges"
    options = ("edge_col", "time_scale", "pickup_col", "pressure_cols") + SIDE_OPTIONS

    def sniff(self, path, pickup_col: str = "pickup", **options) -> bool:
        """Whether ``path`` is a text file with one column, or an edge-time column and no
        pickup column.

        Parameters
        ----------
        path : str or Path
            The file.
        pickup_col : str
            The pickup column's name (its presence makes the file a raw one).
        **options
            Ignored.

        Returns
        -------
        bool
            True if this reader takes the file.
        """
        p = Path(path)
        if p.suffix.lower() in BINARY_SUFFIXES or _is_binary(p):
            return False
        names = read_header(p)
        return names is not None and _edge_layout(names, pickup_col)

    def read(self, path, edge_col: str | None = None, time_scale: float = 1.0,
             pickup_col: str = "pickup", pressure_cols=None, intake_col: str | None = None,
             exhaust_col: str | None = None, torque_col: str | None = None) -> Recording:
        """Read the edge times, and the columns sampled at them.

        Parameters
        ----------
        path : str or Path
            The text file.
        edge_col : str, optional
            The column of the edge times (default the only one, or ``edge_time``…).
        time_scale : float
            Factor from the file's time unit to s [s per unit].
        pickup_col : str
            Unused (for sniffing only).
        pressure_cols : dict or sequence of str, optional
            Pressure columns by cylinder (:func:`pressure_columns`), one sample per edge
            (angle-sampled), [Pa] or as the file states (or [V] with a gain).
        intake_col, exhaust_col : str, optional
            Intake-/exhaust-manifold pressure columns, one sample per edge.
        torque_col : str, optional
            Brake torque column [N m], one sample per edge.

        Returns
        -------
        Recording
            An ``edge_times`` channel [s], and the pressure, manifold and torque channels
            given (their times the edge times).
        """
        table = read_columns(path)
        t = edge_times_of(table, edge_col, time_scale)
        chans = [Channel(edge_col or "edge_time", t, "s", "edge_times")]
        chans += _pressure_channels(table, t, pressure_cols)
        chans += _side_channels(table, t, intake_col, exhaust_col, torque_col)
        return Recording(str(path), self.name, tuple(chans))


class EncoderReader:
    """An angle encoder's time-per-degree file: angle, time stamp, pressures at every step."""

    name = "encoder"
    options = ("angle_col", "time_col", "time_scale", "pressure_cols", "index_col") + SIDE_OPTIONS

    def sniff(self, path, angle_col: str = "angle", time_col: str = "time", **options) -> bool:
        """Whether ``path`` is an encoder file: a ``.mat`` file, or text columns with an angle
        and a time column.

        Parameters
        ----------
        path : str or Path
            The file.
        angle_col, time_col : str
            The angle and time columns' names.
        **options
            Ignored.

        Returns
        -------
        bool
            True if this reader takes the file.
        """
        p = Path(path)
        if p.suffix.lower() == MAT_SUFFIX:
            return True
        if p.suffix.lower() in BINARY_SUFFIXES or _is_binary(p):
            return False
        names = read_header(p)
        return names is not None and angle_col in names and time_col in names

    def read(self, path, angle_col: str = "angle", time_col: str = "time", time_scale: float = 1.0,
             pressure_cols=None, index_col: str | None = None, intake_col: str | None = None,
             exhaust_col: str | None = None, torque_col: str | None = None) -> Recording:
        """Read the encoder's angle and time stamps and the columns sampled at them.

        Parameters
        ----------
        path : str or Path
            A text file of columns or a ``.mat`` file of vectors.
        angle_col : str
            The crank angle column [deg] (``rad`` when its unit says so); it may wrap at
            360° or 720°.
        time_col : str
            The time stamp of every step [s] (``ms``/``us`` by its unit, or ``time_scale``).
        time_scale : float
            Factor from the file's time unit to s [s per unit].
        pressure_cols : dict or sequence of str, optional
            Cylinder pressure columns by cylinder (:func:`pressure_columns`), angle-sampled.
        index_col : str, optional
            The encoder's index pulse (once per revolution) at every step.
        intake_col, exhaust_col : str, optional
            Intake-/exhaust-manifold pressure columns (Pa, kPa, bar … as the file states).
        torque_col : str, optional
            Brake torque column [N m].

        Returns
        -------
        Recording
            An ``encoder_angle`` channel [deg] with the time stamps [s], the pressures,
            manifold pressures, torque and index given; the wheel ``"N-0"`` of the angle's
            step.
        """
        p = Path(path)
        table = read_mat_columns(p) if p.suffix.lower() == MAT_SUFFIX else read_columns(p)
        t = edge_times_of(table, time_col, time_scale)
        a = table.column(angle_col)
        if a.size != t.size:
            raise DataError(table.path, angle_col, f"{a.size} samples, the time column {t.size}")
        unit = table.units.get(angle_col, "").strip().lower()
        if unit in ("rad", "radian", "radians"):
            a = a * (180.0 / 3.141592653589793)
        elif unit not in ("", "deg", "degree", "degrees", "°", "degca", "deg ca", "cad"):
            raise DataError(table.path, angle_col, f"unit {unit!r}: give the angle in deg (or rad)")
        d = a[1:] - a[:-1]
        pos = d[d > 0]
        if pos.size == 0:
            raise DataError(table.path, angle_col, "the angle never increases")
        step = float(sorted(pos)[pos.size // 2])
        n = max(3, int(round(360.0 / step)))
        chans = [Channel(angle_col, a, "deg", "encoder_angle", time=t)]
        chans += _pressure_channels(table, t, pressure_cols)
        chans += _side_channels(table, t, intake_col, exhaust_col, torque_col, index_col)
        return Recording(str(path), self.name, tuple(chans), wheel=Wheel(f"encoder {n}-0", n, 0, 0.0))


class MdfReader:
    """An ASAM MDF4 file and its channel map (``asammdf`` needed to read it)."""

    name = "mdf"
    options = ("map",)

    def sniff(self, path, **options) -> bool:
        """Whether ``path`` is an MDF file: a ``.mf4``/``.mdf`` name, or starting with ``MDF``.

        Parameters
        ----------
        path : str or Path
            The file.
        **options
            Ignored.

        Returns
        -------
        bool
            True if this reader takes the file.
        """
        p = Path(path)
        return p.suffix.lower() in (".mf4", ".mdf") or _head(p, 3) == b"MDF"

    def read(self, path, map=None) -> Recording:
        """Read the mapped channels.

        Parameters
        ----------
        path : str or Path
            The MDF file.
        map : ChannelMap, dict, str or Path
            Which MDF channel is what (:func:`vsensor.io.mdf.load_channel_map`).

        Returns
        -------
        Recording
            Pickup voltage (or, without one, the edge times or an angle encoder's angle
            [deg] with its time stamps and the wheel ``"N-0"`` of its step), pressures by
            cylinder, cam, cam pulse times, manifold pressures and brake torque as mapped.
        """
        if not map:
            raise VsensorError("--format mdf needs --map CHANNELS.toml (map=: which MDF channel is what)")
        m = read_mdf(path, map)
        chans = []
        ch = m.get("pickup")
        if ch is not None:
            chans.append(Channel(ch.name, ch.samples, ch.unit, "pickup_voltage", time=ch.time))
        elif m.get("edge_times") is not None:
            ch = m.get("edge_times")
            chans.append(Channel(ch.name, ch.samples, ch.unit or "s", "edge_times"))
        wheel = None
        if ch is None and m.get("angle") is not None:  # an angle encoder: angle [deg] per time stamp
            ch = m.get("angle")
            a = np.asarray(ch.samples, float) * (180.0 / np.pi if ch.unit.strip().lower() == "rad" else 1.0)
            d = np.diff(a)
            if not np.any(d > 0):
                raise DataError(path, ch.name, "the angle never increases")
            n = max(3, int(round(360.0 / float(np.median(d[d > 0])))))
            chans.append(Channel(ch.name, a, "deg", "encoder_angle", time=ch.time))
            wheel = Wheel(f"encoder {n}-0", n, 0, 0.0)
        for c, ch in m.pressure.items():
            chans.append(Channel(ch.name, ch.samples, ch.unit, "pressure", time=ch.time, cylinder=c))
        for role, kind in (("cam", "cam_voltage"), ("intake_pressure", "intake_pressure"),
                           ("exhaust_pressure", "exhaust_pressure"), ("brake_torque", "brake_torque")):
            if m.get(role) is not None:
                ch = m.get(role)
                chans.append(Channel(ch.name, ch.samples, ch.unit, kind, time=ch.time))
        if m.get("cam_pulse_times") is not None:
            ch = m.get("cam_pulse_times")
            chans.append(Channel(ch.name, ch.samples, ch.unit or "s", "cam_pulse_times"))
        return Recording(str(path), self.name, tuple(chans), pickup_kind=m.channel_map.pickup_kind, wheel=wheel)


#: The readers by format name, in sniffing order.
READERS: dict = {}


def register_reader(reader) -> None:
    """Add a recording format (or replace the reader of that name).

    Parameters
    ----------
    reader : object
        With ``name`` (str), ``options`` (tuple of str), ``sniff(path, **options) -> bool``
        and ``read(path, **options) -> Recording``; optionally ``fallback = True`` for a
        reader that claims files generally (asked only when no other reader recognises one).

    Returns
    -------
    None
    """
    for attr in ("name", "options", "sniff", "read"):
        if not hasattr(reader, attr):
            raise VsensorError(f"a reader needs '{attr}' (name, options, sniff, read), {reader!r} has none")
    READERS[str(reader.name)] = reader


for _reader in (BenchReader(), RawReader(), EdgesReader(), MdfReader(), EncoderReader()):
    register_reader(_reader)


def detect_format(path, format: str | None = None, **options) -> str:
    """The format of a recording: ``format`` if given (checked), else the one reader that
    recognises the file (fallback readers, such as ``raw`` for any text columns, only when
    no other one does).

    Parameters
    ----------
    path : str or Path
        The file.
    format : str, optional
        A name in :data:`READERS`.
    **options
        Reader options (some sniffers use them, e.g. ``pickup_col``).

    Returns
    -------
    str
        The format name.

    Raises
    ------
    DataError
        No such file; no reader recognises it; or several do (the choice is ambiguous).
    VsensorError
        An unknown ``format``.
    """
    p = Path(path)
    if format is not None:
        if format not in READERS:
            raise VsensorError(f"format must be one of {', '.join(READERS)}, got {format!r}")
        return format
    if not p.is_file():
        raise DataError(p, None, "no such file")
    hits = [name for name, r in READERS.items() if not getattr(r, "fallback", False) and r.sniff(p, **options)]
    if not hits:
        hits = [name for name, r in READERS.items() if getattr(r, "fallback", False) and r.sniff(p, **options)]
    if not hits:
        raise DataError(p, None, f"no reader recognises this file (formats: {', '.join(READERS)}); "
                                 "give the format (format=, --format)")
    if len(hits) > 1:
        raise DataError(p, None, f"ambiguous: could be read as {' or '.join(hits)}; give the format "
                                 "(format=, --format)")
    return hits[0]


def read_recording(path, format: str | None = None, wheel: str | Wheel | None = None,
                   engine=None, **options) -> Recording:
    """Read a recording file into typed channels (no decoding).

    Parameters
    ----------
    path : str or Path
        The file.
    format : str, optional
        A name in :data:`READERS`; default sniffed (:func:`detect_format`).
    wheel : str or Wheel, optional
        The crank wheel, ``"N-M"`` (e.g. ``"60-2"``, the default for raw formats) or a
        :class:`~vsensor.signals.wheel.Wheel` (its ``gap_end_deg`` [deg]).
    engine : EngineFile, EngineSpec, dict, str or Path, optional
        The engine the recording is of (any :func:`vsensor.io.engine.load_engine` source).
    **options
        The reader's options (see each reader's ``read``); None values are left out.

    Returns
    -------
    Recording
        The file's channels with their units, the wheel, the engine (if given) and the
        format that read it.

    Raises
    ------
    VsensorError
        An unknown format, or an option the format's reader does not take.
    DataError
        The file is missing, unrecognised, ambiguous or unreadable (naming file and channel).
    """
    opts = {k: v for k, v in options.items() if v is not None}
    fmt = detect_format(path, format, **opts)
    reader = READERS[fmt]
    unknown = sorted(set(opts) - set(reader.options))
    if unknown:
        raise VsensorError(f"{path}: the {fmt} reader takes no option {', '.join(unknown)} "
                           f"(it takes: {', '.join(reader.options) or 'none'})")
    rec = reader.read(Path(path), **opts)
    changes = {}
    if wheel is not None:
        changes["wheel"] = wheel if isinstance(wheel, Wheel) else parse_wheel(wheel)
    elif rec.wheel is None:
        changes["wheel"] = parse_wheel("60-2")
    if engine is not None:
        changes["engine"] = load_engine(engine)
    return rec.replace(**changes) if changes else rec


_PHASE = {f.name for f in dataclasses.fields(PhaseOptions)}
_PRESSURE = {f.name for f in dataclasses.fields(PressureOptions)}


def read(path, format: str | None = None, engine=None, wheel: str | Wheel | None = None,
         load: float = 0.0, rpm: float | None = None, ambient: float | None = None,
         phase: PhaseOptions | None = None, pressure: PressureOptions | None = None,
         pickup_threshold: float | None = None, **options) -> BenchData:
    """Read a recording file into bench data: the library's entry point for own recordings.

    Parameters
    ----------
    path : str or Path
        The recording: a bench file, raw logger text, an edge-time CSV or an MDF4 file.
    format : str, optional
        A name in :data:`READERS`; default sniffed from the file.
    engine : EngineFile, EngineSpec, dict, str or Path, optional
        The engine (any :func:`vsensor.io.engine.load_engine` source): required for a raw
        format; for a bench file it replaces the file's own engine in memory.
    wheel : str or Wheel, optional
        The crank wheel ``"N-M"`` (default 60-2).
    load : float
        Load setpoint as a fraction of full load [-] (a raw recording does not tell).
    rpm : float, optional
        Speed setpoint [RPM]; default the record's mean speed.
    ambient : float, optional
        Ambient pressure [Pa] stored in the bench metadata.
    phase : PhaseOptions, optional
        TDC and firing revolution (:class:`vsensor.io.raw.PhaseOptions`).
    pressure : PressureOptions, optional
        Pressure scaling, pegging and grid (:class:`vsensor.io.raw.PressureOptions`).
    pickup_threshold : float, optional
        Pickup detection threshold [-], a fraction of the envelope (0–1; ``--pickup-threshold``);
        default found from the signal (:func:`vsensor.signals.pickup.detect_edges`).
    **options
        The reader's options (``pressure_cols``, ``time_col``, ``edge_col``, ``map`` …: see
        each reader's ``read``), and any field of ``PhaseOptions`` or ``PressureOptions``
        by name (``gap_end_deg=57``, ``gain=1e6`` …), which override ``phase`` /
        ``pressure``.

    Returns
    -------
    BenchData
        Validated; channels a raw recording lacks are empty and listed in
        ``meta["import"]["missing_channels"]``.

    Raises
    ------
    VsensorError
        No engine for a raw format, unknown options, an undecodable setting.
    DataError
        The file is missing, unrecognised, ambiguous or does not decode (naming file and
        channel).
    """
    ef = load_engine(engine) if engine is not None else None
    ph = {k: options.pop(k) for k in list(options) if k in _PHASE}
    pr = {k: options.pop(k) for k in list(options) if k in _PRESSURE}
    rec = read_recording(path, format, wheel=wheel, **options)
    if rec.bench is not None:
        if ph or pr or phase or pressure or pickup_threshold is not None:
            raise VsensorError(f"{path}: a bench file is decoded already: no phase, pressure or pickup options")
        b = rec.bench
        return b if ef is None else dataclasses.replace(b, meta={**b.meta, "engine": ef.spec.to_dict()})
    if ef is None:
        raise VsensorError(f"{path}: a {rec.format} recording needs its engine (engine=: an engine file, "
                           "a dict or an EngineSpec)")
    phase = dataclasses.replace(phase or PhaseOptions(), **ph)
    pressure = dataclasses.replace(pressure or PressureOptions(), **pr)
    raw = decode_recording(rec, ef, phase, pressure, pickup_threshold=pickup_threshold)
    bench = build_bench(raw, ef.spec, load=load, rpm=rpm, source=Path(path).name,
                        engine_file=str(engine) if isinstance(engine, (str, Path)) else ef.source,
                        engine_defaults=ef.defaulted)
    if ambient is not None:
        bench.meta["ambient_pressure_pa"] = float(ambient)
    return validate_bench(bench, str(path))
