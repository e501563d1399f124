"""Calibrate once on the bench, then run crank only (:mod:`vsensor.pipeline.calibrate`): the
engine file carries the learned production wheel to every later estimate."""

from __future__ import annotations

import json

import numpy as np

from vsensor.io.bench import load_bench
from vsensor.estimators.combustion import FitOptions
from vsensor.io.engine import apply_learned_wheel, learned_wheel, load_engine, loss_map
from vsensor.pipeline.bench import estimate_bench
from vsensor.pipeline.calibrate import calibrate_engine
from vsensor.testcell.grid import bench_path


def test_calibration_learns_the_wheel_and_estimates_apply_it(tmp_path):
    benches = [load_bench(bench_path(r, l)) for r, l in ((1200, 0.5), (1600, 0.25))]
    cal = calibrate_engine(benches, names=("stiffness_scale",))
    doc = cal.document(benches)
    assert cal.wheel == "optical" and doc["calibration"]["wheel"] == "optical"
    wheel = doc["identified"]["wheel"]
    assert wheel["teeth"] == 60 and len(wheel["tooth_offsets_deg"]) == 60
    assert 0 in wheel["unidentified_orders"]
    # written and read back as vsensor calibrate writes it, the learned wheel survives
    path = tmp_path / "engine.json"
    path.write_text(json.dumps(doc))
    ef = load_engine(path)
    assert learned_wheel(ef)["tooth_offsets_deg"] == wheel["tooth_offsets_deg"]
    # crank only on another point, the production wheel: the engine file's wheel is applied
    field = load_bench(bench_path(1400, 0.75))
    via_engine = estimate_bench(field, engine=ef, wheel="inductive", transducers=False)
    # (the engine file's loss map, the fit's loss-torque prior, given by hand too)
    by_hand = estimate_bench(apply_learned_wheel(field, wheel), engine=ef.spec, wheel="inductive",
                             transducers=False, fit_options=FitOptions(loss_map=loss_map(ef)))
    nominal = estimate_bench(field, engine=ef.spec, wheel="inductive", transducers=False)
    imep = lambda r: np.array([r.summary[c]["imep_pa"] for c in sorted(r.summary)])  # noqa: E731
    np.testing.assert_array_equal(imep(via_engine), imep(by_hand))
    assert not np.array_equal(imep(via_engine), imep(nominal))
    # a bench that brings its own learned offsets keeps them
    own = apply_learned_wheel(field, {**wheel, "tooth_offsets_deg": [0.0] * 60})
    assert apply_learned_wheel(own, wheel) is own
