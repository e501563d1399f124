"""Every public function and class of the checked modules carries a numpydoc docstring that
matches its signature (in the spirit of python-control's docstring test).

For each module of :data:`CHECKED_MODULES` the public objects are the names in its
``__all__`` or, without one, the functions and classes defined in the module itself whose
names do not start with ``_``. Each public function (and each public method defined in a
public class) must have

* a ``Parameters`` section naming every parameter of its signature (``self``/``cls``
  excluded; ``*args``/``**kwargs`` by name, with or without the stars) and no parameter the
  signature does not have (a function without parameters needs no such section);
* a ``Returns`` (or ``Yields``) section unless it returns None: the return annotation
  decides when there is one, else the body (a ``return <value>`` or a ``yield``).

A dataclass (or named tuple) names every field under ``Attributes`` or ``Parameters``; a
property needs a one-line docstring with a unit in brackets (``[Hz]``, ``[-]``). A checked
module's own docstring must say more than the module's dotted name.

The numpydoc sections are parsed here (no docstring dependency): a section is a title line
followed by a line of dashes; an entry line starts at the section's indentation and reads
``name : type`` or ``name`` alone, several names separated by commas.

:data:`PENDING_MODULES` are modules being documented (or created) on other branches: their
cases are expected to fail until then (``xfail``, not strict), and a module that does not
exist yet is skipped. Move a module into :data:`CHECKED_MODULES` once it passes.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import re
import textwrap
import types

import pytest

#: Modules whose public API must be fully documented.
CHECKED_MODULES = [
    "vsensor.analysis",
    "vsensor.calibration.wheel",
    "vsensor.calibration.mechanics",
    "vsensor.calibration.rundown",
    "vsensor.calibration.teeth",
    "vsensor.calibration.unfired",
    "vsensor.signals.wheel",
    "vsensor.signals.cad",
    "vsensor.signals.channels",
    "vsensor.signals.pickup",
    "vsensor.io.atomic",
    "vsensor.io.estimate",
    "vsensor.io.bench",
    "vsensor.io.engine",
    "vsensor.io.mdf",
    "vsensor.io.pickup",
    "vsensor.io.plausibility",
    "vsensor.io.raw",
    "vsensor.io.readers",
    "vsensor.io.recording",
    "vsensor.io.tabular",
    "vsensor.pipeline.batch",
    "vsensor.pipeline.bench",
    "vsensor.pipeline.streaming",
    "vsensor.pipeline.torque",
    "vsensor.pipeline.calibrate",
    "vsensor.estimators.combustion",
    "vsensor.estimators.cyclefit",
    "vsensor.estimators.misfire",
    "vsensor.estimators.percycle",
    "vsensor.estimators.pressure",
    "vsensor.estimators.registry",
    "vsensor.estimators.separation",
    "vsensor.estimators.builtin",
    "vsensor.models.kinematics",
    "vsensor.models.torques",
    "vsensor.models.crankshaft",
    "vsensor.models.pressure",
]

#: Modules allowed to fail while their documentation is being written (none today); listed
#: here they are checked as expected failures and reported when they pass.
PENDING_MODULES = [
]

_PENDING_REASON = "being documented; move to CHECKED_MODULES when it passes"

#: Section titles whose entries are parameters.
PARAMETER_SECTIONS = ("Parameters", "Other Parameters")
#: Section titles that document a returned (or yielded) value.
RETURN_SECTIONS = ("Returns", "Yields")

_ENTRY = re.compile(r"^(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)*)\s*(?::.*)?$")
_UNIT = re.compile(r"\[[^\]]+\]")


# ----------------------------------------------------------------------------- parsing
def parse_sections(doc: str | None) -> dict[str, list[str]]:
    """Numpydoc sections of a docstring: {title: lines of its body}.

    A section is a title line followed by a line of dashes (at least three, nothing
    else); its body runs to the next section's title. The text before the first section
    is not returned. The docstring is dedented first (:func:`inspect.cleandoc`).
    """
    if not doc:
        return {}
    lines = inspect.cleandoc(doc).splitlines()
    starts = [i for i in range(len(lines) - 1)
              if lines[i].strip() and re.fullmatch(r"\s*-{3,}\s*", lines[i + 1])]
    out: dict[str, list[str]] = {}
    for k, i in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else len(lines)
        out[lines[i].strip()] = lines[i + 2:end]
    return out


def entry_names(body: list[str]) -> tuple[list[str], list[str]]:
    """Names of the entries of a section body, and the entry lines that are not entries.

    Entry lines are the non-blank lines at the body's smallest indentation; each reads
    ``name : type``, ``name`` or ``a, b : type``. Stars of ``*args``/``**kwargs`` are
    dropped. Returns ``(names, malformed_lines)``.
    """
    text = [ln for ln in body if ln.strip()]
    if not text:
        return [], []
    indent = min(len(ln) - len(ln.lstrip()) for ln in text)
    names, bad = [], []
    for ln in text:
        if len(ln) - len(ln.lstrip()) != indent:
            continue  # a description line
        m = _ENTRY.match(ln.strip())
        if m is None:
            bad.append(ln.strip())
            continue
        names.extend(n.strip().lstrip("*") for n in m.group(1).split(","))
    return names, bad


def documented_parameters(doc: str | None) -> tuple[list[str], list[str]]:
    """Parameter names documented in the ``Parameters`` (and ``Other Parameters``) sections,
    and the malformed entry lines found there."""
    sections = parse_sections(doc)
    names, bad = [], []
    for title in PARAMETER_SECTIONS:
        n, b = entry_names(sections.get(title, []))
        names += n
        bad += b
    return names, bad


# ----------------------------------------------------------------------------- returns
def _returns_annotation(func) -> object:
    """The return annotation of ``func`` (a string under postponed evaluation), or
    ``inspect.Signature.empty``."""
    try:
        return inspect.signature(func).return_annotation
    except (TypeError, ValueError):
        return inspect.Signature.empty


def _body_returns_value(func) -> tuple[bool, bool] | None:
    """Whether the body of ``func`` has a ``return <value>`` and whether it yields; None if
    the source is not available. Nested functions, classes and lambdas are not searched."""
    try:
        src = textwrap.dedent(inspect.getsource(inspect.unwrap(func)))
    except (OSError, TypeError):
        return None
    tree = ast.parse(src)
    node = tree.body[0]
    returns = yields = False
    stack = list(ast.iter_child_nodes(node))
    while stack:
        n = stack.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        if isinstance(n, ast.Return) and n.value is not None and not (
                isinstance(n.value, ast.Constant) and n.value.value is None):
            returns = True
        elif isinstance(n, (ast.Yield, ast.YieldFrom)):
            yields = True
        stack.extend(ast.iter_child_nodes(n))
    return returns, yields


def needs_returns(func) -> bool:
    """Whether ``func`` must document what it returns (or yields): by its return annotation
    when it has one (``None`` needs nothing), else by its body."""
    ann = _returns_annotation(func)
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None", type(None))
    found = _body_returns_value(func)
    return bool(found and any(found))


# ----------------------------------------------------------------------------- checks
def check_function(name: str, func, extra_doc: str | None = None) -> list[str]:
    """Problems of one function's docstring against its signature (empty: none).

    ``extra_doc`` is searched for parameters too (a class docstring documenting its
    ``__init__``). Every problem names ``name`` and the parameter concerned.
    """
    doc = inspect.getdoc(func)
    if not (doc or extra_doc):
        return [f"{name}: no docstring"]
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    params = [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")]
    names, bad = documented_parameters(doc)
    if extra_doc:
        n2, b2 = documented_parameters(extra_doc)
        names, bad = names + n2, bad + b2
    problems = [f"{name}: malformed Parameters entry {ln!r}" for ln in bad]
    if params and not names:
        problems.append(f"{name}: no Parameters section (parameters {', '.join(params)})")
    else:
        problems += [f"{name}: parameter {p!r} not documented" for p in params if p not in names]
    problems += [f"{name}: documented parameter {p!r} is not in the signature"
                 for p in dict.fromkeys(names) if p not in params]
    if needs_returns(func) and not any(t in parse_sections(doc) for t in RETURN_SECTIONS):
        problems.append(f"{name}: no Returns section")
    return problems


def check_property(name: str, prop: property) -> list[str]:
    """Problems of a property's docstring: it needs one with a unit in brackets."""
    doc = inspect.getdoc(prop)
    if not doc or not doc.strip():
        return [f"{name}: property without a docstring"]
    if not _UNIT.search(doc.splitlines()[0]):
        return [f"{name}: property docstring's first line states no unit in brackets"]
    return []


