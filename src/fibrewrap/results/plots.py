"""Plots against the motion's coordinate: forces, strains, lengths, depths, loads, contacts."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from ..scene.motion import Coordinate  # noqa: E402
from .render import FIBRE_COLOURS  # noqa: E402
from .series import MOMENT_UNITS, ContactMap, FibreSeries, Jump  # noqa: E402

FIGSIZE = (6.4, 3.6)
DPI = 100
JUMP_STYLE = {"marker": "o", "ms": 11, "mfc": "none", "mec": "red", "mew": 1.6, "ls": ""}
"""How a discontinuity is marked: a red ring round the point after the jump."""
MARGINS = {"left": 0.12, "right": 0.97, "bottom": 0.15, "top": 0.9}
"""Where the axes of a plot sit in its figure (fractions)."""
PNG_COMPRESSION = 3
LEGEND_INSIDE = 8
"""Most legend entries drawn inside a plot's axes (more go to the right of them)."""
LEGEND_ROWS = 14
"""Most rows of a legend beside the axes (more: two columns)."""
CONTACT_BODY_COLOURS = ("#8c6d31", "#393b79", "#637939", "#843c39", "#7b4173")
"""The contact map's colour of each body touched (free nodes white)."""


def _colour(f: int) -> str:
    return FIBRE_COLOURS[f % len(FIBRE_COLOURS)]


