"""``vsensor simulate``: write working points with the synthetic test cell (book chapter
"Data"); ``vsensor check`` lives in :mod:`vsensor.cli.check` (it needs no test cell).

``vsensor simulate --rpm R --load L [--cycles N] [--seed S | --grid-seed G] -o FILE`` writes
``FILE`` (bench, ``.npz`` appended if missing) and ``FILE.truth.npz`` beside it;
``--grid-seed G`` simulates the point exactly as the grid (and the book's cache) does, with
the point's own seed ``working_point_seed(G, R, L)``, so ``--grid-seed 0`` reproduces the
book's working point;
``vsensor simulate --grid -o DIR`` writes all 36 working points of the thesis's grid
(Fig. 3.2) into ``DIR``. Existing files are never overwritten without ``--force``, and
that is checked before the (slow) simulation starts; no output may be an input (the
``--engine`` file), a file another program creates meanwhile is never replaced, and a run
refused at its final step removes the files it had created.

``--engine NAME|FILE`` simulates another engine: a preset (``single-cylinder``,
``four-cylinder``, ``v8``, ``v6``, ``spark-four``) or an engine file, whose true shaft, losses and test cell the test cell
generates from the description (:mod:`vsensor.testcell.engines`); ``--grid`` then runs that
engine's own working points, and ``--save-engine FILE`` writes its data sheet as an engine
file (what a user of that engine would have) for ``vsensor import`` / ``estimate --engine``.
"""

from __future__ import annotations

import math
from pathlib import Path

from vsensor import testcell
from vsensor.errors import DataError, VsensorError
from vsensor.io.bench import (
    as_npz_path,
    load_bench,
    read_meta,
    save_working_point,
    summary,
    truth_path_for,
    working_point_name,
)
from vsensor.io.atomic import plan_outputs
from vsensor.io.engine import save_engine_file
from vsensor.io.plausibility import MIN_CYCLES
from vsensor.testcell import grid as testcell_grid
from vsensor.testcell.engines import testcell_engine
from vsensor.testcell.examples import EXAMPLES, write_example
from vsensor.testcell.pickup import write_raw_recording

__all__ = [
    "parse_load",
    "cmd_simulate",
    "register",
]


