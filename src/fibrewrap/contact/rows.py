"""The rows of a candidate set in the free coordinates: gaps, normals and the Jacobian's products.

:class:`ContactRows` holds a :class:`~fibrewrap.contact.pairs.ContactSet`'s index arrays in
the band order of a system's free nodes and evaluates every row at once (node rows, segment
rows, and with a mesh its triangle and edge rows): the gaps and their
:class:`RowGeometry`, J^T w and J dx by compiled passes, and the segment rows' Newton blocks.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix

from .capsules import _row_geometry, row_geometry, segment_blocks, segment_slots
from .triangles import edge_rows, triangle_rows

if TYPE_CHECKING:  # the system the rows are built for (fibrewrap.solve.system)
    from ..solve.system import ChainSystem

__all__ = ["ContactRows", "RowGeometry"]


class RowGeometry:
    """The geometry of all candidate rows at one set of nodes (see :meth:`ContactRows.gaps`).

    Attributes
    ----------
    normal : (n_rows, 3) float
        Unit normals: node rows from the obstacle (or node b) to node a; segment rows from the
        point (obstacle centre or other fibre's node) to the segment.
    dist : (n_rows,) float
        Centre distances (node rows) and point-segment distances (segment rows).
    s, u, w : (q,) float, (q, 3) float, (q, 4) float
        Segment rows: the closest point's parameter, the segment vector and the gradient
        weights of the slots (point or y_p, x_a, x_{a+1}, y_{p+1}).
    t, v : (q,) float, (q, 3) float
        Pair rows and a mesh's edge rows: the closest point's parameter on the other segment
        (or edge) and its vector (zeros for the other rows).
    """

    __slots__ = ("normal", "dist", "s", "u", "w", "t", "v", "curvature")

    def __init__(self, normal, dist, s, u, w, t, v, curvature=None):
        self.normal, self.dist, self.s, self.u, self.w = normal, dist, s, u, w
        self.t, self.v = t, v
        # contact = "mesh" only: the node rows' (kappa (m,), tangent (m, 3)), see
        # fibrewrap.contact.triangles
        self.curvature = curvature


class ContactRows:
    """The candidate constraints in the free coordinates, with their index arrays precomputed.

    Gradients and steps live in the band order of the free nodes, flattened (3 n_free,).
    The Newton loop uses the products J^T w and J dx (:meth:`jt`, :meth:`jdx`, compiled
    passes over the rows). The Jacobian J (n_rows, 3 n_free) itself, for the other back ends
    and the tests (:meth:`jacobian`), is a ``scipy.sparse`` CSR matrix built on first use,
    whose pattern is fixed for the candidate set; its values (+n_j at node a, -n_j at a free
    node b; w_i n_j at the four slots of a segment row) are refreshed from the geometry when
    it changes.
    """

    def __init__(self, S: ChainSystem, cs):
        nb = self.nb = cs.n_body
        self.m = len(cs)
        seg = self.seg = cs.seg
        self.q = len(seg)
        self.a, self.bf = cs.a, cs.b[nb:]
        self._k_body = cs.k[:nb]
        self.p_body = S.obstacle_points(self._k_body)
        self.rsum = S.radii[cs.a] + np.concatenate((S.obstacle_radii(self._k_body),
                                                    S.radii[self.bf]))  # fmt: skip
        self.n_free = S.n_free
        self.free = S.free.copy()  # the node order the rows' columns follow
        self.a_pos = S.pos[cs.a]
        # segment rows: the point (obstacle centre or node), the segment's nodes, radii
        snb = seg.n_body
        self.s_a, self.s_p, self.s_p1 = seg.a, seg.p[snb:], seg.other_end()
        self._k_seg = seg.k[:snb]
        self.p_seg_body = S.obstacle_points(self._k_seg)
        # one index type for the compiled geometry (row_geometry)
        self.a, self.bf, self.s_a, self.s_p, self.s_p1 = (
            np.ascontiguousarray(v, dtype=np.intp)
            for v in (self.a, self.bf, self.s_a, self.s_p, self.s_p1)
        )
        self.p_body = np.ascontiguousarray(self.p_body.reshape(-1, 3), dtype=float)
        self.p_seg_body = np.ascontiguousarray(self.p_seg_body.reshape(-1, 3), dtype=float)
        self.s_rsum = S.segment_rsum(seg)
        self.mesh = S.mesh
        if S.mesh is not None:
            self._mesh_points(S)
        # free positions of the slots (point or y_p, x_a, x_{a+1}, y_{p+1}), -1 for a fixed
        # node, an obstacle or no node
        self.slots = segment_slots(S.pos, seg)
        b_pos = self.b_pos = np.ascontiguousarray(S.pos[self.bf], dtype=np.intp)
        self.a_pos = np.ascontiguousarray(self.a_pos, dtype=np.intp)
        self.slots = np.ascontiguousarray(self.slots, dtype=np.intp)
        # (q, 12) the columns of each segment row's twelve entries (a fixed slot: three zeros
        # in column 0)
        c3 = np.arange(3)
        self.seg_cols = np.ascontiguousarray(
            np.where(np.repeat(self.slots >= 0, 3, axis=1),
                     3 * np.repeat(self.slots, 3, axis=1) + np.tile(c3, 4), 0),
            dtype=np.intp,
        )  # fmt: skip
        # the sign of node b's entries: -1 for a free b, 0 for the dummy entries
        self._neg_b = np.where(b_pos >= 0, -1.0, 0.0)[:, None]
        self._slot_free = (self.slots >= 0).astype(float)
        # J itself is built when first asked for (the Newton loop uses the compiled products
        # jt and jdx), in a box that every copy of these rows shares, with the geometry it holds
        self._shared = {"J": None, "holds": None}

    @property
    def J(self) -> csr_matrix:
        """The Jacobian's storage (n_rows, 3 n_free), CSR, built on first use: row by row,
        three entries for node a, and for a fibre pair three for node b (a fixed b: three
        zeros in column 0, so that every fibre row has six); twelve for a segment row."""
        if self._shared["J"] is None:
            nb, m = self.nb, self.m
            c3 = np.arange(3)
            cols_body = (3 * self.a_pos[:nb])[:, None] + c3
            b_pos = self.b_pos
            cols_b = np.where((b_pos >= 0)[:, None], (3 * b_pos)[:, None] + c3, 0)
            cols_fib = np.concatenate(((3 * self.a_pos[nb:])[:, None] + c3, cols_b), axis=1)
            fib_end = 3 * nb + 6 * (m - nb)
            indptr = np.concatenate((3 * np.arange(nb + 1), 3 * nb + 6 * np.arange(1, m - nb + 1),
                                     fib_end + 12 * np.arange(1, self.q + 1)))  # fmt: skip
            cols = np.concatenate((cols_body.ravel(), cols_fib.ravel(), self.seg_cols.ravel()))
            self._shared["J"] = csr_matrix(
                (np.zeros(len(cols)), cols.astype(np.int32), indptr.astype(np.int32)),
                shape=(m + self.q, 3 * self.n_free),
            )
        return self._shared["J"]

    def moved(self, S: ChainSystem) -> ContactRows:
        """The same rows for the obstacle centres of ``S`` (same candidates, radii and order).

        The Jacobian (pattern and values) is shared with ``self``; the values are rewritten
        whenever rows are used with a geometry other than the one it holds.
        """
        rows = copy.copy(self)
        rows.p_body = np.ascontiguousarray(S.obstacle_points(self._k_body).reshape(-1, 3),
                                           dtype=float)  # fmt: skip
        rows.p_seg_body = np.ascontiguousarray(S.obstacle_points(self._k_seg).reshape(-1, 3),
                                               dtype=float)  # fmt: skip
        if S.mesh is not None:
            rows.mesh = S.mesh
            rows._mesh_points(S)
        return rows

    def _mesh_points(self, S: ChainSystem) -> None:
        """``contact = "mesh"``: the triangles of the body rows (nb, 3, 3), the vertices or
        edges of the segment body rows (points and edge ends), from ``S.mesh`` now."""
        mesh = S.mesh
        V = mesh.vertices
        self.tri = np.ascontiguousarray(V[mesh.faces[self._k_body]])
        nv = len(V)
        k = self._k_seg
        self.is_edge = k >= nv
        ends = mesh.edges[np.where(self.is_edge, k - nv, 0)]
        e0 = np.where(self.is_edge[:, None], V[ends[:, 0]], V[np.minimum(k, nv - 1)])
        self.e0 = np.ascontiguousarray(e0.reshape(-1, 3))
        self.e1 = np.ascontiguousarray(V[ends[:, 1]].reshape(-1, 3))
        self.edge_rows = np.flatnonzero(self.is_edge)
        # the vertex rows' points (an edge row's entry is overwritten by edge_rows)
        self.p_body = np.ascontiguousarray(self.tri[:, 0].reshape(-1, 3))
        self.p_seg_body = self.e0

    def _set(self, geo: RowGeometry) -> None:
        """Put the normals (and segment weights) of ``geo`` into J (once per geometry)."""
        if geo is not self._shared["holds"]:
            nb, m = self.nb, self.m
            normal, data = geo.normal, self.J.data
            end = 3 * nb + 6 * (m - nb)
            data[: 3 * nb].reshape(nb, 3)[...] = normal[:nb]
            fib = data[3 * nb : end].reshape(-1, 6)
            fib[:, :3] = normal[nb:m]
            fib[:, 3:] = normal[nb:m] * self._neg_b
            if self.q:
                w = geo.w * self._slot_free
                data[end:].reshape(-1, 4, 3)[...] = w[:, :, None] * normal[m:, None, :]
            self._shared["holds"] = geo

    @property
    def geometry_arrays(self) -> tuple:
        """The arguments of :func:`~fibrewrap.contact.capsules.row_geometry` after the nodes:
        (a, p_body, bf, rsum, s_a, s_p, s_p1, p_seg_body, s_rsum), for compiled callers."""
        return (self.a, self.p_body, self.bf, self.rsum, self.s_a, self.s_p, self.s_p1,
                self.p_seg_body, self.s_rsum)  # fmt: skip

    @property
    def slot_free(self) -> np.ndarray:
        """(q, 4) float: 1 where a segment row's slot (y_p, x_a, x_{a+1}, y_{p+1}) is a free
        node."""
        return self._slot_free

    def gaps(self, X, normals: bool = True):
        """Gaps (n_rows,) and, unless ``normals`` is False, their :class:`RowGeometry`."""
        gap, dist, normal, s, t, u, v, w = row_geometry(X, *self.geometry_arrays)
        curvature = None
        if self.mesh is not None:
            curvature = self._mesh_geometry(X, gap, dist, normal, s, u, w, t, v)
        if not normals:
            return gap
        return gap, RowGeometry(normal, dist, s, u, w, t, v, curvature)

    def _mesh_geometry(self, X, gap, dist, normal, s, u, w, t, v):
        """``contact = "mesh"``: the triangle rows and edge rows, in place of the point
        geometry :func:`row_geometry` gave them; returns (kappa, tangent) of the node rows
        (fibre rows: 1, 0). An edge row is a pair row whose other segment (the edge, its
        parameter ``t`` and vector ``v``) does not move: the same Hessian."""
        nb, m = self.nb, self.m
        X = np.ascontiguousarray(X, dtype=float)
        kappa, tan = np.ones(m), np.zeros((m, 3))
        tri_rows = (gap[:nb], dist[:nb], normal[:nb], kappa[:nb], tan[:nb])
        out = [np.empty(nb), np.empty(nb), np.empty((nb, 3)), np.empty(nb), np.empty((nb, 3))]
        triangle_rows(X, self.a[:nb], self.tri, self.rsum[:nb], *out)
        for dst, src in zip(tri_rows, out, strict=True):
            dst[...] = src
        e = self.edge_rows
        if len(e):
            ne = len(e)
            res = [np.empty(ne), np.empty(ne), np.empty((ne, 3)), np.empty(ne),
                   np.empty((ne, 3)), np.empty((ne, 4)), np.empty(ne), np.empty((ne, 3)),
                   np.empty((ne, 2), np.bool_)]  # fmt: skip
            edge_rows(X, self.s_a[e], self.e0[e], self.e1[e], self.s_rsum[e], *res)
            gap[m + e], dist[m + e], normal[m + e] = res[0], res[1], res[2]
            s[e], u[e], w[e], t[e], v[e] = res[3:8]
        return kappa, tan

    def jacobian(self, geo: RowGeometry):
        """J (n_rows, 3 n_free), CSR, with the values of ``geo`` (shared storage: valid until
        the rows are next used with another geometry)."""
        self._set(geo)
        return self.J

    def jt(self, geo: RowGeometry, w) -> np.ndarray:
        """J^T w in the free coordinates (3 n_free,), by a compiled pass over the rows (the
        products of :meth:`jacobian`, summed in the same order)."""
        out = np.zeros(3 * self.n_free)
        if len(w):
            _jt(self.a_pos, self.b_pos, self.slots, geo.normal, self._w(geo),
                np.ascontiguousarray(w, dtype=float), out)  # fmt: skip
        return out

    def force_scales(self, geo: RowGeometry, lam, node) -> np.ndarray:
        """The contact forces' part of the local force scales (see
        :func:`fibrewrap.solve.scales.force_scales`): ``node`` (n_free,), N, is raised in
        place to the largest contact force each free node bears (|w_i lam_j| of a segment
        row); returns each row's scale (n_rows,), the largest ``node`` of its free nodes."""
        out = np.empty(self.m + self.q)
        _force_scales(self.a_pos, self.b_pos, self.slots, self._w(geo),
                      np.ascontiguousarray(lam, dtype=float), node, out)  # fmt: skip
        return out

    def weakest_scales(self, node) -> np.ndarray:
        """(n_rows,) the smallest of ``node`` (n_free,) (the force scales of
        :func:`fibrewrap.solve.scales.force_scales`) over each row's free nodes: the forces a
        row must exceed to matter to the balance of every node it touches."""
        out = node.take(self.a_pos)
        nb = self.nb
        if len(self.b_pos):
            b = np.where(self.b_pos >= 0, node.take(np.maximum(self.b_pos, 0)), np.inf)
            out[nb:] = np.minimum(out[nb:], b)
        if not self.q:
            return out
        seg = np.where(self.slots >= 0, node.take(np.maximum(self.slots, 0)), np.inf)
        return np.concatenate((out, seg.min(axis=1)))

    def jdx(self, geo: RowGeometry, dx) -> np.ndarray:
        """J dx (n_rows,): the linearised change of each gap for the step ``dx`` (3 n_free,)."""
        out = np.empty(self.m + self.q)
        _jdx(self.a_pos, self.b_pos, self.slots, geo.normal, self._w(geo),
             np.ascontiguousarray(dx, dtype=float), out)  # fmt: skip
        return out

    def _w(self, geo: RowGeometry) -> np.ndarray:
        """The segment rows' gradient weights (q, 3) (an empty array without segment rows)."""
        return geo.w if self.q else np.zeros((0, 4))

    def segment_correction(self, geo: RowGeometry, rows, need) -> np.ndarray:
        """The least-norm move (3 n_free,) of the free coordinates that opens the linearised
        gaps of the segment rows ``rows`` (r,) (0-based among the segment rows) by ``need``
        (r,) at the geometry ``geo``: J_L^T (J_L J_L^T)^-1 need, J_L those rows of J.

        Each row has twelve entries (w_i n over its slots, :mod:`fibrewrap.contact.capsules`;
        a fixed slot's are zero), so J_L J_L^T sums the products of the entries two rows
        have in the same column, without forming J_L; it is regularised by 1e-12 of its
        trace (nearly parallel rows).
        """
        rows = np.ascontiguousarray(rows, dtype=np.intp)
        vals = ((geo.w[rows] * self._slot_free[rows])[:, :, None]
                * geo.normal[self.m + rows][:, None, :]).reshape(-1, 12)  # fmt: skip
        return _least_norm_move(np.ascontiguousarray(self.seg_cols[rows], dtype=np.intp), vals,
                                np.asarray(need, dtype=float), 3 * self.n_free)  # fmt: skip

    def correct_segments(self, Xt, free3, trial, target, floor, rounds: int,
                         max_rows: int):  # fmt: skip
        """The line search's second-order correction of the segment rows at the trial nodes
        ``Xt`` (N, 3, moved in place), by compiled rounds: see
        :func:`fibrewrap.solve.ipm._correct_segments`, which calls this (the same rounds,
        the same numbers) unless the rows are a mesh's. ``trial``: (gaps, RowGeometry) at
        ``Xt``, whose arrays are updated in place; returns it."""
        gap, geo = trial
        _correct_rounds(np.ascontiguousarray(Xt).reshape(-1), free3, self.geometry_arrays,
                        self.seg_cols, self._slot_free, target, floor, rounds, max_rows,
                        (gap, geo.dist, geo.normal, geo.s, geo.u, geo.w, geo.t,
                         geo.v))  # fmt: skip
        return trial

    def trial_point(self, X, free3, alpha: float, dx, gap, Jdx, floor, rounds: int,
                    max_rows: int):  # fmt: skip
        """The line search's trial point X + alpha dx, its segment rows corrected, in one
        compiled pass (contact = "leaves"; None with a mesh's rows).

        The same numbers as moving the free coordinates ``free3`` (3 n_free,) of ``X`` (N, 3)
        by ``alpha * dx``, :meth:`gaps`, and :meth:`correct_segments` towards the planned
        gaps max(``gap`` + alpha ``Jdx``, ``floor``) (n_rows,). Returns (nodes (N, 3),
        (gaps, RowGeometry), whether every gap is at least its ``floor``).
        """
        if self.mesh is not None:
            return None
        m, q = self.m, self.q
        Xt = np.array(X, dtype=float, order="C")
        gap_t, dist = np.empty(m + q), np.empty(m + q)
        normal = np.empty((m + q, 3))
        s, u, w = np.empty(q), np.empty((q, 3)), np.empty((q, 4))
        t, v = np.empty(q), np.empty((q, 3))
        ok = _trial_point(Xt, free3, float(alpha), dx, gap, Jdx, floor, self.geometry_arrays,
                          self.seg_cols, self._slot_free, rounds, max_rows,
                          (gap_t, dist, normal, s, u, w, t, v))  # fmt: skip
        return Xt, (gap_t, RowGeometry(normal, dist, s, u, w, t, v)), ok

    def segment_terms(self, geo: RowGeometry, lam, sigma, floor: float = 0.0):
        """The segment rows' part of the Newton matrix, for :meth:`BlockScatter.assemble`
        (``segments=``): the blocks of :meth:`slot_blocks`, computed as they are added."""
        m = self.m
        return geo.s, geo.normal[m:], geo.dist[m:], geo.u, lam, sigma, floor, geo.t, geo.v

    def slot_blocks(self, geo: RowGeometry, lam, sigma, floor: float = 0.0):
        """Newton blocks sigma J_r^T J_r - lam H_r of the segment rows that carry any weight.

        ``lam``, ``sigma`` (q,) are the segment rows' multipliers and barrier weights. Rows
        whose weights sigma and |lam| / d are both at most ``floor`` (N / length unit) are left
        out: far candidates, whose blocks would not change the matrix beyond round-off
        (``floor`` a tiny fraction of the diagonal's smallest term, e.g. the proximal term).
        Returns (rows (r,) int, blocks (r, 12, 12)) for :meth:`BlockScatter.assemble`; see
        :func:`fibrewrap.contact.capsules.segment_blocks`.
        """
        return segment_blocks(*self.segment_terms(geo, lam, sigma, floor))


