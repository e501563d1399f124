"""Calibration: what the bench data identify about the sensors and the engine, beyond the
thesis's nominal parameters.

* :mod:`vsensor.calibration.wheel` — tooth-pitch errors of a crank wheel, learned against
  the bench's optical disk;
* :mod:`vsensor.calibration.teeth` — a wheel's tooth-angle errors learned from its own edge
  times, with no reference encoder (what the data cannot separate from the engine's motion
  is reported, not guessed);
* :mod:`vsensor.calibration.rundown` — inertia and drag from engine-off run-downs, TDC
  offset, polytropic exponent and loss angle from motored pressure;
* :mod:`vsensor.calibration.unfired` — inertia, reciprocating mass and drag from an
  unfired record through the known gas torque of its compressions (no friction reference);
* :mod:`vsensor.calibration.mechanics` — shaft, damper, flywheel and load-side parameters
  fitted jointly over several working points.
"""
