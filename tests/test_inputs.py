"""Every bad input is refused up front: one line FILE: FIELD: expected ..., got ..., exit
code 2, no traceback, nothing written to --out (run in-process through fibrewrap.cli.main)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from fibrewrap.errors import InputError
from fibrewrap.scene.schema import load_scene
from inputs_helpers import MOTION, TINY, assert_refused, run_cli


def scene_file(tmp_path: Path, text: str, motion: str | bytes | None = None) -> Path:
    path = tmp_path / "scene.toml"
    if motion is not None:
        text += '\n[motion]\nfile = "motion.csv"\n'
        data = motion if isinstance(motion, bytes) else motion.encode()
        (tmp_path / "motion.csv").write_bytes(data)
    path.write_text(text)
    return path


def refused(tmp_path, text, *fields, motion=None) -> str:
    """Run the scene; assert it is refused by a line naming the bad file and ``fields``."""
    scene = scene_file(tmp_path, text, motion)
    out = tmp_path / "out"
    code, _, err = run_cli(scene, out)
    bad_file = tmp_path / "motion.csv" if "motion.csv" in fields else scene
    return assert_refused(code, err, out, f"{bad_file}: ", *fields)


def test_the_tiny_scene_runs(tmp_path):
    code, _, err = run_cli(scene_file(tmp_path, TINY, MOTION), tmp_path / "out")
    assert code == 0, err
    assert (tmp_path / "out" / "result.json").is_file()


# ---- attachment points inside another bone, over the motion's steps ----------------------

BONE = TINY.replace(
    "sphere = { center = [0.0, 0.0, 0.0], radius = 3.0 }",
    'mesh = "bone.stl"\ntree = { method = "octree", levels = 2 }',
)


def test_attachment_inside_another_bone_at_a_step(tmp_path):
    # the bone (a ball of radius 3 at the origin) moves onto the insertion (6, 36, 0) at step 2
    trimesh.creation.icosphere(subdivisions=2, radius=3.0).export(tmp_path / "bone.stl")
    motion = MOTION + "2,ball,5.5,36,0,0,0,0\n"
    line = refused(tmp_path, BONE, "fibre[0].insertion.point", "'ball'", "step 2", motion=motion)
    assert "no feasible start" not in line and "obstacle sphere" not in line


def test_attachment_inside_an_exact_sphere(tmp_path):
    text = TINY.replace("radius = 3.0 }", "radius = 40.0 }")  # the ball swallows the origin
    refused(tmp_path, text, "fibre[0].origin.point", "inside body 'ball'")


# ---- numbers out of range ----------------------------------------------------------------


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("radius = 0.5", "radius = 1e300", "fibre[0].radius"),
        ("radius = 3.0 }", "radius = 1e300 }", "body[0].sphere.radius"),
        ("B = 10.0", "B = 1e300", "fibre[0].material.B"),
        ("[-6.0, 36.0, 0.0]", "[-6.0, 1e300, 0.0]", "fibre[0].origin.point[1]"),
        (
            'law = "funk", A = 1.0, B = 10.0',
            'law = "polynomial", coefficients = [1.0, -1.0]',
            "fibre[0].material.coefficients",
        ),  # fmt: skip
        (
            'law = "funk", A = 1.0, B = 10.0',
            'law = "polynomial", coefficients = [0.0]',
            "fibre[0].material.coefficients",
        ),  # fmt: skip
        (
            'law = "funk", A = 1.0, B = 10.0',
            'law = "polynomial", coefficients = [-1.0, 0.0, 5.0]',
            "fibre[0].material.coefficients",
        ),  # fmt: skip
        (
            'law = "funk", A = 1.0, B = 10.0',
            'law = "spline", x = [0.5, 2.0], y = [0.1, 1.0], force_scale = 10.0',
            "fibre[0].material.y",
        ),  # fmt: skip
        (
            'law = "funk", A = 1.0, B = 10.0',
            'law = "spline", x = [1.0, 0.5], y = [0.0, 1.0], force_scale = 10.0',
            "fibre[0].material.x[1]",
        ),  # fmt: skip
        (
            'law = "funk", A = 1.0, B = 10.0',
            'law = "spline", x = [1.0, 2.0], y = [0.0, 1.0], force_scale = 10.0, degree = 2',
            "fibre[0].material.degree",
        ),  # fmt: skip
        ("[solver]", "[solver]", "solver"),  # placeholder, replaced below
    ][:-1],
)
def test_out_of_range_numbers(tmp_path, old, new, field):
    assert old in TINY
    line = refused(tmp_path, TINY.replace(old, new), field)
    assert "expected" in line and "got" in line


def test_funk_b_message_states_the_bound(tmp_path):
    line = refused(tmp_path, TINY.replace("B = 10.0", "B = 1e300"), "fibre[0].material.B")
    assert line.endswith("fibre[0].material.B: expected a number >= 1e-06 and <= 1000, got 1e+300")


def test_a_polynomial_that_stiffens_is_accepted(tmp_path):
    text = TINY.replace(
        'law = "funk", A = 1.0, B = 10.0', 'law = "polynomial", coefficients = [1.0, -1.0, 1.0]'
    )
    assert load_scene(scene_file(tmp_path, text)).fibres[0].material.coefficients == (
        1.0,
        -1.0,
        1.0,
    )


def test_a_spline_law_is_read_and_solved(tmp_path):
    """OpenSim's default Ligament curve as a spline law: read, run, and tension-only."""
    spline = (
        'law = "spline", x = [-5.0, 0.998, 0.999, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.601, '
        "1.602, 5.0], y = [0.0, 0.0, 0.0, 0.0, 0.035, 0.12, 0.26, 0.55, 1.17, 2.0, 2.0, 2.0, "
        "2.0], force_scale = 300.0"
    )
    text = TINY.replace('law = "funk", A = 1.0, B = 10.0', spline)
    material = load_scene(scene_file(tmp_path, text)).fibres[0].material
    assert material.x[3] == 1.0 and material.force_scale == 300.0 and material.degree == 3
    assert material.force(-0.01) == 0.0 and material.force(0.05) > 0.0
    code, _, err = run_cli(scene_file(tmp_path, text, MOTION), tmp_path / "out")
    assert code == 0, err
    (tmp_path / "bad").mkdir()
    bad = text.replace("force_scale = 300.0", "force_scale = 300.0, tension_only = false")
    line = refused(tmp_path / "bad", bad, "fibre[0].material.tension_only")
    assert "no such field for law = 'spline'" in line


