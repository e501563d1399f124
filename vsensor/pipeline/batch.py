"""Per-cycle estimates of a bench file, and estimates over many recordings (beyond the thesis).

* :func:`bench_edges` — one wheel's edge times and unwrapped angles, exactly as the CAD chain
  phases them;
* :func:`per_cycle_bench` — per-firing IMEP of every cylinder (:mod:`vsensor.estimators.percycle`)
  around a cycle-averaged fit (default: :func:`vsensor.pipeline.bench.estimate_bench`'s IMEP),
  with misfire and imbalance flags (:mod:`vsensor.estimators.misfire`);
* :func:`estimate_many` — a folder or glob of bench files: parallel local processes
  (``concurrent.futures``) by default, a Dask distributed cluster when ``scheduler`` is an
  address or a ``distributed.Client``; a progress bar; one summary row per file and cylinder;
  a file that fails is reported with its one-line error and never stops the others.
"""

from __future__ import annotations

import csv
import glob
import io
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from vsensor.conventions import own_angle_deg
from vsensor.errors import VsensorError
from vsensor.estimators.cyclefit import CycleOptions, per_cycle_combustion
from vsensor.estimators.misfire import detect_imbalance, detect_misfires
from vsensor.estimators.percycle import per_cycle_from_edges
from vsensor.io.atomic import atomic_write_text
from vsensor.io.bench import load_bench
from vsensor.io.engine import EngineFile, with_learned_wheel
from vsensor.models.kinematics import cylinder_volume_derivative
from vsensor.pipeline.bench import estimate_bench
from vsensor.signals.wheel import OPTICAL, Wheel, edge_angles_from_times, wheel_from_meta
from vsensor.spec import engine_with_load

__all__ = ["bench_edges", "imep_sigma", "PerCycleBench", "per_cycle_bench", "find_recordings",
           "estimate_file", "per_cycle_arrays", "estimate_many", "write_summary_csv", "SUMMARY_FIELDS"]


def bench_edges(bench, wheel="optical"):
    """One wheel's edge times and unwrapped angles, phased as
    :func:`vsensor.signals.cad.crank_torque` phases them.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel
        The wheel.

    Returns
    -------
    edge_times : ndarray
        Edge time stamps [s].
    edge_angles : ndarray
        Their unwrapped crank angles [rad].
    """
    file = bench.path or "bench"
    ref = float(bench.pressure_angle_deg[0]) if len(bench.pressure_angle_deg) else 0.0
    if wheel == "optical":
        t = np.asarray(bench.optical_edge_times, float)
        return t, edge_angles_from_times(t, OPTICAL, first_edge_deg=bench.optical_first_edge_deg,
                                         reference_deg=ref, file=file)
    if isinstance(wheel, Wheel) or wheel == "inductive":
        w = wheel if isinstance(wheel, Wheel) else wheel_from_meta("inductive", bench.meta)
        t = np.asarray(bench.inductive_edge_times, float)
        cam = float(bench.meta["sensors"]["cam"]["pulse_deg"])
        return t, edge_angles_from_times(t, w, cam_pulse_times=bench.cam_pulse_times, cam_pulse_deg=cam,
                                         reference_deg=ref, file=file)
    raise VsensorError(f"unknown wheel {wheel!r} (use 'optical' or 'inductive')")


def imep_sigma(est, spec, cylinder: int) -> float:
    """1-σ of a cycle-averaged estimate's IMEP from its pressure 1-σ band, the samples taken
    as fully correlated over each 10° (a conservative, documented simplification).

    Parameters
    ----------
    est : vsensor.estimators.pressure.PressureEstimate
        The estimate (1-σ ``sigma`` [Pa] on ``theta_deg`` [deg]).
    spec : EngineSpec
        The engine.
    cylinder : int
        The cylinder (1-based).

    Returns
    -------
    float
        1-σ of the net IMEP [Pa].
    """
    phi = np.deg2rad(own_angle_deg(est.theta_deg, spec.tdc_deg[cylinder - 1]))
    step = math.radians(float(np.median(np.diff(est.theta_deg))))
    contrib = np.abs(np.asarray(est.sigma) * cylinder_volume_derivative(phi, spec)) * step
    n = max(1, int(round(math.radians(10.0) / step)))
    blocks = np.add.reduceat(contrib, np.arange(0, contrib.size, n))
    return float(np.sqrt(np.sum(blocks**2)) / spec.displacement_per_cylinder)


