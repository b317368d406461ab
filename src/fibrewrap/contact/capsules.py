"""Capsule contact: a fibre segment's axis kept away from obstacle spheres and other fibres.

A fibre is continuous material, not a string of beads: between two nodes x_a, x_{a+1} its
centre line is the segment q(s) = x_a + s u, u = x_{a+1} - x_a, s in [0, 1], and the fibre is
the capsule of radius r around it. A *segment row* keeps a point y outside that capsule:

    g = |q(s*) - y| - (r_seg + rho) >= 0,   s* = clamp((y - x_a).u / |u|^2, 0, 1),

with y an obstacle centre (rho = R_k; "segment-body" rows) or a node of another fibre
(rho = its radius; "node-segment" rows) and r_seg = min(r_a, r_{a+1}). A *pair row* keeps two
capsules of different fibres apart: y = y(t*) = y_p + t* v on the other fibre's segment
(v = y_{p+1} - y_p), (s*, t*) the closest points of the two segments (Ericson 2005,
sec. 5.1.9), rho = min(r_p, r_{p+1}). Without pair rows, two coarse chains (segments longer
than the sum of their radii) could pass through each other between their nodes.

The distance is continuously differentiable (envelope theorem): with n = (q - y) / |q - y|
(from the point to the segment), slots z = (y_p, x_a, x_{a+1}, y_{p+1}) and weights
w = (-(1 - t), 1 - s, s, -t) (t = 0 and no y_{p+1} for a point row), the gradient is w_i n at
slot i. Its Hessian eliminates the interior parameters theta (s, and t of a pair row, where
strictly inside (0, 1)):

    H = (w w^T) kron P - C F^-1 C^T,   P = (I - n n^T) / d,
    C = f_z,theta = w kron (P c_theta) + dw/dtheta kron n,   F = f_theta,theta = c^T P c,

with c_s = u, c_t = -v (the derivatives of q - y) and d = |q - y| (H = f_zz - f_z,theta
f_theta,theta^-1 f_theta,z at the minimiser). For a point row with s inside this is
(w w^T) kron P - (d / |u|^2) c c^T, c = w kron u / d - (0, n, -n, 0). Segment rows complement
the node rows of :mod:`fibrewrap.contact.pairs` (a segment row with s clamped is the node row
of that end); with both, no obstacle sphere and no other fibre can enter a fibre between its
nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .keys import PAIR_KEY_OFFSET, body_keys, pair_keys
from .triangles import _PARALLEL, _closest_on_segments

__all__ = [
    "PAIR",
    "COARSE_LINK",
    "SegmentSet",
    "segment_geometry",
    "segment_hessians",
    "segment_blocks",
    "point_segment_distance",
    "row_block",
    "row_factors",
    "row_entry",
    "ROW_WORK",
    "segment_slots",
    "fibre_segment_geometry",
]

PAIR = -2  # SegmentSet.k of a pair row (segment against another fibre's segment)
# pair rows join a segment whose rest length exceeds this times the sum of its end radii (a
# coarse chain, whose spheres leave gaps) to the segments of other fibres. Two finer segments
# need none: a node within half a segment (<= r_a + r_{a+1} / 2) of their crossing keeps the
# axes 1.73 r apart at least; their capsules can overlap by up to 0.27 r where they cross
COARSE_LINK = 1.0


@dataclass(frozen=True)
class SegmentSet:
    """Candidate segment rows over the stacked nodes of all fibres.

    Attributes
    ----------
    a : (q,) int
        Global index of the segment's first node (the second is ``a + 1``).
    k : (q,) int
        Obstacle index of a segment-body row, -1 for a node-segment row, ``PAIR`` (-2) for a
        pair row.
    p : (q,) int
        Global index of the other fibre's node of a node-segment row, or of the first node of
        the other segment of a pair row (its second is ``p + 1``); -1 for a body row.
    key : (q,) int64
        Identifies a row across refreshes (body rows first, each group sorted; pair rows,
        keyed above every node-segment row, last).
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

    @property
    def pair(self) -> np.ndarray:
        """(q,) bool: the pair rows (segment against segment)."""
        return self.k == PAIR

    def other_end(self) -> np.ndarray:
        """(q - n_body,) int: the second node of each pair row's other segment, -1 for a
        node-segment row (the fibre rows' ``s_p1`` of :func:`row_geometry`)."""
        snb = self.n_body
        return np.where(self.k[snb:] == PAIR, self.p[snb:] + 1, -1).astype(np.intp)

    @staticmethod
    def build(a_body, k_body, a_node, p_node, n_nodes: int, n_obstacles: int, a_pair=None,
              p_pair=None) -> SegmentSet:  # fmt: skip
        """Stack body rows (segment, obstacle), node rows (segment, node) and pair rows
        (segment, the other segment's first node), each group sorted by key."""
        a_pair = np.zeros(0, np.intp) if a_pair is None else np.asarray(a_pair)
        p_pair = np.zeros(0, np.intp) if p_pair is None else np.asarray(p_pair)
        kb = body_keys(a_body, k_body, n_obstacles)
        kn = pair_keys(a_node, p_node, n_nodes, n_obstacles)
        kp = PAIR_KEY_OFFSET + pair_keys(a_pair, p_pair, n_nodes, n_obstacles)
        ob, on, op = np.argsort(kb), np.argsort(kn), np.argsort(kp)
        return SegmentSet(
            a=np.concatenate((a_body[ob], a_node[on], a_pair[op])).astype(np.intp),
            k=np.concatenate((k_body[ob], np.full(len(on), -1), np.full(len(op), PAIR))).astype(
                np.intp
            ),  # fmt: skip
            p=np.concatenate((np.full(len(ob), -1), p_node[on], p_pair[op])).astype(np.intp),
            key=np.concatenate((kb[ob], kn[on], kp[op])).astype(np.int64),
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


def segment_slots(pos, seg: SegmentSet) -> np.ndarray:
    """(q, 4) int: the positions ``pos`` (N,) (-1: fixed) of each segment row's slots (y_p,
    x_a, x_{a+1}, y_{p+1}); -1 for an obstacle point and for a point row's fourth slot."""
    if len(seg) == 0:
        return np.zeros((0, 4), np.intp)
    snb = seg.n_body
    p1 = seg.other_end()
    return np.ascontiguousarray(np.stack(
        (np.concatenate((np.full(snb, -1), pos[seg.p[snb:]])), pos[seg.a], pos[seg.a + 1],
         np.concatenate((np.full(snb, -1), np.where(p1 >= 0, pos[np.maximum(p1, 0)], -1)))),
        axis=1,
    ), dtype=np.intp)  # fmt: skip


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


def segment_weights(s, t=None) -> np.ndarray:
    """(q, 4) gradient weights of the slots (y_p, x_a, x_{a+1}, y_{p+1}):
    (-(1 - t), 1 - s, s, -t), t = 0 (the default) for a point row."""
    t = np.zeros_like(s) if t is None else np.asarray(t, dtype=float)
    return np.stack((t - 1.0, 1.0 - s, s, -t), axis=1)


def segment_hessians(s, normal, d, u, t=None, v=None) -> np.ndarray:
    """(q, 12, 12) Hessians of the segment distances over the slots (y_p, x_a, x_{a+1}, y_{p+1}).

    See the module docstring: (w w^T) kron P / d, less C F^-1 C^T over the closest-point
    parameters that are interior (``t``, ``v`` (q,), (q, 3): the other segment's parameter
    and vector, zeros for point rows). The reference for the compiled :func:`row_block`.
    """
    q = len(s)
    t = np.zeros(q) if t is None else np.asarray(t, dtype=float)
    v = np.zeros((q, 3)) if v is None else np.asarray(v, dtype=float)
    out = np.empty((q, 12, 12))
    for r in range(q):
        row_block(r, s, t, normal, d, u, v, np.ones(q), np.zeros(q), out[r])
        out[r] *= -1.0
    return out


def segment_blocks(s, normal, d, u, lam, sigma, floor: float = 0.0, t=None, v=None):
    """Newton blocks sigma g g^T - lam H of the segment rows that weigh above ``floor``.

    ``g`` is each row's gradient (w kron n) and ``H`` its Hessian (:func:`segment_hessians`);
    ``lam``, ``sigma`` (q,) the multipliers and barrier weights. Rows whose sigma and
    |lam| / d are both at most ``floor`` (far candidates) are left out. ``t``, ``v``: the
    other segment's parameter and vector (pair rows and a mesh's edge rows; zeros elsewhere).
    Compiled (numba): :func:`row_block` row by row.

    Returns
    -------
    near : (r,) int
        The rows kept, ascending.
    blocks : (r, 12, 12) float
        Their blocks over the slots (y_p, x_a, x_{a+1}, y_{p+1}).
    """
    q = len(s)
    t = np.zeros(q) if t is None else t
    v = np.zeros((q, 3)) if v is None else v
    lam, sigma, d, s, t, normal, u, v = (np.ascontiguousarray(x, dtype=float)
                                         for x in (lam, sigma, d, s, t, normal, u, v))  # fmt: skip
    near = np.flatnonzero((sigma > floor) | (np.abs(lam) > floor * d))
    out = np.empty((len(near), 12, 12))
    _segment_blocks(near, s, t, normal, d, u, v, lam, sigma, out)
    return near, out


ROW_WORK = 56  # the size of row_factors' work array


@njit(cache=True, inline="always")
def row_factors(r, s, t, normal, d, u, v, lam, sigma, work):  # pragma: no cover - compiled
    """The factors of segment row ``r``'s Newton block sigma g g^T - lam H into ``work``
    (``ROW_WORK``,): the weights w (work[0:4]), M = sigma n n^T - lam P (work[4:13],
    3 x 3 row-major) and E = C L (work[13:37], 12 x 2 row-major), L L^T = F^-1, over the
    interior parameters (the module docstring); the block's entry (3 a + i, 3 b + j) is
    w_a w_b M_ij + lam (E_I0 E_J0 + E_I1 E_J1) (:func:`row_entry`). Nearly parallel
    segments eliminate s alone (t held)."""
    n0, n1, n2 = normal[r, 0], normal[r, 1], normal[r, 2]
    nr = (n0, n1, n2)
    dd = d[r] if d[r] > 0.0 else 1.0
    sr, tr = s[r], t[r]
    work[0], work[1], work[2], work[3] = tr - 1.0, 1.0 - sr, sr, -tr
    sg, lr = sigma[r], lam[r]
    for i in range(3):
        for j in range(3):
            p = ((1.0 if i == j else 0.0) - nr[i] * nr[j]) / dd
            work[40 + 3 * i + j] = p  # P, kept for the columns below
            work[4 + 3 * i + j] = sg * nr[i] * nr[j] - lr * p
    # the interior parameters' columns c (work[49:55], 2 x 3) and P c (work[13:37] reused
    # below; first into E's place as C itself)
    k = 0
    for which in range(2):
        par = sr if which == 0 else tr
        vv = 0.0
        for i in range(3):
            x = u[r, i] if which == 0 else v[r, i]
            vv += x * x
        if not (0.0 < par < 1.0 and vv > 0.0):
            continue
        for i in range(3):
            work[49 + 3 * k + i] = u[r, i] if which == 0 else -v[r, i]
        # C[:, k] = w kron (P c) + dw/dparameter kron n; dw/ds = (0, -1, 1, 0), dw/dt = (1, 0,
        # 0, -1)
        for i in range(3):
            pc = (work[40 + 3 * i] * work[49 + 3 * k] + work[41 + 3 * i] * work[50 + 3 * k]
                  + work[42 + 3 * i] * work[51 + 3 * k])  # fmt: skip
            for a in range(4):
                if which == 0:
                    dw = -1.0 if a == 1 else (1.0 if a == 2 else 0.0)
                else:
                    dw = 1.0 if a == 0 else (-1.0 if a == 3 else 0.0)
                work[13 + 2 * (3 * a + i) + k] = work[a] * pc + dw * nr[i]
        k += 1
    # F = c^T P c over the k columns
    f00 = f01 = f11 = 0.0
    for i in range(3):
        for j in range(3):
            pij = work[40 + 3 * i + j]
            f00 += work[49 + i] * pij * work[49 + j]
            if k == 2:
                f01 += work[49 + i] * pij * work[52 + j]
                f11 += work[52 + i] * pij * work[52 + j]
    if k == 2 and f00 * f11 - f01 * f01 <= _PARALLEL * f00 * f11:
        k = 1  # parallel segments: eliminate s only (t held)
    # L with L L^T = F^-1 (lower triangular), applied to C's rows: E = C L
    if k == 0:
        for I in range(24):
            work[13 + I] = 0.0
    elif k == 1:
        l00 = 1.0 / np.sqrt(f00)
        for I in range(12):
            work[13 + 2 * I] *= l00
            work[14 + 2 * I] = 0.0
    else:
        det = f00 * f11 - f01 * f01
        i00, i01, i11 = f11 / det, -f01 / det, f00 / det
        l00 = np.sqrt(i00)
        l10 = i01 / l00
        l11 = np.sqrt(max(i11 - l10 * l10, 0.0))
        for I in range(12):
            c0, c1 = work[13 + 2 * I], work[14 + 2 * I]
            work[13 + 2 * I] = c0 * l00 + c1 * l10
            work[14 + 2 * I] = c1 * l11
    return lr


@njit(cache=True, inline="always")
def row_entry(work, lr, I, J):  # pragma: no cover - compiled
    """Entry (I, J) of the block whose factors :func:`row_factors` wrote into ``work``."""
    a, i, b, j = I // 3, I % 3, J // 3, J % 3
    return work[a] * work[b] * work[4 + 3 * i + j] + lr * (
        work[13 + 2 * I] * work[13 + 2 * J] + work[14 + 2 * I] * work[14 + 2 * J]
    )


@njit(cache=True)
def row_block(r, s, t, normal, d, u, v, lam, sigma, out):  # pragma: no cover - compiled
    """out (12, 12) = sigma g g^T - lam H of segment row ``r`` over its slots (y_p, x_a,
    x_{a+1}, y_{p+1}): g = w kron n, H = (w w^T) kron P - C F^-1 C^T (module docstring),
    with C, F over the parameters s (on the segment) and t (on the other segment: pair rows)
    that are interior (:func:`row_factors`)."""
    work = np.empty(ROW_WORK)
    lr = row_factors(r, s, t, normal, d, u, v, lam, sigma, work)
    for I in range(12):
        for J in range(12):
            out[I, J] = row_entry(work, lr, I, J)


@njit(cache=True)
def _segment_blocks(near, s, t, normal, d, u, v, lam, sigma, out):  # pragma: no cover
    """out[o] = the block of segment row near[o] (:func:`row_block`)."""
    for o in range(near.shape[0]):
        row_block(near[o], s, t, normal, d, u, v, lam, sigma, out[o])


def row_geometry(X, a, p_body, bf, rsum, s_a, s_p, s_p1, p_seg_body, s_rsum):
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
    s_p, s_p1 : (q - len(p_seg_body),) int
        The other fibre's node of each node-segment row, or the first node of the other
        segment of a pair row; the pair rows' second node (-1 for a node-segment row).
    p_seg_body : (snb, 3) float
        The obstacle centres of the segment-body rows (the first ``snb`` segment rows).
    s_rsum : (q,) float
        r_seg + rho of the segment rows.

    Returns
    -------
    gap, dist : (m + q,) float
    normal : (m + q, 3) float
        Node rows from the obstacle (or node b) to node a; segment rows from the point (or
        the other segment's closest point) to the segment.
    s, t : (q,) float
        The closest point's parameters on the segment and on the other segment (pair rows;
        0 elsewhere).
    u, v, w : (q, 3), (q, 3), (q, 4) float
        The segment vectors, the other segments' vectors (0 for point rows) and the
        gradient weights (:func:`segment_weights`).
    """
    m, q = len(a), len(s_a)
    gap, dist = np.empty(m + q), np.empty(m + q)
    normal = np.empty((m + q, 3))
    s, t, u, v, w = np.empty(q), np.empty(q), np.empty((q, 3)), np.empty((q, 3)), np.empty((q, 4))
    _row_geometry(np.ascontiguousarray(X, dtype=float), a, np.ascontiguousarray(p_body), bf,
                  rsum, s_a, s_p, s_p1, np.ascontiguousarray(p_seg_body), s_rsum,
                  gap, dist, normal, s, u, w, t, v)  # fmt: skip
    return gap, dist, normal, s, t, u, v, w


@njit(cache=True)
def _row_geometry(X, a, p_body, bf, rsum, s_a, s_p, s_p1, p_seg_body, s_rsum,
                  gap, dist, normal, s, u, w, t, v):  # pragma: no cover - compiled  # fmt: skip
    nb, m = p_body.shape[0], a.shape[0]
    dv = np.empty(3)
    for r in range(m):
        i = a[r]
        for k in range(3):
            dv[k] = X[i, k] - (p_body[r, k] if r < nb else X[bf[r - nb], k])
        d = np.sqrt(dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2])
        dist[r], gap[r] = d, d - rsum[r]
        if d > 0.0:
            for k in range(3):
                normal[r, k] = dv[k] / d
        else:
            # a node on the centre (a straight start through the centres): any direction;
            # the lift pushes such a node to its fibre's side
            normal[r, 0], normal[r, 1], normal[r, 2] = 1.0, 0.0, 0.0
    snb = p_seg_body.shape[0]
    y = np.empty(3)
    for r in range(s_a.shape[0]):
        i = s_a[r]
        pair = r >= snb and s_p1[r - snb] >= 0
        for k in range(3):
            y[k] = p_seg_body[r, k] if r < snb else X[s_p[r - snb], k]
            u[r, k] = X[i + 1, k] - X[i, k]
            v[r, k] = X[s_p1[r - snb], k] - y[k] if pair else 0.0
        if pair:
            sr, tr = _closest_on_segments(X[i], u[r], y, v[r])[:2]
        else:
            uu = u[r, 0] * u[r, 0] + u[r, 1] * u[r, 1] + u[r, 2] * u[r, 2]
            sr = 0.0
            for k in range(3):
                sr += (y[k] - X[i, k]) * u[r, k]
            sr = sr / uu if uu > 0.0 else 0.0
            sr, tr = min(max(sr, 0.0), 1.0), 0.0
        for k in range(3):
            dv[k] = X[i, k] + sr * u[r, k] - y[k] - tr * v[r, k]
        d = np.sqrt(dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2])
        j = m + r
        s[r], t[r], dist[j], gap[j] = sr, tr, d, d - s_rsum[r]
        if d > 0.0:
            for k in range(3):
                normal[j, k] = dv[k] / d
        else:
            # axes through one another: the common normal of two crossing lines, else any
            c0 = u[r, 1] * v[r, 2] - u[r, 2] * v[r, 1]
            c1 = u[r, 2] * v[r, 0] - u[r, 0] * v[r, 2]
            c2 = u[r, 0] * v[r, 1] - u[r, 1] * v[r, 0]
            cl = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            if cl > 0.0:
                normal[j, 0], normal[j, 1], normal[j, 2] = c0 / cl, c1 / cl, c2 / cl
            else:
                normal[j, 0], normal[j, 1], normal[j, 2] = 1.0, 0.0, 0.0
        w[r, 0], w[r, 1], w[r, 2], w[r, 3] = tr - 1.0, 1.0 - sr, sr, -tr


def fibre_segment_geometry(X, a, p, p1):
    """Closest points of the fibre segment rows (node-segment and pair rows), vectorised.

    ``a`` (q,): the segments' first nodes; ``p`` (q,): the other fibre's node, or the
    other segment's first node where ``p1`` (q,) (its second) is not -1. Returns (s, t,
    normal (from the point to the segment), d), as :func:`segment_geometry` for point rows.
    """
    q = len(a)
    a, p, p1 = (np.ascontiguousarray(x, dtype=np.intp) for x in (a, p, p1))
    s, t, u, v, w = np.empty(q), np.empty(q), np.empty((q, 3)), np.empty((q, 3)), np.empty((q, 4))
    gap, dist, normal = np.empty(q), np.empty(q), np.empty((q, 3))
    _row_geometry(np.ascontiguousarray(X, dtype=float), np.zeros(0, np.intp), np.zeros((0, 3)),
                  np.zeros(0, np.intp), np.zeros(0), a, p, p1, np.zeros((0, 3)), np.zeros(q),
                  gap, dist, normal, s, u, w, t, v)  # fmt: skip
    return s, t, normal, dist
