"""Per-cycle truth and errors: the true IMEP and combustion metrics of every firing from a
truth file's pressures — or the measured ones from a recording's pegged transducer traces
(:func:`measured_cycle_metrics`) — and the per-cycle estimate's errors against them (IMEP
and peak pressure in %, CA50 and the peak's location in deg), with the misfire and
imbalance summaries. Metrics may read the truth; estimators never do."""

from __future__ import annotations

import time

import numpy as np
from tqdm.auto import tqdm

from vsensor.estimators.combustion import METRIC_KEYS, PressureSettings, make_grid, metrics_batch
from vsensor.io.bench import load_bench, load_truth, truth_path_for
from vsensor.pipeline.batch import per_cycle_bench
from vsensor.pipeline.bench import estimate_bench
from vsensor.signals.channels import pegged_pressure

__all__ = ["true_cycle_imep", "true_cycle_metrics", "measured_cycle_metrics", "per_cycle_errors", "cycle_metric_errors", "flat_metric_errors",
           "per_cycle_accuracy_map", "PER_CYCLE_TARGETS", "per_cycle_target_summary",
           "detection_summary", "imbalance_summary"]


def true_cycle_imep(truth, spec, metrics: dict | None = None) -> dict:
    """{cylinder: {cycle: net IMEP [Pa]}} of every firing whose whole cycle (own angle
    −360…360°, firing TDC at tdc + 720·cycle) lies inside the truth's pressure record, from
    :func:`true_cycle_metrics` (``metrics``: its result for the record's cycles, if already
    computed)."""
    tm = true_cycle_metrics(truth, spec) if metrics is None else metrics
    v = tm["imep_net_pa"]
    return {k + 1: {int(c): float(v[k, j]) for j, c in enumerate(tm["cycles"]) if np.isfinite(v[k, j])}
            for k in range(spec.n_cyl)}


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
    ``cycles`` (default every cycle that may lie inside the record, −1 … last + 1); NaN where
    the firing's cycle is not inside the truth's pressure record. Also ``"cycles"``: the
    cycles.

    Computed in one batch by :func:`vsensor.estimators.combustion.metrics_batch` (the same
    definitions and discretisation, checked in the tests) on the truth's own grid."""
    return _cycle_metrics(truth.pressure_angle_deg, {k + 1: row for k, row in enumerate(truth.pressures)},
                          spec, cycles)


def measured_cycle_metrics(bench, spec=None, cycles=None) -> dict:
    """{key: (n_cyl, N) array} of the combustion metrics of every *measured* firing: each
    instrumented cylinder's recorded trace pegged cycle by cycle to the intake pressure
    (:func:`vsensor.signals.channels.pegged_pressure`), analysed as
    :func:`true_cycle_metrics` analyses the truth; NaN rows for the cylinders without a
    transducer. Also ``"cycles"`` and ``"cylinders"`` (the instrumented ones).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (its pressure channels, intake pressure and crank grid).
    spec : vsensor.spec.EngineSpec, optional
        The engine (firing TDCs, geometry); default ``bench.spec``.
    cycles : array_like of int, optional
        The engine cycles [-] (default every cycle that may lie inside the record).

    Returns
    -------
    dict
        Metric key (``METRIC_KEYS``: Pa, deg, J) → (n_cyl, N) array; ``"cycles"`` (N,) and
        ``"cylinders"`` (list of int).
    """
    spec = spec or bench.spec
    rows = {int(c): pegged_pressure(bench, int(c), spec) for c in sorted(int(k) for k in bench.pressure)}
    out = _cycle_metrics(bench.pressure_angle_deg, rows, spec, cycles)
    out["cylinders"] = sorted(rows)
    return out


