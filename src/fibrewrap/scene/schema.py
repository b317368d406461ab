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
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .motion import Motion, pose_matrix, read_motion

LENGTH_UNITS = {"mm": 1.0e-3, "m": 1.0}
"""Length units a scene or a mesh may be in, with their size in metres."""

TREE_METHODS = ("burst", "hubbard", "octree")
MATERIAL_LAWS = ("funk", "polynomial", "blankevoort")
MYO_SIM_PREFIX = "myo-sim:"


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
    tree : TreeSpec
        How to turn the mesh into a sphere tree.
    spheres : Path or None
        A ready sphere tree in Bradshaw's ``.sph`` format, in the scene's unit.
    sphere_center : (3,) float or None
    sphere_radius : float or None
        One exact sphere, in the scene's unit.
    placement : (4, 4) float
        The body frame in the world (scene) frame at rest; the motion acts on top of it.
    """

    name: str
    mesh: Path | None = None
    mesh_ref: str = ""
    mesh_units: str = "mm"  # load_scene's default: the scene's units
    component: int | None = None
    tree: TreeSpec = field(default_factory=TreeSpec)
    spheres: Path | None = None
    sphere_center: np.ndarray | None = None
    sphere_radius: float | None = None
    placement: np.ndarray = field(default_factory=lambda: np.eye(4))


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
    material : Polynomial, Funk or Blankevoort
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
    digest : str
        SHA-256 of the scene file and the motion file, to tie results to their input.
    """

    path: Path
    units: str
    bodies: tuple[BodySpec, ...]
    fibres: tuple[FibreSpec, ...]
    motion: Motion
    solver: SolverSpec
    digest: str

    @property
    def body_names(self) -> list[str]:
        return [b.name for b in self.bodies]

    def body_pose(self, step: int, body: int) -> np.ndarray:
        """The (4, 4) world pose of ``body``'s frame at ``step``: motion @ placement."""
        return self.motion.poses[step, body] @ self.bodies[body].placement


