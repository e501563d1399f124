"""The one write rule of every command that writes (``vsensor.io.atomic.plan_outputs``):
never over an input or an input's truth file (even with ``--force``), never over an
existing file without ``--force``, never over a file another program created while the
command ran (even with ``--force``), atomic (no temporary file left), and nothing left
behind when it refuses. One test per command and per rule, on 3-cycle records (seconds)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.io import atomic
from vsensor.io.bench import load_bench, load_truth
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import write_raw_recording

sys.path.insert(0, str(Path(__file__).parents[1]))
from builders import simulate_rundown  # noqa: E402

ONE = {"name": "single", "n_cyl": 1, "bore": 0.068, "stroke": 0.054, "conrod_length": 0.085,
       "compression_ratio": 9.0}
GAP_END = 57.0


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Inputs of every writing command: two 3-cycle DC13 points with truth files, a user's
    engine file, a raw logger file of that engine, and an engine-off run-down's edge CSV."""
    d = tmp_path_factory.mktemp("world")
    for name, rpm in (("a", 1200), ("b", 1500)):
        assert main(["simulate", "--rpm", str(rpm), "--load", "0.5", "--cycles", "3", "-o", str(d / f"{name}.npz")]) == 0
    eng = d / "engine.json"
    eng.write_text(json.dumps({**ONE, "total_inertia": 0.08, "notes": "the user's own notes"}))
    assert main(["simulate", "--engine", str(eng), "--rpm", "2500", "--load", "0.5", "--cycles", "3",
                 "-o", str(d / "one.npz")]) == 0
    info = write_raw_recording(load_bench(d / "one.npz"), load_truth(d / "one.npz"), d / "raw.txt")
    spec_true = __import__("vsensor.io.engine", fromlist=["load_engine"]).load_engine(
        {**ONE, "total_inertia": 0.08}).spec
    edges = simulate_rundown(spec_true, (0.5, 0.003, 1e-5), 2500.0, 1500.0, Wheel("60-2", 60, 2, GAP_END),
                             margin_deg=1.0)[0]
    rundown = d / "rundown.csv"
    np.savetxt(rundown, edges, header="edge_time", comments="", fmt="%.9f")
    geom = d / "geometry.toml"
    geom.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in ONE.items()) + "\n")
    return {"dir": d, "a": d / "a.npz", "b": d / "b.npz", "engine": eng, "one": d / "one.npz", "raw": d / "raw.txt", "info": info,
            "rundown": rundown, "geometry": geom}


def _argv(cmd, w, out):
    """The command line of ``cmd`` writing ``out``."""
    if cmd == "estimate":
        return ["estimate", str(w["a"]), "-o", str(out), "-q"]
    if cmd == "estimate-dir":
        return ["estimate", str(w["dir"] / "[ab].npz"), "-o", str(out), "--workers", "1", "-q"]
    if cmd == "batch":
        return ["batch", str(w["a"]), str(w["b"]), "-o", str(out), "--workers", "1", "--no-per-cycle", "-q"]
    if cmd == "calibrate":
        return ["calibrate", str(w["a"]), str(w["b"]), "-o", str(out), "--params", "stiffness_scale",
                "--no-learn-wheel", "-q"]
    if cmd == "simulate":
        return ["simulate", "--engine", str(w["engine"]), "--rpm", "2000", "--load", "0.5", "--cycles", "3",
                "-o", str(out)]
    if cmd == "simulate-save-engine":
        return ["simulate", "--engine", str(w["engine"]), "--rpm", "2000", "--load", "0.5", "--cycles", "3",
                "-o", str(Path(out).parent / "sim_point.npz"), "--save-engine", str(out)]
    if cmd == "simulate-raw-pickup":
        return ["simulate", "--engine", str(w["engine"]), "--rpm", "2000", "--load", "0.5", "--cycles", "3",
                "-o", str(Path(out).parent / "sim_raw.npz"), "--raw-pickup", str(out)]
    if cmd == "import":
        i = w["info"]
        engine = out if Path(out).name == "one.npz" else w["engine"]  # a bench file's engine, as the input
        return ["import", str(w["raw"]), "--engine", str(engine), "--wheel", i["wheel"],
                "--gap-end-deg", str(i["gap_end_deg"]), "--gain", str(i["gain"]),
                *[a for c in i["columns"][2:] for a in ("--pressure", f"{c}:{c[1:]}")], "-o", str(out), "-q"]
    if cmd == "identify":
        return ["identify", str(w["rundown"]), "--format", "edges", "--engine", str(w["geometry"]), "--rundown",
                "--inertia", "0.08", "--gap-end-deg", str(GAP_END), "-o", str(out), "-q"]
    raise AssertionError(cmd)


