"""The CAD signal chain (thesis §4.3): tooth times → speed → resampling → zero-phase
low-pass → derivative → crank torque T_CAD = J(θ) θ̈ (Eq. 4.14–4.15).

The chain works for any wheel described by a :class:`vsensor.signals.wheel.Wheel`:

* the 0.5° optical marker disk of the test bench (:data:`vsensor.signals.wheel.OPTICAL`, 720 edges per
  revolution, the disk's index mark tells the bench the angle of the first edge);
* the production 6° inductive wheel with two missing teeth (:data:`vsensor.signals.wheel.INDUCTIVE`,
  58 edges per revolution). Its gap (an interval about three times its neighbours) is
  found from the data, the edge after the gap is synchronised to the wheel's
  ``gap_end_deg``, and the camshaft phase pulse decides which of the two crank revolutions
  holds cylinder 1's firing TDC. The gap interval is *bridged*: it spans three pitches
  (18°), so Eq. (4.14) generalised to the actual pitch gives the average speed over 18°
  at the interval's midpoint, not a spike.

Steps (each a public function):

1. :func:`vsensor.signals.wheel.speed_from_edges` — Eq. (4.14), θ̇_i = Δθ_i / T_i at the midpoint of interval i
   (Δθ_i = 2π/720 for the optical disk, the thesis's form).
2. :func:`resample_uniform` — onto equidistant time, t_s = t_360/720 (§4.3.1; the thesis
   used Matlab's ``interp1``; here a cubic spline, or PCHIP on request).
3. :func:`lowpass_orders` — fifth-order Butterworth, applied forwards and backwards
   (zero phase, Matlab's ``filtfilt``), cut-off in engine orders (default the 15th) turned
   into Hz for the working point's speed. The filter is designed as second-order sections
   (``scipy.signal.butter(..., output="sos")`` and ``sosfiltfilt``): numerically better than
   transfer-function coefficients (b, a), whose fifth-order polynomial at a low normalised
   cut-off loses precision. Forward-backward filtering squares the magnitude response:
   the combined gain at the cut-off is 1/2 (−6 dB), not 1/√2.
4. :func:`central_difference` — θ̈ by the central difference rule (no phase shift).
5. :func:`crank_torque` — T_CAD = J(θ) θ̈, Eq. (4.15), J(θ) (Eq. 2.18) evaluated at the
   crank angle of every resampled time sample (the phasing the thesis calls crucial).

The whole chain on one wheel's edge times is :func:`chain_from_edges`; on a bench
recording, :func:`crank_torque` (the wheel chosen by :func:`default_wheel`, the inductive
wheel's 720° phase by :func:`inductive_phase`). The result is a :class:`CadTorque`.

Edge effects: ``sosfiltfilt`` pads the record by odd reflection, and the cubic spline is
least accurate at the ends, so the first and the last engine cycle of a record are not
trustworthy. :func:`vsensor.conventions.per_cycle` and :func:`vsensor.conventions.cycle_average` therefore return values on a fixed
crank-angle grid (0–720°) for every *complete* cycle with the first and last complete cycle
dropped (``skip_start=1, skip_end=1`` by default).

Units: s, rad, rad/s, rad/s², N m inside; degrees only in names ending ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator
from scipy.signal import butter, sosfiltfilt

from vsensor.conventions import CYCLE_RAD, TWO_PI, per_cycle
from vsensor.errors import DataError, VsensorError
from vsensor.models.torques import inertia
from vsensor.signals.wheel import (
    OPTICAL,
    Wheel,
    edge_angles_from_times,
    firing_revolution_from_speed,
    repair_edges,
    speed_from_edges_repaired,
    wheel_from_meta,
)
from vsensor.spec import EngineSpec

__all__ = [
    "resample_uniform",
    "butterworth_orders",
    "lowpass_orders",
    "central_difference",
    "CadTorque",
    "chain_from_edges",
    "crank_torque",
    "default_wheel",
    "inductive_phase",
    "cycle_speed_harmonics",
]


# ----------------------------------------------------------------------------- §4.3.1
def resample_uniform(t, x, ts: float, method: str = "cubic", t_start: float | None = None,
                     t_stop: float | None = None):
    """Resample samples (t, x) onto equidistant times (§4.3.1).

    The thesis uses t_s = t_360/720 (one sample per 0.5° at the mean speed) and Matlab's
    ``interp1``; here a spline.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times [s], strictly increasing.
    x : array_like, shape (K,)
        Samples (any unit; e.g. speed [rad/s]).
    ts : float
        Step [s] of the equidistant grid.
    method : {"cubic", "pchip"}
        ``"cubic"``: not-a-knot cubic spline (default); ``"pchip"``: monotone piecewise
        cubic, no overshoot.
    t_start, t_stop : float, optional
        Span [s] of the grid; default the span of ``t``.

    Returns
    -------
    t_uniform : ndarray, shape (S,)
        Equidistant times [s] from ``t_start`` on, step ``ts``, up to ``t_stop``.
    x_uniform : ndarray, shape (S,)
        The interpolated samples (unit of ``x``).

    Raises
    ------
    vsensor.errors.VsensorError
        A step that is not a positive number, or an unknown method.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if ts <= 0 or not math.isfinite(ts):
        raise VsensorError(f"ts must be a positive number of seconds, got {ts!r}")
    t0 = t[0] if t_start is None else t_start
    t1 = t[-1] if t_stop is None else t_stop
    tu = t0 + ts * np.arange(int(math.floor((t1 - t0) / ts + 1e-9)) + 1)
    if method == "cubic":
        f = CubicSpline(t, x)
    elif method == "pchip":
        f = PchipInterpolator(t, x)
    else:
        raise VsensorError(f"unknown resampling method {method!r} (use 'cubic' or 'pchip')")
    return tu, f(tu)


