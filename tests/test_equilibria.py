"""Trustworthy equilibria: hard cold starts through obstacles, saddles, and the certificate.

Every case starts from the straight line a user gives (through the obstacles) and asserts
the physics from the output: no pierced segment, no penetration, a local minimum
(min_curvature >= 0 up to round-off), bounded tensions.
"""

import numpy as np
import pytest

from fibrewrap import Blankevoort, Fibre, Funk, InputError, Polynomial, certify, solve_equilibrium
from fibrewrap.solve.examples import bed_of_spheres, dome_sheet, octree_ball, sphere_sweep
from fibrewrap.solve.result import pierced_segments
from fibrewrap.solve.system import ChainSystem


def _certified(res):
    assert res.converged, res.message
    assert res.pierced == 0 and res.max_penetration <= 1e-8
    assert res.min_curvature >= -1e-6 * max(1.0, abs(res.min_curvature))
    scale = max(float(t.max()) for t in res.tensions)
    assert res.kkt_residual <= 1e-6 * max(scale, 1.0)


def _bodies(obstacles):
    return np.zeros(len(obstacles[1]), int)


def test_bed_of_spheres_from_a_straight_start():
    fibres, obstacles = bed_of_spheres()
    res = solve_equilibrium(fibres, obstacles=obstacles, obstacle_body=_bodies(obstacles))
    _certified(res)
    assert set(np.unique(res.contacts.kind)) == {0, 1}  # fibre-fibre and fibre-body
    assert max(float(t.max()) for t in res.tensions) < 100.0
    # no worse than the taut strings lifted over the bed and tightened
    t = np.linspace(0.0, 1.0, 40)
    lift = 3.0 * np.minimum(1.0, np.minimum(t, 1.0 - t) / 0.1)
    over = [f.straight_nodes() + np.c_[0 * t, 0 * t, lift] for f in fibres]
    ref = solve_equilibrium(fibres, obstacles=obstacles, obstacle_body=_bodies(obstacles), x0=over)
    _certified(ref)
    assert res.energy <= ref.energy * (1 + 1e-9)


@pytest.mark.parametrize("kw", [{}, {"B": 1000.0}, {"radius": 100.0, "fibre_radius": 30.0}])
def test_octree_ball_is_wrapped_not_threaded(kw):
    fibres, obstacles = octree_ball(**kw)
    res = solve_equilibrium(fibres, obstacles=obstacles)
    _certified(res)
    assert max(float(s.max()) for s in res.strains) < 1.0


def test_dome_sheet_finds_a_side_no_worse_than_the_taut_string_over_it():
    fibres, obstacles = dome_sheet()
    res = solve_equilibrium(fibres, obstacles=obstacles)
    _certified(res)
    # the taut string: the straight line lifted over the dome, then tightened
    t = np.linspace(0.0, 1.0, 40)
    over = fibres[0].straight_nodes() + np.c_[0 * t, 0 * t, 16 * np.sin(np.pi * t)]
    ref = solve_equilibrium(fibres, obstacles=obstacles, x0=[over])
    _certified(ref)
    assert res.energy <= ref.energy * (1 + 1e-9)


def test_a_sphere_sweeping_through_the_fibre_never_sticks_on_a_saddle():
    fib, centers, R = sphere_sweep()
    prev, lengths = None, []
    for c in centers:
        res = solve_equilibrium([fib], obstacles=(c[None], np.array([R])), warm=prev)
        _certified(res)
        lengths.append(float(res.lengths[0].sum()))
        prev = res
    jumps = np.abs(np.diff(lengths))
    assert jumps.max() <= 3 * np.median(jumps) + 1e-9


def test_certify_flags_a_chain_threaded_through_a_bed_and_passes_the_solution():
    # the state of the old node-only model: each node outside every sphere, neighbours on
    # opposite sides of the bed, the chain threaded through it between them
    fibres, obstacles = bed_of_spheres()
    body = _bodies(obstacles)
    res = solve_equilibrium(fibres, obstacles=obstacles, obstacle_body=body)
    cert = certify(fibres, res.nodes, obstacles, body)
    assert cert.feasible and cert.max_link_ratio == pytest.approx(res.max_link_ratio)
    threaded = [x.copy() for x in res.nodes]
    x = threaded[1]
    x[10:30:2, 2] -= 6.0  # every other node of a stretch pushed under the bed
    cert = certify(fibres, threaded, obstacles, body)
    assert not cert.feasible and cert.pierced > 0


def test_the_certificate_flags_a_pierced_chain():
    # a coarse chain whose segment passes straight through a sphere between two nodes
    fib = Fibre(origin=(-3, 0, 0), insertion=(3, 0, 0), n_spheres=4, radius=0.2,
                material=Funk(A=1.0, B=10.0))  # fmt: skip
    S = ChainSystem([fib], np.array([[0.0, 0.0, 0.0]]), np.array([0.5]), np.zeros(1, int))
    X = fib.straight_nodes()  # nodes at x = -3, -1, 1, 3: all outside the sphere
    S.build_index(X, pad=5.0, reach=2.0)
    assert pierced_segments(S, X) == 1


