"""Write drawer.csv: the motion of the ankle drawer demo (61 steps).

The anterior drawer test pulls the foot forward under the fixed leg.  Here the talus
and the calcaneus move together, rigidly, relative to the fixed tibia and fibula:

- a translation along +x of the tibia frame (anterior in myo-sim's leg model), from 0
  at step 0 to ``--drawer`` mm (default 10) at the last step, in equal increments;
- optionally a rotation about the talocrural (ankle) axis of the left leg,
  (0.105, 0.174, 0.979) through the talus origin (-10, -400, 0) mm in the tibia frame
  (``../shared/anatomy.md``, from myo-sim's ``myolegs_chain.xml``), growing linearly to
  ``--rotation`` degrees (default 0: a pure translation, the classic test).

Poses are written as ``step, body, tx, ty, tz, rx, ry, rz`` (mm; rotation vector in
radians), applied on top of each body's placement in ``scene.toml``, followed by the
motion's own coordinate, ``drawer``: the anterior translation in mm (the x axis of the
report's plots; ``scene.toml`` names it and its unit).

Run ``python make_drawer.py`` in this folder to regenerate the file.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

ANKLE_AXIS = np.array([0.105, 0.174, 0.979])
TALUS_ORIGIN = np.array([-10.0, -400.0, 0.0])  # mm, tibia frame


def drawer_poses(steps: int = 61, drawer: float = 10.0, rotation_deg: float = 0.0):
    """(steps, 6): translation (mm) and rotation vector (rad) of the foot at each step."""
    axis = ANKLE_AXIS / np.linalg.norm(ANKLE_AXIS)
    out = np.zeros((steps, 6))
    for s, t in enumerate(np.linspace(0.0, 1.0, steps)):
        angle = np.radians(rotation_deg) * t
        # a rotation by `angle` about the axis through TALUS_ORIGIN, then the drawer:
        # x -> R (x - c) + c + d, i.e. translation c - R c + d
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rot = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        out[s, :3] = TALUS_ORIGIN - rot @ TALUS_ORIGIN + np.array([drawer * t, 0.0, 0.0])
        out[s, 3:] = angle * axis
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=61)
    parser.add_argument("--drawer", type=float, default=10.0, help="final translation, mm")
    parser.add_argument("--rotation", type=float, default=0.0, help="final rotation, degrees")
    parser.add_argument("-o", "--out", default=str(Path(__file__).with_name("drawer.csv")))
    args = parser.parse_args()
    poses = drawer_poses(args.steps, args.drawer, args.rotation)
    with open(args.out, "w", newline="") as fh:
        w = csv.writer(fh)
        fh.write(
            f"# ankle anterior drawer: {args.drawer:g} mm along +x, {args.rotation:g} deg "
            "about the ankle axis; written by make_drawer.py\n"
        )
        w.writerow(["step", "body", "tx", "ty", "tz", "rx", "ry", "rz", "drawer"])
        drawer = np.linspace(0.0, args.drawer, args.steps)
        for s, p in enumerate(poses):
            for body in ("talus", "calcaneus"):
                w.writerow([s, body, *(f"{v:.9g}" for v in p), f"{drawer[s]:.9g}"])


if __name__ == "__main__":
    main()
