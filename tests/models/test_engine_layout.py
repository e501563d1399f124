"""V engines in the engine description: TDCs from the geometry, validation, the per-throw
torsional model, the bank kinematics and the piston-pin offset."""

import math

import numpy as np
import pytest

from vsensor.io.engine import load_engine, save_engine_file
from vsensor.models.crankshaft import TorsionalModel, assemble_inputs
from vsensor.models.kinematics import (bank_cylinder_angles, cylinder_angles, piston_acceleration,
                                       piston_position, piston_velocity)
from vsensor.models.torques import gas_torque, inertia
from vsensor.spec import EngineSpec, SpecError, dc13
from vsensor.testcell.engines import v6, v8


def _v8(**kw):
    base = dict(name="v8", n_cyl=8, bank_angle_deg=90.0, cylinders_per_throw=2,
                throw_angles_deg=(0.0, 270.0, 90.0, 180.0), firing_order=(1, 5, 4, 2, 6, 3, 7, 8), tdc_deg=(),
                stiffness=(3e5, 4e6, 3e6, 3e6, 3e6, 6e6), relative_damping=(200, 4, 4, 4, 4, 4),
                absolute_damping=(0, .05, .15, .15, .15, .15, .1))
    base.update(kw)
    return EngineSpec(**base)


def test_v8_tdcs_follow_the_cross_plane_crank_and_fire_every_90_degrees():
    s = _v8()
    fo = s.firing_order
    tdc = np.array(s.tdc_deg)
    assert tdc[0] == 0.0
    seq = tdc[np.array(fo) - 1]
    np.testing.assert_allclose(np.diff(np.r_[seq, 720.0]), 90.0)
    # a bank-B cylinder reaches TDC one bank angle after its bank-A neighbour on the same throw (mod 360)
    for a in range(4):
        assert (tdc[a + 4] - tdc[a]) % 360.0 == pytest.approx(90.0)
    assert s.n_throws == 4 and len(s.node_names) == 7


def test_v6_split_pins_make_a_90_degree_v6_fire_evenly():
    s = v6().spec
    seq = np.array(s.tdc_deg)[np.array(s.firing_order) - 1]
    np.testing.assert_allclose(np.diff(np.r_[seq, 720.0]), 120.0)
    common = s.replace(split_pin_deg=0.0, tdc_deg=())  # a common pin: the uneven 90/150 deg V6
    seq0 = np.sort(common.tdc_deg)
    assert sorted(set(np.round(np.diff(np.r_[seq0, 720.0]), 6))) == [90.0, 150.0]


@pytest.mark.parametrize("change, field, words", [
    (dict(firing_order=(1, 2, 3, 4, 5, 6, 7, 8)), "firing_order", "does not match the crank geometry"),
    (dict(tdc_deg=(0, 90, 180, 270, 360, 450, 540, 630)), "tdc_deg", "does not match the crank geometry"),
    (dict(throw_angles_deg=(0.0, 90.0)), "throw_angles_deg", "one per crank throw"),
    (dict(cylinders_per_throw=3), "cylinders_per_throw", "must be 1"),
    (dict(bank_angle_deg=0.0), "bank_angle_deg", "two banks"),
    (dict(pin_offset=0.2), "pin_offset", "cannot turn"),
    (dict(cylinder_throws=(1, 1, 2, 3, 1, 2, 3, 4), cylinder_banks=(0,) * 4 + (1,) * 4), "cylinder_throws",
     "two cylinders sit on throw 1"),
])
def test_a_layout_that_does_not_fit_is_refused_naming_the_field(change, field, words):
    with pytest.raises(SpecError) as e:
        _v8(**change)
    assert e.value.field == field
    assert words in str(e.value) and f"EngineSpec.{field}" in str(e.value)


def test_explicit_tdcs_consistent_with_the_geometry_are_accepted():
    s = _v8()
    assert _v8(tdc_deg=s.tdc_deg) == s


def test_inline_engine_description_and_its_file_are_unchanged():
    d = dc13().to_dict()
    for key in ("bank_angle_deg", "cylinders_per_throw", "split_pin_deg", "throw_angles_deg", "pin_offset"):
        assert key not in d  # the grid cache keys and older engine files read the same
    assert EngineSpec.from_dict(d) == dc13()
    # the DC13 described by its throws (1&6, 2&5, 3&4) gives the same TDCs
    assert dc13().replace(throw_angles_deg=(0.0, 120.0, 240.0, 240.0, 120.0, 0.0)).tdc_deg == dc13().tdc_deg


