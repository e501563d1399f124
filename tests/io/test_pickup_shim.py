"""The old path ``vsensor.io.pickup`` is a deprecation shim for one release: importing it
warns, naming the new path, and every name it offers is the very object of
:mod:`vsensor.signals.pickup`."""

from __future__ import annotations

import importlib
import sys
import warnings

import vsensor.signals.pickup as new


def _import_old():
    sys.modules.pop("vsensor.io.pickup", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = importlib.import_module("vsensor.io.pickup")
    return old, caught


def test_old_path_warns_and_names_the_new_one():
    _, caught = _import_old()
    dep = [w for w in caught if issubclass(w.category, DeprecationWarning)]
    assert dep, "importing vsensor.io.pickup must warn DeprecationWarning"
    assert "vsensor.signals.pickup" in str(dep[0].message)


def test_old_path_re_exports_the_same_objects():
    old, _ = _import_old()
    assert list(old.__all__) == list(new.__all__)
    for name in new.__all__:
        assert getattr(old, name) is getattr(new, name), name


def test_signals_pickup_imports_no_file_layer():
    import ast
    from pathlib import Path

    tree = ast.parse(Path(new.__file__).read_text())
    mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in mods if m.startswith("vsensor.io")]
