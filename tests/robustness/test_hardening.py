"""Issue 11: one error path, no lost file, bounded resources, plausibility checks.
Each test failed before the hardening and passes after it."""

from __future__ import annotations

import json
import os
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from builders import bench_content, make_bench, make_truth, write_npz  # noqa: E402

from vsensor.cli import main
from vsensor.errors import DataError
from vsensor.io.bench import load_bench, save_working_point


def _one_line_error(capsys, rc, *words):
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and all("error" in ln for ln in lines), err
    for w in words:
        assert w.lower() in err.lower(), (w, err)
    return err


@pytest.fixture
def good(tmp_path):
    b = make_bench(n_cycles=3)
    bp, _ = save_working_point(b, make_truth(b), tmp_path / "good")
    return bp


def _variant(tmp_path, name, mutate_arrays=None, mutate_meta=None, n_cycles=3):
    arrays, meta = bench_content(make_bench(n_cycles=n_cycles))
    if mutate_arrays:
        mutate_arrays(arrays)
    if mutate_meta:
        mutate_meta(meta)
    return write_npz(tmp_path / name, arrays, meta)


# ----------------------------------------------------------------------------- 1. error path
def test_bad_inputs_are_one_line_errors(tmp_path, capsys):
    def key01(a):
        a["pressure_cyl01"] = a.pop("pressure_cyl1")

    def tdc_text(m):
        m["engine"]["tdc_deg"] = ["x"] * 6

    def friction5(m):
        m["engine"]["friction"] = 5

    def bore_true(m):
        m["engine"]["bore"] = True

    cases = {
        "key01.npz": (key01, None, "pressure_cyl01"),
        "tdc.npz": (None, tdc_text, "tdc_deg"),
        "friction.npz": (None, friction5, "friction"),
        "bore.npz": (None, bore_true, "bore"),
    }
    for name, (ma, mm, word) in cases.items():
        p = _variant(tmp_path, name, ma, mm)
        for cmd in (["check"], ["torque"], ["estimate", "-o", str(tmp_path / f"o_{name}"), "-q"]):
            argv = [cmd[0], str(p)] + cmd[1:]
            _one_line_error(capsys, main(argv), name, word)


def test_deeply_nested_json_and_unreadable_files(tmp_path, capsys):
    arrays, meta = bench_content(make_bench(n_cycles=3))
    deep = tmp_path / "deep.npz"
    np.savez(deep, meta=np.array("[" * 100000 + "]" * 100000), **arrays)
    _one_line_error(capsys, main(["check", str(deep)]), "deep.npz", "nested")
    loop = tmp_path / "loop.npz"
    os.symlink(loop, loop)
    _one_line_error(capsys, main(["check", str(loop)]), "symbolic link loop")
    _one_line_error(capsys, main(["check", str(tmp_path / ("x" * 300 + ".npz"))]), "too long")
    if os.geteuid() != 0:
        locked = tmp_path / "locked.npz"
        locked.write_bytes(b"PK")
        locked.chmod(0)
        _one_line_error(capsys, main(["check", str(locked)]), "permission")


def test_check_checks_every_file(good, tmp_path, capsys):
    deep = tmp_path / "deep.npz"  # crashed check before: the files after it went unchecked
    np.savez(deep, meta=np.array("[" * 100000))
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    loop = tmp_path / "loop.npz"
    os.symlink(loop, loop)
    rc = main(["check", str(deep), str(empty), str(loop), str(good)])
    out, err = capsys.readouterr()
    assert rc == 2 and "good.npz" in out
    assert "deep.npz" in err and "empty.npz" in err and "loop.npz" in err and "Traceback" not in err


def test_check_refuses_what_torque_cannot_process(tmp_path, capsys):
    one = _variant(tmp_path, "one.npz", n_cycles=1)
    _one_line_error(capsys, main(["check", str(one)]), "n_cycles")
    _one_line_error(capsys, main(["torque", str(one)]), "n_cycles")

    def absurd(a):
        a["optical_first_edge_deg"] = np.array(1e9)

    p = _variant(tmp_path, "first.npz", absurd)
    _one_line_error(capsys, main(["check", str(p)]), "optical_first_edge_deg")


def test_options_are_validated(good, tmp_path, capsys):
    for v in ("0", "nan", "-3", "inf"):
        with pytest.raises(SystemExit) as e:
            main(["torque", str(good), "--cutoff-order", v])
        assert e.value.code == 2
        assert "positive" in capsys.readouterr().err
    _one_line_error(capsys, main(["simulate", "--rpm", "800", "--load", "0.5", "--cycles", "100000",
                                  "-o", str(tmp_path / "big")]), "--cycles")
    assert not list(tmp_path.glob("big*"))


