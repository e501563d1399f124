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
on every engine) and the thesis's chain ``"rts"``,
``"kalman"``, ``"inverse"`` (cylinder separation Eq. 5.3 + pressure estimator, §5.3–5.5).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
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
    "describe_inputs",
    "engine_defaults_assumed",
    "assumed_entry",
    "with_engine_defaults",
    "UNCERTAIN_IMEP_REL",
    "UNCERTAIN_PMAX_REL",
    "UNCERTAIN_RESIDUAL_FACTOR",
    "uncertainty_flags",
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
        ``channels``: what replaced each channel the bench lacks ({channel: assumption},
        :func:`vsensor.signals.channels.complete_channels`); the choices made for the
        caller: ``wheel``, ``phase_from``, ``others``, ``reference_cylinder``;
        ``inputs_used`` and ``assumed``: every input the estimate used and every value it
        assumed, with its source (:func:`describe_inputs`).
    combustion : vsensor.estimators.combustion.CombustionFit or None
        The model-based fit (``method="combustion"``).
    calibration : dict
        What was identified from this recording and from which inputs (JSON-ready).
    measurement : vsensor.estimators.combustion.Measurement or None
        The combustion fit's cycle-averaged inputs (``method="combustion"``; the per-cycle
        estimator, :mod:`vsensor.estimators.cyclefit`, builds on it).
    quality : list of dict
        The sensor faults the signal chain repaired (quality flags ``{"flag", "detail",
        "count"}``, :func:`vsensor.signals.wheel.repair_edges`) and the cylinders whose
        result is too uncertain to trust (``"uncertain"``, :func:`uncertainty_flags`);
        empty for a clean record.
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
        The highest-ranked registered estimator whose needs the engine meets:
        ``"combustion"`` (the most accurate on every engine set measured; without a load
        side its shaft ends at the flywheel, stated in the result).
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


# ----------------------------------------------------------------------------- inputs and assumptions
#: Channel → unit of the value :func:`describe_inputs` reports for its substitute.
_CHANNEL_UNITS = {"intake_pressure": "Pa", "exhaust_pressure": "Pa", "oil_temp_degC": "degC",
                  "brake_torque": "N m", "coolant_temp_degC": ""}


def _sensors(bench) -> dict:
    s = (getattr(bench, "meta", None) or {}).get("sensors")
    return s if isinstance(s, dict) else {}


