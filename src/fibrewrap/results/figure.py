"""Matplotlib figures: one step in 3D axes (figure.png without PyVista), and plots over steps.

Spheres touching another fibre are drawn in blue, spheres touching a bone in magenta
(both: blue edge, magenta face), the others in orange; bones in grey.  Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

FIBRE_CONTACT = "#1f4fd8"
BODY_CONTACT = "#d81bd8"
FREE = "#f08c00"


def _crop(vertices, faces, lo, hi):
    """Faces whose centroid lies in the box [lo, hi]."""
    centroids = vertices[faces].mean(axis=1)
    keep = np.all((centroids >= lo) & (centroids <= hi), axis=1)
    return vertices[faces[keep]]


def draw_step(
    path: Path,
    nodes,
    radii,
    contact_fibre,
    contact_body,
    meshes_world,
    title: str = "",
    views=((15, -10, "from +z"), (15, 80, "from +x (anterior)")),
    vertical_axis: str = "y",
    margin: float | None = None,
) -> Path:
    """Draw one step in two views and save it as a PNG.

    Parameters
    ----------
    path : Path
    nodes : list of (n_i, 3) float
        Fibre nodes, world frame.
    radii : list of (n_i,) float
    contact_fibre, contact_body : list of (n_i,) bool
    meshes_world : list of (vertices (v, 3), faces (f, 3)) per body, world frame.
    title : str
    views : (elevation, azimuth, label) triples, degrees
        Camera directions, about ``vertical_axis`` (matplotlib's ``view_init``).
    vertical_axis : str
        The world axis drawn upwards ("y" for the ankle demo's tibia frame).
    margin : float or None
        How much of the bones around the fibres to show (scene unit); default: a
        quarter of the fibres' extent.

    Returns
    -------
    Path
    """
    pts = np.concatenate([np.asarray(x) for x in nodes])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    center = pts.mean(axis=0) if len(pts) else np.zeros(3)
    half = 0.5 * float(np.ptp(pts, axis=0).max()) if len(pts) else 1.0
    half = half + (margin if margin is not None else 0.25 * half)
    lo, hi = center - half, center + half
    fig = plt.figure(figsize=(12, 6), dpi=110)
    # points per scene unit on screen, to draw spheres at their true size
    per_unit = 0.6 * (fig.get_figwidth() * 72 / len(views)) / (2 * half)
    light = np.array([0.4, 0.8, 0.45])
    for v, (elev, azim, label) in enumerate(views):
        ax = fig.add_subplot(1, len(views), v + 1, projection="3d")
        for verts, faces in meshes_world:
            tris = _crop(np.asarray(verts), np.asarray(faces), lo, hi)
            if len(tris):
                # Lambert shading from a fixed light, so the bone shapes read
                n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
                n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-300
                shade = 0.45 + 0.45 * np.abs(n @ (light / np.linalg.norm(light)))
                colors = np.column_stack([shade, shade, 0.95 * shade, np.full(len(shade), 0.35)])
                ax.add_collection3d(Poly3DCollection(tris, facecolors=colors, linewidths=0))
        for f, x in enumerate(nodes):
            x = np.asarray(x)
            cf, cb = np.asarray(contact_fibre[f]), np.asarray(contact_body[f])
            face = np.where(cb, BODY_CONTACT, np.where(cf, FIBRE_CONTACT, FREE))
            edge = np.where(cf, FIBRE_CONTACT, "0.3")
            ax.plot(x[:, 0], x[:, 1], x[:, 2], color="0.25", linewidth=0.8)
            # marker area in points^2: the sphere's diameter on screen, squared
            size = (2.0 * np.asarray(radii[f]) * per_unit) ** 2
            ax.scatter(x[:, 0], x[:, 1], x[:, 2], s=size, c=face, edgecolors=edge, depthshade=False)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim, vertical_axis=vertical_axis)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
    handles = [
        plt.Line2D([], [], marker="o", ls="", color=FIBRE_CONTACT, label="contact with a fibre"),
        plt.Line2D([], [], marker="o", ls="", color=BODY_CONTACT, label="contact with a bone"),
        plt.Line2D([], [], marker="o", ls="", color=FREE, label="free"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3, frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_series(path: Path, x, series: dict, xlabel: str, ylabel: str, title: str) -> Path:
    """A line plot of one or more series against ``x``, saved as a PNG."""
    fig, ax = plt.subplots(figsize=(6.2, 3.4), dpi=100)
    for label, y in series.items():
        ax.plot(x, y, marker=".", linewidth=1.2, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if len(series) > 1:
        ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.15, top=0.9)
    fig.savefig(path, pil_kwargs={"compress_level": 3})
    plt.close(fig)
    return Path(path)
