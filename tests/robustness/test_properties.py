"""Property tests, one per entry point of user data (bench file, engine file in JSON and TOML,
raw logger text, edge-time CSV, MDF4 and its channel map, command-line options): any
generated input ends in success or in vsensor's own data error — exit status 0 or 2 (1 for
a batch with failed files), one error line on stderr, never an "internal error" and never a
traceback. Hypothesis runs derandomized (the same examples on every run, no example
database), with bounded example counts: the whole file takes about half a minute."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

sys.path.insert(0, str(Path(__file__).parents[1]))
from builders import bench_content, make_bench  # noqa: E402

from vsensor.cli import main  # noqa: E402
from vsensor.spec import dc13  # noqa: E402

PROPS = settings(max_examples=20, deadline=None, derandomize=True, database=None,
                 suppress_health_check=list(HealthCheck))


def _clean(capsys, rc, ok=(0, 2)):
    """The run ended in success or a clean data error: no internal error, no traceback."""
    err = capsys.readouterr().err
    assert rc in ok, err
    assert "internal error" not in err and "Traceback" not in err, err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert rc == 0 or rc == 1 or len(errors) >= 1, err


@pytest.fixture(scope="module")
def place(tmp_path_factory):
    d = tmp_path_factory.mktemp("props")
    (d / "engine.json").write_text(json.dumps({"preset": "dc13"}))
    return d


def _fresh(place, name):
    """A path of its own for each example (nothing is ever overwritten)."""
    n = len(list(place.iterdir()))
    return place / f"{n}_{name}"


# ----------------------------------------------------------------------------- values
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**9, 10**9),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=6),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                      max_leaves=12)
ENGINE_KEYS = sorted(dc13().to_dict()) + ["preset", "total_inertia", "identified", "notes"]


def _engine_dict(data):
    """A plausible engine description with some fields replaced by anything."""
    base = {"n_cyl": 4, "bore": 0.1, "stroke": 0.1, "conrod_length": 0.16, "compression_ratio": 17.0,
            "total_inertia": 0.5}
    if data.draw(st.booleans()):
        base = {"preset": "dc13"}
    for _ in range(data.draw(st.integers(1, 4))):
        key = data.draw(st.sampled_from(ENGINE_KEYS))
        base[key] = data.draw(st.one_of(values, st.floats(1e-12, 1e12), st.integers(0, 10**8)))
    return base


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v).replace("inf", "inf").replace("nan", "nan")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None and not isinstance(x, dict)) + "]"
    return json.dumps(str(v))


# ----------------------------------------------------------------------------- engine files
@PROPS
@given(st.data())
def test_engine_files_json_and_toml(place, capsys, data):
    doc = _engine_dict(data)
    fmt = data.draw(st.sampled_from(["json", "toml", "bytes"]))
    p = _fresh(place, f"e.{'toml' if fmt == 'toml' else 'json'}")
    if fmt == "json":
        enc = data.draw(st.sampled_from(["utf-8", "utf-8-sig", "utf-16", "latin-1"]))
        p.write_bytes(json.dumps(doc, ensure_ascii=False).encode(enc, errors="replace"))
    elif fmt == "toml":
        p.write_text("\n".join(f"{k} = {_toml_value(v)}" for k, v in doc.items()
                               if v is not None and not isinstance(v, dict)) + "\n")
    else:
        raw = json.dumps(doc).encode()
        cut = data.draw(st.integers(0, len(raw)))
        p.write_bytes(raw[:cut] + data.draw(st.binary(max_size=16)))
    cmd = data.draw(st.sampled_from([["check", str(p)], ["spec", "--engine", str(p)]]))
    _clean(capsys, main(cmd))


# ----------------------------------------------------------------------------- bench files
@PROPS
@given(st.data())
def test_bench_files_with_any_metadata(place, capsys, data):
    arrays, meta = bench_content(make_bench(n_cycles=3))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from([("engine",), ("setpoint",), ("sensors",), ("n_cycles",),
                                          ("engine", "bore"), ("engine", "n_cyl"), ("engine", "friction"),
                                          ("engine", "firing_order"), ("setpoint", "rpm"),
                                          ("sensors", "inductive")]))
        target = meta
        for k in path[:-1]:
            target = target[k] if isinstance(target.get(k), dict) else target.setdefault(k, {})
        target[path[-1]] = data.draw(values)
    p = _fresh(place, "b.npz")
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta, default=str)), **arrays)
    p.write_bytes(buf.getvalue())
    _clean(capsys, main(["check", str(p)]))


# ----------------------------------------------------------------------------- raw text and edge CSV
@PROPS
@given(st.data())
def test_raw_logger_text(place, capsys, data):
    n = data.draw(st.integers(0, 60))
    t = np.cumsum(np.full(n, 1e-5))
    cols = ["time", "pickup", "p1"]
    rows = [[f"{x:.6g}" for x in (t[i], np.sin(i / 3.0), 0.1 * i)] for i in range(n)]
    for _ in range(data.draw(st.integers(0, 5))):  # cells replaced by anything
        if rows:
            rows[data.draw(st.integers(0, len(rows) - 1))][data.draw(st.integers(0, 2))] = \
                data.draw(st.text(max_size=6).filter(lambda s: "\n" not in s and "\r" not in s))
    text = "\t".join(cols) + "\ns\tV\tV\n" + "\n".join("\t".join(r) for r in rows) + "\n"
    if data.draw(st.booleans()):
        text = data.draw(st.text(max_size=200))
    p = _fresh(place, "raw.txt")
    p.write_bytes(text.encode(data.draw(st.sampled_from(["utf-8", "latin-1", "utf-16"])), errors="replace"))
    argv = ["import", str(p), "--format", "raw", "--engine", str(place / "engine.json"), "--wheel", "60-2",
            "--gap-end-deg", "57", "--pressure", "p1:1", "--gain", "1e6", "-o", str(_fresh(place, "r.npz")), "-q"]
    _clean(capsys, main(argv))


@PROPS
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5)), max_size=200),
       st.booleans())
def test_edge_csv(place, capsys, cells, header):
    lines = (["edge_time"] if header else []) + [str(c).replace("\n", " ").replace("\r", " ") for c in cells]
    p = _fresh(place, "edges.csv")
    p.write_text("\n".join(lines) + "\n")
    argv = ["import", str(p), "--format", "edges", "--engine", str(place / "engine.json"), "--wheel", "60-2",
            "--gap-end-deg", "57", "-o", str(_fresh(place, "e.npz")), "-q"]
    _clean(capsys, main(argv))


# ----------------------------------------------------------------------------- MDF4 and its map
@pytest.fixture(scope="module")
def mdf_bytes(tmp_path_factory):
    asammdf = pytest.importorskip("asammdf")
    t = np.arange(0.0, 0.02, 1e-5)
    p = tmp_path_factory.mktemp("mdf") / "r.mf4"
    m = asammdf.MDF(version="4.10")
    m.append([asammdf.Signal(np.sin(2 * np.pi * 600 * t).astype(np.float32), t, name="Crank", unit="V")])
    m.save(p, overwrite=True)
    m.close()
    return p.read_bytes()


@PROPS
@given(st.data())
def test_mdf_files_and_channel_maps(place, mdf_bytes, capsys, data):
    buf = bytearray(mdf_bytes)
    kind = data.draw(st.sampled_from(["truncated", "flipped", "intact"]))
    if kind == "truncated":
        buf = buf[: data.draw(st.integers(0, len(buf) - 1))]
    elif kind == "flipped":
        for _ in range(data.draw(st.integers(1, 8))):
            buf[data.draw(st.integers(0, len(buf) - 1))] ^= data.draw(st.integers(1, 255))
    f = _fresh(place, "r.mf4")
    f.write_bytes(bytes(buf))
    m = _fresh(place, data.draw(st.sampled_from(["map.toml", "map.json"])))
    cmap = data.draw(st.one_of(
        st.just({"pickup": "Crank"}),
        st.dictionaries(st.sampled_from(["pickup", "edge_times", "cam", "pressure", "other"]), values, max_size=3)))
    text = json.dumps(cmap, default=str) if m.suffix == ".json" else \
        "\n".join(f"{k} = {_toml_value(v)}" for k, v in cmap.items() if v is not None and not isinstance(v, dict))
    m.write_bytes(text.encode(data.draw(st.sampled_from(["utf-8", "latin-1", "utf-16"])), errors="replace"))
    argv = ["import", str(f), "--format", "mdf", "--map", str(m), "--engine", str(place / "engine.json"),
            "--wheel", "60-2", "--gap-end-deg", "57", "-o", str(_fresh(place, "m.npz")), "-q"]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc in (0, 2) and "internal error" not in err and "Traceback" not in err, err
    assert rc == 0 or len(err.strip().splitlines()) == 1, err  # only our one line: the reader is silent


# ----------------------------------------------------------------------------- command-line options
numbers = st.one_of(st.sampled_from(["0", "-3", "nan", "inf", "-inf", "1e400", "abc", "", "1", "99"]),
                    st.integers(-10**6, 10**6).map(str), st.floats(allow_nan=True).map(str))


@PROPS
@given(st.data())
def test_command_line_options(place, capsys, data):
    """Options with any value, on commands whose output already exists (no --force): every
    option is validated before that refusal, so each ends in a one-line refusal or error."""
    taken = place / "taken.csv"
    taken.write_text("kept")
    bench = place / "bench.npz"
    if not bench.exists():
        buf = io.BytesIO()
        arrays, meta = bench_content(make_bench(n_cycles=3))
        np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
        bench.write_bytes(buf.getvalue())
    cmd = data.draw(st.sampled_from(["batch", "estimate-dir", "simulate", "identify", "calibrate", "estimate"]))
    opts = {"batch": ["--workers", "--scheduler", "--cylinder", "--reference-cylinder"],
            "estimate-dir": ["--workers", "--scheduler", "--cylinder"],
            "simulate": ["--rpm", "--load", "--cycles", "--workers", "--seed"],
            "identify": ["--inertia", "--min-rpm", "--intake-pressure", "--gap-end-deg"],
            "calibrate": ["--params", "--wheel"],
            "estimate": ["--cylinder", "--reference-cylinder", "--workers"]}[cmd]
    chosen = data.draw(st.lists(st.sampled_from(opts), min_size=1, max_size=3, unique=True))
    extra = [x for o in chosen for x in (o, data.draw(numbers if o != "--scheduler" else st.text(max_size=20)))]
    base = {"batch": ["batch", str(bench), "-o", str(taken)],
            "estimate-dir": ["estimate", str(place / "bench*.npz"), "-o", str(taken)],
            "simulate": ["simulate", "-o", str(taken.with_suffix(".npz"))],
            "identify": ["identify", str(taken), "--format", "edges", "--engine", str(place / "engine.json"),
                         "--rundown", "-o", str(taken)],
            "calibrate": ["calibrate", str(bench), str(bench), "-o", str(taken)],
            "estimate": ["estimate", str(bench), "-o", str(taken.with_suffix(".npz"))]}[cmd]
    taken.with_suffix(".npz").write_text("kept")
    try:
        rc = main(base + extra + ["-q"] if cmd not in ("simulate",) else base + extra)
    except SystemExit as e:  # argparse: a malformed option value (its usage line and message)
        rc = e.code
    _clean(capsys, rc)
    assert taken.read_text() == "kept" and taken.with_suffix(".npz").read_text() == "kept"
