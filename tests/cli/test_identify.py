"""``vsensor identify --rundown`` with no inertia and no friction reference: an engine-off
run-down's edge-time CSV and an engine file that gives geometry only (no inertia).

The record: the rigid crankshaft of the package's own models, J(θ) θ̈ + f(θ) θ̇² =
T_gas(θ) − T_f(ω) (Eq. 2.16, ``vsensor.models.torques``), every cylinder an unfired
polytrope p = p_im (V_bdc/V)^κ between the BDCs around its firing TDC (κ = 1.30,
p_im = 1 atm, what the command assumes by default), a friction polynomial; classical RK4 in
angle (0.5° steps, the 6° teeth on the grid), the edges of a 60−2 wheel whose first tooth
after the gap sits at ``GAP_END``, quantised to 1 µs and written as one ``edge_time`` column.

Measured (these records, through the command; p_0 = p_im there, 1e5 Pa in the simulation):
DC13-class six 1000 → 200 RPM (22 revolutions above the default 300 RPM, 66 windows):
J_rot 2.888 ± 0.001 kg m² against 2.888, m_osc −0.02 %. The 68 × 54 mm single cylinder
2500 → 600 RPM (298 revolutions fitted, 149 windows, the firing revolution from the speed's
compression dip): J_rot −0.45 %, m_osc +2 %. With tooth errors of 0.05° rms (plus
+0.3°/−0.2° beside the gap) on the single cylinder, J comes out 9.0 % low with the wheel
not learned and 0.6 % low with it learned from the run-down itself (asserted: 5 % low or
more, and within 5 %). (On the six the same errors cost 18.2 %, and learning leaves
9.4 %: the tooth errors at its balanced orders 3, 6, 9, 12 look like the engine's own
torques, and no record of the wheel alone tells them apart; not asserted.)
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.io.engine import learned_wheel, load_engine
from vsensor.models.kinematics import cylinder_volume
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import PickupModel, pickup_voltage, tooth_times

sys.path.insert(0, str(Path(__file__).parents[1]))
from builders import simulate_rundown  # noqa: E402

GAP_END = 57.0  # deg: crank angle of the first edge after the gap (cylinder 1 firing TDC = 0)
W602 = Wheel("60-2", 60, 2, GAP_END)
KAPPA = 1.30
P_IM = 101325.0  # Pa
SIX = {"name": "six without inertia", "n_cyl": 6, "bore": 0.130, "stroke": 0.160, "conrod_length": 0.255,
       "compression_ratio": 17.3, "m_piston": 4.6, "m_rod": 4.1, "rod_cg_to_big_end": 0.080}
ONE = {"name": "single without inertia", "n_cyl": 1, "bore": 0.068, "stroke": 0.054,
       "conrod_length": 0.085, "compression_ratio": 9.0}
# the true inertias (not in the engine files): DC13-like for the six, small for the one
SIX_TRUE = {"crankshaft_inertia": 0.42, "damper_inertia": 0.10, "front_inertia": 0.06, "flywheel_inertia": 2.2}
ONE_TRUE = {"total_inertia": 0.08}
SIX_COEF = (60.0, 0.3, 0.002)  # N m, N m s/rad, N m s^2/rad^2 (assumed)
ONE_COEF = (0.5, 0.003, 1e-5)


def _true_spec(fields, inertias):
    """The engine the record is simulated with: the file's fields plus the true inertia."""
    return load_engine({**fields, **inertias}).spec


def simulate(spec, coef, rpm0, rpm_end, tooth_offsets=None):
    """An engine-off run-down (:func:`builders.simulate_rundown`): the 60−2 edge times [s]."""
    return simulate_rundown(spec, coef, rpm0, rpm_end, W602, kappa=KAPPA, p_im=P_IM, tooth_offsets=tooth_offsets,
                            margin_deg=1.0)[0]


def _write(d, name, fields, edges):
    eng = d / f"{name}.toml"
    eng.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in fields.items()) + "\n")
    csv = d / f"{name}_rundown.csv"
    np.savetxt(csv, edges, header="edge_time", comments="", fmt="%.9f")
    return eng, csv


