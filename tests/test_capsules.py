"""Segment rows: the point-segment and segment-segment distances, their gradients and Hessians
against finite differences."""

import numpy as np
import pytest

from fibrewrap.contact.capsules import (
    row_geometry,
    segment_geometry,
    segment_hessians,
    segment_weights,
)


def _distance(z):
    return segment_geometry(z[None, :3], z[None, 3:6], z[None, 6:])[2][0]


@pytest.mark.parametrize("where", ["inside", "near end a", "past end b"])
def test_gradient_and_hessian_match_finite_differences(where):
    rng = np.random.default_rng({"inside": 1, "near end a": 2, "past end b": 3}[where])
    a, b = rng.standard_normal(3), rng.standard_normal(3)
    t = {"inside": 0.4, "near end a": 0.03, "past end b": 1.4}[where]
    y = a + t * (b - a) + 0.7 * np.cross(b - a, rng.standard_normal(3))
    z = np.concatenate((y, a, b))
    s, n, d, u = segment_geometry(y[None], a[None], b[None])
    assert (0.0 < s[0] < 1.0) == (where != "past end b")
    grad = (segment_weights(s)[0][:, None] * n[0][None]).ravel()
    H = segment_hessians(s, n, d, u)[0]
    # a point row's fourth slot (y_{p+1}) carries nothing
    assert np.all(grad[9:] == 0.0) and np.all(H[9:] == 0.0) and np.all(H[:, 9:] == 0.0)
    grad, H = grad[:9], H[:9, :9]
    h = 1e-5
    eye = np.eye(9)
    fd_g = np.array([(_distance(z + h * e) - _distance(z - h * e)) / (2 * h) for e in eye])
    fd_h = np.array(
        [
            [
                (_distance(z + h * ei + h * ej) - _distance(z + h * ei - h * ej)
                 - _distance(z - h * ei + h * ej) + _distance(z - h * ei - h * ej)) / (4 * h * h)
                for ej in eye
            ]
            for ei in eye
        ]
    )  # fmt: skip
    np.testing.assert_allclose(grad, fd_g, atol=1e-8)
    np.testing.assert_allclose(H, fd_h, atol=1e-5 * max(1.0, np.abs(fd_h).max()))
    np.testing.assert_allclose(H, H.T, atol=1e-14)


def test_distance_is_continuous_across_the_end_of_a_segment():
    # the point slides past end b: distance and gradient continuous (C1), Hessian jumps
    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    ts = np.linspace(0.98, 1.02, 41)
    Y = np.c_[ts, np.full_like(ts, 0.5), np.zeros_like(ts)]
    s, n, d, _ = segment_geometry(Y, np.tile(a, (41, 1)), np.tile(b, (41, 1)))
    g = segment_weights(s)[:, :, None] * n[:, None, :]
    assert np.max(np.abs(np.diff(d))) < 2e-3
    assert np.max(np.abs(np.diff(g, axis=0))) < 0.05


def _pair_distance(z):
    """Distance of the segments [z[3:6], z[6:9]] and [z[0:3], z[9:12]] (slots y_p, x_a,
    x_{a+1}, y_{p+1})."""
    from fibrewrap.contact.triangles import closest_points_segments

    y0, a, b, y1 = z[:3], z[3:6], z[6:9], z[9:]
    s, t = closest_points_segments(a, b, y0, y1)
    return float(np.linalg.norm(a + s[0] * (b - a) - y0 - t[0] * (y1 - y0)))


