"""Per-cycle, per-cylinder indicated work from the crank-angle sensor alone (beyond the thesis).

The cycle-averaged estimators (:mod:`vsensor.estimators.pressure`, and any later parametric
combustion fit) give each cylinder's *mean* cycle. This module tracks every firing around
that mean with a linearised update, δA = C⁻¹ r:

1. **Firing segments.** The engine fires every 720°/n_cyl (120° for six cylinders). Firing f
   (cylinder k at its firing TDC θ_f = tdc_k + 720 j, cycle j of the record) owns the segment
   own angle [φ₀, φ₀ + 120°) (:data:`SEGMENT_START_DEG`, φ₀ = −10°: from just before the
   start of combustion).
2. **Segment work = rigid separation integrated over the segment.** The rigid separation,
   Eq. (5.3), gives Σ_i T_gas,i − T_loss = J(θ)θ̈ + ½J'(θ)θ̇² = d/dθ(½ J(θ) θ̇²). Its integral
   over a segment is therefore exactly the kinetic-energy change between the segment's
   ends, W_f = E(θ_f + φ₀ + 120°) − E(θ_f + φ₀), E = ½ J(θ) ω̄², with ω̄ the mean speed over a
   ±:data:`SPEED_WINDOW_DEG`/2 window around each boundary taken straight from the edge
   times (ω̄ = w / (t(θ_b + w/2) − t(θ_b − w/2)); the window averages out edge jitter and
   torsional ripple). Every boundary lies at the same phase of J(θ) and of the firing
   pattern, so the other cylinders' compression/expansion, the friction and the load add
   the same constant to every cylinder's segment: the *deviation* δW_f = W_f − W̄_k from
   the cylinder's mean segment work carries only the firing's own combustion variation
   (and a leakage from the previous firings, next step).
3. **Leakage.** A firing's extra work is released over its whole expansion stroke, longer
   than one segment: a fraction c₀ lands in its own segment, c₁ in the next firing's, c₂ in
   the one after. The fractions come from the combustion shape of the transducer-free
   pressure model (:class:`vsensor.models.pressure.PressureModel`: δW(φ) ∝ x_b (V_c/V)^κ
   dV/dφ), with the boundary windows applied. The firing sequence is recovered causally,
   δA_f = (δW_f − c₁ δA_{f−1} − c₂ δA_{f−2}) / c₀ — stable because c₀ > c₁ + c₂.
4. **Per-cycle IMEP** = the cycle-averaged fit's IMEP of the cylinder + δA_f / V_d. Any
   cycle-averaged estimate can provide the mean (:class:`PerCycleCalibration`): the
   Kalman/RTS pressure estimate today, a parametric combustion fit later. Its 1-σ:
   √(σ_mean² + σ_noise² + (g δA_f/V_d)²) with σ_noise the measured scatter of the firings'
   total-work residual (see :func:`per_cycle_from_edges`) and g = :data:`GAIN_UNCERTAINTY`
   the leakage model's relative uncertainty.

What this does **not** give per cycle: CA50 and the peak pressure. A ±1° shift of CA50
moves the work between the segments by far less than the segment work's noise, and the
speed window that removes the jitter also removes what would localise the combustion in
angle. The combustion timing per cycle needs a model-based fit of the speed harmonics per
firing (the combustion estimator, whose cycle-averaged fit this module is designed to take
as its mean; its per-firing Jacobian would replace the leakage fractions).

Units: s, rad, rad/s, J, Pa inside; degrees in names ending ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vsensor.conventions import CYCLE_DEG
from vsensor.errors import VsensorError
from vsensor.models.kinematics import cylinder_volume_derivative
from vsensor.models.pressure import PressureModel
from vsensor.models.torques import inertia
from vsensor.spec import EngineSpec

__all__ = [
    "SEGMENT_START_DEG",
    "SPEED_WINDOW_DEG",
    "GAIN_UNCERTAINTY",
    "PerCycleCalibration",
    "PerCycleResult",
    "FiringTable",
    "firing_order",
    "leakage_fractions",
    "boundary_energies",
    "segment_works",
    "calibrate",
    "per_cycle_from_works",
    "per_cycle_from_edges",
]

#: Start of a firing's segment, own angle [deg] (just before the start of combustion).
SEGMENT_START_DEG = -10.0
#: Width [deg] of the speed window around each segment boundary.
SPEED_WINDOW_DEG = 30.0
#: Relative 1-σ uncertainty of the leakage model's gain (assumed).
GAIN_UNCERTAINTY = 0.15


def firing_order(spec: EngineSpec) -> np.ndarray:
    """Cylinders (1-based) in firing order starting with the one whose TDC is first in
    0–720° (cylinder 1 at 0°). The TDCs must be equally spaced.

    Parameters
    ----------
    spec : EngineSpec
        The engine: firing TDC angles [deg].

    Returns
    -------
    ndarray of int, shape (n_cyl,)
        The cylinders in firing order (1, 5, 3, 6, 2, 4 for the inline six).

    Raises
    ------
    vsensor.errors.VsensorError
        The firing TDCs are not 720°/n_cyl apart.
    """
    tdc = np.mod(np.asarray(spec.tdc_deg, float), CYCLE_DEG)
    order = np.argsort(tdc)
    spacing = CYCLE_DEG / spec.n_cyl
    if not np.allclose(np.diff(tdc[order]), spacing, atol=1e-6):
        raise VsensorError("per-cycle segments need equally spaced firing TDCs")
    return order + 1


def leakage_fractions(spec: EngineSpec, start_deg: float = SEGMENT_START_DEG,
                      window_deg: float = SPEED_WINDOW_DEG, model: PressureModel = PressureModel(),
                      n: int = 3) -> np.ndarray:
    """Fractions c₀ … c_{n−1} of a firing's combustion work that land in its own segment and
    in the next ``n − 1`` firings' segments, from the model's combustion shape (unit
    amplitude) and the boundary speed windows (a boundary's energy is the mean over the
    window). They sum to ≤ 1 (the rest falls outside the ``n`` segments).

    Parameters
    ----------
    spec : EngineSpec
        The engine (geometry, number of cylinders).
    start_deg : float
        Start of a firing's segment [deg own angle] (default :data:`SEGMENT_START_DEG`).
    window_deg : float
        Width [deg] of the speed window around each boundary (default
        :data:`SPEED_WINDOW_DEG`).
    model : vsensor.models.pressure.PressureModel
        The single-zone model whose combustion shape distributes the work.
    n : int
        Number of fractions [-] (the own segment and the next ``n − 1``).

    Returns
    -------
    ndarray, shape (n,)
        c₀ … c_{n−1} [-].
    """
    seg = CYCLE_DEG / spec.n_cyl
    phi = np.arange(-360.0, 360.0, 0.25)
    _, shape = model.parts(np.deg2rad(phi), spec, 1.0, 1.0)
    dw = shape * cylinder_volume_derivative(np.deg2rad(phi), spec) * math.radians(0.25)  # J per Pa
    cum = np.concatenate([[0.0], np.cumsum(dw)])
    edges = np.concatenate([phi, [360.0]])
    total = cum[-1]

    def energy(b):  # boundary: mean of the cumulative work over the speed window
        a = np.linspace(b - window_deg / 2, b + window_deg / 2, 61)
        return float(np.mean(np.interp(a, edges, cum)))

    b = start_deg + seg * np.arange(n + 1)
    e = np.array([energy(x) for x in b])
    return np.diff(e) / total


def boundary_energies(edge_times, edge_angles, boundaries_rad, spec: EngineSpec,
                      window_deg: float = SPEED_WINDOW_DEG) -> np.ndarray:
    """E = ½ J(θ_b) ω̄² [J] at each boundary angle θ_b [rad], ω̄ the mean speed over
    θ_b ± window/2 from the edges (times [s], unwrapped angles [rad]; the time at an angle
    is interpolated linearly between edges). Boundaries whose window leaves the edges are NaN.

    Parameters
    ----------
    edge_times : ndarray, shape (E,)
        Edge times [s] of one crank-angle wheel.
    edge_angles : ndarray, shape (E,)
        The edges' unwrapped engine crank angles [rad]
        (:func:`vsensor.signals.wheel.edge_angles_from_times`).
    boundaries_rad : ndarray, shape (B,)
        Boundary angles θ_b [rad] (unwrapped engine angle).
    spec : EngineSpec
        The engine (crank-angle dependent inertia J(θ), :func:`vsensor.models.torques.inertia`).
    window_deg : float
        Width [deg] of the speed window around each boundary.

    Returns
    -------
    ndarray, shape (B,)
        Kinetic energy E [J] at each boundary (NaN outside the record).
    """
    t = np.asarray(edge_times, float)
    a = np.asarray(edge_angles, float)
    b = np.asarray(boundaries_rad, float)
    h = 0.5 * math.radians(window_deg)
    ok = (b - h >= a[0] - 1e-12) & (b + h <= a[-1] + 1e-12)
    t_lo = np.interp(b - h, a, t)
    t_hi = np.interp(b + h, a, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = (2.0 * h) / (t_hi - t_lo)
    e = 0.5 * inertia(b, spec) * w**2
    return np.where(ok, e, np.nan)


def segment_works(edge_times, edge_angles, spec: EngineSpec, start_deg: float = SEGMENT_START_DEG,
                  window_deg: float = SPEED_WINDOW_DEG):
    """Every complete firing segment of a record: ``(cylinders (F,), cycles (F,), works (F,) [J],
    boundary angles (F + 1,) [rad])``, in firing order. Firing f of cylinder k in cycle j has
    its TDC at tdc_k + 720 j [deg]; its work is the kinetic-energy change over the segment
    (the rigid separation's integral, module docstring).

    Parameters
    ----------
    edge_times : ndarray, shape (E,)
        Edge times [s] of one crank-angle wheel.
    edge_angles : ndarray, shape (E,)
        The edges' unwrapped engine crank angles [rad]
        (:func:`vsensor.signals.wheel.edge_angles_from_times`).
    spec : EngineSpec
        The engine (firing TDCs, inertia).
    start_deg : float
        Start of a firing's segment [deg own angle] (default :data:`SEGMENT_START_DEG`).
    window_deg : float
        Width [deg] of the speed window around each boundary (default
        :data:`SPEED_WINDOW_DEG`).

    Returns
    -------
    cylinders : ndarray of int, shape (F,)
        The cylinder (1-based) of each firing.
    cycles : ndarray of int, shape (F,)
        The engine cycle j of each firing (its TDC at tdc_k + 720 j deg).
    works : ndarray, shape (F,)
        Segment work W_f [J].
    boundaries : ndarray, shape (F + 1,)
        The segment boundaries [rad] (unwrapped engine angle).

    Raises
    ------
    vsensor.errors.VsensorError
        The record holds no complete firing segment.
    """
    a = np.asarray(edge_angles, float)
    seg = CYCLE_DEG / spec.n_cyl
    order = firing_order(spec)
    tdc0 = float(np.mod(spec.tdc_deg[order[0] - 1], CYCLE_DEG))
    h = window_deg / 2
    lo, hi = math.degrees(a[0]) + h, math.degrees(a[-1]) - h
    i0 = math.ceil((lo - tdc0 - start_deg) / seg - 1e-9)
    i1 = math.floor((hi - tdc0 - start_deg) / seg + 1e-9)  # last boundary index
    if i1 - i0 < 1:
        raise VsensorError("record too short: no complete firing segment")
    idx = np.arange(i0, i1 + 1)
    bnd_deg = tdc0 + start_deg + seg * idx
    e = boundary_energies(edge_times, a, np.deg2rad(bnd_deg), spec, window_deg)
    fi = idx[:-1]
    cyl = order[np.mod(fi, spec.n_cyl)]
    cycles = np.floor_divide(fi, spec.n_cyl)
    return cyl, cycles, np.diff(e), np.deg2rad(bnd_deg)


@dataclass
class PerCycleCalibration:
    """The cycle-averaged reference a per-cycle update linearises around (:func:`calibrate`).

    Attributes
    ----------
    mean_imep_pa : dict of int to float
        {cylinder: net IMEP [Pa]} of a cycle-averaged fit (any estimator).
    mean_work : dict of int to float
        {cylinder: mean segment work [J]}.
    leakage : tuple of float
        (c₀, c₁, c₂) [-], :func:`leakage_fractions`.
    noise_pa : float
        The per-firing noise floor [Pa].
    sigma_mean_pa : dict of int to float
        {cylinder: 1-σ of ``mean_imep_pa`` [Pa]}.
    start_deg : float
        Start of a firing's segment [deg own angle].
    window_deg : float
        Width [deg] of the boundary speed windows.
    source : str
        What gave the mean (e.g. the estimator's name).
    """

    mean_imep_pa: dict
    mean_work: dict
    leakage: tuple
    noise_pa: float = 0.0
    sigma_mean_pa: dict = field(default_factory=dict)
    start_deg: float = SEGMENT_START_DEG
    window_deg: float = SPEED_WINDOW_DEG
    source: str = "unspecified"

    def to_dict(self) -> dict:
        """The calibration as a JSON-ready dict.

        Returns
        -------
        dict
            ``mean_imep_pa`` and ``sigma_mean_pa`` {str(cylinder): Pa}, ``mean_work_j``
            {str(cylinder): J}, ``leakage`` [-], ``noise_pa`` [Pa], ``start_deg`` and
            ``window_deg`` [deg], ``source``.
        """
        return {"mean_imep_pa": {str(k): float(v) for k, v in self.mean_imep_pa.items()},
                "mean_work_j": {str(k): float(v) for k, v in self.mean_work.items()},
                "sigma_mean_pa": {str(k): float(v) for k, v in self.sigma_mean_pa.items()},
                "leakage": [float(x) for x in self.leakage], "noise_pa": float(self.noise_pa),
                "start_deg": self.start_deg, "window_deg": self.window_deg, "source": self.source}


class FiringTable:
    """Per-cylinder views of per-firing arrays ``cylinder``, ``cycle``, ``imep_pa`` [Pa] and
    ``sigma_pa`` [Pa] (shared by the per-cycle results of both paths: :class:`PerCycleResult`
    and :class:`vsensor.estimators.cyclefit.FlatPerCycle`)."""

    def table(self, cylinder: int):
        """The firings of one cylinder.

        Parameters
        ----------
        cylinder : int
            The cylinder (1-based).

        Returns
        -------
        cycles : ndarray of int
            The engine cycles of its firings.
        imep_pa : ndarray
            Their net IMEP [Pa].
        sigma_pa : ndarray
            Its 1-σ [Pa].
        """
        m = self.cylinder == cylinder
        return self.cycle[m], self.imep_pa[m], self.sigma_pa[m]

    def cov(self) -> dict:
        """Coefficient of variation of IMEP per cylinder [-] (std / mean over its firings).

        Returns
        -------
        dict of int to float
            {cylinder: CoV [-]} (sample standard deviation; NaN with a single firing).
        """
        out = {}
        for c in np.unique(self.cylinder):
            v = self.imep_pa[self.cylinder == c]
            out[int(c)] = float(np.std(v, ddof=1) / np.mean(v)) if v.size > 1 else float("nan")
        return out


@dataclass
class PerCycleResult(FiringTable):
    """Per-firing results, one entry per complete firing segment, in firing order.

    Attributes
    ----------
    cylinder : ndarray of int, shape (F,)
        The firing's cylinder (1-based).
    cycle : ndarray of int, shape (F,)
        The firing's engine cycle (its TDC at tdc + 720·cycle deg).
    work : ndarray, shape (F,)
        Segment work [J].
    imep_pa : ndarray, shape (F,)
        Per-cycle net IMEP [Pa].
    sigma_pa : ndarray, shape (F,)
        Its 1-σ [Pa].
    end_angle_deg : ndarray, shape (F,)
        Engine angle [deg] at which the firing's result is available (last boundary +
        window/2).
    calibration : PerCycleCalibration
        The reference used.
    """

    cylinder: np.ndarray
    cycle: np.ndarray
    work: np.ndarray
    imep_pa: np.ndarray
    sigma_pa: np.ndarray
    end_angle_deg: np.ndarray
    calibration: PerCycleCalibration



def calibrate(cylinders, works, mean_imep_pa: dict, spec: EngineSpec, sigma_mean_pa: dict | None = None,
              start_deg: float = SEGMENT_START_DEG, window_deg: float = SPEED_WINDOW_DEG,
              source: str = "unspecified") -> PerCycleCalibration:
    """A :class:`PerCycleCalibration` from a record's segment works (their mean per cylinder)
    and a cycle-averaged fit's IMEP per cylinder. The noise floor is the robust scatter
    (1.4826 · MAD) of the firing-to-firing change of the total work of n_cyl consecutive
    segments (one cycle), which combustion barely moves, divided by √2 n_cyl and V_d.

    Parameters
    ----------
    cylinders : ndarray of int, shape (F,)
        Each firing's cylinder (1-based), in firing order (:func:`segment_works`).
    works : ndarray, shape (F,)
        Each firing's segment work [J].
    mean_imep_pa : dict of int to float
        {cylinder: net IMEP [Pa]} of the cycle-averaged fit.
    spec : EngineSpec
        The engine (displacement per cylinder V_d [m³]).
    sigma_mean_pa : dict of int to float, optional
        {cylinder: 1-σ [Pa]} of ``mean_imep_pa``; default none (0).
    start_deg : float
        Start of a firing's segment [deg own angle] (default :data:`SEGMENT_START_DEG`).
    window_deg : float
        Width [deg] of the speed window around each boundary (default
        :data:`SPEED_WINDOW_DEG`).
    source : str
        What gave the mean (recorded in the calibration).

    Returns
    -------
    PerCycleCalibration
        Mean segment works [J], the mean IMEPs [Pa], the noise floor [Pa], the leakage
        fractions [-].
    """
    cyl = np.asarray(cylinders)
    w = np.asarray(works, float)
    mean_work = {int(c): float(np.mean(w[cyl == c])) for c in np.unique(cyl)}
    n = spec.n_cyl
    noise = 0.0
    if w.size >= 2 * n + 2:
        tot = np.convolve(w, np.ones(n), mode="valid")
        d = np.diff(tot[::n])
        if d.size >= 3:
            noise = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / (math.sqrt(2.0) * n)
    c = tuple(float(x) for x in leakage_fractions(spec, start_deg, window_deg))
    return PerCycleCalibration(mean_imep_pa={int(k): float(v) for k, v in mean_imep_pa.items()},
                               mean_work=mean_work, leakage=c,
                               noise_pa=noise / spec.displacement_per_cylinder,
                               sigma_mean_pa={int(k): float(v) for k, v in (sigma_mean_pa or {}).items()},
                               start_deg=start_deg, window_deg=window_deg, source=source)


def per_cycle_from_works(cylinders, cycles, works, cal: PerCycleCalibration, spec: EngineSpec,
                         state=None, end_angle_deg=None):
    """The linearised per-firing update δA = C⁻¹ r (module docstring) on a firing sequence.

    Parameters
    ----------
    cylinders : ndarray of int, shape (F,)
        Each firing's cylinder (1-based), in firing order.
    cycles : ndarray of int, shape (F,)
        Each firing's engine cycle (not used by the update; kept for the callers'
        symmetry with :func:`segment_works`).
    works : ndarray, shape (F,)
        Each firing's segment work [J].
    cal : PerCycleCalibration
        The cycle-averaged reference.
    spec : EngineSpec
        The engine (displacement per cylinder V_d [m³]).
    state : tuple of float, optional
        δA [J] of the two previous firings, oldest first, to continue a sequence (the
        streaming path); default a fresh start (0, 0).
    end_angle_deg : ndarray, optional
        Not used (accepted for the callers' convenience).

    Returns
    -------
    imep_pa : ndarray, shape (F,)
        Per-firing net IMEP [Pa].
    sigma_pa : ndarray, shape (F,)
        Its 1-σ [Pa].
    new_state : tuple of float
        δA [J] of the last two firings, to pass as ``state`` with the next firings.
    """
    cyl = np.asarray(cylinders, int)
    w = np.asarray(works, float)
    c0, c1, c2 = cal.leakage[:3]
    mw = np.array([cal.mean_work.get(int(c), np.nan) for c in cyl])
    mi = np.array([cal.mean_imep_pa.get(int(c), np.nan) for c in cyl])
    sm = np.array([cal.sigma_mean_pa.get(int(c), 0.0) for c in cyl])
    r = w - mw
    prev2, prev1 = (0.0, 0.0) if state is None else state
    da = np.empty_like(r)
    for i in range(r.size):  # causal two-tap recursion (cheap: one per firing)
        x = (r[i] - c1 * prev1 - c2 * prev2) / c0
        da[i] = x
        prev2, prev1 = prev1, x
    vd = spec.displacement_per_cylinder
    dimep = da / vd
    imep_pa = mi + dimep
    sigma = np.sqrt(sm**2 + cal.noise_pa**2 + (GAIN_UNCERTAINTY * dimep) ** 2)
    return imep_pa, sigma, (prev2, prev1)


def per_cycle_from_edges(edge_times, edge_angles, spec: EngineSpec, mean_imep_pa: dict | None = None,
                         calibration: PerCycleCalibration | None = None, sigma_mean_pa: dict | None = None,
                         start_deg: float = SEGMENT_START_DEG, window_deg: float = SPEED_WINDOW_DEG,
                         source: str = "unspecified") -> PerCycleResult:
    """Per-firing IMEP of every cylinder from the edges of one crank-angle wheel (times [s],
    unwrapped angles [rad], :func:`vsensor.signals.wheel.edge_angles_from_times`).

    Either a ready ``calibration`` (e.g. from an earlier record, or the streaming path's)
    or the cycle-averaged fit's ``mean_imep_pa`` {cylinder: Pa} (and ``sigma_mean_pa``), in
    which case the calibration is made from this record (:func:`calibrate`).

    Parameters
    ----------
    edge_times : ndarray, shape (E,)
        Edge times [s] of one crank-angle wheel.
    edge_angles : ndarray, shape (E,)
        The edges' unwrapped engine crank angles [rad]
        (:func:`vsensor.signals.wheel.edge_angles_from_times`).
    spec : EngineSpec
        The engine (geometry, inertia, firing TDCs).
    mean_imep_pa : dict of int to float, optional
        {cylinder: net IMEP [Pa]} of a cycle-averaged fit (needed without ``calibration``).
    calibration : PerCycleCalibration, optional
        A ready calibration; its segment definition overrides ``start_deg`` and
        ``window_deg``.
    sigma_mean_pa : dict of int to float, optional
        {cylinder: 1-σ [Pa]} of ``mean_imep_pa``.
    start_deg : float
        Start of a firing's segment [deg own angle] (default :data:`SEGMENT_START_DEG`).
    window_deg : float
        Width [deg] of the speed window around each boundary (default
        :data:`SPEED_WINDOW_DEG`).
    source : str
        What gave the mean (recorded in a new calibration).

    Returns
    -------
    PerCycleResult
        Every complete firing's segment work [J], net IMEP [Pa] with 1-σ [Pa] and the angle
        [deg] its result is available at.

    Raises
    ------
    vsensor.errors.VsensorError
        Neither ``calibration`` nor ``mean_imep_pa`` is given, or the record is too short.
    """
    cyl, cyc, w, bnd = segment_works(edge_times, edge_angles, spec,
                                     calibration.start_deg if calibration else start_deg,
                                     calibration.window_deg if calibration else window_deg)
    if calibration is None:
        if mean_imep_pa is None:
            raise VsensorError("per_cycle_from_edges needs mean_imep_pa (a cycle-averaged fit) or a calibration")
        calibration = calibrate(cyl, w, mean_imep_pa, spec, sigma_mean_pa, start_deg, window_deg, source)
    imep_pa, sigma, _ = per_cycle_from_works(cyl, cyc, w, calibration, spec)
    end = np.degrees(bnd[1:]) + calibration.window_deg / 2
    return PerCycleResult(cyl, cyc, w, imep_pa, sigma, end, calibration)