#: The module whose ``plan_outputs`` each command calls (patched to simulate another program).
MODULE = {"estimate": "vsensor.cli.estimate", "estimate-dir": "vsensor.cli.batch", "batch": "vsensor.cli.batch",
          "calibrate": "vsensor.cli.calibrate", "simulate": "vsensor.cli.testcell",
          "simulate-save-engine": "vsensor.cli.testcell", "simulate-raw-pickup": "vsensor.cli.testcell",
          "import": "vsensor.cli.recordings",
          "identify": "vsensor.cli.recordings"}
#: A fresh output name of each command.
NAME = {"estimate": "out.npz", "estimate-dir": "out.csv", "batch": "out.csv", "calibrate": "out.json",
        "simulate": "out.npz", "simulate-save-engine": "out.json", "simulate-raw-pickup": "raw.txt", "import": "out.npz", "identify": "out.json"}
#: An input each command reads (what -o must never name, even with --force).
INPUT = {"estimate": "a", "estimate-dir": "a", "batch": "b", "calibrate": "a",
         "simulate-save-engine": "engine", "simulate-raw-pickup": "engine", "import": "one", "identify": "rundown"}
COMMANDS = list(MODULE)
READS_BENCH = ["estimate", "estimate-dir", "batch", "calibrate"]


