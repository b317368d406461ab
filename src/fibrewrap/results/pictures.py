"""figure.png, pictures/ and the animation: rendered steps composed with names, scale and legend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .render import (  # noqa: E402
    FIBRE_COLOURS,
    LABEL_MIN_PX,
    PATCH_COLOUR,
    TENSION_CMAP,
    Frame,
    Renderer,
    View,
    label_points,
    nice_length,
)

PANEL_PX = 520
"""Width and height of one rendered panel of figure.png, pixels."""
ANIMATION_SIZE = (800, 592)
"""Width and height of the animation, pixels (multiples of 16 for the video codec)."""
ANIMATION_FPS = 12
GIF_SCALE = 2
"""The GIF is the animation shrunk by this factor (it holds 256 colours a frame)."""
SCALE_BAR_FRACTION = 0.25
"""The scale bar is at most this fraction of a panel's width."""
SCALE_BAR_BOX = (0.0, 0.86, 0.05 + SCALE_BAR_FRACTION + 0.04, 1.0)
"""The corner of a panel that the scale bar and its label take (fractions, y down): no
bone is named there."""
DPI = 100
ID_SCALE = 2
"""The pictures that place the bones' names are this many times smaller than the panels."""
PNG_COMPRESSION = 3
"""zlib level of the pictures' PNGs (6, the default, takes twice as long for 5 % less)."""
LABEL_CHAR_PX = 6.0
"""About the width of a character of a bone's name (8 pt at :data:`DPI`), pixels."""
LABEL_PAD_PX = 6.0
"""The padding of a name's box and its edge, pixels."""
CORNER_UPPER_LEFT = 2
"""vtkCornerAnnotation's index of the upper left corner."""


