"""Calibrate once on the bench, then run crank only (:mod:`vsensor.pipeline.calibrate`): the
engine file carries the learned production wheel to every later estimate."""

from __future__ import annotations

import json

import numpy as np

from vsensor.io.bench import load_bench
from vsensor.estimators.combustion import FitOptions, with_learned_priors
from vsensor.io.engine import apply_learned_wheel, harmonic_limit, learned_wheel, load_engine, loss_map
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
    # (the engine file's loss map, the fit's loss-torque prior, its harmonic limit and its learned
    # combustion priors, given by hand too)
    f_max = (harmonic_limit(ef) or {}).get("f_max_hz")
    priors = doc["identified"]["combustion_priors"]["priors"]
    by_hand = estimate_bench(apply_learned_wheel(field, wheel), engine=ef.spec, wheel="inductive", transducers=False,
                             fit_options=with_learned_priors(FitOptions(loss_map=loss_map(ef), f_max_hz=f_max), priors))
    nominal = estimate_bench(field, engine=ef.spec, wheel="inductive", transducers=False)
    imep = lambda r: np.array([r.summary[c]["imep_pa"] for c in sorted(r.summary)])  # noqa: E731
    np.testing.assert_array_equal(imep(via_engine), imep(by_hand))
    assert not np.array_equal(imep(via_engine), imep(nominal))
    # a bench that brings its own learned offsets keeps them
    own = apply_learned_wheel(field, {**wheel, "tooth_offsets_deg": [0.0] * 60})
    assert apply_learned_wheel(own, wheel) is own


def test_production_configuration_meets_its_targets_on_held_out_points():
    """The production configuration — the 60−2 wheel, crank only, after a calibration on four
    instrumented points spread over the map — meets the book's production targets at every
    one of four held-out points from 800 to 1900 RPM (worst cylinder): the taught wheel is as
    good as the optical disk it was taught against (the disk's own mark errors not copied
    onto it), the learned edges beside the gap are kept at low speed and full load, and at
    high speed the learned priors and the harmonic limit keep the peak from coming out low
    and late."""
    from vsensor.evaluation.metrics import combustion_errors
    from vsensor.evaluation.scoring import PRODUCTION_TARGETS, true_cycle_averages
    from vsensor.io.bench import load_truth, truth_path_for

    cal_points = [(800, 1.0), (1200, 0.1), (1400, 1.0), (1900, 0.1)]
    cal = calibrate_engine([load_bench(bench_path(r, l)) for r, l in cal_points])
    ef = cal.engine_file()
    keys = ("imep_error_pct", "ca50_error_deg", "p_max_error_pct", "theta_max_error_deg")
    worst = []
    for rpm, load in ((800, 0.9), (1200, 0.5), (1600, 0.75), (1900, 0.5)):
        path = bench_path(rpm, load)
        bench = load_bench(path)
        res = estimate_bench(bench, engine=ef, wheel="inductive", transducers=False)
        assert res.assumptions.get("wheel") == "inductive"
        assert not any(q["flag"] == "displaced_teeth" for q in res.assumptions.get("quality") or [])
        p_true = true_cycle_averages(load_truth(truth_path_for(path)), res.grid_deg)[0]
        errs = [combustion_errors(res.grid_deg, est.pressure, p_true[c - 1], bench.spec, bench.spec.tdc_deg[c - 1])
                for c, est in res.estimates.items()]
        worst.append([max(abs(e[k]) for e in errs) for k in keys])
    for k, col in zip(keys, np.array(worst).T):
        assert np.all(col <= PRODUCTION_TARGETS[k][2]), (k, col)


def test_an_engine_without_a_load_side_is_calibrated_and_its_wheel_applied(tmp_path):
    """The four-cylinder test-cell engine is described without a load side: `calibrate`
    identifies the engine's own mechanics and a load side only where one was identified (the
    shaft else ends at the flywheel), and the engine file it writes carries the taught wheel to
    the crank-only estimate — which then follows the engine far better than the nominal wheel
    does."""
    from vsensor.calibration.mechanics import LOAD_PARAMS
    from vsensor.evaluation.metrics import combustion_errors
    from vsensor.evaluation.scoring import true_cycle_averages
    from vsensor.testcell import simulate_working_point

    benches = [simulate_working_point(r, l, n_cycles=16, seed=s, engine="four-cylinder")
               for r, l, s in ((1200, 0.5, 1), (1800, 1.0, 2), (1500, 0.75, 3))]
    (b1, _), (b2, _), (field, truth) = benches
    assert b1.spec.load is None
    cal = calibrate_engine([b1, b2])
    assert cal.mechanics.names and cal.load_side is not None
    found = cal.load_side["identified"]
    assert bool(set(cal.mechanics.names) & set(LOAD_PARAMS)) == found == (cal.mechanics.engine.load is not None)
    path = tmp_path / "engine.json"
    path.write_text(json.dumps(cal.document([b1, b2])))
    ef = load_engine(path)
    assert learned_wheel(ef) is not None and loss_map(ef) is not None

    def worst_ca50(engine):
        res = estimate_bench(field, engine=engine, wheel="inductive", transducers=False)
        p_true = true_cycle_averages(truth, res.grid_deg)[0]
        return max(abs(combustion_errors(res.grid_deg, est.pressure, p_true[c - 1], field.spec,
                                         field.spec.tdc_deg[c - 1])["ca50_error_deg"])
                   for c, est in res.estimates.items())

    assert worst_ca50(ef) < 0.6 * worst_ca50(ef.spec)


