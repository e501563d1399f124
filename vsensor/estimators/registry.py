"""The estimator protocol and registry: one place to add a way of estimating every
cylinder's pressure from a bench recording.

Every estimator is described once by an :class:`EstimatorInfo`: its name, the dataclass of
the options it understands, what it needs of the recording and the engine
(:class:`Needs`, checked with a clear error before it runs), a one-line summary (the
``vsensor estimate --help`` text) and the function that runs it,
``run(bench, engine, options, context) -> BenchEstimate``. Registered estimators are
listed by :func:`names`, looked up by :func:`get`, and :func:`default_for` picks the one
used when none is asked for. :func:`estimate` checks the needs, runs the estimator and
stamps the result with its method's name; :func:`vsensor.pipeline.bench.estimate_bench`,
the command line, the batch runs, the scoring and the estimate file are all driven from
here, so adding an estimator is one module and one :func:`register` line (book, API
reference, "Adding an estimator").

The built-in estimators (:mod:`vsensor.estimators.builtin`) are registered when
``vsensor.estimators`` is imported: ``"combustion"`` (the model-based fit, the default
where the engine's load side is described or assumed) and the thesis's chain ``"rts"``,
``"kalman"``, ``"inverse"`` (cylinder separation Eq. 5.3 + pressure estimator, §5.3–5.5).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from vsensor.analysis import combustion_metrics, combustion_peak, imep
from vsensor.errors import DataError, VsensorError
from vsensor.spec import EngineSpec, engine_with_load

__all__ = [
    "Needs",
    "EstimateContext",
    "EstimatorInfo",
    "BenchEstimate",
    "summarize",
    "register",
    "unregister",
    "get",
    "names",
    "describe_methods",
    "default_for",
    "make_options",
    "check_needs",
    "estimate",
    "options_meta",
]

#: The wheel kinds of a bench recording (:func:`vsensor.signals.cad.crank_torque`).
WHEEL_KINDS = ("optical", "inductive")


# ----------------------------------------------------------------------------- protocol
@dataclass(frozen=True)
class Needs:
    """What an estimator needs of the recording and the engine description.

    Parameters
    ----------
    transducer : bool
        At least one cylinder-pressure transducer on the bench.
    load_side : bool
        The engine's load side described, or assumed by
        :func:`vsensor.spec.engine_with_load` (the DC13 preset's data sheet).
    wheels : tuple of str
        The wheel kinds (``"optical"``, ``"inductive"``) whose edges it can use.
    """

    transducer: bool = False
    load_side: bool = False
    wheels: tuple = WHEEL_KINDS


@dataclass(frozen=True)
class EstimateContext:
    """What every estimator gets besides its options (shared by all of them).

    Parameters
    ----------
    cylinders : tuple of int
        The cylinders to estimate (1-based, checked against the engine).
    wheel : str or vsensor.signals.wheel.Wheel
        The crank-angle sensor: ``"optical"``, ``"inductive"`` or a (calibrated) wheel.
    progress : bool
        Show a progress bar where the estimator has a loop worth one.
    engine_source : str
        Where the engine description came from (``"bench file (nominal)"`` or
        ``"given engine"``), for the result's ``calibration`` record.
    cad : vsensor.signals.cad.CadTorque or None
        A precomputed T_CAD of the recording (Eq. 4.15): used by estimators built on the
        CAD chain, ignored by the others (the combustion fit measures the speed harmonics
        itself).
    """

    cylinders: tuple
    wheel: object
    progress: bool = False
    engine_source: str = "bench file (nominal)"
    cad: object = None


@dataclass(frozen=True)
class EstimatorInfo:
    """One registered estimator.

    Parameters
    ----------
    name : str
        The method's name (``--method NAME``, ``BenchEstimate.method``).
    options_type : type
        A dataclass of the options it understands (default-constructible; its docstring
        gives the units). :func:`vsensor.pipeline.bench.estimate_bench` maps its keywords
        of the same names onto it.
    needs : Needs
        What the recording and the engine must offer; checked by :func:`check_needs`
        before the estimator runs.
    run : callable
        ``run(bench, engine, options, context) -> BenchEstimate``: ``bench`` the recording
        with its missing channels completed, ``engine`` the engine description as given
        (:class:`~vsensor.spec.EngineSpec`), ``options`` an ``options_type`` instance,
        ``context`` an :class:`EstimateContext`.
    summary : str
        One line: what the estimator does (the command line's ``--help``).
    default_rank : int or None
        Candidates for :func:`default_for` (the lowest rank whose needs are met wins);
        None: never the default.
    default_needs : Needs or None
        What the engine must offer for the estimator to be the default (e.g. a load side),
        if more than ``needs``.
    file_meta : callable or None
        ``file_meta(result) -> dict``: the method's JSON-ready keys of the estimate file's
        ``meta`` (default :func:`options_meta` of ``result.options``).
    """

    name: str
    options_type: type
    needs: Needs
    run: Callable
    summary: str
    default_rank: int | None = None
    default_needs: Needs | None = None
    file_meta: Callable | None = None

    def __post_init__(self):
        if not self.name or not isinstance(self.name, str) or not self.name.isidentifier():
            raise VsensorError(f"an estimator's name must be a word (letters, digits, _), got {self.name!r}")
        if not dataclasses.is_dataclass(self.options_type):
            raise VsensorError(f"estimator {self.name!r}: options_type must be a dataclass, "
                               f"got {self.options_type!r}")
        if not callable(self.run):
            raise VsensorError(f"estimator {self.name!r}: run must be callable")

    @property
    def option_names(self) -> tuple:
        """The names of the options this estimator understands [-].

        Returns
        -------
        tuple of str
            The fields of ``options_type``.
        """
        return tuple(f.name for f in dataclasses.fields(self.options_type))


# ----------------------------------------------------------------------------- result
@dataclass
class BenchEstimate:
    """The pressure estimates of one bench recording, whichever estimator made them.

    Attributes
    ----------
    cad : vsensor.signals.cad.CadTorque or None
        The crank-angle signal chain's result (speed, acceleration, T_CAD), where the
        estimator used it.
    channels : vsensor.signals.channels.CycleChannels
        Cycle-averaged, pegged bench channels on ``grid_deg``.
    separations : dict[int, vsensor.estimators.separation.SeparatedTorque]
        Each estimated cylinder's separated gas torque [N m] (the thesis chain; else empty).
    estimates : dict[int, vsensor.estimators.pressure.PressureEstimate]
        Each estimated cylinder's pressure [Pa] with its 1-σ band.
    summary : dict[int, dict]
        Per cylinder: ``imep_pa`` [Pa], ``p_max_pa`` [Pa], ``theta_max_deg`` [deg after
        firing TDC] and the combustion metrics (:func:`summarize`).
    grid_deg : ndarray, shape (N,)
        The 0–720° crank-angle grid [deg] of every trace.
    assumptions : dict
        What replaced each channel the bench lacks ({channel: assumption},
        :func:`vsensor.signals.channels.complete_channels`), plus the choices made for the
        caller: ``wheel``, ``phase_from``, ``others``, ``reference_cylinder``.
    combustion : vsensor.estimators.combustion.CombustionFit or None
        The model-based fit (``method="combustion"``).
    calibration : dict
        What was identified from this recording and from which inputs (JSON-ready).
    measurement : vsensor.estimators.combustion.Measurement or None
        The combustion fit's cycle-averaged inputs (``method="combustion"``; the per-cycle
        estimator, :mod:`vsensor.estimators.cyclefit`, builds on it).
    quality : list of dict
        The sensor faults the signal chain repaired (quality flags ``{"flag", "detail",
        "count"}``, :func:`vsensor.signals.wheel.repair_edges`); empty for a clean record.
    method : str or None
        The registered estimator that made this result (set by :func:`estimate`).
    options : dataclass instance or None
        The options it ran with, defaults resolved (e.g. ``others`` for the recording).
    """

    cad: object
    channels: object
    separations: dict
    estimates: dict
    summary: dict
    grid_deg: np.ndarray
    assumptions: dict = field(default_factory=dict)
    combustion: object = None
    calibration: dict = field(default_factory=dict)
    measurement: object = None
    quality: list = field(default_factory=list)
    method: str | None = None
    options: object = None


def summarize(est, spec: EngineSpec, cylinder: int) -> dict:
    """Per-cylinder summary of a pressure estimate.

    The peak is searched within the valid samples of own angle −60…90°
    (:data:`vsensor.conventions.PEAK_WINDOW_DEG`); the combustion metrics are the apparent
    heat release analysis of :func:`vsensor.analysis.combustion_metrics`.

    Parameters
    ----------
    est : vsensor.estimators.pressure.PressureEstimate
        The estimate (pressure [Pa] on ``theta_deg`` [deg], validity mask).
    spec : EngineSpec
        The engine.
    cylinder : int
        The cylinder (1-based).

    Returns
    -------
    dict
        ``imep_pa`` (net IMEP) [Pa], ``p_max_pa`` [Pa], ``theta_max_deg`` [deg after the
        cylinder's firing TDC], ``imep_gross_pa`` [Pa], ``ca10_deg``, ``ca50_deg``,
        ``ca90_deg`` [deg after firing TDC] and ``burn_duration_deg`` [deg] (None where the
        analysis finds no value).
    """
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


# ----------------------------------------------------------------------------- registry
_REGISTRY: dict[str, EstimatorInfo] = {}


def register(info: EstimatorInfo, replace: bool = False) -> EstimatorInfo:
    """Register an estimator under ``info.name``.

    Parameters
    ----------
    info : EstimatorInfo
        The estimator's description.
    replace : bool
        Allow replacing an estimator registered under the same name.

    Returns
    -------
    EstimatorInfo
        ``info`` (so that ``register`` can be used on a module-level constant).
    """
    if not isinstance(info, EstimatorInfo):
        raise VsensorError(f"register() takes an EstimatorInfo, got {type(info).__name__}")
    if info.name in _REGISTRY and not replace and _REGISTRY[info.name] is not info:
        raise VsensorError(f"an estimator named {info.name!r} is already registered (pass replace=True)")
    _REGISTRY[info.name] = info
    return info


def unregister(name: str) -> EstimatorInfo:
    """Remove a registered estimator.

    Parameters
    ----------
    name : str
        The estimator's name.

    Returns
    -------
    EstimatorInfo
        The removed description.
    """
    info = get(name)
    del _REGISTRY[name]
    return info


def get(name: str) -> EstimatorInfo:
    """The registered estimator ``name``.

    Parameters
    ----------
    name : str
        The method's name.

    Returns
    -------
    EstimatorInfo
        Its description; an unknown name raises :class:`~vsensor.errors.VsensorError`
        listing the registered ones.
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise VsensorError(f"unknown method {name!r}: one of {', '.join(names())}") from None


def names() -> tuple:
    """The names of the registered estimators, in registration order.

    Returns
    -------
    tuple of str
        The built-ins first: ``("combustion", "rts", "kalman", "inverse")``.
    """
    return tuple(_REGISTRY)


def describe_methods(default_note: str = "") -> str:
    """The registered estimators' one-line summaries as one text (the ``--method`` help).

    Parameters
    ----------
    default_note : str
        What the default is, appended in parentheses if given.

    Returns
    -------
    str
        ``"NAME: summary; NAME: summary …"`` over :func:`names`.
    """
    text = "; ".join(f"{n}: {_REGISTRY[n].summary}" for n in _REGISTRY)
    return f"{text} ({default_note})" if default_note else text


def _has_load_side(engine: EngineSpec) -> bool:
    return engine_with_load(engine)[0].load is not None


def default_for(spec: EngineSpec) -> str:
    """The estimator used when none is asked for: the registered one of lowest
    ``default_rank`` whose (default) needs the engine meets.

    Parameters
    ----------
    spec : EngineSpec
        The engine description (its load side described, or assumed by
        :func:`vsensor.spec.engine_with_load`, or none).

    Returns
    -------
    str
        ``"combustion"`` (the most accurate on every engine set measured) where the load
        side is described or assumed; else ``"rts"`` (the thesis's chain, which needs no
        load-side model).
    """
    load = _has_load_side(spec)
    ranked = sorted((i for i in _REGISTRY.values() if i.default_rank is not None), key=lambda i: i.default_rank)
    for info in ranked:
        need = info.default_needs or info.needs
        if load or not need.load_side:
            return info.name
    raise VsensorError("no registered estimator can be the default for this engine")


def make_options(info: EstimatorInfo, options=None, **given):
    """The options of an estimator from an options instance and/or keywords.

    Parameters
    ----------
    info : EstimatorInfo
        The estimator.
    options : info.options_type, optional
        A complete set of options (default: the dataclass's defaults).
    **given
        Single options by name (``None`` means "not given" and keeps the default);
        a name the estimator does not understand raises
        :class:`~vsensor.errors.VsensorError` naming the method and the keyword.

    Returns
    -------
    info.options_type
        The options.
    """
    if options is not None and not isinstance(options, info.options_type):
        raise VsensorError(f"method {info.name!r} takes options of type {info.options_type.__name__}, "
                           f"got {type(options).__name__}")
    given = {k: v for k, v in given.items() if v is not None}
    unknown = sorted(set(given) - set(info.option_names))
    if unknown:
        raise VsensorError(f"method {info.name!r} does not take {unknown[0]}= (its options: "
                           f"{', '.join(info.option_names) or 'none'})")
    base = options if options is not None else info.options_type()
    return dataclasses.replace(base, **given) if given else base


def _wheel_kind(wheel) -> str:
    name = wheel if isinstance(wheel, str) else str(getattr(wheel, "name", wheel))
    return name.split()[0] if name else name  # "inductive 36-1" is an inductive wheel


def check_needs(info: EstimatorInfo, bench, engine: EngineSpec, wheel) -> None:
    """Raise a clear error if the recording or the engine lacks what ``info`` needs.

    Parameters
    ----------
    info : EstimatorInfo
        The estimator.
    bench : vsensor.io.bench.BenchData
        The recording.
    engine : EngineSpec
        The engine description.
    wheel : str or vsensor.signals.wheel.Wheel
        The wheel the estimate will use.

    Returns
    -------
    None
        Raises :class:`~vsensor.errors.DataError` (naming the file) for a missing channel,
        :class:`~vsensor.errors.VsensorError` for a missing engine description.
    """
    file = getattr(bench, "path", None) or "<bench>"
    n = info.needs
    if n.transducer and not bench.pressure:
        raise DataError(file, "pressure", f"method {info.name!r} needs a cylinder-pressure transducer; the file "
                                          "has none (choose another --method)")
    kind = _wheel_kind(wheel)
    if kind not in n.wheels:
        raise DataError(file, f"{kind}_edge_times", f"method {info.name!r} works on the "
                                                    f"{' or '.join(n.wheels)} wheel, not the {kind} one")
    if n.load_side and not _has_load_side(engine):
        raise VsensorError(f"{file}: method {info.name!r} needs the engine's load side (coupling, dynamometer); "
                           f"the engine description {engine.name!r} has none (describe it in the engine file)")


def estimate(info: EstimatorInfo | str, bench, engine: EngineSpec, options, context: EstimateContext) -> BenchEstimate:
    """Run one registered estimator on one recording.

    Parameters
    ----------
    info : EstimatorInfo or str
        The estimator or its registered name.
    bench : vsensor.io.bench.BenchData
        The recording, its missing channels completed
        (:func:`vsensor.signals.channels.complete_channels`).
    engine : EngineSpec
        The engine description to use.
    options : dataclass instance or None
        The estimator's options (:func:`make_options`); None: its defaults.
    context : EstimateContext
        The shared inputs (cylinders, wheel, progress bar, precomputed T_CAD).

    Returns
    -------
    BenchEstimate
        The result, ``method`` set to the estimator's name.
    """
    info = get(info) if isinstance(info, str) else info
    options = make_options(info, options)
    check_needs(info, bench, engine, context.wheel)
    res = info.run(bench, engine, options, context)
    if not isinstance(res, BenchEstimate):
        raise VsensorError(f"estimator {info.name!r} returned {type(res).__name__}, not a BenchEstimate")
    res.method = info.name
    if res.options is None:
        res.options = options
    return res


def _json_option(v):
    if isinstance(v, np.ndarray):
        return "explicit"
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {k: _json_option(x) for k, x in dataclasses.asdict(v).items()}
    if isinstance(v, (list, tuple)):
        return [_json_option(x) for x in v]
    return v


def options_meta(result: BenchEstimate) -> dict:
    """The estimate file's ``meta`` keys of a result's method.

    Parameters
    ----------
    result : BenchEstimate
        A result of :func:`estimate`.

    Returns
    -------
    dict
        The registered estimator's ``file_meta(result)``, by default every option of
        ``result.options`` by name (JSON-ready; an array becomes ``"explicit"``).
    """
    info = _REGISTRY.get(result.method) if result.method else None
    if info is not None and info.file_meta is not None:
        return dict(info.file_meta(result))
    opts = result.options
    if opts is None or not dataclasses.is_dataclass(opts):
        return {}
    return {f.name: _json_option(getattr(opts, f.name)) for f in dataclasses.fields(opts)}
