"""Views of the package's objects for the book: the tables and small computations its pages show.

Channel tables of a bench (:func:`channel_table`), the engine data sheet as a table with
units, sources and thesis equations (:func:`spec_table`, :func:`spec_table_markdown`,
:func:`spec_table_html`) and how two data sheets differ (:func:`spec_differences`,
:func:`spec_difference_rows`), the test cell's parameters (:func:`testcell_parameter_rows`),
the mean loss torques (:func:`loss_rows`), the pressure and separation error tables, and
the torque seen through different crank wheels (:func:`wheel_differences`).

Formatting only: every number comes from the package (SI units; bar and deg only in the
printed tables, as their headers say).
"""

from __future__ import annotations

import dataclasses
from dataclasses import fields
from html import escape

import numpy as np

from vsensor.io.bench import BENCH_CHANNELS, PRESSURE_KEY, BenchData, bench_arrays
from vsensor.pipeline.torque import loss_torques
from vsensor.plotting import md_table
from vsensor.signals.cad import crank_torque
from vsensor.spec import FIELD_UNITS, SOURCES, SUB_FIELD_EQUATIONS, SUB_FIELD_UNITS, EngineSpec, dc13
from vsensor.testcell import combustion
from vsensor.testcell.parts import TestCellParameters

__all__ = [
    "torque_in_windows",
    "channel_table",
    "spec_table",
    "spec_table_markdown",
    "spec_table_html",
    "spec_differences",
    "spec_unit",
    "spec_difference_rows",
    "testcell_parameter_rows",
    "loss_rows",
    "first_peaks_after_tdc",
    "wheel_differences",
]


def torque_in_windows(angle_deg, gas_torque, windows: dict[int, tuple[float, float]],
                      period_deg: float = 720.0) -> dict[int, np.ndarray]:
    """Mean absolute gas torque of every cylinder inside each window [N m].

    ``gas_torque`` has shape (n_cyl, N) on ``angle_deg`` [deg] (any number of cycles);
    returns ``{c: array of n_cyl means of |T_gas,i| over the samples in c's window}``.
    """
    a = np.mod(np.asarray(angle_deg, dtype=float), period_deg)
    tq = np.abs(np.asarray(gas_torque, dtype=float))
    out = {}
    for c, (w0, w1) in windows.items():
        m = ((a >= w0) & (a <= w1)) | ((a + period_deg >= w0) & (a + period_deg <= w1))
        out[c] = tq[:, m].mean(axis=1)
    return out


def channel_table(bench: BenchData) -> list[tuple[str, str, str, str, str]]:
    """One row per channel of ``bench``: (key, shape, dtype, unit, meaning)."""
    rows = []
    for key, a in bench_arrays(bench).items():
        m = PRESSURE_KEY.match(key)
        if m:
            unit, meaning = "Pa", f"measured pressure of cylinder {m.group(1)} (offset and noise)"
        else:
            _, unit, meaning = BENCH_CHANNELS[key]
        rows.append((key, str(tuple(a.shape)), str(a.dtype), unit, meaning))
    return rows


def pressure_table(rows, title: str = "", markdown: bool = False, name: str | None = None) -> str:
    """Table of :func:`pressure_errors` results: ``rows`` is a list of (label, errors-dict);
    pressures in bar, angles in deg after TDC. Plain text (the CLI), or with
    ``markdown=True`` a Markdown table captioned ``title`` and labelled ``name`` in the book
    (:func:`vsensor.plotting.md_table`)."""
    if markdown:
        head = ["", "RMSE comp. [bar]", "RMSE exp. [bar]", "p_max est. [bar]", "p_max ref. [bar]",
                "at est. [deg]", "at ref. [deg]"]
        body = [[label, f"{e['rmse_compression_pa'] / 1e5:.2f}", f"{e['rmse_expansion_pa'] / 1e5:.2f}",
                 f"{e['p_max_est_pa'] / 1e5:.1f}", f"{e['p_max_ref_pa'] / 1e5:.1f}",
                 f"{e['theta_max_est_deg']:.1f}", f"{e['theta_max_ref_deg']:.1f}"] for label, e in rows]
        return md_table(head, body, caption=title or None, name=name, align="l" + "r" * 6)
    head = (f"{'':24s} {'RMSE comp':>10s} {'RMSE exp':>10s} {'p_max est':>10s} {'p_max ref':>10s} "
            f"{'loc est':>8s} {'loc ref':>8s}")
    units = f"{'':24s} {'[bar]':>10s} {'[bar]':>10s} {'[bar]':>10s} {'[bar]':>10s} {'[deg]':>8s} {'[deg]':>8s}"
    lines = ([title] if title else []) + [head, units]
    for label, e in rows:
        lines.append(f"{label:24s} {e['rmse_compression_pa'] / 1e5:10.2f} {e['rmse_expansion_pa'] / 1e5:10.2f} "
                     f"{e['p_max_est_pa'] / 1e5:10.1f} {e['p_max_ref_pa'] / 1e5:10.1f} "
                     f"{e['theta_max_est_deg']:8.1f} {e['theta_max_ref_deg']:8.1f}")
    return "\n".join(lines)


