"""Property tests (issue 11, item 6): arbitrary bytes, mutated valid files and arbitrary
edge-time arrays never raise anything but the project's own errors. Bounded example counts
and deadlines keep this file to a few seconds."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from builders import make_bench  # noqa: E402

from vsensor.errors import VsensorError  # noqa: E402
from vsensor.io.bench import load_bench, save_bench  # noqa: E402
from vsensor.io.estimate import load_estimate  # noqa: E402
from vsensor.signals.cad import chain_from_edges  # noqa: E402
from vsensor.signals.wheel import INDUCTIVE, OPTICAL, repair_edges  # noqa: E402
from vsensor.spec import dc13  # noqa: E402

FUZZ = settings(max_examples=25, deadline=2000, suppress_health_check=list(HealthCheck),
                derandomize=True)


@pytest.fixture(scope="module")
def valid_bytes(tmp_path_factory):
    p = save_bench(make_bench(n_cycles=3), tmp_path_factory.mktemp("fz") / "v", compress=False)
    return p.read_bytes()


def _load(tmp_path_factory, data: bytes, loader):
    d = tmp_path_factory.mktemp("f", numbered=True)
    p = d / "x.npz"
    p.write_bytes(data)
    try:
        loader(p)
    except VsensorError as e:
        assert "\n" not in str(e)


def _npz_bytes(**arrays) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _bench_bytes(mutate) -> bytes:
    """A valid bench file's bytes after ``mutate(arrays, meta)``."""
    import json

    from builders import bench_content

    arrays, meta = bench_content(make_bench(n_cycles=3))
    mutate(arrays, meta)
    return _npz_bytes(meta=np.array(json.dumps(meta)), **arrays)


#: Meta mutations that crashed the loaders or check before issue 11 (tracebacks).
SEMANTIC = [
    lambda a, m: m.update(engine=dict(m["engine"], tdc_deg="zero")),
    lambda a, m: m.update(engine=dict(m["engine"], friction=5)),
    lambda a, m: a.update(pressure_cyl01=a.pop("pressure_cyl1")),
    lambda a, m: m.update(engine=dict(m["engine"], bore=True)),
    lambda a, m: m["setpoint"].update(load=50),
    lambda a, m: a.update(pressure_cyl6=a["pressure_cyl6"] / 1e5),
]


@FUZZ
@given(st.binary(max_size=4096))
@example(_npz_bytes(meta=np.array("[" * 100000)))  # deeply nested JSON: a RecursionError before
@example(_bench_bytes(SEMANTIC[2]))  # a pressure key with a leading zero: a KeyError before
def test_arbitrary_bytes_loaders(tmp_path_factory, data):
    for loader in (load_bench, load_estimate):
        _load(tmp_path_factory, data, loader)
    _load(tmp_path_factory, b"PK\x03\x04" + data, load_bench)


@FUZZ
@given(st.data())
def test_mutated_valid_file(tmp_path_factory, valid_bytes, data):
    buf = bytearray(valid_bytes) if data.draw(st.booleans()) else \
        bytearray(_bench_bytes(data.draw(st.sampled_from(SEMANTIC))))
    for _ in range(data.draw(st.integers(0, 8))):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        buf = buf[: data.draw(st.integers(1, len(buf)))]
    _load(tmp_path_factory, bytes(buf), load_bench)


@FUZZ
@given(st.data())
def test_check_on_mutated_files(tmp_path_factory, valid_bytes, data):
    from vsensor.cli import main

    if data.draw(st.booleans()):  # a byte flipped anywhere
        buf = bytearray(valid_bytes)
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] ^= data.draw(st.integers(1, 255))
    else:  # a valid file whose content is wrong in one of the ways that crashed check before
        buf = _bench_bytes(data.draw(st.sampled_from(SEMANTIC)))
    d = tmp_path_factory.mktemp("c", numbered=True)
    p = d / "x.npz"
    p.write_bytes(bytes(buf))
    assert main(["check", str(p)]) in (0, 2)


@FUZZ
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=300))
def test_arbitrary_edge_times_repair(times):
    for wheel in (OPTICAL, INDUCTIVE):
        try:
            repair_edges(np.asarray(times, float), wheel)
        except VsensorError:
            pass


@FUZZ
@given(st.data())
def test_perturbed_edges_through_the_chain(data):
    n = data.draw(st.integers(3, 5)) * 1440 + 1
    rpm = data.draw(st.floats(300, 2500))
    t = np.arange(n) * (0.5 / (rpm * 6.0))
    k = data.draw(st.integers(0, 20))
    idx = data.draw(st.lists(st.integers(0, n - 1), min_size=k, max_size=k))
    noise = data.draw(st.floats(0, 2.0))
    t = t.copy()
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    t[idx] += noise * rng.standard_normal(len(idx)) * (0.5 / (rpm * 6.0))
    deleted = data.draw(st.booleans())
    if deleted:
        t = np.delete(t, idx)
    try:
        cad = chain_from_edges(t, OPTICAL, dc13(), first_edge_deg=0.0)
    except VsensorError:
        return
    assert np.all(np.isfinite(cad.torque))
    if deleted and any(0 < i < n - 1 for i in idx):  # lost edges inside the record: repaired and said so
        assert cad.quality, "edges were lost but no quality flag says so"


def _fluctuating_edges(wheel, revs):
    """Edge times and true unwrapped angles [rad] of ``wheel`` on an engine whose speed
    fluctuates by 3 % at the firing frequency of a six-cylinder (3rd order)."""
    from vsensor.signals.wheel import edge_angles

    ang = np.radians(edge_angles(wheel, 0.0, 360.0 * revs))
    w = 2 * np.pi * 20.0
    tt = np.linspace(0.0, ang[-1] / w * 1.05, 50 * ang.size)
    return np.interp(ang, w * tt + 0.03 * np.sin(1.5 * w * tt), tt), ang


@FUZZ
@given(st.data())
def test_repaired_edges_keep_their_true_angles(data):
    """Lost and spurious edges (anywhere, any number up to 20) end either in one clear error
    or in a record whose every real edge has its true crank angle: a repair never shifts
    the angles silently."""
    from vsensor.errors import DataError
    from vsensor.signals.wheel import edge_angles_from_times

    wheel = data.draw(st.sampled_from([OPTICAL, INDUCTIVE]))
    t0, ang = _fluctuating_edges(wheel, 4 if wheel is OPTICAL else 10)
    lost = data.draw(st.lists(st.integers(1, t0.size - 1), max_size=20, unique=True))
    extra = data.draw(st.lists(st.floats(0.02, 0.98), max_size=20))
    where = data.draw(st.lists(st.integers(1, t0.size - 2), min_size=len(extra), max_size=len(extra)))
    keep = np.delete(np.arange(t0.size), lost)
    dt = np.diff(t0)
    t = np.sort(np.r_[t0[keep], [t0[i] + f * dt[i] for i, f in zip(where, extra)]])
    try:
        t2, steps, _ = repair_edges(t, wheel)
        a = edge_angles_from_times(t2, wheel, first_edge_deg=0.0, steps=steps)
    except DataError:
        return
    real = np.isin(t2, t0[keep])
    j = np.searchsorted(t0, t2[real])
    d = np.degrees(a[real] - ang[j])
    d -= 720.0 * np.round(d / 720.0)
    assert np.max(np.abs(d)) < 1e-6
