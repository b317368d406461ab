"""Sphere trees of meshes finer than the leaves: decimated working mesh, full-mesh coverage."""

import numpy as np
import pytest
import trimesh

import fibrewrap.spheretree.build as build
import fibrewrap.spheretree.cover as cover
from fibrewrap.errors import InputError
from fibrewrap.mesh import surface_distance
from fibrewrap.mesh.decimate import decimate
from fibrewrap.spheretree import (
    build_tree,
    exact_coverage,
    parents_enclose,
    tree_quality,
    union_distance,
)

SMALL = {"levels": 3, "branching": 4, "samples": 150, "cover_triangles": 4000}


def _fine_capsule(noise: float = 0.0) -> trimesh.Trimesh:
    """A capsule (r 6, height 30) of 7,168 triangles, its vertices moved by ``noise`` along
    their normals (smooth random bumps), closed and outward."""
    mesh = trimesh.creation.capsule(height=30.0, radius=6.0, count=(16, 16))
    for _ in range(2):
        mesh = trimesh.Trimesh(*trimesh.remesh.subdivide(mesh.vertices, mesh.faces))
    if noise:
        rng = np.random.default_rng(5)
        bump = rng.normal(size=len(mesh.vertices))
        for _ in range(2):  # smooth the bumps over the neighbours
            bump = np.array([bump[[i, *nb]].mean() for i, nb in enumerate(mesh.vertex_neighbors)])
        bump *= noise / bump.std()
        mesh = trimesh.Trimesh(mesh.vertices + bump[:, None] * mesh.vertex_normals, mesh.faces)
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


def test_decimate_keeps_the_shape_closed_and_outward():
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=10.0)  # 20,480 triangles
    coarse = decimate(mesh, 1000)
    assert 900 <= len(coarse.faces) <= 1000
    assert coarse.is_watertight and coarse.is_winding_consistent and coarse.volume > 0
    # within a small fraction of the radius of the original surface, both ways
    assert surface_distance(mesh, coarse.sample(5000, seed=0)).max() < 0.1
    assert surface_distance(coarse, mesh.sample(5000, seed=1)).max() < 0.1
    assert decimate(coarse, 5000) is coarse  # already coarse enough: itself
    with pytest.raises(ValueError):
        decimate(mesh, 3)


@pytest.mark.parametrize("noise", [0.0, 0.15])
def test_a_fine_mesh_built_from_a_decimated_copy_covers_the_full_mesh(noise, monkeypatch):
    mesh = _fine_capsule(noise)
    seen = []
    real = build.decimate
    monkeypatch.setattr(build, "decimate", lambda m, f: seen.append(f) or real(m, f))
    tree = build_tree(mesh, "burst", build_faces=800, **SMALL)
    assert seen == [800]  # the builder worked on a decimated copy
    # every small triangle of the full mesh inside one leaf (exact), every parent
    # enclosing its children, and dense samples of the full surface inside the leaves
    assert exact_coverage(tree, mesh, 4000) == 1.0
    assert parents_enclose(tree).all()
    dense, _ = trimesh.sample.sample_surface(mesh, 50000, seed=np.random.default_rng(2))
    assert (union_distance(*tree.leaves, dense) <= 1e-9).all()
    # about as tight as a tree built from the full mesh at the same budget
    direct = build_tree(mesh, "burst", build_faces=len(mesh.faces), **SMALL)
    q = tree_quality(tree, mesh, samples=5000, levels=[2]).levels[0]
    q_direct = tree_quality(direct, mesh, samples=5000, levels=[2]).levels[0]
    assert q.coverage == 1.0 and q.protrusion_max <= 1.2 * q_direct.protrusion_max


def test_exact_coverage_sees_a_shrunk_leaf():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    tree = build_tree(mesh, "burst", **SMALL)
    assert exact_coverage(tree, mesh, 4000) == 1.0
    leaf_start = tree.level_offsets[-2]
    tree.radii[leaf_start + np.argmax(tree.leaves[1])] *= 0.5
    assert exact_coverage(tree, mesh, 4000) < 1.0