def parse_load(text) -> float:
    """Load setpoint as a fraction of full-load torque [-] from ``--load``.

    Values up to 1 are fractions (``0.5`` = 50 %, ``1`` = 100 %); values above 1 are
    percent (``50`` = 50 %, ``100`` = 100 %). The result must lie in [0, 1].
    """
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise VsensorError(f"--load must be a number (0.5 or 50 for 50 %), got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise VsensorError(f"--load must be >= 0, got {text!r}")
    frac = value / 100.0 if value > 1.0 else value
    if frac > 1.0:
        raise VsensorError(f"--load {text} is above full load (100 %)")
    return frac


def _resume_problem(bench_path: Path, rpm: float, load: float, n_cycles: int, seed: int):
    """Why an existing grid file cannot be kept for this run (``None``: it can)."""
    truth = truth_path_for(bench_path)
    for p in (bench_path, truth):
        if not p.exists():
            return f"{p.name} is missing"
    try:
        meta = read_meta(bench_path)
        read_meta(truth)
    except DataError as e:
        return e.problem
    got = (meta.get("n_cycles"), meta.get("grid_seed"), meta.get("setpoint"))
    want = (n_cycles, seed, {"rpm": float(rpm), "load": float(load)})
    if got != want:
        return (f"written with n_cycles={got[0]}, seed={got[1]}, setpoint={got[2]}; this run: "
                f"n_cycles={n_cycles}, seed={seed}")
    return None


def _check_grid_dir(out_dir: Path, n_cycles: int, seed: int, force: bool) -> int:
    """Before a grid run: the number of complete, matching working points that will be
    kept; raises FileExistsError (nothing simulated) if any other file would be replaced."""
    if force:
        return 0
    kept, problems = 0, []
    for rpm, load in _grid_points():
        bench = out_dir / f"{working_point_name(rpm, load)}.npz"
        if not bench.exists() and not truth_path_for(bench).exists():
            continue
        why = _resume_problem(bench, rpm, load, n_cycles, seed)
        if why is None:
            kept += 1
        else:
            problems.append(f"{bench.name}: {why}")
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise FileExistsError(f"{out_dir}: existing files differ from this run: {problems[0]}{more}; "
                              "refusing to overwrite (use --force, or another directory)")
    return kept


def _grid_points():
    return list(testcell.GRID)


def _engine_input(args):
    """The ``--engine`` file (an input no output may name), None for a preset."""
    key = getattr(args, "engine", None)
    return None if key is None or Path(key).suffix.lower() not in (".json", ".toml") else Path(key)


def _simulate_engine(args, engine) -> int:
    """``vsensor simulate --engine``: one point, or the engine's grid, of another engine.

    Every output (bench, truth, raw pickup file, ``--save-engine``) is checked before the
    simulation by the write rule (:func:`vsensor.io.atomic.plan_outputs`) and written after
    it, the engine file last; if one is refused at the final step, the files this run had
    already created are removed."""
    if args.grid and args.output and (args.rpm is not None or args.load is not None):
        raise VsensorError("--grid simulates the engine's working points; do not give --rpm/--load")
    outputs, points, paths, bench_path, load = [], [], [], None, None
    if args.grid and args.output:
        out_dir = Path(args.output)
        if out_dir.exists() and not out_dir.is_dir():
            raise VsensorError(f"{out_dir}: --grid needs a directory for -o, this is a file")
        points = engine.working_points()
        paths = [out_dir / f"{working_point_name(r, l)}.npz" for r, l in points]
        outputs += [q for p in paths for q in (p, truth_path_for(p))]
    elif args.output or args.rpm is not None or args.load is not None or not args.save_engine:
        if args.rpm is None or args.load is None:
            raise VsensorError("give --rpm and --load for one working point, or --grid")
        if not (math.isfinite(args.rpm) and args.rpm > 0):
            raise VsensorError(f"--rpm must be > 0, got {args.rpm}")
        if not args.output:
            raise VsensorError("-o/--output is required: the bench file NAME.npz, or a directory with --grid")
        load = parse_load(args.load)
        bench_path = as_npz_path(args.output)
        if bench_path.name.endswith(".truth.npz"):
            raise VsensorError(f"{bench_path}: -o names the bench file NAME.npz; the truth file "
                               "NAME.truth.npz is written beside it")
        outputs += [bench_path, truth_path_for(bench_path)]
        if args.raw_pickup:
            outputs.append(Path(args.raw_pickup))
    if args.save_engine:
        outputs.append(Path(args.save_engine))
    plan = plan_outputs(outputs, inputs=[_engine_input(args)], force=args.force, what="the simulation")
    try:
        if paths:
            out_dir.mkdir(parents=True, exist_ok=True)
            for (rpm, l), bp in zip(points, paths):
                bench, truth = testcell.simulate_working_point(
                    rpm, l, n_cycles=args.cycles, engine=engine,
                    seed=testcell_grid.working_point_seed(args.seed, rpm, l))
                if args.without:
                    bench = testcell.without_channels(bench, args.without)
                save_working_point(bench, truth, bp, overwrite=plan)
            print(f"{out_dir}: {len(paths)} working points of {engine.spec.name!r}")
        elif bench_path is not None:
            seed = args.seed if args.grid_seed is None else testcell_grid.working_point_seed(args.grid_seed, args.rpm, load)
            bench, truth = testcell.simulate_working_point(args.rpm, load, n_cycles=args.cycles, seed=seed,
                                                           engine=engine, progress=True)
            if args.without:
                bench = testcell.without_channels(bench, args.without)
            bp, _ = save_working_point(bench, truth, bench_path, overwrite=plan)
            print(summary(load_bench(bp)))
            if args.raw_pickup:  # placed by the plan: an unchanged old file replaced in one step
                _write_raw(args, bench, truth, plan)
        if args.save_engine:
            save_engine_file(args.save_engine, engine.spec.to_dict(), overwrite=plan)
            print(f"{args.save_engine}: engine file of {engine.spec.name!r} (the data sheet)")
    except BaseException:
        plan.undo()  # nothing of a refused or failed run is left behind
        raise
    return 0


def _write_raw(args, bench, truth, plan) -> None:

    info = write_raw_recording(bench, truth, args.raw_pickup, seed=int(args.seed), manifold=True, overwrite=plan)
    press = " ".join(f"--pressure {c}:{c[1:]}" if c.startswith("p") else f"--{c} {c}" for c in info["columns"][2:])
    print(f"{info['path']}: raw logger file, 100 kHz, columns {', '.join(info['columns'])}; import it with "
          f"vsensor import {info['path']} --engine ENGINE {press} --gain {info['gain']:g} "
          f"--wheel {info['wheel']} --gap-end-deg {info['gap_end_deg']:g} -o NAME.npz")


def cmd_simulate(args) -> int:
    """Handler of ``vsensor simulate``."""
    if getattr(args, "example", None):  # the README's and the book's sample files
        write_example(args.example, args.output or ".", force=args.force)
        return 0
    if getattr(args, "raw_pickup", None) and (not getattr(args, "engine", None) or args.grid):
        raise VsensorError("--raw-pickup writes one working point of --engine; give --engine, --rpm and --load")
    if getattr(args, "save_engine", None) and not getattr(args, "engine", None):
        raise VsensorError("--save-engine writes the engine of --engine; give --engine")
    if not MIN_CYCLES <= args.cycles <= MAX_CYCLES:  # what simulate writes, check accepts and torque
        # and estimate process (their chain drops the first and the last cycle)
        raise VsensorError(f"--cycles must lie in {MIN_CYCLES}..{MAX_CYCLES} (check, torque and estimate need "
                           f"at least {MIN_CYCLES}: the first and the last are dropped; {MAX_CYCLES} cycles "
                           f"are about 0.7 GB), got {args.cycles}")
    if args.workers < 1 or args.workers > 64:
        raise VsensorError(f"--workers must lie in 1..64, got {args.workers}")
    if not args.output and not (getattr(args, "engine", None) and args.save_engine):
        raise VsensorError("-o/--output is required: the bench file NAME.npz, or a directory with --grid")
    if getattr(args, "engine", None):

        return _simulate_engine(args, testcell_engine(args.engine))
    if args.grid:
        if args.rpm is not None or args.load is not None:
            raise VsensorError("--grid simulates all 36 working points; do not give --rpm/--load")
        out_dir = Path(args.output)
        if out_dir.exists() and not out_dir.is_dir():
            raise VsensorError(f"{out_dir}: --grid needs a directory for -o, this is a file")
        kept = _check_grid_dir(out_dir, args.cycles, args.seed, args.force)

        paths = testcell_grid.simulate_grid(out_dir, n_cycles=args.cycles, seed=args.seed,
                              workers=args.workers, force=args.force)
        print(f"{out_dir}: {len(paths)} working points ({len(paths) - kept} simulated, "
              f"{kept} already there and kept)")
        return 0

    if args.rpm is None or args.load is None:
        raise VsensorError("give --rpm and --load for one working point, or --grid")
    if not (math.isfinite(args.rpm) and args.rpm > 0):
        raise VsensorError(f"--rpm must be > 0, got {args.rpm}")
    load = parse_load(args.load)
    bench_path = as_npz_path(args.output)
    if bench_path.name.endswith(".truth.npz"):
        raise VsensorError(f"{bench_path}: -o names the bench file NAME.npz; the truth file "
                           "NAME.truth.npz is written beside it")
    plan = plan_outputs([bench_path, truth_path_for(bench_path)], force=args.force,
                        what="the simulation")  # before simulating

    seed = args.seed
    if args.grid_seed is not None:  # the grid's derived seed: the same point as simulate --grid / the book
        seed = testcell_grid.working_point_seed(args.grid_seed, args.rpm, load)
    bench, truth = testcell.simulate_working_point(args.rpm, load, n_cycles=args.cycles, seed=seed,
                                          progress=True)
    if args.without:
        bench = testcell.without_channels(bench, args.without)
    if args.grid_seed is not None:
        bench.meta["grid_seed"] = int(args.grid_seed)
    bp, _ = save_working_point(bench, truth, bench_path, overwrite=plan)
    print(summary(load_bench(bp)))
    return 0


#: Most engine cycles ``simulate`` records in one working point (a 50-cycle point is
#: about 35 MB before compression; 1000 cycles are 0.7 GB).
MAX_CYCLES = 1000


def register(subparsers) -> None:
    """Add ``simulate`` to the ``vsensor`` command line."""
    p = subparsers.add_parser(
        "simulate",
        help="simulate working points with the synthetic test cell",
        description="Simulate one working point (--rpm, --load) or the whole 36-point grid "
                    "(--grid) and write bench + truth files (book chapter 'Data').",
    )
    p.add_argument("--rpm", type=float, help="speed setpoint [RPM]")
    p.add_argument("--load", help="load setpoint: a fraction 0-1 (0.5) or, above 1, percent (50)")
    p.add_argument("--cycles", type=int, default=50,
                   help=f"engine cycles to record, {MIN_CYCLES}..{MAX_CYCLES} (default 50)")
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, default=0, help="random seed of this working point (default 0)")
    seeds.add_argument("--grid-seed", type=int, default=None, metavar="G",
                       help="simulate the point as the grid with seed G does (its seed is derived from G "
                            "and the setpoint); --grid-seed 0 reproduces the book's working points")
    p.add_argument("-o", "--output", default=None,
                   help="bench file NAME.npz (one point) or directory (--grid)")
    p.add_argument("--engine", metavar="NAME|FILE", default=None,
                   help="simulate another engine: a preset (single-cylinder, four-cylinder, v8, v6, spark-four) or an engine "
                        "file (.json, .toml); its true shaft, losses and test cell are generated from it "
                        "(default: the DC13-class engine)")
    p.add_argument("--without", action="append", default=[], metavar="CHANNEL",
                   choices=sorted(testcell.REMOVABLE_CHANNELS),
                   help="leave a sensor out of the bench file (one working point, or a grid with --engine), as a bench without it "
                        "records (repeatable: optical, cam, manifold, brake, temperatures); "
                        "'--without optical' is the production wheel alone")
    p.add_argument("--raw-pickup", metavar="FILE", default=None,
                   help="with --engine and one working point: also write a data logger's raw text file "
                        "(100 kHz conditioned crank pickup with the weak tooth after the gap, a pressure "
                        "voltage per transducer, the intake and exhaust manifold pressures in kPa) for "
                        "vsensor import")
    p.add_argument("--save-engine", metavar="FILE", default=None,
                   help="with --engine: also write that engine's data sheet as an engine file")
    p.add_argument("--grid", action="store_true", help="simulate all 36 working points into -o DIR")
    p.add_argument("--example", choices=[*EXAMPLES, "all"], default=None, metavar="NAME",
                   help="write the sample files the README's and the book's commands use into the current "
                        f"folder (or -o DIR): {', '.join([*EXAMPLES, 'all'])} (vsensor.testcell.examples)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("--workers", type=int, default=2, help="parallel processes for --grid (default 2)")
    p.set_defaults(func=cmd_simulate)
