"""Working-point files (vsensor.io.bench, book chapter "Data"): round trips, the bench/truth
split, atomic writes and one clear DataError for every kind of bad input.

The working points here are built by a tiny synthetic constructor (an engine turning at
constant speed), never by the slow test cell."""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

import vsensor
from vsensor.errors import DataError
from vsensor.io.atomic import _place
from vsensor.io.bench import (
    load_bench,
    load_truth,
    save_bench,
    save_truth,
    save_working_point,
    summary,
    truth_path_for,
    validate_bench,
    working_point_name,
)

from builders import bench_content, make_bench, make_truth, write_npz

BOOK_DATA = Path(__file__).resolve().parents[2] / "book" / "data.md"


@pytest.fixture
def wp(tmp_path):
    """A saved working point: (bench_path, truth_path, bench, truth)."""
    bench = make_bench()
    truth = make_truth(bench)
    bp, tp = save_working_point(bench, truth, tmp_path / working_point_name(1200, 0.5))
    return bp, tp, bench, truth


def assert_clear(err: DataError, path: Path, channel: str | None, *words: str):
    msg = str(err)
    assert path.name in msg, msg
    if channel is not None:
        assert err.channel == channel and f"'{channel}'" in msg, msg
    for w in words:
        assert w.lower() in msg.lower(), f"{w!r} not in {msg!r}"


# ----------------------------------------------------------------------------- names
def test_working_point_name_and_truth_path():
    assert working_point_name(800, 0.5) == "wp_0800rpm_050pct"
    assert working_point_name(1900, 1.0) == "wp_1900rpm_100pct"
    assert working_point_name(1200, 0.25) == "wp_1200rpm_025pct"
    with pytest.raises(ValueError):
        working_point_name(1200, 50)
    assert truth_path_for("d/wp.npz") == Path("d/wp.truth.npz")
    assert truth_path_for("d/wp.truth.npz") == Path("d/wp.truth.npz")
    assert truth_path_for("d/wp") == Path("d/wp.truth.npz")


# ----------------------------------------------------------------------------- round trip
def test_round_trip_bench_and_truth(wp):
    bp, tp, bench, truth = wp
    assert bp.name == "wp_1200rpm_050pct.npz" and tp.name == "wp_1200rpm_050pct.truth.npz"
    got = load_bench(bp)
    for key in ("optical_edge_times", "inductive_edge_times", "cam_pulse_times",
                "pressure_angle_deg", "intake_pressure", "exhaust_pressure", "brake_torque",
                "oil_temp_degC", "coolant_temp_degC"):
        np.testing.assert_array_equal(getattr(got, key), getattr(bench, key), err_msg=key)
    assert got.optical_first_edge_deg == bench.optical_first_edge_deg
    assert sorted(got.pressure) == [1, 6]
    for c in (1, 6):
        np.testing.assert_array_equal(got.pressure[c], bench.pressure[c])
    assert got.meta == json.loads(json.dumps(bench.meta))
    assert got.spec == bench.spec
    assert (got.rpm, got.load, got.n_cycles) == (1200.0, 0.5, 2)
    assert got.path == str(bp)

    t = load_truth(bp)  # the bench path is accepted too
    assert t.path == str(tp)
    for key in ("pressure_angle_deg", "pressures", "time", "node_angle", "node_speed", "gas_torque"):
        np.testing.assert_array_equal(getattr(t, key), getattr(truth, key), err_msg=key)
    np.testing.assert_array_equal(t.extra["dyno_torque"], truth.extra["dyno_torque"])
    assert t.meta == truth.meta
    assert load_truth(tp).pressures.shape == (6, bench.pressure_angle_deg.size)


def test_uncompressed_round_trip(tmp_path):
    bench = make_bench(n_cycles=1)
    p = save_bench(bench, tmp_path / "plain", compress=False)
    assert p.name == "plain.npz"
    with zipfile.ZipFile(p) as z:
        assert all(i.compress_type == zipfile.ZIP_STORED for i in z.infolist())
    np.testing.assert_array_equal(load_bench(p).pressure[6], bench.pressure[6])


