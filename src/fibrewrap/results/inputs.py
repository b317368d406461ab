"""The report's input summary: bodies, fibres, solver settings, machine and versions."""

from __future__ import annotations

import dataclasses
import os
import platform

import numpy as np

from .._version import __version__

UNIT_OF = {"A": "N", "stiffness": "N", "coefficients": "N"}
"""The unit of a material parameter (the others are strains or exponents, unitless)."""


def max_protrusion(body) -> float:
    """How far the body's leaf spheres stand out of its mesh at most (scene unit).

    For each leaf: its radius plus the signed distance of its centre (positive outside
    the mesh), the farthest its sphere reaches beyond the surface near it; 0 if none do.

    Parameters
    ----------
    body : Body
    """
    from ..mesh.proximity import signed_distance  # noqa: PLC0415

    radii = np.asarray(body.leaf_radii, float)
    if not len(radii) or body.tree_source == "sphere":
        return 0.0
    reach = radii + signed_distance(body.mesh, np.asarray(body.leaf_centers, float))
    return float(max(0.0, np.max(reach)))


def material_text(material) -> str:
    """A material as text, e.g. ``"Funk: A = 1 N, B = 10, tension only"``."""
    parts = []
    for f in dataclasses.fields(material):
        value = getattr(material, f.name)
        name = f.name.rstrip("_")  # Blankevoort keeps its stiffness as stiffness_
        if name == "tension_only":
            continue
        unit = UNIT_OF.get(name, "")
        if isinstance(value, tuple):
            value = "[" + ", ".join(f"{v:g}" for v in value) + "]"
        elif isinstance(value, float | int):
            value = f"{value:g}"
        parts.append(f"{name} = {value}{' ' + unit if unit else ''}")
    only = ", tension only" if getattr(material, "tension_only", False) else ""
    return f"{type(material).__name__}: {', '.join(parts)}{only}"


def body_rows(scene, bodies) -> list[tuple[str, ...]]:
    """name, mesh, faces, tree (method, levels x branching, source), leaves, max protrusion."""
    rows = []
    for spec, body in zip(scene.bodies, bodies, strict=True):
        if spec.mesh is not None:
            mesh = spec.mesh_ref or spec.mesh.name
            if spec.component is not None:
                mesh += f" (component {spec.component})"
            t = spec.tree
            tree = f"{t.method}, {t.levels} levels x {t.branching}, {t.samples} samples"
        else:
            mesh = spec.spheres.name if spec.spheres is not None else "one exact sphere"
            tree = "from file" if spec.spheres is not None else "exact sphere"
        rows.append((
            body.name, mesh, f"{len(body.mesh.faces)}", f"{tree} ({body.tree_source})",
            f"{len(body.leaf_radii)}", f"{max_protrusion(body):.3g} {scene.units}",
            body.repair or "",
        ))  # fmt: skip
    return rows


def fibre_rows(scene, rest_lengths) -> list[tuple[str, ...]]:
    """name, origin, insertion, material, rest length, spheres, radius."""
    names = scene.body_names
    return [
        (
            f.name,
            names[f.origin_body],
            names[f.insertion_body],
            material_text(f.material),
            f"{rest:.4g} {scene.units}",
            f"{f.spheres}",
            f"{f.radius:g} {scene.units}",
        )
        for f, rest in zip(scene.fibres, rest_lengths, strict=True)
    ]


def setting_rows(scene) -> list[tuple[str, str]]:
    """The solver's settings, the motion, the machine and the versions."""
    import numpy  # noqa: PLC0415
    import scipy  # noqa: PLC0415

    from .render import views_for  # noqa: PLC0415

    s = scene.solver
    m = scene.motion
    clearance = s.attachment_clearance
    on = "meshes" if s.contact == "mesh" else "leaf spheres"
    c = scene.coordinate
    coordinate = c.label if c is not None else "none (plots against the step)"
    medial = "+z" if views_for(scene.side)[0].direction[2] > 0 else "-z"
    return [
        ("scene", f"{scene.path.name} (units {scene.units}, digest {scene.digest[:12]})"),
        ("motion", f"{m.n_steps} steps; coordinate {coordinate}"),
        ("side", f"{scene.side} (the medial view looks from {medial})"),
        ("solver tolerance", f"{s.tolerance:g}"),
        ("max iterations", f"{s.max_iterations}"),
        ("contact", f"{s.contact} (fibres rest on the {on})"),
        ("attachment clearance",
         f"{clearance:g} {scene.units}" if clearance is not None else "2 x radius (default)"),
        ("machine", f"{os.cpu_count()} cores, {platform.machine()}, {platform.platform()}"),
        ("versions", f"fibrewrap {__version__}, Python {platform.python_version()}, "
                     f"numpy {numpy.__version__}, scipy {scipy.__version__}"),
    ]  # fmt: skip
