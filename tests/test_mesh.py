"""Mesh loading, units, repair, components, winding number, transforms and Kabsch."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from fibrewrap.errors import InputError
from fibrewrap.mesh import (
    apply_transform,
    closest_point,
    contains,
    kabsch,
    load_mesh,
    rigid_transform,
    signed_distance,
    surface_distance,
    winding_number,
)
from reference_winding import brute_distance, brute_winding_number


def _save(mesh, tmp_path, name="m.stl"):
    path = tmp_path / name
    mesh.export(path)
    return path


def test_units_m_to_mm_scale_1000(tmp_path):
    box = trimesh.creation.box(extents=(0.01, 0.02, 0.03))
    mesh, report = load_mesh(_save(box, tmp_path), mesh_units="m", units="mm")
    assert np.allclose(mesh.extents, [10, 20, 30])
    assert np.isclose(mesh.volume, 6000.0)
    assert report.startswith("m.stl:")


def test_component_selection_two_boxes(tmp_path):
    big = trimesh.creation.box(extents=(2, 2, 2))
    small = trimesh.creation.box(extents=(1, 1, 1))
    small.apply_translation((5, 0, 0))
    path = _save(trimesh.util.concatenate([small, big]), tmp_path)
    first, _ = load_mesh(path, mesh_units="mm", units="mm", component=0)
    second, report = load_mesh(path, mesh_units="mm", units="mm", component=1)
    assert np.isclose(first.volume, 8.0) and np.isclose(second.volume, 1.0)
    assert "component 1 of 2" in report
    with pytest.raises(InputError, match="component"):
        load_mesh(path, mesh_units="mm", units="mm", component=2)


def test_hole_is_filled_and_reported(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[1:], process=False)
    assert not open_mesh.is_watertight
    mesh, report = load_mesh(_save(open_mesh, tmp_path), mesh_units="mm", units="mm")
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert "filled 1 hole" in report
    assert np.isclose(mesh.volume, sphere.volume, rtol=1e-6)  # STL stores float32


def test_duplicate_faces_and_inverted_normals_repaired(tmp_path):
    box = trimesh.creation.box()
    faces = np.vstack([box.faces[:, ::-1], box.faces[:2]])  # inside out, two duplicates
    bad = trimesh.Trimesh(box.vertices, faces, process=False)
    mesh, report = load_mesh(_save(bad, tmp_path, "bad.ply"), mesh_units="mm", units="mm")
    assert "removed 2 duplicate faces" in report and "fixed normals" in report
    assert np.isclose(mesh.volume, 1.0)


def test_open_sheet_is_refused_with_clear_message(tmp_path):
    # a flat 4 x 4 grid of squares: repair closes its rim, but it still has no volume
    x, y = np.meshgrid(np.arange(5.0), np.arange(5.0))
    vertices = np.column_stack([x.ravel(), y.ravel(), np.zeros(25)])
    quads = [
        (5 * j + i, 5 * j + i + 1, 5 * j + i + 6, 5 * j + i + 5) for j in range(4) for i in range(4)
    ]
    faces = [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))]
    sheet = trimesh.Trimesh(vertices, faces, process=False)
    path = _save(sheet, tmp_path, "sheet.stl")
    with pytest.raises(InputError, match=r"sheet\.stl: .*volume"):
        load_mesh(path, mesh_units="mm", units="mm")


def test_unreadable_and_missing_files(tmp_path):
    bad = tmp_path / "junk.stl"
    bad.write_bytes(b"\x00\x01garbage")
    with pytest.raises(InputError, match="junk.stl"):
        load_mesh(bad)
    with pytest.raises(InputError, match="no such mesh file"):
        load_mesh(tmp_path / "missing.stl")
    with pytest.raises(InputError, match="units"):
        load_mesh(bad, units="inch")


def test_winding_number_inside_outside_and_across_a_hole():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    inside = np.array([[0, 0, 0], [0.5, 0.2, -0.3]])
    outside = np.array([[2, 0, 0], [0, -1.5, 0.5]])
    assert np.allclose(winding_number(sphere, inside), 1.0, atol=1e-2)
    assert np.allclose(winding_number(sphere, outside), 0.0, atol=1e-2)
    # a missing triangle barely changes the value away from the hole
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[1:], process=False)
    assert contains(holed, inside).all() and not contains(holed, outside).any()


def _tibia(subdivisions: int) -> trimesh.Trimesh:
    """The myo-sim tibia (mm), midpoint-subdivided ``subdivisions`` times."""
    myo_sim = pytest.importorskip("myo_sim")
    mesh, _ = load_mesh(Path(myo_sim.__file__).parent / "models" / "meshes" / "l_tibia.stl")
    for _ in range(subdivisions):
        mesh = trimesh.Trimesh(*trimesh.remesh.subdivide(mesh.vertices, mesh.faces), process=False)
    return mesh


def _holed(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` with a patch of faces around face 0 (about 1 % of them) taken out."""
    c = mesh.triangles_center
    patch = np.argsort(np.linalg.norm(c - c[0], axis=1))[: max(2, len(c) // 100)]
    keep = np.ones(len(c), dtype=bool)
    keep[patch] = False
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


@pytest.mark.parametrize("which", ["capsule", "tibia", "tibia x2", "holed tibia x1"])
def test_fast_winding_number_and_distance_agree_with_brute_force(which):
    """The hierarchical inside test and distances (libigl) against the O(n f) reference."""
    mesh = {
        "capsule": lambda: trimesh.creation.capsule(height=2.0, radius=0.5, count=(8, 8)),
        "tibia": lambda: _tibia(0),
        "tibia x2": lambda: _tibia(2),
        "holed tibia x1": lambda: _holed(_tibia(1)),
    }[which]()
    rng = np.random.default_rng(3)
    lo, hi = mesh.bounds
    diag = float(np.linalg.norm(hi - lo))
    # points all over the box and points just off the surface, on both sides
    near, face = trimesh.sample.sample_surface(mesh, 800, seed=rng)
    step = rng.choice([-1.0, 1.0], len(near)) * rng.uniform(1e-3, 2e-2, len(near)) * diag
    off = near + step[:, None] * mesh.face_normals[face]
    points = np.vstack([rng.uniform(lo - 0.1 * diag, hi + 0.1 * diag, (800, 3)), off])
    w, ref = winding_number(mesh, points), brute_winding_number(mesh, points)
    assert np.abs(w - ref).max() < 0.02
    # the inside test agrees wherever the exact value is clear of the threshold
    clear = np.abs(ref - 0.5) > 0.05
    assert clear.mean() > 0.9
    assert np.array_equal(contains(mesh, points)[clear], ref[clear] >= 0.5)
    sd = signed_distance(mesh, points)
    exact = brute_distance(mesh, points[::10])
    assert np.allclose(np.abs(sd[::10]), exact, rtol=1e-9, atol=1e-9 * diag)
    assert np.array_equal((sd < 0)[clear], ref[clear] >= 0.5)


def test_closest_point_matches_brute_force():
    mesh = trimesh.creation.capsule(height=2.0, radius=0.5, count=(8, 8))
    points = np.random.default_rng(1).uniform(-2, 2, (50, 3))
    closest, distance, face = closest_point(mesh, points)
    assert np.allclose(distance, brute_distance(mesh, points))
    assert np.allclose(np.linalg.norm(closest - points, axis=1), distance)
    # the closest point lies on the face reported
    on_face = trimesh.triangles.closest_point(mesh.triangles[face], points)
    assert np.allclose(on_face, closest)


def test_orient_faces_undoes_random_flips_and_counts_them():
    from fibrewrap.mesh.repair import orient_faces

    sphere = trimesh.creation.icosphere(subdivisions=3)
    faces = np.array(sphere.faces)
    flip = np.random.default_rng(4).random(len(faces)) < 0.3
    flip[0] = False  # the patch keeps the winding of its first face
    faces[flip] = faces[flip, ::-1]
    fixed, flipped = orient_faces(faces)
    assert flipped == int(flip.sum())
    assert np.array_equal(fixed, sphere.faces)


def test_mesh_index_follows_a_moved_mesh():
    """The cached hierarchy is rebuilt once the mesh's vertices change."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    assert contains(mesh, [[0.0, 0.0, 0.0]])[0]
    mesh.apply_translation([5.0, 0.0, 0.0])
    assert not contains(mesh, [[0.0, 0.0, 0.0]])[0]
    assert np.isclose(surface_distance(mesh, [[5.0, 0.0, 0.0]])[0], 1.0, atol=0.05)


def test_kabsch_recovers_known_transform():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(20, 3))
    R = Rotation.from_rotvec([0.3, -1.2, 0.7]).as_matrix()
    T = rigid_transform(R, np.array([10.0, -2.0, 3.0]))
    Q = apply_transform(T, P) + rng.normal(scale=1e-9, size=P.shape)
    found = kabsch(P, Q)
    assert np.allclose(found, T, atol=1e-7)
    # a mirrored target still yields a proper rotation
    mirrored = kabsch(P, P * np.array([1, 1, -1]))
    assert np.isclose(np.linalg.det(mirrored[:3, :3]), 1.0)


def test_transform_shape_checks():
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        apply_transform(np.eye(3), np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        kabsch(np.zeros((2, 3)), np.zeros((2, 3)))


def test_opensim_vtp_geometry_loads(tmp_path):
    """An OpenSim-style .vtp (ASCII VTK XML PolyData, quads) loads as the same closed box."""
    vtk_np = pytest.importorskip("vtkmodules.util.numpy_support")
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    # a 0.02 x 0.01 x 0.01 m box with quad faces, as OpenSim's geometry files often are
    corners = np.array([[x, y, z] for x in (0, 0.02) for y in (0, 0.01) for z in (0, 0.01)])
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    points = vtkPoints()
    points.SetData(vtk_np.numpy_to_vtk(corners))
    cells = vtkCellArray()
    for q in quads:
        cells.InsertNextCell(4, q)
    poly = vtkPolyData()
    poly.SetPoints(points)
    poly.SetPolys(cells)
    path = tmp_path / "box.vtp"
    writer = vtkXMLPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(poly)
    writer.SetDataModeToAscii()
    writer.Write()
    mesh, report = load_mesh(path, mesh_units="m", units="mm")
    assert len(mesh.faces) == 12 and mesh.is_watertight
    assert mesh.volume == pytest.approx(20 * 10 * 10)
    assert "box.vtp" in report


@pytest.mark.parametrize("shape", ["ball", "torus", "open bowl"])
def test_contains_skips_the_points_outside_the_hull_without_changing_the_answer(shape):
    # fibrewrap.mesh.winding.contains sums the winding number only inside the convex hull of
    # the vertices; the answer is that of the winding number everywhere, for a convex, a
    # concave (the torus's hole is in its hull) and an open surface
    from fibrewrap.mesh.index import mesh_index
    from fibrewrap.mesh.winding import INSIDE, contains, winding_number

    if shape == "ball":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    elif shape == "torus":
        mesh = trimesh.creation.torus(major_radius=4.0, minor_radius=1.5)
    else:
        ball = trimesh.creation.icosphere(subdivisions=3, radius=3.0)
        mesh = trimesh.Trimesh(ball.vertices, ball.faces[ball.triangles_center[:, 2] < 0.5])
    rng = np.random.default_rng(4)
    points = rng.uniform(-7.0, 7.0, size=(4000, 3))
    want = winding_number(mesh, points) >= INSIDE
    np.testing.assert_array_equal(contains(mesh, points), want)
    hull = mesh_index(mesh).hull
    outside = np.any(points @ hull[:, :3].T + hull[:, 3] > 1e-9, axis=1)
    assert outside.sum() > 1000 and want.sum() > 100  # both parts of the test are exercised
    assert not want[outside].any()
