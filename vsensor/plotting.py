"""Recurring figure helpers of the book (TDC lines, cycle axes). Pure matplotlib; every
function takes an ``ax`` and returns it, so notebooks stay short."""

from __future__ import annotations

import math
from html import escape

import numpy as np

from vsensor.models.crankshaft import TorsionalModel
from vsensor.spec import EngineSpec

__all__ = [
    "diagram",
    "tdc_lines",
    "cycle_axis",
    "html_table",
    "two_mass_split",
    "mode_shapes",
    "engine_order_lines",
    "shade_masked",
    "pressure_band",
    "separation_diagram",
    "accuracy_heatmap",
    "md_table",
    "data_path_diagram",
    "per_cycle_series",
]


# ----------------------------------------------------------------------------- diagram
def diagram(ax, spec_or_model, show_values: bool = True):
    """Draw the lumped torsional model (Fig. 2.6) from the model's own nodes and elements.

    Boxes for the node inertias (labelled J [kg m²]), spring + damper symbols for the
    relative elements (K [N m/rad], C [N m s/rad]), dampers to ground for the absolute
    elements (omitted where C_abs = 0), arrows for the input torques. Returns ``ax``.
    """
    from matplotlib.patches import Rectangle

    model = spec_or_model if isinstance(spec_or_model, TorsionalModel) else TorsionalModel(spec_or_model)

    n = model.n_nodes
    pitch = 3.0
    w, h = 1.1, 2.2
    names = model.node_names
    jd = np.diag(model.J)
    hmax = h * 1.6
    for j in range(n):
        x = j * pitch
        hj = h * (1.6 if names[j] == "flywheel" else 1.25 if names[j] == "damper" else 1.0)
        ax.add_patch(Rectangle((x - w / 2, -hj / 2), w, hj, fc="0.85", ec="k", lw=1.0))
        ax.text(x, 0.0, f"$J_{{{j + 1}}}$", ha="center", va="center", fontsize=12)
        lab = names[j]
        if show_values:
            lab += f"\n{jd[j]:.3g}"
        ax.text(x, hmax / 2 + 1.0, lab, ha="center", va="bottom", fontsize=10)
        # input torque arrow
        ax.annotate("", xy=(x + 0.45, hj / 2 + 0.05), xytext=(x - 0.45, hj / 2 + 0.05),
                    arrowprops=dict(arrowstyle="->", color="tab:red", lw=0.8,
                                    connectionstyle="arc3,rad=-0.5"))
        ax.text(x, hj / 2 + 0.4, f"$T_{{{j + 1}}}$", color="tab:red", fontsize=10, ha="center", va="bottom")
        # absolute damper to ground
        c_abs = model.spec.absolute_damping[j]
        if c_abs > 0:
            y0 = -hj / 2
            y1 = min(-h / 2 - 1.4, y0 - 1.1)
            ax.plot([x, x], [y0, y0 - 0.35], "k", lw=0.8)
            ax.add_patch(Rectangle((x - 0.25, y0 - 0.85), 0.5, 0.5, fc="none", ec="k", lw=0.8))
            ax.plot([x - 0.15, x + 0.15], [y0 - 0.55, y0 - 0.55], "k", lw=1.5)
            ax.plot([x, x], [y0 - 0.55, y1], "k", lw=0.8)
            ax.plot([x - 0.4, x + 0.4], [y1, y1], "k", lw=1.2)
            for q in np.linspace(-0.4, 0.3, 5):
                ax.plot([x + q, x + q + 0.12], [y1, y1 - 0.15], "k", lw=0.6)
            if show_values:
                ax.text(x + 0.3, y1 + 0.15, f"$C_{{{j + 1}}}$={c_abs:.3g}", fontsize=9, va="bottom")
    # relative elements: spring (upper) and damper (lower)
    for k in range(n - 1):
        xa, xb = k * pitch + w / 2, (k + 1) * pitch - w / 2
        xs = np.linspace(xa, xb, 41)
        zig = 0.18 * np.sign(np.sin(np.linspace(0, 6 * math.pi, 41))) * (np.abs(xs - (xa + xb) / 2) < 0.55 * (xb - xa) / 2 + 0.2)
        ax.plot(xs, 0.45 + zig, "k", lw=0.8)
        xm = (xa + xb) / 2
        ax.plot([xa, xm - 0.1], [-0.45, -0.45], "k", lw=0.8)
        ax.plot([xm - 0.3, xm + 0.3, xm + 0.3, xm - 0.3], [-0.25, -0.25, -0.65, -0.65], "k", lw=0.8)
        ax.plot([xm - 0.1, xm - 0.1], [-0.33, -0.57], "k", lw=1.5)
        ax.plot([xm - 0.1, xb], [-0.45, -0.45], "k", lw=0.8)
        if show_values:
            ax.text(xm, 0.75, f"$K_{{{k + 2},{k + 1}}}$\n{model.spec.stiffness[k]:.3g}",
                    ha="center", va="bottom", fontsize=9)
            ax.text(xm, -0.8, f"$C_{{{k + 2},{k + 1}}}$\n{model.spec.relative_damping[k]:.3g}",
                    ha="center", va="top", fontsize=9)
    ax.set_xlim(-pitch * 0.6, (n - 1) * pitch + pitch * 0.6)
    ax.set_ylim(-hmax / 2 - 1.5, hmax / 2 + 2.1)
    ax.set_aspect("equal")
    ax.axis("off")
    return ax


