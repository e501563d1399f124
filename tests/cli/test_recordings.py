"""Own recordings end to end (issue 10): a single-cylinder engine that is not the DC13 —
a raw pickup text file (with a pressure voltage), a tooth-edge-time CSV and an MDF4 file —
each goes through ``vsensor import``, ``vsensor check`` and ``vsensor estimate`` with the
optical disk absent, no cam, no manifold pressures, brake torque or temperatures, and an
engine file that gives only geometry and inertia (no DC13 value used unless asked for).

The engine motion is the rigid crank train's energy balance, exact for a stationary
cycle: ½ J(θ) ω² = ∫ (T_gas − T_fric − T_load) dθ + C, with T_load set so that the cycle
closes, T_gas from a firing pressure (the transducer-free pressure model with an IMEP
target) and the engine file's own friction; the pickup voltage is the test cell's
conditioned-pulse model (with the quarter-height tooth after the gap) sampled at 100 kHz.
Not the test cell's driveline (untouched).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.io.bench import load_bench
from vsensor.io.engine import engine_from_dict, load_engine_file
from vsensor.io.estimate import load_estimate
from vsensor.models.pressure import model_pressures
from vsensor.models.torques import friction_torque, gas_torque_cylinder, inertia
from vsensor.testcell.pickup import PickupModel, pickup_voltage

ENGINE = {"name": "single-cylinder test engine", "n_cyl": 1, "bore": 0.068, "stroke": 0.054,
          "conrod_length": 0.085, "compression_ratio": 9.0, "total_inertia": 0.08}
GAP_END = 57.0  # deg
RPM = 1500.0
IMEP = 8e5  # Pa
FS = 100e3


def motored(grid_deg, spec, n=1.33, k=0.05):
    """A motored trace with a constant relative loss rate k [1/rad] (blow-by-like): the
    shape ``fit_motored(loss_model="constant")`` describes exactly (peak before TDC)."""
    from vsensor.models.kinematics import cylinder_volume

    phi = np.mod(np.asarray(grid_deg) + 360.0, 720.0) - 360.0
    vb = cylinder_volume(-math.pi, spec)
    v = cylinder_volume(np.radians(phi), spec)
    return np.where(np.abs(phi) < 180.0, 1e5 * (vb / v) ** n * np.exp(-k * np.radians(phi + 180.0)), 1e5)


def simulate(spec, imep_target=IMEP, n_cycles=8, rpm=RPM, th0_deg=-300.0, pfun=None):
    """(t, theta) dense, pressure p(theta) [Pa] of the single cylinder, speed [rad/s]."""
    step = 0.02
    th_deg = np.arange(th0_deg, th0_deg + 720.0 * (n_cycles + 1), step)
    grid = np.arange(0.0, 720.0, step)
    if pfun is None:
        p_cycle, _ = model_pressures(grid, spec, 1e5, 1.05e5, imep_target=imep_target)
    else:
        p_cycle = pfun(grid, spec)[None, :]
    p = np.interp(np.mod(th_deg, 720.0), grid, p_cycle[0], period=720.0)
    th = np.radians(th_deg)
    t_gas = gas_torque_cylinder(p, th, spec)
    t_fric = float(friction_torque(rpm, 90.0, spec))
    t_load = float(np.mean(gas_torque_cylinder(p_cycle[0], np.radians(grid), spec))) - t_fric
    work = np.concatenate([[0.0], np.cumsum(0.5 * (t_gas[1:] + t_gas[:-1]) - t_fric - t_load)
                           * math.radians(step)])
    j = inertia(th, spec)
    w0 = rpm * math.pi / 30
    c = 0.5 * float(np.mean(j)) * w0**2 - float(np.mean(work))
    for _ in range(20):  # mean speed = rpm
        omega = np.sqrt(2 * (work + c) / j)
        t = np.concatenate([[0.0], np.cumsum(2 * math.radians(step) / (omega[1:] + omega[:-1]))])
        c *= (w0 / ((th[-1] - th[0]) / t[-1])) ** 2
    return t, th, p, omega


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    eng = d / "engine.toml"
    eng.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in ENGINE.items()) + "\n")
    spec = load_engine_file(eng).spec
    t, th, p, omega = simulate(spec)
    m = PickupModel(kind="conditioned", gap_end_deg=GAP_END, weak_factor=0.25, noise_v=0.02)
    ts, v = pickup_voltage(m, t, th, FS, seed=3)
    p_s = np.interp(ts, t, p)
    pv = (p_s - 1e5 + 0.4e5) / 1e6  # 10 bar/V with an unknown charge-amplifier offset
    raw = d / "run.tsv"
    with open(raw, "w") as fh:
        fh.write("# 100 kHz logger, single-cylinder engine\ntime\tpickup\tp_cyl\ns\tV\tV\n")
        np.savetxt(fh, np.column_stack([ts, v, pv]), delimiter="\t", fmt="%.7f")
    from vsensor.testcell.pickup import tooth_times

    edges, _ = tooth_times(m, t, th)
    csv = d / "teeth.csv"
    np.savetxt(csv, edges, header="edge_time", comments="", fmt="%.9f")
    return {"dir": d, "engine": eng, "raw": raw, "csv": csv, "ts": ts, "v": v, "pv": pv,
            "spec": spec, "omega": omega}


def _estimate(tmp, bench_path, *extra):
    out = tmp / (bench_path.stem + ".est.npz")
    assert main(["estimate", str(bench_path), "-o", str(out), "-q", *extra]) == 0
    return load_estimate(out) if callable(load_estimate) else out


def _imep_of(est_path):
    import numpy as _np
    with _np.load(est_path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
    return meta


def test_engine_file_defaults_nothing_from_dc13(recording, capsys):
    ef = load_engine_file(recording["engine"])
    assert ef.preset is None and "auxiliaries" in ef.defaulted and "friction" in ef.defaulted
    assert ef.spec.n_cyl == 1 and ef.spec.auxiliaries.fuel_pump_mean_torque == 0.0
    with pytest.raises(Exception, match="must give bore"):
        engine_from_dict({"n_cyl": 1})
    assert engine_from_dict({"preset": "dc13"}).spec.bore == 0.13  # only when asked for
    assert main(["check", str(recording["engine"])]) == 0
    out = capsys.readouterr().out
    assert "auxiliaries: none" in out and "friction" in out


@pytest.mark.parametrize("kind", ["raw", "csv"])
def test_import_check_estimate(recording, tmp_path, capsys, kind):
    bench_path = tmp_path / f"{kind}.npz"
    args = ["import", str(recording[kind]), "--engine", str(recording["engine"]), "-o", str(bench_path),
            "--gap-end-deg", str(GAP_END), "-q"]
    if kind == "raw":
        args += ["--pressure", "p_cyl:1", "--gain", "1e6"]
    assert main(args) == 0
    assert main(args) == 2  # never over an existing file without --force
    assert "already exists" in capsys.readouterr().err
    b = load_bench(bench_path)
    assert b.optical_edge_times.size == 0 and b.cam_pulse_times.size == 0
    assert b.intake_pressure.size == 0 and b.brake_torque.size == 0
    assert b.rpm == pytest.approx(RPM, rel=0.01)
    assert b.meta["sensors"]["inductive"]["phase_from"] == ("pressure" if kind == "raw" else "speed")
    assert b.meta["engine"]["auxiliaries"]["camshaft_mean_torque"] == 0.0
    assert main(["check", str(bench_path)]) == 0
    out = capsys.readouterr().out
    assert "not recorded: optical_edge_times" in out and "auxiliaries: none" in out
    est = tmp_path / f"{kind}.est.npz"
    # the thesis's chain, asked for (the default is the combustion fit on every engine)
    assert main(["estimate", str(bench_path), "-o", str(est), "-q", "--method", "rts", "--debias"]) == 0
    with np.load(est, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
    assert meta["wheel"] == "inductive"
    assert "brake_torque" in meta["assumed_channels"] and "intake_pressure" in meta["assumed_channels"]
    if kind == "raw":
        assert meta["others"] == "measured" and meta["reference_cylinder"] == 1
        assert "torque balance" in meta["assumed_channels"]["brake_torque"]
    else:
        assert meta["others"] == "model" and meta["reference_cylinder"] is None
    summ = meta.get("summary") or {}
    imep = summ.get("1", {}).get("imep_pa") if isinstance(summ, dict) else None
    if imep is not None:
        assert math.isfinite(imep) and 0.5 * IMEP < imep < 1.5 * IMEP
    # the torque comparison runs on the production wheel alone and prints valid JSON
    assert main(["torque", str(bench_path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["wheel"] == "inductive" and isinstance(rep["null_reasons"], dict)


def test_mdf4_import(recording, tmp_path, capsys):
    asammdf = pytest.importorskip("asammdf")
    path = tmp_path / "run.mf4"
    mdf = asammdf.MDF(version="4.10")
    mdf.append([asammdf.Signal(recording["v"].astype(np.float32), recording["ts"], name="Crank_V", unit="V"),
                asammdf.Signal(recording["pv"].astype(np.float32), recording["ts"], name="P1_V", unit="V")])
    mdf.save(path, overwrite=True)
    mdf.close()
    cmap = tmp_path / "map.toml"
    cmap.write_text('pickup = "Crank_V"\npickup_kind = "pulse"\n[pressure]\n1 = "P1_V"\n')
    bench_path = tmp_path / "mdf.npz"
    assert main(["import", str(path), "--map", str(cmap), "--engine", str(recording["engine"]),
                 "-o", str(bench_path), "--gap-end-deg", str(GAP_END), "--gain", "1e6", "-q"]) == 0
    assert main(["check", str(bench_path)]) == 0
    est = tmp_path / "mdf.est.npz"
    assert main(["estimate", str(bench_path), "-o", str(est), "-q", "--method", "rts", "--reference-cylinder", "1"]) == 0
    assert main(["estimate", str(bench_path), "-o", str(tmp_path / "x.npz"), "-q",
                 "--reference-cylinder", "6"]) == 2
    assert "reference-cylinder 6" in capsys.readouterr().err


def test_identify_motored_gives_the_gap(recording, tmp_path, capsys):
    spec = recording["spec"]
    t, th, p, _ = simulate(spec, n_cycles=5, pfun=motored)
    m = PickupModel(kind="conditioned", gap_end_deg=GAP_END)
    ts, v = pickup_voltage(m, t, th, FS, seed=4)
    f = tmp_path / "motored.csv"
    with open(f, "w") as fh:
        fh.write("time,pickup,p_cyl\n")
        np.savetxt(fh, np.column_stack([ts, v, np.interp(ts, t, p)]), delimiter=",", fmt="%.8g")
    out = tmp_path / "engine_identified.json"
    assert main(["identify", str(f), "--engine", str(recording["engine"]), "-o", str(out), "--motored",
                 "--pressure", "p_cyl", "-q"]) == 0
    ident = json.loads(out.read_text())["identified"]
    # the fit (wall-heat loss shapes) on the constant-loss trace: TDC within a few 0.01 deg
    assert ident["wheel"]["gap_end_deg"] == pytest.approx(GAP_END, abs=0.1)
    assert ident["motored"]["polytropic_exponent"] == pytest.approx(1.33, abs=0.05)
    assert main(["identify", str(f), "--engine", str(recording["engine"]), "-o", str(recording["engine"]),
                 "--motored", "--pressure", "p_cyl", "-q"]) == 2  # never over the input
    # the identified gap is used by import when --gap-end-deg is not given
    b = tmp_path / "from_identified.npz"
    assert main(["import", str(recording["raw"]), "--engine", str(out), "-o", str(b), "--pressure", "p_cyl",
                 "--gain", "1e6", "-q"]) == 0
    assert load_bench(b).meta["sensors"]["inductive"]["gap_end_deg"] == pytest.approx(GAP_END, abs=0.3)


def test_check_skips_truth_files(tmp_path, capsys):
    f = tmp_path / "wp.truth.npz"
    f.write_bytes(b"")
    assert main(["check", str(f)]) == 0
    assert "skipped" in capsys.readouterr().out