def test_rotation_of_1e308_in_a_motion_row(tmp_path):
    motion = MOTION.replace("0,0.5,0,0,0,0.1", "0,0.5,0,1e308,0,0")
    refused(tmp_path, TINY, "motion.csv", "line 3", "rx", motion=motion)


# ---- coincident attachments: absolute tolerance in the scene's unit -----------------------


def test_origin_and_insertion_on_two_bodies_at_one_world_point(tmp_path):
    # base's point (0, 40, 0) is the world point (0, 0, 0)... on the ball's surface? no: the
    # ball is moved away; both ends land on the world point (10, 0, 0)
    text = TINY.replace(
        'insertion = { body = "base", point = [6.0, 36.0, 0.0] }',
        'insertion = { body = "ball", point = [10.0, 0.0, 0.0] }',
    ).replace("point = [-6.0, 36.0, 0.0]", "point = [10.0, 40.0, 0.0]")
    text = text.replace(
        '[[body]]\nname = "base"',
        '[[body]]\nname = "base"\nplacement = { translation = [0.0, -40.0, 0.0] }',
    )
    line = refused(tmp_path, text, "fibre[0].insertion.point", "step 0")
    assert "coincide" not in line or "expected" in line


def test_points_3_um_apart_at_y_minus_400_mm_are_two_points(tmp_path):
    # a relative tolerance (1e-5 of 400 mm = 4 um) took these for one point
    text = TINY.replace("[-6.0, 36.0, 0.0]", "[0.0, -400.0, 0.0]").replace(
        "[6.0, 36.0, 0.0]", "[0.0, -400.003, 0.0]"
    )
    scene = load_scene(scene_file(tmp_path, text))
    assert scene.fibres[0].insertion_point[1] == -400.003
    # and 1 nm (the absolute tolerance in mm is 1e-6) is one point
    with pytest.raises(InputError, match=r"fibre\[0\]\.insertion\.point"):
        load_scene(scene_file(tmp_path, text.replace("-400.003", "-400.0000001")))


def test_same_point_on_the_same_body_is_refused(tmp_path):
    text = TINY.replace("[6.0, 36.0, 0.0]", "[-6.0, 36.0, 0.0]")
    refused(tmp_path, text, "fibre[0].insertion.point")


# ---- tree parameters and sizes -------------------------------------------------------------

