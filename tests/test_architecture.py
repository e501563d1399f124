"""The rule that keeps the truth out of the estimators, checked on the source itself, package
by package (:data:`TRUTH_BOUNDARY`): only the test cell, the file layer, the evaluation, the
``score``/``simulate``/``check`` commands and the book may open a truth file or import the
test cell's true parameters; estimators never import the test cell at all."""

from __future__ import annotations

import ast
import importlib
from dataclasses import dataclass
from pathlib import Path

import pytest

#: The package's source, found beside the tests (not by importing it: a bad import that
#: makes ``import vsensor`` fail must still get these tests' actionable messages).
PKG = Path(__file__).resolve().parents[1] / "vsensor"

#: The truth boundary, per package (or top-level module) of ``vsensor``: True where the
#: truth may be touched (with the reason), False where it must never be. Every part of the
#: package is listed, so a new package has to take a side.
TRUTH_BOUNDARY = {
    "testcell": (True, "the simulator: the only writer of truth files"),
    "io": (True, "the file layer reads and writes truth files but computes nothing with them"),
    "evaluation": (True, "scoring against the truth is its job"),
    "cli": (True, "only `vsensor score` (cli/estimate.py), `simulate` (cli/testcell.py) and `check` (cli/check.py)"),
    "_book": (True, "the book's runner and views may show the truth"),
    "models": (False, "physics only"),
    "signals": (False, "processes bench channels"),
    "estimators": (False, "estimators see the bench and the nominal engine only"),
    "calibration": (False, "identifies what is unknown from bench data only"),
    "pipeline": (False, "chains estimators on bench files"),
    "conventions.py": (False, "angle and cycle conventions"),
    "analysis.py": (False, "combustion analysis of any pressure trace"),
    "spec.py": (False, "the nominal engine description"),
    "plotting.py": (False, "figure helpers"),
    "errors.py": (False, "exception types"),
    "__init__.py": (False, "the public entry points"),
    "__main__.py": (False, "`python -m vsensor`"),
}
#: Inside an allowed package, the modules that may touch the truth (None = all).
ALLOWED_MODULES = {"cli": {"cli/estimate.py", "cli/testcell.py", "cli/check.py"}}
#: Packages that must not even import the test cell (its models are not the estimators').
NO_TESTCELL = ("models", "signals", "estimators", "calibration", "pipeline", "conventions.py", "analysis.py")
TRUTH_NAMES = {"load_truth", "TruthData", "true_engine", "truth_path_for"}


def _part(rel: str) -> str:
    return rel.split("/")[0]


def _uses_truth(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in TRUTH_NAMES:
            found.add(node.id)
        elif isinstance(node, ast.Attribute) and node.attr in TRUTH_NAMES:
            found.add(node.attr)
        elif isinstance(node, ast.ImportFrom):
            found.update(a.name for a in node.names if a.name in TRUTH_NAMES)
            if node.module and "testcell.truth" in node.module:
                found.add(node.module)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and ".truth.npz" in node.value:
            found.add(node.value)
    return found


def test_every_part_of_the_package_is_on_one_side_of_the_boundary():
    parts = {_part(p.relative_to(PKG).as_posix()) for p in PKG.rglob("*.py")}
    assert parts <= set(TRUTH_BOUNDARY), f"not classified: {sorted(parts - set(TRUTH_BOUNDARY))}"


def test_estimator_modules_never_touch_the_truth():
    offenders = {}
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).as_posix()
        allowed, _ = TRUTH_BOUNDARY[_part(rel)]
        if allowed and (ALLOWED_MODULES.get(_part(rel)) is None or rel in ALLOWED_MODULES[_part(rel)]):
            continue
        used = _uses_truth(path)
        if used:
            offenders[rel] = sorted(used)
    assert not offenders, f"modules outside the truth boundary use it: {offenders}"


def test_estimators_never_import_the_test_cell():
    offenders = []
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).as_posix()
        if _part(rel) not in NO_TESTCELL:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            mods = []
            if isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            if any(m == "vsensor.testcell" or m.startswith("vsensor.testcell.") for m in mods):
                offenders.append(rel)
    assert not offenders, f"import the test cell: {offenders}"


def test_the_checker_sees_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from vsensor.io.bench import load_truth\nx = load_truth('a.truth.npz')\n")
    assert _uses_truth(bad) >= {"load_truth", "a.truth.npz"}


