"""The loss map: the calibrated loss torques fitted over speed and brake torque, written into
the engine file and taken by the combustion fit as its loss-torque prior."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vsensor.calibration.mechanics import MechanicsCalibration, fit_loss_map, loss_map_size
from vsensor.errors import VsensorError
from vsensor.estimators.combustion import FitOptions, Measurement, Problem, loss_map_prior, nominal_loss_torque
from vsensor.io.bench import load_bench
from vsensor.io.engine import load_engine, loss_map
from vsensor.pipeline.bench import estimate_bench
from vsensor.pipeline.calibrate import EngineCalibration, calibrate_engine, spread_points
from vsensor.spec import dc13, engine_with_load
from vsensor.testcell.grid import GRID, bench_path


def _quadratic_points(rpm, tb):
    w = np.asarray(rpm, float) * 2 * math.pi / 60
    return 110.0 + 0.004 * w ** 2 + 0.0 * np.asarray(tb, float)


def test_model_size_follows_the_number_of_points():
    assert [loss_map_size(n) for n in (1, 2, 3, 4, 5, 6, 10)] == [0, 1, 2, 2, 3, 4, 4]
    rpm = [800, 1200, 1400, 1900, 1000, 1600]
    tb = [1700, 240, 2370, 195, 1200, 900]
    y = _quadratic_points(rpm, tb)
    for n, size in ((2, 1), (3, 2), (4, 2), (5, 3), (6, 4)):
        m = fit_loss_map(rpm[:n], tb[:n], y[:n])
        assert len(m["terms"]) == size and m["terms"][0] == "1"
        assert m["dof"] == n - size
    # four points of a speed-quadratic loss: the two-term model chosen is a + c omega^2, recovered
    m = fit_loss_map(rpm[:4], tb[:4], y[:4])
    assert m["terms"] == ["1", "omega2"]
    assert m["coefficients"]["1"]["value"] == pytest.approx(110.0, abs=1e-6)
    assert m["coefficients"]["omega2"]["value"] == pytest.approx(0.004, rel=1e-9)
    assert m["residual_rms_nm"] < 1e-6
    assert m["speed_range_rpm"] == [800.0, 1900.0] and m["brake_torque_range_nm"] == [195.0, 2370.0]
    with pytest.raises(VsensorError):
        fit_loss_map([1000], [500], [150])


def test_coefficient_sigma_and_residual_reflect_the_scatter():
    rng = np.random.default_rng(3)
    rpm = np.linspace(800, 1900, 60)
    tb = np.tile([300.0, 2000.0], 30)
    y = _quadratic_points(rpm, tb) + rng.normal(0.0, 4.0, rpm.size)
    m = fit_loss_map(rpm, tb, y)
    assert len(m["terms"]) == 4 and m["dof"] == 56
    assert 3.0 < m["sigma_nm"] < 5.0  # the 4 N m scatter
    for c in m["coefficients"].values():
        assert c["sigma"] > 0 and c["unit"].startswith("N m")
    # the fitted model is within its 1-sigma of the truth at the middle of the map
    prior = loss_map_prior(m, 1350.0, 1150.0)
    assert prior["in_range"]
    assert abs(prior["mean_nm"] - _quadratic_points([1350.0], [1150.0])[0]) < 3 * prior["sigma_nm"]


def _calibration(rpms, tbs, losses, sig=5.0):
    spec, _ = engine_with_load(dc13())
    mech = MechanicsCalibration(engine=spec, names=(), v=np.zeros(0), sigma_log=np.zeros(0),
                                loss_torques=list(losses), friction_factor=1.0, cost=0.0, nfev=0,
                                rpms=list(rpms), brake_torques=list(tbs), oil_degC=[90.0] * len(rpms),
                                loss_sigmas=[sig] * len(rpms))
    return EngineCalibration(mechanics=mech, teeth=None, wheel="optical", transducers=True, sources=["a", "b"])


def test_map_is_written_and_read_back(tmp_path):
    rpms, tbs = [800.0, 1200.0, 1400.0, 1900.0], [1700.0, 240.0, 2370.0, 195.0]
    cal = _calibration(rpms, tbs, _quadratic_points(rpms, tbs) + [1.0, -1.0, 1.0, -1.0])
    doc = cal.document()
    written = doc["identified"]["loss_map"]
    assert "wheel" not in doc["identified"]
    path = tmp_path / "engine.json"
    path.write_text(json.dumps(doc))
    back = loss_map(load_engine(path))
    assert back["terms"] == written["terms"] and back["coefficients"] == written["coefficients"]
    assert back["sigma_nm"] == pytest.approx(written["sigma_nm"]) and back["sigma_floor_nm"] == 5.0
    assert len(back["points"]) == 4 and back["files"] == ["a", "b"]
    # one working point: no map, and an engine without one has none
    assert "identified" not in _calibration([1200.0], [600.0], [180.0]).document()
    assert loss_map(load_engine(dc13())) is None
    # a damaged map is refused, naming the field
    bad = json.loads(json.dumps(doc))
    bad["identified"]["loss_map"]["terms"] = ["1", "rpm_cubed"]
    with pytest.raises(VsensorError, match="loss_map.terms"):
        loss_map(load_engine(bad))
    bad = json.loads(json.dumps(doc))
    bad["identified"]["loss_map"]["coefficients"]["1"]["value"] = float("nan")
    with pytest.raises(VsensorError, match="finite"):
        loss_map(load_engine(bad))


def _measurement(rpm, brake_torque):
    om = rpm * 2 * math.pi / 60
    return Measurement(rpm=rpm, omega_mean=om, speed_harm=np.r_[om, np.zeros(24)].astype(complex), p_int=2e5,
                       p_exh=2.2e5, brake_torque=brake_torque, oil_degC=90.0, grid_deg=np.arange(0.0, 720.0, 0.5),
                       p_meas={}, n_cycles=10, wheel="optical")


def test_the_fits_prior_follows_the_map():
    spec, _ = engine_with_load(dc13())
    rpms, tbs = [800.0, 1200.0, 1400.0, 1900.0], [1700.0, 240.0, 2370.0, 195.0]
    lmap = _calibration(rpms, tbs, _quadratic_points(rpms, tbs) + [3.0, -3.0, 3.0, -3.0]).document()[
        "identified"]["loss_map"]
    opt = FitOptions(loss_map=lmap)
    for rpm, tb in ((1000.0, 1500.0), (1600.0, 600.0)):
        pr = Problem(_measurement(rpm, tb), spec, opt)
        prior = loss_map_prior(lmap, rpm, tb, 90.0)
        assert prior["in_range"]
        assert pr.loss_nominal == pytest.approx(prior["mean_nm"])
        assert pr.loss_nominal == pytest.approx(_quadratic_points([rpm], [tb])[0], abs=6.0)
        assert pr.opt.sigma_loss == pytest.approx(prior["sigma_nm"]) and pr.opt.sigma_loss < 40.0
        x = pr.x0()
        x[-1] = pr.loss_nominal + 10.0  # the prior residual of the loss torque is about the map, in its 1-sigma
        assert pr.prior_residual(x)[-1] == pytest.approx(10.0 / prior["sigma_nm"])
    # outside the map's speed range the 1-sigma is widened and said so
    inside = loss_map_prior(lmap, 1900.0, 1000.0)
    out = loss_map_prior(lmap, 2400.0, 1000.0)
    assert not out["in_range"] and out["sigma_nm"] > 1.5 * inside["sigma_nm"] and "outside" in out["note"]
    assert Problem(_measurement(2400.0, 1000.0), spec, opt).opt.sigma_loss == pytest.approx(out["sigma_nm"])
    # without a map: the nominal models and FitOptions.sigma_loss, as before
    pr = Problem(_measurement(1000.0, 1500.0), spec, FitOptions())
    assert pr.loss_nominal == nominal_loss_torque(1000.0, 90.0, spec) and pr.opt.sigma_loss == 40.0
    assert pr.loss_prior is None


def test_estimate_with_a_mapped_engine_file_states_the_prior():
    bench = load_bench(bench_path(1000, 0.25))
    rpms, tbs = [1200.0, 1600.0], [600.0, 700.0]  # a narrow map: 1000 RPM lies outside it
    doc = _calibration(rpms, tbs, [185.0, 230.0]).document()
    ef = load_engine(doc)
    res = estimate_bench(bench, engine=ef, transducers=False)
    entry = [a for a in res.assumptions["assumed"] if a["what"] == "loss-torque prior"]
    assert len(entry) == 1 and "identified.loss_map" in entry[0]["source"]
    assert entry[0]["in_range"] is False and "outside the map's range" in entry[0]["source"]
    assert res.combustion.loss_torque_nominal == pytest.approx(res.calibration["loss_prior"]["mean_nm"])
    assert res.calibration["loss_prior"]["mean_nm"] == pytest.approx(207.5, abs=1e-6)  # two points: their mean
    plain = estimate_bench(bench, engine=ef.spec, transducers=False)
    assert plain.combustion.loss_torque_nominal != res.combustion.loss_torque_nominal
    assert "friction and auxiliary models" in [a for a in plain.assumptions["assumed"]
                                               if a["what"] == "loss-torque prior"][0]["source"]


@pytest.fixture(scope="module")
def held_out():
    from vsensor.evaluation.scoring import combustion_accuracy_map

    cal_pts = spread_points(GRID, 4)
    benches = [load_bench(bench_path(r, l)) for r, l in cal_pts]
    cal = calibrate_engine(benches, wheel="optical", transducers=True)
    doc = cal.document(benches)
    plain = json.loads(json.dumps(doc))
    del plain["identified"]["loss_map"]
    paths = [bench_path(r, l) for r, l in GRID if (float(r), float(l)) not in set(cal_pts)]
    run = lambda d: combustion_accuracy_map(paths, wheel="optical", transducers=False,  # noqa: E731
                                            engine=load_engine(d), progress=False)
    return doc, run(plain), run(doc)


def _worst(rows):
    out = {}
    for r in rows:
        k = (r["rpm"], r["load"])
        out[k] = max(out.get(k, 0.0), abs(r["imep_error_pct"]))
    return np.array(list(out.values()))


@pytest.mark.slow
def test_held_out_worst_cylinder_imep_error_is_bounded_better_with_the_map(held_out):
    doc, without, with_map = held_out
    assert doc["identified"]["loss_map"]["terms"][0] == "1"
    assert len(with_map) == len(without) == 32 * 6
    assert _worst(with_map).max() < _worst(without).max()


@pytest.mark.slow
def test_held_out_net_imep_bias_is_smaller_with_the_map(held_out):
    """With the pumping loop held by the manifold channels the calibrated loss torques are
    no longer biased, and the map they make moves the held-out crank-only net IMEP closer
    to the truth (before that, the map passed a -7 N m bias of the calibration points on)."""
    _, without, with_map = held_out
    bias = lambda rows: float(np.mean([r["imep_error_bar"] for r in rows]))  # noqa: E731
    assert abs(bias(with_map)) < abs(bias(without))
