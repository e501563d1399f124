"""The estimator registry: one registration adds an estimator to ``estimate_bench``, the
command line (choices, ``--help``, the estimate file) and the defaults; declared needs and
unknown options are clear errors, never a fall-back to another method."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1]))
from builders import make_bench  # noqa: E402

from vsensor.cli import build_parser, main  # noqa: E402
from vsensor.errors import DataError, VsensorError  # noqa: E402
from vsensor.estimators import registry  # noqa: E402
from vsensor.estimators.builtin import CombustionOptions  # noqa: E402
from vsensor.estimators.pressure import PressureEstimate  # noqa: E402
from vsensor.estimators.registry import BenchEstimate, EstimatorInfo, Needs, summarize  # noqa: E402
from vsensor.estimators.separation import SeparationOptions, transducer_free_pressures  # noqa: E402
from vsensor.io.bench import save_bench  # noqa: E402
from vsensor.io.estimate import load_estimate  # noqa: E402
from vsensor.pipeline import bench as pbench  # noqa: E402
from vsensor.pipeline.bench import estimate_bench  # noqa: E402
from vsensor.signals.channels import bench_cycle_channels  # noqa: E402
from vsensor.spec import dc13  # noqa: E402


# ----------------------------------------------------------------------------- the example estimator
@dataclass(frozen=True)
class MotoredOptions:
    """Options of the example: ``step_deg`` the grid step [deg]."""

    step_deg: float = 1.0


def run_motored(bench, engine, options, context) -> BenchEstimate:
    """Every cylinder's motored model pressure [Pa] (no combustion): the crudest estimate."""
    grid = np.arange(0.0, 720.0, options.step_deg)
    ch = bench_cycle_channels(bench, grid)
    p, _ = transducer_free_pressures(bench, engine, grid, float(bench.rpm), channels=ch, combustion=False)
    ests = {c: PressureEstimate(grid, p[c - 1], np.zeros(grid.size), np.ones(grid.size, bool), "motored")
            for c in context.cylinders}
    return BenchEstimate(cad=None, channels=ch, separations={}, estimates=ests,
                         summary={c: summarize(e, engine, c) for c, e in ests.items()}, grid_deg=grid,
                         assumptions={"channels": {}, "wheel": context.wheel, "phase_from": None,
                                      "others": "motored model", "reference_cylinder": None})


MOTORED = EstimatorInfo(name="motored", options_type=MotoredOptions, needs=Needs(), run=run_motored,
                        summary="the motored model pressure of every cylinder (an example)")


@pytest.fixture
def motored():
    registry.register(MOTORED)
    try:
        yield MOTORED
    finally:
        registry.unregister("motored")


@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("small") / "wp.npz"
    save_bench(make_bench(n_cycles=4), path)
    return path


# ----------------------------------------------------------------------------- the built-ins
def test_builtins_are_registered_with_their_options():
    assert registry.names()[:4] == ("combustion", "rts", "kalman", "inverse")
    assert pbench.ALL_METHODS == registry.names() and pbench.DEFAULT_METHOD == "combustion"
    assert registry.get("combustion").options_type is CombustionOptions
    for name in ("rts", "kalman", "inverse"):
        assert registry.get(name).option_names == ("others", "crankshaft", "debias", "reference_cylinder", "impl")
    with pytest.raises(VsensorError, match="unknown method 'nope': one of combustion, rts"):
        registry.get("nope")


def test_the_default_is_the_combustion_fit_on_every_engine():
    assert registry.default_for(dc13()) == "combustion"
    assert registry.default_for(dc13().without_load()) == "combustion"  # the preset's assumed data sheet
    other = dc13().without_load().replace(flywheel_inertia=3.0)  # no load side: never a fall-back to rts
    assert registry.default_for(other) == "combustion" == pbench.default_method(other)


def test_an_option_the_method_does_not_take_is_a_clear_error(small_file):
    from vsensor.io.bench import load_bench

    bench = load_bench(small_file)
    for method, kw in (("combustion", {"others": "model"}), ("combustion", {"crankshaft": "dynamic"}),
                       ("rts", {"transducers": False}), ("inverse", {"fit_options": object()})):
        with pytest.raises(VsensorError, match=f"method '{method}' does not take {next(iter(kw))}="):
            estimate_bench(bench, method=method, **kw)
    with pytest.raises(VsensorError, match="takes options of type SeparationOptions"):
        estimate_bench(bench, method="rts", options=CombustionOptions())
    with pytest.raises(VsensorError, match="unknown crankshaft"):
        estimate_bench(bench, method="rts", crankshaft="bent")


def test_options_map_keywords_and_keep_defaults():
    info = registry.get("rts")
    assert registry.make_options(info) == SeparationOptions()
    o = registry.make_options(info, SeparationOptions(debias=True), others="model", crankshaft=None)
    assert o == SeparationOptions(others="model", debias=True)


