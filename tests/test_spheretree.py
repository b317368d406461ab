"""Sphere trees on analytic shapes: coverage, enclosure, protrusion, .sph, queries."""

import numpy as np
import pytest
import trimesh

from fibrewrap.errors import InputError
from fibrewrap.mesh import rigid_transform, surface_distance
from fibrewrap.mesh.proximity import closest_point
from fibrewrap.spheretree import (
    SphereTree,
    build_tree,
    parents_enclose,
    query_overlaps,
    read_sph,
    refit,
    tree_quality,
    union_distance,
    write_sph,
)

SHAPES = {
    "cube": lambda: trimesh.creation.box(extents=(20.0, 20.0, 20.0)),
    "sphere": lambda: trimesh.creation.icosphere(subdivisions=2, radius=10.0),
    "capsule": lambda: trimesh.creation.capsule(height=30.0, radius=6.0, count=(8, 8)),
}
SMALL = {"branching": 4, "samples": 150, "cover_triangles": 4000}


@pytest.fixture(scope="module")
def trees():
    """Trees of 3 levels for every shape and builder, built once."""
    return {
        (shape, method): build_tree(SHAPES[shape](), method=method, levels=3, **SMALL)
        for shape in SHAPES
        for method in ("octree", "hubbard", "burst")
    }


def _quality(tree, mesh):
    return tree_quality(
        tree, mesh, samples=3000, seed=1, boundary_samples=4000, volume_samples=4000
    )


@pytest.mark.parametrize("method", ["octree", "hubbard", "burst"])
@pytest.mark.parametrize("shape", list(SHAPES))
def test_leaves_cover_surface_and_parents_enclose(trees, shape, method):
    tree, mesh = trees[shape, method], SHAPES[shape]()
    # independent dense surface samples, and every mesh vertex, lie in a leaf
    points = np.vstack([trimesh.sample.sample_surface(mesh, 20000, seed=7)[0], mesh.vertices])
    assert (union_distance(*tree.leaves, points) <= 1e-9).all()
    assert parents_enclose(tree).all()
    assert tree.level_sizes()[0] == 1
    children = tree.child_stop - tree.child_start
    assert children.max() <= tree.branching and (children[: tree.level_offsets[-2]] >= 1).all()


@pytest.mark.parametrize("method", ["octree", "hubbard", "burst"])
def test_protrusion_shrinks_as_levels_grow(trees, method):
    mesh = SHAPES["capsule"]()
    quality = _quality(trees["capsule", method], mesh)
    prot = [q.protrusion_max for q in quality.levels]
    assert prot[-1] < prot[0] and prot[-1] <= prot[1] + 1e-9
    assert all(q.coverage == 1.0 for q in quality.levels)
    # the root of a refitted tree holds the whole capsule: volume ratio well above 1
    assert quality.levels[0].volume_ratio > 1.0


def test_quality_of_exact_sphere():
    # a tree whose leaves are exactly the analytic ball: no protrusion beyond facet error
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    level = (np.zeros((1, 3)), np.array([10.0]), np.zeros(1, dtype=int))
    tree = SphereTree.from_levels([level, level], branching=1)
    q = _quality(tree, mesh).levels[-1]
    sagitta = 10.0 - np.abs(surface_distance(mesh, np.zeros((1, 3))))[0]
    assert q.coverage == 1.0 and q.protrusion_max <= sagitta + 1e-6
    assert abs(q.volume_ratio - 4 / 3 * np.pi * 1000 / mesh.volume) < 4 * q.volume_ratio_error


def test_refit_encloses_children():
    rng = np.random.default_rng(0)
    leaves = (rng.normal(size=(12, 3)), rng.uniform(0.1, 1, 12), np.repeat(np.arange(3), 4))
    mid = (np.zeros((3, 3)), np.ones(3), np.zeros(3, dtype=int))
    root = (np.zeros((1, 3)), np.ones(1), np.zeros(1, dtype=int))
    tree = refit(SphereTree.from_levels([root, mid, leaves], branching=4))
    assert parents_enclose(tree).all()
    # eqs. 15-16 at every inner node: X = mean of child centres, r = max(|x_i - X| + r_i)
    for node in range(tree.level_offsets[-2]):
        kids = slice(tree.child_start[node], tree.child_stop[node])
        X = tree.centers[kids].mean(axis=0)
        reach = np.linalg.norm(tree.centers[kids] - X, axis=1) + tree.radii[kids]
        assert np.allclose(tree.centers[node], X) and np.isclose(tree.radii[node], reach.max())
    # the leaves are untouched and sit under the parents they were given
    assert np.allclose(np.sort(tree.leaves[1]), np.sort(leaves[1]))


