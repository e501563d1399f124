"""ASAM MDF4 (``.mf4``) recordings through ``asammdf``.

``asammdf`` is an optional dependency (``pip install asammdf``): importing this module
works without it, reading raises :class:`~vsensor.errors.VsensorError` saying how to
install it.

Which MDF channel holds what is said by a small **channel map** — a dict, or a JSON or
TOML file (:func:`load_channel_map`)::

    # engine_channels.toml
    pickup = "CrankSensor_V"        # raw pickup voltage (time-sampled)
    pickup_kind = "bipolar"         # "pulse" (conditioned, default) or "bipolar" (inductive)
    cam = "CamSensor_V"             # optional: cam phase sensor voltage
    edge_times = "CrankEdges"       # optional instead of pickup: tooth edge time stamps
    angle = "CrankAngle"            # optional instead of pickup: an angle encoder's angle [deg]
    intake_pressure = "MAP"         # optional: manifold pressures, brake torque
    brake_torque = "Torque"
    [pressure]                      # optional: pressure transducer voltage per cylinder
    1 = "Cyl1_Pressure_V"

A channel may also be given as ``{name = "...", group = 3}`` when its name is in several
channel groups. ``pressure = "Cyl1"`` alone means cylinder 1. Times come from each
channel's own master (time) channel, in s.
"""

from __future__ import annotations

import contextlib
import gc
import io
import json
import logging
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.io.atomic import read_text

__all__ = ["ROLES", "ChannelRef", "ChannelMap", "MdfChannel", "MdfRecording", "load_channel_map",
           "read_mdf", "list_channels"]

#: Keys a channel map may hold (a misspelt key is an error, not silently ignored).
ROLES = ("pickup", "pickup_kind", "cam", "edge_times", "cam_pulse_times", "pressure",
         "intake_pressure", "exhaust_pressure", "angle", "brake_torque")
#: The roles that name one channel each (``pressure`` names one per cylinder).
_SINGLE = ("pickup", "cam", "edge_times", "cam_pulse_times", "intake_pressure", "exhaust_pressure", "angle",
           "brake_torque")


@dataclass(frozen=True)
class ChannelRef:
    """An MDF channel: its name and, where the name is ambiguous, its group index.

    Attributes
    ----------
    name : str
        The channel's name in the file, as ``asammdf`` lists it.
    group : int or None
        Index of the channel group [-] (0 first) that holds the channel; ``None`` when the
        name occurs in one group only.
    """

    name: str
    group: int | None = None


@dataclass(frozen=True)
class ChannelMap:
    """Which MDF channel plays which role.

    Attributes
    ----------
    pickup : ChannelRef or None
        The crank pickup, a sampled voltage [V].
    pickup_kind : str
        ``"pulse"`` or ``"bipolar"`` (see :func:`vsensor.signals.pickup.detect_edges`).
    cam : ChannelRef or None
        The cam phase sensor, a sampled voltage [V].
    edge_times : ChannelRef or None
        A channel whose *values* are the crank's tooth edge time stamps [s] (instead of
        ``pickup``).
    cam_pulse_times : ChannelRef or None
        A channel whose *values* are the cam pulse time stamps [s] (instead of ``cam``).
    pressure : dict[int, ChannelRef]
        Cylinder number → pressure transducer channel (sampled [Pa or V]).
    intake_pressure : ChannelRef or None
        The intake-manifold pressure, sampled [Pa or V].
    exhaust_pressure : ChannelRef or None
        The exhaust-manifold pressure, sampled [Pa or V].
    angle : ChannelRef or None
        An angle encoder's crank angle [deg] at every step, its master channel the time
        stamps [s] (instead of ``pickup``); channels of its group are angle-sampled.
    brake_torque : ChannelRef or None
        The dynamometer's brake torque, sampled [N m].
    source : str
        Where the map came from (file name or "dict"), for messages.
    """

    pickup: ChannelRef | None = None
    pickup_kind: str = "pulse"
    cam: ChannelRef | None = None
    edge_times: ChannelRef | None = None
    cam_pulse_times: ChannelRef | None = None
    pressure: dict = field(default_factory=dict)
    intake_pressure: ChannelRef | None = None
    exhaust_pressure: ChannelRef | None = None
    angle: ChannelRef | None = None
    brake_torque: ChannelRef | None = None
    source: str = "dict"

    def refs(self) -> dict:
        """Role → ChannelRef of every mapped channel (pressures as ``pressure[N]``).

        Returns
        -------
        dict[str, ChannelRef]
            The mapped roles (a :data:`ROLES` name, or ``pressure[N]`` for cylinder N) and
            their channels, unmapped roles left out.
        """
        out = {r: getattr(self, r) for r in _SINGLE if getattr(self, r) is not None}
        out.update({f"pressure[{c}]": ref for c, ref in sorted(self.pressure.items())})
        return out


