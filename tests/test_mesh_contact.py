"""contact = "mesh": fibres on the meshes themselves, checked against the meshes alone."""

import dataclasses
import importlib

import numpy as np
import pytest
import trimesh

from fibrewrap import Fibre, Funk, certify, solve_equilibrium
from fibrewrap.contact.triangles import closest_point_triangle, mesh_contact
from fibrewrap.mesh.winding import contains
from fibrewrap.spheretree.build import build_tree

R_FIBRE = 0.5


def _leaves(mesh, octree: bool = True):
    """Leaf spheres covering the surface: an octree's (5 levels), or for a fine mesh a ball
    around every face, enclosing it."""
    if octree:
        return build_tree(mesh, method="octree", levels=5).leaves
    c = mesh.triangles_center
    r = np.linalg.norm(mesh.triangles - c[:, None], axis=2).max(axis=1) * 1.001
    return c, r


def _solve(fibres, mesh, octree: bool = True, **kw):
    c, r = _leaves(mesh, octree)
    mc = mesh_contact([(mesh.vertices, mesh.faces, c, r)])
    return solve_equilibrium(fibres, obstacles=(c, r), mesh=mc, **kw)


def _distance_to_mesh(P, mesh):
    """(q,) exact distances of the points P (q, 3) to the mesh surface, brute force."""
    T = mesh.triangles
    out = np.empty(len(P))
    for i, p in enumerate(P):
        y = closest_point_triangle(np.repeat(p[None], len(T), 0), T)[0]
        out[i] = np.linalg.norm(y - p, axis=1).min()
    return out


def _segment_clearance(X, mesh):
    """The least distance of the segments of the chain X (n, 3) to the mesh (vertices, edges
    and, through a crossing, faces), brute force on a fine sampling of each segment."""
    t = np.linspace(0.0, 1.0, 41)[:, None]
    pts = np.concatenate([(1 - t) * X[i] + t * X[i + 1] for i in range(len(X) - 1)])
    inside = contains(mesh, pts)
    d = _distance_to_mesh(pts, mesh)
    return float(np.where(inside, -d, d).min())


def _geodesic_ball(A, B, rho):
    """Length of the shortest path from A to B around a ball of radius rho at the origin."""
    a, b = np.linalg.norm(A), np.linalg.norm(B)
    angle = np.arccos(A @ B / (a * b))
    wrap = angle - np.arccos(rho / a) - np.arccos(rho / b)
    return np.sqrt(a * a - rho * rho) + np.sqrt(b * b - rho * rho) + rho * wrap


def _fibre(A, B, n, rest):
    return Fibre(origin=A, insertion=B, n_spheres=n, radius=R_FIBRE,
                 material=Funk(A=5.0, B=40.0), rest_length=rest)  # fmt: skip


@pytest.fixture(scope="module")
def icosphere():
    return trimesh.creation.icosphere(subdivisions=4, radius=10.0)


def test_wrap_over_an_icosphere_converges_to_the_geodesic(icosphere):
    # the straight start runs through the ball; the wrap converges like n^-2 until the
    # mesh's own chord error, and the contact nodes sit at r from the mesh
    A, B = np.array([-15.0, 0.0, 4.0]), np.array([15.0, 0.0, 4.0])
    exact = _geodesic_ball(A, B, 10.0 + R_FIBRE)
    lengths = {}
    for n in (10, 20, 40, 80):
        res = _solve([_fibre(A, B, n, 0.9 * exact)], icosphere, octree=False)
        assert res.converged and res.pierced == 0 and res.max_penetration == 0.0
        lengths[n] = float(np.sum(res.lengths[0]))
        X = res.nodes[0]
        d = _distance_to_mesh(X, icosphere)
        assert d.min() >= R_FIBRE - 1e-9
        # the contact points on the fibre's axis (a node, or a segment's point at s: on a
        # polyhedron the chords touch its edges and vertices) sit at r from the mesh
        c = res.contacts
        on = (c.kind == 1) & (c.force > 1e-6 * c.force.max())
        i, s = c.node_a[on], c.segment_s[on]
        P = np.where(c.segment[on][:, None], (1 - s)[:, None] * X[i] + s[:, None] * X[i + 1], X[i])
        assert on.sum() >= n // 4
        np.testing.assert_allclose(_distance_to_mesh(P, icosphere), R_FIBRE, atol=1e-6)
        if n == 40:
            assert abs(lengths[n] / exact - 1.0) <= 2e-4
            assert _segment_clearance(X, icosphere) >= R_FIBRE - 1e-6
            # the certificate from the output alone: the wrap is clean, the straight start
            # through the ball is not
            c, r = _leaves(icosphere, octree=False)
            mc = mesh_contact([(icosphere.vertices, icosphere.faces, c, r)])
            f = _fibre(A, B, n, 0.9 * exact)
            assert certify([f], res.nodes, (c, r), mesh=mc).feasible
            assert certify([f], [f.straight_nodes()], (c, r), mesh=mc).pierced > 0
    # successive refinements shrink like n^-2 (ratio 4), the chord error aside
    r1 = (lengths[20] - lengths[10]) / (lengths[40] - lengths[20])
    assert 3.0 <= r1 <= 5.5