@pytest.mark.parametrize("tol", [1e300, 0.0, -1.0, float("nan"), "1e-8", True])
def test_tolerances_are_checked(tol):
    fib = Fibre(origin=(-5, 0, 0), insertion=(5, 0, 0), n_spheres=5, material=Funk())
    with pytest.raises(InputError, match="tol"):
        solve_equilibrium([fib], tol=tol)


SWEEP_SCENE = """
units = "mm"

[[body]]
name = "ball"
sphere = { center = [0.0, 0.0, 0.0], radius = 10.0 }

[[body]]
name = "frame"
sphere = { center = [0.0, 0.0, -200.0], radius = 1.0 }

[[fibre]]
name = "f"
origin = { body = "frame", point = [-30.0, 0.0, 0.0] }
insertion = { body = "frame", point = [30.0, 0.0, 0.0] }
spheres = 40
radius = 0.5
material = { law = "funk", A = 5.0, B = 40.0 }
reference_strain = 0.0

[motion]
file = "motion.csv"
"""


def test_fibrewrap_run_of_the_sphere_sweep_converges_on_every_step(tmp_path):
    import csv

    from fibrewrap.results.tables import read_table
    from fibrewrap.simulate import run_scene

    (tmp_path / "scene.toml").write_text(SWEEP_SCENE)
    _, centers, _ = sphere_sweep()
    with open(tmp_path / "motion.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", "body", "tx", "ty", "tz", "rx", "ry", "rz"])
        for s, c in enumerate(centers):
            w.writerow([s, "ball", *c, 0.0, 0.0, 0.0])
    run_scene(tmp_path / "scene.toml", tmp_path / "out", quiet=True)
    steps = read_table(tmp_path / "out" / "steps.csv")
    assert len(steps["step"]) == 61 and np.all(steps["converged"] == 1)
    assert np.all(steps["pierced"] == 0) and np.all(steps["max_penetration"] <= 1e-8)
    assert np.all(steps["min_curvature"] >= -1e-6 * np.abs(steps["min_curvature"]).max())
    fibres = read_table(tmp_path / "out" / "fibres.csv")
    jumps = np.abs(np.diff(fibres["length"]))
    assert jumps.max() <= 3 * np.median(jumps) + 1e-9


def test_via_points_choose_the_side_of_the_obstacle():
    # over the top of the dome through a via point: the wrap found from a taut string over
    # it, not the shorter way under the rim that the plain cold start takes
    fibres, obstacles = dome_sheet()
    over = solve_equilibrium(fibres, obstacles=obstacles, via=[[(0.0, 0.0, 24.0)]])
    _certified(over)
    t = np.linspace(0.0, 1.0, 40)
    taut = fibres[0].straight_nodes() + np.c_[0 * t, 0 * t, 16 * np.sin(np.pi * t)]
    ref = solve_equilibrium(fibres, obstacles=obstacles, x0=[taut])
    assert over.energy == pytest.approx(ref.energy, rel=1e-6)
    assert over.nodes[0][:, 2].max() > 20.0
    plain = solve_equilibrium(fibres, obstacles=obstacles)
    assert plain.energy < over.energy


@pytest.mark.parametrize(
    "via", [[[(0.0, 0.0)]], [(0.0, 0.0, 1.0)], [[(np.nan, 0.0, 1.0)]], [None, None], "x"]
)
def test_via_points_are_checked(via):
    fibres, obstacles = dome_sheet()
    with pytest.raises(InputError, match="via"):
        solve_equilibrium(fibres, obstacles=obstacles, via=via)


def test_a_scene_reads_via_points_in_body_frames(tmp_path):
    from fibrewrap.scene import load_scene

    scene = SWEEP_SCENE.replace(
        'insertion = { body = "frame", point = [30.0, 0.0, 0.0] }',
        'insertion = { body = "frame", point = [30.0, 0.0, 0.0] }\n'
        'via = [{ body = "ball", point = [0.0, 0.0, -12.0] }]',
    ).replace('[motion]\nfile = "motion.csv"\n', "")
    (tmp_path / "scene.toml").write_text(scene)
    spec = load_scene(tmp_path / "scene.toml").fibres[0]
    assert len(spec.via) == 1 and spec.via[0][0] == 0
    np.testing.assert_array_equal(spec.via[0][1], [0.0, 0.0, -12.0])
    bad = scene.replace('body = "ball", point', 'body = "nope", point')
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(InputError, match=r"fibre\[0\]\.via\[0\]\.body"):
        load_scene(tmp_path / "bad.toml")


