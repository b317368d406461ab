"""An OpenSim model file (.osim) read as XML: frames, mesh geometry, ligaments, wrap objects.

The reader needs neither the ``opensim`` package nor the model's plugins: it walks the
XML for what fibrewrap imports (bodies, their mass centres, offset frames and ``Mesh``
geometry, the path points and parameters of ``Blankevoort1991Ligament`` and ``Ligament``
forces) and records everything it does not import (other forces, moving or conditional
path points, missing meshes, wrap objects) as one line each in :attr:`OsimModel.skipped`.
Lengths are in the model's ``length_units`` (OpenSim models are in metres).
"""

from __future__ import annotations

import posixpath
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .._validation.interop import osim_floats, osim_root, osim_units
from ..errors import InputError

MESH_SUFFIXES = (".vtp", ".stl", ".obj", ".ply")
LIGAMENT_TYPES = ("Blankevoort1991Ligament", "Ligament")


@dataclass(frozen=True, eq=False)
class OsimFrame:
    """A frame of the model: the body it is fixed to and where it sits in that body.

    Attributes
    ----------
    path : str
        Absolute component path, e.g. ``/bodyset/femur`` or ``/bodyset/femur/offset``.
    body : str
        Absolute path of the body (or ``/ground``) the frame is fixed to.
    in_body : (4, 4) float
        The frame in its body's frame (model length unit).
    """

    path: str
    body: str
    in_body: np.ndarray


@dataclass(frozen=True, eq=False)
class OsimMesh:
    """A ``Mesh`` geometry: its file, scale factors and the frame it is attached to."""

    name: str
    frame: str
    file: Path
    scale: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class OsimLigament:
    """A ligament of the model.

    Attributes
    ----------
    name, kind : str
        The force's name and XML type.
    points : list of (str, (3,) float)
        The path points in order: (frame path, location in that frame).
    wraps : list of str
        The wrap objects its path names (listed, not imported).
    slack_length : float
        Rest length, model unit.
    material : dict
        The fibrewrap material table (``law`` and its parameters, forces in N).
    """

    name: str
    kind: str
    points: list
    wraps: list
    slack_length: float
    material: dict


@dataclass(eq=False)
class OsimModel:
    """What :func:`read_osim` found in a model file."""

    path: Path
    name: str
    units: str
    frames: dict = field(default_factory=dict)
    meshes: list = field(default_factory=list)
    ligaments: list = field(default_factory=list)
    wrap_objects: list = field(default_factory=list)
    coordinates: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)
    mass_centers: dict = field(default_factory=dict)  # body path -> <mass_center> or None

    def mass_center(self, body: str) -> np.ndarray:
        """(3,) a body's ``mass_center`` in its frame (OpenSim's default: the origin).

        Raises
        ------
        InputError
            The element is there and is not three finite numbers.
        """
        name = body.rsplit("/", 1)[-1]
        el = self.mass_centers.get(body)
        return osim_floats(el, self.path, f"Body {name!r}: mass_center", 3, default=0.0)

    def point_in_body(self, frame: str, location) -> tuple[str, np.ndarray]:
        """(body path, (3,) point in the body frame) of a point given in ``frame``."""
        f = self.frames[frame]
        p = f.in_body @ np.append(np.asarray(location, float), 1.0)
        return f.body, p[:3]


def _rotation_xyz(angles) -> np.ndarray:
    """OpenSim's orientation: body-fixed X-Y-Z Euler angles (rad) -> (3, 3)."""
    return Rotation.from_euler("XYZ", angles).as_matrix()


def _offset(el: ET.Element, src: Path) -> np.ndarray:
    """(4, 4) transform of a PhysicalOffsetFrame in its parent frame."""
    where = f"PhysicalOffsetFrame {el.get('name')!r}"
    t = osim_floats(el.find("translation"), src, f"{where}: translation", 3, default=0.0)
    r = osim_floats(el.find("orientation"), src, f"{where}: orientation", 3, default=0.0)
    out = np.eye(4)
    out[:3, :3] = _rotation_xyz(r)
    out[:3, 3] = t
    return out


def _resolve(owner: str, ref: str) -> str:
    """A socket's connectee path, relative to the component ``owner`` that holds it."""
    ref = ref.strip()
    if ref.startswith("/"):
        return posixpath.normpath(ref)
    return posixpath.normpath(posixpath.join(owner, ref))


