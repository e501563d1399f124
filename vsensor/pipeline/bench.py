"""Every cylinder's pressure estimate from one bench recording, by any registered estimator
(the chain behind ``vsensor estimate``).

:func:`estimate_bench` completes the bench's missing channels, picks the wheel, maps its
keywords onto the chosen estimator's options dataclass and runs it through the registry
(:mod:`vsensor.estimators.registry`): the model-based ``"combustion"`` fit (the default
on every engine; without a load side its shaft ends at the flywheel) or the thesis's chain (T_CAD →
cylinder separation Eq. 5.3 → ``"rts"``, ``"kalman"`` or ``"inverse"``, §5.3–5.5). The
result is one type, :class:`~vsensor.estimators.registry.BenchEstimate`, whose ``method`` says which estimator made it.

``ALL_METHODS``, ``DEFAULT_METHOD`` and :func:`default_method` are derived from the
registry (kept here for the callers that import them from this module).
"""

from __future__ import annotations

import dataclasses

from vsensor.errors import VsensorError
from vsensor.estimators import registry
from vsensor.estimators.combustion import FitOptions, loss_map_prior, with_learned_priors
from vsensor.estimators.registry import BenchEstimate, EstimateContext, assumed_entry, summarize, uncertainty_flags
from vsensor.io.engine import (EngineFile, combustion_priors, harmonic_limit, identified_load_side, loss_map,
                               sigma_scale, with_learned_wheel)
from vsensor.signals.cad import default_wheel
from vsensor.signals.channels import complete_channels
from vsensor.spec import EngineSpec

__all__ = [
    "ALL_METHODS",
    "DEFAULT_METHOD",
    "default_method",
    "estimate_bench",
]

#: The keywords of :func:`estimate_bench` that are options of one estimator family, mapped
#: onto the fields of the same name of the chosen estimator's options dataclass.
OPTION_KEYWORDS = ("others", "reference_cylinder", "impl", "debias", "crankshaft", "transducers", "fit_options")


def __getattr__(name):
    # ALL_METHODS / DEFAULT_METHOD follow the registry (an estimator registered later is listed too)
    if name == "ALL_METHODS":
        return registry.names()
    if name == "DEFAULT_METHOD":
        ranked = [registry.get(n) for n in registry.names() if registry.get(n).default_rank is not None]
        return min(ranked, key=lambda i: i.default_rank).name
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def default_method(spec: EngineSpec) -> str:
    """The method :func:`estimate_bench` uses when none is asked for
    (:func:`vsensor.estimators.registry.default_for`).

    Parameters
    ----------
    spec : EngineSpec
        The engine description.

    Returns
    -------
    str
        ``"combustion"`` (the most accurate on every engine set measured) on every engine,
        never a silent fall-back: with the load side described, with the DC13 preset's
        assumed data sheet, or, on another engine described without one, with the shaft
        ending at the flywheel (the consequence recorded in the result's
        ``calibration["load_side"]`` and ``assumptions``). The thesis's chain (``"rts"``,
        ``"kalman"``, ``"inverse"``) is run when asked for.
    """
    return registry.default_for(spec)


