"""The interior-point solver: analytic wraps, no tunnelling, symmetry, KKT, warm starts."""

import numpy as np
import pytest

from fibrewrap import Blankevoort, Fibre, Funk, InputError, Polynomial, solve_equilibrium
from fibrewrap.fibre import chain_gradient
from fibrewrap.solve import ChainSystem
from fibrewrap.solve.examples import bumpy_surface, fibres_over_surface
from fibrewrap.solve.ipm import candidate_margin
from fibrewrap.solve.lifting import lift
from reference_assembly import newton_structure

STIFF = Polynomial(coefficients=(1e4,))  # a taut, nearly inextensible fibre: shortest path


def _tangent_arc_length(D, a):
    """Tangent line + great-circle arc + tangent line from two points at distance D from the
    centre of a circle of radius a, diametrically opposite."""
    return 2 * np.sqrt(D**2 - a**2) + a * (np.pi - 2 * np.arccos(a / D))


def _sphere_wrap(n):
    fib = Fibre(origin=(-20, 0, 0), insertion=(20, 0, 0), n_spheres=n, radius=1.0, material=STIFF)
    res = solve_equilibrium([fib], obstacles=(np.zeros((1, 3)), np.array([5.0])))
    return res, _tangent_arc_length(20.0, 6.0)


def test_wrap_over_sphere_tends_to_the_geodesic():
    errors = {}
    for n in (20, 40):
        res, geodesic = _sphere_wrap(n)
        assert res.converged and res.success and res.status == 0
        assert res.max_penetration <= 1e-9
        errors[n] = abs(res.lengths[0].sum() - geodesic) / geodesic
    # the capsule chain circumscribes the arc of radius R + r (its segments, not only its
    # nodes, stay outside): about twice the excess of an inscribed polygon
    assert errors[40] < 3e-4
    # second order: halving the spacing divides the error by about four
    assert 3.0 < errors[20] / errors[40] < 5.5


def test_wrap_over_a_row_of_spheres_follows_the_cylinder_geodesic():
    # a dense row of overlapping spheres along y: its envelope is a cylinder of radius R
    # (to within (h/2)^2 / (2 R) = 4e-4 of the spacing h); the fibre crosses it obliquely,
    # so the geodesic is a helix: unrolled, sqrt(planar tangent-arc length^2 + dy^2)
    R, r, h = 5.0, 1.0, 0.06
    ys = np.arange(-14.0, 14.0 + 1e-9, h)
    centers = np.c_[np.zeros_like(ys), ys, np.zeros_like(ys)]
    fib = Fibre(origin=(-20, -8, 0), insertion=(20, 8, 0), n_spheres=40, radius=r, material=STIFF)
    res = solve_equilibrium([fib], obstacles=(centers, np.full(len(ys), R)))
    assert res.converged and res.max_penetration <= 1e-9
    geodesic = np.hypot(_tangent_arc_length(20.0, R + r), 16.0)
    assert abs(res.lengths[0].sum() - geodesic) / geodesic < 3e-4  # circumscribed, see above
    # the wrapped segments are tangent to the cylinder of radius R + r around the y axis:
    # their nodes sit just outside it, by at most the sagitta of a segment
    x = res.nodes[0]
    sag = res.lengths[0].max() ** 2 / (8 * (R + r))
    rho = np.hypot(x[:, 0], x[:, 2])
    on = rho < R + r + sag + 1e-3
    assert on.sum() >= 3
    assert np.all(rho >= R + r - 1e-3)


