"""The test cell's V engines run through the combustion estimator (crank speed only)."""

import numpy as np
import pytest

from vsensor.analysis import combustion_metrics
from vsensor.estimators.combustion import FitOptions, fit_working_point, measure
from vsensor.evaluation.scoring import true_cycle_averages
from vsensor.testcell import simulate_working_point
from vsensor.testcell import engines as tc_engines
from vsensor.testcell.engines import PRESETS, v6, v8


@pytest.mark.parametrize("make, n_true", [(v8, 17), (v6, 15)])
def test_v_engine_true_shaft_has_more_nodes_than_its_data_sheet(make, n_true):
    e = make()
    assert len(e.true_shaft().pins) == e.spec.n_throws
    assert len(e.true_shaft().names) == n_true > len(e.spec.node_names)
    assert tc_engines.testcell_engine(e.name).spec == e.spec and e.name in PRESETS


@pytest.mark.slow  # a 12-cycle test-cell point of each V engine and its fit (~10 s each)
@pytest.mark.parametrize("make, rpm, load", [(v8, 1200.0, 0.75), (v6, 1400.0, 0.75)])
def test_v_engine_crank_only_estimate_is_sane(make, rpm, load):
    e = make()
    bench, truth = simulate_working_point(rpm, load, n_cycles=12, engine=e)
    meas = measure(bench)
    fit = fit_working_point(meas, e.spec, FitOptions(use_transducers=False, uncertainty=False))
    grid = np.arange(0.0, 720.0, 0.5)
    p_true = true_cycle_averages(truth, grid)[0]
    for c in range(e.spec.n_cyl):
        ref = combustion_metrics(p_true[c], grid, e.spec, tdc_deg=e.spec.tdc_deg[c])
        m = fit.metrics[c]
        # measured on 30-cycle points: IMEP within 5.1 %, CA50 within 1.4 deg, Pmax within 6.1 %
        assert abs(m["imep_net_pa"] / ref["imep_net_pa"] - 1) < 0.08, c + 1
        assert abs(m["ca50_deg"] - ref["ca50_deg"]) < 2.5, c + 1
        assert abs(m["p_max_pa"] / ref["p_max_pa"] - 1) < 0.10, c + 1