def test_a_sphere_arriving_from_outside_the_index_box_is_found_on_warm_steps():
    # the obstacle index of the first step leaves the far sphere out (beyond its box); the
    # sphere then moves in, a little each step: the index must not keep serving without it
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=40, radius=0.5,
                material=Funk(A=5.0, B=40.0), reference_strain=0.0)  # fmt: skip
    prev = None
    for z in np.arange(-12.0, 0.01, 0.4):
        res = solve_equilibrium([fib], obstacles=(np.array([[0.0, 0.0, z]]), np.array([5.0])),
                                warm=prev)  # fmt: skip
        _certified(res)
        prev = res
    assert res.nodes[0][:, 2].max() > 5.4  # wrapped over the sphere, not left through it


def test_second_order_test_survives_an_arpack_failure(monkeypatch):
    # ARPACK can fail to converge (or break down on extreme entries); the test then asks the
    # banded eigensolver and reports the same smallest curvature
    import importlib

    from scipy.sparse.linalg import ArpackNoConvergence

    so = importlib.import_module("fibrewrap.solve.second_order")

    fibres, obstacles = octree_ball()[:2]
    ref = solve_equilibrium(fibres, obstacles=obstacles)
    assert ref.converged and ref.min_curvature > 0

    def fail(*args, **kwargs):
        raise ArpackNoConvergence("no convergence", np.zeros(0), np.zeros((0, 0)))

    monkeypatch.setattr(so, "eigsh", fail)
    res = solve_equilibrium(fibres, obstacles=obstacles)
    assert res.converged
    np.testing.assert_allclose(res.min_curvature, ref.min_curvature, rtol=1e-6)


def test_inertia_retries_count_the_failed_factorisations(monkeypatch):
    # every Newton matrix that is not positive definite (a failed Cholesky, then delta I) is
    # counted in the result, the presolve's and the saddle escapes' included
    from fibrewrap.solve.linalg import BlockMatrix

    failed = []
    factor = BlockMatrix.factor

    def counting(self, delta, overwrite=False):
        ok = factor(self, delta, overwrite)
        failed.append(not ok)
        return ok

    monkeypatch.setattr(BlockMatrix, "factor", counting)
    fibres, obstacles = dome_sheet()
    res = solve_equilibrium(fibres, obstacles=obstacles)
    assert res.converged and res.inertia_retries > 0  # the stretched start is not convex
    assert res.inertia_retries == sum(failed)


def test_a_chain_inside_a_hollow_tree_is_not_converged():
    """A sphere tree that covers only a bone's surface cannot see a chain lying inside the
    bone; the check against the mesh itself (bone_certificate) must."""
    import dataclasses  # noqa: PLC0415
    import functools  # noqa: PLC0415

    import trimesh  # noqa: PLC0415

    from fibrewrap.simulate import bone_certificate  # noqa: PLC0415
    from fibrewrap.solve.certificate import inside_bones  # noqa: PLC0415

    ball = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    leaves = (np.array(ball.vertices), np.full(len(ball.vertices), 1.6))  # a hollow shell
    body = np.zeros(len(leaves[1]), int)
    # attached on the ball's surface at both ends, exempt from it within 2.5 of them
    fib = Fibre(
        origin=(-10.0, 0, 0),
        insertion=(10.0, 0, 0),
        n_spheres=30,
        radius=0.4,
        rest_length=36.0,
        material=Funk(A=5.0, B=40.0),
        origin_body=0,
        insertion_body=0,
    )
    res = solve_equilibrium([fib], obstacles=leaves, obstacle_body=body,
                            attachment_clearance=2.5)  # fmt: skip
    assert res.converged
    pose = np.eye(4)[None]
    # the straight line is an equilibrium among the spheres (slack, through the exempt
    # zones into the hollow, touching no leaf); the check against the mesh refuses it
    assert res.pierced == 0 and np.allclose(res.nodes[0], fib.straight_nodes())
    # the straight chain through the ball: in through the exempt zone, its inner nodes
    # more than a radius from every leaf sphere, so the spheres see nothing wrong
    inner = fib.straight_nodes()
    cert = certify([fib], [inner], leaves, body, attachment_clearance=2.5)
    assert cert.max_penetration == 0.0 and cert.pierced == 0
    flags = inside_bones(inner, [ball], pose, res.system.exempt_end, res.system.end_body)
    exempt = res.system.exempt_end.any(axis=1)
    assert np.all(flags[~exempt] == 0) and np.all(flags[exempt] == -1)
    checked = bone_certificate(dataclasses.replace(res, nodes=[inner]), [ball], pose, ["ball"])
    assert not checked.converged and checked.pierced >= np.count_nonzero(~exempt)
    assert "inside a bone" in checked.message and "in ball" in checked.message

    # a step of a run starts again from a sweep out of the bones (simulate._solve_pose)
    from fibrewrap.simulate import _solve_checked, _solve_pose  # noqa: PLC0415

    solve = functools.partial(_solve_checked, [fib], leaves, body, None,
                              {"attachment_clearance": 2.5}, ([ball], pose, ["ball"]))  # fmt: skip
    step = _solve_pose(solve, None, {}, ([ball], pose), None)
    assert step.converged and step.pierced == 0 and step.max_penetration <= 0.0
    assert np.all(inside_bones(step.nodes[0], [ball], pose) == -1)  # no exemptions: none in
    assert 36.0 < float(np.sum(step.lengths[0])) < 42.0  # over the leaves (pi 12 = 37.7)