def _ref(value, key, source) -> ChannelRef:
    if isinstance(value, str) and value:
        return ChannelRef(value)
    if isinstance(value, dict) and isinstance(value.get("name"), str):
        extra = set(value) - {"name", "group"}
        if extra:
            raise VsensorError(f"{source}: channel map '{key}': unknown keys {sorted(extra)} "
                               "(use name and group)")
        g = value.get("group")
        if g is not None and (not isinstance(g, int) or isinstance(g, bool) or g < 0):
            raise VsensorError(f"{source}: channel map '{key}': group must be a group index >= 0")
        return ChannelRef(value["name"], g)
    raise VsensorError(f"{source}: channel map '{key}': give a channel name or "
                       f"{{name = ..., group = ...}}, got {value!r}")


def load_channel_map(spec, source: str | None = None) -> ChannelMap:
    """A :class:`ChannelMap` from a dict or a ``.json``/``.toml`` file.

    Parameters
    ----------
    spec : dict, str or Path
        The mapping, or the path of a JSON or TOML file holding it.
    source : str, optional
        Name used in messages (default the file name, or "dict").

    Returns
    -------
    ChannelMap
        The validated map: every key a :data:`ROLES` name, at least one crank channel
        (``pickup``, ``edge_times`` or ``angle``).

    Raises
    ------
    VsensorError
        Unreadable file, unknown keys, bad channel references, no crank channel.
    """
    if isinstance(spec, (str, Path)):
        p = Path(spec)
        source = source or str(p)
        text = read_text(p, "channel map", 1024 * 1024)  # UTF-8/16/32 with a BOM, else Latin-1
        try:
            if p.suffix.lower() == ".toml":
                try:
                    import tomllib
                except ModuleNotFoundError:  # Python 3.10
                    import tomli as tomllib  # type: ignore[no-redef]
                data = tomllib.loads(text)
            else:
                data = json.loads(text)
        except ModuleNotFoundError:
            raise VsensorError(f"{p}: reading TOML on Python 3.10 needs 'tomli' (pip install "
                               "tomli), or write the map as JSON") from None
        except ValueError as e:  # json.JSONDecodeError and tomllib.TOMLDecodeError
            raise VsensorError(f"{p}: not a valid {p.suffix.lstrip('.').upper() or 'JSON'} "
                               f"channel map: {e}") from None
        except RecursionError:
            raise VsensorError(f"{p}: channel map nested too deeply") from None
    else:
        data = dict(spec)
        source = source or "dict"
    if not isinstance(data, dict):
        raise VsensorError(f"{source}: a channel map is a table of role = channel name")
    unknown = sorted(set(data) - set(ROLES))
    if unknown:
        raise VsensorError(f"{source}: unknown channel-map keys {unknown} (allowed: {', '.join(ROLES)})")
    kw = {}
    for key in _SINGLE:
        if data.get(key) is not None:
            kw[key] = _ref(data[key], key, source)
    kind = data.get("pickup_kind", "pulse")
    if kind not in ("pulse", "bipolar"):
        raise VsensorError(f"{source}: pickup_kind must be 'pulse' or 'bipolar', got {kind!r}")
    pres = data.get("pressure")
    pressure = {}
    if isinstance(pres, (str, dict)) and not (isinstance(pres, dict) and "name" in pres):
        items = {"1": pres}.items() if isinstance(pres, str) else pres.items()
        for cyl, ref in items:
            try:
                c = int(cyl)
            except ValueError:
                raise VsensorError(f"{source}: channel map 'pressure': keys are cylinder numbers, "
                                   f"got {cyl!r}") from None
            if c < 1:
                raise VsensorError(f"{source}: channel map 'pressure': cylinder {c} < 1")
            pressure[c] = _ref(ref, f"pressure.{cyl}", source)
    elif isinstance(pres, dict):
        pressure[1] = _ref(pres, "pressure", source)
    elif pres is not None:
        raise VsensorError(f"{source}: channel map 'pressure': a channel name or a table of "
                           "cylinder = channel name")
    if "pickup" not in kw and "edge_times" not in kw and "angle" not in kw:
        raise VsensorError(f"{source}: the channel map names no crank channel: give 'pickup' "
                           "(sampled voltage), 'edge_times' or 'angle' (an angle encoder)")
    return ChannelMap(pickup_kind=kind, pressure=pressure, source=source, **kw)


