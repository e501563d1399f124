"""Synthetic test cell: combustion (cylinder pressure), driveline simulation and sensor models (thesis ch. 3).

The Scania bench of the thesis is replaced by a simulated test cell of higher fidelity than
any estimator model:

* :mod:`.simulate` — :func:`simulate_working_point`, one working point from the
  conditions through combustion and driveline to the sensors, and
  :func:`without_channels`;
* :mod:`.parts` — what the cell is built from: the test-cell parameters (dyno, flexible
  coupling, speed controller, auxiliary pulsations, sensors), the engine as built, its
  true shaft and losses;
* :mod:`.truth` — the true engine (deterministic deviations from the nominal spec) in the
  data sheet's format, and :func:`.truth.datasheet_differences`, how the nominal data
  sheet differs from the truth;
* :mod:`.combustion` — single-zone cylinder pressure per cylinder and cycle;
* :mod:`.driveline` — the nonlinear torsional simulation of the TRUE shaft (21 nodes:
  viscous-damper ring on a Maxwell fluid element, hub, nose, main journals and crank pins,
  flange with crank gear, flywheel, rear timing-gear train), coupling flange and dyno;
* :mod:`.losses` — the true distributed, angle- and load-resolved friction (not the
  estimators' MEP formula);
* :mod:`.sensors` — optical and inductive wheels, cam sensor, pressure transducers, dyno;
* :mod:`.grid` — the 36 stationary working points (fig-3-2), disk cache, parallel runner;
* :mod:`.engines` — engines other than the DC13 (a single-cylinder and an inline-four
  preset, or any engine file), their true shaft, losses and test cell generated from the
  engine description (``simulate_working_point(..., engine=...)``);
* :mod:`.pickup` — the inductive pickup's voltage and a data logger's raw file.

This package namespace only re-exports the names most users need; each is defined in the
module named above. Its modules import one another in one direction (parts → driveline →
truth → engines → simulate → grid), never back.
"""

from vsensor.testcell import combustion, sensors
from vsensor.testcell.grid import GRID, GRID_LOAD, GRID_RPM
from vsensor.testcell.parts import TestCellParameters, true_shaft
from vsensor.testcell.simulate import REMOVABLE_CHANNELS, json_copy, simulate_working_point, without_channels
from vsensor.testcell.truth import TESTCELL_VERSION, datasheet_differences, true_engine

__all__ = [
    "simulate_working_point",
    "without_channels",
    "REMOVABLE_CHANNELS",
    "GRID_RPM",
    "GRID_LOAD",
    "GRID",
    "true_engine",
    "true_shaft",
    "datasheet_differences",
    "TestCellParameters",
    "TESTCELL_VERSION",
    "combustion",
    "sensors",
    "json_copy",
]