def separation_table(rows, title: str = "", markdown: bool = False, name: str | None = None) -> str:
    """Table of :func:`separation_errors` results, ``rows`` = [(label, dict)]: plain text,
    or with ``markdown=True`` a captioned Markdown table (as :func:`pressure_table`)."""
    if markdown:
        head = ["", "RMSE [N\u00a0m]", "RMSE [%]", "max error [N\u00a0m]", "peak est. [N\u00a0m]",
                "peak true [N\u00a0m]", "at est. [deg]", "at true [deg]"]
        body = [[label, f"{e['rmse_nm']:.0f}", f"{e['rmse_pct']:.1f}", f"{e['max_abs_nm']:.0f}", f"{e['peak_est_nm']:.0f}",
                 f"{e['peak_true_nm']:.0f}", f"{e['theta_peak_est_deg']:.1f}", f"{e['theta_peak_true_deg']:.1f}"]
                for label, e in rows]
        return md_table(head, body, caption=title or None, name=name, align="l" + "r" * 7)
    head = f"{'':28s} {'RMSE':>8s} {'RMSE':>7s} {'max err':>8s} {'peak est':>9s} {'peak true':>9s} {'at est':>7s} {'at true':>7s}"
    units = f"{'':28s} {'[N m]':>8s} {'[%]':>7s} {'[N m]':>8s} {'[N m]':>9s} {'[N m]':>9s} {'[deg]':>7s} {'[deg]':>7s}"
    lines = ([title] if title else []) + [head, units]
    for label, e in rows:
        lines.append(f"{label:28s} {e['rmse_nm']:8.0f} {e['rmse_pct']:7.1f} {e['max_abs_nm']:8.0f} {e['peak_est_nm']:9.0f} "
                     f"{e['peak_true_nm']:9.0f} {e['theta_peak_est_deg']:7.1f} {e['theta_peak_true_deg']:7.1f}")
    return "\n".join(lines)


def _sub_unit(key: str, name: str) -> str:
    if key in SUB_FIELD_UNITS:
        return SUB_FIELD_UNITS[key]
    if name.startswith("gr_") or name.endswith(("_eff", "_efficiency")) or "pulses" in name:
        return "-"
    if name.endswith("_deg"):
        return "deg"
    if "torque" in name or name.endswith("_amplitude"):
        return "N m"
    return "-"