@njit(cache=True)
def _jt(a_pos, b_pos, slots, normal, w, lam, out):  # pragma: no cover - compiled
    """out += J^T lam: node rows +n at node a and -n at a free node b (the fibre rows, the
    last ``len(b_pos)`` node rows), segment rows w_i n at their free slots i."""
    m, nb = a_pos.shape[0], a_pos.shape[0] - b_pos.shape[0]
    for r in range(m):
        p = 3 * a_pos[r]
        for k in range(3):
            out[p + k] += normal[r, k] * lam[r]
        if r >= nb and b_pos[r - nb] >= 0:
            q = 3 * b_pos[r - nb]
            for k in range(3):
                out[q + k] += -normal[r, k] * lam[r]
    for r in range(slots.shape[0]):
        for i in range(slots.shape[1]):
            if slots[r, i] >= 0:
                p = 3 * slots[r, i]
                for k in range(3):
                    out[p + k] += w[r, i] * normal[m + r, k] * lam[m + r]


@njit(cache=True)
def _force_scales(a_pos, b_pos, slots, w, lam, node, out):  # pragma: no cover - compiled
    """node[i] = max(node[i], the contact forces at free node i); out[j] = the largest node
    scale of row j's free nodes (the rows and slots of :func:`_jt`)."""
    m, nb = a_pos.shape[0], a_pos.shape[0] - b_pos.shape[0]
    for r in range(m):
        f = abs(lam[r])
        node[a_pos[r]] = max(node[a_pos[r]], f)
        if r >= nb and b_pos[r - nb] >= 0:
            node[b_pos[r - nb]] = max(node[b_pos[r - nb]], f)
    for r in range(slots.shape[0]):
        for i in range(slots.shape[1]):
            if slots[r, i] >= 0:
                node[slots[r, i]] = max(node[slots[r, i]], abs(w[r, i] * lam[m + r]))
    for r in range(m):
        s = node[a_pos[r]]
        if r >= nb and b_pos[r - nb] >= 0:
            s = max(s, node[b_pos[r - nb]])
        out[r] = s
    for r in range(slots.shape[0]):
        s = 0.0
        for i in range(slots.shape[1]):
            if slots[r, i] >= 0:
                s = max(s, node[slots[r, i]])
        out[m + r] = s


