"""A cold start that puts each fibre on one side of each obstacle: the whole-fibre sweep.

A straight line through bone cannot be lifted node by node: neighbouring nodes pushed to
opposite sides of an obstacle leave the chain threaded through it, a state no continuous
motion of the fibre reaches. Instead each fibre is moved out as a whole along a family of
curves

    x(t) = (1 - t) origin + t insertion + h phi(t) v,   t in [0, 1],

with v a unit direction perpendicular to the chord, phi a profile that vanishes at the ends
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
from .system import ChainSystem, _perpendicular

__all__ = ["sweep_start", "N_DIRECTIONS", "PROFILES", "HEIGHT_RATIO"]

N_DIRECTIONS = 12  # directions around the chord, 30 degrees apart
PROFILES = (0.1, 0.25, None)  # plateau ramp widths tau (fraction of the fibre); None: half sine
HEIGHT_RATIO = 1.35  # consecutive heights tried, from a quarter of the radius up


def _profile(t, tau):
    """phi(t) (n,): a plateau of height 1 with smooth ramps of width tau, or sin(pi t)."""
    if tau is None:
        return np.sin(np.pi * t)
    x = np.clip(np.minimum(t, 1.0 - t) / tau, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class _Clearance:
    """Does a chain of fibre ``f`` clear the obstacles and the fibres placed so far?"""

    def __init__(self, S: ChainSystem, tree: cKDTree, r_obst_max: float, target: float):
        self.S, self.tree, self.r_obst_max, self.target = S, tree, r_obst_max, target
        self.placed = np.zeros(0, np.intp)  # global nodes of the fibres placed so far
        self.X = None

    def ok(self, f: int, P: np.ndarray) -> bool:
        S, tgt = self.S, self.target
        lo, hi = S.offsets[f], S.offsets[f + 1]
        nodes = np.arange(lo, hi)
        r = S.radii[lo:hi]
        r_seg = np.minimum(r[:-1], r[1:])
        A, B = P[:-1], P[1:]
        mid = 0.5 * (A + B)
        half = 0.5 * float(np.sqrt(np.einsum("ij,ij->i", B - A, B - A)).max())
        if len(S.centers):
            hits = self.tree.query_ball_point(mid, half + float(r.max()) + tgt + self.r_obst_max)
            j = np.repeat(np.arange(len(mid)), [len(h) for h in hits])
            if len(j):
                k = np.concatenate(hits).astype(np.intp)
                # the attachment exemption: either end node exempt from that body
                keep = np.ones(len(j), bool)
                for node in (nodes[j], nodes[j] + 1):
                    for end in (0, 1):
                        keep &= ~(S.exempt_end[node, end] & (S.body[k] == S.end_body[node, end]))
                j, k = j[keep], k[keep]
                g = point_segment_distance(S.centers[k], A[j], B[j]) - S.obst_radii[k] - r_seg[j]
                if np.any(g < tgt):
                    return False
        if len(self.placed):
            Q = self.X[self.placed]
            # nodes of the placed fibres against this chain's segments, and the other way
            reach = half + float(r.max()) + float(S.radii.max()) + tgt
            qt = cKDTree(Q)
            hits = qt.query_ball_point(mid, reach)
            j = np.repeat(np.arange(len(mid)), [len(h) for h in hits])
            if len(j):
                q = self.placed[np.concatenate(hits).astype(np.intp)]
                keep = ~(S._shared_attachment(q, nodes[j]) | S._shared_attachment(q, nodes[j] + 1))
                j, q = j[keep], q[keep]
                g = point_segment_distance(self.X[q], A[j], B[j]) - S.radii[q] - r_seg[j]
                if np.any(g < tgt):
                    return False
            # this chain's nodes against the placed fibres' segments
            pa = S.seg_a[np.isin(S.seg_a, self.placed)]
            if len(pa):
                qmid = 0.5 * (self.X[pa] + self.X[pa + 1])
                qhalf = 0.5 * float(np.linalg.norm(self.X[pa + 1] - self.X[pa], axis=1).max())
                hits = cKDTree(qmid).query_ball_point(P, qhalf + 2 * float(S.radii.max()) + tgt)
                i = np.repeat(np.arange(len(P)), [len(h) for h in hits])
                if len(i):
                    sa = pa[np.concatenate(hits).astype(np.intp)]
                    keep = ~(S._shared_attachment(nodes[i], sa)
                             | S._shared_attachment(nodes[i], sa + 1))  # fmt: skip
                    i, sa = i[keep], sa[keep]
                    rs = np.minimum(S.radii[sa], S.radii[sa + 1])
                    g = point_segment_distance(P[i], self.X[sa], self.X[sa + 1]) - r[i] - rs
                    if np.any(g < tgt):
                        return False
        return True


def sweep_start(S: ChainSystem, target: float) -> np.ndarray:
    """(N, 3) start nodes: each fibre's straight line, or the shortest swept curve that clears.

    Parameters
    ----------
    S : ChainSystem
    target : float
        The clearance every capsule of the start keeps from obstacles and placed fibres,
        length unit (e.g. a tenth of the smallest fibre radius).
    """
    X = S.straight()
    tree = cKDTree(S.centers) if len(S.centers) else None
    r_obst = float(S.obst_radii.max()) if len(S.centers) else 0.0
    check = _Clearance(S, tree, r_obst, target)
    check.X = X
    if len(S.centers):
        span = float(np.max(S.centers.max(axis=0) - S.centers.min(axis=0))) + 2 * r_obst
    else:
        span = 0.0
    for f, fib in enumerate(S.fibres):
        lo, hi = S.offsets[f], S.offsets[f + 1]
        P0 = X[lo:hi].copy()
        if not check.ok(f, P0):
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
                        if check.ok(f, P):
                            best, best_len = P, curve
                            break
                        h *= HEIGHT_RATIO
            if best is not None:
                X[lo:hi] = best
    return X
