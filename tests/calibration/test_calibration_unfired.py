"""Inertia, oscillating mass and friction from an unfired record, against simulated
engine-off run-downs with known answers (no inertia, no friction reference given).

The record: the rigid crankshaft of the package's own models, J(θ) θ̈ + f(θ) θ̇² =
T_gas(θ) − T_f(ω) (Eq. 2.16, ``vsensor.models.torques.inertia`` /
``inertia_derivative_factor`` / ``gas_torque``), every cylinder an unfired polytrope
p = p_im (V_bdc/V)^κ between the BDCs around its firing TDC (κ = 1.30, p_im = 1 atm), a
known friction polynomial; classical RK4 in angle (0.5° steps, so the 6° teeth lie on the
grid), edge times of a 60−2 wheel quantised to 1 µs.

Measured (fixed κ = 1.30, the default p_im): DC13 1000 → 200 RPM (27 revolutions, 2.8 s,
81 windows): J_rot +0.003 % (0.1 σ), m_osc −0.01 % (0.07 σ), T_f within 0.02 % (≤ 1 σ).
One cylinder 80 × 80 mm 2500 → 700 RPM (134 revolutions, 67 windows): J_rot −0.05 %
(1.6 σ), m_osc −0.01 %, T_f within 0.05 % (1.6 σ). With the outer κ search: κ 1.298
(DC13) / 1.289 (one cylinder), J −0.6 % / −1.9 % (the search is decided but biased by the
speed estimate's noise; its 1-σ enters J's). A κ assumed 0.06 low (true 1.36) gives J
−14 %: the assumption dominates. Asserted: J 3 %, m_osc 15 %, T_f 10 %, errors within
3 × the reported 1-σ (fixed κ).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from vsensor.calibration.rundown import CylinderGeometry
from vsensor.calibration.unfired import ATMOSPHERE, identify_unfired, unfired_gas_torque
from vsensor.errors import DataError, VsensorError
from vsensor.models.torques import gas_torque, inertia
from vsensor.signals.wheel import Wheel
from vsensor.spec import dc13

sys.path.insert(0, str(Path(__file__).parents[1]))
from builders import simulate_rundown, unfired_pressures  # noqa: E402

W602 = Wheel("60-2", 60, 2, 0.0)
KAPPA = 1.30
DC13_COEF = (60.0, 0.3, 0.002)  # N m, N m s/rad, N m s^2/rad^2: ~110 N m at 1000 RPM (assumed)
ONE_COEF = (2.0, 0.01, 5e-5)


def one_cylinder():
    """A small single-cylinder diesel (80 × 80 mm, ε = 17; assumed values)."""
    return dc13().replace(
        name="one", n_cyl=1, bore=0.080, stroke=0.080, conrod_length=0.130, compression_ratio=17.0,
        firing_order=(1,), tdc_deg=(0.0,), stiffness=(0.3e6, 4.8e6, 6.6e6),
        relative_damping=(200.0, 4.0, 4.0), absolute_damping=(0.0, 0.05, 0.15, 0.1), m_piston=0.5,
        m_rod=0.4, rod_cg_to_big_end=0.035, crankshaft_inertia=0.01, damper_inertia=0.005,
        front_inertia=0.01, flywheel_inertia=0.12)


def pressures(theta, spec, p_im=ATMOSPHERE, kappa=KAPPA):
    """Unfired cylinder pressures [Pa], shape (n_cyl, N): polytrope between the BDCs."""
    return unfired_pressures(theta, spec, p_im, kappa)


def simulate(spec, coef, rpm0, rpm_end, kappa=KAPPA, step_deg=0.5, theta0_deg=-37.0, quant=1e-6):
    """An engine-off run-down (:func:`builders.simulate_rundown`): 60−2 edge times [s] and angles [rad]."""
    return simulate_rundown(spec, coef, rpm0, rpm_end, W602, kappa=kappa, p_im=ATMOSPHERE, step_deg=step_deg,
                            theta0_deg=theta0_deg, quant=quant)


@pytest.fixture(scope="module")
def dc13_rundown():
    spec = dc13()
    return spec, simulate(spec, DC13_COEF, 1000.0, 200.0)


@pytest.fixture(scope="module")
def one_rundown():
    spec = one_cylinder()
    return spec, simulate(spec, ONE_COEF, 2500.0, 700.0)


def _check(fit, spec, coef, n_sigma=3.0):
    assert fit.inertia == pytest.approx(spec.rotating_inertia, rel=0.03)
    assert fit.m_osc == pytest.approx(spec.m_osc, rel=0.15)
    w = np.linspace(*fit.omega_range, 7)
    tf = np.polynomial.polynomial.polyval(w, coef)
    assert np.allclose(fit.friction_torque(w), tf, rtol=0.10)
    # the reported 1-σ covers the errors
    assert abs(fit.inertia - spec.rotating_inertia) < n_sigma * fit.inertia_sigma
    assert abs(fit.m_osc - spec.m_osc) < n_sigma * fit.m_osc_sigma
    assert np.all(np.abs(fit.friction_torque(w) - tf) < n_sigma * fit.friction_sigma(w))


def test_six_cylinder_rundown_gives_inertia_mass_and_friction(dc13_rundown):
    spec, (te, th) = dc13_rundown
    fit = identify_unfired(te, spec, edge_angle=th)
    _check(fit, spec, DC13_COEF)
    assert fit.n_windows >= 3 * fit.n_parameters and fit.n_revolutions > 20
    lo, hi = fit.omega_range
    assert lo < 40.0 and hi > 100.0
    assert fit.used["intake_pressure_pa"] == ATMOSPHERE and "assumed" in fit.used["intake_pressure"]
    assert fit.used["kappa"] == KAPPA and "assumed" in fit.used["kappa_source"]
    assert fit.relative_residual < 0.05 and fit.gas_torque_amplitude > 500.0
    # the mean inertia adds the oscillating masses' mean share, Eq. (2.18)
    grid = np.radians(np.arange(0.0, 720.0, 0.1))
    assert fit.mean_inertia == pytest.approx(float(np.mean(inertia(grid, spec))), rel=0.01)
    # J scales with the assumed gas torque: a higher κ gives a larger J
    assert fit.kappa_sensitivity["inertia"] > 0


def test_single_cylinder_rundown(one_rundown):
    spec, (te, th) = one_rundown
    fit = identify_unfired(te, spec, edge_angle=th)
    _check(fit, spec, ONE_COEF)
    # a CylinderGeometry (one cylinder at TDC 0) works as well
    geom = CylinderGeometry(spec.bore, spec.stroke, spec.conrod_length, spec.compression_ratio)
    g = identify_unfired(te, geom, edge_angle=th, crankcase_pressure=spec.crankcase_pressure)
    assert g.inertia == pytest.approx(fit.inertia, rel=1e-6)


def test_known_mass_and_kappa_search(dc13_rundown):
    spec, (te, th) = dc13_rundown
    fixed = identify_unfired(te, spec, edge_angle=th, m_osc=spec.m_osc)
    assert fixed.m_osc == spec.m_osc and fixed.m_osc_sigma == 0.0
    assert fixed.inertia == pytest.approx(spec.rotating_inertia, rel=0.01)
    fk = identify_unfired(te, spec, edge_angle=th, fit_kappa=True)
    assert fk.kappa_fitted and fk.kappa == pytest.approx(KAPPA, abs=0.02)
    assert fk.inertia == pytest.approx(spec.rotating_inertia, rel=0.03)
    assert "fitted" in fk.used["kappa_source"]


def test_wheel_input_gives_the_same_angles(dc13_rundown):
    spec, (te, th) = dc13_rundown
    # the record starts at -37 deg: the wheel's gap at 0, the start revolution around -37
    fit = identify_unfired(te, spec, wheel=W602, reference_deg=-37.0)
    assert fit.inertia == pytest.approx(spec.rotating_inertia, rel=0.03)


def test_too_short_record_is_refused():
    spec = one_cylinder()
    te, th = simulate(spec, ONE_COEF, 2500.0, 2300.0)
    with pytest.raises(DataError, match="too few for 6 unknowns"):
        identify_unfired(te, spec, edge_angle=th)


def test_narrow_speed_span_is_refused_for_speed_dependent_friction(dc13_rundown):
    spec, (te, th) = dc13_rundown
    with pytest.raises(DataError, match="needs a span of at least 20 %"):
        identify_unfired(te, spec, edge_angle=th, speed_limits=(85.0, 105.0))
    # a constant drag over that stretch (where the true drag varies by 13 %) does not refuse,
    # but the misfit drag trend leaks into J (measured 1.84 instead of 2.89 kg m^2)
    fit = identify_unfired(te, spec, edge_angle=th, speed_limits=(85.0, 105.0), friction_degree=0)
    assert fit.n_windows < 40


def test_kappa_out_of_range_is_refused(dc13_rundown):
    spec, (te, th) = dc13_rundown
    with pytest.raises(VsensorError, match="not a polytropic exponent"):
        identify_unfired(te, spec, edge_angle=th, kappa=0.18)
    with pytest.raises(VsensorError, match="outside the search bounds"):
        identify_unfired(te, spec, edge_angle=th, kappa=1.6, fit_kappa=True)


def test_wrong_revolution_is_refused(one_rundown):
    """A one-cylinder record 360° off puts the compression at the gas-exchange TDC: the
    speed dips where the model has none and J comes out negative."""
    spec, (te, th) = one_rundown
    with pytest.raises(VsensorError, match="non-positive inertia.*angle frame"):
        identify_unfired(te, spec, edge_angle=th + 2 * math.pi)


def test_noise_too_strong_is_refused(one_rundown):
    """A 1 ms timer (1000 times coarser) leaves no usable gas-torque swing."""
    spec, (te, th) = one_rundown
    coarse = np.round(te / 1e-3) * 1e-3
    keep = np.concatenate([[True], np.diff(coarse) > 0])
    with pytest.raises(VsensorError, match="too weak|not positive|not resolved|non-positive"):
        identify_unfired(coarse[keep], spec, edge_angle=th[keep])


def test_gas_torque_is_the_package_model():
    spec = dc13()
    th = np.radians(np.arange(0.0, 720.0, 0.5))
    ours = unfired_gas_torque(th, spec, ATMOSPHERE, KAPPA, crankcase_pressure=spec.crankcase_pressure)
    ref = gas_torque(pressures(th, spec), th, spec)
    assert np.allclose(ours, ref, atol=1e-6 * np.max(np.abs(ref)))
    # conservative over a cycle with the valve events at BDC
    assert abs(np.trapezoid(ours, th)) < 1e-3 * np.max(np.abs(ours))
