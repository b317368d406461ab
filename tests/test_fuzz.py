"""A property-based fuzzer of everything a user hands to fibrewrap.

Scene files (a small valid scene with fields removed, replaced by wrong types, out-of-range,
NaN, infinite or huge numbers, unknown keys added), motion files (broken rows, wrong
encodings) and ``.sph`` files are run through ``fibrewrap run`` in this process; the
promise is that either the run succeeds (exit 0 or 1) or it is refused with exit code 2,
exactly one line on stderr, no traceback and nothing written to ``--out``. The arguments
of the Python API are fuzzed too: either a result, or an InputError of one line naming
an argument the caller passed.

The file fuzzers run ``fibrewrap run`` once an example (the slowest tests of the suite);
``FIBREWRAP_FUZZ_SCALE`` multiplies their example counts (default 1; e.g. 4 for a deeper run
by hand: ``FIBREWRAP_FUZZ_SCALE=4 pytest tests/test_fuzz.py``).
"""

from __future__ import annotations

import copy
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fibrewrap import Blankevoort, Fibre, Funk, Polynomial, solve_equilibrium
from fibrewrap.errors import InputError
from inputs_helpers import run_cli

FUZZ = settings(
    deadline=None,
    derandomize=True,  # the same examples in every run: CI failures can be replayed
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)
# the file fuzzers' example counts are multiplied by this (module docstring)
SCALE = float(os.environ.get("FIBREWRAP_FUZZ_SCALE", "1"))


def examples(n: int) -> int:
    """``n`` examples times SCALE (at least one)."""
    return max(1, round(n * SCALE))


BASE = {
    "units": "mm",
    "body": [
        {"name": "ball", "sphere": {"center": [0.0, 0.0, 0.0], "radius": 3.0}},
        {"name": "base", "sphere": {"center": [0.0, -40.0, 0.0], "radius": 1.0}},
    ],
    "fibre": [
        {
            "name": "f1",
            "origin": {"body": "base", "point": [-6.0, 36.0, 0.0]},
            "insertion": {"body": "base", "point": [6.0, 36.0, 0.0]},
            "spheres": 5,
            "radius": 0.5,
            "material": {"law": "funk", "A": 1.0, "B": 10.0},
            "reference_strain": 0.02,
        }
    ],
    "solver": {"tolerance": 1e-8, "max_iterations": 100},
}
MESH_BODY = {"name": "ball", "mesh": "bone.stl", "tree": {"method": "octree", "levels": 2}}
SPH_BODY = {"name": "ball", "spheres": "tree.sph"}
GOOD_SPH = "2 2\n0 0 0 3\n1 0 0 2\n-1 0 0 2\n"
GOOD_MOTION = ["0,ball,0,0,0,0,0,0", "1,ball,0,0.5,0,0,0,0.1"]
_MESH = trimesh.creation.icosphere(subdivisions=1, radius=3.0)


def toml_value(v) -> str:
    """A value in TOML (inline tables and arrays); floats keep nan and inf."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def to_toml(scene: dict) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in scene.items())


def paths(node, prefix=()):
    """Every path (tuple of keys and indices) into a nested dict/list."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += paths(v, (*prefix, i))
    return out


BAD_NUMBERS = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e308, 0, -1, 0.0, -0.0, 1e-300,
               2**63, -(2**63), 10**7, 10**9, 10**12, 3, 2.5, 1e6, -1e6, 1e7]  # fmt: skip
BAD_VALUES = st.one_of(
    st.sampled_from(BAD_NUMBERS),
    st.sampled_from(
        [
            True,
            False,
            "",
            "x",
            "mm",
            "close",
            "burst",
            "ball",
            "base",
            "nowhere.stl",
            [],
            [1.0],
            [1.0, 2.0, 3.0, 4.0],
            [0.0, 0.0, 0.0],
            ["a", "b", "c"],
            {},
            {"a": 1},
            [[1.0]],
        ]
    ),  # fmt: skip
    st.integers(-3, 4),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.text(max_size=4),
)


@st.composite
def mutated_scenes(draw):
    """(scene dict, motion lines or None, sph text or None, mesh needed)."""
    scene = copy.deepcopy(BASE)
    kind = draw(st.sampled_from(["sphere", "sphere", "mesh", "sph"]))
    if kind == "mesh":
        scene["body"][0] = copy.deepcopy(MESH_BODY)
    elif kind == "sph":
        scene["body"][0] = copy.deepcopy(SPH_BODY)
    motion = None
    if draw(st.booleans()):
        scene["motion"] = {"file": "motion.csv"}
        motion = list(GOOD_MOTION)
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(paths(scene)))
        parent = scene
        for k in where[:-1]:
            parent = parent[k]
        action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
        if action == "delete":
            del parent[where[-1]]
        elif action == "add" and isinstance(parent, dict):
            key = draw(st.sampled_from(["colour", "repair", "via", "rest_length", "mesh"]))
            parent[key] = copy.deepcopy(draw(BAD_VALUES))  # sampled lists are shared objects
        else:
            parent[where[-1]] = copy.deepcopy(draw(BAD_VALUES))
    return scene, motion, kind


