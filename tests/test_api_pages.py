"""Every public module of the library's layers has its section on an API page: a module
added without one would leave its docstrings (and every link to them) unrendered."""

from __future__ import annotations

import pkgutil
from pathlib import Path

import vsensor

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTED = ("vsensor.models.", "vsensor.analysis", "vsensor.signals.", "vsensor.estimators.",
              "vsensor.calibration.", "vsensor.io.", "vsensor.pipeline.", "vsensor.evaluation.")
SHIMS = {"vsensor.io.pickup"}  # deprecation shim: re-exports vsensor.signals.pickup


def test_every_public_module_is_on_an_api_page():
    pages = "".join(p.read_text() for p in (ROOT / "book" / "api").glob("*.md"))
    modules = [m.name for m in pkgutil.walk_packages(vsensor.__path__, "vsensor.")
               if m.name.startswith(DOCUMENTED) and not m.ispkg
               and not any(part.startswith("_") for part in m.name.split("."))]
    assert len(modules) > 30
    missing = [m for m in modules if m not in SHIMS and f".. automodule:: {m}\n" not in pages]
    assert not missing, f"modules without a section on an API page (book/api/): {missing}"
