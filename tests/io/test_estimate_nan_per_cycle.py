"""--per-cycle writes NaN where a firing has no value (a misfire's or a late burn's CA50), as
documented, with a quality count; inf, and NaN where "no value" is not allowed, are refused
and nothing is written."""

from __future__ import annotations

import numpy as np
import pytest

from vsensor.errors import VsensorError
from vsensor.estimators.pressure import PressureEstimate
from vsensor.io.estimate import load_estimate, save_estimate

GRID = np.arange(0.0, 720.0, 0.5)


class _Result:
    method = "combustion"
    grid_deg = GRID
    estimates = {1: PressureEstimate(GRID, 1e5 + 0 * GRID, 1e3 + 0 * GRID, np.ones(GRID.size, bool), "combustion", {})}
    summary = {1: {"imep_pa": 1e6, "p_max_pa": 5e6, "theta_max_deg": 10.0}}
    calibration = None


def _per_cycle(ca50):
    n = len(ca50)
    return {"percycle_cylinder": np.ones(n, int), "percycle_cycle": np.arange(n),
            "percycle_imep_pa": np.full(n, 1e6), "percycle_sigma_pa": np.full(n, 1e4),
            "percycle_misfire": np.zeros(n, bool), "percycle_ca50_deg": np.asarray(ca50, float)}


def test_nan_ca50_is_written_and_counted(tmp_path):
    out = save_estimate(tmp_path / "e.npz", _Result(), {"quality": []},
                        extra_arrays=_per_cycle([8.0, np.nan, 9.0, np.nan]))
    est = load_estimate(out)
    assert np.isnan(est["percycle_ca50_deg"]).sum() == 2 and est["percycle_ca50_deg"][0] == 8.0
    q = [x for x in est["meta"]["quality"] if x["flag"] == "per_cycle_no_value"]
    assert q and q[0]["counts"] == {"percycle_ca50_deg": 2} and "2 of 4" in q[0]["detail"]


@pytest.mark.parametrize(("key", "bad"), [("percycle_ca50_deg", np.inf), ("percycle_imep_pa", np.nan)])
def test_inf_and_disallowed_nan_are_refused(tmp_path, key, bad):
    arrays = _per_cycle([8.0, 9.0])
    arrays[key] = arrays[key].astype(float)
    arrays[key][1] = bad
    with pytest.raises(VsensorError, match=f"{key}.*nothing written"):
        save_estimate(tmp_path / "e.npz", _Result(), {"quality": []}, extra_arrays=arrays)
    assert not (tmp_path / "e.npz").exists()
