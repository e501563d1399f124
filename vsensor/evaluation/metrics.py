"""Error metrics of the book's pressure tables (thesis §5.4–5.5): pressure-estimate errors
per window, torque-separation errors and combustion-metric errors, each against a
reference trace (the truth file's, here; estimators never see it).

The torque errors per firing window and the frequency of their oscillation (Tables
5.1–5.7) moved to :mod:`vsensor.analysis` (:func:`~vsensor.analysis.window_errors`,
:func:`~vsensor.analysis.oscillation_frequency`), where the pipeline may use them; the old
names here still work for one release and warn (``DeprecationWarning``).

Pressures in Pa, torques in N m, crank angles in deg."""

from __future__ import annotations

import warnings

import numpy as np

from vsensor import analysis
from vsensor.analysis import HEAT_RELEASE_WINDOW_DEG, combustion_metrics, combustion_peak
from vsensor.conventions import (
    PRESSURE_WINDOWS,
    own_angle_deg,
    shifted_window_mask,
)
from vsensor.errors import VsensorError


# The torque-error metrics of Tables 5.1–5.7 live in the analysis layer
# (:func:`vsensor.analysis.window_errors`, :func:`vsensor.analysis.oscillation_frequency`)
# so that the pipeline may use them; this module forwards them for one release.
_MOVED_TO_ANALYSIS = ("window_errors", "oscillation_frequency")


def __getattr__(name):
    if name in _MOVED_TO_ANALYSIS:
        warnings.warn(f"vsensor.evaluation.metrics.{name} moved to vsensor.analysis.{name}; import it from "
                      "there (the old path goes away in the next release)", DeprecationWarning, stacklevel=2)
        return getattr(analysis, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    angles ``span_deg`` (default its compression and expansion) outside ± ``exclude_deg`` of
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
    """Combustion-metric errors of an estimate against a reference trace.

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
