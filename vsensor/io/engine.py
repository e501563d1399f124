"""Engine files: a user's engine described in JSON or TOML, read into an
:class:`~vsensor.spec.EngineSpec`, and the one loader every command reads an engine with.

A field the file leaves out is **never** silently taken from the DC13 preset. It is either

* required — ``n_cyl``, ``bore``, ``stroke``, ``conrod_length``, ``compression_ratio`` and
  an inertia (``flywheel_inertia``, or ``total_inertia``: the assembly's mean inertia, as
  ``vsensor identify`` finds it from a run-down), an error naming the field otherwise; or
* defaulted by a rule stated in :data:`DEFAULT_RULES` (auxiliaries: none; friction: a
  published generic correlation; masses scaled with the bore …), and then listed in
  :attr:`EngineFile.defaulted` — ``vsensor check`` prints that list, and ``vsensor import``
  copies it into the bench file's ``meta["engine_defaults"]``.

``"preset": "dc13"`` in the file asks for the DC13-class preset as the base: every field
left out is then the preset's (and listed as such).

Example (TOML)::

    name = "single-cylinder test engine"
    n_cyl = 1
    bore = 0.068                # m
    stroke = 0.054              # m
    conrod_length = 0.085       # m
    compression_ratio = 9.0
    total_inertia = 0.08        # kg m^2 (or flywheel_inertia)

:func:`load_engine` is that loader: a JSON or TOML engine file (a user's description by
the rules above, or a complete ``EngineSpec.to_dict``, possibly under an ``"engine"`` key
beside a report, as ``vsensor calibrate`` writes it), a bench file's metadata (``.npz``:
the engine it was recorded or imported with, and the fields its engine file defaulted),
a mapping, an :class:`~vsensor.spec.EngineSpec` or an :class:`EngineFile`. The result
always says where each field came from (:meth:`EngineFile.field_sources`).

Units as :class:`~vsensor.spec.EngineSpec`: SI, degrees in ``..._deg``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from vsensor.calibration.rundown import CylinderGeometry
from vsensor.errors import DataError, VsensorError
from vsensor.io.atomic import atomic_write_text, read_text
from vsensor.io.bench import read_meta
from vsensor.io.plausibility import check_spec
from vsensor.spec import (
    AuxiliaryParameters,
    EngineSpec,
    FrictionCoefficients,
    LAYOUT_DEFAULTS,
    SpecError,
    dc13,
)

__all__ = [
    "REQUIRED",
    "MAX_CYLINDERS",
    "MAX_ENGINE_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_LIST_LENGTH",
    "DEFAULT_RULES",
    "NO_AUXILIARIES",
    "GENERIC_FRICTION",
    "EngineFile",
    "engine_from_dict",
    "read_mapping",
    "load_engine",
    "load_engine_file",
    "engine_file_text",
    "save_engine_file",
    "geometry_from_dict",
    "learned_wheel",
    "loss_map",
    "sigma_scale",
    "SIGMA_SCALE_KEYS",
    "harmonic_limit",
    "identified_load_side",
    "combustion_priors",
    "with_learned_wheel",
    "apply_learned_wheel",
]

#: Fields an engine file must give (unless ``"preset": "dc13"``).
REQUIRED = ("n_cyl", "bore", "stroke", "conrod_length", "compression_ratio")

#: Most cylinders an engine file may describe (the largest production engines have 20-24).
MAX_CYLINDERS = 24

#: Largest engine file read [bytes] (a calibrated engine file is a few hundred kB at most).
MAX_ENGINE_FILE_BYTES = 4 * 1024 * 1024

#: Deepest nesting of tables and lists in an engine file.
MAX_DEPTH = 32

#: Longest list in an engine file (a wheel's tooth offsets, a loss map's points).
MAX_LIST_LENGTH = 100_000

#: Keys of an engine file that are not EngineSpec fields.
EXTRA_KEYS = ("preset", "total_inertia", "identified", "notes")

#: No auxiliary units: every mean and pulsating auxiliary torque is zero.
NO_AUXILIARIES = AuxiliaryParameters(
    alternator_torque_crank=0.0, alternator_current=0.0, ac_torque_crank=0.0,
    coolant=(0.0, 0.0, 0.0), fan=(0.0, 0.0, 0.0), oil_pump_volume=0.0, oil_pump_dp=(0.0, 0.0, 0.0),
    oil_pump_dp_per_degC=0.0, air=(0.0, 0.0, 0.0), fuel_pump_mean_torque=0.0,
    fuel_pump_amplitude=0.0, camshaft_mean_torque=0.0, camshaft_amplitude=0.0,
    air_compressor_amplitude=0.0, hydraulic_torque_crank=0.0,
)

#: Generic friction: FMEP = 0.97 + 0.15 (n/1000) + 0.05 (n/1000)² bar (n in RPM), the
#: correlation Heywood (Internal Combustion Engine Fundamentals, 1988, Eq. 13.19) gives for
#: four-stroke engines of 0.8–2 litres at wide-open throttle; all of it in the ``crank``
#: group, no oil-temperature correction. Replace it by ``vsensor identify`` (run-down).
GENERIC_FRICTION = FrictionCoefficients(crank=(0.97, 0.15e-3, 0.05e-6), piston=(0.0, 0.0, 0.0),
                                        valve=(0.0, 0.0, 0.0), oil=(0.0, 0.0, 0.0))

_COMMON_FIRING = {1: (1,), 2: (1, 2), 3: (1, 3, 2), 4: (1, 3, 4, 2), 5: (1, 2, 4, 5, 3),
                  6: (1, 5, 3, 6, 2, 4), 8: (1, 5, 4, 8, 6, 3, 7, 2)}

#: How each field an engine file leaves out is filled in (without a preset).
DEFAULT_RULES = {
    "name": "the engine file's name",
    "firing_order": "the common inline firing order for the cylinder count (1; 1-2; 1-3-2; "
                    "1-3-4-2; 1-2-4-5-3; 1-5-3-6-2-4; 1-5-4-8-6-3-7-2), else 1, 2, ..., n",
    "tdc_deg": "evenly spaced (720/n_cyl deg) in the firing order, cylinder 1 at 0 deg",
    "crankcase_pressure": "ambient, 1e5 Pa",
    "m_piston": "1500 kg/m^3 x bore^3 (order of magnitude of a piston with pin and rings)",
    "m_rod": "0.8 x m_piston",
    "rod_cg_to_big_end": "conrod_length / 3",
    "crankshaft_inertia": "0.15 x total_inertia",
    "damper_inertia": "0.02 x total_inertia (no torsional damper)",
    "front_inertia": "0.02 x total_inertia",
    "flywheel_inertia": "the rest of total_inertia (mean J(theta) = total_inertia)",
    "stiffness": "stiff shaft: every section k = J_rot (2 pi 600 Hz)^2 (elastic modes far above "
                 "the firing orders; the rigid model is what counts)",
    "relative_damping": "damping ratio 0.05 of each section with a node's share of J_rot",
    "absolute_damping": "0 (bearing damping in the friction model)",
    "friction": "generic FMEP = 0.97 + 0.15 n/1000 + 0.05 (n/1000)^2 bar (Heywood 1988, Eq. 13.19)",
    "auxiliaries": "none (every auxiliary torque zero)",
}


@dataclass(frozen=True)
class EngineFile:
    """An engine read, and where each of its fields came from.

    Attributes
    ----------
    spec : EngineSpec
        The engine (SI units, degrees in ``..._deg``).
    defaulted : dict
        Field (``friction.crank`` for a sub-field) → how it was filled in; empty when the
        source gives everything.
    source : str
        The file (or ``"dict"``, ``"EngineSpec"``).
    preset : str or None
        ``"dc13"`` if the preset was asked for.
    data : dict
        The source's content as read (with ``identified`` results, if any).
    warnings : tuple of str
        The plausibility warnings of the engine (:func:`vsensor.io.plausibility.check_spec`:
        values possible but unusual for an engine of its size and type).
    """

    spec: EngineSpec
    defaulted: dict
    source: str
    preset: str | None = None
    data: dict = field(default_factory=dict)
    warnings: tuple = ()

    def field_sources(self) -> dict:
        """Where each top-level field of :attr:`spec` came from.

        Returns
        -------
        dict[str, str]
            Field → ``"the engine file SOURCE"``, ``"defaulted: RULE"`` (with the
            defaulted sub-fields listed after the file for a partly given table), or
            ``"DC13-class preset (asked for)"``.
        """
        given = f"the engine file {self.source}"
        out = {}
        for key in self.spec.to_dict():
            subs = {k: v for k, v in self.defaulted.items() if k.startswith(key + ".")}
            if key in self.defaulted:
                out[key] = "defaulted: " + str(self.defaulted[key])
            elif subs:
                out[key] = f"{given}; defaulted: " + "; ".join(f"{k}: {v}" for k, v in subs.items())
            elif self.preset and key not in self.data:
                out[key] = "DC13-class preset (asked for)"
            else:
                out[key] = given
        return out


def read_mapping(path) -> dict:
    """The table of fields of a JSON or TOML file (``.toml`` by its name, else JSON).

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    dict
        Its content, as written (no rule applied: see :func:`load_engine`).

    Raises
    ------
    VsensorError
        Missing file, larger than :data:`MAX_ENGINE_FILE_BYTES`, invalid JSON/TOML (naming
        the file), nested deeper than :data:`MAX_DEPTH` or with a list longer than
        :data:`MAX_LIST_LENGTH`, or not a table.
    """
    path = Path(path)
    text = read_text(path, "engine file", MAX_ENGINE_FILE_BYTES)  # UTF-8/16/32 with a BOM, else Latin-1
    try:
        if path.suffix.lower() == ".toml":
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10
                try:
                    import tomli as tomllib  # type: ignore[no-redef]
                except ModuleNotFoundError:
                    raise VsensorError(f"{path}: reading TOML on Python 3.10 needs 'tomli' "
                                       "(pip install tomli), or write the engine file as JSON") from None
            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except ValueError as e:
        raise VsensorError(f"{path}: not a valid {path.suffix.lstrip('.').upper() or 'JSON'} "
                           f"engine file: {e}") from None
    except RecursionError:
        raise VsensorError(f"{path}: engine file nested too deeply (at most {MAX_DEPTH} levels)") from None
    check_size(data, str(path))
    if not isinstance(data, dict):
        raise VsensorError(f"{path}: an engine file is a table of field = value")
    return data


def check_size(data, source: str) -> None:
    """Refuse content nested deeper than :data:`MAX_DEPTH` or with a list longer than
    :data:`MAX_LIST_LENGTH` (iteratively: no recursion on a hostile file).

    Parameters
    ----------
    data : dict, list or scalar
        An engine file's content.
    source : str
        Named in messages.

    Raises
    ------
    VsensorError
        Too deep or too long.
    """
    stack = [(data, 1)]
    while stack:
        obj, depth = stack.pop()
        if isinstance(obj, (dict, list, tuple)):
            if depth > MAX_DEPTH:
                raise VsensorError(f"{source}: engine file nested too deeply (at most {MAX_DEPTH} levels)")
            if len(obj) > MAX_LIST_LENGTH:
                raise VsensorError(f"{source}: a list or table of {len(obj)} entries is too long "
                                   f"(at most {MAX_LIST_LENGTH})")
            stack.extend((v, depth + 1) for v in (obj.values() if isinstance(obj, dict) else obj))


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


_PRESET_VALUES = dataclasses.asdict(dc13())
#: EngineSpec fields that hold one number (by the preset's values).
_SCALAR_FIELDS = tuple(k for k, v in _PRESET_VALUES.items() if _finite(v) and k != "n_cyl")


def _default_of(f):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def _check_fields(d: dict, source: str) -> None:
    """Types and shapes of an engine description's fields, before any is used: ``n_cyl`` a
    whole number in 1..:data:`MAX_CYLINDERS`, every single-number field a finite number,
    ``firing_order`` naming each cylinder 1..n_cyl once, the friction and auxiliary tables
    with each coefficient of the preset's shape (three numbers for a friction group)."""
    n = d.get("n_cyl")
    if n is not None:
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CYLINDERS:
            raise VsensorError(f"{source}: EngineSpec.n_cyl: must be a whole number of cylinders in "
                               f"1..{MAX_CYLINDERS}, got {n!r}")
    for k in (*_SCALAR_FIELDS, "total_inertia"):
        if k in d and not _finite(d[k]):
            raise VsensorError(f"{source}: EngineSpec.{k}: must be a finite number, got {d[k]!r}"
                               if k != "total_inertia" else
                               f"{source}: total_inertia: must be a finite number [kg m^2], got {d[k]!r}")
    fo = d.get("firing_order")
    if fo is not None and n is not None:
        if not isinstance(fo, (list, tuple)) or not all(isinstance(c, int) and not isinstance(c, bool) for c in fo) \
                or sorted(fo) != list(range(1, n + 1)):
            raise VsensorError(f"{source}: EngineSpec.firing_order: must name each cylinder 1..{n} once, got {fo!r}")
    for key in ("tdc_deg", "stiffness", "relative_damping", "absolute_damping"):
        v = d.get(key)
        if v is not None and (not isinstance(v, (list, tuple)) or not all(_finite(x) for x in v)):
            raise VsensorError(f"{source}: EngineSpec.{key}: must be a list of finite numbers, got {v!r}")
    for key, cls, what in (("friction", FrictionCoefficients, "friction coefficients"),
                           ("auxiliaries", AuxiliaryParameters, "auxiliary parameters")):
        tab = d.get(key)
        if tab is None:
            continue
        if not isinstance(tab, dict):
            raise VsensorError(f"{source}: EngineSpec.{key}: must be a table of {what}, got {tab!r}")
        for f in dataclasses.fields(cls):
            if f.name not in tab:
                continue
            ref, v = _default_of(f), tab[f.name]
            if isinstance(ref, (tuple, list)):
                if not isinstance(v, (list, tuple)) or len(v) != len(ref) or not all(_finite(x) for x in v):
                    raise VsensorError(f"{source}: EngineSpec.{key}.{f.name}: must be a list of {len(ref)} "
                                       f"finite numbers, got {v!r}")
            elif not _finite(v):
                raise VsensorError(f"{source}: EngineSpec.{key}.{f.name}: must be a finite number, got {v!r}")