def butterworth_orders(fs: float, rpm: float, cutoff_order: float = 15.0, order: int = 5):
    """Butterworth low-pass as second-order sections with its cut-off in engine orders
    (§4.3.1): f_c = ``cutoff_order`` · rpm/60 [Hz].

    Parameters
    ----------
    fs : float
        Sampling frequency [Hz].
    rpm : float
        Engine speed [rpm] of the working point.
    cutoff_order : float
        Cut-off [engine orders] (the thesis's 15th by default).
    order : int
        Filter order [-] (the thesis's fifth).

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
        Second-order sections (``scipy.signal.butter(..., output="sos")``).
    f_c : float
        Cut-off frequency [Hz].

    Raises
    ------
    vsensor.errors.VsensorError
        A non-positive cut-off, speed or sampling frequency, or a cut-off at or above the
        Nyquist frequency.
    """
    if not (math.isfinite(cutoff_order) and cutoff_order > 0):
        raise VsensorError(f"the cut-off must be a positive number of engine orders, got {cutoff_order!r}")
    if not (math.isfinite(rpm) and rpm > 0 and math.isfinite(fs) and fs > 0):
        raise VsensorError(f"cannot design the low-pass for {rpm!r} RPM sampled at {fs!r} Hz")
    fc = cutoff_order * rpm / 60.0
    if not 0.0 < fc < fs / 2.0:
        raise VsensorError(f"cut-off {fc:.1f} Hz ({cutoff_order} orders at {rpm} RPM) must lie "
                         f"below the Nyquist frequency {fs / 2:.1f} Hz")
    return butter(order, fc, btype="low", fs=fs, output="sos"), fc


def lowpass_orders(x, fs: float, rpm: float, cutoff_order: float = 15.0, order: int = 5):
    """Zero-phase low-pass with the cut-off in engine orders (§4.3.1): a Butterworth filter
    (:func:`butterworth_orders`) applied forwards and backwards (``sosfiltfilt``, Matlab's
    ``filtfilt``). f_c = ``cutoff_order`` · rpm/60 [Hz]; the combined gain at f_c is −6 dB.

    Parameters
    ----------
    x : array_like, shape (..., S)
        Equidistant samples (any unit), filtered along the last axis.
    fs : float
        Sampling frequency [Hz].
    rpm : float
        Engine speed [rpm].
    cutoff_order : float
        Cut-off [engine orders].
    order : int
        Filter order [-] (5 in the thesis).

    Returns
    -------
    ndarray, same shape as ``x``
        The filtered samples (unit of ``x``).
    """
    sos, _ = butterworth_orders(fs, rpm, cutoff_order, order)
    return sosfiltfilt(sos, np.asarray(x, dtype=float))


def central_difference(x, dt: float) -> np.ndarray:
    """Derivative by the central difference rule (x_{k+1} − x_{k−1})/(2 dt) (§4.3.1, no phase
    shift), with one-sided differences at the two ends.

    Parameters
    ----------
    x : array_like, shape (S,)
        Equidistant samples (e.g. speed [rad/s]).
    dt : float
        Sample step [s].

    Returns
    -------
    ndarray, shape (S,)
        dx/dt [unit of ``x`` per s] (e.g. θ̈ [rad/s²]).
    """
    return np.gradient(np.asarray(x, dtype=float), dt)


