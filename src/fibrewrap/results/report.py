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


def write_report(
    out_dir: Path, title: str, summary: dict, figure: Path | None, steps: dict, fibres: dict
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
<h2>Over the steps</h2><div class="plots">{"".join(plots)}</div>
<h2>Steps</h2>
<table><tr>{head}</tr>{"".join(rows)}</table>
</body></html>
"""
    path = out_dir / "report.html"
    atomic_write_text(path, page)
    return path
