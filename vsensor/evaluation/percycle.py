"""Per-cycle truth and errors (issue 12): the true IMEP of every firing from a truth file's
pressures, and the per-cycle estimate's errors against it. Metrics may read the truth."""

from __future__ import annotations

import numpy as np

from vsensor.analysis import combustion_metrics, imep

__all__ = ["true_cycle_imep", "true_cycle_metrics", "per_cycle_errors", "cycle_metric_errors", "flat_metric_errors"]


def true_cycle_imep(truth, spec) -> dict:
    """{cylinder: {cycle: net IMEP [Pa]}} of every firing whose whole cycle (own angle
    −360…360°, firing TDC at tdc + 720·cycle) lies inside the truth's pressure record."""
    a = np.asarray(truth.pressure_angle_deg, float)
    step = float(a[1] - a[0])
    m = int(round(720.0 / step))
    out = {}
    for k in range(spec.n_cyl):
        tdc = float(spec.tdc_deg[k])
        res = {}
        for j in range(-1, int(a[-1] // 720.0) + 2):
            i0 = int(round((tdc + 720.0 * j - 360.0 - a[0]) / step))
            if i0 < 0 or i0 + m > a.size:
                continue
            res[j] = float(imep(np.asarray(truth.pressures[k, i0:i0 + m], float), a[i0:i0 + m], spec,
                                tdc_deg=tdc + 720.0 * j))
        out[k + 1] = res
    return out


def per_cycle_errors(cylinders, cycles, imep_pa, truth_imep: dict) -> dict:
    """Per-cylinder errors of per-cycle IMEP estimates against :func:`true_cycle_imep`:
    ``{cyl: {"n", "rms_pct", "max_pct" (of the true mean IMEP), "rms_bar", "cov_est_pct",
    "cov_true_pct", "cov_error_pp"}}`` over the firings present in both."""
    out = {}
    cyl = np.asarray(cylinders)
    for c in sorted(set(int(x) for x in cyl)):
        sel = np.flatnonzero(cyl == c)
        pairs = [(float(imep_pa[i]), truth_imep[c][int(cycles[i])]) for i in sel if int(cycles[i]) in truth_imep[c]]
        if len(pairs) < 2:
            continue
        e, t = np.array(pairs).T
        mean_t = float(np.mean(t))
        err = e - t
        cov_e = float(np.std(e, ddof=1) / np.mean(e))
        cov_t = float(np.std(t, ddof=1) / mean_t)
        out[c] = {"n": len(pairs), "rms_pct": float(100 * np.sqrt(np.mean(err**2)) / abs(mean_t)),
                  "max_pct": float(100 * np.max(np.abs(err)) / abs(mean_t)),
                  "rms_bar": float(np.sqrt(np.mean(err**2)) / 1e5),
                  "cov_est_pct": 100 * cov_e, "cov_true_pct": 100 * cov_t, "cov_error_pp": 100 * (cov_e - cov_t)}
    return out


def true_cycle_metrics(truth, spec, cycles=None) -> dict:
    """{key: (n_cyl, N) array} of :func:`vsensor.analysis.combustion_metrics` of every true
    firing (cylinder k's firing j at tdc_k + 720 j, own angle −360…360°) for the engine
    ``cycles`` (default every cycle inside the record); NaN where the firing's cycle is not
    inside the truth's pressure record. Also ``"cycles"``: the cycles."""
    a = np.asarray(truth.pressure_angle_deg, float)
    step = float(a[1] - a[0])
    m = int(round(720.0 / step))
    if cycles is None:
        cycles = np.arange(0, int(a[-1] // 720.0) + 1)
    cycles = np.asarray(cycles, int)
    out = {}
    for k in range(spec.n_cyl):
        tdc = float(spec.tdc_deg[k])
        for jj, j in enumerate(cycles):
            i0 = int(round((tdc + 720.0 * j - 360.0 - a[0]) / step))
            if i0 < 0 or i0 + m > a.size:
                continue
            met = combustion_metrics(np.asarray(truth.pressures[k, i0:i0 + m], float), a[i0:i0 + m], spec,
                                     tdc_deg=tdc + 720.0 * j)
            for key, v in met.items():
                out.setdefault(key, np.full((spec.n_cyl, cycles.size), np.nan))[k, jj] = v
    out["cycles"] = cycles
    return out


def cycle_metric_errors(est: dict, true: dict, keys=("imep_net_pa", "ca50_deg", "p_max_pa", "theta_max_deg")) -> dict:
    """Per-cylinder errors of per-cycle metrics ``est`` {key: (n_cyl, N)} against ``true``
    (same shape, :func:`true_cycle_metrics` of the same cycles): ``{cyl: {key: {"n",
    "rms", "max", "rms_pct", "max_pct" (of the true mean, pressures and IMEP only),
    "corr" (of the deviations from each series' mean)}}}`` plus, for IMEP,
    ``"cov_est_pct"``, ``"cov_true_pct"``, ``"cov_error_pp"``. Angles in deg, pressures in Pa."""
    out = {}
    n_cyl = est[keys[0]].shape[0]
    for k in range(n_cyl):
        row = {}
        for key in keys:
            e, t = np.asarray(est[key][k], float), np.asarray(true[key][k], float)
            ok = np.isfinite(e) & np.isfinite(t)
            if ok.sum() < 3:
                continue
            e, t = e[ok], t[ok]
            err = e - t
            de, dt = e - e.mean(), t - t.mean()
            den = float(np.sqrt(np.sum(de**2) * np.sum(dt**2)))
            r = {"n": int(ok.sum()), "rms": float(np.sqrt(np.mean(err**2))), "max": float(np.max(np.abs(err))),
                 "corr": float(np.sum(de * dt) / den) if den > 0 else float("nan")}
            if not key.endswith("_deg"):
                r["rms_pct"] = 100 * r["rms"] / abs(float(np.mean(t)))
                r["max_pct"] = 100 * r["max"] / abs(float(np.mean(t)))
            if key == "imep_net_pa":
                ce, ct = float(np.std(e, ddof=1) / np.mean(e)), float(np.std(t, ddof=1) / np.mean(t))
                r.update(cov_est_pct=100 * ce, cov_true_pct=100 * ct, cov_error_pp=100 * (ce - ct))
            row[key] = r
        out[k + 1] = row
    return out


def flat_metric_errors(est: dict, truth, spec) -> dict:
    """Per-cylinder errors of an estimate file's per-cycle CA50, peak pressure and location
    (``percycle_*`` arrays) against the truth: ``{cyl: {"ca50_rms_deg", "ca50_max_deg",
    "p_max_rms_pct", "p_max_max_pct", "theta_max_rms_deg", "theta_max_max_deg"}}``."""
    cyl = np.asarray(est["percycle_cylinder"], int)
    cyc = np.asarray(est["percycle_cycle"], int)
    cycles = np.unique(cyc)
    tm = true_cycle_metrics(truth, spec, cycles)
    col = np.searchsorted(cycles, cyc)
    e = {}
    for key in ("ca50_deg", "p_max_pa", "theta_max_deg", "imep_net_pa"):
        src = "percycle_imep_pa" if key == "imep_net_pa" else f"percycle_{key}"
        a = np.full((spec.n_cyl, cycles.size), np.nan)
        a[cyl - 1, col] = np.asarray(est[src], float)
        e[key] = a
    err = cycle_metric_errors(e, tm)
    out = {}
    for c, row in err.items():
        r = {}
        if "ca50_deg" in row:
            r.update(ca50_rms_deg=row["ca50_deg"]["rms"], ca50_max_deg=row["ca50_deg"]["max"],
                     ca50_corr=row["ca50_deg"]["corr"])
        if "p_max_pa" in row:
            r.update(p_max_rms_pct=row["p_max_pa"]["rms_pct"], p_max_max_pct=row["p_max_pa"]["max_pct"])
        if "theta_max_deg" in row:
            r.update(theta_max_rms_deg=row["theta_max_deg"]["rms"], theta_max_max_deg=row["theta_max_deg"]["max"])
        if "imep_net_pa" in row:
            r["imep_corr"] = row["imep_net_pa"]["corr"]
        out[c] = r
    return out
