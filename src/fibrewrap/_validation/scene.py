"""Checks of a whole scene: what no single field shows (steps, sizes, bodies, materials)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .limits import (
    BYTES_PER_NODE,
    BYTES_PER_SAMPLE,
    BYTES_PER_TREE_SPHERE,
    COINCIDE,
    MAX_COORDINATE,
    MAX_FORCE,
    MAX_LABEL,
    fits_in_memory,
    tree_spheres,
)


def _world(poses: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(steps, 3): ``point`` (a body-frame point) in the world at every step; poses (s, 4, 4)."""
    return poses[:, :3, :3] @ point + poses[:, :3, 3]


def _poses(scene, body: int) -> np.ndarray:
    """(steps, 4, 4) world poses of one body: motion @ placement."""
    return scene.motion.poses[:, body] @ scene.bodies[body].placement


def check_scene(scene) -> None:
    """Checks of a loaded scene that need the motion: sizes and coincident attachments.

    Raises
    ------
    InputError
        A fibre or tree too big for the machine's memory (with the estimate), or a fibre
        whose origin and insertion are at the same world point at some step (closer than
        :data:`~.limits.COINCIDE`, an absolute tolerance in the scene's unit).
    """
    path = scene.path
    for i, b in enumerate(scene.bodies):
        if b.mesh is None:
            continue
        t = b.tree
        branching = 8 if t.method == "octree" else t.branching
        need = tree_spheres(t.levels, branching) * BYTES_PER_TREE_SPHERE
        need += t.samples * BYTES_PER_SAMPLE * (t.method != "octree")
        refusal = fits_in_memory(need)
        if refusal:
            raise InputError(f"{path}: body[{i}].tree: expected a tree that fits in memory, got "
                             f"levels = {t.levels}, branching = {branching}, samples = {t.samples} "
                             f"({refusal})")  # fmt: skip
    nodes = 0
    for i, f in enumerate(scene.fibres):
        nodes += f.spheres
        refusal = fits_in_memory(f.spheres * BYTES_PER_NODE)
        if refusal:
            raise InputError(f"{path}: fibre[{i}].spheres: expected a number of spheres that fits "
                             f"in memory, got {f.spheres} ({refusal})")  # fmt: skip
    refusal = fits_in_memory(nodes * BYTES_PER_NODE)
    if refusal:
        raise InputError(f"{path}: fibre: expected fibres that fit in memory, got {nodes} spheres "
                         f"in all ({refusal})")  # fmt: skip
    tol = COINCIDE[scene.units]
    straight = []
    for i, f in enumerate(scene.fibres):
        o = _world(_poses(scene, f.origin_body), f.origin_point)
        e = _world(_poses(scene, f.insertion_body), f.insertion_point)
        d = np.linalg.norm(e - o, axis=1)
        if not np.all(np.isfinite(d)):
            raise InputError(f"{path}: fibre[{i}]: expected finite world attachment points")
        close = np.flatnonzero(d <= tol)
        if len(close):
            s = int(close[0])
            raise InputError(
                f"{path}: fibre[{i}].insertion.point: expected a point at least {tol:g} "
                f"{scene.units} from the origin in the world at every step, got "
                f"{d[s]:.3g} {scene.units} at step {s}"
            )
        straight.append(d)
    # the fibre is at least as long as its straight line: a motion that stretches that line
    # to astronomical forces has no equilibrium to compute (exp(B e) overflows)
    for i, (f, d) in enumerate(zip(scene.fibres, straight, strict=True)):
        rest = f.rest_length if f.rest_length is not None else d[0] / (1.0 + f.reference_strain)
        force = np.abs(f.material.force(d / rest - 1.0))
        if not np.all(force <= MAX_FORCE):
            s = int(np.argmax(~(force <= MAX_FORCE)))
            name = "rest_length" if f.rest_length is not None else "reference_strain"
            raise InputError(f"{path}: fibre[{i}].{name}: expected a fibre whose straight line's "
                             f"force is <= {MAX_FORCE:g} N at every step, got {force[s]:.3g} N "
                             f"at step {s} (strain {d[s] / rest - 1.0:.3g})")  # fmt: skip


def _inside(kind: str, shape, points: np.ndarray) -> np.ndarray:
    """(n,) bool: which body-frame ``points`` lie inside a body (mesh, sphere or leaves)."""
    if len(points) == 0:
        return np.zeros(0, bool)
    if kind == "sphere":
        center, radius = shape
        return np.linalg.norm(points - center, axis=1) < radius * (1 - 1e-9)
    if kind == "leaves":
        centers, radii = shape
        out = np.zeros(len(points), bool)
        for k in range(0, len(points), 256):
            p = points[k : k + 256]
            d = np.linalg.norm(p[:, None, :] - centers[None], axis=2)
            out[k : k + 256] = (d < radii * (1 - 1e-9)).any(axis=1)
        return out
    from ..mesh import contains  # noqa: PLC0415

    lo, hi = shape.bounds
    box = np.all((points >= lo) & (points <= hi), axis=1)
    out = np.zeros(len(points), bool)
    if box.any():
        out[box] = contains(shape, points[box])
    return out


