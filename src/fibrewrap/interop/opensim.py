"""``fibrewrap from-opensim``: an OpenSim model (and motion) as a fibrewrap scene and motion file.

Each ``Mesh`` of the model becomes a body whose frame is the mesh's own frame (the body
or offset frame it is attached to), each ligament a fibre from its first to its last
path point (the points between are ``via`` hints), with the slack length as rest length
and OpenSim's force law.  The motion file gives each body's pose at every row of the
motion, from OpenSim's kinematics.  What is not imported is named, one line each, in the
scene's comments and in :attr:`ImportResult.skipped`.
"""

from __future__ import annotations

import fnmatch
import os
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .osim import OsimModel, read_osim
from .toml_out import toml_value


@dataclass
class ImportResult:
    """What :func:`import_opensim` wrote and left out.

    Attributes
    ----------
    scene, motion : Path
        The files written.
    bodies, fibres : list of str
        Their names in the scene.
    skipped : list of str
        One line for each thing not imported (and why).
    steps : int
        Rows of the motion file.
    """

    scene: Path
    motion: Path
    bodies: list = field(default_factory=list)
    fibres: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    steps: int = 1


@dataclass(frozen=True)
class _Body:
    name: str
    mesh: object  # OsimMesh
    body: str  # OpenSim body path
    to_mesh: np.ndarray  # (4, 4): body frame -> mesh frame
    repair: str


def _scene_bodies(model: OsimModel, skipped: list) -> list[_Body]:
    """One scene body per readable mesh; names from the OpenSim body (and mesh, if several)."""
    from ..mesh import load_mesh  # noqa: PLC0415

    per_body: dict[str, int] = {}
    for m in model.meshes:
        b = model.frames[m.frame].body
        per_body[b] = per_body.get(b, 0) + 1
    out, used = [], set()
    for m in model.meshes:
        frame = model.frames[m.frame]
        short = frame.body.rsplit("/", 1)[-1]
        name = short if per_body[frame.body] == 1 else f"{short}_{Path(m.file).stem}"
        while name in used:
            name += "_"
        repair = "refuse"
        try:
            load_mesh(m.file, mesh_units=model.units, units=model.units)
        except InputError as exc:
            if "closed surface" not in str(exc):
                skipped.append(f"mesh {m.name!r} ({m.file.name}): cannot be used: {exc}")
                continue
            repair = "close"
        used.add(name)
        out.append(_Body(name, m, frame.body, np.linalg.inv(frame.in_body), repair))
    return out


def _attach(model, bodies: list[_Body], frame: str, location) -> tuple[str, np.ndarray] | None:
    """(scene body name, point in its frame) of a path point, or None: no mesh on that body."""
    body, p = model.point_in_body(frame, location)
    for b in bodies:
        if b.body == body:
            return b.name, (b.to_mesh @ np.append(p, 1.0))[:3]
    return None


def _fibre_lines(model, bodies, lig, spheres: int, radius: float, skipped: list) -> list[str]:
    """The ``[[fibre]]`` table of one ligament, or [] (the reason in ``skipped``)."""
    ends = [_attach(model, bodies, f, p) for f, p in (lig.points[0], lig.points[-1])]
    if None in ends:
        which = "origin" if ends[0] is None else "insertion"
        skipped.append(f"{lig.kind} {lig.name!r}: its {which} is on a body without a mesh")
        return []
    via = []
    for k, (f, p) in enumerate(lig.points[1:-1], start=1):
        got = _attach(model, bodies, f, p)
        if got is None:
            skipped.append(
                f"{lig.kind} {lig.name!r}: path point {k} on a body without a mesh, not a via hint"
            )
        else:
            via.append(got)
    lines = [f"\n# {lig.kind} {lig.name}: {len(lig.points)} path points"]
    if lig.wraps:
        lines.append(
            f"# OpenSim wraps it over {', '.join(lig.wraps)} (not imported: "
            "fibrewrap wraps the bones)"
        )
    lines += ["[[fibre]]", f"name = {toml_value(lig.name)}"]
    for key, (b, p) in (("origin", ends[0]), ("insertion", ends[1])):
        lines.append(f"{key} = {{ body = {toml_value(b)}, point = {toml_value(list(p))} }}")
    lines += [
        f"spheres = {spheres}",
        f"radius = {toml_value(radius)}",
        f"material = {toml_value(lig.material)}",
        f"rest_length = {toml_value(lig.slack_length)}",
    ]
    if via:
        items = ", ".join(
            f"{{ body = {toml_value(b)}, point = {toml_value(list(p))} }}" for b, p in via
        )
        lines.append(f"via = [{items}]")
    return lines


def _motion(model, motion_path, bodies: list[_Body]):
    """(times or None, poses (rows, bodies, 4, 4), notes, source) for the scene bodies' frames.

    A file of body poses (a BodyKinematics positions file, a table of frame outputs) is
    read as it is; any other motion file is coordinates, posed with OpenSim's kinematics.
    """
    from .._validation.interop import read_storage  # noqa: PLC0415
    from .osim_kinematics import default_poses, motion_poses  # noqa: PLC0415
    from .osim_poses import pose_file_kind, pose_file_poses  # noqa: PLC0415

    frames = [b.mesh.frame for b in bodies]
    if motion_path is None:
        return (None, *default_poses(model.path, frames), "the model's default coordinates")
    storage = read_storage(motion_path)
    if pose_file_kind(model, storage[1]) is not None:
        return pose_file_poses(model, motion_path, storage, frames)
    times, poses, notes = motion_poses(model.path, motion_path, frames)
    return times, poses, notes, f"OpenSim's kinematics over {motion_path.name}"


