"""Motion files: the pose of every body at every step, from a CSV file.

One row per step and body: ``step, body,`` then either 16 numbers (a 4x4 pose,
row-major) or 6 numbers ``tx, ty, tz, rx, ry, rz`` (a translation in the scene's unit
and a rotation vector in radians, the rotation applied first).  Steps are numbered
0, 1, 2, ... without gaps; a body that appears in the file must appear in every step,
and a body that never appears stays where its placement puts it.  A first row whose
first field is ``step`` is a header and is skipped; ``#`` starts a comment line.
One more column after the pose numbers (9 or 19 fields a row) is the motion's own
coordinate at that step (e.g. the drawer in mm), the same on every row of a step; a
header names it.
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
from .._validation.scene import POSE_COLUMNS, check_pose_numbers
from ..errors import InputError

MAX_COORDINATE = 1e6
"""Largest magnitude of a motion coordinate value."""


@dataclass(frozen=True, eq=False)
class Motion:
    """The motion of a scene.

    Attributes
    ----------
    poses : (steps, bodies, 4, 4) float
        ``poses[s, b]`` moves body ``b`` (after its placement) at step ``s``.
    coordinate : (steps,) float or None
        The motion's own coordinate at each step (the file's extra column), or None.
    coordinate_name, coordinate_unit : str
        What the coordinate is and its unit (``[motion] coordinate``, ``unit``; the
        name defaults to the column's header), "" when not given.
    """

    poses: np.ndarray
    coordinate: np.ndarray | None = None
    coordinate_name: str = ""
    coordinate_unit: str = ""

    @property
    def n_steps(self) -> int:
        return self.poses.shape[0]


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
    index = {n: i for i, n in enumerate(body_names)}
    rows: dict[tuple[int, int], np.ndarray] = {}
    coordinate: dict[int, float] = {}
    with_column: set[bool] = set()
    column_name = ""
    text = read_text(path, "a motion file (CSV)")
    lines = list(enumerate(csv.reader(io.StringIO(text, newline="")), start=1))
    for n, row in lines:
        row = [c.strip() for c in row]
        if not row or not any(row) or row[0].startswith("#"):
            continue
        if row[0].lower() == "step":
            column_name = row[-1] if len(row) in (9, 19) else ""
            continue
        where = f"{path}: line {n}"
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
            raise InputError(
                f"{where}: body: expected one of {', '.join(body_names)}, got {row[1]!r}"
            )
        names = POSE_COLUMNS[(len(row) - 2) // 2 * 2]
        numbers = np.array(
            [parse_number(c, f"{where}: {name}") for c, name in zip(row[2:], names, strict=False)]
        )
        if len(row) % 2:
            value = parse_number(row[-1], f"{where}: coordinate")
            _coordinate_value(coordinate, step, value, where)
        check_pose_numbers(numbers, where, names)
        key = (step, index[row[1]])
        if key in rows:
            raise InputError(f"{where}: expected one row per step and body, got a repeat")
        rows[key] = pose_matrix(numbers, path, f"line {n}")
    poses = _poses(rows, body_names, path)
    if not coordinate:
        return Motion(poses=poses)
    values = np.array([coordinate[s] for s in range(len(poses))])
    return Motion(poses=poses, coordinate=values, coordinate_name=column_name)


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


def _coordinate_value(values: dict, step: int, value: float, where: str) -> None:
    """Record the coordinate of ``step``; refuse a value that differs from its other rows'."""
    if not np.isfinite(value) or abs(value) > MAX_COORDINATE:
        raise InputError(f"{where}: coordinate: expected a number of magnitude <= 1e+06, "
                         f"got {value!r}")  # fmt: skip
    if values.setdefault(step, value) != value:
        raise InputError(f"{where}: coordinate: expected the same value on every row of step "
                         f"{step} ({values[step]!r}), got {value!r}")  # fmt: skip
