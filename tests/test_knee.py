"""The knee demo's scene: what its generator writes, valid, and a few of its steps solved.

The whole 61-step run belongs to ``fibrewrap demo knee`` (docs/knee.md); here the scene
is checked and its first steps solved with the demo's trees.
"""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("myo_sim", reason="the knee demo needs the myo-sim meshes")
pytest.importorskip("mujoco", reason="the knee demo's motion is computed with MuJoCo")

from fibrewrap import load_scene, run_scene  # noqa: E402
from fibrewrap.cli import demo_scene  # noqa: E402
from fibrewrap.mesh import contains  # noqa: E402
from fibrewrap.scene.bodies import load_bodies  # noqa: E402
from fibrewrap.simulate import attachments, body_poses  # noqa: E402

KNEE = demo_scene("knee")


def test_scene_and_motion_are_what_make_knee_writes(tmp_path):
    folder = KNEE.parent
    subprocess.run([sys.executable, str(folder / "make_knee.py"), "--out", str(tmp_path)],
                   check=True, capture_output=True)  # fmt: skip
    assert (tmp_path / "scene.toml").read_text() == KNEE.read_text()
    names = ["femur", "tibia", "fibula", "patella"]
    from fibrewrap.scene import read_motion

    ours = read_motion(tmp_path / "flexion.csv", names).poses
    shipped = read_motion(folder / "flexion.csv", names).poses
    np.testing.assert_allclose(ours, shipped, rtol=0, atol=1e-9)


def test_knee_scene_fibres_sources_and_flexion():
    scene = load_scene(KNEE)
    names = [f.name for f in scene.fibres]
    for lig in ("ACL", "PCL", "sMCL"):
        fibres = [f for f in scene.fibres if re.fullmatch(lig + r"\d", f.name)]
        assert len(fibres) >= 3 and all(30 <= f.spheres <= 40 for f in fibres), names
    text = KNEE.read_text()
    for source in ("Girgis", "LaPrade", "Lenhart", "ILLUSTRATIVE", "myo-sim"):
        assert source in text
    assert scene.motion.n_steps == 61 and scene.coordinate.unit == "deg"
    np.testing.assert_allclose(scene.coordinate.values, np.linspace(0, 90, 61))
    femur = scene.body_names.index("femur")
    np.testing.assert_allclose(scene.motion.poses[:, femur], np.broadcast_to(np.eye(4), (61, 4, 4)),
                               atol=1e-9)  # fmt: skip
    # 90 degrees between the tibia at the first and the last step, about the knee's axis
    tibia = scene.body_names.index("tibia")
    r = scene.motion.poses[0, tibia, :3, :3].T @ scene.motion.poses[-1, tibia, :3, :3]
    assert np.degrees(np.arccos((np.trace(r) - 1) / 2)) == pytest.approx(90.0, abs=3.0)


@pytest.fixture(scope="module")
def knee_steps(tmp_path_factory):
    """The knee scene cut to its first 3 steps (the trees are the demo's), solved."""
    folder = tmp_path_factory.mktemp("knee")
    text = KNEE.read_text().replace(
        'file = "flexion.csv"', f'file = "{KNEE.parent / "flexion.csv"}"'
    )
    scene = load_scene(KNEE)
    values = ", ".join(repr(float(v)) for v in scene.coordinate.values[:3])
    text = re.sub(r"values = \[[^\]]*\]", f"values = [{values}]", text)
    lines = [ln for ln in (KNEE.parent / "flexion.csv").read_text().splitlines()
             if not ln[:1].isdigit() or int(ln.split(",")[0]) < 3]  # fmt: skip
    (folder / "flexion.csv").write_text("\n".join(lines) + "\n")
    text = text.replace(f'file = "{KNEE.parent / "flexion.csv"}"', 'file = "flexion.csv"')
    (folder / "scene.toml").write_text(text)
    summary = run_scene(folder / "scene.toml", folder / "out", quiet=True)
    return folder, summary


def test_first_steps_converge_with_both_contact_kinds(knee_steps):
    folder, summary = knee_steps
    assert summary.totals.steps == 3 and summary.exit_code == 0
    names = [n.rstrip("0123456789") for n in summary.fibres]
    tibia = [b["name"] for b in summary.bodies].index("tibia")
    for r in summary.steps:
        c = r.warm.contacts
        ff = c["kind"] == 0
        pairs = {
            (names[a], names[b]) for a, b in zip(c["fibre_a"][ff], c["fibre_b"][ff], strict=True)
        }
        assert ("ACL", "PCL") in pairs or ("PCL", "ACL") in pairs, pairs
        smcl_on_tibia = [
            names[a] == "sMCL" and k == 1 and b == tibia
            for a, k, b in zip(c["fibre_a"], c["kind"], c["body"], strict=True)
        ]
        assert any(smcl_on_tibia)


def test_no_node_inside_a_bone_mesh(knee_steps):
    """The sphere trees have no spheres deep inside the bones: check against the meshes."""
    folder, summary = knee_steps
    scene = load_scene(folder / "scene.toml")
    loaded = load_bodies(scene)
    for r in summary.steps:
        poses = body_poses(scene, r.step)
        origins, inserts = attachments(scene, poses)
        for f, x in enumerate(r.nodes):
            far = (np.linalg.norm(x - origins[f], axis=1) > 4) & (
                np.linalg.norm(x - inserts[f], axis=1) > 4
            )
            for b, (_spec, mesh, _note) in enumerate(loaded):
                local = (x[far] - poses[b][:3, 3]) @ poses[b][:3, :3]
                assert not contains(mesh, local).any(), (r.step, summary.fibres[f], b)


def test_every_end_clears_the_other_bones_leaves_at_every_step(knee_steps):
    """An end sphere that meets a leaf of a bone it is not attached to is refused before its
    step is solved (the ACL's first tibial footprints did at 88 and 90 degrees)."""
    folder, _summary = knee_steps
    from fibrewrap.scene import build_bodies

    scene = load_scene(KNEE)  # all 61 steps, with the trees the fixture's run cached
    bodies = build_bodies(scene, load_bodies(scene), cache_dir=folder / "out" / "cache")
    for step in range(scene.motion.n_steps):
        poses = body_poses(scene, step)
        origins, inserts = attachments(scene, poses)
        for f, fibre in enumerate(scene.fibres):
            for point, own in ((origins[f], fibre.origin_body), (inserts[f], fibre.insertion_body)):
                for b, body in enumerate(bodies):
                    if b == own:
                        continue
                    centers = body.leaf_centers @ poses[b][:3, :3].T + poses[b][:3, 3]
                    gap = np.linalg.norm(centers - point, axis=1) - body.leaf_radii
                    assert gap.min() > fibre.radius, (step, fibre.name, body.name)


def test_straight_lines_cut_into_bone_and_sto_written(knee_steps):
    folder, _summary = knee_steps
    from fibrewrap.results.tables import read_table

    straight = read_table(folder / "out" / "straight.csv")
    fibres = read_table(folder / "out" / "fibres.csv")
    smcl = np.char.startswith(straight["fibre"], "sMCL")
    pcl = np.char.startswith(straight["fibre"], "PCL")
    assert straight["straight_depth"][smcl].max() > 1.0  # through the medial tibial condyle
    assert straight["straight_depth"][pcl].max() > 3.0  # through the posterior plateau
    assert np.all(fibres["length"] >= fibres["straight_length"] * (1 - 1e-9))
    sto = (folder / "out" / "lengths.sto").read_text()
    assert "time_is=knee flexion" in sto and "time_unit=deg" in sto
