"""Capsule contact: a fibre segment's axis kept away from obstacle spheres and other fibres' nodes.

A fibre is continuous material, not a string of beads: between two nodes x_a, x_{a+1} its
centre line is the segment q(s) = x_a + s u, u = x_{a+1} - x_a, s in [0, 1], and the fibre is
the capsule of radius r around it. A *segment row* keeps a point y outside that capsule:

    g = |q(s*) - y| - (r_seg + rho) >= 0,   s* = clamp((y - x_a).u / |u|^2, 0, 1),

with y an obstacle centre (rho = R_k; "segment-body" rows) or a node of another fibre
(rho = its radius; "node-segment" rows) and r_seg = min(r_a, r_{a+1}). The distance from a point
to a segment is continuously differentiable (envelope theorem): with n = (q - y) / |q - y|
(from the point to the segment), the gradient is (1 - s) n at x_a, s n at x_{a+1} and -n at y.
Its Hessian is, for the slots z = (y, x_a, x_{a+1}) and weights w = (-1, 1 - s, s),

    H = (w w^T) kron P / d                                   (s clamped at 0 or 1)
    H = (w w^T) kron P / d - (d / |u|^2) c c^T,  c = w kron u / d - (0, n, -n)   (0 < s < 1)

with P = I - n n^T and d = |q - y| (the second term from eliminating s: H = f_zz - f_zs f_sz /
f_ss, f_ss = |u|^2 / d at the minimiser). Segment rows complement the node rows of
:mod:`fibrewrap.contact.pairs` (a segment row with s clamped is the node row of that end); with
both, no obstacle sphere and no sphere of another fibre can enter a fibre between its nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .keys import body_keys, pair_keys

__all__ = [
    "SegmentSet",
    "segment_geometry",
    "segment_hessians",
    "segment_blocks",
    "point_segment_distance",
]


@dataclass(frozen=True)
class SegmentSet:
    """Candidate segment rows over the stacked nodes of all fibres.

    Attributes
    ----------
    a : (q,) int
        Global index of the segment's first node (the second is ``a + 1``).
    k : (q,) int
        Obstacle index of a segment-body row, -1 for a node-segment row.
    p : (q,) int
        Global index of the other fibre's node of a node-segment row, -1 for a body row.
    key : (q,) int64
        Identifies a row across refreshes (body rows first, each group sorted).
    n_body : int
        Number of segment-body rows (they come first).
    """

    a: np.ndarray
    k: np.ndarray
    p: np.ndarray
    key: np.ndarray
    n_body: int

    def __len__(self) -> int:
        return len(self.a)

    @staticmethod
    def empty() -> SegmentSet:
        z = np.zeros(0, np.intp)
        return SegmentSet(z, z, z, np.zeros(0, np.int64), 0)

    @staticmethod
    def build(a_body, k_body, a_node, p_node, n_nodes: int, n_obstacles: int) -> SegmentSet:
        """Stack body rows (segment, obstacle) and node rows (segment, node), sorted by key."""
        kb = body_keys(a_body, k_body, n_obstacles)
        kn = pair_keys(a_node, p_node, n_nodes, n_obstacles)
        ob, on = np.argsort(kb), np.argsort(kn)
        return SegmentSet(
            a=np.concatenate((a_body[ob], a_node[on])).astype(np.intp),
            k=np.concatenate((k_body[ob], np.full(len(on), -1))).astype(np.intp),
            p=np.concatenate((np.full(len(ob), -1), p_node[on])).astype(np.intp),
            key=np.concatenate((kb[ob], kn[on])),
            n_body=len(ob),
        )

    def subset(self, mask) -> SegmentSet:
        """The rows where ``mask`` (q,) is True."""
        mask = np.asarray(mask, bool)
        return SegmentSet(self.a[mask], self.k[mask], self.p[mask], self.key[mask],
                          int(mask[: self.n_body].sum()))  # fmt: skip

    def union(self, other: SegmentSet) -> SegmentSet:
        """The rows of both sets, without duplicates."""
        key, idx = np.unique(np.concatenate((self.key, other.key)), return_index=True)
        a = np.concatenate((self.a, other.a))[idx]
        k = np.concatenate((self.k, other.k))[idx]
        p = np.concatenate((self.p, other.p))[idx]
        body = k >= 0
        order = np.concatenate((np.flatnonzero(body), np.flatnonzero(~body)))
        return SegmentSet(a[order], k[order], p[order], key[order], int(body.sum()))


def segment_geometry(Y, P0, P1):
    """Closest points of segments to points, vectorised.

    Parameters
    ----------
    Y, P0, P1 : (q, 3) float
        The points and the segments' first and second ends.

    Returns
    -------
    s : (q,) float
        Parameter of the closest point q = P0 + s (P1 - P0), in [0, 1].
    normal : (q, 3) float
        Unit vector from the point to the segment (any unit vector where they coincide).
    d : (q,) float
        Distance |q - y|.
    u : (q, 3) float
        Segment vectors P1 - P0.
    """
    u = P1 - P0
    uu = np.einsum("ij,ij->i", u, u)
    t = np.einsum("ij,ij->i", Y - P0, u)
    s = np.clip(t / np.where(uu > 0, uu, 1.0), 0.0, 1.0)
    v = P0 + s[:, None] * u - Y
    d = np.sqrt(np.einsum("ij,ij->i", v, v))
    normal = v / np.where(d > 0, d, 1.0)[:, None]
    normal[d == 0] = (1.0, 0.0, 0.0)
    return s, normal, d, u


def point_segment_distance(Y, P0, P1) -> np.ndarray:
    """(q,) distances of the points Y (q, 3) to the segments [P0, P1] (q, 3 each)."""
    return segment_geometry(Y, P0, P1)[2]


def segment_weights(s) -> np.ndarray:
    """(q, 3) gradient weights of the slots (y, x_a, x_{a+1}): (-1, 1 - s, s)."""
    return np.stack((-np.ones_like(s), 1.0 - s, s), axis=1)


def segment_hessians(s, normal, d, u) -> np.ndarray:
    """(q, 9, 9) Hessians of the segment distances over the slots (y, x_a, x_{a+1}).

    See the module docstring; where the closest point is interior (0 < s < 1) the
    elimination term of the segment parameter is included, elsewhere (an end is closest) the
    distance is that of two points.
    """
    q = len(s)
    w = segment_weights(s)
    dd = np.where(d > 0, d, 1.0)
    P = np.eye(3)[None] - normal[:, :, None] * normal[:, None, :]  # (q, 3, 3)
    P /= dd[:, None, None]
    # (w w^T) kron P / d, as (q, 3, 3, 3, 3) = (row slot, row axis, column slot, column axis)
    ww = w[:, :, None] * w[:, None, :]
    H = ww[:, :, None, :, None] * P[:, None, :, None, :]
    H = H.reshape(q, 9, 9)
    # the elimination term on every row, weighted 0 where an end is closest
    uu = np.einsum("ij,ij->i", u, u)
    inner = (s > 0.0) & (s < 1.0) & (uu > 0.0)
    coef = np.where(inner, d / np.where(uu > 0, uu, 1.0), 0.0)
    c = (w[:, :, None] * u[:, None, :]) / dd[:, None, None]  # (q, 3, 3)
    c[:, 1] -= normal
    c[:, 2] += normal
    c = c.reshape(q, 9)
    cw = c * coef[:, None]
    H -= cw[:, :, None] * c[:, None, :]
    return H


def segment_blocks(s, normal, d, u, lam, sigma, floor: float = 0.0, edges=None):
    """Newton blocks sigma g g^T - lam H of the segment rows that weigh above ``floor``.

    ``g`` is each row's gradient (w kron n) and ``H`` its Hessian (:func:`segment_hessians`);
    ``lam``, ``sigma`` (q,) the multipliers and barrier weights. Rows whose sigma and
    |lam| / d are both at most ``floor`` (far candidates) are left out. ``edges``: the
    segment rows' edge data of a mesh solve (:class:`fibrewrap.solve.system.RowGeometry`),
    whose edge rows take the Hessian of :func:`fibrewrap.contact.triangles.edge_block`.
    Compiled (numba): the same numbers as the composition of :func:`segment_hessians` and
    :func:`segment_weights`, without the temporaries of numpy's broadcasting (tested to
    round-off).

    Returns
    -------
    near : (r,) int
        The rows kept, ascending.
    blocks : (r, 9, 9) float
        Their blocks over the slots (y, x_a, x_{a+1}).
    """
    lam = np.ascontiguousarray(lam, dtype=float)
    sigma = np.ascontiguousarray(sigma, dtype=float)
    d = np.ascontiguousarray(d, dtype=float)
    near = np.flatnonzero((sigma > floor) | (np.abs(lam) > floor * d))
    out = np.empty((len(near), 9, 9))
    s, normal, u = (np.ascontiguousarray(v, dtype=float) for v in (s, normal, u))
    if edges is not None and np.any(edges[0]):
        # contact = "mesh": edge rows have their own Hessian (fibrewrap.contact.triangles)
        from .triangles import mesh_segment_blocks  # noqa: PLC0415

        mesh_segment_blocks(near, s, normal, d, u, lam, sigma, edges, out, _segment_blocks)
        return near, out
    _segment_blocks(near, s, normal, d, u, lam, sigma, out)
    return near, out


@njit(cache=True, inline="always")
def segment_factors(r, s, normal, d, u, lam, sigma, work):  # pragma: no cover - compiled
    """The factors of segment row ``r``'s Newton block, into ``work`` (30,): with g = w kron n
    its gradient, c the elimination vector of its Hessian and P = I - n n^T, the block's
    entry of slots (a, b) and axes (k, l) is G_ak G_bl + lc C_ak C_bl - w_a w_b Q_kl, with
    G = sqrt(sigma) g (work[0:9]), C = c (work[9:18]), w (work[18:21]), Q = lam P / d
    (work[21:30], 3 x 3 row-major); returns lc = lam coef (the formula of
    :func:`segment_hessians` and :func:`segment_weights`, each factor scaled once)."""
    w0, w1, w2 = -1.0, 1.0 - s[r], s[r]
    work[18], work[19], work[20] = w0, w1, w2
    dd = d[r] if d[r] > 0.0 else 1.0
    uu = u[r, 0] * u[r, 0] + u[r, 1] * u[r, 1] + u[r, 2] * u[r, 2]
    coef = d[r] / uu if (s[r] > 0.0 and s[r] < 1.0 and uu > 0.0) else 0.0
    sq = np.sqrt(sigma[r]) if sigma[r] > 0.0 else 0.0
    for a in range(3):
        wa = work[18 + a]
        for k in range(3):
            work[3 * a + k] = sq * wa * normal[r, k]
            work[9 + 3 * a + k] = wa * u[r, k] / dd
    for k in range(3):
        work[12 + k] -= normal[r, k]
        work[15 + k] += normal[r, k]
    ld = lam[r] / dd
    for k in range(3):
        for m in range(3):
            work[21 + 3 * k + m] = ld * ((1.0 if k == m else 0.0) - normal[r, k] * normal[r, m])
    return lam[r] * coef


@njit(cache=True, inline="always")
def segment_pair_block(work, lc, a, b, out):  # pragma: no cover - compiled
    """out (3, 3): the block of slots (a, b) of the row whose factors ``work`` and ``lc``
    :func:`segment_factors` gave."""
    ww = work[18 + a] * work[18 + b]
    for k in range(3):
        i = 3 * a + k
        gi, ci = work[i], lc * work[9 + i]
        for m in range(3):
            j = 3 * b + m
            out[k, m] = gi * work[j] + ci * work[9 + j] - ww * work[21 + 3 * k + m]


@njit(cache=True)
def _segment_blocks(near, s, normal, d, u, lam, sigma, out):  # pragma: no cover - compiled
    work = np.empty(30)
    blk = np.empty((3, 3))
    for o in range(near.shape[0]):
        lc = segment_factors(near[o], s, normal, d, u, lam, sigma, work)
        for a in range(3):
            for b in range(3):
                segment_pair_block(work, lc, a, b, blk)
                for k in range(3):
                    for m in range(3):
                        out[o, 3 * a + k, 3 * b + m] = blk[k, m]


def row_geometry(X, a, p_body, bf, rsum, s_a, s_p, p_seg_body, s_rsum):
    """Gaps and geometry of node rows and segment rows at the nodes X, in one compiled pass.

    Parameters
    ----------
    X : (N, 3) float
        All nodes.
    a : (m,) int
        Node of each node row; the first ``len(p_body)`` are body rows.
    p_body : (nb, 3) float
        The obstacle centres of the body rows.
    bf : (m - nb,) int
        The other fibre's node of each fibre row.
    rsum : (m,) float
        The radii sums of the node rows.
    s_a : (q,) int
        First node of each segment row's segment (the second is ``s_a + 1``).
    s_p : (q - len(p_seg_body),) int
        The other fibre's node of each node-segment row.
    p_seg_body : (snb, 3) float
        The obstacle centres of the segment-body rows (the first ``snb`` segment rows).
    s_rsum : (q,) float
        r_seg + rho of the segment rows.

    Returns
    -------
    gap, dist : (m + q,) float
    normal : (m + q, 3) float
        Node rows from the obstacle (or node b) to node a; segment rows from the point to
        the segment (see :func:`segment_geometry`).
    s : (q,) float
    u, w : (q, 3) float
        Segment vectors and the gradient weights (-1, 1 - s, s) (:func:`segment_weights`).
    """
    m, q = len(a), len(s_a)
    gap, dist = np.empty(m + q), np.empty(m + q)
    normal = np.empty((m + q, 3))
    s, u, w = np.empty(q), np.empty((q, 3)), np.empty((q, 3))
    _row_geometry(np.ascontiguousarray(X, dtype=float), a, np.ascontiguousarray(p_body), bf,
                  rsum, s_a, s_p, np.ascontiguousarray(p_seg_body), s_rsum,
                  gap, dist, normal, s, u, w)  # fmt: skip
    return gap, dist, normal, s, u, w


@njit(cache=True)
def _row_geometry(X, a, p_body, bf, rsum, s_a, s_p, p_seg_body, s_rsum,
                  gap, dist, normal, s, u, w):  # pragma: no cover - compiled  # fmt: skip
    nb, m = p_body.shape[0], a.shape[0]
    v = np.empty(3)
    for r in range(m):
        i = a[r]
        for k in range(3):
            v[k] = X[i, k] - (p_body[r, k] if r < nb else X[bf[r - nb], k])
        d = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        dist[r], gap[r] = d, d - rsum[r]
        if d > 0.0:
            for k in range(3):
                normal[r, k] = v[k] / d
        else:
            # a node on the centre (a straight start through the centres): any direction;
            # the lift pushes such a node to its fibre's side
            normal[r, 0], normal[r, 1], normal[r, 2] = 1.0, 0.0, 0.0
    snb = p_seg_body.shape[0]
    y = np.empty(3)
    for r in range(s_a.shape[0]):
        i = s_a[r]
        for k in range(3):
            y[k] = p_seg_body[r, k] if r < snb else X[s_p[r - snb], k]
            u[r, k] = X[i + 1, k] - X[i, k]
        uu = u[r, 0] * u[r, 0] + u[r, 1] * u[r, 1] + u[r, 2] * u[r, 2]
        t = 0.0
        for k in range(3):
            t += (y[k] - X[i, k]) * u[r, k]
        t = t / uu if uu > 0.0 else 0.0
        t = min(max(t, 0.0), 1.0)
        for k in range(3):
            v[k] = X[i, k] + t * u[r, k] - y[k]
        d = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        j = m + r
        s[r], dist[j], gap[j] = t, d, d - s_rsum[r]
        if d > 0.0:
            for k in range(3):
                normal[j, k] = v[k] / d
        else:
            normal[j, 0], normal[j, 1], normal[j, 2] = 1.0, 0.0, 0.0
        w[r, 0], w[r, 1], w[r, 2] = -1.0, 1.0 - t, t
