"""The brute-force generalised winding number: the reference the fast one is tested against."""

from __future__ import annotations

import numpy as np
import trimesh


def brute_winding_number(
    mesh: trimesh.Trimesh, points: np.ndarray, chunk: int = 400_000
) -> np.ndarray:
    """Generalised winding number summed over every (point, triangle) pair (Jacobson 2013).

    The sum over triangles of the signed solid angle each subtends at the point, over 4 pi,
    with the solid angle of Van Oosterom and Strackee (1983): O(n f), what
    ``fibrewrap.mesh.winding`` computed before it used libigl's hierarchy.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    points : (n, 3) float
    chunk : int
        Number of point-triangle pairs evaluated at once (memory bound).

    Returns
    -------
    w : (n,) float
    """
    points = np.asarray(points, dtype=float)
    tri = np.asarray(mesh.triangles, dtype=float)
    out = np.empty(len(points))
    step = max(1, chunk // max(1, len(tri)))
    for start in range(0, len(points), step):
        p = points[start : start + step]
        # vectors from each point to each triangle corner: (k, m, 3)
        a = tri[None, :, 0, :] - p[:, None, :]
        b = tri[None, :, 1, :] - p[:, None, :]
        c = tri[None, :, 2, :] - p[:, None, :]
        la = np.linalg.norm(a, axis=2)
        lb = np.linalg.norm(b, axis=2)
        lc = np.linalg.norm(c, axis=2)
        # tan(omega / 2) = det[a b c] / (|a||b||c| + (a.b)|c| + (b.c)|a| + (c.a)|b|)
        det = np.einsum("kmi,kmi->km", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("kmi,kmi->km", a, b) * lc
            + np.einsum("kmi,kmi->km", b, c) * la
            + np.einsum("kmi,kmi->km", c, a) * lb
        )
        out[start : start + step] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def brute_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Distance from each point to its nearest triangle, every triangle tried; (n,)."""
    tri = np.asarray(mesh.triangles, dtype=float)
    out = np.empty(len(points))
    for i, p in enumerate(np.asarray(points, dtype=float)):
        q = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), 0))
        out[i] = np.linalg.norm(q - p, axis=1).min()
    return out
