"""Combustion analysis of a pressure trace, measured or estimated alike: IMEP, peak
pressure and its location, pegging of a piezo-electric transducer trace, and the apparent
heat-release metrics (CA10/CA50/CA90, burn duration) of :func:`combustion_metrics`.

Pressures in Pa, crank angles in degrees at the edges (arguments named ``..._deg``).
``tdc_deg`` is the engine crank angle [deg] of the cylinder's firing TDC (``0`` if the
angle axis is already the cylinder's own angle); the cycle is 720 deg long.
"""

from __future__ import annotations

import numpy as np

from vsensor.conventions import PEAK_WINDOW_DEG, PEGGING_WINDOW_DEG, own_angle_deg
from vsensor.errors import VsensorError
from vsensor.models.kinematics import cylinder_volume
from vsensor.spec import EngineSpec

__all__ = [
    "HEAT_RELEASE_GAMMA",
    "HEAT_RELEASE_WINDOW_DEG",
    "apparent_heat_release",
    "combustion_metrics",
    "combustion_peak",
    "imep",
    "oscillation_frequency",
    "peak_pressure",
    "peg",
    "window_errors",
]


#: Constant ratio of specific heats of the apparent heat-release analysis [-] (assumed, the
#: usual single value for a diesel's closed cycle; Heywood 1988, §10.4).
HEAT_RELEASE_GAMMA = 1.35
#: Own-angle window [deg] of the heat-release analysis and of the peak search of
#: :func:`combustion_metrics` (and of the RMSE the scoring reports).
HEAT_RELEASE_WINDOW_DEG = (-60.0, 120.0)


def _check_trace(p, theta_deg):
    p = np.asarray(p, dtype=float)
    th = np.asarray(theta_deg, dtype=float)
    if p.shape[-1] != th.shape[-1]:
        raise VsensorError(f"pressure has {p.shape[-1]} samples but the angle axis {th.shape[-1]}")
    if th.ndim != 1 or th.size < 3 or np.any(np.diff(th) <= 0):
        raise VsensorError("theta_deg must be a strictly increasing 1-D crank-angle axis [deg]")
    if not np.all(np.isfinite(p)):
        raise VsensorError("pressure trace contains inf or NaN")
    return p, th


def imep(p, theta_deg, spec: EngineSpec, tdc_deg: float = 0.0, gross: bool = False):
    """Indicated mean effective pressure [Pa]: ∮ p dV / V_d (net, over the whole 720° cycle).

    The trace covers one cycle on a uniform grid and is taken as periodic (the last sample
    need not repeat the first; the loop is closed by a trapezoid from the last sample back
    to the first). A trace shorter than a cycle is integrated open. The volume is the
    piston position of Eq. (2.2) through V = V_c + A_p s.

    Parameters
    ----------
    p : array_like, shape (..., N)
        Cylinder pressure [Pa]; leading axes are separate traces.
    theta_deg : array_like, shape (N,)
        Engine crank angle [deg] of the samples, strictly increasing.
    spec : vsensor.spec.EngineSpec
        Engine geometry (bore, stroke, rod length, compression ratio).
    tdc_deg : float
        Engine crank angle [deg] of the cylinder's firing TDC (0: ``theta_deg`` is already
        the cylinder's own angle).
    gross : bool
        Integrate only the compression and expansion strokes (own angle −180…180°): the
        gross IMEP, without the pumping loop.

    Returns
    -------
    float or ndarray, shape (...)
        IMEP [Pa] (net, or gross with ``gross=True``) of each trace.

    Raises
    ------
    vsensor.errors.VsensorError
        The angle axis is not strictly increasing, does not match ``p``, or ``p`` holds a
        NaN or inf.

    References
    ----------
    Gustafsson (2015), §2.1.2, Eq. (2.2).
    """
    p, th = _check_trace(p, theta_deg)
    phi = np.deg2rad(own_angle_deg(th, tdc_deg))
    vol = cylinder_volume(phi, spec)
    # periodic trapezoid: close the loop from the last sample back to the first
    v_next = np.roll(vol, -1)
    p_next = np.roll(p, -1, axis=-1)
    dv = v_next - vol
    span = th[-1] - th[0]
    step = np.median(np.diff(th))
    closed = abs(span + step - 720.0) < 0.5 * step
    if not closed:  # not a full cycle: integrate open (no wrap-around segment)
        dv[-1] = 0.0
    work_seg = 0.5 * (p + p_next) * dv
    if gross:
        mid = own_angle_deg(th + 0.5 * step, tdc_deg)
        work_seg = np.where(np.abs(mid) < 180.0, work_seg, 0.0)
    return np.sum(work_seg, axis=-1) / spec.displacement_per_cylinder


