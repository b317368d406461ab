"""The interactive 3D view of report.html: the run's geometry as JSON and a WebGL viewer script."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from .render import BONE_COLOURS, FIBRE_COLOURS, TENSION_CMAP, View, node_tension

VIEWER_JS = Path(__file__).with_name("assets") / "viewer.js"
CMAP_STOPS = 9
"""Colours of the tension map passed to the viewer (linearly interpolated between)."""
CANVAS_HEIGHT_PX = 520


def yaw(view: View) -> float:
    """The viewer's camera yaw (about +y, rad) that looks from ``view.direction``; 0: from +z."""
    dx, _, dz = view.direction
    return float(np.arctan2(-dx, dz))


def _b64(values, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(values, dtype=dtype).tobytes()).decode("ascii")


def viewer_data(bodies, steps, labels, fibres, clim, centre, half_height) -> dict:
    """Everything the viewer draws, as plain data (arrays base64-encoded, little-endian).

    Parameters
    ----------
    bodies : list of (name, vertices (v, 3), faces (f, 3))
        Each body's mesh in its own frame, scene unit.
    steps : list of (poses (bodies, 4, 4), StepResult)
        Every step's body poses and its result.
    labels : list of str
        The caption of each step.
    fibres : list of (name, radius)
    clim : (float, float)
        The tension colour scale, N.
    centre : (3,) float
    half_height : float
        The view's first framing (scene unit).

    Returns
    -------
    dict
    """
    import matplotlib  # noqa: PLC0415

    cmap = matplotlib.colormaps[TENSION_CMAP]
    stops = [matplotlib.colors.to_hex(cmap(x)) for x in np.linspace(0, 1, CMAP_STOPS)]
    extent = max(float(np.linalg.norm(np.asarray(v, float), axis=1).max()) for _, v, _ in bodies)
    out_steps = []
    for (poses, r), label in zip(steps, labels, strict=True):
        nodes = [np.asarray(x, float) for x in r.nodes]
        out_steps.append({
            "step": int(r.step),
            "label": label,
            "poses": _b64(np.asarray(poses, float).reshape(-1), "<f4"),
            "nodes": [_b64(x.reshape(-1) if np.all(np.isfinite(x)) else [], "<f4") for x in nodes],
            "tension": [_b64(node_tension(t), "<f4") for t in r.tensions],
        })  # fmt: skip
    poses0 = np.asarray(steps[0][0], float)
    reach = max(float(np.linalg.norm(p[:3, 3] - centre)) for p in poses0) + extent
    return {
        "bodies": [
            {
                "name": n,
                "colour": BONE_COLOURS[b % len(BONE_COLOURS)],
                "vertices": _b64(np.asarray(v, float).reshape(-1), "<f4"),
                "faces": _b64(np.asarray(f).reshape(-1), "<u4"),
            }
            for b, (n, v, f) in enumerate(bodies)
        ],  # fmt: skip
        "fibres": [
            {"name": n, "radius": float(r), "colour": FIBRE_COLOURS[k % len(FIBRE_COLOURS)]}
            for k, (n, r) in enumerate(fibres)
        ],
        "steps": out_steps,
        "clim": [float(clim[0]), float(clim[1])],
        "colormap": stops,
        "view": {
            "centre": [float(c) for c in centre],
            "half_height": float(half_height),
            "yaw": 0.0,  # from +z (viewer_html turns it to the first view)
            "pitch": 0.0,
            "depth": 2.0 * reach,
        },  # fmt: skip
    }


def viewer_html(data: dict, views: tuple[View, ...], first: int = 0) -> str:
    """The viewer's HTML: canvas, slider, buttons, legend, colour bar and the script inline."""
    n = len(data["steps"])
    stops = ", ".join(data["colormap"])
    buttons = "".join(
        f'<button type="button" data-yaw="{yaw(v):.6f}">{html.escape(v.name)}</button>'
        for v in views
    )
    legend = "".join(
        f'<span class="key"><i style="background:{f["colour"]}"></i>{html.escape(f["name"])}</span>'
        for f in data["fibres"]
    )
    lo, hi = data["clim"]
    data = {**data, "view": {**data["view"], "yaw": yaw(views[0])}}  # the first view's camera
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    script = VIEWER_JS.read_text().replace("</script", "<\\/script")
    return f"""<div id="fibrewrap-viewer" data-state="loading">
<canvas id="fibrewrap-canvas" style="width:100%;height:{CANVAS_HEIGHT_PX}px"></canvas>
<div class="controls">
<label>step <input id="fibrewrap-step" type="range" min="0" max="{n - 1}" value="{first}"
 style="width:50%"></label> <span id="fibrewrap-caption"></span><br>
view: {buttons} &nbsp; colour: <select id="fibrewrap-colour">
<option value="tension">tension</option><option value="fibre">fibre</option></select>
&nbsp; drag to rotate, wheel to zoom
</div>
<div class="colourbar"><span>{lo:.0f} N</span>
<b style="background:linear-gradient(to right, {stops})"></b><span>{hi:.0f} N</span>
fibre tension</div>
<div class="legend">{legend}</div>
</div>
<script type="application/json" id="fibrewrap-data">{payload}</script>
<script>{script}</script>
"""
