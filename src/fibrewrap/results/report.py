"""The HTML report: one self-contained page with the 3D view, pictures, plots, flags and inputs.

Drawn from the step results held in memory (StepResults, the columns of ``steps.csv``
from :func:`fibrewrap.results.tables.steps_columns`), never read back from the files;
written beside and renamed into place.  Everything it shows is inside the file (images
and the video as data URIs, the 3D view's data and script inline): it works offline.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from .figure import plot_series
from .store import atomic_write_text

STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; max-width: 1400px; }
table { border-collapse: collapse; font-size: 0.85em; margin-bottom: 1em; }
td, th { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
td.text, th.text { text-align: left; }
tr.failed td { background: #fdd; }
.plots img { width: 48%; min-width: 380px; }
.wide img, figure img, video { max-width: 100%; }
#fibrewrap-viewer { border: 1px solid #ccc; padding: 4px; }
.colourbar b { display: inline-block; width: 240px; height: 12px; margin: 0 6px;
  vertical-align: middle; }
.legend .key { margin-right: 1em; } .legend i { display: inline-block; width: 24px;
  height: 8px; margin-right: 4px; vertical-align: middle; }
p.how { color: #555; font-size: 0.9em; margin-top: 0; }
"""


def data_uri(path: Path, mime: str) -> str:
    """The file ``path`` as a ``data:`` URI."""
    return f"data:{mime};base64,{base64.b64encode(Path(path).read_bytes()).decode('ascii')}"


def img(path: Path, alt: str) -> str:
    """An ``<img>`` of the PNG ``path``, embedded."""
    return f'<img alt="{html.escape(alt)}" src="{data_uri(path, "image/png")}">'


