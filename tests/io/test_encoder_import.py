"""Angle-encoder recordings: gapless N-0 wheels, the time-per-degree formats (CSV, .mat,
MDF4 with an angle channel), the TDC convention, manifold and torque channels, and the
edges format honouring --pressure."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from vsensor.errors import DataError, VsensorError
from vsensor.io import read
from vsensor.io.raw import encoder_frame, parse_wheel
from vsensor.io.engine import save_engine_file
from vsensor.io.bench import load_bench
from vsensor.signals.channels import pegged_pressure
from vsensor.testcell.encoder import encoder_columns, write_encoder_recording
from vsensor.testcell.grid import bench_path


@pytest.fixture(scope="module")
def bench():
    return load_bench(bench_path(1200, 0.5))


@pytest.fixture(scope="module")
def engine(bench, tmp_path_factory):
    p = tmp_path_factory.mktemp("eng") / "engine.json"
    save_engine_file(p, bench.spec.to_dict())
    return p


def _imported(bench, engine, tmp_path, name="enc.csv", **kw):
    opts = {k: kw.pop(k) for k in list(kw) if k in ("step_deg", "tdc_deg", "wrap_deg", "index")}
    f = write_encoder_recording(bench, tmp_path / name, **opts)
    return read(f, engine=engine, pressure_cols=["p_cyl1:1"], intake_col="p_int", torque_col="torque",
                tdc_deg=opts.get("tdc_deg", 0.0), **kw)


def test_gapless_wheel_is_representable():
    w = parse_wheel("360-0")
    assert (w.positions_per_rev, w.missing, w.pitch_deg) == (360, 0, 1.0)
    with pytest.raises(VsensorError, match="0 <= M < N"):
        parse_wheel("360-360")


def test_encoder_frame_unwraps_and_refuses_lost_stamps():
    a = np.mod(np.arange(2000) * 0.5 + 100.0, 720.0)
    frame, step, period, _ = encoder_frame(a.size, a)
    assert step == 0.5 and period == 720.0
    np.testing.assert_allclose(frame, 100.0 + 0.5 * np.arange(2000))
    frame, _, period, _ = encoder_frame(a.size, np.mod(a, 360.0))
    assert period == 360.0 and np.allclose(np.diff(frame), 0.5)
    lost = np.delete(a, 777)
    with pytest.raises(DataError, match="sample 778: the angle steps 1 deg, the encoder 0.5 deg"):
        encoder_frame(lost.size, lost)
    with pytest.raises(DataError, match="does not divide 360"):
        encoder_frame(100, np.arange(100) * 0.7)
    idx = (np.mod(np.arange(2000) * 0.5 + 100.0, 360.0) == 0).astype(float)  # index at 260 deg of the count
    frame, _, period, origin = encoder_frame(a.size, None, idx, 0.5)
    assert origin == "index pulse" and period == 360.0 and frame[np.argmax(idx)] == 0.0


def test_encoder_csv_round_trip(bench, engine, tmp_path):
    """A 1 deg encoder of a test-cell point imports to the same pressure, intake pressure and
    brake torque as the bench recorded (the pressure pegged to the recorded intake)."""
    b = _imported(bench, engine, tmp_path, step_deg=1.0)
    assert b.meta["sensors"]["inductive"]["teeth"] == 360 and b.meta["sensors"]["inductive"]["missing"] == 0
    assert "intake_pressure" not in b.meta["import"]["missing_channels"]
    a = b.pressure_angle_deg
    ref = pegged_pressure(bench, 1)
    # the grids coincide (both start at cylinder 1's firing TDC of the record's first whole cycle)
    m = min(a.size, bench.pressure_angle_deg.size)
    np.testing.assert_allclose(a[:m], bench.pressure_angle_deg[:m])
    k = np.arange(m) % 10 == 0  # the encoder's own 1 deg steps
    d = (b.pressure[1][:m] - ref[:m])[k].reshape(-1, 720)  # per cycle
    assert np.max(np.abs(d - np.median(d, axis=1, keepdims=True))) < 50.0  # the trace itself: exact
    assert np.max(np.abs(d)) < 0.05e5  # the pegging (windows of 1 deg samples vs 0.1 deg): within 0.05 bar
    np.testing.assert_allclose(b.intake_pressure[:m][k], bench.intake_pressure[:m][k], rtol=0, atol=1.0)
    np.testing.assert_allclose(b.brake_torque[:5], bench.brake_torque[:5], rtol=1e-3)  # steps mixed at the ends
    # the edges' crank angle: the first edge at its place, one degree apart
    first = b.meta["sensors"]["inductive"]["first_edge_deg"]
    assert 0.0 <= first < 1.0


def test_tdc_convention_and_wrap_give_the_same_bench(bench, engine, tmp_path):
    ref = _imported(bench, engine, tmp_path, "a.csv", step_deg=0.5)
    shifted = _imported(bench, engine, tmp_path, "b.csv", step_deg=0.5, tdc_deg=90.0)
    rev = _imported(bench, engine, tmp_path, "c.csv", step_deg=0.5, wrap_deg=360.0, phase_from="pressure")
    assert shifted.meta["import"]["how"]["phase"] == "angle column"
    assert rev.meta["import"]["how"]["phase"] == "pressure"
    for b in (shifted, rev):
        m = min(b.pressure_angle_deg.size, ref.pressure_angle_deg.size)
        np.testing.assert_allclose(b.pressure[1][:m], ref.pressure[1][:m], atol=1.0)
    with pytest.raises(VsensorError, match="tdc_deg .--tdc-deg DEG"):
        read(tmp_path / "a.csv", engine=engine, pressure_cols=["p_cyl1:1"])


def test_mat_file_reads_as_the_csv(bench, engine, tmp_path):
    cols = encoder_columns(bench, step_deg=1.0)
    f = tmp_path / "enc.mat"
    scipy.io.savemat(f, {"angle": cols["angle"], "time": cols["time"], "p_cyl1": cols["p_cyl1"],
                         "p_int": cols["p_int"]})
    b = read(f, engine=engine, pressure_cols=["p_cyl1:1"], intake_col="p_int", tdc_deg=0.0)
    c = _imported(bench, engine, tmp_path, step_deg=1.0)
    np.testing.assert_allclose(b.pressure[1], c.pressure[1], atol=2.0)  # the CSV rounds to 1e-6 bar
    with pytest.raises(DataError, match="p_cyl9.*no such column"):
        read(f, engine=engine, pressure_cols=["p_cyl9:1"], tdc_deg=0.0)


def test_edges_format_honours_pressure(bench, engine, tmp_path):
    """A time-per-degree file without angle column is the edges format of a 360-0 wheel; its
    pressure column is read (formerly silently ignored) and phases the record."""
    cols = encoder_columns(bench, step_deg=1.0)
    f = tmp_path / "edges.csv"
    f.write_text("edge_time,p\n" + "\n".join(f"{t:.9f},{p:.1f}" for t, p in zip(cols["time"], cols["p_cyl1"])))
    b = read(f, format="edges", engine=engine, wheel="360-0", pressure_cols=["p:1"], tdc_deg=0.0,
             phase_from="pressure")
    assert b.pressure[1].size and b.meta["import"]["how"]["phase"] == "pressure"
    p_max = float(np.max(b.pressure[1]))
    assert 120e5 < p_max < 145e5  # the working point's peak pressure (about 131 bar)


def test_mdf_angle_channel(bench, engine, tmp_path):
    asammdf = pytest.importorskip("asammdf")
    cols = encoder_columns(bench, step_deg=1.0)
    mdf = asammdf.MDF(version="4.10")
    t = cols["time"]
    mdf.append([asammdf.Signal(cols["angle"], t, name="CrankAngle", unit="deg"),
                asammdf.Signal(cols["p_cyl1"] / 1e5, t, name="P1", unit="bar"),
                asammdf.Signal(cols["p_int"] / 1e5, t, name="MAP", unit="bar")])
    f = tmp_path / "enc.mf4"
    mdf.save(f, overwrite=True)
    b = read(f, engine=engine, map={"angle": "CrankAngle", "pressure": {"1": "P1"}, "intake_pressure": "MAP"},
             tdc_deg=0.0)
    c = _imported(bench, engine, tmp_path, step_deg=1.0)
    np.testing.assert_allclose(b.pressure[1], c.pressure[1], atol=2.0)
    np.testing.assert_allclose(b.intake_pressure, c.intake_pressure, atol=2.0)


def test_import_refuses_options_its_format_does_not_take(bench, engine, tmp_path):
    import subprocess
    import sys
    f = write_encoder_recording(bench, tmp_path / "enc.csv", step_deg=1.0)
    r = subprocess.run([sys.executable, "-m", "vsensor", "import", str(f), "--engine", str(engine), "--format",
                        "raw", "--index-col", "idx", "-o", str(tmp_path / "x.npz")], capture_output=True, text=True)
    assert r.returncode == 2 and "the raw format takes no --index-col" in r.stderr
    assert not (tmp_path / "x.npz").exists()