@dataclass(frozen=True)
class MdfChannel:
    """One channel read from an MDF file.

    Attributes
    ----------
    name : str
        The channel's name in the file.
    time : ndarray, shape (N,)
        Time stamps [s] of the samples (the channel group's master channel).
    samples : ndarray, shape (N,)
        Values (float64), in ``unit``.
    unit : str
        The unit the file states for the samples (e.g. ``"V"``, ``"bar"``; empty if none).
    """

    name: str
    time: np.ndarray
    samples: np.ndarray
    unit: str


@dataclass(frozen=True)
class MdfRecording:
    """The mapped channels of an MDF file: ``channels`` role → :class:`MdfChannel`
    (pressures under ``pressure[N]``), plus the map and the file.

    Attributes
    ----------
    path : str
        The MDF file read.
    channels : dict[str, MdfChannel]
        Role (a :data:`ROLES` name, or ``pressure[N]`` for cylinder N) → the channel read.
    channel_map : ChannelMap
        The map the channels were read with.
    """

    path: str
    channels: dict
    channel_map: ChannelMap

    def get(self, role: str) -> MdfChannel | None:
        """The channel of ``role`` or ``None`` if not mapped.

        Parameters
        ----------
        role : str
            A :data:`ROLES` name, or ``pressure[N]``.

        Returns
        -------
        MdfChannel or None
            The channel read for ``role``.
        """
        return self.channels.get(role)

    @property
    def pressure(self) -> dict:
        """Cylinder → :class:`MdfChannel` of the pressure channels [Pa or V, as read].

        Keyed by cylinder number, ascending; the samples in the unit the file states.
        """
        return {c: self.channels[f"pressure[{c}]"] for c in sorted(self.channel_map.pressure)}


def _asammdf():
    try:
        import asammdf
    except ImportError:
        raise VsensorError("reading MDF4 files needs the 'asammdf' package: pip install asammdf "
                           "(it is an optional dependency of vsensor)") from None
    return asammdf