def test_no_tunnelling_through_the_centre_of_an_obstacle():
    fib = Fibre(
        origin=(-20, 0, 0),
        insertion=(20, 0, 0),
        n_spheres=30,
        radius=1.0,
        material=Funk(A=5.0, B=40.0),
        reference_strain=0.03,
    )
    c, R = np.zeros((1, 3)), np.array([6.0])
    res = solve_equilibrium([fib], obstacles=(c, R))
    x = res.nodes[0]
    assert res.converged and res.max_penetration <= 1e-9
    assert np.all(np.linalg.norm(x, axis=1) >= 7.0 - 1e-9)
    # every segment passes outside the obstacle sphere: the chain is on one side
    a, b = x[:-1], x[1:]
    t = np.clip(np.einsum("ij,ij->i", -a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1)
    closest = np.linalg.norm(a + t[:, None] * (b - a), axis=1)
    assert closest.min() > 6.0
    side = x[1:-1] @ np.array([0.0, 1.0, 0.0]), x[1:-1] @ np.array([0.0, 0.0, 1.0])
    off = side[0] if np.abs(side[0]).max() > np.abs(side[1]).max() else side[1]
    assert np.all(off >= -1e-9) or np.all(off <= 1e-9)


def test_no_tunnelling_when_an_obstacle_sweeps_through_in_steps():
    # a sphere rises through the fibre's rest line in large warm-started steps: the fibre is
    # carried on top and never ends up below the centre
    fib = Fibre(
        origin=(-15, 0, 0),
        insertion=(15, 0, 0),
        n_spheres=30,
        radius=0.5,
        material=Funk(A=5.0, B=40.0),
        reference_strain=0.02,
    )
    x0 = None
    for z in np.arange(-4.5, 4.01, 0.75):
        res = solve_equilibrium(
            [fib], obstacles=(np.array([[0.0, 0.0, z]]), np.array([4.0])), x0=x0
        )
        assert res.converged and res.max_penetration <= 1e-9 and res.pierced == 0
        assert res.min_curvature >= -1e-6 * abs(res.min_curvature) - 1e-9
        x0 = res.nodes
        mid = res.nodes[0][np.abs(res.nodes[0][:, 0]) < 1.0]
        # the fibre never passes through the sphere: it stays on the side it started on
        # until the centre crosses its line, then rolls off round the sphere (over the top
        # is a saddle once the centre is above the ends' line: the second-order test)
        if z <= 0:
            assert np.all(mid[:, 2] > z)
        else:
            assert np.all(mid[:, 2] < z)


def test_two_fibres_pressed_together_are_symmetric():
    # mirror images in z whose straight lines overlap: they bow apart symmetrically
    mat = Funk(A=5.0, B=40.0)
    a = Fibre(
        origin=(-10, 0, -0.6),
        insertion=(10, 0, -0.6),
        n_spheres=25,
        radius=1.0,
        material=mat,
        reference_strain=0.02,
    )
    b = Fibre(
        origin=(-10, 0, 0.6),
        insertion=(10, 0, 0.6),
        n_spheres=25,
        radius=1.0,
        material=mat,
        reference_strain=0.02,
    )
    res = solve_equilibrium([a, b])
    assert res.converged and res.max_penetration <= 1e-9
    xa, xb = res.nodes
    np.testing.assert_allclose(xa * [1, 1, -1], xb, atol=1e-6)
    c = res.contacts
    assert len(c) > 0 and np.all(c.kind == 0)
    # each fibre is in equilibrium: the contact forces on it balance the attachment reactions
    on = np.zeros((2, 3))
    for fa, fb, f, nrm in zip(c.fibre_a, c.fibre_b, c.force, c.normal, strict=True):
        on[fa] += f * nrm
        on[fb] -= f * nrm
    np.testing.assert_allclose(on[0], -on[1], atol=1e-8 * np.abs(on).max())
    for i in range(2):
        np.testing.assert_allclose(
            on[i], res.end_forces[i].sum(axis=0), atol=1e-5 * np.abs(on).max()
        )
    assert on[0][2] < 0 < on[1][2]
    np.testing.assert_allclose(res.tensions[0], res.tensions[1], rtol=1e-6)


def _bumpy_scene(n_fibres=3, n=20):
    obstacles = bumpy_surface(half_width=10.0, ridge=1.0, ridge_width=20.0, bumps=0.3)
    return fibres_over_surface(
        np.linspace(-2.2, 2.2, n_fibres), length=18.0, n_spheres=n
    ), obstacles


def test_kkt_conditions_hold_at_the_solution():
    fibres, obstacles = _bumpy_scene()
    res = solve_equilibrium(fibres, obstacles=obstacles)
    assert res.converged and res.max_penetration <= 1e-9
    c = res.contacts
    assert np.any(c.kind == 1) and np.any(c.kind == 0)
    # independent force balance at every free node: spring forces + contact forces = 0
    force = [
        -chain_gradient(x, f.rest_segment_length, f.material)
        for x, f in zip(res.nodes, fibres, strict=True)
    ]
    for kind, fa, na, fb, nb, f, nrm, seg, s, t in zip(
        c.kind, c.fibre_a, c.node_a, c.fibre_b, c.node_b, c.force, c.normal, c.segment,
        c.segment_s, c.segment_t, strict=True,
    ):  # fmt: skip
        if seg:
            # a capsule contact: the force on the segment is shared by its two nodes
            force[fa][na] += (1.0 - s) * f * nrm
            force[fa][na + 1] += s * f * nrm
        else:
            force[fa][na] += f * nrm
        if kind == 0 and t >= 0:
            # against the other fibre's segment from node b, at t
            force[fb][nb] -= (1.0 - t) * f * nrm
            force[fb][nb + 1] -= t * f * nrm
        elif kind == 0:
            force[fb][nb] -= f * nrm
    assert np.any(c.segment)  # the fibres also touch between their nodes
    scale = max(t.max() for t in res.tensions)
    worst = max(np.abs(fr[1:-1]).max() for fr in force)
    assert worst <= 1e-6 * scale
    assert res.kkt_residual <= 1e-6 * scale
    # multipliers are non-negative and only on touching contacts
    assert np.all(c.force >= 0)
    assert np.all(c.gap[c.force > 1e-6 * scale] <= 1e-6)
    assert np.all(c.gap >= -1e-12)


def test_warm_start_cuts_iterations_and_matches_a_cold_solve():
    fibres, (centers, radii) = _bumpy_scene()
    cold = solve_equilibrium(fibres, obstacles=(centers, radii))
    moved = centers + [0.05, 0.0, 0.02]
    warm = solve_equilibrium(fibres, obstacles=(moved, radii), x0=cold.nodes)
    fresh = solve_equilibrium(fibres, obstacles=(moved, radii))
    assert warm.converged and fresh.converged
    assert warm.iterations <= 8 and warm.iterations <= cold.iterations / 2
    assert warm.energy == pytest.approx(fresh.energy, rel=1e-7)
    assert warm.max_penetration <= 1e-9


def test_slack_tension_only_fibre_carries_no_tension_and_stays_put():
    fib = Fibre(
        origin=(0, 0, 0),
        insertion=(10, 0, 0),
        n_spheres=15,
        radius=0.5,
        material=Funk(A=5.0, B=40.0),
        rest_length=12.0,
    )
    res = solve_equilibrium([fib])
    assert res.converged
    assert np.all(res.tensions[0] == 0) and res.energy == 0
    np.testing.assert_allclose(res.nodes[0], fib.straight_nodes(), atol=1e-9)
    # a slack fibre lifted over an obstacle stays clear of it with zero tension
    res = solve_equilibrium([fib], obstacles=(np.array([[5.0, 0.0, -1.0]]), np.array([1.0])))
    assert res.converged and res.max_penetration <= 1e-9 and np.all(res.tensions[0] == 0)
    assert np.abs(res.nodes[0] - fib.straight_nodes()).max() < 2.0


def test_attachment_on_a_body_is_exempt_from_its_contact():
    # the origin sits on the surface of body 3; its first nodes may overlap that body only
    c, R = np.array([[0.0, 0.0, -5.0]]), np.array([5.0])
    kw = dict(
        origin=(0, 0, 0),
        insertion=(0, 0, 15),
        n_spheres=16,
        radius=1.0,
        material=STIFF,
        reference_strain=0.01,
    )
    res = solve_equilibrium([Fibre(**kw, origin_body=3)], obstacles=(c, R), obstacle_body=[3])
    assert res.converged and res.max_penetration == 0.0
    np.testing.assert_allclose(res.nodes[0][:, :2], 0.0, atol=1e-9)  # straight: nothing pushes
    # not attached: the end sphere itself overlaps the body, and a fixed end cannot be moved
    # out (its end segment is a capsule too): refused at once, naming the way out
    with pytest.raises(InputError, match=r"fibres\[0\]\.origin: .*end sphere overlaps .*"
                                         r"origin_body = 3"):  # fmt: skip
        solve_equilibrium([Fibre(**kw)], obstacles=(c, R), obstacle_body=[3])
    # clear of the body by more than its radius, it solves, every node clear of the body
    kw["origin"] = (0.0, 0.0, 1.05)
    res = solve_equilibrium([Fibre(**kw)], obstacles=(c, R), obstacle_body=[3])
    assert res.converged and res.max_penetration <= 1e-9
    assert np.all(np.linalg.norm(res.nodes[0] - c[0], axis=1) >= 6.0 - 1e-9)


def test_end_forces_balance_the_contact_forces():
    res, _ = _sphere_wrap(30)
    c = res.contacts
    on_fibre = (c.force[:, None] * c.normal).sum(axis=0)
    np.testing.assert_allclose(
        on_fibre, res.end_forces[0].sum(axis=0), atol=1e-6 * res.tensions[0].max()
    )
    # each end force has the magnitude of its end spring's tension, along that spring
    x = res.nodes[0]
    u0 = (x[1] - x[0]) / np.linalg.norm(x[1] - x[0])
    np.testing.assert_allclose(res.end_forces[0][0], res.tensions[0][0] * u0, rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"obstacles": (np.zeros((2, 3)), np.ones(3))},
        {"obstacles": (np.zeros((1, 3)), -np.ones(1))},
        {"obstacle_body": [0.5]},
        {"x0": [np.zeros((3, 3))]},
        {"method": "newton"},
        {"tol": -1.0},
    ],
)
def test_bad_input_raises_input_error(kwargs):
    fib = Fibre(origin=(0, 0, 0), insertion=(10, 0, 0), n_spheres=10, material=STIFF)
    base = {"obstacles": (np.array([[5.0, 0, 3.0]]), np.array([1.0]))}
    base.update(kwargs)
    with pytest.raises(InputError):
        solve_equilibrium([fib], **base)