@dataclass
class PerCycleBench:
    """:func:`per_cycle_bench`'s result: ``result`` the per-firing estimates (a
    :class:`~vsensor.estimators.percycle.PerCycleResult`, or the flat view of the
    combustion path's :class:`~vsensor.estimators.cyclefit.CycleCombustion`), ``misfires``
    and ``imbalance`` the detections, ``cov`` COV of IMEP per cylinder [-], ``combustion``
    the per-cycle combustion result (IMEP, CA50, peak pressure and location per firing) or
    None, ``method`` which path made it.

    Parameters
    ----------
    result : PerCycleResult or FlatPerCycle
        Per-firing estimates (IMEP [Pa] and 1-σ per cylinder and cycle).
    misfires : dict
        :func:`vsensor.estimators.misfire.detect_misfires`'s result.
    imbalance : dict
        :func:`vsensor.estimators.misfire.detect_imbalance`'s result.
    cov : dict
        COV of IMEP per cylinder [-].
    combustion : vsensor.estimators.cyclefit.CycleCombustion or None
        The per-cycle combustion result.
    method : str
        ``"segment work"`` or ``"combustion (record spectrum)"``.
    """

    result: object
    misfires: dict
    imbalance: dict
    cov: dict
    combustion: object = None
    method: str = "segment work"


def per_cycle_bench(bench, base=None, wheel: str = "optical", mean_imep_pa: dict | None = None,
                    sigma_mean_pa: dict | None = None, cycle_options=None, **estimate_kwargs) -> PerCycleBench:
    """Per-cycle estimates of every cylinder of a bench recording, with misfire and
    imbalance flags.

    With a combustion fit (``base`` made with ``method="combustion"``, or none given and the
    combustion method chosen by ``estimate_kwargs`` or :func:`~vsensor.pipeline.bench.default_method`),
    every firing's IMEP, CA50, peak pressure and location come from the record-spectrum
    inversion of :mod:`vsensor.estimators.cyclefit` (``cycle_options`` its
    :class:`~vsensor.estimators.cyclefit.CycleOptions`). Otherwise the per-firing IMEP comes
    from the segment works of :mod:`vsensor.estimators.percycle` around the mean of
    ``mean_imep_pa`` {cylinder: Pa} if given (any cycle-averaged fit), else of ``base``,
    else of :func:`vsensor.pipeline.bench.estimate_bench` run here with ``estimate_kwargs``.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    base : vsensor.estimators.registry.BenchEstimate, optional
        A cycle-averaged estimate of this recording; its ``method`` chooses the path.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel
        The wheel whose edges are used.
    mean_imep_pa : dict, optional
        {cylinder: mean net IMEP [Pa]} to track the firings around.
    sigma_mean_pa : dict, optional
        {cylinder: 1-σ of that mean [Pa]}.
    cycle_options : vsensor.estimators.cyclefit.CycleOptions, optional
        Options of the record-spectrum path.
    **estimate_kwargs
        Passed to :func:`vsensor.pipeline.bench.estimate_bench` when ``base`` is made here
        (``engine`` also selects the engine of the combustion path).

    Returns
    -------
    PerCycleBench
        The per-firing estimates with misfire and imbalance flags and COV.
    """
    spec = bench.spec
    source = "given"
    if mean_imep_pa is None:
        if base is None:
            base = estimate_bench(bench, wheel=wheel, **estimate_kwargs)
        if base.method == "combustion":
            return _per_cycle_combustion(bench, base, wheel, cycle_options, estimate_kwargs.get("engine"))
        mean_imep_pa = {c: s["imep_pa"] for c, s in base.summary.items()}
        sigma_mean_pa = {c: imep_sigma(e, spec, c) for c, e in base.estimates.items()}
        source = f"estimate_bench ({next(iter(base.estimates.values())).method})"
    t, ang = bench_edges(bench, wheel)
    res = per_cycle_from_edges(t, ang, spec, mean_imep_pa=mean_imep_pa, sigma_mean_pa=sigma_mean_pa,
                               source=source)
    return PerCycleBench(result=res, misfires=detect_misfires(res), imbalance=detect_imbalance(res),
                         cov=res.cov())