def shown_steps(n_steps: int) -> list[int]:
    """The first, middle and last step (fewer for a shorter motion)."""
    return sorted({0, (n_steps - 1) // 2, n_steps - 1})


def frame_of(result, poses, patches) -> Frame:
    """The :class:`Frame` of one StepResult, its bodies' poses and its contact patches."""
    return Frame(
        poses=np.asarray(poses, float),
        nodes=[np.asarray(x, float) for x in result.nodes],
        radii=[np.asarray(r, float) for r in result.radii],
        tensions=[np.asarray(t, float) for t in result.tensions],
        patches=patches,
    )


def contact_patches(result, partners, bodies, poses) -> tuple:
    """Where the fibres touch the bones at one step: points on the meshes, normals, radii.

    Parameters
    ----------
    result : StepResult
    partners : list of (n_i,) int
        Per fibre and node, the body it touches (-1: none), from
        :func:`fibrewrap.results.series.contact_partners`.
    bodies : list of Body
        Their meshes in their own frame.
    poses : (bodies, 4, 4) float

    Returns
    -------
    points, normals : (k, 3) float
        World frame; the normal points from the surface to the node.
    radii : (k,) float
        The touching spheres' radii.
    """
    from ..mesh.proximity import closest_point  # noqa: PLC0415

    points, normals, radii = [], [], []
    for b, body in enumerate(bodies):
        nodes, r = [], []
        for f, who in enumerate(partners):
            k = np.flatnonzero(np.asarray(who) == b)
            nodes.append(np.asarray(result.nodes[f], float)[k])
            r.append(np.asarray(result.radii[f], float)[k])
        nodes = np.concatenate(nodes)
        if not len(nodes):
            continue
        rot, shift = poses[b][:3, :3], poses[b][:3, 3]
        local = (nodes - shift) @ rot  # into the body's frame
        near, _, _ = closest_point(body.mesh, local)
        world = near @ rot.T + shift
        n = nodes - world
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        points.append(world)
        normals.append(n)
        radii.append(np.concatenate(r))
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(points), np.concatenate(normals), np.concatenate(radii)


def _scale_bar(ax, size, pixels_per_unit: float, units: str) -> None:
    """A bar of a round length in the panel's lower left corner, labelled with its unit."""
    w, h = size
    length = nice_length(SCALE_BAR_FRACTION * w / pixels_per_unit)
    px = length * pixels_per_unit
    x0, y0 = 0.05 * w, 0.94 * h
    ax.plot([x0, x0 + px], [y0, y0], color="black", linewidth=3, solid_capstyle="butt")
    ax.text(x0 + 0.5 * px, y0 - 0.02 * h, f"{length:g} {units}", ha="center", va="bottom",
            fontsize=8)  # fmt: skip


def _bone_labels(ids: Renderer, scale: float, views, frame: Frame, names) -> dict:
    """{view name: [(bone name, (x, y) pixels)]}: where each bone seen is labelled.

    ``ids`` renders the flat-colour pictures, ``scale`` times smaller than the panels.
    """
    ids.draw_ids(frame)
    out = {}
    for view in views:
        seen = label_points(ids.shot(view), len(frame.poses), LABEL_MIN_PX / scale,
                            keep_out=SCALE_BAR_BOX)  # fmt: skip
        out[view.name] = [(names[b], scale * at) for b, at in seen]
    return out


def _legend(fig, fibre_names, colour_by: str, clim) -> None:
    """One colour per fibre with a legend, or a colour bar of tension."""
    patch = plt.Line2D([], [], marker="o", ls="", color=PATCH_COLOUR, label="contact on bone")
    if colour_by == "tension":
        sm = plt.cm.ScalarMappable(cmap=TENSION_CMAP, norm=plt.Normalize(*clim))
        cax = fig.add_axes((0.3, 0.035, 0.4, 0.02))
        fig.colorbar(sm, cax=cax, orientation="horizontal", label="fibre tension (N)")
        fig.legend(handles=[patch], loc="lower right", frameon=False, fontsize=9)
        return
    handles = [
        plt.Line2D([], [], color=FIBRE_COLOURS[f % len(FIBRE_COLOURS)], linewidth=5, label=n)
        for f, n in enumerate(fibre_names)
    ]
    fig.legend(handles=[*handles, patch], loc="lower center", ncol=len(handles) + 1,
               frameon=False, fontsize=9)  # fmt: skip


def render_panels(renderer: Renderer, frames: dict, names, views,
                  modes=("fibre", "tension"), clim=(0.0, 1.0), progress=None) -> dict:  # fmt: skip
    """Render every frame from every view, in each colouring.

    Parameters
    ----------
    renderer : Renderer
    frames : dict of int to Frame
        By step.
    names : list of str
        The bodies' names (labelled where they are seen).
    views : sequence of View
    modes : sequence of {"fibre", "tension"}
        Colour the fibres one colour each, or by tension.
    clim : (float, float)
        The tension range of the colour scale, N.
    progress : callable or None
        Called after each panel.

    Returns
    -------
    dict
        ``{mode: {(step, view name): (picture (h, w, 3) uint8, [(bone name, (x, y))])}}``.
    """
    out = {mode: {} for mode in modes}
    # the id pictures: smaller and without anti-aliasing (a quarter of the time)
    w, h = renderer.size
    ids = Renderer((w // ID_SCALE, h // ID_SCALE), renderer.centre, renderer.half_height,
                   renderer.meshes, multi_samples=1)  # fmt: skip
    try:
        labels = {s: _bone_labels(ids, ID_SCALE, views, f, names) for s, f in frames.items()}
    finally:
        ids.close()
    for step, frame in frames.items():
        for mode in modes:
            renderer.draw(frame, mode, clim)
            for view in views:
                out[mode][(step, view.name)] = (renderer.shot(view), labels[step][view.name])
                if progress is not None:
                    progress()
    return out


def compose(path: Path, panels: dict, steps, views, labels: dict, meta: dict,
            colour_by: str = "fibre", clim=(0.0, 1.0), title: str = "") -> Path:  # fmt: skip
    """Lay rendered panels out in one PNG: a row a view, a column a step.

    Parameters
    ----------
    path : Path
    panels : dict
        From :func:`render_panels`.
    steps : list of int
    views : sequence of View
    labels : dict of int to str
        A column's title (the step and the motion's coordinate there).
    meta : dict
        ``fibres``: the fibres' names, ``units``: the length unit, ``size``: a panel's
        (width, height), ``pixels_per_unit``: its scale.
    colour_by, clim, title
        As for :func:`render_panels`; the title on top.

    Returns
    -------
    dict
        Pixel rows of the PNG (top = 0): ``{view name: (top, bottom)}`` of each row of
        panels with its titles, and ``"legend": (top, bottom)``.
    """
    w, h = meta["size"]
    cols, rows = len(steps), len(views)
    foot, head = 0.75, 0.35 if title else 0.05
    height = rows * (h / DPI + 0.3) + foot + head
    fig = plt.figure(figsize=(cols * w / DPI, height), dpi=DPI)
    for c, step in enumerate(steps):
        for r, view in enumerate(views):
            bottom = (foot + (rows - 1 - r) * (h / DPI + 0.3)) / height
            ax = fig.add_axes((c / cols, bottom, 1 / cols, h / DPI / height))
            picture, bones = panels[(step, view.name)]
            ax.imshow(picture)
            ax.set_axis_off()
            _scale_bar(ax, (w, h), meta["pixels_per_unit"], meta["units"])
            for name, (x, y) in bones:
                half = LABEL_CHAR_PX * len(name) / 2 + LABEL_PAD_PX  # the name stays whole
                x = min(max(x, half), w - half)
                ax.text(x, y, name, fontsize=8, ha="center", va="center",
                        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.6",
                              "alpha": 0.8})  # fmt: skip
            ax.set_title(f"{view.name} view, {labels[step]}", fontsize=9)
    _legend(fig, meta["fibres"], colour_by, clim)
    if title:
        fig.suptitle(title, fontsize=11, y=1 - 0.1 / height)
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESSION})
    plt.close(fig)
    rows_px = {}
    for r, view in enumerate(views):
        bottom = foot + (rows - 1 - r) * (h / DPI + 0.3)
        top = min(height, bottom + h / DPI + 0.3)
        rows_px[view.name] = (round((height - top) * DPI), round((height - bottom) * DPI))
    rows_px["legend"] = (round((height - foot) * DPI), round(height * DPI))
    return rows_px


