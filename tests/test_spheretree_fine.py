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