def _per_cycle_combustion(bench, base, wheel, cycle_options, engine) -> PerCycleBench:
    spec, _ = engine_with_load(bench.spec if engine is None else engine)
    meas = base.measurement
    # the wheel the fit used (a calibrated Wheel object is passed on as it is)
    # the speed the mean fit measured (same wheel, faults already repaired), unless another wheel is asked for
    src = meas.speed if (meas.speed is not None and not isinstance(wheel, Wheel)) else bench
    cc = per_cycle_combustion(src, base.combustion, spec, meas, cycle_options or CycleOptions(),
                              wheel=wheel if isinstance(wheel, Wheel) else meas.wheel)
    flat = cc.flat()
    return PerCycleBench(result=flat, misfires=detect_misfires(flat), imbalance=detect_imbalance(flat),
                         cov=flat.cov(), combustion=cc, method="combustion (record spectrum)")


def per_cycle_arrays(bench, base, wheel: str = "optical"):
    """The estimate file's per-cycle keys and ``meta["per_cycle"]`` (book, data chapter):
    ``(arrays, meta)`` for :func:`vsensor.io.estimate.save_estimate`'s ``extra_arrays``.

    Always ``percycle_cylinder``, ``percycle_cycle``, ``percycle_imep_pa``,
    ``percycle_sigma_pa`` (IMEP 1-σ), ``percycle_misfire``; the combustion path adds
    ``percycle_ca50_deg``, ``percycle_p_max_pa``, ``percycle_theta_max_deg`` and their 1-σ
    (``percycle_sigma_ca50_deg`` …), the segment-work path ``percycle_work_j``.

    Parameters
    ----------
    bench : vsensor.io.bench.BenchData
        The recording.
    base : vsensor.estimators.registry.BenchEstimate
        Its cycle-averaged estimate.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel
        The wheel whose edges are used.

    Returns
    -------
    arrays : dict
        The ``percycle_*`` arrays (IMEP [Pa], CA50 [deg], peak pressure [Pa] …).
    meta : dict
        JSON-ready: path, COV, misfires, imbalance, calibration.
    """
    pcb = per_cycle_bench(bench, base=base, wheel=wheel)
    r = pcb.result
    arrays = {"percycle_cylinder": np.asarray(r.cylinder).astype(np.int64),
              "percycle_cycle": np.asarray(r.cycle).astype(np.int64),
              "percycle_imep_pa": np.asarray(r.imep_pa, float), "percycle_sigma_pa": np.asarray(r.sigma_pa, float),
              "percycle_misfire": np.asarray(pcb.misfires["flag"], bool)}
    if pcb.combustion is not None:
        for key in ("ca50_deg", "p_max_pa", "theta_max_deg"):
            arrays[f"percycle_{key}"] = np.asarray(r.metrics[key], float)
            arrays[f"percycle_sigma_{key}"] = np.asarray(r.sigma[key], float)
        o = pcb.combustion.options
        calibration = {"method": pcb.method,
                       "options": {"sigma_soc_deg": o.sigma_soc_deg, "sigma_energy_frac": o.sigma_energy_rel,
                                   "order_min": o.order_min, "order_max": o.order_max,
                                   "n_taper_cycles": o.taper_cycles, "step_deg": o.step_deg,
                                   "offset_deg": o.offset_deg, "min_window_frac": o.min_window,
                                   "exact_metrics": bool(o.exact_metrics), "metrics": list(o.metrics)},
                       "noise_nm": [float(x) for x in pcb.combustion.noise]}
    else:
        arrays["percycle_work_j"] = r.work
        calibration = r.calibration.to_dict()
    meta = {"method": pcb.method, "cov_imep": {str(c): v for c, v in pcb.cov.items()},
            "misfires": [list(m) for m in pcb.misfires["events"]],
            "imbalance": {"deviation": {str(c): v for c, v in pcb.imbalance["deviation"].items()},
                          "cylinders": pcb.imbalance["cylinders"], "threshold": pcb.imbalance["threshold"]},
            "calibration": calibration}
    return arrays, meta