def table(header, rows, text_columns=()) -> str:
    """An HTML table; the columns in ``text_columns`` (indices) are left-aligned."""

    def cell(tag, k, v):
        cls = ' class="text"' if k in text_columns else ""
        return f"<{tag}{cls}>{html.escape(str(v))}</{tag}>"

    head = "".join(cell("th", k, c) for k, c in enumerate(header))
    body = "".join(
        "<tr>" + "".join(cell("td", k, v) for k, v in enumerate(r)) + "</tr>" for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def how(text: str) -> str:
    """One line on how to read what follows."""
    return f'<p class="how">{html.escape(text)}</p>'


def _steps_table(steps: dict) -> str:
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
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def _solver_plots(steps: dict, tmp: Path) -> str:
    """Contacts and solve time against the step (the solver's view of the run)."""
    x = steps["step"]
    contacts = {"fibre-fibre": steps["contacts_fibre_fibre"],
                "fibre-body": steps["contacts_fibre_body"]}  # fmt: skip
    a = plot_series(tmp / "contacts.png", x, contacts, "step", "active contacts", "Contacts")
    b = plot_series(tmp / "time.png", x, {"solve": 1e3 * steps["time_s"]}, "step",
                    "solve time (ms a step)", "Solve time")  # fmt: skip
    return img(a, "contacts") + img(b, "solve time")


def write_report(out_dir: Path, title: str, summary: dict, sections, steps: dict) -> Path:
    """Write ``report.html`` in ``out_dir``.

    Parameters
    ----------
    out_dir : Path
    title : str
    summary : dict
        Totals shown at the top (label -> value).
    sections : list of (heading, html)
        The body of the report, in order (:func:`report_sections`).
    steps : dict of str to array
        The columns of ``steps.csv`` (:func:`~fibrewrap.results.tables.steps_columns`).

    Returns
    -------
    Path
    """
    import tempfile  # noqa: PLC0415

    totals = "".join(
        f'<tr><th class="text">{html.escape(str(k))}</th>'
        f'<td class="text">{html.escape(str(v))}</td></tr>'
        for k, v in summary.items()
    )
    with tempfile.TemporaryDirectory() as tmp:
        solver = _solver_plots(steps, Path(tmp))
    body = "".join(f"<h2>{html.escape(h)}</h2>{content}" for h, content in sections)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<link rel="icon" href="data:,">
<style>{STYLE}</style></head><body>
<h1>{html.escape(title)}</h1>
<table>{totals}</table>
{body}
<h2>Solver</h2>{how("Active contacts and solve time of each step.")}
<div class="plots">{solver}</div>
<h2>Steps</h2>
{_steps_table(steps)}
</body></html>
"""
    path = Path(out_dir) / "report.html"
    atomic_write_text(path, page)
    return path


def report_sections(run, d, frames, tmp: Path, out) -> list[tuple[str, str]]:
    """The report's sections for a run (see :mod:`fibrewrap.results.outputs`).

    Parameters
    ----------
    run : outputs.Run
    d : outputs.Derived
    frames : list of Frame or None
        The rendered frames (None without PyVista): the 3D view's framing.
    tmp : Path
        A folder for the plots' PNGs (embedded, then deleted).
    out : outputs.Outputs
        The files written so far (figure, animation) and the notes.

    Returns
    -------
    list of (heading, html)
    """
    sections = [("3D view", _viewer_section(run, d, frames))]
    sections.append(("Pictures", _pictures_section(run, out)))
    sections.append(("Discontinuities", _jumps_section(run, d)))
    sections.append((f"Against the {d.axis.name}", _plots_section(run, d, tmp)))
    sections.append(("Inputs", _inputs_section(run, d)))
    return sections


def _viewer_section(run, d, frames) -> str:
    from .outputs import step_label, tension_range  # noqa: PLC0415
    from .render import framing  # noqa: PLC0415
    from .viewer import viewer_data, viewer_html  # noqa: PLC0415

    if frames:
        centre, half = framing(frames)
    else:
        pts = np.concatenate([np.asarray(x) for r in run.results for x in r.nodes])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        centre, half = pts.mean(axis=0), 0.65 * float(np.ptp(pts, axis=0).max())
    bodies = [(b.name, np.asarray(b.mesh.vertices), np.asarray(b.mesh.faces)) for b in run.bodies]
    steps = list(zip(d.poses, run.results, strict=True))
    labels = [
        f"{step_label(d, r.step)}, total force {d.series.total_force[i]:.1f} N"
        for i, r in enumerate(run.results)
    ]
    fibres = [(f.name, f.radius) for f in run.scene.fibres]
    data = viewer_data(bodies, steps, labels, fibres, tension_range(d), centre, half)
    return how(
        "Drag to rotate, wheel to zoom, the slider moves through the steps; lengths in "
        f"{run.scene.units}. The fibres are tubes of their spheres' radius."
    ) + viewer_html(data, run.views)


def _pictures_section(run, out) -> str:
    from .outputs import ANIMATION_MP4, PICTURES  # noqa: PLC0415

    parts = [f"<p>{html.escape(n)}</p>" for n in out.notes]
    fig = out.files.get("figure")
    if fig is not None and Path(fig).is_file():
        parts.append(
            how(
                "Rows: medial, anterior and posterior views; columns: the first, middle "
                "and last step. Fibres one colour each, dark discs where a fibre "
                "touches a bone, the bar a length on the bone."
            )  # fmt: skip
            + f'<figure class="wide">{img(fig, "figure")}</figure>'
        )
    mp4 = out.files.get("animation")
    if mp4 is not None and Path(mp4).is_file():
        parts.append(
            how(
                "The whole motion, fibres coloured by tension on one scale; the "
                "coordinate and the total force in the corner."
            )  # fmt: skip
            + f'<video controls loop muted src="{data_uri(mp4, "video/mp4")}"></video>'
        )
    if (run.folder / PICTURES).is_dir():
        names = sorted(p.name for p in (run.folder / PICTURES).glob("*.png"))
        parts.append(f"<p>One picture a view, by fibre and by tension, in {PICTURES}/: "
                     f"{html.escape(', '.join(names))}; {ANIMATION_MP4} (and .gif) beside "
                     "this report.</p>")  # fmt: skip
    return "".join(parts) or "<p>none</p>"


def _jumps_section(run, d) -> str:
    from .plots import jump_rows  # noqa: PLC0415
    from .series import JUMP_FACTOR  # noqa: PLC0415

    rule = how(f"A change of a fibre's force or length between two steps by more than "
               f"{JUMP_FACTOR:g} times its median change, ringed in red on the plots.")  # fmt: skip
    if not d.jumps:
        return rule + "<p>none</p>"
    rows = jump_rows(d.jumps, d.axis, run.scene.units)
    header = ("steps", d.axis.name, "fibre", "change", "contacts that changed")
    return rule + table(header, rows, text_columns=(2, 3, 4))


def _plots_section(run, d, tmp: Path) -> str:
    from . import plots  # noqa: PLC0415
    from .series import loaded_bodies  # noqa: PLC0415

    names, units = run.fibre_names, run.scene.units
    s, a, j = d.series, d.axis, d.jumps
    plots.force_plot(tmp / "force.png", a, s, names, j)
    plots.strain_plot(tmp / "strain.png", a, s, names, j)
    plots.length_against_plot(tmp / "wrapped.png", a, s, names, units, j)
    plots.depth_plot(tmp / "depth.png", a, s, names, units)
    plots.length_plot(tmp / "length.png", s, names, units, j)
    shown = {
        "force": "Fibre force",
        "strain": "Fibre strain",
        "wrapped": "Wrapped length and straight line",
        "depth": "How deep the straight line goes into bone",
        "length": "Wrapped against straight length",
    }
    parts = [img(tmp / f"{n}.png", alt) for n, alt in shown.items()]
    n_plots = len(parts)
    for b in loaded_bodies(d.loads, d.poses):
        body = run.scene.body_names[b]
        p = tmp / f"load_{b}.png"
        plots.load_plot(p, a, s.steps, d.loads[b], body, units)
        parts.append(f'<div class="wide">{img(p, f"load on {body}")}</div>')
    p = tmp / "contact_map.png"
    plots.contact_map_plot(p, d.contacts, s.steps, names, run.scene.body_names)
    ranges = table(
        ("fibre", f"length ({units})", f"straight line ({units})",
         f"straight line's depth in bone ({units})", "force (N)", f"{a.label} at max force"),
        plots.range_rows(s, a, names), text_columns=(0,),
    )  # fmt: skip
    return (
        how(
            f"x: the {a.label}. Force: each fibre's largest segment force and their sum; strain: "
            "the wrapped length over the rest length, minus one; the straight line: origin to "
            "insertion, as a path of two points without a wrap object is, and how deep it "
            "cuts into bone; loads: the resultant the fibres put on the bone, along the "
            "bone's own axes."
        )  # fmt: skip
        + ranges
        + f'<div class="plots">{"".join(parts[:n_plots])}</div>{"".join(parts[n_plots:])}'
        + how(
            "Contact map: a row a step, a column a node; the colour is the bone the node "
            "touches, a dot another fibre pressing on it."
        )  # fmt: skip
        + f'<div class="wide">{img(p, "contact map")}</div>'
    )


def _inputs_section(run, d) -> str:
    from .inputs import body_rows, fibre_rows, setting_rows  # noqa: PLC0415

    bodies = table(("body", "mesh", "faces", "sphere tree", "leaves", "max protrusion", "repair"),
                   body_rows(run.scene, run.bodies), text_columns=(0, 1, 3, 6))  # fmt: skip
    fibres = table(("fibre", "origin", "insertion", "material", "rest length", "spheres", "radius"),
                   fibre_rows(run.scene, d.rest), text_columns=(0, 1, 2, 3))  # fmt: skip
    settings = table(("setting", "value"), setting_rows(run.scene), text_columns=(0, 1))
    return (how("Max protrusion: how far the bone's leaf spheres stand out of its mesh.")
            + bodies + fibres + settings)  # fmt: skip
