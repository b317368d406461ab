"""A pvpython script beside steps.pvd: the series opened in ParaView with the report's colours."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import store
from .render import BONE_COLOURS, TENSION_CMAP

TEMPLATE = '''"""Open this run's VTK series in ParaView, coloured as in report.html.

    pvpython open_in_paraview.py [--screenshot FILE.png]

or, in ParaView's Python shell: exec(open("open_in_paraview.py").read()).
Bones are shaded by body ({bones}); the fibres are tubes of their spheres' radius,
coloured by tension (N) on the run's fixed scale {lo:g} to {hi:g} N ({cmap}). Written by
fibrewrap; the series is steps.pvd beside this file (one time step a motion step).
"""

import os
import sys

from paraview.simple import (  # noqa: F401 (pvpython)
    GetActiveViewOrCreate, GetAnimationScene, GetColorTransferFunction, PVDReader, Render,
    SaveScreenshot, Show, Threshold, Tube,
)

HERE = os.path.dirname(os.path.abspath(__file__))
SETTINGS = {settings}


def threshold(source, array, low, high):
    """The cells whose points all have ``array`` in [low, high] (ParaView 5.10+ and older)."""
    t = Threshold(Input=source)
    t.Scalars = ["POINTS", array]
    try:
        t.LowerThreshold, t.UpperThreshold = low, high
    except AttributeError:
        t.ThresholdRange = [low, high]
    return t


series = PVDReader(FileName=os.path.join(HERE, "steps.pvd"))
bones = threshold(series, "body", 0, len(SETTINGS["bodies"]) - 1)
fibres = threshold(series, "fibre", 0, 1e9)
tubes = Tube(Input=fibres)
tubes.Scalars = ["POINTS", "radius"]
tubes.VaryRadius = "By Absolute Scalar"
tubes.Radius = 1.0
tubes.RadiusFactor = 1.0
tubes.NumberofSides = 16

view = GetActiveViewOrCreate("RenderView")
view.Background = [1.0, 1.0, 1.0]
try:
    view.UseColorPaletteForBackground = 0
except AttributeError:
    pass
shown = Show(bones, view)
shown.ColorArrayName = ["POINTS", "body"]
body_lut = GetColorTransferFunction("body")
body_lut.InterpretValuesAsCategories = 1
body_lut.Annotations = sum([[str(i), n] for i, n in enumerate(SETTINGS["bodies"])], [])
body_lut.IndexedColors = sum(SETTINGS["bone_rgb"], [])
shown.LookupTable = body_lut

fib = Show(tubes, view)
fib.ColorArrayName = ["POINTS", "tension"]
lut = GetColorTransferFunction("tension")
lut.ApplyPreset(SETTINGS["cmap"], True)
lut.RescaleTransferFunction(*SETTINGS["clim"])
lut.AutomaticRescaleRangeMode = "Never"
fib.LookupTable = lut
fib.SetScalarBarVisibility(view, True)

centre, d, up = SETTINGS["centre"], SETTINGS["direction"], SETTINGS["up"]
view.CameraFocalPoint = centre
view.CameraPosition = [centre[k] + 10 * SETTINGS["half_height"] * d[k] for k in range(3)]
view.CameraViewUp = up
view.CameraParallelProjection = 1
view.CameraParallelScale = SETTINGS["half_height"]
scene = GetAnimationScene()
scene.UpdateAnimationUsingDataTimeSteps()
Render(view)
if "--screenshot" in sys.argv:
    SaveScreenshot(sys.argv[sys.argv.index("--screenshot") + 1], view, ImageResolution=[800, 600])
'''

PV_PRESETS = {"plasma": "Plasma (matplotlib)", "viridis": "Viridis (matplotlib)"}
"""ParaView's names of the matplotlib colour maps."""


def _rgb(colour: str) -> list[float]:
    return [int(colour[k : k + 2], 16) / 255 for k in (1, 3, 5)]


def paraview_settings(run, clim, centre, half_height) -> dict:
    """The script's settings: bodies and their colours, tension scale, the medial camera."""
    names = run.scene.body_names
    return {
        "bodies": names,
        "bone_rgb": [_rgb(BONE_COLOURS[b % len(BONE_COLOURS)]) for b in range(len(names))],
        "cmap": PV_PRESETS.get(TENSION_CMAP, TENSION_CMAP),
        "clim": [float(clim[0]), float(clim[1])],
        "centre": [float(c) for c in centre],
        "half_height": float(half_height),
        "direction": list(run.views[0].direction),
        "up": list(run.views[0].up),
    }


def write_paraview_script(path: Path, run, clim) -> Path:
    """Write the pvpython script ``path`` (beside ``steps.pvd``) for ``run``'s series."""
    pts = np.concatenate([np.asarray(x, float) for r in run.results for x in r.nodes])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        pts = np.zeros((1, 3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    settings = paraview_settings(run, clim, 0.5 * (lo + hi), 0.65 * float(np.max(hi - lo)) + 1e-9)
    text = TEMPLATE.format(
        settings=json.dumps(settings, indent=4),
        bones=", ".join(run.scene.body_names),
        lo=clim[0],
        hi=clim[1],
        cmap=settings["cmap"],
    )
    return store.atomic_write_text(path, text)
