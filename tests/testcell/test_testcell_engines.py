"""Engines other than the DC13 in the test cell (issue 10): a single-cylinder and an
inline-four diesel generated from their descriptions, their truth structurally different
from the data sheet, the physics of a simulated working point, and the estimators end to
end on the production wheel alone; the firing revolution that the speed cannot tell."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.errors import DataError
from vsensor.io.engine import engine_from_dict, load_engine_file
from vsensor.models.crankshaft import TorsionalModel
from vsensor.signals.wheel import (
    firing_revolution_from_speed,
    require_speed_phase_observable,
    speed_phase_observable,
    speed_phase_pairs,
)
from vsensor.spec import DC13_LOAD, dc13
from vsensor.testcell import simulate_working_point, without_channels
from vsensor.testcell.driveline import Driveline
from vsensor.testcell.engines import (
    LOAD_SIDE_TRUTH_RATIOS,
    engine_from_file,
    four_cylinder,
    scaled_losses,
    single_cylinder,
    testcell_engine as lookup_engine,
)
from vsensor.testcell.losses import LossParameters
from vsensor.testcell.truth import TestCellParameters

PRESETS = (single_cylinder, four_cylinder)


@pytest.mark.parametrize("make", PRESETS)
def test_true_structure_differs_from_the_data_sheet(make):
    e = make()
    n = e.spec.n_cyl
    shaft = e.true_shaft()
    assert len(shaft.names) == 2 * n + 9 and len(e.spec.node_names) == n + 3
    assert len(shaft.pins) == n and len(shaft.mains) == n + 1
    # the data sheet's Kelvin-Voigt damper spring is a standard linear solid in the truth
    damper = [el for el in shaft.elements if el.kind == "damper"]
    assert any(el.maxwell for el in damper) and any(not el.maxwell for el in damper)
    # no true element is one of the data sheet's lumped sections
    assert not set(e.spec.stiffness) & {el.stiffness for el in shaft.elements}
    # the truth's first elastic mode is not the data sheet's (values differ, not tuned equal)
    drive = Driveline(e.true_engine(), e.cell(), shaft=shaft, loss=e.true_losses())
    f_true = drive.engine_modes_hz()[1]
    f_nom = TorsionalModel(e.spec).modes().first_elastic_hz
    assert 150.0 < f_true < 3000.0 and abs(f_true / f_nom - 1) > 0.02
    # total inertia: the gear train the data sheet does not have, as-built masses
    j_true = float(drive.J[: drive.n_engine].sum())
    assert 1.0 < j_true / float(np.sum(e.spec.node_inertias)) < 1.10


@pytest.mark.parametrize("make", PRESETS)
def test_test_cell_is_generated_from_the_load_side(make):
    e = make()
    cell, ld = e.cell(), e.spec.load
    assert cell.coupling_stiffness / ld.coupling_stiffness == pytest.approx(
        TestCellParameters().coupling_stiffness / DC13_LOAD.coupling_stiffness)
    assert cell.dyno_inertia == pytest.approx(ld.dyno_inertia * LOAD_SIDE_TRUTH_RATIOS["dyno_inertia"])
    assert cell.pressure_cylinders == e.pressure_cylinders
    assert len(cell.pressure_gain_error) == len(e.pressure_cylinders)
    assert (cell.inductive_teeth, cell.inductive_missing) == e.wheel[:2]
    # full-load brake torque from the BMEP curve: BMEP = 4 pi T / V_D
    n_mid = 0.5 * sum(e.rpm_range)
    bmep = 4 * math.pi * e.full_load_torque(n_mid) / e.spec.displacement
    assert 5e5 < bmep < 25e5


def test_losses_scale_with_the_bore():
    assert scaled_losses(dc13()) == LossParameters()  # the 130-mm bore: the DC13's own
    small = scaled_losses(single_cylinder().spec)
    s, d = 0.086 / 0.130, 0.075 / 0.160
    assert small.main_bearing == pytest.approx(LossParameters().main_bearing * d**3)
    assert small.ring_tension == pytest.approx(LossParameters().ring_tension * s)


def test_description_from_an_engine_file_follows_the_rules():
    ef = engine_from_dict({"name": "three", "n_cyl": 3, "bore": 0.09, "stroke": 0.1, "conrod_length": 0.16,
                           "compression_ratio": 17.0, "flywheel_inertia": 0.2})
    e = engine_from_file(ef)
    assert e.rpm_range == (1160.0, 3300.0)  # 11 m/s mean piston speed, 35 % of it
    assert e.pressure_cylinders == (1, 3) and e.spec.load is not None
    # the generated coupling mode lies at 30 % of the lowest firing frequency
    j_e = e.spec.rotating_inertia + 3 * e.spec.m_osc * e.spec.crank_radius**2 / 2
    j_d = e.spec.load.dyno_inertia
    f = math.sqrt(e.spec.load.coupling_stiffness * (j_e + j_d) / (j_e * j_d)) / (2 * math.pi)
    assert f == pytest.approx(0.3 * 1.5 * 1160.0 / 60.0, rel=1e-9)
    with pytest.raises(Exception, match="not a preset"):
        lookup_engine("w16")


def test_speed_phase_observability():
    assert speed_phase_observable(single_cylinder().spec.tdc_deg)
    assert speed_phase_observable((0.0, 240.0, 480.0))  # odd count: observable
    four = four_cylinder().spec
    assert not speed_phase_observable(four.tdc_deg)
    assert speed_phase_pairs(four.tdc_deg) == [(1, 4), (2, 3)]
    assert not speed_phase_observable(dc13().tdc_deg)  # 1&6, 2&5, 3&4
    assert speed_phase_observable((0.0, 90.0, 360.0, 450.0)) is False
    assert speed_phase_observable((0.0, 180.0, 300.0, 540.0)) is True  # uneven: not all paired
    with pytest.raises(DataError, match=r"cylinders 1 & 4, 2 & 3 .*cam pulses.*pressure"):
        require_speed_phase_observable(four.tdc_deg, file="x.npz")


# ============================================================================ simulations
@pytest.fixture(scope="module")
def runs():
    out = {}
    for make, rpm, load in ((single_cylinder, 2200.0, 0.75), (four_cylinder, 2000.0, 0.75)):
        e = make()
        out[e.name] = (e, rpm, load) + simulate_working_point(rpm, load, n_cycles=4, seed=3, engine=e)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["single-cylinder", "four-cylinder"])
def test_energy_balance_and_brake_torque(runs, name):
    e, rpm, load, bench, truth = runs[name]
    en = truth.meta["energy_J"]
    resid = en["gas"] - en["brake"] - en["friction"] - en["auxiliary"] - en["relative_damping"] \
        - en["kinetic"] - en["potential"]
    assert abs(resid) < 1e-5 * en["gas"]
    target = load * e.full_load_torque(rpm)
    assert truth.meta["mean_losses"]["target_brake_torque"] == pytest.approx(target)
    assert np.mean(truth.extra["brake_torque"]) == pytest.approx(target, rel=0.03)
    assert np.mean(bench.brake_torque) == pytest.approx(target, rel=0.03)
    # losses: positive, a plausible share of the indicated work (mechanical efficiency)
    eta_m = en["brake"] / en["gas"]
    assert 0.6 < eta_m < 0.95
    assert truth.meta["testcell_engine"]["name"] == name
    assert bench.meta["engine"]["n_cyl"] == e.spec.n_cyl


@pytest.mark.slow
@pytest.mark.parametrize("name", ["single-cylinder", "four-cylinder"])
def test_pressure_traces_plausible(runs, name):
    e, rpm, load, bench, truth = runs[name]
    th = truth.pressure_angle_deg
    for c in range(e.spec.n_cyl):
        own = np.mod(th - e.spec.tdc_deg[c] + 360.0, 720.0) - 360.0
        p = truth.pressures[c].astype(float)
        k = np.argmax(np.where(np.abs(own) < 60, p, 0.0))
        assert 50e5 < p[k] < 200e5  # peak pressure of a diesel at 75 % load
        assert 0.0 < own[k] < 25.0  # after firing TDC
        bdc = np.abs(own + 180.0) < 1.0  # intake BDC: about the intake manifold pressure
        assert 0.7e5 < p[bdc].mean() < 3.5e5
        # each firing TDC once per 720 deg: compression peaks only at the cylinder's own TDC
        gas_tdc = np.abs(np.abs(own) - 360.0) < 5.0
        assert p[gas_tdc].max() < 5e5
    for cyl in e.pressure_cylinders:  # the transducer reads the truth up to gain, offset, noise
        meas = bench.pressure[cyl].astype(float)
        true = truth.pressures[cyl - 1].astype(float)
        assert np.corrcoef(meas, true)[0, 1] > 0.999


def _score(tmp, bench, engine_json, *extra):
    est = tmp / (bench.stem + ".est.npz")
    assert main(["estimate", str(bench), "-o", str(est), "--engine", str(engine_json), "-q", "--force",
                 *extra]) == 0
    return est


@pytest.mark.slow
@pytest.mark.parametrize("name", ["single-cylinder", "four-cylinder"])
def test_wheel_alone_end_to_end(runs, name, tmp_path, capsys):
    from vsensor.io.bench import save_working_point

    e, rpm, load, bench, truth = runs[name]
    eng = tmp_path / "engine.json"
    assert main(["simulate", "--engine", name, "--save-engine", str(eng)]) == 0
    assert load_engine_file(eng).spec == e.spec.replace(load=e.spec.load)
    drop = ["optical", "cam"] if e.spec.n_cyl == 1 else ["optical"]  # the single: phase from the speed
    bp, _ = save_working_point(without_channels(bench, drop), truth, tmp_path / "wp.npz")
    capsys.readouterr()
    assert main(["check", str(bp)]) == 0
    assert "optical 0 edges" in capsys.readouterr().out
    est = _score(tmp_path, bp, eng, "--no-transducers")
    capsys.readouterr()
    assert main(["score", str(bp), str(est), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    errs = [rep["cylinders"][str(c)]["truth"]["combustion"]["imep_error_pct"] for c in range(1, e.spec.n_cyl + 1)]
    # measured (test cell 2.0, 4 cycles, seed 3): within ~12 % without any transducer
    assert all(math.isfinite(x) and abs(x) < 25.0 for x in errs), errs


@pytest.mark.slow
def test_four_cylinder_without_cam_refuses_the_speed_phase(runs, tmp_path, capsys):
    from vsensor.io.bench import save_working_point
    from vsensor.signals.wheel import INDUCTIVE, edge_angles_from_times

    e, rpm, load, bench, truth = runs["four-cylinder"]
    bp, _ = save_working_point(without_channels(bench, ["optical", "cam"]), truth, tmp_path / "wp.npz")
    capsys.readouterr()
    assert main(["estimate", str(bp), "-o", str(tmp_path / "e.npz"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "360 deg apart" in err and "cam pulses" in err and "pressure" in err
    ang = edge_angles_from_times(bench.inductive_edge_times, INDUCTIVE.with_gap_end(84.0))
    with pytest.raises(DataError, match="1 & 4"):
        firing_revolution_from_speed(bench.inductive_edge_times, ang, e.spec.tdc_deg)


@pytest.mark.slow
def test_raw_pickup_export_imports_back(runs, tmp_path, capsys):
    """The raw logger file of a simulated point imports back: the pressure phase and peak of
    the truth, and without the pressure columns the four-cylinder's phase is refused."""
    from vsensor.io.bench import load_bench
    from vsensor.testcell.pickup import write_raw_recording

    e, rpm, load, bench, truth = runs["four-cylinder"]
    eng = tmp_path / "four.json"
    assert main(["simulate", "--engine", "four-cylinder", "--save-engine", str(eng)]) == 0
    info = write_raw_recording(bench, truth, tmp_path / "run.tsv")
    assert info["columns"] == ["time", "pickup", "p1", "p4"] and info["wheel"] == "60-2"
    with pytest.raises(FileExistsError):
        write_raw_recording(bench, truth, tmp_path / "run.tsv")
    common = ["import", str(tmp_path / "run.tsv"), "--engine", str(eng), "--wheel", "60-2",
              "--gap-end-deg", "84", "--rpm", str(rpm), "--load", str(load)]
    assert main(common + ["--pressure", "p1:1", "--gain", "1e6", "-o", str(tmp_path / "rec.npz")]) == 0
    rec = load_bench(tmp_path / "rec.npz")
    assert rec.meta["n_cycles"] >= 1 and not len(rec.optical_edge_times)
    # cylinder 1's pressure, pegged at import, peaks where and as high as the truth's
    a = np.mod(rec.pressure_angle_deg, 720.0)
    near = (a < 40.0)
    k = np.argmax(np.where(near, rec.pressure[1], -np.inf))
    t_a = truth.pressure_angle_deg
    kt = np.argmax(np.where(np.mod(t_a, 720.0) < 40.0, truth.pressures[0], -np.inf))
    assert abs(a[k] - np.mod(t_a[kt], 720.0)) < 1.0
    assert rec.pressure[1][k] == pytest.approx(float(truth.pressures[0][kt]), rel=0.05)
    capsys.readouterr()
    assert main(common + ["-o", str(tmp_path / "nopressure.npz")]) == 2  # no cam, no pressure
    err = capsys.readouterr().err
    assert "1 & 4" in err and "cam pulses" in err and "pressure" in err
    assert not (tmp_path / "nopressure.npz").exists()