def tdc_lines(ax, spec: EngineSpec, period_deg: float = 720.0, n_periods: int = 1,
              label: bool = True, **kw):
    """Vertical dashed lines at every cylinder's firing TDC [deg], labelled by cylinder."""
    style = dict(color="0.6", ls=":", lw=0.8)
    style.update(kw)
    for k in range(n_periods):
        for cyl, tdc in enumerate(spec.tdc_deg, start=1):
            x = tdc + k * period_deg
            ax.axvline(x, **style)
            if label:
                ax.text(x, 1.0, f"{cyl}", transform=ax.get_xaxis_transform(),
                        ha="center", va="bottom", fontsize=9, color="0.4")
    return ax


def cycle_axis(ax, start_deg: float = 0.0, stop_deg: float = 720.0, step_deg: float = 120.0):
    """Crank-angle x axis [deg] with ticks every ``step_deg`` (default 120°, the firing interval)."""
    ax.set_xlim(start_deg, stop_deg)
    ax.set_xticks(np.arange(start_deg, stop_deg + 1e-9, step_deg))
    ax.set_xlabel("crank angle [deg]")
    return ax


def html_table(headers, rows, caption: str | None = None, floatfmt: str = ".4g") -> str:
    """An HTML table (for ``IPython.display.HTML``; renders alike in Jupyter and the book).

    ``rows`` is a sequence of sequences; floats are formatted with ``floatfmt``, everything
    else with ``str``, and all cells are HTML-escaped.
    """

    def cell(v):
        if isinstance(v, (float, np.floating)):
            return escape(format(float(v), floatfmt))
        return escape(str(v))

    head = "".join(f"<th>{escape(str(h))}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in row) + "</tr>" for row in rows)
    cap = f"<caption>{escape(caption)}</caption>" if caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


# ----------------------------------------------------------------------------- chapter 2
def md_table(headers, rows, caption: str | None = None, name: str | None = None,
             floatfmt: str = ".4g", align: str | None = None) -> str:
    """A Markdown table (for ``IPython.display.Markdown``), numbered and captioned in the book.

    ``rows`` is a sequence of sequences; floats are formatted with ``floatfmt`` (NaN as
    "–"), everything else with ``str``; ``|`` in a cell is escaped. With ``caption`` the
    table is wrapped in a MyST ``{table}`` directive, with ``name`` as its label (e.g.
    ``"tab-5-1"``, referred to by ``{numref}`` from the prose): the book renders Markdown
    outputs as MyST (``nb_render_markdown_format`` in ``_config.yml``), so the table
    becomes a numbered HTML table. ``align`` gives one character per column, ``l`` or
    ``r`` (default: text columns left, numeric columns right).
    """
    rows = [list(r) for r in rows]

    def num(v):
        return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)

    def cell(v):
        if isinstance(v, (float, np.floating)):
            return "–" if not np.isfinite(v) else format(float(v), floatfmt)
        return str(v).replace("|", "\\|").replace("\n", " ")

    if align is None:
        align = "".join("r" if rows and all(num(r[i]) for r in rows if i < len(r)) else "l"
                        for i in range(len(headers)))
    lines = ["| " + " | ".join(cell(h) for h in headers) + " |",
             "|" + "|".join("---:" if a == "r" else ":---" for a in align) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    text = "\n".join(lines)
    if caption:
        label = f":name: {name}\n" if name else ""
        text = f"::::{{table}} {caption}\n{label}\n{text}\n::::\n"
    return text


# ----------------------------------------------------------------------------- book overview
# The stages of the data path drawn by data_path_diagram: (title, what it does, the book
# page that treats it). The intro page lists the same stages with links.
_DATA_PATH_STAGES = (
    ("tooth times", "optical 0.5° disk,\n60−2 wheel", "book/data"),
    ("speed and θ̈", "edges → ω, filtered θ̈\n(Eq. 4.14)", "notebooks/ch4_torque_modelling"),
    ("crank torque", "$T_{CAD} = J(\\theta)\\ddot\\theta$\nmass, friction, aux.", "notebooks/ch2_engine_torque"),
    ("crankshaft models", "rigid body vs\n9-DOF torsional", "notebooks/ch5_torque_comparison"),
    ("cylinder separation", "one cylinder's\n$\\hat T_{gas,k}$ (Eq. 5.3)", "notebooks/ch6_pressure_estimation"),
    ("pressure", "inverse crank-slider,\nKalman + RTS", "notebooks/ch6_pressure_estimation"),
    ("combustion", "IMEP, peak pressure\nand its location", "notebooks/ch7_beyond_the_thesis"),
)


def data_path_diagram(ax, stages=None):
    """The book's overview (intro page): the data path from the flywheel's tooth times to
    the combustion parameters, one numbered box per stage of ``stages`` (title, text,
    page; default: the book's seven stages), drawn in two rows with arrows between them.
    Returns ``ax``."""
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    stages = _DATA_PATH_STAGES if stages is None else stages
    n = len(stages)
    per_row = math.ceil(n / 2)
    w, h, gap_x, gap_y = 3.4, 1.7, 0.5, 0.9
    pos = []
    for i in range(n):
        row, col = divmod(i, per_row)
        if row == 1:  # second row right to left: the path snakes back
            col = per_row - 1 - col
        pos.append((col * (w + gap_x), -row * (h + gap_y)))
    for i, ((title, text, _), (x, y)) in enumerate(zip(stages, pos)):
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05",
                                    fc="#e8f0fa" if i < n - 1 else "#fdebd3", ec="0.25", lw=1.2))
        ax.text(x + w / 2, y + h - 0.35, f"{i + 1}. {title}", ha="center", va="center",
                fontsize=14, weight="bold")
        ax.text(x + w / 2, y + h / 2 - 0.25, text, ha="center", va="center", fontsize=13)
    for (x0, y0), (x1, y1) in zip(pos[:-1], pos[1:]):
        if y0 == y1:
            a, b = ((x0 + w, y0 + h / 2), (x1, y1 + h / 2)) if x1 > x0 else ((x0, y0 + h / 2), (x1 + w, y1 + h / 2))
        else:
            a, b = (x0 + w / 2, y0), (x1 + w / 2, y1 + h)
        ax.add_patch(FancyArrowPatch(a, b, arrowstyle="-|>", mutation_scale=16, lw=1.4, color="0.25"))
    ax.set_xlim(-0.2, per_row * (w + gap_x) - gap_x + 0.2)
    ax.set_ylim(-(h + gap_y) - 0.2, h + 0.2)
    ax.set_aspect("equal")
    ax.axis("off")
    return ax


