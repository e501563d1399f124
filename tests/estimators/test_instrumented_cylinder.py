"""An instrumented cylinder's estimate is its recording, or says why not: with the
transducers used, the combustion method reports a cylinder that has a transducer from its
pegged, cycle-averaged recording (its 1-sigma the cycle spread / sqrt(cycles)), keeps the
fit's own values beside it, and falls back to the fit with a quality flag where the
recording cannot be used; the other cylinders and the crank-only path are the fit's, bit
for bit."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from vsensor.analysis import imep, peg
from vsensor.cli import main
from vsensor.conventions import cycle_average
from vsensor.estimators.builtin import MIN_RECORDING_CYCLES, RECORDING_GAIN_SIGMA, CombustionOptions, recorded_cylinder
from vsensor.evaluation.scoring import score_estimate, true_cycle_averages
from vsensor.io.bench import load_bench, load_truth, truth_path_for
from vsensor.io.estimate import load_estimate
from vsensor.pipeline.bench import estimate_bench
from vsensor.signals.channels import CycleChannels, bench_cycle_channels, complete_channels
from vsensor.testcell.grid import bench_path

from tests.builders import make_bench

FIT_ONLY = CombustionOptions(from_recording=False)


def _row(s):
    return json.dumps({k: v for k, v in s.items() if k != "source"}, sort_keys=True)


def _same_cylinder(a, b, c):
    assert json.dumps(a.summary[c], sort_keys=True) == json.dumps(b.summary[c], sort_keys=True), c
    assert np.array_equal(a.estimates[c].pressure, b.estimates[c].pressure), c
    assert np.array_equal(a.estimates[c].sigma, b.estimates[c].sigma), c


@pytest.fixture(scope="module")
def long_bench():
    return complete_channels(make_bench(rpm=1200.0, n_cycles=MIN_RECORDING_CYCLES + 4))


@pytest.fixture(scope="module")
def long_results(long_bench):
    return estimate_bench(long_bench, method="combustion"), estimate_bench(long_bench, options=FIT_ONLY)


# ----------------------------------------------------------------------------- fast: built benches
def test_instrumented_cylinders_are_their_recording_and_keep_the_fit(long_bench, long_results):
    res, fit_only = long_results
    grid = res.grid_deg
    ch = bench_cycle_channels(long_bench, grid)
    spec = long_bench.spec
    for c in (1, 6):
        s = res.summary[c]
        assert s["source"] == "recording" and s["n_cycles"] == MIN_RECORDING_CYCLES + 2
        assert np.array_equal(res.estimates[c].pressure, ch.pressure[c])
        assert res.estimates[c].method == "recording"
        assert s["imep_pa"] == pytest.approx(imep(ch.pressure[c], grid, spec, tdc_deg=spec.tdc_deg[c - 1]), rel=1e-12)
        # the fit's own row is kept beside it, as the fit-only path reports it
        assert _row(fit_only.summary[c]) == json.dumps(s["fit"], sort_keys=True)
        assert s["wiebe"] == s["fit"]["wiebe"] and s["wiebe_sigma"] == s["fit"]["wiebe_sigma"]  # a recording has none
        # 1-sigma: the spread of the cycles' IMEP (each pegged as the mean) / sqrt(cycles),
        # combined with the assumed gain uncertainty of the transducer chain
        a = np.asarray(long_bench.pressure_angle_deg, float)
        _, per = cycle_average(np.asarray(long_bench.pressure[c], float), a, grid)
        _, per_int = cycle_average(np.asarray(long_bench.intake_pressure, float), a, grid)
        tdc = spec.tdc_deg[c - 1]
        cyc = peg(per, grid, per_int, tdc_deg=tdc)
        np.testing.assert_allclose(cyc.mean(axis=0), ch.pressure[c], rtol=0, atol=1e-6)
        i_cyc = [imep(row, grid, spec, tdc_deg=tdc) for row in cyc]
        g = RECORDING_GAIN_SIGMA
        assert s["sigma"]["imep_pa"] == pytest.approx(
            math.hypot(np.std(i_cyc, ddof=1) / math.sqrt(len(i_cyc)), g * s["imep_pa"]), rel=1e-9)
        np.testing.assert_allclose(res.estimates[c].sigma,
                                   np.hypot(np.std(cyc, axis=0, ddof=1) / math.sqrt(len(cyc)), g * ch.pressure[c]))
        assert "recording" in s["sigma_from"] and "sqrt(cycles)" in s["sigma_from"] and "gain" in s["sigma_from"]
    # the fit itself is untouched, the other cylinders are the fit's bit for bit
    assert np.array_equal(res.combustion.x, fit_only.combustion.x)
    for c in (2, 3, 4, 5):
        assert res.summary[c]["source"] == "model fit" and "fit" not in res.summary[c]
        _same_cylinder(res, fit_only, c)
    assert {c for c, s in fit_only.summary.items() if s["source"] == "recording"} == set()
    # where it came from is said in the inputs and the assumptions
    tr = res.assumptions["inputs_used"]["transducers"]
    assert tr["reported_from_recording"] == [1, 6] and "pegged, cycle-averaged recording" in tr["detail"]
    whats = [a["what"] for a in res.assumptions["assumed"]]
    assert "cylinder 1's result" in whats and "cylinder 6's result" in whats
    assert fit_only.assumptions["inputs_used"]["transducers"]["reported_from_recording"] == []
    # the fit's residual (this bench is no engine: far above its floor) flags the fitted
    # cylinders; a recording is not judged by it (its IMEP of about 0 Pa, symmetric
    # bumps, is flagged by its own 1-sigma only)
    why = {q["cylinder"]: q["detail"] for q in res.quality if q["flag"] == "uncertain"}
    assert all("noise floor" in why[c] for c in (2, 3, 4, 5))
    assert all("noise floor" not in why.get(c, "") for c in (1, 6))
    assert all("noise floor" in q["detail"] for q in fit_only.quality if q["flag"] == "uncertain")


def test_crank_only_is_unchanged(long_bench):
    a = estimate_bench(long_bench, method="combustion", transducers=False)
    b = estimate_bench(long_bench, options=dataclasses.replace(FIT_ONLY, transducers=False))
    for c in range(1, 7):
        assert a.summary[c]["source"] == "model fit" and "recording_not_used" not in a.summary[c]
        _same_cylinder(a, b, c)
    assert not [q for q in a.quality if q["flag"] == "recording_not_used"]
    assert a.assumptions["inputs_used"]["transducers"]["reported_from_recording"] == []


def test_too_few_cycles_fall_back_to_the_fit_and_say_why():
    bench = complete_channels(make_bench(rpm=1200.0, n_cycles=5))  # 3 cycles averaged
    res = estimate_bench(bench, method="combustion")
    fit_only = estimate_bench(bench, options=FIT_ONLY)
    flags = {q["cylinder"]: q["detail"] for q in res.quality if q["flag"] == "recording_not_used"}
    assert sorted(flags) == [1, 6]
    for c in (1, 6):
        assert res.summary[c]["source"] == "model fit"
        assert f"3 cycle(s) averaged, fewer than the {MIN_RECORDING_CYCLES}" in res.summary[c]["recording_not_used"]
        assert "reported from the model fit" in flags[c] and "3 cycle(s)" in flags[c]
        assert _row(res.summary[c]).replace(', "recording_not_used": ' + json.dumps(res.summary[c]["recording_not_used"]), "") \
            == _row(fit_only.summary[c])
        assert np.array_equal(res.estimates[c].pressure, fit_only.estimates[c].pressure)
    assert res.assumptions["inputs_used"]["transducers"]["reported_from_recording"] == []


def test_a_channel_the_plausibility_check_warned_about_is_not_the_result(long_bench):
    warned = dataclasses.replace(long_bench, warnings=("pressure_cyl6: transducer offset drifts +0.50 bar over the "
                                                      "record (pegging per cycle needed)",))
    res = estimate_bench(warned, method="combustion")
    assert res.summary[1]["source"] == "recording"
    assert res.summary[6]["source"] == "model fit"
    assert "plausibility check warned" in res.summary[6]["recording_not_used"]
    (flag,) = [q for q in res.quality if q["flag"] == "recording_not_used"]
    assert flag["cylinder"] == 6 and "offset drifts" in flag["detail"]


def test_no_pressure_on_the_grid_is_refused(long_bench):
    grid = np.arange(0.0, 720.0, 0.5)
    ch = bench_cycle_channels(long_bench, grid)
    bare = CycleChannels(ch.grid_deg, ch.intake, ch.exhaust, {1: ch.pressure[1]})
    est, met, why = recorded_cylinder(long_bench, long_bench.spec, 6, grid, bare)
    assert est is None and met is None and "no finite pressure on the estimate grid" in why
    est, met, why = recorded_cylinder(long_bench, long_bench.spec, 1, grid, bare)
    assert why is None and est.pressure is not ch.pressure[1] and np.array_equal(est.pressure, ch.pressure[1])
    assert recorded_cylinder(long_bench, long_bench.spec, 3, grid, bare)[2] == "pressure_cyl3: not recorded"


# ----------------------------------------------------------------------------- slow: the test cell
@pytest.mark.slow
def test_test_cell_instrumented_cylinders_are_the_pegged_recording(tmp_path):
    path = bench_path(1200, 0.5)
    bench = load_bench(path)
    spec = bench.spec
    res = estimate_bench(bench)
    fit_only = estimate_bench(bench, options=FIT_ONLY)
    truth = load_truth(truth_path_for(path))
    grid = res.grid_deg
    p_true = true_cycle_averages(truth, grid)[0]
    ch = bench_cycle_channels(bench, grid)
    assert res.method == "combustion" and sorted(bench.pressure) == [1, 6]
    for c in (1, 6):
        tdc = spec.tdc_deg[c - 1]
        rec = imep(ch.pressure[c], grid, spec, tdc_deg=tdc)
        true = imep(p_true[c - 1], grid, spec, tdc_deg=tdc)
        s = res.summary[c]
        assert s["source"] == "recording"
        assert s["imep_pa"] == pytest.approx(rec, rel=1e-9)
        # off the truth by the transducer's calibration (gain) error the test cell gives it
        # (+0.8 % and -0.6 %), which the recording cannot know: within 1 %, and within 0.1
        # percentage points of that gain error
        err = (s["imep_pa"] - true) / true
        gain = truth.meta["transducers"][str(c)]["gain_error"]
        assert abs(err) < 0.01 and abs(err - gain) < 1e-3, (c, err, gain)
        assert json.dumps(s["fit"], sort_keys=True) == _row(fit_only.summary[c])
    for c in (2, 3, 4, 5):
        _same_cylinder(res, fit_only, c)
    assert not [q for q in res.quality if q["flag"] == "recording_not_used"]
    # crank only is the fit's, whatever from_recording says
    a = estimate_bench(bench, transducers=False)
    b = estimate_bench(bench, options=dataclasses.replace(FIT_ONLY, transducers=False))
    for c in range(1, 7):
        assert a.summary[c]["source"] == "model fit"
        _same_cylinder(a, b, c)
    # the estimate file round trip: vsensor estimate, then vsensor score
    out = tmp_path / "est.npz"
    assert main(["estimate", str(path), "-o", str(out)]) == 0
    est = load_estimate(out)
    assert est["meta"]["reported_from_recording"] == [1, 6] and est["meta"]["summary"]["1"]["source"] == "recording"
    np.testing.assert_array_equal(est["pressure_pa_cyl6"], ch.pressure[6])
    sc = score_estimate(path, out)
    for c in (1, 6):  # the estimate is the measured channel: no error against it
        assert sc["cylinders"][c]["measured"]["combustion"]["imep_error_pct"] == pytest.approx(0.0, abs=1e-9)
        assert abs(sc["cylinders"][c]["truth"]["combustion"]["imep_error_pct"]) < 1.0
