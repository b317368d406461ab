"""The candidate search: every contact row within a margin of the nodes, and the others' clearances.

A solve lists as candidate rows the pairs whose gap is below a margin (node rows: a node
against an obstacle sphere or a node of another fibre; segment rows: a segment against an
obstacle, against a node of another fibre, or, for coarse segments, against another fibre's
segment, see :mod:`fibrewrap.contact.capsules`). Every
pair found within the search's shell but not listed lowers the clearance of its nodes: no
unlisted pair can close while each node stays within half its clearance of where the set
was found (:data:`fibrewrap.contact.pairs.MOVE_FRACTION`). The broad phase is the obstacle
index (:class:`~fibrewrap.contact.pairs.ObstacleIndex`) and a KD-tree over the nodes; the
narrow phase is compiled (:mod:`fibrewrap.contact.search`). The functions take the problem,
a :class:`~fibrewrap.solve.system.ChainSystem` ``S``, for its arrays (radii, free nodes,
attachment exemptions, obstacles) and its obstacle index.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from .capsules import SegmentSet
from .keys import PAIR_KEY_OFFSET, in_sorted, pair_keys
from .pairs import ContactSet
from .search import body_pairs, fibre_pairs, node_segment_pairs, segment_body_pairs, split_rows
from .triangles import expand_pairs, node_mesh_gaps, segment_mesh_gaps, segment_pairs

if TYPE_CHECKING:
    from ..solve.system import ChainSystem

__all__ = ["candidates", "fibre_clearance"]

# a carried set that must take new fibre rows takes every unlisted one within this many
# margins (fibre_clearance)
ADD_MARGIN = 1.25


def candidates(S: ChainSystem, X, margin: float, shell: float | None = None) -> ContactSet:
    """All constraints with gap < ``margin`` at X (exemptions applied).

    The search reaches ``shell`` (>= margin, default margin): the returned set's
    ``clearance`` (N,) is, per node, min(shell, the smallest gap of its pairs that are
    not listed), so that no unlisted pair can close while every node moves less than
    half its clearance; ``body_clearance`` (N, bodies) is the same per body, for the
    pairs with that body's obstacles (:func:`fibrewrap.solve.ipm.carry_candidates`
    moves it with the bodies).
    """
    shell = margin if shell is None else max(float(shell), margin)
    reach = float(S.radii.max()) + shell
    if (S.index is None or reach > S.index.reach
            or not S.index.covers(X.take(S.free, axis=0))):  # fmt: skip
        S.build_index(X, pad=4.0 * reach, reach=reach)
    # one KD-tree over all nodes serves every fibre-fibre search
    tree = cKDTree(X)
    a, k, g_body = _body_pairs(S, X, reach)
    pa, pb, g_pair = _fibre_pairs(S, X, tree, reach)
    # list the pairs within the margin; the others bound each node's clearance
    clearance = np.full(S.n_nodes, shell)
    body_clear = np.full((S.n_nodes, S.n_bodies), shell)
    none, none_p = np.full(len(a), -1, np.intp), np.full(len(pa), -1, np.intp)
    lb = split_rows(g_body, margin, a, none, none, S.row_body(k), clearance, body_clear)
    lp = split_rows(g_pair, margin, pa, pb, none_p, none_p, clearance, body_clear)
    seg = _segment_candidates(S, X, tree, reach, margin, clearance, body_clear)
    if S.n_bodies:
        np.minimum(clearance, body_clear.min(axis=1), out=clearance)
    return ContactSet.build(a[lb], k[lb], pa[lp], pb[lp], S.n_nodes, S.n_key,
                            clearance, seg, body_clear)  # fmt: skip


def _body_pairs(S: ChainSystem, X, reach: float):
    """Free nodes against the obstacle spheres within ``reach`` of their surfaces (with a
    mesh: against the triangles those spheres meet), exemptions applied: nodes (q,),
    obstacles (q,) and gaps (q,)."""
    a, k = S.index.near(X, reach)
    if S.mesh is None:
        # the filters and gaps below in one compiled pass
        return body_pairs(a, k, S.is_free, S.body, S.exempt_any, S.exempt_end,
                          S.end_body, X, S.radii, S.centers,
                          S.obst_radii)  # fmt: skip
    keep = S.is_free[a]
    a, k = expand_pairs(a[keep], k[keep], S.mesh.leaf_faces, len(S.mesh.faces))
    keep = ~S.exempt_from(a, k)
    a, k = a[keep], k[keep]
    return a, k, node_mesh_gaps(X, S.radii, a, k, S.mesh)[0]


def _fibre_pairs(S: ChainSystem, X, tree, reach: float):
    """Nodes of different fibres within ``reach`` of each other's surface, at least one
    free (node a), not both next to attachments within their clearances: (q,) nodes a
    and b and gaps."""
    pairs = tree.query_pairs(float(S.radii.max()) + reach, output_type="ndarray")
    # sphere a a free node; filters and gaps in one compiled pass
    return fibre_pairs(pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp),
                       S.fibre_of, S.is_free, S.exempt_any, S.exempt_end,
                       S.end_point, S.end_radius, X, S.radii)  # fmt: skip


def _free_segments(S: ChainSystem, X):
    """The segments with a free node (the end segments too: a long one can pass through
    an obstacle its free node clears, three spheres over a ball): first nodes (s,), the
    KD-tree of their midpoints (s, 3) (None without segments), half the longest spring,
    radii (s,)."""
    sa = S.seg_a[S.is_free[S.seg_a] | S.is_free[S.seg_b]]
    mid = 0.5 * (X.take(sa, axis=0) + X.take(sa + 1, axis=0))
    half = 0.5 * float(S.spring_geometry(X)[1].max()) if len(sa) else 0.0
    r_seg = np.minimum(S.radii[sa], S.radii[sa + 1])
    return sa, cKDTree(mid) if len(sa) else None, half, r_seg


def _segment_body_pairs(S: ChainSystem, X, sa, mtree, reach: float, r_seg):
    """Inner segments against the obstacles near their midpoints (with a mesh: the
    vertices and convex edges those spheres meet, edges numbered after vertices),
    exempt where either end node is: rows (q,) into ``sa``, obstacles (q,), gaps (q,)."""
    j, k = S.index.near(mtree.data, reach)
    if S.mesh is None:
        # the exemptions and gaps below in one compiled pass
        return segment_body_pairs(j, k, sa, r_seg, S.body, S.exempt_any,
                                  S.exempt_end, S.end_body, X, S.centers,
                                  S.obst_radii)  # fmt: skip
    mesh = S.mesh
    jv, kv = expand_pairs(j, k, mesh.leaf_vertices, len(mesh.vertices))
    je, ke = expand_pairs(j, k, mesh.leaf_edges, len(mesh.edges))
    j, k = np.concatenate((jv, je)), np.concatenate((kv, len(mesh.vertices) + ke))
    if len(j):
        keep = ~(S.exempt_from(sa[j], k, True) | S.exempt_from(sa[j] + 1, k, True))
        j, k = j[keep], k[keep]
    return j, k, segment_mesh_gaps(X, r_seg[j], sa[j], k, S.mesh)[0]


def _node_segment_pairs(S: ChainSystem, X, tree, sa, mtree, reach: float, r_seg):
    """Nodes of other fibres near the segments' midpoints, not both next to shared
    attachments: nodes (q,), rows into ``sa`` (q,), the segments' first nodes, gaps."""
    pairs = tree.sparse_distance_matrix(mtree, reach, output_type="ndarray")
    # filters and gaps in one compiled pass
    return node_segment_pairs(pairs["i"].astype(np.intp), pairs["j"].astype(np.intp),
                              np.asarray(sa, np.intp), np.asarray(r_seg, float),
                              S.fibre_of, S.exempt_any, S.exempt_end,
                              S.end_point, S.end_radius, X, S.radii)  # fmt: skip