def _write_motion(path: Path, names: list[str], poses: np.ndarray) -> None:
    rows = ["step,body," + ",".join(f"m{i}{j}" for i in range(4) for j in range(4))]
    for s in range(poses.shape[0]):
        for b, name in enumerate(names):
            rows.append(f"{s},{name}," + ",".join(repr(float(v)) for v in poses[s, b].ravel()))
    path.write_text("\n".join(rows) + "\n")


def import_opensim(
    model_path,
    out_dir,
    *,
    motion=None,
    ligaments: list[str] | None = None,
    spheres: int = 40,
    radius: float | None = None,
) -> ImportResult:
    """Write ``out_dir/scene.toml`` and ``out_dir/motion.csv`` from an OpenSim model.

    Parameters
    ----------
    model_path : str or Path
        The ``.osim`` file.
    out_dir : str or Path
        Where the scene and motion are written (created).
    motion : str or Path or None
        A ``.mot``/``.sto`` of coordinate values (or a states file), posed with OpenSim's
        kinematics; or a file of body poses, read as it is: a BodyKinematics positions
        file or a table of frame outputs (:mod:`.osim_poses`).  None: one step at the
        model's default coordinates.
    ligaments : list of str or None
        Glob patterns of the ligaments to import (default all).
    spheres : int
        Spheres of each fibre (>= 3).
    radius : float or None
        Sphere radius in the model's unit; default 0.8 mm.

    Returns
    -------
    ImportResult
    """
    model_path, out = Path(model_path), Path(out_dir)
    if spheres < 3:
        raise InputError(f"--spheres: expected an integer >= 3, got {spheres}")
    model = read_osim(model_path)
    if radius is None:
        radius = 0.0008 if model.units == "m" else 0.8
    if not radius > 0:
        raise InputError(f"--radius: expected a number > 0, got {radius}")
    skipped = list(model.skipped)
    bodies = _scene_bodies(model, skipped)
    if not bodies:
        raise InputError(
            f"{model_path}: expected at least one Mesh geometry that can be "
            f"read, got none ({'; '.join(skipped[:3])})"
        )
    patterns = ligaments or ["*"]
    chosen = [g for g in model.ligaments if any(fnmatch.fnmatchcase(g.name, p) for p in patterns)]
    fibre_lines = [_fibre_lines(model, bodies, g, spheres, radius, skipped) for g in chosen]
    fibres = [g.name for g, lines in zip(chosen, fibre_lines, strict=True) if lines]
    if not fibres:
        raise InputError(
            f"{model_path}: expected ligaments ({', '.join(patterns)}) that can be "
            f"imported, got none ({'; '.join(skipped[-3:]) or 'no ligaments'})"
        )
    times, poses, notes, source = _motion(model, None if motion is None else Path(motion), bodies)
    skipped += notes
    out.mkdir(parents=True, exist_ok=True)
    text = _scene_text(model, bodies, fibre_lines, skipped, times, out, source)
    (out / "scene.toml").write_text(text)
    _write_motion(out / "motion.csv", [b.name for b in bodies], poses)
    return ImportResult(
        out / "scene.toml",
        out / "motion.csv",
        [b.name for b in bodies],
        fibres,
        skipped,
        int(poses.shape[0]),
    )


def _scene_text(model, bodies, fibre_lines, skipped, times, out: Path, source: str) -> str:
    """The scene file: header comments, bodies, fibres, motion."""
    about = (
        f"Imported from the OpenSim model {model.path.name} ({model.name!r}) by fibrewrap "
        f"from-opensim. Lengths in {model.units} as in the model; forces in N. Each body's "
        "frame is the frame its mesh is attached to in the model; motion.csv gives that "
        f"frame's pose in ground at each step, from {source}. Ligament laws: "
        "Blankevoort1991Ligament as in OpenSim, F = k e^2 / (2 e_t) below e_t, k (e - e_t / 2) "
        "above, tension only; rest length = slack_length. Ligament as in OpenSim, F = "
        "pcsa_force f(1 + e) above the resting length (its force_length_curve f, OpenSim's "
        "default SimmSpline where the file has none), tension only."
    )
    lines = [f"# {line}" for line in textwrap.wrap(about, 88)]
    if model.wrap_objects:
        lines.append("#\n# Wrap objects of the model (not imported: fibrewrap wraps the bones):")
        lines += [f"#   {w}" for w in model.wrap_objects]
    if skipped:
        lines.append("#\n# Not imported:")
        lines += [f"#   {s}" for s in skipped]
    lines += ["", f"units = {toml_value(model.units)}"]
    for b in bodies:
        lines += [
            "",
            "[[body]]",
            f"name = {toml_value(b.name)}",
            f"mesh = {toml_value(os.path.relpath(b.mesh.file, out))}",
            f"mesh_units = {toml_value(model.units)}",
        ]
        if b.mesh.scale != (1.0, 1.0, 1.0):
            lines.append(f"mesh_scale = {toml_value(list(b.mesh.scale))}")
        if b.repair == "close":
            lines += ["# the mesh is open: its holes are closed", 'repair = "close"']
    for fl in fibre_lines:
        lines += fl
    lines += ["", "[motion]", 'file = "motion.csv"']
    if times is not None:
        lines.append(
            "coordinate = "
            + toml_value({"name": "time", "unit": "s", "values": [float(t) for t in times]})
        )
    return "\n".join(lines) + "\n"