# ----------------------------------------------------------------------------- Eq. (4.15)
@dataclass
class CadTorque:
    """The CAD chain's result on an equidistant time grid (:func:`chain_from_edges`).

    The per-cycle views (:attr:`grid_deg`, :attr:`omega_cycles`, :attr:`alpha_cycles`,
    :attr:`torque_cycles`) put the record on the 0–720° grid, first and last cycle dropped.

    Attributes
    ----------
    t : ndarray, shape (S,)
        Equidistant time [s], step ``ts``.
    theta : ndarray, shape (S,)
        Unwrapped crank angle [rad] at ``t``.
    omega_raw : ndarray, shape (S,)
        The Eq. (4.14) speed resampled onto ``t`` [rad/s], before the low-pass.
    omega : ndarray, shape (S,)
        Low-pass filtered speed θ̇ [rad/s].
    alpha : ndarray, shape (S,)
        Acceleration θ̈ [rad/s²] (central difference of ``omega``).
    torque : ndarray, shape (S,)
        T_CAD = J(θ) θ̈ [N m], Eq. (4.15).
    rpm : float
        Mean speed of the record [rpm].
    ts : float
        Resampling step t_360/720 [s].
    cutoff_order : float
        Low-pass cut-off [engine orders].
    cutoff_hz : float
        Low-pass cut-off [Hz] at ``rpm``.
    wheel : str
        Name of the wheel the edges came from.
    t_mid : ndarray, shape (K-1,)
        Midpoint time [s] of every tooth interval (the raw Eq. (4.14) samples).
    theta_mid : ndarray, shape (K-1,)
        Midpoint angle [rad] of every tooth interval.
    omega_mid : ndarray, shape (K-1,)
        Eq. (4.14) speed [rad/s] of every tooth interval.
    phase_from : str
        How the inductive wheel's 720° phase was fixed (:func:`inductive_phase`); empty for
        the optical disk, whose index mark gives it.
    quality : list of dict
        Sensor faults the chain repaired: ``{"flag", "detail", "count"}`` per kind
        (:func:`vsensor.signals.wheel.repair_edges`); empty for a clean record.
    """

    t: np.ndarray
    theta: np.ndarray
    omega_raw: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    torque: np.ndarray
    rpm: float
    ts: float
    cutoff_order: float
    cutoff_hz: float
    wheel: str
    t_mid: np.ndarray = field(repr=False, default=None)
    theta_mid: np.ndarray = field(repr=False, default=None)
    omega_mid: np.ndarray = field(repr=False, default=None)
    phase_from: str = ""
    quality: list = field(repr=False, default_factory=list)

    @property
    def fs(self) -> float:
        """Sampling frequency of the resampled grid [Hz]."""
        return 1.0 / self.ts

    @property
    def theta_deg(self) -> np.ndarray:
        """Unwrapped crank angle [deg]."""
        return np.degrees(self.theta)

    # per-cycle views on the default 0.5° grid (first and last cycle dropped)
    def _cycles(self):
        cache = self.__dict__.setdefault("_cycle_cache", {})
        if not cache:
            grid, cyc, out = per_cycle(self.theta, np.vstack([self.omega, self.alpha, self.torque]))
            cache.update(grid=grid, cycles=cyc, omega=out[0], alpha=out[1], torque=out[2])
        return cache

    @property
    def grid_deg(self) -> np.ndarray:
        """The fixed crank-angle grid 0 … 719.5° [deg] of the per-cycle views."""
        return self._cycles()["grid"]

    @property
    def cycles(self) -> np.ndarray:
        """Indices k [-] of the complete cycles kept, cycle k at 720k…720(k+1)° (first and
        last of the record dropped)."""
        return self._cycles()["cycles"]

    @property
    def omega_cycles(self) -> np.ndarray:
        """Filtered speed [rad/s] per kept cycle on :attr:`grid_deg`, (n_cycles, 1440)."""
        return self._cycles()["omega"]

    @property
    def alpha_cycles(self) -> np.ndarray:
        """θ̈ [rad/s²] per kept cycle on :attr:`grid_deg`, (n_cycles, 1440)."""
        return self._cycles()["alpha"]

    @property
    def torque_cycles(self) -> np.ndarray:
        """T_CAD [N m] per kept cycle on :attr:`grid_deg`, (n_cycles, 1440)."""
        return self._cycles()["torque"]

    def per_cycle(self, values=None, step_deg: float = 0.5, skip_start: int = 1,
                  skip_end: int = 1):
        """Values per complete cycle on a crank-angle grid
        (:func:`vsensor.conventions.per_cycle`).

        Parameters
        ----------
        values : array_like, shape (S,) or (M, S), optional
            Values on :attr:`t` (any unit); default :attr:`torque` [N m].
        step_deg : float
            Grid step [deg].
        skip_start, skip_end : int
            Cycles [-] dropped at the start and the end of the record (edge effects).

        Returns
        -------
        grid_deg : ndarray, shape (G,)
            Crank-angle grid 0 … 720 − ``step_deg`` [deg].
        cycles : ndarray of int, shape (n_cycles,)
            Indices of the kept cycles.
        values : ndarray, shape (n_cycles, G) or (M, n_cycles, G)
            The values on the grid (unit of ``values``).
        """
        return per_cycle(self.theta, self.torque if values is None else values, step_deg,
                         skip_start, skip_end)