@njit(cache=True)
def _jdx(a_pos, b_pos, slots, normal, w, dx, out):  # pragma: no cover - compiled
    """out = J dx (see :func:`_jt`)."""
    m, nb = a_pos.shape[0], a_pos.shape[0] - b_pos.shape[0]
    for r in range(m):
        p = 3 * a_pos[r]
        acc = 0.0
        for k in range(3):
            acc += normal[r, k] * dx[p + k]
        if r >= nb and b_pos[r - nb] >= 0:
            q = 3 * b_pos[r - nb]
            for k in range(3):
                acc += -normal[r, k] * dx[q + k]
        out[r] = acc
    for r in range(slots.shape[0]):
        acc = 0.0
        for i in range(slots.shape[1]):
            if slots[r, i] >= 0:
                p = 3 * slots[r, i]
                for k in range(3):
                    acc += w[r, i] * normal[m + r, k] * dx[p + k]
        out[m + r] = acc


@njit(cache=True)
def _least_norm_move(cols, vals, need, n):  # pragma: no cover - compiled
    """J^T (J J^T + eps I)^-1 need (n,) for the rows of J given by their entries ``vals``
    (r, e) in the columns ``cols`` (r, e); eps = 1e-12 max(1, trace J J^T)."""
    r, e = cols.shape[0], cols.shape[1]
    A = np.zeros((r, r))
    for u in range(r):
        for v in range(u, r):
            acc = 0.0
            for i in range(e):
                for j in range(e):
                    if cols[u, i] == cols[v, j]:
                        acc += vals[u, i] * vals[v, j]
            A[u, v] = acc
            A[v, u] = acc
    trace = 0.0
    for u in range(r):
        trace += A[u, u]
    eps = 1e-12 * max(1.0, trace)
    for u in range(r):
        A[u, u] += eps
    t = np.linalg.solve(A, need)
    out = np.zeros(n)
    for u in range(r):
        for i in range(e):
            out[cols[u, i]] += vals[u, i] * t[u]
    return out