def test_the_coverage_pass_in_small_runs_gives_the_same_radii(monkeypatch):
    rng = np.random.default_rng(0)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    tiles = cover.fine_triangles(mesh, 2000)
    centers = rng.uniform(-8, 8, (60, 3))
    radii = rng.uniform(1.0, 4.0, 60)
    depth = 10.0 - np.linalg.norm(centers, axis=1)
    whole = cover.cover_surface(centers, radii, depth, tiles)
    monkeypatch.setattr(cover, "COVER_PAIRS", 50)
    runs = cover.cover_surface(centers, radii, depth, tiles)
    assert np.array_equal(whole[0], runs[0]) and whole[1] == runs[1] > 0
    assert cover.inside_one_sphere(centers, runs[0], tiles).all()


def test_progress_names_every_stage_and_ends_full(monkeypatch):
    shown = []

    class Bar:
        def __init__(self, total, **kwargs):
            self.total, self.n = total, 0

        def set_postfix_str(self, text, refresh=True):
            shown.append(text)

        def update(self, n=1):
            self.n += n

        def close(self):
            shown.append((self.n, self.total))

    monkeypatch.setattr(build, "tqdm", Bar)
    build_tree(_fine_capsule(), "burst", build_faces=800, progress=True, **SMALL)
    assert shown[:-1] == ["decimate", "tiles", "medial axis", "leaves", "levels", "coverage",
                          "refit"]  # fmt: skip
    assert shown[-1] == (7, 7)
    shown.clear()
    build_tree(trimesh.creation.icosphere(subdivisions=2), "hubbard", progress=True, **SMALL)
    # no decimation of a coarse mesh; the top-down levels step the bar once a level
    assert shown[:-1] == ["tiles", "medial axis", "levels", "coverage", "refit"]
    assert shown[-1] == (4 + SMALL["levels"], 4 + SMALL["levels"])


@pytest.mark.parametrize(
    "bad",
    [{"build_faces": 3}, {"levels": 0}, {"levels": 2.5}, {"samples": 7}, {"cover_triangles": 0}],
)
def test_bad_tree_arguments_are_input_errors(bad):
    name = next(iter(bad))
    with pytest.raises(InputError, match=name):
        build_tree(trimesh.creation.icosphere(), **{**SMALL, **bad})


def test_the_cache_key_follows_the_builder_version(tmp_path, monkeypatch):
    from fibrewrap.scene.bodies import tree_cache_key
    from fibrewrap.scene.schema import BodySpec

    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere().export(path)
    spec = BodySpec(name="ball", mesh=path)
    key = tree_cache_key(spec, "mm")
    assert tree_cache_key(spec, "mm") == key
    monkeypatch.setattr(build, "BUILDER_VERSION", build.BUILDER_VERSION + 1)
    assert tree_cache_key(spec, "mm") != key


def test_voronoi_retries_with_other_qhull_options(monkeypatch):
    from scipy.spatial import QhullError, Voronoi

    import fibrewrap.spheretree.medial as medial

    tried = []

    def flaky(points, qhull_options):
        tried.append(qhull_options)
        if len(tried) == 1:
            raise QhullError("wide merge")
        return Voronoi(points, qhull_options=qhull_options)

    monkeypatch.setattr(medial, "Voronoi", flaky)
    points = np.random.default_rng(0).normal(size=(50, 3))
    vor = medial._voronoi(points)
    assert tried == list(medial.QHULL_OPTIONS[:2]) and len(vor.vertices) > 0


