"""Compiled narrow phase of the candidate search: gaps, exemptions, rows and clearances.

A broad phase (:class:`~fibrewrap.contact.pairs.ObstacleIndex`, a KD-tree over the nodes)
returns every pair that might lie within the search reach: tens of thousands of them around
a bone covered by small leaf spheres. Each pair's gap is computed, pairs exempt from contact
are dropped, and the rest are split: a pair whose gap is below the margin becomes a
candidate row, any other lowers the clearance of its nodes
(:class:`~fibrewrap.contact.pairs.ContactSet`). Done with numpy, that is a dozen passes over
arrays of that length; these functions do each in one compiled loop, with the arithmetic of
:func:`~fibrewrap.contact.capsules.segment_geometry` and
:func:`~fibrewrap.contact.pairs.gaps_and_normals`.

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
    "body_pairs",
    "segment_body_pairs",
    "fibre_pairs",
    "node_segment_pairs",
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


@njit(cache=True, inline="always")
def _segment_point_gap(a0, a1, a2, b0, b1, b2, y0, y1, y2, rho_y, r_seg):  # pragma: no cover
    """dist(y, [a, b]) - rho_y - r_seg of :func:`segment_point_gaps`, from the coordinates
    (scalars: a compiled loop passing arrays to a function pays their reference counts)."""
    u0, u1, u2 = b0 - a0, b1 - a1, b2 - a2
    w0, w1, w2 = y0 - a0, y1 - a1, y2 - a2
    uu = u0 * u0 + u1 * u1 + u2 * u2
    s = (w0 * u0 + w1 * u1 + w2 * u2) / (uu if uu > 0.0 else 1.0)
    s = min(max(s, 0.0), 1.0)
    v0 = s * u0 - w0
    v1 = s * u1 - w1
    v2 = s * u2 - w2
    return np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) - rho_y - r_seg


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
        out[j] = _segment_point_gap(X[i, 0], X[i, 1], X[i, 2], X[i + 1, 0], X[i + 1, 1],
                                    X[i + 1, 2], Y[y, 0], Y[y, 1], Y[y, 2], rho[y],
                                    r_seg[j])  # fmt: skip
    return out


@njit(cache=True, inline="always")
def exempt(near0, near1, body0, body1, b):  # pragma: no cover - compiled
    """Whether a node is exempt from body ``b``: it lies near its fibre's origin
    (``near0``, that end's body ``body0``) or insertion (``near1``, ``body1``) and ``b`` is
    that body (the test of :func:`exempt_mask` for one pair; scalars, as a compiled loop
    passing arrays to a function pays their reference counts in every call)."""
    if near0 and b == body0:
        return True
    if near1 and b == body1:
        return True
    return False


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
        n = nodes[j]
        if exempt_any[n]:
            out[j] = exempt(exempt_end[n, 0], exempt_end[n, 1], end_body[n, 0], end_body[n, 1],
                            obstacle_body[k[j]])  # fmt: skip
    return out


@njit(cache=True, inline="always")
def shared_attachment(a, b, exempt_any, exempt_end, end_point, end_radius):  # pragma: no cover
    """Whether nodes ``a`` and ``b`` lie next to attachment points whose end spheres overlap
    (the test of :func:`shared_attachment_mask` for one pair; compiled loops call it only
    where both are ``exempt_any``, see :func:`exempt`)."""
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
        if exempt_any[pa[j]] and exempt_any[pb[j]]:
            out[j] = shared_attachment(pa[j], pb[j], exempt_any, exempt_end, end_point,
                                       end_radius)  # fmt: skip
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


# The narrow phase of fibrewrap.contact.candidates (contact = "leaves"): the pairs the broad phase
# found, filtered and their gaps computed in one pass each, in the order found (the same
# arrays as the masks and gap functions above give, one after the other).


@njit(cache=True)
def body_pairs(a, k, is_free, obstacle_body, exempt_any, exempt_end, end_body, X, radii,
               centers, obst_radii):  # pragma: no cover - compiled  # fmt: skip
    """Free nodes ``a`` (q,) against obstacle spheres ``k`` (q,), the exempt pairs left
    out: (nodes, obstacles, gaps (point_gaps))."""
    keep = np.empty(a.shape[0], np.intp)
    n = 0
    for e in range(a.shape[0]):
        i, b = a[e], obstacle_body[k[e]]
        near = exempt_any[i] and exempt(exempt_end[i, 0], exempt_end[i, 1], end_body[i, 0],
                                        end_body[i, 1], b)  # fmt: skip
        if is_free[i] and not near:
            keep[n] = e
            n += 1
    a_out, k_out, g = np.empty(n, np.intp), np.empty(n, np.intp), np.empty(n)
    for e in range(n):
        i, o = a[keep[e]], k[keep[e]]
        d0, d1, d2 = X[i, 0] - centers[o, 0], X[i, 1] - centers[o, 1], X[i, 2] - centers[o, 2]
        a_out[e], k_out[e] = i, o
        g[e] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - radii[i] - obst_radii[o]
    return a_out, k_out, g


@njit(cache=True)
def segment_body_pairs(j, k, sa, r_seg, obstacle_body, exempt_any, exempt_end, end_body, X,
                       centers, obst_radii):  # pragma: no cover - compiled  # fmt: skip
    """Segments (rows ``j`` (q,) of ``sa``, their first nodes) against obstacle spheres ``k``
    (q,), left out where either end node is exempt: (rows, obstacles, gaps
    (segment_point_gaps))."""
    keep = np.empty(j.shape[0], np.intp)
    n = 0
    for e in range(j.shape[0]):
        i, b = sa[j[e]], obstacle_body[k[e]]
        if exempt_any[i] and exempt(exempt_end[i, 0], exempt_end[i, 1], end_body[i, 0],
                                    end_body[i, 1], b):  # fmt: skip
            continue
        i += 1
        if exempt_any[i] and exempt(exempt_end[i, 0], exempt_end[i, 1], end_body[i, 0],
                                    end_body[i, 1], b):  # fmt: skip
            continue
        keep[n] = e
        n += 1
    j_out, k_out, g = np.empty(n, np.intp), np.empty(n, np.intp), np.empty(n)
    for e in range(n):
        row, o = j[keep[e]], k[keep[e]]
        j_out[e], k_out[e] = row, o
        i = sa[row]
        g[e] = _segment_point_gap(X[i, 0], X[i, 1], X[i, 2], X[i + 1, 0], X[i + 1, 1],
                                  X[i + 1, 2], centers[o, 0], centers[o, 1], centers[o, 2],
                                  obst_radii[o], r_seg[row])  # fmt: skip
    return j_out, k_out, g


@njit(cache=True)
def fibre_pairs(pa, pb, fibre_of, is_free, exempt_any, exempt_end, end_point, end_radius, X,
                radii):  # pragma: no cover - compiled  # fmt: skip
    """Node pairs (``pa``, ``pb``) (q,) of different fibres, at least one free, not both
    next to attachments whose end spheres overlap: (node a, the free one where only one
    is, node b, gaps)."""
    keep = np.empty(pa.shape[0], np.intp)
    n = 0
    for e in range(pa.shape[0]):
        a, b = pa[e], pb[e]
        if (fibre_of[a] != fibre_of[b] and (is_free[a] or is_free[b])
                and not (exempt_any[a] and exempt_any[b] and shared_attachment(
                    a, b, exempt_any, exempt_end, end_point, end_radius))):  # fmt: skip
            keep[n] = e
            n += 1
    a_out, b_out, g = np.empty(n, np.intp), np.empty(n, np.intp), np.empty(n)
    for e in range(n):
        a, b = pa[keep[e]], pb[keep[e]]
        if not is_free[a]:
            a, b = b, a
        d0, d1, d2 = X[a, 0] - X[b, 0], X[a, 1] - X[b, 1], X[a, 2] - X[b, 2]
        a_out[e], b_out[e] = a, b
        g[e] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - radii[a] - radii[b]
    return a_out, b_out, g


@njit(cache=True)
def node_segment_pairs(p, js, sa, r_seg, fibre_of, exempt_any, exempt_end, end_point,
                       end_radius, X, radii):  # pragma: no cover - compiled  # fmt: skip
    """Nodes ``p`` (q,) against the segments ``js`` (q,) (rows of ``sa``) of other fibres,
    not both next to attachments whose end spheres overlap (the node and either end of
    the segment): (nodes, rows, the segments' first nodes, gaps (segment_point_gaps))."""
    keep = np.empty(p.shape[0], np.intp)
    n = 0
    for e in range(p.shape[0]):
        q, an = p[e], sa[js[e]]
        near = exempt_any[q] and (exempt_any[an] or exempt_any[an + 1])
        if fibre_of[q] != fibre_of[an] and not (near and (
            shared_attachment(q, an, exempt_any, exempt_end, end_point, end_radius)
            or shared_attachment(q, an + 1, exempt_any, exempt_end, end_point, end_radius)
        )):  # fmt: skip
            keep[n] = e
            n += 1
    p_out, j_out, a_out, g = (np.empty(n, np.intp), np.empty(n, np.intp), np.empty(n, np.intp),
                              np.empty(n))  # fmt: skip
    for e in range(n):
        q, row = p[keep[e]], js[keep[e]]
        p_out[e], j_out[e], a_out[e] = q, row, sa[row]
        i = sa[row]
        g[e] = _segment_point_gap(X[i, 0], X[i, 1], X[i, 2], X[i + 1, 0], X[i + 1, 1],
                                  X[i + 1, 2], X[q, 0], X[q, 1], X[q, 2], radii[q],
                                  r_seg[row])  # fmt: skip
    return p_out, j_out, a_out, g
