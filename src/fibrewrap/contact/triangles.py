"""Exact mesh contact: fibre nodes and segments kept off a bone's triangles, edges and vertices.

With ``contact = "mesh"`` the sphere tree of a bone only finds candidates (each leaf lists
the triangles, convex edges and vertices it meets, :func:`leaf_features`); the constraints
are distances to the mesh itself:

* a **triangle row** keeps node x (radius r) off triangle T:
  g = d(x, T) - r >= 0, d the distance to the closest point y of T (Ericson, Real-Time
  Collision Detection, 2005, sec. 5.1.5). The gradient is n = (x - y) / d everywhere
  (the distance to a convex set is C1 outside it); the Hessian depends on the region of y:
  0 on the face, (I - n n^T - t t^T) / d on an edge (t its unit direction), (I - n n^T) / d
  at a vertex;
* a **vertex row** keeps a mesh vertex out of a fibre segment's capsule: the segment rows of
  :mod:`fibrewrap.contact.capsules` with the vertex as the point and radius 0;
* an **edge row** keeps a convex mesh edge [e0, e1] out of the capsule:
  g = min_{s,t} |x_a + s u - e0 - t v| - r_seg (Ericson sec. 5.1.9), u = x_{a+1} - x_a,
  v = e1 - e0. With D the closest-point difference, n = D / |D| and P = (I - n n^T) / d, the
  gradient is (1 - s) n at x_a and s n at x_{a+1}; the Hessian over z = (x_a, x_{a+1}) is
  f_zz - f_z.theta f_theta.theta^-1 f_theta.z over the parameters theta of (s, t) that are
  not clamped, with f_zz = (w w^T) kron P, f_theta.theta = J^T P J (J = [u, -v]),
  f_zs = w kron P u + (-n, n) and f_zt = -w kron P v (w = (1 - s, s)): a pair row of
  :mod:`fibrewrap.contact.capsules` whose other segment, the edge, does not move (its blocks
  are :func:`~fibrewrap.contact.capsules.row_factors`', over the segment's two slots).

Faces cannot enter a capsule between its nodes (the distance to a plane is affine along the
segment), and the free space at a concave edge is convex, so these three kinds, with the
node rows at the segment's ends, keep the whole fibre off the mesh.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from .search import shared_attachment

__all__ = [
    "MeshContact",
    "mesh_contact",
    "closest_point_triangle",
    "closest_points_segments",
    "crossing_pairs",
    "convex_edges",
    "leaf_features",
    "triangle_rows",
    "edge_rows",
]

FACE, EDGE, VERTEX = 0, 1, 2  # regions of a triangle's closest point
_PARALLEL = 1e-12  # |u x v|^2 below this times |u|^2 |v|^2: parallel lines (t is held)


@njit(cache=True, inline="always")
def _dot(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    return a0 * b0 + a1 * b1 + a2 * b2


@njit(cache=True)
def _closest_on_triangle(p, a, b, c, y, t):  # pragma: no cover - compiled
    """Closest point ``y`` (3,) of triangle abc to p; returns the region (FACE, EDGE,
    VERTEX), with the unit edge direction in ``t`` (3,) for an edge (else zeros).

    Ericson (2005), sec. 5.1.5, in scalars (no temporary arrays).
    """
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    t[0] = t[1] = t[2] = 0.0
    d1, d2 = _dot(ab0, ab1, ab2, ap0, ap1, ap2), _dot(ac0, ac1, ac2, ap0, ap1, ap2)
    if d1 <= 0.0 and d2 <= 0.0:
        y[0], y[1], y[2] = a[0], a[1], a[2]
        return VERTEX
    bp0, bp1, bp2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3, d4 = _dot(ab0, ab1, ab2, bp0, bp1, bp2), _dot(ac0, ac1, ac2, bp0, bp1, bp2)
    if d3 >= 0.0 and d4 <= d3:
        y[0], y[1], y[2] = b[0], b[1], b[2]
        return VERTEX
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        y[0], y[1], y[2] = a[0] + v * ab0, a[1] + v * ab1, a[2] + v * ab2
        n = np.sqrt(_dot(ab0, ab1, ab2, ab0, ab1, ab2))
        t[0], t[1], t[2] = ab0 / n, ab1 / n, ab2 / n
        return EDGE
    cp0, cp1, cp2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5, d6 = _dot(ab0, ab1, ab2, cp0, cp1, cp2), _dot(ac0, ac1, ac2, cp0, cp1, cp2)
    if d6 >= 0.0 and d5 <= d6:
        y[0], y[1], y[2] = c[0], c[1], c[2]
        return VERTEX
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        y[0], y[1], y[2] = a[0] + w * ac0, a[1] + w * ac1, a[2] + w * ac2
        n = np.sqrt(_dot(ac0, ac1, ac2, ac0, ac1, ac2))
        t[0], t[1], t[2] = ac0 / n, ac1 / n, ac2 / n
        return EDGE
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        bc0, bc1, bc2 = c[0] - b[0], c[1] - b[1], c[2] - b[2]
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        y[0], y[1], y[2] = b[0] + w * bc0, b[1] + w * bc1, b[2] + w * bc2
        n = np.sqrt(_dot(bc0, bc1, bc2, bc0, bc1, bc2))
        t[0], t[1], t[2] = bc0 / n, bc1 / n, bc2 / n
        return EDGE
    den = va + vb + vc
    v, w = vb / den, vc / den
    y[0] = a[0] + v * ab0 + w * ac0
    y[1] = a[1] + v * ab1 + w * ac1
    y[2] = a[2] + v * ab2 + w * ac2
    return FACE


def closest_point_triangle(P, T):
    """Closest points of triangles to points, with their regions.

    Parameters
    ----------
    P : (q, 3) float
        Points.
    T : (q, 3, 3) float
        Triangles (vertex, axis), one per point.

    Returns
    -------
    y : (q, 3) float
        The closest points.
    region : (q,) int
        FACE (0), EDGE (1) or VERTEX (2).
    tangent : (q, 3) float
        Unit direction of the edge (EDGE), else 0.
    """
    P, T = np.ascontiguousarray(P, float), np.ascontiguousarray(T, float)
    y, tan = np.empty_like(P), np.empty_like(P)
    region = np.empty(len(P), np.intp)
    _closest_triangles(P, T, y, tan, region)
    return y, region, tan


@njit(cache=True)
def _closest_triangles(P, T, y, tan, region):  # pragma: no cover - compiled
    for i in range(P.shape[0]):
        region[i] = _closest_on_triangle(P[i], T[i, 0], T[i, 1], T[i, 2], y[i], tan[i])


@njit(cache=True)
def _closest_on_segments(p0, u, q0, v):  # pragma: no cover - compiled
    """(s, t, s_free, t_free) of the closest points p0 + s u, q0 + t v of two segments
    (Ericson 2005, sec. 5.1.9); a parameter at 0 or 1 is not free."""
    r0, r1, r2 = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    uu = _dot(u[0], u[1], u[2], u[0], u[1], u[2])
    vv = _dot(v[0], v[1], v[2], v[0], v[1], v[2])
    f = _dot(v[0], v[1], v[2], r0, r1, r2)
    if uu <= 0.0 and vv <= 0.0:
        return 0.0, 0.0, False, False
    if uu <= 0.0:
        t = min(max(f / vv, 0.0), 1.0)
        return 0.0, t, False, 0.0 < t < 1.0
    c = _dot(u[0], u[1], u[2], r0, r1, r2)
    if vv <= 0.0:
        s = min(max(-c / uu, 0.0), 1.0)
        return s, 0.0, 0.0 < s < 1.0, False
    b = _dot(u[0], u[1], u[2], v[0], v[1], v[2])
    den = uu * vv - b * b
    s = min(max((b * f - c * vv) / den, 0.0), 1.0) if den > _PARALLEL * uu * vv else 0.0
    t = (b * s + f) / vv
    if t < 0.0:
        t, s = 0.0, min(max(-c / uu, 0.0), 1.0)
    elif t > 1.0:
        t, s = 1.0, min(max((b - c) / uu, 0.0), 1.0)
    return s, t, 0.0 < s < 1.0, 0.0 < t < 1.0


def closest_points_segments(P0, P1, Q0, Q1):
    """Closest-point parameters of segment pairs: (s (q,), t (q,)) on [P0, P1] and [Q0, Q1]
    (each (q, 3) float), in [0, 1]."""
    args = (np.ascontiguousarray(v, dtype=float).reshape(-1, 3) for v in (P0, P1, Q0, Q1))
    return _closest_points_segments(*args)


@njit(cache=True)
def _closest_points_segments(P0, P1, Q0, Q1):  # pragma: no cover - compiled
    """The loop of :func:`closest_points_segments`."""
    s, t = np.empty(len(P0)), np.empty(len(P0))
    for i in range(len(P0)):
        s[i], t[i] = _closest_on_segments(P0[i], P1[i] - P0[i], Q0[i], Q1[i] - Q0[i])[:2]
    return s, t


@njit(cache=True, inline="always")
def _segments_share_ends(a, b, exempt_any, exempt_end, end_point, end_radius):  # pragma: no cover
    """Whether the segments from nodes ``a`` and ``b`` (of two fibres) have ends next to
    attachment points whose end spheres overlap (:func:`~fibrewrap.contact.search.
    shared_attachment` of any of their four node pairs): exempt from each other there."""
    near = (exempt_any[a] or exempt_any[a + 1]) and (exempt_any[b] or exempt_any[b + 1])
    if not near:
        return False
    for i in (a, a + 1):
        for j in (b, b + 1):
            if shared_attachment(i, j, exempt_any, exempt_end, end_point, end_radius):
                return True
    return False


@njit(cache=True)
def crossing_pairs(pi, pj, sa, P, Q, mid, half, r, fibre_of, exempt_any, exempt_end, end_point,
                   end_radius):  # pragma: no cover - compiled  # fmt: skip
    """(h,) int: the first nodes of both segments of every pair (``pi``, ``pj``) (q,) of
    segments (rows of ``sa``, their first nodes; ends ``P``, ``Q`` (s, 3), midpoints ``mid``,
    half lengths ``half``, radii ``r``) of different fibres whose axes come closer than the
    larger radius: fibres through each other between their nodes. Pairs next to attachment
    points whose end spheres overlap (:func:`~fibrewrap.contact.search.shared_attachment`) are
    exempt; the midpoints prefilter (the axes are at least |m_i - m_j| - h_i - h_j apart).
    Both nodes of each hit, all the first segments' before the second ones'."""
    hit = np.zeros(pi.shape[0], np.bool_)
    for e in range(pi.shape[0]):
        i, j = pi[e], pj[e]
        a, b = sa[i], sa[j]
        if fibre_of[a] == fibre_of[b]:
            continue
        reach = half[i] + half[j] + max(r[i], r[j])
        d0, d1, d2 = mid[i, 0] - mid[j, 0], mid[i, 1] - mid[j, 1], mid[i, 2] - mid[j, 2]
        if not (d0 * d0 + d2 * d2) + d1 * d1 < reach * reach:  # (einsum's order)
            continue
        if _segments_share_ends(a, b, exempt_any, exempt_end, end_point, end_radius):
            continue
        s, t = _closest_on_segments(P[i], Q[i] - P[i], P[j], Q[j] - P[j])[:2]
        g0 = (P[i, 0] + s * (Q[i, 0] - P[i, 0])) - (P[j, 0] + t * (Q[j, 0] - P[j, 0]))
        g1 = (P[i, 1] + s * (Q[i, 1] - P[i, 1])) - (P[j, 1] + t * (Q[j, 1] - P[j, 1]))
        g2 = (P[i, 2] + s * (Q[i, 2] - P[i, 2])) - (P[j, 2] + t * (Q[j, 2] - P[j, 2]))
        hit[e] = np.sqrt((g0 * g0 + g2 * g2) + g1 * g1) < max(r[i], r[j])
    first = sa[pi[hit]]
    return np.concatenate((first, sa[pj[hit]]))


@njit(cache=True)
def segment_pairs(pi, pj, sa, r_seg, fibre_of, exempt_any, exempt_end, end_point, end_radius,
                  X):  # pragma: no cover - compiled  # fmt: skip
    """The pairs (``pi``, ``pj``) (q,) of segments (rows of ``sa``, their first nodes; radii
    ``r_seg``) of different fibres, not next to attachments whose end spheres overlap (as
    :func:`crossing_pairs`): (first nodes a, first nodes p of the other segments, with
    a < p, and gaps |q(s) - y(t)| - r_a - r_p at the closest points), the pair rows'
    narrow phase (:mod:`fibrewrap.contact.capsules`)."""
    keep = np.empty(pi.shape[0], np.intp)
    n = 0
    for e in range(pi.shape[0]):
        a, b = sa[pi[e]], sa[pj[e]]
        if fibre_of[a] == fibre_of[b]:
            continue
        if _segments_share_ends(a, b, exempt_any, exempt_end, end_point, end_radius):
            continue
        keep[n] = e
        n += 1
    a_out, p_out, g = np.empty(n, np.intp), np.empty(n, np.intp), np.empty(n)
    u, v = np.empty(3), np.empty(3)
    for o in range(n):
        e = keep[o]
        i, j = pi[e], pj[e]
        if sa[i] > sa[j]:
            i, j = j, i
        a, b = sa[i], sa[j]
        for k in range(3):
            u[k] = X[a + 1, k] - X[a, k]
            v[k] = X[b + 1, k] - X[b, k]
        s, t = _closest_on_segments(X[a], u, X[b], v)[:2]
        acc = 0.0
        for k in range(3):
            dk = X[a, k] + s * u[k] - X[b, k] - t * v[k]
            acc += dk * dk
        a_out[o], p_out[o], g[o] = a, b, np.sqrt(acc) - r_seg[i] - r_seg[j]
    return a_out, p_out, g


@njit(cache=True)
def triangle_rows(X, a, tri, rsum, gap, dist, normal, kappa, tan):  # pragma: no cover
    """Geometry of the triangle rows (node a[r] against triangle tri[r] (3, 3)), compiled.

    Writes the gap, distance, unit normal (from the mesh to the node), the curvature factor
    ``kappa`` (0 on a face, 1 on an edge or at a vertex) and the edge's unit tangent ``tan``
    (zeros elsewhere): the row's Hessian is kappa (I - n n^T - t t^T) / d.
    """
    y = np.empty(3)
    for r in range(a.shape[0]):
        x = X[a[r]]
        region = _closest_on_triangle(x, tri[r, 0], tri[r, 1], tri[r, 2], y, tan[r])
        v0, v1, v2 = x[0] - y[0], x[1] - y[1], x[2] - y[2]
        d = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        dist[r], gap[r] = d, d - rsum[r]
        if d > 0.0:
            normal[r, 0], normal[r, 1], normal[r, 2] = v0 / d, v1 / d, v2 / d
        else:
            # on the surface: the face normal (the node will be lifted off it)
            nf = np.cross(tri[r, 1] - tri[r, 0], tri[r, 2] - tri[r, 0])
            normal[r] = nf / np.sqrt(nf @ nf)
        kappa[r] = 0.0 if region == FACE else 1.0


@njit(cache=True)
def edge_rows(X, s_a, e0, e1, rsum, gap, dist, normal, s, u, w, t, v, free):  # pragma: no cover
    """Geometry of the edge rows (segment s_a[r], s_a[r] + 1 against edge [e0[r], e1[r]]).

    Writes gap, distance, unit normal (from the edge to the segment), the parameters s (on
    the segment) and t (on the edge), the vectors u and v, the gradient weights
    w = (0, 1 - s, s, 0) of the slots (point, x_a, x_{a+1}, none) and the free flags (s, t)
    (2,).
    """
    for r in range(s_a.shape[0]):
        i = s_a[r]
        for k in range(3):
            u[r, k] = X[i + 1, k] - X[i, k]
            v[r, k] = e1[r, k] - e0[r, k]
        sr, tr, fs, ft = _closest_on_segments(X[i], u[r], e0[r], v[r])
        dd = 0.0
        for k in range(3):
            normal[r, k] = X[i, k] + sr * u[r, k] - e0[r, k] - tr * v[r, k]
            dd += normal[r, k] * normal[r, k]
        d = np.sqrt(dd)
        s[r], t[r], free[r, 0], free[r, 1] = sr, tr, fs, ft
        dist[r], gap[r] = d, d - rsum[r]
        if d > 0.0:
            for k in range(3):
                normal[r, k] /= d
        else:
            normal[r, 0], normal[r, 1], normal[r, 2] = 1.0, 0.0, 0.0
        w[r, 0], w[r, 1], w[r, 2], w[r, 3] = 0.0, 1.0 - sr, sr, 0.0


def convex_edges(vertices, faces) -> np.ndarray:
    """(E, 2) int: the edges of a triangle mesh that are convex (dihedral angle below 180
    degrees on the outside) or on its boundary; the others cannot enter a capsule between
    its nodes.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
        Outward-oriented triangles.
    """
    faces = np.asarray(faces, np.intp)
    V = np.asarray(vertices, float)
    e = np.concatenate((faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]))
    opp = np.concatenate((faces[:, 2], faces[:, 0], faces[:, 1]))
    face = np.tile(np.arange(len(faces)), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, e, opp, face = key[order], e[order], opp[order], face[order]
    same = np.all(key[1:] == key[:-1], axis=1)
    n = np.cross(V[faces[:, 1]] - V[faces[:, 0]], V[faces[:, 2]] - V[faces[:, 0]])
    keep = np.ones(len(key), bool)
    # a shared edge (i, i + 1): convex where the other face's far vertex lies below this face
    i = np.flatnonzero(same)
    below = np.einsum("ij,ij->i", V[opp[i + 1]] - V[e[i, 0]], n[face[i]]) < 0.0
    keep[i + 1] = False  # each shared edge once
    keep[i] = below
    return key[keep]


def leaf_features(centers, radii, vertices, faces, edges):
    """What each leaf sphere meets: its triangles, convex edges and vertices (CSR).

    Every point of the mesh surface lies in some leaf (the tree covers it), so a node or
    segment within a distance D of a triangle, edge or vertex is within D of a leaf that
    lists it (:func:`fibrewrap.contact.candidates.candidates`).

    Parameters
    ----------
    centers, radii : (m, 3), (m,) float
        Leaf spheres, in the mesh's frame.
    vertices : (V, 3) float
    faces : (F, 3) int
    edges : (E, 2) int

    Returns
    -------
    faces, edges, vertices : scipy.sparse.csr_matrix, (m, F), (m, E), (m, V) bool
        Entry (k, j) where leaf k meets triangle, edge or vertex j.
    """
    V = np.asarray(vertices, float)
    C, R = np.asarray(centers, float), np.asarray(radii, float)
    tri = V[np.asarray(faces, np.intp)]
    seg = V[np.asarray(edges, np.intp)]
    out = []
    for parts in (tri, seg, V[:, None, :]):
        # candidates by bounding spheres, then the exact distance
        mid = parts.mean(axis=1)
        rad = np.sqrt(((parts - mid[:, None]) ** 2).sum(axis=2)).max(axis=1)
        tree = cKDTree(mid)
        hits = tree.query_ball_point(C, R + float(rad.max(initial=0.0)))
        k = np.repeat(np.arange(len(C)), [len(h) for h in hits])
        j = np.concatenate([np.asarray(h, np.intp) for h in hits]) if len(k) else k
        d = _feature_distance(C[k], parts[j])
        hit = d <= R[k]
        out.append(csr_matrix((np.ones(int(hit.sum()), bool), (k[hit], j[hit])),
                              shape=(len(C), len(parts))))  # fmt: skip
    return tuple(out)


def _feature_distance(P, parts) -> np.ndarray:
    """(q,) distances of points P (q, 3) to triangles (q, 3, 3), segments (q, 2, 3) or
    points (q, 1, 3)."""
    if parts.shape[1] == 3:
        y = closest_point_triangle(P, parts)[0]
    elif parts.shape[1] == 2:
        a, b = parts[:, 0], parts[:, 1]
        ab = b - a
        t = np.einsum("ij,ij->i", P - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
        y = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    else:
        y = parts[:, 0]
    return np.sqrt(((P - y) ** 2).sum(axis=1))


@dataclass(frozen=True, eq=False)
class MeshContact:
    """The bone meshes of a solve, for ``contact = "mesh"``, in the world frame.

    Attributes
    ----------
    vertices : (V, 3) float
        All bodies' vertices, stacked, length unit.
    faces : (F, 3) int
        Triangles into ``vertices``, outward oriented.
    edges : (E, 2) int
        The convex (and boundary) edges (:func:`convex_edges`).
    face_body, edge_body, vertex_body : (F,), (E,), (V,) int
        The body of each.
    leaf_faces, leaf_edges, leaf_vertices : csr_matrix
        (M, F), (M, E), (M, V): what each obstacle sphere (leaf) of the solve meets
        (:func:`leaf_features`), M the number of obstacle spheres.
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    face_body: np.ndarray
    edge_body: np.ndarray
    vertex_body: np.ndarray
    leaf_faces: csr_matrix
    leaf_edges: csr_matrix
    leaf_vertices: csr_matrix

    @property
    def n_features(self) -> int:
        """Vertices and edges: the points and segments of the segment rows (vertices first)."""
        return len(self.vertices) + len(self.edges)

    @functools.cached_property
    def feature_body(self) -> np.ndarray:
        """(V + E,) int: the body of each feature a segment row can name (vertices, then
        edges, as numbered in the rows)."""
        return np.concatenate((self.vertex_body, self.edge_body))

    def moved(self, vertices) -> MeshContact:
        """The same meshes with their vertices at ``vertices`` (V, 3) (a new step's poses)."""
        v = np.ascontiguousarray(vertices, float)
        if v.shape != self.vertices.shape:
            raise ValueError(f"vertices: expected shape {self.vertices.shape}, got {v.shape}")
        return MeshContact(v, self.faces, self.edges, self.face_body, self.edge_body,
                           self.vertex_body, self.leaf_faces, self.leaf_edges,
                           self.leaf_vertices)  # fmt: skip