def two_mass_split(ax, spec: EngineSpec):
    """Bar chart of the two-point-mass split of one crank-slider (Fig. 2.5, Eq. 2.8–2.10) [kg].

    Left bar m_osc = piston + the rod's oscillating share; right bar m_rot/n_cyl = crank
    throw (m_cs/n_cyl, from J_cs/r²) + the rod's rotating share. Returns ``ax``.
    """
    r = spec.crank_radius
    rod_osc = spec.m_osc - spec.m_piston
    crank = spec.crankshaft_inertia / r**2 / spec.n_cyl
    rod_rot = spec.m_rot_per_cyl - crank
    ax.bar(0, spec.m_piston, color="tab:blue", label="piston (+pin, rings)")
    ax.bar(0, rod_osc, bottom=spec.m_piston, color="tab:orange", label="connecting rod")
    ax.bar(1, crank, color="tab:green", label="crank throw $m_{cs}/n_{cyl}$")
    ax.bar(1, rod_rot, bottom=crank, color="tab:orange")
    for x, total in ((0, spec.m_osc), (1, spec.m_rot_per_cyl)):
        ax.text(x, total, f"{total:.2f} kg", ha="center", va="bottom", fontsize=10)
    ax.set_xticks([0, 1], ["$m_{osc}$ (Eq. 2.8)", "$m_{rot}/n_{cyl}$ (Eq. 2.9)"])
    ax.set_ylabel("mass [kg]")
    ax.legend(fontsize=9, loc="upper left")
    return ax


