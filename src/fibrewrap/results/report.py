"""The HTML report: one self-contained page with the steps table, plots over steps and the figure.

Drawn from the step results held in memory (the columns of ``steps.csv`` and
``fibres.csv``, see :func:`fibrewrap.results.tables.steps_columns`), never read back from
the files; written beside and renamed into place.
"""

from __future__ import annotations

import base64
import html
import tempfile
from pathlib import Path

import numpy as np

from .figure import plot_series
from .store import atomic_write_text


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _per_fibre(table, value: str):
    """{fibre name: (steps, values)} from a table with step, fibre and ``value`` columns."""
    out = {}
    for name in dict.fromkeys(table["fibre"]):
        rows = table["fibre"] == name
        out[str(name)] = (table["step"][rows], table[value][rows])
    return out


def _against_coordinate(tmp: Path, x, xlabel: str, fibres: dict, units: str) -> list[str]:
    """Plots against the motion's coordinate: length beside straight line, tension, depth.

    Each fibre's wrapped length (solid) beside its straight line (dashed), its tension, and
    how deep the straight line goes into bone; one PNG each in ``tmp``, as ``<img>`` tags.
    """
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = list(dict.fromkeys(fibres["fibre"]))
    out = []
    for key, ylabel, title in (
        ("length", f"length ({units})", "Wrapped length (solid) and straight line (dashed)"),
        ("max_force", "tension (N)", "Fibre tension"),
        ("straight_depth", f"depth ({units})", "How deep the straight line goes into bone"),
    ):
        fig, ax = plt.subplots(figsize=(6.2, 3.6), dpi=100)
        for k, name in enumerate(names):
            rows = fibres["fibre"] == name
            colour = f"C{k % 10}"
            ax.plot(x[fibres["step"][rows].astype(int)], fibres[key][rows], color=colour,
                    linewidth=1.2, label=str(name))  # fmt: skip
            if key == "length":
                ax.plot(x[fibres["step"][rows].astype(int)], fibres["straight_length"][rows],
                        color=colour, linewidth=1.0, linestyle="--")  # fmt: skip
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        path = Path(tmp) / f"coord_{key}.png"
        fig.savefig(path)
        plt.close(fig)
        out.append(_img(path, title))
    return out


def _fibre_table(fibres: dict, x, xlabel: str, units: str) -> str:
    """Per fibre: the range of length, straight length, depth and tension over the motion."""
    head = (f"<tr><th>fibre</th><th>length ({units})</th><th>straight line ({units})</th>"
            f"<th>straight line's depth in bone ({units})</th><th>tension (N)</th>"
            f"<th>{html.escape(xlabel)} at max tension</th></tr>")  # fmt: skip
    rows = []
    for name in dict.fromkeys(fibres["fibre"]):
        r = fibres["fibre"] == name
        force = fibres["max_force"][r]
        at = (
            x[int(fibres["step"][r][int(np.nanargmax(force))])]
            if np.any(np.isfinite(force))
            else np.nan
        )
        cells = [html.escape(str(name))]
        for key in ("length", "straight_length", "straight_depth", "max_force"):
            v = fibres[key][r]
            cells.append(f"{np.nanmin(v):.4g} to {np.nanmax(v):.4g}")
        cells.append(f"{at:.4g}")
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _against_section(tmp: Path, steps: dict, fibres: dict, coordinate, units: str) -> str:
    """The HTML section of plots and ranges against the motion's coordinate (or the step)."""
    if "straight_depth" not in fibres:
        return ""
    if coordinate is not None:
        cx, xlabel = np.asarray(coordinate.values, float), coordinate.name
        xlabel += f" ({coordinate.unit})" if coordinate.unit else ""
    else:
        cx, xlabel = np.arange(len(steps["step"]), dtype=float), "step"
    pics = _against_coordinate(tmp, cx, xlabel, fibres, units)
    return (
        f"<h2>Against {html.escape(xlabel)}</h2>{_fibre_table(fibres, cx, xlabel, units)}"
        f'<div class="plots">{"".join(pics)}</div>'
    )


def write_report(
    out_dir: Path,
    title: str,
    summary: dict,
    figure: Path | None,
    steps: dict,
    fibres: dict,
    coordinate=None,
    units: str = "",
) -> Path:
    """Write ``report.html`` in ``out_dir``.

    Parameters
    ----------
    out_dir : Path
    title : str
    summary : dict
        Totals shown at the top (label -> value).
    figure : Path or None
        The figure PNG to embed.
    steps, fibres : dict of str to array
        The columns of ``steps.csv`` and ``fibres.csv`` (a column a key), from
        :func:`~fibrewrap.results.tables.steps_columns` and
        :func:`~fibrewrap.results.tables.fibres_columns`.

    Returns
    -------
    Path
    """
    out_dir = Path(out_dir)
    lengths = _per_fibre(fibres, "length")
    forces = _per_fibre(fibres, "max_force")
    plots = []
    with tempfile.TemporaryDirectory() as tmp:
        specs = [
            ("length", {k: v[1] for k, v in lengths.items()}, "fibre length", "Fibre length"),
            ("force", {k: v[1] for k, v in forces.items()}, "max force (N)", "Fibre force"),
            (
                "contacts",
                {
                    "fibre-fibre": steps["contacts_fibre_fibre"],
                    "fibre-body": steps["contacts_fibre_body"],
                },
                "active contacts",
                "Contacts",
            ),
            ("time", {"solve": 1e3 * steps["time_s"]}, "ms per step", "Solve time"),
        ]
        for name, series, ylabel, plot_title in specs:
            x = steps["step"] if name in ("contacts", "time") else next(iter(lengths.values()))[0]
            p = plot_series(Path(tmp) / f"{name}.png", x, series, "step", ylabel, plot_title)
            plots.append(_img(p, plot_title))
        against = _against_section(Path(tmp), steps, fibres, coordinate, units)

    head = "".join(f"<th>{html.escape(c)}</th>" for c in steps)
    rows = []
    for i in range(len(steps["step"])):
        cells = []
        for c, col in steps.items():
            v = col[i]
            if isinstance(v, str | np.str_):
                text = str(v)
            elif c in ("step", "cycles", "iterations", "converged") or c.startswith("contacts"):
                text = f"{int(v)}"
            elif c == "time_s":
                text = f"{1e3 * v:.2f} ms"
            else:
                text = f"{v:.4g}"
            cells.append(f"<td>{html.escape(text)}</td>")
        cls = "" if steps["converged"][i] else ' class="failed"'
        rows.append(f"<tr{cls}>{''.join(cells)}</tr>")
    totals = "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>"
        for k, v in summary.items()
    )
    fig_html = _img(figure, "figure") if figure is not None and Path(figure).is_file() else ""
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; font-size: 0.85em; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; text-align: right; }}
tr.failed td {{ background: #fdd; }}
.plots img {{ width: 48%; min-width: 380px; }}
figure img {{ max-width: 100%; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<table>{totals}</table>
<h2>Figure</h2><figure>{fig_html}</figure>
{against}
<h2>Over the steps</h2><div class="plots">{"".join(plots)}</div>
<h2>Steps</h2>
<table><tr>{head}</tr>{"".join(rows)}</table>
</body></html>
"""
    path = out_dir / "report.html"
    atomic_write_text(path, page)
    return path