def test_working_point_writes_the_bench_stored_and_the_truth_deflated(tmp_path):
    """Bench files are stored (read without inflating), truth files deflated; a deflated
    bench file (as written before) reads back to the same arrays, and so does a stored
    truth file with its 2-D arrays."""

    bench = make_bench(n_cycles=3)
    bp, tp = save_working_point(bench, make_truth(bench), tmp_path / "wp")
    with zipfile.ZipFile(bp) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
    with zipfile.ZipFile(tp) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}
    old = save_bench(bench, tmp_path / "old", compress=True)
    a, b = load_bench(bp), load_bench(old)
    for key in ("optical_edge_times", "inductive_edge_times", "cam_pulse_times", "pressure_angle_deg",
                "intake_pressure", "exhaust_pressure", "brake_torque"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
        assert getattr(a, key).dtype == np.float64
    for c in bench.pressure:
        np.testing.assert_array_equal(a.pressure[c], b.pressure[c])
    t = load_truth(save_truth(load_truth(tp), tmp_path / "plain", compress=False))
    np.testing.assert_array_equal(t.pressures, load_truth(tp).pressures)
    np.testing.assert_array_equal(t.node_speed, load_truth(tp).node_speed)


def test_stored_fortran_array_reads_back(tmp_path):
    p = tmp_path / "f.npz"
    a = np.asfortranarray(np.arange(12.0).reshape(3, 4))
    with zipfile.ZipFile(p, "w", zipfile.ZIP_STORED) as z:
        with z.open("meta.npy", "w") as m:
            np.lib.format.write_array(m, np.array('{"format_version": "1.0"}'))
        with z.open("x.npy", "w") as m:
            np.lib.format.write_array(m, a)
    from vsensor.io.bench import _open_npz, _read_array

    with _open_npz(p) as npz:
        got = _read_array(npz, "x", p)
    np.testing.assert_array_equal(got, a)


def test_bench_loader_never_sees_truth(wp):
    bp, tp, _, _ = wp
    got = load_bench(bp)
    truth_fields = {"pressures", "node_speed", "node_angle", "gas_torque", "true_engine", "time"}
    assert not truth_fields & set(vars(got))
    assert "true_engine" not in got.meta
    assert sorted(got.pressure) == [1, 6]  # only the instrumented cylinders
    with np.load(bp, allow_pickle=False) as z:
        assert not truth_fields & set(z.files)
    tp.unlink()
    again = load_bench(bp)  # works without its truth file
    np.testing.assert_array_equal(again.optical_edge_times, got.optical_edge_times)
    with pytest.raises(DataError, match="no such file"):
        load_truth(bp)


def test_load_bench_refuses_truth_file(wp):
    _, tp, _, _ = wp
    with pytest.raises(DataError) as e:
        load_bench(tp)
    assert_clear(e.value, tp, None, "truth file")


def test_truth_file_is_not_a_bench_file(wp, tmp_path):
    """Renamed to look like a bench file, the truth file still fails as a bench file."""
    _, tp, _, _ = wp
    fake = tmp_path / "renamed.npz"
    fake.write_bytes(tp.read_bytes())
    with pytest.raises(DataError) as e:
        load_bench(fake)
    assert "meta" in str(e.value) or "missing" in str(e.value)


def test_summary_is_one_line(wp):
    bp, _, bench, _ = wp
    s = summary(load_bench(bp))
    assert "\n" not in s
    for word in ("wp_1200rpm_050pct.npz", "1200 rpm", "50 %", "2 cycles", "optical 2881 edges",
                 "pressure cyl 1,6"):
        assert word in s, s
    duration = bench.optical_edge_times[-1] - bench.optical_edge_times[0]
    assert f"{duration:.3f} s" in s and abs(duration - 0.2) < 1e-12  # 4 revs at 20 rev/s


# ----------------------------------------------------------------------------- atomic writes
def test_refuses_to_overwrite_and_leaves_content(wp):
    bp, tp, bench, truth = wp
    before = (bp.read_bytes(), tp.read_bytes())
    other = make_bench(rpm=800)
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        save_working_point(other, make_truth(other), bp)
    with pytest.raises(FileExistsError):
        save_bench(other, bp)
    with pytest.raises(FileExistsError):
        save_truth(make_truth(other), bp)
    assert (bp.read_bytes(), tp.read_bytes()) == before
    # only the truth file exists: still refused, nothing written
    bp.unlink()
    with pytest.raises(FileExistsError, match="truth"):
        save_working_point(other, make_truth(other), bp)
    assert not bp.exists()
    # overwrite=True replaces both
    save_working_point(other, make_truth(other), bp, overwrite=True)
    assert load_bench(bp).rpm == 800.0
    assert sorted(p.name for p in bp.parent.iterdir()) == [bp.name, tp.name]


def test_no_temp_files_left_and_invalid_data_not_written(tmp_path):
    bench = make_bench(n_cycles=1)
    save_working_point(bench, make_truth(bench), tmp_path / "a")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "a.truth.npz"]
    bad = make_bench(n_cycles=1)
    bad.optical_edge_times = bad.optical_edge_times.copy()
    bad.optical_edge_times[5] = np.nan
    with pytest.raises(DataError, match="NaN"):
        save_working_point(bad, make_truth(bad), tmp_path / "b")
    bad_truth = make_truth(bench)
    bad_truth.node_speed = bad_truth.node_speed[:, :-1]
    with pytest.raises(DataError, match="node_speed"):
        save_working_point(bench, bad_truth, tmp_path / "c")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "a.truth.npz"]