@pytest.mark.parametrize("where", ["both inside", "t clamped", "s clamped", "both clamped"])
def test_pair_row_gradient_and_hessian_match_finite_differences(where):
    # a pair row: two fibres' segments; the Hessian eliminates both closest-point
    # parameters where both are interior, one where the other is clamped, none at two ends
    from fibrewrap.contact.capsules import fibre_segment_geometry

    rng = np.random.default_rng({"both inside": 4, "t clamped": 5, "s clamped": 6,
                                 "both clamped": 7}[where])  # fmt: skip
    a, b = rng.standard_normal(3), rng.standard_normal(3)
    side = np.cross(b - a, rng.standard_normal(3))
    side /= np.linalg.norm(side)
    s0, t0 = {"both inside": (0.4, 0.6), "t clamped": (0.3, 1.3), "s clamped": (-0.4, 0.5),
              "both clamped": (1.5, -0.3)}[where]  # fmt: skip
    other = np.cross(b - a, side)  # the other segment's direction, across the first
    c = a + s0 * (b - a) + 0.8 * side  # the point of the other line closest to the first
    y0, y1 = c - t0 * other, c + (1.0 - t0) * other
    z = np.concatenate((y0, a, b, y1))
    X = np.array([a, b, y0, y1])
    s, t, n, d = fibre_segment_geometry(X, np.array([0]), np.array([2]), np.array([3]))
    assert (0.0 < s[0] < 1.0) == (where in ("both inside", "t clamped"))
    assert (0.0 < t[0] < 1.0) == (where in ("both inside", "s clamped"))
    np.testing.assert_allclose(d[0], _pair_distance(z), rtol=1e-12)
    u, v = (b - a)[None], (y1 - y0)[None]
    grad = (segment_weights(s, t)[0][:, None] * n[0][None]).ravel()
    H = segment_hessians(s, n, d, u, t, v)[0]
    h = 1e-5
    eye = np.eye(12)
    fd_g = np.array([(_pair_distance(z + h * e) - _pair_distance(z - h * e)) / (2 * h)
                     for e in eye])  # fmt: skip
    fd_h = np.array([[(_pair_distance(z + h * ei + h * ej) - _pair_distance(z + h * ei - h * ej)
                       - _pair_distance(z - h * ei + h * ej)
                       + _pair_distance(z - h * ei - h * ej)) / (4 * h * h) for ej in eye]
                     for ei in eye])  # fmt: skip
    np.testing.assert_allclose(grad, fd_g, atol=1e-8)
    np.testing.assert_allclose(H, fd_h, atol=1e-5 * max(1.0, np.abs(fd_h).max()))
    np.testing.assert_allclose(H, H.T, atol=1e-14)


def test_the_newton_blocks_are_sigma_g_g_minus_lambda_h_for_every_kind_of_segment_row():
    # the compiled blocks (segment_blocks, row_block) against sigma g g^T - lam H from the
    # reference weights and Hessians: point rows and pair rows, interior and clamped
    from fibrewrap.contact.capsules import fibre_segment_geometry, segment_blocks

    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 3)) * 2.0
    a = np.arange(0, 20, 2)
    p = np.arange(21, 31)
    p1 = np.where(np.arange(10) % 2 == 0, p + 1, -1)  # pair rows and node-segment rows
    s, t, n, d = fibre_segment_geometry(X, a, p, p1)
    u = X[a + 1] - X[a]
    v = np.where((p1 >= 0)[:, None], X[np.maximum(p1, 0)] - X[p], 0.0)
    lam, sigma = rng.uniform(0.1, 2.0, 10), rng.uniform(0.1, 2.0, 10)
    lam[:2] = sigma[:2] = 1e-20  # far rows: left out below the floor
    near, out = segment_blocks(s, n, d, u, lam, sigma, floor=1e-12, t=t, v=v)
    g = (segment_weights(s, t)[:, :, None] * n[:, None, :]).reshape(-1, 12)
    ref = sigma[:, None, None] * g[:, :, None] * g[:, None, :]
    ref -= lam[:, None, None] * segment_hessians(s, n, d, u, t, v)
    np.testing.assert_array_equal(near, np.arange(2, 10))
    np.testing.assert_allclose(out, ref[2:], rtol=1e-12, atol=1e-12)
    assert np.any((t > 0) & (t < 1)) and np.any((s > 0) & (s < 1))