def check_promise(code, err: str, out: Path) -> None:
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert lines[0].startswith("fibrewrap: error: ")
        assert "Traceback" not in err
        assert not out.exists(), f"refused but wrote {list(out.iterdir())}"
    else:
        assert code in (0, 1), (code, err)


def run_files(scene_text: str | bytes, motion: bytes | None, sph: bytes | None, mesh: bool):
    with tempfile.TemporaryDirectory(prefix="fibrewrap-fuzz-") as tmp:
        d = Path(tmp)
        data = scene_text.encode() if isinstance(scene_text, str) else scene_text
        (d / "scene.toml").write_bytes(data)
        if motion is not None:
            (d / "motion.csv").write_bytes(motion)
        if sph is not None:
            (d / "tree.sph").write_bytes(sph)
        if mesh:
            _MESH.export(d / "bone.stl")
        code, _, err = run_cli(d / "scene.toml", d / "out")
        check_promise(code, err, d / "out")


@settings(FUZZ, max_examples=examples(300))
@given(mutated_scenes())
def test_fuzz_scene_files(case):
    scene, motion, kind = case
    body0 = scene.get("body", [{}])
    mesh = kind == "mesh" or "mesh" in str(body0)
    motion_bytes = None if motion is None else ("\n".join(motion) + "\n").encode()
    run_files(to_toml(scene), motion_bytes, GOOD_SPH.encode(), mesh)


CELLS = st.one_of(
    st.sampled_from(
        [
            "0",
            "1",
            "2",
            "-1",
            "1_0",
            "0x1",
            "1e308",
            "-1e308",
            "nan",
            "inf",
            "",
            " ",
            "ball",
            "base",
            "knee",
            "1e-300",
            "٣",
            "+1",
            "1.5",
            "1000000000000",
            "0.1",
        ]
    ),  # fmt: skip
    st.text(alphabet="0123456789.-+eE_ ,", max_size=6),
)


@st.composite
def motion_files(draw):
    rows = []
    for _ in range(draw(st.integers(0, 4))):
        row = draw(st.sampled_from(GOOD_MOTION + ["step,body,tx,ty,tz,rx,ry,rz", "# note"]))
        cells = row.split(",")
        if draw(st.booleans()) and not row.startswith("#"):
            cells[draw(st.integers(0, len(cells) - 1))] = draw(CELLS)
        if draw(st.integers(0, 5)) == 0:
            cells = cells[: draw(st.integers(0, len(cells)))] + draw(st.lists(CELLS, max_size=10))
        rows.append(",".join(cells))
    text = "\n".join(rows) + draw(st.sampled_from(["\n", "", "\r\n"]))
    encoding = draw(st.sampled_from(["utf-8", "utf-8", "bom", "latin-1", "nul", "utf-16"]))
    if encoding == "bom":
        return b"\xef\xbb\xbf" + text.encode()
    if encoding == "latin-1":
        return ("# d\xe9placement\n" + text).encode("latin-1", errors="replace")
    if encoding == "nul":
        return text.encode() + b"\x00"
    if encoding == "utf-16":
        return text.encode("utf-16")
    return text.encode()


@settings(FUZZ, max_examples=examples(200))
@given(motion_files())
def test_fuzz_motion_files(motion):
    scene = copy.deepcopy(BASE) | {"motion": {"file": "motion.csv"}}
    run_files(to_toml(scene), motion, None, False)


SPH_LINES = st.one_of(
    st.sampled_from(
        [
            "2 2",
            "0 0 0 3",
            "1 0 0 2",
            "-1 0 0 2",
            "nan 0 0 2",
            "0 0 0 0",
            "-2 2",
            "100000000 2",
            "2 100000000",
            "1 1",
            "0 0 0",
            "0 0 0 1e300",
            "a b c d",
            "2 2 2",
            "",
            "1e308 0 0 1",
        ]
    ),  # fmt: skip
    st.text(alphabet="0123456789.-+e ", max_size=12),
)


@st.composite
def sph_files(draw):
    if draw(st.integers(0, 4)) == 0:
        return draw(st.binary(max_size=64))
    lines = GOOD_SPH.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines)))
        action = draw(st.sampled_from(["replace", "insert", "delete"]))
        if action == "insert" or not lines:
            lines.insert(i, draw(SPH_LINES))
        elif action == "delete":
            del lines[min(i, len(lines) - 1)]
        else:
            lines[min(i, len(lines) - 1)] = draw(SPH_LINES)
    return ("\n".join(lines) + "\n").encode()


@settings(FUZZ, max_examples=examples(100))
@given(sph_files())
def test_fuzz_sph_files(sph):
    scene = copy.deepcopy(BASE)
    scene["body"][0] = copy.deepcopy(SPH_BODY)
    run_files(to_toml(scene), None, sph, False)