def drawn(fig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{line label: (x, y)} of every labelled line drawn in ``fig`` (what a plot shows).

    Keyed ``"AXES TITLE|LABEL"`` (``LABEL`` alone for untitled axes); a discontinuity
    mark's label is ``"jump FIBRE"``.
    """
    out = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            label = line.get_gid() or line.get_label()
            if not label.startswith("_"):
                xy = np.asarray(line.get_xydata(), float)
                out[f"{ax.get_title()}|{label}" if ax.get_title() else label] = (xy[:, 0], xy[:, 1])
    return out


def _save(fig, path: Path, margins=None) -> dict:
    """Save ``fig`` as the PNG ``path``; return what it shows (:func:`drawn`).

    Fixed margins (``subplots_adjust`` keywords, default :data:`MARGINS`) instead of a
    tight layout, which costs more than drawing the plot (runs are many in a sweep).
    """
    data = drawn(fig)
    fig.subplots_adjust(**(margins or MARGINS))
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESSION})
    plt.close(fig)
    return data


def _legend(ax) -> dict:
    """The plot's legend: inside its axes for a few entries, else to their right.

    Returns
    -------
    dict
        The margins for :func:`_save` (a right margin for a legend outside).
    """
    n = len(ax.get_legend_handles_labels()[0])
    if n <= LEGEND_INSIDE:
        ax.legend(fontsize=8, ncol=2)
        return MARGINS
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False,
              ncol=1 + (n > LEGEND_ROWS))  # fmt: skip
    return {**MARGINS, "right": 0.97 - (0.17 if n <= LEGEND_ROWS else 0.32)}


def _mark_jumps(ax, x, values, steps, jumps, fibre: str, quantity: str) -> None:
    """Red rings on the points after this fibre's jumps in ``quantity``."""
    at = [int(np.searchsorted(steps, j.step)) for j in jumps
          if j.fibre == fibre and j.quantity == quantity]  # fmt: skip
    if at:
        ax.plot(np.asarray(x)[at], np.asarray(values)[at], **JUMP_STYLE, label="_jump",
                gid=f"jump {fibre}")  # fmt: skip


def _jump_legend(ax, jumps) -> None:
    if jumps:
        ax.plot([], [], **JUMP_STYLE, label="discontinuity")


def force_plot(path: Path, axis: Coordinate, series: FibreSeries, names, jumps) -> dict:
    """Each fibre's force and the total against the motion's coordinate (N)."""
    fig, ax = plt.subplots(figsize=FIGSIZE)
    x = axis.values[series.steps]
    for f, name in enumerate(names):
        ax.plot(x, series.force[f], ".-", color=_colour(f), lw=1.2, label=name)
        _mark_jumps(ax, x, series.force[f], series.steps, jumps, name, "force")
    ax.plot(x, series.total_force, "--", color="black", lw=1.2, label="total")
    _jump_legend(ax, [j for j in jumps if j.quantity == "force"])
    ax.set(xlabel=axis.label, ylabel="force (N)", title="Fibre force")
    ax.grid(alpha=0.3)
    return _save(fig, path, _legend(ax))


def strain_plot(path: Path, axis: Coordinate, series: FibreSeries, names, jumps) -> dict:
    """Each fibre's strain (length over rest length, minus one) in percent."""
    fig, ax = plt.subplots(figsize=FIGSIZE)
    x = axis.values[series.steps]
    for f, name in enumerate(names):
        ax.plot(x, 100.0 * series.strain[f], ".-", color=_colour(f), lw=1.2, label=name)
        _mark_jumps(ax, x, 100.0 * series.strain[f], series.steps, jumps, name, "length")
    _jump_legend(ax, [j for j in jumps if j.quantity == "length"])
    ax.set(xlabel=axis.label, ylabel="strain (%)", title="Fibre strain (wrapped length / rest - 1)")
    ax.grid(alpha=0.3)
    return _save(fig, path, _legend(ax))


def length_plot(path: Path, series: FibreSeries, names, units: str, jumps) -> dict:
    """Each fibre's wrapped length against its straight length; the diagonal: no wrapping."""
    fig, ax = plt.subplots(figsize=FIGSIZE)
    for f, name in enumerate(names):
        ax.plot(series.straight[f], series.length[f], ".-", color=_colour(f), lw=1.2, label=name)
        _mark_jumps(ax, series.straight[f], series.length[f], series.steps, jumps, name, "length")
    lo = np.nanmin(series.straight)
    hi = np.nanmax(np.r_[series.straight.ravel(), series.length.ravel()])
    ax.plot([lo, hi], [lo, hi], ":", color="0.4", label="_diagonal")
    ax.text(hi, hi, " straight", fontsize=7, color="0.4", va="top", ha="right")
    _jump_legend(ax, [j for j in jumps if j.quantity == "length"])
    ax.set(xlabel=f"straight length, origin to insertion ({units})",
           ylabel=f"wrapped length ({units})", title="Wrapped against straight length")  # fmt: skip
    ax.grid(alpha=0.3)
    return _save(fig, path, _legend(ax))


def length_against_plot(path: Path, axis: Coordinate, series: FibreSeries, names, units: str,
                        jumps) -> dict:  # fmt: skip
    """Each fibre's wrapped length (solid) beside its straight line (dashed), scene unit.

    The straight line is what OpenSim or MuJoCo give two path points without a wrap
    object; the gap between the two curves is the length the wrap adds.
    """
    fig, ax = plt.subplots(figsize=FIGSIZE)
    x = axis.values[series.steps]
    for f, name in enumerate(names):
        ax.plot(x, series.length[f], ".-", color=_colour(f), lw=1.2, label=name)
        ax.plot(x, series.straight[f], "--", color=_colour(f), lw=1.0, label="_straight",
                gid=f"{name} straight")  # fmt: skip
        _mark_jumps(ax, x, series.length[f], series.steps, jumps, name, "length")
    ax.plot([], [], "--", color="0.4", lw=1.0, label="straight line")
    _jump_legend(ax, [j for j in jumps if j.quantity == "length"])
    ax.set(xlabel=axis.label, ylabel=f"length ({units})",
           title="Wrapped length (solid) and straight line (dashed)")  # fmt: skip
    ax.grid(alpha=0.3)
    return _save(fig, path, _legend(ax))


def depth_plot(path: Path, axis: Coordinate, series: FibreSeries, names, units: str) -> dict:
    """How deep each fibre's straight line goes into bone (``straight.csv``), scene unit."""
    fig, ax = plt.subplots(figsize=FIGSIZE)
    x = axis.values[series.steps]
    for f, name in enumerate(names):
        ax.plot(x, series.depth[f], ".-", color=_colour(f), lw=1.2, label=name)
    ax.set(xlabel=axis.label, ylabel=f"depth ({units})",
           title="How deep the straight line goes into bone")  # fmt: skip
    ax.grid(alpha=0.3)
    return _save(fig, path, _legend(ax))


def load_plot(
    path: Path, axis: Coordinate, steps, loads: np.ndarray, body: str, units: str
) -> dict:
    """The fibres' force (N) and moment on one body, in the body's own frame.

    Parameters
    ----------
    loads : (steps, 6) float
        ``fx, fy, fz, mx, my, mz`` along the body's axes (moments about its origin).
    """
    fig, (top, bottom) = plt.subplots(1, 2, figsize=(2 * FIGSIZE[0] * 0.8, FIGSIZE[1]))
    x = axis.values[np.asarray(steps)]
    moment = MOMENT_UNITS.get(units, f"N·{units}")
    for k, c in enumerate("xyz"):
        top.plot(x, loads[:, k], ".-", lw=1.1, label=f"F{c}")
        bottom.plot(x, loads[:, 3 + k], ".-", lw=1.1, label=f"M{c}")
    top.plot(x, np.linalg.norm(loads[:, :3], axis=1), "--", color="black", lw=1.1, label="|F|")
    bottom.plot(x, np.linalg.norm(loads[:, 3:], axis=1), "--", color="black", lw=1.1, label="|M|")
    top.set(xlabel=axis.label, ylabel="force (N)", title=f"Force on the {body} (its frame)")
    bottom.set(xlabel=axis.label, ylabel=f"moment ({moment})",
               title=f"Moment on the {body} about its origin")  # fmt: skip
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=4)
    return _save(fig, path, {**MARGINS, "left": 0.07, "right": 0.98, "wspace": 0.25})


