"""The gas-exchange loop of the combustion fit is held by the manifold channels: the valve-flow
loss has a tight prior about the valves' throttling drop, so the fitted pumping work follows
the measured manifold pressures instead of absorbing a loss-torque mismatch."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vsensor.estimators.combustion import (
    FitOptions, Measurement, PressureSettings, dp_pump_prior, engine_harmonics, fit_working_point, flywheel_response,
    make_grid, metrics_batch, pressure_traces, throttling_dp_bar, throw_torque,
)
from vsensor.evaluation.scoring import true_cycle_averages
from vsensor.io.bench import load_bench, load_truth, truth_path_for
from vsensor.pipeline.bench import estimate_bench
from vsensor.spec import dc13, engine_with_load
from vsensor.testcell.grid import bench_path

SPEC, _ = engine_with_load(dc13())
P_INT, P_EXH = 2.0e5, 2.2e5  # Pa
P = np.array([[-4.0, 50.0, 1.2, 6.0], [-2.5, 55.0, 1.0, 6.2], [-3.5, 52.0, 1.1, 5.9],
              [-3.0, 48.0, 0.9, 6.1], [-5.0, 58.0, 1.3, 6.0], [-2.0, 53.0, 1.0, 5.8]])


def _measurement(rpm=1600.0, loss=200.0, n_harm=24):
    """A Measurement whose harmonics and brake torque come from the estimator's own model,
    its valve-flow loss at the throttling prior's centre."""
    st = PressureSettings()
    g = make_grid(SPEC, st)
    om = rpm * math.pi / 30
    gl = np.array([1.02, 1.37, 1.30, throttling_dp_bar(rpm, P_INT, P_EXH, SPEC, FitOptions())])
    p = pressure_traces(P, gl, P_INT, P_EXH, SPEC, g, st)
    c = engine_harmonics(throw_torque(p, g, SPEC, om), g, SPEC, n_harm)[:, 1:]
    f = np.arange(1, n_harm + 1) * om / (4 * math.pi)
    h = np.concatenate([[om], np.sum(flywheel_response(SPEC, f) * c, axis=0)])
    im = np.sum(0.5 * (p + np.roll(p, -1, axis=1)) * (np.roll(g.V, -1) - g.V), axis=1) / SPEC.displacement_per_cylinder
    brake = np.sum(im) * SPEC.displacement_per_cylinder / (4 * math.pi) - loss
    return Measurement(rpm=rpm, omega_mean=om, speed_harm=h, p_int=P_INT, p_exh=P_EXH, brake_torque=float(brake),
                       oil_degC=90.0, grid_deg=np.arange(0, 720, 0.5), p_meas={}, n_cycles=50, wheel="synthetic")


def _pumping_bar(fit):
    """Mean over the cylinders of the fitted pumping loop, IMEP net − gross [bar]."""
    return float(np.mean([m["imep_net_pa"] - m["imep_gross_pa"] for m in fit.metrics])) / 1e5


def test_throttling_drop_scales_with_piston_speed_squared_and_density():
    opt = FitOptions()
    d1 = throttling_dp_bar(1000.0, P_INT, P_EXH, SPEC, opt)
    assert throttling_dp_bar(2000.0, P_INT, P_EXH, SPEC, opt) == pytest.approx(4 * d1, rel=1e-12)
    assert throttling_dp_bar(1000.0, 2 * P_INT, 2 * P_EXH, SPEC, opt) == pytest.approx(2 * d1, rel=1e-12)
    # physically small: a few hundredths to a few tenths of a bar on a heavy-duty diesel
    assert 0.01 < throttling_dp_bar(800.0, 1.1e5, 1.2e5, SPEC, opt) < 0.05
    assert 0.15 < throttling_dp_bar(1900.0, 3.2e5, 3.6e5, SPEC, opt) < 0.4
    meas = _measurement()
    mean, sigma = dp_pump_prior(meas, SPEC, opt)
    assert mean == pytest.approx(throttling_dp_bar(meas.rpm, P_INT, P_EXH, SPEC, opt))
    assert sigma < 0.06  # tight: 4/3 σ ≈ 0.08 bar of IMEP, far below the 0.4 bar of σ_loss = 40 N m
    assert dp_pump_prior(meas, SPEC, dataclasses.replace(opt, pump_from_flow=False)) == (0.1, 0.3)


def test_fitted_pumping_loop_follows_the_exhaust_manifold_channel():
    """Raising the measured exhaust-manifold pressure by 0.5 bar (speed and torque unchanged)
    lowers the fitted pumping work by about 0.5 bar, closer than with the old wide prior
    (0.1 ± 0.3 bar), under which the valve-flow loss takes part of the change."""
    meas = _measurement()
    shifts = {}
    for from_flow in (True, False):
        opt = FitOptions(max_nfev=100, uncertainty=False, pump_from_flow=from_flow)
        base = fit_working_point(meas, SPEC, opt)
        high = fit_working_point(dataclasses.replace(meas, p_exh=P_EXH + 0.5e5), SPEC, opt)
        shifts[from_flow] = _pumping_bar(high) - _pumping_bar(base)
        if from_flow:  # the exhaust stroke itself sits at the new manifold pressure plus the loss
            sel = (high.phi_deg > 220.0) & (high.phi_deg < 320.0)
            assert np.mean(high.pressure[:, sel] - base.pressure[:, sel]) / 1e5 == pytest.approx(0.5, abs=0.05)
    assert shifts[True] == pytest.approx(-0.5, abs=0.05), shifts
    assert abs(shifts[True] + 0.5) < abs(shifts[False] + 0.5), shifts


@pytest.mark.slow
def test_net_imep_bias_on_the_test_cell_within_measured_bound():
    """Signed net-IMEP bias (mean over the cylinders) of the default estimate with and
    without transducers within the bound measured on the grid, and the fitted pumping loop
    within 0.06 bar of the true one."""
    st = PressureSettings(step_deg=0.5)
    for rpm, load in [(800, 0.5), (1600, 0.5), (1900, 1.0)]:
        path = bench_path(rpm, load)
        bench = load_bench(path)
        truth = load_truth(truth_path_for(path))
        for tr in (True, False):
            res = estimate_bench(bench, method="combustion", wheel="optical", transducers=tr)
            fit, g = res.combustion, res.grid_deg
            p_true = true_cycle_averages(truth, g)[0]
            own = np.array([np.interp(np.mod(fit.phi_deg + SPEC.tdc_deg[i], 720.0), g, p_true[i], period=720.0)
                            for i in range(SPEC.n_cyl)])
            mt = metrics_batch(own, make_grid(SPEC, st), SPEC)
            mf = metrics_batch(fit.pressure, make_grid(SPEC, st), SPEC)
            bias = float(np.mean(mf["imep_net_pa"] - mt["imep_net_pa"])) / 1e5
            pump_err = float(np.mean((mf["imep_net_pa"] - mf["imep_gross_pa"])
                                     - (mt["imep_net_pa"] - mt["imep_gross_pa"]))) / 1e5
            # measured on the grid: +0.03 / -0.02 / -0.13 bar with transducers, +0.08 / -0.18 / -0.20 without
            assert abs(bias) < (0.15 if tr else 0.25), (rpm, load, tr, bias)
            assert abs(pump_err) < 0.06, (rpm, load, tr, pump_err)