def chain_from_edges(edge_times, wheel: Wheel, spec: EngineSpec, first_edge_deg=None,
                     cam_pulse_times=None, cam_pulse_deg=None, cutoff_order: float = 15.0,
                     filter_order: int = 5, method: str = "cubic", reference_deg: float = 0.0,
                     file: str = "bench") -> CadTorque:
    """The whole chain of §4.3 from the edge times of one wheel to T_CAD (Eq. 4.14–4.15).

    The edges are repaired (:func:`vsensor.signals.wheel.speed_from_edges_repaired`), the
    Eq. (4.14) speed is resampled at t_s = t_360/720, low-passed in engine orders and
    differentiated. θ(t) at the resampled times comes from a cubic spline through the
    edges' (t, θ) (exact at every edge); J(θ) (Eq. 2.18) is evaluated at that angle.

    Parameters
    ----------
    edge_times : array_like, shape (K,)
        Edge times [s] of the wheel.
    wheel : vsensor.signals.wheel.Wheel
        The wheel the edges come from.
    spec : vsensor.spec.EngineSpec
        Engine (its inertia J(θ), Eq. 2.18).
    first_edge_deg : float, optional
        Crank angle [deg] of the first edge (a wheel without a gap).
    cam_pulse_times : array_like, optional
        Camshaft pulse times [s] (the 720° phase of a wheel with a gap).
    cam_pulse_deg : float, optional
        Crank angle [deg, 0–720] of the cam pulse.
    cutoff_order : float
        Low-pass cut-off [engine orders] (thesis 15).
    filter_order : int
        Butterworth order [-] (thesis 5).
    method : {"cubic", "pchip"}
        Resampling interpolant (:func:`resample_uniform`).
    reference_deg : float
        The recording's nominal start angle [deg].
    file : str
        Named in error messages.

    Returns
    -------
    CadTorque
        Speed [rad/s], acceleration [rad/s²] and T_CAD [N m] on the equidistant grid, with
        the repairs made (``quality``).

    Raises
    ------
    vsensor.errors.DataError
        Unusable edge times, or a record too short to leave one complete cycle.

    References
    ----------
    Gustafsson (2015), §4.3, Eq. (4.14)–(4.15), Eq. (2.18).
    """
    t, ang, t_mid, th_mid, om, quality = speed_from_edges_repaired(
        edge_times, wheel, first_edge_deg, cam_pulse_times, cam_pulse_deg, reference_deg, file=file)
    omega_mean = (ang[-1] - ang[0]) / (t[-1] - t[0])
    ts = (TWO_PI / omega_mean) / 720.0  # t_s = t_360 / 720 (§4.3.1)
    rpm = omega_mean * 60.0 / TWO_PI
    tu, om_u = resample_uniform(t_mid, om, ts, method=method)
    theta_u = CubicSpline(t, ang)(tu)
    sos, fc = butterworth_orders(1.0 / ts, rpm, cutoff_order, filter_order)
    om_f = sosfiltfilt(sos, om_u)
    alpha = central_difference(om_f, ts)
    torque = inertia(theta_u, spec) * alpha  # Eq. (4.15)
    try:  # the per-cycle views drop the first and the last cycle: one complete cycle must be left
        per_cycle(theta_u, theta_u)
    except VsensorError:
        raise DataError(file, f"{wheel.name}_edge_times", f"covers only {tu.size / 1440:.2f} engine "
                        "cycles: no complete cycle is left after dropping the first and the last "
                        "(the signal chain needs at least 3)") from None
    return CadTorque(tu, theta_u, om_u, om_f, alpha, torque, rpm, ts, cutoff_order, fc,
                     wheel.name, t_mid, th_mid, om, quality=quality)


def default_wheel(bench) -> str:
    """The wheel a command uses when none is asked for: the optical disk if the bench
    recorded it, else the production inductive wheel.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.

    Returns
    -------
    {"optical", "inductive"}
        The wheel's name.

    Raises
    ------
    vsensor.errors.DataError
        The bench recorded no crank wheel.
    """
    if len(bench.optical_edge_times) >= 2:
        return "optical"
    if len(bench.inductive_edge_times) >= 3:
        return "inductive"
    raise DataError(bench.path or "bench", "inductive_edge_times", "no crank wheel recorded")


