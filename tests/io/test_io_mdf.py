"""ASAM MDF4 reading: a small ``.mf4`` written with asammdf itself (pickup voltage and
pressure voltage at 100 kHz, a cam channel, an edge-time channel in another group) is read
back through TOML and JSON channel maps and decoded to the known edges; bad maps, missing
channels and a missing asammdf give messages that say what to do."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from vsensor.errors import DataError, VsensorError
from vsensor.io import mdf as mdfio
from vsensor.signals.pickup import decode_wheel, detect_edges, phase_from_cam
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import PickupModel, pickup_voltage, tooth_times

asammdf = pytest.importorskip("asammdf")

RPM = 1800.0
W0 = RPM * math.pi / 30


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    t = np.arange(0.0, 0.3, 1e-6)
    th = math.radians(-30.0) + W0 * t - 0.1 * np.sin(W0 * t / 2)
    m = PickupModel(kind="inductive")
    ts, v = pickup_voltage(m, t, th, 100e3, seed=5)
    true, ang = tooth_times(m, t, th)
    phi = np.mod(np.degrees(np.interp(ts, t, th)) + 360.0, 720.0) - 360.0
    pv = 0.2 + 2.0 * np.exp(-0.5 * (phi / 25.0) ** 2)  # transducer voltage
    cam_t = np.interp(np.radians(90.0 + 720.0 * np.arange(0, 3)), th, t)
    cam_t = cam_t[cam_t < t[-1]]
    cam_v = np.zeros_like(ts)
    for tc in cam_t:
        cam_v[(ts >= tc) & (ts < tc + 1e-3)] = 5.0
    path = tmp_path_factory.mktemp("mdf") / "run.mf4"
    mdf = asammdf.MDF(version="4.10")
    mdf.append([asammdf.Signal(v.astype(np.float32), ts, name="CrankSensor", unit="V"),
                asammdf.Signal(pv.astype(np.float32), ts, name="Cyl1_P", unit="V"),
                asammdf.Signal(cam_v.astype(np.float32), ts, name="Cam", unit="V")],
               comment="100 kHz")
    mdf.append([asammdf.Signal(true, np.arange(true.size, dtype=float), name="CrankEdges", unit="s")],
               comment="edges")
    mdf.save(path, overwrite=True)
    mdf.close()
    return path, true, ang, cam_t


def test_read_back_and_decode_through_a_toml_map(recording, tmp_path):
    path, true, ang, cam_t = recording
    cmap = tmp_path / "channels.toml"
    cmap.write_text('pickup = "CrankSensor"\npickup_kind = "bipolar"\ncam = "Cam"\n'
                    'edge_times = "CrankEdges"\n[pressure]\n1 = "Cyl1_P"\n')
    rec = mdfio.read_mdf(path, cmap)
    pk = rec.get("pickup")
    assert pk.unit == "V" and pk.time.size == pk.samples.size == 29999  # 0.3 s at 100 kHz
    assert np.allclose(np.diff(pk.time), 1e-5)
    assert set(rec.pressure) == {1} and rec.pressure[1].samples.max() > 2.0
    assert np.array_equal(rec.get("edge_times").samples, true)
    e = detect_edges(pk.time, pk.samples, kind=rec.channel_map.pickup_kind, file=rec.path,
                     channel=pk.name)
    assert e.times.size == true.size
    assert np.max(np.abs(e.times - true)) * W0 < math.radians(0.03)
    dec = decode_wheel(e.times, Wheel("60-2", 60, 2), reference_deg=ang[0] + 360.0)
    cam = rec.get("cam")
    cam_edges = detect_edges(cam.time, cam.samples, kind="pulse").times
    assert np.allclose(cam_edges, cam_t, atol=1.5e-5)
    assert phase_from_cam(dec, cam_edges, 90.0) == 360.0


def test_json_map_and_group_selection(recording, tmp_path):
    path, true, _, _ = recording
    cmap = tmp_path / "channels.json"
    cmap.write_text(json.dumps({"edge_times": {"name": "CrankEdges", "group": 1},
                                "pressure": "Cyl1_P"}))
    rec = mdfio.read_mdf(path, cmap)
    assert np.array_equal(rec.get("edge_times").samples, true) and 1 in rec.pressure
    assert "CrankSensor" in mdfio.list_channels(path)


def test_missing_channel_names_file_role_and_channels(recording):
    path = recording[0]
    with pytest.raises(DataError, match=r"run\.mf4: channel 'Crank': not in the file \(mapped as "
                                        r"pickup in dict; channels: .*CrankSensor"):
        mdfio.read_mdf(path, {"pickup": "Crank"})


def test_bad_maps_and_files(recording, tmp_path):
    with pytest.raises(VsensorError, match=r"unknown channel-map keys \['pickpu'\]"):
        mdfio.load_channel_map({"pickpu": "x"})
    with pytest.raises(VsensorError, match="names no crank channel"):
        mdfio.load_channel_map({"cam": "Cam"})
    with pytest.raises(VsensorError, match="pickup_kind"):
        mdfio.load_channel_map({"pickup": "a", "pickup_kind": "square"})
    bad = tmp_path / "m.toml"
    bad.write_text("pickup = \n")
    with pytest.raises(VsensorError, match="not a valid TOML"):
        mdfio.load_channel_map(bad)
    with pytest.raises(DataError, match="no such file"):
        mdfio.read_mdf(tmp_path / "none.mf4", {"pickup": "a"})
    junk = tmp_path / "junk.mf4"
    junk.write_bytes(b"not an mdf file at all" * 10)
    with pytest.raises(DataError, match=r"junk\.mf4: not a readable MDF file"):
        mdfio.read_mdf(junk, {"pickup": "a"})


def test_without_asammdf_the_error_says_how_to_install(monkeypatch, recording):
    monkeypatch.setitem(sys.modules, "asammdf", None)  # import asammdf -> ImportError
    with pytest.raises(VsensorError, match="pip install asammdf"):
        mdfio.read_mdf(recording[0], {"pickup": "CrankSensor"})