def check_attachments_outside_bodies(scene, loaded) -> None:
    """Refuse an attachment point that lies inside a body it is not attached to, at any step.

    Such a fibre has no start outside the bodies at that step (a fixed end cannot be
    lifted). Tested against the meshes (generalised winding number), exact spheres and
    ready ``.sph`` trees (their leaves), in each body's frame, before any tree is built.

    Parameters
    ----------
    scene : Scene
    loaded : list of (BodySpec, trimesh.Trimesh or None, str)
        What :func:`fibrewrap.scene.bodies.load_bodies` returned.

    Raises
    ------
    InputError
        ``FILE: fibre[i].origin.point: expected a point outside the other bodies at every
        step, got a point inside body 'NAME' at step S``.
    """
    shapes = []
    for i, (spec, mesh, _note) in enumerate(loaded):
        if mesh is not None:
            shapes.append(("mesh", mesh))
        elif spec.sphere_radius is not None:
            shapes.append(("sphere", (np.asarray(spec.sphere_center, float), spec.sphere_radius)))
        elif spec.spheres is not None:
            from ..spheretree import read_sph  # noqa: PLC0415

            try:
                c, r = (np.asarray(a, float) for a in read_sph(spec.spheres).leaves)
            except InputError as exc:
                raise InputError(f"{scene.path}: body[{i}].spheres: {exc}") from None
            shapes.append(("leaves", (c, r)))
        else:
            shapes.append(None)
    n_steps = scene.motion.n_steps
    first: tuple | None = None  # (fibre, end, step, body) of the first offender
    for b, shape in enumerate(shapes):
        if shape is None:
            continue
        inv = np.linalg.inv(_poses(scene, b))  # (steps, 4, 4) world -> body b
        for i, f in enumerate(scene.fibres):
            for end, (body, point) in enumerate(
                ((f.origin_body, f.origin_point), (f.insertion_body, f.insertion_point))
            ):
                if body == b or (first is not None and (i, end) > first[:2]):
                    continue
                world = _world(_poses(scene, body), point)
                local = np.einsum("sij,sj->si", inv[:, :3, :3], world) + inv[:, :3, 3]
                unique, back = np.unique(local, axis=0, return_inverse=True)
                hit = _inside(shape[0], shape[1], unique)[back.ravel()]
                if hit.any():
                    s = int(np.argmax(hit))
                    key = (i, end, s, b)
                    if first is None or key < first:
                        first = key
    if first is not None:
        i, end, s, b = first
        which = ("origin", "insertion")[end]
        at = f" at step {s}" if n_steps > 1 else ""
        raise InputError(
            f"{scene.path}: fibre[{i}].{which}.point: expected a point outside the other bodies "
            f"at every step, got a point inside body {scene.bodies[b].name!r}{at}"
        )


POSE_COLUMNS = {
    6: ("tx", "ty", "tz", "rx", "ry", "rz"),
    16: tuple(f"m{i}{j}" for i in range(4) for j in range(4)),
}
"""Names of the numbers of a motion row, for its messages."""


def check_pose_numbers(numbers: np.ndarray, where: str, names: tuple[str, ...]) -> None:
    """Refuse translations beyond MAX_LENGTH and rotation vectors beyond MAX_ROTATION.

    ``numbers`` are the 6 (translation, rotation vector) or 16 (a 4x4 matrix, row-major)
    numbers of a motion row; ``where`` starts the message (``FILE: line N``).
    """
    from .limits import MAX_LENGTH, MAX_ROTATION  # noqa: PLC0415

    if len(numbers) == 6:
        limits = [MAX_LENGTH] * 3 + [MAX_ROTATION] * 3
    else:
        limits = [
            MAX_LENGTH if j == 3 and i < 3 else 1.0 + 1e-6 for i in range(4) for j in range(4)
        ]
    for value, limit, name in zip(numbers, limits, names, strict=True):
        if abs(value) > limit:
            raise InputError(f"{where}: {name}: expected a number of magnitude <= {limit:g}, "
                             f"got {value:g}")  # fmt: skip
    if len(numbers) == 6 and np.linalg.norm(numbers[3:]) > MAX_ROTATION:
        raise InputError(f"{where}: rx, ry, rz: expected a rotation vector of norm <= "
                         f"{MAX_ROTATION:g} rad")  # fmt: skip


def check_bodies(scene, loaded) -> None:
    """The last input checks of a run, once the meshes are read; then say what repair did.

    Refuses attachment points inside other bodies
    (:func:`check_attachments_outside_bodies`). When the input is accepted, prints one
    line on stderr for each body whose open mesh ``repair = "close"`` closed (the solid
    the fibres wrap is then not the file's surface), and nothing else.

    Parameters
    ----------
    scene : Scene
    loaded : list of (BodySpec, trimesh.Trimesh or None, str)
        What :func:`fibrewrap.scene.bodies.load_bodies` returned.
    """
    import sys  # noqa: PLC0415

    check_attachments_outside_bodies(scene, loaded)
    for i, (spec, _mesh, note) in enumerate(loaded):
        if spec.mesh is not None and spec.repair == "close" and "filled" in note:
            print(f'{scene.path}: body[{i}].repair = "close": {note}', file=sys.stderr)


