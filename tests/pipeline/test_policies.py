"""One home per policy: the ``others`` assumption (one default rule, one implementation of
every variant for the separation and the torque models) and the entry points that share it
(``vsensor estimate FILE`` and ``vsensor estimate DIR`` give the same numbers:
tests/cli/test_estimate_defaults.py)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1]))
from builders import make_bench  # noqa: E402

from vsensor.estimators.separation import default_others, other_pressures, other_pressures_at  # noqa: E402
from vsensor.pipeline.torque import cylinder_pressures  # noqa: E402
from vsensor.signals.channels import complete_channels  # noqa: E402


def test_default_others_is_measured_with_a_transducer_else_model():
    b = make_bench(n_cycles=4)
    assert default_others(b) == "measured"
    assert default_others(dataclasses.replace(b, pressure={})) == "model"


def test_torque_models_take_every_assumption_from_the_separation_module():
    b = complete_channels(make_bench(n_cycles=4))
    th = np.arange(720.0, 2160.0, 0.5)
    mot = cylinder_pressures(b, th, others="motored")  # new for the torque models
    mod = cylinder_pressures(b, th, others="model")
    assert mot.shape == mod.shape == (6, th.size)
    np.testing.assert_array_equal(mod, other_pressures_at(b, th, others="model"))
    # motored: the same compression, no combustion: below the model after TDC, never above
    assert np.all(mot <= mod + 1e-6) and np.max(mod - mot) > 10e5
    # the cycle-averaged variant on the same grid at the same speed gives the same model pressures
    grid = np.arange(0.0, 720.0, 0.5)
    p_cyc, kind, _ = other_pressures(b, b.spec, grid, "motored", rpm=float(b.rpm))
    assert kind == "motored"
    np.testing.assert_allclose(cylinder_pressures(b, grid + 720.0, others="motored"), p_cyc, rtol=1e-12)
    with pytest.raises(ValueError, match="oracle"):
        other_pressures(b, b.spec, grid, "own", rpm=float(b.rpm))