def test_attachment_exemptions_stay_with_the_fibre_as_its_ends_move_apart():
    # a node is exempt from its attachment's body by its distance from the end along the
    # fibre at rest, so a step that pulls the ends apart (the demo's drawer) leaves the
    # exemptions as they were; measured on the straight line, node 3 would lose its
    # exemption at a chord of 30 (3 x 30 / 25 > 3.5) and be kicked out of the bone
    from fibrewrap.solve.system import ChainSystem

    ball = (np.array([[0.0, 0.0, 0.0]]), np.array([5.0]), np.zeros(1, int))
    sets = []
    for far in (30.0, 35.0):
        fib = Fibre(origin=(5.0, 0, 0), insertion=(far, 0, 0), n_spheres=26, radius=0.5,
                    rest_length=25.0, material=Funk(A=5.0, B=40.0), origin_body=0)  # fmt: skip
        S = ChainSystem([fib], *ball, attachment_clearance=3.5)
        sets.append(S.exempt_end.copy())
    np.testing.assert_array_equal(sets[0], sets[1])
    assert sets[1][:4, 0].all() and not sets[1][4, 0]  # nodes 0-3: 3 < 3.5 <= 4 at rest


def _local_imbalance(res, fibres):
    """The largest net force on a free node (springs + reported contacts), over the forces
    that node bears (its springs' tensions, its contacts, at least the law's force at 1 %
    strain linearised): recomputed from the output alone."""
    from fibrewrap.fibre import chain_gradient

    force = [-chain_gradient(x, f.rest_segment_length, f.material)
             for x, f in zip(res.nodes, fibres, strict=True)]  # fmt: skip
    scale = [np.zeros(len(x)) for x in res.nodes]
    for i, (t, f) in enumerate(zip(res.tensions, fibres, strict=True)):
        scale[i][:-1] = np.maximum(scale[i][:-1], np.abs(t))
        scale[i][1:] = np.maximum(scale[i][1:], np.abs(t))
        scale[i] = np.maximum(scale[i], 0.01 * float(f.material.stiffness(0.01)))
    c = res.contacts
    for kind, fa, na, fb, nb, f, nrm, seg, s, t in zip(
        c.kind, c.fibre_a, c.node_a, c.fibre_b, c.node_b, c.force, c.normal, c.segment,
        c.segment_s, c.segment_t, strict=True,
    ):  # fmt: skip
        parts = [(na, 1.0 - s), (na + 1, s)] if seg else [(na, 1.0)]
        for node, w in parts:
            force[fa][node] += w * f * nrm
            scale[fa][node] = max(scale[fa][node], w * f)
        if kind == 0:
            # node b, or the other fibre's segment from node b at t (a pair contact)
            for node, w in [(nb, 1.0 - t), (nb + 1, t)] if t >= 0 else [(nb, 1.0)]:
                force[fb][node] -= w * f * nrm
                scale[fb][node] = max(scale[fb][node], w * f)
    return max(float((np.linalg.norm(fr, axis=1) / sc)[1:-1].max())
               for fr, sc in zip(force, scale, strict=True))  # fmt: skip


def test_every_node_balances_its_own_forces_when_tensions_span_many_decades():
    # attachments buried in a bed of spheres, fibres of r = 0.5 and Funk B = 200: the first
    # node must climb out of the bed within one spring (a strain of 27 %, 1e24 N) while the
    # rest of each fibre pulls 1e3 to 1e6 N. Measured against the largest force, free spans
    # out of balance by their whole tension passed for converged (kkt 2.6e10 N at 6e16 N);
    # a converged result must balance every node against the forces it bears
    rng = np.random.default_rng(0)
    g = np.arange(-32.0, 32.0 + 1e-9, 1.64)
    X, Y = np.meshgrid(g, np.arange(-9.0, 9.0 + 1e-9, 1.64), indexing="ij")
    Z = -1.5 + 0.35 * np.abs(Y) + 0.5 * np.sin(X / 4) + rng.uniform(-0.14, 0.14, X.shape)
    C = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    R = np.full(len(C), 1.19)
    fibres = [Fibre(origin=(-30, y, -0.75), insertion=(30, y, -0.75), n_spheres=41,
                    radius=0.5, material=Funk(A=5.0, B=200.0), rest_length=0.978 * 60.0,
                    origin_body=0, insertion_body=0)
              for y in (np.arange(4) - 1.5) * 1.37]  # fmt: skip
    res = solve_equilibrium(fibres, obstacles=(C, R), obstacle_body=_bodies((C, R)), tol=1e-6)
    assert not res.converged or _local_imbalance(res, fibres) <= 1e-4, res.message
    # the bed balances node by node
    fibres, obstacles = bed_of_spheres()
    res = solve_equilibrium(fibres, obstacles=obstacles, obstacle_body=_bodies(obstacles))
    _certified(res)
    assert _local_imbalance(res, fibres) <= 1e-6