def test_reversed_fibre_gives_the_same_equilibrium():
    # the second fibre runs the other way: its contacts couple node j with node n - 1 - j, so
    # in the interleaved order the band is as wide as the matrix (the solver reorders the nodes,
    # see test_solver_warm.py); the physics is the same
    mat = Funk(A=5.0, B=40.0)
    kw = dict(n_spheres=25, radius=1.0, material=mat, reference_strain=0.02)
    a = Fibre(origin=(-10, 0, -0.6), insertion=(10, 0, -0.6), **kw)
    b = Fibre(origin=(-10, 0, 0.6), insertion=(10, 0, 0.6), **kw)
    b_rev = Fibre(origin=(10, 0, 0.6), insertion=(-10, 0, 0.6), **kw)
    S = ChainSystem([a, b_rev], np.zeros((0, 3)), np.zeros(0), np.zeros(0, int))
    X, cs, _ = lift(S, S.straight(), 0.0, 1e-3, candidate_margin(S))
    assert not newton_structure(S, cs).banded
    same = solve_equilibrium([a, b])
    rev = solve_equilibrium([a, b_rev])
    assert rev.converged and rev.max_penetration <= 1e-9
    assert rev.energy == pytest.approx(same.energy, rel=1e-9)
    np.testing.assert_allclose(rev.nodes[1][::-1], same.nodes[1], atol=1e-6)