def mode_shapes(ax, modes, n_modes: int = 4, include_rigid: bool = False):
    """Peak-normalised torsional mode shapes over the nodes (a :class:`vsensor.models.crankshaft.Modes`)."""
    start = 0 if include_rigid else 1
    x = np.arange(len(modes.node_names))
    for k in range(start, min(start + n_modes, len(modes.frequencies_hz))):
        ax.plot(x, modes.shapes_peak[:, k], "o-", label=f"{modes.frequencies_hz[k]:.0f} Hz")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xticks(x, modes.node_names, rotation=45, ha="right")
    ax.set_ylabel("relative amplitude [-]")
    ax.legend(fontsize=9, title="natural frequency", title_fontsize=9)
    return ax


def engine_order_lines(ax, rpm: float, orders=(3, 6, 9), **kw):
    """Vertical lines at engine-order frequencies order·rpm/60 [Hz], labelled ``3×`` etc."""
    style = dict(color="0.5", ls="--", lw=0.7)
    style.update(kw)
    for k in orders:
        f = k * rpm / 60.0
        ax.axvline(f, **style)
        ax.text(f, 1.0, f"{k:g}×", transform=ax.get_xaxis_transform(), ha="center",
                va="bottom", fontsize=9, color="0.4")
    return ax


# ----------------------------------------------------------------- pressure estimation (ch. 5)
def shade_masked(ax, theta_deg, valid, label: str | None = "masked", **kw):
    """Shade the crank-angle spans [deg] where ``valid`` is False (masked estimates)."""
    style = dict(color="0.85", alpha=0.6, lw=0)
    style.update(kw)
    th = np.asarray(theta_deg, float)
    bad = ~np.asarray(valid, bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    step = float(np.median(np.diff(th))) if th.size > 1 else 0.0
    for i, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(th[a] - step / 2, th[b - 1] + step / 2, label=label if i == 0 else None, **style)
    return ax


def pressure_band(ax, theta_deg, p, sigma, label: str, n_sigma: float = 2.0, color=None, **kw):
    """Plot a pressure trace [Pa] in bar with a ± ``n_sigma`` ·σ band."""
    th = np.asarray(theta_deg, float)
    line, = ax.plot(th, np.asarray(p) / 1e5, label=label, color=color, **kw)
    ax.fill_between(th, (np.asarray(p) - n_sigma * np.asarray(sigma)) / 1e5,
                    (np.asarray(p) + n_sigma * np.asarray(sigma)) / 1e5, color=line.get_color(), alpha=0.2,
                    lw=0, label=f"±{n_sigma:g}σ")
    ax.set_ylabel("pressure [bar]")
    return ax


# ----------------------------------------------------------------- separation diagram (Fig. 2.9)
def separation_diagram(ax, cylinder: int = 6, n_cyl: int = 6):
    """Block diagram of the cylinder separation, thesis Fig. 2.9 / Eq. (5.3), for ``cylinder``.

    With the dynamic crankshaft each other cylinder's modelled torque T_i passes through its
    SISO path H_i(jω) (Eq. 2.30) and the remainder through H_k⁻¹; with the rigid-body model
    (what the thesis and the package use, §5.3) every H is 1. Drawn with matplotlib patches.
    """
    from matplotlib.patches import Circle, FancyArrowPatch, FancyBboxPatch

    ax.set_xlim(-0.3, 13.4)
    ax.set_ylim(-0.4, 5.0)
    ax.axis("off")

    def block(x, y, w, h, text, fc="0.93"):
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.04", fc=fc, ec="0.2", lw=1))
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=10)
        return (x, y, w, h)

    def arrow(p, q, text=None, dy=0.15):
        ax.add_patch(FancyArrowPatch(p, q, arrowstyle="-|>", mutation_scale=9, lw=1, color="0.2"))
        if text:
            ax.text((p[0] + q[0]) / 2, (p[1] + q[1]) / 2 + dy, text, ha="center", va="bottom", fontsize=10)

    def summer(x, y, signs):
        ax.add_patch(plt_circle((x, y), 0.22))
        ax.text(x, y, "Σ", ha="center", va="center", fontsize=11)
        for (dx, dy), s in signs:
            ax.text(x + dx, y + dy, s, ha="center", va="center", fontsize=10)

    def plt_circle(c, r):
        return Circle(c, r, fc="white", ec="0.2", lw=1)

    others = [c for c in range(1, n_cyl + 1) if c != cylinder]
    block(0.0, 3.6, 2.0, 0.9, "CAD sensor\n(tooth times)")
    block(2.6, 3.6, 2.3, 0.9, "speed, filter, θ̈\n$T_{CAD}=J(\\theta)\\ddot\\theta$")
    arrow((2.0, 4.05), (2.6, 4.05))
    block(0.0, 1.6, 2.0, 1.2, "models of the\nother cylinders'\npressures $p_i$\ni = " + ",".join(map(str, others)))
    block(2.6, 1.7, 2.3, 1.0, "$\\sum_{i\\neq %d} H_i\\,T_{gas,i}$\n($H_i$ = 1: rigid)" % cylinder)
    arrow((2.0, 2.2), (2.6, 2.2))
    block(2.6, 0.0, 2.3, 1.0, "$f(\\theta)\\dot\\theta^2 + T_{fric}$\n$+\\,T_{aux} + T_{load}$")
    summer(6.0, 2.2, [((-0.3, 0.38), "+"), ((-0.45, -0.14), "−"), ((0.3, -0.4), "+")])
    arrow((4.9, 4.05), (6.0, 2.42), "$T_{CAD}$")
    arrow((4.9, 2.2), (5.78, 2.2))
    arrow((4.9, 0.5), (6.0, 1.98))
    block(6.8, 1.7, 2.0, 1.0, "$H_{%d}^{-1}$\n(= 1: rigid)" % cylinder)
    arrow((6.22, 2.2), (6.8, 2.2))
    block(9.4, 1.7, 1.8, 1.0, "inverse crank-\nslider / Kalman")
    arrow((8.8, 2.2), (9.4, 2.2), "$\\hat T_{gas,%d}$" % cylinder)
    arrow((11.2, 2.2), (12.1, 2.2))
    ax.text(12.2, 2.2, "$\\hat p_{%d}$" % cylinder, ha="left", va="center", fontsize=10)
    return ax