class _Checker:
    """Reads typed fields out of nested TOML tables, naming file and field in every error."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, expected: str, got: Any = None, *, show_got: bool = True) -> None:
        """Raise InputError ``FILE: WHERE: expected EXPECTED, got GOT``."""
        tail = f", got {got!r}" if show_got else ""
        raise InputError(f"{self.path}: {where}: expected {expected}{tail}")

    def keys(self, table: dict, where: str, allowed: set[str], required: set[str] = frozenset()):
        if not isinstance(table, dict):
            self.fail(where, "a table", table)
        prefix = f"{where}." if where else ""
        for key in table:
            if key not in allowed:
                self.fail(
                    f"{prefix}{key}",
                    "one of the known keys " + ", ".join(sorted(allowed)),
                    show_got=False,
                )
        for key in sorted(required):
            if key not in table:
                self.fail(f"{prefix}{key}", "this field (it is required)", show_got=False)

    def number(self, value: Any, where: str, *, positive=False, nonneg=False, integer=False):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, "an integer" if integer else "a number", value)
        if integer and not isinstance(value, int):
            self.fail(where, "an integer", value)
        if not math.isfinite(value):
            self.fail(where, "a finite number", value)
        if positive and value <= 0:
            self.fail(where, "a number > 0", value)
        if nonneg and value < 0:
            self.fail(where, "a number >= 0", value)
        return value

    def string(self, value: Any, where: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            self.fail(where, "a string", value)
        if choices is not None and value not in choices:
            self.fail(where, "one of " + ", ".join(repr(c) for c in choices), value)
        return value

    def vector(self, value: Any, where: str, n: int = 3) -> np.ndarray:
        if not isinstance(value, list) or len(value) != n:
            self.fail(where, f"a list of {n} numbers", value)
        return np.array([self.number(v, f"{where}[{i}]") for i, v in enumerate(value)], float)


def _resolve_mesh(ref: str, base: Path, chk: _Checker, where: str) -> Path:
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


def _read_placement(value: Any, chk: _Checker, where: str) -> np.ndarray:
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
        numbers[3:] = chk.vector(value["rotation"], f"{where}.rotation")
    return pose_matrix(numbers, chk.path, where)


def _read_body(table: dict, i: int, base: Path, chk: _Checker, units: str) -> BodySpec:
    where = f"body[{i}]"
    chk.keys(
        table,
        where,
        {"name", "mesh", "mesh_units", "component", "tree", "spheres", "sphere", "placement"},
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
        kwargs["tree"] = TreeSpec(
            method=chk.string(tree.get("method", "burst"), f"{where}.tree.method", TREE_METHODS),
            levels=chk.number(
                tree.get("levels", 5), f"{where}.tree.levels", integer=True, positive=True
            ),
            branching=chk.number(
                tree.get("branching", 6), f"{where}.tree.branching", integer=True, positive=True
            ),
            samples=chk.number(
                tree.get("samples", 500), f"{where}.tree.samples", integer=True, positive=True
            ),
            seed=chk.number(tree.get("seed", 0), f"{where}.tree.seed", integer=True, nonneg=True),
        )
    else:
        for key in ("mesh_units", "component", "tree"):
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
            chk.number(sph["radius"], f"{where}.sphere.radius", positive=True)
        )
    return BodySpec(**kwargs)


def _read_material(table: Any, chk: _Checker, where: str):
    """A material table -> a Polynomial, Funk or Blankevoort instance."""
    import fibrewrap as materials  # the public Funk, Polynomial, Blankevoort

    chk.keys(
        table,
        where,
        {"law", "A", "B", "coefficients", "stiffness", "transition_strain", "tension_only"},
        {"law"},
    )
    law = chk.string(table["law"], f"{where}.law", MATERIAL_LAWS)
    allowed = {
        "funk": {"law", "A", "B", "tension_only"},
        "polynomial": {"law", "coefficients", "tension_only"},
        "blankevoort": {"law", "stiffness", "transition_strain", "tension_only"},
    }[law]
    for key in table:
        if key not in allowed:
            chk.fail(f"{where}.{key}", f"no such field for law = {law!r}", table[key])
    kw: dict[str, Any] = {}
    if "tension_only" in table:
        if not isinstance(table["tension_only"], bool):
            chk.fail(f"{where}.tension_only", "true or false", table["tension_only"])
        kw["tension_only"] = table["tension_only"]
    try:
        if law == "funk":
            chk.keys(table, where, allowed, {"A", "B"})
            return materials.Funk(
                A=chk.number(table["A"], f"{where}.A", positive=True),
                B=chk.number(table["B"], f"{where}.B", positive=True),
                **kw,
            )
        if law == "polynomial":
            chk.keys(table, where, allowed, {"coefficients"})
            coeffs = table["coefficients"]
            if not isinstance(coeffs, list) or not coeffs:
                chk.fail(f"{where}.coefficients", "a non-empty list of numbers", coeffs)
            values = [chk.number(c, f"{where}.coefficients[{j}]") for j, c in enumerate(coeffs)]
            return materials.Polynomial(coefficients=tuple(values), **kw)
        chk.keys(table, where, allowed, {"stiffness"})
        return materials.Blankevoort(
            stiffness=chk.number(table["stiffness"], f"{where}.stiffness", positive=True),
            transition_strain=chk.number(
                table.get("transition_strain", 0.06), f"{where}.transition_strain", positive=True
            ),
            **kw,
        )
    except InputError:
        raise
    except ValueError as exc:  # the material's own parameter check
        chk.fail(where, f"valid {law} parameters ({exc})", show_got=False)


def _read_attachment(value: Any, chk: _Checker, where: str, bodies: dict[str, int]):
    chk.keys(value, where, {"body", "point"}, {"body", "point"})
    body = chk.string(value["body"], f"{where}.body")
    if body not in bodies:
        chk.fail(f"{where}.body", "the name of a body: " + ", ".join(bodies), body)
    return bodies[body], chk.vector(value["point"], f"{where}.point")


def _read_fibre(table: dict, i: int, chk: _Checker, bodies: dict[str, int]) -> FibreSpec:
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
    if ob == ib and np.allclose(op, ip):
        chk.fail(f"{where}.insertion", "a point different from the origin", ip.tolist())
    spheres = chk.number(table["spheres"], f"{where}.spheres", integer=True)
    if spheres < 3:
        chk.fail(f"{where}.spheres", "an integer >= 3", spheres)
    radius = float(chk.number(table["radius"], f"{where}.radius", positive=True))
    material = _read_material(table["material"], chk, f"{where}.material")
    has_strain, has_rest = "reference_strain" in table, "rest_length" in table
    if has_strain and has_rest:
        chk.fail(where, "one of reference_strain and rest_length, not both", show_got=False)
    reference_strain = rest_length = None
    if has_rest:
        rest_length = float(chk.number(table["rest_length"], f"{where}.rest_length", positive=True))
    else:
        reference_strain = float(
            chk.number(table.get("reference_strain", 0.0), f"{where}.reference_strain")
        )
        if reference_strain <= -1:
            chk.fail(f"{where}.reference_strain", "a number > -1", reference_strain)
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
    raw = path.read_bytes()
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: expected a TOML file ({exc})") from None
    chk = _Checker(path)
    base = path.parent
    chk.keys(data, "", {"units", "body", "fibre", "motion", "solver"}, {"units", "body", "fibre"})
    units = chk.string(data["units"], "units", tuple(LENGTH_UNITS))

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
    if "motion" in data:
        chk.keys(data["motion"], "motion", {"file"}, {"file"})
        ref = chk.string(data["motion"]["file"], "motion.file")
        mpath = (base / ref).resolve()
        if not mpath.is_file():
            chk.fail("motion.file", "an existing motion file (CSV)", ref)
        motion = read_motion(mpath, list(index))
        digest.update(mpath.read_bytes())
    else:
        motion = Motion(poses=np.broadcast_to(np.eye(4), (1, len(bodies), 4, 4)).copy())

    solver_table = data.get("solver", {})
    chk.keys(solver_table, "solver", {"tolerance", "max_iterations", "attachment_clearance"})
    clearance = solver_table.get("attachment_clearance")
    solver = SolverSpec(
        tolerance=float(
            chk.number(solver_table.get("tolerance", 1e-8), "solver.tolerance", positive=True)
        ),
        max_iterations=chk.number(
            solver_table.get("max_iterations", 200),
            "solver.max_iterations",
            integer=True,
            positive=True,
        ),
        attachment_clearance=None
        if clearance is None
        else float(chk.number(clearance, "solver.attachment_clearance", nonneg=True)),
    )
    return Scene(
        path=path.resolve(),
        units=units,
        bodies=bodies,
        fibres=fibres,
        motion=motion,
        solver=solver,
        digest=digest.hexdigest(),
    )