def _fmt(value) -> str:
    if isinstance(value, (tuple, list)):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def spec_table(spec: EngineSpec | None = None, derived: bool = True) -> list[tuple[str, str, str, str]]:
    """Every parameter of ``spec`` (default :func:`dc13`) as rows (name, value, unit, source).

    Friction and auxiliary coefficients are listed one field per row
    (``friction.crank`` ...). With ``derived=True`` the values the models compute from
    the fields follow (displacement, crank radius, Eq. 2.8–2.10 and 2.14/2.20 masses and
    inertias). Units are those of the fields (SI unless the name or unit says otherwise).
    """
    spec = spec or dc13()
    rows: list[tuple[str, str, str, str]] = []
    for f in fields(spec):
        value = getattr(spec, f.name)
        if dataclasses.is_dataclass(value):
            base = SOURCES.get(f.name, "assumed")
            base = "assumed" if base.startswith("assumed") else base
            for sub in fields(value):
                key = f"{f.name}.{sub.name}"
                eq = next((v for k, v in SUB_FIELD_EQUATIONS.items() if key.startswith(k)), None)
                src = f"{base} ({eq})" if eq else base
                rows.append((key, _fmt(getattr(value, sub.name)), _sub_unit(key, sub.name), src))
        else:
            default = "-" if f.name == "name" else "assumed"
            rows.append((f.name, _fmt(value), FIELD_UNITS.get(f.name, "-"), SOURCES.get(f.name, default)))
    if derived:
        rows += [
            ("displacement", f"{spec.displacement * 1e3:.4g}", "dm^3", "derived (Table 3.1: 12.74 dm^3)"),
            ("crank_radius", _fmt(spec.crank_radius), "m", "derived: stroke/2"),
            ("clearance_volume", f"{spec.clearance_volume:.4g}", "m^3", "derived: V_d/(r_c - 1)"),
            ("m_osc", _fmt(spec.m_osc), "kg", "derived: Eq. 2.8"),
            ("m_rot_per_cyl", _fmt(spec.m_rot_per_cyl), "kg", "derived: Eq. 2.9-2.10"),
            ("throw_inertia", _fmt(spec.throw_inertia), "kg m^2", "derived: Eq. 2.14, 2.20"),
            ("rotating_inertia", _fmt(spec.rotating_inertia), "kg m^2", "derived: Eq. 2.18"),
        ]
    return rows


def spec_table_markdown(spec: EngineSpec | None = None, derived: bool = True) -> str:
    """:func:`spec_table` as a Markdown table (for ``IPython.display.Markdown``)."""
    lines = ["| parameter | value | unit | source |", "|---|---|---|---|"]
    for row in spec_table(spec, derived):
        lines.append("| " + " | ".join(str(c).replace("|", "/") for c in row) + " |")
    return "\n".join(lines)


def spec_table_html(spec: EngineSpec | None = None, derived: bool = True) -> str:
    """:func:`spec_table` as an HTML table (for ``IPython.display.HTML``; renders the same in
    Jupyter and in the book)."""

    head = "".join(f"<th>{h}</th>" for h in ("parameter", "value", "unit", "source"))
    body = "".join("<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in row) + "</tr>"
                   for row in spec_table(spec, derived))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _leaves(v, key + ".")
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                yield f"{key}[{i}]", x
        else:
            yield key, v


def spec_differences(nominal: EngineSpec, other: EngineSpec) -> list[tuple[str, float, float, float]]:
    """Every numeric parameter in which ``other`` differs from ``nominal``.

    Rows ``(parameter, nominal value, other value, relative deviation)`` with the
    deviation ``other/nominal - 1`` [-] (``nan`` where the nominal value is 0); vector
    fields are compared element by element (``stiffness[0]``). Units are the fields'.
    """
    a = dict(_leaves(nominal.to_dict()))
    b = dict(_leaves(other.to_dict()))
    rows = []
    for key, va in a.items():
        vb = b.get(key)
        if isinstance(va, bool) or not isinstance(va, (int, float)) or not isinstance(vb, (int, float)):
            continue
        if va != vb:
            rel = vb / va - 1.0 if va != 0 else float("nan")
            rows.append((key, float(va), float(vb), float(rel)))
    return rows


def spec_unit(key: str) -> str:
    """Unit of an :class:`EngineSpec` parameter named as in :func:`spec_differences`
    (``bore``, ``stiffness[0]``, ``friction.crank``...); "-" is dimensionless or a count."""
    base, _, index = key.partition("[")
    unit = _sub_unit(base, base.rsplit(".", 1)[1]) if "." in base else FIELD_UNITS.get(base, "-")
    parts = unit.split(", ")
    if index and len(parts) > 1:  # one unit per coefficient (K1, K2 n, K3 n²)
        i = int(index.rstrip("]"))
        unit = parts[i] if i < len(parts) else unit
    return unit


def spec_difference_rows(nominal: EngineSpec, other: EngineSpec,
                         fmt: str = ".4g") -> list[tuple[str, str, str, str, float]]:
    """:func:`spec_differences` as table rows (parameter, unit, nominal, other, deviation [%]),
    the values formatted with ``fmt``."""
    return [(k, spec_unit(k), format(a, fmt), format(b, fmt), 100.0 * d)
            for k, a, b, d in spec_differences(nominal, other)]