def expand_pairs(a, k, leaf_map, n_features: int):
    """(a, j): the pairs (a[i], feature j) for every feature j that leaf k[i] meets, each
    pair once (grouped by a, ascending).

    Parameters
    ----------
    a, k : (q,) int
        Nodes (or segments) and the leaves found near them.
    leaf_map : csr_matrix (M, n_features)
        What each leaf meets (:func:`leaf_features`).
    """
    a = np.asarray(a, np.intp)
    order = np.argsort(a, kind="stable")
    return _expand(a[order], np.asarray(k, np.intp)[order], leaf_map.indptr.astype(np.intp),
                   leaf_map.indices.astype(np.intp), n_features)  # fmt: skip


@njit(cache=True)
def _expand(a, k, indptr, indices, n_features):  # pragma: no cover - compiled
    """The pairs of :func:`expand_pairs` for pairs (a, k) sorted by a: each feature is
    stamped with the last node that listed it, so a repeat costs one comparison."""
    total = 0
    for i in range(k.shape[0]):
        total += indptr[k[i] + 1] - indptr[k[i]]
    out_a, out_j = np.empty(total, np.intp), np.empty(total, np.intp)
    stamp = np.full(n_features, -1, np.intp)
    n = 0
    for i in range(k.shape[0]):
        for e in range(indptr[k[i]], indptr[k[i] + 1]):
            j = indices[e]
            if stamp[j] != a[i]:
                stamp[j] = a[i]
                out_a[n], out_j[n] = a[i], j
                n += 1
    return out_a[:n], out_j[:n]


