"""A cold start that puts each fibre on one side of each obstacle: the whole-fibre sweep.

A straight line through bone cannot be lifted node by node: neighbouring nodes pushed to
opposite sides of an obstacle leave the chain threaded through it, a state no continuous
motion of the fibre reaches. Instead each fibre is moved out as a whole along a family of
curves

    x(t) = p(t) + h phi(t) v,   t in [0, 1],

with p the straight line from origin to insertion (or the polyline through the user's via
points), v a unit direction perpendicular to the chord, phi a profile that vanishes at the ends
(a plateau with smooth ramps of width tau, or a half sine) and h the height. For each
direction and profile the smallest height on a geometric scale is taken at which the whole
chain (its capsules: every segment, so every node) clears every obstacle sphere by
``target``; of all those the shortest curve is kept (the side a taut string would take, up
to the tightening that the solver does). Fibres are swept independently of each other:
where their starts overlap (fibres side by side that converge on their insertions), the
lift of :meth:`ChainSystem.lift` pushes them apart across their directions, which keeps
neighbours side by side instead of lifting one over the other. A fibre for which no curve
clears (an attachment point that leaves no room) is left straight for the lift too.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..contact.capsules import point_segment_distance
from ..contact.pairs import ObstacleIndex
from .system import ChainSystem, _perpendicular

__all__ = ["sweep_start", "path_nodes", "N_DIRECTIONS", "PROFILES", "HEIGHT_RATIO"]

N_DIRECTIONS = 12  # directions around the chord, 30 degrees apart
PROFILES = (0.1, 0.25, None)  # plateau ramp widths tau (fraction of the fibre); None: half sine
HEIGHT_RATIO = 1.35  # consecutive heights tried, from a quarter of the radius up


def _profile(t, tau):
    """phi(t) (n,): a plateau of height 1 with smooth ramps of width tau, or sin(pi t)."""
    if tau is None:
        return np.sin(np.pi * t)
    x = np.clip(np.minimum(t, 1.0 - t) / tau, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _clears(S: ChainSystem, index: ObstacleIndex, f: int, P, target: float) -> bool:
    """True when every capsule of the chain P (n, 3) of fibre ``f`` clears the obstacles.

    Segment-sphere distances (covering the nodes) of at least R + r + ``target``, the
    attachment exemptions applied (a segment with an end node exempt from a body is).
    ``index`` searches the obstacles by radius class.
    """
    lo, hi = S.offsets[f], S.offsets[f + 1]
    nodes = np.arange(lo, hi)
    r = S.radii[lo:hi]
    r_seg = np.minimum(r[:-1], r[1:])
    A, B = P[:-1], P[1:]
    mid = 0.5 * (A + B)
    half = 0.5 * float(np.sqrt(np.einsum("ij,ij->i", B - A, B - A)).max())
    j, k = index.near_tree(cKDTree(mid), half + float(r.max()) + target)
    if len(j) == 0:
        return True
    keep = np.ones(len(j), bool)
    for node in (nodes[j], nodes[j] + 1):
        for end in (0, 1):
            keep &= ~(S.exempt_end[node, end] & (S.body[k] == S.end_body[node, end]))
    j, k = j[keep], k[keep]
    g = point_segment_distance(S.centers[k], A[j], B[j]) - S.obst_radii[k] - r_seg[j]
    return not np.any(g < target)


def path_nodes(origin, insertion, via, n: int) -> np.ndarray:
    """(n, 3) nodes evenly spaced by arc length on the polyline origin, via..., insertion.

    Parameters
    ----------
    origin, insertion : (3,) float
    via : (k, 3) float
        Via points in order (k may be 0: the straight line).
    n : int
        Number of nodes, the ends included.
    """
    P = np.vstack((origin, np.asarray(via, dtype=float).reshape(-1, 3), insertion))
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))))
    t = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(t, arc, P[:, c]) for c in range(3)], axis=1)


def sweep_start(S: ChainSystem, target: float, via=None) -> np.ndarray:
    """(N, 3) start nodes: each fibre's straight line, or the shortest swept curve that clears.

    Heights go up to twice the chord plus the extent of the obstacles within a chord of its
    midpoint (a fibre is never lifted farther than that).

    Parameters
    ----------
    S : ChainSystem
    target : float
        The clearance every capsule of the start keeps from the obstacles, length unit
        (e.g. a tenth of the smallest fibre radius).
    via : list of (k_i, 3) float or None, optional
        Per fibre, via points the start passes through in order (the user's choice of side,
        as OpenSim path points): the fibre starts on that polyline, swept out as a whole
        only where it still cuts an obstacle.
    """
    X = S.straight()
    for f, points in enumerate(via or ()):
        if points is not None and len(points):
            fib = S.fibres[f]
            X[S.offsets[f] : S.offsets[f + 1]] = path_nodes(fib.origin, fib.insertion, points,
                                                            fib.n_spheres)  # fmt: skip
    if len(S.centers) == 0:
        return X
    C, R = S.centers, S.obst_radii
    index = ObstacleIndex(C, R, C.min(axis=0), C.max(axis=0), reach=0.0)
    for f, fib in enumerate(S.fibres):
        lo, hi = S.offsets[f], S.offsets[f + 1]
        P0 = X[lo:hi].copy()
        if _clears(S, index, f, P0, target):
            continue
        chord = fib.insertion - fib.origin
        length = float(np.linalg.norm(chord))
        e1 = _perpendicular(chord / length)
        e2 = np.cross(chord / length, e1)
        near = np.linalg.norm(C - 0.5 * (fib.origin + fib.insertion), axis=1) < length + R
        extent = float(np.max(C[near].max(axis=0) - C[near].min(axis=0)) + 2 * R[near].max()
                       ) if near.any() else 0.0  # fmt: skip
        h_max = 2.0 * (length + extent)
        t = np.linspace(0.0, 1.0, hi - lo)
        best, best_len = None, np.inf
        for tau in PROFILES:
            phi = _profile(t, tau)[:, None]
            for ang in 2 * np.pi * np.arange(N_DIRECTIONS) / N_DIRECTIONS:
                v = np.cos(ang) * e1 + np.sin(ang) * e2
                h = 0.25 * float(S.radii[lo:hi].min())
                while h <= h_max:
                    P = P0 + h * phi * v
                    d = np.diff(P, axis=0)
                    curve = float(np.sqrt(np.einsum("ij,ij->i", d, d)).sum())
                    if curve >= best_len:
                        break  # higher only gets longer
                    if _clears(S, index, f, P, target):
                        best, best_len = P, curve
                        break
                    h *= HEIGHT_RATIO
        if best is not None:
            X[lo:hi] = best
    return X
    tree = cKDTree(S.centers)
    r_obst = float(S.obst_radii.max())
    span = float(np.max(S.centers.max(axis=0) - S.centers.min(axis=0))) + 2 * r_obst
    for f, fib in enumerate(S.fibres):
        lo, hi = S.offsets[f], S.offsets[f + 1]
        P0 = X[lo:hi].copy()
        if not _clears(S, tree, r_obst, f, P0, target):
            chord = fib.insertion - fib.origin
            length = float(np.linalg.norm(chord))
            e1 = _perpendicular(chord / length)
            e2 = np.cross(chord / length, e1)
            t = np.linspace(0.0, 1.0, hi - lo)
            h_max = 2.0 * (span + length)
            best, best_len = None, np.inf
            for tau in PROFILES:
                phi = _profile(t, tau)[:, None]
                for ang in 2 * np.pi * np.arange(N_DIRECTIONS) / N_DIRECTIONS:
                    v = np.cos(ang) * e1 + np.sin(ang) * e2
                    h = 0.25 * float(S.radii[lo:hi].min())
                    while h <= h_max:
                        P = P0 + h * phi * v
                        d = np.diff(P, axis=0)
                        curve = float(np.sqrt(np.einsum("ij,ij->i", d, d)).sum())
                        if curve >= best_len:
                            break  # higher only gets longer
                        if _clears(S, tree, r_obst, f, P, target):
                            best, best_len = P, curve
                            break
                        h *= HEIGHT_RATIO
            if best is not None:
                X[lo:hi] = best
    return X