def test_failed_write_removes_temp_file(tmp_path, monkeypatch):
    bench = make_bench(n_cycles=1)

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np.lib.format, "write_array", boom)
    with pytest.raises(OSError, match="disk full"):
        save_working_point(bench, make_truth(bench), tmp_path / "x")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- bad input
def _saved(tmp_path, name="wp.npz", mutate=None, meta_mutate=None, drop=()):
    """Write the synthetic bench with plain numpy after changing some channels."""
    arrays, meta = bench_content(make_bench())
    if mutate:
        mutate(arrays)
    if meta_mutate:
        meta_mutate(meta)
    for k in drop:
        arrays.pop(k)
    return write_npz(tmp_path / name, arrays, meta)


@pytest.mark.parametrize("channel", ["optical_edge_times", "optical_first_edge_deg",
                                     "inductive_edge_times", "cam_pulse_times",
                                     "pressure_angle_deg", "pressure_cyl6"])
def test_missing_channel(tmp_path, channel):
    p = _saved(tmp_path, drop=[channel])
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, channel, "missing")


@pytest.mark.parametrize("channel", ["optical_edge_times", "inductive_edge_times", "cam_pulse_times"])
def test_non_monotonic_edge_times(tmp_path, channel):
    n = {}

    def swap(a):
        t = a[channel].copy()
        t[-2], t[-1] = t[-1], t[-2]
        a[channel] = t
        n["last"] = t.size - 1

    p = _saved(tmp_path, mutate=swap)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, channel, "not monotonic", f"index {n['last']}")


@pytest.mark.parametrize("channel", ["optical_edge_times", "inductive_edge_times", "pressure_angle_deg"])
def test_duplicated_edge_times(tmp_path, channel):
    def dup(a):
        t = a[channel].copy()
        t[1] = t[0]
        a[channel] = t

    p = _saved(tmp_path, mutate=dup)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, channel, "duplicated", "index 1")


@pytest.mark.parametrize("bad,word", [(np.nan, "NaN"), (np.inf, "Inf"), (-np.inf, "Inf")])
@pytest.mark.parametrize("channel", ["optical_edge_times", "pressure_cyl1", "intake_pressure",
                                     "brake_torque", "optical_first_edge_deg"])
def test_nan_and_inf(tmp_path, channel, bad, word):
    def poison(a):
        x = a[channel].astype(float).copy()
        x.reshape(-1)[-1] = bad
        a[channel] = x

    p = _saved(tmp_path, mutate=poison)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, channel, word)


@pytest.mark.parametrize("channel,mutate", [
    ("pressure_cyl6", lambda a: a.__setitem__("pressure_cyl6", a["pressure_cyl6"][:-1])),
    ("exhaust_pressure", lambda a: a.__setitem__("exhaust_pressure", a["exhaust_pressure"][:-10])),
    ("brake_torque", lambda a: a.__setitem__("brake_torque", a["brake_torque"][:1])),
    ("coolant_temp_degC", lambda a: a.__setitem__("coolant_temp_degC", np.ones(3))),
    ("optical_edge_times", lambda a: a.__setitem__("optical_edge_times", a["optical_edge_times"][:1000])),
])
def test_inconsistent_lengths(tmp_path, channel, mutate):
    p = _saved(tmp_path, mutate=mutate)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, channel, "inconsistent length")