MESHED = TINY.replace(
    "sphere = { center = [0.0, 0.0, 0.0], radius = 3.0 }", 'mesh = "bone.stl"\ntree = { TREE }'
)


@pytest.mark.parametrize(
    "tree,field",
    [
        ("samples = 1", "body[0].tree.samples"),
        ("levels = 0", "body[0].tree.levels"),
        ("branching = 0", "body[0].tree.branching"),
        ("seed = -1", "body[0].tree.seed"),
        ("levels = 2.5", "body[0].tree.levels"),
        ('method = "voxel"', "body[0].tree.method"),
    ],
)
def test_tree_parameters_out_of_range(tmp_path, tree, field):
    trimesh.creation.icosphere(subdivisions=1, radius=3.0).export(tmp_path / "bone.stl")
    refused(tmp_path, MESHED.replace("TREE", tree), field)


def test_sizes_that_cannot_fit_in_memory(tmp_path):
    trimesh.creation.icosphere(subdivisions=1, radius=3.0).export(tmp_path / "bone.stl")
    line = refused(tmp_path, MESHED.replace("TREE", "levels = 40"), "body[0].tree", "needs ~")
    assert "GB" in line or "TB" in line or "PB" in line or "EB" in line
    refused(tmp_path, TINY.replace("spheres = 6", "spheres = 1_000_000_000"),
            "fibre[0].spheres", "needs ~")  # fmt: skip
    motion = MOTION + "1000000000000,ball,0,0,0,0,0,0\n"
    refused(tmp_path, TINY, "motion.csv", "line 4: step", "needs ~", motion=motion)


# ---- .sph files ----------------------------------------------------------------------------

SPH_SCENE = TINY.replace(
    "sphere = { center = [0.0, 0.0, 0.0], radius = 3.0 }", 'spheres = "tree.sph"'
)
GOOD_SPH = "2 2\n0 0 0 3\n1 0 0 2\n-1 0 0 2\n"


@pytest.mark.parametrize(
    "label,content",
    [
        ("garbage", b"\x89PNG\r\n\x1a\n\x00\x00garbage"),
        ("words", b"levels branching\nsome words here\n"),
        ("empty", b""),
        ("nan", b"2 2\n0 0 0 3\nnan 0 0 2\n-1 0 0 2\n"),
        ("too short", b"2 2\n0 0 0 3\n1 0 0 2\n"),
        ("three columns", b"2 2\n0 0 0 3\n1 0 0\n-1 0 0 2\n"),
        ("root radius 0", b"2 2\n0 0 0 0\n1 0 0 2\n-1 0 0 2\n"),
        ("negative levels", b"-2 2\n0 0 0 3\n"),
        ("huge radius", b"2 2\n0 0 0 1e300\n1 0 0 2\n-1 0 0 2\n"),
        ("announces 1e8 spheres", b"2 100000000\n0 0 0 3\n"),
        ("announces 1e8 levels", b"100000000 2\n0 0 0 3\n"),
        ("announces 1e8 levels of one", b"100000000 1\n0 0 0 3\n"),
    ],
)
def test_malformed_sph_refused_in_under_a_second(tmp_path, label, content):
    (tmp_path / "tree.sph").write_bytes(content)
    t0 = time.perf_counter()
    refused(tmp_path, SPH_SCENE, "body[0].spheres", "tree.sph")
    assert time.perf_counter() - t0 < 1.0


def test_good_sph_runs(tmp_path):
    (tmp_path / "tree.sph").write_text(GOOD_SPH)
    code, _, err = run_cli(scene_file(tmp_path, SPH_SCENE), tmp_path / "out")
    assert code in (0, 1), err


# ---- motion files: encodings and strict numbers ---------------------------------------------


@pytest.mark.parametrize(
    "label,data,fields",
    [
        ("binary", b"\x00\x01\x02\x03" * 20, ("motion.csv", "binary")),
        (
            "latin-1",
            MOTION.replace("step,body", "# d\xe9placement\nstep,body").encode("latin-1"),
            ("motion.csv", "UTF-8"),
        ),  # fmt: skip
        (
            "1_0 as a step",
            (MOTION + "1_0,ball,0,0,0,0,0,0\n").encode(),
            ("motion.csv", "line 4: step", "'1_0'"),
        ),
        (
            "1_0 as a number",
            MOTION.replace("0,0.5", "0,0_5").encode(),
            ("motion.csv", "line 3: ty", "'0_5'"),
        ),
        ("nan", MOTION.replace("0,0.5", "0,nan").encode(), ("motion.csv", "line 3: ty", "'nan'")),
    ],
)
def test_bad_motion_files(tmp_path, label, data, fields):
    refused(tmp_path, TINY, *fields, motion=data)


