"""Rerunning the book on another engine's bench files (issue 10): the working-point
selection from a folder, an engine file, truth-only cells stepping aside, and the two
chapter-5 notebooks executed with papermill on a four-cylinder engine's bench files without
truth files and with a single load."""

from __future__ import annotations

import json

import pytest

from builders import make_bench, make_truth
from vsensor._book import rerun
from vsensor.errors import VsensorError
from vsensor.io.bench import save_working_point


def test_select_working_points_reads_setpoints(tmp_path):
    for rpm, load in ((1200.0, 0.5), (1600.0, 0.5), (1600.0, 1.0)):
        b = make_bench(rpm=rpm, load=load, n_cycles=2)
        save_working_point(b, make_truth(b), tmp_path / f"rec_{int(rpm)}_{int(100 * load)}.npz")
    (tmp_path / "notes.npz").write_bytes(b"not a bench file")
    every = rerun.select_working_points(tmp_path)
    assert list(every) == [(1200, 0.5), (1600, 0.5), (1600, 1.0)]  # truth files skipped, names free
    assert list(rerun.select_working_points(tmp_path, rpms=[1600])) == [(1600, 0.5), (1600, 1.0)]
    assert list(rerun.select_working_points(tmp_path, loads=[0.5])) == [(1200, 0.5), (1600, 0.5)]
    assert list(rerun.select_working_points(tmp_path, points=[[1600, 1.0]])) == [(1600, 1.0)]
    with pytest.raises(VsensorError, match="no bench file with a setpoint"):
        rerun.select_working_points(tmp_path, rpms=[900])
    truth = {k: None for k in every}
    assert not rerun.have_truth(truth, "a table")
    assert rerun.have_truth({(1, 1): (0, 0)}, "a table")
    assert rerun.nearest_point(every, 800, 1.0) == (1200, 0.5)
    assert rerun.nearest_point(every, 1700, 1.0) == (1600, 1.0)
    assert all(v is not None for v in rerun.truth_files(every).values())


def test_engine_file_replaces_the_bench_engine(tmp_path):
    b = make_bench(n_cycles=2)
    p, _ = save_working_point(b, make_truth(b), tmp_path / "wp.npz")
    eng = tmp_path / "e.json"
    eng.write_text(json.dumps({"preset": "dc13", "flywheel_inertia": 3.0}))
    got = rerun.load_benches({(1200, 0.5): p}, eng)[(1200, 0.5)]
    assert got.spec.flywheel_inertia == 3.0
    assert rerun.load_benches({(1200, 0.5): p})[(1200, 0.5)].spec.flywheel_inertia == b.spec.flywheel_inertia


@pytest.mark.slow
def test_pressure_chapters_rerun_on_bench_files_alone(tmp_path):
    """ch6_pressure_estimation and ch5_torque_comparison on a four-cylinder engine: one
    working point, one load, no truth file, the engine given as an engine file."""
    from vsensor._book.runner import execute_notebook, repo_root
    from vsensor.cli import main
    from vsensor.testcell import simulate_working_point

    data = tmp_path / "bench"
    data.mkdir()
    bench, truth = simulate_working_point(2000.0, 0.75, n_cycles=4, seed=1, engine="four-cylinder")
    bp, tp = save_working_point(bench, truth, data / "run_a.npz")
    tp.unlink()  # a recording: bench file only
    eng = tmp_path / "four.json"
    assert main(["simulate", "--engine", "four-cylinder", "--save-engine", str(eng)]) == 0
    root = repo_root()
    for nb, extra in (("ch6_pressure_estimation", {"rpms": None, "loads": [0.75]}),
                      ("ch5_torque_comparison", {"speeds": None, "loads": [0.75]})):
        params = {"data_dir": str(data), "engine_file": str(eng), **extra}
        execute_notebook(root / "notebooks" / f"{nb}.ipynb", tmp_path / "out", parameters=params)
        out = next((tmp_path / "out").rglob(f"{nb}.ipynb"))
        cells = json.loads(out.read_text())["cells"]
        outs = [o for c in cells for o in c.get("outputs", [])]
        text = "".join("".join(o.get("text", "")) + "".join(o.get("data", {}).get("text/markdown", ""))
                       for o in outs)
        assert not any(o.get("output_type") == "error" for o in outs)
        assert "2000 RPM" in text
        if nb == "ch6_pressure_estimation":
            assert "no truth file for 2000 RPM 75 %" in text
            assert "using cylinder 4" in text  # cylinder 6 does not exist: the highest measured
        else:
            assert "the engine has 4 cylinders" in text