# ----------------------------------------------------------------------------- a new estimator
def test_a_registered_estimator_runs_through_estimate_bench(small_file, motored):
    from vsensor.io.bench import load_bench

    bench = load_bench(small_file)
    assert "motored" in pbench.ALL_METHODS
    res = estimate_bench(bench, method="motored", cylinders=[1, 6])
    assert res.method == "motored" and res.options == MotoredOptions()
    assert sorted(res.estimates) == [1, 6] and res.grid_deg.size == 720
    p = res.estimates[6].pressure
    # motored: the compression peak at cylinder 6's TDC, no combustion after it
    tdc = bench.spec.tdc_deg[5]
    k = int(np.argmax(p))
    assert abs((res.grid_deg[k] - tdc + 360.0) % 720.0 - 360.0) < 5.0
    assert res.summary[6]["p_max_pa"] == pytest.approx(p.max(), rel=1e-3)
    assert estimate_bench(bench, method="motored", options=MotoredOptions(step_deg=2.0)).grid_deg.size == 360
    with pytest.raises(VsensorError, match="method 'motored' does not take others="):
        estimate_bench(bench, method="motored", others="model")


def test_a_registered_estimator_is_a_cli_choice_with_its_summary(small_file, motored, tmp_path, capsys):
    sub = next(a for a in build_parser()._subparsers._group_actions)
    estimate = sub.choices["estimate"]
    assert "motored" in next(a for a in estimate._actions if a.dest == "method").choices
    assert "motored: the motored model pressure of every cylinder" in " ".join(estimate.format_help().split())
    out = tmp_path / "est.npz"
    assert main(["estimate", str(small_file), "-o", str(out), "--method", "motored", "--cylinder", "6"]) == 0
    printed = capsys.readouterr().out
    assert "method motored" in printed and "others" not in printed.splitlines()[0]
    est = load_estimate(out)
    assert est["meta"]["method"] == "motored" and est["meta"]["step_deg"] == 1.0 and est["cylinders"] == [6]
    # the thesis options are refused for it, with the method named
    assert main(["estimate", str(small_file), "-o", str(tmp_path / "x.npz"), "--method", "motored",
                 "--others", "model", "-q"]) == 2
    assert "method 'motored' does not take others=" in capsys.readouterr().err


def test_unregistered_estimator_is_gone_from_the_cli(small_file, tmp_path):
    registry.register(MOTORED)
    registry.unregister("motored")
    assert "motored" not in registry.names()
    with pytest.raises(SystemExit):
        main(["estimate", str(small_file), "-o", str(tmp_path / "y.npz"), "--method", "motored"])


def test_needs_are_checked_before_the_estimator_runs(small_file):
    import dataclasses

    from vsensor.io.bench import load_bench

    calls = []

    def run(bench, engine, options, context):  # pragma: no cover - must never be reached
        calls.append(1)
        raise AssertionError("ran despite unmet needs")

    bench = load_bench(small_file)
    no_tr = dataclasses.replace(bench, pressure={})
    needy = EstimatorInfo(name="needy", options_type=MotoredOptions, needs=Needs(transducer=True), run=run,
                          summary="needs a transducer")
    optical_only = dataclasses.replace(needy, name="opt", needs=Needs(wheels=("optical",)))
    loaded = dataclasses.replace(needy, name="loaded", needs=Needs(load_side=True))
    for info in (needy, optical_only, loaded):
        registry.register(info)
    try:
        with pytest.raises(DataError, match="method 'needy' needs a cylinder-pressure transducer"):
            estimate_bench(no_tr, method="needy")
        with pytest.raises(DataError, match="method 'opt' works on the optical wheel, not the inductive one"):
            estimate_bench(bench, method="opt", wheel="inductive")
        other = bench.spec.without_load().replace(flywheel_inertia=3.0)
        with pytest.raises(VsensorError, match="method 'loaded' needs the engine's load side"):
            estimate_bench(bench, method="loaded", engine=other)
        assert not calls
        with pytest.raises(VsensorError, match="already registered"):
            registry.register(dataclasses.replace(needy))
    finally:
        for name in ("needy", "opt", "loaded"):
            registry.unregister(name)


def test_registration_refuses_what_cannot_work():
    with pytest.raises(VsensorError, match="must be a dataclass"):
        EstimatorInfo(name="x", options_type=dict, needs=Needs(), run=run_motored, summary="")
    with pytest.raises(VsensorError, match="must be a word"):
        EstimatorInfo(name="two words", options_type=MotoredOptions, needs=Needs(), run=run_motored, summary="")
    with pytest.raises(VsensorError, match="takes an EstimatorInfo"):
        registry.register("motored")