def test_a_side_that_is_neither_left_nor_right_is_refused(tmp_path):
    line = refused(tmp_path, 'side = "up"\n' + TINY, "side", "'left', 'right'", "'up'")
    assert line.count("expected") == 1


# ---- the motion's coordinate: a table of values, or a name for the file's last column ------

COLUMN = "step,body,tx,ty,tz,rx,ry,rz,drawer\n0,ball,0,0,0,0,0,0,0\n1,ball,0,0.5,0,0,0,0.1,0.5\n"
"""MOTION with a coordinate column (named drawer by the header)."""


@pytest.mark.parametrize(
    "lines,motion,fields",
    [
        ("coordinate = 3", COLUMN, ("motion.coordinate", "a name (string) or a table", "got 3")),
        ('coordinate = { name = "x", values = [0, 1] }', COLUMN,
         ("motion.coordinate", "not a table of values as well")),
        ('coordinate = { name = "x", values = [0, 1] }\nunit = "mm"', MOTION,
         ("motion.unit", "put it in the table", "'mm'")),
        ('coordinate = { name = "x", values = [0] }', MOTION,
         ("motion.coordinate.values", "a list of 2 numbers", "got 1 values")),
        ('coordinate = { name = "x", values = [0, nan] }', MOTION,
         ("motion.coordinate.values[1]", "a finite number", "nan")),
        ('coordinate = { name = "x", values = [0, 1e13] }', MOTION,
         ("motion.coordinate.values[1]", "<= 1e+12")),
        ('coordinate = { name = "x", values = [0, "1"] }', MOTION,
         ("motion.coordinate.values[1]", "a number", "'1'")),
        ('coordinate = { name = "x", values = 1 }', MOTION,
         ("motion.coordinate.values", "a list of 2 numbers")),
        ('coordinate = { name = "", values = [0, 1] }', MOTION,
         ("motion.coordinate.name", "1 to 80 printable characters")),
        ("coordinate = { values = [0, 1] }", MOTION, ("motion.coordinate.name", "required")),
        ('coordinate = { name = "x", values = [0, 1], at = 1 }', MOTION, ("motion.coordinate.at",)),
        ('coordinate = "x"', MOTION, ("motion.coordinate", "a coordinate column in", "'x'")),
        ('unit = "mm"', MOTION, ("motion.unit", "a coordinate column in", "'mm'")),
        ('coordinate = "a\\tb"', COLUMN, ("motion.coordinate", "1 to 80 printable characters")),
        (f'unit = "{"m" * 81}"', COLUMN, ("motion.unit", "at most 80 printable characters")),
        ("unit = 1", COLUMN, ("motion.unit", "a string", "got 1")),
    ],
)  # fmt: skip
def test_bad_motion_coordinates(tmp_path, lines, motion, fields):
    (tmp_path / "motion.csv").write_text(motion)
    scene = tmp_path / "scene.toml"
    scene.write_text(TINY + '\n[motion]\nfile = "motion.csv"\n' + lines + "\n")
    code, _, err = run_cli(scene, tmp_path / "out")
    assert_refused(code, err, tmp_path / "out", f"{scene}: ", *fields)


@pytest.mark.parametrize(
    "data,fields",
    [
        (COLUMN.replace("0.1,0.5", "0.1,inf"), ("line 3: coordinate", "'inf'")),
        (COLUMN.replace("0.1,0.5", "0.1,1e13"), ("line 3: coordinate", "<= 1e+12")),
        (COLUMN.replace("0.1,0.5", "0.1"), ("line 3", "coordinate column on every row or none")),
        (COLUMN + "0,base,0,0,0,0,0,0,1\n1,base,0,0,0,0,0,0,0.5\n",
         ("line 4: coordinate", "same value on every row of step 0")),
        (COLUMN.replace("rz,drawer", "rz,draw\ter"), ("line 1", "at most 80 printable")),
    ],
)  # fmt: skip
def test_bad_coordinate_columns(tmp_path, data, fields):
    refused(tmp_path, TINY, "motion.csv", *fields, motion=data)


