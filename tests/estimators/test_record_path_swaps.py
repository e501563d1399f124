"""The record path's second round of optimisations gives the numbers, warnings and errors
of the implementation it replaced (``benchmarks/previous.py`` swaps that one back in):

* a whole estimate of a test-cell working point, with its per-cycle results, equals the
  previous implementation's within 1e-6 (the fit's own tolerance is coarser), and
  ``previous.py`` still runs;
* the mean fit's Jacobian is the forward difference of its residual (every column, the
  intake identified or not), the same whether or not the residual was evaluated at that
  point just before, and its traces equal the previous ``pressure_traces`` bit for bit;
* a cycle plan's average equals the average of its copied cycles bit for bit, and the
  complete cycles are those of :func:`vsensor.conventions.per_cycle`;
* a gapless record found clean without the running median is clean by it too, and one it
  does not find clean is judged by the running median;
* the inductive-gap check's edge positions equal ``np.interp``'s;
* the reader's arrays are disjoint parts of one buffer, equal to ``np.load``'s;
* the plausibility check raises and warns on the same damaged benches as before.
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from builders import bench_content, make_bench
from vsensor import conventions
from vsensor.errors import DataError
from vsensor.estimators import combustion
from vsensor.io import plausibility
from vsensor.signals import wheel

ROOT = Path(__file__).resolve().parents[2]


def _previous_module():
    name = "vsensor_bench_previous"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "previous.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def previous():
    """The previous implementation of the record path, as the benchmarks swap it in."""
    return _previous_module().previous_implementation()


# ----------------------------------------------------------------------------- whole estimate
@pytest.mark.parametrize("wheel_name", ["optical", "inductive"])
def test_the_estimate_and_its_per_cycle_results_equal_the_previous_ones(synthetic_grid, wheel_name):
    from vsensor.io.bench import load_bench
    from vsensor.pipeline.batch import per_cycle_arrays
    from vsensor.pipeline.bench import estimate_bench
    from vsensor.testcell.grid import bench_path

    path = bench_path(1900, 0.5)
    bench = load_bench(path)
    now = estimate_bench(bench, wheel=wheel_name)
    arrays, meta = per_cycle_arrays(bench, now, wheel_name)
    with previous():
        bench0 = load_bench(path)
        before = estimate_bench(bench0, wheel=wheel_name)
        arrays0, meta0 = per_cycle_arrays(bench0, before, wheel_name)
    assert bench0.warnings == bench.warnings
    assert now.calibration["fit"]["nfev"] == before.calibration["fit"]["nfev"]
    for c, e in now.estimates.items():
        p0 = before.estimates[c].pressure
        assert np.max(np.abs(e.pressure - p0)) <= 1e-6 * np.max(p0), c
        for k in ("imep_pa", "p_max_pa", "ca50_deg"):
            assert now.summary[c][k] == pytest.approx(before.summary[c][k], rel=1e-6, abs=1e-6), (c, k)
    assert set(arrays) == set(arrays0)
    for k, v in arrays.items():
        v0 = arrays0[k]
        if v.dtype.kind in "iub":
            np.testing.assert_array_equal(v, v0, err_msg=k)
        else:
            scale = max(float(np.nanmax(np.abs(v0))), 1e-12)
            assert np.allclose(v, v0, rtol=0, atol=1e-6 * scale, equal_nan=True), k
    assert meta["misfires"] == meta0["misfires"]
    # the per-cycle IMEPs are physics, not noise: around the mean fit's, cycle to cycle a few %
    imep = arrays["percycle_imep_pa"]
    assert 0 < np.std(imep) < 0.1 * np.mean(imep)


# ----------------------------------------------------------------------------- the mean fit
def _problem(identify=False):
    from vsensor.spec import engine_with_load

    bench = make_bench(rpm=1500.0, n_cycles=8)
    meas = combustion.measure(bench, wheel="optical")
    spec, _ = engine_with_load(bench.spec)
    opt = combustion.FitOptions(identify_intake=identify)
    return combustion.Problem(meas, spec, opt)


@pytest.mark.parametrize("identify", [False, True])
def test_the_jacobian_is_the_forward_difference_of_the_residual(identify):
    pr = _problem(identify)
    lo, hi = pr.bounds()
    x = np.clip(pr.x0(), lo + 1e-9, hi - 1e-9)
    x[0] += 1.5  # cylinders unlike each other
    x[5] += 3.0
    r0 = pr.residual(x)
    J = pr.jacobian(x)
    n = pr.n
    steps = np.r_[np.tile([0.05, 0.1, 0.01, 0.005 * max(1.0, abs(x[3:4 * n:4].mean()))], n),
                  [1e-4, 1e-4, 1e-4, 1e-3], [1.0]]
    nd = pr.n_data
    for j in range(x.size):
        xj = x.copy()
        xj[j] += steps[j]
        col = (pr.residual(xj) - r0) / steps[j]
        if j % 4 == 3 and j < 4 * n:  # the energy's step is relative to the mean energy: it moves the mean
            col = col[:nd]
            got = J[:nd, j]
        else:
            got = J[:, j]
        assert np.max(np.abs(got - col)) <= 1e-6 * max(np.max(np.abs(col)), 1e-9), j
    assert np.abs(J[:2 * pr.opt.n_harm, :4 * n]).max() > 0  # the cylinders move the harmonics


def test_the_jacobian_is_the_same_with_and_without_the_residual_before_it():
    pr = _problem()
    x = np.clip(pr.x0(), *(b + s for b, s in zip(pr.bounds(), (1e-9, -1e-9))))
    pr.residual(x)
    kept = pr.jacobian(x)
    fresh = _problem().jacobian(x)
    np.testing.assert_array_equal(kept, fresh)
    pr.residual(x + 0.01)  # another point evaluated last: the Jacobian at x is computed anew
    np.testing.assert_array_equal(pr.jacobian(x), fresh)


def test_traces_equal_the_previous_pressure_traces():
    pr = _problem()
    rng = np.random.default_rng(5)
    P = np.column_stack([rng.uniform(-40, 20, 30), rng.uniform(15, 120, 30), rng.uniform(0.1, 5, 30),
                         rng.uniform(0, 40, 30)])
    gl = np.column_stack([rng.uniform(0.8, 1.3, 30), rng.uniform(1.3, 1.4, 30), rng.uniform(1.2, 1.4, 30),
                          rng.uniform(-0.5, 1.5, 30)])
    args = (P, gl, pr.meas.p_int, pr.meas.p_exh, pr.spec, pr.grid, pr.opt.settings)
    now = combustion.pressure_traces(*args)
    before = _previous_module()._pressure_traces(*args)
    np.testing.assert_array_equal(now, before)
    assert np.all(now[:, pr.grid.i_ivc:pr.grid.i_evo].max(axis=1) > pr.meas.p_int)  # compressed and burnt


# ----------------------------------------------------------------------------- cycles
@pytest.mark.parametrize("start_deg", [0.0, 0.05, 3.3])
def test_a_plans_average_is_the_average_of_its_cycles(start_deg):
    th = start_deg + 0.1 * np.arange(9 * 7200)
    rng = np.random.default_rng(1)
    v = 1e5 + 4e6 * np.exp(-((th % 720 - 360) / 30) ** 2) + 1e3 * rng.standard_normal(th.size)
    grid = np.arange(0.0, 720.0, 0.5)
    plan = conventions.average_plan(th, grid)
    per = plan.take(v)
    np.testing.assert_array_equal(plan.mean(v), per.mean(axis=0))
    mean, per0 = conventions.cycle_average(v, th, grid)
    np.testing.assert_array_equal(mean, per.mean(axis=0))
    np.testing.assert_array_equal(per0, per)
    _, cycles, _ = conventions.per_cycle(np.radians(th), v, step_deg=0.5)
    np.testing.assert_array_equal(plan.cycles, cycles)
    np.testing.assert_array_equal(conventions.complete_cycles(th), cycles)
    # the record's first and last (partial) cycles dropped: 0 … 8, or 0 … 9 started 3.3° in
    assert cycles[0] == 1 and cycles[-1] == (8 if start_deg > 1 else 7)
    assert mean.max() == pytest.approx(4.1e6, rel=0.01)  # the peak survives the average


def test_a_plan_on_jittered_angles_interpolates():
    th = 0.1 * np.arange(6 * 7200) + np.random.default_rng(2).uniform(-0.02, 0.02, 6 * 7200)
    v = np.cos(np.radians(th) * 2.5)
    plan = conventions.average_plan(th, np.arange(0.0, 720.0, 0.5))
    assert plan.on_samples is None
    np.testing.assert_array_equal(plan.mean(v), plan.take(v).mean(axis=0))


# ----------------------------------------------------------------------------- clean wheel
def test_clean_pitches_without_the_running_median_agree_with_it():
    rng = np.random.default_rng(7)
    for case in range(60):
        n = 2000
        spread = [0.0, 0.05, 0.2, 0.24, 0.26, 0.4][case % 6]
        dt = 1e-4 * (1.0 + spread * np.sin(np.arange(n) * 2 * np.pi / 720 * (1 + case % 3)))
        dt *= 1.0 + 1e-3 * rng.standard_normal(n)
        if case % 5 == 0:
            dt[rng.integers(n)] *= 2.0  # a missing pulse: not clean
        t = np.concatenate([[0.0], np.cumsum(dt)])
        by_filter = bool(np.abs(np.diff(t) / wheel._running_median(np.diff(t)) - 1.0).max()
                         <= wheel.CLEAN_PITCH_TOL)
        assert wheel._clean_pitches(t) == by_filter, case
    assert not wheel._clean_pitches(np.array([0.0, 1.0, 1.0, 2.0]))  # a repeated stamp


# ----------------------------------------------------------------------------- misfires
def test_misfires_with_the_medians_per_row_equal_the_loop():
    from vsensor.estimators.misfire import detect_misfires

    class Flat:
        pass

    rng = np.random.default_rng(11)
    loop = _previous_module()._detect_misfires_loop
    found = 0
    for case in range(24):
        n = int(rng.integers(4, 40))
        r = Flat()
        r.cycle, r.cylinder = np.repeat(np.arange(1, n + 1), 6), np.tile(np.arange(1, 7), n)
        r.imep_pa = rng.normal(20e5, 0.4e5, 6 * n)
        if case % 2 == 0:
            r.imep_pa[rng.integers(6 * n)] = 0.5e5  # a misfire
        if case % 3 == 0:
            r.imep_pa[rng.integers(6 * n)] = np.nan
        if case % 4 == 0:  # firings in another order
            o = rng.permutation(6 * n)
            r.cycle, r.cylinder, r.imep_pa = r.cycle[o], r.cylinder[o], r.imep_pa[o]
        if case % 5 == 0:  # a cycle short of a firing
            r.cycle, r.cylinder, r.imep_pa = r.cycle[1:], r.cylinder[1:], r.imep_pa[1:]
        if case % 6 == 1:  # cylinder by cylinder, the first and last cycles short (a per-cycle result's layout)
            o = np.lexsort((r.cycle, r.cylinder))
            keep = ~(((r.cycle[o] == 1) & (r.cylinder[o] <= 2)) | ((r.cycle[o] == n) & (r.cylinder[o] >= 4)))
            r.cycle, r.cylinder, r.imep_pa = r.cycle[o][keep], r.cylinder[o][keep], r.imep_pa[o][keep]
        got, ref = detect_misfires(r), loop(r)
        assert got["events"] == ref["events"], case
        for k in ("flag", "deviation_pa", "median_pa", "threshold_pa"):
            np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{case} {k}")
        assert got["sigma_pa"] == ref["sigma_pa"] or (np.isnan(got["sigma_pa"]) and np.isnan(ref["sigma_pa"]))
        found += len(got["events"])
    assert found >= 6  # the planted misfires are found


# ----------------------------------------------------------------------------- plausibility
def test_edge_positions_equal_interpolation():
    edges = np.cumsum(np.random.default_rng(3).uniform(0.9e-4, 1.1e-4, 5000))
    t = np.sort(np.random.default_rng(4).uniform(edges[0], edges[-1], 700))
    got = plausibility._edge_position(t, edges)
    ref = np.interp(t, edges, np.arange(edges.size))
    assert np.max(np.abs(got - ref)) <= 1e-9
    assert plausibility._edge_position(edges[[0, 10, -1]], edges).tolist() == [0.0, 10.0, edges.size - 1.0]


def _damaged(kind):
    arrays, meta = bench_content(make_bench(rpm=1500.0, n_cycles=8))
    arrays = {k: np.asarray(v, float) for k, v in arrays.items()}
    a = arrays["pressure_angle_deg"]
    if kind == "offset drift":
        arrays["pressure_cyl6"] = arrays["pressure_cyl6"] + 1e5 * a / a[-1]
    elif kind == "bar":
        arrays["pressure_cyl1"] = arrays["pressure_cyl1"] / 1e5
    elif kind == "imep":  # the peak 60° after TDC, three times higher: too much work
        arrays["pressure_cyl6"] = 2e5 + 3.0 * (np.roll(arrays["pressure_cyl6"], 600) - 2e5)
    elif kind == "negative imep":  # the peak 30° before TDC, three times higher: no engine
        arrays["pressure_cyl6"] = 2e5 + 3.0 * (np.roll(arrays["pressure_cyl6"], -300) - 2e5)
    elif kind == "gap a little off":
        meta["sensors"]["inductive"]["gap_end_deg"] = 4.5
    elif kind == "gap off":
        meta["sensors"]["inductive"]["gap_end_deg"] = 8.0
    return arrays, meta


@pytest.mark.parametrize("kind, expect", [("clean", None), ("offset drift", "drifts"), ("bar", DataError),
                                          ("imep", "net IMEP"), ("negative imep", DataError),
                                          ("gap a little off", "sit"), ("gap off", DataError)])
def test_plausibility_raises_and_warns_as_before(kind, expect):
    def outcome():
        arrays, meta = _damaged(kind)
        try:
            return plausibility.check_bench(arrays, meta, "wp.npz")
        except DataError as e:
            return e

    now = outcome()
    with previous():
        before = outcome()
    if isinstance(before, DataError):
        assert isinstance(now, DataError) and str(now) == str(before)
    else:
        assert now == before
    if expect is DataError:
        assert isinstance(now, DataError)
    elif expect is None:
        assert now == []
    else:
        assert any(expect in w for w in now), now


# ----------------------------------------------------------------------------- reader
def test_the_reader_fills_one_buffer_with_disjoint_arrays(tmp_path):
    from vsensor.io import bench as io_bench
    from vsensor.io.bench import load_bench, save_bench

    path = save_bench(make_bench(n_cycles=4), tmp_path / "wp.npz")
    bench = load_bench(path)
    keys = ["optical_edge_times", "inductive_edge_times", "pressure_angle_deg", "intake_pressure",
            "exhaust_pressure"]
    arrays = [getattr(bench, k) for k in keys] + [bench.pressure[c] for c in (1, 6)]
    bases = {id(a.base) for a in arrays if a.base is not None}
    assert len(bases) == 1  # one buffer
    for i, a in enumerate(arrays):
        assert a.flags.writeable and a.ctypes.data % io_bench._ALIGN == 0
        for b in arrays[i + 1:]:
            assert not np.shares_memory(a, b)
    with np.load(path) as z:
        for k, a in zip(keys, arrays):
            np.testing.assert_array_equal(a, z[k].astype(np.float64))
    keep = bench.pressure[6].copy()
    bench.pressure[1][:] = 0.0  # one channel written: the others are not
    np.testing.assert_array_equal(bench.pressure[6], keep)
    with contextlib.ExitStack() as stack:
        stack.enter_context(previous())
        own = load_bench(path)
    assert own.pressure[1].base is None or own.pressure[1].base is not own.pressure[6].base
    np.testing.assert_array_equal(own.pressure[6], keep)


@pytest.mark.parametrize("where, value, what", [(-1, np.inf, "Inf"), (0, -np.inf, "Inf"), (100, np.nan, "NaN"),
                                                (100, np.inf, "Inf")])
def test_rising_channels_with_an_infinity_or_nan_are_refused(tmp_path, where, value, what):
    """A rising channel's finiteness is read from its ends: an infinity can only sit there,
    a NaN (or an infinity inside) stops it rising and is found by its sum."""
    import zipfile

    from builders import write_npz
    from vsensor.io.bench import load_bench

    arrays, meta = bench_content(make_bench(n_cycles=4))
    t = np.asarray(arrays["optical_edge_times"], float).copy()
    t[where] = value
    arrays["optical_edge_times"] = t
    path = tmp_path / "wp.npz"
    write_npz(path, arrays, meta)
    with zipfile.ZipFile(path) as z:
        assert z.getinfo("optical_edge_times.npy").compress_type == zipfile.ZIP_STORED
    with pytest.raises(DataError, match=f"optical_edge_times.*{what}"):
        load_bench(path)