def cut_row(source: Path, rows: dict, view: str, path: Path) -> Path:
    """Write one view's row of a composed PNG, with its legend below it, as ``path``."""
    from PIL import Image  # noqa: PLC0415

    with Image.open(source) as im:
        row = im.crop((0, *rows[view][:1], im.width, rows[view][1]))
        legend = im.crop((0, rows["legend"][0], im.width, rows["legend"][1]))
        out = Image.new(im.mode, (im.width, row.height + legend.height), "white")
        out.paste(row, (0, 0))
        out.paste(legend, (0, row.height))
        out.save(path, format="PNG", compress_level=PNG_COMPRESSION)
    return Path(path)


def animation_frames(renderer: Renderer, frames, captions, clim, view: View):
    """Yield (height, width, 3) uint8 pictures of every frame, coloured by tension on ``clim``.

    Each carries its caption (the step's motion coordinate and total force) in the upper
    left corner and a colour bar of tension (one render a frame).
    """
    plotter = renderer.plotter
    text = None
    for frame, caption in zip(frames, captions, strict=True):
        renderer.draw(frame, "tension", clim)
        if text is None:
            text = plotter.add_text(caption, position="upper_left", font_size=11, color="black")
            tubes = [a for (mode, _), a in renderer.fibres.items() if mode == "tension"]
            if tubes:  # the bar keeps the first tubes' colour table: the same for every frame
                plotter.add_scalar_bar(
                    title="tension (N)", mapper=tubes[0].mapper, n_labels=5, color="black",
                    vertical=True, position_x=0.86, position_y=0.25, width=0.08, height=0.5,
                    fmt="%.0f",
                )  # fmt: skip
        else:
            text.SetText(CORNER_UPPER_LEFT, caption)
        yield renderer.shot(view)


def write_animation(mp4: Path | None, gif: Path | None, pictures, fps: int = ANIMATION_FPS):
    """Write the pictures as an H.264 video (imageio-ffmpeg) and a smaller GIF (Pillow).

    Parameters
    ----------
    mp4, gif : Path or None
        Where to write each (None: not that one).
    pictures : iterable of (height, width, 3) uint8
        Sizes that are multiples of 16 (:data:`ANIMATION_SIZE`).
    fps : int
    """
    from PIL import Image  # noqa: PLC0415

    writer = None
    gif_frames = []
    try:
        for pic in pictures:
            if mp4 is not None and writer is None:
                import imageio_ffmpeg  # noqa: PLC0415

                writer = imageio_ffmpeg.write_frames(
                    str(mp4), (pic.shape[1], pic.shape[0]), fps=fps, codec="libx264",
                    pix_fmt_out="yuv420p", quality=7, macro_block_size=16,
                    output_params=["-movflags", "+faststart"],
                )  # fmt: skip
                writer.send(None)
            if writer is not None:
                writer.send(np.ascontiguousarray(pic))
            if gif is not None:
                small = Image.fromarray(pic).reduce(GIF_SCALE)
                gif_frames.append(small.quantize(colors=255, method=Image.Quantize.FASTOCTREE))
    finally:
        if writer is not None:
            writer.close()
    if gif is not None and gif_frames:
        gif_frames[0].save(gif, format="GIF", save_all=True, append_images=gif_frames[1:],
                           duration=int(1000 / fps), loop=0, optimize=False)  # fmt: skip