def test_attachment_inside_another_body_is_refused_at_once():
    """A fixed end inside an obstacle of a body it is not attached to has no feasible start."""
    fib = Fibre(
        origin=(0, 0, 0),
        insertion=(20, 0, 0),
        n_spheres=20,
        radius=0.5,
        material=Funk(A=1.0, B=10.0),
        reference_strain=0.02,
        origin_body=0,
    )
    ball = (np.array([[0.0, 0.0, 0.0]]), np.array([3.0]))
    with pytest.raises(InputError, match=r"fibres\[0\]\.origin: no feasible start"):
        solve_equilibrium([fib], obstacles=ball, obstacle_body=np.array([1]))
    # attached to that body (nodes within 4 mm exempt), the same fibre is feasible
    res = solve_equilibrium(
        [fib], obstacles=ball, obstacle_body=np.array([0]), attachment_clearance=4.0
    )
    assert res.converged and res.max_penetration <= 1e-9


def test_lift_gives_up_with_a_clear_error():
    """Nodes still penetrating after the last lifting round raise a one-line InputError."""
    fib = Fibre(origin=(-10, 0, 0), insertion=(10, 0, 0), n_spheres=30, radius=0.5,
                material=Funk(A=1.0, B=10.0), reference_strain=0.02)  # fmt: skip
    S = ChainSystem([fib], np.zeros((1, 3)), np.array([4.0]), np.zeros(1, int))
    # the straight line runs through the middle of the ball: one round cannot clear it
    with pytest.raises(InputError, match=r"no feasible start found: .* after 1 lifting rounds"):
        lift(S, S.straight(), 0.0, 1e-3, 0.5, max_rounds=1)
    # with its default rounds the same lift succeeds, every gap positive
    X, cs, _ = lift(S, S.straight(), 0.0, 1e-3, 0.5)
    assert S.gaps(X, S.candidates(X, 1.0))[0].min() >= 1e-3 - 1e-12