def contact_map_plot(path: Path, contacts: ContactMap, steps, fibre_names, body_names) -> dict:
    """Per fibre an image: node along x, step along y, coloured by the bone touched.

    A dot marks a node pressed by another fibre, in that fibre's colour.

    Returns
    -------
    dict
        ``{fibre name: (body (steps, n) int, fibre (steps, n) int)}``: the images drawn.
    """
    n = len(fibre_names)
    fig, axes = plt.subplots(1, n, figsize=(max(3.0 * n, 6.0), 4.6), squeeze=False, sharey=True)
    colours = ["white"] + [CONTACT_BODY_COLOURS[b % len(CONTACT_BODY_COLOURS)]
                           for b in range(len(body_names))]  # fmt: skip
    cmap = ListedColormap(colours)
    steps = np.asarray(steps)
    out = {}
    for f, (ax, name) in enumerate(zip(axes[0], fibre_names, strict=True)):
        body, fibre = contacts.body[f], contacts.fibre[f]
        extent = (-0.5, body.shape[1] - 0.5, steps[-1] + 0.5, steps[0] - 0.5)
        ax.imshow(body + 1, cmap=cmap, vmin=-0.5, vmax=len(body_names) + 0.5, aspect="auto",
                  interpolation="nearest", extent=extent)  # fmt: skip
        for g in range(n):
            s, k = np.nonzero(fibre == g)
            if len(s):
                ax.plot(k, steps[s], "o", ms=2.2, color=_colour(g), label="_dots")
        ax.set(title=name, xlabel="node")
        out[name] = (body.copy(), fibre.copy())
    axes[0][0].set_ylabel("step")
    handles = [plt.Rectangle((0, 0), 1, 1, fc=colours[b + 1], label=f"touches {nm}")
               for b, nm in enumerate(body_names)]  # fmt: skip
    handles += [plt.Line2D([], [], marker="o", ls="", color=_colour(g), label=f"pressed by {nm}")
                for g, nm in enumerate(fibre_names)]  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=8,
               frameon=False)  # fmt: skip
    fig.suptitle("Contact map: what each node touches at each step", fontsize=10)
    _save(fig, path, {"left": 0.06, "right": 0.98, "bottom": 0.22, "top": 0.88, "wspace": 0.08})
    return out


def jump_rows(jumps: list[Jump], axis: Coordinate, units: str) -> list[tuple[str, ...]]:
    """The report's table of discontinuities: steps, coordinate, fibre, change, contacts."""
    rows = []
    for j in jumps:
        unit = "N" if j.quantity == "force" else units
        rows.append((
            f"{j.step - 1} → {j.step}",
            f"{axis.values[j.step - 1]:.4g} → {axis.values[j.step]:.4g} {axis.unit}".strip(),
            j.fibre,
            f"{j.quantity}: {j.before:.4g} → {j.after:.4g} {unit} "
            f"({j.ratio:.1f}× the median change)",
            j.contacts,
        ))  # fmt: skip
    return rows


def range_rows(series: FibreSeries, axis: Coordinate, names) -> list[tuple[str, ...]]:
    """Per fibre: the range of its length, straight line, depth and force over the motion,
    and the coordinate where its force is largest."""
    rows = []
    for f, name in enumerate(names):
        force = series.force[f]
        top = series.steps[int(np.nanargmax(force))] if np.isfinite(force).any() else None
        cells = [name]
        for v in (series.length[f], series.straight[f], series.depth[f], force):
            cells.append(f"{np.nanmin(v):.4g} to {np.nanmax(v):.4g}" if np.isfinite(v).any()
                         else "none")  # fmt: skip
        cells.append(f"{axis.values[top]:.4g}" if top is not None else "none")
        rows.append(tuple(cells))
    return rows