@pytest.mark.parametrize("make", [v8, v6])
def test_v_engine_round_trips_through_the_engine_file(tmp_path, make):
    spec = make().spec
    path = tmp_path / "engine.json"
    save_engine_file(path, spec.to_dict())
    assert load_engine(path).spec == spec


def test_a_minimal_v8_engine_file_derives_its_tdcs(tmp_path):
    path = tmp_path / "v8.toml"
    path.write_text("n_cyl = 8\nbore = 0.13\nstroke = 0.154\nconrod_length = 0.255\ncompression_ratio = 17.5\n"
                    "bank_angle_deg = 90.0\ncylinders_per_throw = 2\nthrow_angles_deg = [0.0, 270.0, 90.0, 180.0]\n"
                    "firing_order = [1, 5, 4, 2, 6, 3, 7, 8]\nflywheel_inertia = 2.6\npin_offset = 0.0009\n")
    spec = load_engine(path).spec
    assert spec.tdc_deg == _v8().tdc_deg and spec.pin_offset == 0.0009 and len(spec.stiffness) == 6


@pytest.mark.parametrize("spec", [dc13(), _v8(), v6().spec, dc13().replace(pin_offset=0.001)])
def test_bank_angles_from_the_geometry_equal_the_tdc_angles(spec):
    th = np.linspace(0.0, 4 * math.pi, 97)
    np.testing.assert_allclose(bank_cylinder_angles(th, spec), cylinder_angles(th, spec), atol=1e-12)


def test_throw_node_carries_the_sum_of_its_cylinders_torques():
    s = _v8()
    rng = np.random.default_rng(0)
    per_cyl = rng.normal(size=(8, 5))
    u = assemble_inputs(s, per_cyl)
    assert u.shape == (7, 5)
    np.testing.assert_allclose(u[2:6], per_cyl[:4] + per_cyl[4:])
    # both cylinders of a throw see the same throw -> flywheel response
    h = TorsionalModel(s).throw_to_flywheel_frequency_response([50.0, 300.0])
    np.testing.assert_array_equal(h[0], h[4])
    assert not np.allclose(h[0], h[1])


def test_inline_torsional_inputs_are_bit_identical():
    s = dc13()
    x = np.random.default_rng(1).normal(size=(6, 7))
    u = assemble_inputs(s, x)
    assert np.array_equal(u[2:8], x)


def test_v8_gas_torque_uses_each_cylinders_own_bank_angle():
    s = _v8()
    th = np.deg2rad(np.arange(0.0, 720.0, 0.5))
    p = np.full((8, th.size), 2e5)
    p[4] = 50e5  # only cylinder 5 (bank B, throw 1) pressurised
    t = gas_torque(p, th, s, per_cylinder=True)[4]
    own = np.rad2deg(cylinder_angles(th, s)[4]) % 720.0
    # its lever vanishes at its own TDC (90 deg) and BDC, not cylinder 1's
    assert abs(np.interp(90.0, np.rad2deg(th), t)) < 1e-6 * np.max(np.abs(t))
    assert np.all(own[np.rad2deg(th) == 90.0] == 0.0)
    assert inertia(th, s).min() > 0


def test_pin_offset_kinematics_are_consistent_and_zero_offset_is_the_thesis_form():
    s = dc13().replace(pin_offset=0.0009)
    th = np.linspace(-math.pi, 3 * math.pi, 100001)
    x, v, a = piston_position(th, s), piston_velocity(th, s), piston_acceleration(th, s)
    h = th[1] - th[0]
    assert piston_position(0.0, s) == pytest.approx(0.0, abs=1e-15)
    assert abs(float(piston_velocity(0.0, s))) < 1e-15  # own angle 0 = the piston's TDC
    assert x.min() >= -1e-15
    np.testing.assert_allclose(np.gradient(x, h)[1:-1], v[1:-1], atol=2e-9)
    np.testing.assert_allclose(np.gradient(v, h)[1:-1], a[1:-1], atol=2e-9)
    # the offset makes the stroke asymmetric: BDC is no longer at 180 deg
    i_bdc = np.argmax(x[(th > 0) & (th < 2 * math.pi)])
    assert abs(np.rad2deg(th[(th > 0) & (th < 2 * math.pi)][i_bdc]) - 180.0) > 0.05
    # exact stroke of the offset slider: sqrt((l+r)^2 - e^2) - sqrt((l-r)^2 - e^2)
    l, r, e = s.conrod_length, s.crank_radius, s.pin_offset
    assert x.max() == pytest.approx(math.sqrt((l + r) ** 2 - e * e) - math.sqrt((l - r) ** 2 - e * e), rel=1e-9)
    s0 = dc13()
    assert np.array_equal(piston_velocity(th, s0), piston_velocity(th, s0.replace(pin_offset=0.0)))
