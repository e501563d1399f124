"""The thesis's own numbers beside ours: the reference values of Tables 5.1–5.7 and their comparison.

:data:`THESIS_TABLES` holds Gustafsson's (2015, ch. 5) mean absolute torque errors per
cylinder [N m] and oscillation frequencies [Hz]; :func:`error_table` sets our
:class:`~vsensor.pipeline.torque.TorqueComparison` results against them row by row,
:func:`markdown_error_table` prints such rows for the book, :func:`within_factor` counts
the cells within a factor of the thesis's, and :func:`thesis_claims` checks the thesis's
qualitative claims (which model, which cylinder, which speed) on our results.
"""

from __future__ import annotations

import numpy as np

from vsensor.models.crankshaft import TorsionalModel

#: The thesis's own values (Gustafsson 2015, ch. 5), reference data for the book's tables.
#: Tables 5.1–5.3 (rigid-body model) and 5.5–5.7 (dynamic model): mean absolute torque
#: error T_CAD − T_model [N m] per cylinder (1..6) over TDC … TDC+120°, keyed by load
#: fraction. Table 5.4: frequency of the oscillation in the rigid-model error [Hz], keyed
#: by (rpm, load).
THESIS_TABLES = {
    "tab-5-1": {"model": "rigid", "rpm": 800, 0.5: (250, 200, 200, 150, 150, 100),
                1.0: (450, 300, 300, 250, 200, 150)},
    "tab-5-2": {"model": "rigid", "rpm": 1600, 0.5: (1800, 1250, 1100, 1100, 800, 650),
                1.0: (2550, 1800, 1350, 1350, 1100, 900)},
    "tab-5-3": {"model": "rigid", "rpm": 1900, 0.5: (1800, 1350, 1050, 450, 1000, 1000),
                1.0: (2650, 2050, 1900, 1100, 1150, 1550)},
    "tab-5-4": {(800, 1.0): 160, (1600, 1.0): 190, (1900, 1.0): 190,
                (800, 0.5): 160, (1600, 0.5): 180, (1900, 0.5): 180},
    "tab-5-5": {"model": "dynamic", "rpm": 800, 0.5: (250, 200, 150, 150, 150, 200),
                1.0: (400, 350, 300, 350, 300, 300)},
    "tab-5-6": {"model": "dynamic", "rpm": 1600, 0.5: (850, 900, 800, 550, 750, 550),
                1.0: (1150, 1250, 950, 600, 850, 550)},
    "tab-5-7": {"model": "dynamic", "rpm": 1900, 0.5: (800, 700, 900, 750, 1000, 550),
                1.0: (900, 850, 1050, 700, 850, 900)},
}


def error_table(comparisons, table_id: str, which: str | None = None) -> list[dict]:
    """Rows of one thesis table (``"tab-5-1"`` … ``"tab-5-7"``) from :class:`TorqueComparison`
    results: ``comparisons`` maps (rpm, load) → comparison. Each row: ``load``,
    ``cylinder``, ``ours`` [N m], ``thesis`` [N m], ``ratio`` (ours/thesis). For
    ``"tab-5-4"``: ``rpm``, ``load``, ``ours`` [Hz], ``thesis`` [Hz], ``ratio``."""
    ref = THESIS_TABLES[table_id]
    rows = []
    if table_id == "tab-5-4":
        for (rpm, load), f_th in ref.items():
            c = comparisons.get((rpm, load))
            ours = c.freq_rbm if c is not None else float("nan")
            rows.append({"rpm": rpm, "load": load, "ours": ours, "thesis": f_th, "ratio": ours / f_th})
        return rows
    which = which or ref["model"]
    for load in (0.5, 1.0):
        c = comparisons.get((ref["rpm"], load))
        for cyl, th in enumerate(ref[load], start=1):
            ours = float("nan") if c is None else (c.errors_rbm if which == "rigid" else c.errors_dcm)[cyl]
            rows.append({"load": load, "cylinder": cyl, "ours": ours, "thesis": th, "ratio": ours / th})
    return rows


def markdown_error_table(rows, caption: str | None = None, name: str | None = None) -> str:
    """A thesis error table (rows of :func:`error_table`) as a Markdown table, units in the
    column headers: one row per cylinder with, for each load, our value, the thesis's
    value beside it and their ratio; for ``"tab-5-4"`` one row per working point. Shown
    with ``IPython.display.Markdown`` it renders as an HTML table (the book renders
    Markdown outputs as MyST, ``nb_render_markdown_format`` in ``_config.yml``). With
    ``caption`` it is a numbered MyST ``{table}`` labelled ``name`` (e.g. ``"tab-5-1"``)."""
    text = _markdown_error_table(rows)
    if caption:
        label = f":name: {name}\n" if name else ""
        text = f"::::{{table}} {caption}\n{label}\n{text}\n::::\n"
    return text


