"""The previous implementation of the record path, for the benchmarks to measure beside the
current one in the same run (imported by ``bench_record.py`` and its child processes).

:func:`previous_implementation` swaps the optimised functions for the ones they replaced:

* the mean cycle's speed harmonics as one dense least-squares row per tooth interval
  (``vsensor.signals.cad._cycle_speed_harmonics_reference``) instead of the normal
  equations summed per position in the cycle;
* a recorded cylinder's per-cycle metrics by :func:`vsensor.analysis.combustion_metrics`
  cycle by cycle instead of all cycles at once;
* the cycle-averaged channels without their per-cycle arrays, so that a recorded cylinder
  resamples its 0.1° channel again, as before;
* every cycle resampled by interpolation (``vsensor.conventions.per_cycle`` without its
  strided read of grid angles that are samples), as before;
* the bench file read, then read again for its SHA-256 (``vsensor estimate`` took the
  digest from a second pass over the file, not from ``load_bench_sha256``'s one pass);
* every gapless record through all of ``repair_edges``'s checks (no ``_clean_pitches``
  shortcut);
* the loader's finiteness and monotonicity checks as full passes with their temporaries
  (``np.isfinite`` of every channel, ``np.diff`` of every time and angle array);
* every channel read into an allocation of its own (``vsensor.io.bench._part`` returning
  None) instead of its part of one buffer for all of them.

Two earlier changes are not swapped here but measured by the benchmarks themselves: the
bench file written deflated (``bench_record.py`` reads a deflated copy of the same file
for the previous figure) and the mechanical calibration's dense joint solve
(``calibrate_mechanics(..., solver="dense")``, ``bench_calibrate.py``).

Nothing in ``vsensor`` depends on this module; it patches attributes of the imported
modules inside a ``with`` block and restores them after it.
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np


def _cycle_metrics_loop(cycles, grid_deg, spec, tdc_deg):
    """Per-cycle metrics as the previous ``recorded_cylinder`` made them: one
    :func:`vsensor.analysis.combustion_metrics` call per cycle (the cycles it refuses NaN)."""
    from vsensor.analysis import combustion_metrics
    from vsensor.errors import VsensorError
    from vsensor.estimators.combustion import METRIC_KEYS

    cyc = np.atleast_2d(np.asarray(cycles, float))
    out = {k: np.full(cyc.shape[0], np.nan) for k in METRIC_KEYS}
    for i, row in enumerate(cyc):
        try:
            m = combustion_metrics(row, grid_deg, spec, tdc_deg=tdc_deg)
        except VsensorError:
            continue
        for k in METRIC_KEYS:
            out[k][i] = m[k]
    return out


def _finite_isfinite(a, key, path, unit=""):
    """The loader's finiteness check as before: ``np.isfinite`` of the whole channel."""
    from vsensor.errors import DataError

    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.flatnonzero(bad.ravel())
        raise DataError(path, key, f"contains NaN or Inf ({idx.size} values, first at index {idx[0]})")


def _increasing_diff(a, key, path, unit):
    """The loader's monotonicity check as before: ``np.diff`` of the whole array."""
    from vsensor.errors import DataError

    if a.size >= 2 and not (np.diff(a) > 0).all():
        raise DataError(path, key, "values must be strictly increasing")


@contextlib.contextmanager
def previous_implementation():
    """Run the previous implementation of the record path inside the ``with`` block.

    Returns
    -------
    contextlib.AbstractContextManager
        On entry the modules ``vsensor.signals.cad``, ``vsensor.signals.wheel``,
        ``vsensor.estimators.combustion``, ``vsensor.estimators.builtin``,
        ``vsensor.conventions``, ``vsensor.io.bench`` and ``vsensor.cli.estimate`` are
        patched in place; on exit they are restored.
    """
    from vsensor import conventions
    from vsensor.cli import estimate as cli_estimate
    from vsensor.estimators import builtin, combustion
    from vsensor.io import bench as io_bench
    from vsensor.signals import cad, channels, wheel

    plain = channels.bench_cycle_channels

    def without_cycles(bench, grid_deg):
        return dataclasses.replace(plain(bench, grid_deg), intake_cycles=None, pressure_cycles=None)

    patches = [(cad, "cycle_speed_harmonics", cad._cycle_speed_harmonics_reference),
               (combustion, "cycle_speed_harmonics", cad._cycle_speed_harmonics_reference),
               (builtin, "cycle_metrics", _cycle_metrics_loop),
               (combustion, "bench_cycle_channels", without_cycles),
               (builtin, "bench_cycle_channels", without_cycles),
               (conventions, "_on_samples", lambda th, cycles, grid: None),
               (cli_estimate, "load_bench_sha256", lambda src: (io_bench.load_bench(src), cli_estimate._sha256(src))),
               (wheel, "_clean_pitches", lambda t: False),
               (io_bench, "_noted", lambda arrays, key, a, what: False),
               (io_bench, "_finite", _finite_isfinite),
               (io_bench, "_strictly_increasing", _increasing_diff),
               (io_bench, "_part", lambda arena, offset, count, dtype: None)]
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in patches]
    for mod, name, new in patches:
        setattr(mod, name, new)
    try:
        yield
    finally:
        for mod, name, old in saved:
            setattr(mod, name, old)