def test_a_bench_without_an_optical_disk_learns_the_balanced_orders_through_the_model():
    """Without an optical disk the wheel's own edges cannot tell its tooth errors at a six's
    balanced orders (3, 6, 9, 12) from the firing. The recordings' transducers pin the
    combustion, so what the combustion fit leaves at those orders is the wheel's: learned so,
    the pattern agrees with the optical teach-in (which the calibration is not given) at every
    balanced order within 0.01°, where it was off by 0.05-0.12°, and each order's 1-σ is kept."""
    from vsensor.calibration.teeth import _order_basis
    from vsensor.pipeline.calibrate import learn_production_wheel, order_sigmas
    from vsensor.testcell import without_channels

    full = [load_bench(bench_path(r, l)) for r, l in ((800, 1.0), (1200, 0.1), (1900, 0.1))]
    taught, _ = learn_production_wheel(full, reference="optical")
    cal = calibrate_engine([without_channels(b, ["optical"]) for b in full])
    assert cal.wheel == "inductive" and "balanced" in cal.wheel_reference
    assert tuple(cal.teeth.unidentified_orders) == (0,)
    q, orders = _order_basis(60, np.arange(58), set())

    def per_order(offs):
        c = q.T @ np.asarray(offs, float)[:58]
        return {k: np.sqrt(2 * np.sum(c[orders == k] ** 2) / 58) for k in (3, 6, 9, 12)}

    err = per_order(np.asarray(cal.teeth.offsets_deg) - np.asarray(taught.offsets_deg))
    size = per_order(taught.offsets_deg)
    assert all(err[k] < 0.01 for k in err), err
    assert all(size[k] > 0.04 for k in size), size
    sig = order_sigmas(cal.teeth)
    assert set(sig) == {3, 6, 9, 12} and all(0 < s < 0.01 for s in sig.values())
    doc = cal.document()
    assert doc["identified"]["wheel"]["order_sigma_deg"].keys() == {"3", "6", "9", "12"}


def test_an_engine_without_a_load_side_gets_one_identified_and_the_held_out_points_follow_better():
    """The four-cylinder test-cell engine's description has no load side, but its test cell
    drives a dynamometer through a rubber coupling whose mode sits among the half and low
    integer orders. `calibrate` tries minimal load sides (a coupling and one driven inertia)
    from octave-spaced starts, keeps the one whose crank-only estimates of the calibration
    points' instrumented cylinders come closest to their recordings, and on held-out points the
    crank-only estimate (60-2 wheel) then misses the worst cylinder's IMEP and CA50 by less than
    with the shaft ending at the flywheel."""
    from vsensor.calibration.mechanics import LOAD_PARAMS
    from vsensor.evaluation.metrics import combustion_errors
    from vsensor.evaluation.scoring import true_cycle_averages
    from vsensor.io.engine import identified_load_side
    from vsensor.pipeline.calibrate import LOAD_SIDE_MODES_HZ
    from vsensor.testcell import simulate_working_point

    cal_b = [simulate_working_point(r, l, n_cycles=12, seed=s, engine="four-cylinder")[0]
             for r, l, s in ((1200, 1.0, 1), (2000, 0.1, 2), (3000, 1.0, 3))]
    held = [simulate_working_point(r, l, n_cycles=12, seed=s, engine="four-cylinder")
            for r, l, s in ((1400, 0.5, 4), (2400, 0.25, 5))]
    found = calibrate_engine(cal_b)
    flywheel_end = calibrate_engine(cal_b, identify_load="never")
    tab = found.load_side
    assert tab["identified"] and flywheel_end.load_side is None and flywheel_end.mechanics.engine.load is None
    assert [r["start_hz"] for r in tab["candidates"]] == [None, *LOAD_SIDE_MODES_HZ]
    best = min(r["score"] for r in tab["candidates"] if r["score"] is not None)
    none = tab["candidates"][0]["score"]
    assert best < none and next(r for r in tab["candidates"] if r["score"] == best)["start_hz"] == tab["start_hz"]
    assert set(LOAD_PARAMS) & set(found.mechanics.names)
    # a rubber coupling's mode, where the calibration put it (a few to a few tens of hertz)
    assert 3.0 < tab["coupling_mode_hz"] < 45.0
    ef = found.engine_file(cal_b)
    assert identified_load_side(ef)["identified"] and ef.spec.load is not None

    def worst(engine, b, truth):
        res = estimate_bench(b, engine=engine, wheel="inductive", transducers=False)
        p_true = true_cycle_averages(truth, res.grid_deg)[0]
        errs = [combustion_errors(res.grid_deg, est.pressure, p_true[c - 1], b.spec, b.spec.tdc_deg[c - 1])
                for c, est in res.estimates.items()]
        return res, [max(abs(e[k]) for e in errs) for k in ("imep_error_pct", "ca50_error_deg")]

    for b, truth in held:
        res, with_load = worst(ef, b, truth)
        _, without = worst(flywheel_end.engine_file(cal_b), b, truth)
        assert with_load[0] < 0.9 * without[0] and with_load[1] < 0.9 * without[1], (b.rpm, with_load, without)
        used = res.assumptions["inputs_used"]["load_side"]
        assert used["used"] and used["source"] == "identified"
        assert any(a["what"] == "load side" for a in res.assumptions["assumed"])