@pytest.mark.parametrize("n_fibres", [2, 3, 4])
def test_straight_fibres_crossing_at_one_point_in_a_plane_start_and_converge(n_fibres):
    # every fibre through the origin in z = 0, no obstacle: the lift's pushes stayed in the
    # plane (a node of one fibre pushed along the other by the other's two nodes beside the
    # crossing, symmetrically: they cancel; with three fibres the pushes cycled), and after
    # 1000 rounds the solve refused valid input ("no feasible start found", fuzz seeds
    # 2306, 2367, 2682 and 7991); the fibres now leave the plane, stacked in their order
    fibres = []
    for k in range(n_fibres):
        phi = np.pi * k / n_fibres
        d = 15.0 * np.array([np.cos(phi), np.sin(phi), 0.0])
        fibres.append(Fibre(origin=-d, insertion=d, n_spheres=24 + 2 * k, radius=0.45,
                            material=Funk(A=1.0, B=20.0), reference_strain=0.04))  # fmt: skip
    res = solve_equilibrium(fibres)
    assert res.converged and res.pierced == 0 and res.max_penetration == 0.0
    assert res.min_curvature >= -1e-6
    # at the crossing the fibres lie on each other across the plane
    z = [float(x[np.argmin(np.hypot(x[:, 0], x[:, 1])), 2]) for x in res.nodes]
    assert max(z) - min(z) > 0.45


def test_linearised_fibre_keeps_geometry_and_takes_the_slope_at_zero():
    fib = Fibre(origin=(0, 0, 0), insertion=(10, 0, 0), n_spheres=12, radius=0.4, name="f",
                material=Funk(A=2.0, B=30.0), reference_strain=0.03, origin_body=1)  # fmt: skip
    lin = fib.linearised()
    assert isinstance(lin.material, Polynomial) and lin.material.coefficients == (60.0,)
    assert lin.material.tension_only and lin.rest_length == fib.rest_length
    np.testing.assert_array_equal(lin.radii, fib.radii)
    assert (lin.n_spheres, lin.origin_body, lin.name) == (12, 1, "f")
    # the two laws agree to first order at small strains
    e = np.array([1e-6, -1e-6])
    np.testing.assert_allclose(lin.material.force(e), fib.material.force(e), rtol=1e-4)
    blank = Fibre(origin=(0, 0, 0), insertion=(10, 0, 0), material=Blankevoort(stiffness=500.0))
    assert blank.linearised().material.coefficients == (500.0,)
    linear = Fibre(origin=(0, 0, 0), insertion=(10, 0, 0), material=Polynomial((5.0,)))
    assert linear.linearised() is linear


@pytest.mark.parametrize("height", [1.0, 0.5])
def test_cold_start_through_a_ridge_converges_with_the_linear_presolve(height):
    """Straight lines through a ridge, lifted out: the linear stand-in finds the wrap first.

    From the lifted lines the exponential law meets strains of 2 or more (forces ~1e35 N);
    the presolve starts the real solve from the linear equilibrium instead.
    """
    fibres = fibres_over_surface((-3.3, -1.1, 1.1, 3.3), n_spheres=40, height=height)
    obstacles = bumpy_surface()
    res = solve_equilibrium(fibres, obstacles=obstacles)
    assert res.converged and res.max_penetration == 0.0
    assert max(s.max() for s in res.strains) < 0.1  # no fibre left stretched over the ridge
    assert res.kkt_residual <= 1e-6 * max(t.max() for t in res.tensions)
    if height == 1.0:
        # where the solve without it converges too, both find the same equilibrium
        direct = solve_equilibrium(fibres, obstacles=obstacles, presolve=False, max_iterations=300)
        assert direct.converged
        assert direct.energy == pytest.approx(res.energy, rel=1e-7)


@pytest.mark.parametrize("smallest", [1e-6, 0.3, -1e-9])
def test_banded_lanczos_finds_the_smallest_eigenvalue(smallest):
    # the second-order test's shift-invert Lanczos (compiled, on LAPACK's banded Cholesky
    # factor) against LAPACK's dense symmetric eigensolver, on banded matrices whose
    # smallest eigenvalue is tiny, moderate, or just below zero (still above -shift)
    from types import SimpleNamespace

    from fibrewrap.solve.second_order import _inverse_iteration

    rng = np.random.default_rng(7)
    n, u = 90, 7
    A = np.zeros((n, n))
    for k in range(u + 1):
        v = rng.normal(size=n - k)
        A += np.diag(v, k) + (np.diag(v, -k) if k else 0.0)
    A += (smallest - np.linalg.eigvalsh(A)[0]) * np.eye(n)  # the spectrum shifted into place
    ab = np.zeros((u + 1, n), order="F")
    for k in range(u + 1):
        ab[u - k, k:] = np.diag(A, k)
    K = SimpleNamespace(ab=ab, u=u, n=n)
    value = _inverse_iteration(K, 1e-6)
    assert value == pytest.approx(np.linalg.eigvalsh(A)[0], rel=1e-8, abs=1e-12)
    # an eigenvalue below -shift (-1e-5 < -1e-6): K + shift I is not positive definite
    below = ab.copy(order="F")
    below[u] -= smallest + 1e-5
    assert _inverse_iteration(SimpleNamespace(ab=below, u=u, n=n), 1e-6) is None


