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
  None) instead of its part of one buffer for all of them;
* every 0.1° channel's cycles found, copied and averaged on its own (``cycle_average`` per
  channel in ``bench_cycle_channels`` and the plausibility check's IMEP, instead of one
  ``average_plan`` per angle axis and averages without a copy), the samples check over
  all cycles at once (no blocks);
* ``measure`` finding the complete cycles by resampling the whole speed record
  (``_speed_cycles``);
* the inductive-gap check's edge positions by ``np.interp`` with an index array, the
  offset-drift check's window medians by ``np.median``;
* the mean fit's ``pressure_traces`` (the Wiebe function over the whole closed part, the
  grid's pieces made anew each call), ``Problem.residual`` keeping nothing,
  ``Problem.jacobian`` evaluating the traces at ``x`` again and filling its columns one
  perturbation at a time, ``Problem.imeps`` with ``np.roll``;
* the per-cycle misfire check's engine medians one cycle at a time.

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
import math  # noqa: F401  (the previous Jacobian's)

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


class _PerChannel:
    """A cycle plan as before: every channel's cycles found, copied and averaged by its own
    :func:`vsensor.conventions.cycle_average` (the samples check made per channel)."""

    def __init__(self, angle_deg, grid_deg):
        self.angle_deg, self.grid_deg = angle_deg, grid_deg

    def take(self, values):
        from vsensor.conventions import cycle_average

        return cycle_average(values, self.angle_deg, self.grid_deg)[1]

    def mean(self, values):
        from vsensor.conventions import cycle_average

        return cycle_average(values, self.angle_deg, self.grid_deg)[0]


def _cycles_by_resampling(theta):
    """The complete cycles as ``measure`` found them before: by resampling the speed record
    on the 0.5° grid (:func:`vsensor.conventions.per_cycle`, its values unused)."""
    from vsensor import conventions

    return conventions.per_cycle(theta, theta, step_deg=0.5)[1]


def _detect_misfires_loop(res, sigmas=None, fraction=None):
    """``detect_misfires`` as before: the cycle's engine median one cycle at a time."""
    from vsensor.estimators import misfire

    sigmas = misfire.MISFIRE_SIGMAS if sigmas is None else sigmas
    fraction = misfire.MISFIRE_FRACTION if fraction is None else fraction
    cyc = np.asarray(res.cycle)
    v = np.asarray(res.imep_pa, float)
    med = np.empty_like(v)
    for j in np.unique(cyc):
        m = cyc == j
        med[m] = np.median(v[m])
    d = v - med
    s = misfire._robust_std(d)
    thr = np.maximum(sigmas * s, fraction * np.abs(med))
    flag = d < -thr
    events = [(int(c), int(j)) for c, j in zip(np.asarray(res.cylinder)[flag], cyc[flag])]
    return {"events": events, "flag": flag, "deviation_pa": d, "median_pa": med, "sigma_pa": s,
            "threshold_pa": thr}


def _edge_position_interp(t, edges):
    """The inductive-gap check's edge positions as before: ``np.interp`` with an index array."""
    return np.interp(t, edges, np.arange(edges.size))


