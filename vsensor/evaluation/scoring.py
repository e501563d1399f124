"""Scoring of pressure estimates against the measured and the true pressures (beyond the
thesis's single working point, §5.5).

* :func:`score_estimate` — one estimate file against its bench file's transducers and, for a
  synthetic file, the truth beside it (``vsensor score``);
* :func:`accuracy_map`, :func:`combustion_accuracy_map` — an estimator run on every working
  point of a grid and scored against the truth (the book's accuracy maps), the method of
  every row taken from the result (``BenchEstimate.method``), never guessed;
* :func:`accuracy_grid`, :func:`worst_cylinder`, :func:`target_summary` — those rows
  arranged as speed × load arrays and summarised against :data:`COMBUSTION_TARGETS`;
* :func:`oracle_pressures`, :func:`true_cycle_averages` — the truth as an oracle input and as
  cycle-averaged references for the book's comparisons.

Metrics may read the truth; the estimators they run open the bench file only.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from vsensor.analysis import imep
from vsensor.conventions import cycle_average
from vsensor.errors import DataError, VsensorError
from vsensor.evaluation.metrics import combustion_errors, pressure_errors
from vsensor.evaluation.percycle import (
    flat_metric_errors,
    measured_cycle_metrics,
    per_cycle_errors,
    true_cycle_imep,
    true_cycle_metrics,
)
from vsensor.io.bench import load_bench, load_truth, truth_path_for
from vsensor.io.estimate import load_estimate
from vsensor.pipeline.bench import estimate_bench
from vsensor.signals.channels import bench_cycle_channels


def oracle_pressures(bench):
    """The test cell's true pressures of all cylinders (n_cyl, N) [Pa] on the bench's 0.1°
    grid, from the truth file beside the bench file — **oracle** input for the "own
    pressure" variant of T_rbm / T_dcm (impossible on a real bench, which records only
    cylinders 1 and 6). Metrics may read truth; estimators never call this."""

    if not bench.path:
        raise VsensorError("oracle_pressures needs a bench loaded from a file (bench.path)")
    return np.asarray(load_truth(truth_path_for(bench.path)).pressures, float)


def score_estimate(bench_path, estimate_path) -> dict:
    """Compare an estimate file (``vsensor estimate``) with the bench file's measured
    pressures (cylinders with a transducer, pegged, cycle-averaged) and, if the bench file
    has a truth file next to it, with the true pressures of every estimated cylinder.

    Returns ``{"bench": path, "estimate": path, "truth": path | None, "method": ...,
    "cylinders": {N: {"measured": errors | None, "truth": errors | None,
    "null_reasons": {...}}}}`` and, for a ``--per-cycle`` estimate, ``"per_cycle"`` (against
    the truth) and ``"per_cycle_measured"`` (against each instrumented cylinder's recorded
    trace pegged cycle by cycle, :func:`~vsensor.evaluation.percycle.measured_cycle_metrics`):
    ``{N: {"n", "rms_pct", "max_pct", "cov_est_pct", "cov_true_pct", … "ca50_rms_deg",
    "p_max_rms_pct", "theta_max_rms_deg", "imep_corr", "ca50_corr"}}`` (the reference's COV
    under ``cov_true_pct``); ``errors`` merges :func:`~vsensor.evaluation.metrics.pressure_errors`
    (pressures in Pa, angles in deg) and, under ``"combustion"``,
    :func:`~vsensor.evaluation.metrics.combustion_errors` (IMEP in % and bar, CA10/50/90,
    burn duration, Pmax in %, its location, RMSE −60…+120° in % of the reference peak);
    a None says why in ``null_reasons``.
    """


    bench = load_bench(bench_path)
    est = load_estimate(estimate_path)
    spec = bench.spec
    grid = est["theta_deg"]
    ch = bench_cycle_channels(bench, grid)
    tpath = truth_path_for(bench_path)
    truth = load_truth(tpath) if Path(tpath).exists() else None
    out = {"bench": str(bench_path), "estimate": str(estimate_path), "truth": str(tpath) if truth else None,
           "method": est["meta"].get("method"), "cylinders": {}}
    for cyl in est["cylinders"]:
        if not 1 <= cyl <= spec.n_cyl:
            raise DataError(estimate_path, "meta", f"cylinder {cyl} does not exist on the "
                                                   f"{spec.n_cyl}-cylinder engine of {bench_path}")
        tdc = spec.tdc_deg[cyl - 1]
        p_est, valid = est[f"pressure_pa_cyl{cyl}"], est[f"valid_cyl{cyl}"]
        res = {"measured": None, "truth": None, "null_reasons": {}}
        if cyl in ch.pressure:
            res["measured"] = pressure_errors(grid, p_est, ch.pressure[cyl], tdc_deg=tdc, valid=valid)
            res["measured"]["combustion"] = combustion_errors(grid, p_est, ch.pressure[cyl], spec, tdc)
        else:
            res["null_reasons"]["measured"] = f"cylinder {cyl} has no pressure transducer in this bench file"
        if truth is not None:
            p_true, _ = cycle_average(truth.pressures[cyl - 1], truth.pressure_angle_deg, grid)
            res["truth"] = pressure_errors(grid, p_est, p_true, tdc_deg=tdc, valid=valid)
            res["truth"]["combustion"] = combustion_errors(grid, p_est, p_true, spec, tdc)
        else:
            res["null_reasons"]["truth"] = "no truth file beside the bench file"
        out["cylinders"][cyl] = res
    if "percycle_imep_pa" in est:
        bad = sorted({int(c) for c in est["percycle_cylinder"]} - set(range(1, spec.n_cyl + 1)))
        if bad:
            raise DataError(estimate_path, "percycle_cylinder", f"cylinder {bad[0]} does not exist on the "
                                                                f"{spec.n_cyl}-cylinder engine of {bench_path}")
    if truth is not None and "percycle_imep_pa" in est:  # per-cycle errors
        out["per_cycle"] = _per_cycle_against(est, true_cycle_metrics(truth, spec), spec)
    if bench.pressure and "percycle_imep_pa" in est:  # … and against the measured, pegged traces
        mm = measured_cycle_metrics(bench, spec)
        per = _per_cycle_against(est, mm, spec)
        out["per_cycle_measured"] = {c: e for c, e in per.items() if c in mm["cylinders"]}
    return out


def _per_cycle_against(est: dict, metrics: dict, spec) -> dict:
    """Per-cycle errors of an estimate file's ``percycle_*`` arrays against per-firing
    reference ``metrics`` (:func:`true_cycle_metrics` or :func:`measured_cycle_metrics`):
    IMEP (:func:`per_cycle_errors`) and, on the combustion path, CA50, Pmax and its location
    (:func:`flat_metric_errors`)."""
    out = per_cycle_errors(est["percycle_cylinder"], est["percycle_cycle"], est["percycle_imep_pa"],
                           true_cycle_imep(None, spec, metrics))
    if "percycle_ca50_deg" in est:  # the combustion path: CA50, peak pressure and location too
        for c, e in flat_metric_errors(est, None, spec, metrics).items():
            out.setdefault(c, {}).update(e)
    return out


def true_cycle_averages(truth, grid_deg):
    """The truth file's cylinder pressures [Pa] and gas torques [N m], cycle-averaged onto
    ``grid_deg`` [deg] (first and last cycles dropped, as the estimates are): a pair of
    (n_cyl, N) arrays. For the book's comparisons only (metrics may read the truth)."""

    a = np.asarray(truth.pressure_angle_deg, float)
    p = np.array([cycle_average(row, a, grid_deg)[0] for row in truth.pressures])
    t = np.array([cycle_average(row, a, grid_deg)[0] for row in truth.gas_torque])
    return p, t


