"""A run's pictures, animation, plots, ParaView script and report, from its results in memory."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..scene.motion import Coordinate
from . import series as S
from . import store

PICTURES = "pictures"
ANIMATION_MP4 = "animation.mp4"
ANIMATION_GIF = "animation.gif"
PARAVIEW_SCRIPT = "vtk/open_in_paraview.py"
PICTURES_SWITCH = "FIBREWRAP_PICTURES"
"""``FIBREWRAP_PICTURES=0``: no rendered pictures nor animation (figure.png by matplotlib),
for sweeps of many runs and for tests that do not look at them."""


@dataclass(frozen=True)
class Run:
    """What the outputs are drawn from (all in memory).

    Attributes
    ----------
    scene : Scene
    bodies : list of Body
    results : list of StepResult
        Every step, in order.
    folder : Path
        Where the files go (the results folder or its staging folder).
    depths : (steps, fibres) float or None
        The straight line's depth into bone at each step (``straight.csv``); None:
        computed from the bodies.
    """

    scene: object
    bodies: list
    results: list
    folder: Path
    depths: np.ndarray | None = None

    @property
    def fibre_names(self) -> list[str]:
        return [f.name for f in self.scene.fibres]

    @property
    def views(self) -> tuple:
        """The medial, anterior and posterior views of the scene's ``side``."""
        from .render import views_for  # noqa: PLC0415

        return views_for(self.scene.side)


@dataclass
class Derived:
    """The series the pictures and plots show (see :mod:`fibrewrap.results.series`)."""

    axis: Coordinate
    poses: np.ndarray
    series: S.FibreSeries
    loads: np.ndarray
    partners: list
    contacts: S.ContactMap
    jumps: list
    rest: np.ndarray


@dataclass
class Outputs:
    """What :func:`write_outputs` wrote.

    Attributes
    ----------
    files : dict of str to str
        Name -> path relative to the results folder.
    timings : dict of str to float
        Seconds: ``pictures``, ``animation``, ``report``.
    notes : list of str
        Messages printed (e.g. why there are no rendered pictures).
    jumps : list of Jump
    """

    files: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    jumps: list = field(default_factory=list)


def pictures_wanted() -> bool:
    """Whether to render pictures (not ``FIBREWRAP_PICTURES=0``)."""
    return os.environ.get(PICTURES_SWITCH, "1") != "0"


def prepare() -> None:
    """Start asking whether VTK can render here, in a child process beside the solve."""
    if pictures_wanted():
        from .render import start_probe  # noqa: PLC0415

        start_probe()


def derive(run: Run) -> Derived:
    """Every series of the run: axis, fibre series, loads on bodies, contacts, discontinuities."""
    from ..simulate import attachments, body_poses, rest_lengths, to_world  # noqa: PLC0415
    from .straight import step_depths  # noqa: PLC0415

    scene, results = run.scene, run.results
    poses = np.stack([body_poses(scene, r.step) for r in results])
    straight = []
    for p in poses:
        origins, inserts = attachments(scene, p)
        straight.append(np.linalg.norm(inserts - origins, axis=1))
    rest = rest_lengths(scene)
    depths = run.depths if run.depths is not None else step_depths(scene, run.bodies, results)
    series = S.fibre_series(results, straight, rest, depths)
    leaves = [(np.asarray(b.leaf_centers, float), np.asarray(b.leaf_radii, float))
              for b in run.bodies]  # fmt: skip
    partners = [
        S.contact_partners(
            r, [(to_world(q, c), rad) for q, (c, rad) in zip(p, leaves, strict=True)]
        )
        for r, p in zip(results, poses, strict=True)
    ]
    n_fibres = len(scene.fibres)
    contacts = S.ContactMap(
        body=[np.array([p[0][f] for p in partners]) for f in range(n_fibres)],
        fibre=[np.array([p[1][f] for p in partners]) for f in range(n_fibres)],
    )
    jumps = S.find_jumps(series, contacts, run.fibre_names, scene.body_names)
    return Derived(
        axis=S.motion_axis(scene),
        poses=poses,
        series=series,
        loads=S.body_loads(results, poses),
        partners=partners,
        contacts=contacts,
        jumps=jumps,
        rest=rest,
    )