# ----------------------------------------------------------------------------- many recordings
#: Columns of the summary CSV (one row per file and cylinder; failed files one row, cylinder empty;
#: ``quality`` the notes of a row the data cannot fully support, e.g. per-cycle results skipped).
SUMMARY_FIELDS = ("file", "status", "error", "method", "speed_rpm", "load_frac", "cylinder", "imep_pa", "p_max_pa",
                  "theta_max_deg", "ca50_deg", "cov_imep_pct", "ca50_std_deg", "n_cycles", "n_misfires",
                  "imbalance_pct", "imbalanced", "quality")


def find_recordings(spec_or_paths) -> list[Path]:
    """Bench files of a folder (``*.npz``; the test cell's truth files beside them, stem
    ending ``.truth``, are skipped, never opened), a glob pattern, or a list.

    Parameters
    ----------
    spec_or_paths : str, pathlib.Path or list
        A folder, a glob pattern or a list of paths.

    Returns
    -------
    list of pathlib.Path
        The bench files, sorted (a list keeps its order).
    """
    if isinstance(spec_or_paths, (list, tuple)):
        items = [Path(p) for p in spec_or_paths]
    else:
        p = Path(spec_or_paths)
        items = sorted(p.glob("*.npz")) if p.is_dir() else sorted(Path(x) for x in glob.glob(str(spec_or_paths)))
    return [p for p in items if not Path(p.stem).suffix == ".truth"]


def _error_row(path, e) -> dict:
    msg = (str(e) if isinstance(e, VsensorError) else f"{type(e).__name__}: {e}").splitlines()
    return {"file": str(path), "status": "failed", "error": msg[0] if msg else type(e).__name__}