def test_sph_round_trip_and_recenter(trees, tmp_path):
    tree = trees["capsule", "burst"]
    path = tmp_path / "t.sph"
    write_sph(path, tree)
    header = path.read_text().splitlines()[0]
    assert header == f"{tree.levels} {tree.branching}"
    back = read_sph(path)
    for name in ("centers", "radii", "level_offsets", "parent", "child_start", "child_stop"):
        assert np.array_equal(getattr(back, name), getattr(tree, name)), name
    shifted = read_sph(path, recenter=[1.0, 2.0, 3.0])
    assert np.allclose(shifted.centers, tree.centers + [1, 2, 3])


def test_sph_unused_nodes_and_bad_files(tmp_path):
    # 3 levels, branching 2: root, one used child (node 1), node 2 unused
    path = tmp_path / "toolkit.sph"
    path.write_text(
        "3 2\n0 0 0 5 1\n1 0 0 2 1\n0 0 0 0 0\n1 0 0 1 1\n2 0 0 1 1\n0 0 0 -1\n0 0 0 0\n"
    )
    tree = read_sph(path)
    assert tree.level_sizes() == [1, 1, 2]
    bad = tmp_path / "bad.sph"
    bad.write_text("3 2\n0 0 0 1\n")
    with pytest.raises(InputError, match="bad.sph: expected 7 nodes"):
        read_sph(bad)
    bad.write_text("x y\n")
    with pytest.raises(InputError, match="line 1"):
        read_sph(bad)


@pytest.mark.parametrize("method", ["tree", "kdtree"])
def test_query_equals_brute_force(trees, method):
    tree = trees["capsule", "burst"]
    rng = np.random.default_rng(3)
    centers = rng.uniform(-12, 12, (400, 3)) * [1, 1, 2]
    radii = rng.uniform(0.0, 2.0, 400)
    for margin in (0.0, 0.7):
        pairs = query_overlaps(tree, centers, radii, margin=margin, method=method)
        lc, lr = tree.leaves
        gap = np.linalg.norm(centers[:, None] - lc[None], axis=2) - radii[:, None] - lr[None]
        brute = np.argwhere(gap <= margin)
        assert len(brute) > 0 and np.array_equal(pairs, brute)


def test_transformed_moves_centres(trees):
    tree = trees["cube", "octree"]
    R = trimesh.transformations.rotation_matrix(0.4, [0, 0, 1])[:3, :3]
    moved = tree.transformed(rigid_transform(R, np.array([5.0, 0.0, 0.0])))
    assert np.allclose(moved.centers, tree.centers @ R.T + [5, 0, 0])
    assert np.array_equal(moved.radii, tree.radii)


def test_deterministic_for_a_seed():
    mesh = SHAPES["capsule"]()
    a = build_tree(mesh, "burst", levels=2, seed=3, **SMALL)
    b = build_tree(mesh, "burst", levels=2, seed=3, **SMALL)
    assert np.array_equal(a.centers, b.centers) and np.array_equal(a.radii, b.radii)


def test_bad_method_is_input_error():
    with pytest.raises(InputError, match="method"):
        build_tree(SHAPES["cube"](), method="voxel")


def test_fine_triangles_tile_the_surface_with_short_edges():
    from fibrewrap.spheretree.cover import fine_triangles

    # a long sliver-like box: longest-edge bisection gives short edges, same area, same
    # orientation (the area-weighted normals sum to zero for a closed surface)
    mesh = trimesh.creation.box(extents=(40.0, 2.0, 1.0))
    tiles = fine_triangles(mesh, 2000)
    edge = np.sqrt(4.0 * mesh.area / (np.sqrt(3.0) * 2000))
    assert np.linalg.norm(np.roll(tiles, -1, axis=1) - tiles, axis=2).max() <= edge
    cross = np.cross(tiles[:, 1] - tiles[:, 0], tiles[:, 2] - tiles[:, 0])
    assert np.isclose(0.5 * np.linalg.norm(cross, axis=1).sum(), mesh.area)
    assert np.allclose(cross.sum(axis=0), 0.0, atol=1e-9)
    # each small triangle lies in the plane of, and faces the same way as, a mesh face
    _, dist, face = closest_point(mesh, tiles.mean(axis=1))
    assert dist.max() < 1e-9
    assert (np.einsum("ij,ij->i", cross, mesh.face_normals[face]) > 0).all()