def _json_value(v):
    """A JSON-ready copy of a spec value: floats, lists and dicts of them."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {k: _json_value(x) for k, x in dataclasses.asdict(v).items()}
    if isinstance(v, dict):
        return {str(k): _json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_json_value(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v if v is None or isinstance(v, str) else str(v)


def _spec_value(spec: EngineSpec, dotted: str):
    obj = spec
    for part in dotted.split("."):
        if isinstance(obj, dict):
            obj = obj.get(part)
        else:
            obj = getattr(obj, part, None)
        if obj is None:
            return None
    return _json_value(obj)


#: Unit → the key of an ``assumed`` entry's number (book, "Units in key names").
_VALUE_KEYS = {"Pa": "value_pa", "N m": "value_nm", "deg": "value_deg", "SI": "value_si"}


def assumed_entry(what: str, value, unit: str, source: str) -> dict:
    """One entry of an ``assumed`` list.

    Parameters
    ----------
    what : str
        What was assumed.
    value : float, str, dict, list or None
        The value used, in ``unit``.
    unit : str
        Its unit (``"Pa"``, ``"N m"``, ``"deg"``, ``"degC"``, ``"SI"`` …; ``""`` for text).
    source : str
        Where the value came from (the rule, the default, the file).

    Returns
    -------
    dict
        ``{"what", "value": the value as text with its unit, "source"}`` and, for a
        number in Pa, N m, deg or SI units, the number itself under ``value_pa``,
        ``value_nm``, ``value_deg`` or ``value_si``.
    """
    if isinstance(value, float):
        text = f"{value:.6g} {unit}".strip()
    elif isinstance(value, (dict, list)):
        text = json.dumps(_json_value(value))
    else:
        text = "n/a" if value is None else str(value)
    out = {"what": what, "value": text, "source": source}
    key = _VALUE_KEYS.get(unit.split()[0] if unit.startswith("deg") and unit != "degC" else unit)
    if key is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        out[key] = float(value)
    return out


def engine_defaults_assumed(defaulted: dict, spec: EngineSpec, source: str = "the engine file") -> list:
    """The fields an engine file left out, as entries of an ``assumed`` list.

    Parameters
    ----------
    defaulted : dict
        Field (``friction.crank`` for a sub-field) → how it was filled in
        (:attr:`vsensor.io.engine.EngineFile.defaulted`, a bench's
        ``meta["engine_defaults"]``).
    spec : EngineSpec
        The engine used (SI units): the value each field got.
    source : str
        The engine file named in the entries.

    Returns
    -------
    list of dict
        :func:`assumed_entry` per field: ``what`` ``"engine.FIELD"``, the value used (SI
        units), ``source`` ``"defaulted by SOURCE: RULE"``.
    """
    return [assumed_entry(f"engine.{k}", _spec_value(spec, k), "SI", f"defaulted by {source}: {rule}")
            for k, rule in sorted((defaulted or {}).items())]


def _wheel_kind_of(bench, wheel) -> str:
    if wheel is None:
        return "optical" if len(bench.optical_edge_times) >= 2 else "inductive"
    return _wheel_kind(wheel)


def _phase_of(bench, kind: str) -> tuple[str, bool]:
    """How the wheel's 720° phase is fixed (the order of
    :func:`vsensor.signals.cad.inductive_phase`) and whether that is an assumption."""
    if kind == "optical":
        return "the optical disk's first-edge angle (optical_first_edge_deg, recorded)", False
    if len(bench.cam_pulse_times):
        return "cam pulses", False
    ind = _sensors(bench).get("inductive") or {}
    if ind.get("first_edge_deg") is not None:
        return f"first_edge_deg ({ind.get('phase_from', 'given')}, set at import)", False
    return "speed (compression dip)", True


def describe_inputs(bench, spec: EngineSpec, wheel, transducers=(), engine_source: str = "bench file (nominal)",
                    load_side: str | None = None, assumed=()) -> tuple[dict, list]:
    """Every input an estimate used and every value it assumed, with its source.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording as the estimator used it (its missing channels completed,
        :func:`vsensor.signals.channels.complete_channels`, or crank only,
        :func:`vsensor.signals.channels.crank_only`).
    spec : EngineSpec
        The engine used (SI units).
    wheel : str or vsensor.signals.wheel.Wheel or None
        The crank-angle wheel used (None: the bench's default).
    transducers : iterable of int
        The cylinders whose recorded pressures the estimate used (1-based).
    engine_source : str
        Where the engine description came from.
    load_side : str or None
        The load side used and where it came from (None: the estimator has no load-side
        model).
    assumed : iterable of dict
        The estimator's own assumed values (:func:`assumed_entry`).

    Returns
    -------
    inputs_used : dict
        Per input (``crank_wheel``, ``cam``, ``intake_pressure``, ``exhaust_pressure``,
        ``brake_torque``, ``oil_temp_degC``, ``coolant_temp_degC``, ``transducers``,
        ``engine``, ``load_side``): ``used`` (bool), ``source`` (``"recorded"``,
        ``"assumed"``, ``"not recorded"`` …), ``detail`` (str) and, for the wheel, its
        ``kind``, ``name``, ``edges``, learned ``tooth_offsets`` (number of positions and
        RMS [deg]) and ``phase_from``; for the transducers the ``cylinders`` used and
        ``recorded``.
    assumed : list of dict
        :func:`assumed_entry` per assumed value (``what``, ``value`` as text with its
        unit, ``source``, the number under a unit-named key): each substituted channel, the 720° phase where the
        speed fixed it, the load side, the engine file's defaulted fields
        (``meta["engine_defaults"]``) and the estimator's own.
    """
    kind = _wheel_kind_of(bench, wheel)
    sens = _sensors(bench)
    edges = len(bench.optical_edge_times if kind == "optical" else bench.inductive_edge_times)
    offs = getattr(wheel, "tooth_offsets_deg", None)
    off_src = "the given wheel"
    if offs is None and kind == "inductive" and not hasattr(wheel, "tooth_offsets_deg"):
        offs = (sens.get("inductive") or {}).get("tooth_offsets_deg")
        off_src = "learned (meta.sensors.inductive.tooth_offsets_deg)"
    tooth = None if offs is None else {"positions": len(offs), "rms_deg": float(np.sqrt(np.mean(np.square(offs)))),
                                       "source": off_src}
    phase, phase_assumed = _phase_of(bench, kind)
    name = getattr(wheel, "name", None) or (
        "optical" if kind == "optical" else
        f"inductive {(sens.get('inductive') or {}).get('teeth', 60)}-{(sens.get('inductive') or {}).get('missing', 2)}")
    inputs = {"crank_wheel": {"used": True, "source": "recorded", "kind": kind, "name": str(name), "edges": int(edges),
                              "tooth_offsets": tooth, "phase_from": phase,
                              "detail": f"{name}: {edges} edges" + ("" if tooth is None else
                                                                    f", learned tooth offsets ({off_src})")}}
    n_cam = int(len(bench.cam_pulse_times))
    cam_used = kind == "inductive" and n_cam > 0
    inputs["cam"] = {"used": cam_used, "source": "recorded" if n_cam else "not recorded", "pulses": n_cam,
                     "detail": ("phases the inductive wheel over 720 deg" if cam_used else
                                "recorded, not needed by the optical disk" if n_cam else "not recorded")}
    subst = dict((bench.meta or {}).get("assumed_channels") or {})
    for ch in ("intake_pressure", "exhaust_pressure", "brake_torque", "oil_temp_degC", "coolant_temp_degC"):
        if ch == "coolant_temp_degC":
            rec = np.asarray(bench.coolant_temp_degC).size > 0
            inputs[ch] = {"used": False, "source": "recorded" if rec else "not recorded",
                          "detail": "not used by the estimators"}
        elif ch in subst:
            inputs[ch] = {"used": True, "source": "assumed", "detail": subst[ch]}
        else:
            inputs[ch] = {"used": True, "source": "recorded", "detail": "recorded"}
    crank_only = (bench.meta or {}).get("crank_only") or {}
    recorded = sorted({int(c) for c in bench.pressure} | set(crank_only.get("removed_cylinders") or []))
    used = sorted(int(c) for c in transducers)
    inputs["transducers"] = {"used": bool(used), "cylinders": used, "recorded": recorded,
                             "source": "recorded" if recorded else "not recorded",
                             "detail": (f"cylinders {used} used" if used else
                                        f"recorded cylinders {recorded} not used (crank-angle sensor only)"
                                        if recorded else "no cylinder-pressure transducer recorded")
                             + (f"; removed: {crank_only['removed_phase']}" if crank_only.get("removed_phase") else "")}
    inputs["engine"] = {"used": True, "source": engine_source, "detail": f"{spec.name} ({engine_source})"}
    if load_side is not None:
        inputs["load_side"] = {"used": True, "source": "assumed" if "assumed" in load_side else "engine description",
                               "detail": load_side}
    out = []
    for ch, text in subst.items():
        arr = np.asarray(getattr(bench, ch, np.empty(0)), float)
        out.append(assumed_entry(ch, float(np.mean(arr)) if arr.size else None, _CHANNEL_UNITS.get(ch, ""),
                                 f"assumed ({ch} not recorded): {text}"))
    if phase_assumed:
        out.append(assumed_entry("firing revolution (720 deg phase)", phase, "",
                                 "assumed: no cam pulse and no first-edge angle; the speed's compression dip"))
    if load_side is not None and "assumed" in load_side:
        m = re.fullmatch(r"assumed: (.*?) \((.*)\)", load_side)
        out.append(assumed_entry("load side", m.group(1), "", f"assumed: {m.group(2)}") if m else
                   assumed_entry("load side", load_side, "", "assumed"))
    out += engine_defaults_assumed((bench.meta or {}).get("engine_defaults") or {}, spec,
                                   "the engine file of the import")
    out += [dict(a) for a in assumed]
    return inputs, out


def with_engine_defaults(result: BenchEstimate, engine_file, bench=None) -> BenchEstimate:
    """A result's inputs and assumptions with an engine file's defaulted fields (the
    engine given to the estimate in place of the bench file's).

    Parameters
    ----------
    result : BenchEstimate
        A result of :func:`estimate` (modified in place and returned).
    engine_file : vsensor.io.engine.EngineFile or None
        The engine file used (its ``spec``, ``defaulted``, ``source`` and learned wheel);
        None: no change.
    bench : vsensor.io.bench.BenchData, optional
        The recording as loaded: learned tooth offsets it lacks came from the engine file.

    Returns
    -------
    BenchEstimate
        ``result``: ``assumptions["assumed"]``'s entries of the import's engine file
        replaced by the given file's, ``assumptions["inputs_used"]["engine"]`` naming it
        (and the wheel's tooth offsets, where it learned them).
    """
    if engine_file is None:
        return result
    a = result.assumptions
    kept = [x for x in a.get("assumed", []) if not str(x.get("source", "")).startswith("defaulted by ")]
    a["assumed"] = kept + engine_defaults_assumed(engine_file.defaulted, engine_file.spec,
                                                  f"the engine file {engine_file.source}")
    wheel = (((engine_file.data or {}).get("identified") or {}).get("wheel") or {}) \
        if isinstance((engine_file.data or {}).get("identified"), dict) else {}
    tooth = ((a.get("inputs_used") or {}).get("crank_wheel") or {}).get("tooth_offsets")
    own = (_sensors(bench).get("inductive") or {}).get("tooth_offsets_deg") if bench is not None else None
    if tooth is not None and isinstance(wheel, dict) and wheel.get("tooth_offsets_deg") is not None and own is None:
        tooth["source"] = f"learned: the engine file {engine_file.source} (identified.wheel)"
    if "inputs_used" in a:
        a["inputs_used"]["engine"] = {"used": True, "source": f"the engine file {engine_file.source}",
                                      "detail": f"{engine_file.spec.name} (the engine file {engine_file.source})"}
    return result


# ----------------------------------------------------------------------------- honest uncertainty
#: A cylinder's net IMEP is not trustworthy when its 1-σ exceeds this fraction [-] of its
#: magnitude.
UNCERTAIN_IMEP_REL = 0.20
#: … nor its peak pressure when its 1-σ exceeds this fraction [-] of it.
UNCERTAIN_PMAX_REL = 0.15
#: The combustion fit's residuals are each divided by their 1-σ, so a model that explains
#: the data to its stated noise has a weighted RMS residual of about 1 (the noise floor).
#: Over the test cell's grid (800–2000 RPM, 10–100 % load, with and without transducers)
#: it lies between 0.36 and 2.5, the model error growing with speed; beyond this factor
#: [-] the misfit variance is 16 times the noise model's and the data hold something the
#: model does not (a misfire, a wrong engine or load side, a fault).
UNCERTAIN_RESIDUAL_FACTOR = 4.0


def uncertainty_flags(summary: dict, residual_rms: float | None = None, noise_floor: float = 1.0) -> list:
    """``"uncertain"`` quality flags of the cylinders whose result is not trustworthy.

    A cylinder is flagged when the 1-σ of its net IMEP exceeds :data:`UNCERTAIN_IMEP_REL`
    of its magnitude, of its peak pressure :data:`UNCERTAIN_PMAX_REL`, or (every
    cylinder) when the fit's weighted RMS residual exceeds
    :data:`UNCERTAIN_RESIDUAL_FACTOR` times its noise floor.

    Parameters
    ----------
    summary : dict[int, dict]
        Per cylinder ``imep_pa`` [Pa], ``p_max_pa`` [Pa] and ``sigma`` (their 1-σ [Pa];
        a summary without ``sigma`` is never flagged).
    residual_rms : float or None
        The fit's RMS of the residuals divided by their 1-σ [-] (None: not known).
    noise_floor : float
        That RMS [-] for a model explaining the data to its stated noise.

    Returns
    -------
    list of dict
        ``{"flag": "uncertain", "cylinder": c, "detail": "cylinder c: IMEP ± s bar on v
        bar — not trustworthy", "count": 1}`` per flagged cylinder.
    """
    out = []
    bad_fit = residual_rms is not None and math.isfinite(residual_rms) and \
        residual_rms > UNCERTAIN_RESIDUAL_FACTOR * noise_floor
    for c, s in summary.items():
        sg = s.get("sigma") or {}
        why = []
        v, e = s.get("imep_pa"), sg.get("imep_pa", sg.get("imep_net_pa"))
        if v is not None and e is not None and math.isfinite(v) and math.isfinite(e) and e > UNCERTAIN_IMEP_REL * abs(v):
            why.append(f"IMEP ± {e / 1e5:.2f} bar on {v / 1e5:.2f} bar")
        v, e = s.get("p_max_pa"), sg.get("p_max_pa")
        if v is not None and e is not None and math.isfinite(v) and math.isfinite(e) and e > UNCERTAIN_PMAX_REL * abs(v):
            why.append(f"p_max ± {e / 1e5:.1f} bar on {v / 1e5:.1f} bar")
        if bad_fit and sg:
            why.append(f"fit residual {residual_rms:.2f} is {residual_rms / noise_floor:.1f}x its noise floor "
                       f"(limit {UNCERTAIN_RESIDUAL_FACTOR:g}x)")
        if why:
            out.append({"flag": "uncertain", "cylinder": int(c),
                        "detail": f"cylinder {int(c)}: {'; '.join(why)} — not trustworthy", "count": 1})
    return out
