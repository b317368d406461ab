"""Motion files: the pose of every body at every step, from a CSV file.

One row per step and body: ``step, body,`` then either 16 numbers (a 4x4 pose,
row-major) or 6 numbers ``tx, ty, tz, rx, ry, rz`` (a translation in the scene's unit
and a rotation vector in radians, the rotation applied first).  Steps are numbered
0, 1, 2, ... without gaps; a body that appears in the file must appear in every step,
and a body that never appears stays where its placement puts it.  A first row whose
first field is ``step`` is a header and is skipped; ``#`` starts a comment line.
One more column after the pose numbers (9 or 19 fields a row) is the motion's own
coordinate at that step (e.g. the drawer in mm), the same on every row of a step; a
header names it.  The scene's ``[motion]`` table names it too, or gives the values
itself: :func:`fibrewrap.scene.schema.load_scene` makes the scene's one
:class:`Coordinate` of both.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .._validation import parse_int, parse_number, read_text
from .._validation.limits import BYTES_PER_POSE, fits_in_memory
from .._validation.scene import (
    POSE_COLUMNS,
    check_column_header,
    check_coordinate_value,
    check_pose_numbers,
)
from ..errors import InputError


@dataclass(frozen=True, eq=False)
class Motion:
    """The motion of a scene.

    Attributes
    ----------
    poses : (steps, bodies, 4, 4) float
        ``poses[s, b]`` moves body ``b`` (after its placement) at step ``s``.
    """

    poses: np.ndarray

    @property
    def n_steps(self) -> int:
        return self.poses.shape[0]


STEP = "step"
"""The name of the coordinate of a motion that has none of its own: the step number."""


@dataclass(frozen=True, eq=False)
class Coordinate:
    """The coordinate a motion is swept over: its name, unit and value at each step.

    The x axis of the report's plots and the ``time`` column of ``lengths.sto`` and
    ``forces.sto`` (where it increases).  A scene's is ``Scene.coordinate``, made by
    :func:`fibrewrap.scene.schema.load_scene` from ``[motion] coordinate`` (a table with
    its values, or a name and ``unit`` for the motion file's last column) or the column
    alone; :meth:`steps` is the step number, for a motion without one.

    Attributes
    ----------
    name : str
        E.g. ``"anterior drawer"``, ``"knee flexion"``, ``"time"``.
    unit : str
        E.g. ``"mm"``, ``"deg"``, ``"s"``; "" for none.
    values : (steps,) float64
        Finite, one a step of the motion.
    """

    name: str
    unit: str
    values: np.ndarray

    @classmethod
    def steps(cls, n_steps: int) -> Coordinate:
        """The step number 0, 1, ..., ``n_steps - 1`` as a coordinate (no unit)."""
        return cls(STEP, "", np.arange(n_steps, dtype=np.float64))

    @property
    def is_step(self) -> bool:
        return self.name == STEP and not self.unit

    @property
    def label(self) -> str:
        """The axis label with its unit, e.g. ``"anterior drawer (mm)"``."""
        return f"{self.name} ({self.unit})" if self.unit else self.name

    def at(self, step: int) -> str:
        """The coordinate at ``step`` as text, e.g. ``"anterior drawer 3.5 mm"``."""
        if self.is_step:
            return f"step {step}"
        return f"{self.name} {self.values[step]:.4g} {self.unit}".rstrip()


def pose_matrix(numbers: np.ndarray, path: Path | str = "", where: str = "") -> np.ndarray:
    """A (4, 4) rigid pose from 16 numbers (row-major) or 6 (translation, rotation vector).

    Parameters
    ----------
    numbers : (16,) or (6,) float
    path, where : str
        Named in the error when the 16 numbers are not a rigid transform.

    Returns
    -------
    (4, 4) float
    """
    numbers = np.asarray(numbers, dtype=float)
    if numbers.shape == (6,):
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_rotvec(numbers[3:]).as_matrix()
        pose[:3, 3] = numbers[:3]
        return pose
    if numbers.shape != (16,):
        raise ValueError(f"pose: expected 6 or 16 numbers, got shape {numbers.shape}")
    pose = numbers.reshape(4, 4)
    rot = pose[:3, :3]
    if (
        not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6)
        or np.linalg.det(rot) <= 0
        or not np.allclose(pose[3], [0, 0, 0, 1])
    ):
        raise InputError(
            f"{path}: {where}: expected a rigid transform (orthonormal rotation, "
            "det +1, last row 0 0 0 1)"
        )
    return pose


def read_motion(path: Path, body_names: list[str]) -> Motion:
    """Read a motion CSV file (format in the module docstring).

    Parameters
    ----------
    path : Path
    body_names : list of str
        The scene's bodies, in order.

    Returns
    -------
    Motion
        With ``poses`` (steps, len(body_names), 4, 4).

    Raises
    ------
    InputError
        Naming the file, the line and what was expected.
    """
    return read_motion_file(path, body_names)[0]


def read_motion_file(path: Path, body_names: list[str]) -> tuple[Motion, np.ndarray | None, str]:
    """A motion CSV file's poses and its coordinate column (see :func:`read_motion`).

    Returns
    -------
    motion : Motion
    column : (steps,) float64 or None
        The last column's value at each step, None for a file without one.
    header : str
        The header's name of that column ("" for none).
    """
    index = {n: i for i, n in enumerate(body_names)}
    rows: dict[tuple[int, int], np.ndarray] = {}
    column: dict[int, float] = {}
    with_column: set[bool] = set()
    header = ""
    text = read_text(path, "a motion file (CSV)")
    for n, row in enumerate(csv.reader(io.StringIO(text, newline="")), start=1):
        row = [c.strip() for c in row]
        if not row or not any(row) or row[0].startswith("#"):
            continue
        where = f"{path}: line {n}"
        if row[0].lower() == "step":
            header = check_column_header(row, where)
            continue
        step, body, numbers, value = _row(row, where, index, body_names, with_column)
        if value is not None:
            check_coordinate_value(column, step, value, where)
        if (step, body) in rows:
            raise InputError(f"{where}: expected one row per step and body, got a repeat")
        rows[(step, body)] = pose_matrix(numbers, path, f"line {n}")
    poses = _poses(rows, body_names, path)
    values = np.array([column[s] for s in range(len(poses))], np.float64) if column else None
    return Motion(poses=poses), values, header


def _row(row: list[str], where: str, index: dict, body_names: list[str], with_column: set):
    """(step, body index, pose numbers (6,) or (16,), coordinate or None) of one data row."""
    if len(row) not in (8, 9, 18, 19):
        raise InputError(
            f"{where}: expected step, body, 6 or 16 numbers and an optional coordinate, "
            f"got {len(row)} fields"
        )
    with_column.add(len(row) in (9, 19))
    if len(with_column) > 1:
        raise InputError(f"{where}: expected the coordinate column on every row or none")
    step = parse_int(row[0], f"{where}: step")
    if step < 0:
        raise InputError(f"{where}: step: expected an integer >= 0, got {step}")
    refusal = fits_in_memory((step + 1) * max(1, len(body_names)) * BYTES_PER_POSE)
    if refusal:
        raise InputError(f"{where}: step: expected a step number that fits in memory, got "
                         f"{step} (the poses of steps 0 to {step}: {refusal})")  # fmt: skip
    if row[1] not in index:
        raise InputError(f"{where}: body: expected one of {', '.join(body_names)}, got {row[1]!r}")
    names = POSE_COLUMNS[(len(row) - 2) // 2 * 2]
    numbers = np.array(
        [parse_number(c, f"{where}: {name}") for c, name in zip(row[2:], names, strict=False)]
    )
    check_pose_numbers(numbers, where, names)
    value = parse_number(row[-1], f"{where}: coordinate") if len(row) % 2 else None
    return step, index[row[1]], numbers, value


def _poses(rows: dict, body_names: list[str], path: Path) -> np.ndarray:
    """(steps, bodies, 4, 4) from ``{(step, body): pose}``; steps without gaps, bodies in all."""
    if not rows:
        raise InputError(f"{path}: expected at least one step, got none")
    steps = sorted({s for s, _ in rows})
    n_steps = steps[-1] + 1
    if len(steps) < n_steps:
        missing = sorted(set(range(n_steps)) - set(steps))
        raise InputError(
            f"{path}: step: expected steps 0 to {n_steps - 1} without gaps, missing {missing[:5]}"
        )
    poses = np.broadcast_to(np.eye(4), (n_steps, len(body_names), 4, 4)).copy()
    for b in sorted({b for _, b in rows}):
        absent = [s for s in range(n_steps) if (s, b) not in rows]
        if absent:
            raise InputError(
                f"{path}: step {absent[0]}: expected a row for body {body_names[b]!r} "
                "(it moves in other steps)"
            )
        for s in range(n_steps):
            poses[s, b] = rows[(s, b)]
    return poses