@pytest.mark.parametrize("n", [3, 4, 5])
def test_end_segments_stay_out_of_the_obstacle_too(n):
    # a coarse chain over a ball: its end segments, from a fixed attachment to the first
    # free node, are capsules too; the ball's surface may not come between its nodes
    fib = Fibre(origin=(-30, 0, 0), insertion=(30, 0, 0), n_spheres=n, radius=0.5,
                material=Funk(A=5.0, B=40.0), rest_length=58.0)  # fmt: skip
    c, R = np.array([0.0, 0.0, -8.0]), 10.0
    res = solve_equilibrium([fib], obstacles=(c[None], np.array([R])))
    _certified(res)
    X = res.nodes[0]
    for a, b in zip(X[:-1], X[1:], strict=True):
        u = b - a
        t = float(np.clip((c - a) @ u / (u @ u), 0.0, 1.0))
        assert np.linalg.norm(c - (a + t * u)) >= R + 0.5 - 1e-7


def test_a_weak_saddle_over_a_sphere_that_has_passed_the_line_is_left():
    # a taut linear fibre warm-started step to step while a sphere crosses its line: once the
    # centre is above the line the wrap over the top is a saddle whose negative curvature is
    # 1e-6 of the axial stiffness (-1.66e-3 N/mm), which the penalty's bias (1e-7 of it) hid
    # from a threshold of 1e-6; the extrapolated value shows it, and the fibre rolls under
    law = Polynomial((1000.0,), tension_only=True)
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=56, radius=0.5,
                material=law, reference_strain=0.0)  # fmt: skip
    R, step, prev = 3.0000596, 0.2087213, None
    for s in range(34):
        c = np.array([[0.0, 0.0, (s - 30) * step]])
        kw = {} if prev is None else dict(x0=prev.nodes, warm=prev.contacts)
        res = solve_equilibrium([fib], obstacles=(c, np.array([R])), tol=1e-10, **kw)
        assert res.converged, (s, res.message)
        if c[0, 2] > 0.1:
            assert res.nodes[0][:, 2].max() < c[0, 2], s  # under the sphere, not over it
        prev = res


def test_fibres_attached_near_each_other_do_not_pass_through_each_other():
    # unattached fibres whose ends are 4.8 apart with r = 2 (end spheres clear of each
    # other): near their ends they must stay apart as everywhere else (an exemption for
    # ends within two attachment clearances, 8, let them overlap by 0.2)
    bed = bed_of_spheres(seed=72, spacing=1.6735, radius=1.3548, noise=0.1874)
    ys = (np.arange(4) - 1.5) * 4.8178
    fibres = [Fibre(origin=(-36, y, -0.9432), insertion=(36, y, -0.9432), n_spheres=41,
                    radius=2.0, material=Funk(A=5.0, B=10.0), rest_length=0.97594 * 72)
              for y in ys]  # fmt: skip
    res = solve_equilibrium(fibres, obstacles=bed[1])
    assert res.converged, res.message
    for a in range(len(fibres)):
        for b in range(a + 1, len(fibres)):
            d = np.linalg.norm(res.nodes[a][:, None] - res.nodes[b][None], axis=-1)
            assert d.min() >= 4.0 - 1e-7, (a, b)


def _capsule_gap(res, fibres) -> float:
    """The smallest segment-segment distance of two fibres' centre lines less their radii
    (brute force over every pair of segments), from the output alone."""
    from fibrewrap.contact.triangles import closest_points_segments

    X, Y = (np.asarray(x) for x in res.nodes)
    i, j = (v.ravel() for v in np.meshgrid(np.arange(len(X) - 1), np.arange(len(Y) - 1)))
    s, t = closest_points_segments(X[i], X[i + 1], Y[j], Y[j + 1])
    d = (X[i] + s[:, None] * (X[i + 1] - X[i])) - (Y[j] + t[:, None] * (Y[j + 1] - Y[j]))
    return float(np.linalg.norm(d, axis=1).min()) - fibres[0].radius - fibres[1].radius


@pytest.mark.parametrize("n, apart, depth", [(4, 0.3, 0.0), (4, 0.0, 0.0), (7, 0.6, 2.0),
                                             (12, 0.2, 3.0)])  # fmt: skip