def _snapshot(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


@pytest.mark.parametrize("cmd", list(INPUT))  # simulate's -o is NAME.npz: its inputs meet the other outputs
def test_never_over_an_input_even_with_force(cmd, world, capsys):
    target = world[INPUT[cmd]]
    before = _snapshot(world["dir"])
    assert main(_argv(cmd, world, target) + ["--force"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert _snapshot(world["dir"]) == before  # the input as it was, nothing else written


@pytest.mark.parametrize("cmd", READS_BENCH)
def test_never_over_an_inputs_truth_file_even_with_force(cmd, world, capsys):
    truth = world["dir"] / "a.truth.npz" if cmd != "batch" else world["dir"] / "b.truth.npz"
    before = _snapshot(world["dir"])
    assert main(_argv(cmd, world, truth) + ["--force"]) == 2
    assert _snapshot(world["dir"]) == before
    if cmd in ("estimate", "calibrate"):
        assert "input file" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", COMMANDS)
def test_never_over_an_existing_file_without_force(cmd, world, tmp_path, capsys):
    out = tmp_path / NAME[cmd]
    out.write_bytes(b"someone else's file")
    assert main(_argv(cmd, world, out)) == 2
    err = capsys.readouterr().err
    assert "--force" in err and err.count("\n") == 1
    assert out.read_bytes() == b"someone else's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # nothing else written


@pytest.mark.parametrize("cmd", COMMANDS)
def test_never_over_a_file_created_meanwhile_even_with_force(cmd, world, tmp_path, monkeypatch, capsys):
    """Another program writes the output after the command checked it: the command refuses
    at its final step, leaves that file as it is and nothing of its own behind."""
    module = __import__(MODULE[cmd], fromlist=["plan_outputs"])
    out = tmp_path / NAME[cmd]
    real = atomic.plan_outputs

    def plan_then_other_program(outputs, *a, **kw):
        plan = real(outputs, *a, **kw)
        out.write_bytes(b"written meanwhile")
        return plan

    monkeypatch.setattr(module, "plan_outputs", plan_then_other_program)
    assert main(_argv(cmd, world, out) + ["--force"]) == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]  # after any progress bar: the one error line
    assert "error:" in last and "already exists" in last, err
    assert out.read_bytes() == b"written meanwhile"
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == [out.name], left  # no temp file, no bench/truth file of a refused simulate


@pytest.mark.parametrize("cmd", ["estimate", "batch", "simulate-save-engine"])
def test_force_replaces_an_unchanged_file_with_normal_permissions(cmd, world, tmp_path, capsys):
    out = tmp_path / NAME[cmd]
    out.write_bytes(b"old")
    os.chmod(out, 0o600)
    assert main(_argv(cmd, world, out) + ["--force"]) == 0
    assert out.read_bytes() != b"old"
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == 0o666 & ~umask  # as every other output (0644 under umask 022)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_refused_simulate_leaves_no_bench_truth_or_engine_file(world, tmp_path, capsys):
    """The raw pickup file exists (no --force): refused before anything is simulated."""
    raw = tmp_path / "raw.txt"
    raw.write_text("mine")
    argv = ["simulate", "--engine", str(world["engine"]), "--rpm", "2000", "--load", "0.5", "--cycles", "3",
            "-o", str(tmp_path / "p.npz"), "--save-engine", str(tmp_path / "e.json"), "--raw-pickup", str(raw)]
    assert main(argv) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw.txt"] and raw.read_text() == "mine"


def test_the_summary_is_written_with_the_mode_of_other_outputs(world, tmp_path):
    out = tmp_path / "s.csv"
    assert main(_argv("batch", world, out)) == 0
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == 0o666 & ~umask


# ----------------------------------------------------------------------------- the rule itself
def test_plan_refuses_a_file_changed_meanwhile(tmp_path):
    out = tmp_path / "x.json"
    out.write_text("{}")
    plan = atomic.plan_outputs([out], force=True)
    out.write_text('{"changed": 1}')  # another program rewrote it after the check
    with pytest.raises(FileExistsError, match="changed by another program"):
        atomic.save_json(out, {"a": 1}, overwrite=plan)
    assert out.read_text() == '{"changed": 1}'
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_plan_refuses_inputs_through_links_and_outputs_named_twice(tmp_path):
    src = tmp_path / "a.npz"
    src.write_bytes(b"x")
    (tmp_path / "link.npz").symlink_to(src)
    os.link(src, tmp_path / "hard.npz")
    for out in ("link.npz", "hard.npz", "a.truth.npz"):
        with pytest.raises(atomic.VsensorError, match="input file"):
            atomic.plan_outputs([tmp_path / out], inputs=[src], force=True)
    with pytest.raises(atomic.VsensorError, match="named twice"):
        atomic.plan_outputs([tmp_path / "o.json", tmp_path / "o.json"])
    # a link loop among the inputs is no reason to refuse another output
    (tmp_path / "l1.npz").symlink_to(tmp_path / "l2.npz")
    (tmp_path / "l2.npz").symlink_to(tmp_path / "l1.npz")
    plan = atomic.plan_outputs([tmp_path / "s.csv"], inputs=[tmp_path / "l1.npz", src])
    assert not plan.existed(tmp_path / "s.csv")


# ----------------------------------------------------------------------------- many recordings, score
def _rows(path):
    import csv

    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_estimate_dir_honours_the_options_and_a_bad_file_costs_no_rows(world, tmp_path, capsys):
    d = tmp_path / "recs"
    d.mkdir()
    for name in ("a", "b"):
        os.symlink(world[name], d / f"{name}.npz")
    (d / "l1.npz").symlink_to(d / "l2.npz")  # a symbolic link loop among the good files
    (d / "l2.npz").symlink_to(d / "l1.npz")
    out = tmp_path / "s.csv"
    assert main(["estimate", str(d), "-o", str(out), "--cylinder", "2,5", "--workers", "1", "-q"]) == 1
    rows = _rows(out)
    ok = [r for r in rows if r["status"] == "ok"]
    assert sorted({(Path(r["file"]).name, r["cylinder"]) for r in ok}) == \
        [("a.npz", "2"), ("a.npz", "5"), ("b.npz", "2"), ("b.npz", "5")]
    assert all("per-cycle skipped" in r["quality"] and "4 complete cycles" in r["quality"] for r in ok)  # 3 cycles
    failed = [r for r in rows if r["status"] == "failed"]
    assert sorted(Path(r["file"]).name for r in failed) == ["l1.npz", "l2.npz"]
    assert all("symbolic link loop" in r["error"] for r in failed)
    # a reference cylinder without a transducer: that file's error, never ignored
    out2 = tmp_path / "s2.csv"
    assert main(["batch", str(world["a"]), "-o", str(out2), "--reference-cylinder", "3", "--method", "rts",
                 "--workers", "1", "-q"]) == 1
    assert "--reference-cylinder 3" in _rows(out2)[0]["error"]
    # an engine no engine can be: refused before any file is estimated
    bad = tmp_path / "bore10.json"
    bad.write_text(json.dumps({"n_cyl": 6, "bore": 10.0, "stroke": 0.16, "conrod_length": 0.255,
                               "compression_ratio": 17.0, "total_inertia": 1e9}))
    capsys.readouterr()
    assert main(["estimate", str(d), "-o", str(tmp_path / "s3.csv"), "--engine", str(bad), "-q"]) == 2
    assert "bore" in capsys.readouterr().err and not (tmp_path / "s3.csv").exists()
    assert main(["estimate", str(d), "-o", str(tmp_path / "s4.csv"), "--engine", str(tmp_path / "none.json")]) == 2
    assert "engine file not found" in capsys.readouterr().err


@pytest.mark.parametrize("opt", [["--workers", "0"], ["--workers", "-3"], ["--scheduler", "tcp://::::"],
                                 ["--scheduler", "garbage"], ["--cylinder", "99"]])
def test_bad_parallel_options_are_one_line_refusals(world, tmp_path, capsys, opt):
    for cmd in (["batch", str(world["a"])], ["estimate", str(world["dir"] / "[ab].npz")]):
        assert main([*cmd, "-o", str(tmp_path / "s.csv"), *opt, "-q"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("vsensor ") and "internal" not in err, err
    assert not (tmp_path / "s.csv").exists()


def test_score_refuses_an_estimate_of_another_bench_file(world, tmp_path, capsys):
    est = tmp_path / "a_est.npz"
    assert main(["estimate", str(world["a"]), "-o", str(est), "--cylinder", "1", "-q"]) == 0
    capsys.readouterr()
    assert main(["score", str(world["b"]), str(est)]) == 2
    err = capsys.readouterr().err
    assert "not from" in err and "--any-source" in err and err.count("\n") == 1
    assert main(["score", str(world["b"]), str(est), "--any-source", "--json"]) == 0
    assert main(["score", str(world["a"]), str(est), "--json"]) == 0


def test_identify_refuses_a_negative_inertia(world, tmp_path, capsys):
    out = tmp_path / "id.json"
    argv = _argv("identify", world, out)
    argv[argv.index("--inertia") + 1] = "-1"
    assert main(argv) == 2
    assert "--inertia must be a finite number > 0" in capsys.readouterr().err and not out.exists()
    argv[argv.index("--inertia") + 1] = "nan"
    assert main(argv) == 2 and "finite" in capsys.readouterr().err


def test_a_truncated_mdf4_prints_only_our_line(tmp_path):
    import subprocess

    asammdf = pytest.importorskip("asammdf")
    t = np.arange(0.0, 0.02, 1e-5)
    full = tmp_path / "r.mf4"
    m = asammdf.MDF(version="4.10")
    m.append([asammdf.Signal(np.sin(2 * np.pi * 600 * t).astype(np.float32), t, name="Crank", unit="V")])
    m.save(full, overwrite=True)
    m.close()
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(full.read_bytes()[:3000])
    (tmp_path / "map.toml").write_text('pickup = "Crank"\n')
    (tmp_path / "e.json").write_text('{"preset": "dc13"}')
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    r = subprocess.run([sys.executable, "-m", "vsensor", "import", str(cut), "--map", str(tmp_path / "map.toml"),
                        "--engine", str(tmp_path / "e.json"), "-o", str(tmp_path / "o.npz")],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "not a readable MDF file" in r.stderr, r.stderr
