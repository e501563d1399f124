"""Batched per-edge work in the streams: a chunk that cannot complete a firing is only kept,
and the results are those of merging every chunk at once (the previous implementation,
``batch_chunks = False``) for any chunk size, one edge included, with the memory bound the
module states (a boundary window plus a segment plus one chunk)."""

from __future__ import annotations

import numpy as np
import pytest

from vsensor.errors import VsensorError
from vsensor.estimators.percycle import per_cycle_from_edges
from vsensor.io.bench import load_bench
from vsensor.pipeline.batch import bench_edges
from vsensor.pipeline.streaming import StreamingPerCycle


def _feed(bench, cal, chunk, batched):
    t, _ = bench_edges(bench)
    s = StreamingPerCycle(bench.spec, cal, first_edge_deg=bench.optical_first_edge_deg)
    s.batch_chunks = batched
    out = []
    for i in range(0, t.size, chunk):
        out.extend(s.feed(t[i:i + chunk]))
    return out, s


@pytest.mark.parametrize("chunk", [1, 11, 114])
def test_batched_chunks_give_the_results_of_merging_every_chunk(synthetic_grid, chunk):
    from vsensor.testcell.grid import bench_path

    bench = load_bench(bench_path(1900, 0.5))
    t, a = bench_edges(bench)
    batch = per_cycle_from_edges(t, a, bench.spec, mean_imep_pa={c: 15e5 for c in range(1, 7)})
    now, s = _feed(bench, batch.calibration, chunk, True)
    before, _ = _feed(bench, batch.calibration, chunk, False)
    assert now == before  # every field of every firing, the completing edge's time included
    assert [(r.cylinder, r.cycle) for r in now] == list(zip(batch.cylinder, batch.cycle))
    assert s.max_buffer < 300 + chunk


def test_a_bad_chunk_is_refused_at_once_even_when_only_kept():
    from vsensor.spec import dc13

    spec = dc13()

    class Cal:  # the fields the stream reads before a boundary completes
        window_deg = 10.0
        start_deg = 0.0

    s = StreamingPerCycle(spec, Cal())
    s.feed(np.arange(1, 12) * 1e-5)
    s.feed(np.arange(12, 23) * 1e-5)  # kept: no boundary yet
    with pytest.raises(VsensorError, match="strictly increasing"):
        s.feed([3e-4, 2.9e-4])
    with pytest.raises(VsensorError, match="strictly increasing"):
        s.feed([1e-4])  # before the last edge received
    assert s.feed([]) == [] and s.feed(np.arange(23, 30) * 1e-5) == []  # the stream goes on