# ============================================================================ layers
# The layer order the package keeps (the README's "A short tour" and the ``vsensor``
# docstring show it): a module may import only from its own layer and the layers ABOVE it
# in this tuple. The top-level ``vsensor/__init__.py`` and ``vsensor/__main__.py`` are the
# public entry points and may import anything.
LAYERS = (
    ("errors", "spec", "conventions"),
    ("models",),
    ("analysis",),
    ("signals",),
    ("estimators",),
    ("calibration",),
    ("io",),
    ("pipeline",),
    ("evaluation",),
    ("testcell",),
    ("plotting",),
    ("_book",),
    ("cli",),
)
LAYER_OF = {part: i for i, group in enumerate(LAYERS) for part in group}
ORDER_TEXT = " → ".join(", ".join(g) for g in LAYERS)
#: Importers outside the layer order (the package's public entry points).
LAYER_EXEMPT = {"vsensor/__init__.py", "vsensor/__main__.py"}

#: The lazy import mechanisms of the package, both by name (``importlib.import_module``) in
#: one function of one file, so that ``import vsensor.cli`` stays cheap: the command line
#: imports its subcommand modules (:data:`LAZY_LOADER`), and the package root imports the
#: module of an entry point on its first access (:data:`LAZY_EXPORTS`, PEP 562
#: ``__getattr__``). Nothing else may import a vsensor module inside a function or by name.
LAZY_LOADER = ("vsensor/cli/__init__.py", "load_command_module")
LAZY_EXPORTS = ("vsensor/__init__.py", "__getattr__")

#: Temporary exemptions while a refactoring is under way (none today): files allowed to
#: import vsensor modules inside functions, and (importing file, "module.name") private
#: imports across packages. An entry that is no longer needed fails
#: :func:`test_known_exemptions_are_still_needed`, so the lists only shrink.
KNOWN_FUNCTION_LEVEL = frozenset()
KNOWN_PRIVATE = frozenset()


@dataclass(frozen=True)
class Import:
    """One import of a vsensor module found in the source."""

    file: str  # importing file, "vsensor/..." (posix)
    line: int
    importer: str  # dotted module name of the importing file
    target: str  # dotted module imported (the deepest module that exists)
    name: str | None  # the name taken from it (``from target import name``), or None
    in_function: bool  # inside a def / lambda (executed on call, not on import)
    type_checking: bool  # under ``if TYPE_CHECKING:`` (never executed)

    def where(self) -> str:
        return f"{self.file}:{self.line}"