def _field_names(cls) -> list[str] | None:
    if dataclasses.is_dataclass(cls):
        return [f.name for f in dataclasses.fields(cls)]
    if issubclass(cls, tuple) and hasattr(cls, "_fields"):
        return list(cls._fields)
    return None


def check_class(name: str, cls) -> list[str]:
    """Problems of a class: its docstring, its fields (dataclass, named tuple) or its
    ``__init__`` parameters, and every public method and property defined in it."""
    doc = inspect.getdoc(cls) if cls.__doc__ else None
    if not doc:
        return [f"{name}: no docstring"]
    problems = []
    fields = _field_names(cls)
    if fields is not None:
        sections = parse_sections(doc)
        names, bad = [], []
        for title in ("Attributes", "Parameters"):
            n, b = entry_names(sections.get(title, []))
            names += n
            bad += b
        problems += [f"{name}: malformed Attributes entry {ln!r}" for ln in bad]
        problems += [f"{name}: field {f!r} not documented under Attributes" for f in fields
                     if f not in names]
        problems += [f"{name}: documented attribute {a!r} is neither a field nor an attribute"
                     for a in dict.fromkeys(names) if a not in fields and not hasattr(cls, a)]
    elif "__init__" in vars(cls):
        problems += check_function(f"{name}.__init__", cls.__init__, extra_doc=doc)
    for attr, obj in vars(cls).items():
        if attr.startswith("_"):
            continue
        qual = f"{name}.{attr}"
        if isinstance(obj, property):
            problems += check_property(qual, obj)
        elif isinstance(obj, (staticmethod, classmethod)):
            problems += check_function(qual, obj.__func__)
        elif inspect.isfunction(obj):
            problems += check_function(qual, obj)
    return problems


