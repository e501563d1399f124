"""Every machine-readable output names the unit of each value in its key (book, "Units in
key names"): the estimate file's arrays and JSON, ``score --json``, ``torque --json`` and
the batch summary's CSV columns. A number whose key has no unit suffix fails unless it is
dimensionless by name (a count, a ratio, an engine order)."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

from vsensor.cli import main

#: Unit suffixes of the convention (book/data.md).
SUFFIXES = ("_pa", "_bar", "_deg", "_rad", "_rad_s", "_nm", "_j", "_kj", "_s", "_hz", "_rpm", "_pct", "_pp",
            "_frac", "_m", "_m3", "_kg", "_kg_m2", "_si")
#: Keys that hold pure numbers by name: counts, ratios, exponents, engine orders.
DIMENSIONLESS = re.compile(r"^(n_.*|nrmse_.*|nfev|n_cycles|n_harmonics|shape|c_ivc|gamma_[ce]|residual_rms|"
                           r"cov_imep|deviation|threshold|leakage|cutoff_order|order_min|order_max|.*_corr|cylinder|cylinders|"
                           r"reference_cylinder|format_version)$")


def unitless(obj, path="", parent_ok=False):
    """Dotted paths of numbers whose key names no unit (a cylinder-number key inherits its
    parent's unit)."""
    bad = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            k = str(k)
            ok = k.isdigit() and parent_ok or k.endswith(SUFFIXES) or bool(DIMENSIONLESS.match(k))
            bad += unitless(v, f"{path}.{k}" if path else k, ok)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            bad += unitless(v, f"{path}[{i}]", parent_ok)
    elif isinstance(obj, float) and not parent_ok:
        bad.append(path)
    return bad


def test_the_checker_catches_a_key_without_unit():
    assert unitless({"p_max_est": 1e7, "p_max_est_pa": 1e7, "x": {"1": 2.0}, "e_nm": {"1": 2.0}}) == [
        "p_max_est", "x.1"]


@pytest.fixture(scope="module")
def wp(working_point_copy):
    return working_point_copy(1200, 0.5)


def test_estimate_score_torque_and_batch_name_their_units(wp, capsys):
    est = wp.parent / "est.npz"
    assert main(["estimate", str(wp), "-o", str(est), "--per-cycle", "-q"]) == 0
    z = np.load(est)
    arrays = [k for k in z.files if k != "meta" and z[k].dtype.kind == "f"]
    assert not [k for k in arrays if not re.sub(r"_cyl\d+$", "", k).endswith(SUFFIXES)], arrays
    meta = json.loads(str(z["meta"]))
    assert unitless({k: v for k, v in meta.items() if k != "units"}) == []
    capsys.readouterr()
    assert main(["score", str(wp), str(est), "--json"]) == 0
    assert unitless(json.loads(capsys.readouterr().out)) == []
    assert main(["torque", str(wp), "--json"]) == 0
    assert unitless(json.loads(capsys.readouterr().out)) == []
    out = wp.parent / "summary.csv"
    assert main(["batch", str(wp), "-o", str(out), "--workers", "1", "--no-per-cycle", "-q"]) == 0
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["status"] == "ok", rows[0]
    numeric = [k for k, v in rows[0].items() if re.fullmatch(r"-?[0-9.eE+-]+", v or "") and "." in v]
    assert numeric and unitless({k: float(rows[0][k]) for k in numeric}) == []