def test_grid_shorter_than_n_cycles(tmp_path):
    """Every on-grid channel cut consistently, but the grid no longer spans n_cycles."""
    def cut(a):
        for k in list(a):
            if k in ("pressure_angle_deg", "intake_pressure", "exhaust_pressure") or k.startswith("pressure_cyl"):
                a[k] = a[k][:7200]

    p = _saved(tmp_path, mutate=cut)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "pressure_angle_deg", "inconsistent length", "n_cycles")


def test_wrong_dimensions_and_dtype(tmp_path):
    p = _saved(tmp_path, "a.npz", mutate=lambda a: a.__setitem__("pressure_cyl1", np.vstack([a["pressure_cyl1"]] * 2)))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "pressure_cyl1", "1-D")
    p = _saved(tmp_path, "b.npz", mutate=lambda a: a.__setitem__("optical_first_edge_deg", np.zeros(2)))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "optical_first_edge_deg", "scalar")
    p = _saved(tmp_path, "c.npz", mutate=lambda a: a.__setitem__("brake_torque", np.array(["a", "b"])))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "brake_torque", "numeric")


@pytest.mark.parametrize("version", ["2.0", "0.9", 1, None])
def test_unknown_version(tmp_path, version):
    p = _saved(tmp_path, meta_mutate=lambda m: m.__setitem__("format_version", version))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "meta", "unknown format_version", repr(version))


def test_metadata_problems(tmp_path):
    p = _saved(tmp_path, "a.npz", meta_mutate=lambda m: m.pop("format_version"))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "meta", "format_version")
    p = _saved(tmp_path, "b.npz", meta_mutate=lambda m: m["setpoint"].pop("rpm"))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "meta", "setpoint.rpm")
    p = _saved(tmp_path, "c.npz", meta_mutate=lambda m: m["engine"].__setitem__("bore", -1))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "meta", "engine", "bore")
    p = _saved(tmp_path, "d.npz", meta_mutate=lambda m: m["sensors"]["pressure"].__setitem__("cylinders", [1]))
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "pressure_cyl6", "not listed")
    arrays, meta = bench_content(make_bench())
    p = write_npz(tmp_path / "e.npz", arrays, None)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "meta", "missing")
    arrays["meta"] = np.array("{not json")
    p = write_npz(tmp_path / "f.npz", arrays, None)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "meta", "not valid JSON")


def test_truncated_file(wp, tmp_path):
    bp, _, _, _ = wp
    data = bp.read_bytes()
    for frac in (0.5, 0.9, 0.999):
        cut = tmp_path / f"cut_{frac}.npz"
        cut.write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(DataError) as e:
            load_bench(cut)
        assert_clear(e.value, cut, None, "truncated")


def test_corrupt_member(tmp_path):
    """A damaged byte inside one array: the error names that array."""
    bench = make_bench(n_cycles=1)
    p = save_bench(bench, tmp_path / "ok", compress=False)
    data = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as z:
        info = z.getinfo("brake_torque.npy")
    data[info.header_offset + 30 + len(info.filename) + 130] ^= 0xFF  # inside the payload
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(DataError) as e:
        load_bench(bad)
    assert_clear(e.value, bad, "brake_torque", "corrupt")


def test_empty_missing_and_foreign_files(tmp_path):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(DataError) as e:
        load_bench(empty)
    assert_clear(e.value, empty, None, "empty file")
    with pytest.raises(DataError) as e:
        load_bench(tmp_path / "nothere.npz")
    assert_clear(e.value, tmp_path / "nothere.npz", None, "no such file")
    with pytest.raises(DataError) as e:
        load_bench(tmp_path)
    assert_clear(e.value, tmp_path, None, "not a regular file")
    text = tmp_path / "notes.npz"
    text.write_text("rpm,load\n1200,0.5\n")
    with pytest.raises(DataError) as e:
        load_bench(text)
    assert_clear(e.value, text, None, "not an .npz")
    npy = tmp_path / "single.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(DataError) as e:
        load_bench(npy)
    assert_clear(e.value, npy, None, ".npy")
    noarr = tmp_path / "noarrays.npz"
    np.savez(noarr)
    with pytest.raises(DataError) as e:
        load_bench(noarr)
    assert_clear(e.value, noarr, None, "no arrays")


