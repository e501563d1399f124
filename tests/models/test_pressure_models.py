"""The parametric pressure models' own IMEP (:func:`vsensor.models.pressure.cycle_imep`):
the same closed-cycle work as the analysis layer's :func:`vsensor.analysis.imep`, without
the models importing the analysis layer."""

import numpy as np
import pytest

from vsensor.analysis import imep
from vsensor.errors import VsensorError
from vsensor.models.pressure import PressureModel, cycle_imep, model_pressures
from vsensor.spec import dc13


@pytest.fixture(scope="module")
def spec():
    return dc13()


def test_cycle_imep_is_the_analysis_imep_bit_for_bit(spec):
    phi = np.linspace(-360.0, 360.0, 1440, endpoint=False)
    base, shape = PressureModel().parts(np.deg2rad(phi), spec, 2.0e5, 2.2e5)
    for p in (base, shape, base + 3.0e6 * shape):
        assert cycle_imep(p, phi, spec) == imep(p, phi, spec, tdc_deg=0.0)


def test_cycle_imep_sorts_the_angle_axis(spec):
    phi = np.linspace(-360.0, 360.0, 720, endpoint=False)
    rng = np.random.default_rng(1)
    p = 1e5 + 1e6 * rng.random(phi.size)
    perm = rng.permutation(phi.size)
    assert cycle_imep(p[perm], phi[perm], spec) == imep(p, phi, spec)


def test_cycle_imep_refuses_a_part_cycle(spec):
    phi = np.linspace(-180.0, 180.0, 361)
    with pytest.raises(VsensorError, match="full 720 deg cycle"):
        cycle_imep(np.ones_like(phi), phi, spec)


def test_model_pressures_reach_the_target_imep(spec):
    theta = np.arange(0.0, 720.0, 0.5)
    p, amp = model_pressures(theta, spec, 2.0e5, 2.2e5, imep_target=15e5)
    assert amp > 0
    for c in range(spec.n_cyl):
        assert imep(p[c], theta, spec, tdc_deg=spec.tdc_deg[c]) == pytest.approx(15e5, rel=2e-3)