def peak_pressure(p, theta_deg, valid=None):
    """Peak pressure [Pa] and its location [deg], refined by a parabola through the maximum
    sample and its neighbours.

    Parameters
    ----------
    p : array_like, shape (N,)
        One pressure trace [Pa].
    theta_deg : array_like, shape (N,)
        Crank angle [deg] of the samples, strictly increasing.
    valid : array_like of bool, shape (N,), optional
        Restricts the search to these samples; default every sample.

    Returns
    -------
    p_max : float
        Peak pressure [Pa].
    theta_at_max_deg : float
        Crank angle of the peak [deg], in the frame of ``theta_deg``.

    Raises
    ------
    vsensor.errors.VsensorError
        ``p`` is not one trace, or no sample is valid.
    """
    p, th = _check_trace(p, theta_deg)
    if p.ndim != 1:
        raise VsensorError("peak_pressure takes one trace (1-D)")
    q = p if valid is None else np.where(np.asarray(valid, bool), p, -np.inf)
    if not np.any(np.isfinite(q)):
        raise VsensorError("peak_pressure: no valid sample")
    i = int(np.argmax(q))
    if 0 < i < p.size - 1 and np.isfinite(q[i - 1]) and np.isfinite(q[i + 1]):
        y0, y1, y2 = p[i - 1], p[i], p[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            d = 0.5 * (y0 - y2) / den
            step = 0.5 * (th[i + 1] - th[i - 1])
            return float(y1 - 0.25 * (y0 - y2) * d), float(th[i] + d * step)
    return float(p[i]), float(th[i])


def peg(p_measured, theta_deg, p_ref, tdc_deg: float = 0.0, window_deg=PEGGING_WINDOW_DEG):
    """Pegging: remove the unknown offset of a piezo-electric transducer trace [Pa].

    The trace is shifted so that its mean over ``window_deg`` (the cylinder's own angle,
    around intake BDC when the intake valve is still open; assumed procedure) equals the
    mean of the reference ``p_ref`` (the intake manifold pressure) there. Meant for one
    (cycle-averaged) cycle; on a multi-cycle trace one offset is fitted over every window
    sample.

    Parameters
    ----------
    p_measured : array_like, shape (..., N)
        Transducer trace [Pa] with an unknown offset; leading axes are separate traces.
    theta_deg : array_like, shape (N,)
        Engine crank angle [deg] of the samples.
    p_ref : array_like, shape (N,) or broadcastable to ``p_measured``
        Reference pressure [Pa] on the same samples (the intake manifold pressure).
    tdc_deg : float
        Engine crank angle [deg] of the cylinder's firing TDC.
    window_deg : (float, float)
        Own-angle window [deg] where the cylinder pressure equals the reference; default
        :data:`vsensor.conventions.PEGGING_WINDOW_DEG` (−200…−160°).

    Returns
    -------
    ndarray, shape (..., N)
        The pegged trace [Pa].

    Raises
    ------
    vsensor.errors.VsensorError
        No sample lies in the window.
    """
    p, th = np.asarray(p_measured, dtype=float), np.asarray(theta_deg, dtype=float)
    ref = np.broadcast_to(np.asarray(p_ref, dtype=float), p.shape)
    phi = own_angle_deg(th, tdc_deg)
    w = (phi >= window_deg[0]) & (phi <= window_deg[1])
    if not np.any(w):
        raise VsensorError(f"pegging window {window_deg} deg holds no sample")
    return p - np.mean(p[..., w], axis=-1, keepdims=True) + np.mean(ref[..., w], axis=-1, keepdims=True)


def combustion_peak(p, theta_deg, tdc_deg: float = 0.0, valid=None, window_deg=PEAK_WINDOW_DEG):
    """The combustion peak of one cylinder's cycle trace, searched within ``window_deg`` of
    its own angle and refined by :func:`peak_pressure`'s parabola.

    Parameters
    ----------
    p : array_like, shape (N,)
        One cycle's pressure [Pa] on the engine's 0–720° grid.
    theta_deg : array_like, shape (N,)
        Engine crank angle [deg] of the samples.
    tdc_deg : float
        Engine crank angle [deg] of the cylinder's firing TDC.
    valid : array_like of bool, shape (N,), optional
        Restricts the search to these samples (e.g. an estimate's valid samples).
    window_deg : (float, float)
        Own-angle search window [deg]; default
        :data:`vsensor.conventions.PEAK_WINDOW_DEG` (−60…90°).

    Returns
    -------
    p_max : float
        Peak pressure [Pa].
    theta_max_deg : float
        Location of the peak [deg after the cylinder's firing TDC].
    """
    phi = own_angle_deg(theta_deg, tdc_deg)
    order = np.argsort(phi)
    ok = (phi >= window_deg[0]) & (phi <= window_deg[1])
    if valid is not None:
        ok &= np.asarray(valid, bool)
    return peak_pressure(np.asarray(p, float)[order], phi[order], valid=ok[order])


def apparent_heat_release(p, theta_deg, spec: EngineSpec, tdc_deg: float = 0.0,
                          gamma: float = HEAT_RELEASE_GAMMA, window_deg=HEAT_RELEASE_WINDOW_DEG):
    """Cumulative apparent (net) heat release [J] of one cycle trace over ``window_deg``.

    Single zone, first law with a constant ratio of specific heats γ and no wall-heat or
    blow-by model (Heywood 1988, Eq. 10.4)::

        dQ = γ/(γ−1) p dV + 1/(γ−1) V dp

    discretised per segment with the segment means of p and V (exact for a trace that obeys
    this ODE with a piecewise-linear heat release). The trace is re-ordered by the
    cylinder's own angle; the volume is Eq. (2.2) through V = V_c + A_p s.

    Parameters
    ----------
    p : array_like, shape (N,)
        One cycle's pressure [Pa].
    theta_deg : array_like, shape (N,)
        Engine crank angle [deg] of the samples, strictly increasing.
    spec : vsensor.spec.EngineSpec
        Engine geometry.
    tdc_deg : float
        Engine crank angle [deg] of the cylinder's firing TDC.
    gamma : float
        Ratio of specific heats γ [-]; default :data:`HEAT_RELEASE_GAMMA`.
    window_deg : (float, float)
        Own-angle window [deg]; default :data:`HEAT_RELEASE_WINDOW_DEG`.

    Returns
    -------
    phi_deg : ndarray, shape (M,)
        Own crank angles [deg] of the samples in the window, increasing.
    q : ndarray, shape (M,)
        Cumulative apparent heat release Q(φ) [J], 0 at the window start.

    Raises
    ------
    vsensor.errors.VsensorError
        A bad trace (see :func:`imep`) or fewer than 3 samples in the window.
    """
    p, th = _check_trace(p, theta_deg)
    phi = own_angle_deg(th, tdc_deg)
    order = np.argsort(phi)
    phi, pp = phi[order], p[order]
    w = (phi >= window_deg[0]) & (phi <= window_deg[1])
    if np.count_nonzero(w) < 3:
        raise VsensorError(f"heat-release window {window_deg} deg holds fewer than 3 samples")
    ph, pw = phi[w], pp[w]
    V = cylinder_volume(np.deg2rad(ph), spec)
    dq = (gamma / (gamma - 1.0) * 0.5 * (pw[1:] + pw[:-1]) * np.diff(V)
          + 0.5 * (V[1:] + V[:-1]) * np.diff(pw) / (gamma - 1.0))
    return ph, np.concatenate([[0.0], np.cumsum(dq)])


def combustion_metrics(p, theta_deg, spec: EngineSpec, tdc_deg: float = 0.0,
                       gamma: float = HEAT_RELEASE_GAMMA) -> dict:
    """Combustion metrics of one cylinder's cycle trace, the same for estimates, measured
    (pegged) and true traces.

    The apparent heat release (:func:`apparent_heat_release`) is taken from its minimum
    before TDC (start of burn) to its maximum in the window (end of burn: afterwards
    wall-heat loss makes it fall), normalised to 0…1 and made monotone by a running
    maximum; the CA values are where it crosses 10/50/90 % (linear interpolation).

    Parameters
    ----------
    p : array_like, shape (N,)
        One cycle's pressure [Pa] covering the whole 720° cycle on a uniform grid.
    theta_deg : array_like, shape (N,)
        Engine crank angle [deg] of the samples.
    spec : vsensor.spec.EngineSpec
        Engine geometry.
    tdc_deg : float
        Engine crank angle [deg] of the cylinder's firing TDC.
    gamma : float
        Ratio of specific heats γ [-] of the heat-release analysis; default
        :data:`HEAT_RELEASE_GAMMA`.

    Returns
    -------
    dict
        Floats:

        * ``imep_net_pa``, ``imep_gross_pa`` [Pa] (:func:`imep`);
        * ``p_max_pa`` [Pa] and ``theta_max_deg`` [deg after firing TDC], searched in
          :data:`HEAT_RELEASE_WINDOW_DEG` (:func:`peak_pressure`'s parabola);
        * ``ca10_deg``, ``ca50_deg``, ``ca90_deg`` [deg after firing TDC] and
          ``burn_duration_deg`` = CA90 − CA10 [deg] (NaN when the heat release does not
          rise);
        * ``q_apparent_j`` [J], the rise of the apparent heat release (0 when it does not
          rise).
    """
    out = {"imep_net_pa": float(imep(p, theta_deg, spec, tdc_deg)),
           "imep_gross_pa": float(imep(p, theta_deg, spec, tdc_deg, gross=True))}
    ph, q = apparent_heat_release(p, theta_deg, spec, tdc_deg, gamma)
    phi = own_angle_deg(np.asarray(theta_deg, float), tdc_deg)
    order = np.argsort(phi)
    w = (phi[order] >= HEAT_RELEASE_WINDOW_DEG[0]) & (phi[order] <= HEAT_RELEASE_WINDOW_DEG[1])
    pm, lm = peak_pressure(np.asarray(p, float)[order], phi[order], valid=w)
    out["p_max_pa"], out["theta_max_deg"] = pm, lm
    i0 = int(np.argmin(q[: int(np.searchsorted(ph, 0.0)) + 1]))
    i1 = i0 + int(np.argmax(q[i0:]))
    rise = float(q[i1] - q[i0])
    if rise <= 0:
        for k in ("ca10_deg", "ca50_deg", "ca90_deg", "burn_duration_deg"):
            out[k] = float("nan")
        out["q_apparent_j"] = 0.0
        return out
    qn = np.maximum.accumulate((q[i0:i1 + 1] - q[i0]) / rise)
    seg = ph[i0:i1 + 1]
    for lvl in (10, 50, 90):
        k = int(np.searchsorted(qn, lvl / 100.0))
        k = min(max(k, 1), qn.size - 1)
        a, b = qn[k - 1], qn[k]
        out[f"ca{lvl}_deg"] = float(seg[k - 1] + (seg[k] - seg[k - 1]) * ((lvl / 100.0 - a) / (b - a) if b > a else 0.0))
    out["burn_duration_deg"] = out["ca90_deg"] - out["ca10_deg"]
    out["q_apparent_j"] = rise
    return out


# ----------------------------------------------------------------------------- torque errors
# Moved here from vsensor.evaluation.metrics (which forwards them for one release): the
# pipeline reports them, and the pipeline lies above the evaluation.
def window_errors(grid_deg, t_cad, t_model, spec, window_deg: float = 120.0) -> dict:
    """Mean absolute torque error per firing window (Tables 5.1–5.3, 5.5–5.7) [N m].

    Cylinder i's window is [θ_TDC,i, θ_TDC,i + ``window_deg``) (mod 720°); the mean of
    abs(T_CAD − T_model) is taken over the window's samples and all cycles.

    Parameters
    ----------
    grid_deg : array_like, shape (G,)
        The 0–720° crank-angle grid of the per-cycle traces [deg].
    t_cad, t_model : array_like, shape (n_cycles, G) or (G,)
        The torque from the crank-angle signal and the model torque it is compared with [N m].
    spec : EngineSpec
        The engine (its firing TDCs ``tdc_deg``).
    window_deg : float
        Length of each cylinder's window after its firing TDC [deg].

    Returns
    -------
    dict
        ``{cylinder (1-based): mean absolute error [N m]}``.
    """
    g = np.asarray(grid_deg, float)
    e = np.abs(np.atleast_2d(np.asarray(t_cad, float)) - np.atleast_2d(np.asarray(t_model, float)))
    out = {}
    for cyl, tdc in enumerate(spec.tdc_deg, start=1):
        w = np.mod(g - tdc, 720.0) < window_deg - 1e-9
        out[cyl] = float(np.mean(e[:, w]))
    return out


def oscillation_frequency(error, ts: float, rpm: float, method: str = "extrema",
                          band_orders=(4.5, 20.0), prominence: float = 0.3, theta=None,
                          firing_interval_deg: float = 120.0, reference=None) -> float:
    """Frequency [Hz] of the oscillation in a torque error (Table 5.4).

    ``method="extrema"`` (the thesis's: "the period between two tops or bottoms … the mean
    period time is used"): the error is band-passed zero-phase (2nd-order Butterworth,
    ``band_orders`` engine orders, default 4.5–20, assumed: the lower edge lies above the
    firing frequency's first harmonics so that the mean torque and the slow 120°-periodic
    shape do not count as extrema; the upper edge lies *above* the CAD chain's 15th-order
    low-pass, so the method does not attenuate a second time what the chain let through —
    a second 15th-order filter pulls a ringing near the cut-off, e.g. ~215 Hz at 800 RPM
    where the 15th order is 200 Hz, down towards the 6th order — and only removes the white
    noise the model torque carries from the measured pressure); the maxima and minima whose
    prominence exceeds ``prominence`` × the band-passed signal's standard deviation are
    found and the frequency is 1 / (mean spacing of successive maxima and of successive
    minima). With ``theta`` (unwrapped crank angle [rad] of the samples) only spacings
    inside one firing interval (TDC … TDC+120°) are used: each firing restarts the ringing
    with a new phase, and a spacing across a restart is not a period (without this the
    estimate snaps to a multiple of the firing frequency when the ringing has not died out
    by the next firing). With ``theta`` and ``reference`` (T_CAD [N m] on the same samples)
    only the part of each firing interval where the torque decreases after its maximum
    peak (from the interval's maximum of ``reference`` to the following minimum) counts,
    where the thesis saw the ringing ("after the maximum peak there is a oscillating
    behavior when the torque is decreasing", §5.1.1); the standard deviation for the
    prominence is then taken over those parts.
    ``method="fft"``: the highest peak of the amplitude spectrum inside the same band.

    Parameters
    ----------
    error : array_like, shape (N,)
        Torque error [N m], sampled uniformly in time (the CAD chain's grid, edge cycles
        already removed).
    ts : float
        Sample step [s].
    rpm : float
        Engine speed [RPM].
    method : {"extrema", "fft"}
        The thesis's mean period between extrema, or the spectrum's peak.
    band_orders : tuple of float
        Band-pass edges in engine orders [-].
    prominence : float
        Minimum prominence of an extremum, relative to the band-passed signal's standard
        deviation [-].
    theta : array_like, shape (N,), optional
        Unwrapped crank angle of the samples [rad].
    firing_interval_deg : float
        Length of one firing interval [deg].
    reference : array_like, shape (N,), optional
        T_CAD on the same samples [N m] (with ``theta``: only the decreasing part after each
        firing's peak counts).

    Returns
    -------
    float
        The oscillation frequency [Hz]; NaN when no oscillation is found.
    """

    x = np.asarray(error, float)
    fs = 1.0 / ts
    lo, hi = band_orders[0] * rpm / 60.0, min(band_orders[1] * rpm / 60.0, 0.45 * fs)
    if method == "fft":
        win = np.hanning(x.size)
        spec_ = np.abs(np.fft.rfft((x - x.mean()) * win))
        f = np.fft.rfftfreq(x.size, ts)
        band = (f >= lo) & (f <= hi)
        return float(f[band][np.argmax(spec_[band])])
    if method != "extrema":
        raise VsensorError(f"unknown method {method!r} (use 'extrema' or 'fft')")
    from scipy.signal import butter, find_peaks, sosfiltfilt  # 0.4 s to import: loaded when needed

    sos = butter(2, [lo, hi], btype="band", fs=fs, output="sos")
    y = sosfiltfilt(sos, x - x.mean())
    periods = []
    seg = None if theta is None else np.floor(np.degrees(np.asarray(theta, float)) / firing_interval_deg)
    part = None
    if seg is not None and reference is not None:
        ref = np.asarray(reference, float)
        if ref.shape != x.shape:
            raise VsensorError(f"reference must have the shape of error {x.shape}, got {ref.shape}")
        part = np.zeros(x.size, bool)
        for k in np.unique(seg):
            ii = np.flatnonzero(seg == k)
            i_max = int(np.argmax(ref[ii]))
            i_min = i_max + int(np.argmin(ref[ii[i_max:]]))
            part[ii[i_max:i_min + 1]] = True
        if not part.any():
            return float("nan")
    prom = prominence * np.std(y if part is None else y[part])
    for s in (y, -y):
        idx, _ = find_peaks(s, prominence=prom)
        if part is not None:
            idx = idx[part[idx]]
        if idx.size > 1:
            d = np.diff(idx) * ts
            if seg is not None:
                d = d[seg[idx[1:]] == seg[idx[:-1]]]
            periods.append(d)
    periods = np.concatenate(periods) if periods else np.array([])
    if periods.size == 0:
        return float("nan")
    return float(1.0 / np.mean(periods))