def _pair_rows(S: ChainSystem, X, sa, mtree, reach: float, half: float, r_seg):
    """Coarse segments (``S.coarse``) and the segments of other fibres within ``reach`` of
    their surface (midpoints within reach + twice ``half``, half the longest segment, plus
    twice the largest radius), not both next to shared attachments: (first nodes a (q,),
    the other segments' first nodes p (q,), a < p, gaps (q,)), the pair rows' candidates."""
    coarse = np.flatnonzero(S.coarse[sa])
    if len(coarse) == 0 or len(S.fibres) < 2:
        z = np.zeros(0, np.intp)
        return z, z, np.zeros(0)
    pairs = cKDTree(mtree.data[coarse]).sparse_distance_matrix(
        mtree, reach + 2.0 * half + 2.0 * float(r_seg.max()), output_type="ndarray"
    )
    i, j = coarse[pairs["i"]], pairs["j"].astype(np.intp)
    # two coarse segments are found from both: once
    once = ~S.coarse[sa[j]] | (i < j)
    return segment_pairs(i[once], j[once], np.asarray(sa, np.intp), np.asarray(r_seg, float),
                         S.fibre_of, S.exempt_any, S.exempt_end, S.end_point, S.end_radius,
                         np.ascontiguousarray(X, dtype=float))  # fmt: skip


def _split_pairs(g, margin: float, a, p, clearance, body_clear) -> np.ndarray:
    """:func:`split_rows` of pair rows: the rows to list (gap < ``margin``); the others
    lower the clearance of all four of their nodes."""
    none = np.full(len(a), -1, np.intp)
    listed = split_rows(g, margin, a, a + 1, p, none, clearance, body_clear)
    split_rows(g, margin, p + 1, none, none, none, clearance, body_clear)
    return listed


