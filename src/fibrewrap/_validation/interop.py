"""Checks of the model files fibrewrap imports: OpenSim .osim and .mot/.sto, MuJoCo sweeps."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import InputError
from .files import read_text

OSIM_UNITS = {"meters": "m", "meter": "m", "m": "m", "millimeters": "mm", "mm": "mm"}


def osim_root(path: Path) -> ET.Element:
    """The ``OpenSimDocument`` element of a model file, or InputError naming the file."""
    text = read_text(path, "an OpenSim model file (.osim)")
    try:
        root = ET.fromstring(text.encode("utf-8"))
    except ET.ParseError as exc:
        raise InputError(f"{path}: expected an OpenSim model file (XML), got {exc}") from None
    if root.tag != "OpenSimDocument" or root.find("Model") is None:
        raise InputError(
            f"{path}: expected an OpenSimDocument with a Model element, got <{root.tag}>"
        )
    return root


def osim_units(model: ET.Element, path: Path) -> str:
    """The model's length unit as ``"m"`` or ``"mm"`` (OpenSim's default: meters)."""
    text = (model.findtext("length_units") or "meters").strip()
    if text.lower() not in OSIM_UNITS:
        raise InputError(f"{path}: length_units: expected meters or millimeters, got {text!r}")
    return OSIM_UNITS[text.lower()]


def osim_floats(el, path: Path, where: str, n: int | None, default: float | None = None):
    """The numbers of an XML element's text: (n,) finite floats (any count if n is None)."""
    if el is None or not (el.text or "").strip():
        if default is None:
            raise InputError(f"{path}: {where}: expected {n or 'some'} numbers, got none")
        return np.full(n, float(default))
    words = el.text.split()
    try:
        values = np.array([float(w) for w in words])
    except ValueError:
        raise InputError(f"{path}: {where}: expected numbers, got {el.text.strip()!r}") from None
    if (n is not None and len(values) != n) or not np.all(np.isfinite(values)):
        raise InputError(f"{path}: {where}: expected {n or 'some'} finite numbers, "
                         f"got {el.text.strip()!r}")  # fmt: skip
    return values


def osim_float(el, path: Path, where: str) -> float:
    """One finite number from an XML element's text."""
    return float(osim_floats(el, path, where, 1)[0])


STORAGE_NAME = "<name>"
"""Key of a Storage file's first line (its name, e.g. ``Positions``) in :func:`read_storage`'s
header dict, where that line is not ``key=value``."""


def read_storage(path: Path) -> tuple[dict, list[str], np.ndarray]:
    """An OpenSim Storage file (.mot, .sto): (header dict, column labels, (rows, cols) data).

    The header runs up to ``endheader``; then a line of tab- or space-separated labels,
    then rows of numbers, one per line.  ``inDegrees`` and the other ``key=value`` lines
    are returned in the header dict, the first line under :data:`STORAGE_NAME` where it is
    not ``key=value`` (the name a Storage object writes).

    Raises
    ------
    InputError
        No ``endheader``, a row of the wrong length or a field that is not a number,
        naming the file and the line.
    """
    lines = read_text(path, "an OpenSim motion file (.mot, .sto)").splitlines()
    header: dict[str, str] = {}
    for n, line in enumerate(lines, start=1):
        if line.strip().lower() == "endheader":
            start = n
            break
        if n == 1 and "=" not in line:
            header[STORAGE_NAME] = line.strip()  # a Storage file's name: "Positions", ...
        elif "=" in line:
            key, _, value = line.partition("=")
            header[key.strip()] = value.strip()
    else:
        raise InputError(f"{path}: expected a header ending in a line 'endheader', got none")
    kind = header.get("DataType", "double")
    if kind != "double":
        raise InputError(f"{path}: expected a table of numbers (DataType=double), got "
                         f"DataType={kind} (flatten it first: table.flatten())")  # fmt: skip
    rows = [(n, ln) for n, ln in enumerate(lines[start:], start=start + 1) if ln.strip()]
    if not rows:
        raise InputError(f"{path}: expected a line of column labels after endheader, got none")
    labels = rows[0][1].split("\t") if "\t" in rows[0][1] else rows[0][1].split()
    labels = [lab.strip() for lab in labels]
    data = []
    for n, line in rows[1:]:
        fields = line.split()
        if len(fields) != len(labels):
            raise InputError(f"{path}: line {n}: expected {len(labels)} numbers (one per "
                             f"column label), got {len(fields)}")  # fmt: skip
        try:
            values = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_float(f))
            raise InputError(f"{path}: line {n}: expected numbers, got {bad!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{path}: line {n}: expected finite numbers, got {line.strip()!r}")
        data.append(values)
    if not data:
        raise InputError(f"{path}: expected at least one row of numbers, got none")
    return header, labels, np.array(data)


BODY_KINEMATICS = ("X", "Y", "Z", "Ox", "Oy", "Oz")
"""The column suffixes of a body in a BodyKinematics file: its mass centre's position in
ground, then the body-fixed X-Y-Z angles of its frame in ground."""