def _say(text: str) -> None:
    tqdm.write(f"fibrewrap: {text}", file=sys.stderr)


def _frames(run: Run, d: Derived) -> list:
    from .pictures import contact_patches, frame_of  # noqa: PLC0415

    return [
        frame_of(r, p, contact_patches(r, body, run.bodies, p))
        for r, p, (body, _) in zip(run.results, d.poses, d.partners, strict=True)
    ]


def _bones(run: Run) -> list:
    """Every body's mesh in its own frame: (vertices (v, 3), faces (f, 3))."""
    return [(np.asarray(b.mesh.vertices, float), np.asarray(b.mesh.faces)) for b in run.bodies]


def step_label(d: Derived, step: int) -> str:
    """``"step 30, anterior drawer 5.00 mm"`` (the coordinate left out when there is none)."""
    at = d.axis.at(step)
    return at if at.startswith("step") else f"step {step}, {at}"


def tension_range(d: Derived) -> tuple[float, float]:
    """(0, the largest fibre force of the run) in N: the fixed scale of the tension colours."""
    top = float(np.nanmax(d.series.force)) if np.isfinite(d.series.force).any() else 1.0
    return 0.0, max(top, 1e-9)


def write_pictures(run: Run, d: Derived, frames, shown, title: str, quiet: bool) -> dict:
    """figure.png (three views at the shown steps, a colour per fibre) and pictures/."""
    from .pictures import PANEL_PX, compose, cut_row, render_panels  # noqa: PLC0415
    from .render import Renderer, framing  # noqa: PLC0415

    centre, half = framing(frames)
    renderer = Renderer((PANEL_PX, PANEL_PX), centre, half, _bones(run))
    clim = tension_range(d)
    chosen = {s: frames[i] for i, s in shown}
    labels = {s: step_label(d, s) for i, s in shown}
    meta = {"fibres": run.fibre_names, "units": run.scene.units, "size": renderer.size,
            "pixels_per_unit": renderer.pixels_per_unit}  # fmt: skip
    bar = tqdm(total=2 * len(chosen) * len(run.views), desc="pictures", unit="view", disable=quiet,
               leave=False)  # fmt: skip
    names = run.scene.body_names
    try:
        panels = render_panels(renderer, chosen, names, run.views, clim=clim, progress=bar.update)
        by_fibre, by_tension = panels["fibre"], panels["tension"]
    finally:
        renderer.close()
        bar.close()
    steps = list(chosen)
    files = {}
    layout = {}
    files["figure"] = store.atomic_save(
        run.folder / "figure.png",
        lambda tmp: layout.update(
            compose(tmp, by_fibre, steps, run.views, labels, meta, "fibre", clim, title)),
    )  # fmt: skip
    (run.folder / PICTURES).mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        grid = Path(tmp) / "tension.png"
        tension_layout = compose(grid, by_tension, steps, run.views, labels, meta, "tension", clim)
        # one PNG a view: its row of the grid, with the legend or the colour bar below
        for kind, source, rows in (("fibres", files["figure"], layout),
                                   ("tension", grid, tension_layout)):  # fmt: skip
            for view in run.views:
                name = f"{PICTURES}/{view.name}_{kind}.png"
                files[name] = store.atomic_save(
                    run.folder / name,
                    lambda out, s=source, r=rows, v=view: cut_row(s, r, v.name, out),
                )
    return files


def write_animation(run: Run, d: Derived, frames, quiet: bool) -> dict:
    """animation.mp4 (H.264) and animation.gif: every step, fibres coloured by tension."""
    from .pictures import ANIMATION_SIZE, animation_frames  # noqa: PLC0415
    from .pictures import write_animation as encode  # noqa: PLC0415
    from .render import Renderer, framing  # noqa: PLC0415

    centre, half = framing(frames)
    renderer = Renderer(ANIMATION_SIZE, centre, half, _bones(run), multi_samples=1)
    total = d.series.total_force
    captions = [
        f"{step_label(d, r.step)}\ntotal force {total[i]:.1f} N"
        if np.isfinite(total[i]) else f"{step_label(d, r.step)}\nnot converged"
        for i, r in enumerate(run.results)
    ]  # fmt: skip
    bar = tqdm(total=len(frames), desc="animation", unit="frame", disable=quiet, leave=False)

    def pictures():
        for pic in animation_frames(renderer, frames, captions, tension_range(d), run.views[0]):
            bar.update(1)
            yield pic

    mp4, gif = run.folder / ANIMATION_MP4, run.folder / ANIMATION_GIF
    tmp_mp4, tmp_gif = store.tmp_path(mp4), store.tmp_path(gif)
    try:
        encode(tmp_mp4, tmp_gif, pictures())
        for tmp, path in ((tmp_mp4, mp4), (tmp_gif, gif)):
            store.commit_tmp(tmp, path)
    finally:
        renderer.close()
        bar.close()
        for tmp in (tmp_mp4, tmp_gif):
            tmp.unlink(missing_ok=True)
    return {"animation": mp4, "animation_gif": gif}