@contextlib.contextmanager
def _quiet_reader():
    """Silence asammdf while it reads: its loggers, its warnings, what it prints to stderr,
    and the "Exception ignored in __del__" traceback of a half-opened file (collected
    here, inside), so that a bad file shows only vsensor's one-line error."""
    loggers = [logging.getLogger(n) for n in ("asammdf", "canmatrix")]
    levels = [(lg, lg.disabled) for lg in loggers]
    hook = sys.unraisablehook
    try:
        for lg in loggers:
            lg.disabled = True
        sys.unraisablehook = lambda unraisable: None
        with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
            warnings.simplefilter("ignore")
            try:
                yield
            finally:
                gc.collect()  # a half-built reader's __del__ runs now, while quiet
    finally:
        sys.unraisablehook = hook
        for lg, was in levels:
            lg.disabled = was


def _open_mdf(asammdf, p: Path):
    """``asammdf.MDF(p)``, quietly; a file it cannot read is a :class:`DataError`."""
    problem = None
    with _quiet_reader():
        try:
            return asammdf.MDF(str(p))
        except Exception as e:  # noqa: BLE001 - asammdf raises MdfException and others on a non-MDF file
            problem = f"not a readable MDF file ({type(e).__name__}: {' '.join(str(e).split())})"
            del e
    raise DataError(p, None, problem)


def list_channels(path) -> list[str]:
    """Names of all channels in an MDF file (master channels included).

    Parameters
    ----------
    path : str or Path
        The MDF file.

    Returns
    -------
    list of str
        The channel names, sorted.
    """
    asammdf = _asammdf()
    p = Path(path)
    if not p.is_file():
        raise DataError(p, None, "no such file")
    mdf = _open_mdf(asammdf, p)
    with _quiet_reader(), mdf:
        return sorted(mdf.channels_db)


def read_mdf(path, channel_map) -> MdfRecording:
    """Read the mapped channels of an ASAM MDF (4.x, also 3.x) file.

    Parameters
    ----------
    path : str or Path
        The ``.mf4`` file.
    channel_map : ChannelMap, dict, str or Path
        See :func:`load_channel_map`.

    Returns
    -------
    MdfRecording
        Every mapped channel with its own time stamps [s], in the file's units.

    Raises
    ------
    VsensorError
        asammdf is not installed, or the map is invalid.
    DataError
        The file is missing or not MDF, a mapped channel is not in it (naming the file,
        the role and the channel; the file's channels are listed), a name is ambiguous.
    """
    asammdf = _asammdf()
    cmap = channel_map if isinstance(channel_map, ChannelMap) else load_channel_map(channel_map)
    p = Path(path)
    if not p.is_file():
        raise DataError(p, None, "no such file")
    mdf = _open_mdf(asammdf, p)
    out = {}
    with _quiet_reader(), mdf:
        db = mdf.channels_db
        for role, ref in cmap.refs().items():
            where = f"{role} -> '{ref.name}'"
            if ref.name not in db:
                names = sorted(n for n in db if not n.lower().startswith("time"))
                shown = ", ".join(names[:30]) + (" ..." if len(names) > 30 else "")
                raise DataError(p, ref.name, f"not in the file (mapped as {role} in "
                                             f"{cmap.source}; channels: {shown})")
            if ref.group is None and len(db[ref.name]) > 1:
                groups = sorted({g for g, _ in db[ref.name]})
                raise DataError(p, ref.name, f"{where}: the name is in channel groups {groups}; "
                                             "give {name = ..., group = N} in the channel map")
            try:
                sig = mdf.get(ref.name, group=ref.group)
            except Exception as e:
                raise DataError(p, ref.name, f"{where}: cannot be read ({type(e).__name__}: {e})") from None
            try:
                samples = np.asarray(sig.samples, dtype=float)
            except (TypeError, ValueError):
                raise DataError(p, ref.name, f"{where}: not a numeric channel") from None
            t = np.asarray(sig.timestamps, dtype=float)
            if samples.ndim != 1 or samples.size == 0:
                raise DataError(p, ref.name, f"{where}: needs a 1-D channel with samples, got "
                                             f"shape {samples.shape}")
            out[role] = MdfChannel(ref.name, t, samples, str(sig.unit or ""))
    return MdfRecording(str(p), out, cmap)
