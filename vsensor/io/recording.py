"""A recording as a reader returns it: typed channels with their units, before decoding.

A :class:`Recording` is what one file holds, whatever its format (a raw logger's text
columns, a CSV of tooth edge times, an MDF4 file, a native bench file): a tuple of
:class:`Channel` — the crank pickup voltage or its edge times, cylinder pressures by
cylinder, the cam, manifold pressures, brake torque … — plus the crank wheel, the engine
(if known), the file and the reader's format name. :mod:`vsensor.io.readers` makes one
from a path; :func:`vsensor.io.raw.decode_recording` decodes it (edges, gap, TDC, firing
revolution, pegging) and :func:`vsensor.io.raw.build_bench` turns the result into bench
data.

Units: time stamps in s, voltages in V, pressures in Pa (or V before scaling), torque in
N m; each channel states its own ``unit`` as the file gave it ("" when unknown).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vsensor.errors import VsensorError
from vsensor.io.bench import BenchData
from vsensor.io.engine import EngineFile
from vsensor.signals.wheel import Wheel

__all__ = ["CHANNEL_KINDS", "Channel", "Recording"]

#: What a channel may be. ``..._voltage`` and the manifold pressures and torque are
#: time-sampled (``Channel.time`` holds their sample times); ``edge_times`` and
#: ``cam_pulse_times`` hold event times [s] as their values (``time`` is None). An angle
#: encoder's ``encoder_angle`` holds the crank angle [deg] of every step with its time
#: stamp [s] in ``time`` (and ``index_pulse`` its index channel at the same stamps);
#: channels sampled at those same stamps are angle-sampled.
CHANNEL_KINDS = ("pickup_voltage", "edge_times", "cam_voltage", "cam_pulse_times", "pressure",
                 "intake_pressure", "exhaust_pressure", "brake_torque", "encoder_angle", "index_pulse")


@dataclass(frozen=True)
class Channel:
    """One channel of a recording.

    Attributes
    ----------
    name : str
        The channel's name in the file (a column or an MDF channel), for messages.
    values : ndarray, shape (S,)
        Its values (float64) in ``unit``; event times [s] for ``edge_times`` and
        ``cam_pulse_times``.
    unit : str
        Unit as the file gave it (``"s"``, ``"V"``, ``"Pa"``, …; ``""`` if not given).
    kind : str
        One of :data:`CHANNEL_KINDS`.
    time : ndarray, shape (S,), optional
        Sample times [s] of a time-sampled channel (None for event channels).
    cylinder : int, optional
        Cylinder number (1-based) of a ``pressure`` channel.
    """

    name: str
    values: np.ndarray
    unit: str = ""
    kind: str = "pickup_voltage"
    time: np.ndarray | None = None
    cylinder: int | None = None

    def __post_init__(self):
        if self.kind not in CHANNEL_KINDS:
            raise VsensorError(f"channel {self.name!r}: kind must be one of {', '.join(CHANNEL_KINDS)}, "
                               f"got {self.kind!r}")
        if self.kind == "pressure" and self.cylinder is None:
            raise VsensorError(f"channel {self.name!r}: a pressure channel needs its cylinder")


@dataclass(frozen=True)
class Recording:
    """The channels of one recording file, typed, before decoding.

    Attributes
    ----------
    source : str
        The file read.
    format : str
        Name of the reader that read it (``"raw"``, ``"edges"``, ``"mdf"``, ``"bench"``).
    channels : tuple of Channel
        The channels found (at most one of each kind, one pressure per cylinder).
    pickup_kind : {"pulse", "bipolar"}
        How the pickup voltage looks (see :func:`vsensor.signals.pickup.detect_edges`).
    wheel : Wheel, optional
        The crank wheel (N−M); its ``gap_end_deg`` [deg] is the gap position if known.
    engine : EngineFile, optional
        The engine the recording is of (a bench file's own, or the one given).
    bench : BenchData, optional
        A native bench file's content as loaded (format ``"bench"``; nothing to decode).
    """

    source: str
    format: str
    channels: tuple = ()
    pickup_kind: str = "pulse"
    wheel: Wheel | None = None
    engine: EngineFile | None = None
    bench: BenchData | None = None

    def __post_init__(self):
        object.__setattr__(self, "channels", tuple(self.channels))
        seen = set()
        for ch in self.channels:
            key = (ch.kind, ch.cylinder)
            if key in seen:
                what = f"pressure of cylinder {ch.cylinder}" if ch.kind == "pressure" else ch.kind
                raise VsensorError(f"{self.source}: two channels are the {what}")
            seen.add(key)
        if self.pickup_kind not in ("pulse", "bipolar"):
            raise VsensorError(f"{self.source}: pickup_kind must be 'pulse' or 'bipolar', "
                               f"got {self.pickup_kind!r}")

    def get(self, kind: str, cylinder: int | None = None) -> Channel | None:
        """The channel of ``kind`` (and ``cylinder`` for a pressure), or None.

        Parameters
        ----------
        kind : str
            One of :data:`CHANNEL_KINDS`.
        cylinder : int, optional
            Cylinder number (pressure channels).

        Returns
        -------
        Channel or None
            The first channel of that kind (of that cylinder), None if there is none.
        """
        for ch in self.channels:
            if ch.kind == kind and (cylinder is None or ch.cylinder == cylinder):
                return ch
        return None

    @property
    def pickup(self) -> Channel | None:
        """The sampled crank pickup voltage [V], or None."""
        return self.get("pickup_voltage")

    @property
    def edges(self) -> Channel | None:
        """The crank tooth edge times [s], or None."""
        return self.get("edge_times")

    @property
    def encoder(self) -> Channel | None:
        """An angle encoder's angle channel [deg] (its time stamps [s] in ``time``), or None."""
        return self.get("encoder_angle")

    @property
    def crank(self) -> Channel | None:
        """The crank channel [V or s], the pickup voltage if there is one, else the edge times.

        None if the recording has neither (an angle encoder's is :attr:`encoder`).
        """
        return self.pickup or self.edges

    @property
    def cam(self) -> Channel | None:
        """The sampled cam sensor voltage [V], or None."""
        return self.get("cam_voltage")

    @property
    def cam_pulses(self) -> Channel | None:
        """Cam pulse times [s], or None."""
        return self.get("cam_pulse_times")

    @property
    def pressure(self) -> dict:
        """Cylinder → its pressure :class:`Channel` [Pa, or V before scaling], in cylinder order."""
        return {ch.cylinder: ch for ch in sorted((c for c in self.channels if c.kind == "pressure"),
                                                 key=lambda c: c.cylinder)}

    def replace(self, **changes) -> "Recording":
        """A copy with fields replaced (e.g. ``engine=`` or ``wheel=``).

        Parameters
        ----------
        **changes
            Field name → new value.

        Returns
        -------
        Recording
            The new recording (validated again); ``self`` is unchanged.
        """
        return dataclasses.replace(self, **changes)