def _module_name(rel: Path) -> str:
    parts = list(rel.with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(root: Path, dotted: str) -> bool:
    p = root.joinpath(*dotted.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _parents(tree: ast.AST) -> dict:
    out = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            out[child] = node
    return out


def _context(node, parents) -> tuple[bool, bool]:
    """(inside a function, under ``if TYPE_CHECKING``) of an AST node."""
    in_function = type_checking = False
    p = parents.get(node)
    while p is not None:
        if isinstance(p, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            in_function = True
        if isinstance(p, ast.If) and "TYPE_CHECKING" in ast.unparse(p.test):
            type_checking = True
        p = parents.get(p)
    return in_function, type_checking


def collect_imports(root: Path) -> list[Import]:
    """Every import of a ``vsensor`` module in the package under ``root`` (the directory
    holding ``vsensor/``): module- and function-level, ``import`` and ``from``, relative
    imports resolved."""
    found = []
    for path in sorted((root / "vsensor").rglob("*.py")):
        rel = path.relative_to(root)
        importer = _module_name(rel)
        tree = ast.parse(path.read_text(), filename=str(path))
        parents = _parents(tree)
        for node in ast.walk(tree):
            pairs = []
            if isinstance(node, ast.Import):
                pairs = [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the importer's package upwards
                    pkg = importer.split(".") if path.name == "__init__.py" else importer.split(".")[:-1]
                    pkg = pkg[: len(pkg) - (node.level - 1)]
                    base = ".".join(pkg + ([node.module] if node.module else []))
                pairs = [(base, a.name) for a in node.names]
            if not pairs:
                continue
            in_function, type_checking = _context(node, parents)
            for module, name in pairs:
                if module != "vsensor" and not module.startswith("vsensor."):
                    continue
                target = module
                if name is not None and _is_module(root, f"{module}.{name}"):
                    target, name = f"{module}.{name}", None  # ``from pkg import submodule``
                while target.count(".") and not _is_module(root, target):
                    target = target.rsplit(".", 1)[0]  # ``import a.b.c`` of a name: its module
                found.append(Import(rel.as_posix(), node.lineno, importer, target, name,
                                    in_function, type_checking))
    return found


def _part_of(module: str) -> str:
    """The layer key of a dotted module: ``vsensor.io.bench`` → ``io``; the root → ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def layer_violations(imports) -> list[str]:
    """One actionable line per import of a layer below the importer's."""
    out = []
    for imp in imports:
        if imp.file in LAYER_EXEMPT or imp.type_checking:
            continue
        src, dst = _part_of(imp.importer), _part_of(imp.target)
        if dst == "":
            out.append(f"{imp.where()} → {imp.target}: imports the package root; import the name from the "
                       "module that defines it")
        elif LAYER_OF[dst] > LAYER_OF[src]:
            out.append(f"{imp.where()} → {imp.target}: layer '{src}' may not import '{dst}', which lies below "
                       f"it; move what is needed up into '{src}' (or a layer above it), or move this code down")
    return list(dict.fromkeys(out))  # one line per import statement


def private_violations(imports, known=frozenset()) -> list[str]:
    """One line per private name (``_x``) imported from another package."""
    out = []
    for imp in imports:
        if not imp.name or not imp.name.startswith("_") or imp.name.startswith("__"):
            continue
        if _part_of(imp.importer) == _part_of(imp.target) or (imp.file, f"{imp.target}.{imp.name}") in known:
            continue
        out.append(f"{imp.where()} imports the private {imp.target}.{imp.name} from another package: make it "
                   "public (a documented name without the underscore) or move it where it is used")
    return out


def function_level_violations(imports, known=frozenset()) -> list[str]:
    """One line per vsensor module imported inside a function."""
    return list(dict.fromkeys(f"{imp.where()} imports {imp.target} inside a function"
                              for imp in imports if imp.in_function and imp.file not in known))


def _literal_strings(node, tree, func) -> list[str] | None:
    """The module names an ``import_module`` argument can take, when the source says so: a
    string literal, or a name bound to a literal tuple/list (at the module top, or as the
    loop variable of a ``for`` over one); None when it cannot be told."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if not isinstance(node, ast.Name):
        return None
    sources = []
    for loop in ast.walk(func) if func is not None else ():
        if isinstance(loop, ast.For) and isinstance(loop.target, ast.Name) and loop.target.id == node.id:
            sources.append(loop.iter)
    for stmt in tree.body:
        if isinstance(stmt, ast.Assign) and any(isinstance(t, ast.Name) and t.id == node.id for t in stmt.targets):
            sources.append(stmt.value)
    names = []
    for src in sources:
        if isinstance(src, ast.Name):  # for x in MODULE_LEVEL_TUPLE
            inner = _literal_strings(src, tree, None)
            if inner is None:
                return None
            names += inner
        elif isinstance(src, (ast.Tuple, ast.List)) and all(isinstance(e, ast.Constant) for e in src.elts):
            names += [e.value for e in src.elts]
        else:
            return None
    return names or None


def dynamic_import_violations(root: Path) -> list[str]:
    """Imports by name (``importlib.import_module``, ``__import__``) that may load a vsensor
    module, outside :data:`LAZY_LOADER` (a literal list of third-party names is fine)."""
    out = []
    for path in sorted((root / "vsensor").rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        tree = ast.parse(path.read_text(), filename=str(path))
        parents = _parents(tree)
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name not in ("import_module", "__import__"):
                continue
            p = parents.get(node)
            while p is not None and not isinstance(p, (ast.FunctionDef, ast.AsyncFunctionDef)):
                p = parents.get(p)
            if (rel, getattr(p, "name", None)) in (LAZY_LOADER, LAZY_EXPORTS):
                continue
            loaded = _literal_strings(node.args[0], tree, p) if node.args else None
            if loaded is not None and not any(m == "vsensor" or m.startswith("vsensor.") for m in loaded):
                continue  # third-party modules by name
            out.append(f"{rel}:{node.lineno} imports {'a module' if loaded is None else loaded} by name "
                       f"({name}); the only lazy import of vsensor modules is {LAZY_LOADER[0]}:{LAZY_LOADER[1]} "
                       "— import at the module top instead")
    return out


def import_cycles(imports) -> list[list[str]]:
    """Strongly connected components (more than one module, or a self-import) of the
    module-level import graph (the imports executed when a module is imported)."""
    graph: dict[str, set] = {}
    for imp in imports:
        if imp.in_function or imp.type_checking:
            continue
        graph.setdefault(imp.importer, set()).add(imp.target)
        graph.setdefault(imp.target, set())
    index, low, stack, on_stack, sccs = {}, {}, [], set(), []

    def visit(v):  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                sccs.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sccs


def _cycle_text(comp, imports) -> str:
    members = set(comp)
    edges = sorted({f"{i.where()} → {i.target}" for i in imports
                    if i.importer in members and i.target in members and not i.in_function and not i.type_checking})
    return " ↔ ".join(comp) + "\n    " + "\n    ".join(edges)


ROOT = PKG.parent
IMPORTS = collect_imports(ROOT)


def test_every_top_level_part_has_a_layer():
    parts = {_part_of(_module_name(p.relative_to(ROOT))) for p in PKG.rglob("*.py")}
    parts -= {"", "__main__"}
    missing = sorted(parts - set(LAYER_OF))
    assert not missing, f"not in the layer order {ORDER_TEXT}: {missing}; add them to LAYERS (and the README)"


def test_no_module_imports_a_layer_below_its_own():
    bad = layer_violations(IMPORTS)
    assert not bad, ("imports against the layer order " + ORDER_TEXT + " (a module may import only its own "
                     "layer and those above it):\n  " + "\n  ".join(bad))


def test_no_import_cycle_between_modules():
    cycles = import_cycles(IMPORTS)
    assert not cycles, ("module-level import cycles (move the shared definitions into a module both import):\n  "
                        + "\n  ".join(_cycle_text(c, IMPORTS) for c in cycles))


def test_no_private_name_is_imported_across_packages():
    bad = private_violations(IMPORTS, KNOWN_PRIVATE)
    assert not bad, "\n  ".join(["private names imported across packages:"] + bad)


def test_vsensor_modules_are_imported_at_the_module_top():
    bad = function_level_violations(IMPORTS, KNOWN_FUNCTION_LEVEL) + dynamic_import_violations(ROOT)
    assert not bad, "\n  ".join([
        "vsensor modules imported inside functions or by name: move these imports to the module top (only "
        "optional or heavy third-party dependencies are imported lazily; the command line loads its "
        f"subcommands through {LAZY_LOADER[0]}:{LAZY_LOADER[1]}); a cycle that appears means shared "
        "definitions belong in a module of their own:"] + bad)


def test_the_command_line_loads_only_its_own_subcommands_lazily():
    """The lazy loader exists, is the documented mechanism, and loads only ``vsensor.cli``
    modules (cli is the last layer, so they may import anything)."""
    import vsensor.cli as cli
    from vsensor.errors import VsensorError

    assert callable(getattr(cli, LAZY_LOADER[1], None))
    assert LAZY_LOADER[1] in (cli.__doc__ or "")
    assert cli.COMMAND_MODULES and all(m.startswith("vsensor.cli.") for m in cli.COMMAND_MODULES)
    assert cli.load_command_module("vsensor.cli.models").register
    with pytest.raises(VsensorError, match="not a command module"):
        cli.load_command_module("vsensor.testcell")


def test_the_package_root_loads_only_its_entry_points_lazily():
    """``vsensor.__getattr__`` serves names of ``__all__`` only (each the object of the module
    its table names; ``dir()`` lists them); anything else is an AttributeError."""
    import vsensor

    table = vsensor._LAZY_EXPORTS
    assert set(table) <= set(vsensor.__all__) and set(vsensor.__all__) <= set(dir(vsensor))
    for name, module in table.items():
        assert module.startswith("vsensor.") and getattr(vsensor, name) is getattr(importlib.import_module(module), name)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        vsensor.no_such_name  # noqa: B018


def test_known_exemptions_are_still_needed():
    """The exemption lists only shrink: a listed file that is clean has to leave the list."""
    still = {i.file for i in IMPORTS if i.in_function}
    assert not (KNOWN_FUNCTION_LEVEL - still), f"clean now, drop from KNOWN_FUNCTION_LEVEL: {sorted(KNOWN_FUNCTION_LEVEL - still)}"
    private = {(i.file, f"{i.target}.{i.name}") for i in IMPORTS if i.name}
    assert not (KNOWN_PRIVATE - private), f"gone now, drop from KNOWN_PRIVATE: {sorted(KNOWN_PRIVATE - private)}"


def _write_package(root: Path, files: dict) -> Path:
    for rel, text in files.items():
        p = root / "vsensor" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for d in {p.parent for p in (root / "vsensor").rglob("*.py")}:
        (d / "__init__.py").touch()
    return root


def test_the_layer_checker_sees_each_kind_of_violation(tmp_path):
    """Each check fails on a deliberately bad package (and names file:line and the target)."""
    root = _write_package(tmp_path, {
        "spec.py": "from vsensor.models.kinematics import s\n",  # spec → models: below
        "models/kinematics.py": "from ..spec import x\n\ndef f():\n    from vsensor.io import bench\n",
        "io/bench.py": "_hidden = 1\n",
        "_book/views.py": "from vsensor.io.bench import _hidden\n",
        "testcell/a.py": "from vsensor.testcell import b\n",
        "testcell/b.py": "from vsensor.testcell.a import thing\n",
        "cli/__init__.py": "import importlib\nmod = importlib.import_module('vsensor.cli.x')\n",
        "_book/runner.py": "import importlib\nLAZY = ('papermill',)\n\ndef f():\n    for n in LAZY:\n"
                           "        importlib.import_module(n)\n",
    })
    imports = collect_imports(root)
    layer = layer_violations(imports)
    assert any(v.startswith("vsensor/spec.py:1 → vsensor.models.kinematics") and "'spec' may not import 'models'" in v
               for v in layer), layer
    assert not any("kinematics.py:1" in v for v in layer)  # relative import resolved: models → spec is fine
    assert any("vsensor/models/kinematics.py:4 → vsensor.io.bench" in v for v in layer)  # function-level counts
    cycles = import_cycles(imports)
    assert ["vsensor.models.kinematics", "vsensor.spec"] in cycles
    assert ["vsensor.testcell.a", "vsensor.testcell.b"] in cycles
    assert private_violations(imports) == [
        "vsensor/_book/views.py:1 imports the private vsensor.io.bench._hidden from another package: make it "
        "public (a documented name without the underscore) or move it where it is used"]
    assert private_violations(imports, {("vsensor/_book/views.py", "vsensor.io.bench._hidden")}) == []
    func = function_level_violations(imports)
    assert len(func) == 1 and func[0].startswith("vsensor/models/kinematics.py:4 imports vsensor.io.bench")
    assert function_level_violations(imports, {"vsensor/models/kinematics.py"}) == []
    dyn = dynamic_import_violations(root)
    assert len(dyn) == 1 and dyn[0].startswith("vsensor/cli/__init__.py:2")  # not inside the lazy loader
    # (the runner's literal list of third-party modules passes)


def test_the_lazy_loader_itself_passes(tmp_path):
    root = _write_package(tmp_path, {"cli/__init__.py": (
        "import importlib\n\ndef load_command_module(name):\n    return importlib.import_module(name)\n"),
        "__init__.py": "import importlib\n\ndef __getattr__(name):\n    return importlib.import_module(name)\n"})
    assert dynamic_import_violations(root) == []


def test_moved_torque_metrics_still_import_from_evaluation_with_a_warning():
    import warnings

    from vsensor import analysis
    from vsensor.evaluation import metrics

    for name in ("window_errors", "oscillation_frequency"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert getattr(metrics, name) is getattr(analysis, name)
        assert any(issubclass(w.category, DeprecationWarning) and f"vsensor.analysis.{name}" in str(w.message)
                   for w in caught)
    with pytest.raises(AttributeError):
        metrics.no_such_metric  # noqa: B018


def _documented_order(text: str) -> list[str]:
    """The parts of the package in the order a layer table names them (first name of a row)."""
    import re

    order = []
    for line in text.splitlines():
        m = re.match(r"^\|? ?`{1,2}vsensor\.(\w+)`{1,2}", line.strip())
        for part in re.findall(r"`{1,2}vsensor\.(\w+)`{1,2}", line) if m else ():
            if part not in order:
                order.append(part)
    return order


def test_the_documented_layer_tables_follow_the_order():
    """The README's tour and the package docstring list the layers as :data:`LAYERS` does."""
    import vsensor

    flat = [p for group in LAYERS for p in group]
    readme = (ROOT / "README.md").read_text()
    tour = readme[readme.index("## A short tour"):]
    tour = tour[: tour.index("The few entry points")]
    assert _documented_order(tour) == flat
    assert _documented_order(vsensor.__doc__) == flat
