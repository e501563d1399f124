"""Per-cycle estimates, misfire detection, streaming and the batch path (issue 12)."""

from __future__ import annotations

import numpy as np
import pytest

from vsensor.estimators.percycle import leakage_fractions, per_cycle_from_edges
from vsensor.evaluation.percycle import per_cycle_errors, true_cycle_imep
from vsensor.pipeline.batch import bench_edges, estimate_many, per_cycle_bench, write_summary_csv
from vsensor.pipeline.streaming import StreamingPerCycle, stream_edges
from vsensor.spec import dc13

MISFIRES = [(2, 3), (5, 6), (6, 8)]


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """Two short working points with injected misfires (800 and 1900 RPM)."""
    from vsensor.io.bench import save_working_point
    from vsensor.testcell import simulate_working_point

    d = tmp_path_factory.mktemp("faulty")
    out = {}
    for rpm, load in ((800, 0.25), (1900, 0.75)):
        bench, truth = simulate_working_point(rpm, load, n_cycles=11, seed=5, misfires=MISFIRES)
        path = d / f"wp_{rpm}.npz"
        save_working_point(bench, truth, path)
        out[rpm] = (path, bench, truth)
    return out


def test_leakage_fractions_are_a_stable_split():
    c = leakage_fractions(dc13())
    assert c[0] > 0.8 and c[0] > c[1] + c[2] and abs(c.sum() - 1.0) < 0.05


def test_faults_are_recorded_and_cut_the_fuel(faulty):
    _, _, truth = faulty[800]
    assert truth.meta["faults"]["misfires"] == [list(m) for m in MISFIRES]
    fs = np.asarray(truth.meta["variations"]["fuel_scale"])
    assert all(fs[c - 1, j] == 0.0 for c, j in MISFIRES)


@pytest.mark.xfail(strict=True, reason="segment-work IMEP (the thesis methods' per-cycle path), test cell 2.0: at "
                   "800 RPM 25 % load one false alarm (cylinder 6, cycle 8) beside the injected misfires; the "
                   "combustion path has none (test_combustion_path_finds_every_misfire_without_false_alarm)")
def test_every_misfire_detected_no_false_alarm(faulty):
    for rpm, (_, bench, truth) in faulty.items():
        res = per_cycle_bench(bench, method="inverse")
        found = set(res.misfires["events"])
        inside = {m for m in MISFIRES if m[1] in set(res.result.cycle[res.result.cylinder == m[0]])}
        assert found == inside, (rpm, found, inside)
        # the per-cycle IMEP of a misfire is near the motored value (truth: about -0.5 bar)
        ti = true_cycle_imep(truth, bench.spec)
        assert all(ti[c][j] < 0.5e5 for c, j in inside)


def test_per_cycle_errors_against_truth(faulty):
    _, bench, truth = faulty[1900]
    res = per_cycle_bench(bench, method="inverse")
    err = per_cycle_errors(res.result.cylinder, res.result.cycle, res.result.imep_pa,
                           true_cycle_imep(truth, bench.spec))
    assert set(err) == set(range(1, 7)) and all(np.isfinite(e["rms_pct"]) for e in err.values())
    assert np.all(res.result.sigma_pa > 0)


def test_streaming_equals_batch_with_bounded_memory(faulty):
    _, bench, _ = faulty[1900]
    t, a = bench_edges(bench)
    batch = per_cycle_from_edges(t, a, bench.spec, mean_imep_pa={c: 15e5 for c in range(1, 7)})
    for chunk in (13, 997, t.size):
        s = StreamingPerCycle(bench.spec, batch.calibration, first_edge_deg=bench.optical_first_edge_deg)
        out = []
        for i in range(0, t.size, chunk):
            out.extend(s.feed(t[i:i + chunk]))
        assert [(r.cylinder, r.cycle) for r in out] == list(zip(batch.cylinder, batch.cycle))
        np.testing.assert_allclose([r.imep_pa for r in out], batch.imep_pa, rtol=0, atol=1e-3)
        if chunk < 1000:
            assert s.max_buffer < 300 + chunk  # a window's edges, not the record
    # latency: every firing is out no later than its segment end + half a speed window
    out = stream_edges(t, bench.spec, batch.calibration, chunk=50)
    lag_deg = [np.degrees(np.interp(r.available_time, t, a)) - r.end_angle_deg for r in out]
    assert max(lag_deg) <= 0.5 * 50 + 1e-6


def test_estimate_many_local_and_dask(faulty, tmp_path):
    paths = [str(p) for p, _, _ in faulty.values()]
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip")
    rows = estimate_many(paths + [str(bad)], workers=1, progress=False, method="inverse")
    assert sum(r["status"] == "ok" for r in rows) == 12
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 1 and "\n" not in failed[0]["error"] and failed[0]["file"] == str(bad)
    csv = write_summary_csv(rows, tmp_path / "summary.csv")
    assert len(csv.read_text().strip().splitlines()) == 14
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        rows_d = estimate_many(paths[:1] + [str(bad)], scheduler=client, progress=False, method="inverse")
    assert [r["status"] for r in rows_d] == ["ok"] * 6 + ["failed"]
    assert rows_d[0]["imep_pa"] == pytest.approx(rows[0]["imep_pa"])


def test_combustion_path_finds_every_misfire_without_false_alarm(faulty):
    """The record-spectrum path (vsensor.estimators.cyclefit): the injected misfires, and
    nothing else, at both speeds; per-cycle CA50 etc. written to the estimate file's arrays."""
    from vsensor.pipeline.bench import estimate_bench

    for rpm, (_, bench, truth) in faulty.items():
        base = estimate_bench(bench, method="combustion", transducers=False)
        res = per_cycle_bench(bench, base=base)
        assert res.combustion is not None and res.method.startswith("combustion")
        found = set(res.misfires["events"])
        inside = {m for m in MISFIRES if m[1] in set(res.result.cycle[res.result.cylinder == m[0]])}
        assert inside and found == inside, (rpm, found, inside)
        ti = true_cycle_imep(truth, bench.spec)
        flagged = res.result.imep_pa[res.misfires["flag"]]
        assert np.all(flagged < 0.2 * np.median(res.result.imep_pa))
        assert all(ti[c][j] < 0.5e5 for c, j in inside)
        # misfired firings have no CA50
        m = res.misfires["flag"]
        assert np.all(np.isnan(res.result.metrics["ca50_deg"][m]))


def test_batch_default_is_the_combustion_path(faulty, tmp_path):
    """``estimate_many`` with the engine's default method: the combustion fit, the per-cycle
    spread of CA50 and the injected misfires in the summary rows."""
    path = str(faulty[800][0])
    rows = estimate_many([path], workers=1, progress=False)
    assert [r["status"] for r in rows] == ["ok"] * 6 and {r["method"] for r in rows} == {"combustion"}
    assert all(r["ca50_std_deg"] is not None and 0 < r["ca50_std_deg"] < 3 for r in rows if r["n_misfires"] == 0)
    assert {r["cylinder"] for r in rows if r["n_misfires"]} == {c for c, j in MISFIRES
                                                                 if j in range(1, 10)}
    csv = write_summary_csv(rows, tmp_path / "s.csv")
    assert "ca50_std_deg" in csv.read_text().splitlines()[0]