def test_coarse_fibres_crossing_are_kept_apart_between_their_nodes(n, apart, depth):
    # coarse straight fibres (segments up to 20 long, r = 0.5) crossing closer than 2 r, one
    # pressed into the other by a ball under it: no node comes near the other fibre, so only
    # the pair rows (segment against segment) can keep each axis out of the other's material;
    # before them the solve ended with both segments pierced
    none = (np.zeros((0, 3)), np.zeros(0))
    law = Funk(A=5.0, B=40.0)
    a = Fibre(origin=(-30, 0, 0), insertion=(30, 0, 0), n_spheres=n, radius=0.5, material=law,
              reference_strain=0.01)  # fmt: skip
    b = Fibre(origin=(0, -30, apart), insertion=(0, 30, apart), n_spheres=n, radius=0.5,
              material=law, reference_strain=0.01)  # fmt: skip
    obstacles = none if depth == 0.0 else (np.array([[1.0, 0.5, -10.0 + depth]]),
                                           np.array([10.0]))  # fmt: skip
    X0 = np.concatenate([f.straight_nodes() for f in (a, b)])
    S = ChainSystem([a, b], *(np.asarray(v) for v in obstacles), np.zeros(len(obstacles[1]), int))
    assert pierced_segments(S, X0) >= 2  # the straight start runs through the other fibre
    res = solve_equilibrium([a, b], obstacles=obstacles)
    _certified(res)
    assert _capsule_gap(res, [a, b]) >= -1e-8
    assert res.max_link_ratio > 1.5  # coarse: a segment longer than 3 r
    if depth > 0.0:
        # pressed together: the contact between the two segments carries the push
        c = res.contacts
        pair = (np.asarray(c.kind) == 0) & (np.asarray(c.segment_t) >= 0)
        assert pair.any() and float(np.asarray(c.force)[pair].max()) > 1e-3


def test_a_warm_solve_that_stalls_is_solved_again_from_a_cold_start():
    # a slack tension-only fibre floating on a sphere that sweeps through its line: from the
    # last step's state the barrier and the slack springs' kink stall the Newton loop at
    # tol 1e-10 (200 iterations), while a cold start converges at once; the API retries cold
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=48,
                radius=1.0, material=Funk(A=5.0, B=40.0), reference_strain=-0.02)  # fmt: skip
    R, step, prev = 3.0231850, 0.3848383, None
    for s in range(19, 24):
        c = np.array([[0.0, 1e-9, (s - 30) * step]])
        res = solve_equilibrium([fib], obstacles=(c, np.array([R])), tol=1e-10,
                                **({} if prev is None else dict(warm=prev)))  # fmt: skip
        assert res.converged, (s, res.message)
        assert res.max_penetration <= 1e-9 and res.pierced == 0
        prev = res


def test_a_saddle_whose_escape_moves_touch_the_obstacles_is_still_left():
    # a dome sheet a little larger than the issue's, at tol 1e-6: the solve stops on a saddle
    # (-1.82 N/mm); every move along its eigenvector overlaps a sphere at second order (a
    # tangent move off a curved contact), and skipping them all left it there
    fibres, obstacles = dome_sheet(radius=16.384067, sphere=2.3038352, spacing=1.6299381)
    res = solve_equilibrium(fibres, obstacles=obstacles, tol=1e-6)
    _certified(res)
    assert res.energy <= 272.2


def test_two_fibres_whose_straight_lines_intersect_exactly_are_parted():
    # no obstacles: the lift's pushes between the two fibres lie in the plane of the two
    # lines, where no push can part them (the node went along its own fibre, the segment
    # sideways in the plane: 400 iterations to a knot of 5e6 N); they are tilted out of it
    law = Funk(A=5.0, B=40.0)
    a = Fibre(origin=(-30, 0, 0), insertion=(30, 0, 0), n_spheres=40, radius=0.5,
              material=law, rest_length=58.0)  # fmt: skip
    b = Fibre(origin=(0, -30, 0), insertion=(0, 30, 0), n_spheres=40, radius=0.5,
              material=law, rest_length=58.0)  # fmt: skip
    res = solve_equilibrium([a, b], obstacles=(np.zeros((0, 3)), np.zeros(0)))
    _certified(res)
    # segments of 1.49 (r = 0.5) take pair rows: the capsules touch without overlapping
    # (before them the equilibrium was 23.2003, with the capsules 0.36 into each other);
    # IPOPT on the same rows from this solution: 23.3515224
    assert _capsule_gap(res, [a, b]) >= -1e-8
    assert res.energy == pytest.approx(23.35152, rel=1e-5)


def test_a_straight_start_through_the_centres_of_a_ball_does_not_divide_by_zero():
    # a fibre of radius 14.3 along the body diagonal of a 125-sphere ball: its straight
    # start puts nodes exactly on sphere centres, where a node row's normal was 0 / 0
    g = (np.arange(5) - 2.0) * 8.0
    C = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    R = np.full(len(C), 8.0 * np.sqrt(3.0) / 2.0)
    d = np.ones(3) / np.sqrt(3.0)
    o, i = -50.0 * d, 50.0 * d
    fib = Fibre(origin=o, insertion=i, n_spheres=29, radius=14.3175, material=Funk(A=5.0, B=40.0),
                rest_length=0.98546 * 100.0)  # fmt: skip
    res = solve_equilibrium([fib], obstacles=(C, R), presolve=False)
    _certified(res)


