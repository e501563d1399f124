"""Signal processing of the bench channels (thesis §4.3).

* :mod:`vsensor.signals.wheel` — wheels, gap detection, tooth times → speed (Eq. 4.14);
* :mod:`vsensor.signals.cad` — resampling, zero-phase filtering, θ̈ and T_CAD (Eq. 4.15);
* :mod:`vsensor.signals.channels` — pressure and per-cycle channels of a bench, pegged and
  cycle-averaged;
* :mod:`vsensor.signals.pickup` — pickup-voltage decoding: edges (adaptive-threshold
  Schmitt trigger), wheel decoding (the N−M gap), phasing (the firing revolution from cam,
  pressure or speed; TDC from a motored peak) and pegging, onto a crank-angle grid.
"""
