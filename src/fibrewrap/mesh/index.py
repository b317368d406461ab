"""Hierarchical mesh queries (libigl): an AABB tree for closest points, a BVH for winding."""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import igl
import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

QUERY_CHUNK = 200_000
"""Query points handed to libigl at once: bounds the memory of a query to tens of MB."""

WINDING_ORDER = 2
"""Taylor expansion order of the fast winding number's far field (Barill et al. 2018)."""

WINDING_ACCURACY = 2.0
"""Barnes-Hut accuracy ``beta`` of the fast winding number: a cluster of triangles is
expanded only when the query is farther than ``beta`` times its radius, else its
triangles are summed exactly (2 is the authors' recommendation)."""


@dataclass(eq=False)
class MeshIndex:
    """The hierarchies of one triangle mesh, built once and reused by every query.

    Attributes
    ----------
    vertices : (v, 3) float
    faces : (f, 3) int64
    aabb : igl.AABB
        Axis-aligned bounding-box tree over the faces (closest point, distance).
    bvh : igl.FastWindingNumberBVH
        Bounding-volume hierarchy with the dipole expansions of the fast winding number.
    key : int
        Content hash of the mesh the index was built for.
    hull : (h, 4) float or None
        The facet planes (n, c) of the vertices' convex hull, n . x + c <= 0 inside (None
        for a flat mesh): a point outside it is outside the mesh (see
        :func:`fibrewrap.mesh.winding.contains`).
    hull_tol : float
        How far outside a hull plane a point must lie to count as outside (round-off of
        the planes: 1e-9 of the largest coordinate, at least 1e-9).
    lo, hi : (3,) float
        The vertices' bounding box (NaN for a mesh with a non-finite vertex).
    finite : bool
        Whether every vertex is finite (a sphere of radius 1e-123 has NaN vertices); no
        point is inside a mesh that is not, and libigl is not asked.
    """

    vertices: np.ndarray
    faces: np.ndarray
    aabb: object
    bvh: object
    key: int
    hull: np.ndarray | None = None
    hull_tol: float = 1e-9
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    finite: bool = True


_INDEXES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def mesh_index(mesh: trimesh.Trimesh) -> MeshIndex:
    """The :class:`MeshIndex` of ``mesh``, built on first use and kept while the mesh lives.

    A mesh whose vertices or faces changed since (trimesh's content hash differs) gets a
    new index.
    """
    key = hash(mesh)
    found = _INDEXES.get(mesh)
    if found is not None and found.key == key:
        return found
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    aabb = igl.AABB()
    aabb.init(vertices, faces)
    bvh = igl.FastWindingNumberBVH()
    bvh.init(vertices, faces, WINDING_ORDER)
    finite = bool(np.isfinite(vertices).all())
    try:
        hull = ConvexHull(vertices).equations if finite and len(vertices) >= 4 else None
    except (QhullError, ValueError):  # all vertices in a plane or a line: no volume to bound
        hull = None
    lo = hi = np.full(3, np.nan)  # no box: no point is inside
    tol = 1e-9
    if finite and len(vertices):
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        tol = 1e-9 * max(1.0, float(np.abs(vertices).max()))
    index = MeshIndex(vertices, faces, aabb, bvh, key, hull, tol, lo, hi, finite)
    _INDEXES[mesh] = index
    return index


def _points(points: np.ndarray) -> np.ndarray:
    """``points`` as a C-contiguous (n, 3) float array (ValueError otherwise)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (n, 3), got {points.shape}")
    return points


def nearest(mesh: trimesh.Trimesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point of ``mesh`` to each point by the AABB tree, in chunks.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    points : (n, 3) float

    Returns
    -------
    closest : (n, 3) float
    distance : (n,) float
        Unsigned, in the mesh's units.
    triangle : (n,) int64
        The face the closest point lies on.
    """
    points = _points(points)
    n = len(points)
    closest, distance = np.empty((n, 3)), np.empty(n)
    triangle = np.empty(n, dtype=np.int64)
    if n == 0 or len(mesh.faces) == 0:
        if n:
            raise ValueError("the mesh has no faces")
        return closest, distance, triangle
    index = mesh_index(mesh)
    for a in range(0, n, QUERY_CHUNK):
        b = min(n, a + QUERY_CHUNK)
        d2, face, c = index.aabb.squared_distance(index.vertices, index.faces, points[a:b])
        closest[a:b], distance[a:b], triangle[a:b] = c, np.sqrt(np.maximum(d2, 0.0)), face
    return closest, distance, triangle


def fast_winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number of ``mesh`` at ``points`` by the fast hierarchical sum.

    Barill, Dickson, Schmidt, Levin, Jacobson, "Fast winding numbers for soups and
    clouds", ACM TOG 37(4) (2018): the triangles near a query are summed exactly
    (solid angles), far clusters by a truncated expansion; O(log f) per query.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    points : (n, 3) float

    Returns
    -------
    w : (n,) float
        About 1 inside a closed outward surface, 0 outside, smooth across holes.
    """
    return winding_numbers_indexed(mesh_index(mesh), points)


def winding_numbers_indexed(index: MeshIndex, points: np.ndarray) -> np.ndarray:
    """:func:`fast_winding_number` with the mesh's :class:`MeshIndex` at hand."""
    points = _points(points)
    out = np.empty(len(points))
    if len(points) == 0:
        return out
    for a in range(0, len(points), QUERY_CHUNK):
        b = min(len(points), a + QUERY_CHUNK)
        out[a:b] = index.bvh.winding_number(points[a:b], WINDING_ACCURACY)
    return out
