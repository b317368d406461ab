"""Frame poses over a motion, computed with OpenSim's own kinematics (the ``opensim`` package).

Real models carry plugin types that stock OpenSim cannot load (the JAM knee models'
``Smith2018ArticularContactForce`` and contact meshes), so the model is first reduced
to its kinematic skeleton (ground, bodies, offset frames, joints, stock constraints)
and loaded from that; forces, controllers, contact geometry, markers, probes and
geometry are left out, since none of them moves a frame.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .._validation.interop import osim_root, read_storage
from ..errors import InputError

STOCK_JOINTS = {
    "WeldJoint",
    "PinJoint",
    "SliderJoint",
    "CustomJoint",
    "BallJoint",
    "FreeJoint",
    "UniversalJoint",
    "GimbalJoint",
    "EllipsoidJoint",
    "PlanarJoint",
    "ScapulothoracicJoint",
}
STOCK_CONSTRAINTS = {
    "CoordinateCouplerConstraint",
    "WeldConstraint",
    "PointConstraint",
    "ConstantDistanceConstraint",
    "PointOnLineConstraint",
}
DROPPED = (
    "ForceSet",
    "ControllerSet",
    "ContactGeometrySet",
    "ProbeSet",
    "MarkerSet",
    "ComponentSet",
)


def skeleton_xml(path: Path) -> tuple[str, list[str]]:
    """The model file reduced to what moves frames: (XML text, constraints left out).

    Raises
    ------
    InputError
        A joint of a type stock OpenSim does not have (the model cannot be assembled
        without it), naming the joint.
    """
    root = osim_root(path)
    model = root.find("Model")
    for tag in DROPPED:
        for el in model.findall(tag):
            model.remove(el)
    left_out = []
    for parent in model.iter():
        for child in list(parent):
            if child.tag == "components":
                for c in list(child):
                    if c.tag != "PhysicalOffsetFrame":
                        child.remove(c)
            elif child.tag == "attached_geometry":
                parent.remove(child)
    for j in model.findall("./JointSet/objects/*"):
        if j.tag not in STOCK_JOINTS:
            raise InputError(
                f"{path}: joint {j.get('name')!r}: expected a stock OpenSim "
                f"joint type ({', '.join(sorted(STOCK_JOINTS))}), got {j.tag}"
            )
    objects = model.find("./ConstraintSet/objects")
    if objects is not None:
        for c in list(objects):
            if c.tag not in STOCK_CONSTRAINTS:
                objects.remove(c)
                left_out.append(
                    f"constraint {c.tag} {c.get('name')!r}: not stock OpenSim, "
                    "left out of the kinematics"
                )
    return ET.tostring(root, encoding="unicode"), left_out


def _load(path: Path):
    """(opensim module, Model, initial State) of the model's skeleton."""
    try:
        import opensim  # noqa: PLC0415
    except ImportError:
        raise InputError(
            f"{path}: --motion: computing poses needs the opensim package "
            "(pip install 'fibrewrap[opensim]')"
        ) from None
    text, _ = skeleton_xml(path)
    with tempfile.TemporaryDirectory() as tmp:
        reduced = Path(tmp) / path.name
        reduced.write_text(text)
        opensim.Logger.setLevelString("error")
        opensim.Logger.removeFileSink()  # no opensim.log in the user's folder
        try:
            model = opensim.Model(str(reduced))
            state = model.initSystem()
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"{path}: expected a model OpenSim can build, got: {first}") from None
    return opensim, model, state


def _transform(opensim, model, state, frame: str) -> np.ndarray:
    """(4, 4) pose of the frame at ``frame`` (a component path) in ground."""
    f = opensim.Frame.safeDownCast(model.getComponent(frame))
    t = f.getTransformInGround(state)
    r = t.R().asMat33()
    p = t.p()
    out = np.eye(4)
    out[:3, :3] = [[r.get(i, j) for j in range(3)] for i in range(3)]
    out[:3, 3] = [p.get(i) for i in range(3)]
    return out


def _columns(opensim, model, labels: list[str], path: Path, notes: list[str]) -> dict:
    """{column index: Coordinate} for the columns of a motion file that are coordinates."""
    coords = model.getCoordinateSet()
    by_name = {coords.get(i).getName(): coords.get(i) for i in range(coords.getSize())}
    by_path = {c.getAbsolutePathString(): c for c in by_name.values()}
    out, unused = {}, []
    for j, label in enumerate(labels):
        if label.lower() == "time":
            continue
        c = by_name.get(label)
        if c is None and label.endswith("/value"):
            c = by_path.get(label[: -len("/value")])
        if c is None:
            unused.append(label)
        else:
            out[j] = c
    if not out:
        raise InputError(
            f"{path}: expected columns named after the model's coordinates "
            f"({', '.join(list(by_name)[:8])}), got {', '.join(labels[:8])}"
        )
    if unused:
        notes.append(
            f"{path.name}: columns not used (not coordinate values): "
            f"{', '.join(unused[:10])}{', ...' if len(unused) > 10 else ''}"
        )
    given = {c.getName() for c in out.values()}
    missing = [n for n in by_name if n not in given]
    if missing:
        notes.append(
            f"{path.name}: coordinates not in the file, kept at their defaults: "
            f"{', '.join(missing[:10])}{', ...' if len(missing) > 10 else ''}"
        )
    return out


def motion_poses(model_path: Path, motion_path: Path, frames: list[str]):
    """The poses of ``frames`` at every row of a coordinates or states file.

    Parameters
    ----------
    model_path : Path
        The ``.osim`` file.
    motion_path : Path
        A ``.mot`` or ``.sto`` file whose columns are coordinate values (by name, or by
        path ending in ``/value`` as in a states file); rotations in degrees where its
        header says ``inDegrees=yes``.
    frames : list of str
        Component paths of frames of the model.

    Returns
    -------
    times : (rows,) float
        The time column (s), or the row number where there is none.
    poses : (rows, len(frames), 4, 4) float
        Each frame in ground, model length unit.
    notes : list of str
        One line each for what was not used (columns, coordinates, constraints).
    """
    header, labels, data = read_storage(motion_path)
    opensim, model, state = _load(model_path)
    notes = skeleton_xml(model_path)[1]
    columns = _columns(opensim, model, labels, motion_path, notes)
    degrees = header.get("inDegrees", "no").strip().lower() == "yes"
    rotational = opensim.Coordinate.Rotational
    has_constraints = model.getConstraintSet().getSize() > 0
    poses = np.empty((len(data), len(frames), 4, 4))
    for i, row in enumerate(data):
        for j, c in columns.items():
            value = float(row[j])
            if degrees and c.getMotionType() == rotational:
                value = np.radians(value)
            c.setValue(state, value, False)
        if has_constraints:
            model.assemble(state)
        model.realizePosition(state)
        for k, f in enumerate(frames):
            poses[i, k] = _transform(opensim, model, state, f)
    times = data[:, labels.index("time")] if "time" in labels else np.arange(len(data), dtype=float)
    return times, poses, notes


def default_poses(model_path: Path, frames: list[str]):
    """(poses (1, len(frames), 4, 4), notes): the frames at the model's default coordinates."""
    opensim, model, state = _load(model_path)
    if model.getConstraintSet().getSize() > 0:
        model.assemble(state)
    model.realizePosition(state)
    poses = np.array([[_transform(opensim, model, state, f) for f in frames]])
    return poses, skeleton_xml(model_path)[1]
