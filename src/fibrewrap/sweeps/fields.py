"""Scene fields a sweep can vary, named by path: where they are in the scene file, their values.

A path names one field of the scene file, ``KIND.NAME.FIELD``: ``fibre.TiCa1.origin.point``,
``fibre.*.material.B`` (every fibre), ``body.talus.placement.translation``,
``solver.tolerance``.  The fields that can be varied are those that leave the sphere
trees as they are (:data:`FIBRE_FIELDS`, :data:`BODY_FIELDS`, :data:`SOLVER_FIELDS`): a
tree is built in its body's own frame, so a varied placement reuses it.  A sample's
scene is the scene file's tables with the sampled values written in (:func:`apply`),
and is read back by :func:`fibrewrap.load_scene` like any scene file.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FIBRE_FIELDS = {
    "origin.point": 3,
    "insertion.point": 3,
    "radius": 1,
    "rest_length": 1,
    "reference_strain": 1,
    "material.A": 1,
    "material.B": 1,
    "material.stiffness": 1,
    "material.transition_strain": 1,
    "material.force_scale": 1,
}
"""Fields of a ``[[fibre]]`` that can be varied, with their sizes (3: a point)."""

BODY_FIELDS = {
    "placement.translation": 3,
    "placement.rotation": 3,
    "sphere.center": 3,
    "sphere.radius": 1,
}
"""Fields of a ``[[body]]`` that can be varied (a placement given as a table)."""

SOLVER_FIELDS = {"tolerance": 1, "attachment_clearance": 1}
"""Fields of ``[solver]`` that can be varied."""

MATERIAL_FIELDS = {
    "funk": ("A", "B"),
    "blankevoort": ("stiffness", "transition_strain"),
    "spline": ("force_scale",),
}
"""The material fields of each law (a polynomial's coefficients and a spline's points are
not varied)."""

DEFAULTS = {
    "placement.translation": [0.0, 0.0, 0.0],
    "placement.rotation": [0.0, 0.0, 0.0],
    "material.transition_strain": 0.06,
    "reference_strain": 0.0,
    "solver.tolerance": 1e-8,
}
"""Values of fields the scene file may leave out (as :func:`fibrewrap.load_scene` reads them)."""

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Target:
    """One field of one fibre, body or the solver, in the scene file's tables.

    Attributes
    ----------
    kind : {"fibre", "body", "solver"}
    index : int
        The fibre's or body's position in the scene (0 for the solver).
    field : str
        The field inside its table, e.g. ``origin.point``.
    size : int
        1 (a number) or 3 (a point or a vector).
    name : str
        The path with the fibre's or body's own name, e.g. ``fibre.TiCa1.origin.point``.
    value : (size,) float or None
        The scene's value (scene unit), None when the scene gives none and has no default.
    """

    kind: str
    index: int
    field: str
    size: int
    name: str
    value: np.ndarray | None


def _split_named(path: str, kind: str, names: list[str]) -> tuple[list[int], str, str]:
    """([indices], field, name) for ``KIND.NAME.FIELD``, NAME an item's name or ``*``.

    Names may contain dots: the longest name followed by a dot wins.
    """
    rest = path[len(kind) + 1 :]
    if rest.startswith("*."):
        return list(range(len(names))), rest[2:], "*"
    best = None
    for i, n in enumerate(names):
        if rest.startswith(n + ".") and (best is None or len(n) > len(names[best])):
            best = i
    if best is None:
        listed = ", ".join(names) + ", or *"
        raise ValueError(f"a path {kind}.NAME.FIELD with NAME one of {listed}")
    return [best], rest[len(names[best]) + 1 :], names[best]


def _table_value(table: dict, field: str):
    """The value at the dotted ``field`` of a TOML table, or None."""
    value = table
    for part in field.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def _fibre_target(scene, data, i: int, field: str) -> Target:
    table = data["fibre"][i]
    name = f"fibre.{scene.fibres[i].name}.{field}"
    if field.startswith("material."):
        law = table["material"]["law"]
        allowed = MATERIAL_FIELDS.get(law, ())
        if field.split(".", 1)[1] not in allowed:
            fields = ", ".join(f"material.{f}" for f in allowed) or (
                "none (its coefficients are not varied)")  # fmt: skip
            raise ValueError(f"a field of {name.rsplit('.', 2)[0]}'s law {law!r}: {fields}")
    if field == "reference_strain" and "rest_length" in table:
        raise ValueError(
            f"a field the scene gives: {name.rsplit('.', 1)[0]} has rest_length, vary that"
        )
    value = _table_value(table, field)
    if value is None and field == "rest_length":
        from ..simulate import rest_lengths  # noqa: PLC0415

        value = float(rest_lengths(scene)[i])  # from the reference strain, as a run sets it
    if value is None:
        value = DEFAULTS.get(field)
    return Target("fibre", i, field, FIBRE_FIELDS[field], name, _as_value(value))


def _body_target(scene, data, i: int, field: str) -> Target:
    table = data["body"][i]
    name = f"body.{scene.bodies[i].name}.{field}"
    section = field.split(".")[0]
    if section == "placement" and isinstance(table.get("placement"), list):
        raise ValueError(
            f"a placement given as {{ translation, rotation }}: {name.rsplit('.', 2)[0]} "
            "gives 16 numbers"
        )
    if section == "sphere" and "sphere" not in table:
        raise ValueError(f"a sphere body: {name.rsplit('.', 2)[0]} is not one")
    value = _table_value(table, field)
    if value is None:
        value = DEFAULTS.get(field)
    return Target("body", i, field, BODY_FIELDS[field], name, _as_value(value))


def _as_value(value) -> np.ndarray | None:
    return None if value is None else np.atleast_1d(np.asarray(value, dtype=float))


def resolve(path: str, scene, data: dict) -> tuple[list[Target], str]:
    """The fields a path names in a scene.

    Parameters
    ----------
    path : str
        ``fibre.NAME.FIELD``, ``fibre.*.FIELD``, ``body.NAME.FIELD``, ``body.*.FIELD`` or
        ``solver.FIELD``.
    scene : Scene
        The validated scene.
    data : dict
        The scene file's tables (as :mod:`tomllib` reads them).

    Returns
    -------
    targets : list of Target
        In the scene's order.
    name : str
        The path's item name (a fibre's or body's name, ``*``, or ``""`` for the solver).

    Raises
    ------
    ValueError
        With the text of what was expected (the caller names the file and the field).
    """
    if path.startswith("solver."):
        field = path[len("solver.") :]
        if field not in SOLVER_FIELDS:
            raise ValueError("a solver field: " + ", ".join(f"solver.{f}" for f in SOLVER_FIELDS))
        value = _table_value(data.get("solver", {}), field)
        value = DEFAULTS.get(f"solver.{field}") if value is None else value
        return [Target("solver", 0, field, 1, path, _as_value(value))], ""
    for kind, fields, items in (
        ("fibre", FIBRE_FIELDS, [f.name for f in scene.fibres]),
        ("body", BODY_FIELDS, [b.name for b in scene.bodies]),
    ):
        if not path.startswith(kind + "."):
            continue
        indices, field, name = _split_named(path, kind, items)
        if field not in fields:
            listed = ", ".join(fields)
            raise ValueError(f"a {kind} field that leaves the sphere trees as they are: {listed}")
        make = _fibre_target if kind == "fibre" else _body_target
        targets = []
        for i in indices:
            try:
                targets.append(make(scene, data, i, field))
            except ValueError:
                if name != "*":
                    raise  # with *, the items that lack the field are skipped
        if not targets:
            raise ValueError(f"a field some {kind} has: none has {field}")
        return targets, name
    raise ValueError("a path starting with fibre., body. or solver.")


def _set(table: dict, field: str, value) -> None:
    parts = field.split(".")
    for part in parts[:-1]:
        table = table.setdefault(part, {})
    table[parts[-1]] = value


def apply(data: dict, assignments: list[tuple[Target, np.ndarray]]) -> dict:
    """A copy of the scene file's tables with the given fields set.

    Parameters
    ----------
    data : dict
        The scene file's tables; not modified.
    assignments : list of (Target, (size,) float)
        The value each field gets (scene unit).

    Returns
    -------
    dict
        A rest length set replaces the fibre's reference strain.
    """
    out = copy.deepcopy(data)
    for target, value in assignments:
        v = [float(x) for x in np.atleast_1d(value)]
        plain = v[0] if target.size == 1 else v
        if target.kind == "solver":
            _set(out.setdefault("solver", {}), target.field, plain)
            continue
        table = out[target.kind][target.index]
        _set(table, target.field, plain)
        if target.field == "rest_length":
            table.pop("reference_strain", None)
    return out


def absolute_paths(data: dict, base: Path) -> dict:
    """A copy of the scene file's tables with every file path absolute (relative to ``base``).

    A sample's scene file is written in the sweep's folder; its meshes, ``.sph`` trees and
    motion file are the scene's own.
    """
    out = copy.deepcopy(data)

    def fix(ref):
        if not isinstance(ref, str) or ref.startswith("myo-sim:"):
            return ref
        return str((base / ref).resolve())

    for table in out.get("body", []) if isinstance(out.get("body"), list) else []:
        for key in ("mesh", "spheres"):
            if isinstance(table, dict) and key in table:
                table[key] = fix(table[key])
    motion = out.get("motion")
    if isinstance(motion, dict) and "file" in motion:
        motion["file"] = fix(motion["file"])
    return out


def columns(name: str, size: int) -> list[str]:
    """The column names of a parameter: ``NAME`` or ``NAME.x``, ``NAME.y``, ``NAME.z``."""
    return [name] if size == 1 else [f"{name}.{a}" for a in AXES]