# ---------------------------------------------------------------- accuracy over the grid (beyond the thesis)
def accuracy_map(paths, cylinders=None, method: str = "rts", others=None, wheel: str = "optical",
                 progress: bool = True, crankshaft: str | None = None) -> list[dict]:
    """Pressure-estimate accuracy of every cylinder at every working point (beyond §5.5).

    Runs the chapter-5 pipeline (:func:`vsensor.pipeline.bench.estimate_bench`: CAD torque →
    separation Eq. (5.3) → ``method``) on each bench file in ``paths`` — the estimator opens
    the bench file only — and scores it against the truth file beside it (metrics may read
    the truth). One row per (working point, cylinder): ``rpm``, ``load``, ``cylinder``,
    ``nrmse_compression``, ``nrmse_expansion`` (dimensionless, windows of Table-5 type shifted
    to the cylinder's TDC), ``rmse_compression_bar``, ``rmse_expansion_bar`` [bar],
    ``imep_est_bar``, ``imep_true_bar``, ``imep_error_bar`` [bar], ``p_max_error_bar`` [bar]
    and ``theta_max_error_deg`` [deg]. ``crankshaft``: ``"rigid"`` (the thesis's separation)
    or ``"dynamic"`` (the harmonic 9-DOF inversion); None: rigid. ``others`` None: the
    shared default (:func:`vsensor.estimators.separation.default_others`, ``"measured"``
    with a transducer). Shows a progress bar over the files.
    """


    rows = []
    for path in tqdm(list(paths), desc="working points", disable=not progress):
        bench = load_bench(path)
        spec = bench.spec
        res = estimate_bench(bench, cylinders=cylinders, method=method, others=others, wheel=wheel,
                             crankshaft=crankshaft)
        grid = res.grid_deg
        p_true = true_cycle_averages(load_truth(truth_path_for(path)), grid)[0]
        for cyl, est in res.estimates.items():
            tdc = spec.tdc_deg[cyl - 1]
            e = pressure_errors(grid, est.pressure, p_true[cyl - 1], tdc_deg=tdc, valid=est.valid)
            i_est = float(imep(est.pressure, grid, spec, tdc_deg=tdc))
            i_true = float(imep(p_true[cyl - 1], grid, spec, tdc_deg=tdc))
            rows.append({
                "rpm": bench.rpm, "load": bench.load, "cylinder": cyl,
                "nrmse_compression": e["nrmse_compression"], "nrmse_expansion": e["nrmse_expansion"],
                "rmse_compression_bar": e["rmse_compression_pa"] / 1e5,
                "rmse_expansion_bar": e["rmse_expansion_pa"] / 1e5,
                "imep_est_bar": i_est / 1e5, "imep_true_bar": i_true / 1e5, "imep_error_bar": (i_est - i_true) / 1e5,
                "p_max_error_bar": e["p_max_error_pa"] / 1e5, "theta_max_error_deg": e["theta_max_error_deg"],
            })
    return rows