def _pressure_traces(params, glob, p_int: float, p_exh: float, spec, grid, settings):
    """``pressure_traces`` as before: the Wiebe function over the whole closed part, the
    grid's pieces made anew at every call."""
    from vsensor.estimators import combustion as C

    params = np.atleast_2d(np.asarray(params, float))
    B = params.shape[0]
    glob = np.broadcast_to(np.asarray(glob, float), (B, C.NG))
    p_int = np.asarray(p_int, float)
    if p_int.ndim:  # one intake pressure per trace
        p_int = np.broadcast_to(p_int.reshape(-1), (B,))[:, None]
    phi = grid.phi_deg
    i0, i1 = grid.i_ivc, grid.i_evo
    ph = phi[i0:i1 + 1][None, :]
    soc, dur, m, q = (params[:, k:k + 1] for k in range(4))
    c_ivc, g_c, g_e, dp_pump = (glob[:, k:k + 1] for k in range(C.NG))
    xb, dxb = C.wiebe(ph, soc, dur, m)
    gam = g_c + (g_e - g_c) * xb
    dlnV = np.diff(grid.lnV[i0:i1 + 1])[None, :]
    lnE = np.zeros((B, i1 + 1 - i0))
    np.cumsum(0.5 * (gam[:, 1:] + gam[:, :-1]) * dlnV, axis=1, out=lnE[:, 1:])
    E = np.exp(lnE)
    V = grid.V[i0:i1 + 1][None, :]
    integrand = E * (gam - 1.0) * (q * (1e3 * 180.0 / math.pi)) * dxb / V  # J/rad / m^3 * E
    I = np.zeros_like(lnE)
    np.cumsum(0.5 * (integrand[:, 1:] + integrand[:, :-1]) * grid.step_rad, axis=1, out=I[:, 1:])
    p_ivc = c_ivc * p_int
    p_closed = (p_ivc + I) / E
    out = np.empty((B, phi.size))
    shape = grid.gas_shape
    pre = phi[:i0]
    out[:, :i0] = p_int - 1e5 * dp_pump * (shape[:i0] * (pre < -180.0))[None, :]
    ramp = np.clip((pre + 180.0) / (settings.ivc_deg + 180.0), 0.0, 1.0)[None, :]
    out[:, :i0] += (p_ivc - p_int) * ramp
    out[:, i0:i1 + 1] = p_closed
    post = phi[i1 + 1:]
    dec = np.exp(-(post - settings.evo_deg) / settings.blowdown_deg)[None, :]
    exh = p_exh + 1e5 * dp_pump * (shape[i1 + 1:] * (post > 180.0))[None, :]
    out[:, i1 + 1:] = exh + (p_closed[:, -1:] - exh) * dec
    return out


def _residual(self, x):
    """``Problem.residual`` as before (nothing kept for the Jacobian)."""
    P, gl, loss = self.unpack(x)
    p = self.traces(P, gl)
    return np.concatenate([self.data_residual(loss, p, self.harmonics(p), self.imeps(p)), self.prior_residual(x)])


