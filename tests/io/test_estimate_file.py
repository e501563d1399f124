"""The estimate file's format versions and the units in its key names (book, "Units in key
names"): 2.0 is written, 1.0 (keys without units) is still read and renamed, an unknown
version is one clear error."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vsensor.errors import DataError
from vsensor.io.estimate import ESTIMATE_VERSION, PER_CYCLE_KEYS, load_estimate

GRID = np.arange(0.0, 720.0, 0.5)


def _v1_file(path, per_cycle=True):
    """An estimate file as vsensor wrote it before format 2.0 (keys without units)."""
    p = 1e5 + 1e6 * np.exp(-((GRID - 360.0) / 20.0) ** 2)
    arrays = {"theta_deg": GRID, "pressure_cyl6": p, "sigma_cyl6": np.full(GRID.size, 1e4),
              "valid_cyl6": np.ones(GRID.size, bool), "t_gas_cyl6": np.zeros(GRID.size)}
    if per_cycle:
        arrays.update(percycle_cylinder=np.array([6, 6]), percycle_cycle=np.array([0, 1]),
                      percycle_imep_pa=np.array([1e6, 1.1e6]), percycle_sigma_pa=np.array([1e4, 1e4]),
                      percycle_work_J=np.array([50.0, 55.0]), percycle_misfire=np.array([False, False]))
    meta = {"format": "vsensor-estimate", "format_version": "1.0", "cylinders": [6], "method": "rts",
            "setpoint": {"rpm": 1200.0, "load": 0.5},
            "summary": {"6": {"imep_pa": 1e6, "p_max_pa": 1.1e6, "theta_max_deg": 0.0}}}
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    return path, p


def test_format_1_0_is_read_with_the_2_0_keys(tmp_path):
    path, p = _v1_file(tmp_path / "old.npz")
    est = load_estimate(path)
    assert ESTIMATE_VERSION == "2.0"
    np.testing.assert_array_equal(est["pressure_pa_cyl6"], p)
    assert est["sigma_pa_cyl6"][0] == 1e4 and "t_gas_nm_cyl6" in est and "pressure_cyl6" not in est
    assert est["percycle_work_j"].tolist() == [50.0, 55.0] and "percycle_work_J" not in est
    assert set(PER_CYCLE_KEYS) <= set(est)
    m = est["meta"]
    assert m["setpoint"] == {"speed_rpm": 1200.0, "load_frac": 0.5}
    assert m["read_from_format_version"] == "1.0" and m["units"]["pressure_pa_cyl{n}"] == "Pa"


def test_unknown_or_missing_version_is_one_clear_error(tmp_path):
    for version in ("9.0", None):
        path, _ = _v1_file(tmp_path / f"v{version}.npz", per_cycle=False)
        z = dict(np.load(path))
        meta = json.loads(str(z.pop("meta")))
        meta["format_version"] = version
        np.savez(path, meta=np.array(json.dumps(meta)), **z)
        with pytest.raises(DataError, match=r"meta.*format_version .* is not one this vsensor reads"):
            load_estimate(path)


def test_per_cycle_keys_come_together_and_agree(tmp_path):
    path, _ = _v1_file(tmp_path / "pc.npz")
    z = dict(np.load(path))
    z.pop("percycle_misfire")
    np.savez(tmp_path / "part.npz", **z)
    with pytest.raises(DataError, match="percycle_misfire.*missing"):
        load_estimate(tmp_path / "part.npz")
    z["percycle_misfire"] = np.array([False, False, True])
    np.savez(tmp_path / "len.npz", **z)
    with pytest.raises(DataError, match="percycle_misfire.*3 entries"):
        load_estimate(tmp_path / "len.npz")
