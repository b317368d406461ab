"""Exact mesh contact rows: distances, gradients and Hessians against finite differences."""

import numpy as np
import pytest
import trimesh

from fibrewrap.contact.capsules import row_block
from fibrewrap.contact.triangles import (
    EDGE,
    FACE,
    VERTEX,
    closest_point_triangle,
    convex_edges,
    edge_rows,
    leaf_features,
    triangle_rows,
)

TRI = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.3, 1.7, 0.0]])


def _tri_row(x):
    """(g, n, kappa, tangent) of one triangle row at node x (radius 0)."""
    out = [np.zeros(1), np.zeros(1), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 3))]
    triangle_rows(x[None], np.zeros(1, np.intp), TRI[None], np.zeros(1), *out)
    gap, _, n, kappa, tan = out
    return gap[0], n[0], kappa[0], tan[0]


@pytest.mark.parametrize(
    "x, region",
    [((0.8, 0.5, 0.7), FACE), ((1.0, -0.6, 0.4), EDGE), ((-0.5, -0.4, 0.3), VERTEX),
     ((1.5, 1.2, -0.5), EDGE), ((0.3, 2.4, 0.2), VERTEX)],
)  # fmt: skip
def test_triangle_row_distance_gradient_and_hessian(x, region):
    x = np.array(x)
    y, reg, _ = closest_point_triangle(x[None], TRI[None])
    assert reg[0] == region
    # the distance is the least over a dense sample of the triangle
    u, v = np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, 1, 401))
    inside = u + v <= 1
    pts = TRI[0] + u[inside, None] * (TRI[1] - TRI[0]) + v[inside, None] * (TRI[2] - TRI[0])
    g, n, kappa, tan = _tri_row(x)
    assert g == pytest.approx(np.linalg.norm(pts - x, axis=1).min(), abs=1e-4)
    h = 1e-6
    fd = np.array([(_tri_row(x + h * e)[0] - _tri_row(x - h * e)[0]) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(n, fd, atol=1e-8)
    H = kappa * (np.eye(3) - np.outer(n, n) - np.outer(tan, tan)) / (g + 0.0)
    fd_H = np.array([(_tri_row(x + h * e)[1] - _tri_row(x - h * e)[1]) / (2 * h)
                     for e in np.eye(3)])  # fmt: skip
    np.testing.assert_allclose(H, fd_H, atol=1e-6)
    if region == FACE:
        np.testing.assert_allclose(H, 0.0)


def _edge_row(z, e0, e1):
    """Geometry of one edge row for the segment z[:3] -> z[3:] and edge [e0, e1]."""
    X = z.reshape(2, 3)
    out = [np.zeros(1), np.zeros(1), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 3)),
           np.zeros((1, 4)), np.zeros(1), np.zeros((1, 3)), np.zeros((1, 2), np.bool_)]  # fmt: skip
    edge_rows(X, np.zeros(1, np.intp), e0[None], e1[None], np.zeros(1), *out)
    return out