def _jacobian(self, x):
    """``Problem.jacobian`` as before: the traces at ``x`` evaluated again, the columns
    filled one perturbation at a time."""
    from vsensor.estimators import combustion as C

    opt, n, M = self.opt, self.n, self.opt.n_harm
    P, gl, loss = self.unpack(x)
    p0 = self.traces(P, gl)
    c0 = self.harmonics(p0)
    im0 = self.imeps(p0)
    nd = self.n_data
    pr0 = self.prior_residual(x)
    Jm = np.zeros((nd + pr0.size, x.size))
    kb = 2 * M
    vfac = self.spec.displacement_per_cylinder / (4 * math.pi) / opt.sigma_balance
    rows, row = {}, kb + (1 if opt.use_balance else 0)
    for cyl, (gi, _) in self.tr.items():
        rows[cyl] = (row, gi)
        row += gi.size
    steps = [0.05, 0.1, 0.01, 0.005 * max(1.0, abs(P[:, 3].mean())), 1e-4, 1e-4, 1e-4, 1e-3]
    # all eight perturbations in one batched trace evaluation
    PP = np.repeat(P[None], 8, axis=0)
    GG = np.repeat(gl[None, None, :], 8, axis=0).repeat(n, axis=1)
    for k, h in enumerate(steps):
        if k < 4:
            PP[k, :, k] += h
        else:
            GG[k, :, k - 4] += h
    g1, p_int1 = C.intake_inputs(GG.reshape(8 * n, C.NG), self.meas.p_int, self.identify)
    p1 = C.pressure_traces(PP.reshape(8 * n, 4), g1, p_int1, self.meas.p_exh,
                         self.spec, self.grid, opt.settings).reshape(8, n, -1)
    t1 = C.throw_torque(p1.reshape(8 * n, -1), self.grid, self.spec, self.meas.omega_mean)
    c1 = (np.fft.rfft(t1, axis=1)[:, 1:M + 1] / t1.shape[1]).reshape(8, n, M) * C._phase(self.spec, M)[None, :, 1:]
    im1 = self.imeps(p1.reshape(8 * n, -1)).reshape(8, n)
    for k, h in enumerate(steps):
        dc = (c1[k] - c0) / h
        dim = (im1[k] - im0) / h
        dp = (p1[k] - p0) / h
        if k < 4:
            cols = 4 * np.arange(n) + k
            dh = self.GS * dc
            Jm[:M, cols] = dh.real.T
            Jm[M:2 * M, cols] = dh.imag.T
            if opt.use_balance:
                Jm[kb, cols] = dim * vfac
            for cyl, (r0, gi) in rows.items():
                Jm[r0:r0 + gi.size, cols[cyl - 1]] = dp[cyl - 1, gi] / opt.sigma_p
        else:
            col = 4 * n + (k - 4)
            dh = np.sum(self.GS * dc, axis=0)
            Jm[:M, col], Jm[M:2 * M, col] = dh.real, dh.imag
            if opt.use_balance:
                Jm[kb, col] = np.sum(dim) * vfac
            for cyl, (r0, gi) in rows.items():
                Jm[r0:r0 + gi.size, col] = dp[cyl - 1, gi] / opt.sigma_p
    if opt.use_balance:
        Jm[kb, 4 * n + C.NG] = -1.0 / opt.sigma_balance
    Jm[nd:] = self._prior_jacobian(P)
    return Jm


def _imeps(self, p):
    """``Problem.imeps`` as before (``np.roll``)."""
    return np.sum(0.5 * (p + np.roll(p, -1, axis=1)) * self.dv[None, :], axis=1) / self.spec.displacement_per_cylinder


@contextlib.contextmanager
def previous_implementation():
    """Run the previous implementation of the record path inside the ``with`` block.

    Returns
    -------
    contextlib.AbstractContextManager
        On entry the modules ``vsensor.signals.cad``, ``vsensor.signals.wheel``,
        ``vsensor.signals.channels``, ``vsensor.estimators.combustion`` (and its
        ``Problem``), ``vsensor.estimators.builtin``, ``vsensor.estimators.cyclefit``,
        ``vsensor.conventions``, ``vsensor.io.bench``, ``vsensor.io.plausibility``,
        ``vsensor.pipeline.batch`` and ``vsensor.cli.estimate`` are patched in place; on
        exit they are restored.
    """
    from vsensor import conventions
    from vsensor.cli import estimate as cli_estimate
    from vsensor.estimators import builtin, combustion, cyclefit
    from vsensor.io import bench as io_bench
    from vsensor.io import plausibility
    from vsensor.pipeline import batch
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
               (io_bench, "_part", lambda arena, offset, count, dtype: None),
               (channels, "average_plan", _PerChannel),
               (plausibility, "average_plan", _PerChannel),
               (plausibility, "_edge_position", _edge_position_interp),
               (plausibility, "_window_medians", lambda windows, w: np.median(windows, axis=1)),
               (conventions, "_BLOCK_CYCLES", 1 << 30),
               (combustion, "_speed_cycles", _cycles_by_resampling),
               (combustion, "pressure_traces", _pressure_traces),
               (cyclefit, "pressure_traces", _pressure_traces),
               (combustion.Problem, "residual", _residual),
               (combustion.Problem, "jacobian", _jacobian),
               (combustion.Problem, "imeps", _imeps),
               (batch, "detect_misfires", _detect_misfires_loop)]
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in patches]
    for mod, name, new in patches:
        setattr(mod, name, new)
    try:
        yield
    finally:
        for mod, name, old in saved:
            setattr(mod, name, old)