@settings(FUZZ, max_examples=examples(30))
@given(st.binary(max_size=200), st.sampled_from(["raw", "bom", "appended"]))
def test_fuzz_scene_bytes(data, how):
    text = to_toml(BASE).encode()
    blob = {"raw": data, "bom": b"\xef\xbb\xbf" + text, "appended": text + data}[how]
    run_files(blob, None, None, False)


# ---- the Python API ---------------------------------------------------------------------

ARG_VALUES = st.one_of(
    st.sampled_from(
        [
            None,
            True,
            "abc",
            "1e-8",
            2.7,
            -3,
            0,
            1,
            1e300,
            math.nan,
            math.inf,
            -1.0,
            1e-8,
            50,
            (),
            [],
            [1.0, 2.0],
            np.ones(3),
            np.ones((3, 4)),
            np.ones((2, 3)),
            np.zeros((0, 3)),
            object(),
        ]
    ),  # fmt: skip
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 300),
)
SOLVE_ARGS = ["obstacles", "obstacle_body", "tol", "max_iterations", "attachment_clearance"]
FIBRE_ARGS = ["origin", "insertion", "n_spheres", "radius", "reference_strain", "rest_length",
              "origin_body", "insertion_body", "material"]  # fmt: skip


@st.composite
def obstacle_values(draw):
    m = draw(st.integers(0, 4))
    cols = draw(st.sampled_from([3, 3, 4, 2]))
    n_r = draw(st.sampled_from([m, m, m + 1, cols]))
    c = np.asarray(draw(st.lists(st.floats(-30, 30), min_size=m * cols, max_size=m * cols)))
    r = np.asarray(draw(st.lists(st.floats(-1, 10), min_size=n_r, max_size=n_r)))
    return (c.reshape(m, cols), r)


@settings(FUZZ, max_examples=800)
@given(
    st.dictionaries(st.sampled_from(FIBRE_ARGS), ARG_VALUES, max_size=2),
    st.dictionaries(
        st.sampled_from(SOLVE_ARGS), st.one_of(ARG_VALUES, obstacle_values()), max_size=3
    ),
    st.sampled_from([Funk(), Blankevoort(stiffness=20.0), Polynomial((5.0,))]),
)
def test_fuzz_api_arguments(fibre_kw, solve_kw, material):
    fibre_args = dict(origin=(-10.0, 0.0, 0.0), insertion=(10.0, 0.0, 0.0), n_spheres=6,
                      radius=0.5, material=material) | fibre_kw  # fmt: skip
    if "reference_strain" in fibre_kw and "rest_length" in fibre_kw:
        fibre_args.pop("rest_length")
    solve_args = {"obstacles": (np.array([[0.0, 3.0, 0.0]]), np.array([2.0]))} | solve_kw
    passed = set(fibre_kw) | set(solve_kw) | {"obstacles"}
    try:
        fib = Fibre(**fibre_args)
        res = solve_equilibrium([fib], **solve_args)
    except InputError as exc:
        message = str(exc)
        assert "\n" not in message
        first = message.split(":")[0].split(" ")[0]
        named = first.split("[")[0].split(".")[-1]
        if first.startswith("fibres[") and first.endswith((".origin", ".insertion")):
            # an end that overlaps an obstacle: its point, its radius or the obstacles
            assert passed & {first.split(".")[-1], "radius", "obstacles"}, message
            return
        assert named in passed or named == "Fibre", message
        return
    assert isinstance(res.converged, bool)
    if res.converged:
        # a converged result is a certified equilibrium, whatever the arguments were
        assert np.isfinite(res.energy) and np.isfinite(res.kkt_residual)
        assert res.pierced == 0 and res.max_penetration <= 1e-6 * fib.radius
        assert all(np.all(np.isfinite(x)) for x in res.nodes)


def test_a_body_sphere_too_small_for_its_mesh_does_not_crash():
    # found by the fuzzer on a fresh clone: a sphere body of radius 1e-123 has an icosphere
    # of NaN vertices, and the bones' certificate built its mesh index (and convex hull)
    # from them: exit 4, a crash. No point is inside such a mesh
    scene = {
        "units": "mm",
        "body": [{"name": "ball", "spheres": "tree.sph"},
                 {"name": "base", "sphere": {"center": [0.0, -40.0, 0.0],
                                              "radius": 1.1148201286503039e-123}}],
        "fibre": [{"name": "f1", "origin": {"body": "base", "point": [-6.0, 36.0, 0.0]},
                   "insertion": {"body": "base", "point": [6.0, 36.0, 0.0]}, "spheres": 5,
                   "radius": 0.5, "material": {"law": "funk", "A": 1.0, "B": 10.0},
                   "reference_strain": 0.02}],
        "solver": {"tolerance": 1e-08, "max_iterations": 100},
    }  # fmt: skip
    run_files(to_toml(scene), None, GOOD_SPH.encode(), False)