def _python_lazy_greedy(sphere, point, m, n, count):
    """The lazy greedy set cover as it was in Python (heapq), the compiled one's reference."""
    import heapq

    start = np.r_[0, np.cumsum(np.bincount(sphere, minlength=m))]
    if np.bincount(point, minlength=n).min() == 0:
        return None
    bare = np.ones(n, dtype=bool)
    heap = [(-int(start[j + 1] - start[j]), j) for j in range(m) if start[j + 1] > start[j]]
    heapq.heapify(heap)
    chosen, left = [], n
    while left:
        _, j = heapq.heappop(heap)
        mine = point[start[j] : start[j + 1]]
        gain = int(np.count_nonzero(bare[mine]))
        if gain == 0:
            continue
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, j))
            continue
        if len(chosen) == count:
            return None
        chosen.append(j)
        bare[mine] = False
        left -= gain
    return np.array(chosen, dtype=np.int64)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_greedy_cover_chooses_as_the_python_one(seed):
    from fibrewrap.spheretree.burst import _lazy_greedy_cover

    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(5, 300)), int(rng.integers(5, 2000))
    sizes = rng.integers(0, 40, m)
    sphere = np.repeat(np.arange(m), sizes)
    point = rng.integers(0, n, len(sphere))
    point[rng.permutation(len(point))[: min(n, len(point))]] = np.arange(min(n, len(point)))
    # each (set, element) pair once, sorted by set, as select_leaves makes them
    pairs = np.unique(np.column_stack([sphere, point]), axis=0)
    sphere, point = pairs[:, 0], pairs[:, 1]
    for count in (m, 3 * m // 4, m // 4, 1):
        want = _python_lazy_greedy(sphere, point, m, n, count)
        got = _lazy_greedy_cover(sphere, point, m, n, count)
        assert (want is None and got is None) or np.array_equal(want, got)
    if (got := _lazy_greedy_cover(sphere, point, m, n, m)) is not None:
        covered = np.zeros(n, dtype=bool)
        for j in got:
            covered[point[sphere == j]] = True
        assert covered.all()


def _area(t: np.ndarray) -> float:
    return float(np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())


def test_refining_the_hard_triangles_lowers_the_worst_error():
    """Where the candidates, not the budget, decide, finer tiles and spheres for them help."""
    from fibrewrap.spheretree.burst import refine_hard, select_leaves
    from fibrewrap.spheretree.medial import medial_spheres

    mesh = trimesh.creation.cone(radius=5.0, height=20.0, sections=32)  # a sharp apex and rim
    tiles = cover.fine_triangles(mesh, 300)  # large tiles: the budget does not bind
    points = np.unique(tiles.reshape(-1, 3), axis=0)
    medial = medial_spheres(mesh, points, samples=150, seed=0)
    best = np.unique(medial.best)
    c, d = medial.centers[best], medial.depth[best]
    slack = 5e-4 * float(np.linalg.norm(mesh.extents))
    first = select_leaves(tiles, c, d, 400, slack, 5.0)
    finer, again, hard = refine_hard(mesh, tiles, c, d, first, slack, 400, first.bound)

    def worst(leaves):
        return max(leaves.error, leaves.least[np.isfinite(leaves.least)].max() + slack)

    assert len(hard.radii) > 0 and len(finer) > len(tiles)
    assert worst(again) < 0.9 * worst(first)
    # the finer tiles tile the same surface, and every one held lies in one chosen leaf
    area = [_area(t) for t in (tiles, finer)]
    assert np.isclose(area[0], area[1])
    assert cover.inside_one_sphere(again.centers, again.radii + 1e-9, finer[again.held]).all()
    # the coverage pass's tiling, refined at the same balls, is as fine there
    redone = cover.refine_near(tiles, *hard)
    assert np.isclose(_area(redone), area[0])
    mid = redone.mean(axis=1)
    size = np.linalg.norm(redone - mid[:, None], axis=2).max(axis=1)
    gap = np.linalg.norm(mid[:, None] - hard.centres[None], axis=2)
    meets = gap <= size[:, None] + hard.radii[None]
    allowed = np.where(meets, hard.edges[None], np.inf).min(axis=1)
    assert (cover._longest(redone)[0] <= allowed + 1e-12).all()


def test_leaf_triangles_are_the_triangles_each_leaf_reaches():
    from fibrewrap.spheretree import leaf_triangles

    mesh = trimesh.creation.capsule(height=30.0, radius=6.0, count=(8, 8))
    tree = build_tree(mesh, "burst", **SMALL)
    start, faces = leaf_triangles(tree, mesh, margin=0.5)
    centers, radii = tree.leaves
    assert len(start) == len(radii) + 1 and start[-1] == len(faces)
    for i in range(len(radii)):  # against every triangle tried
        near = trimesh.triangles.closest_point(mesh.triangles, np.repeat(centers[i : i + 1],
                                               len(mesh.faces), 0))  # fmt: skip
        want = np.flatnonzero(np.linalg.norm(near - centers[i], axis=1) <= radii[i] + 0.5)
        assert np.array_equal(faces[start[i] : start[i + 1]], want)
    # the leaves cover the surface, so every triangle is reached by some leaf
    assert np.array_equal(np.unique(faces), np.arange(len(mesh.faces)))
    with pytest.raises(ValueError):
        leaf_triangles(tree, mesh, margin=-1.0)


def test_tighten_shrinks_overlapping_spheres_and_keeps_every_triangle_held():
    rng = np.random.default_rng(1)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    tiles = cover.fine_triangles(mesh, 2000)
    centers = rng.normal(size=(80, 3)) * 4.0
    depth = 10.0 - np.linalg.norm(centers, axis=1)
    radii, _ = cover.cover_surface(centers, rng.uniform(1.0, 6.0, 80), depth, tiles)
    assert cover.inside_one_sphere(centers, radii, tiles).all()
    tight = cover.tighten(centers, radii, depth, tiles)
    assert (tight <= radii).all() and (tight < radii - 0.1).sum() > 10 and (tight > 0).all()
    assert cover.inside_one_sphere(centers, tight, tiles).all()
    # the union sticks out of the sphere less than before
    q = [tree_quality_of(centers, r, mesh) for r in (radii, tight)]
    assert q[1] < q[0]


def tree_quality_of(centers, radii, mesh):
    from fibrewrap.spheretree.quality import level_quality

    surface, _ = trimesh.sample.sample_surface(mesh, 2000, seed=np.random.default_rng(0))
    return level_quality(mesh, centers, radii, surface, 4000, 2000).protrusion_max


def test_pseudo_normals_on_a_face_an_edge_and_a_corner():
    from fibrewrap.spheretree.medial import _pseudo_normals

    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    points = np.array([[1.0, 0.3, -0.2], [1.0, 1.0, 0.25], [1.0, 1.0, 1.0]])
    n = _pseudo_normals(box, points)
    assert np.allclose(n[0], [1, 0, 0])
    assert np.allclose(n[1], [2**-0.5, 2**-0.5, 0])  # the two faces' mean, whichever is closest
    assert (n[2] > 0.3).all() and np.isclose(np.linalg.norm(n[2]), 1.0)


def test_split_bare_halves_only_the_triangles_no_single_sphere_holds():
    # two overlapping spheres whose union holds a square, neither alone
    square = np.array([[[0, 0, 0], [2, 0, 0], [2, 2, 0]], [[0, 0, 0], [2, 2, 0], [0, 2, 0]]], float)
    centers = np.array([[0.5, 1.0, 0.0], [1.5, 1.0, 0.0]])
    radii = np.array([1.2, 1.2])
    assert not cover.inside_one_sphere(centers, radii, square).any()
    split, inside = cover.split_bare(centers, radii, square, rounds=6)
    assert inside.all()
    assert np.isclose(_area(split), _area(square))
    assert cover.inside_one_sphere(centers, radii, split).all()
    held, _ = cover.split_bare(centers, radii * 10, square)
    assert np.array_equal(held, square)  # held already: kept as it was
