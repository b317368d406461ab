"""Multi-step simulation of scene files: results on disk, Newton's third law, resume."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from fibrewrap.results.tables import read_table
from fibrewrap.run import run_scene

SCENE = """
units = "mm"

[[body]]
name = "ball"
sphere = { center = [0.0, 0.0, 0.0], radius = 5.0 }

[[body]]
name = "post"
sphere = { center = [0.0, -30.0, 0.0], radius = 2.0 }

[[fibre]]
name = "over"
origin = { body = "post", point = [-12.0, -2.0, 1.0] }
insertion = { body = "post", point = [12.0, -2.0, 1.0] }
spheres = 25
radius = 0.6
material = { law = "funk", A = 2.0, B = 20.0 }
reference_strain = 0.02

[[fibre]]
name = "beside"
origin = { body = "post", point = [-12.0, -2.0, -0.6] }
insertion = { body = "post", point = [12.0, -2.0, -0.6] }
spheres = 25
radius = 0.6
material = { law = "blankevoort", stiffness = 50.0 }
reference_strain = 0.01

[motion]
file = "motion.csv"
"""


def make_scene(tmp_path: Path, steps: int = 6) -> Path:
    (tmp_path / "scene.toml").write_text(textwrap.dedent(SCENE))
    with open(tmp_path / "motion.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", "body", "tx", "ty", "tz", "rx", "ry", "rz"])
        for s in range(steps):
            w.writerow([s, "ball", 0.0, 0.4 * s, 0.1 * s, 0.0, 0.0, 0.0])
    return tmp_path / "scene.toml"


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    scene = make_scene(tmp)
    out = tmp / "out"
    summary = run_scene(scene, out, quiet=True)
    return scene, out, summary


def test_every_output_is_written(finished_run):
    _, out, summary = finished_run
    for name in ("steps.csv", "nodes.csv", "segments.csv", "fibres.csv", "forces.csv"):
        assert (out / name).is_file()
    assert json.loads((out / "result.json").read_text())["totals"]["steps"] == 6
    assert summary.totals.steps_converged == 6
    steps = read_table(out / "steps.csv")
    assert np.all(steps["max_penetration"] <= 1e-6)
    assert np.all(steps["contacts_fibre_body"] > 0)  # the ball lifts both fibres
    # the VTK series: one PolyData file per step, each with the fibres' 50 spheres
    pvd = ET.parse(out / "vtk" / "steps.pvd").getroot()
    files = [d.get("file") for d in pvd.iter("DataSet")]
    assert len(files) == 6
    with open(out / "vtk" / files[-1], "rb") as fh:
        head = fh.read(2000).decode("latin-1")
    assert 'type="PolyData"' in head and 'NumberOfVerts="50"' in head
    page = (out / "report.html").read_text()
    # the figure; against the step: force, strain, the wrapped length beside the straight
    # line, the straight line's depth into bone, wrapped against straight length; the load
    # on the ball, the contact map and the solver's two plots
    assert page.count("data:image/png;base64,") == 10
    assert "How deep the straight line goes into bone" in page
    for name in ("lengths.sto", "forces.sto", "straight.csv"):
        assert (out / name).stat().st_size > 0
    assert (out / "figure.png").stat().st_size > 10_000


def test_forces_on_bodies_balance(finished_run):
    """The fibres are in equilibrium, so what they put on all bodies sums to zero."""
    scene_path, out, _ = finished_run
    forces = read_table(out / "forces.csv")
    from fibrewrap.scene.schema import load_scene
    from fibrewrap.simulate import body_poses

    scene = load_scene(scene_path)
    for step in range(6):
        rows = forces["step"] == step
        f = np.column_stack([forces[k][rows] for k in ("fx", "fy", "fz")])
        m = np.column_stack([forces[k][rows] for k in ("mx", "my", "mz")])
        origins = body_poses(scene, step)[:, :3, 3]
        total_f = f.sum(axis=0)
        total_m = (m + np.cross(origins, f)).sum(axis=0)  # all moments about the world origin
        scale = np.abs(f).max()
        assert scale > 0.1
        np.testing.assert_allclose(total_f, 0.0, atol=1e-5 * scale)
        np.testing.assert_allclose(total_m, 0.0, atol=1e-4 * scale * 30)


def test_fibre_lengths_match_segments(finished_run):
    _, out, _ = finished_run
    fibres = read_table(out / "fibres.csv")
    segments = read_table(out / "segments.csv")
    for step, name, length in zip(fibres["step"], fibres["fibre"], fibres["length"], strict=True):
        rows = (segments["step"] == step) & (segments["fibre"] == name)
        assert np.isclose(segments["length"][rows].sum(), length, rtol=1e-8)
    assert np.all(fibres["length"] >= fibres["straight_length"] - 1e-9)


def test_resume_continues_a_cut_short_run(finished_run, tmp_path):
    scene, out_full, _ = finished_run
    out = tmp_path / "cut"
    run_scene(scene, out, quiet=True)
    # cut the run short after step 2, as an interrupted run leaves it: step 3 half-written
    for name in ("steps.csv", "nodes.csv", "segments.csv", "fibres.csv", "forces.csv"):
        path = out / name
        rows = list(csv.reader(open(path, newline="")))
        limit = 2 if name == "steps.csv" else 3
        kept = [rows[0]] + [r for r in rows[1:] if int(r[0]) <= limit]
        with open(path, "w", newline="") as fh:
            csv.writer(fh).writerows(kept)
    run_scene(scene, out, quiet=True, resume=True)
    full, resumed = read_table(out_full / "steps.csv"), read_table(out / "steps.csv")
    np.testing.assert_array_equal(resumed["step"], np.arange(6))
    np.testing.assert_allclose(resumed["energy"], full["energy"], rtol=1e-6)
    nodes_full, nodes = read_table(out_full / "nodes.csv"), read_table(out / "nodes.csv")
    assert len(nodes["step"]) == len(nodes_full["step"])
    np.testing.assert_allclose(nodes["x"], nodes_full["x"], atol=1e-4)


def test_cli_run_prints_table_and_resume_refuses_other_scene(finished_run, tmp_path):
    scene, out, _ = finished_run
    proc = subprocess.run(
        [sys.executable, "-m", "fibrewrap", "run", str(scene), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "6 of 6 steps converged" in proc.stdout
    other = make_scene(tmp_path / "other" if (tmp_path / "other").mkdir() is None else tmp_path)
    other.write_text(other.read_text().replace("radius = 0.6", "radius = 0.5"))
    proc = subprocess.run(
        [sys.executable, "-m", "fibrewrap", "run", str(other), "--out", str(out), "--resume"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "--resume" in proc.stderr and "Traceback" not in proc.stderr


def test_secant_predictor_is_exact_for_a_steady_motion():
    """The warm start of a step moves on by the last step's motion beyond the attachments'
    carry: a fibre whose ends and middle move at constant speeds is predicted exactly, and
    the motion survives the saved state (a resumed run starts where the uninterrupted one
    did)."""
    from fibrewrap.simulate import _CONTACT_FIELDS, WarmState, carry_nodes, secant_motion

    base = np.stack([np.linspace(0.0, 10.0, 6), np.zeros(6), np.zeros(6)], axis=1)
    bump = np.sin(np.linspace(0.0, np.pi, 6))[:, None] * np.array([0.0, 0.3, 0.1])
    d_origin, d_insertion = np.array([0.2, 0.0, 0.1]), np.array([-0.1, 0.3, 0.0])

    def at(k):  # nodes and ends after k steps of the steady motion
        t = np.linspace(0.0, 1.0, 6)[:, None]
        x = base + k * ((1.0 - t) * d_origin + t * d_insertion) + k * bump
        return x, (x[[0]], x[[-1]])

    x0, ends0 = at(0)
    x1, ends1 = at(1)
    x2, ends2 = at(2)
    none = {k: np.zeros(0) for k in _CONTACT_FIELDS}
    first = WarmState(step=0, nodes=(x0,), origins=ends0[0], insertions=ends0[1],
                      poses=np.eye(4)[None], contacts=none)  # fmt: skip
    motion = secant_motion([x1], carry_nodes(first.nodes, (first.origins, first.insertions), ends1))
    np.testing.assert_allclose(motion[0], bump, atol=1e-12)
    second = WarmState(step=1, nodes=(x1,), origins=ends1[0], insertions=ends1[1],
                       poses=np.eye(4)[None], contacts=none, motion=motion)  # fmt: skip
    back = WarmState.from_arrays(second.to_arrays())
    predicted = carry_nodes(back.nodes, (back.origins, back.insertions), ends2)[0] + back.motion[0]
    np.testing.assert_allclose(predicted, x2, atol=1e-12)
    # without the step before there is no motion: the start is the carried nodes alone
    assert secant_motion([x1], None) is None
    assert WarmState.from_arrays(first.to_arrays()).motion is None
