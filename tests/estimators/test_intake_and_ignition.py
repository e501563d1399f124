"""A recording without an intake channel: the intake pressure identified from the compression
(crank speed only, or the pegged transducers), and the spark-ignition engine's Wiebe priors."""

import dataclasses

import numpy as np
import pytest

from vsensor.analysis import combustion_metrics
from vsensor.estimators.combustion import (
    SPARK_PRIORS,
    FitOptions,
    ignition_priors,
    intake_from_compression,
    intake_inputs,
)
from vsensor.models.kinematics import cylinder_volume
from vsensor.spec import EngineSpec, SpecError, dc13


def test_ignition_is_validated_and_an_engine_file_without_it_reads_as_a_diesel():
    with pytest.raises(SpecError, match="ignition"):
        EngineSpec(ignition="hcci")
    assert "ignition" not in dc13().to_dict()  # the default is left out: older files read the same
    si = dc13().replace(ignition="spark")
    assert si.to_dict()["ignition"] == "spark"
    assert EngineSpec.from_dict(si.to_dict()) == si


def test_spark_ignition_widens_only_the_priors_left_at_their_diesel_defaults():
    opt = FitOptions()
    assert ignition_priors(dc13(), opt) is opt  # a diesel: unchanged
    si = ignition_priors(dc13().replace(ignition="spark"), opt)
    for k, v in SPARK_PRIORS.items():
        assert getattr(si, k) == v != getattr(opt, k)
    mine = FitOptions(prior_m=(1.5, 0.2))
    assert ignition_priors(dc13().replace(ignition="spark"), mine).prior_m == (1.5, 0.2)


def test_intake_inputs_scale_the_intake_side_only_where_identified():
    g = np.array([[0.4, 1.37, 1.31, 0.05], [1.2, 1.36, 1.30, 0.02]])
    same, p = intake_inputs(g, 1.0e5, False)
    assert same is g and p == 1.0e5
    g2, p2 = intake_inputs(g, 1.0e5, True)
    np.testing.assert_allclose(p2, [0.4e5, 1.2e5])
    np.testing.assert_allclose(g2[:, 0], 1.0)
    np.testing.assert_array_equal(g2[:, 1:], g[:, 1:])
    assert g[0, 0] == 0.4  # the caller's array is not changed


def test_pegged_compression_recovers_a_known_pegging_offset():
    spec = dc13()
    grid = np.arange(0.0, 720.0, 0.5)
    p_true, p_pegged = {}, {}
    for c, offset in ((1, -0.62e5), (6, -0.58e5)):  # pegged to 1 bar, truly 0.38-0.42 bar
        own = np.mod(grid - spec.tdc_deg[c - 1] + 360.0, 720.0) - 360.0
        V = cylinder_volume(np.deg2rad(own), spec)
        p_int = 1.0e5 + offset
        p_true[c] = p_int * (cylinder_volume(np.deg2rad(-180.0), spec) / V) ** 1.37
        p_pegged[c] = p_true[c] - offset
    res = intake_from_compression(p_pegged, grid, spec)
    assert res["per_cylinder"][1] == pytest.approx(-0.62e5, abs=50.0)
    assert res["per_cylinder"][6] == pytest.approx(-0.58e5, abs=50.0)
    assert res["offset_pa"] == pytest.approx(-0.60e5, abs=50.0)
    assert 0.0 < res["sigma_pa"] < 0.05e5  # the exponent's spread and the cylinders' scatter


# ------------------------------------------------------------------ the spark-ignition test cell
@pytest.mark.slow  # two 12-cycle points of the throttled gasoline four and three fits each (~15 s)
@pytest.mark.parametrize("rpm, load", [(2500.0, 0.25), (3500.0, 0.75)])
def test_throttled_spark_ignition_engine_crank_only_identifies_its_intake_pressure(rpm, load):
    from vsensor.evaluation.scoring import true_cycle_averages
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.testcell import simulate_working_point
    from vsensor.testcell.engines import spark_four
    from vsensor.testcell.simulate import without_channels

    eng = spark_four()
    bench, truth = simulate_working_point(rpm, load, n_cycles=12, engine=eng)
    cond = truth.meta["conditions"]
    assert 0.3e5 <= cond["p_intake"] <= 1.0e5 and cond["pilot_fraction"] == 0.0
    grid = np.arange(0.0, 720.0, 0.5)
    avg = true_cycle_averages(truth, grid)[0]
    refs = [combustion_metrics(avg[c], grid, eng.spec, tdc_deg=eng.spec.tdc_deg[c]) for c in range(4)]
    assert all(5.0 <= r["ca50_deg"] <= 15.0 for r in refs)
    bare = without_channels(bench, ["manifold"])  # no intake (nor exhaust) channel
    res = estimate_bench(bare, engine=eng.spec, transducers=False)
    row = res.summary[1]
    p, s = row["intake_pressure_pa"], row["sigma"]["intake_pressure_pa"]
    # measured: 0.387 +- 0.057 bar (true 0.4075) at 25 % load, 0.785 +- 0.091 (true 0.7825) at 75 %
    assert row["intake_pressure_from"].startswith("identified") and s < 0.5 * FitOptions().prior_intake_pa[1]
    assert abs(p - cond["p_intake"]) < max(2.5 * s, 5e3)
    assert abs(p - 1.0e5) > 3 * s or load > 0.7  # not the assumed 1 bar at part load
    assert [q["flag"] for q in res.quality].count("intake_pressure_identified") == 1
    assert "intake_pressure_assumed" not in [q["flag"] for q in res.quality]
    for c in range(4):
        m = res.combustion.metrics[c]
        # measured: IMEP -2.2..+2.2 %, CA50 -2.9..+0.2 deg, Pmax -8.5..+3.3 %
        assert abs(m["imep_net_pa"] / refs[c]["imep_net_pa"] - 1) < 0.04, c + 1
        assert abs(m["ca50_deg"] - refs[c]["ca50_deg"]) < 3.5, c + 1
        assert abs(m["p_max_pa"] / refs[c]["p_max_pa"] - 1) < 0.12, c + 1
    # with the transducers: their pegged compression gives the intake pressure, tighter
    res_t = estimate_bench(bare, engine=eng.spec, transducers=True)
    row_t = res_t.summary[2]
    assert row_t["intake_pressure_from"] == "identified from the pegged compression of the recorded cylinders"
    assert abs(row_t["intake_pressure_pa"] - cond["p_intake"]) < max(3 * row_t["sigma"]["intake_pressure_pa"], 2e3)
    # the diesel priors on the same engine: CA50 further off (measured 1.2 deg more at both points)
    diesel = estimate_bench(bare, engine=dataclasses.replace(eng.spec, ignition="compression"), transducers=False)
    err = lambda r: max(abs(r.combustion.metrics[c]["ca50_deg"] - refs[c]["ca50_deg"]) for c in range(4))  # noqa: E731
    assert err(res) < err(diesel)
