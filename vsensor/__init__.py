"""vsensor: a crank-angle based virtual in-cylinder pressure sensor for heavy-duty diesels.

Implements and extends M. Gustafsson, "Crank Angle Based Virtual Cylinder Pressure Sensor
in Heavy-Duty Engine Application", MSc thesis, Linköping University, 2015
(LiTH-ISY-EX--15/4921--SE). Equation numbers in docstrings refer to that thesis.

The package is layered; the data path reads top to bottom, and a module imports only
from its own layer and those above it (the first three rows are one layer;
``tests/test_architecture.py`` checks the order; this module and ``__main__`` are the
exempt entry points):

========================  ============================================================
``vsensor.errors``        the error types (:class:`~vsensor.errors.VsensorError`, …)
``vsensor.spec``          the engine description (:class:`~vsensor.spec.EngineSpec`)
``vsensor.conventions``   angles, cycles, named windows, unit conversions
``vsensor.models``        physics: kinematics, torques, crankshaft, pressure models
``vsensor.analysis``      IMEP, peak pressure, pegging; torque errors per firing window
``vsensor.signals``       tooth times → speed → T_CAD; bench channels cycle-averaged
``vsensor.estimators``    cylinder separation, pressure estimators
``vsensor.calibration``   what the data identify (tooth-pitch errors, …)
``vsensor.io``            bench, truth and estimate files (one atomic writer)
``vsensor.pipeline``      whole-bench chains (what the CLI runs)
``vsensor.evaluation``    metrics and scoring (the only reader of truth files)
``vsensor.testcell``      the synthetic test cell (ground truth)
``vsensor.plotting``      figure helpers and Markdown tables
``vsensor._book``         the book's views, runner and checks
``vsensor.cli``           the ``vsensor`` command line
========================  ============================================================

The few entry points most users need are importable from ``vsensor`` itself:
:class:`~vsensor.spec.EngineSpec`, :func:`~vsensor.spec.dc13`,
:func:`~vsensor.io.bench.load_bench`, :func:`~vsensor.signals.cad.crank_torque`,
:func:`~vsensor.pipeline.bench.estimate_bench`,
:class:`~vsensor.models.crankshaft.TorsionalModel` and the error types
:class:`~vsensor.errors.VsensorError` and :class:`~vsensor.errors.DataError`. They are
loaded on first use (:func:`__getattr__`, PEP 562), so ``import vsensor.cli`` and a command
that needs none of them do not pay for the models and the pipeline.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from vsensor.errors import DataError, VsensorError

if TYPE_CHECKING:  # what the lazy names are, for type checkers and editors
    from vsensor.io.bench import load_bench
    from vsensor.models.crankshaft import TorsionalModel
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.signals.cad import crank_torque
    from vsensor.spec import EngineSpec, SpecError, dc13

__version__ = "0.2.0"
__all__ = ["EngineSpec", "SpecError", "dc13", "VsensorError", "DataError", "load_bench", "crank_torque",
           "estimate_bench", "TorsionalModel", "__version__"]

#: The entry points imported on first access: name → the module that defines it.
_LAZY_EXPORTS = {
    "EngineSpec": "vsensor.spec",
    "SpecError": "vsensor.spec",
    "dc13": "vsensor.spec",
    "load_bench": "vsensor.io.bench",
    "crank_torque": "vsensor.signals.cad",
    "estimate_bench": "vsensor.pipeline.bench",
    "TorsionalModel": "vsensor.models.crankshaft",
}


def __getattr__(name: str):
    """An entry point of :data:`_LAZY_EXPORTS`, imported from its module on first access.

    Parameters
    ----------
    name : str
        The attribute asked for (``vsensor.load_bench``, ``from vsensor import dc13``).

    Returns
    -------
    object
        The function or class, also bound in this module so that the next access is a
        plain attribute.

    Raises
    ------
    AttributeError
        ``name`` is not an entry point (the import system then looks for a submodule).
    """
    module = _LAZY_EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names, the entry points not yet loaded included.

    Returns
    -------
    list of str
        Sorted names of the module's attributes and of :data:`__all__`.
    """
    return sorted(set(globals()) | set(__all__))
