"""Misfire and cylinder-imbalance detection from the crank signal alone (beyond the thesis).

Input: the per-firing IMEP of :mod:`vsensor.estimators.percycle` (itself from the edge times
only; the cycle-averaged mean it is built around cancels out of both rules).

**Misfire rule.** For every firing f of cylinder k in cycle j, its deviation from the engine
median of that cycle, d_f = IMEP_f − median_j (median over the cylinders' firings of cycle
j). The scatter σ is the robust standard deviation (1.4826 · MAD) of all deviations of the
record. Firing f is a misfire when d_f < −max(:data:`MISFIRE_SIGMAS` · σ (4),
:data:`MISFIRE_FRACTION` · median_j) (0.4): it lost more than 40 % the cycle's typical indicated
work *and* lies far outside the cycle-to-cycle scatter. (A misfire loses all its combustion
work: IMEP drops to about minus the pumping work.)

**Imbalance rule.** Each cylinder's level is the median of its per-cycle IMEP (robust to
misfires); its deviation is level_k / median over the cylinders − 1. A cylinder is
imbalanced when abs(deviation) > :data:`IMBALANCE_THRESHOLD` (7 %: a ±10 % fuel imbalance
moves the IMEP by about ±10 %, the engine's own cylinder-to-cylinder spread is ~3 %).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MISFIRE_SIGMAS", "MISFIRE_FRACTION", "IMBALANCE_THRESHOLD", "detect_misfires",
           "detect_imbalance"]

#: A misfire lies this many robust standard deviations below the cycle's engine median.
MISFIRE_SIGMAS = 4.0
#: … and below the median by at least this fraction of the median.
MISFIRE_FRACTION = 0.4
#: Relative deviation of a cylinder's median IMEP from the engine median that flags imbalance.
IMBALANCE_THRESHOLD = 0.07


def _robust_std(x) -> float:
    x = np.asarray(x, float)
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else float("nan")


def detect_misfires(res, sigmas: float = MISFIRE_SIGMAS, fraction: float = MISFIRE_FRACTION) -> dict:
    """Misfires of a per-cycle result (misfire rule in the module docstring).

    Parameters
    ----------
    res : vsensor.estimators.percycle.PerCycleResult or vsensor.estimators.cyclefit.FlatPerCycle
        Per-firing results: ``cylinder`` (F,) 1-based, ``cycle`` (F,) and the per-firing net
        IMEP ``imep_pa`` (F,) [Pa].
    sigmas : float
        A misfire lies more than this many robust standard deviations [-] below the
        cycle's engine median (default :data:`MISFIRE_SIGMAS`).
    fraction : float
        … and more than this fraction [-] of the median below it (default
        :data:`MISFIRE_FRACTION`).

    Returns
    -------
    dict
        ``"events"`` the misfires as ``[(cylinder, cycle), …]``; per firing (F,):
        ``"flag"`` (bool, True for a misfire), ``"deviation_pa"`` d_f [Pa], ``"median_pa"``
        the cycle's engine median [Pa], ``"threshold_pa"`` the threshold [Pa] d_f must fall
        below; ``"sigma_pa"`` the record's robust scatter σ [Pa].
    """
    cyc = np.asarray(res.cycle)
    v = np.asarray(res.imep_pa, float)
    med = np.empty_like(v)
    uniq, inv, count = np.unique(cyc, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    if count.size:  # the cycles with the most firings as one median per row, the others one by one
        sv = v[np.argsort(inv, kind="stable")]  # grouped by cycle, each in its own order
        start = np.concatenate([[0], np.cumsum(count)[:-1]])
        med_c = np.empty(uniq.size)
        k = int(count.max())
        full = np.flatnonzero(count == k)
        med_c[full] = np.median(sv[start[full, None] + np.arange(k)], axis=1)
        for j in np.flatnonzero(count != k):
            med_c[j] = np.median(sv[start[j]:start[j] + count[j]])
        med[:] = med_c[inv]
    d = v - med
    s = _robust_std(d)
    thr = np.maximum(sigmas * s, fraction * np.abs(med))
    flag = d < -thr
    events = [(int(c), int(j)) for c, j in zip(np.asarray(res.cylinder)[flag], cyc[flag])]
    return {"events": events, "flag": flag, "deviation_pa": d, "median_pa": med, "sigma_pa": s,
            "threshold_pa": thr}


def detect_imbalance(res, threshold: float = IMBALANCE_THRESHOLD) -> dict:
    """Cylinder imbalance of a per-cycle result (imbalance rule in the module docstring).

    Parameters
    ----------
    res : vsensor.estimators.percycle.PerCycleResult or vsensor.estimators.cyclefit.FlatPerCycle
        Per-firing results: ``cylinder`` (F,) 1-based and the per-firing net IMEP
        ``imep_pa`` (F,) [Pa].
    threshold : float
        Relative deviation [-] of a cylinder's median IMEP from the engine median that
        flags it (default :data:`IMBALANCE_THRESHOLD`).

    Returns
    -------
    dict
        ``"level_pa"`` {cylinder: median IMEP [Pa]}; ``"deviation"`` {cylinder: relative
        deviation [-]}; ``"cylinders"`` the flagged cylinders (list of int);
        ``"threshold"`` the threshold used [-].
    """
    cyl = np.asarray(res.cylinder)
    v = np.asarray(res.imep_pa, float)
    level = {int(c): float(np.median(v[cyl == c])) for c in np.unique(cyl)}
    ref = float(np.median(list(level.values())))
    dev = {c: (x / ref - 1.0) if ref else float("nan") for c, x in level.items()}
    return {"level_pa": level, "deviation": dev, "threshold": threshold,
            "cylinders": [c for c, x in dev.items() if abs(x) > threshold]}