def public_objects(module) -> dict[str, object]:
    """The public functions and classes of ``module``: its ``__all__`` if it has one, else
    what it defines itself (not imported) under a name without a leading underscore."""
    if hasattr(module, "__all__"):
        names = list(module.__all__)
        objs = {n: getattr(module, n) for n in names}
    else:
        objs = {n: o for n, o in vars(module).items()
                if not n.startswith("_") and getattr(o, "__module__", None) == module.__name__}
    return {n: o for n, o in objs.items() if inspect.isfunction(o) or inspect.isclass(o)}


def check_module(module) -> list[str]:
    """Every problem of the public functions and classes of ``module``, each naming the
    module, the object and the parameter concerned."""
    problems = []
    for n, obj in public_objects(module).items():
        qual = f"{module.__name__}.{n}"
        if inspect.isclass(obj):
            problems += check_class(qual, obj)
        else:
            problems += check_function(qual, obj)
    return problems


def module_docstring_problem(module) -> str | None:
    """Why the module's docstring is a placeholder (None, just its dotted name), or None."""
    doc = (module.__doc__ or "").strip()
    rest = doc.replace(module.__name__, " ")
    words = re.findall(r"[^\W\d_]{2,}", rest)
    if len(words) < 3:
        return f"{module.__name__}: module docstring {doc!r} is a placeholder"
    return None


# ----------------------------------------------------------------------------- the modules
def _cases():
    cases = [pytest.param(m, id=m) for m in CHECKED_MODULES]
    cases += [pytest.param(m, id=m, marks=pytest.mark.xfail(strict=False, reason=_PENDING_REASON))
              for m in PENDING_MODULES]
    return cases


def _import(modname: str):
    if modname in PENDING_MODULES:
        try:
            return importlib.import_module(modname)
        except ModuleNotFoundError as err:
            if err.name and modname.startswith(err.name):
                pytest.skip(f"{modname} does not exist (yet)")
            raise
    return importlib.import_module(modname)


def test_module_lists_are_disjoint():
    assert not set(CHECKED_MODULES) & set(PENDING_MODULES)


@pytest.mark.parametrize("modname", _cases())
def test_module_docstring(modname):
    problem = module_docstring_problem(_import(modname))
    assert problem is None, problem


@pytest.mark.parametrize("modname", _cases())
def test_public_docstrings(modname):
    module = _import(modname)
    assert public_objects(module), f"{modname}: no public function or class found"
    problems = check_module(module)
    assert not problems, f"{len(problems)} docstring problem(s) in {modname}:\n" + "\n".join(problems)


# ----------------------------------------------------------------------------- the checker
def _documented(theta_deg, p, *args, scale=1.0, **kwargs):
    """A fully documented example.

    Parameters
    ----------
    theta_deg : ndarray, shape (N,)
        Crank angle [deg].
    p, scale : float
        Pressure [Pa] and scale [-].
    *args
        More angles [deg].
    **kwargs : dict
        Options.

    Returns
    -------
    float
        The pressure [Pa].
    """
    return p * scale


def _undocumented_parameter(theta_deg, p):
    """Parameter ``p`` is missing.

    Parameters
    ----------
    theta_deg : ndarray
        Crank angle [deg].

    Returns
    -------
    float
    """
    return p


def _stale_parameter(theta_deg):
    """``p`` is no longer a parameter.

    Parameters
    ----------
    theta_deg : ndarray
        Crank angle [deg].
    p : float
        Pressure [Pa].

    Returns
    -------
    float
    """
    return theta_deg


def _missing_returns(theta_deg):
    """Returns a value but says nothing about it.

    Parameters
    ----------
    theta_deg : ndarray
        Crank angle [deg].
    """
    if theta_deg is None:
        return None
    return theta_deg


