"""Generalised winding number (fast, hierarchical) and the inside test it gives, robust to holes."""

from __future__ import annotations

import numpy as np
import trimesh

from .index import fast_winding_number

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
    """Inside test ``winding_number(mesh, points) >= 0.5``; returns (n,) bool."""
    return winding_number(mesh, points) >= INSIDE