def accuracy_grid(rows, key: str, cylinder: int | None = None, reduce=np.mean):
    """Arrange :func:`accuracy_map` rows as a speed × load array of ``key``.

    ``cylinder`` selects one cylinder; None reduces over the cylinders with ``reduce``
    (default the mean; pass e.g. ``lambda x: np.max(np.abs(x))``). Returns
    ``(rpms, loads, values)`` with ``values[i, j]`` at ``rpms[i]``, ``loads[j]``.
    """
    rpms = sorted({r["rpm"] for r in rows})
    loads = sorted({r["load"] for r in rows})
    out = np.full((len(rpms), len(loads)), np.nan)
    for i, rpm in enumerate(rpms):
        for j, load in enumerate(loads):
            vals = [r[key] for r in rows if r["rpm"] == rpm and r["load"] == load
                    and (cylinder is None or r["cylinder"] == cylinder)]
            if vals:
                out[i, j] = reduce(np.asarray(vals, float))
    return np.asarray(rpms), np.asarray(loads), out


#: The accuracy targets for the worst cylinder (optical disk; the inductive wheel
#: within twice these): key of :func:`vsensor.evaluation.metrics.combustion_errors` →
#: (label, unit, target).
COMBUSTION_TARGETS = {
    "imep_error_pct": ("IMEP", "%", 2.0),
    "ca50_error_deg": ("CA50", "deg", 1.0),
    "p_max_error_pct": ("peak pressure", "%", 5.0),
    "theta_max_error_deg": ("location of peak", "deg", 1.5),
    "rmse_pct": ("RMSE −60…+120°", "% of peak", 5.0),
}

