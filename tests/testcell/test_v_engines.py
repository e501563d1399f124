"""The test cell's V engines run through the combustion estimator (crank speed only)."""

import numpy as np
import pytest

from vsensor.analysis import combustion_metrics
from vsensor.estimators.combustion import FitOptions, fit_working_point, measure
from vsensor.evaluation.scoring import true_cycle_averages
from vsensor.testcell import simulate_working_point
from vsensor.testcell import engines as tc_engines
from vsensor.testcell.engines import PRESETS, v6, v8


@pytest.mark.parametrize("make, n_true", [(v8, 17), (v6, 15)])
def test_v_engine_true_shaft_has_more_nodes_than_its_data_sheet(make, n_true):
    e = make()
    assert len(e.true_shaft().pins) == e.spec.n_throws
    assert len(e.true_shaft().names) == n_true > len(e.spec.node_names)
    assert tc_engines.testcell_engine(e.name).spec == e.spec and e.name in PRESETS


def test_v_engines_are_built_with_a_pin_offset_their_data_sheet_states_or_leaves_out():
    assert v8().spec.pin_offset == 0.0 and v8().true_engine().pin_offset == 0.0008  # left out: a realistic error
    assert v6().spec.pin_offset == v6().true_engine().pin_offset == 0.0009  # stated
    assert PRESETS["four-cylinder"]().true_engine().pin_offset == 0.0  # None: the data sheet's


@pytest.mark.slow  # a 12-cycle test-cell point of each V engine and its fit (~10 s each)
@pytest.mark.parametrize("make, rpm, load", [(v8, 1200.0, 0.75), (v6, 1400.0, 0.75)])
def test_v_engine_crank_only_estimate_is_sane(make, rpm, load):
    e = make()
    bench, truth = simulate_working_point(rpm, load, n_cycles=12, engine=e)
    meas = measure(bench)
    fit = fit_working_point(meas, e.spec, FitOptions(use_transducers=False, uncertainty=False))
    grid = np.arange(0.0, 720.0, 0.5)
    p_true = true_cycle_averages(truth, grid)[0]
    for c in range(e.spec.n_cyl):
        ref = combustion_metrics(p_true[c], grid, e.spec, tdc_deg=e.spec.tdc_deg[c])
        m = fit.metrics[c]
        # measured on 30-cycle points: IMEP within 5.1 %, CA50 within 1.4 deg, Pmax within 6.1 %
        # (12 cycles with the built-in pin offsets: V8 IMEP -0.9..+1.1 %, CA50 +0.3..+1.2 deg,
        # Pmax -6.1..-2.9 %; V6 -0.3..+2.8 %, -0.5..-0.3 deg, -0.7..+1.2 %)
        assert abs(m["imep_net_pa"] / ref["imep_net_pa"] - 1) < 0.08, c + 1
        assert abs(m["ca50_deg"] - ref["ca50_deg"]) < 2.5, c + 1
        assert abs(m["p_max_pa"] / ref["p_max_pa"] - 1) < 0.10, c + 1


@pytest.mark.slow  # two 14-cycle V8 points and every chapter through papermill (~3-4 min)
def test_v8_runs_through_every_chapter(tmp_path):
    """Every chapter's rerun path on a folder of V8 working points (the file names the
    chapters read, `vsensor.io.bench.working_point_name`) with the V8's data sheet: no cell
    fails, and each chapter reports on the V8."""
    import json

    from vsensor._book.runner import execute_notebook, repo_root
    from vsensor.cli import main
    from vsensor.io.bench import save_working_point, working_point_name

    data = tmp_path / "bench"
    data.mkdir()
    for rpm, load in ((1200.0, 0.75), (1700.0, 0.4)):
        bench, truth = simulate_working_point(rpm, load, n_cycles=14, seed=1, engine="v8")
        save_working_point(bench, truth, data / f"{working_point_name(rpm, load)}.npz")
    eng = tmp_path / "v8.json"
    assert main(["simulate", "--engine", "v8", "--save-engine", str(eng)]) == 0
    d, e = str(data), str(eng)
    runs = {
        "ch2_engine_torque": ({"engine_file": e, "throws_to_plot": [1, 2, 4]}, "| 7 | flywheel |"),  # 4 throws
        "ch3_test_cell": ({"data_dir": d, "rpm": 1200, "load": 0.75, "n_cycles": 14, "cycle": 5}, "1200"),
        "ch4_torque_modelling": ({"data_dir": d, "engine": e, "n_cycles": 14, "filter_point": [1200, 0.75],
                                  "rbm_points": [[1200, 0.75], [1700, 0.4]], "dcm_point": [1700, 0.4]}, "1700"),
        "ch5_torque_comparison": ({"data_dir": d, "engine_file": e, "speeds": None, "loads": None},
                                  "the engine has 8 cylinders"),
        "ch6_pressure_estimation": ({"data_dir": d, "engine_file": e, "rpms": None, "loads": None}, "1700 RPM 40 %"),
        "ch7_beyond_the_thesis": ({"data_dir": d, "engine_file": e, "n_cycles": 14}, "1700"),
        "ch8_combustion": ({"data_dir": d, "engine_file": e, "speeds": None, "loads": None}, "2 working points"),
        "ch9_cycle_by_cycle": ({"data_dir": d, "engine_file": e, "n_cycles": 14}, "1200"),
    }
    for nb, (params, said) in runs.items():
        execute_notebook(repo_root() / "notebooks" / f"{nb}.ipynb", tmp_path / "out", parameters=params)
        out = next((tmp_path / "out").rglob(f"{nb}.ipynb"))
        outs = [o for c in json.loads(out.read_text())["cells"] for o in c.get("outputs", [])]
        assert not any(o.get("output_type") == "error" for o in outs), nb
        text = "".join("".join(o.get("text", "")) + "".join((o.get("data") or {}).get("text/markdown", ""))
                       for o in outs)
        assert said in text, nb


def test_first_elastic_mode_is_the_data_sheets_engine_shaft_mode():
    from vsensor.estimators.combustion import first_elastic_mode_hz
    from vsensor.models.crankshaft import TorsionalModel

    for spec in (v8().spec, v6().spec):
        f = TorsionalModel(spec.without_load()).modes().frequencies_hz
        assert first_elastic_mode_hz(spec) == pytest.approx(f[1], rel=1e-9)


@pytest.mark.slow  # two 12-cycle V8 points and their crank-only estimates (~15 s)
def test_v8_near_its_first_torsional_mode_is_flagged_not_silently_wrong():
    from vsensor.pipeline.bench import estimate_bench

    e = v8()
    for rpm, load, flagged in ((1700.0, 0.4, True), (1200.0, 0.75, False)):
        bench, _ = simulate_working_point(rpm, load, n_cycles=12, engine=e)
        res = estimate_bench(bench, engine=e.spec, transducers=False)
        chk = res.calibration["below_mode_check"]
        assert chk["f_max_hz"] == pytest.approx(0.8 * chk["f_mode_hz"])
        flags = [q["cylinder"] for q in res.quality if q["flag"] == "uncertain" and "torsional mode" in q["detail"]]
        # measured: 1700 RPM / 40 %: CA50 +6.8..+9.5 deg, Pmax -12..-17 % full minus below-mode fit
        # (the full fit 8.4-11 deg late, the below-mode fit within 1.1 deg); 1200 RPM / 75 %: <= 1.3 deg, 4 %
        assert chk["consistent"] is (not flagged)
        assert flags == (list(range(1, 9)) if flagged else []), rpm
