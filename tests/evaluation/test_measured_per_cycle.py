"""Per-cycle metrics of the recorded, pegged transducer traces (what ``vsensor score`` compares
a --per-cycle estimate with on a real bench) agree with the test cell's truth firing by
firing; cylinders without a transducer have none."""

from __future__ import annotations

import numpy as np

from vsensor.evaluation.percycle import measured_cycle_metrics, true_cycle_metrics
from vsensor.io.bench import load_bench, load_truth, truth_path_for
from vsensor.testcell.grid import bench_path


def test_measured_firings_follow_the_truth():
    path = bench_path(1200, 0.5)
    bench = load_bench(path)
    truth = load_truth(truth_path_for(path))
    mm = measured_cycle_metrics(bench)
    tm = true_cycle_metrics(truth, bench.spec, mm["cycles"])
    assert mm["cylinders"] == sorted(int(c) for c in bench.pressure)
    for c in range(1, bench.spec.n_cyl + 1):
        if c not in mm["cylinders"]:
            assert np.all(np.isnan(mm["imep_net_pa"][c - 1]))
            continue
        ok = np.isfinite(mm["imep_net_pa"][c - 1]) & np.isfinite(tm["imep_net_pa"][c - 1])
        assert ok.sum() >= 45
        rel = mm["imep_net_pa"][c - 1][ok] / tm["imep_net_pa"][c - 1][ok] - 1.0
        assert np.max(np.abs(rel)) < 0.03  # the transducer's noise and drift, pegged per cycle
        assert np.max(np.abs(mm["ca50_deg"][c - 1][ok] - tm["ca50_deg"][c - 1][ok])) < 1.0
        # the cycle-to-cycle variation is the truth's, not noise
        assert np.corrcoef(mm["imep_net_pa"][c - 1][ok], tm["imep_net_pa"][c - 1][ok])[0, 1] > 0.8
