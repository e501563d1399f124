"""What the calibration's own transducers say of the model's error: the harmonic limit up to
which the calibrated shaft is trusted (:func:`vsensor.pipeline.calibrate.select_harmonic_limit`,
``identified.harmonics``) and the crank-only 1-σ widened by the error that is left
(:func:`vsensor.pipeline.calibrate.sigma_scales`, ``identified.sigma_scale``)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from vsensor.errors import VsensorError
from vsensor.io.bench import load_bench, load_truth, truth_path_for
from vsensor.estimators.combustion import FitOptions
from vsensor.io.engine import harmonic_limit, load_engine, sigma_scale
from vsensor.pipeline.bench import estimate_bench
from vsensor.pipeline.calibrate import HALF_NORMAL_MEDIAN, calibrate_engine, select_harmonic_limit
from vsensor.testcell.grid import bench_path

CAL_POINTS = [(800, 1.0), (1200, 0.1), (1400, 1.0), (1900, 0.1)]
HELD_OUT = [(800, 0.9), (1200, 0.5), (1600, 0.75), (1900, 0.5)]


@pytest.fixture(scope="module")
def calibration():
    benches = [load_bench(bench_path(r, l)) for r, l in CAL_POINTS]
    return calibrate_engine(benches), benches


def _without_scale(doc):
    doc = copy.deepcopy(doc)
    doc["identified"].pop("sigma_scale")
    return load_engine(doc)


def test_factors_follow_their_rule_and_are_written(calibration):
    cal, benches = calibration
    doc = cal.document(benches)
    tab = doc["identified"]["sigma_scale"]
    assert set(tab) == {"inductive", "optical"}
    for wheel, entry in tab.items():
        assert entry["n"] == 2 * len(CAL_POINTS)  # two instrumented cylinders a point
        for k, f in entry["scale"].items():
            r = entry["ratios"][k]
            assert f == pytest.approx(max(1.0, float(np.median(r)) / HALF_NORMAL_MEDIAN), abs=1e-4)
            assert f >= 1.0
    ef = load_engine(doc)
    assert sigma_scale(ef, "inductive") == tab["inductive"]
    assert sigma_scale(_without_scale(doc), "inductive") is None


def test_crank_only_sigma_is_widened_and_stated_with_transducers_not(calibration):
    cal, benches = calibration
    doc = cal.document(benches)
    ef, plain = load_engine(doc), _without_scale(doc)
    scale = doc["identified"]["sigma_scale"]["inductive"]["scale"]
    field = load_bench(bench_path(1200, 0.5))
    wide = estimate_bench(field, engine=ef, wheel="inductive", transducers=False)
    narrow = estimate_bench(field, engine=plain, wheel="inductive", transducers=False)
    for c in wide.summary:
        assert wide.summary[c]["imep_pa"] == narrow.summary[c]["imep_pa"]  # the estimate itself unchanged
        for k, f in scale.items():
            assert wide.summary[c]["sigma"][k] == pytest.approx(f * narrow.summary[c]["sigma"][k], rel=1e-12)
        np.testing.assert_allclose(wide.estimates[c].sigma, scale["p_max_pa"] * narrow.estimates[c].sigma)
    said = [a for a in wide.assumptions["assumed"] if a["what"] == "model-error scale of the 1-sigma"]
    assert len(said) == 1 and json.loads(said[0]["value"]) == pytest.approx(scale)
    with_tr = estimate_bench(field, engine=ef, wheel="inductive")
    said = [a for a in with_tr.assumptions["assumed"] if a["what"] == "model-error scale of the 1-sigma"]
    assert said and said[0]["value"] == "not applied"


def test_widened_sigma_covers_the_peak_pressure_error_on_held_out_points(calibration):
    """On held-out points the combustion fit's own 1-σ of the peak pressure covers its error
    less than half the time on the production wheel (the model's error is invisible in the
    speed); widened by the factor the calibration points measured, it covers it at least
    about as often as a normal 1-σ should (≈ 68 %)."""
    from vsensor.evaluation.metrics import combustion_errors
    from vsensor.evaluation.scoring import true_cycle_averages

    cal, benches = calibration
    doc = cal.document(benches)
    covered = {"wide": [], "narrow": []}
    for name, ef in (("wide", load_engine(doc)), ("narrow", _without_scale(doc))):
        for rpm, load in HELD_OUT:
            path = bench_path(rpm, load)
            bench = load_bench(path)
            res = estimate_bench(bench, engine=ef, wheel="inductive", transducers=False)
            p_true = true_cycle_averages(load_truth(truth_path_for(path)), res.grid_deg)[0]
            for c, est in res.estimates.items():
                e = combustion_errors(res.grid_deg, est.pressure, p_true[c - 1], bench.spec, bench.spec.tdc_deg[c - 1])
                s = 100 * res.summary[c]["sigma"]["p_max_pa"] / res.summary[c]["p_max_pa"]
                covered[name].append(abs(e["p_max_error_pct"]) <= s)
    assert np.mean(covered["narrow"]) < 0.5
    assert np.mean(covered["wide"]) >= 0.6


@pytest.mark.parametrize("bad, what", [({"inductive": {"scale": {"p_max_pa": 0.5}}}, ">= 1"),
                                       ({"inductive": {"scale": {"rpm": 2.0}}}, "names 'rpm'"),
                                       ({"inductive": {"scale": [2.0]}}, "table of factors"),
                                       ([1, 2], "table of wheels")])
def test_a_bad_sigma_scale_is_refused_with_its_place(calibration, bad, what):
    cal, benches = calibration
    doc = copy.deepcopy(cal.document(benches))
    doc["identified"]["sigma_scale"] = bad
    ef = load_engine(doc)
    with pytest.raises(VsensorError, match="identified.sigma_scale") as err:
        sigma_scale(ef, "inductive")
    assert what in str(err.value)


def _worst_errors(res, bench, path):
    from vsensor.evaluation.metrics import combustion_errors
    from vsensor.evaluation.scoring import true_cycle_averages

    p_true = true_cycle_averages(load_truth(truth_path_for(path)), res.grid_deg)[0]
    errs = [combustion_errors(res.grid_deg, est.pressure, p_true[c - 1], bench.spec, bench.spec.tdc_deg[c - 1])
            for c, est in res.estimates.items()]
    return {k: max(abs(e[k]) for e in errs) for k in ("p_max_error_pct", "theta_max_error_deg")}


def test_the_harmonic_limit_is_the_best_scored_and_applied(calibration):
    cal, benches = calibration
    h = cal.harmonics
    assert h is not None and h["wheel"] == "inductive"
    scores = [r["score"] for r in h["scores"]]
    assert min(scores) == pytest.approx(next(r["score"] for r in h["scores"] if r["ratio"] == h["ratio"]))
    assert len({r["f_max_hz"] for r in h["scores"]}) == len(h["scores"])  # each candidate tried once
    assert h["f_max_hz"] == pytest.approx(h["ratio"] * h["first_mode_hz"], rel=1e-4)
    ef = load_engine(cal.document(benches))
    assert harmonic_limit(ef)["f_max_hz"] == h["f_max_hz"]
    field = load_bench(bench_path(1900, 0.75))
    res = estimate_bench(field, engine=ef, wheel="inductive", transducers=False)
    said = [a for a in res.assumptions["assumed"] if a["what"] == "harmonic limit of the fit"]
    assert len(said) == 1 and said[0]["value"] == f"{h['f_max_hz']:.6g} Hz"
    # a limit the caller sets wins over the engine file's
    own = estimate_bench(field, engine=ef, wheel="inductive", transducers=False,
                         fit_options=FitOptions(f_max_hz=150.0))
    assert not [a for a in own.assumptions["assumed"] if a["what"] == "harmonic limit of the fit"]
    assert own.summary[1]["imep_pa"] != res.summary[1]["imep_pa"]


def test_the_chosen_limit_improves_the_peak_on_held_out_high_speed_points(calibration):
    """Near and above the first mode the test cell's shaft (a 21-node network, a fluid damper
    whose stiffness grows with frequency, gears) differs from the estimator's nine-node chain;
    the limit the calibration points chose — without any truth of the held-out points —
    brings the worst cylinder's peak pressure and its location closer at 1600–1900 RPM than
    fitting every harmonic."""
    cal, benches = calibration
    doc = cal.document(benches)
    limited = load_engine(doc)
    doc = copy.deepcopy(doc)
    doc["identified"].pop("harmonics")
    every = load_engine(doc)
    for rpm, load in ((1600, 0.5), (1900, 0.5)):
        path = bench_path(rpm, load)
        bench = load_bench(path)
        a = _worst_errors(estimate_bench(bench, engine=limited, wheel="inductive", transducers=False), bench, path)
        b = _worst_errors(estimate_bench(bench, engine=every, wheel="inductive", transducers=False), bench, path)
        assert a["p_max_error_pct"] < b["p_max_error_pct"] and a["theta_max_error_deg"] < b["theta_max_error_deg"]


def test_no_transducers_no_harmonic_limit_and_a_bad_one_is_refused(calibration):
    cal, benches = calibration
    assert select_harmonic_limit([], load_engine(cal.document(benches)), "inductive") is None
    doc = copy.deepcopy(cal.document(benches))
    doc["identified"]["harmonics"]["f_max_hz"] = -5.0
    with pytest.raises(VsensorError, match=r"identified.harmonics.f_max_hz must be a positive number"):
        harmonic_limit(load_engine(doc))
    doc["identified"]["harmonics"] = "all"
    with pytest.raises(VsensorError, match="identified.harmonics must be a table"):
        harmonic_limit(load_engine(doc))


def test_a_described_load_side_is_kept_where_it_scores_best_and_a_bad_load_side_entry_is_refused(calibration):
    """The DC13-class six's data sheet describes its load side; the minimal load sides are
    tried against it and lose on the calibration points' transducers, so the described one
    (with its speed controller) stays, and the engine file says so."""
    from vsensor.io.engine import identified_load_side
    from vsensor.pipeline.calibrate import LOAD_SIDE_MODES_HZ

    cal, benches = calibration
    tab = cal.load_side
    assert tab["described"] and [r["start_hz"] for r in tab["candidates"]] == [None, *LOAD_SIDE_MODES_HZ]
    scores = [r["score"] for r in tab["candidates"] if r["score"] is not None]
    assert tab["identified"] == (min(scores) < tab["candidates"][0]["score"])
    assert not tab["identified"] and tab["start_hz"] is None and cal.mechanics.engine.load.kp > 0
    # the described coupling's mode, the controller left out (a rubber coupling: 5-30 Hz)
    assert 5.0 < tab["coupling_mode_hz"] < 30.0
    doc = copy.deepcopy(cal.document(benches))
    assert identified_load_side(load_engine(doc))["described"] is True
    doc["identified"].pop("load_side")
    assert identified_load_side(load_engine(doc)) is None
    doc["identified"]["load_side"] = {"identified": "yes"}
    with pytest.raises(VsensorError, match=r"identified.load_side.identified must be true or false"):
        identified_load_side(load_engine(doc))
    doc["identified"]["load_side"] = {"identified": True}
    doc["engine"].pop("load")
    with pytest.raises(VsensorError, match=r"identified.load_side says a load side was identified, but the file's "
                                           r"engine has none"):
        identified_load_side(load_engine(doc))
    doc["identified"]["load_side"] = {"identified": False}
    assert identified_load_side(load_engine(doc)) == {"identified": False}


def test_an_unknown_load_side_choice_is_refused_before_any_work():
    benches = [load_bench(bench_path(r, l)) for r, l in CAL_POINTS[:2]]
    with pytest.raises(VsensorError, match=r"identify_load must be one of 'always', 'missing', 'never', got 'sometimes'"):
        calibrate_engine(benches, identify_load="sometimes")