#: The targets of the production configuration (the 60−2 wheel, crank only, after a
#: calibration on a few instrumented points), worst cylinder: IMEP within the 3 % a
#: torque-based engine control needs for cylinder balancing, CA50 within the 1.5° a
#: combustion-phasing loop needs, the peak pressure within 6 % and its location within 2°
#: for the mechanical-load limit, the trace within 5 % of its peak.
PRODUCTION_TARGETS = {
    "imep_error_pct": ("IMEP", "%", 3.0),
    "ca50_error_deg": ("CA50", "deg", 1.5),
    "p_max_error_pct": ("peak pressure", "%", 6.0),
    "theta_max_error_deg": ("location of peak", "deg", 2.0),
    "rmse_pct": ("RMSE −60…+120°", "% of peak", 5.0),
}


def combustion_accuracy_map(paths, method: str | None = None, wheel: str | None = None, others=None,
                            crankshaft: str | None = None, transducers: bool | None = None, engine=None,
                            progress: bool = True) -> list[dict]:
    """Combustion-parameter accuracy of every cylinder at every working point.

    Runs :func:`vsensor.pipeline.bench.estimate_bench` (the estimator opens the bench file
    only) with the given method and options on each bench file in ``paths`` and scores
    every estimated cylinder against the truth file beside it with
    :func:`vsensor.evaluation.metrics.combustion_errors` (the same heat-release analysis on
    both traces). One row per (working point, cylinder): ``rpm``, ``load``, ``cylinder``,
    ``method``, ``wheel``, every error key of ``combustion_errors`` (IMEP [%, bar], CA10/50/90
    [deg], peak pressure [%] and its location [deg], RMSE [% of peak]; ``None`` where it
    could not be computed) and ``time_s`` (the estimate's wall time [s] for the whole point).
    ``method`` is the estimator that ran (``BenchEstimate.method``). The options (``others``,
    ``crankshaft``, ``transducers``) are passed only where given (None: the method's
    default); one the method does not take raises :class:`~vsensor.errors.VsensorError`.
    """
    rows = []
    for path in tqdm(list(paths), desc="working points", disable=not progress):
        bench = load_bench(path)
        spec = bench.spec
        t0 = time.perf_counter()
        res = estimate_bench(bench, method=method, others=others, wheel=wheel, crankshaft=crankshaft,
                             transducers=transducers, engine=engine)
        dt = time.perf_counter() - t0
        p_true = true_cycle_averages(load_truth(truth_path_for(path)), res.grid_deg)[0]
        for cyl, est in res.estimates.items():
            e = combustion_errors(res.grid_deg, est.pressure, p_true[cyl - 1], spec, spec.tdc_deg[cyl - 1])
            row = {"rpm": bench.rpm, "load": bench.load, "cylinder": cyl, "method": res.method,
                   "wheel": res.assumptions.get("wheel"), "time_s": dt}
            row.update({k: v for k, v in e.items() if k.endswith(("_pct", "_bar", "_deg"))})
            row.update(_sigmas(res.summary.get(cyl, {})))
            rows.append(row)
    return rows