def estimate_file(path, method: str | None = None, others: str | None = None, wheel: str | None = None,
                  per_cycle: bool = True, engine=None, cylinders=None, reference_cylinder: int | None = None,
                  debias: bool | None = None, crankshaft: str | None = None,
                  transducers: bool | None = None) -> list[dict]:
    """Summary rows of one bench file (never raises: a failure is one row with ``status``
    ``"failed"`` and the one-line ``error``). ``method`` default: the engine's default
    (:func:`vsensor.pipeline.bench.default_method`, the combustion fit for the DC13, whose
    per-cycle path also gives the spread of CA50 over the cycles, ``ca50_std_deg``). The
    defaults are those of ``vsensor estimate FILE``: ``others`` and ``wheel`` None take the
    same rules (:func:`vsensor.estimators.separation.default_others`,
    :func:`vsensor.signals.cad.default_wheel`), and the row's ``method`` is the estimate's.
    Every option of ``vsensor estimate FILE`` is honoured; a cylinder the file does not have,
    or a reference cylinder without a transducer, is that file's failed row. When the
    per-cycle step cannot run on the file (a data error, e.g. a 3-cycle record: the
    combustion path needs 4 complete cycles) the rows keep the cycle-averaged results, the
    per-cycle columns stay empty and ``quality`` says why; ``quality`` also names the
    estimate's quality flags of that cylinder (``uncertain``, ...).

    Parameters
    ----------
    path : str or pathlib.Path
        The bench file.
    method : str, optional
        A registered estimator; default the engine's.
    others : {"measured", "model", "motored"}, optional
        Thesis methods: the other cylinders' pressure assumption.
    wheel : {"optical", "inductive"}, optional
        The crank-angle sensor.
    per_cycle : bool
        Add the per-cycle columns (COV [%], misfires, imbalance [%], CA50 spread [deg]).
    engine : EngineSpec or vsensor.io.engine.EngineFile, optional
        The engine to use instead of the bench file's (as ``vsensor estimate --engine``:
        a calibrated engine file's learned wheel is applied too).
    cylinders : list of int, optional
        The cylinders to estimate (1-based; default all of the engine's).
    reference_cylinder : int, optional
        Thesis methods with ``others="measured"``: the measured cylinder standing in for
        the others.
    debias : bool, optional
        Thesis methods: remove the separated torque's constant bias.
    crankshaft : {"rigid", "dynamic"}, optional
        Thesis methods: the separation model.
    transducers : bool, optional
        Combustion fit: False uses the crank-angle sensor only (``--no-transducers``).

    Returns
    -------
    list of dict
        One row per cylinder (:data:`SUMMARY_FIELDS`: IMEP [Pa], peak pressure [Pa], its
        location and CA50 [deg]), or one failed row.
    """
    try:
        bench = load_bench(path)
        if isinstance(engine, EngineFile):  # its learned wheel for the per-cycle step too
            bench = with_learned_wheel(bench, engine)
        spec = engine.spec if isinstance(engine, EngineFile) else engine
        n_cyl = (spec or bench.spec).n_cyl
        if cylinders is not None:
            bad = [c for c in cylinders if not 1 <= int(c) <= n_cyl]
            if bad:
                raise VsensorError(f"{path}: --cylinder {','.join(map(str, bad))}: the engine has cylinders 1..{n_cyl}")
        if reference_cylinder is not None and reference_cylinder not in bench.pressure:
            raise VsensorError(f"{path}: --reference-cylinder {reference_cylinder}: the file has cylinder pressures "
                               f"{sorted(bench.pressure) or 'none'} (without a transducer use --others model)")
        base = estimate_bench(bench, cylinders=None if cylinders is None else sorted(set(cylinders)),
                              method=method, others=others, wheel=wheel, engine=engine,
                              reference_cylinder=reference_cylinder, debias=debias, crankshaft=crankshaft,
                              transducers=transducers)
        pcb, quality = None, ""
        if per_cycle:
            try:
                pcb = per_cycle_bench(bench, base=base, wheel=base.assumptions["wheel"], engine=spec)
            except VsensorError as e:  # the file cannot support per-cycle results: say so, keep the rest
                quality = "per-cycle skipped: " + " ".join(str(e).split())
        flags = [q for q in (base.quality or []) if isinstance(q, dict) and q.get("flag")]
        rows = []
        for c, s in base.summary.items():
            mine = [q["flag"] for q in flags if q.get("cylinder") in (None, c)]  # this cylinder's flags
            note = "; ".join(x for x in [quality, ", ".join(dict.fromkeys(mine))] if x)
            row = {"file": str(path), "status": "ok", "error": "", "speed_rpm": bench.rpm, "load_frac": bench.load,
                   "method": base.method,
                   "cylinder": c, "imep_pa": s["imep_pa"], "p_max_pa": s["p_max_pa"],
                   "theta_max_deg": s["theta_max_deg"], "ca50_deg": s.get("ca50_deg"), "quality": note}
            if pcb is not None:
                _, v, _ = pcb.result.table(c)
                row.update(cov_imep_pct=100 * pcb.cov[c], n_cycles=int(v.size),
                           n_misfires=sum(1 for (cc, _) in pcb.misfires["events"] if cc == c),
                           imbalance_pct=100 * pcb.imbalance["deviation"][c],
                           imbalanced=c in pcb.imbalance["cylinders"])
                if pcb.combustion is not None:
                    ca = pcb.combustion.metrics["ca50_deg"][c - 1]
                    ca = ca[np.isfinite(ca)]
                    row["ca50_std_deg"] = float(np.std(ca, ddof=1)) if ca.size > 2 else None
            rows.append(row)
        return rows
    except (Exception, RecursionError, MemoryError) as e:  # noqa: BLE001 - a failed file is reported, never fatal
        return [_error_row(path, e)]