def inductive_phase(bench, wheel: Wheel | None = None, spec: EngineSpec | None = None) -> dict:
    """How the inductive wheel's 720° phase is fixed for this bench, as keyword arguments of
    :func:`chain_from_edges` plus ``"phase_from"``:

    * ``"cam"`` — the camshaft pulses at ``meta.sensors.cam.pulse_deg``;
    * ``"first_edge_deg"`` — the crank angle of the first inductive edge, written by
      ``vsensor import`` (which decided it from a cam pulse, a measured pressure, a motored
      peak or the speed, see ``meta.sensors.inductive.phase_from``);
    * ``"speed"`` — the engine itself: the compression dip
      (:func:`vsensor.signals.wheel.firing_revolution_from_speed`).

    ``sensors.cam.pulse_deg`` is only needed when there are cam pulses.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (its inductive edge times, cam pulses and metadata).
    wheel : vsensor.signals.wheel.Wheel, optional
        The inductive wheel (e.g. calibrated); default from ``bench.meta``.
    spec : vsensor.spec.EngineSpec, optional
        Engine (its firing TDCs, for the speed); default ``bench.spec``.

    Returns
    -------
    dict
        ``cam_pulse_times`` [s], ``cam_pulse_deg`` [deg] and ``reference_deg`` [deg]
        (cam), or ``reference_deg`` [deg] alone (the crank angle of the first edge; for a
        gapless encoder wheel also as ``first_edge_deg`` [deg]), and ``phase_from`` (str):
        which of the three fixed the phase.

    Raises
    ------
    vsensor.errors.DataError
        Cam pulses without ``meta.sensors.cam.pulse_deg``, or a speed that cannot tell the
        firing revolution.
    """
    spec = spec or bench.spec
    file = bench.path or "bench"
    w = wheel if isinstance(wheel, Wheel) else wheel_from_meta("inductive", bench.meta)
    ref = float(bench.pressure_angle_deg[0]) if len(bench.pressure_angle_deg) else 0.0
    sens = bench.meta.get("sensors", {})
    first = (sens.get("inductive") or {}).get("first_edge_deg")
    gapless = not w.missing  # an encoder (N-0): edges placed from the first one's angle
    if len(bench.cam_pulse_times) and not (gapless and first is not None):
        try:
            cam_deg = float(sens["cam"]["pulse_deg"])
        except (KeyError, TypeError):
            raise DataError(file, "meta.sensors.cam.pulse_deg", "missing: needed to phase the "
                            "inductive wheel over 720° with the cam pulses") from None
        if not gapless:
            return {"cam_pulse_times": bench.cam_pulse_times, "cam_pulse_deg": cam_deg,
                    "reference_deg": ref, "phase_from": "cam"}
    if first is not None:
        return {"reference_deg": float(first), **({"first_edge_deg": float(first)} if gapless else {}),
                "phase_from": "first_edge_deg (" + str(sens["inductive"].get("phase_from", "given")) + ")"}
    # a gapless encoder's gap_end_deg is its first edge's angle mod 360 (vsensor.io.raw.build_bench)
    known = {"first_edge_deg": float(w.gap_end_deg)} if gapless else {}
    t, steps, _ = repair_edges(bench.inductive_edge_times, w, file=file, channel="inductive_edge_times")
    ang = edge_angles_from_times(t, w, reference_deg=ref, file=file, channel="inductive_edge_times",
                                 steps=steps, **known)
    shift = firing_revolution_from_speed(t, ang, spec.tdc_deg, file=file)
    first = math.degrees(ang[0]) + shift
    return {"reference_deg": first, **({"first_edge_deg": first} if gapless else {}),
            "phase_from": "speed (compression dip)"}


def crank_torque(bench, spec: EngineSpec | None = None, wheel: str | None = None,
                 cutoff_order: float = 15.0, filter_order: int = 5,
                 method: str = "cubic") -> CadTorque:
    """The crankshaft torque T_CAD = J(θ) θ̈ of a bench recording (Eq. 4.14–4.15).

    Runs the whole crank-angle chain on one wheel's edge times: speed per tooth interval,
    resampling to t_360/720, zero-phase 5th-order Butterworth low-pass in engine orders,
    central-difference derivative, and J(θ) at each sample's own crank angle.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (bench file only).
    spec : vsensor.spec.EngineSpec, optional
        Nominal engine; default the bench's own ``bench.spec``.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        Which edge times to use; default the optical disk if recorded, else the inductive
        wheel (:func:`default_wheel`). The inductive wheel's gap position comes from
        ``bench.meta["sensors"]``, its 720° phase from :func:`inductive_phase` (cam
        pulses, the imported first-edge angle, or the engine's speed); a
        :class:`~vsensor.signals.wheel.Wheel` (e.g. with learned tooth-pitch errors from
        :func:`vsensor.calibration.wheel.calibrate_inductive`) is used with the inductive
        edge times.
    cutoff_order : float
        Low-pass cut-off [engine orders] (thesis default 15).
    filter_order : int
        Butterworth order (5, applied forwards and backwards).
    method : {"cubic", "pchip"}
        Resampling interpolant.

    Returns
    -------
    vsensor.signals.cad.CadTorque
        Time t [s], crank angle θ [rad], speed [rad/s], acceleration [rad/s²] and T_CAD
        [N m] on the uniform grid; ``per_cycle`` gives them on the 0–720° grid.

    References
    ----------
    Gustafsson (2015), §4.3, Eq. (4.14)–(4.15).

    Examples
    --------
    >>> from vsensor import crank_torque, load_bench
    >>> from vsensor.testcell.grid import bench_path
    >>> cad = crank_torque(load_bench(bench_path(1200, 0.5)), wheel="inductive")
    >>> grid_deg, cycles, torque = cad.per_cycle()   # (n_cycles, 1440) [N m]
    """
    spec = spec or bench.spec
    file = bench.path or "bench"
    ref = float(bench.pressure_angle_deg[0]) if len(bench.pressure_angle_deg) else 0.0
    if wheel is None:
        wheel = default_wheel(bench)
    if wheel == "optical":
        if len(bench.optical_edge_times) < 2:
            raise DataError(file, "optical_edge_times", "not recorded (no optical disk on this "
                            "bench): use the inductive wheel")
        return chain_from_edges(bench.optical_edge_times, OPTICAL, spec,
                                first_edge_deg=bench.optical_first_edge_deg,
                                cutoff_order=cutoff_order, filter_order=filter_order,
                                method=method, reference_deg=ref, file=file)
    if isinstance(wheel, Wheel) or wheel == "inductive":
        w = wheel if isinstance(wheel, Wheel) else wheel_from_meta("inductive", bench.meta)
        kw = inductive_phase(bench, w, spec)
        phase_from = kw.pop("phase_from")
        cad = chain_from_edges(bench.inductive_edge_times, w, spec, cutoff_order=cutoff_order,
                               filter_order=filter_order, method=method, file=file, **kw)
        cad.phase_from = phase_from
        return cad
    raise VsensorError(f"unknown wheel {wheel!r} (use 'optical' or 'inductive')")


