"""Self-calibration of a crank wheel's tooth angles from its own edge times (beyond the thesis).

A production wheel's teeth are not where the drawing puts them: pitch errors of a few
hundredths of a degree, a run-out, and the edges beside the synchronisation gap displaced
by up to half a pitch. Each such error is fixed to its tooth, so it repeats every
revolution, at every speed and load, while the crankshaft's real motion is smooth in
angle and its pattern changes with the working point. :func:`learn_tooth_offsets` separates
the two with no reference encoder, from one or more records of the same wheel (fired at
any speed, a run-down, a motored stretch).

Each edge's angle deviation from the record's smooth motion (a drift spline of time over
angle) is averaged per tooth position, separately over even and odd revolutions. A
tooth error repeats every revolution, so it sits at integer crank orders only; the engine
cycle lasts two revolutions, so its motion fills the half orders as well. The half
difference of the two averages therefore holds engine motion alone and measures, order by
order, how much of it sits beside each integer order of the mean; the tooth content of an
order is the records' inverse-variance weighted mean, shrunk by that variance (a Wiener
estimate). At the *balanced* orders (:func:`balanced_orders`) every cylinder's torque adds
up and the engine's motion is far larger than beside them: those orders up to
``max_physical_order`` are never attributed to the teeth.

What the data cannot tell is said, not guessed: the tooth pattern's mean (a
synchronisation offset), its balanced orders and every order swamped by the engine's
motion are not identified and set to zero (``unidentified_orders``); each tooth's 1-σ
comes from the same variances; records at several working points make more orders
identifiable (a cylinder imbalance moves with the working point, the teeth do not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline
from scipy.linalg import lstsq

from vsensor.errors import DataError, VsensorError
from vsensor.signals.wheel import Wheel, edge_angles_from_times, repair_edges, wheel_from_meta

__all__ = [
    "ToothCalibration",
    "balanced_orders",
    "unidentified_order_amplitude",
    "learn_tooth_offsets",
    "learn_wheel_from_benches",
]


@dataclass
class ToothCalibration:
    """The result of :func:`learn_tooth_offsets`.

    Attributes
    ----------
    wheel : vsensor.signals.wheel.Wheel
        The wheel with ``tooth_offsets_deg`` set to the learned offsets.
    offsets_deg : ndarray, shape (positions_per_rev,)
        Learned angle error of each tooth position [deg] (index 0 = the first edge after
        the gap); 0 at missing teeth. Zero mean and no content at ``unidentified_orders``.
    sigma_deg : ndarray, shape (positions_per_rev,)
        1-σ of each offset [deg] (from the engine motion beside each order and the
        averaging noise; 0 at missing teeth).
    unidentified_orders : tuple of int
        Integer crank orders [per revolution] whose content the data cannot separate from
        the engine's own motion (0, the mean, and the balanced orders up to
        ``max_physical_order``).
    records : list of dict
        Per record: ``edges`` (count), ``rpm_min`` / ``rpm_max`` [1/min] and
        ``deviation_rms_deg`` [deg], the rms angle deviation from the smooth motion.
    quality : list of dict
        Quality flags ``{"flag", "detail"}``: ``single_record`` (the engine's motion beside
        each order judged from one record only), ``poorly_determined`` (fewer than half of the
        orders stand out of the engine's motion).
    """

    wheel: Wheel
    offsets_deg: np.ndarray
    sigma_deg: np.ndarray
    unidentified_orders: tuple
    records: list = field(default_factory=list)
    quality: list = field(default_factory=list)


def balanced_orders(tdc_deg, max_order: float, tol: float = 1e-6) -> tuple[int, ...]:
    """Integer crank orders at which identical cylinders' torques add up.

    A torque pattern repeated by every cylinder at its own firing TDC has crank-order
    content at order ``o`` proportional to the magnitude of Σ_i exp(j·o·θ_i) (θ_i the firing TDCs); for an
    even-firing inline six that is every multiple of 3, for a single cylinder every order.
    At the other integer orders only differences between cylinders excite the shaft.

    Parameters
    ----------
    tdc_deg : sequence of float
        Firing-TDC angle of each cylinder [deg, 0–720].
    max_order : float
        Highest order considered [per revolution].
    tol : float
        Relative magnitude of the sum below which an order counts as cancelled [-].

    Returns
    -------
    tuple of int
        The balanced integer orders 1 … ``max_order`` [per revolution].
    """
    th = np.radians(np.asarray(tdc_deg, float))
    out = []
    for o in range(1, int(math.floor(max_order)) + 1):
        if abs(np.exp(1j * o * th).sum()) > tol * th.size:
            out.append(o)
    return tuple(out)


def unidentified_order_amplitude(cal: "ToothCalibration") -> float:
    """How large the tooth pattern probably is at each order the data could not identify [deg].

    A wheel's tooth errors (pitch errors, run-out, the displaced edges beside the gap) spread
    over every integer crank order alike, so the rms amplitude of the learned pattern over
    the orders it *did* identify is the expected amplitude at each of its
    ``unidentified_orders`` too — the part of the tooth errors left in the speed there. The
    combustion fit widens the 1-σ of those speed harmonics by it
    (:func:`vsensor.estimators.combustion.measure`).

    Parameters
    ----------
    cal : ToothCalibration
        A learned wheel (:func:`learn_tooth_offsets`).

    Returns
    -------
    float
        Rms amplitude [deg] of one order's sinusoid, ε(θ) = A cos(kθ + φ), over the identified
        orders; 0 where every order but the mean was identified or none was.
    """
    unknown = {int(o) for o in cal.unidentified_orders if int(o) > 0}
    w = cal.wheel
    n = w.positions_per_rev
    present = np.arange(n - w.missing)
    q, orders = _order_basis(n, present, set(unknown))
    if not unknown or q.shape[1] == 0:
        return 0.0
    coef = q.T @ np.asarray(cal.offsets_deg, float)[present]
    # an order's two columns hold A²·N/2 of the pattern's energy (A its amplitude)
    k = np.unique(orders)
    energy = np.array([np.sum(coef[orders == o] ** 2) for o in k])
    return float(np.sqrt(2.0 * np.mean(energy) / present.size))


def _drift_basis(phi: np.ndarray, knot_rad: float) -> np.ndarray:
    """Cubic B-spline design matrix in crank angle ``phi`` [rad], knots every ``knot_rad``:
    a record's slow speed drift."""
    lo, hi = float(phi[0]), float(phi[-1])
    n_int = max(1, int(math.ceil((hi - lo) / knot_rad)))
    knots = np.concatenate([[lo] * 3, np.linspace(lo, hi, n_int + 1), [hi] * 3])
    return BSpline.design_matrix(np.clip(phi, lo, hi), knots, 3).toarray()


def _order_basis(n_pos: int, present: np.ndarray, excluded) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal basis of the tooth patterns the data can identify, in order of frequency.

    The cos/sin columns of every integer crank order over the present tooth positions are
    orthogonalised in turn (QR) after the constant and the ``excluded`` orders, so each
    column is the part of its order not already carried by lower ones (on a wheel with a
    gap the orders are not orthogonal by themselves). Returns ``(Q, order of each column)``;
    ``Q`` has shape (present positions, m) and orthonormal columns."""
    alpha = 2 * np.pi * present / n_pos
    head = [np.ones(present.size)]
    for o in sorted(excluded):
        head += [np.cos(o * alpha), np.sin(o * alpha)]
    cols, orders = [], []
    for o in range(1, n_pos // 2 + 1):
        if o in excluded:
            continue
        for f in (np.cos, np.sin):
            cols.append(f(o * alpha))
            orders.append(o)
    basis, kept = [], []
    for j, c in enumerate(head + cols):  # Gram-Schmidt (twice, for accuracy) in frequency order
        v = np.asarray(c, float) / math.sqrt(present.size)
        for _ in range(2):
            for b in basis:
                v = v - (b @ v) * b
        nv = np.linalg.norm(v)
        if nv > 1e-6:
            basis.append(v / nv)
            kept.append(j)
    nh = len(head)
    q = np.column_stack(basis)
    sel = np.asarray(kept) >= nh
    return q[:, sel], np.asarray(orders)[np.asarray(kept)[sel] - nh]


def _record_patterns(t: np.ndarray, ang: np.ndarray, slots: np.ndarray, n_slots: int, knot_rad: float):
    """One record's angle-domain deviation averaged per tooth position and revolution parity.

    Returns ``(A, B, var, rpm_min, rpm_max, rms)``: the mean angle deviation [rad] at each
    tooth position in even and odd revolutions, the per-position variance of one
    revolution's value [rad²] divided by the revolutions averaged, and the speed range."""
    F = _drift_basis(ang, knot_rad)
    coef, *_ = lstsq(F, t - t[0])
    smooth = F @ coef
    dtdphi = np.gradient(smooth, ang)
    eps = (t - t[0] - smooth) / dtdphi  # angle deviation of each edge from the smooth motion [rad]
    rev = np.floor((ang - ang[0]) / (2 * np.pi) + 1e-9).astype(int)
    par = rev % 2
    A = np.zeros(n_slots)
    B = np.zeros(n_slots)
    var = np.zeros(n_slots)
    for p, out in ((0, A), (1, B)):
        sel = par == p
        n = np.bincount(slots[sel], minlength=n_slots)
        s1 = np.bincount(slots[sel], weights=eps[sel], minlength=n_slots)
        s2 = np.bincount(slots[sel], weights=eps[sel] ** 2, minlength=n_slots)
        mean = s1 / np.maximum(n, 1)
        out[:] = mean
        var += (s2 / np.maximum(n, 1) - mean ** 2) / np.maximum(n - 1, 1)
    rpm = 30.0 / np.pi / dtdphi
    return A, B, 0.25 * var, float(rpm.min()), float(rpm.max()), float(np.sqrt(np.mean(eps ** 2)))


def learn_tooth_offsets(edge_records, wheel: Wheel, tdc_deg, max_physical_order: float | None = None,
                        drift_knot_deg: float = 2880.0, file: str = "bench",
                        channel: str | None = None) -> ToothCalibration:
    """Learn a wheel's tooth-angle errors from its own edge times, with no reference encoder.

    Each record's edge times are turned into angle deviations from its smooth motion
    (a drift spline), averaged per tooth position separately over even and odd
    revolutions (A, B). Their mean (A+B)/2 holds the teeth plus the engine's motion at
    integer crank orders; their half difference (A−B)/2 holds the engine's motion at half
    orders only and so measures, order by order, how much engine motion sits beside each
    integer order. Per integer order the tooth content is the records' inverse-variance
    weighted mean, shrunk towards zero by its variance (a Wiener estimate); an order whose
    variance exceeds its power is not identified. Balanced orders (:func:`balanced_orders`)
    up to ``max_physical_order`` carry the cylinders' common torques and are never
    attributed to the teeth.

    Parameters
    ----------
    edge_records : sequence of ndarray
        One or more records of edge time stamps [s] of the same wheel (sensor faults are
        repaired by :func:`vsensor.signals.wheel.repair_edges` first). Records at several
        speeds and loads, run-downs and motored stretches all help.
    wheel : vsensor.signals.wheel.Wheel
        The wheel's nominal description (its own ``tooth_offsets_deg`` are ignored).
    tdc_deg : sequence of float
        The engine's firing-TDC angles [deg], for :func:`balanced_orders`.
    max_physical_order : float, optional
        Highest balanced integer order [per revolution] never attributed to the teeth;
        default four times the lowest balanced order (3–12 on an inline six), at least 2.
    drift_knot_deg : float
        Knot spacing of each record's slow-drift spline [deg of crank angle].
    file, channel : str, optional
        Names used in error messages.

    Returns
    -------
    ToothCalibration
        The learned offsets [deg] with their 1-σ, the wheel carrying them, the orders not
        identified, per-record figures and quality flags.

    Raises
    ------
    DataError
        A record shorter than four revolutions.
    """
    channel = channel or f"{wheel.name}_edge_times"
    nominal = wheel.with_offsets(None)
    n_pos = wheel.positions_per_rev
    present = np.arange(wheel.edges_per_rev)  # tooth positions with an edge (0 = after the gap)
    bal = balanced_orders(tdc_deg, n_pos // 2)
    if max_physical_order is None:
        max_physical_order = max(2.0, 4.0 * (bal[0] if bal else 1))
    excluded = {o for o in bal if o <= max_physical_order}
    basis, orders = _order_basis(n_pos, present, excluded)
    pinv = basis.T
    knot = math.radians(drift_knot_deg)
    num = np.zeros(orders.size)
    wsum = np.zeros(orders.size)
    records = []
    for i, raw in enumerate(edge_records):
        t, steps, _ = repair_edges(raw, nominal, file=file, channel=channel, retime_displaced=False)
        ang = edge_angles_from_times(t, nominal, first_edge_deg=0.0, file=file, channel=channel, steps=steps)
        if ang[-1] - ang[0] < 8 * np.pi:
            raise DataError(file, channel, f"record {i}: {math.degrees(ang[-1] - ang[0]):.0f} deg of crank "
                                           "angle; at least four revolutions are needed to learn the teeth")
        slots = nominal.slots(ang)
        A, B, var, rmin, rmax, rms = _record_patterns(t, ang, slots, present.size, knot)
        c = pinv @ (0.5 * (A + B))  # teeth + engine motion at integer orders
        d = pinv @ (0.5 * (A - B))  # engine motion at half orders only
        noise = pinv ** 2 @ var  # averaging noise of each coefficient [rad²]
        # engine motion beside each order: the half-order power of it and its neighbours
        power = np.array([np.mean(d[np.abs(orders - o) <= 1] ** 2) for o in orders])
        v = power + noise
        num += c / v
        wsum += 1.0 / v
        records.append({"edges": int(t.size), "rpm_min": rmin, "rpm_max": rmax,
                        "deviation_rms_deg": math.degrees(rms)})
    if not records:
        raise VsensorError("learn_tooth_offsets needs at least one edge record")
    est = num / wsum
    est_var = 1.0 / wsum
    # one coefficient per column: an order's power is the sum over its cos and sin columns
    order_pow = {o: float(np.sum(est[orders == o] ** 2)) for o in np.unique(orders)}
    order_var = {o: float(np.sum(est_var[orders == o])) for o in np.unique(orders)}
    unident = sorted({0} | excluded | {int(o) for o in order_pow if order_var[o] >= order_pow[o]})
    gain = np.array([0.0 if int(o) in unident else max(0.0, 1.0 - order_var[o] / order_pow[o])
                     for o in orders])
    coef = gain * est
    delta = basis @ coef
    cov = basis @ np.diag(gain ** 2 * est_var) @ basis.T
    offs = np.zeros(n_pos)
    sig = np.zeros(n_pos)
    offs[present] = np.degrees(delta)
    sig[present] = np.degrees(np.sqrt(np.clip(np.diag(cov), 0.0, None)))
    quality = []
    if len(records) == 1:
        quality.append({"flag": "single_record",
                        "detail": "one record: the engine's motion beside each order is judged from its "
                                  "half orders only; several working points make the teeth surer"})
    n_id = len({int(o) for o in orders} - set(unident))
    if n_id < 0.5 * len(set(orders.tolist())):
        quality.append({"flag": "poorly_determined",
                        "detail": f"only {n_id} of {len(set(orders.tolist()))} crank orders of the tooth "
                                  "pattern stand out of the engine's own motion"})
    return ToothCalibration(wheel=wheel.with_offsets(offs), offsets_deg=offs, sigma_deg=sig,
                            unidentified_orders=tuple(unident), records=records, quality=quality)


def learn_wheel_from_benches(benches, wheel: str = "inductive", **kwargs) -> ToothCalibration:
    """:func:`learn_tooth_offsets` on one wheel's edge channel of several bench recordings.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        Recordings of the same engine (the first one's wheel and TDCs are used).
    wheel : {"inductive", "optical"}
        Which edge channel to learn.
    **kwargs
        Passed on to :func:`learn_tooth_offsets` (``max_physical_order``, ``drift_knot_deg``).

    Returns
    -------
    ToothCalibration
        As :func:`learn_tooth_offsets`.
    """
    benches = list(benches)
    if not benches:
        raise VsensorError("learn_wheel_from_benches needs at least one bench recording")
    w = wheel_from_meta(wheel, benches[0].meta)
    recs = [getattr(b, f"{wheel}_edge_times") for b in benches]
    path = str(benches[0].meta.get("path", "bench")) if isinstance(benches[0].meta, dict) else "bench"
    return learn_tooth_offsets(recs, w, benches[0].spec.tdc_deg, file=path,
                               channel=f"{wheel}_edge_times", **kwargs)