def test_a_coordinate_column_alone_is_named_by_its_header(tmp_path):
    scene = load_scene(scene_file(tmp_path, TINY, COLUMN))
    assert (scene.coordinate.name, scene.coordinate.unit) == ("drawer", "")
    np.testing.assert_array_equal(scene.coordinate.values, [0.0, 0.5])
    headless = load_scene(scene_file(tmp_path, TINY, COLUMN.split("\n", 1)[1]))
    assert headless.coordinate.name == "coordinate"
    assert load_scene(scene_file(tmp_path, TINY, MOTION)).coordinate is None


def test_motion_with_a_utf8_byte_order_mark_is_accepted(tmp_path):
    scene = scene_file(tmp_path, TINY, b"\xef\xbb\xbf" + MOTION.encode())
    assert load_scene(scene).motion.n_steps == 2
    code, _, err = run_cli(scene, tmp_path / "out")
    assert code == 0, err


def test_scene_with_a_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_bytes(b"\xef\xbb\xbf" + TINY.encode())
    assert load_scene(path).units == "mm"


# ---- open meshes: refused unless repair = "close" ------------------------------------------


def _hemisphere(path: Path) -> None:
    ball = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    keep = ball.triangles_center[:, 2] > -0.2
    trimesh.Trimesh(ball.vertices, ball.faces[keep]).export(path)


OPEN = TINY.replace(
    "sphere = { center = [0.0, 0.0, 0.0], radius = 3.0 }",
    'mesh = "cap.stl"\ntree = { method = "octree", levels = 2 }',
)


def test_open_mesh_is_refused(tmp_path):
    _hemisphere(tmp_path / "cap.stl")
    line = refused(tmp_path, OPEN, "body[0].mesh", "cap.stl", "closed surface", 'repair = "close"')
    assert "1 hole" in line


def test_open_mesh_closed_on_request_says_what_was_done(tmp_path):
    _hemisphere(tmp_path / "cap.stl")
    scene = scene_file(
        tmp_path, OPEN.replace('mesh = "cap.stl"', 'mesh = "cap.stl"\nrepair = "close"')
    )
    code, _, err = run_cli(scene, tmp_path / "out")
    assert code in (0, 1), err
    lines = err.strip().splitlines()
    assert (
        len(lines) == 1 and 'body[0].repair = "close"' in lines[0] and "filled 1 hole" in lines[0]
    )


def test_repair_is_a_mesh_field(tmp_path):
    with pytest.raises(InputError, match=r"body\[0\]\.repair"):
        load_scene(
            scene_file(tmp_path, TINY.replace("radius = 3.0 }", 'radius = 3.0 }\nrepair = "close"'))
        )
    _hemisphere(tmp_path / "cap.stl")
    with pytest.raises(InputError, match=r"body\[0\]\.repair: expected one of 'refuse', 'close'"):
        load_scene(
            scene_file(
                tmp_path, OPEN.replace('mesh = "cap.stl"', 'mesh = "cap.stl"\nrepair = "yes"')
            )
        )


def test_world_points_of_every_step_are_checked_before_writing(tmp_path):
    # a motion that carries the base (and both ends) 1e6 away, then back: finite, in range
    motion = "step,body,tx,ty,tz,rx,ry,rz\n0,base,0,0,0,0,0,0\n1,base,2e6,0,0,0,0,0\n"
    refused(tmp_path, TINY, "motion.csv", "line 3: tx", motion=motion)
    assert np.isfinite(1e6)


def test_a_refused_run_leaves_no_thread_of_its_own_running(tmp_path):
    # run_scene loads the solver's kernels in a thread from the moment the scene is read
    # (fibrewrap.solve.warmup); a run refused afterwards (here: a mesh that is no mesh)
    # waits for it, so that nothing of the run's is left running when it has refused, in a
    # fresh process, where the thread has only just started
    import subprocess
    import sys

    (tmp_path / "bone.stl").write_bytes(b"solid nothing\nendsolid nothing\n")
    scene = scene_file(tmp_path, BONE)
    code = (
        "import sys\n"
        "from fibrewrap.errors import InputError\n"
        "from fibrewrap.run import run_scene\n"
        "from fibrewrap.solve import warmup\n"
        "try:\n"
        "    run_scene(sys.argv[1], sys.argv[2], quiet=True)\n"
        "except InputError as exc:\n"
        "    print(str(exc).startswith(sys.argv[3]), warmup._started[0].is_alive())\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(scene), str(tmp_path / "out"),
                          f"{scene}: body[0].mesh: bone.stl"], capture_output=True, text=True,
                         timeout=300, check=True).stdout.strip()  # fmt: skip
    assert out == "True False"
    assert not (tmp_path / "out").exists()
