"""Closest points on a triangle mesh, unsigned and signed distances, by libigl's AABB tree."""

from __future__ import annotations

import numpy as np
import trimesh

from .index import nearest
from .winding import contains


def closest_point(
    mesh: trimesh.Trimesh, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point on the surface of ``mesh`` to each of ``points``.

    An axis-aligned bounding-box tree over the faces (libigl, built once per mesh and
    reused) is descended for each point, nearest boxes first, and each candidate triangle
    solved exactly (Ericson, Real-Time Collision Detection, 2005, sec. 5.1.5); O(log f) per
    point, in chunks of :data:`fibrewrap.mesh.index.QUERY_CHUNK` points.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    points : (n, 3) float

    Returns
    -------
    closest : (n, 3) float
    distance : (n,) float
    triangle : (n,) int
    """
    return nearest(mesh, points)


def surface_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance from ``points : (n, 3)`` to the surface of ``mesh``; returns (n,)."""
    return closest_point(mesh, points)[1]


def signed_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Distance from ``points : (n, 3)`` to the surface, positive outside, negative inside.

    The magnitude is the exact distance to the triangles (:func:`closest_point`); the sign
    comes from the generalised winding number (:func:`fibrewrap.mesh.contains`), which is
    right at edges and corners, where a single face normal can give the wrong sign, and
    tolerates small holes. Note trimesh's own convention is the opposite (positive inside).

    Returns
    -------
    distance : (n,) float
    """
    _, distance, _ = closest_point(mesh, points)
    inside = contains(mesh, points)
    return np.where(inside, -distance, distance)
