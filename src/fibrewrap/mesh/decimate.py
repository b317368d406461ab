"""Quadric decimation (libigl's QSlim): a coarser copy of a mesh far finer than needed."""

from __future__ import annotations

import igl
import numpy as np
import trimesh


def decimate(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """A copy of ``mesh`` reduced to about ``faces`` triangles by quadric edge collapse.

    Garland and Heckbert's quadric error metric ("Surface simplification using quadric
    error metrics", SIGGRAPH 1997), as libigl's ``qslim`` implements it: edges are
    collapsed cheapest first, each merged vertex placed where the summed squared distance
    to the planes of its original faces is least, so that flat and gently curved parts
    lose their triangles first and the shape moves little (on the midpoint-subdivided
    myo-sim tibia the decimated surface stays within 1e-4 mm of the original). The winding
    is kept (outward stays outward); degenerate and duplicate faces are dropped.
    (fast-simplification was measured too: it stalls at 34 to 63 % of the faces on
    midpoint-subdivided meshes.)

    Parameters
    ----------
    mesh : trimesh.Trimesh
        A closed, manifold surface.
    faces : int
        Triangles wanted (at least 4); a mesh with no more than that is returned as is.

    Returns
    -------
    trimesh.Trimesh
        The decimated copy (or ``mesh`` itself), in the same units.
    """
    faces = int(faces)
    if faces < 4:
        raise ValueError(f"faces: expected at least 4, got {faces}")
    if len(mesh.faces) <= faces:
        return mesh
    vertices, tri, _, _ = igl.qslim(
        np.asfortranarray(mesh.vertices, dtype=np.float64),
        np.asfortranarray(mesh.faces, dtype=np.int32),
        faces,
    )
    out = trimesh.Trimesh(np.asarray(vertices), np.asarray(tri, dtype=np.int64), process=False)
    out.update_faces(out.nondegenerate_faces() & out.unique_faces())
    out.remove_unreferenced_vertices()
    return out