@pytest.mark.slow
def test_any_engine_file_simulates_and_phases_from_speed(tmp_path, capsys):
    """An engine file (a three-cylinder, every torsional value defaulted) through
    ``vsensor simulate --engine FILE``: brake torque at the setpoint, and with an odd
    cylinder count the estimate phases the wheel from the speed alone (no optical, no cam)."""
    from vsensor.io.bench import load_bench, load_truth

    eng = tmp_path / "three.toml"
    eng.write_text('name = "three"\nn_cyl = 3\nbore = 0.09\nstroke = 0.1\nconrod_length = 0.16\n'
                   'compression_ratio = 17.0\nflywheel_inertia = 0.25\n')
    wp = tmp_path / "wp.npz"
    assert main(["simulate", "--engine", str(eng), "--rpm", "2000", "--load", "0.6", "--cycles", "4",
                 "-o", str(wp), "--without", "optical", "--without", "cam"]) == 0
    truth, bench = load_truth(wp), load_bench(wp)
    target = truth.meta["mean_losses"]["target_brake_torque"]
    assert target == pytest.approx(0.6 * engine_from_file(eng).full_load_torque(2000.0))
    assert np.mean(truth.extra["brake_torque"]) == pytest.approx(target, rel=0.03)
    assert main(["estimate", str(wp), "-o", str(tmp_path / "e.npz"), "-q"]) == 0
    capsys.readouterr()
    assert main(["score", str(wp), str(tmp_path / "e.npz"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    errs = [rep["cylinders"][str(c)]["truth"]["combustion"]["imep_error_pct"] for c in (1, 2, 3)]
    assert all(abs(x) < 20.0 for x in errs), errs  # measured: -4, -3, +7 %