def test_wrap_over_a_meshed_cylinder():
    # 128 sections: the fibre round the shaft at r from the facets, within the chord error
    R = 8.0
    cyl = trimesh.creation.cylinder(radius=R, height=40.0, sections=128)
    # the straight line through the shaft: the fibre wraps round its near side
    A, B = np.array([-14.0, -5.0, 0.0]), np.array([14.0, -5.0, 0.0])
    rho = R + R_FIBRE
    # in the plane z = 0: tangents from A and B to the circle of radius rho, and the arc
    a = np.linalg.norm(A[:2])
    angle = np.arccos(A[:2] @ B[:2] / (a * a))
    exact = 2 * np.sqrt(a * a - rho * rho) + rho * (angle - 2 * np.arccos(rho / a))
    res = _solve([_fibre(A, B, 40, 0.9 * exact)], cyl)
    assert res.converged and res.pierced == 0
    L = float(np.sum(res.lengths[0]))
    # the inscribed 128-gon is shorter than the circle by about (pi / 128)^2 / 4 relative
    assert L <= exact * (1 + 2e-4) and L >= exact * (1 - 2e-4 - (np.pi / 128) ** 2 / 4)
    d = _distance_to_mesh(res.nodes[0], cyl)
    assert d.min() >= R_FIBRE - 1e-9


def _sheave():
    """A drum of radius 10 and height 20 with a V-groove round its middle (floor radius 8 at
    z = 0, flanks of slope 2 up to radius 10 at z = +-1), 96 sections."""
    profile = np.array([(0, -10), (10, -10), (10, -1), (8, 0), (10, 1), (10, 10), (0, 10)],
                       float)  # fmt: skip
    mesh = trimesh.creation.revolve(profile, sections=96)
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


def test_a_fibre_in_a_concave_crease_presses_on_both_faces():
    # a belt round a sheave: the fibre wraps the drum in its groove, each wrapped element
    # (a node or, on the facets, a segment) pressed on both flanks: two rows active with
    # normals mirrored in z, the fibre centred on the crease at 8 + r sqrt(5) from the axis
    wheel = _sheave()
    A, B = np.array([-16.0, -4.0, 0.0]), np.array([16.0, -4.0, 0.0])
    res = _solve([_fibre(A, B, 40, 30.0)], wheel)
    assert res.converged and res.pierced == 0
    c = res.contacts
    on = (c.kind == 1) & (c.force > 1e-6 * c.force.max())
    both = 0
    for i, seg in set(zip(c.node_a[on], c.segment[on], strict=True)):
        n = c.normal[on & (c.node_a == i) & (c.segment == seg)]
        f = c.force[on & (c.node_a == i) & (c.segment == seg)]
        if len(n) >= 2 and n[:, 2].max() > 0.5 and n[:, 2].min() < -0.5:
            assert f.max() == pytest.approx(f.min(), rel=1e-6)  # symmetric: equal forces
            both += 1
    assert both >= 4
    X = res.nodes[0]
    np.testing.assert_allclose(X[:, 2], 0.0, atol=1e-6)  # the groove centres it
    rho = np.linalg.norm(X[:, :2], axis=1)
    # on the 96-gon, between 8 + r sqrt(5) at the facets' edges and that over cos(pi / 96)
    floor = 8.0 + R_FIBRE * np.sqrt(5.0)
    assert rho.min() >= floor - 1e-6 and rho.min() <= floor / np.cos(np.pi / 96) + 1e-6
    assert _distance_to_mesh(X, wheel).min() >= R_FIBRE - 1e-9
    assert _segment_clearance(X, wheel) >= R_FIBRE - 1e-6


def _forces_round_the_corner(box, leaves, steps: int) -> np.ndarray:
    """The force on the box of a fibre bent round its vertical corner edge (x = y = 5), the
    fibre's plane raised step by step from z = -2 past the corner's top vertex (z = 0)
    until it clears the box (z > r)."""
    c, r = leaves
    mc = mesh_contact([(box.vertices, box.faces, c, r)])
    forces, prev = [], None
    for z in np.linspace(-2.0, R_FIBRE + 0.25, steps):
        f = _fibre(np.array([2.0, 8.0, z]), np.array([8.0, 2.0, z]), 30, 8.3)
        x0 = None if prev is None else [x + np.array([0.0, 0.0, z - prev.nodes[0][0, 2]])
                                        for x in prev.nodes]  # fmt: skip
        res = solve_equilibrium([f], obstacles=(c, r), mesh=mc, x0=x0,
                                warm=None if prev is None else prev.contacts)  # fmt: skip
        assert res.converged and res.pierced == 0
        forces.append(np.linalg.norm(res.end_forces[0].sum(axis=0)))
        prev = res
    return np.array(forces)


