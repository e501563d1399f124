"""Pickup-voltage sensor model of the test cell: the raw signal a data logger samples from
the crank-angle sensor of an N−M tooth wheel (beyond the thesis, which used time stamps).

Two sensor kinds:

* **inductive** (variable reluctance): the coil voltage is u = k · ω · dΦ/dθ, so its
  amplitude grows with speed. The flux Φ(θ) is a sum of Gaussian bumps, one per present
  tooth (width ``tooth_width`` pitches, assumed), so the voltage is a bipolar pulse per
  tooth, positive while the tooth approaches, crossing zero downwards when the tooth's
  centre passes the sensor (that falling zero crossing is the tooth's *edge*) and negative
  while it leaves. Next to the gap the neighbours' flux is missing and the swing is larger
  and lopsided — the familiar "odd transition" at the gap emerges from the model rather
  than being drawn in. The lopsided flux also moves the zero crossings of the two teeth
  beside the gap by a few hundredths of a degree (see :func:`zero_crossing_shift_deg`).
* **conditioned**: a pulse train from a signal conditioner: one pulse per tooth of fixed
  height ``pulse_v`` whose rising flank is centred on the tooth angle (rise time
  ``rise_time``, a raised-cosine flank; the half-height crossing is exactly at the tooth),
  lasting ``duty`` of a pitch; the first tooth after the gap is a weak pulse of
  ``weak_factor`` times the height (default 0.10: 11 % on a no-load recording of a 60−2
  wheel, about 1/4 on a real full-load recording), below the former fixed 15 %
  detection threshold, so the raw round trip exercises the threshold found from the
  signal (:func:`vsensor.signals.pickup.detect_edges`).

Both add white Gaussian noise (``noise_v``, V rms) and a DC offset; the sampled record is
what a 100 kHz logger stores. The tooth angles are those of
:func:`vsensor.testcell.sensors.inductive_edge_angles_deg` (slot 0 = first tooth after the
gap at ``gap_end_deg``), so the raw path can be checked end to end against the known edge
times (:func:`tooth_times`).

Units: s, rad, rad/s, V; degrees only in ``..._deg`` names.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsensor.io.atomic import atomic_write_text
from vsensor.testcell.sensors import hermite_eval

__all__ = ["PickupModel", "tooth_angles_deg", "tooth_times", "pickup_voltage",
           "zero_crossing_shift_deg", "write_raw_recording"]


@dataclass(frozen=True)
class PickupModel:
    """Parameters of a crank pickup and its wheel (all values assumed unless measured).

    Attributes
    ----------
    kind : str
        ``"inductive"`` (raw coil voltage, ∝ speed) or ``"conditioned"`` (pulse train).
    teeth : int
        Tooth positions per revolution including the missing ones (60 for 60−2).
    missing : int
        Missing teeth forming the gap (2 for 60−2).
    gap_end_deg : float
        Crank angle [deg] of the first tooth after the gap (mod 360).
    volts_per_rad_s : float
        Inductive peak voltage per unit speed [V/(rad/s)] of a tooth away from the gap
        (0.02 V/(rad/s): about 2 V peak at 1000 RPM).
    tooth_width : float
        Width (standard deviation) of a tooth's flux bump in pitches [-].
    pulse_v : float
        Conditioned pulse height [V].
    weak_factor : float
        Height of the first conditioned pulse after the gap relative to the others [-]
        (0.10: the weak tooth of a no-load recording, 11 % there).
    duty : float
        Conditioned pulse length as a fraction of the pitch [-].
    rise_time : float
        Conditioned flank duration [s] (10 %–90 % about 0.6 of it).
    noise_v : float
        White noise [V rms] added to every sample.
    offset_v : float
        DC offset [V] (the conditioned train's low level).
    """

    kind: str = "inductive"
    teeth: int = 60
    missing: int = 2
    gap_end_deg: float = 0.0
    volts_per_rad_s: float = 0.02
    tooth_width: float = 0.25
    pulse_v: float = 5.0
    weak_factor: float = 0.10
    duty: float = 0.5
    rise_time: float = 20e-6
    noise_v: float = 0.02
    offset_v: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("inductive", "conditioned"):
            raise ValueError(f"kind must be 'inductive' or 'conditioned', got {self.kind!r}")
        if not 0 <= self.missing < self.teeth:
            raise ValueError("need 0 <= missing < teeth")


def tooth_angles_deg(model: PickupModel, start_deg: float, stop_deg: float) -> np.ndarray:
    """Nominal angles [deg] of the present teeth in [start_deg, stop_deg), increasing."""
    pitch = 360.0 / model.teeth
    k = np.arange(np.floor((start_deg - model.gap_end_deg) / pitch) - 1,
                  np.ceil((stop_deg - model.gap_end_deg) / pitch) + 1)
    slot = np.mod(k, model.teeth)
    k = k[slot < model.teeth - model.missing]
    ang = model.gap_end_deg + k * pitch
    return ang[(ang >= start_deg) & (ang < stop_deg)]


def _slot(model: PickupModel, ang_deg) -> np.ndarray:
    pitch = 360.0 / model.teeth
    return np.mod(np.round((np.asarray(ang_deg) - model.gap_end_deg) / pitch), model.teeth).astype(int)


def tooth_times(model: PickupModel, t, theta) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] at which each tooth's angle passes the sensor (the known edges).

    Parameters
    ----------
    model : PickupModel
    t : array_like, shape (T,)
        Increasing times [s] of the angle record.
    theta : array_like, shape (T,)
        Crank angle [rad], strictly increasing (the engine turns forwards).

    Returns
    -------
    times : ndarray
        Edge times [s] (linear interpolation of t(θ); pass a finely sampled θ).
    angles_deg : ndarray
        The teeth's angles [deg].
    """
    t = np.asarray(t, float)
    th = np.degrees(np.asarray(theta, float))
    ang = tooth_angles_deg(model, th[0], th[-1])
    return np.interp(ang, th, t), ang


def zero_crossing_shift_deg(model: PickupModel) -> np.ndarray:
    """Shift [deg] of each slot's inductive zero crossing from its tooth angle, from the
    model's flux (non-zero only beside the gap). Index = slot (0 = first tooth after the
    gap). Decoded inductive edges of those teeth differ from :func:`tooth_times` by it."""
    pitch = 360.0 / model.teeth
    out = np.zeros(model.teeth)
    x = np.linspace(-0.3, 0.3, 6001) * pitch
    for s in range(model.teeth - model.missing):
        a0 = model.gap_end_deg + s * pitch
        u = _dphi(model, a0 + x, a0 - 2 * 360.0, a0 + 2 * 360.0)
        i = np.flatnonzero((u[:-1] > 0) & (u[1:] <= 0))
        if i.size:
            j = i[np.argmin(np.abs(x[i]))]
            out[s] = x[j] + (x[j + 1] - x[j]) * u[j] / (u[j] - u[j + 1])
    return out


def _dphi(model: PickupModel, ang_deg, lo_deg, hi_deg) -> np.ndarray:
    """dΦ/dθ (normalised: peak 1 for an isolated tooth) at ``ang_deg``: positive while a
    tooth approaches, falling through zero at its centre."""
    pitch = 360.0 / model.teeth
    teeth = tooth_angles_deg(model, lo_deg - 4 * pitch, hi_deg + 4 * pitch)
    a = np.asarray(ang_deg, float)
    out = np.zeros_like(a)
    w = model.tooth_width
    norm = np.exp(0.5)  # peak of x·exp(−x²/2) at x = 1 is exp(−1/2)
    for k in range(-4, 5):  # the nine nearest teeth of every sample
        idx = np.clip(np.searchsorted(teeth, a) + k, 0, teeth.size - 1)
        x = (a - teeth[idx]) / (w * pitch)
        out += -x * np.exp(-0.5 * x * x) * norm
    return out


def pickup_voltage(model: PickupModel, t_sim, theta_sim, fs: float, t_start: float | None = None,
                   t_stop: float | None = None, seed: int | np.random.Generator = 0):
    """Sampled pickup voltage of a simulated motion.

    Parameters
    ----------
    model : PickupModel
    t_sim : array_like, shape (T,)
        Times [s] of the simulated motion, increasing.
    theta_sim : array_like, shape (T,)
        Crank angle [rad] at ``t_sim``, strictly increasing; sampled finely enough for
        linear interpolation (e.g. every 10 µs), or pass a dense record.
    fs : float
        Logger sample rate [Hz] (100 kHz on the issue-10 recording).
    t_start, t_stop : float, optional
        Sampled interval [s]; default the whole record.
    seed : int or numpy.random.Generator
        Noise seed.

    Returns
    -------
    t : ndarray
        Sample times [s], spacing 1/fs.
    v : ndarray
        Voltage [V].
    """
    t_sim = np.asarray(t_sim, float)
    th_sim = np.asarray(theta_sim, float)
    if np.any(np.diff(th_sim) <= 0):
        raise ValueError("theta_sim must be strictly increasing")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    t0 = t_sim[0] if t_start is None else t_start
    t1 = t_sim[-1] if t_stop is None else t_stop
    t = t0 + np.arange(int(np.floor((t1 - t0) * fs + 1e-9))) / fs
    ang = np.degrees(np.interp(t, t_sim, th_sim))
    omega = np.interp(t, t_sim, np.gradient(th_sim, t_sim))
    if model.kind == "inductive":
        v = model.volts_per_rad_s * omega * _dphi(model, ang, ang[0], ang[-1])
    else:
        v = _pulse_train(model, t, ang, t_sim, th_sim)
    return t, v + model.offset_v + model.noise_v * rng.standard_normal(t.size)


def _pulse_train(model: PickupModel, t, ang, t_sim, th_sim) -> np.ndarray:
    pitch = 360.0 / model.teeth
    teeth = tooth_angles_deg(model, ang[0] - 2 * pitch, ang[-1] + 2 * pitch)
    th_deg = np.degrees(th_sim)
    t_on = np.interp(teeth, th_deg, t_sim)
    t_off = np.interp(teeth + model.duty * pitch, th_deg, t_sim)
    height = np.where(_slot(model, teeth) == 0, model.weak_factor, 1.0) * model.pulse_v
    # the pulse containing (or last started before) each sample
    j = np.clip(np.searchsorted(t_on, t, side="right") - 1, 0, teeth.size - 1)
    h = 0.5 * model.rise_time

    def flank(x):  # raised cosine from 0 (x <= -h) to 1 (x >= h)
        return 0.5 * (1.0 + np.sin(0.5 * np.pi * np.clip(x / h, -1.0, 1.0)))

    up = flank(t - t_on[j]) - flank(t - t_off[j])
    # the rising flank of the next pulse starts h before its centre
    jn = np.minimum(j + 1, teeth.size - 1)
    nxt = flank(t - t_on[jn]) * (jn != j)
    return height[j] * up + height[jn] * nxt


def write_raw_recording(bench, truth, path, fs: float = 100e3, gain: float = 1e6,
                        offset_v: float = -0.04, seed: int = 0, model: PickupModel | None = None,
                        manifold: bool = False, overwrite=False) -> dict:
    """Write a simulated working point as a data logger's raw text file: the
    conditioned crank pickup sampled at ``fs`` [Hz] from the flywheel's true motion (the
    truth's decimated node angle; the wheel's teeth, gap and weak tooth after the gap as
    in :class:`PickupModel`, teeth and gap from the bench's inductive wheel), and one
    pressure voltage column ``p<cyl>`` per measured cylinder: the bench's transducer signal
    (with its offset and noise) at the sample times, as ``(p − offset) / gain`` with
    ``gain`` [Pa/V] and an amplifier offset ``offset_v`` [V] × ``gain``.

    ``manifold`` True: also the bench's manifold pressures as a logger's MAP sensors
    record them, columns ``intake`` and ``exhaust`` [kPa] (where the bench has them; for
    ``vsensor import --intake intake --exhaust exhaust``).

    Columns ``time`` [s], ``pickup`` [V], ``p1`` … [V] (then ``intake``, ``exhaust`` [kPa]),
    tab-separated with a two-line header (names, units). Returns ``{"path", "columns", "gap_end_deg", "wheel", "gain"}``
    (what ``vsensor import`` needs: ``--wheel N-M --gap-end-deg G --gain GAIN``).
    Writes atomically; never over an existing file (:class:`FileExistsError`) unless
    ``overwrite`` (True, or an :class:`~vsensor.io.atomic.OutputPlan`, which places it by the
    command line's write rule: an unchanged old file replaced in one step).
    """
    p = Path(path)
    if p.exists() and not overwrite:
        raise FileExistsError(f"{p} already exists; refusing to overwrite")
    ind = bench.meta["sensors"]["inductive"]
    teeth, missing, gap = int(ind["teeth"]), int(ind["missing"]), float(ind["gap_end_deg"])
    m = model or PickupModel(kind="conditioned", teeth=teeth, missing=missing, gap_end_deg=gap)
    i_fly = list(truth.meta["node_names"]).index("flywheel")
    t_sim = np.asarray(truth.time, float)
    th_sim = np.asarray(truth.node_angle[i_fly], float)
    t_end = float(bench.pressure_angle_deg[-1]) / 360.0 * 2 * np.pi  # last grid angle [rad]
    keep = th_sim <= t_end + np.radians(2.0)
    t_k, th_k = t_sim[keep], th_sim[keep]
    t_dense = np.arange(t_k[0], t_k[-1], 1e-5)  # 10 us, cubic Hermite with the true speed
    th_dense = hermite_eval(t_k, th_k, np.asarray(truth.node_speed[i_fly], float)[keep], t_dense)
    ts, volts = pickup_voltage(m, t_dense, th_dense, fs, t_start=max(0.0, float(t_k[0])), seed=seed)
    ang = np.degrees(np.interp(ts, t_sim, th_sim))
    cols, data = ["time", "pickup"], [ts, volts]
    for c in sorted(bench.pressure):
        pr = np.interp(ang, bench.pressure_angle_deg, np.asarray(bench.pressure[c], float))
        cols.append(f"p{c}")
        data.append(pr / gain + offset_v)
    units = ["s"] + ["V"] * (len(cols) - 1)
    for name in ("intake", "exhaust") if manifold else ():
        values = np.asarray(getattr(bench, f"{name}_pressure"), float)
        if values.size == bench.pressure_angle_deg.size:
            cols.append(name)
            units.append("kPa")
            data.append(np.interp(ang, bench.pressure_angle_deg, values) / 1e3)
    lines = ["# vsensor test cell: raw logger file of " + str(bench.meta.get("source", "")),
             "\t".join(cols), "\t".join(units)]
    body = "\n".join("\t".join(f"{x:.7f}" for x in row) for row in np.column_stack(data))
    atomic_write_text(p, "\n".join(lines) + "\n" + body + "\n", overwrite=overwrite)
    return {"path": str(p), "columns": cols, "gap_end_deg": gap, "wheel": f"{teeth}-{missing}", "gain": gain}
