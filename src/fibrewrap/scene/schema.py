"""The scene file (TOML): its schema, its validation and the frozen dataclasses it becomes.

A scene names its length unit, its bodies (a mesh turned into a sphere tree, a ready
``.sph`` tree, or one exact sphere), its fibres (attachments, spheres, material, rest
length), its motion and its solver options.  :func:`load_scene` checks the whole file
before any work is done and raises :class:`fibrewrap.errors.InputError` with one line
``FILE: FIELD: expected WHAT, got VALUE`` for the first problem it finds.

The schema, field by field, is in ``docs/scene.md``.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import Checker, check_scene, read_text
from .._validation.api import polynomial_problem, spline_curve_problem, spline_points_problem
from .._validation.limits import (
    MAX_FORCE,
    MAX_FUNK_B,
    MAX_ITERATIONS,
    MAX_ROTATION,
    MAX_STRAIN,
    MAX_TRANSITION_STRAIN,
    MIN_FORCE,
    MIN_FUNK_B,
    TOL_MAX,
    TREE_LIMITS,
)
from .._validation.scene import check_coordinate, check_mesh_scale
from ..errors import InputError
from .motion import Coordinate, Motion, pose_matrix, read_motion_file

LENGTH_UNITS = {"mm": 1.0e-3, "m": 1.0}
"""Length units a scene or a mesh may be in, with their size in metres."""

TREE_METHODS = ("burst", "hubbard", "octree")
MATERIAL_LAWS = ("funk", "polynomial", "blankevoort", "spline")
MYO_SIM_PREFIX = "myo-sim:"
REPAIRS = ("refuse", "close")
"""``body.repair``: refuse an open mesh (default), or close its holes."""
SPLINE_FIELDS = {"law", "x", "y", "force_scale", "degree"}
"""Fields of ``law = "spline"`` (always tension-only, as OpenSim's Ligament)."""
CONTACTS = ("leaves", "mesh")
SIDES = ("left", "right")
"""``side``: the limb's side, in OpenSim's ground axes (+x anterior, +y superior, +z to the
subject's right): +z is medial for a left limb, lateral for a right one."""
DEFAULT_SIDE = "left"
"""``solver.contact``: the leaf spheres (default) or the meshes themselves."""


@dataclass(frozen=True)
class TreeSpec:
    """How to build a body's sphere tree from its mesh (see :func:`fibrewrap.build_tree`)."""

    method: str = "burst"
    levels: int = 5
    branching: int = 6
    samples: int = 500
    seed: int = 0


@dataclass(frozen=True, eq=False)
class BodySpec:
    """A rigid body of a scene, in its own frame and the scene's length unit.

    Exactly one of ``mesh``, ``spheres`` and ``sphere_radius`` is set.

    Attributes
    ----------
    name : str
    mesh : Path or None
        The triangle mesh (resolved path); its unit is ``mesh_units``.
    component : int or None
        Keep only this connected component of the mesh (largest first).
    repair : str
        ``"refuse"``: an open mesh is refused; ``"close"``: its holes are closed.
    tree : TreeSpec
        How to turn the mesh into a sphere tree.
    spheres : Path or None
        A ready sphere tree in Bradshaw's ``.sph`` format, in the scene's unit.
    sphere_center : (3,) float or None
    sphere_radius : float or None
        One exact sphere, in the scene's unit.
    placement : (4, 4) float
        The body frame in the world (scene) frame at rest; the motion acts on top of it.
    mesh_scale : (3,) float
        Scale factors of the mesh along its x, y, z (OpenSim's ``scale_factors``),
        applied after the unit conversion.
    """

    name: str
    mesh: Path | None = None
    mesh_ref: str = ""
    mesh_units: str = "mm"  # load_scene's default: the scene's units
    component: int | None = None
    repair: str = "refuse"
    tree: TreeSpec = field(default_factory=TreeSpec)
    spheres: Path | None = None
    sphere_center: np.ndarray | None = None
    sphere_radius: float | None = None
    placement: np.ndarray = field(default_factory=lambda: np.eye(4))
    mesh_scale: tuple = (1.0, 1.0, 1.0)


@dataclass(frozen=True, eq=False)
class FibreSpec:
    """A fibre of a scene: attachments in body frames, spheres, material, rest length.

    Attributes
    ----------
    origin_body, insertion_body : int
        Indices into ``Scene.bodies``.
    origin_point, insertion_point : (3,) float
        Attachment points in the frame of their body, scene unit.
    spheres : int
        Number of nodes (spheres), at least 3.
    radius : float
        Sphere radius, scene unit.
    material : Polynomial, Funk, Blankevoort or Spline
        Force law F(strain) in N.
    reference_strain : float or None
        Strain of the straight fibre at the first step (sets the rest length), or
    rest_length : float or None
        the rest length of the whole fibre, scene unit.
    via : tuple of (int, (3,) float)
        Via points (body index, point in that body's frame, scene unit) that a cold start
        passes through in order: the side of each bone the fibre starts on.
    """

    name: str
    origin_body: int
    origin_point: np.ndarray
    insertion_body: int
    insertion_point: np.ndarray
    spheres: int
    radius: float
    material: Any
    reference_strain: float | None = None
    rest_length: float | None = None
    via: tuple = ()


@dataclass(frozen=True)
class SolverSpec:
    """Options passed to :func:`fibrewrap.solve_equilibrium` at every step."""

    tolerance: float = 1e-8
    max_iterations: int = 200
    attachment_clearance: float | None = None
    # "leaves": fibres rest on the leaf spheres of the bones' trees; "mesh": on the meshes
    # themselves, the leaves only finding candidates (fibrewrap.contact.triangles)
    contact: str = "leaves"


@dataclass(frozen=True, eq=False)
class Scene:
    """A validated scene.

    Attributes
    ----------
    path : Path
        The scene file.
    units : str
        ``"mm"`` or ``"m"``: the unit of every length in the scene; forces are N.
    bodies : tuple of BodySpec
    fibres : tuple of FibreSpec
    motion : Motion
        ``motion.poses`` is (steps, bodies, 4, 4): the motion of each body at each step,
        applied on top of its placement (world = pose @ placement @ body point).
    solver : SolverSpec
    coordinate : Coordinate or None
        The motion's own coordinate at each step (a drawer, a joint angle, a time), from
        ``[motion] coordinate`` and the motion file's coordinate column; the x axis of the
        report's plots and the first column of ``lengths.sto`` and ``forces.sto``.
    digest : str
        SHA-256 of the scene file and the motion file, to tie results to their input.
    side : str
        ``"left"`` or ``"right"``: the limb's side (:data:`SIDES`), which names the
        pictures' views (the medial view looks from +z for a left limb, from -z for a
        right one).
    """

    path: Path
    units: str
    bodies: tuple[BodySpec, ...]
    fibres: tuple[FibreSpec, ...]
    motion: Motion
    solver: SolverSpec
    digest: str
    coordinate: Coordinate | None = None
    side: str = DEFAULT_SIDE

    @property
    def body_names(self) -> list[str]:
        return [b.name for b in self.bodies]

    def body_pose(self, step: int, body: int) -> np.ndarray:
        """The (4, 4) world pose of ``body``'s frame at ``step``: motion @ placement."""
        return self.motion.poses[step, body] @ self.bodies[body].placement


def _resolve_mesh(ref: str, base: Path, chk: Checker, where: str) -> Path:
    """The path of a mesh named in a scene: relative to the scene, or ``myo-sim:NAME``."""
    if ref.startswith(MYO_SIM_PREFIX):
        name = ref[len(MYO_SIM_PREFIX) :]
        try:
            import myo_sim  # noqa: PLC0415 (optional: only scenes naming it need it)
        except ImportError:
            chk.fail(where, "the myo-sim package to be installed (pip install myo-sim)", ref)
        path = Path(myo_sim.__file__).parent / "models" / "meshes" / name
    else:
        path = (base / ref).resolve()
    if not path.is_file():
        chk.fail(where, "an existing mesh file", ref)
    return path


def _read_placement(value: Any, chk: Checker, where: str) -> np.ndarray:
    """A placement: ``{translation = [3], rotation = [3] (rotation vector, rad)}`` or 16 numbers."""
    if isinstance(value, list):
        if len(value) != 16:
            chk.fail(where, "16 numbers (a 4x4 matrix, row-major) or a table", value)
        return pose_matrix(chk.vector(value, where, 16), chk.path, where)
    chk.keys(value, where, {"translation", "rotation"})
    numbers = np.zeros(6)
    if "translation" in value:
        numbers[:3] = chk.vector(value["translation"], f"{where}.translation")
    if "rotation" in value:
        numbers[3:] = chk.vector(value["rotation"], f"{where}.rotation", high=MAX_ROTATION)
    return pose_matrix(numbers, chk.path, where)


def _read_body(table: dict, i: int, base: Path, chk: Checker, units: str) -> BodySpec:
    where = f"body[{i}]"
    chk.keys(
        table,
        where,
        {
            "name",
            "mesh",
            "mesh_units",
            "component",
            "tree",
            "repair",
            "spheres",
            "sphere",
            "placement",
            "mesh_scale",
        },
        {"name"},
    )
    name = chk.string(table["name"], f"{where}.name")
    if not name:
        chk.fail(f"{where}.name", "a non-empty string", name)
    sources = [k for k in ("mesh", "spheres", "sphere") if k in table]
    if len(sources) != 1:
        chk.fail(where, "exactly one of mesh, spheres, sphere", sources or "none")
    placement = np.eye(4)
    if "placement" in table:
        placement = _read_placement(table["placement"], chk, f"{where}.placement")
    kwargs: dict[str, Any] = {"name": name, "placement": placement}
    if "mesh" in table:
        ref = chk.string(table["mesh"], f"{where}.mesh")
        kwargs["mesh"] = _resolve_mesh(ref, base, chk, f"{where}.mesh")
        kwargs["mesh_ref"] = ref
        kwargs["mesh_units"] = chk.string(
            table.get("mesh_units", units), f"{where}.mesh_units", tuple(LENGTH_UNITS)
        )
        if "component" in table:
            kwargs["component"] = chk.number(
                table["component"], f"{where}.component", integer=True, nonneg=True
            )
        tree = table.get("tree", {})
        chk.keys(tree, f"{where}.tree", {"method", "levels", "branching", "samples", "seed"})
        params = {}
        for key, default in (("levels", 5), ("branching", 6), ("samples", 500), ("seed", 0)):
            lo, hi = TREE_LIMITS[key]
            params[key] = chk.number(
                tree.get(key, default), f"{where}.tree.{key}", integer=True, low=lo, high=hi
            )
        kwargs["tree"] = TreeSpec(
            method=chk.string(tree.get("method", "burst"), f"{where}.tree.method", TREE_METHODS),
            **params,
        )
        kwargs["repair"] = chk.string(table.get("repair", "refuse"), f"{where}.repair", REPAIRS)
        if "mesh_scale" in table:
            kwargs["mesh_scale"] = check_mesh_scale(table["mesh_scale"], chk, f"{where}.mesh_scale")
    else:
        for key in ("mesh_units", "component", "tree", "repair", "mesh_scale"):
            if key in table:
                chk.fail(f"{where}.{key}", "no such field without mesh", table[key])
    if "spheres" in table:
        ref = chk.string(table["spheres"], f"{where}.spheres")
        path = (base / ref).resolve()
        if not path.is_file():
            chk.fail(f"{where}.spheres", "an existing .sph file", ref)
        kwargs["spheres"] = path
    if "sphere" in table:
        sph = table["sphere"]
        chk.keys(sph, f"{where}.sphere", {"center", "radius"}, {"center", "radius"})
        kwargs["sphere_center"] = chk.vector(sph["center"], f"{where}.sphere.center")
        kwargs["sphere_radius"] = float(
            chk.length(sph["radius"], f"{where}.sphere.radius", positive=True)
        )
    return BodySpec(**kwargs)


def _read_material(table: Any, chk: Checker, where: str):
    """A material table -> a Polynomial, Funk, Blankevoort or Spline instance."""
    import fibrewrap as materials  # the public Funk, Polynomial, Blankevoort

    chk.keys(
        table,
        where,
        {"law", "A", "B", "coefficients", "stiffness", "transition_strain", "tension_only"}
        | SPLINE_FIELDS,
        {"law"},
    )
    law = chk.string(table["law"], f"{where}.law", MATERIAL_LAWS)
    allowed = {
        "funk": {"law", "A", "B", "tension_only"},
        "polynomial": {"law", "coefficients", "tension_only"},
        "blankevoort": {"law", "stiffness", "transition_strain", "tension_only"},
        "spline": SPLINE_FIELDS,
    }[law]
    for key in table:
        if key not in allowed:
            chk.fail(f"{where}.{key}", f"no such field for law = {law!r}", table[key])
    if law == "spline":
        return _read_spline(table, chk, where)
    kw: dict[str, Any] = {}
    if "tension_only" in table:
        kw["tension_only"] = chk.boolean(table["tension_only"], f"{where}.tension_only")
    if law == "funk":
        chk.keys(table, where, allowed, {"A", "B"})
        return materials.Funk(
            A=chk.number(table["A"], f"{where}.A", low=MIN_FORCE, high=MAX_FORCE),
            B=chk.number(table["B"], f"{where}.B", low=MIN_FUNK_B, high=MAX_FUNK_B),
            **kw,
        )
    if law == "polynomial":
        chk.keys(table, where, allowed, {"coefficients"})
        coeffs = table["coefficients"]
        if not isinstance(coeffs, list) or not coeffs:
            chk.fail(f"{where}.coefficients", "a non-empty list of numbers", coeffs)
        values = [
            chk.number(c, f"{where}.coefficients[{j}]", low=-MAX_FORCE, high=MAX_FORCE)
            for j, c in enumerate(coeffs)
        ]
        problem = polynomial_problem(values, kw.get("tension_only", False))
        if problem:
            chk.fail(f"{where}.coefficients", problem, coeffs)
        return materials.Polynomial(coefficients=tuple(values), **kw)
    chk.keys(table, where, allowed, {"stiffness"})
    return materials.Blankevoort(
        stiffness=chk.number(
            table["stiffness"], f"{where}.stiffness", positive=True, high=MAX_FORCE
        ),
        transition_strain=chk.number(
            table.get("transition_strain", 0.06),
            f"{where}.transition_strain",
            low=MIN_FUNK_B,
            high=MAX_TRANSITION_STRAIN,
        ),
        **kw,
    )


def _read_spline(table: dict, chk: Checker, where: str):
    """A ``law = "spline"`` table -> a Spline (OpenSim's Ligament force-length curve)."""
    from ..fibre.materials import Spline  # noqa: PLC0415

    chk.keys(table, where, SPLINE_FIELDS, {"law", "x", "y", "force_scale"})
    degree = table.get("degree", Spline.degree)
    problem = spline_points_problem(table["x"], table["y"], table["force_scale"], degree)
    if problem:
        field, expected, got = problem
        chk.fail(f"{where}.{field}", expected, got)
    spline = Spline.__new__(Spline)
    spline._setup(
        tuple(float(v) for v in table["x"]),
        tuple(float(v) for v in table["y"]),
        float(table["force_scale"]),
        int(degree),
    )
    problem = spline_curve_problem(spline)
    if problem:
        chk.fail(f"{where}.y", problem, show_got=False)
    return spline


def _read_attachment(value: Any, chk: Checker, where: str, bodies: dict[str, int]):
    chk.keys(value, where, {"body", "point"}, {"body", "point"})
    body = chk.string(value["body"], f"{where}.body")
    if body not in bodies:
        chk.fail(f"{where}.body", "the name of a body: " + ", ".join(bodies), body)
    return bodies[body], chk.vector(value["point"], f"{where}.point")


def _read_fibre(table: dict, i: int, chk: Checker, bodies: dict[str, int]) -> FibreSpec:
    where = f"fibre[{i}]"
    chk.keys(
        table,
        where,
        {
            "name",
            "origin",
            "insertion",
            "spheres",
            "radius",
            "material",
            "reference_strain",
            "rest_length",
            "via",
        },
        {"origin", "insertion", "spheres", "radius", "material"},
    )
    name = chk.string(table.get("name", f"fibre{i + 1}"), f"{where}.name")
    ob, op = _read_attachment(table["origin"], chk, f"{where}.origin", bodies)
    ib, ip = _read_attachment(table["insertion"], chk, f"{where}.insertion", bodies)
    spheres = chk.number(table["spheres"], f"{where}.spheres", integer=True, low=3)
    radius = float(chk.length(table["radius"], f"{where}.radius", positive=True))
    material = _read_material(table["material"], chk, f"{where}.material")
    has_strain, has_rest = "reference_strain" in table, "rest_length" in table
    if has_strain and has_rest:
        chk.fail(where, "one of reference_strain and rest_length, not both", show_got=False)
    reference_strain = rest_length = None
    if has_rest:
        rest_length = float(chk.length(table["rest_length"], f"{where}.rest_length", positive=True))
    else:
        reference_strain = float(
            chk.number(
                table.get("reference_strain", 0.0),
                f"{where}.reference_strain",
                low=-1,
                low_open=True,
                high=MAX_STRAIN,
            )
        )
    via_tables = table.get("via", [])
    if not isinstance(via_tables, list):
        chk.fail(f"{where}.via", "a list of { body = NAME, point = [x, y, z] }", via_tables)
    via = tuple(
        _read_attachment(v, chk, f"{where}.via[{j}]", bodies) for j, v in enumerate(via_tables)
    )
    return FibreSpec(
        name=name,
        via=via,
        origin_body=ob,
        origin_point=op,
        insertion_body=ib,
        insertion_point=ip,
        spheres=int(spheres),
        radius=radius,
        material=material,
        reference_strain=reference_strain,
        rest_length=rest_length,
    )


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file.

    Parameters
    ----------
    path : str or Path
        The scene file (TOML).  Relative paths inside it are relative to its folder.

    Returns
    -------
    Scene
        The validated scene, with the motion read.  Meshes are checked to exist here
        and read by :func:`fibrewrap.scene.bodies.prepare_bodies`.

    Raises
    ------
    InputError
        One line naming the file, the field and what was expected.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: expected an existing scene file")
    text = read_text(path, "a scene file (TOML)")
    raw = path.read_bytes()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        one_line = " ".join(str(exc).split())
        raise InputError(f"{path}: expected a TOML file ({one_line})") from None
    chk = Checker(path)
    base = path.parent
    chk.keys(data, "", {"units", "side", "body", "fibre", "motion", "solver"},
             {"units", "body", "fibre"})  # fmt: skip
    units = chk.string(data["units"], "units", tuple(LENGTH_UNITS))
    side = chk.string(data.get("side", DEFAULT_SIDE), "side", SIDES)

    body_tables = data["body"]
    if not isinstance(body_tables, list) or not body_tables:
        chk.fail("body", "one or more [[body]] tables", body_tables)
    bodies = tuple(_read_body(t, i, base, chk, units) for i, t in enumerate(body_tables))
    index: dict[str, int] = {}
    for i, b in enumerate(bodies):
        if b.name in index:
            chk.fail(f"body[{i}].name", "a name no other body has", b.name)
        index[b.name] = i

    fibre_tables = data["fibre"]
    if not isinstance(fibre_tables, list) or not fibre_tables:
        chk.fail("fibre", "one or more [[fibre]] tables", fibre_tables)
    fibres = tuple(_read_fibre(t, i, chk, index) for i, t in enumerate(fibre_tables))
    names = [f.name for f in fibres]
    for i, n in enumerate(names):
        if n in names[:i]:
            chk.fail(f"fibre[{i}].name", "a name no other fibre has", n)

    digest = hashlib.sha256(raw)
    coordinate = None
    if "motion" in data:
        chk.keys(data["motion"], "motion", {"file", "coordinate", "unit"}, {"file"})
        ref = chk.string(data["motion"]["file"], "motion.file")
        mpath = (base / ref).resolve()
        if not mpath.is_file():
            chk.fail("motion.file", "an existing motion file (CSV)", ref)
        motion, column, header = read_motion_file(mpath, list(index))
        digest.update(mpath.read_bytes())
        named = check_coordinate(data["motion"], chk, motion.n_steps, column, header, ref)
        coordinate = Coordinate(**named) if named is not None else None
    else:
        motion = Motion(poses=np.broadcast_to(np.eye(4), (1, len(bodies), 4, 4)).copy())

    solver_table = data.get("solver", {})
    chk.keys(solver_table, "solver",
             {"tolerance", "max_iterations", "attachment_clearance", "contact"})  # fmt: skip
    clearance = solver_table.get("attachment_clearance")
    solver = SolverSpec(
        tolerance=float(
            chk.number(
                solver_table.get("tolerance", 1e-8), "solver.tolerance", positive=True, high=TOL_MAX
            )
        ),
        max_iterations=chk.number(
            solver_table.get("max_iterations", 200),
            "solver.max_iterations",
            integer=True,
            low=1,
            high=MAX_ITERATIONS,
        ),
        attachment_clearance=None
        if clearance is None
        else float(chk.length(clearance, "solver.attachment_clearance", nonneg=True)),
        contact=chk.string(solver_table.get("contact", "leaves"), "solver.contact", CONTACTS),
    )
    scene = Scene(
        path=path.resolve(),
        units=units,
        bodies=bodies,
        fibres=fibres,
        motion=motion,
        solver=solver,
        digest=digest.hexdigest(),
        coordinate=coordinate,
        side=side,
    )
    check_scene(scene)
    return scene