def test_broken_pipe_is_quiet(monkeypatch, capsys):

    def boom(args):
        raise BrokenPipeError(32, "Broken pipe")

    parser_func = None
    import vsensor.cli as cli

    real = cli.build_parser

    def patched():
        p = real()
        for action in p._subparsers._group_actions:
            action.choices["spec"].set_defaults(func=boom)
        return p

    monkeypatch.setattr(cli, "build_parser", patched)
    rc = cli.main(["spec"])
    assert rc == 141 and "Traceback" not in capsys.readouterr().err


def test_os_errors_while_writing(good, tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    _one_line_error(capsys, main(["estimate", str(good), "-o", str(blocker / "out.npz"), "-q"]),
                    "not a directory")
    import vsensor.io.atomic as atomic

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic, "_savez", full)
    _one_line_error(capsys, main(["estimate", str(good), "-o", str(tmp_path / "e.npz"), "-q"]), "space")
    assert not list(tmp_path.glob(".e.npz*")) and not (tmp_path / "e.npz").exists()


def test_malformed_estimate_files_in_score(good, tmp_path, capsys):
    cases = {
        "bytes.npz": lambda p: p.write_bytes(b"not a zip"),
        "nometa.npz": lambda p: np.savez(p, theta_deg=np.arange(3.0)),
        "badjson.npz": lambda p: np.savez(p, meta=np.array("{")),
        "deep.npz": lambda p: np.savez(p, meta=np.array("[" * 100000)),
        "cyl.npz": lambda p: np.savez(p, meta=np.array(json.dumps({"format": "vsensor-estimate",
                                                                    "cylinders": ["a"]}))),
        "cyl9.npz": lambda p: np.savez(p, meta=np.array(json.dumps({"format": "vsensor-estimate",
                                                                     "format_version": "2.0", "cylinders": [9]})),
                                       theta_deg=np.arange(0, 720, 0.5), pressure_pa_cyl9=np.zeros(1440),
                                       sigma_pa_cyl9=np.zeros(1440), valid_cyl9=np.ones(1440, bool)),
        "version.npz": lambda p: np.savez(p, meta=np.array(json.dumps({"format": "vsensor-estimate",
                                                                        "format_version": "9.0",
                                                                        "cylinders": [6]}))),
        "nan.npz": lambda p: np.savez(p, meta=np.array(json.dumps({"format": "vsensor-estimate",
                                                                    "format_version": "2.0", "cylinders": [6]})),
                                      theta_deg=np.array([0.0, np.nan])),
    }
    for name, make in cases.items():
        p = tmp_path / name
        make(p)
        _one_line_error(capsys, main(["score", str(good), str(p)]), name)


# ----------------------------------------------------------------------------- 2. no lost file
@pytest.fixture(scope="module")
def real_wp(tmp_path_factory):
    from vsensor.io.bench import truth_path_for
    from vsensor.testcell.grid import bench_path

    src = bench_path(1200, 0.5)
    d = tmp_path_factory.mktemp("real")
    b = load_bench(src)

    from test_faults import _trim

    small = _trim(b, 4)
    bp, _ = save_working_point(small, None, d / "wp")
    truth_path_for(bp).write_bytes(b"the real truth")
    return bp


def test_force_through_a_symlinked_bench_never_touches_the_real_truth(real_wp, tmp_path, capsys):
    from vsensor.io.bench import truth_path_for

    link = tmp_path / "link.npz"
    os.symlink(real_wp, link)
    real_truth = truth_path_for(real_wp)
    for out in (real_truth, real_wp):
        _one_line_error(capsys, main(["estimate", str(link), "-o", str(out), "--force", "-q"]), "input")
    out_link = tmp_path / "out.npz"
    os.symlink(real_truth, out_link)
    _one_line_error(capsys, main(["estimate", str(real_wp), "-o", str(out_link), "--force", "-q"]), "input")
    assert real_truth.read_bytes() == b"the real truth"


def test_estimate_never_replaces_a_file_created_meanwhile(real_wp, tmp_path, capsys, monkeypatch):
    """Another process creates OUT while the estimate file is being written (after every
    existence check): the finished file must not replace it."""
    out = tmp_path / "race.npz"
    real_write = np.lib.format.write_array

    def racing(*a, **k):  # the first array written: the other process strikes
        if not out.exists():
            out.write_bytes(b"written by another process")
        return real_write(*a, **k)

    monkeypatch.setattr(np.lib.format, "write_array", racing)
    rc = main(["estimate", str(real_wp), "-o", str(out), "--cylinder", "6", "-q"])
    assert rc == 2 and out.read_bytes() == b"written by another process"
    assert "already exists" in capsys.readouterr().err
    assert not list(tmp_path.glob(".race.npz*"))


