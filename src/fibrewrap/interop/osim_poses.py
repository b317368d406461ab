"""Body poses read directly from a file of poses OpenSim wrote: no kinematics, no ``opensim``.

Two kinds of file hold the poses of an OpenSim model's bodies, told apart by their columns:

* the positions file of a ``BodyKinematics`` analysis (``*_BodyKinematics_pos_global.sto``,
  from the Analyze tool or the GUI): for each body ``B``, ``B_X B_Y B_Z``, the position of
  its *centre of mass* in ground, and ``B_Ox B_Oy B_Oz``, the body-fixed X-Y-Z angles of
  its frame in ground (degrees where the header says ``inDegrees=yes``).  The body's
  origin is the centre of mass less the rotated ``mass_center`` of the body in the model.
* a table of frame outputs (OpenSim's ``analyzeVec3``/``analyzeRotation`` of a states
  table, flattened, or a ``TableReporter``'s table): ``PATH|position_1`` to ``_3``, the
  origin of the frame at ``PATH`` in ground, and ``PATH|rotation_1`` to ``_9``, its
  rotation matrix in ground row by row, for a body or any frame fixed to it.

Each scene body's pose is that of its mesh's frame: the body's pose times the frame's
fixed offset in the body, as the model gives it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .._validation.interop import body_kinematics_columns, check_rotations, frame_output_columns
from ..errors import InputError
from .osim import OsimModel


def pose_file_kind(model: OsimModel, labels: list[str]) -> str | None:
    """``"body_kinematics"``, ``"frame_outputs"`` or None (not a file of poses) by the columns."""
    names = {b.rsplit("/", 1)[-1] for b in model.frames if b.startswith("/bodyset/")}
    if any(lab.endswith("_Ox") and lab[:-3] in names for lab in labels):
        return "body_kinematics"
    if "center_of_mass_X" in labels and any(lab.endswith("_Ox") for lab in labels):
        return "body_kinematics"
    if any("|position_" in lab or "|rotation_" in lab for lab in labels):
        return "frame_outputs"
    return None


def _needed_bodies(model: OsimModel, frames: list[str]) -> list[str]:
    """The OpenSim bodies (not ground) the mesh frames are fixed to, in order, once each."""
    out = []
    for f in frames:
        b = model.frames[f].body
        if b != "/ground" and b not in out:
            out.append(b)
    return out


def _body_kinematics(model, path, header, labels, data, bodies) -> tuple[dict, list[str]]:
    """({body: (rows, 4, 4) pose of its frame in ground}, columns used) of a BodyKinematics file."""
    names = {b: b.rsplit("/", 1)[-1] for b in bodies}
    columns = body_kinematics_columns(path, header, labels, names)
    degrees = header["inDegrees"].strip().lower() == "yes"
    out = {}
    for body, cols in columns.items():
        com = model.mass_center(body)
        angles = data[:, cols[3:]]
        R = Rotation.from_euler("XYZ", np.radians(angles) if degrees else angles).as_matrix()
        poses = np.tile(np.eye(4), (len(data), 1, 1))
        poses[:, :3, :3] = R
        poses[:, :3, 3] = data[:, cols[:3]] - R @ com  # the origin: centre of mass - R c
        out[body] = poses
    return out, [labels[j] for cols in columns.values() for j in cols]


def _frame_pose(path, outputs: dict, frame: str, data, times) -> np.ndarray:
    """(rows, 4, 4) pose in ground of one frame from its position and rotation columns."""
    R = data[:, outputs["rotation"]].reshape(-1, 3, 3)
    check_rotations(path, R, f"{frame}|rotation_1 to _9", times)
    poses = np.tile(np.eye(4), (len(data), 1, 1))
    poses[:, :3, :3] = R
    poses[:, :3, 3] = data[:, outputs["position"]]
    return poses


def _frame_outputs(model, path, labels, data, bodies, times) -> tuple[dict, list[str]]:
    """({body: (rows, 4, 4) pose in ground}, columns used) of a table of frame outputs."""
    groups = frame_output_columns(path, labels)
    out, used = {}, []
    for body in bodies:
        # the body itself if the table has it, else any frame of the model fixed to it
        on_body = [f for f in groups if f in model.frames and model.frames[f].body == body]
        both = sorted((f for f in on_body if len(groups[f]) == 2), key=lambda f: f != body)
        if not both:
            short = body.rsplit("/", 1)[-1]
            have = ", ".join(f"{f}|{o}" for f in on_body for o in groups[f]) or "none"
            raise InputError(f"{path}: expected the columns {body}|position_1 to _3 and "
                             f"{body}|rotation_1 to _9, or those of a frame fixed to it (body "
                             f"{short!r} has a mesh), got {have}")  # fmt: skip
        frame = both[0]
        pose = _frame_pose(path, groups[frame], frame, data, times)
        out[body] = pose @ np.linalg.inv(model.frames[frame].in_body)
        used += [labels[j] for o in groups[frame].values() for j in o]
    return out, used


def pose_file_poses(model: OsimModel, path: Path, storage, frames: list[str]):
    """The poses of ``frames`` at every row of a file of body poses (see the module).

    Parameters
    ----------
    model : OsimModel
    path : Path
        The file, named in the messages.
    storage : (dict, list of str, (rows, cols) float)
        Its header, labels and numbers (:func:`~fibrewrap._validation.interop.read_storage`).
    frames : list of str
        Frame paths of the model (the scene bodies' mesh frames).

    Returns
    -------
    times : (rows,) float
        The time column (s), or the row number where there is none.
    poses : (rows, len(frames), 4, 4) float
        Each frame in ground, model length unit.
    notes : list of str
        One line for the columns not used.
    what : str
        What the poses are, for the scene's header.
    """
    header, labels, data = storage
    kind = pose_file_kind(model, labels)
    times = data[:, labels.index("time")] if "time" in labels else np.arange(len(data), dtype=float)
    bodies = _needed_bodies(model, frames)
    if kind == "body_kinematics":
        body_poses, used = _body_kinematics(model, path, header, labels, data, bodies)
        what = (f"the body poses of the BodyKinematics file {path.name} (centres of mass "
                "moved to the body origins with the model's mass_center)")  # fmt: skip
    else:
        body_poses, used = _frame_outputs(model, path, labels, data, bodies, times)
        what = f"the frame poses of the table of outputs {path.name}"
    body_poses["/ground"] = np.tile(np.eye(4), (len(data), 1, 1))
    poses = np.stack([body_poses[model.frames[f].body] @ model.frames[f].in_body for f in frames])
    unused = [lab for lab in labels if lab not in used and lab != "time"]
    notes = []
    if unused:
        shown = ", ".join(unused[:10]) + (", ..." if len(unused) > 10 else "")
        notes.append(f"{path.name}: columns not used (not a pose of a body with a mesh): {shown}")
    return times, poses.transpose(1, 0, 2, 3), notes, what