def estimate_bench(bench, cylinders=None, method: str | None = None, others=None, wheel=None,
                   cad=None, reference_cylinder: int | None = None, impl: str | None = None, progress: bool = False,
                   debias: bool | None = None, crankshaft: str | None = None, engine=None,
                   transducers: bool | None = None, fit_options=None, options=None) -> BenchEstimate:
    """Every cylinder's pressure and combustion parameters from one bench recording.

    ``method="combustion"`` (default, beyond the thesis): the model-based estimator
    (:mod:`vsensor.estimators.combustion`), fitted to the flywheel-speed harmonics through
    the engine + load-side chain. The thesis's methods (``"rts"``, ``"kalman"``,
    ``"inverse"``) run the chapter-5 pipeline: T_CAD → cylinder separation (Eq. 5.3) →
    pressure estimate of every cylinder. Any other registered estimator
    (:mod:`vsensor.estimators.registry`) is run the same way.

    The option keywords (``others`` … ``fit_options``) belong to one estimator family each;
    None means "not given" (the estimator's default). Giving one the chosen method does not
    understand raises :class:`~vsensor.errors.VsensorError` naming the method and the
    keyword (e.g. ``others`` with ``"combustion"``, which fits every cylinder itself);
    ``cad`` is a shared input that estimators not built on T_CAD ignore.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (bench file only; the truth is never read).
    cylinders : iterable of int, optional
        Cylinders to estimate (1-based); default all.
    method : str, optional
        A registered estimator (``"combustion"``, ``"rts"``, ``"kalman"``, ``"inverse"``
        built in); default :func:`default_method`.
    others : {"measured", "model", "motored"} or ndarray, optional
        Thesis chain: what the separation assumes of the other cylinders' pressures
        (:data:`vsensor.estimators.separation.ASSUMPTIONS`); an array (n_cyl, N) [Pa] on the
        CAD grid gives them explicitly. Default
        :func:`vsensor.estimators.separation.default_others`: ``"measured"`` if the bench
        has a cylinder-pressure transducer, else ``"model"``.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        Crank-angle sensor (see :func:`vsensor.signals.cad.crank_torque`); default the
        optical disk if recorded, else the inductive wheel.
    cad : vsensor.signals.cad.CadTorque, optional
        A precomputed T_CAD [N m] of this bench (the thesis chain skips the signal chain).
    reference_cylinder : int, optional
        Thesis chain: the cylinder whose measured pressure stands in for the others with
        ``others="measured"``; default 6 if measured (the thesis's choice), else the lowest
        measured cylinder.
    impl : {"numpy", "filterpy"}, optional
        Thesis chain: Kalman implementation (same numbers); default ``"numpy"``.
    progress : bool
        Show a progress bar over the cylinders.
    debias : bool, optional
        Thesis chain: remove the separation's constant torque bias [N m] found on the gas
        exchange (:func:`vsensor.estimators.separation.separate_cylinder_arrays`); default
        False.
    crankshaft : {"rigid", "dynamic"}, optional
        Thesis chain: ``"dynamic"`` (beyond the thesis) replaces the rigid-body separation
        by the harmonic inversion of the nominal 9-DOF model
        (:func:`vsensor.estimators.separation.separate_cylinder_dynamic`); default
        ``"rigid"``.
    engine : EngineSpec or vsensor.io.engine.EngineFile, optional
        The engine description to use (e.g. a calibrated one, ``vsensor calibrate``);
        default the bench file's nominal engine. An engine file's learned wheel (its tooth
        offsets, :func:`vsensor.io.engine.with_learned_wheel`) is applied to the bench, and
        its loss map (:func:`vsensor.io.engine.loss_map`) becomes the combustion fit's
        loss-torque prior (``FitOptions.loss_map``, unless ``fit_options`` brings its own;
        stated in ``assumptions``), its harmonic limit (:func:`vsensor.io.engine.harmonic_limit`)
        the fit's ``FitOptions.f_max_hz`` (unless ``fit_options`` sets one), and its
        model-error scale (:func:`vsensor.io.engine.sigma_scale`) widens a crank-only
        fit's 1-σ (both stated in ``assumptions``), and its learned combustion priors
        (``identified.combustion_priors``, :func:`vsensor.estimators.combustion.with_learned_priors`)
        replace the fit's default Wiebe-shape, trapping and exponent priors (unless
        ``fit_options`` sets them; stated in ``assumptions``). Without a load side the combustion fit uses
        the DC13 preset's assumed data sheet for the DC13 and ends any other engine's shaft
        at the flywheel (:func:`vsensor.spec.engine_with_load`, recorded in ``calibration``).
    transducers : bool, optional
        Combustion: fit the recorded cylinders' pegged pressures too (they identify the
        thermodynamic globals and the loss torque of this recording); default True.
    fit_options : vsensor.estimators.combustion.FitOptions, optional
        Combustion: options of the fit.
    options : dataclass instance, optional
        The chosen estimator's complete options (its ``options_type``); the keywords above
        override single fields.

    Returns
    -------
    vsensor.estimators.registry.BenchEstimate
        ``method``, the options used, the cycle-averaged channels, each cylinder's pressure
        estimate [Pa] (with 1-σ) and summary (IMEP [Pa], peak pressure [Pa] and its
        location [deg], combustion metrics), plus what the method adds (T_CAD and the
        separations, or the combustion fit and its calibration record).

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
    lmap, lmap_source, engine_file = None, None, None
    if isinstance(engine, EngineFile):  # an engine file: its spec, the wheel and the loss map it learned
        engine_file = engine
        bench = with_learned_wheel(bench, engine)
        lmap, lmap_source = loss_map(engine), engine.source
        engine = engine.spec
    spec = bench.spec if engine is None else engine
    info = registry.get(default_method(spec) if method is None else method)
    given = {"others": others, "reference_cylinder": reference_cylinder, "impl": impl, "debias": debias,
             "crankshaft": crankshaft, "transducers": transducers, "fit_options": fit_options}
    opts = registry.make_options(info, options, **given)
    if lmap is not None and "fit_options" in info.option_names and \
            (opts.fit_options is None or opts.fit_options.loss_map is None):
        opts = dataclasses.replace(opts, fit_options=dataclasses.replace(opts.fit_options or FitOptions(),
                                                                         loss_map=lmap))
    else:
        lmap = None
    hlim = None if engine_file is None else harmonic_limit(engine_file)
    if hlim is not None and hlim.get("f_max_hz") is not None and "fit_options" in info.option_names and \
            (opts.fit_options is None or opts.fit_options.f_max_hz is None):
        opts = dataclasses.replace(opts, fit_options=dataclasses.replace(opts.fit_options or FitOptions(),
                                                                         f_max_hz=float(hlim["f_max_hz"])))
    else:
        hlim = None
    learned = combustion_priors(engine_file) if engine_file is not None and "fit_options" in info.option_names \
        else None
    if learned is not None:
        base = opts.fit_options or FitOptions()
        fo = with_learned_priors(base, learned["priors"], f"{engine_file.source}: identified.combustion_priors")
        used = {k: v for k, v in learned["priors"].items() if getattr(fo, k) != getattr(base, k)}
        learned = dict(learned, priors=used) if used else None
        if used:
            opts = dataclasses.replace(opts, fit_options=fo)
    cyls = tuple(range(1, spec.n_cyl + 1)) if cylinders is None else tuple(int(c) for c in cylinders)
    for c in cyls:
        if not 1 <= c <= spec.n_cyl:
            raise VsensorError(f"cylinder {c} is not in 1..{spec.n_cyl}")
    bench = complete_channels(bench, spec)
    if wheel is None:
        wheel = default_wheel(bench)
    context = EstimateContext(cylinders=cyls, wheel=wheel, progress=bool(progress), cad=cad,
                              engine_source="bench file (nominal)" if engine is None else "given engine")
    res = registry.estimate(info, bench, spec, opts, context)
    if lmap is not None and res.measurement is not None:
        _state_loss_map(res, lmap, lmap_source)
    if hlim is not None and res.measurement is not None:
        res.assumptions.setdefault("assumed", []).append(assumed_entry(
            "harmonic limit of the fit", float(hlim["f_max_hz"]), "Hz",
            f"the engine file {engine_file.source} (identified.harmonics): harmonics above "
            f"{hlim.get('ratio')} x the calibrated first torsional mode ({hlim.get('first_mode_hz')} Hz) left out, "
            "chosen on the calibration points' transducers"))
    if learned is not None and res.measurement is not None:
        res.assumptions.setdefault("assumed", []).append(assumed_entry(
            "combustion priors", {k: [float(x) for x in v] for k, v in learned["priors"].items()}, "-",
            f"the engine file {engine_file.source} (identified.combustion_priors): (mean, 1-sigma) learned on the "
            f"transducers of the calibration points ({', '.join(learned.get('points', []))}) in place of the defaults"))
    found = None if engine_file is None else identified_load_side(engine_file)
    if found is not None and found["identified"] and res.measurement is not None:
        _state_load_side(res, found, engine_file.source)
    if engine_file is not None and res.combustion is not None and res.measurement is not None:
        _widen_sigma(res, engine_file)
    return res


def _state_load_side(res: BenchEstimate, found: dict, source: str) -> None:
    """State among the result's inputs and assumptions that its load side is the minimal one
    ``vsensor calibrate`` identified (``identified.load_side``), not a described one;
    ``res`` is modified in place."""
    f = found.get("coupling_mode_hz")
    detail = (f"identified by vsensor calibrate (the engine file {source}, identified.load_side): a coupling and one "
              f"driven inertia, coupling mode {f:.3g} Hz" if isinstance(f, (int, float)) else
              f"identified by vsensor calibrate (the engine file {source}, identified.load_side)")
    used = (res.assumptions.get("inputs_used") or {}).get("load_side")
    if isinstance(used, dict):
        used.update({"used": True, "source": "identified", "detail": detail})
    over = "the described load side" if found.get("described") else "the shaft ending at the flywheel"
    res.assumptions.setdefault("assumed", []).append(assumed_entry(
        "load side", "minimal (coupling + driven inertia)", "", detail + "; chosen on the calibration points' "
        f"transducers over {over}"))


def _widen_sigma(res: BenchEstimate, engine: EngineFile) -> None:
    """Widen a crank-only combustion estimate's 1-σ by the engine file's measured model-error
    factors for its wheel (``identified.sigma_scale``,
    :func:`vsensor.pipeline.calibrate.sigma_scales`), state it among the assumptions and
    flag the cylinders that become too uncertain; ``res`` is modified in place. With
    transducers in the fit nothing is widened (the factors were measured crank only) and
    the assumptions say so."""
    wheel = res.measurement.wheel
    entry = sigma_scale(engine, wheel)
    if entry is None:
        return
    sc = entry["scale"]
    a = res.assumptions.setdefault("assumed", [])
    if res.combustion.transducers:
        a.append(assumed_entry("model-error scale of the 1-sigma", "not applied", "",
                               f"the engine file {engine.source} (identified.sigma_scale.{wheel}) measured it crank "
                               "only; the transducers in this fit hold the model"))
        return
    widened = {}
    for c, row in res.summary.items():
        if row.get("source") != "model fit":
            continue
        sg = row.get("sigma") or {}
        for k, f in sc.items():
            if sg.get(k) is not None:
                sg[k] = float(sg[k]) * float(f)
        widened[c] = row
        est = res.estimates.get(c)
        if est is not None and "p_max_pa" in sc:  # the trace's 1-σ as its peak's
            est.sigma = est.sigma * float(sc["p_max_pa"])
    a.append(assumed_entry("model-error scale of the 1-sigma", {k: float(v) for k, v in sc.items()}, "-",
                           f"the engine file {engine.source} (identified.sigma_scale.{wheel}): the crank-only "
                           f"1-sigma widened by these factors, measured on {entry.get('n', '?')} instrumented "
                           f"cylinders of the calibration points ({', '.join(entry.get('points', []))}); the trace's "
                           "1-sigma by the peak pressure's"))
    flagged = {q.get("cylinder") for q in res.quality if q.get("flag") == "uncertain"}
    res.quality += [q for q in uncertainty_flags(widened) if q["cylinder"] not in flagged]


def _state_loss_map(res: BenchEstimate, lmap: dict, source: str) -> None:
    """Replace the result's loss-torque-prior assumption by the engine file's loss map
    (mean [N m] and 1-σ [N m] at the record's speed and brake torque, and any widening
    outside the map's range); ``res`` is modified in place."""
    m = res.measurement
    prior = loss_map_prior(lmap, m.rpm, m.brake_torque, m.oil_degC)
    entry = assumed_entry("loss-torque prior", float(prior["mean_nm"]), "N m",
                          f"the engine file {source} (identified.loss_map): {prior['note']}")
    entry["sigma_nm"] = float(prior["sigma_nm"])
    entry["in_range"] = bool(prior["in_range"])
    a = res.assumptions.setdefault("assumed", [])
    a[:] = [x for x in a if x.get("what") != "loss-torque prior"] + [entry]
    if res.calibration is not None:
        res.calibration["loss_prior"] = {"source": f"the engine file {source} (identified.loss_map)", **prior}