# ----------------------------------------------------------------------------- mean-cycle harmonics
def cycle_speed_harmonics(edge_angle, edge_times, n_harm: int, first_cycle: int, n_cycles: int,
                          drift_degree: int = 3, step_deg: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Harmonics of the mean engine cycle's flywheel speed, fitted to the tooth intervals
    exactly (beyond the thesis's resample-and-filter chain, §4.3).

    Each tooth interval gives Δt/Δθ, the mean over the interval of the slowness
    u(θ) = dt/dθ = 1/ω(θ) [s/rad], exactly, whatever the interval's width (a 6° tooth, an
    18° gap, a displaced tooth). The slowness is modelled as a slow drift over the record
    (Legendre polynomials in angle up to ``drift_degree``) plus a Fourier series of the
    720° cycle, harmonics 1 … ``n_harm`` (orders ½ … n_harm/2); every column is averaged
    over its interval analytically and the coefficients come from one linear least-squares
    solve. The mean cycle's speed ω = 1/u (drift at its mean) is then sampled every
    ``step_deg`` and Fourier transformed: neither interpolation between teeth nor the gap's
    width filters the harmonics, and a speed drift over the record does not leak into them.

    Parameters
    ----------
    edge_angle : ndarray, shape (K,)
        Unwrapped crank angle of every edge [rad] (tooth offsets applied, faults repaired).
    edge_times : ndarray, shape (K,)
        Its time stamps [s].
    n_harm : int
        Highest harmonic of the 720° cycle [-].
    first_cycle, n_cycles : int
        The cycles used: engine cycles ``first_cycle`` … ``first_cycle + n_cycles − 1``
        (cycle k spans 720k … 720(k+1) deg).
    drift_degree : int
        Degree of the drift polynomial over the record [-].
    step_deg : float
        Grid step [deg] on which the mean cycle's speed is transformed.

    Returns
    -------
    c : ndarray of complex, shape (n_harm + 1,)
        Harmonics c_m [rad/s] of the mean cycle's speed, ω(θ) = c_0 + Σ 2 Re(c_m e^{j m θ/2})
        (θ in rad), as ``numpy.fft.rfft`` / N of the sampled cycle.
    sigma : ndarray, shape (n_harm + 1,)
        1-σ of each harmonic's complex value [rad/s], from the least-squares covariance
        scaled by the residual: the timing noise and the cycle-to-cycle variation about the
        mean cycle, the residuals taken as independent (for edge jitter, whose interval noise
        is anti-correlated, conservative at low orders).

    Raises
    ------
    vsensor.errors.VsensorError
        Too few intervals inside the cycles for the harmonics asked for.
    """
    ang = np.asarray(edge_angle, float)
    t = np.asarray(edge_times, float)
    lo, hi = first_cycle * 4 * np.pi, (first_cycle + n_cycles) * 4 * np.pi
    a, b = ang[:-1], ang[1:]
    keep = (a >= lo - 1e-9) & (b <= hi + 1e-9)
    i0, n_keep = int(np.argmax(keep)), int(np.count_nonzero(keep))
    if n_keep and keep[i0:i0 + n_keep].all():  # consecutive intervals (increasing angles): views
        a, b = a[i0:i0 + n_keep], b[i0:i0 + n_keep]
        u = t[i0 + 1:i0 + n_keep + 1] - t[i0:i0 + n_keep]
    else:
        a, b = a[keep], b[keep]
        u = np.diff(t)[keep]
    u /= b - a  # interval mean of dt/dθ [s/rad], exact
    m = np.arange(1, n_harm + 1)
    if u.size < 2 * n_harm + drift_degree + 6:  # a few more intervals than unknowns
        raise VsensorError(f"{u.size} tooth intervals in {n_cycles} cycles: too few for {n_harm} harmonics")
    d = drift_degree + 1
    drift = _legendre_rows(a, b, 0.5 * (lo + hi), 0.5 * (hi - lo), drift_degree)  # (d, K), row 0: the mean
    # The Fourier columns of an interval depend only on where it lies in the cycle: intervals
    # one cycle apart share their row. The normal equations are summed per position
    # (P positions, P ≈ intervals per cycle) instead of per interval: O(K + P n²), not O(K n²).
    # A record of whole periods (every interval one cycle after another: a regular wheel)
    # sums its (cycles, P) reshape; any other the positions found by their angles.
    period = _whole_periods(a, b)
    if period:
        group, first = None, np.arange(period)
        count = np.full(period, float(a.size // period))
        sum_drift = drift.reshape(d, -1, period).sum(axis=1)
        sum_u = u.reshape(-1, period).sum(axis=0)
    else:
        group, first = _cycle_positions(a, b)
        count = np.bincount(group, minlength=first.size).astype(float)
        sum_drift = np.stack([np.bincount(group, drift[j], first.size) for j in range(d)])
        sum_u = np.bincount(group, u, first.size)
    zk = np.exp(0.5j * np.concatenate([a[first], b[first]]))  # e^{j m θ/2}: powers by products
    zm = np.cumprod(np.repeat(zk[:, None], n_harm, axis=1), axis=1)
    za, zb = zm[:first.size], zm[first.size:]
    den = (b[first] - a[first])[:, None] / 2 * m[None, :]
    F0 = np.hstack([(zb.imag - za.imag) / den, -(zb.real - za.real) / den])  # cos, sin means per position
    # the drift's own block, its diagonal the columns' squared norms; row 0 of the drift is 1,
    # so its products are the other rows' sums (summed per position already) and u's sum
    gram_d = np.empty((d, d))
    gram_d[0] = sum_drift.sum(axis=1)
    gram_d[:, 0] = gram_d[0]
    drift_u = np.empty(d)
    drift_u[0] = sum_u.sum()
    if d > 1:
        gram_d[1:, 1:] = drift[1:] @ drift[1:].T
        drift_u[1:] = drift[1:] @ u
    scale = np.sqrt(np.concatenate([np.diag(gram_d), count @ (F0 * F0)]))
    Fn = F0 / scale[d:]
    sum_dn = sum_drift / scale[:d, None]
    gram = np.empty((d + 2 * n_harm, d + 2 * n_harm))
    gram[:d, :d] = gram_d / np.outer(scale[:d], scale[:d])
    gram[:d, d:] = sum_dn @ Fn
    gram[d:, :d] = gram[:d, d:].T
    gram[d:, d:] = Fn.T @ (count[:, None] * Fn)
    g_inv = np.linalg.pinv(gram)  # normal equations: the columns are few, the intervals many
    coef = g_inv @ np.concatenate([drift_u / scale[:d], Fn.T @ sum_u])
    res = (coef[:d] / scale[:d]) @ drift  # the drift's part of the fit, then the residual in place
    np.subtract(u, res, out=res)
    per_position = Fn @ coef[d:]
    if period:
        res.reshape(-1, period)[...] -= per_position
    else:
        res -= per_position[group]
    s2 = float(res @ res) / max(1, u.size - gram.shape[0])
    cov_diag = s2 * np.diag(g_inv) / scale ** 2
    coef = coef / scale
    return _speed_harmonics(coef, cov_diag, d, m, step_deg)


def _legendre_rows(a, b, centre: float, half: float, degree: int) -> np.ndarray:
    """Legendre polynomials P_0 … P_degree of the intervals' midpoints mapped onto −1 … 1,
    ``z = ((a + b) / 2 − centre) / half``, one row each (shape (degree + 1, K)): the values
    of ``numpy.polynomial.legendre.legvander(z, degree).T`` (to rounding), made in place,
    row by row; P_2 = (3 z² − 1)/2 and P_3 = z (5 P_2 − 2)/3 in three passes each."""
    v = np.empty((degree + 1, np.size(a)))
    v[0] = 1.0
    z = v[1] if degree > 0 else np.empty(np.size(a))
    np.add(a, b, out=z)
    z -= 2.0 * centre
    z *= 0.5 / half
    if degree > 1:
        np.multiply(z, z, out=v[2])
        v[2] *= 1.5
        v[2] -= 0.5
    if degree > 2:
        np.multiply(v[2], 5.0 / 3.0, out=v[3])
        v[3] -= 2.0 / 3.0
        v[3] *= z
    for i in range(4, degree + 1):  # (2i − 1) z P_{i−1} − (i − 1) P_{i−2} = i P_i
        np.multiply(v[i - 1], z, out=v[i])
        v[i] *= 2 * i - 1
        v[i] -= v[i - 2] * (i - 1)
        v[i] /= i
    return v


def _whole_periods(a, b) -> int:
    """The intervals' period P if the record is whole periods of one cycle: as many
    intervals as there are in the first cycle, times a whole number, every interval one cycle
    (within :data:`POSITION_TOL_RAD`) after the one P before it and as wide; else 0 (then
    :func:`_cycle_positions` groups them). Row c of the (cycles, P) layout is compared with
    row 0 moved by c cycles; where that fails, by the nearest whole number of cycles."""
    k = a.size
    period = int(np.count_nonzero(a < a[0] + CYCLE_RAD - 0.5 * POSITION_TOL_RAD))
    if not 0 < period < k or k % period:
        return 0
    grid_a = a.reshape(-1, period)
    da = grid_a - grid_a[0]
    da -= (CYCLE_RAD * np.arange(da.shape[0]))[:, None]
    if not (da.max() < POSITION_TOL_RAD and da.min() > -POSITION_TOL_RAD):
        da = grid_a - grid_a[0]
        q = da / CYCLE_RAD
        np.round(q, out=q)
        q *= CYCLE_RAD
        da -= q
        if not np.abs(da).max() < POSITION_TOL_RAD:  # (NaN: not periodic either)
            return 0
    width = b.reshape(-1, period) - grid_a
    width -= width[0]
    return period if (width.max() < POSITION_TOL_RAD and width.min() > -POSITION_TOL_RAD) else 0


#: Two tooth intervals whose start angles (modulo the 720° cycle) and widths agree to this
#: [rad] share their Fourier row in :func:`cycle_speed_harmonics` (float rounding of an
#: unwrapped angle over a long record is ~1e-13 rad; a tooth's timing noise is ~1e-6 rad).
POSITION_TOL_RAD = 1e-9


def _cycle_positions(a, b):
    """``(group, first)``: for every interval [a, b] [rad] the index of its position in the
    720° cycle, and the first interval of each position. Intervals one cycle apart (a
    regular wheel: every interval) are found by their period; otherwise (repaired faults,
    a changed gap) by their rounded start angle and width."""
    k = a.size
    period = int(np.count_nonzero(a < a[0] + CYCLE_RAD - 0.5 * POSITION_TOL_RAD))
    if 0 < period < k:
        group = np.arange(k) % period
        da = a - a[group]
        da = da - CYCLE_RAD * np.round(da / CYCLE_RAD)
        if np.all(np.abs(da) < POSITION_TOL_RAD) and np.all(np.abs((b - a) - (b - a)[group]) < POSITION_TOL_RAD):
            return group, np.arange(period)
    q = np.stack([np.round(np.mod(a, CYCLE_RAD) / POSITION_TOL_RAD), np.round((b - a) / POSITION_TOL_RAD)], axis=1)
    _, first, group = np.unique(q, axis=0, return_index=True, return_inverse=True)
    return group.ravel(), first


def _cycle_speed_harmonics_reference(edge_angle, edge_times, n_harm: int, first_cycle: int, n_cycles: int,
                                     drift_degree: int = 3, step_deg: float = 0.5):
    """:func:`cycle_speed_harmonics` as first implemented: one dense least-squares matrix row
    per tooth interval, O(K n²). Kept as the reference the grouped solve is tested against
    and benchmarked beside (``benchmarks/bench_record.py``)."""
    ang = np.asarray(edge_angle, float)
    t = np.asarray(edge_times, float)
    lo, hi = first_cycle * 4 * np.pi, (first_cycle + n_cycles) * 4 * np.pi
    a, b = ang[:-1], ang[1:]
    keep = (a >= lo - 1e-9) & (b <= hi + 1e-9)
    a, b = a[keep], b[keep]
    u = np.diff(t)[keep] / (b - a)  # interval mean of dt/dθ [s/rad], exact
    m = np.arange(1, n_harm + 1)
    if u.size < 2 * n_harm + drift_degree + 6:  # a few more intervals than unknowns
        raise VsensorError(f"{u.size} tooth intervals in {n_cycles} cycles: too few for {n_harm} harmonics")
    # e^{j m θ/2} at every edge once (powers by cumulative products), shared by the
    # intervals on either side of it
    e_idx = np.flatnonzero(keep)
    zk = np.exp(0.5j * ang[np.r_[e_idx, e_idx[-1] + 1]])
    zm = np.cumprod(np.repeat(zk[:, None], n_harm, axis=1), axis=1)
    za, zb = zm[:-1], zm[1:]
    den = (b - a)[:, None] / 2 * m[None, :]
    cos_mean = (zb.imag - za.imag) / den
    sin_mean = -(zb.real - za.real) / den
    z = (0.5 * (a + b) - 0.5 * (lo + hi)) / (0.5 * (hi - lo))  # −1 … 1 over the cycles used
    drift = np.polynomial.legendre.legvander(z, drift_degree)  # column 0: the mean
    A = np.hstack([drift, cos_mean, sin_mean])
    scale = np.sqrt(np.sum(A * A, axis=0))
    An = A / scale
    gram = An.T @ An  # normal equations: the columns are few, the intervals many
    g_inv = np.linalg.pinv(gram)
    coef = g_inv @ (An.T @ u)
    res = u - An @ coef
    s2 = float(res @ res) / max(1, u.size - A.shape[1])
    cov_diag = s2 * np.diag(g_inv) / scale ** 2
    coef = coef / scale
    d = drift_degree + 1
    return _speed_harmonics(coef, cov_diag, d, m, step_deg)


def _speed_harmonics(coef, cov_diag, d: int, m, step_deg: float):
    """The mean cycle's speed harmonics [rad/s] and their 1-σ from the slowness fit's
    coefficients (drift first, ``d`` of them, then the cos and sin amplitudes of harmonics
    ``m``) and their variances: ω = 1/u sampled every ``step_deg`` and transformed."""
    n_harm = len(m)
    grid = np.radians(np.arange(0.0, 720.0 - 1e-9, step_deg))
    u_cycle = coef[0] + np.cos(np.outer(grid / 2, m)) @ coef[d:d + n_harm] \
        + np.sin(np.outer(grid / 2, m)) @ coef[d + n_harm:]
    om = 1.0 / u_cycle
    c = np.fft.rfft(om)[:n_harm + 1] / om.size
    # δω ≈ −ω̄² δu; the complex harmonic (a − j b)/2 of cos/sin amplitudes a, b
    w2 = float(np.real(c[0])) ** 2
    sig_u = np.sqrt(cov_diag[d:d + n_harm] + cov_diag[d + n_harm:]) / 2
    sigma = np.concatenate([[w2 * math.sqrt(cov_diag[0])], w2 * sig_u])
    return c, sigma
