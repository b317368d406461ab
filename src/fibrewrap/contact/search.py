"""Compiled narrow phase of the candidate search: gaps, exemptions, rows and clearances.

A broad phase (KD-trees, :class:`~fibrewrap.contact.pairs.ObstacleIndex`) returns every pair
that might lie within the search reach: tens of thousands of them around a bone covered by
small leaf spheres. Each pair's gap is computed, pairs exempt from contact are dropped, and
the rest are split: a pair whose gap is below the margin becomes a candidate row, any other
lowers the clearance of its nodes (:class:`~fibrewrap.contact.pairs.ContactSet`). Done with
numpy, that is a dozen passes over arrays of that length; these functions do each in one
compiled loop, with the arithmetic of :func:`~fibrewrap.contact.capsules.segment_geometry`
and :func:`~fibrewrap.contact.pairs.gaps_and_normals`.

Every array is indexed by global node (``N``) or by obstacle (``M``); pair arrays are (q,).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "point_gaps",
    "segment_point_gaps",
    "exempt_mask",
    "shared_attachment_mask",
    "split_rows",
]


@njit(cache=True)
def point_gaps(P, rp, ip, Q, rq, iq):  # pragma: no cover - compiled
    """(q,) gaps |P[ip] - Q[iq]| - rp[ip] - rq[iq] of sphere pairs.

    P, Q : (n, 3), (m, 3) float centres; rp, rq : (n,), (m,) float radii; ip, iq : (q,) int.
    """
    q = len(ip)
    out = np.empty(q)
    for j in range(q):
        a, b = ip[j], iq[j]
        d0 = P[a, 0] - Q[b, 0]
        d1 = P[a, 1] - Q[b, 1]
        d2 = P[a, 2] - Q[b, 2]
        out[j] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - rp[a] - rq[b]
    return out


@njit(cache=True)
def segment_point_gaps(X, a, r_seg, Y, rho, iy):  # pragma: no cover - compiled
    """(q,) gaps of points to fibre segments: dist(Y[iy], [X[a], X[a + 1]]) - rho[iy] - r_seg.

    X : (N, 3) nodes; a : (q,) first nodes of the segments; r_seg : (q,) their radii;
    Y : (m, 3) points with radii rho (m,); iy : (q,) int. The closest point's parameter is
    clamped to [0, 1] as in :func:`~fibrewrap.contact.capsules.segment_geometry`.
    """
    q = len(a)
    out = np.empty(q)
    for j in range(q):
        i, y = a[j], iy[j]
        u0 = X[i + 1, 0] - X[i, 0]
        u1 = X[i + 1, 1] - X[i, 1]
        u2 = X[i + 1, 2] - X[i, 2]
        w0 = Y[y, 0] - X[i, 0]
        w1 = Y[y, 1] - X[i, 1]
        w2 = Y[y, 2] - X[i, 2]
        uu = u0 * u0 + u1 * u1 + u2 * u2
        s = (w0 * u0 + w1 * u1 + w2 * u2) / (uu if uu > 0.0 else 1.0)
        s = min(max(s, 0.0), 1.0)
        v0 = s * u0 - w0
        v1 = s * u1 - w1
        v2 = s * u2 - w2
        out[j] = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) - rho[y] - r_seg[j]
    return out


@njit(cache=True, inline="always")
def exempt(n, k, obstacle_body, exempt_any, exempt_end, end_body):  # pragma: no cover
    """Whether node ``n`` is exempt from the body of obstacle ``k`` (the test of
    :func:`exempt_mask` for one pair)."""
    if not exempt_any[n]:
        return False
    b = obstacle_body[k]
    return (exempt_end[n, 0] and b == end_body[n, 0]) or (exempt_end[n, 1] and b == end_body[n, 1])


@njit(cache=True)
def exempt_mask(nodes, k, obstacle_body, exempt_any, exempt_end, end_body):  # pragma: no cover
    """(q,) bool: node ``nodes[j]`` is exempt from the body of obstacle ``k[j]``.

    A node is exempt from the body of an attachment it lies next to: ``exempt_end`` (N, 2)
    bool says it lies within the attachment clearance of its fibre's origin (0) or insertion
    (1), ``end_body`` (N, 2) int is that end's body (-1 for none), ``exempt_any`` (N,) bool
    either; ``obstacle_body`` (M,) int is each obstacle's body.
    """
    q = len(nodes)
    out = np.zeros(q, np.bool_)
    for j in range(q):
        out[j] = exempt(nodes[j], k[j], obstacle_body, exempt_any, exempt_end, end_body)
    return out


@njit(cache=True, inline="always")
def shared_attachment(a, b, exempt_any, exempt_end, end_point, end_radius):  # pragma: no cover
    """Whether nodes ``a`` and ``b`` lie next to attachment points whose end spheres overlap
    (the test of :func:`shared_attachment_mask` for one pair)."""
    if not (exempt_any[a] and exempt_any[b]):
        return False
    for ea in range(2):
        if not exempt_end[a, ea]:
            continue
        for eb in range(2):
            if not exempt_end[b, eb]:
                continue
            reach = end_radius[a, ea] + end_radius[b, eb]
            d0 = end_point[a, ea, 0] - end_point[b, eb, 0]
            d1 = end_point[a, ea, 1] - end_point[b, eb, 1]
            d2 = end_point[a, ea, 2] - end_point[b, eb, 2]
            if np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= reach:  # touching counts
                return True
    return False


@njit(cache=True)
def shared_attachment_mask(
    pa, pb, exempt_any, exempt_end, end_point, end_radius
):  # pragma: no cover
    """(q,) bool: nodes ``pa[j]`` and ``pb[j]`` lie next to attachment points whose end
    spheres overlap (fibres attached that close together cannot be kept apart there).

    ``end_point`` (N, 2, 3) the ends of each node's fibre, ``end_radius`` (N, 2) its radii
    there; ``exempt_any``, ``exempt_end`` as in :func:`exempt_mask`.
    """
    q = len(pa)
    out = np.zeros(q, np.bool_)
    for j in range(q):
        out[j] = shared_attachment(pa[j], pb[j], exempt_any, exempt_end, end_point, end_radius)
    return out


@njit(cache=True)
def split_rows(gap, margin, n0, n1, n2, body, clearance, body_clear):  # pragma: no cover
    """(q,) bool: the pairs with gap < ``margin`` (the rows to list); every other pair lowers
    the clearance of its nodes to its gap, in place.

    gap : (q,) float; n0, n1, n2 : (q,) int, the pair's nodes (-1 where it has fewer than
    three: a node row has one or two, a segment row two or three); body : (q,) int, the
    obstacle's body, or -1 for a fibre-fibre pair. A body pair lowers ``body_clear``
    (N, bodies) at its body, a fibre pair ``clearance`` (N,).
    """
    q = len(gap)
    listed = np.empty(q, np.bool_)
    for j in range(q):
        g = gap[j]
        listed[j] = g < margin
        if listed[j]:
            continue
        b = body[j]
        for n in (n0[j], n1[j], n2[j]):
            if n < 0:
                continue
            if b >= 0:
                if g < body_clear[n, b]:
                    body_clear[n, b] = g
            elif g < clearance[n]:
                clearance[n] = g
    return listed
