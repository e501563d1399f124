"""Deprecated location of the crank-pickup decoding; use :mod:`vsensor.signals.pickup`.

Pickup decoding (edge detection, the wheel's gap, the firing revolution, TDC from a
motored peak, pegging and the crank grid) reads no file: it is signal processing and
lives in :mod:`vsensor.signals.pickup`. This module re-exports the same objects for one
release and warns :class:`DeprecationWarning` on import, naming the new path.
"""

from __future__ import annotations

import warnings

from vsensor.signals.pickup import (  # noqa: F401  (re-exported)
    DEFAULT_LOSS_ANGLE_DEG,
    CrankResampled,
    PulseEdges,
    WheelDecode,
    decode_wheel,
    detect_edges,
    peg_cycles,
    phase_from_cam,
    phase_from_pressure,
    phase_from_speed,
    resample_to_crank,
    scale_pressure,
    tdc_from_motored_peak,
)
from vsensor.signals.pickup import __all__  # noqa: F401

warnings.warn("vsensor.io.pickup is deprecated and will be removed in the next release: "
              "import from vsensor.signals.pickup instead",
              DeprecationWarning, stacklevel=2)