def test_compiled_row_geometry_equals_the_numpy_composition():
    # the solver's gaps come from one compiled pass (row_geometry); it must give the numbers
    # of segment_geometry / segment_weights and of plain centre distances, clamped ends and
    # a point on a segment's axis included
    rng = np.random.default_rng(7)
    X = rng.normal(size=(30, 3))
    nb, m, snb, q = 5, 12, 6, 14
    a = rng.integers(0, 30, m)
    bf = rng.integers(0, 30, m - nb)
    p_body = rng.normal(size=(nb, 3))
    rsum = rng.uniform(0.1, 1.0, m)
    s_a = rng.integers(0, 29, q)
    s_p = rng.integers(0, 30, q - snb)
    p_seg = rng.normal(size=(snb, 3)) * 3.0
    p_seg[0] = 0.25 * X[s_a[0]] + 0.75 * X[s_a[0] + 1]  # on the axis: distance 0
    s_rsum = rng.uniform(0.1, 1.0, q)
    none = np.full(q - snb, -1)
    gap, dist, normal, s, t, u, v, w = row_geometry(X, a, p_body, bf, rsum, s_a, s_p, none, p_seg,
                                                    s_rsum)  # fmt: skip
    assert np.all(t == 0.0) and np.all(v == 0.0)
    d = X[a] - np.concatenate((p_body, X[bf]))
    dn = np.linalg.norm(d, axis=1)
    Y = np.concatenate((p_seg, X[s_p]))
    s_ref, n_ref, d_ref, u_ref = segment_geometry(Y, X[s_a], X[s_a + 1])
    np.testing.assert_allclose(dist, np.r_[dn, d_ref], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(gap, np.r_[dn - rsum, d_ref - s_rsum], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(normal[:m], d / dn[:, None], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(normal[m + 1 :], n_ref[1:], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(normal[m]), 1.0)
    assert dist[m] < 1e-12
    np.testing.assert_allclose(s, s_ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(u, u_ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(w, segment_weights(s_ref), rtol=1e-13, atol=1e-15)
    assert np.any(s == 0.0) and np.any(s == 1.0) and np.any((s > 0) & (s < 1))


def test_the_least_norm_move_equals_the_dense_formula():
    # rows of nine entries (three slots of a segment row, a fixed slot's entries zero in
    # column 0; rows of twelve work alike) against J^T (J J^T)^-1 need with J formed densely
    from fibrewrap.contact.rows import _least_norm_move

    rng = np.random.default_rng(5)
    r, n = 7, 90
    cols = rng.choice(n, size=(r, 9), replace=True)
    vals = rng.standard_normal((r, 9))
    cols[2, :3], vals[2, :3] = 0, 0.0  # a fixed slot
    cols[4] = cols[1]  # two rows on the same nodes
    need = rng.standard_normal(r)
    J = np.zeros((r, n))
    np.add.at(J, (np.repeat(np.arange(r), 9), cols.ravel()), vals.ravel())
    A = J @ J.T
    A[np.diag_indices(r)] += 1e-12 * max(1.0, np.trace(A))
    move = _least_norm_move(cols, vals, need, n)
    np.testing.assert_allclose(move, J.T @ np.linalg.solve(A, need), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(J @ move, need, rtol=1e-6, atol=1e-9)  # the gaps open by need


def _crossing_rows():
    """Two crossing fibres over a sphere, lifted: (their ChainSystem, nodes, ContactRows in
    the band order, the free coordinates' flat indices)."""
    from fibrewrap import Fibre, Funk
    from fibrewrap.contact.rows import ContactRows
    from fibrewrap.solve.lifting import lift
    from fibrewrap.solve.system import ChainSystem

    kw = dict(n_spheres=15, radius=1.0, material=Funk(A=5.0, B=40.0), reference_strain=0.02)
    a = Fibre(origin=(-7, 0, -0.6), insertion=(7, 0, -0.6), **kw)
    b = Fibre(origin=(0, -7, 0.9), insertion=(0, 7, 0.9), **kw)
    S = ChainSystem([a, b], np.array([[0.3, 0.2, -3.0]]), np.array([2.0]), np.zeros(1, int))
    X, cs, _ = lift(S, S.straight(), 0.0, 1e-3, 1.2)
    S.order_nodes(cs)
    return S, X, ContactRows(S, cs), (3 * S.free[:, None] + np.arange(3)).ravel()


def test_the_compiled_line_search_correction_gives_the_numpy_rounds():
    # the segment rows' second-order correction of a trial point (fibrewrap.solve.ipm): the
    # compiled rounds of ContactRows.correct_segments against the numpy ones, on two crossing
    # fibres over a sphere, with targets that leave rows short for several rounds
    from fibrewrap.solve.ipm import _correct_rounds_numpy

    S, X, rows, free3 = _crossing_rows()
    assert rows.q > 10
    rng = np.random.default_rng(11)
    X = X + rng.normal(scale=0.05, size=X.shape) * S.is_free[:, None]
    gap = rows.gaps(X)[0]
    target = gap + np.abs(rng.normal(scale=0.05, size=gap.shape))
    floor = 0.01 * np.abs(gap)
    out = []
    for compiled in (True, False):
        Xt = X.copy()
        trial = rows.gaps(Xt)
        if compiled:
            trial = rows.correct_segments(Xt, free3, trial, target, floor, 3, 200)
        else:
            trial = _correct_rounds_numpy(rows, Xt, free3, trial, target, floor, 3)
        out.append((Xt, trial))
    (Xc, (gc, geo_c)), (Xn, (gn, geo_n)) = out
    assert np.abs(Xc - X).max() > 1e-3  # rows were corrected
    np.testing.assert_allclose(Xc, Xn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(gc, gn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(gc, rows.gaps(Xc)[0], rtol=0, atol=1e-12)  # geometry at Xc
    for f in ("normal", "dist", "s", "u", "w", "t", "v"):
        np.testing.assert_allclose(getattr(geo_c, f), getattr(geo_n, f), rtol=0, atol=1e-12)


def test_the_compiled_trial_point_is_the_numpy_one():
    # the line search's trial point in one compiled pass (ContactRows.trial_point: the move,
    # the gaps, the segment rows' correction towards the planned gaps, the floor test)
    # against the numpy path a mesh's rows take (fibrewrap.solve.ipm._trial_point)
    import copy
    from types import SimpleNamespace

    from fibrewrap.solve.ipm import _trial_point

    _, X, rows, free3 = _crossing_rows()
    rng = np.random.default_rng(5)
    dx = rng.normal(scale=0.3, size=len(free3))
    gap, geo = rows.gaps(X)
    Jdx = rows.jdx(geo, dx)
    it = SimpleNamespace(X=X, free3=free3, gap=gap)
    for floor in (0.05 * gap, np.full_like(gap, -np.inf)):  # the floors of two tests
        Xc, (gc, geo_c), ok_c = _trial_point(rows, it, dx, Jdx, 0.7, floor)
        numpy_rows = copy.copy(rows)
        numpy_rows.mesh = "numpy"  # any mesh takes the numpy path; these rows have none
        numpy_rows.gaps = rows.gaps
        Xn, (gn, geo_n), ok_n = _trial_point(numpy_rows, it, dx, Jdx, 0.7, floor)
        assert ok_c == ok_n
        np.testing.assert_array_equal(Xc, Xn)
        np.testing.assert_array_equal(gc, gn)
        for f in ("normal", "dist", "s", "u", "w", "t", "v"):
            np.testing.assert_array_equal(getattr(geo_c, f), getattr(geo_n, f))
    assert ok_c  # no floor at all passes the trial point


def test_the_compiled_newton_stack_equals_the_numpy_blocks():
    # ChainSystem.newton_stack: the compiled pass (no mesh curvature) against the numpy
    # formula, which a mesh solve's curvature (kappa 1, no tangent: the same blocks) takes
    from fibrewrap import Fibre, Funk
    from fibrewrap.solve.system import ChainSystem

    kw = dict(n_spheres=15, radius=1.0, material=Funk(A=5.0, B=40.0), reference_strain=0.02)
    fib = Fibre(origin=(-7, 0, -0.6), insertion=(7, 0, -0.6), **kw)
    S = ChainSystem([fib], np.array([[0.3, 0.2, -3.0]]), np.array([2.0]), np.zeros(1, int))
    rng = np.random.default_rng(2)
    sp = S.springs(S.straight() + rng.normal(scale=0.1, size=(15, 3)))
    m = 7
    normal = rng.normal(size=(m, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    dist, lam, sigma = rng.uniform(1, 2, m), rng.uniform(0, 1, m), rng.uniform(0, 1, m)
    fast = S.newton_stack(sp, normal, dist, lam, sigma)
    ref = S.newton_stack(sp, normal, dist, lam, sigma, curvature=(np.ones(m), np.zeros((m, 3))))
    assert fast.shape == (14 + m, 6) and np.abs(fast).max() > 1.0
    np.testing.assert_allclose(fast, ref, rtol=1e-15, atol=0)


def test_crossing_segments_are_the_pairs_whose_axes_come_too_close():
    # the certificate's crossing check (fibrewrap.solve.result._crossing_segments, its exact
    # test compiled in contact.triangles.crossing_pairs) against every pair of segments of
    # different fibres tested directly: axes closer than the larger radius, the closest
    # points from closest_points_segments; three fibres jittered through one another
    from fibrewrap import Fibre, Funk
    from fibrewrap.contact.triangles import closest_points_segments
    from fibrewrap.solve.result import _crossing_segments
    from fibrewrap.solve.system import ChainSystem

    kw = dict(n_spheres=12, material=Funk(A=5.0, B=40.0), reference_strain=0.02)
    fibres = [Fibre(origin=(-6, 0, 0), insertion=(6, 0, 0), radius=0.4, **kw),
              Fibre(origin=(0, -6, 0.3), insertion=(0, 6, 0.3), radius=0.5, **kw),
              Fibre(origin=(-5, -5, -0.2), insertion=(5, 5, 0.4), radius=0.3, **kw)]  # fmt: skip
    S = ChainSystem(fibres, np.zeros((0, 3)), np.zeros(0), np.zeros(0, int))
    rng = np.random.default_rng(5)
    for _ in range(20):
        X = S.straight() + rng.normal(scale=0.3, size=(S.n_nodes, 3)) * S.is_free[:, None]
        sa = S.seg_a
        i, j = np.triu_indices(len(sa), 1)
        i, j = i[S.fibre_of[sa[i]] != S.fibre_of[sa[j]]], j[S.fibre_of[sa[i]] != S.fibre_of[sa[j]]]
        P, Q = X[sa], X[sa + 1]
        s, t = closest_points_segments(P[i], Q[i], P[j], Q[j])
        gap = (P[i] + s[:, None] * (Q[i] - P[i])) - (P[j] + t[:, None] * (Q[j] - P[j]))
        r = np.maximum(S.radii[sa], S.radii[sa + 1])
        hit = np.linalg.norm(gap, axis=1) < np.maximum(r[i], r[j])
        want = np.sort(np.concatenate((sa[i[hit]], sa[j[hit]])))
        assert len(want) > 0
        np.testing.assert_array_equal(np.sort(_crossing_segments(S, X)), want)


def test_the_compiled_narrow_phase_is_the_masks_and_gaps_it_fuses():
    # ChainSystem.candidates' narrow phase (contact.search.body_pairs, segment_body_pairs,
    # fibre_pairs, node_segment_pairs: filters and gaps in one pass each) against the masks
    # and gap functions applied one after the other, bit for bit, on random pairs of two
    # fibres whose ends share a body and lie close together (exempt nodes and shared
    # attachments both present)
    from fibrewrap import Fibre, Funk
    from fibrewrap.contact import search
    from fibrewrap.solve.system import ChainSystem

    kw = dict(n_spheres=10, radius=0.5, material=Funk(A=5.0, B=40.0), reference_strain=0.0,
              origin_body=0, insertion_body=1)  # fmt: skip
    fibres = [Fibre(origin=(0, 0, 0), insertion=(6, 0, 0), **kw),
              Fibre(origin=(0, 0.6, 0), insertion=(6, 3, 0), **kw)]  # fmt: skip
    rng = np.random.default_rng(2)
    C, R = rng.uniform(-1, 7, size=(40, 3)), rng.uniform(0.2, 1.0, 40)
    body = rng.integers(0, 3, 40)
    S = ChainSystem(fibres, C, R, body)
    X = S.straight() + rng.normal(scale=0.3, size=(S.n_nodes, 3)) * S.is_free[:, None]
    assert S.exempt_any.any() and S._shared_attachment(np.array([0]), np.array([10]))[0]
    a, k = rng.integers(0, S.n_nodes, 500), rng.integers(0, 40, 500)
    got = search.body_pairs(a, k, S.is_free, body, S.exempt_any, S.exempt_end, S.end_body, X,
                            S.radii, C, R)  # fmt: skip
    keep = S.is_free[a] & ~S.exempt_from(a, k, spheres=True)
    want = (a[keep], k[keep], search.point_gaps(X, S.radii, a[keep], C, R, k[keep]))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    sa = S.seg_a
    r_seg = np.minimum(S.radii[sa], S.radii[sa + 1])
    j = rng.integers(0, len(sa), 500)
    got = search.segment_body_pairs(j, k, sa, r_seg, body, S.exempt_any, S.exempt_end,
                                    S.end_body, X, C, R)  # fmt: skip
    keep = ~(S.exempt_from(sa[j], k, spheres=True) | S.exempt_from(sa[j] + 1, k, spheres=True))
    jj, kk = j[keep], k[keep]
    want = (jj, kk, search.segment_point_gaps(X, sa[jj], r_seg[jj], C, R, kk))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    pa, pb = rng.integers(0, S.n_nodes, 500), rng.integers(0, S.n_nodes, 500)
    got = search.fibre_pairs(pa, pb, S.fibre_of, S.is_free, S.exempt_any, S.exempt_end,
                             S.end_point, S.end_radius, X, S.radii)  # fmt: skip
    keep = ((S.fibre_of[pa] != S.fibre_of[pb]) & (S.is_free[pa] | S.is_free[pb])
            & ~S._shared_attachment(pa, pb))  # fmt: skip
    qa, qb = pa[keep], pb[keep]
    swap = ~S.is_free[qa]
    qa, qb = np.where(swap, qb, qa), np.where(swap, qa, qb)
    for g, w in zip(got, (qa, qb, search.point_gaps(X, S.radii, qa, X, S.radii, qb)), strict=True):
        np.testing.assert_array_equal(g, w)
    got = search.node_segment_pairs(pa, j, sa, r_seg, S.fibre_of, S.exempt_any, S.exempt_end,
                                    S.end_point, S.end_radius, X, S.radii)  # fmt: skip
    an = sa[j]
    keep = (S.fibre_of[pa] != S.fibre_of[an]) & ~(S._shared_attachment(pa, an)
                                                  | S._shared_attachment(pa, an + 1))  # fmt: skip
    p, js = pa[keep], j[keep]
    want = (p, js, sa[js], search.segment_point_gaps(X, sa[js], r_seg[js], X, S.radii, p))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