@pytest.fixture(scope="module")
def six(tmp_path_factory):
    d = tmp_path_factory.mktemp("six")
    spec = _true_spec(SIX, SIX_TRUE)
    eng, csv = _write(d, "six", SIX, simulate(spec, SIX_COEF, 1000.0, 200.0))
    return {"dir": d, "engine": eng, "csv": csv, "spec": spec}


@pytest.fixture(scope="module")
def one(tmp_path_factory):
    d = tmp_path_factory.mktemp("one")
    spec = _true_spec(ONE, ONE_TRUE)
    eng, csv = _write(d, "one", ONE, simulate(spec, ONE_COEF, 2500.0, 600.0))
    return {"dir": d, "engine": eng, "csv": csv, "spec": spec}


def _identify(rec, out, *extra):
    return main(["identify", str(rec["csv"]), "--format", "edges", "--engine", str(rec["engine"]),
                 "--rundown", "-o", str(out), *extra])


def test_the_engine_files_have_no_inertia(six, one):
    for rec in (six, one):
        with pytest.raises(Exception, match="flywheel_inertia or total_inertia"):
            load_engine(rec["engine"])


@pytest.mark.parametrize("name", ["six", "one"])
def test_rundown_without_inertia_recovers_it(name, six, one, tmp_path, capsys):
    rec = {"six": six, "one": one}[name]
    spec = rec["spec"]
    out = tmp_path / "identified.json"
    before = rec["csv"].read_bytes(), rec["engine"].read_bytes()
    assert _identify(rec, out, "--gap-end-deg", str(GAP_END)) == 0
    printed = capsys.readouterr().out
    assert (rec["csv"].read_bytes(), rec["engine"].read_bytes()) == before  # inputs untouched
    doc = json.loads(out.read_text())
    r = doc["identified"]["rundown"]
    assert r["inertia_kg_m2"] == pytest.approx(spec.rotating_inertia, rel=0.05)
    assert r["m_osc_kg"] == pytest.approx(spec.m_osc, rel=0.15)
    # a well-determined oscillating mass is written (as the piston mass of Eq. 2.8)
    assert r["m_osc_written"]["written"] and r["m_osc_sigma_kg"] < 0.25 * r["m_osc_kg"]
    assert load_engine(out).spec.m_osc == pytest.approx(r["m_osc_kg"], rel=1e-9)
    # the written engine's rotating inertia is the identified J_rot (total_inertia is the mean)
    ef = load_engine(out)
    assert ef.spec.rotating_inertia == pytest.approx(r["inertia_kg_m2"], rel=1e-9)
    assert ef.spec.rotating_inertia == pytest.approx(spec.rotating_inertia, rel=0.05)
    assert doc["total_inertia"] == pytest.approx(
        r["inertia_kg_m2"] + spec.n_cyl * 0.5 * ef.spec.m_osc * (spec.stroke / 2) ** 2, rel=1e-9)
    # the drag written as friction MEP reproduces the simulated one within 10 %
    w = np.linspace(*[x * math.pi / 30 for x in r["speed_range_rpm"]], 5)
    coef = {"six": SIX_COEF, "one": ONE_COEF}[name]
    tf = np.polynomial.polynomial.polyval(w, r["friction_torque_coefficients_si"])
    assert np.allclose(tf, np.polynomial.polynomial.polyval(w, coef), rtol=0.10)
    # what it used and assumed, recorded and printed
    used = r["used"]
    assert "assumed" in used["intake_pressure"] and used["intake_pressure_pa"] == P_IM
    assert "assumed" in used["kappa_source"] and used["gap_end_from"] == "given (--gap-end-deg)"
    assert used["firing_revolution"].startswith("not needed" if name == "six" else "from the speed")
    assert r["n_windows"] >= 3 * r["n_parameters"] and r["inertia_sigma_kg_m2"] > 0
    assert r["rms_residual_nm"] > 0 and len(r["speed_range_rpm"]) == 2
    for s in ("inertia", "windows", "RPM", "rms residual", "assumed", "intake_pressure", "kappa"):
        assert s in printed
    # the wheel: learned from the run-down (a perfect wheel here: nothing to correct)
    wheel = doc["identified"]["wheel"]
    for k in ("teeth", "missing", "gap_end_deg", "tooth_offsets_deg", "sigma_deg", "unidentified_orders",
              "quality"):
        assert k in wheel
    assert wheel["gap_end_deg"] == GAP_END and len(wheel["tooth_offsets_deg"]) == 60
    assert max(abs(x) for x in wheel["tooth_offsets_deg"]) < 0.01
    # vsensor check accepts the written file
    assert main(["check", str(out)]) == 0