def write_outputs(run: Run, *, title: str, figure_step: int | None, quiet: bool,
                  animation: bool, totals: dict) -> Outputs:  # fmt: skip
    """Write the pictures, the animation, the ParaView script and report.html.

    Parameters
    ----------
    run : Run
    title : str
        The report's title.
    figure_step : int or None
        The middle column of figure.png (default: the middle step of the motion).
    quiet : bool
        No progress bars.
    animation : bool
        Write animation.mp4 and animation.gif.
    totals : dict
        The report's totals table (label -> text).

    Returns
    -------
    Outputs
    """
    from .paraview import write_paraview_script  # noqa: PLC0415
    from .pictures import shown_steps  # noqa: PLC0415
    from .render import rendering_works, start_probe  # noqa: PLC0415

    wanted = pictures_wanted()
    if wanted:
        start_probe()  # meanwhile the series are derived (already started by prepare())
    out = Outputs()
    d = derive(run)
    out.jumps = d.jumps
    steps = [r.step for r in run.results]
    shown = shown_steps(len(steps))
    if figure_step is not None:
        shown = sorted({shown[0], steps.index(figure_step), shown[-1]})
    shown = [(i, steps[i]) for i in shown]
    t0 = time.perf_counter()
    problem = rendering_works() if wanted else f"{PICTURES_SWITCH}=0"
    frames = None
    if problem:
        out.notes.append(f"no rendered pictures: {problem}; figure.png drawn with matplotlib")
        if wanted:  # asked for and not to be had: say why
            _say(out.notes[-1])
        out.files["figure"] = _fallback_figure(run, d, shown[len(shown) // 2][0])
    else:
        frames = _frames(run, d)
        out.files.update(write_pictures(run, d, frames, shown, title, quiet))
    out.timings["pictures"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if animation and frames is not None:
        out.files.update(write_animation(run, d, frames, quiet))
        out.timings["animation"] = time.perf_counter() - t0
    out.files["paraview"] = write_paraview_script(
        run.folder / PARAVIEW_SCRIPT, run, tension_range(d)
    )
    t0 = time.perf_counter()
    out.files["report"] = _report(run, d, frames, title, totals, out)
    out.timings["report"] = time.perf_counter() - t0
    return out


def _fallback_figure(run: Run, d: Derived, index: int) -> Path:
    """figure.png without PyVista: matplotlib's 3D axes, one step in two views."""
    from ..simulate import to_world  # noqa: PLC0415
    from .figure import draw_step  # noqa: PLC0415

    r = run.results[index]
    label = step_label(d, r.step)
    meshes = [(to_world(q, np.asarray(b.mesh.vertices)), np.asarray(b.mesh.faces))
              for q, b in zip(d.poses[index], run.bodies, strict=True)]  # fmt: skip
    return store.atomic_save(
        run.folder / "figure.png",
        lambda tmp: draw_step(tmp, list(r.nodes), list(r.radii), list(r.node_contact_fibre),
                              list(r.node_contact_body), meshes,
                              title=f"{label} (lengths in {run.scene.units})"),
    )  # fmt: skip


def _report(run: Run, d: Derived, frames, title: str, totals: dict, out: Outputs) -> Path:
    from .report import report_sections, write_report  # noqa: PLC0415
    from .tables import steps_columns  # noqa: PLC0415

    with tempfile.TemporaryDirectory() as tmp:
        sections = report_sections(run, d, frames, Path(tmp), out)
        return write_report(run.folder, title, totals, sections, steps_columns(run.results))