@pytest.mark.parametrize("rows", ["some far", "all contacts", "none"])
def test_kkt_measures_are_the_numpy_reductions(rows):
    # the interior-point loop's compiled stopping measures and barrier-floor bases, against
    # the numpy expressions they replace
    from fibrewrap.solve.ipm import _kkt_measures

    rng = np.random.default_rng(3)
    n, m = 12, {"some far": 30, "all contacts": 8, "none": 0}[rows]
    r_d, node = rng.normal(size=3 * n), rng.uniform(0.5, 2.0, n)
    row, comp = rng.uniform(0.5, 3.0, m), rng.uniform(0.0, 1e-3, m)
    gap = rng.uniform(0.0, 2.0, m) if rows == "some far" else rng.uniform(0.0, 1e-4, m)
    f_scale, r_ref, far_gap, f_ref = 4.0, 0.8, 1e-3, 0.05
    got = _kkt_measures(r_d, node, row, comp, gap, f_scale, r_ref, far_gap, f_ref)
    abs_d = np.abs(r_d).reshape(-1, 3).max(axis=1)
    far = gap > far_gap
    if m == 0:
        bases = (f_ref * r_ref, f_ref * r_ref)
    elif far.any():
        g = np.minimum(gap[far], r_ref)
        bases = ((row[far] * g).min(), (f_scale * g).min())
    else:
        bases = (row.min() * r_ref, f_scale * r_ref)
    err_c = (comp / row).max() / r_ref if m else 0.0
    glob_c = comp.max() / (f_scale * r_ref) if m else 0.0
    want = ((abs_d / node).max(), err_c, abs_d.max() / f_scale, glob_c, *bases)
    np.testing.assert_allclose(got, want, rtol=1e-15)
    # a NaN in the residual reads as not converged, and leaves the floor bases as they are
    r_d[4] = np.nan
    got = _kkt_measures(r_d, node, row, comp, gap, f_scale, r_ref, far_gap, f_ref)
    assert all(np.isnan(got[:4])) and got[4:] == pytest.approx(want[4:])


def test_the_gap_floor_stays_above_round_off():
    # a contact closing to its final gap (mu / lam, 4e-10 mm) from 4.5e-6 mm, a centre
    # distance of 10.5 mm: (1 - tau) g with tau = 1 - 1e-12 is 4.5e-18, below the 1.8e-15 a
    # double resolves at 10.5, and the demo's line search missed such floors by round-off
    # and halved its step four times over; the floor keeps 8 ulps of the radius sum plus 2 of
    # the coordinates, or half the gap when that is less
    from fibrewrap.solve.ipm import _COORD_ROUNDOFF, _GAP_ROUNDOFF, _dual_step, _gap_floor

    gap = np.array([4.467e-6, 1e-3, 1e-16])
    eps = _GAP_ROUNDOFF * np.array([10.5, 10.5, 10.5]) + _COORD_ROUNDOFF * 40.0
    floor = _gap_floor(gap, 1.0 - 1e-12, eps)
    assert floor[0] == eps[0] and floor[0] > 10 * np.spacing(10.5)
    assert floor[1] == eps[1]  # (1 - tau) g = 1e-15 is below it too
    assert floor[2] == 0.5e-16  # a gap below the round-off may halve
    assert _gap_floor(gap, 0.99, eps)[1] == (1.0 - 0.99) * gap[1]  # far above it: the fraction
    Jdx = np.array([-4.635e-6, 0.0, 0.0])
    ones = np.ones(3)
    a_gap = _dual_step(ones, gap, ones, ones, Jdx, 1.0 - 1e-12, floor)[2]
    assert gap[0] + a_gap * Jdx[0] == pytest.approx(eps[0], rel=1e-6)