def test_learned_wheel_corrects_the_inertia(tmp_path, capsys):
    """Tooth errors bias the unfired J badly; learning them from the run-down removes it."""
    rng = np.random.default_rng(1)
    offs = np.zeros(60)
    offs[:58] = rng.normal(0.0, 0.05, 58)
    offs[0] += 0.3
    offs[57] -= 0.2
    spec = _true_spec(ONE, ONE_TRUE)
    eng, csv = _write(tmp_path, "worn", ONE, simulate(spec, ONE_COEF, 2500.0, 600.0, tooth_offsets=offs))
    rec = {"engine": eng, "csv": csv}
    plain, learned = tmp_path / "plain.json", tmp_path / "learned.json"
    assert _identify(rec, plain, "--gap-end-deg", str(GAP_END), "--no-learn-wheel", "-q") == 0
    assert _identify(rec, learned, "--gap-end-deg", str(GAP_END), "-q") == 0
    j_plain = json.loads(plain.read_text())["identified"]["rundown"]["inertia_kg_m2"]
    doc = json.loads(learned.read_text())
    j_learned = doc["identified"]["rundown"]["inertia_kg_m2"]
    assert j_plain < 0.95 * spec.rotating_inertia  # measured −9.0 %
    assert j_learned == pytest.approx(spec.rotating_inertia, rel=0.05)  # measured −0.6 %
    assert "wheel" not in json.loads(plain.read_text())["identified"] or \
        "tooth_offsets_deg" not in json.loads(plain.read_text())["identified"]["wheel"]
    w = learned_wheel(load_engine(learned))
    true = offs[:58] - offs[:58].mean()
    err = np.sqrt(np.mean((np.asarray(w["tooth_offsets_deg"][:58]) - true) ** 2))
    assert err < 0.5 * np.sqrt(np.mean(true**2))
    assert "learned from this record" in doc["identified"]["rundown"]["used"]["tooth_offsets"]


def test_the_gap_can_come_from_the_engine_file(one, tmp_path, capsys):
    eng = tmp_path / "with_gap.json"
    eng.write_text(json.dumps({**ONE, "identified": {"wheel": {"teeth": 60, "missing": 2,
                                                                "gap_end_deg": GAP_END}}}))
    out = tmp_path / "out.toml"
    assert main(["identify", str(one["csv"]), "--format", "edges", "--engine", str(eng), "--rundown",
                 "-o", str(out), "-q", "--intake-pressure", "98000"]) == 0
    ef = load_engine(out)  # TOML written and read back
    used = ef.data["identified"]["rundown"]["used"]
    assert "identified before" in used["gap_end_from"] and used["intake_pressure"].startswith("given")
    assert used["intake_pressure_pa"] == 98000.0
    assert learned_wheel(ef) is not None


def test_without_the_gap_it_refuses(one, tmp_path, capsys):
    out = tmp_path / "x.json"
    assert _identify(one, out) == 2
    err = capsys.readouterr().err
    assert "gap" in err and str(one["csv"]) in err and "--gap-end-deg" in err
    assert not out.exists()


def test_a_too_short_record_is_refused(one, tmp_path, capsys):
    spec = _true_spec(ONE, ONE_TRUE)
    eng, csv = _write(tmp_path, "short", ONE, simulate(spec, ONE_COEF, 2500.0, 2350.0))
    out = tmp_path / "x.json"
    assert _identify({"engine": eng, "csv": csv}, out, "--gap-end-deg", str(GAP_END)) == 2
    err = capsys.readouterr().err.strip()
    assert str(csv) in err and "edge_time" in err and ("too few" in err or "spans only" in err)
    assert len(err.splitlines()) == 1 and not out.exists()


