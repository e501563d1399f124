"""The combustion method on an engine described without a load side: the torsional chain
ends at the flywheel (the last node of the engine's own chain, the brake torque a constant
there, no coupling or dynamometer dynamics), the method is the default on every engine (no
silent fall-back to the thesis's chain), ``--no-transducers`` is honoured, and the result
names the flywheel-ended shaft and what it costs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsensor.analysis import imep
from vsensor.cli import main
from vsensor.errors import VsensorError
from vsensor.estimators import registry
from vsensor.estimators.builtin import NO_LOAD_SIDE
from vsensor.estimators.combustion import flywheel_response
from vsensor.evaluation.scoring import true_cycle_averages
from vsensor.io.bench import load_bench, load_truth, save_working_point
from vsensor.io.estimate import load_estimate
from vsensor.models.crankshaft import TorsionalModel
from vsensor.pipeline.bench import default_method, estimate_bench
from vsensor.spec import dc13, engine_with_load
from vsensor.testcell import simulate_working_point
from vsensor.testcell import engines as testcell_engines

from tests.builders import make_bench

#: An engine other than the DC13 preset, described without a load side.
OTHER = dc13().without_load().replace(name="another inline six", flywheel_inertia=3.0)


def test_the_flywheel_is_the_last_node_of_the_engines_own_chain():
    """G_i of the chain without a load side: the dense solve of the nine-node model
    (TorsionalModel with_load=False, flywheel = last node), the rigid body
    1/(jω J_tot + Σ c_abs) far below the first elastic mode, and no response defined at f = 0 (the rigid rotation)."""
    spec, assumed = engine_with_load(OTHER)
    assert spec is OTHER and assumed and spec.load is None
    model = TorsionalModel(spec, with_load=False)
    J, C, K = model.J, model.C, model.K
    assert model.n_nodes == spec.n_cyl + 3 and model.node_names[-1] == "flywheel" == model.node_names[model.flywheel_index]
    f = np.array([1.0, 12.0, 80.0, 400.0])  # Hz
    G = flywheel_response(spec, f)
    w = 2 * math.pi * f
    fw = J.shape[0] - 1
    for k, wk in enumerate(w):
        Z = -wk**2 * J + 1j * wk * C + K
        x = np.linalg.solve(Z, np.eye(J.shape[0])[fw])
        np.testing.assert_allclose(G[:, k], 1j * wk * x[2:2 + spec.n_cyl], rtol=1e-9)
    rigid = 1.0 / (1j * w[0] * model.J_total + float(np.sum(spec.absolute_damping)))  # the bearings to the block
    np.testing.assert_allclose(G[:, 0], rigid, rtol=1e-3)
    with pytest.raises(VsensorError, match="f > 0"):
        flywheel_response(spec, [0.0, 10.0])


def test_the_combustion_method_is_the_default_everywhere_and_needs_no_load_side():
    info = registry.get("combustion")
    assert not info.needs.load_side and not (info.default_needs or info.needs).load_side
    assert default_method(OTHER) == default_method(dc13()) == default_method(dc13().without_load()) == "combustion"


def test_it_runs_without_a_load_side_and_says_so():
    """A small synthetic recording estimated with an engine other than the DC13, described
    without a load side: the combustion fit runs, the result names the flywheel-ended shaft,
    and without transducers it is another fit (the option is honoured)."""
    bench = make_bench(rpm=1200.0, n_cycles=5)
    with_tr = estimate_bench(bench, engine=OTHER)
    crank = estimate_bench(bench, engine=OTHER, transducers=False)
    for res in (with_tr, crank):
        assert res.method == "combustion"
        assert res.calibration["load_side"] == NO_LOAD_SIDE
        inp = res.assumptions["inputs_used"]["load_side"]
        assert inp["source"] == "not described" and not inp["used"] and "ends at the flywheel" in inp["detail"]
        load = [a for a in res.assumptions["assumed"] if a["what"] == "load side"]
        assert len(load) == 1 and "ends at the flywheel" in load[0]["value"] and "misread" in load[0]["source"]
    assert with_tr.combustion.transducers == (1, 6) and crank.combustion.transducers == ()
    assert not np.array_equal(with_tr.combustion.x, crank.combustion.x)


def _true_imep(truth_file, grid_deg, spec):
    p, _ = true_cycle_averages(load_truth(truth_file), grid_deg)
    return np.array([float(imep(p[i], grid_deg, spec, tdc_deg=spec.tdc_deg[i])) for i in range(spec.n_cyl)])


def test_the_four_cylinder_of_the_test_cell(tmp_path, capsys):
    """The test cell's four-cylinder (its bench file describes no load side; the cell's real
    driveline is there): ``vsensor estimate`` runs the combustion method by default, with
    and without ``--no-transducers`` (different results), names the flywheel-ended shaft,
    and the engine-mean IMEP lies within a loose physical bound of the truth (measured when
    written, 1800 RPM 50 %, 20 cycles: −1.2 % with the transducers, +9.6 % crank only)."""
    eng = testcell_engines.testcell_engine("four-cylinder")
    bench, truth = simulate_working_point(1800.0, 0.5, n_cycles=20, seed=0, engine=eng)
    path = tmp_path / "four.npz"
    save_working_point(bench, truth, path)
    assert load_bench(path).spec.load is None and eng.spec.load is not None
    out = {}
    for tag, extra in (("transducers", []), ("crank", ["--no-transducers"])):
        o = tmp_path / f"{tag}.npz"
        assert main(["estimate", str(path), "-o", str(o), "--quiet"] + extra) == 0
        out[tag] = load_estimate(o)
    capsys.readouterr()
    spec = load_bench(path).spec
    for tag, est in out.items():
        meta = est["meta"]
        assert meta["method"] == "combustion" and meta["transducers"] == (tag == "transducers")
        assert meta["calibration"]["load_side"] == NO_LOAD_SIDE
        assert any(a["what"] == "load side" and "ends at the flywheel" in a["value"] for a in meta["assumed"])
        grid = np.asarray(est["theta_deg"], float)
        t = _true_imep(tmp_path / "four.truth.npz", grid, spec)
        e = np.array([meta["summary"][str(c)]["imep_pa"] for c in range(1, spec.n_cyl + 1)])
        rel = (e.mean() - t.mean()) / t.mean()
        assert abs(rel) < 0.25, (tag, rel)
        assert np.all(np.abs(e - t) / t < 0.25), (tag, e, t)
    a, b = (np.array([out[k]["meta"]["summary"][str(c)]["imep_pa"] for c in range(1, 5)]) for k in out)
    assert not np.allclose(a, b)  # --no-transducers is honoured: another fit