def test_estimate_files_have_normal_permissions_and_quality_meta(real_wp, tmp_path):
    from vsensor.io.atomic import _UMASK
    from vsensor.io.estimate import load_estimate

    out = tmp_path / "e.npz"
    assert main(["estimate", str(real_wp), "-o", str(out), "--cylinder", "6", "-q"]) == 0
    assert (out.stat().st_mode & 0o777) == (0o666 & ~_UMASK)
    meta = load_estimate(out)["meta"]
    # a clean record: no warning and no sensor fault; its four cycles (two averaged) are too
    # few to report cylinder 6 from its recording, and the estimate says so
    assert meta["warnings"] == []
    assert [(q["flag"], q.get("cylinder")) for q in meta["quality"]] == [("recording_not_used", 6)]


# ----------------------------------------------------------------------------- 3. bounded resources
def test_ignored_key_is_never_inflated(tmp_path, monkeypatch):
    arrays, meta = bench_content(make_bench(n_cycles=3))
    p = tmp_path / "bomb.npz"
    with zipfile.ZipFile(p, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("meta.npy", _npy(np.array(json.dumps(meta))))
        for k, v in arrays.items():
            zf.writestr(f"{k}.npy", _npy(np.asarray(v)))
        with zf.open("extra_junk.npy", "w", force_zip64=True) as m:  # 200 MB of zeros, ~0.2 MB zipped
            np.lib.format.write_array_header_1_0(m, {"descr": "<f8", "fortran_order": False,
                                                     "shape": (25_000_000,)})
            block = bytes(1 << 20)
            for _ in range(200):
                m.write(block)
    assert p.stat().st_size < 2_000_000
    import vsensor.io.bench as bench_mod

    seen = []
    real = bench_mod._read_array

    def spy(npz, key, path, limit=None):
        seen.append(key)
        return real(npz, key, path, limit)

    monkeypatch.setattr(bench_mod, "_read_array", spy)
    load_bench(p)
    assert "extra_junk" not in seen


def _npy(a):
    import io

    buf = io.BytesIO()
    np.lib.format.write_array(buf, a, allow_pickle=False)
    return buf.getvalue()


def test_decompressed_size_is_capped_before_reading(tmp_path, monkeypatch):
    import vsensor.io.bench as bench_mod

    p = _variant(tmp_path, "ok.npz")
    monkeypatch.setattr(bench_mod, "MAX_ARRAY_BYTES", 10_000)
    with pytest.raises(DataError, match="too large"):
        load_bench(p)
    # a header declaring a huge shape in a small member
    arrays, meta = bench_content(make_bench(n_cycles=3))
    q = tmp_path / "liar.npz"
    monkeypatch.setattr(bench_mod, "MAX_ARRAY_BYTES", 1 << 30)
    with zipfile.ZipFile(q, "w") as zf:
        zf.writestr("meta.npy", _npy(np.array(json.dumps(meta))))
        for k, v in arrays.items():
            if k != "brake_torque":
                zf.writestr(f"{k}.npy", _npy(np.asarray(v)))
        buf = __import__("io").BytesIO()
        np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                                   "shape": (10**12,)})
        zf.writestr("brake_torque.npy", buf.getvalue() + bytes(24))
    with pytest.raises(DataError, match="brake_torque.*too large"):
        load_bench(q)