def _sigmas(summary: dict) -> dict:
    """The estimate's own 1-σ in the units of the errors (``*_sigma_bar``, ``*_sigma_deg``,
    ``*_sigma_pct``), where the estimator gives one."""
    sg = summary.get("sigma") or {}
    out = {}
    if sg.get("imep_pa") is not None:
        out["imep_sigma_bar"] = sg["imep_pa"] / 1e5
    for k in ("ca50_deg", "theta_max_deg"):
        if sg.get(k) is not None:
            out[k.replace("_deg", "_sigma_deg")] = sg[k]
    if sg.get("p_max_pa") is not None and summary.get("p_max_pa"):
        out["p_max_sigma_pct"] = 100.0 * sg["p_max_pa"] / summary["p_max_pa"]
    return out


#: Errors and the 1-σ that should cover them (:func:`sigma_coverage`).
COVERAGE_PAIRS = {
    "IMEP": ("imep_error_bar", "imep_sigma_bar"),
    "CA50": ("ca50_error_deg", "ca50_sigma_deg"),
    "peak pressure": ("p_max_error_pct", "p_max_sigma_pct"),
    "location of peak": ("theta_max_error_deg", "theta_max_sigma_deg"),
}


def sigma_coverage(rows, pairs=COVERAGE_PAIRS) -> list[dict]:
    """How often the estimate's own 1-σ covers its error against the truth.

    An honest 1-σ covers about 68 % of the errors (a normal error); much less means the
    stated uncertainty is too small, much more that it is too wide to be useful.

    Parameters
    ----------
    rows : list of dict
        :func:`combustion_accuracy_map` rows (every cylinder at every working point).
    pairs : dict
        Quantity → (error key, 1-σ key), in the same unit.

    Returns
    -------
    list of dict
        Per quantity: ``quantity``, ``coverage`` (fraction of the rows with
        abs(error) ≤ 1-σ) [-], ``median_ratio`` (median of abs(error) / 1-σ) [-] and ``n``
        (rows with both values).
    """
    out = []
    for name, (ek, sk) in pairs.items():
        e = np.array([abs(r[ek]) for r in rows if r.get(ek) is not None and r.get(sk)], float)
        s = np.array([r[sk] for r in rows if r.get(ek) is not None and r.get(sk)], float)
        ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
        e, s = e[ok], s[ok]
        out.append({"quantity": name, "coverage": float(np.mean(e <= s)) if e.size else float("nan"),
                    "median_ratio": float(np.median(e / s)) if e.size else float("nan"), "n": int(e.size)})
    return out


def worst_cylinder(rows, key: str) -> dict:
    """{(rpm, load): the worst (largest absolute) value of ``key`` over the cylinders} of
    :func:`combustion_accuracy_map` rows (``None`` values ignored; NaN if none is left)."""
    out: dict = {}
    for r in rows:
        v = r.get(key)
        k = (r["rpm"], r["load"])
        if v is None or not np.isfinite(v):
            out.setdefault(k, float("nan"))
            continue
        if not np.isfinite(out.get(k, float("nan"))) or abs(v) > abs(out[k]):
            out[k] = float(v)
    return out


def target_summary(rows, targets=COMBUSTION_TARGETS, factor: float = 1.0) -> list[dict]:
    """Per target of :data:`COMBUSTION_TARGETS`: the worst cylinder's error at every working
    point, summarised as its median and maximum over the points [unit of the target], the
    number of points that meet ``factor`` × the target, and the points compared."""
    out = []
    for key, (label, unit, target) in targets.items():
        w = np.array([abs(v) for v in worst_cylinder(rows, key).values()], float)
        w = w[np.isfinite(w)]
        out.append({"key": key, "label": label, "unit": unit, "target": target * factor,
                    "median": float(np.median(w)) if w.size else float("nan"),
                    "max": float(np.max(w)) if w.size else float("nan"),
                    "met": int(np.sum(w <= target * factor)), "points": int(w.size)})
    return out
