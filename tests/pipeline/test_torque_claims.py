"""Torque metrics (Tables 5.1–5.7) and the thesis's claims (§5.1–5.2) on the synthetic
test cell.

The metric tests are analytic. The claims tests use the cached 50-cycle working points
(``vsensor.testcell.grid.bench_path`` defaults, the files the chapter-5 notebook uses):
the rigid-model error grows with speed and load, cylinder 1 is worst and cylinder 6 best at
1600 RPM, the dynamic model beats the rigid one at 1600 and 1900 RPM, and the error
oscillates within ±25 % of the first torsional mode.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vsensor._book.thesis import (
    error_table,
    markdown_error_table,
    thesis_claims,
    THESIS_TABLES,
    within_factor,
)
from vsensor.analysis import oscillation_frequency, window_errors
from vsensor.spec import dc13

SPEEDS, LOADS = (800, 1600, 1900), (0.5, 1.0)


# ----------------------------------------------------------------------------- metrics
def test_window_errors_pick_each_cylinders_window():
    spec = dc13()
    grid = np.arange(0.0, 720.0, 0.5)
    err = np.zeros_like(grid)
    for cyl, tdc in enumerate(spec.tdc_deg, 1):
        err[(grid >= tdc) & (grid < tdc + 120)] = 100.0 * cyl
    cad = np.vstack([err, err])
    e = window_errors(grid, cad, np.zeros_like(cad), spec)
    assert e == pytest.approx({c: 100.0 * c for c in range(1, 7)})
    # the sign does not matter (absolute error); cylinder 4's window wraps at 720°
    assert window_errors(grid, -cad, 0 * cad, spec)[4] == pytest.approx(400.0)


@pytest.mark.parametrize("rpm,f_osc", [(800, 160.0), (1600, 185.0), (1900, 190.0)])
def test_oscillation_frequency_of_ringing_after_each_firing(rpm, f_osc):
    """Damped rings at f_osc started every 120° on top of a 120°-periodic shape."""
    w = rpm / 60 * 2 * math.pi
    ts = 2 * math.pi / w / 720
    t = np.arange(0, 20 * 4 * math.pi / w, ts)
    th = w * t
    t_fire = np.mod(th, 2 * math.pi / 3) / w
    ring = 800 * np.exp(-t_fire * 60.0) * np.sin(2 * math.pi * f_osc * t_fire)
    x = ring + 1500 * np.sin(3 * th) + 100.0
    f = oscillation_frequency(x, ts, rpm, theta=th)
    assert f == pytest.approx(f_osc, rel=0.05)
    assert oscillation_frequency(x, ts, rpm, method="fft") == pytest.approx(f_osc, rel=0.15)


def test_oscillation_frequency_uses_the_decreasing_torque_after_each_peak():
    """With T_CAD as ``reference`` only the falling flank after each firing peak counts
    (thesis §5.1.1): a strong forced 6th order elsewhere in the interval does not pull the
    estimate away from the ringing that starts at the peak."""
    rpm, f_ring = 800, 200.0
    w = rpm / 60 * 2 * math.pi
    ts = 2 * math.pi / w / 720
    t = np.arange(0, 20 * 4 * math.pi / w, ts)
    th = w * t
    psi = np.mod(th, 2 * math.pi / 3)  # angle since the last TDC [rad]
    peak = math.radians(20.0)
    ref = 4000 * np.exp(-((psi - peak) / 0.35) ** 2) - 1500 * psi  # peak at ~20°, then falls
    t_ring = np.clip(psi - peak, 0.0, None) / w
    ring = np.where(psi >= peak, 300 * np.exp(-t_ring * 40.0) * np.sin(2 * math.pi * f_ring * t_ring), 0.0)
    forced = 400 * np.sin(6 * th + 0.4) * (psi < peak)  # before the peak only
    x = ring + forced
    f = oscillation_frequency(x, ts, rpm, theta=th, reference=ref)
    assert f == pytest.approx(f_ring, rel=0.05)
    with pytest.raises(ValueError):
        oscillation_frequency(x, ts, rpm, theta=th, reference=ref[:-1])


def test_thesis_tables_are_the_thesis_values():
    assert THESIS_TABLES["tab-5-2"][0.5] == (1800, 1250, 1100, 1100, 800, 650)
    assert THESIS_TABLES["tab-5-7"][1.0] == (900, 850, 1050, 700, 850, 900)
    assert THESIS_TABLES["tab-5-4"][(1600, 1.0)] == 190


# ----------------------------------------------------------------------------- claims
@pytest.fixture(scope="module")
def comparisons():
    from vsensor.io.bench import load_bench
    from vsensor.pipeline.torque import compare_torques
    from vsensor.testcell.grid import bench_path

    return {(n, l): compare_torques(load_bench(bench_path(n, l))) for n in SPEEDS for l in LOADS}


def _mean(d):
    return float(np.mean(list(d.values())))


def test_rigid_error_grows_with_speed_and_load(comparisons):
    claims = thesis_claims(comparisons)
    assert claims["error_grows_with_speed"][0], claims["error_grows_with_speed"][1]
    assert claims["error_grows_with_load"][0], claims["error_grows_with_load"][1]


def test_cylinder1_worst_cylinder6_best_at_1600(comparisons):
    claims = thesis_claims(comparisons)
    assert claims["cyl1_worst_1600"][0], claims["cyl1_worst_1600"][1]
    assert claims["cyl6_best_1600"][0], claims["cyl6_best_1600"][1]


def test_dynamic_model_beats_rigid_at_1600_and_1900(comparisons):
    claims = thesis_claims(comparisons)
    assert claims["dcm_better_1600_1900"][0], claims["dcm_better_1600_1900"][1]


def test_error_oscillates_near_first_torsional_mode(comparisons):
    claims = thesis_claims(comparisons)
    assert claims["frequency_near_first_mode"][0], claims["frequency_near_first_mode"][1]


def test_rigid_error_within_factor_1p5_of_thesis_for_most_cells(comparisons):
    rows = sum((error_table(comparisons, t) for t in ("tab-5-1", "tab-5-2", "tab-5-3")), [])
    ok, total = within_factor(rows, 1.5)
    assert total == 36
    assert ok > total / 2, markdown_error_table(rows)


def test_cli_torque_json(comparisons, capsys):
    from vsensor.cli import main
    from vsensor.testcell.grid import bench_path

    assert main(["torque", str(bench_path(1600, 0.5)), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    c = comparisons[(1600, 0.5)]
    assert rep["mean_abs_error_rbm_nm"]["1"] == pytest.approx(c.errors_rbm[1], abs=0.01)
    assert set(rep["mean_abs_error_dcm_nm"]) == {str(i) for i in range(1, 7)}
    assert rep["oscillation_frequency_rbm_hz"] == pytest.approx(c.freq_rbm, abs=0.01)


def test_cli_torque_bad_file_is_a_clear_error(tmp_path, capsys):
    from vsensor.cli import main

    bad = tmp_path / "nope.npz"
    assert main(["torque", str(bad)]) == 2
    assert "nope.npz" in capsys.readouterr().err
