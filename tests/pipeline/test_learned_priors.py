"""The combustion fit's engine priors learned on the calibration points' transducers
(:func:`vsensor.pipeline.calibrate.learn_combustion_priors`) and carried by the engine file
to every later estimate (:func:`vsensor.estimators.combustion.with_learned_priors`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vsensor.errors import VsensorError
from vsensor.estimators.combustion import LEARNABLE_PRIORS, FitOptions, with_learned_priors
from vsensor.io.bench import load_bench
from vsensor.io.engine import load_engine
from vsensor.pipeline.bench import estimate_bench
from vsensor.pipeline.calibrate import calibrate_engine, learn_combustion_priors
from vsensor.testcell.grid import bench_path


def test_learned_priors_replace_only_the_defaults():
    learned = {"prior_m": (1.4, 0.2), "prior_c_ivc": (1.06, 0.01)}
    opt = with_learned_priors(FitOptions(), learned)
    assert opt.prior_m == (1.4, 0.2) and opt.prior_c_ivc == (1.06, 0.01)
    assert opt.prior_gamma_c == FitOptions().prior_gamma_c  # not in the table: the default stays
    # a prior the caller set is the caller's
    own = with_learned_priors(FitOptions(prior_m=(2.0, 0.1)), learned)
    assert own.prior_m == (2.0, 0.1) and own.prior_c_ivc == (1.06, 0.01)
    assert with_learned_priors(FitOptions(), None) == FitOptions()


@pytest.mark.parametrize("bad", [{"prior_dur": (50.0, 10.0)}, {"prior_m": (1.0, 0.0)}, {"prior_m": (float("nan"), 1.0)},
                                 {"prior_m": "wide"}])
def test_a_bad_learned_prior_is_refused_naming_the_file(bad):
    with pytest.raises(VsensorError, match="engine.json"):
        with_learned_priors(FitOptions(), bad, "engine.json")


def test_calibration_learns_the_priors_the_transducers_tell_and_the_engine_file_applies_them(tmp_path):
    benches = [load_bench(bench_path(r, l)) for r, l in ((1200, 0.5), (1600, 0.25))]
    cal = calibrate_engine(benches, names=("stiffness_scale",), select_harmonics=False, measure_sigma_scale=False)
    tab = cal.priors
    assert tab is not None and set(tab["priors"]) == set(LEARNABLE_PRIORS)
    defaults = FitOptions()
    for k, (mean, sigma) in tab["priors"].items():
        vals = tab["values"][k]
        assert len(vals) == 2 and mean == pytest.approx(np.mean(vals), abs=1e-4)  # the points' mean
        assert np.std(vals, ddof=1) <= sigma + 1e-5 <= getattr(defaults, k)[1] + 1e-5  # spread in, never wider
    # the transducers say the charge is trapped above the manifold pressure: the default (1.0) is 1σ off
    assert tab["priors"]["prior_c_ivc"][0] > 1.02
    # without the learned priors, a transducer fit on the calibrated engine gives the same values
    ef_none = load_engine({k: v for k, v in cal.document(benches).items()} | {"identified": {
        k: v for k, v in cal.document(benches)["identified"].items() if k != "combustion_priors"}})
    fit = estimate_bench(benches[0], engine=ef_none, wheel="inductive", transducers=True).combustion
    assert fit.glob[0] == pytest.approx(tab["values"]["prior_c_ivc"][0], abs=1e-4)
    # written and read back, a crank-only estimate fits with them and says so
    path = tmp_path / "engine.json"
    path.write_text(json.dumps(cal.document(benches)))
    ef = load_engine(path)
    field = load_bench(bench_path(1400, 0.75))
    res = estimate_bench(field, engine=ef, wheel="inductive", transducers=False)
    assert tuple(res.options.fit_options.prior_c_ivc) == tuple(tab["priors"]["prior_c_ivc"])
    stated = [a for a in res.assumptions["assumed"] if a.get("what") == "combustion priors"]
    assert stated and str(path) in stated[0]["source"]
    # the fitted trapping factor follows the learned prior, not the default
    base = estimate_bench(field, engine=ef_none, wheel="inductive", transducers=False).combustion.glob[0]
    assert abs(res.combustion.glob[0] - tab["priors"]["prior_c_ivc"][0]) < abs(base - tab["priors"]["prior_c_ivc"][0])
    # a caller's own prior (one other than the default) wins
    own = estimate_bench(field, engine=ef, wheel="inductive", transducers=False,
                         fit_options=FitOptions(prior_c_ivc=(1.0, 0.04)))
    assert tuple(own.options.fit_options.prior_c_ivc) == (1.0, 0.04)


def test_one_instrumented_point_learns_no_priors():
    b = load_bench(bench_path(1200, 0.5))
    cal = calibrate_engine([b], names=("stiffness_scale",), select_harmonics=False, measure_sigma_scale=False)
    assert cal.priors is None and learn_combustion_priors([b], cal.engine_file([b]), "inductive") is None
    assert "combustion_priors" not in (cal.document([b]).get("identified") or {})