def test_a_sweep_never_misses_a_gap_floor_by_round_off(monkeypatch):
    # the sphere sweep (a sphere crossing a fibre's line in 61 warm steps): before the floor
    # kept above round-off, 9 line searches had a first trial point infeasible only because
    # a segment row aimed at 1e-16 mm landed at -7e-16 (then the step was halved)
    from fibrewrap.solve import ipm
    from fibrewrap.solve.examples import sphere_sweep

    misses = []
    trial_point = ipm._trial_point

    def counted(rows, it, dx, Jdx, alpha, floor):
        found = trial_point(rows, it, dx, Jdx, alpha, floor)
        low = found[1][0] < floor
        if low.any() and found[1][0][low].min() > -1e-12:
            misses.append(float(found[1][0][low].min()))
        return found

    monkeypatch.setattr(ipm, "_trial_point", counted)
    fib, centers, R = sphere_sweep()
    prev = None
    for c in centers:
        prev = solve_equilibrium([fib], obstacles=(c[None], np.array([R])), warm=prev)
        assert prev.converged and prev.pierced == 0
    assert misses == []


def test_the_armijo_decrease_is_the_barriers_own_change_along_linear_gaps():
    # fibrewrap.solve.ipm._predicted: slope grad phi . dx at alpha = 0, and exactly the
    # change of phi_mu = E - mu sum log g when E and the gaps are linear along the step
    from fibrewrap.solve.ipm import _predicted

    rng = np.random.default_rng(4)
    m, mu = 30, 1e-3
    gap = rng.uniform(1e-6, 1.0, m)
    Jdx = rng.normal(size=m) * gap  # every row within its own length of closing or opening
    Jdx[0] = 1e6 * gap[0]  # a contact that releases: it opens a million-fold
    g_e = -0.7
    slope = g_e - mu * float(np.sum(Jdx / gap))
    h = 1e-13
    assert (_predicted(h, g_e, mu, Jdx, gap) / h) == pytest.approx(slope, rel=1e-6)
    for alpha in (0.01, 0.3, 0.5):
        exact = alpha * g_e - mu * float(np.sum(np.log(gap + alpha * Jdx) - np.log(gap)))
        assert _predicted(alpha, g_e, mu, Jdx, gap) == pytest.approx(exact, rel=1e-12)
    # the classical test's alpha * slope asks a thousand times what the barrier can give
    assert abs(0.5 * slope) > 1e3 * abs(_predicted(0.5, g_e, mu, Jdx, gap))


def test_crossing_bundles_take_full_end_game_steps_as_contacts_release(monkeypatch):
    # 6 x 30 crossing bundles, 5 warm steps as the field slides: the Armijo test on
    # grad phi . dx cut 5 Newton steps below half their length where rows released (47
    # iterations); against the barrier's own change along the linearised gaps, none (45)
    from fibrewrap.solve import ipm
    from fibrewrap.solve.examples import crossing_bundles

    cuts = []
    line_search = ipm._line_search

    def counted(S, it, dx, Jdx, alpha, slope, floor):
        found = line_search(S, it, dx, Jdx, alpha, slope, floor)
        if found is not None and found[5] < 0.5 * alpha:
            cuts.append((alpha, found[5]))
        return found

    fibres, field = crossing_bundles(6, 30)
    prev = solve_equilibrium(fibres, obstacles=field, max_iterations=500)
    monkeypatch.setattr(ipm, "_line_search", counted)
    for k in range(1, 6):
        field = crossing_bundles(6, 30, shift=0.1 * k)[1]
        prev = solve_equilibrium(fibres, obstacles=field, warm=prev)
        assert prev.converged and prev.pierced == 0 and prev.max_penetration == 0.0
    assert cuts == []


def test_a_collapsing_spring_ends_the_solve_without_a_crash():
    # a law that pulls in compression (F = e + 100 e^2: Polynomial refuses it, a Material
    # of one's own need not): a slack fibre of it collapses towards zero-length springs, and
    # the gradient divided by that length (ZeroDivisionError in the compiled kernel); the
    # line search now cuts back from a zero-length spring as from a penetration
    from fibrewrap.fibre.materials import Material

    class Pulling(Material):
        def _f(self, e):
            return e + 100.0 * e**2

        def _df(self, e):
            return 1.0 + 200.0 * e

        def _w(self, e):
            return 0.5 * e**2 + 100.0 * e**3 / 3.0

    for n in (3, 5, 39):
        f = Fibre(origin=(-10, 0, 0), insertion=(10, 0, 0), n_spheres=n, radius=0.5,
                  material=Pulling(), rest_length=25.0)  # fmt: skip
        res = solve_equilibrium([f])
        assert min(res.lengths[0]) > 0.0
        if res.converged:  # a minimum of this energy, if one is found, is certified
            assert res.pierced == 0 and res.min_curvature >= -1e-6


