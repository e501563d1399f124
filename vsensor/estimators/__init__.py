"""Estimators: from the crank signal to each cylinder's gas torque, pressure and combustion.

* :mod:`vsensor.estimators.registry` — the estimator protocol and registry: every estimator
  registered once with its name, options, needs and one-line summary;
* :mod:`vsensor.estimators.builtin` — the registered estimators: the model-based
  ``combustion`` fit and the thesis's chain ``rts``, ``kalman``, ``inverse``;
* :mod:`vsensor.estimators.separation` — cylinder separation (Eq. 5.3, Fig. 2.9), rigid and
  dynamic crankshaft, and the one home of the other cylinders' pressure assumption;
* :mod:`vsensor.estimators.pressure` — inverse crank-slider and Kalman filter / RTS smoother
  (§5.4–5.5);
* :mod:`vsensor.estimators.combustion`, :mod:`vsensor.estimators.cyclefit` — the
  model-based combustion fit, cycle-averaged and per cycle (beyond the thesis).

Estimators see the nominal engine and the bench channels only, never a truth file.

Adding an estimator is one module (an options dataclass and a ``run`` function) and one
registration line below (book, API reference, "Adding an estimator").
"""

from vsensor.estimators import builtin
from vsensor.estimators.registry import register

register(builtin.COMBUSTION)
register(builtin.RTS)
register(builtin.KALMAN)
register(builtin.INVERSE)
