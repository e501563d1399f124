"""The rigid shaft's angle-domain energy balance (exact at any swing) against the
small-swing linearisation, on a single cylinder whose speed swings by ~10 %."""

import dataclasses
import math

import numpy as np
import pytest

from vsensor.estimators.combustion import (FitOptions, Measurement, PressureSettings, fit_working_point,
                                           make_grid, nominal_loss_torque, pressure_traces)
from vsensor.estimators.energy import (energy_equivalent_speed, fit_speed_harmonics, kinetic_energy,
                                       rigid_torque_balance, speed_squared_from_edges, swing_ratio)
from vsensor.models.crankshaft import rigid_body_free_motion
from vsensor.models.torques import gas_torque, inertia, inertia_derivative_factor
from vsensor.analysis import combustion_metrics
from vsensor.testcell.engines import single_cylinder


def _rigid_single(rpm=1500.0):
    """A stiff-shafted single cylinder without a load side: the estimator's own mechanics."""
    s = single_cylinder().spec
    return s.replace(load=None, stiffness=tuple(100 * k for k in s.stiffness))


def test_free_rolling_shaft_has_zero_net_torque_in_the_energy_form_but_not_in_the_linear_one():
    s = _rigid_single()
    th = np.linspace(0.0, 4 * math.pi, 2881)
    w_mean = 2 * math.pi * 1500 / 60
    om, _ = rigid_body_free_motion(th, w_mean, s)
    dom2 = np.gradient(om**2, th)
    exact = rigid_torque_balance(th, om**2, dom2, s)
    j_lin = float(np.sum(s.node_inertias))
    linear = j_lin * w_mean * np.gradient(om, th) + inertia_derivative_factor(th, s) * w_mean**2
    scale = np.max(np.abs(inertia_derivative_factor(th, s))) * w_mean**2
    assert np.max(np.abs(exact[5:-5])) < 1e-4 * scale
    assert np.max(np.abs(linear)) > 1e-3 * scale  # second order in the (small) free-rolling swing
    # kinetic energy is conserved
    e = kinetic_energy(th, om, s)
    assert np.ptp(e) < 1e-9 * e.mean()


def test_speed_squared_from_tooth_times_of_a_known_motion():
    # θ(t) = ω0 t + a sin(k t): exact edge times on a 36-tooth wheel by root finding
    w0, a, k = 150.0, 0.02, 300.0
    edges = np.deg2rad(np.arange(0.0, 720.0, 10.0))
    t = edges / w0
    for _ in range(30):
        t = t - (w0 * t + a * np.sin(k * t) - edges) / (w0 + a * k * np.cos(k * t))
    th, w2, dw2 = speed_squared_from_edges(edges, t)
    tm = np.interp(th, edges, t)
    true_w = w0 + a * k * np.cos(k * tm)
    np.testing.assert_allclose(np.sqrt(w2), true_w, rtol=2e-3)
    with pytest.raises(Exception, match="increase"):
        speed_squared_from_edges(edges[::-1], t)


def test_energy_equivalent_speed_is_the_speed_itself_for_a_small_swing():
    s = _rigid_single()
    th = np.linspace(0.0, 4 * math.pi, 1440, endpoint=False)
    w = 150.0 + 1e-3 * np.sin(th)
    w_eq = energy_equivalent_speed(th, w, s, 150.0)
    j = inertia(th, s) / float(np.sum(s.node_inertias))
    np.testing.assert_allclose(w_eq - 150.0, j * (w - 150.0), rtol=1e-5)


