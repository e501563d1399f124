"""Per-cycle combustion of every cylinder from the crank-angle sensor (beyond the thesis):
IMEP, CA50, peak pressure and its location for each firing, with 1-σ.

The cycle-averaged combustion fit (:func:`vsensor.estimators.combustion.fit_working_point`)
gives every cylinder's mean heat release. Each firing differs from that mean by a small
change of its start of combustion and of its released energy, δx_{k,j} = (δφ_s, δQ) of
cylinder k in cycle j. This module estimates every δx_{k,j} of a record at once from the
flywheel speed's deviation from its mean cycle, by the linear model of the mean fit:

1. **Record spectrum.** The speed on a uniform crank-angle grid over N complete cycles
   (length L = 720 N deg), minus the record's mean cycle, times a Tukey window w(θ)
   (``CycleOptions.taper_cycles`` at each end: the record is not periodic), Fourier
   transformed at record harmonics r (ν_r = r / N cycles per 720°) with the tooth-interval
   boxcar corrected by sinc(ν_r Δ/720), as in :func:`~vsensor.estimators.combustion.measure`.
2. **Linear model.** A firing's torque change is δT_k(φ) = Σ_p τ_{k,p}(φ) δx_{k,p,j}, with
   τ = ∂T/∂p (thesis Eq. 2.1 + 2.21 of the fitted single-zone trace, by finite differences)
   on the cylinder's own angle φ, placed at its firing TDC tdc_k + 720 j. Because every
   cycle's firing is the same waveform shifted by 720°, the record's spectrum separates into
   N independent problems, one per cycle-frequency bin s = r mod N::

       D(r) = Σ_k G_k(f_r) e^{−i2π ν_r tdc_k/720} Σ_p τ̂_{k,p}(ν_r) X_{k,p}(s),
       X_{k,p}(s) = Σ_j w_j δx_{k,p,j} e^{−i2π s j/N},
       τ̂(ν) = (1/720N) ∫ τ(φ) e^{−i2πνφ/720} dφ,

   G_k the throw-k → flywheel-speed response of the engine and its load side (Eq. 2.26,
   :func:`~vsensor.estimators.combustion.flywheel_response`), f_r = ν_r ω̄/4π. Only orders
   ``CycleOptions.order_min`` … ``order_max`` are used (below order ½ the speed follows
   the dynamometer's control and the record's drift, not the firings); bin s collects the
   harmonics r ≡ s and, conjugated, r ≡ −s (mod N).
3. **Per-bin solve.** A regularised weighted least squares per bin (2 n_cyl complex unknowns,
   about 2·order_max equations): weights from the residual scatter per frequency band
   (two passes, the noise is estimated from the data), and a white prior on δx with the
   spreads ``CycleOptions.sigma_soc_deg``, ``sigma_energy_rel`` (a cycle the data do not
   resolve falls back to the mean). The inverse DFT over the bins gives w_j δx_{k,j}; divided
   by the window at the firing, δx_{k,j}. Its variance follows from the per-bin posterior
   covariances.
4. **Metrics.** Each firing's trace is the fit's trace with (φ_s + δφ_s, Q + δQ); its IMEP,
   CA50, peak pressure and location are :func:`vsensor.analysis.combustion_metrics`' (the
   batched :func:`~vsensor.estimators.combustion.metrics_batch`). The 1-σ adds the mean fit's
   1-σ and the per-cycle posterior's, propagated by the metric gradients (delta method).

The trace is affine in Q, so a misfire (Q → 0) is still inside the linear model; its CA50
and peak location are undefined (NaN) when no heat is released. Nothing here imports the
test cell.

Units: SI (Pa, J, rad/s, N m, s); angles [deg] of the cylinder's own crank angle (0 = its
firing TDC) in names ending ``_deg``; energy [kJ] as in the combustion fit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft

from vsensor.conventions import per_cycle
from vsensor.errors import VsensorError
from vsensor.estimators.combustion import (
    METRIC_KEYS,
    NG,
    CombustionFit,
    PressureSettings,
    flywheel_response,
    make_grid,
    metrics_batch,
    pressure_traces,
    record_speed,
    throw_torque,
)
from vsensor.estimators.percycle import FiringTable
from vsensor.spec import EngineSpec

__all__ = ["CycleOptions", "CycleCombustion", "FlatPerCycle", "CycleModel", "tukey", "record_spectrum", "record_cycles",
           "per_cycle_combustion", "cycle_window", "BlockEstimator", "per_cycle_blocks", "stack_results", "PER_CYCLE_KEYS",
           "WEAK_FRACTION"]

#: The per-cycle metrics reported (keys of :func:`vsensor.analysis.combustion_metrics`).
PER_CYCLE_KEYS = ("imep_net_pa", "ca50_deg", "p_max_pa", "theta_max_deg")
#: A firing releasing less than this fraction of its cylinder's mean energy has no CA50, peak
#: pressure or peak location in the linearised metrics (a misfire, or nearly one).
WEAK_FRACTION = 0.25
_PARAMS = (0, 3)  # Wiebe start [deg] and energy [kJ] of the combustion fit's parameters


@dataclass(frozen=True)
class CycleOptions:
    """Options of :func:`per_cycle_combustion` (the priors are assumed spreads, 1-σ).

    Attributes
    ----------
    sigma_soc_deg : float
        Prior cycle-to-cycle spread [deg] of the start of combustion.
    sigma_energy_rel : float
        Prior cycle-to-cycle spread [-] of the released energy, relative to the mean.
    order_min : float
        Lowest engine order [-] used (below order ½ the speed follows the dynamometer's
        control and the record's drift).
    order_max : float
        Highest engine order [-] used.
    taper_cycles : float
        Length [cycles] of the Tukey taper at each record end.
    step_deg : float
        Step [deg] of the speed grid (1°: orders up to 180 without aliasing, as accurate as
        0.5° on the test cell and half the cost).
    n_bands : int
        Number of frequency bands [-] of the noise estimate.
    min_window : float
        Firings where the window [-] is below this are not reported (NaN).
    exact_metrics : bool
        Analyse every firing's trace instead of linearising the metrics about the mean
        (same figures within 0.05° and 0.1 %, five times the cost).
    metrics : tuple of str
        The metrics reported (keys of :func:`vsensor.analysis.combustion_metrics`; the net
        IMEP is always among them; :data:`PER_CYCLE_KEYS` for the fastest streaming).
    offset_deg : float
        Where the analysed cycles start [deg] relative to the engine cycle: cycle j spans
        720 j + offset … 720 (j + 1) + offset. The default, 90° before cylinder 1's firing
        TDC, puts every firing's combustion inside its own cycle, and a cycle's results are
        out, in the streaming path, a quarter of a cycle before the next cycle has ended.
        Every firing TDC must lie in [offset, offset + 720) (:func:`cycle_window` moves
        the start where one does not).
    """

    sigma_soc_deg: float = 2.0
    sigma_energy_rel: float = 0.15
    order_min: float = 0.5
    order_max: float = 12.0
    taper_cycles: float = 1.0
    step_deg: float = 1.0
    n_bands: int = 6
    min_window: float = 0.3
    exact_metrics: bool = False
    metrics: tuple = METRIC_KEYS
    offset_deg: float = -90.0


@dataclass
class FlatPerCycle(FiringTable):
    """Per-firing results as flat arrays (:meth:`CycleCombustion.flat`), cylinder-major.

    Attributes
    ----------
    cylinder : ndarray of int, shape (F,)
        The firing's cylinder (1-based).
    cycle : ndarray of int, shape (F,)
        The firing's engine cycle.
    imep_pa : ndarray, shape (F,)
        Net IMEP [Pa].
    sigma_pa : ndarray, shape (F,)
        Its 1-σ [Pa].
    metrics : dict of str to ndarray
        {key: (F,)} every reported metric (Pa, deg, J as in
        :func:`vsensor.analysis.combustion_metrics`), same order.
    sigma : dict of str to ndarray
        {key: (F,)} their 1-σ, same units.
    """

    cylinder: np.ndarray
    cycle: np.ndarray
    imep_pa: np.ndarray
    sigma_pa: np.ndarray
    metrics: dict
    sigma: dict



@dataclass
class CycleCombustion:
    """Per-cycle result of :func:`per_cycle_combustion`.

    Attributes
    ----------
    cycles : ndarray of int, shape (N,)
        The engine cycles (cylinder k's firing j at tdc_k + 720 j deg).
    delta : ndarray, shape (n_cyl, N, 2)
        The estimated (δφ_s [deg], δQ [kJ]) of every firing (NaN where not reported).
    delta_sigma : ndarray, shape (n_cyl, N, 2)
        Their 1-σ [deg, kJ].
    metrics : dict of str to ndarray
        {key: (n_cyl, N)} of :data:`PER_CYCLE_KEYS` and more (Pa, deg, J as in
        :func:`vsensor.analysis.combustion_metrics`).
    sigma : dict of str to ndarray
        {key: (n_cyl, N)} their 1-σ, same units.
    window : ndarray, shape (n_cyl, N)
        The taper [-] at each firing (reported where ≥ ``min_window``, else NaN).
    noise : ndarray, shape (n_bands,)
        The residual scale per frequency band [N m] (equivalent torque).
    mean : list of dict
        The cycle-averaged fit's metrics per cylinder (``metrics`` of
        :class:`~vsensor.estimators.combustion.CombustionFit`).
    options : CycleOptions
        The options used.
    """

    cycles: np.ndarray
    delta: np.ndarray
    delta_sigma: np.ndarray
    metrics: dict
    sigma: dict
    window: np.ndarray
    noise: np.ndarray
    mean: list
    options: CycleOptions

    def flat(self) -> "FlatPerCycle":
        """The reported firings as flat arrays (cylinder-major), the interface of
        :mod:`vsensor.estimators.misfire`.

        Returns
        -------
        FlatPerCycle
            Every firing with a finite net IMEP: its cylinder, cycle, IMEP [Pa] with 1-σ
            [Pa] and every metric with its 1-σ.
        """
        k, j = np.nonzero(np.isfinite(self.metrics["imep_net_pa"]))
        return FlatPerCycle(cylinder=k + 1, cycle=np.asarray(self.cycles)[j],
                            imep_pa=self.metrics["imep_net_pa"][k, j], sigma_pa=self.sigma["imep_net_pa"][k, j],
                            metrics={key: v[k, j] for key, v in self.metrics.items()},
                            sigma={key: v[k, j] for key, v in self.sigma.items()})


def tukey(n_cycles: int, n_per: int, taper_cycles: float) -> np.ndarray:
    """The record window w (n_cycles · n_per,) [-]: 1 inside, a half-cosine over
    ``taper_cycles`` cycles at each end (step 1 of the module docstring).

    Parameters
    ----------
    n_cycles : int
        Number of cycles [-] of the record.
    n_per : int
        Samples per cycle [-].
    taper_cycles : float
        Length of each taper [cycles].

    Returns
    -------
    ndarray, shape (n_cycles · n_per,)
        w [-].
    """
    ns = n_cycles * n_per
    u = (np.arange(ns) + 0.5) / n_per  # position in cycles
    tap = max(float(taper_cycles), 1e-9)
    w = np.ones(ns)
    lo = u < tap
    hi = u > n_cycles - tap
    w[lo] = 0.5 * (1 - np.cos(np.pi * u[lo] / tap))
    w[hi] = 0.5 * (1 - np.cos(np.pi * (n_cycles - u[hi]) / tap))
    return w


def _deviation(per, mean_cycle=None, detrend: bool = False) -> np.ndarray:
    """The record's speed deviation from ``mean_cycle`` (default its own mean cycle), flat
    (N·n,) [rad/s]; ``detrend`` removes its least-squares straight line."""
    ref = per.mean(axis=0) if mean_cycle is None else np.asarray(mean_cycle, float)
    dev = (per - ref[None, :]).ravel()
    if detrend:
        x = np.arange(dev.size, dtype=float) - 0.5 * (dev.size - 1)
        dev = dev - dev.mean() - x * (float(x @ dev) / float(x @ x))
    return dev


def record_spectrum(per, wheel_pitch_deg: float, taper_cycles: float = 1.0, mean_cycle=None,
                    detrend: bool = False, window=None):
    """The windowed spectrum of a record's speed deviation from its mean cycle (step 1).

    ``per`` (N, n) the speed [rad/s] of N consecutive complete cycles on a uniform grid of
    n samples per cycle (:func:`vsensor.conventions.per_cycle`); ``mean_cycle`` (n,) the
    reference cycle (default the record's own mean); ``detrend`` removes the deviation's
    least-squares straight line over the record first (a short block's drift); ``window``
    a precomputed :func:`tukey` window. Returns ``(D (R,) complex [rad/s], window)`` with
    D(r) = (1/N n) Σ d w e^{−i2π r n'/N n}, corrected by the tooth boxcar sinc(ν_r Δ/720),
    ν_r = r/N.

    Parameters
    ----------
    per : ndarray, shape (N, n)
        Speed [rad/s] of N consecutive complete cycles, n samples per cycle.
    wheel_pitch_deg : float
        The wheel's tooth pitch Δ [deg].
    taper_cycles : float
        Length of the Tukey taper at each end [cycles].
    mean_cycle : ndarray, shape (n,), optional
        The reference cycle [rad/s]; default the record's own mean cycle.
    detrend : bool
        Remove the deviation's least-squares straight line first.
    window : ndarray, shape (N · n,), optional
        A precomputed :func:`tukey` window [-].

    Returns
    -------
    D : ndarray, complex, shape (N n/2 + 1,)
        The corrected spectrum [rad/s] at record harmonics r = 0, 1, ….
    window : ndarray, shape (N · n,)
        The window used [-].
    """
    per = np.asarray(per, float)
    n_c, n = per.shape
    dev = _deviation(per, mean_cycle, detrend)
    w = tukey(n_c, n, taper_cycles) if window is None else window
    D = np.fft.rfft(dev * w) / dev.size
    nu = np.arange(D.size) / n_c
    return D / np.sinc(nu * wheel_pitch_deg / 720.0), w


def _torque_sensitivities(fit: CombustionFit, spec: EngineSpec, omega_mean: float, p_int: float, p_exh: float,
                          settings: PressureSettings):
    """τ_{k,p}(φ) = ∂T_k/∂p [N m per deg, per kJ] on the fit's own-angle grid: (n_cyl, 2, G)."""
    grid = make_grid(spec, settings)
    n = spec.n_cyl
    P = fit.params
    hs = (0.05, 0.005 * max(1.0, float(np.mean(P[:, 3]))))
    PP = np.repeat(P[None], 3, axis=0)
    for i, (col, h) in enumerate(zip(_PARAMS, hs)):
        PP[i + 1, :, col] += h
    p = pressure_traces(PP.reshape(3 * n, 4), np.broadcast_to(fit.glob, (3 * n, NG)), p_int, p_exh, spec, grid,
                        settings).reshape(3, n, -1)
    t = throw_torque(p.reshape(3 * n, -1), grid, spec, omega_mean).reshape(3, n, -1)
    tau = np.stack([(t[i + 1] - t[0]) / hs[i] for i in range(2)], axis=1)
    return grid, tau


class CycleModel:
    """The linear per-cycle model of one cycle-averaged fit for records of ``n_cycles``
    cycles (steps 2–3 of the module docstring), prepared once: the equations of every
    cycle-frequency bin, the prior, the window at the firings. :meth:`estimate` then costs
    one FFT and one small solve per bin.

    ``fit``, ``spec`` (with the load side the fit used), ``meas`` (the fit's
    :class:`~vsensor.estimators.combustion.Measurement`), ``pitch_deg`` the wheel's tooth
    pitch [deg]; ``noise`` (n_bands,) a residual scale to use instead of estimating it from
    each record (the streaming path's).

    Parameters
    ----------
    fit : CombustionFit
        The cycle-averaged fit the model linearises about.
    spec : EngineSpec
        The engine with the load side the fit used.
    meas : vsensor.estimators.combustion.Measurement
        The fit's measurement (mean speed [rad/s], manifold pressures [Pa]).
    n_cycles : int
        Number of cycles N [-] of every record (at least 4).
    pitch_deg : float
        The wheel's tooth pitch [deg].
    options : CycleOptions
        Priors, orders, taper and grid.
    noise : ndarray, shape (n_bands,), optional
        A fixed residual scale per band [N m]; default estimated from each record.

    Raises
    ------
    vsensor.errors.VsensorError
        Fewer than 4 cycles, a firing TDC outside the analysed cycle, or an unknown metric.
    """

    def __init__(self, fit: CombustionFit, spec: EngineSpec, meas, n_cycles: int, pitch_deg: float,
                 options: CycleOptions = CycleOptions(), noise=None):
        opt = options
        N = int(n_cycles)
        if N < 4:
            raise VsensorError(f"per-cycle combustion needs at least 4 complete cycles, got {N}")
        self.fit, self.spec, self.meas, self.N, self.pitch, self.opt = fit, spec, meas, N, float(pitch_deg), opt
        self.n_per = int(round(720.0 / opt.step_deg))
        n = spec.n_cyl
        settings = dataclasses.replace(PressureSettings(), step_deg=2.0)
        grid, tau = _torque_sensitivities(fit, spec, meas.omega_mean, meas.p_int, meas.p_exh, settings)
        r_max = N * self.n_per // 2
        r = np.arange(int(math.ceil(2 * opt.order_min * N)), min(int(math.floor(2 * opt.order_max * N)), r_max) + 1)
        nu = r / N
        f = nu * meas.omega_mean / (4 * math.pi)
        G = flywheel_response(spec, f)  # (n, R)
        # tau-hat at nu_r = r/N: the own-angle waveform (from -360 deg) zero-padded to the
        # record length, one FFT; the factor e^{i pi nu} moves its origin to the firing TDC
        F = _zero_padded_dft(tau, N * tau.shape[-1], int(r[0]), r.size)  # (n, 2, R); tau is real
        that = (F * np.exp(1j * np.pi * nu)[None, None, :]).transpose(0, 2, 1) * (settings.step_deg / (720.0 * N))
        tdc = np.asarray(spec.tdc_deg, float) - opt.offset_deg  # TDCs from the analysed cycle's start
        if np.any(tdc < 0) or np.any(tdc >= 720.0):
            raise VsensorError(f"per-cycle combustion: every firing TDC must lie in [{opt.offset_deg:g}, "
                               f"{opt.offset_deg + 720:g}) deg (CycleOptions.offset_deg), got {list(spec.tdc_deg)}")
        A = (G * np.exp(-2j * np.pi * nu[None, :] * tdc[:, None] / 720.0))[:, :, None] * that  # (n, R, 2)
        A = A.transpose(1, 0, 2).reshape(r.size, 2 * n)  # columns (k, p)
        J_tot = float(np.sum(spec.node_inertias))
        self.eq = 1j * 2 * math.pi * f * J_tot  # equivalent-torque scale: low and high orders alike
        self.A = A * self.eq[:, None]
        self.r, self.s = r, np.mod(r, N)
        self._idx = self._layout(self.s, N)
        sig_prior = np.empty(2 * n)
        sig_prior[0::2] = opt.sigma_soc_deg
        sig_prior[1::2] = opt.sigma_energy_rel * np.maximum(fit.params[:, 3], 1e-3)
        w = tukey(N, self.n_per, opt.taper_cycles)
        self._w = w
        self._sinc = np.sinc(nu * self.pitch / 720.0)  # the tooth-interval boxcar at nu_r
        self.window = _firing_window(w, tdc, N, opt.step_deg)  # (n, N)
        self.prior_var = N * float(np.mean(w**2)) * sig_prior**2
        self.band = np.minimum((np.arange(r.size) * opt.n_bands) // max(r.size, 1), opt.n_bands - 1)
        self.noise = None if noise is None else np.asarray(noise, float)
        self._gains = None  # per-bin gains, made on first use when the noise is given
        self._keys = tuple(dict.fromkeys(("imep_net_pa",) + tuple(opt.metrics)))
        unknown = set(self._keys) - set(METRIC_KEYS)
        if unknown:
            raise VsensorError(f"unknown per-cycle metrics {sorted(unknown)}: choose from {', '.join(METRIC_KEYS)}")
        self._grad = _metric_gradients(fit, spec, meas)
        self._yfac = self.eq / (N * self.n_per * self._sinc)  # D(r) -> y(r): the FFT's 1/(N n), boxcar, torque scale
        self._prepare()

    _layout = staticmethod(lambda s, N: _bin_layout(s, N))

    def _prepare(self):
        """What every record's solve shares (step 3, prepared once): the bins' equations M
        (B, E, P) with unit weights and Mᴴ, the unit-weight pass's gains K = (Mᴴ M + Λ⁻¹)⁻¹ Mᴴ
        (the same for every record), the noise band of every equation, the bins' weights in
        the variance sum and the linearised metrics stacked over the keys."""
        N, nb = self.N, self.opt.n_bands
        idx = self._idx
        M = _stack(self.A)[idx]  # (B, E, P); the padding rows are zero
        self._M, self._MH = M, np.ascontiguousarray(M.conj().transpose(0, 2, 1))
        self._eq_band = np.concatenate([self.band, self.band, [nb]])[idx]  # (B, E), the padding a band of its own
        self._band_count = np.bincount(self.band, minlength=nb)[:nb]
        self._lam = np.diag(1.0 / self.prior_var)
        self._K1 = np.matmul(np.linalg.inv(np.matmul(self._MH, M) + self._lam[None]), self._MH)  # (B, P, E)
        cb = np.full(idx.shape[0], 2.0)  # Σ_j over the N bins of a real sequence: bins 0 and N/2 once
        cb[0] = 1.0
        if N % 2 == 0:
            cb[-1] = 1.0
        self._var_w = cb / N**2
        keys = self._keys
        m0, g, s_mean = self._grad[:3]
        self._lin = (np.stack([m0[k] for k in keys]), np.stack([g[k] for k in keys]),
                     np.stack([s_mean[k] for k in keys]), np.array([k in _TIMING_KEYS for k in keys]))

    def _band_noise(self, e2):
        """RMS per band [N m] of the equations' squared residuals ``e2`` (B, E): NaN where a
        band holds no harmonic."""
        nb = self.opt.n_bands
        tot = np.bincount(self._eq_band.ravel(), weights=e2.ravel(), minlength=nb + 1)[:nb]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(tot / self._band_count)

    def solve(self, D):
        """Per-bin solution of one record spectrum ``D`` (:func:`record_spectrum`).

        Parameters
        ----------
        D : ndarray, complex
            The record spectrum [rad/s] at record harmonics r = 0, 1, … (at least up to
            the model's highest harmonic).

        Returns
        -------
        delta : ndarray, shape (n_cyl, N, 2)
            (δφ_s [deg], δQ [kJ]) of every firing (NaN where the window is below
            ``min_window``).
        delta_sigma : ndarray, shape (n_cyl, N, 2)
            Their 1-σ [deg, kJ].
        noise : ndarray, shape (n_bands,)
            The residual scale per band [N m] (the given one, or the estimate).
        """
        return self._solve_y(np.asarray(D)[self.r] * self.eq)

    def _solve_y(self, y):
        """:meth:`solve` of the model's harmonics y = D(r) · eq (R,) [N m], batched over the
        bins: the unit-weight pass by the prepared gains, the weighted pass's normal
        equations from the prepared equations (the algebra of :meth:`_solve_y_loops`)."""
        N = self.N
        v = _stack(y)[self._idx]  # (B, E)
        M, MH = self._M, self._MH
        if self.noise is not None:
            noise = self.noise
            if self._gains is None:
                w2 = np.concatenate([np.where(self._band_count > 0, 1.0 / noise ** 2, 0.0), [0.0]])[self._eq_band]
                C = np.linalg.inv(np.matmul(MH, M * w2[..., None]) + self._lam[None])
                self._gains = (np.matmul(C, MH) * w2[:, None, :], np.real(np.einsum("bpp->bp", C)))
            K, cdiag = self._gains
            xb = np.matmul(K, v[..., None])[..., 0]
        else:
            xb = np.matmul(self._K1, v[..., None])[..., 0]  # pass 1: unit weights
            e = v - np.matmul(M, xb[..., None])[..., 0]
            noise = self._band_noise(e.real ** 2 + e.imag ** 2)
            # pass 2: weights from the residual per band, s = 1/noise (an empty band weighs nothing)
            sc = 1.0 / np.maximum(noise, 1e-12 * np.nanmax(noise))
            w2 = np.concatenate([np.where(self._band_count > 0, sc ** 2, 0.0), [0.0]])[self._eq_band]  # (B, E)
            C = np.linalg.inv(np.matmul(MH, M * w2[..., None]) + self._lam[None])
            xb = np.matmul(C, np.matmul(MH, (w2 * v)[..., None]))[..., 0]
            e = v - np.matmul(M, xb[..., None])[..., 0]
            noise = self._band_noise(e.real ** 2 + e.imag ** 2)
            cdiag = np.real(np.einsum("bpp->bp", C))
        xw = scipy.fft.irfft(xb, n=N, axis=0)  # (N, 2n): w_j δx_j (a real sequence's bins 0 … N//2)
        vx = self._var_w @ (2.0 * cdiag)  # E|X|^2 = var(re) + var(im) per bin, summed over the N bins
        return self._deltas(xw, vx, noise)

    def _deltas(self, xw, vx, noise):
        """δx and its 1-σ from the windowed solution ``xw`` (N, 2n) and its variance ``vx``
        (2n,): divided by the window at every firing, NaN below ``min_window``."""
        N, n = self.N, self.spec.n_cyl
        xw = xw.reshape(N, n, 2).transpose(1, 0, 2)
        vx = vx.reshape(n, 2)
        w_f = self.window
        ok = w_f >= self.opt.min_window
        with np.errstate(divide="ignore", invalid="ignore"):
            delta = np.where(ok[..., None], xw / w_f[..., None], np.nan)
            dsig = np.where(ok[..., None], np.sqrt(vx)[:, None, :] / w_f[..., None], np.nan)
        return delta, dsig, noise

    def _solve_y_loops(self, y):
        """The previous :meth:`_solve_y`: the normal equations of every bin formed from its
        equations for each record, two passes (kept as the reference)."""
        opt, N = self.opt, self.N
        if self.noise is not None:
            noise = self.noise
            if self._gains is None:
                self._gains = _bin_gains(self.A, self._idx, 1.0 / noise[self.band], self.prior_var)
            X, V = _apply_gains(self._gains, y, self._idx, N)
        else:
            scale = np.ones(self.r.size)
            noise = np.full(opt.n_bands, np.nan)
            for _ in range(2):  # pass 1: unit weights; pass 2: weights from the residual per band
                X, V, res = _solve_bins(self.A, y, self._idx, N, scale, self.prior_var)
                for b in range(opt.n_bands):
                    m = self.band == b
                    if np.any(m):
                        noise[b] = float(np.sqrt(np.mean(np.abs(res[m]) ** 2)))
                scale = 1.0 / np.maximum(noise[self.band], 1e-12 * np.nanmax(noise))
        xw = np.fft.ifft(X, axis=0).real  # (N, 2n): w_j δx_j
        vx = (V[0] + 2 * V[1:(N + 1) // 2].sum(axis=0) + (V[N // 2] if N % 2 == 0 else 0.0)) / N**2
        return self._deltas(xw, vx.ravel(), noise)

    def estimate(self, cycles, per, mean_cycle=None, detrend: bool = False, columns=None) -> CycleCombustion:
        """:class:`CycleCombustion` of the N consecutive ``cycles`` whose speed is ``per``
        (N, n) [rad/s] (``mean_cycle``, ``detrend``: :func:`record_spectrum`); ``columns``
        restricts the result to those cycles of the record (indices 0…N−1).

        Parameters
        ----------
        cycles : ndarray of int, shape (N,)
            The engine cycles of the record.
        per : ndarray, shape (N, n)
            Speed [rad/s] of N consecutive complete cycles on the model's grid of n samples
            per cycle (:func:`record_cycles`).
        mean_cycle : ndarray, shape (n,), optional
            The reference cycle [rad/s]; default the record's own mean.
        detrend : bool
            Remove the deviation's straight line first.
        columns : array_like of int, optional
            The record's cycles (0-based indices) to report; default all.

        Returns
        -------
        CycleCombustion
            Every firing's (δφ_s, δQ) and metrics with 1-σ.

        Raises
        ------
        vsensor.errors.VsensorError
            ``per`` does not have the prepared shape (N, n).
        """
        per = np.asarray(per, float)
        if per.shape != (self.N, self.n_per):
            raise VsensorError(f"per-cycle model prepared for {self.N} cycles x {self.n_per} samples, "
                               f"got speed of shape {per.shape}")
        dev = _deviation(per, mean_cycle, detrend)
        delta, dsig, noise = self._solve_record(dev)
        window = self.window
        cycles = np.asarray(cycles)
        if columns is not None:
            cols = np.asarray(columns, int)
            delta, dsig, window, cycles = delta[:, cols], dsig[:, cols], window[:, cols], cycles[cols]
        metrics, sigma = self._metrics(delta, dsig)
        return CycleCombustion(cycles=cycles, delta=delta, delta_sigma=dsig, metrics=metrics,
                               sigma=sigma, window=window, noise=noise, mean=self.fit.metrics, options=self.opt)


    def _solve_record(self, dev):
        """Steps 1 and 3 of a record's deviation ``dev`` (N n,) [rad/s]: its windowed
        spectrum at the model's harmonics, the per-bin solve."""
        F = scipy.fft.rfft(dev * self._w)
        return self._solve_y(F[self.r] * self._yfac)

    def _metrics(self, delta, dsig):
        """The firings' metrics and 1-σ (:func:`_cycle_metrics`): linearised about the mean
        for all metrics at once (stacked), or the exact traces with ``exact_metrics``."""
        if self.opt.exact_metrics:
            return _cycle_metrics(self.fit, self.spec, self.meas, delta, dsig, True, self._grad, self._keys)
        return _linear_metrics(self._lin, self._keys, self.fit.params[:, 3], delta, dsig)


class _ReferenceCycleModel(CycleModel):
    """The previous implementation of :class:`CycleModel` (bin layout by a loop over the
    bins, every record's normal equations formed from its equations, two passes; one NumPy
    FFT; the metrics linearised key by key), kept as the reference of the tests and the
    benchmarks. Same parameters and results (within rounding)."""

    _layout = staticmethod(lambda s, N: _bin_layout_loop(s, N))

    def _prepare(self):
        pass

    def _solve_y(self, y):
        return self._solve_y_loops(y)

    def _solve_record(self, dev):
        D = np.zeros(self.r[-1] + 1, complex)
        D[self.r] = np.fft.rfft(dev * self._w)[self.r] / (dev.size * self._sinc)
        return self.solve(D)

    def _metrics(self, delta, dsig):
        return _cycle_metrics(self.fit, self.spec, self.meas, delta, dsig, self.opt.exact_metrics, self._grad,
                              self._keys)


def _per_cycle_combustion_reference(bench_or_speed, fit, spec, meas, options=CycleOptions(), wheel=None):
    """:func:`per_cycle_combustion` by the previous implementation (:class:`_ReferenceCycleModel`)."""
    options = cycle_window(spec, options)
    cycles, per, pitch = record_cycles(bench_or_speed, wheel if wheel is not None else meas.wheel, options.step_deg,
                                       options.offset_deg)
    return _ReferenceCycleModel(fit, spec, meas, cycles.size, pitch, options).estimate(cycles, per)


def record_cycles(bench_or_speed, wheel="optical", step_deg: float = 1.0, offset_deg: float = -90.0):
    """``(cycles (N,), per (N, n) [rad/s], pitch [deg])``: a record's complete cycles'
    speed on the ``step_deg`` grid, cycle j spanning 720 j + ``offset_deg`` … 720 (j + 1) +
    ``offset_deg`` (first and last cycles dropped, :func:`vsensor.conventions.per_cycle`).
    ``bench_or_speed`` a bench recording or ``(theta_rad, omega, pitch_deg)`` of
    :func:`~vsensor.estimators.combustion.record_speed`.

    Parameters
    ----------
    bench_or_speed : vsensor.io.bench.BenchData or tuple
        The recording, or ``(theta_rad, omega, pitch_deg)``: tooth-interval angles [rad],
        speeds [rad/s] and the tooth pitch [deg].
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        The wheel to read from a recording.
    step_deg : float
        Step [deg] of the crank-angle grid.
    offset_deg : float
        Start [deg] of the analysed cycles relative to the engine cycle.

    Returns
    -------
    cycles : ndarray of int, shape (N,)
        The complete cycles' numbers.
    per : ndarray, shape (N, n)
        Their speed [rad/s] on the ``step_deg`` grid.
    pitch : float
        The wheel's tooth pitch [deg].

    Raises
    ------
    vsensor.errors.VsensorError
        The complete cycles are not consecutive.
    """
    if isinstance(bench_or_speed, tuple):
        th, om, pitch = bench_or_speed
    else:
        th, om, pitch = record_speed(bench_or_speed, wheel)
    _, cycles, per = per_cycle(np.asarray(th, float) - np.radians(offset_deg), om, step_deg=step_deg)
    if np.any(np.diff(cycles) != 1):
        raise VsensorError("per-cycle combustion needs consecutive complete cycles")
    return cycles, per, pitch


def cycle_window(spec: EngineSpec, options: CycleOptions) -> CycleOptions:
    """The options with an analysed cycle that holds every firing TDC.

    Where a cylinder fires at or after ``offset_deg + 720`` (a V8 at 630° with the default
    −90°), the cycles start half of the last firing interval before cylinder 1's TDC
    instead, −(720 − max TDC)/2 (−45° for the V8); otherwise ``options`` is returned as it is.

    Parameters
    ----------
    spec : EngineSpec
        The engine (firing TDCs [deg]).
    options : CycleOptions
        The per-cycle options (``offset_deg`` [deg]).

    Returns
    -------
    CycleOptions
        ``options``, or a copy with the ``offset_deg`` [deg] above.
    """
    tdc = np.asarray(spec.tdc_deg, float)
    if np.any(tdc - options.offset_deg >= 720.0):
        return dataclasses.replace(options, offset_deg=-0.5 * (720.0 - float(tdc.max())))
    return options


def per_cycle_combustion(bench_or_speed, fit: CombustionFit, spec: EngineSpec, meas,
                         options: CycleOptions = CycleOptions(), wheel=None) -> CycleCombustion:
    """Every firing's IMEP, CA50, peak pressure and location, with 1-σ (module docstring),
    over the whole record at once.

    Parameters
    ----------
    bench_or_speed : vsensor.io.bench.BenchData or tuple
        The recording (its wheel's edges are read again), or ``(theta_rad, omega, pitch_deg)``
        of :func:`vsensor.estimators.combustion.record_speed`.
    fit : CombustionFit
        The cycle-averaged fit of the same recording (:func:`~vsensor.estimators.combustion.fit_working_point`).
    spec : EngineSpec
        The engine with the load side the fit used
        (:func:`~vsensor.estimators.combustion.engine_with_load`).
    meas : vsensor.estimators.combustion.Measurement
        The fit's measurement (mean speed, manifold pressures, wheel).
    options : CycleOptions
        Priors, orders, taper, grid and reported metrics.
    wheel : {"optical", "inductive"} or vsensor.signals.wheel.Wheel, optional
        Default the measurement's wheel.

    Returns
    -------
    CycleCombustion
        Every firing's (δφ_s [deg], δQ [kJ]) and IMEP [Pa], CA50 [deg], peak pressure [Pa]
        and its location [deg], each with 1-σ.
    """
    options = cycle_window(spec, options)
    cycles, per, pitch = record_cycles(bench_or_speed, wheel if wheel is not None else meas.wheel, options.step_deg,
                                       options.offset_deg)
    return CycleModel(fit, spec, meas, cycles.size, pitch, options).estimate(cycles, per)


def _zero_padded_dft(x, n_total: int, k0: int, m: int) -> np.ndarray:
    """``numpy.fft.rfft(x, n=n_total)[..., k0:k0 + m]`` of a short real ``x`` (G samples,
    G ≪ n_total) by Bluestein's chirp z-transform: with nk = (n² + k² − (k − n)²)/2 the
    bins are a convolution of length m + G − 1, made by FFTs of that length (a fast
    length, :func:`scipy.fft.next_fast_len`) instead of one of ``n_total``; the chirps' phases are taken modulo 2 n_total in
    integers, so the result equals the long FFT's to rounding (1e-15 relative).

    Parameters
    ----------
    x : ndarray, shape (..., G)
        The samples [any unit].
    n_total : int
        The zero-padded length [-].
    k0, m : int
        The first bin and the number of bins [-].

    Returns
    -------
    ndarray, complex, shape (..., m)
        The DFT bins k0 … k0 + m − 1 [unit of x].
    """
    x = np.asarray(x, float)
    g = x.shape[-1]
    size = scipy.fft.next_fast_len(m + g - 1)

    def chirp(q):  # W^(q^2 / 2), W = exp(-2 pi i / n_total)
        q = np.asarray(q, np.int64)
        return np.exp(-1j * np.pi * ((q * q) % (2 * n_total)) / n_total)

    cq = chirp(k0 - (g - 1) + np.arange(m + g - 1))
    a = scipy.fft.fft(x * chirp(np.arange(g)), size, axis=-1)
    c = scipy.fft.fft(np.conj(cq), size)
    return scipy.fft.ifft(a * c, axis=-1)[..., g - 1:g - 1 + m] * cq[g - 1:]


def _firing_window(w_rec, tdc, N, step_deg):
    """The record window at every firing's TDC + 30° (the heat release's centre), (n, N)."""
    pos = (np.asarray(tdc)[:, None] + 30.0 + 720.0 * np.arange(N)[None, :]) / step_deg
    idx = np.clip(np.round(pos).astype(int), 0, w_rec.size - 1)
    return w_rec[idx]


def _bin_layout(s, N: int) -> np.ndarray:
    """Equations of every cycle-frequency bin b = 0 … N//2: indices (B, E) into the stacked
    vector [y; conj(y); 0] of the R record harmonics — bin b takes r ≡ b directly and
    r ≡ −b conjugated (mod N); shorter rows are padded with the trailing zero (index 2R).
    Every harmonic is in exactly one bin; vectorised (:func:`_bin_layout_loop` the loop)."""
    s = np.asarray(s)
    R = s.size
    B = N // 2 + 1
    direct = s <= N // 2
    b = np.where(direct, s, N - s)  # the bin of every harmonic
    code = np.where(direct, np.arange(R), R + np.arange(R))
    # within a bin: the direct equations first, then the conjugated, each in harmonic order
    order = np.lexsort((np.arange(R), ~direct, b))
    b, code = b[order], code[order]
    count = np.bincount(b, minlength=B)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    idx = np.full((B, max(1, int(count.max()) if R else 1)), 2 * R)
    idx[b, np.arange(R) - start[b]] = code
    return idx


def _bin_layout_loop(s, N: int) -> np.ndarray:
    """:func:`_bin_layout` by a loop over the bins (the previous implementation)."""
    R = s.size
    rows = []
    for b in range(N // 2 + 1):
        direct = np.flatnonzero(s == b)
        conj = np.flatnonzero(s == (N - b) % N) if b != 0 and 2 * b != N else np.array([], int)
        rows.append(np.concatenate([direct, R + conj]))
    idx = np.full((len(rows), max(1, max(r.size for r in rows))), 2 * R)
    for i, r in enumerate(rows):
        idx[i, :r.size] = r
    return idx


def _stack(x):
    """[x; conj(x); 0] along the first axis (the layout of :func:`_bin_layout`)."""
    zero = np.zeros((1,) + x.shape[1:], complex)
    return np.concatenate([x, np.conj(x), zero])


def _posterior(A, scale, prior_var, idx):
    """Batched per-bin normal equations: ``(M (B, E, P), C (B, P, P))`` with the weighted
    equations M and the posterior covariance C = (Mᴴ M + Λ⁻¹)⁻¹."""
    M = _stack(A * scale[:, None])[idx]
    H = np.matmul(M.conj().transpose(0, 2, 1), M) + np.diag(1.0 / prior_var)[None]
    return M, np.linalg.inv(H)


def _to_bins(xb, Cb, N):
    """Bin solutions b = 0 … N//2 to all N bins (X(N−b) = conj X(b), a real sequence) and the
    per-bin variance of real + imaginary parts."""
    P = xb.shape[1]
    X = np.zeros((N, P), complex)
    V = np.zeros((N, P))
    var = 2.0 * np.real(np.einsum("bpp->bp", Cb))  # E|X|^2 = var(re) + var(im), a complex Gaussian
    nb = xb.shape[0]
    X[:nb], V[:nb] = xb, var
    hi = np.arange(1, nb)
    hi = hi[2 * hi != N]
    X[N - hi], V[N - hi] = np.conj(xb[hi]), var[hi]
    return X, V


def _bin_gains(A, idx, scale, prior_var):
    """Per-bin gains for a fixed noise: K (B, P, E) with X_b = K_b [y; conj y; 0][idx_b], and
    the posterior covariances (B, P, P)."""
    M, C = _posterior(A, scale, prior_var, idx)
    w = np.concatenate([scale, scale, [0.0]])[idx]  # the equations' weights
    K = np.einsum("bpq,beq->bpe", C, M.conj()) * w[:, None, :]
    return K, C


def _apply_gains(gains, y, idx, N):
    K, C = gains
    xb = np.einsum("bpe,be->bp", K, _stack(y)[idx])
    return _to_bins(xb, C, N)


def _solve_bins(A, y, idx, N, scale, prior_var):
    """Regularised weighted LS of every bin (batched): returns X (N, P) complex, its
    posterior variance of real + imaginary parts (N, P), and the residual per equation
    (R,) in the units of y."""
    M, C = _posterior(A, scale, prior_var, idx)
    v = _stack(y * scale)[idx]
    xb = np.matmul(C, np.matmul(M.conj().transpose(0, 2, 1), v[..., None]))[..., 0]
    e = np.abs(v - np.matmul(M, xb[..., None])[..., 0])
    R = y.size
    full = np.zeros(2 * R + 1)
    full[idx] = e
    res = (full[:R] + full[R:2 * R]) / np.where(scale > 0, scale, 1.0)
    X, V = _to_bins(xb, C, N)
    return X, V, res


def _metric_gradients(fit: CombustionFit, spec: EngineSpec, meas):
    """Metrics of the mean traces, their forward-difference gradients with respect to
    (φ_s, Q) and the mean fit's 1-σ: ``(m0 {key: (n,)}, g {key: (2, n)}, s_mean {key: (n,)},
    grid, settings)``."""
    n = spec.n_cyl
    settings = dataclasses.replace(PressureSettings(), step_deg=float(fit.phi_deg[1] - fit.phi_deg[0]))
    grid = make_grid(spec, settings)
    hs = np.array([0.2, 0.01 * max(1.0, float(np.mean(fit.params[:, 3])))])
    P0 = fit.params[None].repeat(3, axis=0)
    for i, col in enumerate(_PARAMS):
        P0[i + 1, :, col] += hs[i]
    p0 = pressure_traces(P0.reshape(-1, 4), np.broadcast_to(fit.glob, (3 * n, NG)), meas.p_int, meas.p_exh, spec,
                         grid, settings)
    m = {k: v.reshape(3, n) for k, v in metrics_batch(p0, grid, spec).items()}
    m0 = {k: v[0] for k, v in m.items()}
    g = {k: np.nan_to_num((v[1:] - v[:1]) / hs[:, None]) for k, v in m.items()}
    s_mean = {k: np.nan_to_num(np.array([fit.sigma[i].get(k, np.nan) if fit.sigma[i] else np.nan
                                         for i in range(n)])) for k in m}
    return m0, g, s_mean, grid, settings


#: Metrics that have no value when a firing releases (almost) no heat.
_TIMING_KEYS = ("ca10_deg", "ca50_deg", "ca90_deg", "burn_duration_deg", "theta_max_deg", "p_max_pa")


def _cycle_metrics(fit: CombustionFit, spec: EngineSpec, meas, delta, dsig, exact: bool, grad=None,
                   keys=METRIC_KEYS):
    """Metrics of every firing's trace and their 1-σ (delta method, mean fit's σ added).

    The gradients ∂metric/∂(φ_s, Q) are taken at each cylinder's mean parameters (forward
    differences). ``exact``: every firing's trace is computed and analysed; otherwise the
    metrics are linearised about the mean, metric_j = metric + ∇metric · δx_j (IMEP is exactly
    linear in Q; a firing whose energy falls below :data:`WEAK_FRACTION` of the mean has no
    CA50, peak pressure or peak location then)."""
    n, N = delta.shape[:2]
    m0, grads, s_mean, grid, settings = grad if grad is not None else _metric_gradients(fit, spec, meas)
    bad = ~np.isfinite(delta[..., 0])
    d = np.where(bad[..., None], 0.0, delta)
    if exact:
        P = np.repeat(fit.params[:, None, :], N, axis=1).copy()  # (n, N, 4)
        P[..., 0] += d[..., 0]
        P[..., 3] = np.maximum(P[..., 3] + d[..., 1], 0.0)
        p = pressure_traces(P.reshape(-1, 4), np.broadcast_to(fit.glob, (n * N, NG)), meas.p_int, meas.p_exh,
                            spec, grid, settings)
        mx = {k: v.reshape(n, N) for k, v in metrics_batch(p, grid, spec).items()}
    q = fit.params[:, 3][:, None]
    weak = (q + d[..., 1]) < WEAK_FRACTION * q
    metrics, sigma = {}, {}
    for key in keys:
        g = grads[key]
        if exact:
            val = mx[key]
        else:
            val = m0[key][:, None] + g[0][:, None] * d[..., 0] + g[1][:, None] * d[..., 1]
            if key in _TIMING_KEYS:
                val[weak] = np.nan
        sig = np.sqrt(s_mean[key][:, None] ** 2 + (g[0][:, None] * dsig[..., 0]) ** 2
                      + (g[1][:, None] * dsig[..., 1]) ** 2)
        val[bad] = np.nan
        sig[bad] = np.nan
        metrics[key], sigma[key] = val, sig
    return metrics, sigma


def _linear_metrics(lin, keys, q_mean, delta, dsig):
    """The linearised metrics of :func:`_cycle_metrics` for all keys at once: ``lin`` =
    (m0 (K, n), ∇ (K, 2, n), mean fit's 1-σ (K, n), timing mask (K,)) stacked in the order
    of ``keys``; ``q_mean`` (n,) the mean energies [kJ]; ``delta``, ``dsig`` (n, N, 2)."""
    m0, g, s_mean, timing = lin
    bad = ~np.isfinite(delta[..., 0])
    d = np.where(bad[..., None], 0.0, delta)
    weak = (q_mean[:, None] + d[..., 1]) < WEAK_FRACTION * q_mean[:, None]
    g0, g1 = g[:, 0, :, None], g[:, 1, :, None]  # (K, n, 1)
    val = m0[:, :, None] + g0 * d[None, ..., 0] + g1 * d[None, ..., 1]
    sig = np.sqrt(s_mean[:, :, None] ** 2 + (g0 * dsig[None, ..., 0]) ** 2 + (g1 * dsig[None, ..., 1]) ** 2)
    val[timing[:, None, None] & weak[None]] = np.nan
    val[:, bad] = np.nan
    sig[:, bad] = np.nan
    return dict(zip(keys, val)), dict(zip(keys, sig))


# ============================================================================ block by block
class BlockEstimator:
    """Per-cycle combustion over a sliding block of the last ``model.N`` cycles, for results
    that must come while the engine runs (:class:`vsensor.pipeline.streaming.StreamingCombustion`,
    and offline :func:`per_cycle_blocks`, the same arithmetic).

    :meth:`push` takes one complete cycle's speed on the model's grid. Once ``N`` cycles are
    held, every push solves the block (its deviation from ``mean_cycle``, the reference
    cycle — default the block's own mean — with its straight line removed, ``detrend``) and
    returns the results of the block's second-to-last cycle: the last one still lies in the
    window's taper. A cycle's results are therefore out when the *next* cycle is complete.
    The first full block also returns its earlier cycles whose window reaches
    ``options.min_window``. Memory: ``N`` cycles of speed, whatever the record's length.

    Parameters
    ----------
    model : CycleModel
        The per-cycle model, prepared for blocks of ``model.N`` cycles.
    mean_cycle : ndarray, shape (n,), optional
        The reference cycle [rad/s]; default each block's own mean.
    detrend : bool
        Remove each block's straight line before the solve.
    """

    def __init__(self, model: CycleModel, mean_cycle=None, detrend: bool = True):
        self.model = model
        self.mean_cycle = None if mean_cycle is None else np.asarray(mean_cycle, float)
        self.detrend = detrend
        self._rows: list = []
        self._cycles: list = []
        self._first = True

    def push(self, cycle: int, row) -> list[dict]:
        """Add cycle ``cycle``'s speed ``row`` (n,) [rad/s]; return the completed results,
        one dict per cycle: ``cycle`` and per metric an (n_cyl,) array, ``sigma_<key>`` its
        1-σ.

        Parameters
        ----------
        cycle : int
            The cycle's number (consecutive with the previous push).
        row : ndarray, shape (n,)
            Its speed [rad/s] on the model's grid.

        Returns
        -------
        list of dict
            The cycles completed by this push (possibly none): ``"cycle"``, per metric key
            an (n_cyl,) array (Pa, deg, J) and ``"sigma_<key>"`` its 1-σ.

        Raises
        ------
        vsensor.errors.VsensorError
            ``row`` has the wrong length, or the cycle does not follow the previous one.
        """
        row = np.asarray(row, float)
        if row.shape != (self.model.n_per,):
            raise VsensorError(f"a cycle's speed needs {self.model.n_per} samples, got {row.shape}")
        if self._cycles and cycle != self._cycles[-1] + 1:
            raise VsensorError(f"cycles must be consecutive: got {cycle} after {self._cycles[-1]}")
        self._rows.append(row)
        self._cycles.append(int(cycle))
        N = self.model.N
        if len(self._rows) > N:
            self._rows.pop(0)
            self._cycles.pop(0)
        if len(self._rows) < N:
            return []
        first = 0 if self._first else N - 2
        self._first = False
        cols = [i for i in range(first, N - 1) if np.all(self.model.window[:, i] >= self.model.opt.min_window)]
        if not cols:
            return []
        cc = self.model.estimate(np.array(self._cycles), np.array(self._rows), self.mean_cycle, self.detrend,
                                 columns=cols)
        out = []
        for i in range(len(cols)):
            res = {"cycle": int(cc.cycles[i])}
            for key in cc.metrics:
                res[key] = cc.metrics[key][:, i].copy()
                res[f"sigma_{key}"] = cc.sigma[key][:, i].copy()
            out.append(res)
        return out


def per_cycle_blocks(cycles, per, model: CycleModel, mean_cycle=None, detrend: bool = True) -> dict:
    """Offline run of :class:`BlockEstimator` over a record's cycles (``cycles`` (M,),
    ``per`` (M, n) [rad/s], :func:`record_cycles`): ``{"cycles": (K,), key: (n_cyl, K), …}``
    of every cycle the blocks report, in order.

    Parameters
    ----------
    cycles : ndarray of int, shape (M,)
        The record's consecutive cycles.
    per : ndarray, shape (M, n)
        Their speed [rad/s] on the model's grid.
    model : CycleModel
        The per-cycle model of the block length.
    mean_cycle : ndarray, shape (n,), optional
        The reference cycle [rad/s]; default each block's own mean.
    detrend : bool
        Remove each block's straight line.

    Returns
    -------
    dict
        ``"cycles"`` (K,) and per metric key an (n_cyl, K) array (Pa, deg, J) with
        ``"sigma_<key>"`` its 1-σ (:func:`stack_results`).
    """
    be = BlockEstimator(model, mean_cycle, detrend)
    got = []
    for c, row in zip(cycles, per):
        got.extend(be.push(int(c), row))
    return stack_results(got)


def stack_results(results: list[dict]) -> dict:
    """Stack :meth:`BlockEstimator.push` results: ``{"cycles": (K,), key: (n_cyl, K)}``.

    Parameters
    ----------
    results : list of dict
        The pushes' results, in order.

    Returns
    -------
    dict
        ``"cycles"`` (K,) and every other key's (n_cyl,) arrays stacked to (n_cyl, K), in
        their units (Pa, deg, J).
    """
    if not results:
        return {"cycles": np.empty(0, int)}
    out = {"cycles": np.array([r["cycle"] for r in results])}
    for key in results[0]:
        if key != "cycle":
            out[key] = np.stack([r[key] for r in results], axis=1)
    return out