def _annotated_missing_returns(theta_deg) -> float:
    """Annotated as returning a float, nothing about it.

    Parameters
    ----------
    theta_deg : float
        Crank angle [deg].
    """
    raise NotImplementedError


def _returns_none(theta_deg):
    """Returns nothing: needs no Returns section.

    Parameters
    ----------
    theta_deg : float
        Crank angle [deg].
    """
    def inner():
        return theta_deg  # a nested function's return is not this function's

    if theta_deg < 0:
        return
    inner()


def _no_parameters():
    """No parameters, so no Parameters section.

    Returns
    -------
    int
        One [-].
    """
    return 1


def _no_parameters_section(theta_deg):
    """Documents nothing."""


def _generator(n):
    """Counts.

    Parameters
    ----------
    n : int
        How many [-].
    """
    yield from range(n)


@dataclasses.dataclass
class _Documented:
    """A documented dataclass.

    Attributes
    ----------
    t : ndarray
        Time [s].
    rpm, ts : float
        Speed [rpm] and step [s].
    """

    t: object
    rpm: float
    ts: float

    @property
    def fs(self) -> float:
        """Sampling frequency [Hz]."""
        return 1.0 / self.ts

    def scaled(self, factor: float) -> float:
        """The speed times a factor.

        Parameters
        ----------
        factor : float
            Factor [-].

        Returns
        -------
        float
            Speed [rpm].
        """
        return self.rpm * factor


@dataclasses.dataclass
class _Undocumented:
    """A field and a method are undocumented, a property has no unit.

    Attributes
    ----------
    t : ndarray
        Time [s].
    """

    t: object
    rpm: float

    @property
    def fs(self) -> float:
        """Sampling frequency."""
        return 1.0

    def scaled(self, factor: float) -> float:
        """The speed times a factor."""
        return self.rpm * factor


class _Plain:
    """A plain class documenting its constructor.

    Parameters
    ----------
    wheel : str
        Wheel name.
    """

    def __init__(self, wheel, extra=None):
        self.wheel = wheel


def _problems(func):
    return check_function(func.__name__, func)


def test_checker_accepts_documented_function():
    assert _problems(_documented) == []
    assert _problems(_returns_none) == []
    assert _problems(_no_parameters) == []


def test_checker_finds_undocumented_parameter():
    assert _problems(_undocumented_parameter) == ["_undocumented_parameter: parameter 'p' not documented"]


def test_checker_finds_stale_parameter():
    assert _problems(_stale_parameter) == [
        "_stale_parameter: documented parameter 'p' is not in the signature"]


def test_checker_finds_missing_returns():
    assert _problems(_missing_returns) == ["_missing_returns: no Returns section"]
    assert _problems(_annotated_missing_returns) == ["_annotated_missing_returns: no Returns section"]
    assert _problems(_generator) == ["_generator: no Returns section"]


def test_checker_finds_missing_parameters_section():
    assert _problems(_no_parameters_section) == [
        "_no_parameters_section: no Parameters section (parameters theta_deg)"]


def test_checker_on_classes():
    assert check_class("_Documented", _Documented) == []
    assert check_class("_Undocumented", _Undocumented) == [
        "_Undocumented: field 'rpm' not documented under Attributes",
        "_Undocumented.fs: property docstring's first line states no unit in brackets",
        "_Undocumented.scaled: no Parameters section (parameters factor)",
        "_Undocumented.scaled: no Returns section",
    ]
    assert check_class("_Plain", _Plain) == ["_Plain.__init__: parameter 'extra' not documented"]


def test_checker_on_a_module():
    good = types.ModuleType("vsensor.fake", "vsensor.fake.")
    good.__all__ = ["_documented", "_Documented", "CONSTANT"]
    good._documented, good._Documented, good.CONSTANT = _documented, _Documented, 1.0
    assert list(public_objects(good)) == ["_documented", "_Documented"]
    assert check_module(good) == []
    assert module_docstring_problem(good) == "vsensor.fake: module docstring 'vsensor.fake.' is a placeholder"
    good.__doc__ = "Fake signals: a module for the checker's own test."
    assert module_docstring_problem(good) is None
    bad = types.ModuleType("vsensor.bad", "Bad docstrings: the checker names the module.")
    bad.__all__ = ["_stale_parameter"]
    bad._stale_parameter = _stale_parameter
    assert check_module(bad) == [
        "vsensor.bad._stale_parameter: documented parameter 'p' is not in the signature"]


def test_parse_sections_and_entries():
    sections = parse_sections(_documented.__doc__)
    assert list(sections) == ["Parameters", "Returns"]
    names, bad = entry_names(sections["Parameters"])
    assert names == ["theta_deg", "p", "scale", "args", "kwargs"] and bad == []
    assert entry_names(["this is prose, not an entry"])[1] == ["this is prose, not an entry"]