# ----------------------------------------------------------------- accuracy maps (beyond the thesis)
def accuracy_heatmap(ax, rpms, loads, values, label: str, fmt: str = "{:.2f}", cmap: str = "viridis",
                     vmin=None, vmax=None, fontsize: float = 11):
    """Speed × load heat map of an accuracy figure (e.g. from
    :func:`vsensor.evaluation.scoring.accuracy_grid`), each cell annotated with its value.
    ``rpms`` [RPM], ``loads`` (fractions), ``values`` shaped (len(rpms), len(loads));
    ``fontsize`` [pt] of the cell values (readable when the figure is scaled to the page)."""
    v = np.asarray(values, float)
    im = ax.imshow(v.T, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
    ax.set_xticks(range(len(rpms)), [f"{r:g}" for r in rpms])
    ax.set_yticks(range(len(loads)), [f"{100 * l:g}" for l in loads])
    ax.set_xlabel("engine speed [RPM]")
    ax.set_ylabel("load [%]")
    for i in range(v.shape[0]):
        for j in range(v.shape[1]):
            if np.isfinite(v[i, j]):
                # white text on dark cells, black on light ones, whatever the colour map
                r, g, b, _ = im.cmap(im.norm(v[i, j]))
                dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5
                ax.text(i, j, fmt.format(v[i, j]), ha="center", va="center", fontsize=fontsize,
                        color="white" if dark else "black")
    ax.figure.colorbar(im, ax=ax, label=label)
    return ax


def per_cycle_series(ax, cycles, est, sigma, true=None, label: str = "", scale: float = 1.0, color: str = "C0"):
    """One cylinder's per-cycle estimate with its 1-σ band against the truth:
    ``cycles`` (N,), ``est``, ``sigma`` and ``true`` (N,) in SI units, shown × ``scale``
    (e.g. 1e-5 for bar); ``label`` the quantity with its unit."""
    c = np.asarray(cycles)
    e = np.asarray(est, float) * scale
    s = np.asarray(sigma, float) * scale
    ax.fill_between(c, e - s, e + s, color=color, alpha=0.25, lw=0, label="estimate ± 1σ")
    ax.plot(c, e, "-o", color=color, ms=3, lw=1, label="estimate (crank only)")
    if true is not None:
        ax.plot(c, np.asarray(true, float) * scale, "k.--", ms=4, lw=0.8, label="truth")
    ax.set_xlabel("engine cycle [-]")
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
    return ax
