"""``vsensor estimate FILE`` and ``vsensor estimate DIR`` share their defaults (method,
``others``, wheel): the same bench file gives the same per-cylinder numbers either way."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from vsensor.cli import main


def _csv_rows(path):
    with open(path, newline="") as fh:
        return {int(r["cylinder"]): r for r in csv.DictReader(fh) if r["status"] == "ok"}


@pytest.mark.slow
@pytest.mark.parametrize("method", [None, "rts"])
def test_estimate_file_and_folder_share_their_defaults(working_point_copy, tmp_path, method):
    """The same bench file, default options: ``vsensor estimate FILE`` and ``vsensor estimate
    DIR`` give the same per-cylinder numbers (and the same method and ``others``)."""
    wp = working_point_copy(800, 1.0)
    extra = [] if method is None else ["--method", method]
    one = tmp_path / "one.npz"
    assert main(["estimate", str(wp), "-o", str(one), "-q", *extra]) == 0
    with np.load(one, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
    many = tmp_path / "many.csv"
    assert main(["estimate", str(wp.parent), "-o", str(many), "--workers", "1", "-q", *extra]) == 0
    rows = _csv_rows(many)
    assert sorted(rows) == [1, 2, 3, 4, 5, 6] == sorted(int(c) for c in meta["summary"])
    assert {r["method"] for r in rows.values()} == {meta["method"]} == {method or "combustion"}
    if method == "rts":
        assert meta["others"] == "measured"  # the shared default: a transducer is recorded
    for c, r in rows.items():
        s = meta["summary"][str(c)]
        for key in ("imep_pa", "p_max_pa", "theta_max_deg", "ca50_deg"):
            if s[key] is None:
                assert r[key] == "", (c, key)
            else:
                assert float(r[key]) == pytest.approx(s[key], rel=1e-5, abs=1e-6), (c, key)