def test_ends_that_touch_are_refused_against_obstacles_and_exempt_between_fibres():
    # an end sphere exactly tangent to an obstacle: its end segment starts on the sphere and
    # no lift can move it off (it took 1000 lifting rounds to say so); refused at once
    law = Funk(A=5.0, B=40.0)
    fib = Fibre(origin=(-30, 0, 0), insertion=(30, 0, 0), n_spheres=20, radius=0.5,
                material=law, rest_length=59.0)  # fmt: skip
    c = np.array([[-30.0, 0.0, -10.5]])
    with pytest.raises(InputError, match=r"fibres\[0\]\.origin: .*overlaps or touches"):
        solve_equilibrium([fib], obstacles=(c, np.array([10.0])))
    # two fibres whose ends touch (r_a + r_b apart) are exempt from each other there
    other = Fibre(origin=(-30, 1.0, 0), insertion=(30, 1.0, 0), n_spheres=20, radius=0.5,
                  material=law, rest_length=59.0)  # fmt: skip
    _certified(solve_equilibrium([fib, other], obstacles=(np.zeros((0, 3)), np.zeros(0))))


@pytest.mark.parametrize(
    ("R", "r", "n", "B", "step", "cx", "cy", "tol", "s"),
    [
        (12.339600334661368, 1.0, 20, 40.0, 0.38331157385138986, 0.0, -0.23494544663370043,
         1e-8, 10),
        (10.933910107549583, 0.5, 26, 200.0, 0.4096441445826275, 2.6198655166342633, 0.0,
         1e-10, 15),
    ],
)  # fmt: skip
def test_a_fibre_going_slack_by_a_sphere_is_not_held_by_the_proximal_term(
    R, r, n, B, step, cx, cy, tol, s
):
    # a tension-only fibre 2 % longer than its chord, by a sphere that has just stopped
    # pressing it (poses of a fuzzed sweep): its lateral stiffness is its vanishing tension,
    # and a fixed proximal term on every node (1e-8 of the nominal stiffness) shrank the
    # Newton steps with it, 200 iterations to a tension of 1e-6 N from a cold start
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=n, radius=r,
                material=Funk(A=5.0, B=B), reference_strain=-0.02)  # fmt: skip
    c = np.array([[cx, cy, (s - 30) * step]])
    res = solve_equilibrium([fib], obstacles=(c, np.array([R])), tol=tol)
    _certified(res)
    assert res.iterations < 60
    # slack: no tension left beyond the tolerance on the force at 1 % strain
    assert res.tensions[0].max() <= 10 * tol * float(fib.material.force(np.array([0.01]))[0])


def test_a_taut_fibre_grazing_a_sphere_does_not_cycle_on_the_barrier_floor():
    # a tension-only fibre at its rest length, dented 0.2 mm by a sphere off its line (a pose
    # of a fuzzed sweep): the contact's force is 1e-4 of the force at 1 % strain, so its gap
    # opened past the contact gap and closed again; the barrier floor followed it (a far
    # row's 2e-10 against the others' 1e-7), mu with it, for 200 iterations
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=21,
                radius=0.5, material=Polynomial((200.0,), tension_only=True))  # fmt: skip
    c = np.array([[0.0, -0.4727568020942592, -22 * 0.2536759741212315]])
    res = solve_equilibrium([fib], obstacles=(c, np.array([5.329513459505883])), tol=1e-6)
    _certified(res)
    assert res.iterations < 40
    # the sphere still dents the line: the fibre is taut and touches it
    assert res.tensions[0].min() > 0 and len(res.contacts.force) >= 1


def _step_onto_the_line(fib, R, cy, step, by_contacts):
    """A sphere of radius R, cy off the line of ``fib`` (along x at z = 0), solved cold one
    ``step`` below the line, then warm with its centre on z = 0 (from the nodes and contacts,
    or from the result); both certified. Returns the warm result."""
    prev = solve_equilibrium([fib], obstacles=(np.array([[0.0, cy, -step]]), np.array([R])),
                             tol=1e-8)  # fmt: skip
    _certified(prev)
    warm = dict(x0=prev.nodes, warm=prev.contacts) if by_contacts else dict(warm=prev)
    res = solve_equilibrium([fib], obstacles=(np.array([[0.0, cy, 0.0]]), np.array([R])),
                            tol=1e-8, **warm)  # fmt: skip
    _certified(res)
    return res


def test_a_stiff_fibre_rolling_off_a_sphere_is_not_cut_short_by_its_springs():
    # a sphere crossing a taut stiff fibre's line 0.024 mm off it (a pose of a fuzzed sweep):
    # the warm step must roll the fibre round the sphere; the Newton step is the tangent of
    # that roll, which stretches every spring at second order, and the line search cut each
    # step tenfold (200 iterations); the spring-corrected trial takes the roll
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=42,
                radius=1.0, material=Polynomial((1000.0,), tension_only=True),
                reference_strain=0.01)  # fmt: skip
    res = _step_onto_the_line(fib, 7.248607042554944, 0.024184681805514918,
                              0.35470694019314397, by_contacts=True)  # fmt: skip
    assert res.iterations < 60
    assert res.energy < 69.64  # the stalled iterate had 69.708