def test_select_leaves_holds_every_triangle_within_the_budget():
    from fibrewrap.spheretree.burst import select_leaves
    from fibrewrap.spheretree.cover import fine_triangles
    from fibrewrap.spheretree.medial import medial_spheres

    mesh = SHAPES["capsule"]()
    tiles = fine_triangles(mesh, 3000)
    points = np.unique(tiles.reshape(-1, 3), axis=0)
    medial = medial_spheres(mesh, points, samples=150, seed=0)
    best = np.unique(medial.best)
    c, d = medial.centers[best], medial.depth[best]
    errors = []
    for count in (40, 80):
        centers, radii, held = select_leaves(tiles, c, d, count, slack=0.05, bound=1.0)
        assert len(radii) <= count and held.all()
        # every small triangle inside one sphere: all three corners within its radius
        corner = np.linalg.norm(tiles[:, :, None, :] - centers[None, None], axis=3)
        assert (corner.max(axis=1) <= radii + 1e-9).any(axis=1).all()
        depth = surface_distance(mesh, centers)
        errors.append((radii - depth).max())
    # a larger budget makes a tighter cover
    assert errors[1] < errors[0]
    # a budget too small for the pairs it would need: None, the builder falls back
    assert select_leaves(tiles, c, d, 1, slack=0.05, bound=0.1) is None


def test_group_leaves_fits_the_branching():
    from fibrewrap.spheretree.tree import group_leaves

    rng = np.random.default_rng(0)
    for n in (1, 7, 60, 64):
        centers = rng.uniform(-10, 10, (n, 3)) * [5, 1, 1]
        radii = rng.uniform(0.5, 1.0, n)
        tree = refit(SphereTree.from_levels(group_leaves(centers, radii, 4, 4), 4))
        assert tree.levels == 4 and tree.level_sizes()[-1] == n
        leaf_c, leaf_r = tree.leaves
        # the same leaves, reordered
        order = np.lexsort(leaf_c.T)
        assert np.allclose(leaf_c[order], centers[np.lexsort(centers.T)])
        assert np.isclose(leaf_r.sum(), radii.sum())
        children = tree.child_stop - tree.child_start
        inner = children[: tree.level_offsets[-2]]
        assert inner.max() <= 4 and inner.min() >= 1 and parents_enclose(tree).all()
    with pytest.raises(ValueError, match="do not fit"):
        group_leaves(np.zeros((65, 3)), np.ones(65), 4, 4)


def test_quality_samples_the_boundary_until_the_estimates_settle():
    # a meshed cylinder covered by 16 spheres on its axis: from few boundary samples the
    # surface-to-boundary side of the Hausdorff distance reads far too large; the estimate
    # doubles its samples until it settles, and starting a hundred times higher agrees
    import fibrewrap.spheretree.quality as quality

    cyl = trimesh.creation.cylinder(radius=10.0, height=60.0, sections=64)
    z = np.linspace(-30.0, 30.0, 17)
    centers = np.c_[np.zeros(16), np.zeros(16), 0.5 * (z[1:] + z[:-1])]
    radii = np.full(16, np.hypot(10.0, 0.5 * (z[1] - z[0])) * 1.001)
    surface = cyl.sample(10000, seed=0)
    few = quality.level_quality(cyl, centers, radii, surface, 300)
    many = quality.level_quality(cyl, centers, radii, surface, 30000)
    assert few.coverage == 1.0 and few.boundary_samples > 300
    assert few.hausdorff == pytest.approx(many.hausdorff, rel=3 * quality.SETTLED)
    assert few.protrusion_max == pytest.approx(many.protrusion_max, rel=3 * quality.SETTLED)
    # the fixed count of before: the sparse estimate is far off
    cap = quality.MAX_BOUNDARY_SAMPLES
    try:
        quality.MAX_BOUNDARY_SAMPLES = 300
        fixed = quality.level_quality(cyl, centers, radii, surface, 300)
    finally:
        quality.MAX_BOUNDARY_SAMPLES = cap
    assert fixed.boundary_samples == 300
    assert abs(fixed.hausdorff - many.hausdorff) > 5 * quality.SETTLED * many.hausdorff
