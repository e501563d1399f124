"""``vsensor estimate`` / ``vsensor score``: round trip on a synthetic working point, the
documented file format, and refusal to overwrite inputs or existing outputs."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from vsensor.cli import main
from vsensor.io.bench import truth_path_for
from vsensor.io.estimate import load_estimate


@pytest.fixture(scope="module")
def wp(working_point_copy):
    """A copy of the cached 800 RPM / 100 % working point (bench + truth) in a temp dir."""
    return working_point_copy(800, 1.0)


@pytest.fixture(scope="module")
def estimate(wp):
    out = wp.parent / "est.npz"
    assert main(["estimate", str(wp), "-o", str(out), "--cylinder", "all", "-q"]) == 0
    return out


def test_estimate_writes_the_documented_format(wp, estimate):
    est = load_estimate(estimate)
    meta = est["meta"]
    assert meta["format"] == "vsensor-estimate" and est["cylinders"] == [1, 2, 3, 4, 5, 6]
    assert meta["format_version"] == "2.0" and set(meta["setpoint"]) == {"speed_rpm", "load_frac"}
    assert meta["method"] == "combustion" and meta["transducers"] is True  # the default method
    import hashlib

    assert meta["source_sha256"] == hashlib.sha256(wp.read_bytes()).hexdigest()
    n = est["theta_deg"].size
    for c in est["cylinders"]:
        for key in ("pressure_pa", "sigma_pa"):
            a = est[f"{key}_cyl{c}"]
            assert a.shape == (n,) and np.all(np.isfinite(a))
        assert est[f"valid_cyl{c}"].dtype == bool
        s = meta["summary"][str(c)]
        assert 2e5 < s["imep_pa"] < 40e5 and 30e5 < s["p_max_pa"] < 300e5 and -20 < s["theta_max_deg"] < 60
        assert -20 < s["ca50_deg"] < 40 and s["sigma"]["ca50_deg"] > 0 and s["sigma"]["imep_net_pa"] > 0
        assert set(s["wiebe"]) == {"soc_deg", "duration_deg", "shape", "energy_kj"}
    assert "measured cylinders [1, 6]" in meta["calibration"]["inputs"]
    assert meta["calibration"]["identified_from_this_recording"]["loss_torque_nm"] > 0


def test_score_prints_metrics_and_json(wp, estimate, capsys):
    assert main(["score", str(wp), str(estimate), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    c6 = res["cylinders"]["6"]
    assert c6["measured"] is not None and c6["truth"] is not None
    assert res["cylinders"]["2"]["measured"] is None and res["cylinders"]["2"]["truth"] is not None
    # the thesis: at 800 RPM the expansion and part of the compression are captured
    assert c6["truth"]["nrmse_expansion"] < 0.10 and c6["truth"]["nrmse_compression"] < 0.15
    assert abs(c6["truth"]["p_max_error_pa"]) < 0.3 * c6["truth"]["p_max_ref_pa"]
    for ref in ("measured", "truth"):
        ce = c6[ref]["combustion"]
        for key in ("imep_error_pct", "imep_error_bar", "ca50_error_deg", "p_max_error_pct", "theta_max_error_deg",
                    "rmse_pct"):
            assert ce[key] is not None and math.isfinite(ce[key]), (ref, key)
    assert "transducer" in res["cylinders"]["2"]["null_reasons"]["measured"]
    assert main(["score", str(wp), str(estimate)]) == 0
    text = capsys.readouterr().out
    assert "RMSE comp" in text and "cylinder 6" in text


def test_estimate_never_overwrites_inputs(wp):
    before = wp.read_bytes()
    truth = truth_path_for(wp)
    truth_before = truth.read_bytes()
    assert main(["estimate", str(wp), "-o", str(wp), "--force", "-q"]) == 2
    assert main(["estimate", str(wp), "-o", str(truth), "--force", "-q"]) == 2
    assert wp.read_bytes() == before and truth.read_bytes() == truth_before


def test_estimate_refuses_an_existing_output_without_force(wp, estimate, tmp_path):
    out = tmp_path / "x.npz"
    out.write_bytes(b"keep me")
    assert main(["estimate", str(wp), "-o", str(out), "--cylinder", "6", "-q"]) == 2
    assert out.read_bytes() == b"keep me"
    assert main(["estimate", str(wp), "-o", str(out), "--cylinder", "6", "--method", "inverse",
                 "--others", "model", "--force", "-q"]) == 0
    est = load_estimate(out)
    assert est["cylinders"] == [6] and not est["valid_cyl6"].all() and est["meta"]["others"] == "model"


def test_bad_arguments_are_clear_errors(wp, tmp_path, capsys):
    assert main(["estimate", str(wp), "-o", str(tmp_path / "y.npz"), "--cylinder", "9", "-q"]) == 2
    assert "1..6" in capsys.readouterr().err
    assert main(["score", str(wp), str(wp)]) == 2  # a bench file is not an estimate


def test_estimate_with_the_dynamic_crankshaft_records_it_and_stays_finite(wp, tmp_path):
    out = tmp_path / "dyn.npz"
    assert main(["estimate", str(wp), "-o", str(out), "--cylinder", "1,6", "--crankshaft", "dynamic",
                 "--others", "model", "--method", "rts", "-q"]) == 0
    est = load_estimate(out)
    assert est["meta"]["crankshaft"] == "dynamic" and est["cylinders"] == [1, 6]
    for c in (1, 6):
        assert np.all(np.isfinite(est[f"pressure_pa_cyl{c}"])) and np.all(np.isfinite(est[f"sigma_pa_cyl{c}"]))


def test_per_cycle_combustion_is_written_read_and_scored(wp, tmp_path, capsys):
    """``estimate --per-cycle`` after the combustion fit writes every firing's IMEP, CA50, peak
    pressure and location with 1-σ; ``score`` reads them back and reports their errors."""
    out = tmp_path / "pc.npz"
    assert main(["estimate", str(wp), "-o", str(out), "--per-cycle", "--no-transducers", "-q"]) == 0
    est = load_estimate(out)
    n = est["percycle_cylinder"].size
    assert n > 6 * 40 and est["meta"]["per_cycle"]["method"].startswith("combustion")
    for key in ("percycle_imep_pa", "percycle_ca50_deg", "percycle_p_max_pa", "percycle_theta_max_deg",
                "percycle_sigma_ca50_deg"):
        assert est[key].shape == (n,)
    assert np.all(est["percycle_sigma_ca50_deg"][np.isfinite(est["percycle_ca50_deg"])] > 0)
    assert 0 < np.nanmedian(est["percycle_ca50_deg"]) < 30
    capsys.readouterr()
    assert main(["score", str(wp), str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    pc = res["per_cycle"]
    assert set(pc) == {str(c) for c in range(1, 7)}
    for e in pc.values():
        assert math.isfinite(e["ca50_rms_deg"]) and e["ca50_rms_deg"] < 5
        assert e["imep_corr"] > 0.5  # the cycle-to-cycle variation is followed
        assert abs(e["cov_est_pct"] - e["cov_true_pct"]) < 1.0


def test_a_malformed_per_cycle_array_is_refused(wp, tmp_path):
    from vsensor.errors import DataError

    out = tmp_path / "pc.npz"
    assert main(["estimate", str(wp), "-o", str(out), "--per-cycle", "--no-transducers", "-q"]) == 0
    with np.load(out) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["percycle_ca50_deg"] = arrays["percycle_ca50_deg"][:-3]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(DataError, match="percycle_ca50_deg"):
        load_estimate(bad)


def test_engine_option_reads_toml_and_never_fills_in_dc13(tmp_path):
    """``--engine`` takes a user's engine file (JSON or TOML, its own defaulting rules: no
    auxiliaries, nothing from the DC13 preset) or a complete description as calibrate writes it."""
    from vsensor.cli.estimate import load_engine
    from vsensor.spec import dc13

    toml = tmp_path / "six.toml"
    toml.write_text('name = "six"\nn_cyl = 6\nbore = 0.13\nstroke = 0.16\nconrod_length = 0.255\n'
                    'compression_ratio = 17.0\nflywheel_inertia = 1.0\n')
    spec = load_engine(toml)
    assert spec.n_cyl == 6 and spec.auxiliaries.alternator_torque_crank == 0.0 and spec != dc13()
    full = tmp_path / "calibrated.json"
    full.write_text(json.dumps({"engine": dc13().to_dict(), "report": {}}))
    assert load_engine(full) == dc13()


def test_estimate_over_a_folder_writes_a_summary(wp, tmp_path, capsys):
    """``vsensor estimate DIR -o summary.csv``: every bench file of the folder (truth files
    skipped), one row per file and cylinder, a broken file listed with its error (exit 1)."""
    import csv

    d = tmp_path / "runs"
    d.mkdir()
    shutil.copy2(wp, d / wp.name)
    shutil.copy2(truth_path_for(wp), truth_path_for(d / wp.name))
    (d / "broken.npz").write_bytes(b"not a zip")
    out = tmp_path / "summary.csv"
    assert main(["estimate", str(d), "-o", str(out), "--method", "inverse", "--workers", "1", "-q"]) == 1
    rows = list(csv.DictReader(out.open()))
    assert [r["status"] for r in rows].count("ok") == 6 and [r["status"] for r in rows].count("failed") == 1
    capsys.readouterr()
    assert main(["estimate", str(d), "-o", str(tmp_path / "s.npz"), "-q"]) == 2  # a folder writes a table
    assert "give -o NAME.csv" in capsys.readouterr().err
