"""Text-column readers: layouts (CSV, TSV, whitespace, units line or units in the header,
comments, no header), a tooth-time CSV, and errors that name the file, column and line;
and the raw path from a text file: a 100 kHz pickup column decoded to the known edges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsensor.errors import DataError
from vsensor.signals.pickup import decode_wheel, detect_edges
from vsensor.io.tabular import read_columns, read_edge_times
from vsensor.signals.wheel import Wheel
from vsensor.testcell.pickup import PickupModel, pickup_voltage, tooth_times


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("sep", [",", "\t", ";", "   "])
def test_layouts_with_units_line_and_comments(tmp_path, sep):
    body = sep.join(["time", "pickup", "pressure"]) + "\n" + sep.join(["s", "V", "V"]) + "\n"
    body = "# logger export\n\n" + body + "# a comment in between\n"
    body += "\n".join(sep.join(f"{x:.6g}" for x in (i * 1e-5, math.sin(i), 0.5 + i)) for i in range(5))
    t = read_columns(write(tmp_path, "run.txt", body))
    assert t.names == ("time", "pickup", "pressure")
    assert t.units == {"time": "s", "pickup": "V", "pressure": "V"}
    assert np.allclose(t.column("time"), np.arange(5) * 1e-5)
    assert np.allclose(t.column("pressure"), 0.5 + np.arange(5))
    assert t.lines[0] == 6  # 1-based file line of the first data row


def test_units_in_header_and_no_header(tmp_path):
    t = read_columns(write(tmp_path, "a.csv", "time [s],pickup (V)\n0,1\n1e-5,2\n"))
    assert t.names == ("time", "pickup") and t.units == {"time": "s", "pickup": "V"}
    t = read_columns(write(tmp_path, "b.txt", "0 1 2\n3 4 5\n"))
    assert t.names == ("col0", "col1", "col2") and np.allclose(t.column("col2"), [2, 5])
    t = read_columns(write(tmp_path, "c.csv", "a,b,c\n1,2,3\n"), columns=["c", "a"])
    assert t.names == ("c", "a") and set(t.data) == {"c", "a"}


def test_errors_name_file_column_and_line(tmp_path):
    p = write(tmp_path, "bad.csv", "time,pickup\ns,V\n0,1\n1e-5,x2\n")
    with pytest.raises(DataError, match=r"bad\.csv: channel 'pickup': line 4: 'x2' is not a number"):
        read_columns(p)
    p = write(tmp_path, "short.csv", "time,pickup\n0,1\n1e-5\n")
    with pytest.raises(DataError, match=r"short\.csv: line 3: 1 values, the header has 2"):
        read_columns(p)
    with pytest.raises(DataError, match=r"channel 'pressure': no such column \(columns: time, pickup\)"):
        read_columns(write(tmp_path, "ok.csv", "time,pickup\n0,1\n")).column("pressure")
    with pytest.raises(DataError, match="no such file"):
        read_columns(tmp_path / "missing.csv")
    with pytest.raises(DataError, match="only comments"):
        read_columns(write(tmp_path, "empty.csv", "# nothing\n\n"))
    with pytest.raises(DataError, match="no data rows"):
        read_columns(write(tmp_path, "hdr.csv", "time,pickup\n"))


def test_edge_time_csv(tmp_path):
    t = np.cumsum(np.full(100, 1e-3))
    p = write(tmp_path, "edges.csv", "edge_time_us\n" + "\n".join(f"{x * 1e6:.3f}" for x in t))
    assert np.allclose(read_edge_times(p, scale=1e-6), t)
    p = write(tmp_path, "edges2.csv", "tooth,time [ms]\n" + "\n".join(f"{i},{x * 1e3:.6f}" for i, x in enumerate(t)))
    assert np.allclose(read_edge_times(p), t)  # "time", unit ms
    bad = t.copy()
    bad[40] = bad[38]
    p = write(tmp_path, "edges3.csv", "time\n" + "\n".join(f"{x:.9f}" for x in bad))
    with pytest.raises(DataError, match=r"edges3\.csv: channel 'time': line 42: edge time .* does not increase"):
        read_edge_times(p)
    p = write(tmp_path, "edges4.csv", "a,b\n1,2\n3,4\n")
    with pytest.raises(DataError, match="which column"):
        read_edge_times(p)


def test_raw_pickup_text_file_round_trip(tmp_path):
    """100 kHz columns written as a logger would, read back and decoded to the known edges."""
    rpm = 1200.0
    w0 = rpm * math.pi / 30
    t = np.arange(0.0, 0.25, 1e-6)
    th = w0 * t - 0.1 * np.sin(w0 * t / 2)
    m = PickupModel(kind="conditioned", weak_factor=0.25)
    ts, v = pickup_voltage(m, t, th, 100e3, seed=4)
    p = tmp_path / "raw.tsv"
    np.savetxt(p, np.column_stack([ts, v]), delimiter="\t", fmt=["%.7f", "%.5f"],
               header="time\tpickup\ns\tV", comments="")
    tab = read_columns(p)
    e = detect_edges(tab.column("time"), tab.column("pickup"), file=tab.path, channel="pickup")
    true, _ = tooth_times(m, t, th)
    assert e.times.size == true.size
    assert np.max(np.abs(e.times - true)) * w0 < math.radians(0.03)
    assert np.all(np.diff(decode_wheel(e.times, Wheel("60-2", 60, 2)).gaps) == 58)