def test_the_force_stays_continuous_over_an_edge_and_a_corner():
    # bent round the edge's interior, then round its end vertex, then free: the force on
    # the box is continuous, so its largest change between steps shrinks with the step (a
    # jump would stay); it is constant along the edge and zero once the fibre is free
    box = trimesh.creation.box(bounds=[[-5.0, -5.0, -5.0], [5.0, 5.0, 0.0]])
    leaves = _leaves(box)
    coarse = _forces_round_the_corner(box, leaves, 12)
    fine = _forces_round_the_corner(box, leaves, 23)
    # the same equilibria either way (to the barrier's residue where the contact grazes)
    np.testing.assert_allclose(fine[::2], coarse, rtol=1e-6, atol=1e-3)
    assert np.abs(np.diff(fine)).max() <= 0.75 * np.abs(np.diff(coarse)).max()
    assert fine[0] > 1.0 and fine[1] == pytest.approx(fine[0], rel=1e-6)
    assert fine[-1] <= 1e-6 * fine[0]  # free: the two ends pull equally


def test_the_demo_in_both_contact_models(demo_trees):
    pytest.importorskip("myo_sim")
    from fibrewrap.cli import demo_scene
    from fibrewrap.scene import build_bodies, load_bodies, load_scene

    sim = importlib.import_module("fibrewrap.simulate")
    scene = load_scene(demo_scene())
    bodies = build_bodies(scene, load_bodies(scene), cache_dir=demo_trees)
    lengths = {}
    for contact in ("leaves", "mesh"):
        sc = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, contact=contact))
        steps = []
        for s in sim.iter_steps(sc, bodies):
            steps.append(s)
            if len(steps) == 3:
                break
        assert all(s.converged and s.pierced == 0 for s in steps)
        lengths[contact] = np.array([[np.sum(v) for v in s.lengths] for s in steps])
        for s in steps:
            # the fibres are in equilibrium: the forces they put on the bones (ends and
            # contacts, at the touching points) sum to zero
            scale = max(float(np.max(v)) for v in s.tensions)
            assert np.abs(s.body_forces[:, :3].sum(axis=0)).max() <= 1e-6 * scale
        if contact == "mesh":
            # every node at least its radius from every bone's mesh, in the world frame
            for s in steps:
                poses = sim.body_poses(sc, s.step)
                X = np.concatenate(s.nodes)
                for b, pose in zip(bodies, poses, strict=True):
                    m = b.mesh.copy()
                    m.apply_transform(pose)
                    test = ~_near_own_attachment(sc, s, b)
                    d = _distance_to_mesh(X[test], m)
                    assert np.all(d >= s.radii[0][0] - 1e-9)
    # on the leaves (proud of the mesh) the fibres are longer, together (one fibre may be
    # longer on the mesh: the two models need not share the load among the fibres alike)
    assert np.all(lengths["leaves"].sum(axis=1) >= lengths["mesh"].sum(axis=1) - 1e-9)


def _near_own_attachment(scene, step, body):
    """(N,) nodes exempt from ``body``: within the attachment clearance of one of their
    fibre's attachments on it, measured on the straight line between the ends (as the solver
    measures it)."""
    sim = importlib.import_module("fibrewrap.simulate")
    k = [b.name for b in scene.bodies].index(body.name)
    origins, inserts = sim.attachments(scene, sim.body_poses(scene, step.step))
    out = []
    for f, x, o, i in zip(scene.fibres, step.nodes, origins, inserts, strict=True):
        clear = scene.solver.attachment_clearance or 2.0 * f.radius
        t = np.linspace(0.0, 1.0, len(x))
        along = t * np.linalg.norm(i - o)
        near = np.zeros(len(x), bool)
        if f.origin_body == k:
            near |= along < clear
        if f.insertion_body == k:
            near |= along[-1] - along < clear
        out.append(near)
    return np.concatenate(out)


def test_coarse_fibres_crossing_over_a_mesh_press_on_each_other_between_their_nodes():
    # contact = "mesh" with pair rows: two coarse fibres (segments of 5 to 10, r = 0.5)
    # crossing 0.6 apart over an icosphere; the upper one rests on the lower between their
    # nodes (the mesh's edge rows and the pair rows share the 12 x 12 block layout)
    law = Funk(A=5.0, B=40.0)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=8.0)
    mesh.apply_translation((0.0, 0.0, -8.5))
    kw = dict(n_spheres=7, radius=R_FIBRE, material=law, reference_strain=0.01)
    a = Fibre(origin=(-30, 0, 0), insertion=(30, 0, 0), **kw)
    b = Fibre(origin=(0, -30, 0.6), insertion=(0, 30, 0.6), **kw)
    res = _solve([a, b], mesh)
    assert res.converged and res.pierced == 0 and res.max_penetration <= 1e-8, res.message
    c = res.contacts
    pair = (np.asarray(c.kind) == 0) & (np.asarray(c.segment_t) >= 0)
    assert pair.any() and float(np.asarray(c.force)[pair].max()) > 1e-3
    for x in res.nodes:  # every node outside the ball by its radius
        x = np.asarray(x)
        assert not contains(mesh, x).any()
        assert _distance_to_mesh(x, mesh).min() >= R_FIBRE - 1e-7