@pytest.mark.parametrize(
    "seg, edge",
    [
        # crossing: both parameters free
        (((-1, 0.2, 1.0), (1.2, -0.1, 1.1)), ((0.1, -1, 0.0), (-0.2, 1.5, 0.3))),
        # the segment's end is closest (s clamped, t free)
        (((0.5, 0.0, 1.0), (2.0, 0.3, 2.0)), ((0.0, -1, 0.0), (0.1, 1.0, 0.0))),
        # the edge's end is closest (t clamped, s free)
        (((-1, 0.0, 0.5), (1.0, 0.2, 0.6)), ((0.0, 0.1, 0.0), (0.2, 0.3, -1.5))),
        # both ends (both clamped)
        (((1.0, 1.0, 1.0), (2.0, 1.5, 2.0)), ((0.0, 0.0, 0.0), (-1.0, -0.2, 0.1))),
    ],
)
def test_edge_row_gradient_and_hessian(seg, edge):
    z = np.array(seg, float).ravel()
    e0, e1 = (np.array(p, float) for p in edge)
    gap, dist, n, s, u, w, t, v, free = _edge_row(z, e0, e1)
    # the distance against a dense sampling of both segments
    a = np.linspace(0, 1, 801)
    P = z[:3] + a[:, None] * (z[3:] - z[:3])
    Q = e0 + a[:, None] * (e1 - e0)
    brute = np.sqrt(((P[:, None] - Q[None]) ** 2).sum(axis=2)).min()
    assert gap[0] == pytest.approx(brute, abs=1e-5)
    h = 1e-6
    g = lambda zz: _edge_row(zz, e0, e1)[0][0]  # noqa: E731
    grad = np.concatenate((w[0, 1] * n[0], w[0, 2] * n[0]))
    fd = np.array([(g(z + h * e) - g(z - h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(grad, fd, atol=1e-7)
    # the solver's block: a pair row whose other segment is the (fixed) edge, slots (e0, x_a,
    # x_{a+1}, e1); the edge's slots are never scattered (they are no unknowns)
    H12 = np.zeros((12, 12))
    row_block(0, s, t, n, dist, u, v, np.ones(1), np.zeros(1), H12)  # -H (lam 1, sigma 0)
    H = -H12[3:9, 3:9]

    def grad_at(zz):
        _, _, nn, _, _, ww, _, _, _ = _edge_row(zz, e0, e1)
        return np.concatenate((ww[0, 1] * nn[0], ww[0, 2] * nn[0]))

    fd_H = np.array([(grad_at(z + h * e) - grad_at(z - h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(H, fd_H, atol=2e-5)


def _l_prism():
    """An L-shaped prism (the polygon (0,0) (2,0) (2,1) (1,1) (1,2) (0,2), z in [0, 1]): one
    concave vertical edge at (1, 1)."""
    poly = np.array([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], float)
    V = np.concatenate((np.c_[poly, np.zeros(6)], np.c_[poly, np.ones(6)]))
    fan = [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)]  # from the reflex corner
    F = [(a, c, b) for a, b, c in fan] + [(a + 6, b + 6, c + 6) for a, b, c in fan]
    for i in range(6):
        j = (i + 1) % 6
        F += [(i, j, j + 6), (i, j + 6, i + 6)]
    mesh = trimesh.Trimesh(V, F, process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def test_convex_edges_of_a_box_and_of_an_l_prism():
    box = trimesh.creation.box()
    # all twelve box edges are convex, the face diagonals are flat (not convex)
    assert len(convex_edges(box.vertices, box.faces)) == 12
    ell = _l_prism()
    assert ell.is_watertight and ell.volume > 0
    edges = convex_edges(ell.vertices, ell.faces)
    # 12 cap edges and 5 of the 6 vertical ones; not the one at the reflex corner
    assert len(edges) == 17
    reflex = np.flatnonzero(np.all(np.isclose(ell.vertices[:, :2], 1.0), axis=1))
    assert not np.any(np.all(np.isin(edges, reflex), axis=1))


def test_every_feature_near_a_point_is_listed_by_a_leaf_around_it():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    rng = np.random.default_rng(3)
    # leaves: balls around surface samples that cover the surface
    pts = mesh.sample(400, seed=1)
    radii = np.full(len(pts), 2.5)
    edges = convex_edges(mesh.vertices, mesh.faces)
    lf, le, lv = leaf_features(pts, radii, mesh.vertices, mesh.faces, edges)
    assert lf.shape == (400, len(mesh.faces)) and lv.shape == (400, len(mesh.vertices))
    # every triangle met by a leaf is within its radius, and a leaf at a vertex lists it
    k, j = lf.nonzero()
    y = closest_point_triangle(pts[k], mesh.vertices[mesh.faces[j]])[0]
    assert np.all(np.linalg.norm(y - pts[k], axis=1) <= radii[k] + 1e-12)
    x = mesh.vertices[rng.integers(len(mesh.vertices))]
    near = np.flatnonzero(np.linalg.norm(pts - x, axis=1) < 2.5)
    assert np.isin(np.flatnonzero(np.linalg.norm(mesh.vertices - x, axis=1) == 0),
                   lv[near].nonzero()[1]).all()  # fmt: skip
