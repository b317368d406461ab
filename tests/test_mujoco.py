"""from-mujoco: poses over a joint sweep with coupled joints, against MuJoCo's own kinematics."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="the mujoco package is not installed")

from fibrewrap.interop.mujoco import sweep_joint  # noqa: E402
from fibrewrap.scene import read_motion  # noqa: E402

# A knee whose shank slides along x as it flexes and whose foot turns back by half the
# knee angle: two joint equalities; the slide's constant term 5 mm means that the model's
# reference pose qpos0 (all zero) does not satisfy them
MJCF = """<mujoco>
  <worldbody>
    <body name="pelvis" pos="0.1 0.2 1.0" euler="0 0 30">
      <joint name="hip" type="hinge" axis="0 1 0"/>
      <geom type="sphere" size="0.05"/>
      <body name="thigh" pos="0 0 -0.05">
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.03"/>
        <body name="shank" pos="0 0 -0.4">
          <joint name="slide" type="slide" axis="1 0 0"/>
          <joint name="knee" type="hinge" axis="0 1 0" range="0 2"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.03"/>
          <body name="foot" pos="0 0 -0.4">
            <joint name="ankle" type="hinge" axis="0.2 1 0"/>
            <geom type="box" size="0.1 0.04 0.02"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="slide" joint2="knee" polycoef="0.005 0.01 0.002 0 0"/>
    <joint joint1="ankle" joint2="knee" polycoef="0 -0.5 0 0 0"/>
  </equality>
</mujoco>
"""


@pytest.fixture
def model_file(tmp_path):
    path = tmp_path / "knee.xml"
    path.write_text(MJCF)
    return path


def _expected(model, knee: float, frame: str, bodies: list[str]) -> np.ndarray:
    """MuJoCo's forward kinematics with the coupled joints set from their polynomials."""
    data = mujoco.MjData(model)
    qpos = {"knee": knee, "slide": 0.005 + 0.01 * knee + 0.002 * knee**2, "ankle": -0.5 * knee}
    for name, value in qpos.items():
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    mujoco.mj_kinematics(model, data)

    def pose(name):
        out = np.eye(4)
        out[:3, :3] = data.body(name).xmat.reshape(3, 3)
        out[:3, 3] = data.body(name).xpos
        return out

    ref = np.linalg.inv(pose(frame))
    return np.stack([ref @ pose(b) for b in bodies])


def test_sweep_solves_coupled_joints_and_matches_mujoco(model_file):
    model = mujoco.MjModel.from_xml_path(str(model_file))
    knees = np.radians(np.linspace(0.0, 90.0, 7))
    got = sweep_joint(model, "knee", knees, ["shank", "foot"], frame="thigh")
    assert got.residual < 1e-12
    for s, q in enumerate(knees):
        np.testing.assert_allclose(got.poses[s], _expected(model, q, "thigh", ["shank", "foot"]),
                                   rtol=0, atol=1e-12)  # fmt: skip
    # the foot really moves with the coupled ankle (a sweep that ignored it would differ)
    plain = _expected(model, knees[-1], "thigh", ["foot"])[0]
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("knee").id]] = knees[-1]
    mujoco.mj_kinematics(model, data)
    assert not np.allclose(plain[:3, :3], data.body("foot").xmat.reshape(3, 3), atol=1e-3)


def test_cli_writes_motion_in_mm(model_file, tmp_path):
    out = tmp_path / "motion.csv"
    r = subprocess.run(
        [sys.executable, "-m", "fibrewrap", "from-mujoco", str(model_file), "--joint", "knee",
         "--range", "0", "60", "--steps", "5", "--body", "tibia=shank", "foot",
         "--frame", "thigh", "--units", "mm", "-o", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert 'coordinate = { name = "knee", unit = "deg", values = [0.0, 15.0, 30.0' in r.stdout
    motion = read_motion(out, ["tibia", "foot"])
    model = mujoco.MjModel.from_xml_path(str(model_file))
    for s, deg in enumerate(np.linspace(0.0, 60.0, 5)):
        want = _expected(model, np.radians(deg), "thigh", ["shank", "foot"])
        want[:, :3, 3] *= 1000.0
        np.testing.assert_allclose(motion.poses[s], want, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "args, expected",
    [
        (
            ["--joint", "kne"],
            "--joint: expected a joint of the model (hip, slide, knee, ankle), got 'kne'",
        ),
        (["--joint", "knee", "--body", "shin"], "--body: expected a body of the model, got 'shin'"),
        (
            ["--joint", "knee", "--steps", "0"],
            "--steps: expected a number from 1 to 1000000, got 0",
        ),
    ],
)
def test_bad_input_one_line_exit_2(model_file, tmp_path, args, expected):
    out = tmp_path / "m.csv"
    base = {"--joint": "knee", "--steps": "3", "--body": "shank"}
    for k, v in zip(args[::2], args[1::2], strict=True):
        base[k] = v
    argv = [sys.executable, "-m", "fibrewrap", "from-mujoco", str(model_file), "--range", "0", "10"]
    for k, v in base.items():
        argv += [k, v]
    r = subprocess.run([*argv, "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and expected in r.stderr, r.stderr
    assert not out.exists()
