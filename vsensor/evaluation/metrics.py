"""Error metrics of the book's tables (thesis ch. 5): torque errors per firing window and
the frequency of their oscillation (Tables 5.1–5.7), and pressure-estimate errors
(§5.4–5.5). Metrics may read the truth file; estimators never do."""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, find_peaks, sosfiltfilt

from vsensor.analysis import combustion_peak
from vsensor.conventions import (
    PRESSURE_WINDOWS,
    own_angle_deg,
    shifted_window_mask,
)
from vsensor.errors import VsensorError


def window_errors(grid_deg, t_cad, t_model, spec, window_deg: float = 120.0) -> dict:
    """Mean absolute torque error per firing window (Tables 5.1–5.3, 5.5–5.7) [N m].

    ``grid_deg`` (G,) the 0–720° grid of the per-cycle traces ``t_cad`` and ``t_model``
    (shape (n_cycles, G) or (G,)). Cylinder i's window is [θ_TDC,i, θ_TDC,i + 120°)
    (mod 720°); the mean of abs(T_CAD − T_model) is taken over the window's samples and all
    cycles. Returns {cylinder (1-based): error}.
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

    ``error`` [N m] sampled uniformly in time with step ``ts`` [s] (the CAD chain's grid,
    edge cycles already removed), ``rpm`` the engine speed.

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


def pressure_errors(theta_deg, p_est, p_ref, windows=None, tdc_deg: float = 360.0, valid=None) -> dict:
    """Errors of a pressure estimate against a reference trace (§5.4–5.5 tables).

    ``theta_deg`` (N,) engine crank angle [deg]; ``p_est``, ``p_ref`` [Pa] (N,); ``tdc_deg`` the
    cylinder's firing TDC [deg] (360 for cylinder 6: the windows are the thesis's, shifted by
    ``tdc_deg − 360`` for other cylinders); ``valid`` (bool, N) excludes masked samples.
    Returns ``rmse_<window>_pa`` [Pa], ``rmse_<window>_pct`` (% of the reference peak),
    ``nrmse_<window>`` (RMSE / RMS of the reference in the window, dimensionless),
    ``n_<window>`` samples used, ``p_max_est_pa``, ``p_max_ref_pa``, ``p_max_error_pa`` [Pa] (est − ref),
    ``theta_max_est_deg``, ``theta_max_ref_deg`` (deg after firing TDC) and
    ``theta_max_error_deg``.
    """
    windows = PRESSURE_WINDOWS if windows is None else windows
    th = np.asarray(theta_deg, float)
    pe, pr = np.asarray(p_est, float), np.asarray(p_ref, float)
    if pe.shape != th.shape or pr.shape != th.shape:
        raise VsensorError(f"shapes differ: theta {th.shape}, estimate {pe.shape}, reference {pr.shape}")
    ok = np.ones(th.shape, bool) if valid is None else np.asarray(valid, bool)
    out = {}
    pm_ref, loc_ref = combustion_peak(pr, th, tdc_deg)
    pm_est, loc_est = combustion_peak(pe, th, tdc_deg, valid=ok)
    for name, win in windows.items():
        w = shifted_window_mask(th, win, tdc_deg) & ok
        rmse = float(np.sqrt(np.mean((pe[w] - pr[w]) ** 2))) if np.any(w) else float("nan")
        out[f"rmse_{name}_pa"] = rmse
        out[f"rmse_{name}_pct"] = 100.0 * rmse / pm_ref
        out[f"nrmse_{name}"] = rmse / float(np.sqrt(np.mean(pr[w] ** 2))) if np.any(w) else float("nan")
        out[f"n_{name}"] = int(np.count_nonzero(w))
    out.update(p_max_est_pa=pm_est, p_max_ref_pa=pm_ref, p_max_error_pa=pm_est - pm_ref,
               theta_max_est_deg=loc_est, theta_max_ref_deg=loc_ref, theta_max_error_deg=loc_est - loc_ref)
    return out


def separation_errors(theta_deg, t_est, t_true, tdc_deg: float, exclude_deg: float = 10.0,
                      span_deg=(-180.0, 180.0)) -> dict:
    """Errors of a separated gas torque [N m] against the true one, on the cylinder's own
    angles ``span_deg`` (default its compression and expansion) outside ±``exclude_deg`` of
    its firing TDC: ``rmse_nm``, ``max_abs_nm`` [N m], ``rmse_pct`` (% of max abs(T_true)),
    ``peak_est_nm``, ``peak_true_nm`` [N m], ``theta_peak_est_deg``, ``theta_peak_true_deg`` (deg aTDC)."""

    phi = own_angle_deg(theta_deg, tdc_deg)
    te, tt = np.asarray(t_est, float), np.asarray(t_true, float)
    w = (phi >= span_deg[0]) & (phi <= span_deg[1]) & (np.abs(phi) > exclude_deg)
    err = te[w] - tt[w]
    scale = float(np.max(np.abs(tt[w])))
    ie, it = int(np.argmax(np.where(w, te, -np.inf))), int(np.argmax(np.where(w, tt, -np.inf)))
    return {"rmse_nm": float(np.sqrt(np.mean(err**2))), "max_abs_nm": float(np.max(np.abs(err))),
            "rmse_pct": 100.0 * float(np.sqrt(np.mean(err**2))) / scale,
            "peak_est_nm": float(te[ie]), "peak_true_nm": float(tt[it]),
            "theta_peak_est_deg": float(phi[ie]), "theta_peak_true_deg": float(phi[it])}


def combustion_errors(theta_deg, p_est, p_ref, spec, tdc_deg: float) -> dict:
    """Combustion-metric errors of an estimate against a reference trace (issue 9).

    Both traces [Pa] on ``theta_deg`` [deg] (one 720° cycle, the cylinder's firing TDC at
    ``tdc_deg``) go through the same analysis (:func:`vsensor.analysis.combustion_metrics`).
    Returns ``imep_error_pct`` (% of the reference net IMEP), ``imep_error_bar`` [bar],
    ``imep_gross_error_pct``, ``imep_gross_error_bar``, ``ca10_error_deg``,
    ``ca50_error_deg``, ``ca90_error_deg``, ``burn_duration_error_deg`` [deg],
    ``p_max_error_pct`` (% of the reference peak), ``theta_max_error_deg`` [deg],
    ``rmse_pct`` (RMSE over own angle −60…+120°, % of the reference peak), the reference
    and estimated metrics (``ref``, ``est``), and ``null_reasons``: for every error that
    could not be computed (None), why. No NaN anywhere (JSON-safe).
    """
    from vsensor.analysis import HEAT_RELEASE_WINDOW_DEG, combustion_metrics

    th = np.asarray(theta_deg, float)
    pe, pr = np.asarray(p_est, float), np.asarray(p_ref, float)
    me = combustion_metrics(pe, th, spec, tdc_deg)
    mr = combustion_metrics(pr, th, spec, tdc_deg)
    out, why = {}, {}

    def put(key, val, reason):
        if val is None or not np.isfinite(val):
            out[key] = None
            why[key] = reason
        else:
            out[key] = float(val)

    def rel(a, b):
        return 100.0 * (a / b - 1.0) if b not in (0.0,) and np.isfinite(a) and np.isfinite(b) else float("nan")

    put("imep_error_pct", rel(me["imep_net_pa"], mr["imep_net_pa"]), "reference net IMEP is zero")
    put("imep_error_bar", (me["imep_net_pa"] - mr["imep_net_pa"]) / 1e5, "not finite")
    put("imep_gross_error_pct", rel(me["imep_gross_pa"], mr["imep_gross_pa"]), "reference gross IMEP is zero")
    put("imep_gross_error_bar", (me["imep_gross_pa"] - mr["imep_gross_pa"]) / 1e5, "not finite")
    for k in ("ca10", "ca50", "ca90"):
        put(f"{k}_error_deg", me[f"{k}_deg"] - mr[f"{k}_deg"],
            "no apparent heat release in the estimate or the reference (motored or unburned trace)")
    put("burn_duration_error_deg", me["burn_duration_deg"] - mr["burn_duration_deg"],
        "no apparent heat release in the estimate or the reference")
    put("p_max_error_pct", rel(me["p_max_pa"], mr["p_max_pa"]), "reference peak is zero")
    put("theta_max_error_deg", me["theta_max_deg"] - mr["theta_max_deg"], "not finite")
    phi = own_angle_deg(th, tdc_deg)
    w = (phi >= HEAT_RELEASE_WINDOW_DEG[0]) & (phi <= HEAT_RELEASE_WINDOW_DEG[1])
    put("rmse_pct", 100.0 * np.sqrt(np.mean((pe[w] - pr[w]) ** 2)) / mr["p_max_pa"] if np.any(w) else float("nan"),
        "no sample in the -60...+120 deg window")
    clean = lambda d: {k: (float(v) if np.isfinite(v) else None) for k, v in d.items()}  # noqa: E731
    out["est"], out["ref"] = clean(me), clean(mr)
    out["null_reasons"] = why
    return out