def test_pickled_objects_are_refused(tmp_path):
    arrays, meta = bench_content(make_bench())
    arrays["brake_torque"] = np.array([{"a": 1}, None], dtype=object)
    p = tmp_path / "pickled.npz"
    np.savez(p, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert_clear(e.value, p, "brake_torque", "pickle")


def test_errors_are_one_line_and_vsensor_errors(tmp_path):
    p = _saved(tmp_path, drop=["cam_pulse_times"])
    with pytest.raises(vsensor.VsensorError) as e:
        load_bench(p)
    assert "\n" not in str(e.value)
    assert re.fullmatch(r".*wp\.npz: channel 'cam_pulse_times': missing.*", str(e.value))


@pytest.mark.parametrize("channel", ["intake_pressure", "exhaust_pressure", "brake_torque",
                                     "oil_temp_degC", "coolant_temp_degC"])
def test_partial_channels_may_be_absent_or_empty(tmp_path, channel):
    """Issue 10: manifold pressures, brake torque and temperatures are optional."""
    b = load_bench(_saved(tmp_path, "absent.npz", drop=[channel]))
    assert getattr(b, channel).size == 0
    b = load_bench(_saved(tmp_path, "empty.npz", mutate=lambda a: a.__setitem__(channel, np.empty(0))))
    assert getattr(b, channel).size == 0 and channel in summary(b)


def test_production_wheel_alone(tmp_path):
    """Issue 10: an empty optical channel is fine when the inductive wheel is recorded;
    without either wheel the error says so."""
    b = load_bench(_saved(tmp_path, "ind.npz", mutate=lambda a: a.__setitem__("optical_edge_times", np.empty(0))))
    assert b.optical_edge_times.size == 0 and "not recorded: optical_edge_times" in summary(b)

    def none(a):
        a["optical_edge_times"] = np.empty(0)
        a["inductive_edge_times"] = np.empty(0)

    p = _saved(tmp_path, "none.npz", mutate=none)
    with pytest.raises(DataError, match="no crank wheel"):
        load_bench(p)


def test_validate_bench_in_memory():
    bench = make_bench()
    assert validate_bench(bench) is bench
    bench.inductive_edge_times = bench.inductive_edge_times[::-1].copy()
    with pytest.raises(DataError) as e:
        validate_bench(bench, path="mine.npz")
    assert_clear(e.value, Path("mine.npz"), "inductive_edge_times", "not monotonic")


def test_optional_sensors_may_be_empty(tmp_path):
    """A bench without production wheel, cam sensor or cylinder-pressure transducers."""
    def strip(a):
        a["inductive_edge_times"] = np.array([])
        a["cam_pulse_times"] = np.array([])
        del a["pressure_cyl1"], a["pressure_cyl6"]

    p = _saved(tmp_path, mutate=strip, meta_mutate=lambda m: m["sensors"].pop("pressure"))
    b = load_bench(p)
    assert b.pressure == {} and b.inductive_edge_times.size == 0
    assert "pressure cyl none" in summary(b)


# ----------------------------------------------------------------------------- the book
def _book_snippet() -> str:
    """The code block of book/data.md that writes a file without vsensor."""
    text = BOOK_DATA.read_text()
    m = re.search(r"<!-- write-without-vsensor -->\s*```python\n(.*?)```", text, re.S)
    assert m, "book/data.md lost its write-without-vsensor code block"
    return m.group(1)


def test_book_snippet_writes_a_valid_file_without_vsensor(tmp_path, monkeypatch):
    code = _book_snippet()
    assert "vsensor" not in code.replace("# ", "")  # plain numpy only
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(BOOK_DATA), "exec"), {"__name__": "book_snippet"})
    files = sorted(p.name for p in tmp_path.glob("*.npz"))
    assert len(files) == 1, files
    b = load_bench(tmp_path / files[0])
    assert b.n_cycles >= 1 and sorted(b.pressure) == [1, 6]
    assert b.spec.n_cyl == 6
    # the speed from the optical edges matches the written setpoint
    rpm = 60.0 / (np.median(np.diff(b.optical_edge_times)) * 720)
    assert abs(rpm - b.rpm) / b.rpm < 0.01