def _markdown_error_table(rows) -> str:
    def num(x, fmt):
        return "–" if not np.isfinite(x) else format(x, fmt)

    if rows and "cylinder" not in rows[0]:
        lines = ["| speed [RPM] | load [%] | ours [Hz] | thesis [Hz] | ours\u00a0/\u00a0thesis |",
                 "|---:|---:|---:|---:|---:|"]
        lines += [f"| {r['rpm']} | {100 * r['load']:.0f} | {num(r['ours'], '.0f')} | {r['thesis']:.0f} "
                  f"| {num(r['ratio'], '.2f')} |" for r in rows]
        return "\n".join(lines)
    loads = sorted({r["load"] for r in rows})
    cyls = sorted({r["cylinder"] for r in rows})
    by = {(r["load"], r["cylinder"]): r for r in rows}
    head = ["cylinder"]
    for load in loads:  # no-break spaces: a header wraps between words, never inside a unit
        pct = f"{100 * load:.0f}\u00a0%"
        head += [f"{pct}: ours [N\u00a0m]", f"{pct}: thesis [N\u00a0m]", f"{pct}: ours\u00a0/\u00a0thesis"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for c in cyls:
        cells = [str(c)]
        for load in loads:
            r = by.get((load, c), {"ours": np.nan, "thesis": np.nan, "ratio": np.nan})
            cells += [num(r["ours"], ".0f"), num(r["thesis"], ".0f"), num(r["ratio"], ".2f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def within_factor(rows, factor: float = 1.5) -> tuple[int, int]:
    """(cells whose ours/thesis ratio lies in [1/factor, factor], cells compared)."""
    r = np.array([row["ratio"] for row in rows], float)
    r = r[np.isfinite(r)]
    return int(np.sum((r >= 1.0 / factor) & (r <= factor))), int(r.size)


def thesis_claims(comparisons) -> dict:
    """The thesis's qualitative claims (§5.1–5.2) checked on ``comparisons`` {(rpm, load):
    :class:`TorqueComparison`}. Each entry is (holds: bool, evidence: str).

    * ``error_grows_with_speed``: at each load the mean (over cylinders) rigid-model error
      increases from 800 to 1600 RPM and from 800 to 1900 RPM;
    * ``error_grows_with_load``: at each speed 100 % > 50 %;
    * ``cyl1_worst_1600`` / ``cyl6_best_1600``: rigid-model error at 1600 RPM, both loads;
    * ``dcm_better_1600_1900``: dynamic below rigid (mean over cylinders) at 1600 and 1900 RPM;
    * ``frequency_near_first_mode``: the error's oscillation frequency within ±25 % of the
      nominal first torsional mode, at every point (mode from :class:`vsensor.models.crankshaft.TorsionalModel`).
    """

    mean = {k: float(np.mean(list(c.errors_rbm.values()))) for k, c in comparisons.items()}
    mean_d = {k: float(np.mean(list(c.errors_dcm.values()))) for k, c in comparisons.items()}
    loads = sorted({k[1] for k in comparisons})
    rpms = sorted({k[0] for k in comparisons})
    out = {}
    ok = all(mean[(r, l)] > mean[(rpms[0], l)] for l in loads for r in rpms[1:])
    out["error_grows_with_speed"] = (ok, ", ".join(f"{r}/{l:.0%}: {mean[(r, l)]:.0f}" for l in loads for r in rpms))
    ok = all(mean[(r, loads[-1])] > mean[(r, loads[0])] for r in rpms)
    out["error_grows_with_load"] = (ok, ", ".join(f"{r}: {mean[(r, loads[0])]:.0f} -> {mean[(r, loads[-1])]:.0f}"
                                                  for r in rpms))
    at = [k for k in comparisons if k[0] == 1600]
    e = {k: comparisons[k].errors_rbm for k in at}
    out["cyl1_worst_1600"] = (all(max(v, key=v.get) == 1 for v in e.values()),
                              "; ".join(f"{k[1]:.0%}: worst cyl {max(v, key=v.get)}" for k, v in e.items()))
    out["cyl6_best_1600"] = (all(min(v, key=v.get) == 6 for v in e.values()),
                             "; ".join(f"{k[1]:.0%}: best cyl {min(v, key=v.get)}" for k, v in e.items()))
    hi = [k for k in comparisons if k[0] in (1600, 1900)]
    out["dcm_better_1600_1900"] = (all(mean_d[k] < mean[k] for k in hi),
                                   ", ".join(f"{k[0]}/{k[1]:.0%}: {mean_d[k]:.0f} vs {mean[k]:.0f}" for k in hi))
    f1 = None
    for c in comparisons.values():
        f1 = f1 or TorsionalModel(c.spec).modes().first_elastic_hz
    fr = {k: c.freq_rbm for k, c in comparisons.items()}
    out["frequency_near_first_mode"] = (all(abs(f / f1 - 1) <= 0.25 for f in fr.values()),
                                        f"first mode {f1:.0f} Hz; " + ", ".join(
                                            f"{k[0]}/{k[1]:.0%}: {f:.0f} Hz" for k, f in fr.items()))
    return out
