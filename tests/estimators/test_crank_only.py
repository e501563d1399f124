"""Crank only means crank only: without transducers the combustion estimate uses no recorded
cylinder pressure anywhere (no pegged trace, no brake torque or phase derived from one), so
a bench and the same bench with its pressure channels removed give the same estimate bit
for bit; every result names every input it used and every value it assumed; a cylinder
whose result is too uncertain is flagged."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.estimators import registry
from vsensor.estimators.builtin import NO_BALANCE
from vsensor.io.bench import load_bench
from vsensor.io.engine import engine_from_dict
from vsensor.io.estimate import load_estimate
from vsensor.pipeline.bench import estimate_bench
from vsensor.signals.channels import complete_channels, crank_only
from vsensor.testcell.grid import bench_path

from tests.builders import make_bench


@pytest.fixture(scope="module")
def bench():
    return make_bench(rpm=1200.0, n_cycles=5)


def _same(a, b):
    assert a.summary.keys() == b.summary.keys()
    for c in a.summary:
        assert json.dumps(a.summary[c], sort_keys=True) == json.dumps(b.summary[c], sort_keys=True), c
        assert np.array_equal(a.estimates[c].pressure, b.estimates[c].pressure)
        assert np.array_equal(a.estimates[c].sigma, b.estimates[c].sigma)


def _stripped(bench):
    return dataclasses.replace(bench, pressure={})


# ----------------------------------------------------------------------------- 1. crank only
@pytest.mark.parametrize("drop", [(), ("brake_torque",), ("brake_torque", "intake_pressure", "exhaust_pressure",
                                                         "oil_temp_degC")])
def test_crank_only_estimate_is_the_same_without_the_pressure_channels(bench, drop):
    b = dataclasses.replace(bench, **{k: np.empty(0) for k in drop})
    full = estimate_bench(b, method="combustion", transducers=False)
    bare = estimate_bench(_stripped(b), method="combustion", transducers=False)
    default = estimate_bench(_stripped(b), method="combustion")  # no transducer to use: crank only too
    _same(full, bare)
    _same(full, default)
    assert full.measurement.p_meas == {} and full.channels.pressure == {}
    assert full.measurement.brake_torque == bare.measurement.brake_torque
    assert full.assumptions["channels"] == bare.assumptions["channels"]
    used = full.assumptions["inputs_used"]["transducers"]
    assert used["used"] is False and used["cylinders"] == [] and used["recorded"] == [1, 6]
    if "brake_torque" in drop:  # no dynamometer and no transducer: no substitute from a measured IMEP
        text = full.assumptions["channels"]["brake_torque"]
        assert text == NO_BALANCE and "IMEP" in text and "measured" not in text
        assert full.assumptions["inputs_used"]["brake_torque"]["used"] is False
        assert any(a["what"] == "torque balance" for a in full.assumptions["assumed"])


def test_with_transducers_the_missing_brake_torque_still_comes_from_the_measured_imep(bench):
    b = dataclasses.replace(bench, brake_torque=np.empty(0))
    res = estimate_bench(b, method="combustion")
    assert "measured cylinders' mean net IMEP" in res.assumptions["channels"]["brake_torque"]
    assert res.assumptions["inputs_used"]["transducers"]["cylinders"] == [1, 6]
    assert res.combustion.transducers == (1, 6)


def test_crank_only_bench_drops_everything_taken_from_a_pressure(bench):
    b = dataclasses.replace(bench, brake_torque=np.empty(0))
    b.meta["sensors"]["inductive"].update(first_edge_deg=3.0, phase_from="pressure")
    b.meta["sensors"]["pressure"]["peg_reference_pa"] = 1.3e5
    done = complete_channels(b)
    assert "measured cylinders" in done.meta["assumed_channels"]["brake_torque"]
    c = crank_only(done)
    assert c.pressure == {} and "pressure" not in c.meta["sensors"]
    assert "first_edge_deg" not in c.meta["sensors"]["inductive"]
    assert c.meta["crank_only"]["removed_cylinders"] == [1, 6]
    assert "cylinder pressure" in c.meta["crank_only"]["removed_phase"]
    assert np.all(c.brake_torque == 0.0) and "no cylinder pressure" in c.meta["assumed_channels"]["brake_torque"]
    # the caller's bench is left alone; a second pass changes nothing
    assert b.meta["sensors"]["inductive"]["first_edge_deg"] == 3.0 and done.pressure
    cc = crank_only(c)
    assert cc.meta["assumed_channels"] == c.meta["assumed_channels"]
    assert np.array_equal(cc.brake_torque, c.brake_torque)
    # a phase from the cam or the speed stays
    b2 = dataclasses.replace(bench)
    b2.meta = json.loads(json.dumps(bench.meta))
    b2.meta["sensors"]["inductive"].update(first_edge_deg=3.0, phase_from="cam")
    assert crank_only(b2).meta["sensors"]["inductive"]["first_edge_deg"] == 3.0


# ----------------------------------------------------------------------------- 2. inputs and assumptions
def test_every_input_and_assumption_is_named(bench):
    b = dataclasses.replace(bench, intake_pressure=np.empty(0), exhaust_pressure=np.empty(0))
    b.meta = json.loads(json.dumps(bench.meta))
    b.meta["engine"].pop("load")  # as the test cell's files: the DC13 load side is assumed
    res = estimate_bench(b, method="combustion", transducers=False, wheel="inductive")
    inp = res.assumptions["inputs_used"]
    assert set(inp) == {"crank_wheel", "cam", "intake_pressure", "exhaust_pressure", "brake_torque", "oil_temp_degC",
                        "coolant_temp_degC", "transducers", "engine", "load_side"}
    assert inp["crank_wheel"]["kind"] == "inductive" and inp["crank_wheel"]["phase_from"] == "cam pulses"
    assert inp["crank_wheel"]["tooth_offsets"] is None
    assert inp["cam"]["used"] is True and inp["cam"]["pulses"] == 5
    assert inp["intake_pressure"]["source"] == "assumed" and inp["brake_torque"]["source"] == "recorded"
    assert inp["load_side"]["source"] == "assumed"
    whats = {a["what"]: a for a in res.assumptions["assumed"]}
    assert whats["intake_pressure"]["value_pa"] == pytest.approx(1e5)
    assert "intake_pressure not recorded" in whats["intake_pressure"]["source"]
    assert "DC13" in whats["load side"]["value"] and whats["load side"]["source"].startswith("assumed")
    assert {"inlet valve closing", "loss-torque prior"} <= set(whats)
    json.dumps(res.assumptions["inputs_used"]), json.dumps(res.assumptions["assumed"])  # JSON-ready
    # the thesis chain says it too
    rts = estimate_bench(b, method="rts", cylinders=[6], others="model")
    assert rts.assumptions["inputs_used"]["transducers"]["used"] is False
    assert any(a["what"] == "the other cylinders' pressures" and a["value"] == "model"
               for a in rts.assumptions["assumed"])


def test_learned_tooth_offsets_and_engine_defaults_are_named(bench):
    b = dataclasses.replace(bench)
    b.meta = json.loads(json.dumps(bench.meta))
    b.meta["sensors"]["inductive"]["tooth_offsets_deg"] = [0.01 * (i % 3) for i in range(60)]
    b.meta["engine_defaults"] = {"m_piston": "1500 kg/m^3 x bore^3", "friction": "generic FMEP"}
    res = estimate_bench(b, method="combustion", transducers=False, wheel="inductive")
    tooth = res.assumptions["inputs_used"]["crank_wheel"]["tooth_offsets"]
    assert tooth["positions"] == 60 and tooth["rms_deg"] > 0
    whats = {a["what"]: a for a in res.assumptions["assumed"]}
    assert whats["engine.m_piston"]["value_si"] == pytest.approx(b.spec.m_piston)
    assert "defaulted" in whats["engine.friction"]["source"]
    # an engine file given instead: its defaults replace the import's
    ef = engine_from_dict({"preset": "dc13"})
    ef = dataclasses.replace(ef, defaulted={"auxiliaries": "none"}, source="eng.toml")
    registry.with_engine_defaults(res, ef, b)
    whats = {a["what"] for a in res.assumptions["assumed"]}
    assert "engine.auxiliaries" in whats and "engine.m_piston" not in whats
    assert "eng.toml" in res.assumptions["inputs_used"]["engine"]["source"]


# ----------------------------------------------------------------------------- 3. honest uncertainty
def test_uncertainty_flags():
    summ = {3: {"imep_pa": 4.0e5, "p_max_pa": 50e5, "sigma": {"imep_pa": 2.1e5, "p_max_pa": 2e5}},
            4: {"imep_pa": 10e5, "p_max_pa": 80e5, "sigma": {"imep_pa": 0.5e5, "p_max_pa": 13e5}},
            5: {"imep_pa": 10e5, "p_max_pa": 80e5, "sigma": {"imep_pa": 0.5e5, "p_max_pa": 2e5}},
            6: {"imep_pa": 10e5, "p_max_pa": 80e5}}  # no 1-sigma (thesis chain): never flagged
    flags = registry.uncertainty_flags(summ)
    assert [f["cylinder"] for f in flags] == [3, 4] and all(f["flag"] == "uncertain" for f in flags)
    assert flags[0]["detail"] == "cylinder 3: IMEP ± 2.10 bar on 4.00 bar — not trustworthy"
    assert "p_max ± 13.0 bar on 80.0 bar" in flags[1]["detail"]
    assert registry.uncertainty_flags(summ, residual_rms=2.4)[-1]["cylinder"] == 4
    bad = registry.uncertainty_flags(summ, residual_rms=5.0)
    assert [f["cylinder"] for f in bad] == [3, 4, 5] and "noise floor" in bad[-1]["detail"]


def test_a_record_the_model_cannot_explain_is_flagged(bench):
    """Constant speed with Gaussian pressure bumps: no engine turns like that, the fit's
    weighted residual lies far above its noise floor."""
    res = estimate_bench(bench, method="combustion")
    flags = [q for q in res.quality if q["flag"] == "uncertain"]
    assert len(flags) == 6 and all("noise floor" in q["detail"] for q in flags)
    assert res.combustion.residual_rms > registry.UNCERTAIN_RESIDUAL_FACTOR


@pytest.mark.slow
def test_the_test_cell_is_flagged_only_where_the_estimate_is_uncertain(tmp_path, capsys, monkeypatch):
    """A cylinder is flagged exactly where its own 1-sigma is large against its value (or the
    fit does not explain the data), and the command line says so in plain words."""
    for rpm, load, tr in ((1200, 0.5, None), (1900, 0.1, False), (800, 0.25, False)):
        res = estimate_bench(load_bench(bench_path(rpm, load)), method="combustion", transducers=tr)
        flagged = {q["cylinder"] for q in res.quality if q["flag"] == "uncertain"}
        expect = {c for c, s in res.summary.items()
                  if s["sigma"]["imep_pa"] > registry.UNCERTAIN_IMEP_REL * abs(s["imep_pa"])
                  or s["sigma"]["p_max_pa"] > registry.UNCERTAIN_PMAX_REL * abs(s["p_max_pa"])}
        if res.combustion.residual_rms > registry.UNCERTAIN_RESIDUAL_FACTOR:
            expect = set(res.summary)
        mode = (res.calibration or {}).get("below_mode_check")
        if mode is not None and not mode["consistent"]:  # the fit below the first mode disagrees
            expect = set(res.summary)
        assert flagged == expect, (rpm, load)
    # a stricter limit (a 1-sigma of 1 % of the IMEP) flags every cylinder of a low-load point
    monkeypatch.setattr(registry, "UNCERTAIN_IMEP_REL", 0.01)
    out = tmp_path / "low.npz"
    assert main(["estimate", str(bench_path(1900, 0.1)), "-o", str(out), "--no-transducers"]) == 0
    text = capsys.readouterr().out
    assert "warning: cylinder 3: IMEP ±" in text and "not trustworthy" in text
    assert "inputs used:" in text and "transducers: not used" in text and "assumed: load side" in text
    meta = load_estimate(out)["meta"]
    assert meta["inputs_used"]["transducers"]["recorded"] == [1, 6]
    assert meta["inputs_used"]["crank_wheel"]["kind"] == "optical"
    assert any(a["what"] == "load side" for a in meta["assumed"])
    assert sorted({q["cylinder"] for q in meta["quality"] if q["flag"] == "uncertain"}) == [1, 2, 3, 4, 5, 6]


def test_orders_the_wheel_could_not_learn_are_weighed_as_unknown():
    """A wheel learned from its own edges leaves its tooth errors at the balanced orders in
    the speed: the fit's 1-σ of exactly those harmonics (m = 2k) grows by ω̄ k A / 2 for the
    pattern's expected amplitude A there, in quadrature; every other harmonic keeps its own."""
    import copy
    import math

    from vsensor.estimators.combustion import measure

    bench = load_bench(bench_path(1400, 0.5))
    meta = copy.deepcopy(bench.meta)
    meta["sensors"]["inductive"]["order_sigma_deg"] = {"3": 0.05, "6": 0.05, "9": 0.05, "12": 0.05}
    plain = measure(bench, wheel="inductive")
    told = measure(dataclasses.replace(bench, meta=meta), wheel="inductive")
    np.testing.assert_array_equal(told.speed_harm, plain.speed_harm)
    unknown = [6, 12, 18, 24]
    widened = np.hypot(plain.speed_harm_sigma[unknown],
                       0.5 * plain.omega_mean * np.array([3, 6, 9, 12]) * math.radians(0.05))
    np.testing.assert_allclose(told.speed_harm_sigma[unknown], widened, rtol=1e-12)
    others = [m for m in range(1, plain.speed_harm_sigma.size) if m not in unknown]
    np.testing.assert_array_equal(told.speed_harm_sigma[others], plain.speed_harm_sigma[others])
    # the optical disk's harmonics are not the inductive wheel's concern
    np.testing.assert_array_equal(measure(dataclasses.replace(bench, meta=meta), wheel="optical").speed_harm_sigma,
                                  measure(bench, wheel="optical").speed_harm_sigma)