def _synthetic_point(spec, rpm, q_kj, soc=-8.0, dur=45.0):
    """Exact rigid-shaft motion of a known pressure trace (the fit's own pressure model):
    d/dθ[½ J ω²] = T_gas − T_loss, the mean cycle's speed harmonics as a bench gives them."""
    st = PressureSettings()
    fine = dataclasses.replace(st, step_deg=0.5)
    g = make_grid(spec, fine)
    p_int, p_exh = 1.0e5, 1.08e5
    glob = np.array([1.0, 1.37, 1.31, 0.05])
    p_own = pressure_traces(np.array([[soc, dur, 1.0, q_kj]]), glob, p_int, p_exh, spec, g, fine)[0]
    theta = np.deg2rad(g.phi_deg + 360.0)  # engine angle 0..720 (cylinder 1: TDC at 0 = own angle 0 at 360 deg)
    own = g.phi_deg
    th_eng = np.deg2rad(np.mod(own, 720.0))
    order = np.argsort(th_eng)
    th_eng, p_eng = th_eng[order], p_own[order]
    t_gas = gas_torque(p_eng[None, :], th_eng, spec)
    t_loss = float(np.mean(t_gas))
    net = t_gas - t_loss
    w_mean = 2 * math.pi * rpm / 60
    de = np.concatenate([[0.0], np.cumsum(0.5 * (net[1:] + net[:-1]) * np.diff(th_eng))])
    e0 = 0.5 * float(np.mean(inertia(th_eng, spec))) * w_mean**2
    om = np.sqrt(2 * (e0 + de) / inertia(th_eng, spec))
    om *= w_mean / np.mean(om)
    # recompute with the corrected level so the balance is exact at this mean speed
    e0 = 0.5 * inertia(th_eng[:1], spec)[0] * om[0] ** 2
    om = np.sqrt(2 * (e0 + de) / inertia(th_eng, spec))
    c = np.fft.rfft(om)[:25] / om.size
    loss_nom = nominal_loss_torque(rpm, 90.0, spec)
    grid_deg = np.rad2deg(th_eng)
    meas = Measurement(rpm=float(np.real(c[0])) * 60 / (2 * math.pi), omega_mean=float(np.real(c[0])),
                       speed_harm=c, p_int=p_int, p_exh=p_exh, brake_torque=t_loss - loss_nom, oil_degC=90.0,
                       grid_deg=grid_deg, p_meas={}, n_cycles=20, wheel="optical")
    ref = combustion_metrics(p_eng, grid_deg, spec, tdc_deg=0.0)
    return meas, ref


@pytest.mark.parametrize("rpm, q_kj", [(1500.0, 0.95), (1200.0, 0.7)])
def test_energy_form_is_right_where_the_linear_form_is_not(rpm, q_kj):
    spec = _rigid_single()
    meas, ref = _synthetic_point(spec, rpm, q_kj)
    swing = swing_ratio(meas.speed_harm)
    assert swing > 0.05  # a large swing: the single cylinder's ~10 %
    errs = {}
    for form in ("linear", "energy"):
        opt = FitOptions(use_transducers=False, uncertainty=False, speed_form=form, use_balance=False)
        m = fit_working_point(meas, spec, opt).metrics[0]
        errs[form] = (m["imep_net_pa"] / ref["imep_net_pa"] - 1, m["ca50_deg"] - ref["ca50_deg"],
                      m["p_max_pa"] / ref["p_max_pa"] - 1)
    print(rpm, f"swing {swing:.3f}", {k: np.round(v, 4) for k, v in errs.items()})
    imep_e, ca50_e, pmax_e = errs["energy"]
    imep_l, ca50_l, pmax_l = errs["linear"]
    # measured (1500 RPM): energy IMEP +0.7 %, CA50 -0.53 deg, Pmax +1.3 %;
    # linear +3.3 %, -2.26 deg, +9.7 %
    assert abs(imep_e) < 0.02 and abs(ca50_e) < 0.8 and abs(pmax_e) < 0.03
    assert abs(ca50_l) > 2 * abs(ca50_e) and abs(pmax_l) > 2 * abs(pmax_e) and abs(imep_l) > abs(imep_e)
    assert abs(ca50_l) > 1.5 and abs(pmax_l) > 0.05


def test_auto_form_keeps_multi_cylinder_engines_linear():
    from vsensor.spec import dc13
    c = np.zeros(25, complex)
    c[0], c[6] = 84.0, 2.5  # a 12 % swing
    assert fit_speed_harmonics(c, dc13(), 84.0, "auto")[1] == "linear"
    assert fit_speed_harmonics(c, _rigid_single(), 84.0, "auto")[1] == "energy"
    with pytest.raises(Exception, match="speed_form"):
        fit_speed_harmonics(c, dc13(), 84.0, "exact")