class _Walker:
    """Collects frames (with unresolved parents) and meshes while walking the XML."""

    def __init__(self, model: OsimModel):
        self.model = model
        self.parents: dict[str, tuple[str, np.ndarray]] = {}  # offset path -> (parent, X)
        self.bodies: set[str] = set()
        self.geometry: list[tuple[str, ET.Element]] = []  # (owner frame path, Mesh element)

    def body(self, path: str, el: ET.Element) -> None:
        self.bodies.add(path)
        self.frame_contents(path, el)

    def offset(self, path: str, el: ET.Element, default_parent: str) -> None:
        socket = el.findtext("socket_parent")
        parent = _resolve(path, socket) if socket else default_parent
        self.parents[path] = (parent, _offset(el, self.model.path))
        self.frame_contents(path, el)

    def frame_contents(self, path: str, el: ET.Element) -> None:
        for g in el.findall("./attached_geometry/*"):
            self.geometry.append((path, g))
        for sub in el.findall("./components/PhysicalOffsetFrame"):
            self.offset(f"{path}/{sub.get('name')}", sub, path)
        for w in el.findall("./WrapObjectSet/objects/*"):
            self.model.wrap_objects.append(f"{w.tag} {w.get('name')!r} on {path}")

    def resolve_frames(self) -> None:
        """Every frame as (body, transform in the body), following offset chains."""
        frames = self.model.frames
        for b in self.bodies:
            frames[b] = OsimFrame(b, b, np.eye(4))
        pending = dict(self.parents)
        while pending:
            progress = False
            for path, (parent, x) in list(pending.items()):
                if parent in frames:
                    p = frames[parent]
                    frames[path] = OsimFrame(path, p.body, p.in_body @ x)
                    del pending[path]
                    progress = True
            if not progress:
                path, (parent, _x) = next(iter(pending.items()))
                raise InputError(
                    f"{self.model.path}: {path}: socket_parent: expected a frame of the "
                    f"model, got {parent!r}"
                )


def _find_mesh_file(model_dir: Path, name: str) -> Path | None:
    """The mesh file ``name`` beside the model or in its Geometry/ folder; case-insensitive."""
    name = name.strip().replace("\\", "/")
    for folder in (model_dir, model_dir / "Geometry", model_dir / "geometry"):
        exact = folder / name
        if exact.is_file():
            return exact
        target = Path(name).name.lower()
        if folder.is_dir():
            for p in folder.iterdir():
                if p.name.lower() == target and p.is_file():
                    return p
    return None


def _meshes(walker: _Walker) -> None:
    """Mesh geometry into ``model.meshes``; other geometry and missing files into skipped."""
    model = walker.model
    for owner, g in walker.geometry:
        name = g.get("name") or g.tag
        if g.tag != "Mesh":
            if g.tag != "FrameGeometry":
                model.skipped.append(f"geometry {g.tag} {name!r} on {owner}: not a mesh")
            continue
        socket = g.findtext("socket_frame") or ".."
        frame = _resolve(f"{owner}/{name}", socket)
        if frame not in model.frames:
            model.skipped.append(f"mesh {name!r}: socket_frame {socket!r} is not a frame")
            continue
        file = (g.findtext("mesh_file") or "").strip()
        found = _find_mesh_file(model.path.parent, file) if file else None
        if found is None or found.suffix.lower() not in MESH_SUFFIXES:
            why = "not found beside the model or in Geometry/" if found is None else "not a mesh"
            model.skipped.append(f"mesh {name!r} on {frame}: file {file!r} {why}")
            continue
        scale = osim_floats(
            g.find("scale_factors"), model.path, f"Mesh {name!r}: scale_factors", 3, default=1.0
        )
        if np.any(scale == 0):
            model.skipped.append(f"mesh {name!r}: scale_factors {scale.tolist()} has a zero")
            continue
        model.meshes.append(OsimMesh(name, frame, found, tuple(float(s) for s in scale)))


def read_osim(path: str | Path) -> OsimModel:
    """Read the bodies, frames, meshes and ligaments of an OpenSim model file.

    Parameters
    ----------
    path : str or Path
        A ``.osim`` file (OpenSim 4 XML; plugin types are allowed and listed as skipped).

    Returns
    -------
    OsimModel
        Lengths in the model's unit (``units``, ``"m"`` or ``"mm"``).

    Raises
    ------
    InputError
        Not an OpenSim model file, or a frame, number or socket that cannot be read,
        naming the file and the element.
    """
    path = Path(path)
    root = osim_root(path)
    el = root.find("Model")
    model = OsimModel(path=path, name=el.get("name") or path.stem, units=osim_units(el, path))
    walker = _Walker(model)
    ground = el.find("Ground")
    walker.body("/ground", ground if ground is not None else ET.Element("Ground"))
    for b in el.findall("./BodySet/objects/Body"):
        walker.body(f"/bodyset/{b.get('name')}", b)
        model.mass_centers[f"/bodyset/{b.get('name')}"] = b.find("mass_center")
    for j in el.findall("./JointSet/objects/*"):
        jpath = f"/jointset/{j.get('name')}"
        for f in j.findall("./frames/PhysicalOffsetFrame"):
            walker.offset(f"{jpath}/{f.get('name')}", f, jpath)
        for c in j.findall("./coordinates/Coordinate"):
            model.coordinates[c.get("name")] = f"{jpath}/{c.get('name')}"
    for f in el.findall("./components/PhysicalOffsetFrame"):
        walker.offset(f"/{f.get('name')}", f, "/ground")
    walker.resolve_frames()
    _meshes(walker)
    from .osim_forces import read_forces  # noqa: PLC0415

    read_forces(model, el)
    return model
