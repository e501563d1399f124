"""``vsensor calibrate`` writes an engine file that ``vsensor estimate --engine`` uses."""

from __future__ import annotations

import json

import pytest

from vsensor.cli import main
from vsensor.io.estimate import load_estimate
from vsensor.spec import EngineSpec


@pytest.mark.slow
def test_calibrate_writes_an_engine_file_that_estimate_uses(tmp_path, capsys):
    from vsensor.testcell.grid import bench_path

    files = [str(bench_path(1000, 0.5)), str(bench_path(1600, 0.5))]
    out = tmp_path / "engine.json"
    args = ["calibrate", *files, "-o", str(out), "--params", "stiffness_scale,coupling_stiffness", "-q"]
    assert main(args) == 0
    doc = json.loads(out.read_text())
    eng = EngineSpec.from_dict(doc["engine"])
    assert eng.load is not None and set(doc["calibration"]["factors"]) == {"stiffness_scale", "coupling_stiffness"}
    before = out.read_bytes()
    assert main(args) == 2 and out.read_bytes() == before  # no overwrite without --force
    assert "--force" in capsys.readouterr().err
    est = tmp_path / "e.npz"
    assert main(["estimate", files[1], "-o", str(est), "--engine", str(out), "-q"]) == 0
    meta = load_estimate(est)["meta"]
    assert meta["engine_file"] == str(out) and meta["calibration"]["load_side"] == "from the engine description"


@pytest.mark.xfail(strict=True, reason="test cell 2.0 (21-node true shaft): the two-point CLI calibration "
                   "stays at the data sheet (identified 1.000 against the projected equivalent stiffness "
                   "1.085); on test cell 1.3 (9-node truth) it found 1.053 against 1.059")
def test_calibrated_stiffness_is_near_the_test_cells_equivalent_stiffness(tmp_path):
    """Identified vs the test cell's truth (tests may read it), bound 3 %."""
    import numpy as np

    from vsensor.spec import dc13
    from vsensor.testcell.grid import bench_path
    from vsensor.testcell.truth import true_engine

    files = [str(bench_path(1000, 0.5)), str(bench_path(1600, 0.5))]
    out = tmp_path / "engine.json"
    assert main(["calibrate", *files, "-o", str(out), "--params", "stiffness_scale,coupling_stiffness", "-q"]) == 0
    doc = json.loads(out.read_text())
    nominal = dc13()
    true_k = float(np.mean(np.array(true_engine(nominal).stiffness[1:]) / np.array(nominal.stiffness[1:])))
    assert doc["calibration"]["factors"]["stiffness_scale"]["factor"] == pytest.approx(true_k, rel=0.03)


def test_calibrate_says_what_it_found_of_a_missing_load_side(tmp_path, capsys):
    """An engine file without a load side (the four-cylinder test-cell engine's bench files):
    `calibrate` seeks a minimal one, prints what it found and every start's score, and writes
    it where it was kept; `estimate --engine` then names the load side's source."""
    from vsensor.io.bench import save_bench
    from vsensor.testcell import simulate_working_point

    files = []
    for r, l, s in ((1200, 1.0, 1), (2600, 0.25, 2)):
        b, _ = simulate_working_point(r, l, n_cycles=8, seed=s, engine="four-cylinder")
        files.append(str(save_bench(b, tmp_path / f"p{r}.npz")))
    out = tmp_path / "engine.json"
    assert main(["calibrate", *files, "-o", str(out)]) == 0
    text = capsys.readouterr().out
    doc = json.loads(out.read_text())
    tab = doc["identified"]["load_side"]
    assert len(tab["candidates"]) == 5 and "load side" in text
    if tab["identified"]:
        assert doc["engine"]["load"] is not None and f"coupling mode {tab['coupling_mode_hz']:.1f} Hz" in text
    else:
        assert doc["engine"].get("load") is None and "the shaft ending at the flywheel kept" in text
    est = tmp_path / "e.npz"
    assert main(["estimate", files[1], "-o", str(est), "--engine", str(out), "--no-transducers", "-q"]) == 0
    used = load_estimate(est)["meta"]["inputs_used"]["load_side"]
    assert used["source"] == ("identified" if tab["identified"] else "not described")