def test_never_over_an_input_or_an_existing_output(one, tmp_path, capsys):
    before = one["csv"].read_bytes()
    assert _identify(one, one["csv"], "--gap-end-deg", str(GAP_END), "--force") == 2
    assert "input file" in capsys.readouterr().err
    assert _identify(one, one["engine"], "--gap-end-deg", str(GAP_END), "--force") == 2
    assert one["csv"].read_bytes() == before
    out = tmp_path / "exists.json"
    out.write_text("{}")
    assert _identify(one, out, "--gap-end-deg", str(GAP_END), "-q") == 2
    assert "already exists" in capsys.readouterr().err and out.read_text() == "{}"


def test_refused_reference_fit_exits_2(one, tmp_path, capsys):
    """The old path stays: --friction-ref outside the run-down's speeds is refused by the library."""
    out = tmp_path / "x.json"
    assert _identify(one, out, "--friction-ref", "9000,1.0") == 2
    assert "outside the run-down" in capsys.readouterr().err
    assert _identify(one, out, "--inertia", "0.08", "-q") == 0
    doc = json.loads(out.read_text())
    assert "inertia" in doc["identified"]["rundown"]["used"]["reference"]
    assert doc["total_inertia"] == 0.08  # the engine file had none: the given one is written


def test_estimate_accepts_the_identified_engine(one, tmp_path, capsys):
    out = tmp_path / "identified.json"
    assert _identify(one, out, "--gap-end-deg", str(GAP_END), "-q") == 0
    # a record of the same engine at about 1500 RPM (a prescribed motion, slowest at firing TDC):
    # imported with the identified gap, estimated with the identified engine and wheel
    t = np.linspace(0.0, 0.5, 200001)
    lin = math.radians(-200.0) + 157.08 * t
    edges, _ = tooth_times(PickupModel(kind="conditioned", gap_end_deg=GAP_END), t, lin - 0.1 * np.sin(lin / 2))
    csv = tmp_path / "teeth.csv"
    np.savetxt(csv, edges, header="edge_time", comments="", fmt="%.9f")
    bench = tmp_path / "teeth.npz"
    assert main(["import", str(csv), "--engine", str(out), "-o", str(bench), "-q"]) == 0
    assert main(["check", str(bench)]) == 0
    est = tmp_path / "teeth.est.npz"
    assert main(["estimate", str(bench), "-o", str(est), "--engine", str(out), "-q"]) == 0
    with np.load(est, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
    assert meta["wheel"] == "inductive"


def test_motored_needs_no_inertia_and_learns_the_wheel(tmp_path, capsys):
    """--motored on an engine file without inertia: the gap's place and the exponent, the
    wheel learned from the record's 25 revolutions, and the output still without inertia."""
    spec = _true_spec(ONE, ONE_TRUE)
    t = np.arange(0.0, 1.0, 1e-6)
    lin = math.radians(-200.0) + 157.08 * t
    theta = lin - 0.02 * np.sin(lin / 2)  # rad, 0 = firing TDC of cylinder 1
    ts, volts = pickup_voltage(PickupModel(kind="conditioned", gap_end_deg=GAP_END), t, theta, fs=100e3, seed=2)
    th_s = np.interp(ts, t, theta)
    phi = np.mod(th_s + 2 * math.pi, 4 * math.pi) - 2 * math.pi
    vb = cylinder_volume(-math.pi, spec)
    p = np.where(np.abs(phi) <= math.pi, 1e5 * (vb / cylinder_volume(phi, spec)) ** 1.33, 1e5)
    raw = tmp_path / "motored.csv"
    with open(raw, "w") as fh:
        fh.write("time,pickup,p_cyl\n")
        np.savetxt(fh, np.column_stack([ts, volts, p]), delimiter=",", fmt="%.8g")
    eng = tmp_path / "one.toml"
    eng.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in ONE.items()) + "\n")
    out = tmp_path / "motored_id.json"
    assert main(["identify", str(raw), "--engine", str(eng), "--motored", "--pressure", "p_cyl", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert "total_inertia" not in doc and "flywheel_inertia" not in doc and "no inertia yet" in printed
    wheel = doc["identified"]["wheel"]
    assert wheel["gap_end_deg"] == pytest.approx(GAP_END, abs=0.5)
    assert doc["identified"]["motored"]["polytropic_exponent"] == pytest.approx(1.33, abs=0.05)
    assert len(wheel["tooth_offsets_deg"]) == 60 and "one record" in wheel["learned"]
    assert "rms residual" in printed and "used:" in printed
