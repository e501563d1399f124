"""Cylinder-pressure estimators from a separated gas torque (thesis §5.4–5.5).

* :func:`inverse_crank_slider` — Eq. (2.1) inverted, p = p0 + T_gas/(A_p ds/dθ), §5.4.1.
  ds/dθ vanishes at TDC and BDC; there the samples are *masked*: flagged invalid and
  filled by linear interpolation between the valid neighbours, never inf or NaN.
* :func:`kalman_pressure` — a Kalman filter in the crank-angle domain (§5.5) and its
  Rauch–Tung–Striebel smoother (the data are offline, so the smoother may look ahead).

Kalman state model (documented in the book, chapter 5, "The Kalman filter's model"):
the state is the deviation of the pressure from a prior trace and its slope,
x = [p − p_prior, d(p − p_prior)/dθ], in bar and bar/rad (scaled for conditioning;
outputs are Pa). The prior is the crankcase pressure p0 (plain integrated random walk)
or a physically motivated trace such as the transducer-free polytropic model of
:mod:`vsensor.estimators.separation`. The dynamics are an integrated random walk: the slope
does a random walk of spectral density q [bar²/rad³]; F = [[1, Δθ], [0, 1]],
Q = q [[Δθ³/3, Δθ²/2], [Δθ²/2, Δθ]]. The measurement is the separated gas torque,
linear time-varying: z_k = T̂_gas,k − A_p s'_k (p_prior,k − p0) = H_k x_k + v_k with
H_k = [A_p s'_k · 10⁵, 0] (N m per bar), which goes to zero at TDC and BDC: there the
update has no gain and the filter coasts on its model — no division by the lever ever
(S = H P Hᵀ + R ≥ R > 0). The update is in Joseph form. R is the variance [N² m²] of
the torque residual during the cylinder's gas exchange, where its pressure is known to
be the manifold pressure (:func:`measurement_noise`); q follows from the expected
pressure-rise rate (:func:`process_noise`).

Two implementations give the same numbers (to rounding): ``impl="filterpy"`` runs
filterpy's KalmanFilter step by step and its ``rts_smoother``; ``impl="numpy"`` is an
own vectorised implementation (closed-form 2×2 algebra, batched over any leading axes,
e.g. all cycles at once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from vsensor.conventions import own_angle_deg
from vsensor.errors import VsensorError
from vsensor.models.kinematics import cylinder_volume_derivative
from vsensor.spec import EngineSpec

__all__ = [
    "METHODS",
    "PressureEstimate",
    "KalmanPressure",
    "lever",
    "dead_centre_mask",
    "inverse_crank_slider",
    "measurement_noise",
    "process_noise",
    "process_noise_profile",
    "kalman_pressure",
    "estimate_from_separation",
]


#: Internal pressure unit of the Kalman state [Pa] (bar; conditioning only).
P_SCALE = 1.0e5


#: Default half-width [deg] of the masks around TDC and BDC of the inverse crank-slider
#: (assumed: at 10° from TDC the lever ds/dθ is ~22 % of its maximum, so torque noise is
#: amplified ~4.5× more than at mid-stroke; closer in the estimate is meaningless).
MASK_DEG = 10.0


#: Estimation methods by name (CLI ``--method``).
METHODS = ("kalman", "rts", "inverse")


@dataclass
class PressureEstimate:
    """An estimated pressure trace of one cylinder.

    Masked samples (no information: the dead centres for the inverse crank-slider) hold a
    fill value, flagged, not a measurement.

    Attributes
    ----------
    theta_deg : ndarray, shape (N,)
        Crank angle [deg] of the samples.
    pressure : ndarray, shape (N,) or (..., N)
        Estimated pressure [Pa], always finite.
    sigma : ndarray, shape of ``pressure``
        Its 1-σ uncertainty [Pa], always finite.
    valid : ndarray of bool, shape of ``pressure``
        False where the estimate is masked.
    method : str
        The estimator's name (:data:`METHODS`).
    info : dict
        Details of the estimate (noise parameters R [N² m²] and q [bar²/rad³], mask
        half-width [deg], the separation's cylinder and assumptions, …).
    """

    theta_deg: np.ndarray
    pressure: np.ndarray
    sigma: np.ndarray
    valid: np.ndarray
    method: str
    info: dict = field(default_factory=dict)

    @property
    def masked(self) -> np.ma.MaskedArray:
        """The pressure [Pa] as a numpy masked array (masked where not ``valid``)."""
        return np.ma.masked_array(self.pressure, mask=~np.asarray(self.valid, bool))


@dataclass
class KalmanPressure:
    """Kalman filter and RTS smoother results (:func:`kalman_pressure`).

    Attributes
    ----------
    filtered : PressureEstimate
        The causal Kalman-filter estimate [Pa] (method ``"kalman"``).
    smoothed : PressureEstimate
        The Rauch–Tung–Striebel smoother's estimate [Pa] (method ``"rts"``).
    P_filtered : ndarray, shape (..., N, 2, 2)
        The filter's state covariances in bar units ([bar²], [bar²/rad], [bar²/rad²]).
    P_smoothed : ndarray, shape (..., N, 2, 2)
        The smoother's state covariances, same units.
    r : float
        Measurement-noise variance R [N² m²].
    q : float or ndarray, shape (N,)
        Process-noise spectral density [bar²/rad³].
    impl : str
        The implementation that ran (``"numpy"`` or ``"filterpy"``).
    """

    filtered: PressureEstimate
    smoothed: PressureEstimate
    P_filtered: np.ndarray
    P_smoothed: np.ndarray
    r: float
    q: object
    impl: str


def lever(theta_i, spec: EngineSpec) -> np.ndarray:
    """A_p ds/dθ [m³/rad = N m/Pa] at the cylinder's own angle ``theta_i`` [rad], Eq. (2.1)/(2.3)
    (the crank-slider lever = dV/dθ).

    Parameters
    ----------
    theta_i : float or ndarray
        The cylinder's own crank angle [rad] (0 at its firing TDC), any shape.
    spec : EngineSpec
        The engine geometry (piston area [m²], crank radius and connecting rod [m]).

    Returns
    -------
    ndarray
        The lever [N m/Pa], the shape of ``theta_i``.
    """
    return cylinder_volume_derivative(theta_i, spec)


def dead_centre_mask(theta_i, mask_deg: float = MASK_DEG) -> np.ndarray:
    """True within ± ``mask_deg`` [deg] of any dead centre (TDC or BDC) of own angle ``theta_i`` [rad].

    Parameters
    ----------
    theta_i : float or ndarray
        The cylinder's own crank angle [rad], any shape.
    mask_deg : float
        Half-width of each mask [deg] (default ``MASK_DEG``, 10°).

    Returns
    -------
    ndarray of bool
        The mask, the shape of ``theta_i``.
    """
    phi = np.mod(np.rad2deg(np.asarray(theta_i, dtype=float)), 180.0)
    return np.minimum(phi, 180.0 - phi) < mask_deg


def _fill_masked(values, valid):
    """Linear interpolation over the masked samples (periodic), never NaN."""
    v = np.array(values, dtype=float)
    if np.all(valid):
        return v
    if not np.any(valid):
        return np.zeros_like(v)
    idx = np.arange(v.size)
    v[~valid] = np.interp(idx[~valid], idx[valid], v[valid], period=v.size)
    return v


def inverse_crank_slider(t_gas, theta_i, spec: EngineSpec, mask_deg: float = MASK_DEG,
                         sigma_torque: float | None = None, theta_deg=None) -> PressureEstimate:
    """Pressure from the gas torque by the inverse crank-slider, Eq. (2.1) inverted (§5.4.1).

    p = p0 + T_gas / (A_p ds/dθ) where θ_i is more than ``mask_deg`` [deg] from TDC and BDC;
    within the masks the lever vanishes (division by ~0), the samples are masked
    (``valid`` False) and filled by linear interpolation of the valid neighbours.
    ``t_gas`` [N m] and ``theta_i`` the cylinder's own angle [rad], shape (N,);
    ``sigma_torque`` [N m] (default: the gas-exchange residual, :func:`measurement_noise`)
    gives ``sigma`` = σ_T/abs(A_p ds/dθ) (at the mask edge value inside the masks).

    Parameters
    ----------
    t_gas : ndarray, shape (N,)
        The cylinder's separated gas torque [N m].
    theta_i : ndarray, shape (N,)
        The cylinder's own crank angle [rad] (0 at its firing TDC).
    spec : EngineSpec
        The engine (geometry, crankcase pressure p0 [Pa]).
    mask_deg : float
        Half-width [deg] of the masks around TDC and BDC, in [0, 90).
    sigma_torque : float, optional
        1-σ of the torque [N m]; default the gas-exchange residual
        (:func:`measurement_noise`).
    theta_deg : ndarray, shape (N,), optional
        Crank angle [deg] stored in the result; default ``theta_i`` in degrees.

    Returns
    -------
    PressureEstimate
        Pressure [Pa] with 1-σ [Pa], ``valid`` False inside the masks (method
        ``"inverse"``).

    Raises
    ------
    vsensor.errors.VsensorError
        Shapes differ, ``t_gas`` is not finite, or ``mask_deg`` is out of range.
    """
    t = np.asarray(t_gas, dtype=float)
    th = np.asarray(theta_i, dtype=float)
    if t.shape != th.shape:
        raise VsensorError(f"t_gas {t.shape} and theta_i {th.shape} differ in shape")
    if not np.all(np.isfinite(t)):
        raise VsensorError("t_gas contains inf or NaN")
    if not (0.0 <= mask_deg < 90.0):
        raise VsensorError(f"mask_deg must lie in [0, 90), got {mask_deg}")
    lev = lever(th, spec)
    valid = ~dead_centre_mask(th, mask_deg)
    tiny = np.abs(lev) < 1e-12 * spec.piston_area * spec.crank_radius
    valid &= ~tiny
    safe = np.where(valid, lev, 1.0)
    p = np.where(valid, spec.crankcase_pressure + t / safe, 0.0)  # Eq. (2.1) inverted
    p = _fill_masked(p, valid)
    if sigma_torque is None:
        sigma_torque = math.sqrt(measurement_noise(t, th, spec))
    lev_edge = float(np.abs(lever(math.radians(max(mask_deg, 1e-3)), spec)))
    sig = float(sigma_torque) / np.maximum(np.abs(lev), lev_edge)
    td = np.rad2deg(th) if theta_deg is None else np.asarray(theta_deg, float)
    return PressureEstimate(td, p, sig, valid, "inverse", {"mask_deg": mask_deg, "sigma_torque": sigma_torque})


def measurement_noise(t_gas, theta_i, spec: EngineSpec, p_ref=None,
                      windows_deg=((200.0, 340.0), (-340.0, -200.0)), floor: float = 1.0) -> float:
    """Measurement-noise variance R [N² m²] of the separated gas torque.

    During the cylinder's gas exchange (own-angle ``windows_deg``: exhaust and intake
    strokes away from the dead centres) its pressure is the manifold pressure, known
    from the bench (``p_ref`` [Pa] on the same grid, e.g. the separation's ``p_model``;
    default p0). What the separated torque shows beyond A_p s' (p_ref − p0) there is
    model error and noise: R is its mean square. ``floor`` [N² m²] keeps R > 0.

    Parameters
    ----------
    t_gas : ndarray, shape (N,) or (..., N)
        The separated gas torque [N m].
    theta_i : ndarray, shape (N,)
        The cylinder's own crank angle [rad] (0 at its firing TDC).
    spec : EngineSpec
        The engine (geometry, crankcase pressure p0 [Pa]).
    p_ref : ndarray, optional
        The known pressure [Pa] on the same grid (default p0).
    windows_deg : sequence of (float, float)
        Own-angle windows [deg] of the gas exchange.
    floor : float
        Lower bound of R [N² m²].

    Returns
    -------
    float
        R [N² m²].

    Raises
    ------
    vsensor.errors.VsensorError
        The windows hold no sample.
    """
    t = np.asarray(t_gas, dtype=float)
    th = np.asarray(theta_i, dtype=float)
    p = np.full(t.shape, spec.crankcase_pressure) if p_ref is None else np.asarray(p_ref, float)
    phi = own_angle_deg(np.rad2deg(th))
    w = np.zeros(th.shape, bool)
    for lo, hi in windows_deg:
        w |= (phi >= lo) & (phi <= hi)
    if not np.any(w):
        raise VsensorError(f"measurement_noise: windows {windows_deg} deg hold no sample")
    res = t[..., w] - lever(th[w], spec) * (p[..., w] - spec.crankcase_pressure)
    return float(max(np.mean(res**2), floor))


def process_noise(p_prior=None, theta_i=None, max_rate_bar_per_deg: float | None = None,
                  width_deg: float = 45.0) -> float:
    """Process-noise spectral density q [bar²/rad³] of the integrated random walk.

    A random-walk slope of density q wanders by √(q W) over an angle W; the slope of a
    cylinder pressure changes by about its maximum rise rate within a combustion
    (W = ``width_deg``, 45° by thesis §2.5), so q = (dp/dθ)²_max / W. The rate comes from
    ``p_prior`` [Pa] at ``theta_i`` [rad] (its maximum abs(dp/dθ)) or is given directly as
    ``max_rate_bar_per_deg``; with neither, 5 bar/deg (assumed, a full-load heavy-duty
    diesel) is used.

    Parameters
    ----------
    p_prior : ndarray, shape (N,), optional
        A prior pressure trace [Pa] whose maximum rise rate sets q.
    theta_i : ndarray, shape (N,), optional
        Its own crank angle [rad].
    max_rate_bar_per_deg : float, optional
        The maximum pressure-rise rate [bar/deg], given directly.
    width_deg : float
        Angle W [deg] over which the slope changes by that rate.

    Returns
    -------
    float
        q [bar²/rad³].
    """
    if max_rate_bar_per_deg is None:
        if p_prior is not None and theta_i is not None:
            p = np.asarray(p_prior, float) / P_SCALE
            d = np.gradient(p, np.asarray(theta_i, float))
            rate = float(np.max(np.abs(d)))  # bar/rad
        else:
            rate = 5.0 * 180.0 / math.pi
    else:
        rate = float(max_rate_bar_per_deg) * 180.0 / math.pi
    rate = max(rate, 1.0)
    return rate**2 / math.radians(width_deg)


def process_noise_profile(theta_i, q: float, open_factor: float = 1.0, ivc_deg: float = -185.0,
                          evo_deg: float = 140.0) -> np.ndarray:
    """Angle-dependent process noise [bar²/rad³]: ``q`` while the valves are closed (own
    angle IVC…EVO, deg; thesis §2.1.1 values, as in :class:`vsensor.models.pressure.PressureModel`)
    and ``open_factor`` ·q during gas exchange, where the pressure follows the manifold
    pressure the prior already holds (``open_factor`` < 1 trusts that prior more).

    Parameters
    ----------
    theta_i : ndarray, shape (N,)
        The cylinder's own crank angle [rad].
    q : float
        Process-noise spectral density with the valves closed [bar²/rad³].
    open_factor : float
        Factor [-] (> 0) on q during gas exchange.
    ivc_deg : float
        Inlet valve closing [deg own angle].
    evo_deg : float
        Exhaust valve opening [deg own angle].

    Returns
    -------
    ndarray, shape (N,)
        q(θ) [bar²/rad³].

    Raises
    ------
    vsensor.errors.VsensorError
        ``open_factor`` is not positive.
    """
    if not (open_factor > 0):
        raise VsensorError(f"open_factor must be > 0, got {open_factor}")
    phi = own_angle_deg(np.rad2deg(np.asarray(theta_i, dtype=float)))
    closed = (phi >= ivc_deg) & (phi < evo_deg)
    return np.where(closed, float(q), float(q) * open_factor)


# ----------------------------------------------------------------------------- Kalman filter
def _is_cycle(th) -> bool:
    """True if the own-angle axis ``th`` [rad] is one uniform periodic 720° cycle."""
    n = th.size
    if n < 3:
        return False
    step = np.median(np.diff(np.sort(th)))
    return abs((th.max() - th.min() + step) - 4.0 * math.pi) < 0.5 * abs(step)


def _cycle_order(theta_i):
    """Sample order that starts at the gas-exchange TDC (own angle −360°) of a periodic
    0–720° cycle, where the pressure is best known; identity for a non-cycle axis."""
    th = np.asarray(theta_i, dtype=float)
    n = th.size
    if _is_cycle(th):
        i0 = int(np.argmin(own_angle_deg(np.rad2deg(th))))
        return np.roll(np.arange(n), -i0)
    return np.arange(n)


def _prepare(t_gas, theta_i, spec, r, q, p_prior, p0_sigma, slope_sigma, wrap_deg):
    t = np.asarray(t_gas, dtype=float)
    th = np.asarray(theta_i, dtype=float)
    if th.ndim != 1 or t.shape[-1] != th.size:
        raise VsensorError(f"t_gas {t.shape} must end in the length of theta_i {th.shape}")
    if not np.all(np.isfinite(t)):
        raise VsensorError("t_gas contains inf or NaN")
    prior = np.full(th.size, spec.crankcase_pressure) if p_prior is None else np.asarray(p_prior, float)
    if prior.shape[-1] != th.size or not np.all(np.isfinite(prior)):
        raise VsensorError("p_prior must be finite and on the theta_i grid")
    if r is None:
        r = measurement_noise(t, th, spec, p_ref=prior)
    r = float(r)
    if not (math.isfinite(r) and r > 0):
        raise VsensorError(f"measurement noise R must be > 0 (no division by zero), got {r}")
    if q is None:
        q = process_noise(prior if p_prior is not None else None, th)
    q_arr = np.broadcast_to(np.asarray(q, dtype=float), th.shape)
    if not (np.all(np.isfinite(q_arr)) and np.all(q_arr > 0)):
        raise VsensorError("process noise q must be finite and > 0")
    order = _cycle_order(th)
    ths = th[order]
    ths = ths + 4.0 * math.pi * np.concatenate([[0], np.cumsum(np.diff(ths) < 0)])  # unwrap the roll
    npad = 0
    if _is_cycle(th):
        # periodic cycle: wrap ``wrap_deg`` of the cycle's end in front and of its start
        # behind, so neither the filter's start nor the smoother's end sits in the result
        npad = min(int(round(wrap_deg / np.rad2deg(np.median(np.diff(ths))))), th.size)
        if npad:
            order = np.concatenate([order[-npad:], order, order[:npad]])
            ths = np.concatenate([ths[-npad:] - 4.0 * math.pi, ths, ths[:npad] + 4.0 * math.pi])
    h = lever(ths, spec) * P_SCALE  # N m per bar
    z = t[..., order] - lever(ths, spec) * (prior[..., order] - spec.crankcase_pressure)
    dth = np.diff(ths)
    if np.any(dth <= 0):
        raise VsensorError("theta_i must increase (one crank-angle sweep)")
    dth = np.concatenate([[0.0], dth])
    qs = q_arr[order]
    x0 = np.zeros(2)
    P0 = np.diag([(p0_sigma / P_SCALE) ** 2, (slope_sigma / P_SCALE) ** 2])
    keep = order[npad:npad + th.size]
    return dict(t=t, th=th, prior=prior, r=r, q=q, qs=qs, order=keep, npad=npad, h=h, z=z, dth=dth, x0=x0, P0=P0)


def _FQ(d, q):
    F = np.array([[1.0, d], [0.0, 1.0]])
    Q = q * np.array([[d**3 / 3.0, d**2 / 2.0], [d**2 / 2.0, d]])
    return F, Q


def _run_filterpy(c):

    n = c["h"].size
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = c["x0"].reshape(2, 1).copy()
    kf.P = c["P0"].copy()
    kf.R = np.array([[c["r"]]])
    xs = np.empty((n, 2))
    Ps = np.empty((n, 2, 2))
    Fs, Qs = [], []
    for k in range(n):
        F, Q = _FQ(c["dth"][k], c["qs"][k])
        Fs.append(F)
        Qs.append(Q)
        if k > 0:
            kf.predict(F=F, Q=Q)
        kf.update(np.array([[c["z"][k]]]), H=np.array([[c["h"][k], 0.0]]))
        xs[k] = kf.x[:, 0]
        Ps[k] = kf.P
    xsm, Psm, _, _ = kf.rts_smoother(xs.reshape(n, 2, 1), Ps.copy(), Fs=Fs, Qs=Qs)
    return xs, Ps, xsm[:, :, 0], Psm


def _run_numpy(c):
    """Own implementation, batched over the leading axes of z; same algebra and order of
    operations as filterpy (Joseph-form update, RTS with the predicted covariance).
    Closed-form 2×2 algebra on plain floats (one trace) or arrays (a batch)."""
    z = np.asarray(c["z"], float)
    batch = z.shape[:-1]
    n = z.shape[-1]
    h, dth, qs, r = c["h"].tolist(), c["dth"].tolist(), np.asarray(c["qs"], float).tolist(), float(c["r"])
    if batch:
        zk = [z[..., k] for k in range(n)]
        x0, x1 = (np.full(batch, float(v)) for v in c["x0"])
        P00, P01, P10, P11 = (np.full(batch, float(v)) for v in c["P0"].ravel())
    else:
        zk = z.tolist()
        x0, x1 = (float(v) for v in c["x0"])
        P00, P01, P10, P11 = (float(v) for v in c["P0"].ravel())
    X, P = [None] * n, [None] * n
    for k in range(n):
        if k > 0:
            d, qk = dth[k], qs[k]
            x0 = x0 + d * x1
            # F P F' + Q, F = [[1, d], [0, 1]]
            a00 = P00 + d * P10
            a01 = P01 + d * P11
            P00 = a00 + a01 * d + qk * d**3 / 3.0
            P01 = a01 + qk * d**2 / 2.0
            P10 = P10 + d * P11 + qk * d**2 / 2.0
            P11 = P11 + qk * d
        hk = h[k]
        y = zk[k] - hk * x0
        pht0, pht1 = P00 * hk, P10 * hk
        S = hk * pht0 + r  # >= r > 0: never a division by zero
        K0, K1 = pht0 / S, pht1 / S
        x0 = x0 + K0 * y
        x1 = x1 + K1 * y
        # Joseph form: (I-KH) P (I-KH)' + K R K', I-KH = [[1-K0 h, 0], [-K1 h, 1]]
        i00, i10 = 1.0 - K0 * hk, -K1 * hk
        b00, b01 = i00 * P00, i00 * P01
        b10, b11 = i10 * P00 + P10, i10 * P01 + P11
        P00 = b00 * i00 + K0 * r * K0
        P01 = b00 * i10 + b01 + K0 * r * K1
        P10 = b10 * i00 + K1 * r * K0
        P11 = b10 * i10 + b11 + K1 * r * K1
        X[k] = (x0, x1)
        P[k] = (P00, P01, P10, P11)
    XS, PS = list(X), list(P)
    for k in range(n - 2, -1, -1):
        d, qk = dth[k + 1], qs[k + 1]
        f00, f01, f10, f11 = P[k]
        a00, a01 = f00 + d * f10, f01 + d * f11
        pp00 = a00 + a01 * d + qk * d**3 / 3.0
        pp01 = a01 + qk * d**2 / 2.0
        pp10 = f10 + d * f11 + qk * d**2 / 2.0
        pp11 = f11 + qk * d
        det = pp00 * pp11 - pp01 * pp10  # Pp is positive definite (Q > 0): det > 0
        i00, i01, i10, i11 = pp11 / det, -pp01 / det, -pp10 / det, pp00 / det
        c00, c01 = f00 + f01 * d, f01  # P F'
        c10, c11 = f10 + f11 * d, f11
        K00, K01 = c00 * i00 + c01 * i10, c00 * i01 + c01 * i11
        K10, K11 = c10 * i00 + c11 * i10, c10 * i01 + c11 * i11
        xf0, xf1 = X[k]
        xs0, xs1 = XS[k + 1]
        e0 = xs0 - (xf0 + d * xf1)
        e1 = xs1 - xf1
        XS[k] = (xf0 + K00 * e0 + K01 * e1, xf1 + K10 * e0 + K11 * e1)
        s00, s01, s10, s11 = PS[k + 1]
        m00, m01, m10, m11 = s00 - pp00, s01 - pp01, s10 - pp10, s11 - pp11
        g00, g01 = K00 * m00 + K01 * m10, K00 * m01 + K01 * m11
        g10, g11 = K10 * m00 + K11 * m10, K10 * m01 + K11 * m11
        PS[k] = (f00 + g00 * K00 + g01 * K01, f01 + g00 * K10 + g01 * K11,
                 f10 + g10 * K00 + g11 * K01, f11 + g10 * K10 + g11 * K11)

    def arr_x(lst):  # (n, 2, *batch) -> (*batch, n, 2)
        return np.moveaxis(np.asarray(lst, float), (0, 1), (-2, -1))

    def arr_p(lst):  # (n, 4, *batch) -> (*batch, n, 2, 2)
        a = np.moveaxis(np.asarray(lst, float), (0, 1), (-2, -1))
        return a.reshape(a.shape[:-1] + (2, 2))

    return arr_x(X), arr_p(P), arr_x(XS), arr_p(PS)


def _check_pd(P, what):
    p00, p11 = P[..., 0, 0], P[..., 1, 1]
    det = p00 * p11 - P[..., 0, 1] * P[..., 1, 0]
    if not (np.all(np.isfinite(P)) and np.all(p00 > 0) and np.all(det > 0)):
        raise VsensorError(f"Kalman {what} covariance lost positive definiteness")


def kalman_pressure(t_gas, theta_i, spec: EngineSpec, r: float | None = None, q=None, p_prior=None,
                    p0_sigma: float = 2.0e5, slope_sigma: float = 1.0e6, impl: str = "numpy",
                    theta_deg=None, wrap_deg: float = 180.0) -> KalmanPressure:
    """Kalman-filter and RTS-smoother pressure estimate from a separated gas torque (§5.5).

    ``t_gas`` [N m], shape (N,) (``impl="numpy"`` also takes (..., N), e.g. every cycle),
    at the cylinder's own angle ``theta_i`` [rad] (N,), one sweep or one periodic 0–720°
    cycle (then the filter starts at the gas-exchange TDC and the result is mapped back;
    ``wrap_deg`` [deg] of the periodic cycle are prepended and appended so the filter's
    initial transient and the smoother's end fall outside the result).
    ``r`` [N² m²] measurement noise (default :func:`measurement_noise` against
    ``p_prior``), ``q`` [bar²/rad³] process noise, scalar or (N,) (default
    :func:`process_noise`), ``p_prior`` [Pa] the prior trace the state deviates from
    (default p0), ``p0_sigma`` [Pa] and ``slope_sigma`` [Pa/rad] the initial 1-σ.
    ``impl``: ``"filterpy"`` (step-by-step KalmanFilter + rts_smoother) or ``"numpy"``.

    Parameters
    ----------
    t_gas : ndarray, shape (N,) or (..., N)
        The separated gas torque [N m] (a batch only with ``impl="numpy"``).
    theta_i : ndarray, shape (N,)
        The cylinder's own crank angle [rad] (0 at its firing TDC).
        One sweep, or one periodic 0–720° cycle.
    spec : EngineSpec
        The engine (geometry, crankcase pressure p0 [Pa]).
    r : float, optional
        Measurement-noise variance R [N² m²]; default :func:`measurement_noise`.
    q : float or ndarray, shape (N,), optional
        Process-noise spectral density [bar²/rad³]; default :func:`process_noise`.
    p_prior : ndarray, optional
        Prior pressure trace [Pa] on the ``theta_i`` grid; default p0.
    p0_sigma : float
        Initial 1-σ of the pressure deviation [Pa].
    slope_sigma : float
        Initial 1-σ of its slope [Pa/rad].
    impl : {"numpy", "filterpy"}
        The implementation (same numbers).
    theta_deg : ndarray, shape (N,), optional
        Crank angle [deg] stored in the results; default ``theta_i`` in degrees.
    wrap_deg : float
        Angle [deg] of a periodic cycle wrapped around its ends.

    Returns
    -------
    KalmanPressure
        The filtered and smoothed pressure [Pa] with 1-σ [Pa], their covariances and R, q.

    Raises
    ------
    vsensor.errors.VsensorError
        Inputs not finite or not on one increasing sweep, R or q not positive, an unknown
        ``impl``, or a covariance that lost positive definiteness.
    """
    c = _prepare(t_gas, theta_i, spec, r, q, p_prior, p0_sigma, slope_sigma, wrap_deg)
    if impl == "filterpy":
        if c["z"].ndim != 1:
            raise VsensorError("impl='filterpy' takes one trace (1-D); use impl='numpy' for batches")
        xf, Pf, xs, Ps = _run_filterpy(c)
    elif impl == "numpy":
        xf, Pf, xs, Ps = _run_numpy(c)
    else:
        raise VsensorError(f"unknown Kalman implementation {impl!r}: 'filterpy' or 'numpy'")
    _check_pd(Pf, "filter")
    _check_pd(Ps, "smoother")
    sl = slice(c["npad"], c["npad"] + c["th"].size)
    xf, Pf, xs, Ps = xf[..., sl, :], Pf[..., sl, :, :], xs[..., sl, :], Ps[..., sl, :, :]
    inv = np.argsort(c["order"])
    prior = c["prior"]
    td = np.rad2deg(c["th"]) if theta_deg is None else np.asarray(theta_deg, float)

    def est(x, P, name):
        p = x[..., inv, 0] * P_SCALE + prior
        s = np.sqrt(P[..., inv, 0, 0]) * P_SCALE
        return PressureEstimate(td, p, s, np.ones(p.shape, bool), name, {"r": c["r"], "impl": impl})

    return KalmanPressure(est(xf, Pf, "kalman"), est(xs, Ps, "rts"), Pf[..., inv, :, :], Ps[..., inv, :, :],
                          c["r"], c["q"], impl)


def estimate_from_separation(sep, method: str = "rts", use_prior: bool = True, impl: str = "numpy",
                             mask_deg: float = MASK_DEG, open_factor: float = 1.0) -> PressureEstimate:
    """Pressure estimate [Pa] of a :class:`vsensor.estimators.separation.SeparatedTorque` by ``method``:
    ``"inverse"`` (:func:`inverse_crank_slider`), ``"kalman"`` (filter) or ``"rts"``
    (smoother). ``use_prior`` lets the Kalman state deviate from the separation's
    transducer-free model pressure (else from p0). R is tuned on the gas exchange
    against the model (= manifold) pressure, q from the model's pressure-rise rate;
    ``open_factor`` scales q during gas exchange (:func:`process_noise_profile`; 1 = the
    thesis-like constant q).

    Parameters
    ----------
    sep : vsensor.estimators.separation.SeparatedTorque
        The separation of one cylinder (gas torque [N m], own angle [rad], model pressure
        [Pa], and the engine in ``info["spec"]``).
    method : {"rts", "kalman", "inverse"}
        The estimator.
    use_prior : bool
        Kalman methods: deviate from the separation's model pressure (else from p0).
    impl : {"numpy", "filterpy"}
        Kalman implementation (same numbers).
    mask_deg : float
        ``"inverse"``: half-width [deg] of the dead-centre masks.
    open_factor : float
        Kalman methods: factor [-] on q during gas exchange.

    Returns
    -------
    PressureEstimate
        Pressure [Pa] with 1-σ [Pa]; ``info`` holds the cylinder, the separation's
        assumption of the other cylinders and R [N² m²].

    Raises
    ------
    vsensor.errors.VsensorError
        An unknown ``method``, or a separation without its engine.
    """
    th_i = sep.theta_i
    r = measurement_noise(sep.t_gas, th_i, _spec_of(sep), p_ref=sep.p_model)
    if method == "inverse":
        e = inverse_crank_slider(sep.t_gas, th_i, _spec_of(sep), mask_deg=mask_deg, sigma_torque=math.sqrt(r),
                                 theta_deg=sep.theta_deg)
    elif method in ("kalman", "rts"):
        prior = sep.p_model if use_prior else None
        q = process_noise(sep.p_model, th_i)
        q_arr = process_noise_profile(th_i, q, open_factor) if open_factor != 1.0 else q
        kp = kalman_pressure(sep.t_gas, th_i, _spec_of(sep), r=r, q=q_arr, p_prior=prior, impl=impl,
                             theta_deg=sep.theta_deg)
        e = kp.filtered if method == "kalman" else kp.smoothed
        e.info.update({"q": q, "open_factor": open_factor, "prior": "model" if use_prior else "p0"})
    else:
        raise VsensorError(f"unknown method {method!r}: one of {', '.join(METHODS)}")
    e.info.update({"cylinder": sep.cylinder, "others": sep.others, "r": r})
    return e


def _spec_of(sep):
    spec = sep.info.get("spec")
    if spec is None:
        raise VsensorError("the separation result carries no engine spec (info['spec'])")
    return spec
