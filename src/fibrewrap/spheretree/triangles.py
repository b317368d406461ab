"""Leaf-to-triangle map: the mesh triangles each leaf sphere reaches, for exact mesh contact."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .cover import COVER_PAIRS, _sphere_chunks
from .tree import SphereTree


def leaf_triangles(
    tree: SphereTree, mesh: trimesh.Trimesh, margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """For each leaf, the triangles of ``mesh`` that come within ``margin`` of the sphere.

    Candidates come from a KD-tree of the triangle centroids (a triangle can only reach
    a sphere whose centre is within ``radius + margin + its bounding radius`` of its
    centroid), a run of leaves at a time (:data:`~fibrewrap.spheretree.cover.COVER_PAIRS`
    candidate pairs at most); each candidate pair is then decided exactly by the closest
    point of the triangle to the sphere's centre (Ericson 2005, sec. 5.1.5). Memory stays
    bounded on a mesh of any size; the work is about the number of pairs.

    Parameters
    ----------
    tree : SphereTree
        In the mesh's units and frame.
    mesh : trimesh.Trimesh
    margin : float
        Extra distance, in the mesh's units (>= 0).

    Returns
    -------
    start : (leaves + 1,) int64
        Leaf i reaches ``triangles[start[i]:start[i + 1]]``.
    triangles : (k,) int64
        Face indices into ``mesh.faces``, ascending within each leaf.
    """
    if not np.isfinite(margin) or margin < 0:
        raise ValueError(f"margin: expected a finite number >= 0, got {margin!r}")
    centers, radii = (np.asarray(a, dtype=float) for a in tree.leaves)
    tri = np.asarray(mesh.triangles, dtype=float)
    mid = tri.mean(axis=1)
    size = np.linalg.norm(tri - mid[:, None], axis=2).max(axis=1)
    reach = radii + margin + (size.max() if len(size) else 0.0)
    kd = cKDTree(mid)
    counts = np.asarray(kd.query_ball_point(centers, reach, return_length=True))
    leaf_parts, tri_parts = [], []
    for run in _sphere_chunks(counts, COVER_PAIRS):
        balls = kd.query_ball_point(centers[run], reach[run])
        n = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(run))
        face = np.fromiter((i for b in balls for i in b), dtype=np.int64, count=int(n.sum()))
        leaf = np.repeat(run, n)
        near = trimesh.triangles.closest_point(tri[face], centers[leaf])
        gap = np.linalg.norm(near - centers[leaf], axis=1)
        keep = gap <= radii[leaf] + margin
        leaf_parts.append(leaf[keep])
        tri_parts.append(face[keep])
    leaf = np.concatenate([np.zeros(0, dtype=np.int64), *leaf_parts])
    face = np.concatenate([np.zeros(0, dtype=np.int64), *tri_parts])
    order = np.lexsort((face, leaf))
    start = np.r_[0, np.cumsum(np.bincount(leaf, minlength=len(radii)))].astype(np.int64)
    return start, face[order]
