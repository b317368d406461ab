"""Meshes: a body's surface must enclose a volume, and be closed unless repair closes it."""

from __future__ import annotations

import numpy as np
import trimesh

from ..errors import InputError


def check_closed(faces: np.ndarray, name: str) -> None:
    """Refuse a surface with open edges (edges used by one face only): a hemisphere, a cap.

    Parameters
    ----------
    faces : (m, 3) int
    name : str
        The mesh file's name, at the start of the message.
    """
    from ..mesh.repair import _edge_counts, boundary_loops  # noqa: PLC0415

    _, _, counts = _edge_counts(np.asarray(faces))
    n_open = int(np.sum(counts == 1))
    if n_open:
        holes = len(boundary_loops(np.asarray(faces)))
        raise InputError(
            f"{name}: expected a closed surface, got {holes} hole{'s' * (holes != 1)} "
            f"({n_open} open edges)"
        )


def check_volume(mesh: trimesh.Trimesh, name: str) -> None:
    """Refuse a surface that encloses no volume (too few triangles, flat, open sheet)."""
    from ..mesh import repair as _repair  # noqa: PLC0415

    if len(mesh.faces) < 4:
        raise InputError(f"{name}: {len(mesh.faces)} triangles cannot enclose a volume")
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    volume = _repair.signed_volume(mesh.vertices, mesh.faces)
    if not np.isfinite(volume) or volume <= 1e-9 * extent**3:
        raise InputError(f"{name}: the surface encloses no volume (flat or open sheet)")
    _, _, counts = _repair._edge_counts(np.asarray(mesh.faces))
    open_fraction = float(np.mean(counts == 1))
    if open_fraction > 0.05:
        raise InputError(
            f"{name}: the surface is not closed ({int((counts == 1).sum())} open edges of "
            f"{len(counts)}); expected a closed surface (try repair=True)"
        )