def _plausible(ef: "EngineFile") -> "EngineFile":
    """The engine file with its plausibility warnings, after the ranges a bench file's engine
    must meet (:func:`vsensor.io.plausibility.check_spec`); a value no engine has is refused."""
    try:
        warnings = check_spec(ef.spec, file=ef.source, channel="engine")
    except DataError as e:
        raise DataError(ef.source, None, f"{e.problem} (engine file)") from None
    return dataclasses.replace(ef, warnings=tuple(w.replace("meta: ", "", 1) for w in warnings))


def _mean_throw_inertia(spec_like: dict) -> float:
    """Mean of J(θ) − J_rot over a revolution ≈ n m_osc r²/2 + n m_rot r² parts that do not
    sit in the named nodes: the crank-slider's share [kg m²]."""
    n, r, l = spec_like["n_cyl"], 0.5 * spec_like["stroke"], spec_like["conrod_length"]
    lcg = spec_like["rod_cg_to_big_end"]
    m_osc = spec_like["m_piston"] + spec_like["m_rod"] * lcg / l
    m_rod_rot = spec_like["m_rod"] * (l - lcg) / l
    return n * (0.5 * m_osc + m_rod_rot) * r * r


def engine_from_dict(data: dict, source: str = "dict", check: bool = True) -> EngineFile:
    """An :class:`EngineFile` from a user's engine description (the module docstring's rules).

    Parameters
    ----------
    data : dict
        Fields of :class:`~vsensor.spec.EngineSpec` (SI units) plus ``preset``,
        ``total_inertia`` [kg m²], ``identified`` and ``notes``.
    source : str
        Name used in messages and stored in the result (the file, or ``"dict"``).
    check : bool
        Apply the plausibility ranges of a bench file's engine
        (:func:`vsensor.io.plausibility.check_spec`; warnings in
        :attr:`EngineFile.warnings`). False only for a layout whose inertia is a
        placeholder (``vsensor identify`` before it finds the inertia).

    Returns
    -------
    EngineFile
        With every field the description left out listed in ``defaulted``.

    Raises
    ------
    VsensorError
        Unknown keys, a required field missing (never taken from DC13 silently), bad
        values or shapes (``n_cyl`` above :data:`MAX_CYLINDERS`, a firing order naming
        another cylinder, a friction group that is not three numbers), a value no engine
        has (:class:`~vsensor.errors.DataError`).
    """
    if not isinstance(data, dict):
        raise VsensorError(f"{source}: an engine description is a table of field = value, got {type(data).__name__}")
    check_size(data, source)
    data = dict(data)
    known = {f.name for f in dataclasses.fields(EngineSpec)}
    unknown = sorted(set(data) - known - set(EXTRA_KEYS))
    if unknown:
        raise VsensorError(f"{source}: unknown engine-file keys {unknown} (EngineSpec fields, or "
                           f"{', '.join(EXTRA_KEYS)})")
    _check_fields(data, source)
    preset = data.pop("preset", None)
    total = data.pop("total_inertia", None)
    extra = {k: data.pop(k) for k in ("identified", "notes") if k in data}
    if preset is not None and str(preset).lower() != "dc13":
        raise VsensorError(f"{source}: unknown preset {preset!r} (the only preset is 'dc13')")
    defaulted = {}
    if preset is not None:
        base = dc13().to_dict()
        for k in known:
            if k not in data:
                defaulted[k] = "DC13-class preset (asked for with preset = 'dc13')"
        merged = {**base, **data}
        for key in ("friction", "auxiliaries"):
            if isinstance(data.get(key), dict):
                merged[key] = {**base[key], **data[key]}
        if total is not None:
            raise VsensorError(f"{source}: total_inertia is not combined with the preset; give "
                               "flywheel_inertia")
        _check_fields(merged, source)
        try:
            spec = EngineSpec.from_dict(merged)
        except (SpecError, TypeError, ValueError) as e:
            raise VsensorError(f"{source}: {e}") from None
        ef = EngineFile(spec, defaulted, source, "dc13", {**data, **extra, "preset": "dc13"})
        return _plausible(ef) if check else ef

    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise VsensorError(f"{source}: the engine file must give {', '.join(missing)} (nothing is "
                           "taken from the DC13 preset unless the file says preset = 'dc13')")
    for k in REQUIRED:
        v = data[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise VsensorError(f"{source}: EngineSpec.{k}: must be a finite number, got {v!r}")
    n = data["n_cyl"]
    if not isinstance(n, int) or n < 1:
        raise VsensorError(f"{source}: EngineSpec.n_cyl: must be a positive integer, got {n!r}")
    for k in ("bore", "stroke", "conrod_length"):
        if not data[k] > 0:
            raise VsensorError(f"{source}: EngineSpec.{k}: must be > 0 [m], got {data[k]!r}")
    if total is not None and not total > 0:
        raise VsensorError(f"{source}: total_inertia: must be > 0 [kg m^2], got {total!r}")
    d = dict(data)

    def default(key, value):
        if key not in d:
            d[key] = value
            defaulted[key] = DEFAULT_RULES[key]

    default("name", Path(source).stem if source != "dict" else "user engine")
    default("firing_order", list(_COMMON_FIRING.get(n, tuple(range(1, n + 1)))))
    v_layout = int(d.get("cylinders_per_throw", 1)) != 1 or bool(d.get("throw_angles_deg"))
    if v_layout:  # the layout gives the TDCs (EngineSpec derives them from the geometry)
        d.setdefault("tdc_deg", [])
    if "tdc_deg" not in d:
        tdc = [0.0] * n
        fo = list(d["firing_order"])
        try:
            k1 = fo.index(1)
        except ValueError:
            raise VsensorError(f"{source}: EngineSpec.firing_order: {fo} does not hold cylinder 1") from None
        for k, c in enumerate(fo):
            tdc[int(c) - 1] = ((k - k1) * 720.0 / n) % 720.0
        default("tdc_deg", tdc)
    default("crankcase_pressure", 1.0e5)
    default("m_piston", 1500.0 * d["bore"] ** 3)
    default("m_rod", 0.8 * d["m_piston"])
    default("rod_cg_to_big_end", d["conrod_length"] / 3.0)
    if "flywheel_inertia" not in d:
        if total is None:
            raise VsensorError(f"{source}: the engine file must give flywheel_inertia or total_inertia "
                               "[kg m^2] (the estimate scales with it; `vsensor identify` finds it from "
                               "an engine-off run-down)")
        total = float(total)
        default("crankshaft_inertia", 0.15 * total)
        default("damper_inertia", 0.02 * total)
        default("front_inertia", 0.02 * total)
        rest = total - d["crankshaft_inertia"] - d["damper_inertia"] - d["front_inertia"] \
            - _mean_throw_inertia(d)
        if not rest > 0:
            raise VsensorError(f"{source}: total_inertia {total:g} kg m^2 is smaller than the crank "
                               f"train's own ({total - rest:g} kg m^2 from the masses and defaults)")
        default("flywheel_inertia", rest)
    else:
        if total is not None:
            raise VsensorError(f"{source}: give flywheel_inertia or total_inertia, not both")
        fw = d["flywheel_inertia"]
        default("crankshaft_inertia", 0.15 * fw)
        default("damper_inertia", 0.02 * fw)
        default("front_inertia", 0.02 * fw)
        for k in ("crankshaft_inertia", "damper_inertia", "front_inertia"):
            if k in defaulted:
                defaulted[k] = defaulted[k].replace("total_inertia", "flywheel_inertia")
    n_nodes = n // max(int(d.get("cylinders_per_throw", 1)), 1) + 3  # one node per crank throw
    j_rot = d["damper_inertia"] + d["front_inertia"] + d["flywheel_inertia"] + d["crankshaft_inertia"]
    k_stiff = j_rot * (2 * math.pi * 600.0) ** 2
    default("stiffness", [k_stiff] * (n_nodes - 1))
    j_node = j_rot / n_nodes
    default("relative_damping", [2 * 0.05 * math.sqrt(k * j_node) for k in d["stiffness"]])
    default("absolute_damping", [0.0] * n_nodes)
    if "friction" not in d:
        d["friction"] = dataclasses.asdict(GENERIC_FRICTION)
        defaulted["friction"] = DEFAULT_RULES["friction"]
    elif isinstance(d["friction"], dict):
        base = dataclasses.asdict(FrictionCoefficients(piston=(0.0, 0.0, 0.0), valve=(0.0, 0.0, 0.0),
                                                       crank=(0.0, 0.0, 0.0), oil=(0.0, 0.0, 0.0)))
        for k in base:
            if k not in d["friction"]:
                defaulted[f"friction.{k}"] = "0 (not given)" if k != "oil_reference_degC" else "90 degC"
        d["friction"] = {**base, **d["friction"]}
    if "auxiliaries" not in d:
        d["auxiliaries"] = dataclasses.asdict(NO_AUXILIARIES)
        defaulted["auxiliaries"] = DEFAULT_RULES["auxiliaries"]
    elif isinstance(d["auxiliaries"], dict):
        base = dataclasses.asdict(NO_AUXILIARIES)
        for k in base:
            if k not in d["auxiliaries"]:
                defaulted[f"auxiliaries.{k}"] = "none (zero torque)" if not k.startswith("gr_") \
                    else "gear ratio (no torque without the unit)"
        d["auxiliaries"] = {**base, **d["auxiliaries"]}
    _check_fields(d, source)
    try:
        spec = EngineSpec.from_dict(d)
    except (SpecError, TypeError, ValueError) as e:
        raise VsensorError(f"{source}: {e}") from None
    out = {**data, **extra}
    if total is not None:
        out["total_inertia"] = total
    ef = EngineFile(spec, defaulted, source, None, out)
    return _plausible(ef) if check else ef


#: Kept for code that imported the old private name; use :func:`read_mapping`.
_read_mapping = read_mapping

_SPEC_FIELDS = frozenset(f.name for f in dataclasses.fields(EngineSpec))


def _from_mapping(data: dict, source: str) -> EngineFile:
    """A complete ``EngineSpec.to_dict`` (possibly under ``"engine"``) as it is; anything
    else by the rules of :func:`engine_from_dict`."""
    identified = data.get("identified") if isinstance(data.get("identified"), dict) else None
    if isinstance(data.get("engine"), dict):  # vsensor calibrate: the engine beside its report
        data = data["engine"]
    check_size(data, source)
    if _SPEC_FIELDS - set(LAYOUT_DEFAULTS) <= set(data) <= _SPEC_FIELDS:  # every field (the layout's may be
        # left at their inline defaults) and nothing else: nothing to fill in
        _check_fields(data, source)
        try:
            spec = EngineSpec.from_dict(data)
        except (SpecError, TypeError, ValueError) as e:
            raise VsensorError(f"{source}: {e}") from None
        out = dict(data)
        if identified is not None:  # what calibrate identified beside the engine (e.g. the wheel)
            out["identified"] = identified
        return _plausible(EngineFile(spec, {}, source, None, out))
    ef = engine_from_dict(data, source=source)
    if identified is not None and "identified" not in (ef.data or {}):  # kept for every engine, not
        # only one written field for field (an engine without a load side has no `load` entry)
        ef = dataclasses.replace(ef, data={**(ef.data or {}), "identified": identified})
    return ef


def _identified(engine: EngineFile, name: str):
    """``identified.<name>`` of an engine file as written (None where absent)."""
    ident = (engine.data or {}).get("identified")
    return ident.get(name) if isinstance(ident, dict) else None


def _identified_table(engine: EngineFile, name: str, what: str = "a table"):
    """``(identified.<name>, where)``: the table (None where absent) and its place for
    error messages; a value that is not a table raises, naming the file."""
    tab = _identified(engine, name)
    where = f"{engine.source}: identified.{name}"
    if tab is not None and not isinstance(tab, dict):
        raise VsensorError(f"{where} must be {what}, got {type(tab).__name__}")
    return tab, where


def learned_wheel(engine: EngineFile) -> dict | None:
    """The inductive wheel an engine file says was learned (``identified.wheel``), if it
    holds tooth offsets.

    Parameters
    ----------
    engine : EngineFile
        A loaded engine (:func:`load_engine`).

    Returns
    -------
    dict or None
        ``{"teeth", "missing", "tooth_offsets_deg", ...}`` as written by ``vsensor calibrate``
        (offsets [deg], one per tooth position, 0 = the first edge after the gap; also
        ``sigma_deg`` and ``unidentified_orders`` where learned), or None.

    Raises
    ------
    VsensorError
        ``identified.wheel`` is not a table, or its offsets are not one number per tooth.
    """
    wheel = _identified(engine, "wheel")
    if wheel is None or not isinstance(wheel, dict) or wheel.get("tooth_offsets_deg") is None:
        return None
    offs = wheel["tooth_offsets_deg"]
    teeth = wheel.get("teeth")
    if not isinstance(offs, list) or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in offs) \
            or not isinstance(teeth, int) or len(offs) != teeth:
        raise VsensorError(f"{engine.source}: identified.wheel.tooth_offsets_deg must be one finite number per "
                           f"tooth position (teeth = {teeth!r}), got {type(offs).__name__} of "
                           f"{len(offs) if isinstance(offs, list) else '?'}")
    return wheel


