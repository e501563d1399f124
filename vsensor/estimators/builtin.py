"""The built-in estimators of the registry (:mod:`vsensor.estimators.registry`): the
model-based combustion fit and the thesis's chain.

``"combustion"`` (beyond the thesis)
    :mod:`vsensor.estimators.combustion`: every cylinder's Wiebe parameters and the
    engine-wide thermodynamic globals fitted jointly to the flywheel-speed harmonics through
    the engine + load-side chain (the load side from :func:`vsensor.spec.engine_with_load`;
    an engine described without one, other than the DC13 preset, is modelled with its shaft
    ending at the flywheel, :data:`NO_LOAD_SIDE`), optionally with the recorded cylinders'
    pegged pressures. Options :class:`CombustionOptions`. The default on every engine. With
    the transducers used, a cylinder that has one is reported from its pegged,
    cycle-averaged recording (:func:`recorded_cylinder`; the fit's own values kept under
    ``summary[c]["fit"]``), or from the fit with a ``"recording_not_used"`` quality flag
    saying why not.
``"rts"``, ``"kalman"``, ``"inverse"`` (the thesis, §5.3–5.5)
    T_CAD (Eq. 4.15) → cylinder separation (Eq. 5.3,
    :func:`vsensor.estimators.separation.separate_cylinder`) → pressure estimate of every
    cylinder by the Kalman filter and RTS smoother, the filter alone, or the inverse
    crank-slider (:func:`vsensor.estimators.pressure.estimate_from_separation`). Options
    :class:`vsensor.estimators.separation.SeparationOptions`.

They are registered by ``vsensor.estimators`` (one :func:`~vsensor.estimators.registry.register`
line each).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from vsensor.analysis import combustion_metrics, peg
from vsensor.conventions import PEGGING_WINDOW_DEG, cycle_average, own_angle_deg
from vsensor.errors import VsensorError
from vsensor.estimators.combustion import (
    GLOBAL_NAMES,
    METRIC_KEYS,
    PARAM_NAMES,
    FitOptions,
    PressureSettings,
    below_mode_check,
    fit_working_point,
    intake_from_compression,
    make_grid,
    measure,
    metrics_batch,
    traces_on_engine_grid,
)
from vsensor.estimators.pressure import PressureEstimate, estimate_from_separation
from vsensor.estimators.registry import (
    BenchEstimate,
    EstimatorInfo,
    Needs,
    assumed_entry,
    describe_inputs,
    summarize,
    uncertainty_flags,
)
from vsensor.estimators.separation import (
    SeparationOptions,
    require_reference_transducer,
    cad_cycle_arrays,
    default_others,
    others_name,
    separate_cylinder,
    separate_cylinder_dynamic,
)
from vsensor.signals.cad import crank_torque
from vsensor.signals.channels import (
    bench_cycle_channels,
    complete_channels,
    crank_only,
    default_reference_cylinder,
)
from vsensor.spec import EngineSpec, engine_with_load

__all__ = [
    "CombustionOptions",
    "NO_BALANCE",
    "NO_LOAD_SIDE",
    "MIN_RECORDING_CYCLES",
    "RECORDING_SIGMA",
    "RECORDING_GAIN_SIGMA",
    "cycle_metrics",
    "recorded_cylinder",
    "run_combustion",
    "run_thesis_chain",
    "COMBUSTION",
    "RTS",
    "KALMAN",
    "INVERSE",
]


# ----------------------------------------------------------------------------- combustion
@dataclass(frozen=True)
class CombustionOptions:
    """Options of the model-based combustion estimator (``method="combustion"``).

    Parameters
    ----------
    transducers : bool
        Fit the recorded cylinders' pegged pressures [Pa] too (they identify the
        thermodynamic globals and the loss torque [N m] of this recording); False: the
        crank-angle sensor only.
    fit_options : vsensor.estimators.combustion.FitOptions or None
        The fit's settings and priors (units in its fields); None: the defaults.
    from_recording : bool
        With the transducers used, report a cylinder that has one from its pegged,
        cycle-averaged recording [Pa] (:func:`recorded_cylinder`) instead of the fit; False:
        every cylinder from the fit. Without transducers it has no effect.
    """

    transducers: bool = True
    fit_options: FitOptions | None = None
    from_recording: bool = True


#: The load side of an engine described without one (not the DC13 preset, whose data sheet
#: is assumed): what the combustion fit models instead and what that costs.
NO_LOAD_SIDE = ("not described: the shaft ends at the flywheel; a load side's inertia and compliance are not "
                "modelled, so harmonics near the coupling/driveline resonance are misread — describe the load "
                "side or calibrate it")

#: What replaces a missing brake torque when no transducer is fitted either.
NO_BALANCE = ("not used: no brake torque and no cylinder-pressure transducer, so the load is unknown and the "
              "IMEP / brake-torque balance is left out of the combustion fit")


#: Averaged cycles [-] (the record's first and last dropped) a recording needs to stand
#: for its cylinder: the 1-σ from the spread of n cycles is itself uncertain by
#: 1/√(2(n−1)), 35 % at 5.
MIN_RECORDING_CYCLES = 5

#: 1-σ of a pressure transducer chain's gain [-] (sensor and charge-amplifier calibration),
#: assumed: a recording states no calibration uncertainty, and a transducer's gain drifts by
#: about a per cent between calibrations.
RECORDING_GAIN_SIGMA = 0.01

#: What the 1-σ of a recorded cylinder's result is.
RECORDING_SIGMA = ("the cycle-to-cycle spread (1-sigma) of the pegged recording divided by sqrt(cycles) (the "
                   "transducer's white noise is inside that spread), combined with an assumed 1 % 1-sigma of "
                   "the transducer chain's gain (RECORDING_GAIN_SIGMA) on the pressure, IMEP and peak pressure")


def _finite_or_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def recorded_cylinder(bench, spec: EngineSpec, cylinder: int, grid_deg, channels=None):
    """A cylinder's result from its own transducer: the pegged, cycle-averaged recording,
    its 1-σ and its combustion metrics, or why the recording cannot stand for it.

    The trace is the measured channel on the estimate grid (``channels.pressure``,
    :func:`vsensor.signals.channels.bench_cycle_channels`: cycle-averaged, pegged to the
    intake pressure). Its 1-σ per sample and that of every metric are the spread over the
    cycles divided by √(cycles) (:data:`RECORDING_SIGMA`): each cycle is pegged the same
    way to its own intake pressure, so their mean is the channel itself. The metrics are
    :func:`vsensor.analysis.combustion_metrics` of the trace, as the fit's
    (``METRIC_KEYS`` of :mod:`vsensor.estimators.combustion`).

    The recording is refused (``why`` given) when the loader's plausibility check
    (:mod:`vsensor.io.plausibility`: swing, net IMEP, offset drift) warned about the channel
    (``bench.warnings`` naming ``pressure_cyl{n}``; a bench built in memory carries none),
    fewer than :data:`MIN_RECORDING_CYCLES` cycles were averaged, or the grid holds no
    finite pressure of it.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (its missing manifold pressures are completed here if need be).
    spec : EngineSpec
        The engine (firing TDC [deg], geometry [m]).
    cylinder : int
        The cylinder (1-based).
    grid_deg : array_like, shape (N,)
        The estimate's 0–720° crank-angle grid [deg].
    channels : vsensor.signals.channels.CycleChannels, optional
        The cycle-averaged channels on ``grid_deg``; default
        :func:`vsensor.signals.channels.bench_cycle_channels`.

    Returns
    -------
    estimate : vsensor.estimators.pressure.PressureEstimate or None
        Pressure [Pa] and 1-σ [Pa] on ``grid_deg`` (``method`` ``"recording"``; ``info``
        ``n_cycles``, ``sigma_from``); None if refused.
    metrics : dict or None
        Every key of ``METRIC_KEYS`` (Pa, deg, J; NaN where the analysis finds none),
        ``sigma`` (their 1-σ, same units, NaN where fewer than
        :data:`MIN_RECORDING_CYCLES` cycles give one) and ``n_cycles`` [-]; None if refused.
    why : str or None
        Why the recording cannot be used (None: it is used).
    """
    c = int(cylinder)
    key = f"pressure_cyl{c}"
    grid = np.asarray(grid_deg, dtype=float)
    raw = next((np.asarray(v, float) for k, v in bench.pressure.items() if int(k) == c), None)
    if raw is None:
        return None, None, f"{key}: not recorded"
    warned = [w for w in (getattr(bench, "warnings", ()) or ()) if str(w).startswith(f"{key}:")]
    if warned:
        return None, None, f"the plausibility check warned about the channel ({'; '.join(warned)})"
    if not (len(bench.intake_pressure) and len(bench.exhaust_pressure)):
        bench = complete_channels(bench, spec)
    ch = channels if channels is not None else bench_cycle_channels(bench, grid)
    p = ch.pressure.get(c) if ch is not None else None
    if p is None or np.shape(p) != grid.shape or not np.all(np.isfinite(p)):
        return None, None, f"{key}: no finite pressure on the estimate grid"
    tdc = spec.tdc_deg[c - 1]
    per = (ch.pressure_cycles or {}).get(c)
    per_int = ch.intake_cycles
    if per is None or per_int is None or per.shape != per_int.shape or per.shape[-1] != grid.size:
        a = np.asarray(bench.pressure_angle_deg, dtype=float)  # channels without their cycles
        try:
            _, per = cycle_average(raw, a, grid)
            _, per_int = cycle_average(np.asarray(bench.intake_pressure, float), a, grid)
        except VsensorError as e:
            return None, None, f"{key}: {e}"
    n = int(per.shape[0])
    if n < MIN_RECORDING_CYCLES:
        return None, None, (f"{key}: {n} cycle(s) averaged, fewer than the {MIN_RECORDING_CYCLES} a recorded "
                            "cylinder's 1-sigma needs")
    cyc = peg(per, grid, per_int, tdc_deg=tdc, window_deg=PEGGING_WINDOW_DEG)  # each cycle pegged as the mean
    g = RECORDING_GAIN_SIGMA
    sigma = np.hypot(np.std(cyc, axis=0, ddof=1) / math.sqrt(n), g * np.asarray(p, float))
    met = combustion_metrics(p, grid, spec, tdc_deg=tdc)
    per_met = cycle_metrics(cyc, grid, spec, tdc)
    sg = {}
    for k in METRIC_KEYS:
        v = per_met[k]
        v = v[np.isfinite(v)]
        sg[k] = float(np.std(v, ddof=1) / math.sqrt(v.size)) if v.size >= MIN_RECORDING_CYCLES else float("nan")
    for k in ("imep_net_pa", "imep_gross_pa", "p_max_pa"):  # pressures scale with the gain
        if k in sg and math.isfinite(sg[k]):
            sg[k] = float(math.hypot(sg[k], g * float(met[k])))
    est = PressureEstimate(grid, np.asarray(p, float).copy(), sigma, np.ones(grid.size, bool), "recording",
                           {"cylinder": c, "n_cycles": n, "sigma_from": RECORDING_SIGMA})
    return est, {**{k: float(met[k]) for k in METRIC_KEYS}, "sigma": sg, "n_cycles": n}, None


def cycle_metrics(cycles, grid_deg, spec: EngineSpec, tdc_deg: float) -> dict:
    """:func:`vsensor.analysis.combustion_metrics` of every cycle of one cylinder at once.

    On the uniform 0–720° grid of the estimate the traces are rotated to the cylinder's
    own angle and analysed together (``vsensor.estimators.combustion.metrics_batch``,
    the same definitions); a cycle holding a NaN or inf gets NaN everywhere (the analysis
    refuses it). A grid that is not uniform over the whole cycle is analysed cycle by cycle.

    Parameters
    ----------
    cycles : ndarray, shape (n_cycles, N)
        One cylinder's pressure [Pa] of every cycle on ``grid_deg``.
    grid_deg : ndarray, shape (N,)
        Engine crank angle [deg], 0–720°.
    spec : EngineSpec
        The engine (geometry [m]).
    tdc_deg : float
        The cylinder's firing TDC [deg engine angle].

    Returns
    -------
    dict of str to ndarray
        {key: (n_cycles,)} for every key of ``METRIC_KEYS`` (Pa, deg after firing TDC, J).
    """
    cyc = np.atleast_2d(np.asarray(cycles, float))
    grid = np.asarray(grid_deg, float)
    out = {k: np.full(cyc.shape[0], np.nan) for k in METRIC_KEYS}
    ok = np.all(np.isfinite(cyc), axis=1)
    own = own_angle_deg(grid, tdc_deg)
    order = np.argsort(own)
    step = float(grid[1] - grid[0]) if grid.size > 1 else 0.0
    g = make_grid(spec, PressureSettings(step_deg=step)) if step > 0 else None
    if g is not None and g.phi_deg.shape == own.shape and np.allclose(g.phi_deg, own[order], atol=1e-9):
        if ok.any():
            got = metrics_batch(cyc[ok][:, order], g, spec)
            for k in METRIC_KEYS:
                out[k][ok] = got[k]
        return out
    for i in np.flatnonzero(ok):  # another grid: the shared analysis cycle by cycle
        try:
            m = combustion_metrics(cyc[i], grid, spec, tdc_deg=tdc_deg)
        except VsensorError:
            continue
        for k in METRIC_KEYS:
            out[k][i] = m[k]
    return out


def _summary_row(m: dict, sg: dict) -> dict:
    """One cylinder's summary from its metrics ``m`` and their 1-σ ``sg`` (``METRIC_KEYS``:
    Pa, deg, J): ``imep_pa`` [Pa] (net), ``p_max_pa`` [Pa], ``theta_max_deg`` [deg], the
    combustion metrics (None where not finite) and ``sigma``."""
    row = {"imep_pa": m["imep_net_pa"], "p_max_pa": m["p_max_pa"], "theta_max_deg": m["theta_max_deg"]}
    for k in ("imep_net_pa", "imep_gross_pa", "ca10_deg", "ca50_deg", "ca90_deg", "burn_duration_deg",
              "q_apparent_j"):
        row[k] = _finite_or_none(m[k])
    row["sigma"] = {k: _finite_or_none(sg[k]) if k in sg else None for k in m}
    row["sigma"]["imep_pa"] = row["sigma"].get("imep_net_pa")
    return row


def run_combustion(bench, engine: EngineSpec, options: CombustionOptions, context) -> BenchEstimate:
    """The combustion estimator on one recording (registry protocol).

    Without transducers (``options.transducers`` False, or none recorded) the fit runs on
    :func:`vsensor.signals.channels.crank_only` of the bench: no recorded cylinder pressure
    enters anywhere (no pegged trace, no brake torque or phase derived from one), so the
    bench and the same bench with its pressure channels removed give the same estimate.
    With neither a brake torque nor a transducer the load is unknown and the IMEP /
    brake-torque balance is left out of the fit (:data:`NO_BALANCE`).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording, its missing channels completed.
    engine : EngineSpec
        The engine description; without a load side the DC13 preset gets its assumed data
        sheet (:func:`vsensor.spec.engine_with_load`) and any other engine is modelled with
        its shaft ending at the flywheel (:data:`NO_LOAD_SIDE`), both recorded in
        ``calibration["load_side"]`` and ``assumptions``.
    options : CombustionOptions
        The estimator's options.
    context : vsensor.estimators.registry.EstimateContext
        Cylinders, wheel and the engine's source (``context.cad`` is not used).

    Returns
    -------
    BenchEstimate
        Every requested cylinder's pressure [Pa] with 1-σ on the fit's grid [deg], the
        summary (net and gross IMEP [Pa], peak pressure [Pa] and location [deg], CA10/50/90
        [deg], burn duration [deg], apparent heat release [J], their 1-σ, the Wiebe
        parameters, ``source`` ``"model fit"``). With the transducers used and
        ``options.from_recording``, a cylinder that has one is its pegged, cycle-averaged
        recording (:func:`recorded_cylinder`): pressure and 1-σ [Pa] from it, ``source``
        ``"recording"``, ``n_cycles``, ``sigma_from``, the fit's own row under ``fit``
        (``wiebe`` and ``wiebe_sigma`` stay the fit's: a recording has none), an
        ``assumed`` entry and
        ``inputs_used["transducers"]["reported_from_recording"]``; a recording that cannot
        be used leaves the cylinder to the fit with ``recording_not_used`` (why) in its
        row and a ``"recording_not_used"`` quality flag. ``combustion`` the fit (unchanged), ``measurement`` its inputs, ``calibration``
        what this recording identified, ``assumptions`` every input used and value assumed
        (:func:`vsensor.estimators.registry.describe_inputs`) and ``quality`` the sensor
        repairs and the too uncertain cylinders
        (:func:`vsensor.estimators.registry.uncertainty_flags`).
    """
    spec, load_assumed = engine_with_load(engine)
    opt = options.fit_options or FitOptions()
    opt = dataclasses.replace(opt, use_transducers=bool(options.transducers) and opt.use_transducers)
    extra_assumed = []
    if not (opt.use_transducers and bench.pressure):  # crank only: the one place the pressures leave
        bench = crank_only(bench, spec)
        if "brake_torque" in bench.meta["assumed_channels"] and opt.use_balance:
            # no dynamometer and no transducer: the load is unknown, so the IMEP / brake-torque
            # balance would only pull the IMEP to an assumed torque (0 N m: an unloaded engine)
            opt = dataclasses.replace(opt, use_balance=False)
            bench.meta["assumed_channels"]["brake_torque"] = NO_BALANCE
            extra_assumed.append(assumed_entry("torque balance", "left out", "", NO_BALANCE))
    meas = measure(bench, n_harm=opt.n_harm, wheel=context.wheel)
    intake = None  # the intake pressure where the recording has no intake channel
    if "intake_pressure" in (bench.meta.get("assumed_channels") or {}):
        meas, opt, intake = _unrecorded_intake(meas, spec, opt)
    fit = fit_working_point(meas, spec, opt)
    mode = below_mode_check(meas, spec, opt, fit) if not fit.transducers and opt.mode_check else None  # crank only
    if intake is not None and intake["from"] == "compression (crank speed)":
        intake.update(value_pa=fit.p_int, sigma_pa=fit.p_int_sigma, prior_pa=list(fit.p_int_prior))
        meas = dataclasses.replace(meas, p_int=float(fit.p_int))  # the traces' intake pressure (fit.glob's c_ivc = 1)
    if intake is not None:
        intake["identified"] = bool(intake["sigma_pa"] is not None and math.isfinite(intake["sigma_pa"])
                                    and intake["sigma_pa"] <= INTAKE_IDENTIFIED_RATIO * intake["prior_pa"][1])
    grid = meas.grid_deg
    p_eng, s_eng = traces_on_engine_grid(fit, spec, grid)
    ch = meas.channels if meas.channels is not None else bench_cycle_channels(bench, grid)
    ests, summ, fit_rows = {}, {}, {}
    for c in context.cylinders:
        i = c - 1
        ests[c] = PressureEstimate(grid, p_eng[i], np.maximum(s_eng[i], 0.0), np.ones(grid.size, bool), "combustion",
                                   {"params": dict(zip(PARAM_NAMES, map(float, fit.params[i])))})
        row = _summary_row(fit.metrics[i], fit.sigma[i])
        row["wiebe"] = {k: float(v) for k, v in zip(PARAM_NAMES, fit.params[i])}
        row["wiebe_sigma"] = {k: _finite_or_none(v) for k, v in zip(PARAM_NAMES, fit.params_sigma[i])}
        _intake_row(row, meas, intake)
        fit_rows[c] = {k: (_finite_or_none(v) if isinstance(v, float) else v) for k, v in row.items()}
        summ[c] = {"source": "model fit", **fit_rows[c]}
    # an instrumented cylinder is its own recording (the transducers used), the fit kept beside it
    from_rec, not_used, rec_assumed = {}, [], []
    if options.from_recording and fit.transducers:
        for c in context.cylinders:
            if not any(int(k) == c for k in bench.pressure):
                continue
            est, rm, why = recorded_cylinder(bench, spec, c, grid, ch)
            if why is not None:
                summ[c]["recording_not_used"] = why
                not_used.append({"flag": "recording_not_used", "cylinder": int(c), "count": 1,
                                 "detail": f"cylinder {c}: reported from the model fit, its recording not used: {why}"})
                continue
            ests[c] = est
            row = _summary_row({k: rm[k] for k in METRIC_KEYS}, rm["sigma"])
            summ[c] = {"source": "recording",
                       **{k: (_finite_or_none(v) if isinstance(v, float) else v) for k, v in row.items()},
                       "n_cycles": rm["n_cycles"], "sigma_from": RECORDING_SIGMA,
                       # the fit's Wiebe parameters (a recording has none), under their documented keys
                       "wiebe": fit_rows[c]["wiebe"], "wiebe_sigma": fit_rows[c]["wiebe_sigma"], "fit": fit_rows[c]}
            from_rec[c] = rm["n_cycles"]
            rec_assumed.append(assumed_entry(
                f"cylinder {c}'s result", "its pegged, cycle-averaged recording", "",
                f"the transducer of cylinder {c} ({rm['n_cycles']} cycles averaged, pegged to the intake pressure "
                f"over own angle {PEGGING_WINDOW_DEG[0]:g}..{PEGGING_WINDOW_DEG[1]:g} deg, assumed procedure); "
                f"1-sigma: {RECORDING_SIGMA}; the model fit's values under summary[{c}]['fit']"))
    for c, row in summ.items():  # the engine's intake pressure [Pa] beside every cylinder's result
        if row["source"] == "recording":
            _intake_row(row, meas, intake)
    calib = {
        "engine": context.engine_source,
        "load_side": ("from the engine description" if not load_assumed else
                      "assumed: DC13 preset data sheet (the engine description has none)" if spec.load is not None
                      else NO_LOAD_SIDE),
        "identified_from_this_recording": {
            "loss_torque_nm": fit.loss_torque, "loss_torque_nominal_nm": fit.loss_torque_nominal,
            **{k: float(v) for k, v in zip(GLOBAL_NAMES, fit.glob)},
            **({} if intake is None else {"intake_pressure_pa": float(meas.p_int),
                                         "intake_pressure_sigma_pa": _finite_or_none(intake["sigma_pa"]),
                                         "intake_pressure_from": intake["from"],
                                         "intake_pressure_identified": intake["identified"]})},
        "inputs": ("flywheel speed harmonics" + (", brake torque" if opt.use_balance else "") + ", manifold pressures"
                   + (f", measured cylinders {list(fit.transducers)} as known input" if fit.transducers else
                      "; no cylinder-pressure transducer used")),
        "mechanics": "not identified from one recording (stiffness and inertia need several working points: "
                     "vsensor calibrate)",
        "below_mode_check": None if mode is None else {
            "f_mode_hz": mode["f_mode_hz"], "f_max_hz": mode["f_max_hz"], "consistent": mode["consistent"],
            "differences": {str(c): {k: _finite_or_none(v) for k, v in d.items()} for c, d in mode["differences"].items()}},
        "fit": {"nfev": fit.nfev, "time_s": fit.time_s, "residual_rms": fit.residual_rms, "n_harmonics": opt.n_harm,
                "wheel": meas.wheel, "n_cycles": meas.n_cycles},
    }
    st = opt.settings
    if spec.load is None:
        extra_assumed.append(assumed_entry("load side", "none: the shaft ends at the flywheel", "", NO_LOAD_SIDE))
    extra_assumed += [
        assumed_entry("inlet valve closing", float(st.ivc_deg), "deg own angle",
                      "assumed data-sheet value (PressureSettings; c_ivc absorbs its error)"),
        assumed_entry("blow-down decay after exhaust opening", float(st.blowdown_deg), "deg",
                      "assumed (PressureSettings)"),
        assumed_entry("loss-torque prior", float(fit.loss_torque_nominal), "N m",
                      f"the engine's friction and auxiliary models at {meas.rpm:.0f} RPM and {meas.oil_degC:.4g} "
                      f"degC, 1-sigma {opt.sigma_loss:g} N m (FitOptions)"),
        assumed_entry("Wiebe and thermodynamic priors (mean, 1-sigma)",
                      {"shape": list(opt.prior_m), "duration_deg": list(opt.prior_dur),
                       "gamma_c": list(opt.prior_gamma_c), "gamma_e": list(opt.prior_gamma_e),
                       "c_ivc": list(opt.prior_c_ivc)}, "",
                      "assumed (FitOptions)"),
        assumed_entry("pumping-loss prior (mean, 1-sigma)",
                      [float(x) for x in (fit.dp_pump_prior or opt.prior_dp_pump)], "bar",
                      "the valve-flow pressure drop at this mean piston speed and the measured manifold "
                      "densities (combustion.throttling_dp_bar, Heywood 1988 §6.3)" if opt.pump_from_flow
                      else "assumed (FitOptions.prior_dp_pump)")]
    inputs, assumed = describe_inputs(bench, spec, meas.wheel if context.wheel is None else context.wheel,
                                      transducers=fit.transducers, engine_source=context.engine_source,
                                      load_side=calib["load_side"], assumed=extra_assumed)
    assumed += rec_assumed
    tr = inputs["transducers"]
    tr["reported_from_recording"] = sorted(from_rec)
    if from_rec:
        tr["detail"] += f"; cylinders {sorted(from_rec)} reported from their pegged, cycle-averaged recording"
    if not_used:
        tr["detail"] += (f"; cylinders {[q['cylinder'] for q in not_used]} reported from the model fit "
                         "(recording not usable: see quality)")
    if not opt.use_balance:
        inputs["brake_torque"]["used"] = False
    if spec.load is None:  # no load side modelled: not taken from the engine description
        inputs["load_side"]["used"] = False
        inputs["load_side"]["source"] = "not described"
    assumptions = {"channels": dict(bench.meta.get("assumed_channels") or {}), "wheel": context.wheel,
                   "phase_from": inputs["crank_wheel"]["phase_from"], "others": "combustion model (all cylinders fitted)",
                   "reference_cylinder": None, "inputs_used": inputs, "assumed": assumed}
    quality = list(meas.quality) + not_used
    if spec.load is None:  # the consequence said, not only recorded
        quality.append({"flag": "load_side_not_modelled", "count": 1,
                        "detail": "the engine describes no load side, so the shaft ends at the flywheel: the speed "
                                  "harmonics near the coupling or driveline mode are misread and the cylinders' "
                                  "shares of the work (their IMEP) can be off by several per cent; describe the "
                                  "load side, or let vsensor calibrate identify one from recordings with transducers"})
    if intake is not None and intake["identified"]:  # never a silent 1 bar (a throttled engine sits far below)
        assumptions["channels"]["intake_pressure"] = (
            f"intake pressure = {meas.p_int:.6g} Pa (1-sigma {intake['sigma_pa']:.3g} Pa) identified from the "
            f"{intake['from']}; not recorded (the assumed reference was {intake['reference_pa']:.6g} Pa)")
        quality.append({"flag": "intake_pressure_identified", "count": 1,
                        "detail": f"intake-manifold pressure not recorded: {meas.p_int:.6g} Pa, 1-sigma "
                                  f"{intake['sigma_pa']:.3g} Pa, identified from the {intake['from']} (p_IVC and "
                                  "the pumping loop follow it); record it for a direct value (vsensor import --intake COLUMN)"})
    elif "intake_pressure" in assumptions["channels"]:
        quality.append({"flag": "intake_pressure_assumed", "count": 1,
                        "detail": f"intake-manifold pressure not recorded and not identifiable from the "
                                  f"{'data' if intake is None else intake['from']}: {meas.p_int:.6g} Pa"
                                  + ("" if intake is None or intake["sigma_pa"] is None else
                                     f" (1-sigma {intake['sigma_pa']:.3g} Pa, prior-dominated)")
                                  + " (p_IVC and the pumping loop follow it); record it (vsensor import --intake COLUMN)"})
    if mode is not None and not mode["consistent"]:
        for c in context.cylinders:
            d = mode["differences"][c]
            quality.append({"flag": "uncertain", "cylinder": int(c), "count": 1, "detail": (
                f"cylinder {c}: the harmonics above the data sheet's first torsional mode ({mode['f_mode_hz']:.0f} Hz) "
                f"disagree with those below {mode['f_max_hz']:.0f} Hz (CA50 {d['ca50_deg']:+.1f} deg, peak pressure "
                f"{100 * d['p_max_rel']:+.1f} %, IMEP {100 * d['imep_rel']:+.1f} % full fit minus below-mode fit): "
                "the shaft's description is not good enough at this speed — not trustworthy (calibrate the "
                f"mechanics, or fit below the mode: FitOptions(f_max_hz={mode['f_max_hz']:.0f}))")})
    for c, row in summ.items():  # the fit's residual says nothing of a recorded cylinder
        quality += uncertainty_flags({c: row}, fit.residual_rms if row["source"] == "model fit" else None)
    return BenchEstimate(cad=None, channels=ch, separations={}, estimates=ests, summary=summ, grid_deg=grid,
                         assumptions=assumptions, combustion=fit, calibration=calib, measurement=meas,
                         quality=quality, options=options)


def _intake_row(row: dict, meas, intake: dict | None) -> None:
    """Put the intake-manifold pressure [Pa], its 1-σ [Pa] (None where recorded) and where it
    comes from into a summary row."""
    row["intake_pressure_pa"] = float(meas.p_int)
    row["sigma"]["intake_pressure_pa"] = None if intake is None else _finite_or_none(intake["sigma_pa"])
    row["intake_pressure_from"] = "recorded" if intake is None else (
        f"identified from the {intake['from']}" if intake["identified"] else
        f"assumed (not identifiable from the {intake['from']})")


#: An intake pressure counts as identified (not assumed) where its posterior 1-σ is at most
#: this fraction of its prior's: the data then carry at least three quarters of what is
#: known of it (1 − 0.5²).
INTAKE_IDENTIFIED_RATIO = 0.5


def _unrecorded_intake(meas, spec: EngineSpec, opt: FitOptions):
    """What stands in for an intake channel the recording lacks (``meas.p_int`` is then
    the assumed reference).

    With pegged transducers fitted: the polytropic compression of the recorded cylinders
    gives the pegging's offset (:func:`vsensor.estimators.combustion.intake_from_compression`);
    the traces, the cycle channels and ``p_int`` move by it. Crank only: the fit identifies
    the intake pressure from the compression torque (``FitOptions.identify_intake``).

    Parameters
    ----------
    meas : Measurement
        The measurement, its ``p_int`` [Pa] the assumed reference.
    spec : EngineSpec
        The engine (volumes [m³]).
    opt : FitOptions
        The fit's options.

    Returns
    -------
    meas : Measurement
        The measurement (re-pegged where the transducers give the intake pressure).
    opt : FitOptions
        The options (``identify_intake`` set when crank only).
    intake : dict
        ``from`` (what identifies it), ``reference_pa`` [Pa] (the assumed value), and with
        transducers ``value_pa``, ``sigma_pa`` [Pa] and ``prior_pa`` (mean, σ) [Pa].
    """
    ref = float(meas.p_int)
    if opt.use_transducers and meas.p_meas:
        pc = intake_from_compression(meas.p_meas, meas.grid_deg, spec, (opt.prior_gamma_c[0], 0.02))
        d = pc["offset_pa"]
        ch = meas.channels
        p_meas = {c: np.asarray(p, float) + d for c, p in meas.p_meas.items()}
        if ch is not None:
            ch = dataclasses.replace(
                ch, intake=np.asarray(ch.intake, float) + d, pressure=dict(p_meas),
                intake_cycles=None if ch.intake_cycles is None else np.asarray(ch.intake_cycles, float) + d)
        meas = dataclasses.replace(meas, p_int=ref + d, p_meas=p_meas, channels=ch)
        return meas, opt, {"from": "pegged compression of the recorded cylinders", "reference_pa": ref,
                           "value_pa": ref + d, "sigma_pa": pc["sigma_pa"],
                           "prior_pa": [ref, float(opt.prior_intake_pa[1])]}
    opt = dataclasses.replace(opt, identify_intake=True)
    return meas, opt, {"from": "compression (crank speed)", "reference_pa": ref, "value_pa": ref,
                       "sigma_pa": None, "prior_pa": list(opt.prior_intake_pa)}


def _combustion_meta(result) -> dict:
    """The combustion method's estimate-file keys: ``transducers`` (bool),
    ``from_recording`` (bool) and ``reported_from_recording`` (the cylinders reported from
    their own recording, 1-based)."""
    rec = sorted(int(c) for c, s in result.summary.items() if s.get("source") == "recording")
    return {"transducers": bool(result.options.transducers), "from_recording": bool(result.options.from_recording),
            "reported_from_recording": rec}


# ----------------------------------------------------------------------------- the thesis's chain
def run_thesis_chain(bench, engine: EngineSpec, options: SeparationOptions, context, method: str = "rts"
                     ) -> BenchEstimate:
    """The thesis's chain on one recording: T_CAD → separation (Eq. 5.3) → ``method``.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording, its missing channels completed.
    engine : EngineSpec
        The nominal engine (no load-side model needed).
    options : vsensor.estimators.separation.SeparationOptions
        ``others`` (default :func:`vsensor.estimators.separation.default_others`),
        crankshaft model, debias, reference cylinder and Kalman implementation.
    context : vsensor.estimators.registry.EstimateContext
        Cylinders, wheel, progress bar and an optional precomputed T_CAD (``cad``).
    method : {"rts", "kalman", "inverse"}
        The pressure estimator (:func:`vsensor.estimators.pressure.estimate_from_separation`).

    Returns
    -------
    BenchEstimate
        T_CAD, the cycle-averaged channels, each cylinder's separation [N m], pressure
        estimate [Pa] (with 1-σ) and summary; ``options`` with ``others`` and
        ``reference_cylinder`` as used.
    """
    spec = engine
    reference = options.reference_cylinder
    if reference is None:
        reference = default_reference_cylinder(bench)
    others = default_others(bench) if options.others is None else options.others
    if others_name(others) == "measured":  # before the signal chain runs
        require_reference_transducer(bench, reference, bench.pressure)
    cad = crank_torque(bench, spec, wheel=context.wheel) if context.cad is None else context.cad
    grid, _, _ = cad_cycle_arrays(cad)
    ch = bench_cycle_channels(bench, grid)
    seps, ests, summ = {}, {}, {}
    for c in tqdm(context.cylinders, desc="cylinders", disable=not context.progress):
        seps[c] = separate_cylinder(cad, bench, spec, c, others=others, reference_cylinder=reference,
                                    channels=ch, debias=options.debias)
        if options.crankshaft == "dynamic":
            seps[c] = separate_cylinder_dynamic(seps[c], spec)
        ests[c] = estimate_from_separation(seps[c], method=method, impl=options.impl)
        summ[c] = summarize(ests[c], spec, c)
    used_ref = reference if others_name(others) == "measured" else None
    name = others_name(others)
    extra = [assumed_entry("the other cylinders' pressures", name, "",
                           f"cylinder {used_ref}'s transducer shifted to their firing (the thesis, Eq. 5.3)"
                           if name == "measured" else "given explicitly" if name == "explicit" else
                           f"assumed: the {name} pressure (transducer-free)")]
    inputs, assumed = describe_inputs(bench, spec, context.wheel if context.wheel is not None else getattr(cad, "wheel", None),
                                      transducers=(used_ref,) if used_ref is not None else (),
                                      engine_source=context.engine_source, assumed=extra)
    if getattr(cad, "phase_from", None):
        inputs["crank_wheel"]["phase_from"] = cad.phase_from
    assumptions = {"channels": dict(bench.meta.get("assumed_channels") or {}),
                   "wheel": getattr(cad, "wheel", None), "phase_from": getattr(cad, "phase_from", "") or None,
                   "others": name, "reference_cylinder": used_ref, "inputs_used": inputs, "assumed": assumed}
    return BenchEstimate(cad=cad, channels=ch, separations=seps, estimates=ests, summary=summ, grid_deg=grid,
                         assumptions=assumptions, quality=list(getattr(cad, "quality", []) or []),
                         options=dataclasses.replace(options, others=others, reference_cylinder=used_ref))


def _chain_meta(result) -> dict:
    """The thesis methods' estimate-file keys: ``others``, ``debias``, ``crankshaft``,
    ``assumption``, ``reference_cylinder``, ``phase_from``."""
    o, a = result.options, result.assumptions
    first = next(iter(result.separations.values()), None)
    return {"others": a["others"], "debias": bool(o.debias), "crankshaft": o.crankshaft,
            "assumption": first.assumption if first is not None else None,
            "reference_cylinder": a["reference_cylinder"], "phase_from": a["phase_from"]}


def _chain(method: str):
    def run(bench, engine, options, context):
        return run_thesis_chain(bench, engine, options, context, method=method)

    run.__name__ = run.__qualname__ = f"run_{method}"
    run.__doc__ = f"``run_thesis_chain(..., method={method!r})`` (registry protocol)."
    return run


# ----------------------------------------------------------------------------- registrations
#: The model-based fit of every cylinder to the flywheel-speed harmonics (beyond the thesis).
COMBUSTION = EstimatorInfo(
    name="combustion", options_type=CombustionOptions, needs=Needs(), run=run_combustion,
    summary="model-based joint fit of all cylinders to the flywheel harmonics (the default; without a "
            "described load side the shaft ends at the flywheel)",
    default_rank=0, file_meta=_combustion_meta)
#: Separation + Kalman filter and RTS smoother (the thesis).
RTS = EstimatorInfo(name="rts", options_type=SeparationOptions, needs=Needs(), run=_chain("rts"),
                    summary="Kalman + RTS smoother (the thesis)", default_rank=10, file_meta=_chain_meta)
#: Separation + Kalman filter only.
KALMAN = EstimatorInfo(name="kalman", options_type=SeparationOptions, needs=Needs(), run=_chain("kalman"),
                       summary="filter only", file_meta=_chain_meta)
#: Separation + inverse crank-slider.
INVERSE = EstimatorInfo(name="inverse", options_type=SeparationOptions, needs=Needs(), run=_chain("inverse"),
                        summary="inverse crank-slider", file_meta=_chain_meta)
