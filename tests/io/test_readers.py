"""The table of recording readers and the library entry point: formats sniffed from the
file's name and first line, a clear error for an unknown or ambiguous file, a new format
by one registration, typed channels with units, and ``vsensor.io.read`` giving the same
bench data as the steps it chains."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vsensor.io
from vsensor.errors import DataError, VsensorError
from vsensor.io.raw import PhaseOptions, PickupOptions, PressureOptions, build_bench, decode_raw, \
    decode_recording, import_raw
from vsensor.io.readers import READERS, detect_format, read_recording, register_reader
from vsensor.io.recording import Channel, Recording
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import PickupModel, pickup_voltage, tooth_times

ENGINE = {"n_cyl": 1, "bore": 0.068, "stroke": 0.054, "conrod_length": 0.085, "compression_ratio": 9.0,
          "total_inertia": 0.08}
GAP = 57.0


def _motion():
    t = np.linspace(0.0, 0.4, 160001)
    lin = math.radians(-200.0) + 157.08 * t
    return t, lin - 0.1 * np.sin(lin / 2)  # slowest at firing TDC


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("readers")
    t, th = _motion()
    m = PickupModel(kind="conditioned", gap_end_deg=GAP)
    edges, _ = tooth_times(m, t, th)
    one = d / "teeth.csv"
    np.savetxt(one, edges, header="edge_time", comments="", fmt="%.9f")
    named = d / "named.csv"
    with open(named, "w") as fh:
        fh.write("index,edge_time\n")
        np.savetxt(fh, np.column_stack([np.arange(edges.size), edges]), delimiter=",", fmt="%.9f")
    ts, v = pickup_voltage(m, t, th, 100e3, seed=1)
    raw = d / "run.tsv"
    with open(raw, "w") as fh:
        fh.write("# logger\ntime\tpickup\tp_cyl\ns\tV\tV\n")
        np.savetxt(fh, np.column_stack([ts, v, 0.1 + 0 * ts]), delimiter="\t", fmt="%.7f")
    npz = d / "x.npz"
    npz.write_bytes(b"PK\x03\x04" + b"\0" * 20)
    mf4 = d / "x.mf4"
    mf4.write_bytes(b"MDF     4.10")
    blob = d / "x.bin"
    blob.write_bytes(b"\x00\xff\x10\x80" * 8)
    return {"one": one, "named": named, "raw": raw, "npz": npz, "mf4": mf4, "blob": blob, "ts": ts, "v": v}


def test_formats_are_sniffed(files):
    assert detect_format(files["one"]) == "edges"
    assert detect_format(files["named"]) == "edges"
    assert detect_format(files["raw"]) == "raw"
    assert detect_format(files["raw"], pickup_col="volts") == "raw"  # no edge column: still raw
    assert detect_format(files["npz"]) == "bench"
    assert detect_format(files["mf4"]) == "mdf"
    assert detect_format(files["one"], "raw") == "raw"  # a given format is taken


def test_unknown_missing_and_ambiguous_files_name_the_file(files, tmp_path):
    with pytest.raises(DataError, match=r"x\.bin.*no reader recognises"):
        detect_format(files["blob"])
    with pytest.raises(DataError, match="no such file"):
        detect_format(tmp_path / "none.csv")
    with pytest.raises(VsensorError, match="format must be one of"):
        detect_format(files["one"], "tdms")

    class Greedy:
        name, options = "greedy", ()

        def sniff(self, path, **options):
            return True

        def read(self, path):
            return Recording(str(path), self.name)

    register_reader(Greedy())
    try:
        with pytest.raises(DataError, match=r"teeth\.csv.*ambiguous: could be read as edges or greedy"):
            detect_format(files["one"])
    finally:
        READERS.pop("greedy")


def test_a_new_format_is_one_registration(tmp_path):
    f = tmp_path / "run.teeth"
    f.write_text("0.001 0.002 0.003 0.004")

    class Teeth:
        name, options = "teeth", ("scale",)

        def sniff(self, path, **options):
            return str(path).endswith(".teeth")

        def read(self, path, scale=1.0):
            vals = np.array(path.read_text().split(), float) * scale
            return Recording(str(path), self.name, (Channel("teeth", vals, "s", "edge_times"),))

    with pytest.raises(VsensorError, match="a reader needs 'read'"):
        register_reader(type("Half", (), {"name": "half", "options": (), "sniff": None})())
    register_reader(Teeth())
    try:
        rec = read_recording(f, scale=1e-3)
        assert rec.format == "teeth" and rec.edges.values[-1] == pytest.approx(4e-6)
        assert rec.wheel.positions_per_rev == 60 and rec.wheel.missing == 2  # default 60-2
        with pytest.raises(VsensorError, match="takes no option gain"):
            read_recording(f, gain=2.0)
    finally:
        READERS.pop("teeth")


def test_raw_recording_channels_are_typed_with_units(files):
    rec = vsensor.io.read_recording(files["raw"], pressure_cols=["p_cyl:1"], wheel="36-1", engine=ENGINE)
    assert rec.format == "raw" and rec.source == str(files["raw"])
    assert rec.pickup.unit == "V" and rec.pickup.kind == "pickup_voltage" and rec.pickup.name == "pickup"
    assert np.array_equal(rec.pickup.time, files["ts"]) and rec.edges is None and rec.crank is rec.pickup
    assert list(rec.pressure) == [1] and rec.pressure[1].unit == "V" and rec.pressure[1].name == "p_cyl"
    assert rec.wheel.positions_per_rev == 36 and rec.engine.spec.n_cyl == 1
    with pytest.raises(VsensorError, match="two channels are the pressure of cylinder 1"):
        Recording("f", "raw", (rec.pressure[1], rec.pressure[1]))
    with pytest.raises(VsensorError, match="kind must be one of"):
        Channel("x", np.zeros(3), kind="speed")


def test_read_chains_reader_decode_and_bench(files):
    bench = vsensor.io.read(files["one"], engine=ENGINE, gap_end_deg=GAP, load=0.3)
    assert bench.rpm == pytest.approx(1500.0, rel=0.01) and bench.load == pytest.approx(0.3)
    assert bench.meta["import"]["how"]["phase"] == "speed" and bench.meta["source"] == "teeth.csv"
    rec = read_recording(files["one"])
    ref = build_bench(decode_recording(rec, ENGINE, PhaseOptions(gap_end_deg=GAP)), bench.spec, load=0.3,
                      source="teeth.csv", engine_file="dict", engine_defaults=bench.meta["engine_defaults"])
    assert np.array_equal(ref.inductive_edge_times, bench.inductive_edge_times)
    with pytest.raises(VsensorError, match="needs its engine"):
        vsensor.io.read(files["one"], gap_end_deg=GAP)
    with pytest.raises(VsensorError, match="gap position"):
        vsensor.io.read(files["one"], engine=ENGINE)


def test_import_raw_keywords_equal_the_option_sets(files):
    w = Wheel("60-2", 60, 2, GAP)
    a = import_raw(files["ts"], files["v"], w, pickup_kind="pulse", phase_from="speed", file="f")
    b = decode_raw(files["ts"], files["v"], w, pickup=PickupOptions("pulse"), phase=PhaseOptions(phase_from="speed"),
                   pressure=PressureOptions(), file="f")
    assert np.array_equal(a.decode.angle, b.decode.angle) and a.how == b.how and a.gap_end_deg == b.gap_end_deg
