"""``vsensor check`` and ``vsensor simulate`` (vsensor/commands/testcell.py)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.cli.testcell import parse_load
from vsensor.io.bench import load_bench, load_truth, save_working_point
from vsensor.errors import VsensorError

from builders import bench_content, make_bench, make_truth, write_npz


@pytest.fixture
def good(tmp_path):
    b = make_bench(n_cycles=3)  # check refuses fewer than 3 cycles (issue 11)
    bp, _ = save_working_point(b, make_truth(b), tmp_path / "good")
    return bp


def _bad_files(tmp_path):
    """One file per kind of bad input: (path, words the error must contain)."""
    arrays, meta = bench_content(make_bench())
    out = []

    def variant(name, words, mutate=None, meta_mutate=None):
        a = dict(arrays)
        m = {**meta, "setpoint": dict(meta["setpoint"])}
        if mutate:
            mutate(a)
        if meta_mutate:
            meta_mutate(m)
        out.append((write_npz(tmp_path / name, a, m), words))

    variant("missing.npz", ["cam_pulse_times", "missing"], lambda a: a.pop("cam_pulse_times"))
    variant("nonmono.npz", ["optical_edge_times", "not monotonic"],
            lambda a: a.__setitem__("optical_edge_times", a["optical_edge_times"][::-1].copy()))
    variant("dup.npz", ["inductive_edge_times", "duplicated"],
            lambda a: a.__setitem__("inductive_edge_times", np.repeat(a["inductive_edge_times"], 2)))
    variant("nan.npz", ["pressure_cyl6", "NaN"],
            lambda a: a.__setitem__("pressure_cyl6", np.where(np.arange(a["pressure_cyl6"].size) == 7, np.nan, a["pressure_cyl6"])))
    variant("inf.npz", ["intake_pressure", "Inf"],
            lambda a: a.__setitem__("intake_pressure", a["intake_pressure"] + np.inf))
    variant("length.npz", ["exhaust_pressure", "inconsistent length"],
            lambda a: a.__setitem__("exhaust_pressure", a["exhaust_pressure"][:-1]))
    variant("version.npz", ["meta", "unknown format_version"],
            meta_mutate=lambda m: m.__setitem__("format_version", "7.0"))
    good = tmp_path / "good_for_cut.npz"
    write_npz(good, arrays, meta)
    cut = tmp_path / "truncated.npz"
    cut.write_bytes(good.read_bytes()[:5000])
    out.append((cut, ["truncated"]))
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    out.append((empty, ["empty file"]))
    out.append((tmp_path / "absent.npz", ["no such file"]))
    return out


def test_check_valid_file_prints_one_line(good, capsys):
    assert main(["check", str(good)]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "good.npz" in out and "1200 rpm" in out and "3 cycles" in out


def test_check_with_truth(good, capsys):
    assert main(["check", "--truth", str(good)]) == 0
    assert "truth ok (6 cylinders" in capsys.readouterr().out


def test_check_bad_files_give_clear_error(tmp_path, capsys):
    for path, words in _bad_files(tmp_path):
        assert main(["check", str(path)]) == 2, path
        cap = capsys.readouterr()
        assert cap.out == ""
        err = cap.err.strip()
        assert "\n" not in err and "Traceback" not in err, err
        assert err.startswith("vsensor check: error: ") and path.name in err, err
        for w in words:
            assert w.lower() in err.lower(), (w, err)


def test_check_many_files_reports_each(good, tmp_path, capsys):
    empty = tmp_path / "e.npz"
    empty.write_bytes(b"")
    assert main(["check", str(good), str(empty)]) == 2
    cap = capsys.readouterr()
    assert "good.npz" in cap.out and "e.npz" in cap.err


def test_check_subprocess_no_traceback(tmp_path, good):
    """The real console entry: exit status and stderr, as a user sees them."""
    bad = tmp_path / "bad.npz"
    bad.write_bytes(good.read_bytes()[:-100])
    r = subprocess.run([sys.executable, "-m", "vsensor.cli", "check", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "bad.npz" in r.stderr and "truncated" in r.stderr
    r = subprocess.run([sys.executable, "-m", "vsensor.cli", "check", str(good)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.count("\n") == 1, r.stderr


def test_parse_load():
    assert parse_load("0.5") == 0.5
    assert parse_load("50") == 0.5
    assert parse_load("1") == 1.0
    assert parse_load("100") == 1.0
    assert parse_load("0") == 0.0
    for bad in ("-0.1", "120", "nan", "half"):
        with pytest.raises(VsensorError):
            parse_load(bad)


def test_simulate_refuses_to_overwrite_before_simulating(good, monkeypatch, capsys):
    import vsensor.testcell as tc

    def never(*a, **k):  # the refusal must come before the slow simulation
        raise AssertionError("simulated although the output exists")

    monkeypatch.setattr(tc, "simulate_working_point", never, raising=False)
    before = good.read_bytes()
    rc = main(["simulate", "--rpm", "1200", "--load", "0.5", "--cycles", "3", "-o", str(good)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "refusing to overwrite" in err and "--force" in err and "good.npz" in err
    assert "Traceback" not in err
    assert good.read_bytes() == before
    # -o without .npz names the same file
    assert main(["simulate", "--rpm", "1200", "--load", "50", "-o", str(good.with_suffix(""))]) == 2


def test_simulate_refuses_when_only_truth_exists(tmp_path, monkeypatch, capsys):
    import vsensor.testcell as tc

    monkeypatch.setattr(tc, "simulate_working_point",
                        lambda *a, **k: pytest.fail("simulated"), raising=False)
    (tmp_path / "wp.truth.npz").write_bytes(b"x")
    assert main(["simulate", "--rpm", "800", "--load", "1", "-o", str(tmp_path / "wp.npz")]) == 2
    assert "wp.truth.npz" in capsys.readouterr().err


def test_simulate_force_writes_with_stub(good, monkeypatch, capsys):
    """--force overwrites; the handler passes rpm, load fraction, cycles and seed through."""
    import vsensor.testcell as tc

    calls = []

    def fake(rpm, load, n_cycles=50, seed=0, spec=None, progress=False):
        calls.append((rpm, load, n_cycles, seed))
        b = make_bench(rpm=rpm, load=load, n_cycles=n_cycles, seed=seed)
        return b, make_truth(b)

    monkeypatch.setattr(tc, "simulate_working_point", fake, raising=False)
    rc = main(["simulate", "--rpm", "800", "--load", "75", "--cycles", "3", "--seed", "4",
               "-o", str(good), "--force"])
    assert rc == 0, capsys.readouterr().err
    assert calls == [(800.0, 0.75, 3, 4)]
    assert "800 rpm, load 75 %, 3 cycles" in capsys.readouterr().out
    assert load_bench(good).n_cycles == 3 and load_truth(good).meta["format_version"] == "1.0"


def test_simulate_argument_errors(tmp_path, capsys):
    assert main(["simulate", "--rpm", "1200", "-o", str(tmp_path / "a.npz")]) == 2
    assert "--load" in capsys.readouterr().err
    assert main(["simulate", "--grid", "--rpm", "1200", "-o", str(tmp_path)]) == 2
    assert "--grid" in capsys.readouterr().err
    assert main(["simulate", "--rpm", "1200", "--load", "150", "-o", str(tmp_path / "a.npz")]) == 2
    assert "full load" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_simulate_grid_refuses_foreign_files_and_keeps_matching_ones(tmp_path, monkeypatch, capsys):
    import vsensor.testcell as tc
    import vsensor.testcell.grid as grid
    from vsensor.io.bench import working_point_name

    calls = []
    monkeypatch.setattr(grid, "simulate_grid", lambda out, **k: calls.append(k) or
                        [out / f"{working_point_name(r, l)}.npz" for r, l in tc.GRID])
    rpm, load = list(tc.GRID)[0]
    name = working_point_name(rpm, load)
    # a complete working point written by an earlier run with the same settings is kept
    b = make_bench(rpm=rpm, load=load, n_cycles=3)
    b.meta["grid_seed"] = 3
    save_working_point(b, make_truth(b), tmp_path / name)
    assert main(["simulate", "--grid", "--cycles", "3", "--seed", "3", "-o", str(tmp_path)]) == 0
    assert "35 simulated, 1 already there and kept" in capsys.readouterr().out
    assert calls == [dict(n_cycles=3, seed=3, workers=2, force=False)]
    # other settings, a broken file or a lone truth file: refused before simulating
    for argv in (["--cycles", "50", "--seed", "3"], ["--cycles", "3", "--seed", "4"]):
        assert main(["simulate", "--grid", *argv, "-o", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert "refusing to overwrite" in err and name in err and "--force" in err, err
    (tmp_path / f"{name}.npz").write_bytes(b"x")
    assert main(["simulate", "--grid", "--cycles", "3", "--seed", "3", "-o", str(tmp_path)]) == 2
    assert "not an .npz" in capsys.readouterr().err
    (tmp_path / f"{name}.npz").unlink()
    assert main(["simulate", "--grid", "--cycles", "3", "--seed", "3", "-o", str(tmp_path)]) == 2
    assert "is missing" in capsys.readouterr().err
    assert len(calls) == 1
    # --force goes ahead
    assert main(["simulate", "--grid", "--force", "-o", str(tmp_path)]) == 0
    assert calls[-1]["force"] is True


def test_simulate_end_to_end(tmp_path, capsys):
    """The real test cell: 4 cycles at 1200 RPM, 50 % load (a few seconds), then `check`."""
    out = tmp_path / "wp_1200rpm_050pct.npz"
    assert main(["simulate", "--rpm", "1200", "--load", "0.5", "--cycles", "4", "-o", str(out)]) == 0
    line = capsys.readouterr().out
    assert "1200 rpm" in line and "4 cycles" in line
    assert out.exists() and out.with_name("wp_1200rpm_050pct.truth.npz").exists()
    assert main(["check", "--truth", str(out)]) == 0
    b = load_bench(out)
    assert b.n_cycles == 4 and sorted(b.pressure) == [1, 6]
    t = load_truth(out)
    assert t.pressures.shape == (6, b.pressure_angle_deg.size)
    assert "true_engine" in t.meta and "true_engine" not in b.meta
    # the file is self-consistent: the optical edges give the setpoint speed on average
    # (mean speed over whole revolutions) and the record lasts 4 cycles of 0.1 s
    t_opt = b.optical_edge_times
    n_rev = (t_opt.size - 1) // 720
    rpm = 60.0 * n_rev / (t_opt[720 * n_rev] - t_opt[0])
    assert abs(rpm - 1200.0) < 1.0, rpm
    assert b.pressure_angle_deg[-1] == pytest.approx(4 * 720 - 0.1)
    # a second run without --force refuses and leaves the file alone
    before = out.read_bytes()
    assert main(["simulate", "--rpm", "1200", "--load", "0.5", "--cycles", "4", "-o", str(out)]) == 2
    assert out.read_bytes() == before


def test_what_simulate_writes_every_command_processes(tmp_path, monkeypatch, capsys):
    """Too few cycles are refused before simulating (check, torque and estimate need 3); the
    fewest simulate writes go through check, torque, estimate and score."""
    import json

    import vsensor.testcell as tc
    from vsensor.io.plausibility import MIN_CYCLES

    real = tc.simulate_working_point

    def never(*a, **k):
        raise AssertionError("simulated although --cycles is refused")

    monkeypatch.setattr(tc, "simulate_working_point", never, raising=False)
    for n in ("1", "2"):
        assert main(["simulate", "--rpm", "1200", "--load", "0.5", "--cycles", n,
                     "-o", str(tmp_path / f"c{n}.npz")]) == 2
        err = capsys.readouterr().err
        assert f"--cycles must lie in {MIN_CYCLES}.." in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / f"c{n}.npz").exists()
    monkeypatch.setattr(tc, "simulate_working_point", real, raising=False)
    out = tmp_path / "c3.npz"
    assert main(["simulate", "--rpm", "1200", "--load", "0.5", "--cycles", str(MIN_CYCLES), "-o", str(out)]) == 0
    assert main(["check", str(out)]) == 0
    capsys.readouterr()
    assert main(["torque", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_cycles_used"] >= 1
    est = tmp_path / "e.npz"
    assert main(["estimate", str(out), "-o", str(est), "-q"]) == 0
    assert main(["score", str(out), str(est), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cylinders"]["6"]["truth"] is not None


def test_simulate_grid_seed_uses_the_grids_derived_seed(tmp_path, monkeypatch, capsys):
    """--grid-seed G simulates with working_point_seed(G, rpm, load), the seed the grid and
    the book's cache use, and records G as the file's grid seed."""
    import vsensor.testcell as tc
    from vsensor.testcell.grid import working_point_seed

    calls = []

    def fake(rpm, load, n_cycles=50, seed=0, spec=None, progress=False):
        calls.append(seed)
        b = make_bench(rpm=rpm, load=load, n_cycles=n_cycles, seed=seed)
        return b, make_truth(b)

    monkeypatch.setattr(tc, "simulate_working_point", fake, raising=False)
    out = tmp_path / "wp.npz"
    assert main(["simulate", "--rpm", "1200", "--load", "0.5", "--cycles", "3", "--grid-seed", "0",
                 "-o", str(out)]) == 0, capsys.readouterr().err
    assert calls == [working_point_seed(0, 1200.0, 0.5)]
    assert load_bench(out).meta["grid_seed"] == 0
    with pytest.raises(SystemExit):  # --seed and --grid-seed exclude each other
        main(["simulate", "--rpm", "1200", "--load", "0.5", "--seed", "1", "--grid-seed", "0", "-o", str(out)])


def test_simulate_grid_seed_reproduces_the_grid_point(tmp_path, capsys):
    """The command the book shows (`vsensor simulate ... --grid-seed 0`) writes the same data
    as the grid's generator (what the book's cache holds), here for a 3-cycle record."""
    from vsensor.testcell.grid import _generate

    grid_file = _generate(1200.0, 0.5, 3, 0, None, str(tmp_path / "grid.npz"), False)
    out = tmp_path / "cli.npz"
    assert main(["simulate", "--rpm", "1200", "--load", "0.5", "--cycles", "3", "--grid-seed", "0",
                 "-o", str(out)]) == 0
    a, b = np.load(grid_file), np.load(out)
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        if a[key].dtype.kind in "fiub":
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert load_bench(out).meta["grid_seed"] == 0


def test_simulate_engine_options(tmp_path, capsys):
    """--engine / --save-engine / --without (issue 10): the data sheet written as an engine
    file, bad names refused in one line before any simulation."""
    from vsensor.io.engine import load_engine_file
    from vsensor.testcell.engines import four_cylinder

    eng = tmp_path / "four.json"
    assert main(["simulate", "--engine", "four-cylinder", "--save-engine", str(eng)]) == 0
    assert load_engine_file(eng).spec == four_cylinder().spec
    assert main(["simulate", "--engine", "four-cylinder", "--save-engine", str(eng)]) == 2  # exists
    capsys.readouterr()
    assert main(["simulate", "--save-engine", str(tmp_path / "x.json"), "-o", str(tmp_path / "a.npz")]) == 2
    assert "give --engine" in capsys.readouterr().err
    assert main(["simulate", "--engine", "w16", "--rpm", "1000", "--load", "0.5", "-o", str(tmp_path / "a.npz")]) == 2
    assert "not a preset" in capsys.readouterr().err
    assert main(["simulate", "--engine", "four-cylinder", "--rpm", "9000", "--load", "0.5",
                 "-o", str(tmp_path / "a.npz")]) == 2
    assert "rpm must lie in" in capsys.readouterr().err
    assert main(["simulate", "--rpm", "1000", "--load", "0.5"]) == 2
    assert "-o/--output is required" in capsys.readouterr().err
