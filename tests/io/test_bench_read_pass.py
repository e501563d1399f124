"""The bench reader's single pass: the arrays, the warnings and the SHA-256 it gives are
those of reading the file the previous way (every member whole, ``astype(np.float64)``,
``hashlib`` over the file's bytes), for stored and deflated members, an extra member and
members larger than one read chunk; a damaged or non-finite member is still refused by
name; a clean gapless wheel record skips ``repair_edges``'s checks with the result they
give, a faulty one is still repaired."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile

import numpy as np
import pytest

from builders import bench_content, make_bench
from vsensor.errors import DataError
from vsensor.io import bench as io_bench
from vsensor.io.bench import BENCH_CHANNELS, load_bench, load_bench_sha256, save_bench
from vsensor.signals import wheel
from vsensor.signals.wheel import OPTICAL, repair_edges


def _npy(a):
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
    return buf.getvalue()


def _write(path, arrays, meta, deflate=(), extra=None):
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("meta.npy", _npy(np.array(json.dumps(meta))))
        for k, v in arrays.items():
            zf.writestr(zipfile.ZipInfo(f"{k}.npy"), _npy(v),
                        compress_type=zipfile.ZIP_DEFLATED if k in deflate else zipfile.ZIP_STORED)
        for k, v in (extra or {}).items():
            zf.writestr(f"{k}.npy", _npy(v))
    return path


def _as_before(path):
    """The channels as np.load + astype(float64) gives them."""
    with np.load(path) as z:
        return {k: z[k].astype(np.float64) for k in z.files if k != "meta"}


def _float32(arrays):
    """The bench's 0.1-degree channels stored as float32, as the test cell stores them."""
    out = dict(arrays)
    for k in ("intake_pressure", "exhaust_pressure", "pressure_cyl1", "pressure_cyl6"):
        out[k] = np.asarray(out[k], np.float32)
    return out


@pytest.mark.parametrize("case", ["stored", "deflated grid", "extra member"])
def test_one_pass_gives_the_arrays_and_the_digest_of_reading_twice(tmp_path, monkeypatch, case):
    monkeypatch.setattr(io_bench, "_CHUNK", 4096)  # members of many chunks (a chunk edge inside each)
    arrays, meta = bench_content(make_bench(n_cycles=4))
    arrays = _float32(arrays)
    p = _write(tmp_path / "wp.npz", arrays, meta, deflate=("pressure_angle_deg",) if case == "deflated grid" else (),
               extra={"extra_notes": np.arange(5000.0)} if case == "extra member" else None)
    bench, digest = load_bench_sha256(p)
    assert digest == hashlib.sha256(p.read_bytes()).hexdigest()
    ref = _as_before(p)
    for key in BENCH_CHANNELS:
        got = np.asarray(getattr(bench, key))
        assert got.dtype == np.float64 and np.array_equal(got, ref[key]), key
    for c in (1, 6):
        assert bench.pressure[c].dtype == np.float64
        assert np.array_equal(bench.pressure[c], ref[f"pressure_cyl{c}"])
    plain = load_bench(p)
    assert plain.warnings == bench.warnings
    assert all(np.array_equal(plain.pressure[c], bench.pressure[c]) for c in (1, 6))


def test_digest_of_a_test_cell_file(synthetic_grid):
    from vsensor.testcell.grid import bench_path

    p = bench_path(1900, 0.5)
    bench, digest = load_bench_sha256(p)
    assert digest == hashlib.sha256(p.read_bytes()).hexdigest()
    assert np.array_equal(bench.intake_pressure, _as_before(p)["intake_pressure"])


def test_a_damaged_chunk_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(io_bench, "_CHUNK", 4096)
    p = save_bench(make_bench(n_cycles=3), tmp_path / "wp.npz")
    with zipfile.ZipFile(p) as zf:
        info = zf.getinfo("pressure_cyl6.npy")
    raw = bytearray(p.read_bytes())
    raw[info.header_offset + info.file_size - 100] ^= 0x40  # a byte in the member's last chunk
    p.write_bytes(bytes(raw))
    for read in (load_bench, load_bench_sha256):
        with pytest.raises(DataError, match="pressure_cyl6.*CRC-32"):
            read(p)


@pytest.mark.parametrize("key, bad", [("intake_pressure", np.nan), ("pressure_angle_deg", np.inf),
                                      ("optical_edge_times", "repeat")])
def test_a_value_the_reader_noted_is_still_refused(tmp_path, monkeypatch, key, bad):
    """The reader's notes (finite sum, increasing) only skip the validator's pass where they
    hold: a NaN, an Inf or a repeated time stamp in a later chunk is refused as before."""
    monkeypatch.setattr(io_bench, "_CHUNK", 4096)
    arrays, meta = bench_content(make_bench(n_cycles=3))
    arrays = _float32(arrays)
    a = np.array(arrays[key])
    i = a.size - 7
    if bad == "repeat":
        a[i] = a[i - 1]
    else:
        a[i] = bad
    arrays[key] = a
    p = _write(tmp_path / "bad.npz", arrays, meta)
    word = {"repeat": "duplicated", np.inf: "Inf"}.get(bad, "NaN")
    for read in (load_bench, load_bench_sha256):
        with pytest.raises(DataError, match=f"{key}.*{word}"):
            read(p)


def _optical_times(n=4000, seed=0):
    """Edge times [s] of the 0.5-degree disk at about 1900 RPM with a 3rd-order speed
    swing of 1 % and 20 ns timing noise."""
    rng = np.random.default_rng(seed)
    ang = np.radians(OPTICAL.pitch_deg) * np.arange(n)
    return (ang + 0.01 * np.sin(3 * ang) / 3) / 200.0 + rng.normal(0, 2e-8, n)


def test_a_clean_gapless_record_skips_the_repair_with_its_result(monkeypatch):
    t = _optical_times()
    assert wheel._clean_pitches(t)
    fast = repair_edges(t, OPTICAL)
    with monkeypatch.context() as m:
        m.setattr(wheel, "_clean_pitches", lambda t: False)
        full = repair_edges(t, OPTICAL)
    assert np.array_equal(fast[0], full[0]) and np.array_equal(fast[1], full[1]) and fast[2] == full[2] == []
    assert np.array_equal(fast[0], t) and fast[0] is not t  # a copy, as the repair gives


@pytest.mark.parametrize("fault", ["extra", "missing"])
def test_a_faulty_gapless_record_is_still_repaired(fault):
    t = _optical_times()
    if fault == "extra":
        t = np.insert(t, 1000, 0.5 * (t[999] + t[1000]))
        flag = "extra_pulse"
    else:
        t = np.delete(t, 1000)
        flag = "missing_pulse"
    assert not wheel._clean_pitches(t)
    rt, steps, quality = repair_edges(t, OPTICAL)
    assert [q["flag"] for q in quality] == [flag]
    assert steps.sum() == 3999  # every pitch of the original record accounted for
