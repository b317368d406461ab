"""Generalised winding number (fast, hierarchical) and the inside test it gives, robust to holes."""

from __future__ import annotations

import numpy as np
import trimesh

from .index import MeshIndex, fast_winding_number, mesh_index, winding_numbers_indexed

INSIDE = 0.5
"""Winding number at or above which a point is inside (1 inside a closed surface, 0 out)."""


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number of ``mesh`` at ``points`` (Jacobson et al. 2013).

    The sum over triangles of the signed solid angle each subtends at the point, over 4 pi.
    It is 1 inside a closed, outward-oriented surface, 0 outside, and varies smoothly
    across holes, so that ``w >= 0.5`` is an inside test that tolerates an imperfect mesh.
    A. Jacobson, L. Kavan, O. Sorkine-Hornung, "Robust inside-outside segmentation using
    generalized winding numbers", ACM TOG 32(4) (2013). Evaluated by libigl's fast winding
    number (Barill et al. 2018, :func:`fibrewrap.mesh.index.fast_winding_number`): exact
    near the query, a truncated expansion for far clusters of triangles, so that the value
    is within about 1e-2 of the exact sum (the inside test agrees with it away from the
    surface) in O(log f) per point instead of O(f).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    points : (n, 3) float

    Returns
    -------
    w : (n,) float
    """
    return fast_winding_number(mesh, points)


def contains(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Inside test ``winding_number(mesh, points) >= 0.5``; returns (n,) bool.

    Only the points inside the convex hull of the vertices are summed: a point outside it
    has a plane between it and the whole mesh, which then subtends less than a hemisphere of
    its directions, so that its winding number is below 0.5 for any surface that covers no
    direction twice with one orientation (a closed surface: 0). On the demo's steps that
    leaves 105 of the 278 nodes in the bones' bounding boxes to the sum.
    """
    return contains_indexed(mesh_index(mesh), points)


def contains_indexed(index: MeshIndex, points: np.ndarray) -> np.ndarray:
    """:func:`contains` with the mesh's :class:`~fibrewrap.mesh.index.MeshIndex` at hand."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(points), dtype=bool)
    if len(points) == 0 or not index.finite:
        return out  # nothing is inside a mesh whose vertices are not all finite
    hull = index.hull
    # all points of a flat mesh (no hull); else those not outside a plane by round-off
    near = (np.arange(len(points)) if hull is None else np.flatnonzero(
        np.all(points @ hull[:, :3].T + hull[:, 3] <= index.hull_tol, axis=1)))  # fmt: skip
    if len(near):
        out[near] = winding_numbers_indexed(index, points[near]) >= INSIDE
    return out