def body_kinematics_columns(path: Path, header: dict, labels: list[str], bodies: dict) -> dict:
    """{body path: the indices of its six columns} in a BodyKinematics positions file.

    Parameters
    ----------
    path : Path
        The file, named in the messages.
    header, labels : dict, list of str
        As :func:`read_storage` returns them.
    bodies : dict
        {body path: body name} of the bodies whose poses are needed (those with meshes).

    Raises
    ------
    InputError
        The file is a BodyKinematics velocities or accelerations file, its header has no
        ``inDegrees``, or a body's columns are missing or repeated.
    """
    name = header.get(STORAGE_NAME, "")
    if name in ("Velocities", "Accelerations"):
        raise InputError(f"{path}: expected the positions file of a BodyKinematics analysis "
                         f"(*_BodyKinematics_pos_global.sto), got its {name}")  # fmt: skip
    unit = header.get("inDegrees", "none")
    if unit.strip().lower() not in ("yes", "no"):
        raise InputError(f"{path}: expected a header line inDegrees=yes or inDegrees=no (the "
                         f"unit of the angles), got {unit!r}")  # fmt: skip
    out = {}
    for body, short in bodies.items():
        want = [f"{short}_{s}" for s in BODY_KINEMATICS]
        found = [[j for j, lab in enumerate(labels) if lab == w] for w in want]
        twice = [(w, len(f)) for w, f in zip(want, found, strict=True) if len(f) > 1]
        if twice:
            raise InputError(f"{path}: expected one column {twice[0][0]}, got {twice[0][1]}")
        if not all(found):
            have = ", ".join(w for w, f in zip(want, found, strict=True) if f) or "none of them"
            raise InputError(f"{path}: expected the columns {', '.join(want)} (body {short!r} "
                             f"has a mesh), got {have}")  # fmt: skip
        out[body] = [f[0] for f in found]
    return out


FRAME_OUTPUTS = {"position": 3, "rotation": 9}
"""Flattened outputs of a frame in a table of outputs (OpenSim's analyze(), a TableReporter):
``PATH|position_1`` to ``_3`` (its origin in ground), ``PATH|rotation_1`` to ``_9`` (its
rotation matrix in ground, row by row)."""


def frame_output_columns(path: Path, labels: list[str]) -> dict:
    """{frame path: {"position": (3,) indices, "rotation": (9,) indices}} of a table of outputs.

    A frame may have one output or both; each output must have all its columns, once.

    Raises
    ------
    InputError
        A frame output with columns missing or repeated.
    """
    groups: dict = {}
    for j, label in enumerate(labels):
        frame, bar, rest = label.rpartition("|")
        output, _, k = rest.rpartition("_")
        if bar and output in FRAME_OUTPUTS and k.isdigit():
            groups.setdefault(frame, {}).setdefault(output, []).append((int(k), j))
    out: dict = {}
    for frame, outputs in groups.items():
        for output, cols in outputs.items():
            n = FRAME_OUTPUTS[output]
            if sorted(k for k, _ in cols) != list(range(1, n + 1)):
                got = ", ".join(f"_{k}" for k, _ in sorted(cols))
                raise InputError(f"{path}: expected the columns {frame}|{output}_1 to _{n}, got "
                                 f"{got}")  # fmt: skip
            out.setdefault(frame, {})[output] = np.array([j for _, j in sorted(cols)])
    return out


def check_rotations(path: Path, rotations: np.ndarray, label: str, times: np.ndarray) -> None:
    """Refuse a (rows, 3, 3) stack that is not rotation matrices (to 1e-6), naming the time."""
    eye = np.eye(3)
    err = np.abs(np.einsum("rji,rjk->rik", rotations, rotations) - eye).max(axis=(1, 2))
    bad = (err > 1e-6) | (np.linalg.det(rotations) <= 0) | ~np.isfinite(err)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: {label}: expected a rotation matrix (orthonormal, "
                         f"determinant 1) at every row, got {rotations[i].ravel().tolist()} at "
                         f"time {times[i]:g}")  # fmt: skip


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def check_sweep(model, joint: str, lo: float, hi: float, steps: int, path: str) -> int:
    """The id of the swept joint of a MuJoCo model; refuse a bad name, type, range or count.

    Parameters
    ----------
    model : mujoco.MjModel
    joint : str
    lo, hi : float
        The sweep, rad for a hinge (the command converts degrees), model unit for a slide.
    steps : int
    path : str
        The model file, named in the messages.
    """
    import mujoco  # noqa: PLC0415

    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    if jid < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
        shown = ", ".join(n for n in names[:12] if n) + (", ..." if len(names) > 12 else "")
        raise InputError(f"{path}: --joint: expected a joint of the model ({shown}), got {joint!r}")
    if int(model.jnt_type[jid]) not in (
        int(mujoco.mjtJoint.mjJNT_HINGE),
        int(mujoco.mjtJoint.mjJNT_SLIDE),
    ):
        raise InputError(f"{path}: --joint: expected a hinge or slide joint, got {joint!r}")
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise InputError(f"{path}: --range: expected two finite numbers, got {lo} {hi}")
    if steps < 1 or steps > 1_000_000:
        raise InputError(f"{path}: --steps: expected a number from 1 to 1000000, got {steps}")
    return jid


def check_body_names(model, names: list[str], path: str) -> list[int]:
    """Ids of MuJoCo bodies named on the command line; refuse an unknown one."""
    import mujoco  # noqa: PLC0415

    ids = []
    for n in names:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
        if bid < 0:
            raise InputError(f"{path}: --body: expected a body of the model, got {n!r}")
        ids.append(bid)
    return ids