def test_a_blankevoort_fibre_in_its_toe_region_is_not_held_as_slack():
    # a Blankevoort fibre at its rest length over a sphere that barely dents it (a pose of a
    # fuzzed sweep, tol 1e-10): in the toe region F' = k e / e_t vanishes with the strain, the
    # springs counted as slack, and the slack nodes' proximal term (1e-2 of the nominal
    # stiffness) damped every Newton step: 200 iterations
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=27,
                radius=0.5, material=Blankevoort(stiffness=1000.0))  # fmt: skip
    c = np.array([[0.0, 0.0, -26 * 0.48635618866221697]])
    res = solve_equilibrium([fib], obstacles=(c, np.array([12.220870110785304])), tol=1e-10)
    _certified(res)
    assert res.iterations < 80


def test_a_soft_thick_fibre_rolling_off_a_sphere_converges_warm():
    # a soft Blankevoort fibre of thick, long segments (r = 2, 20 spheres) that a sphere
    # crosses 0.023 mm off its line (a pose of a fuzzed sweep): the roll's steps were cut
    # twice, the spring-corrected trial tried on the first cut only, for 200 iterations
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=20,
                radius=2.0, material=Blankevoort(stiffness=50.0),
                reference_strain=0.01)  # fmt: skip
    res = _step_onto_the_line(fib, 12.97021235686396, 0.023311826665049162,
                              0.4611550208811013, by_contacts=False)  # fmt: skip
    assert res.iterations < 120


def test_the_sweep_start_tests_chains_as_every_segment_against_every_sphere():
    # the whole-fibre sweep's clearing test (fibrewrap.solve.start._clearing: broad-phase pairs,
    # coarse to fine, the exact test compiled) against every segment of every chain tested
    # against every obstacle sphere directly, attachment exemptions applied: random chains
    # around an octree ball, most of them through it, some clear of it
    from fibrewrap.contact.capsules import point_segment_distance
    from fibrewrap.contact.pairs import ObstacleIndex
    from fibrewrap.solve.start import _clearing

    _, (C, R) = octree_ball(radius=6.0)
    body = np.zeros(len(R), int)
    fibres = [Fibre(origin=(-15.0, 0.0, 5.0), insertion=(15.0, 1.0, 5.5), n_spheres=30,
                    radius=0.5, material=Funk(A=5.0, B=40.0), origin_body=0)]  # fmt: skip
    S = ChainSystem(fibres, C, R, body)
    index = ObstacleIndex(C, R, C.min(axis=0), C.max(axis=0), reach=0.0)
    rng = np.random.default_rng(3)
    P0 = S.straight()
    t = np.linspace(0.0, 1.0, 30)
    lift = np.sin(np.pi * t)[None, :, None] * rng.normal(scale=6.0, size=(64, 1, 3))
    P = P0[None] + lift + rng.normal(scale=0.2, size=(64, 30, 3)) * S.is_free[None, :, None]
    target = 0.05
    got = _clearing(S, index, 0, P, target)
    seg = np.arange(29)
    A, B = P[:, seg].reshape(-1, 3), P[:, seg + 1].reshape(-1, 3)
    j, k = np.divmod(np.arange(len(A) * len(R)), len(R))
    g = point_segment_distance(C[k], A[j], B[j]) - R[k] - 0.5
    exempt = S.exempt_from(j % 29, k, spheres=True) | S.exempt_from(j % 29 + 1, k, spheres=True)
    want = np.bincount(j[(g < target) & ~exempt] // 29, minlength=64) == 0
    assert 0 < want.sum() < 64
    np.testing.assert_array_equal(got, want)


def test_a_slack_fibre_pressed_by_a_taut_one_balances_by_its_reported_contacts():
    # a slack tension-only fibre (0.1 N) crossing a taut coarse one (430 N): the rows between
    # them were reported only above 1e-8 of the taut fibre's scale, leaving the slack fibre's
    # nodes 2e-5 of their own forces out of balance when rebuilt from the output
    fibres = [
        Fibre(origin=(-17.485, -8.375, -1.21), insertion=(12.829, 5.56, 1.019), n_spheres=15,
              radius=0.903, material=Funk(A=5.0, B=40.0), rest_length=30.082),
        Fibre(origin=(-14.804, -10.615, -2.015), insertion=(10.474, 9.008, -0.169), n_spheres=5,
              radius=0.546, material=Funk(A=5.0, B=40.0), rest_length=30.468),
        Fibre(origin=(-2.506, -21.893, 2.741), insertion=(7.561, 29.667, -0.463), n_spheres=4,
              radius=0.727, material=Blankevoort(stiffness=50.0), rest_length=51.761),
    ]  # fmt: skip
    res = solve_equilibrium(fibres, obstacles=(np.zeros((0, 3)), np.zeros(0)))
    _certified(res)
    assert float(res.tensions[2].max()) < 1e-3 * float(res.tensions[0].max())  # slack
    assert _local_imbalance(res, fibres) <= 1e-6