def test_a_slack_fibre_under_a_taut_one_converges_instead_of_crawling():
    # a tension-only fibre 28 % longer than its span with a taut one crossing 1 below it
    # (fuzz seed 1923): the fixed proximal term of its slack nodes held every full end-game
    # step to residual / rho, and after 400 iterations it was still 1.3e-7 N off balance
    # (not converged); the term now shrinks while full steps are taken (16 iterations)
    slack = Fibre(origin=(-21.1376, 0, 0), insertion=(21.1376, 0, 0), n_spheres=33,
                  radius=0.839, material=Polynomial((79.76,), tension_only=True),
                  rest_length=54.2653)  # fmt: skip
    taut = Fibre(origin=(-11.6602, -17.6306, -1.00325), insertion=(11.6602, 17.6306, -1.00325),
                 n_spheres=15, radius=0.839, material=Funk(A=1.4624, B=6.4909),
                 rest_length=39.0187)  # fmt: skip
    res = solve_equilibrium([slack, taut])
    assert res.converged and res.pierced == 0 and res.max_penetration == 0.0
    assert res.iterations < 100
    assert res.min_curvature >= -1e-6


def test_the_compiled_step_updates_are_the_numpy_ones():
    # the interior-point step's compiled updates (fibrewrap.solve.ipm._dual_step, _accept)
    # against the numpy expressions they replace, bit for bit
    from fibrewrap.solve.ipm import _accept, _dual_step

    rng = np.random.default_rng(8)
    n_free, N, m = 9, 14, 25
    gap, lam = rng.uniform(1e-4, 1.0, m), rng.uniform(1e-3, 2.0, m)
    target, sigma, Jdx = rng.uniform(0, 1e-3, m), lam / gap, rng.normal(size=m)
    floor = rng.uniform(0.0, 0.02, m) * gap
    dlam, a_lam, a_gap = _dual_step(target, gap, lam, sigma, Jdx, 0.99, floor)
    want = target / gap - lam - sigma * Jdx
    np.testing.assert_array_equal(dlam, want)
    rate = (want / lam).min()
    assert a_lam == (1.0 if rate >= -0.99 else -0.99 / rate)
    # the gaps' step: the longest one that keeps every gap above its floor
    ahead = gap + a_gap * Jdx
    assert a_gap < 1.0 and np.all(ahead >= floor * (1 - 1e-12) - 1e-15)
    assert np.min(ahead - floor) == pytest.approx(0.0, abs=1e-15)
    free = rng.permutation(N)[:n_free]
    X, Xt, dx = rng.normal(size=(N, 3)), rng.normal(size=(N, 3)), rng.normal(size=3 * n_free)
    budget, moved0 = rng.uniform(0.5, 1.0, n_free), rng.normal(size=(n_free, 3)) * 0.1
    gap_t, mu, kappa = rng.uniform(1e-4, 1.0, m), 1e-3, 1e10
    for off_line in (True, False):
        moved, room, lam_c = moved0.copy(), np.empty(n_free), lam.copy()
        _accept(moved, room, budget, Xt, X, free, off_line, 0.4, dx, lam_c, 0.7, dlam, gap_t,
                mu, kappa)  # fmt: skip
        step = Xt[free] - X[free] if off_line else 0.4 * dx.reshape(-1, 3)
        np.testing.assert_array_equal(moved, moved0 + step)
        np.testing.assert_array_equal(room, budget - np.sqrt(np.einsum("ij,ij->i", moved, moved)))
        central = mu / gap_t
        np.testing.assert_array_equal(lam_c, np.minimum(np.maximum(lam + 0.7 * dlam,
                                                                   central * (1.0 / kappa)),
                                                        central * kappa))  # fmt: skip


def test_a_curvature_no_eigensolver_finds_is_not_certified(monkeypatch):
    # the second-order test returning NaN (no eigensolver converged) must not read as a
    # minimum, nor as a saddle to escape along a vector it does not have
    from fibrewrap.solve import equilibrium

    fibre = Fibre(origin=(-3.0, 0.0, 0.5), insertion=(3.0, 0.0, 0.5), n_spheres=15, radius=0.2,
                  material=Funk(A=5.0, B=40.0))  # fmt: skip
    obstacles = (np.zeros((1, 3)), np.array([1.0]))
    assert solve_equilibrium([fibre], obstacles=obstacles).converged
    monkeypatch.setattr(equilibrium, "second_order",
                        lambda *a, **k: (float("nan"), 1.0, None))  # fmt: skip
    res = solve_equilibrium([fibre], obstacles=obstacles)
    assert not res.converged and res.status == 2
    assert "second-order" in res.message
