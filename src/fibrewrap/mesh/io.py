"""Loading triangle meshes (STL, OBJ, PLY, OFF; OpenSim VTP) with units, repair and components."""

from __future__ import annotations

import os

import numpy as np
import trimesh

from .._validation.mesh import check_closed, check_volume
from ..errors import InputError
from . import repair as _repair

#: length of one unit in metres
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}

#: file suffixes trimesh reads for us
SUFFIXES = (".stl", ".obj", ".ply", ".off")


def unit_scale(mesh_units: str, units: str) -> float:
    """Factor that converts lengths in ``mesh_units`` into ``units`` (e.g. m -> mm: 1000)."""
    for name in (mesh_units, units):
        if name not in UNITS:
            raise InputError(f"units: expected one of {sorted(UNITS)}, got {name!r}")
    return UNITS[mesh_units] / UNITS[units]


def _read(path: str) -> trimesh.Trimesh:
    """Read ``path`` into one Trimesh (no processing), or raise InputError naming the file."""
    name = os.path.basename(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such mesh file")
    suffix = os.path.splitext(path)[1].lower()
    if suffix == ".vtp":
        return read_vtp(path)
    if suffix not in SUFFIXES:
        raise InputError(
            f"{name}: expected a mesh file ({', '.join(SUFFIXES)}, .vtp), got {suffix!r}"
        )
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds for a corrupt file
        raise InputError(f"{name}: cannot read the mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{name}: no triangles in the file")
    if not np.isfinite(mesh.vertices).all():
        raise InputError(f"{name}: vertex coordinates are not all finite")
    return mesh


def read_vtp(path: str) -> trimesh.Trimesh:
    """Read OpenSim's ``.vtp`` geometry (VTK XML PolyData) into a Trimesh.

    Polygons are triangulated (vtkTriangleFilter); normals and other arrays are dropped.
    Needs the ``vtk`` package: ``pip install "fibrewrap[vtp]"``.

    Parameters
    ----------
    path : str
        A ``.vtp`` file.

    Returns
    -------
    trimesh.Trimesh
        Vertices (v, 3) and triangles (f, 3), in the file's unit (OpenSim: metres).
    """
    name = os.path.basename(path)
    try:
        from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: PLC0415
        from vtkmodules.vtkFiltersCore import vtkTriangleFilter  # noqa: PLC0415
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader  # noqa: PLC0415
    except ImportError:
        raise InputError(
            f'{name}: reading .vtp needs the vtk package: pip install "fibrewrap[vtp]"'
        ) from None
    reader = vtkXMLPolyDataReader()
    if not reader.CanReadFile(str(path)):
        raise InputError(f"{name}: cannot read the mesh (not a VTK XML PolyData file)")
    reader.SetFileName(str(path))
    # polygons and strips -> triangles; vertices and lines are dropped
    tri = vtkTriangleFilter()
    tri.SetInputConnection(reader.GetOutputPort())
    tri.PassVertsOff()
    tri.PassLinesOff()
    tri.Update()
    poly = tri.GetOutput()
    if poly.GetNumberOfPoints() == 0 or poly.GetNumberOfPolys() == 0:
        raise InputError(f"{name}: no triangles in the file")
    vertices = vtk_to_numpy(poly.GetPoints().GetData()).astype(float)
    # every cell is a triangle now: the connectivity is i, j, k, i, j, k, ...
    faces = vtk_to_numpy(poly.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def repair_mesh(
    mesh: trimesh.Trimesh, name: str = "mesh", close: bool = True
) -> tuple[trimesh.Trimesh, str]:
    """Repair duplicates, degenerate and stray faces, small holes and normals.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    name : str
        Used in the report.
    close : bool
        Close holes (boundary loops of up to 64 edges) by fans; False: leave them open.

    Returns
    -------
    mesh : trimesh.Trimesh
        A new, repaired mesh.
    report : str
        One line saying what was repaired.
    """
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    done = []
    # merge vertices at the same position (STL stores three per triangle)
    work = trimesh.Trimesh(vertices, faces, process=False)
    n_before = len(work.vertices)
    work.merge_vertices(merge_tex=True, merge_norm=True)
    vertices, faces = np.asarray(work.vertices), np.asarray(work.faces)
    merged = n_before - len(vertices)
    if merged > 0:
        done.append(f"merged {merged} duplicate vertices")
    # faces with a repeated vertex or zero area
    tri = vertices[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-300)
    degenerate = (
        (faces[:, 0] == faces[:, 1])
        | (faces[:, 1] == faces[:, 2])
        | (faces[:, 2] == faces[:, 0])
        | (area2 <= 1e-14 * scale**2)
    )
    if degenerate.any():
        faces = faces[~degenerate]
        done.append(f"removed {int(degenerate.sum())} degenerate faces")
    # the same triangle twice, whatever its winding
    (first,) = _repair.unique_rows(np.sort(faces, axis=1), return_index=True)
    if len(first) < len(faces):
        done.append(f"removed {len(faces) - len(first)} duplicate faces")
        faces = faces[np.sort(first)]
    # stray fins hanging off the surface
    keep = _repair.remove_stray_faces(faces)
    if not keep.all():
        done.append(f"removed {int((~keep).sum())} stray faces")
        faces = faces[keep]
    # consistent winding before holes are filled (the patch follows the loop direction)
    faces, flipped = _repair.orient_faces(faces)
    filled = 0
    if close:
        vertices, faces, filled = _repair.fill_holes(vertices, faces)
    if filled:
        done.append(f"filled {filled} hole" + ("s" if filled > 1 else ""))
    faces, flipped2 = _repair.orient_faces(faces)
    faces, reversed_components = _repair.orient_outward(vertices, faces)
    if flipped or flipped2 or reversed_components:
        done.append("fixed normals")
    out = trimesh.Trimesh(vertices, faces, process=False)
    out.remove_unreferenced_vertices()
    report = f"{name}: " + (", ".join(done) if done else "nothing to repair")
    return out, report


def components(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Edge-connected components of ``mesh``, largest first (by face count, then area)."""
    parts = []
    for index in _repair.face_components(np.asarray(mesh.faces)):
        part = trimesh.Trimesh(mesh.vertices, mesh.faces[index], process=False)
        part.remove_unreferenced_vertices()
        parts.append(part)
    return sorted(parts, key=lambda part: (-len(part.faces), -part.area))


def load_mesh(
    path: str | os.PathLike,
    mesh_units: str = "m",
    units: str = "mm",
    component: int | None = None,
    repair: bool = True,
    close: bool = True,
) -> tuple[trimesh.Trimesh, str]:
    """Load a triangle mesh, convert its units, repair it and optionally keep one component.

    Parameters
    ----------
    path : str or path
        STL, OBJ, PLY or OFF file, or OpenSim .vtp geometry (needs the ``vtp`` extra).
    mesh_units : {"m", "cm", "mm"}
        Units the file's coordinates are in (the myo-sim meshes: metres).
    units : {"m", "cm", "mm"}
        Units of the returned mesh.
    component : int, optional
        Keep only the k-th edge-connected component, largest first (by face count, then
        area); component 0 of the myo-sim ``l_foot.stl`` is the calcaneus.
    repair : bool
        Merge duplicate vertices, drop degenerate, duplicate and stray faces, fill small
        holes and make the normals consistent and outward.
    close : bool
        With ``repair``: close holes (default); False: refuse a surface (the component
        kept) with open edges.

    Returns
    -------
    mesh : trimesh.Trimesh
        In ``units``.
    report : str
        One line saying what was repaired, e.g.
        ``"l_tibia.stl: merged 984 duplicate vertices, removed 16 duplicate faces, ..."``.

    Raises
    ------
    InputError
        Unreadable file, unknown units, component out of range, or a surface that
        cannot enclose a volume.
    """
    path = os.fspath(path)
    name = os.path.basename(path)
    scale = unit_scale(mesh_units, units)
    raw = _read(path)
    if repair:
        mesh, report = repair_mesh(raw, name, close=close)
    else:
        mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=False)
        mesh.merge_vertices()
        report = f"{name}: not repaired (repair=False)"
    if component is not None:
        parts = components(mesh)
        if not 0 <= int(component) < len(parts):
            raise InputError(f"{name}: component: expected 0 to {len(parts) - 1}, got {component}")
        mesh = parts[int(component)]
        report += f"; kept component {component} of {len(parts)} ({len(mesh.faces)} faces)"
    if not close:
        check_closed(mesh.faces, name)
    mesh.apply_scale(scale)
    check_volume(mesh, name)
    return mesh, report
