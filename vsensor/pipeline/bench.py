"""vsensor.pipeline.bench."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from vsensor.analysis import combustion_metrics, combustion_peak, imep
from vsensor.estimators.combustion import (
    GLOBAL_NAMES,
    PARAM_NAMES,
    FitOptions,
    engine_with_load,
    fit_working_point,
    measure,
    traces_on_engine_grid,
)
from vsensor.errors import VsensorError
from vsensor.estimators.pressure import (
    METHODS,
    PressureEstimate,
    estimate_from_separation,
)
from vsensor.estimators.separation import (
    cad_cycle_arrays,
    separate_cylinder,
    separate_cylinder_dynamic,
)
from vsensor.signals.cad import crank_torque, default_wheel
from vsensor.signals.channels import (
    CycleChannels,
    bench_cycle_channels,
    complete_channels,
    default_reference_cylinder,
)
from vsensor.spec import EngineSpec

#: Every selectable method: the model-based combustion estimator (the default) and the
#: thesis's separation + pressure estimators.
ALL_METHODS = ("combustion",) + tuple(METHODS)
#: The default method of :func:`estimate_bench` and ``vsensor estimate``.
DEFAULT_METHOD = "combustion"

__all__ = [
    "ALL_METHODS",
    "DEFAULT_METHOD",
    "default_method",
    "BenchEstimate",
    "summarize",
    "estimate_bench",
]


# ----------------------------------------------------------------------------- pipeline
@dataclass
class BenchEstimate:
    """The pressure estimates of one bench recording (:func:`estimate_bench`).

    Attributes
    ----------
    cad : vsensor.signals.cad.CadTorque
        The crank-angle signal chain's result (speed, acceleration, T_CAD).
    channels : vsensor.signals.channels.CycleChannels
        Cycle-averaged, pegged bench channels on ``grid_deg``.
    separations : dict[int, vsensor.estimators.separation.SeparatedTorque]
        Each estimated cylinder's separated gas torque [N m].
    estimates : dict[int, vsensor.estimators.pressure.PressureEstimate]
        Each estimated cylinder's pressure [Pa] with its 1-σ band.
    summary : dict[int, dict]
        Per cylinder, :func:`summarize`: ``imep_pa`` [Pa], ``p_max_pa`` [Pa],
        ``theta_max_deg`` [deg after firing TDC].
    grid_deg : ndarray, shape (N,)
        The 0–720° crank-angle grid [deg] of every trace.
    assumptions : dict
        What replaced each channel the bench lacks ({channel: assumption},
        :func:`vsensor.signals.channels.complete_channels`), plus the choices made for the
        caller: ``wheel``, ``phase_from``, ``others``, ``reference_cylinder``.
    combustion : vsensor.estimators.combustion.CombustionFit or None
        The model-based fit (``method="combustion"``; then ``cad`` is None and
        ``separations`` empty).
    calibration : dict
        What was identified from this recording and from which inputs (JSON-ready).
    measurement : vsensor.estimators.combustion.Measurement or None
        The combustion fit's cycle-averaged inputs (``method="combustion"``; the per-cycle
        estimator, :mod:`vsensor.estimators.cyclefit`, builds on it).
    quality : list of dict
        The sensor faults the signal chain repaired (quality flags ``{"flag", "detail",
        "count"}``, :func:`vsensor.signals.wheel.repair_edges`); empty for a clean record.
    """

    cad: object
    channels: CycleChannels
    separations: dict
    estimates: dict
    summary: dict
    grid_deg: np.ndarray
    assumptions: dict = field(default_factory=dict)
    combustion: object = None
    calibration: dict = field(default_factory=dict)
    measurement: object = None
    quality: list = field(default_factory=list)


def summarize(est: PressureEstimate, spec: EngineSpec, cylinder: int) -> dict:
    """Per-cylinder summary of an estimate: ``imep_pa`` (net, Pa), ``p_max_pa`` [Pa] and
    ``theta_max_deg`` (deg after the cylinder's firing TDC), searched within the valid
    samples of own angle −60…90° (:data:`vsensor.conventions.PEAK_WINDOW_DEG`)."""
    tdc = spec.tdc_deg[cylinder - 1]
    pm, loc = combustion_peak(est.pressure, est.theta_deg, tdc, valid=est.valid)
    out = {"imep_pa": float(imep(est.pressure, est.theta_deg, spec, tdc_deg=tdc)),
           "p_max_pa": pm, "theta_max_deg": loc}
    try:
        met = combustion_metrics(est.pressure, est.theta_deg, spec, tdc_deg=tdc)
    except VsensorError:
        met = {}
    for k in ("imep_gross_pa", "ca10_deg", "ca50_deg", "ca90_deg", "burn_duration_deg"):
        v = met.get(k, float("nan"))
        out[k] = float(v) if math.isfinite(v) else None
    return out


def default_method(spec: EngineSpec) -> str:
    """The method ``estimate_bench`` uses when none is asked for: :data:`DEFAULT_METHOD`
    (``"combustion"``, the most accurate on every engine set measured) where the engine's
    load side is described (or is the DC13 preset's assumed data sheet); otherwise the
    thesis's ``"rts"`` chain, which needs no load-side model."""
    return DEFAULT_METHOD if engine_with_load(spec)[0].load is not None else "rts"


def estimate_bench(bench, cylinders=None, method: str | None = None, others=None, wheel: str | None = None,
                   cad=None, reference_cylinder: int | None = None, impl: str = "numpy", progress: bool = False,
                   debias: bool = False, crankshaft: str = "rigid", engine=None, transducers: bool = True,
                   fit_options: FitOptions | None = None) -> BenchEstimate:
    """Every cylinder's pressure and combustion parameters from one bench recording.

    ``method="combustion"`` (default, beyond the thesis): the model-based estimator
    (:mod:`vsensor.estimators.combustion`), fitted to the flywheel-speed harmonics through
    the engine + load-side chain. The thesis's methods (``"rts"``, ``"kalman"``,
    ``"inverse"``) run the chapter-5 pipeline: T_CAD → cylinder separation (Eq. 5.3) →
    pressure estimate of every cylinder.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (bench file only; the truth is never read).
    cylinders : iterable of int, optional
        Cylinders to estimate (1-based); default all.
    method : {"combustion", "rts", "kalman", "inverse"}, optional
        Default :func:`default_method`. ``"combustion"``: model-based joint fit of all
        cylinders; else the pressure
        estimator of :func:`vsensor.estimators.pressure.estimate_from_separation`.
    engine : EngineSpec, optional
        The engine description to use (e.g. a calibrated one, ``vsensor calibrate``);
        default the bench file's nominal engine. Without a load side the DC13 preset's
        assumed data sheet is used (recorded in ``calibration``).
    transducers : bool
        ``method="combustion"``: fit the recorded cylinders' pegged pressures too (they
        identify the thermodynamic globals and the loss torque of this recording).
    fit_options : vsensor.estimators.combustion.FitOptions, optional
        Options of the combustion fit.
    others : {"measured", "model", "motored"} or ndarray, optional
        Default ``"measured"`` if the bench has a cylinder-pressure transducer, else
        ``"model"``. What the separation assumes of the other cylinders' pressures
        (:data:`vsensor.estimators.separation.ASSUMPTIONS`); an array (n_cyl, N) [Pa] on the
        CAD grid gives them explicitly.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        Crank-angle sensor (see :func:`vsensor.signals.cad.crank_torque`); default the
        optical disk if recorded, else the inductive wheel.
    cad : vsensor.signals.cad.CadTorque, optional
        A precomputed T_CAD of this bench (skips the signal chain).
    reference_cylinder : int, optional
        The cylinder whose measured pressure stands in for the others with
        ``others="measured"``; default 6 if measured (the thesis's choice), else the
        lowest measured cylinder.
    impl : {"numpy", "filterpy"}
        Kalman implementation (same numbers).
    progress : bool
        Show a progress bar over the cylinders.
    debias : bool
        Remove the separation's constant torque bias found on the gas exchange (see
        :func:`vsensor.estimators.separation.separate_cylinder_arrays`).
    crankshaft : {"rigid", "dynamic"}
        ``"dynamic"`` (beyond the thesis) replaces the rigid-body separation by the
        harmonic inversion of the nominal 9-DOF model
        (:func:`vsensor.estimators.separation.separate_cylinder_dynamic`).

    Returns
    -------
    BenchEstimate
        T_CAD, the cycle-averaged channels, each cylinder's separation, pressure estimate
        [Pa] (with 1-σ) and summary (IMEP [Pa], peak pressure [Pa] and its location [deg]).

    References
    ----------
    Gustafsson (2015), §2.5, §5.3–5.5.

    Examples
    --------
    >>> from vsensor import estimate_bench, load_bench
    >>> from vsensor.testcell.grid import bench_path
    >>> res = estimate_bench(load_bench(bench_path(800, 1.0)), cylinders=[6])
    >>> round(res.summary[6]["imep_pa"] / 1e5)      # bar  # doctest: +SKIP
    """


    spec = bench.spec if engine is None else engine
    if method is None:
        method = default_method(spec)
    if method not in ALL_METHODS:
        raise VsensorError(f"unknown method {method!r}: one of {', '.join(ALL_METHODS)}")
    bench = complete_channels(bench, spec)
    if wheel is None:
        wheel = default_wheel(bench)
    if method == "combustion":
        res = _estimate_combustion(bench, spec, cylinders, wheel, transducers, fit_options,
                                   engine_source="bench file (nominal)" if engine is None else "given engine")
        res.assumptions = {"channels": dict(bench.meta.get("assumed_channels") or {}), "wheel": wheel,
                           "phase_from": None, "others": "combustion model (all cylinders fitted)",
                           "reference_cylinder": None}
        return res
    if crankshaft not in ("rigid", "dynamic"):
        raise VsensorError(f"unknown crankshaft model {crankshaft!r}: 'rigid' or 'dynamic'")
    cyls = list(range(1, spec.n_cyl + 1)) if cylinders is None else [int(c) for c in cylinders]
    for c in cyls:
        if not 1 <= c <= spec.n_cyl:
            raise VsensorError(f"cylinder {c} is not in 1..{spec.n_cyl}")
    if reference_cylinder is None:
        reference_cylinder = default_reference_cylinder(bench)
    if others is None:
        others = "measured" if bench.pressure else "model"
    cad = crank_torque(bench, spec, wheel=wheel) if cad is None else cad
    grid, _, _ = cad_cycle_arrays(cad)
    ch = bench_cycle_channels(bench, grid)
    seps, ests, summ = {}, {}, {}
    for c in tqdm(cyls, desc="cylinders", disable=not progress):
        seps[c] = separate_cylinder(cad, bench, spec, c, others=others, reference_cylinder=reference_cylinder,
                                    channels=ch, debias=debias)
        if crankshaft == "dynamic":
            seps[c] = separate_cylinder_dynamic(seps[c], spec)
        ests[c] = estimate_from_separation(seps[c], method=method, impl=impl)
        summ[c] = summarize(ests[c], spec, c)
    assumptions = {"channels": dict(bench.meta.get("assumed_channels") or {}),
                   "wheel": getattr(cad, "wheel", None), "phase_from": getattr(cad, "phase_from", "") or None,
                   "others": others if isinstance(others, str) else "explicit",
                   "reference_cylinder": reference_cylinder if isinstance(others, str) and others == "measured" else None}
    return BenchEstimate(cad=cad, channels=ch, separations=seps, estimates=ests, summary=summ, grid_deg=grid,
                         assumptions=assumptions, quality=list(getattr(cad, "quality", []) or []))


def _finite_or_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _estimate_combustion(bench, spec, cylinders, wheel, transducers, fit_options, engine_source) -> BenchEstimate:
    """``estimate_bench(method="combustion")``."""
    cyls = list(range(1, spec.n_cyl + 1)) if cylinders is None else [int(c) for c in cylinders]
    for c in cyls:
        if not 1 <= c <= spec.n_cyl:
            raise VsensorError(f"cylinder {c} is not in 1..{spec.n_cyl}")
    spec, load_assumed = engine_with_load(spec)
    opt = fit_options or FitOptions()
    opt = dataclasses.replace(opt, use_transducers=bool(transducers) and opt.use_transducers)
    meas = measure(bench, n_harm=opt.n_harm, wheel=wheel)
    fit = fit_working_point(meas, spec, opt)
    grid = meas.grid_deg
    p_eng, s_eng = traces_on_engine_grid(fit, spec, grid)
    ch = meas.channels if meas.channels is not None else bench_cycle_channels(bench, grid)
    ests, summ = {}, {}
    for c in cyls:
        i = c - 1
        ests[c] = PressureEstimate(grid, p_eng[i], np.maximum(s_eng[i], 0.0), np.ones(grid.size, bool), "combustion",
                                   {"params": dict(zip(PARAM_NAMES, map(float, fit.params[i])))})
        m, sg = fit.metrics[i], fit.sigma[i]
        row = {"imep_pa": m["imep_net_pa"], "p_max_pa": m["p_max_pa"], "theta_max_deg": m["theta_max_deg"]}
        for k in ("imep_net_pa", "imep_gross_pa", "ca10_deg", "ca50_deg", "ca90_deg", "burn_duration_deg",
                  "q_apparent_j"):
            row[k] = _finite_or_none(m[k])
        row["sigma"] = {k: _finite_or_none(sg[k]) if k in sg else None for k in m}
        row["sigma"]["imep_pa"] = row["sigma"].get("imep_net_pa")
        row["wiebe"] = {k: float(v) for k, v in zip(PARAM_NAMES, fit.params[i])}
        row["wiebe_sigma"] = {k: _finite_or_none(v) for k, v in zip(PARAM_NAMES, fit.params_sigma[i])}
        summ[c] = {k: (_finite_or_none(v) if isinstance(v, float) else v) for k, v in row.items()}
    calib = {
        "engine": engine_source,
        "load_side": ("from the engine description" if not load_assumed else
                      "assumed: DC13 preset data sheet (the engine description has none)" if spec.load is not None
                      else "not described: the shaft is modelled as ending at the flywheel"),
        "identified_from_this_recording": {
            "loss_torque_nm": fit.loss_torque, "loss_torque_nominal_nm": fit.loss_torque_nominal,
            **{k: float(v) for k, v in zip(GLOBAL_NAMES, fit.glob)}},
        "inputs": ("flywheel speed harmonics, brake torque, manifold pressures"
                   + (f", measured cylinders {list(fit.transducers)} as known input" if fit.transducers else
                      "; no cylinder-pressure transducer used")),
        "mechanics": "not identified from one recording (stiffness and inertia need several working points: "
                     "vsensor calibrate)",
        "fit": {"nfev": fit.nfev, "time_s": fit.time_s, "residual_rms": fit.residual_rms, "n_harmonics": opt.n_harm,
                "wheel": meas.wheel, "n_cycles": meas.n_cycles},
    }
    return BenchEstimate(cad=None, channels=ch, separations={}, estimates=ests, summary=summ, grid_deg=grid,
                         combustion=fit, calibration=calib, measurement=meas, quality=list(meas.quality))