@njit(cache=True)
def _correct_rounds(Xf, free3, geometry, cols, slot_free, target, floor, rounds, max_rows,
                    out):  # pragma: no cover - compiled  # fmt: skip
    """The rounds of :func:`fibrewrap.solve.ipm._correct_segments` on the flat nodes ``Xf``
    (3 N,), in place, with the geometry ``out`` (gap, dist, normal, s, u, w, t, v, as
    :func:`row_geometry` returns them, of the rows ``geometry``:
    :attr:`ContactRows.geometry_arrays`) updated after each round."""
    a, s_a = geometry[0], geometry[4]
    gap, normal, w = out[0], out[2], out[5]
    m, q = a.shape[0], s_a.shape[0]
    e = cols.shape[1]
    held = np.zeros(q, np.bool_)
    X = Xf.reshape(-1, 3)
    n = free3.shape[0]
    for _ in range(rounds):
        any_low = False
        low = np.zeros(q, np.bool_)
        for r in range(q):
            g = gap[m + r]
            if g < 0.9 * target[m + r] or g < floor[m + r]:
                low[r] = True
                held[r] = True
                any_low = True
        if not any_low:
            break
        fix = np.flatnonzero(held)
        if fix.shape[0] > max_rows:
            break
        need = np.zeros(fix.shape[0])
        vals = np.empty((fix.shape[0], e))
        sub = np.empty((fix.shape[0], e), np.intp)
        for o in range(fix.shape[0]):
            r = fix[o]
            if low[r]:
                need[o] = max(target[m + r], 2.0 * floor[m + r]) - gap[m + r]
            for i in range(e // 3):
                for k in range(3):
                    vals[o, 3 * i + k] = w[r, i] * slot_free[r, i] * normal[m + r, k]
            for j in range(e):
                sub[o, j] = cols[r, j]
        move = _least_norm_move(sub, vals, need, n)
        for i in range(n):
            Xf[free3[i]] += move[i]
        _row_geometry(X, *geometry, *out)


@njit(cache=True)
def _trial_point(Xt, free3, alpha, dx, gap0, Jdx, floor, geometry, cols, slot_free, rounds,
                 max_rows, out):  # pragma: no cover - compiled  # fmt: skip
    """:meth:`ContactRows.trial_point` on ``Xt`` (a copy of the nodes, moved in place), with
    the geometry into ``out`` (as :func:`_correct_rounds`): True when every gap is at least
    its floor."""
    Xf = Xt.reshape(-1)
    for i in range(free3.shape[0]):
        Xf[free3[i]] += alpha * dx[i]
    _row_geometry(Xt, *geometry, *out)
    gap = out[0]
    if geometry[4].shape[0]:
        planned = np.empty(gap0.shape[0])
        for j in range(gap0.shape[0]):
            planned[j] = max(gap0[j] + alpha * Jdx[j], floor[j])
        _correct_rounds(Xf, free3, geometry, cols, slot_free, planned, floor, rounds, max_rows,
                        out)  # fmt: skip
    for j in range(gap.shape[0]):
        if not gap[j] >= floor[j]:
            return False
    return True