def _cycle_metrics(angle_deg, rows: dict, spec, cycles=None) -> dict:
    """The per-firing metrics of the traces ``rows`` {cylinder: trace [Pa]} on ``angle_deg``."""
    a = np.asarray(angle_deg, float)
    step = float(a[1] - a[0])
    m = int(round(720.0 / step))
    if cycles is None:
        cycles = np.arange(-1, int(a[-1] // 720.0) + 2)
    cycles = np.asarray(cycles, int)
    grid = make_grid(spec, PressureSettings(step_deg=step))
    out = {k: np.full((spec.n_cyl, cycles.size), np.nan) for k in METRIC_KEYS}
    traces, where = [], []
    for cyl, trace in rows.items():
        k = int(cyl) - 1
        tdc = float(spec.tdc_deg[k])
        for jj, j in enumerate(cycles):
            i0 = int(round((tdc + 720.0 * j - 360.0 - a[0]) / step))
            if i0 < 0 or i0 + m > a.size:
                continue
            traces.append(np.asarray(trace[i0:i0 + m], float))
            where.append((k, jj))
    if traces:
        mb = metrics_batch(np.array(traces), grid, spec)
        kk, jj = np.array(where).T
        for key in METRIC_KEYS:
            out[key][kk, jj] = mb[key]
    out["cycles"] = cycles
    return out


def cycle_metric_errors(est: dict, true: dict, keys=("imep_net_pa", "ca50_deg", "p_max_pa", "theta_max_deg")) -> dict:
    """Per-cylinder errors of per-cycle metrics ``est`` {key: (n_cyl, N)} against ``true``
    (same shape, :func:`true_cycle_metrics` of the same cycles): ``{cyl: {key: {"n",
    "rms", "max", "bias" (mean error), "dev_rms" (rms error of the deviations from each
    series' own mean: how well the cycle-to-cycle variation is followed), "corr" (of those
    deviations), and for pressures and IMEP the same in % of the true mean ("rms_pct",
    "max_pct", "bias_pct", "dev_rms_pct")}}}`` plus, for IMEP, ``"cov_est_pct"``,
    ``"cov_true_pct"``, ``"cov_error_pp"``. Angles in deg, pressures in Pa."""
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
                 "bias": float(np.mean(err)), "dev_rms": float(np.sqrt(np.mean((de - dt) ** 2))),
                 "corr": float(np.sum(de * dt) / den) if den > 0 else float("nan")}
            if not key.endswith("_deg"):
                for q in ("rms", "max", "bias", "dev_rms"):
                    r[f"{q}_pct"] = 100 * r[q] / abs(float(np.mean(t)))
            if key == "imep_net_pa":
                ce, ct = float(np.std(e, ddof=1) / np.mean(e)), float(np.std(t, ddof=1) / np.mean(t))
                r.update(cov_est_pct=100 * ce, cov_true_pct=100 * ct, cov_error_pp=100 * (ce - ct))
            row[key] = r
        out[k + 1] = row
    return out


def flat_metric_errors(est: dict, truth, spec, metrics: dict | None = None) -> dict:
    """Per-cylinder errors of an estimate file's per-cycle CA50, peak pressure and location
    (``percycle_*`` arrays) against the truth: ``{cyl: {"ca50_rms_deg", "ca50_max_deg",
    "p_max_rms_pct", "p_max_max_pct", "theta_max_rms_deg", "theta_max_max_deg"}}``
    (``metrics``: :func:`true_cycle_metrics` of the truth, if already computed)."""
    cyl = np.asarray(est["percycle_cylinder"], int)
    cyc = np.asarray(est["percycle_cycle"], int)
    cycles = np.unique(cyc)
    full = true_cycle_metrics(truth, spec) if metrics is None else metrics
    full = {k: v for k, v in full.items() if k != "cylinders"}
    where = {int(c): j for j, c in enumerate(full["cycles"])}
    nan = np.full(spec.n_cyl, np.nan)  # a cycle outside the truth's record has no true value
    tm = {k: np.stack([v[:, where[c]] if c in where else nan for c in cycles], axis=1)
          for k, v in full.items() if k != "cycles"}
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


#: The book's per-cycle targets (optical disk, 800–1900 RPM, worst cylinder): the
#: :func:`per_cycle_accuracy_map` key, the limit and its unit.
PER_CYCLE_TARGETS = (
    ("per-cycle IMEP error (rms)", "imep_rms_pct", 3.0, "%"),
    ("per-cycle CA50 error (rms)", "ca50_rms_deg", 1.5, "deg"),
    ("COV of IMEP error", "cov_error_pp", 1.0, "pp"),
)


def per_cycle_accuracy_map(paths, transducers=False, wheel: str | None = "optical", engine=None,
                           cycle_options=None, progress: bool = True) -> list[dict]:
    """Per-cycle accuracy of every cylinder at every working point.

    For each bench file: the combustion fit (:func:`vsensor.pipeline.bench.estimate_bench`,
    ``method="combustion"``; ``transducers`` whether the recorded cylinders' pressures enter
    it, or a tuple of both choices: each point's files are then read once) and the per-cycle inversion with misfire detection
    (:func:`vsensor.pipeline.batch.per_cycle_bench`), scored against the truth file beside
    it (:func:`true_cycle_metrics`). One row per (working point, variant, cylinder): ``rpm``,
    ``load``, ``cylinder``, ``transducers``, ``n`` firings; per metric (``imep`` [%], ``ca50`` [deg],
    ``p_max`` [%], ``theta_max`` [deg]) the rms error ``<m>_rms_*``, the mean error
    ``<m>_bias_*``, the rms error of the cycle-to-cycle deviations ``<m>_dev_rms_*`` and
    their correlation ``<m>_corr``; ``cov_est_pct``, ``cov_true_pct``, ``cov_error_pp``;
    ``misfires`` the firings flagged (none are injected in the grid: false alarms);
    ``time_fit_s``, ``time_cycles_s`` the wall times [s] of the point's mean fit and of its
    per-cycle inversion, ``n_cycles`` the cycles inverted."""
    rows = []
    units = {"imep_net_pa": ("imep", "pct"), "ca50_deg": ("ca50", "deg"), "p_max_pa": ("p_max", "pct"),
             "theta_max_deg": ("theta_max", "deg")}
    variants = tuple(transducers) if isinstance(transducers, (tuple, list)) else (bool(transducers),)
    for path in tqdm(list(paths), desc="working points", disable=not progress):
        bench = load_bench(path)
        truth = load_truth(truth_path_for(path))
        true_all = None
        for tr in variants:
            t0 = time.perf_counter()
            base = estimate_bench(bench, method="combustion", wheel=wheel, transducers=tr, engine=engine)
            t1 = time.perf_counter()
            pcb = per_cycle_bench(bench, base=base, wheel=wheel, cycle_options=cycle_options, engine=engine)
            t2 = time.perf_counter()
            cc = pcb.combustion
            if true_all is None or not np.array_equal(true_all["cycles"], cc.cycles):
                true_all = true_cycle_metrics(truth, bench.spec, cc.cycles)
            err = cycle_metric_errors(cc.metrics, true_all)
            flags = pcb.misfires["events"]
            for cyl, e in err.items():
                row = {"rpm": bench.rpm, "load": bench.load, "cylinder": cyl, "transducers": bool(tr),
                       "n": e["imep_net_pa"]["n"], "misfires": sum(1 for c, _ in flags if c == cyl),
                       "time_fit_s": t1 - t0, "time_cycles_s": t2 - t1, "n_cycles": int(cc.cycles.size)}
                for key, (name, unit) in units.items():
                    if key not in e:
                        continue
                    suf = "pct" if unit == "pct" else "deg"
                    for q in ("rms", "bias", "dev_rms"):
                        row[f"{name}_{q}_{suf}"] = float(e[key][f"{q}_pct"] if unit == "pct" else e[key][q])
                    row[f"{name}_corr"] = float(e[key]["corr"])
                for q in ("cov_est_pct", "cov_true_pct", "cov_error_pp"):
                    row[q] = float(e["imep_net_pa"][q])
                rows.append(row)
    return rows


def per_cycle_target_summary(rows, targets=PER_CYCLE_TARGETS) -> list[dict]:
    """Per target: the worst cylinder's figure at every working point of
    :func:`per_cycle_accuracy_map` rows, summarised as ``median`` and ``max`` over the
    points, ``points_met`` / ``points`` within the ``limit``."""
    out = []
    for name, key, limit, unit in targets:
        worst: dict = {}
        for r in rows:
            v = r.get(key)
            if v is None or not np.isfinite(v):
                continue
            k = (r["rpm"], r["load"])
            worst[k] = max(worst.get(k, 0.0), abs(float(v)))
        v = np.array(list(worst.values()))
        out.append({"target": name, "key": key, "limit": limit, "unit": unit, "points": int(v.size),
                    "points_met": int(np.sum(v <= limit)), "median": float(np.median(v)) if v.size else float("nan"),
                    "max": float(np.max(v)) if v.size else float("nan")})
    return out


def detection_summary(pcb, truth) -> dict:
    """Misfire detection of a :class:`vsensor.pipeline.batch.PerCycleBench` against the
    misfires the test cell injected (``truth.meta["faults"]``): ``{"injected": [(cyl,
    cycle) …] inside the reported firings, "found": […], "missed": […], "false_alarms": […],
    "firings": n}``."""
    res = pcb.result
    reported = set(zip((int(c) for c in res.cylinder), (int(j) for j in res.cycle)))
    injected = {tuple(int(x) for x in m) for m in (truth.meta.get("faults") or {}).get("misfires", [])}
    injected &= reported
    found = {tuple(m) for m in pcb.misfires["events"]}
    return {"injected": sorted(injected), "found": sorted(found), "missed": sorted(injected - found),
            "false_alarms": sorted(found - injected), "firings": len(reported)}


def imbalance_summary(pcb, truth, spec) -> dict:
    """Imbalance detection against the truth: per cylinder the estimated deviation of its
    median per-cycle IMEP from the engine median (:func:`vsensor.estimators.misfire.detect_imbalance`)
    beside the true one, the fuel imbalance the test cell injected, and the flags:
    ``{cyl: {"estimated", "true", "injected", "flagged"}}`` (fractions)."""
    ti = true_cycle_imep(truth, spec)
    level = {c: float(np.median(list(v.values()))) for c, v in ti.items() if v}
    ref = float(np.median(list(level.values())))
    inj = {int(k): float(v) for k, v in ((truth.meta.get("faults") or {}).get("imbalance") or {}).items()}
    est = pcb.imbalance
    return {c: {"estimated": float(est["deviation"].get(c, float("nan"))), "true": level[c] / ref - 1.0,
                "injected": inj.get(c, 0.0), "flagged": c in est["cylinders"]} for c in sorted(level)}