# ----------------------------------------------------------------------------- book views
def test_combustion_windows_of_the_thesis_do_not_overlap():
    from vsensor.conventions import combustion_windows, overlapping_windows
    w = combustion_windows(vsensor.dc13())
    assert w[5] == (115.0, 160.0) and w[3] == (235.0, 280.0) and w[6] == (355.0, 400.0)  # §2.5
    assert overlapping_windows(w) == []
    assert overlapping_windows(combustion_windows(vsensor.dc13(), stop_deg=130.0)) != []
    assert overlapping_windows({1: (700.0, 740.0), 2: (10.0, 30.0)}) == [(1, 2)]  # wraps at 720


def test_torque_in_windows_picks_the_right_samples():
    from vsensor._book.views import torque_in_windows
    grid = np.arange(2 * 7200) * 0.1
    tq = np.zeros((2, grid.size))
    tq[0, (grid % 720 >= 100) & (grid % 720 <= 110)] = -50.0
    tq[1] = 3.0
    got = torque_in_windows(grid, tq, {7: (100.0, 110.0), 8: (300.0, 310.0)})
    np.testing.assert_allclose(got[7], [50.0, 3.0])
    np.testing.assert_allclose(got[8], [0.0, 3.0])


def test_spec_table_lists_every_field_with_unit_and_source():
    from dataclasses import fields

    from vsensor._book.views import spec_differences, spec_table
    rows = spec_table(vsensor.dc13())
    names = [r[0] for r in rows]
    for f in fields(vsensor.EngineSpec):
        assert f.name in names or any(n.startswith(f.name + ".") for n in names), f.name
    assert all(len(r) == 4 and r[2] and r[3] for r in rows)
    disp = dict((r[0], r) for r in rows)["displacement"]
    assert disp[1] == "12.74" and disp[2] == "dm^3"  # Table 3.1
    spec = vsensor.dc13()
    assert spec_differences(spec, spec) == []
    diff = spec_differences(spec, spec.replace(bore=0.13 * 1.01))
    assert [d[0] for d in diff] == ["bore"] and abs(diff[0][3] - 0.01) < 1e-12


def test_written_files_are_world_readable(wp):
    import os
    import stat
    bp, tp, _, _ = wp
    umask = os.umask(0)
    os.umask(umask)
    for p in (bp, tp):
        mode = stat.S_IMODE(p.stat().st_mode)
        assert mode == 0o666 & ~umask, oct(mode)


def test_file_appearing_meanwhile_is_not_replaced(tmp_path, monkeypatch):
    """Another process writes the bench file between the existence check and the move."""
    import vsensor.io.atomic as data
    bench = make_bench(n_cycles=1)
    target = tmp_path / "race.npz"
    real_place = _place

    def racing_place(tmp, final, overwrite):
        if final == target and not target.exists():
            target.write_bytes(b"the other process's file")
        return real_place(tmp, final, overwrite)

    monkeypatch.setattr(data, "_place", racing_place)
    with pytest.raises(FileExistsError, match="another process"):
        save_working_point(bench, make_truth(bench), target)
    assert target.read_bytes() == b"the other process's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["race.npz"]  # our truth file removed


def test_overwrite_removes_old_bench_before_truth(wp, monkeypatch):
    """An overwrite interrupted after the truth file leaves no stale bench file behind."""
    import vsensor.io.atomic as data
    bp, tp, _, _ = wp
    real_place = _place

    def crash_on_bench(tmp, final, overwrite):
        if final == bp:
            raise KeyboardInterrupt
        return real_place(tmp, final, overwrite)

    monkeypatch.setattr(data, "_place", crash_on_bench)
    other = make_bench(rpm=800)
    with pytest.raises(KeyboardInterrupt):
        save_working_point(other, make_truth(other), bp, overwrite=True)
    assert not bp.exists()
    assert sorted(p.name for p in bp.parent.iterdir()) == [tp.name]


def test_load_bench_opens_only_the_bench_file(wp, monkeypatch):
    import builtins
    bp, tp, _, _ = wp
    opened = []
    real_open, real_load = builtins.open, np.load

    def spy_open(file, *a, **k):
        opened.append(str(file))
        return real_open(file, *a, **k)

    def spy_load(file, *a, **k):
        opened.append(str(file))
        return real_load(file, *a, **k)

    monkeypatch.setattr(builtins, "open", spy_open)
    monkeypatch.setattr(np, "load", spy_load)
    load_bench(bp)
    assert opened and all(Path(f) == bp for f in opened), opened
    opened.clear()
    load_truth(bp)
    assert str(tp) in opened
