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
lift of :func:`fibrewrap.solve.lifting.lift` pushes them apart across their directions, which keeps
neighbours side by side instead of lifting one over the other. A fibre for which no curve
clears (an attachment point that leaves no room) is left straight for the lift too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..contact.pairs import ObstacleIndex
from ..contact.search import exempt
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


def _clearing(S: ChainSystem, index: ObstacleIndex, f: int, P, target: float) -> np.ndarray:
    """(c,) bool: which of the chains P (c, n, 3) of fibre ``f`` clear every obstacle.

    A chain clears when all its segment-sphere distances (which cover the nodes) are at
    least R + r + ``target``, the attachment exemptions applied (a segment with an end node
    exempt from a body is). All chains are searched at once, through ``index``'s box
    hierarchy, coarse to fine (``_STRIDES``: one hit rejects a chain, and most chains tried
    are rejected), then all segments of the chains left.
    """
    c, n = P.shape[:2]
    ok = np.ones(c, bool)
    for stride in _STRIDES:
        if ok.any():
            ok[ok] = _segments_clear(S, index, f, P[ok], target, np.arange(0, n - 1, stride))
    return ok


# the passes of _clearing: every 16th segment, every 4th, then all (a coarse pass rejects
# most chains tried at a fraction of the cost)
_STRIDES = (16, 4, 1)


def _segments_clear(S: ChainSystem, index: ObstacleIndex, f: int, P, target: float,
                    segs) -> np.ndarray:  # fmt: skip
    """(c,) bool: whether the segments ``segs`` (s,) (by first node) of each chain clear."""
    lo, hi = S.offsets[f], S.offsets[f + 1]
    c, n_seg = P.shape[0], len(segs)
    r = S.radii[lo:hi]
    r_seg = np.tile(np.minimum(r[:-1], r[1:])[segs], c)
    node = np.tile(lo + segs, c)  # each segment's first node
    A, B = P[:, segs].reshape(-1, 3), P[:, segs + 1].reshape(-1, 3)
    half = 0.5 * float(np.sqrt(np.einsum("ij,ij->i", B - A, B - A)).max())
    j, k = index.near(0.5 * (A + B), half + float(r.max()) + target)
    return _chains_clear(j, k, A, B, S.centers, S.obst_radii, r_seg, node, S.body, S.exempt_any,
                         S.exempt_end, S.end_body, float(target), n_seg, c)  # fmt: skip


@njit(cache=True)
def _chains_clear(j, k, A, B, C, R, r_seg, node, body, exempt_any, exempt_end, end_body,
                  target, n_seg, c):  # pragma: no cover - compiled  # fmt: skip
    """(c,) bool: no pair (segment row ``j``, obstacle ``k``) (q,) of a chain (rows of
    ``n_seg`` segments [A, B] each, first nodes ``node``, radii ``r_seg``) has a gap below
    ``target``, the pairs whose segment has an end node exempt from the obstacle's body
    left out; the distance as :func:`~fibrewrap.contact.capsules.point_segment_distance`
    computes it (numpy's einsum sums x z first, then y), and a chain's other pairs skipped
    after its first hit."""
    hit = np.zeros(c, np.bool_)
    for e in range(j.shape[0]):
        row, kk = j[e], k[e]
        chain = row // n_seg
        if hit[chain]:
            continue
        n = node[row]
        b = body[kk]
        if (exempt_any[n] and exempt(exempt_end[n, 0], exempt_end[n, 1], end_body[n, 0],
                                     end_body[n, 1], b)) or (
            exempt_any[n + 1] and exempt(exempt_end[n + 1, 0], exempt_end[n + 1, 1],
                                         end_body[n + 1, 0], end_body[n + 1, 1], b)
        ):  # fmt: skip
            continue
        u0, u1, u2 = B[row, 0] - A[row, 0], B[row, 1] - A[row, 1], B[row, 2] - A[row, 2]
        uu = (u0 * u0 + u2 * u2) + u1 * u1
        w0, w1, w2 = C[kk, 0] - A[row, 0], C[kk, 1] - A[row, 1], C[kk, 2] - A[row, 2]
        s = ((w0 * u0 + w2 * u2) + w1 * u1) / (uu if uu > 0 else 1.0)
        s = min(max(s, 0.0), 1.0)
        v0 = A[row, 0] + s * u0 - C[kk, 0]
        v1 = A[row, 1] + s * u1 - C[kk, 1]
        v2 = A[row, 2] + s * u2 - C[kk, 2]
        d = np.sqrt((v0 * v0 + v2 * v2) + v1 * v1)
        if (d - R[kk]) - r_seg[row] < target:
            hit[chain] = True
    return ~hit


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


def sweep_start(S: ChainSystem, target: float, via=None, outside=None) -> np.ndarray:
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
    outside : callable or None, optional
        ``outside(f, P)``: (c,) bool, whether each chain P (c, n, 3) of fibre ``f`` lies
        outside the bones themselves (e.g. by :func:`fibrewrap.solve.certificate.inside_bones`),
        a further condition on a clearing curve: a sphere tree covers a bone's surface, not
        always its inside, which a chain entering through an attachment's exempt zone
        could reach touching no sphere.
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
        clears = (
            _clearing
            if outside is None
            else (lambda S, index, f, P, target: _clearing(S, index, f, P, target) & outside(f, P))
        )
        if clears(S, index, f, P0[None], target)[0]:
            continue
        chord = fib.insertion - fib.origin
        length = float(np.linalg.norm(chord))
        e1 = _perpendicular(chord / length)
        e2 = np.cross(chord / length, e1)
        near = np.linalg.norm(C - 0.5 * (fib.origin + fib.insertion), axis=1) < length + R
        extent = float(np.max(C[near].max(axis=0) - C[near].min(axis=0)) + 2 * R[near].max()
                       ) if near.any() else 0.0  # fmt: skip
        h0 = 0.25 * float(S.radii[lo:hi].min())
        heights = h0 * HEIGHT_RATIO ** np.arange(
            int(np.log(2.0 * (length + extent) / h0) / np.log(HEIGHT_RATIO)) + 1
        )
        ang = 2 * np.pi * np.arange(N_DIRECTIONS) / N_DIRECTIONS
        v = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2  # (D, 3)
        t = np.linspace(0.0, 1.0, hi - lo)
        # every (profile, direction) pair, raised height by height together: the first
        # height at which a pair clears is its candidate; a pair stops once its curve is
        # longer than the best candidate so far
        shape = np.repeat(np.stack([_profile(t, tau) for tau in PROFILES]), N_DIRECTIONS, axis=0)
        dirs = np.tile(v, (len(PROFILES), 1))
        live = np.arange(len(shape))
        best, best_len = None, np.inf
        for h in heights:
            P = P0[None] + h * shape[live][:, :, None] * dirs[live][:, None, :]
            d = np.diff(P, axis=1)
            curve = np.sqrt(np.einsum("cij,cij->ci", d, d)).sum(axis=1)
            short = curve < best_len
            live, P, curve = live[short], P[short], curve[short]
            if len(live) == 0:
                break
            ok = clears(S, index, f, P, target)
            if ok.any():
                pick = np.flatnonzero(ok)[np.argmin(curve[ok])]
                best, best_len = P[pick], float(curve[pick])
                live = live[~ok]
        if best is not None:
            X[lo:hi] = best
    return X
