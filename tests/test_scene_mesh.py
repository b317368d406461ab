"""Scenes with mesh bodies: trees are cached by mesh content, bad meshes are refused in one line."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import trimesh

from fibrewrap.run import run_scene

SCENE = """
units = "mm"

[[body]]
name = "block"
mesh = "block.stl"
mesh_units = "m"
tree = {{ method = "{method}", levels = 3, branching = 8, samples = 300 }}

[[fibre]]
name = "strap"
origin = {{ body = "block", point = [-12.0, 0.0, 0.0] }}
insertion = {{ body = "block", point = [12.0, 0.0, 0.0] }}
spheres = 15
radius = 0.5
material = {{ law = "polynomial", coefficients = [50.0, 200.0], tension_only = true }}
reference_strain = 0.01
"""


def make_scene(tmp_path: Path, method: str = "octree") -> Path:
    # a 10 mm cube (written in metres) between two attachment points 12 mm from its centre
    box = trimesh.creation.box(extents=(0.010, 0.010, 0.010))
    box.apply_translation((0.0, -0.004, 0.0))
    box.export(tmp_path / "block.stl")
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(SCENE.format(method=method)))
    return path


def test_tree_cache_is_reused(tmp_path):
    scene = make_scene(tmp_path)
    out = tmp_path / "out"
    first = run_scene(scene, out, quiet=True)
    assert first.bodies[0]["tree"] == "built"
    assert len(list((out / "cache").glob("block-*.sph"))) == 1
    second = run_scene(scene, out, quiet=True)
    assert second.bodies[0]["tree"] == "cache"
    assert second.totals.steps_converged == 1
    # the strap goes over the block: longer than the straight line, outside every leaf
    steps = json.loads((out / "result.json").read_text())["totals"]
    assert steps["max_penetration"] <= 1e-6
    nodes = np.loadtxt(out / "nodes.csv", delimiter=",", skiprows=1, usecols=(3, 4, 5))
    assert nodes[:, 1].max() > 0.9  # lifted over the top face at y = 1 mm


def run_cli(scene: Path, out: Path):
    return subprocess.run(
        [sys.executable, "-m", "fibrewrap", "run", str(scene), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        check=False,
    )


def test_unreadable_mesh_is_one_line(tmp_path):
    scene = make_scene(tmp_path)
    (tmp_path / "block.stl").write_bytes(b"\x00\x01 this is not a mesh")
    proc = run_cli(scene, tmp_path / "out")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "body[0].mesh" in lines[0] and "block.stl" in lines[0]
    assert not (tmp_path / "out").exists()


def test_mesh_without_volume_is_refused(tmp_path):
    scene = make_scene(tmp_path)
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], faces=[[0, 1, 2]])
    flat.export(tmp_path / "block.stl")
    proc = run_cli(scene, tmp_path / "out")
    assert proc.returncode == 2
    assert "body[0].mesh" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()