def estimate_many(recordings, workers: int | None = None, scheduler=None, progress: bool = True,
                  **kwargs) -> list[dict]:
    """Estimate every bench file of ``recordings`` (folder, glob or list); rows of
    :data:`SUMMARY_FIELDS`, in the files' order.

    ``scheduler``: ``None`` — local processes (``workers``, default ``os.cpu_count()``; 1 runs
    in this process); a Dask scheduler address (``"tcp://host:8786"``) or a
    ``distributed.Client`` — the files are mapped over that cluster (needs the ``dask``
    extra: ``pip install vsensor[dask]``).

    Parameters
    ----------
    recordings : str, pathlib.Path or list
        A folder, a glob pattern or a list of bench files.
    workers : int, optional
        Local processes (default all cores; 1 runs in this process).
    scheduler : str or distributed.Client, optional
        A Dask scheduler address or client instead of local processes.
    progress : bool
        Show a progress bar over the files.
    **kwargs
        Passed to :func:`estimate_file` (``method``, ``others``, ``wheel``, ``per_cycle``,
        ``engine``).

    Returns
    -------
    list of dict
        The summary rows of every file, in the files' order.
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise VsensorError(f"workers must be a whole number >= 1 (local processes), got {workers!r}")
    paths = find_recordings(recordings)
    if not paths:
        raise VsensorError(f"no bench files found in {recordings!r}")
    results: dict[int, list] = {}
    bar = tqdm(total=len(paths), desc="recordings", disable=not progress)
    if scheduler is not None:
        try:
            from distributed import Client, as_completed as dask_completed
        except ImportError:  # pragma: no cover - optional extra
            raise VsensorError("a Dask scheduler needs dask.distributed: pip install 'vsensor[dask]'") from None
        try:
            client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        except (ValueError, TypeError, OSError) as e:  # a malformed or unreachable address
            bar.close()
            raise VsensorError(f"Dask scheduler {scheduler!r}: {' '.join(str(e).split())}") from None
        try:
            futs = {client.submit(estimate_file, str(p), pure=False, **kwargs): i for i, p in enumerate(paths)}
            for f in dask_completed(list(futs)):
                try:
                    results[futs[f]] = f.result()
                except Exception as e:  # noqa: BLE001 - a lost worker is one failed file
                    results[futs[f]] = [_error_row(paths[futs[f]], e)]
                bar.update(1)
        finally:
            if client is not scheduler:
                client.close()
    elif (workers or os.cpu_count() or 1) <= 1:
        for i, p in enumerate(paths):
            results[i] = estimate_file(p, **kwargs)
            bar.update(1)
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = {ex.submit(estimate_file, p, **kwargs): i for i, p in enumerate(paths)}
            for f in as_completed(futs):
                try:
                    results[futs[f]] = f.result()
                except Exception as e:  # noqa: BLE001 - a crashed worker process
                    results[futs[f]] = [_error_row(paths[futs[f]], e)]
                bar.update(1)
    bar.close()
    return [row for i in range(len(paths)) for row in results[i]]


def write_summary_csv(rows, path, overwrite=False) -> Path:
    """Write :func:`estimate_many`'s rows as CSV, columns :data:`SUMMARY_FIELDS`: atomically,
    with the permissions of every other output, by the write rule of
    :mod:`vsensor.io.atomic` (never over an existing file unless ``overwrite``).

    Parameters
    ----------
    rows : list of dict
        The summary rows (SI units: Pa, deg, rev/min; percentages in %).
    path : str or pathlib.Path
        The CSV file to write (its folder is created).
    overwrite : bool or vsensor.io.atomic.OutputPlan
        Replace an existing file (otherwise :class:`FileExistsError`); a plan made by
        :func:`vsensor.io.atomic.plan_outputs` at the start places the file by its rule
        (never over a file another program wrote meanwhile).

    Returns
    -------
    pathlib.Path
        The path written.
    """
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_FIELDS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return atomic_write_text(path, buf.getvalue(), overwrite=overwrite)