def _segment_candidates(S: ChainSystem, X, tree, reach: float, margin: float, clearance,
                        body_clear):  # fmt: skip
    """Segment rows (see :mod:`fibrewrap.contact.capsules`) with gap < ``margin`` at X.

    Searched from the free segments' midpoints out to ``reach`` plus half the longest
    segment; the gaps of the rows found but not listed lower ``clearance`` (N,) (fibre
    rows) and ``body_clear`` (N, bodies) (body rows) in place, for all the nodes of a
    row (a node moving by delta moves the segment or point by at most delta).
    """
    sa, mtree, half, r_seg = _free_segments(S, X)
    if len(sa) == 0:
        return SegmentSet.empty()
    j, k, g_body = _segment_body_pairs(S, X, sa, mtree, reach + half, r_seg)
    a = sa[j]
    r_max = float(S.radii.max())
    p, _, an, g_node = _node_segment_pairs(S, X, tree, sa, mtree, r_max + reach + half,
                                           r_seg)  # fmt: skip
    none, none_p = np.full(len(a), -1, np.intp), np.full(len(p), -1, np.intp)
    lb = split_rows(g_body, margin, a, a + 1, none, S.row_body(k, True), clearance,
                    body_clear)  # fmt: skip
    ln = split_rows(g_node, margin, p, an, an + 1, none_p, clearance, body_clear)
    qa, qp, g_pair = _pair_rows(S, X, sa, mtree, reach, half, r_seg)
    lq = _split_pairs(g_pair, margin, qa, qp, clearance, body_clear)
    return SegmentSet.build(a[lb], k[lb], an[ln], p[ln], S.n_nodes, S.n_key, qa[lq], qp[lq])


def fibre_clearance(S: ChainSystem, X, cs: ContactSet, margin: float, shell: float):
    """The fibre part of :func:`candidates` for a carried set ``cs``, at X.

    The nodes of every fibre move, so the fibre-fibre pairs (node and node-segment) are
    searched again (nodes only: it costs little). Returns (clearance (N,): per node,
    min(shell, the smallest gap of its pairs that are neither listed nor added), the
    pairs to add: a :class:`ContactSet` of the fibre rows that ``cs`` does not list, or
    None). Rows are added when one of them has a gap below ``margin``; then every unlisted
    pair within ADD_MARGIN times the margin joins: fibres that close in on each other over
    the steps of a motion would otherwise add a few rows at every step, and every added
    row means new rows and a new matrix layout.
    """
    reach = float(S.radii.max()) + shell
    tree = cKDTree(X)
    # the unlisted pairs of each kind: (gaps, n0, n1, n2, is a pair row)
    kinds = []
    pa, pb, g = _fibre_pairs(S, X, tree, reach)
    u = np.flatnonzero(~in_sorted(pair_keys(pa, pb, S.n_nodes, S.n_key),
                                  cs.key[cs.n_body :]))  # fmt: skip
    kinds.append((g[u], pa[u], pb[u], np.full(len(u), -1, np.intp), False))
    sa, mtree, half, r_seg = _free_segments(S, X)
    if len(sa):
        listed = cs.seg.key[cs.seg.n_body :]
        p, _, an, g = _node_segment_pairs(S, X, tree, sa, mtree,
                                          reach + float(S.radii.max()) + half, r_seg)  # fmt: skip
        u = np.flatnonzero(~in_sorted(pair_keys(an, p, S.n_nodes, S.n_key), listed))
        kinds.append((g[u], p[u], an[u], an[u] + 1, False))
        qa, qp, g = _pair_rows(S, X, sa, mtree, reach, half, r_seg)
        u = np.flatnonzero(~in_sorted(PAIR_KEY_OFFSET + pair_keys(qa, qp, S.n_nodes, S.n_key),
                                      listed))  # fmt: skip
        kinds.append((g[u], qa[u], qp[u], None, True))
    closing = any(bool((k[0] < margin).any()) for k in kinds)
    add_margin = ADD_MARGIN * margin if closing else margin
    out, no_body = np.full(S.n_nodes, shell), np.zeros((S.n_nodes, 0))
    added = []
    for g, n0, n1, n2, pair in kinds:
        if pair:
            take = _split_pairs(g, add_margin, n0, n1, out, no_body)
        else:
            take = split_rows(g, add_margin, n0, n1, n2, np.full(len(g), -1, np.intp), out,
                              no_body)  # fmt: skip
        added.append((n0[take], n1[take]))
    if not closing:
        return out, None
    none = np.zeros(0, np.intp)
    while len(added) < 3:
        added.append((none, none))
    (new_a, new_b), (seg_p, seg_a), (pair_a, pair_p) = added
    seg = SegmentSet.build(none, none, seg_a, seg_p, S.n_nodes, S.n_key, pair_a, pair_p)
    return out, ContactSet.build(none, none, new_a, new_b, S.n_nodes, S.n_key,
                                 seg=seg)  # fmt: skip