def loss_map(engine: EngineFile) -> dict | None:
    """The loss map an engine file says was identified (``identified.loss_map``, written by
    ``vsensor calibrate``), if it has one.

    Parameters
    ----------
    engine : EngineFile
        A loaded engine (:func:`load_engine`).

    Returns
    -------
    dict or None
        ``{"model", "terms", "coefficients", "covariance", "sigma_nm", "speed_range_rpm",
        "brake_torque_range_nm", ...}`` as :func:`vsensor.calibration.mechanics.fit_loss_map`
        writes it (coefficients in N m per unit of their term: 1, ω [rad/s], ω², T_brake
        [N m]; 1-σ [N m]; ranges [rpm], [N m]), or None.

    Raises
    ------
    VsensorError
        ``identified.loss_map`` is not a table, names an unknown term, lacks a term's
        coefficient, or gives a non-finite number.
    """
    lmap, where = _identified_table(engine, "loss_map")
    if lmap is None:
        return None
    terms, coefs = lmap.get("terms"), lmap.get("coefficients")
    known = ("1", "omega", "omega2", "brake_torque")
    if not isinstance(terms, list) or not terms or any(t not in known for t in terms):
        raise VsensorError(f"{where}.terms must list some of {', '.join(known)}, got {terms!r}")
    if not isinstance(coefs, dict) or any(not isinstance(coefs.get(t), dict) for t in terms):
        raise VsensorError(f"{where}.coefficients must give each term's value, got {coefs!r}")

    def finite(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    numbers = [coefs[t].get("value") for t in terms] + [lmap.get("sigma_nm")] + \
        list(lmap.get("speed_range_rpm") or [None]) + list(lmap.get("brake_torque_range_nm") or [None])
    if not all(finite(x) for x in numbers) or len(lmap["speed_range_rpm"]) != 2 \
            or len(lmap["brake_torque_range_nm"]) != 2:
        raise VsensorError(f"{where}: coefficient values, sigma_nm [N m], speed_range_rpm [rpm] and "
                           "brake_torque_range_nm [N m] (two numbers each) must be finite numbers")
    cov = lmap.get("covariance")
    if cov is not None and (not isinstance(cov, list) or len(cov) != len(terms)
                            or any(not isinstance(r, list) or len(r) != len(terms) or not all(map(finite, r))
                                   for r in cov)):
        raise VsensorError(f"{where}.covariance must be a {len(terms)} x {len(terms)} table of finite numbers")
    return lmap


#: The summary quantities a model-error scale of the 1-σ may name (``identified.sigma_scale``).
SIGMA_SCALE_KEYS = ("imep_pa", "ca50_deg", "p_max_pa", "theta_max_deg")


def sigma_scale(engine: EngineFile, wheel: str) -> dict | None:
    """The factors by which a crank-only estimate's 1-σ is to be widened on ``wheel``, as
    ``vsensor calibrate`` measured them on its instrumented working points
    (``identified.sigma_scale``, :func:`vsensor.pipeline.calibrate.sigma_scales`).

    Parameters
    ----------
    engine : EngineFile
        A loaded engine (:func:`load_engine`).
    wheel : {"optical", "inductive"}
        The wheel the estimate reads.

    Returns
    -------
    dict or None
        ``{"scale": {key: factor [-] ≥ 1}, "ratios": ..., "n": ..., "points": ...,
        "rule": ...}`` for that wheel (keys of :data:`SIGMA_SCALE_KEYS`), or None when the
        engine file has none for it.

    Raises
    ------
    VsensorError
        ``identified.sigma_scale`` is not a table, or a factor is not a finite number ≥ 1.
    """
    tab, where = _identified_table(engine, "sigma_scale", "a table of wheels")
    if tab is None:
        return None
    entry = tab.get(wheel)
    if entry is None:
        return None
    sc = entry.get("scale") if isinstance(entry, dict) else None
    if not isinstance(sc, dict):
        raise VsensorError(f"{where}.{wheel}.scale must be a table of factors")
    for k, v in sc.items():
        if k not in SIGMA_SCALE_KEYS:
            raise VsensorError(f"{where}.{wheel}.scale names {k!r}; known: {', '.join(SIGMA_SCALE_KEYS)}")
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 1.0:
            raise VsensorError(f"{where}.{wheel}.scale.{k} must be a finite number >= 1, got {v!r}")
    return entry


def harmonic_limit(engine: EngineFile) -> dict | None:
    """The harmonic limit ``vsensor calibrate`` chose for the combustion fit
    (``identified.harmonics``, :func:`vsensor.pipeline.calibrate.select_harmonic_limit`).

    Parameters
    ----------
    engine : EngineFile
        A loaded engine (:func:`load_engine`).

    Returns
    -------
    dict or None
        ``{"f_max_hz": limit [Hz] or None (every harmonic), "first_mode_hz", "ratio",
        "scores", "rule", ...}``, or None when the engine file has none.

    Raises
    ------
    VsensorError
        ``identified.harmonics`` is not a table, or its ``f_max_hz`` is neither None nor a
        positive finite number.
    """
    tab, where = _identified_table(engine, "harmonics")
    if tab is None:
        return None
    f = tab.get("f_max_hz")
    if f is not None and (isinstance(f, bool) or not isinstance(f, (int, float)) or not math.isfinite(f) or f <= 0):
        raise VsensorError(f"{where}.f_max_hz must be a positive number of Hz or null, got {f!r}")
    return tab


def identified_load_side(engine: EngineFile) -> dict | None:
    """What ``vsensor calibrate`` found when it sought a minimal load side, against the
    described one or the shaft ending at the flywheel (``identified.load_side``,
    :func:`vsensor.pipeline.calibrate.calibrate_engine`).

    Parameters
    ----------
    engine : EngineFile
        A loaded engine (:func:`load_engine`).

    Returns
    -------
    dict or None
        ``{"identified": bool, "described": bool, "start_hz", "coupling_mode_hz" [Hz],
        "values" (the kept load side, SI units), "candidates", "rule"}``, or None when the
        engine file has none.

    Raises
    ------
    VsensorError
        ``identified.load_side`` is not a table, its ``identified`` is not true or false,
        or it says a load side was identified where the engine has none.
    """
    tab, where = _identified_table(engine, "load_side")
    if tab is None:
        return None
    if not isinstance(tab.get("identified"), bool):
        raise VsensorError(f"{where}.identified must be true or false, got {tab.get('identified')!r}")
    if tab["identified"] and engine.spec.load is None:
        raise VsensorError(f"{where} says a load side was identified, but the file's engine has none "
                           "(its 'load' entry is missing): rerun vsensor calibrate or remove identified.load_side")
    return tab


def combustion_priors(engine: EngineFile) -> dict | None:
    """The combustion fit's engine priors ``vsensor calibrate`` learned on its transducers
    (``identified.combustion_priors``, :func:`vsensor.pipeline.calibrate.learn_combustion_priors`).

    Parameters
    ----------
    engine : EngineFile
        A loaded engine (:func:`load_engine`).

    Returns
    -------
    dict or None
        ``{"priors": {FitOptions field: [mean, 1-σ]}, "points": [...], ...}`` (dimensionless
        priors), or None when the engine file has none.

    Raises
    ------
    VsensorError
        ``identified.combustion_priors`` is not a table with a ``priors`` table.
    """
    tab = _identified(engine, "combustion_priors")
    if tab is None:
        return None
    if not isinstance(tab, dict) or not isinstance(tab.get("priors"), dict):
        raise VsensorError(f"{engine.source}: identified.combustion_priors must be a table with a 'priors' table "
                           "of field: [mean, sigma]")
    return tab


def with_learned_wheel(bench, engine: EngineFile):
    """The bench with an engine file's learned inductive-wheel tooth offsets in its metadata
    (:func:`apply_learned_wheel` with :func:`learned_wheel`).

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (never modified; a copy is returned when something changes).
    engine : EngineFile
        The engine file, e.g. ``vsensor calibrate``'s output.

    Returns
    -------
    vsensor.io.bench.BenchData
        ``bench`` itself when the engine file learned no wheel or the bench has its own,
        otherwise a copy with the offsets.
    """
    learned = learned_wheel(engine)
    return bench if learned is None else apply_learned_wheel(bench, learned, engine.source)


def apply_learned_wheel(bench, learned: dict, source: str = "the learned wheel"):
    """The bench with learned inductive-wheel tooth offsets in its metadata
    (``sensors.inductive.tooth_offsets_deg``), so that every step that builds the wheel from
    the bench applies them. A bench that already carries its own offsets keeps them.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording (never modified).
    learned : dict
        ``{"teeth", "missing", "tooth_offsets_deg"}`` (offsets [deg] per tooth position),
        as :func:`learned_wheel` returns; its ``order_sigma_deg`` ({order: 1-σ [deg]} of
        the orders it knows only that well), where given, goes along.
    source : str
        Where it was learned (named in messages).

    Returns
    -------
    vsensor.io.bench.BenchData
        ``bench`` itself when it has its own offsets or no inductive wheel, otherwise a copy
        with the offsets.

    Raises
    ------
    VsensorError
        The learned wheel is not the bench's (another tooth count or gap).
    """
    ind = ((bench.meta or {}).get("sensors") or {}).get("inductive")
    if not isinstance(ind, dict) or ind.get("tooth_offsets_deg") is not None:
        return bench
    teeth, missing = int(ind.get("teeth", 60)), int(ind.get("missing", 2))
    if (teeth, missing) != (int(learned["teeth"]), int(learned.get("missing", missing))):
        raise VsensorError(f"{source}: its learned wheel is {learned['teeth']}-{learned.get('missing')}, "
                           f"the bench {bench.path or ''} has a {teeth}-{missing} wheel")
    meta = json.loads(json.dumps(bench.meta))
    meta["sensors"]["inductive"]["tooth_offsets_deg"] = [float(x) for x in learned["tooth_offsets_deg"]]
    sig = learned.get("order_sigma_deg") or {}
    if not isinstance(sig, dict):
        raise VsensorError(f"{source}: identified.wheel.order_sigma_deg must be a table of order: 1-sigma [deg]")
    try:
        sig = {str(int(k)): float(v) for k, v in sig.items()}
    except (TypeError, ValueError):
        raise VsensorError(f"{source}: identified.wheel.order_sigma_deg must map integer orders to numbers [deg]") from None
    sig = {k: v for k, v in sig.items() if int(k) > 0 and math.isfinite(v) and v > 0}
    if sig:  # what the learning could not tell (well), for the fit to weigh (combustion.measure)
        meta["sensors"]["inductive"]["order_sigma_deg"] = sig
    return dataclasses.replace(bench, meta=meta)


def load_engine(source) -> EngineFile:
    """Read an engine from any source a command accepts: the one engine loader.

    Parameters
    ----------
    source : str, Path, EngineFile, EngineSpec or dict
        * a ``.json`` or ``.toml`` engine file: a user's description (fields left out are
          defaulted by :data:`DEFAULT_RULES` and listed, never silently DC13 values unless
          the file says ``preset = "dc13"``), or a complete ``EngineSpec.to_dict``,
          possibly under an ``"engine"`` key beside a report (``vsensor calibrate``);
        * a bench file (``.npz``): the engine in its metadata, with the fields its own
          engine file defaulted (``meta["engine_defaults"]``);
        * a mapping: as the content of an engine file (source ``"dict"``);
        * an :class:`~vsensor.spec.EngineSpec`: taken as it is (nothing defaulted);
        * an :class:`EngineFile`: returned unchanged.

    Returns
    -------
    EngineFile
        The engine, and where each field came from (``defaulted``, ``preset``,
        :meth:`EngineFile.field_sources`).

    Raises
    ------
    VsensorError
        A missing or unreadable file, an invalid description (naming the file and the
        field), a bench file without an engine, or a source of another type.
    """
    if isinstance(source, EngineFile):
        return source
    if isinstance(source, EngineSpec):
        return EngineFile(source, {}, "EngineSpec", None, source.to_dict())
    if isinstance(source, dict):
        return _from_mapping(source, "dict")
    if not isinstance(source, (str, Path)):
        raise VsensorError(f"an engine is a file path, a dict, an EngineSpec or an EngineFile, "
                           f"got {type(source).__name__}")
    p = Path(source)
    if p.suffix.lower() == ".npz":
        meta = read_meta(p)
        eng = meta.get("engine")
        if not isinstance(eng, dict):
            raise VsensorError(f"{p}: the bench file's metadata holds no engine")
        _check_fields(eng, f"{p}: meta.engine")
        try:
            spec = EngineSpec.from_dict(eng)
        except (SpecError, TypeError, ValueError) as e:
            raise VsensorError(f"{p}: meta.engine: {e}") from None
        return _plausible(EngineFile(spec, dict(meta.get("engine_defaults") or {}), str(p), None, dict(eng)))
    return _from_mapping(read_mapping(p), str(p))


def load_engine_file(path) -> EngineFile:
    """Read an engine file (``.json``, ``.toml``, or a bench file's ``.npz`` metadata).

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    EngineFile
        As :func:`load_engine` (this is that loader, for a path).
    """
    return load_engine(Path(path))


def geometry_from_dict(data: dict, source: str = "dict") -> CylinderGeometry:
    """The cylinder geometry of an engine file's content, without needing the rest (e.g.
    for ``vsensor identify`` before the inertia is known).

    Parameters
    ----------
    data : dict
        The engine file's content (``bore``, ``stroke``, ``conrod_length`` [m],
        ``compression_ratio`` [-], or ``preset = "dc13"``).
    source : str
        Named in messages.

    Returns
    -------
    CylinderGeometry
        Bore, stroke, rod length [m] and compression ratio [-].
    """
    if str(data.get("preset", "")).lower() == "dc13":
        s = dc13()
        base = {k: getattr(s, k) for k in ("bore", "stroke", "conrod_length", "compression_ratio")}
        data = {**base, **data}
    missing = [k for k in ("bore", "stroke", "conrod_length", "compression_ratio") if k not in data]
    if missing:
        raise VsensorError(f"{source}: the engine file must give {', '.join(missing)}")
    for k in ("bore", "stroke", "conrod_length", "compression_ratio"):
        if not _finite(data[k]) or not data[k] > 0:
            raise VsensorError(f"{source}: EngineSpec.{k}: must be a finite number > 0, got {data[k]!r}")
    return CylinderGeometry(float(data["bore"]), float(data["stroke"]), float(data["conrod_length"]),
                            float(data["compression_ratio"]))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if isinstance(v, int) else repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise VsensorError(f"cannot write {v!r} to TOML")


def engine_file_text(data: dict, fmt: str = "json") -> str:
    """An engine file's text for a mapping of fields.

    Parameters
    ----------
    data : dict
        Field → value (numbers in SI units, lists, strings, nested tables).
    fmt : {"json", "toml"}
        The text format.

    Returns
    -------
    str
        The file's text, ending in a newline.
    """
    if fmt == "json":
        return json.dumps(data, indent=2) + "\n"
    lines, tables = [], []
    for k, v in data.items():
        (tables if isinstance(v, dict) else lines).append((k, v))
    out = [f"{k} = {_toml_value(v)}" for k, v in lines]

    def table(prefix, tab):
        out.append("")
        out.append(f"[{prefix}]")
        subs = []
        for k, v in tab.items():
            if isinstance(v, dict):
                subs.append((k, v))
            else:
                out.append(f"{k} = {_toml_value(v)}")
        for k, v in subs:
            table(f"{prefix}.{k}", v)

    for k, v in tables:
        table(k, v)
    return "\n".join(out) + "\n"


def save_engine_file(path, data: dict, overwrite: bool = False) -> Path:
    """Write an engine file (JSON, or TOML for a ``.toml`` name) atomically.

    Parameters
    ----------
    path : str or Path
        The file to write.
    data : dict
        Its fields (see :func:`engine_file_text`).
    overwrite : bool
        Replace an existing file; otherwise :class:`FileExistsError`.

    Returns
    -------
    Path
        The path written.
    """
    p = Path(path)
    fmt = "toml" if p.suffix.lower() == ".toml" else "json"
    atomic_write_text(p, engine_file_text(data, fmt), overwrite=overwrite)
    return p
