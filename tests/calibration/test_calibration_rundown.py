"""Run-down and motored-pressure identification against simulations with known answers.

Run-down: a one-cylinder four-stroke (68 × 54 mm, ε = 9, assumed small-engine values)
coasts down from 3000 to about 800 RPM under J ω̇ = T_gas(θ) − T_f(ω), T_f = a + bω + cω²,
with the motored gas spring (polytropic, n = 1.3, conservative) making the large
once-per-cycle speed swing. Edge times of a 60−2 wheel come from the ODE's dense output
(classical RK4 in angle, 0.5° steps). Measured errors of T_f over the fitted speed range
(97–308 rad/s): 0.004 % with J known, 0.008 % and J 0.004 % with a friction reference at
200 rad/s, 0.008 % and J 0.005 % with a second run-down carrying 0.04 kg m² more; through
the simulated inductive pickup voltage (noise 0.02 V) 0.004 %. The simulation is
noise-free in the model's own terms (constant J, conservative gas spring), so these are
the method's errors; asserted: 3 % (the brief's "few per cent").

Motored: (1) a trace of the constant-loss model itself (TDC offset 1.7°, n = 1.33, a
30 kPa transducer offset, 0.5 kPa noise): TDC within 0.01° (measured 0.0004°), n within
0.002; the default wall-heat-transfer shapes on it: TDC 0.019° off. (2) a single-zone
trace with Newton heat transfer to a 400 K wall (not the fitted model; true loss angle
0.30°): TDC 0.033° off (default ``wall`` loss shapes, ±40°; 0.075° with ``constant``),
0.030° with a 30 kPa offset fitted; fitted loss angle 0.377°; peak + fitted loss angle
0.028° off. Asserted: 0.05° (TDC), 0.1° (loss angle, peak method).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsensor.calibration.rundown import (
    CylinderGeometry,
    fit_motored,
    identify_rundown,
    polytropic_exponents,
    rundown_curve,
    rundown_segment,
)
from vsensor.errors import VsensorError
from vsensor.signals.pickup import decode_wheel, detect_edges, phase_from_speed, tdc_from_motored_peak
from vsensor.models.kinematics import cylinder_volume, cylinder_volume_derivative
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import PickupModel, pickup_voltage, tooth_angles_deg

GEOM = CylinderGeometry(bore=0.068, stroke=0.054, conrod_length=0.085, compression_ratio=9.0)
J_TRUE = 0.08  # kg m^2
COEF = np.array([1.5, 0.01, 4e-5])  # N m, N m s/rad, N m s^2/rad^2
W602 = Wheel("60-2", 60, 2, 0.0)


def gas_torque(theta):
    """Motored gas torque [N m] at crank angle θ [rad]: polytropic compression from BDC,
    expansion back to BDC, ambient otherwise (0 = firing TDC)."""
    phi = np.mod(theta + math.pi, 4 * math.pi) - math.pi
    vb = cylinder_volume(-math.pi, GEOM)
    p = np.where(np.abs(phi) < math.pi, 1e5 * (vb / cylinder_volume(phi, GEOM)) ** 1.3, 1e5)
    return (p - 1e5) * cylinder_volume_derivative(phi, GEOM)


def simulate_rundown(J, rpm0=3000.0, rpm_end=800.0, theta0_deg=-100.0, step_deg=0.5):
    """Run-down by classical RK4 in angle: dt/dθ = 1/ω, dω/dθ = (T_gas − T_f(ω))/(J ω).

    Returns (edge times [s], edge angles [deg] of the 60-2 wheel, grid times [s], grid
    angles [rad]); every tooth angle lies on the grid (step divides 6°)."""
    h = math.radians(step_deg)
    half = np.radians(theta0_deg + 0.5 * step_deg * np.arange(2 * 200 * 720))
    tg = gas_torque(half)  # on the half-step grid, 200 revolutions
    a, b, c = (float(x) for x in COEF)
    w = rpm0 * math.pi / 30
    w_end = rpm_end * math.pi / 30
    t = 0.0
    ts, ws = [t], [w]
    i = 0
    while w > w_end:
        def f(wv, tq):
            return (tq - (a + b * wv + c * wv * wv)) / (J * wv)
        k1 = f(w, tg[2 * i])
        k2 = f(w + 0.5 * h * k1, tg[2 * i + 1])
        k3 = f(w + 0.5 * h * k2, tg[2 * i + 1])
        k4 = f(w + h * k3, tg[2 * i + 2])
        # t' = 1/ω along the same stages
        t += h / 6 * (1 / w + 2 / (w + 0.5 * h * k1) + 2 / (w + 0.5 * h * k2) + 1 / (w + h * k3))
        w += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts.append(t)
        ws.append(w)
        i += 1
    th = np.radians(theta0_deg + step_deg * np.arange(len(ts)))
    tt = np.asarray(ts)
    ang = tooth_angles_deg(PickupModel(), theta0_deg, math.degrees(th[-1]))
    return np.interp(np.radians(ang), th, tt), ang, tt, th


@pytest.fixture(scope="module")
def rundowns():
    out = {}
    for name, J in (("base", J_TRUE), ("added", J_TRUE + 0.04)):
        t, ang, _, _ = simulate_rundown(J)
        dec = decode_wheel(t, W602, reference_deg=ang[0])
        assert np.allclose(np.degrees(dec.angle), ang)
        out[name] = (dec, rundown_curve(dec.edge_times, dec.angle))
    return out


def _tf(omega):
    return np.polynomial.polynomial.polyval(omega, COEF)


def test_known_inertia_gives_the_friction_curve(rundowns):
    dec, curve = rundowns["base"]
    fit = identify_rundown(curve, inertia=J_TRUE)
    w = np.linspace(*fit.omega_range, 7)
    assert np.allclose(fit.friction_torque(w), _tf(w), rtol=0.03)
    assert fit.reference == "inertia" and fit.rms_residual < 0.05


def test_friction_reference_gives_the_inertia(rundowns):
    dec, curve = rundowns["base"]
    w_ref = 200.0
    fit = identify_rundown(curve, friction_ref=(w_ref, float(_tf(w_ref))))
    assert fit.inertia == pytest.approx(J_TRUE, rel=0.03)
    w = np.linspace(*fit.omega_range, 7)
    assert np.allclose(fit.friction_torque(w), _tf(w), rtol=0.03)


def test_added_inertia_gives_both(rundowns):
    fit = identify_rundown(rundowns["base"][1], added_inertia=0.04, curve_added=rundowns["added"][1])
    assert fit.inertia == pytest.approx(J_TRUE, rel=0.03)
    w = np.linspace(100.0, 300.0, 5)
    assert np.allclose(fit.friction_torque(w), _tf(w), rtol=0.03)


def test_one_rundown_alone_is_not_enough(rundowns):
    with pytest.raises(VsensorError, match="only the ratio T_f/J"):
        identify_rundown(rundowns["base"][1])
    with pytest.raises(VsensorError, match="exactly one"):
        identify_rundown(rundowns["base"][1], inertia=0.1, friction_ref=(100.0, 3.0))


def test_compression_dip_tells_the_firing_revolution(rundowns):
    dec, _ = rundowns["base"]
    assert phase_from_speed(dec) == 0.0
    assert phase_from_speed(dec.shifted(360.0)) == 360.0


def test_rundown_through_the_pickup_voltage():
    t_e, ang, t, th = simulate_rundown(J_TRUE, rpm0=2500.0, rpm_end=900.0)
    ts, v = pickup_voltage(PickupModel(kind="inductive", noise_v=0.02), t, th, 100e3, seed=3)
    e = detect_edges(ts, v, kind="bipolar", file="rundown.csv", channel="pickup")
    dec = decode_wheel(e.times, W602, reference_deg=ang[0])
    fit = identify_rundown(rundown_curve(dec.edge_times, dec.angle), inertia=J_TRUE)
    w = np.linspace(*fit.omega_range, 5)
    assert np.allclose(fit.friction_torque(w), _tf(w), rtol=0.03)


def test_segment_with_steady_start_pitch_errors_and_quantisation():
    """A record as a logger gives it: 20 steady revolutions before switch-off, a wheel
    with 0.05° rms pitch errors, 1 MHz counter time stamps, and a slow tail cut by
    rundown_segment. Measured: T_f within 0.02 % (0.01 % without the pitch errors)."""
    t_e, ang, _, _ = simulate_rundown(J_TRUE, rpm_end=300.0)
    w0 = 3000.0 * math.pi / 30
    pre = np.arange(-20 * 58, 0)  # steady running before switch-off: 20 revolutions
    ang_pre = ang[0] + (pre // 58) * 360.0 + ang[np.mod(pre, 58)] - ang[0]
    t_pre = (ang_pre - ang[0]) * math.pi / 180 / w0
    err = np.random.default_rng(1).normal(0.0, 0.05, 60)
    slot = np.mod(np.round(ang / 6.0), 60).astype(int)
    t_err = np.radians(err[slot]) / (np.gradient(np.radians(ang), t_e))  # time shift of each tooth
    times = np.round(np.concatenate([t_pre, t_e + t_err]) * 1e6) / 1e6
    seg = rundown_segment(times, 58, min_speed=90.0)
    dec = decode_wheel(times[seg], W602, reference_deg=0.0)
    fit = identify_rundown(rundown_curve(dec.edge_times, dec.angle), inertia=J_TRUE)
    w = np.linspace(*fit.omega_range, 7)
    assert fit.omega_range[0] >= 90.0
    assert np.allclose(fit.friction_torque(w), _tf(w), rtol=0.03)


# ----------------------------------------------------------------------------- motored
def _own(th_deg, tdc_deg):
    return np.mod(th_deg - tdc_deg + 360.0, 720.0) - 360.0


def test_motored_fit_recovers_tdc_offset_and_exponent():
    th = np.arange(0.0, 3 * 720.0, 0.1)
    tdc, n, k = 1.7, 1.33, 0.05
    phi = _own(th, tdc)
    vb = cylinder_volume(-math.pi, GEOM)
    closed = np.abs(phi) < 180.0
    p = np.where(closed, 1e5 * (vb / cylinder_volume(np.radians(phi), GEOM)) ** n
                 * np.exp(-k * np.radians(phi + 180.0)), 1e5)
    meas = p + 3e4 + np.random.default_rng(0).normal(0.0, 500.0, p.size)
    fit = fit_motored(th, meas, GEOM, tdc_guess_deg=0.0, loss_model="constant")
    assert fit.tdc_deg == pytest.approx(tdc, abs=0.01)
    assert fit.exponent == pytest.approx(n, abs=0.002)
    assert fit.pressure_offset == pytest.approx(3e4, abs=1e3)
    assert fit.loss_angle_deg > 0.2  # the loss term puts the peak before TDC
    peak = tdc_from_motored_peak(th, meas, loss_angle_deg=fit.loss_angle_deg)
    assert peak == pytest.approx(tdc, abs=0.05)
    # the default (wall heat-transfer) loss shapes on this trace
    assert fit_motored(th, meas, GEOM).tdc_deg == pytest.approx(tdc, abs=0.05)


def single_zone_motored(gamma=1.35, h=400.0, t_wall=400.0, rpm=1500.0):
    """Motored pressure [Pa] against own angle [deg] (−180…180) of a single zone with
    Newton heat transfer h [W/m² K] to a wall at t_wall [K] (Woschni-free, assumed)."""
    w = rpm * math.pi / 30
    r_gas = 287.0
    v_bdc = cylinder_volume(-math.pi, GEOM)
    m = 1e5 * v_bdc / (r_gas * 300.0)

    def rhs(phi, y):
        p = y[0]
        v = cylinder_volume(phi, GEOM)
        dv = cylinder_volume_derivative(phi, GEOM)
        x = GEOM.clearance_volume / GEOM.piston_area + (v - GEOM.clearance_volume) / GEOM.piston_area
        area = 2 * GEOM.piston_area + math.pi * GEOM.bore * x
        temp = p * v / (m * r_gas)
        dq = -h * area * (temp - t_wall) / w  # J/rad into the gas
        return [-gamma * p / v * dv + (gamma - 1) / v * dq]

    phi = np.radians(np.arange(-180.0, 180.0 + 1e-9, 0.1))
    sol = solve_ivp(rhs, (phi[0], phi[-1]), [1e5], t_eval=phi, rtol=1e-10, atol=1e-3)
    return np.degrees(sol.t), sol.y[0]


def test_motored_fit_on_a_heat_transfer_trace():
    phi, p = single_zone_motored()
    tdc = -0.6
    th = phi + tdc
    fit = fit_motored(th, p, GEOM, tdc_guess_deg=0.0, fit_offset=False)
    assert fit.tdc_deg == pytest.approx(np.mod(tdc, 720.0), abs=0.05)
    off = fit_motored(th, p + 3e4, GEOM, tdc_guess_deg=0.0)
    assert off.tdc_deg == pytest.approx(np.mod(tdc, 720.0), abs=0.05)
    assert off.pressure_offset == pytest.approx(3e4, abs=2e3)
    assert 1.2 < fit.exponent < 1.4
    assert 0.1 < fit.loss_angle_deg < 1.5
    true_peak_before_tdc = -phi[np.argmax(p)]
    assert fit.loss_angle_deg == pytest.approx(true_peak_before_tdc, abs=0.1)
    assert tdc_from_motored_peak(th, p, loss_angle_deg=fit.loss_angle_deg) == pytest.approx(
        np.mod(tdc, 720.0), abs=0.1)
    nc, ne = polytropic_exponents(phi, p, GEOM)
    assert 1.2 < nc < 1.4 and 1.2 < ne < 1.45


# ----------------------------------------------------------------------------- refusals
def test_exact_three_window_rundown_is_refused():
    """Three windows fit a three-coefficient drag exactly (no residual to judge it by): such
    fits once gave a friction anywhere between 0.2 and 8.8 N m, silently."""
    from vsensor.calibration.rundown import RundownCurve

    w = np.array([100.0, 130.0, 160.0])
    curve = RundownCurve(w, _tf(w) / J_TRUE, np.array([0.0, 1.0, 2.0]), 2)
    with pytest.raises(VsensorError, match="3 windows .* too few for 3 unknowns, needs at least 9"):
        identify_rundown(curve, inertia=J_TRUE)
    with pytest.raises(VsensorError, match="too few"):
        identify_rundown(curve, friction_ref=(130.0, float(_tf(130.0))))
    with pytest.raises(VsensorError, match="too few"):
        identify_rundown(curve, added_inertia=0.04, curve_added=curve)
    # enough windows but a 10 % speed span: only the mean drag
    w = np.linspace(150.0, 165.0, 12)
    narrow = RundownCurve(w, _tf(w) / J_TRUE, np.arange(12.0), 2)
    with pytest.raises(VsensorError, match="needs at least 20 %"):
        identify_rundown(narrow, inertia=J_TRUE)
    assert identify_rundown(narrow, inertia=J_TRUE, degree=0).n_windows == 12


def test_fit_reports_windows_sigma_and_what_it_used(rundowns):
    _, curve = rundowns["base"]
    fit = identify_rundown(curve, friction_ref=(200.0, float(_tf(200.0))))
    assert fit.n_windows == curve.omega.size >= 9
    assert fit.used["reference"] == "friction_ref" and fit.used["friction_ref_rad_s"] == 200.0
    assert 0 < fit.inertia_sigma < 0.01 * fit.inertia
    assert abs(fit.inertia - J_TRUE) < 5 * fit.inertia_sigma + 1e-4 * J_TRUE
    assert fit.coefficients_sigma.shape == fit.coefficients.shape
    assert identify_rundown(curve, inertia=J_TRUE).inertia_sigma == 0.0


def test_motored_exponent_out_of_range_is_refused():
    """A trace with a gain 1000 times too small and its offset in Pa (pegged, no offset
    fitted) looks almost flat: the fit gives n = 0.013, which must not be accepted."""
    th = np.arange(0.0, 3 * 720.0, 0.1)
    phi = _own(th, 1.7)
    vb = cylinder_volume(-math.pi, GEOM)
    p = np.where(np.abs(phi) < 180.0, 1e5 * (vb / cylinder_volume(np.radians(phi), GEOM)) ** 1.33
                 * np.exp(-0.05 * np.radians(phi + 180.0)), 1e5)
    with pytest.raises(VsensorError, match=r"exponent of 0\.01.*outside the physical 1\.1-1\.45.*gain"):
        fit_motored(th, p * 1e-3 + 1e5, GEOM, fit_offset=False, loss_model="constant")
    with pytest.raises(VsensorError, match=r"exponent of 0\.67"):  # a 10 bar offset left in
        fit_motored(th, p + 10e5, GEOM, fit_offset=False, loss_model="constant")
    ok = fit_motored(th, p, GEOM, fit_offset=False, loss_model="constant")
    assert ok.exponent == pytest.approx(1.33, abs=0.01)


def test_motored_fit_states_an_honest_one_sigma():
    """The motored fit's 1-σ of TDC and exponent describe its scatter over noise draws —
    including a transducer noise correlated over ten samples, which a white-noise covariance
    would understate several-fold — and shrink with more cycles."""
    th3 = np.arange(0.0, 3 * 720.0, 0.1)
    vb = cylinder_volume(-math.pi, GEOM)

    def trace(th, seed):
        phi = _own(th, 1.7)
        p = np.where(np.abs(phi) < 180.0, 1e5 * (vb / cylinder_volume(np.radians(phi), GEOM)) ** 1.33
                     * np.exp(-0.05 * np.radians(phi + 180.0)), 1e5)
        noise = np.convolve(np.random.default_rng(seed).normal(0.0, 3000.0, p.size), np.ones(10) / np.sqrt(10),
                            mode="same")
        return p + 3e4 + noise

    fits = [fit_motored(th3, trace(th3, s), GEOM, tdc_guess_deg=0.0, loss_model="constant") for s in range(16)]
    tdc_err = np.array([f.tdc_deg - 1.7 for f in fits])
    n_err = np.array([f.exponent - 1.33 for f in fits])
    tdc_sig = np.median([f.tdc_sigma_deg for f in fits])
    n_sig = np.median([f.exponent_sigma for f in fits])
    assert 0.6 < tdc_sig / tdc_err.std() < 2.0
    assert 0.6 < n_sig / n_err.std() < 2.0
    assert all(f.samples > 1000 for f in fits)
    th12 = np.arange(0.0, 12 * 720.0, 0.1)
    longer = fit_motored(th12, trace(th12, 99), GEOM, tdc_guess_deg=0.0, loss_model="constant")
    assert longer.tdc_sigma_deg < 0.7 * tdc_sig