def node_mesh_gaps(X, radii, a, k, mesh: MeshContact):
    """Gaps (q,), unit normals (q, 3) (from the mesh to the node) and distances (q,) of the
    triangle rows (node a[i], triangle k[i])."""
    q = len(a)
    out = [np.empty(q), np.empty(q), np.empty((q, 3)), np.empty(q), np.empty((q, 3))]
    tri = np.ascontiguousarray(mesh.vertices[mesh.faces[k]]).reshape(q, 3, 3)
    triangle_rows(np.ascontiguousarray(X, float), np.asarray(a, np.intp), tri,
                  np.ascontiguousarray(radii[a], dtype=float), *out)  # fmt: skip
    return out[0], out[2], out[1]


def segment_mesh_gaps(X, r_seg, a, k, mesh: MeshContact):
    """Gaps (q,), parameters s (q,), unit normals (q, 3) (from the feature to the segment)
    and distances (q,) of the vertex and edge rows (segment a[i], a[i] + 1 and feature k[i]:
    a vertex below ``len(mesh.vertices)``, else an edge)."""
    from .capsules import segment_geometry  # noqa: PLC0415

    V, nv, q = mesh.vertices, len(mesh.vertices), len(a)
    X = np.ascontiguousarray(X, float)
    gap, s, normal, dist = np.empty(q), np.empty(q), np.empty((q, 3)), np.empty(q)
    vert = k < nv
    if vert.any():
        sv, nn, dv, _ = segment_geometry(V[k[vert]], X[a[vert]], X[a[vert] + 1])
        s[vert], normal[vert], dist[vert], gap[vert] = sv, nn, dv, dv - r_seg[vert]
    e = np.flatnonzero(~vert)
    if len(e):
        ends = mesh.edges[k[e] - nv]
        ne = len(e)
        res = [
            np.empty(ne),
            np.empty(ne),
            np.empty((ne, 3)),
            np.empty(ne),
            np.empty((ne, 3)),
            np.empty((ne, 4)),
            np.empty(ne),
            np.empty((ne, 3)),
            np.empty((ne, 2), np.bool_),
        ]
        edge_rows(
            X,
            np.asarray(a[e], np.intp),
            np.ascontiguousarray(V[ends[:, 0]]),
            np.ascontiguousarray(V[ends[:, 1]]),
            np.ascontiguousarray(r_seg[e]),
            *res,
        )
        gap[e], dist[e], normal[e], s[e] = res[0], res[1], res[2], res[3]
    return gap, s, normal, dist