def check_mesh_scale(value, chk, where: str) -> tuple[float, float, float]:
    """``body.mesh_scale``: three finite, non-zero scale factors (OpenSim's scale_factors)."""
    scale = chk.vector(value, where, 3, high=1e6)
    if np.any(np.abs(scale) < 1e-6):
        chk.fail(where, "three scale factors of magnitude >= 1e-06", value)
    return tuple(float(s) for s in scale)


def _label_problem(text: str, empty: bool) -> str:
    """What is wrong with a coordinate's name or unit ("" for nothing): a one-line label."""
    if (not text and not empty) or len(text) > MAX_LABEL or not text.isprintable():
        return f"{'at most' if empty else '1 to'} {MAX_LABEL} printable characters"
    return ""


def check_column_header(row: list[str], where: str) -> str:
    """The name a motion file's header gives its coordinate column ("" for none)."""
    name = row[-1] if len(row) in (9, 19) else ""
    problem = _label_problem(name, empty=True)
    if problem:
        raise InputError(f"{where}: the coordinate column's name: expected {problem}, got {name!r}")
    return name


def check_coordinate_value(values: dict, step: int, value: float, where: str) -> None:
    """Record the coordinate column's value at ``step``; refuse a non-finite or huge value
    and one that differs from the value on the step's other rows."""
    if not np.isfinite(value) or abs(value) > MAX_COORDINATE:
        raise InputError(f"{where}: coordinate: expected a number of magnitude <= "
                         f"{MAX_COORDINATE:g}, got {value!r}")  # fmt: skip
    if values.setdefault(step, value) != value:
        raise InputError(f"{where}: coordinate: expected the same value on every row of step "
                         f"{step} ({values[step]!r}), got {value!r}")  # fmt: skip


def _label(chk, value, where: str, empty: bool) -> str:
    text = chk.string(value, where).strip()
    problem = _label_problem(text, empty)
    if problem:
        chk.fail(where, problem, text)
    return text


def check_coordinate(table: dict, chk, steps: int, column, header: str, motion_file: str):
    """The motion's coordinate, from ``[motion]`` and the motion file's coordinate column.

    ``[motion] coordinate`` is either a table ``{ name, unit, values }`` (values one a step;
    then the file has no coordinate column and ``[motion]`` no ``unit``) or a name, with
    ``unit`` beside it, for the file's column; the column alone is named by its header.

    Parameters
    ----------
    table : dict
        The scene's ``[motion]`` table.
    chk : Checker
    steps : int
        The motion's number of steps.
    column : (steps,) float or None
        The motion file's coordinate column.
    header : str
        Its name in the file's header ("" for none).
    motion_file : str
        The motion file as the scene names it, for the messages.

    Returns
    -------
    dict or None
        ``{"name", "unit", "values" (steps,) float64}``, None for no coordinate.
    """
    given = table.get("coordinate")
    if isinstance(given, dict):
        if column is not None:
            chk.fail("motion.coordinate", f"a name for the coordinate column of {motion_file} "
                     "(it has one), not a table of values as well", given)  # fmt: skip
        if "unit" in table:
            chk.fail("motion.unit", "no unit beside a motion.coordinate table (put it in the "
                     "table)", table["unit"])  # fmt: skip
        return _coordinate_table(given, chk, steps)
    if given is not None and not isinstance(given, str):
        chk.fail("motion.coordinate", "a name (string) or a table { name, unit, values }", given)
    if column is None:
        for key in ("coordinate", "unit"):
            if key in table:
                chk.fail(f"motion.{key}", f"a coordinate column in {motion_file} to name (a "
                         "last number on each row), or motion.coordinate = { name, unit, "
                         "values }", table[key])  # fmt: skip
        return None
    name = _label(chk, given, "motion.coordinate", False) if given is not None else header
    unit = _label(chk, table["unit"], "motion.unit", True) if "unit" in table else ""
    return {"name": name or "coordinate", "unit": unit, "values": np.asarray(column, np.float64)}


def _coordinate_table(value: dict, chk, steps: int) -> dict:
    """``[motion] coordinate = { name, unit, values }`` with one finite value a step."""
    where = "motion.coordinate"
    chk.keys(value, where, {"name", "unit", "values"}, {"name", "values"})
    name = _label(chk, value["name"], f"{where}.name", False)
    unit = _label(chk, value.get("unit", ""), f"{where}.unit", True)
    values = value["values"]
    expected = f"a list of {steps} numbers (one a step of the motion)"
    if not isinstance(values, list):
        chk.fail(f"{where}.values", expected, values)
    if len(values) != steps:
        chk.fail(f"{where}.values", f"{expected}, got {len(values)} values", show_got=False)
    numbers = [
        chk.number(v, f"{where}.values[{i}]", low=-MAX_COORDINATE, high=MAX_COORDINATE)
        for i, v in enumerate(values)
    ]
    return {"name": name, "unit": unit, "values": np.array(numbers, np.float64)}