# ----------------------------------------------------------------------------- 4. plausibility
@pytest.mark.parametrize("name,mutate_arrays,mutate_meta,channel,word", [
    ("bar", lambda a: a.update(pressure_cyl6=a["pressure_cyl6"] / 1e5), None, "pressure_cyl6", "bar"),
    ("mpa", lambda a: a.update(pressure_cyl6=a["pressure_cyl6"] / 1e6), None, "pressure_cyl6", "MPa"),
    ("zero", lambda a: a.update(pressure_cyl6=np.zeros_like(a["pressure_cyl6"])), None, "pressure_cyl6", "dead"),
    ("neg", lambda a: a.update(pressure_cyl6=-a["pressure_cyl6"]), None, "pressure_cyl6", "never positive"),
    ("rpm", None, lambda m: m["setpoint"].update(rpm=20000), "meta", "setpoint"),
    ("rpm2", None, lambda m: m["setpoint"].update(rpm=5000), "optical_edge_times", "setpoint"),
    ("ms", lambda a: a.update(optical_edge_times=a["optical_edge_times"] * 1e-3), None,
     "optical_edge_times", "time base"),
    ("load", None, lambda m: m["setpoint"].update(load=50), "meta", "fraction"),
    ("cr", None, lambda m: m["engine"].update(compression_ratio=1e6), "meta", "compression_ratio"),
    ("cr1", None, lambda m: m["engine"].update(compression_ratio=1.0001), "meta", "compression_ratio"),
    ("bore", None, lambda m: m["engine"].update(bore=10.0, stroke=0.16), "meta", "bore"),
    ("inertia", None, lambda m: m["engine"].update(flywheel_inertia=1e-12), "meta", "flywheel_inertia"),
    ("bool", lambda a: a.update(brake_torque=np.ones(3, bool)), None, "brake_torque", "boolean"),
    ("torque", lambda a: a.update(brake_torque=np.full(3, 1e30)), None, "brake_torque", "displacement"),
    ("teeth", None, lambda m: m["sensors"]["inductive"].update(teeth=36, missing=1),
     "inductive_edge_times", "metadata"),
    ("epr", None, lambda m: m["sensors"]["optical"].update(edges_per_rev=360), "optical_edge_times", "edges_per_rev"),
    # the optical edges cover 60 % of the record (its time stamps squeezed): the wheels disagree
    ("cover", lambda a: a.update(optical_edge_times=a["optical_edge_times"] * 0.6), None,
     "inductive_edge_times", "the optical"),
])
def test_plausibility_errors(tmp_path, capsys, name, mutate_arrays, mutate_meta, channel, word):
    p = _variant(tmp_path, f"{name}.npz", mutate_arrays, mutate_meta)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert e.value.channel == channel, str(e.value)
    assert word.lower() in str(e.value).lower()
    _one_line_error(capsys, main(["check", str(p)]), f"{name}.npz")


def test_plausibility_warnings_are_shown_by_check(tmp_path, capsys):
    def coarse(a):
        for k in ("optical_edge_times",):
            a[k] = np.round(a[k] * 80e6 / 100) * 100 / 80e6

    p = _variant(tmp_path, "coarse.npz", coarse, lambda m: m["setpoint"].update(rpm=1120))
    b = load_bench(p)
    assert any("coarser" in w for w in b.warnings)
    assert any("off the setpoint" in w for w in b.warnings)
    assert main(["check", str(p)]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "coarser" in err


# ----------------------------------------------------------------------------- 4b. the production wheel alone
def _wheel_only(a):
    a["optical_edge_times"] = np.array([])


@pytest.mark.parametrize("name,mutate_meta,channel,word", [
    ("teeth", lambda m: m["sensors"]["inductive"].update(teeth=36, missing=1), "inductive_edge_times",
     "metadata says 36-1"),
    ("missing", lambda m: m["sensors"]["inductive"].update(missing=1), "inductive_edge_times",
     "metadata says 60-1"),
    ("nogap", lambda m: m["sensors"]["inductive"].update(missing=0), "inductive_edge_times", ""),
    ("gap", lambda m: m["sensors"]["inductive"].update(gap_end_deg=33.0), "meta", "teeth from where"),
])
def test_wheel_only_bench_gets_the_inductive_checks(tmp_path, capsys, name, mutate_meta, channel, word):
    """Without an optical disk the inductive wheel's metadata is still checked against its
    edges (edges per revolution, teeth, missing teeth; the gap position against the cam)."""
    p = _variant(tmp_path, f"w_{name}.npz", _wheel_only, mutate_meta)
    with pytest.raises(DataError) as e:
        load_bench(p)
    assert e.value.channel == channel, str(e.value)
    assert word.lower() in str(e.value).lower(), str(e.value)
    _one_line_error(capsys, main(["check", str(p)]), f"w_{name}.npz")


def test_wheel_only_bench_clock_and_gap_warnings(tmp_path):
    def coarse(a):
        _wheel_only(a)
        a["inductive_edge_times"] = np.round(a["inductive_edge_times"] * 80e6 / 1000) * 1000 / 80e6

    b = load_bench(_variant(tmp_path, "w_ok.npz", _wheel_only))
    assert b.optical_edge_times.size == 0 and not b.warnings
    b = load_bench(_variant(tmp_path, "w_coarse.npz", coarse))
    assert any("inductive_edge_times" in w and "coarser" in w for w in b.warnings), b.warnings
    # the cam a few degrees off the metadata (less than a tooth): a warning, not an error
    b = load_bench(_variant(tmp_path, "w_cam.npz", _wheel_only,
                            lambda m: m["sensors"]["cam"].update(pulse_deg=704.0)))
    assert any("cam pulses +" in w or "cam pulses -" in w for w in b.warnings), b.warnings