def _testcell_unit(name: str) -> str:
    low = name.lower()
    for suffix, unit in (("_degc", "°C"), ("_deg", "deg"), ("_hz", "Hz"), ("_bar", "bar"), ("_nm", "N m"),
                         ("_s", "s")):
        if low.endswith(suffix):
            return unit
    if low.endswith("inertia"):
        return "kg m²"
    if low.endswith("stiffness") or low == "ki":
        return "N m/rad"
    if low.endswith("damping") or low == "kp":
        return "N m s/rad"
    return "-"


def testcell_parameter_rows(cell=None) -> list[tuple[str, str, str]]:
    """The synthetic test cell's own settings (driveline, controller, sensors) and the
    combustion-variation spreads as rows (name, value, unit); units follow the names'
    suffixes (``_deg`` deg, ``_s`` s, ``_hz`` Hz, ``_bar`` bar, ``_degC`` °C) and the
    driveline's inertias, stiffnesses and dampings (SI); "-" is dimensionless or a count."""
    cell = cell or TestCellParameters()
    rows = [(k, _fmt(v), _testcell_unit(k)) for k, v in cell.to_dict().items()]
    rows += [(n, _fmt(getattr(combustion, n)), _testcell_unit(n)) for n in dir(combustion) if n.startswith("SIGMA_")]
    return rows


def loss_rows(rpms, oil_degC: float, spec: EngineSpec) -> list[list]:
    """Mean friction and auxiliary torques [N m] at each speed of ``rpms`` [RPM] and oil
    temperature ``oil_degC`` [°C] (:func:`vsensor.pipeline.torque.loss_torques`, Eq. 4.1–4.13):
    rows of (speed, crank train, piston group, valve train, friction total, auxiliaries)."""
    rows = []
    for n in rpms:
        d = loss_torques(np.array(float(n)), oil_degC, spec)
        rows.append([int(round(float(n)))] + [float(d[k]) for k in (
            "friction_crank", "friction_piston", "friction_valve", "friction_total", "aux_total")])
    return rows


def first_peaks_after_tdc(grid_deg, trace, spec: EngineSpec, width_deg: float = 60.0) -> dict[int, float]:
    """Largest value of ``trace`` (on ``grid_deg`` [deg], one cycle) within ``width_deg``
    after each cylinder's firing TDC: ``{cylinder: peak}`` in the trace's unit."""
    g = np.mod(np.asarray(grid_deg, dtype=float), 720.0)
    tr = np.asarray(trace, dtype=float)
    return {c: float(tr[(g >= t) & (g < t + width_deg)].max()) for c, t in enumerate(spec.tdc_deg, 1)}


def wheel_differences(bench: BenchData, spec: EngineSpec, wheels: dict, orders=(15, 8),
                      reference_order: int = 15):
    """T_CAD of the inductive wheel against the optical disk (§4.3, Eq. 4.15).

    ``wheels`` maps a label to a wheel argument of :func:`vsensor.signals.cad.crank_torque`
    (``"inductive"`` or a calibrated wheel). Returns ``(grid_deg, optical, traces, rows)``:
    the per-cycle optical T_CAD [N m] at ``reference_order``, ``traces[label]`` the per-cycle
    T_CAD of each wheel at ``reference_order``, and rows of (wheel, cut-off order, rms
    difference to the optical T_CAD [N m]), the last row the optical T_CAD's own rms."""

    grid, _, opt = crank_torque(bench, spec, wheel="optical", cutoff_order=reference_order).per_cycle()
    traces, rows = {}, []
    for label, w in wheels.items():
        for order in orders:
            _, _, ti = crank_torque(bench, spec, wheel=w, cutoff_order=order).per_cycle()
            if order == reference_order:
                traces[label] = ti
            rows.append([label, int(order), float(np.sqrt(np.mean((opt - ti) ** 2)))])
    rows.append(["optical 0.5° disk (its own rms)", int(reference_order), float(np.sqrt(np.mean(opt ** 2)))])
    return grid, opt, traces, rows