@njit(cache=True)
def _crosses(p0, p1, a, b, c):  # pragma: no cover - compiled
    """True when the segment p0 p1 passes through triangle abc (Moeller & Trumbore 1997)."""
    d = p1 - p0
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = e1 @ h
    if abs(det) < 1e-300:
        return False
    f = 1.0 / det
    sv = p0 - a
    u = f * (sv @ h)
    if u < 0.0 or u > 1.0:
        return False
    qv = np.cross(sv, e1)
    v = f * (d @ qv)
    if v < 0.0 or u + v > 1.0:
        return False
    t = f * (e2 @ qv)
    return 0.0 <= t <= 1.0


@njit(cache=True)
def segments_cross(P0, P1, T):  # pragma: no cover - compiled
    """(q,) bool: segment P0[i] P1[i] passes through triangle T[i] (3, 3)."""
    out = np.zeros(P0.shape[0], np.bool_)
    for i in range(P0.shape[0]):
        out[i] = _crosses(P0[i], P1[i], T[i, 0], T[i, 1], T[i, 2])
    return out


def mesh_contact(parts) -> MeshContact:
    """The :class:`MeshContact` of several bodies, stacked in the order of ``parts``.

    Parameters
    ----------
    parts : list of (vertices (V_i, 3), faces (F_i, 3), leaf_centers (m_i, 3), leaf_radii (m_i,))
        Per body, its mesh and the leaf spheres of its tree, in one frame; the leaves of all
        bodies, in this order, are the solve's obstacle spheres.

    Examples
    --------
    >>> import trimesh
    >>> ball = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    >>> leaves = (ball.triangles_center, np.full(len(ball.faces), 3.0))
    >>> mc = mesh_contact([(ball.vertices, ball.faces, *leaves)])
    >>> mc.leaf_faces.shape == (len(ball.faces), len(ball.faces))
    True
    """
    from scipy.sparse import block_diag  # noqa: PLC0415

    verts, faces, edges, maps = [], [], [], ([], [], [])
    fb, eb, vb = [], [], []
    nv = 0
    for body, (V, F, C, R) in enumerate(parts):
        V, F = np.asarray(V, float), np.asarray(F, np.intp)
        E = convex_edges(V, F)
        for acc, m in zip(maps, leaf_features(C, R, V, F, E), strict=True):
            acc.append(m)
        verts.append(V)
        faces.append(F + nv)
        edges.append(E + nv)
        fb.append(np.full(len(F), body))
        eb.append(np.full(len(E), body))
        vb.append(np.full(len(V), body))
        nv += len(V)
    lf, le, lv = (block_diag(m, format="csr").astype(bool) for m in maps)
    return MeshContact(np.ascontiguousarray(np.concatenate(verts)), np.concatenate(faces),
                       np.concatenate(edges).reshape(-1, 2), np.concatenate(fb),
                       np.concatenate(eb), np.concatenate(vb), lf, le, lv)  # fmt: skip


def winding_numbers(P, T) -> np.ndarray:
    """(q,) generalised winding numbers of the closed triangle set T (F, 3, 3) at the points
    P (q, 3): about 1 inside, 0 outside (van Oosterom & Strackee 1983, solid angles)."""
    out = np.zeros(len(P))
    for i, p in enumerate(np.asarray(P, float)):
        a, b, c = T[:, 0] - p, T[:, 1] - p, T[:, 2] - p
        la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
               + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)  # fmt: skip
        out[i] = np.sum(np.arctan2(num, den)) / (2.0 * np.pi)
    return out
