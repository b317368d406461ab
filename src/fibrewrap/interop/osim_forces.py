"""The ligaments of an OpenSim ForceSet as fibrewrap materials; the other forces named."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from .._validation.interop import osim_float, osim_floats
from .osim import LIGAMENT_TYPES, OsimLigament, OsimModel, _resolve


def _points(model: OsimModel, force: ET.Element, fpath: str) -> list | None:
    """The path points of a force: [(frame path, (3,) location)], or None (reason in skipped)."""
    name = force.get("name")
    gp = force.find("GeometryPath")
    if gp is None:
        model.skipped.append(f"{force.tag} {name!r}: no GeometryPath")
        return None
    gpath = f"{fpath}/{gp.get('name') or 'path'}"
    points = []
    for p in gp.findall("./PathPointSet/objects/*"):
        pname = p.get("name")
        if p.tag != "PathPoint":
            model.skipped.append(
                f"{force.tag} {name!r}: path point {pname!r} is a {p.tag} "
                "(moving or conditional points cannot be imported)"
            )
            return None
        socket = p.findtext("socket_parent_frame") or p.findtext("body")
        if socket is None:
            model.skipped.append(f"{force.tag} {name!r}: path point {pname!r} has no frame")
            return None
        frame = _resolve(f"{gpath}/{pname}", socket)
        if frame not in model.frames and f"/bodyset/{socket.strip()}" in model.frames:
            frame = f"/bodyset/{socket.strip()}"  # OpenSim 3 style: the body's name
        if frame not in model.frames:
            model.skipped.append(
                f"{force.tag} {name!r}: path point {pname!r}: frame {socket.strip()!r} "
                "is not a frame of the model"
            )
            return None
        where = f"{force.tag} {name!r}: path point {pname!r}: location"
        points.append((frame, osim_floats(p.find("location"), model.path, where, 3)))
    if len(points) < 2:
        model.skipped.append(f"{force.tag} {name!r}: fewer than two path points")
        return None
    return points


def _polynomial_in_strain(coefficients: np.ndarray) -> list[float]:
    """A polynomial f(x) in normalised length x = 1 + e, as the coefficients of f in e."""
    # OpenSim's PolynomialFunction lists the highest power first
    p = np.polynomial.Polynomial(coefficients[::-1])
    q = p(np.polynomial.Polynomial([1.0, 1.0]))  # f(1 + e)
    return [float(c) for c in q.coef]


def _old_ligament(model: OsimModel, force: ET.Element) -> tuple[float, dict] | None:
    """(rest length, material) of an OpenSim ``Ligament``, or None where it cannot be expressed."""
    name = force.get("name")
    where = f"Ligament {name!r}"
    rest = osim_float(force.find("resting_length"), model.path, f"{where}: resting_length")
    pcsa = osim_float(force.find("pcsa_force"), model.path, f"{where}: pcsa_force")
    # OpenSim 4 writes an object property as <Type name="force_length_curve">; older
    # files as <force_length_curve><Type/></force_length_curve>
    fn = next((c for c in force if c.get("name") == "force_length_curve"), None)
    if fn is None:
        curve = force.find("force_length_curve")
        fn = None if curve is None else next(iter(curve), None)
    if fn is None or fn.tag != "PolynomialFunction":
        kind = "none" if fn is None else fn.tag
        model.skipped.append(
            f"{where}: force_length_curve is {kind}; only a PolynomialFunction of the "
            "normalised length can be expressed as a fibrewrap law"
        )
        return None
    coeffs = osim_floats(fn.find("coefficients"), model.path, f"{where}: coefficients", None)
    in_strain = _polynomial_in_strain(coeffs)
    scale = max(1.0, max(abs(c) for c in in_strain))
    if abs(in_strain[0]) > 1e-12 * scale:
        model.skipped.append(
            f"{where}: force_length_curve is {in_strain[0]:.3g} at the resting length, "
            "not 0: a fibrewrap law has no force at zero strain"
        )
        return None
    coefficients = [pcsa * c for c in in_strain[1:]] or [0.0]
    return rest, {"law": "polynomial", "coefficients": coefficients, "tension_only": True}


def read_forces(model: OsimModel, el: ET.Element) -> None:
    """Ligaments into ``model.ligaments``; every other force named in ``model.skipped``."""
    for force in el.findall("./ForceSet/objects/*"):
        name = force.get("name")
        if force.tag not in LIGAMENT_TYPES:
            model.skipped.append(f"force {force.tag} {name!r}: not a ligament, not imported")
            continue
        fpath = f"/forceset/{name}"
        points = _points(model, force, fpath)
        if points is None:
            continue
        wraps = [
            (w.findtext("wrap_object") or w.get("name") or "").strip()
            for w in force.findall("./GeometryPath/PathWrapSet/objects/PathWrap")
        ]
        where = f"{force.tag} {name!r}"
        if force.tag == "Blankevoort1991Ligament":
            rest = osim_float(force.find("slack_length"), model.path, f"{where}: slack_length")
            k = osim_float(force.find("linear_stiffness"), model.path, f"{where}: linear_stiffness")
            et_el = force.find("transition_strain")
            et = (
                0.06
                if et_el is None
                else osim_float(et_el, model.path, f"{where}: transition_strain")
            )
            material = {"law": "blankevoort", "stiffness": k, "transition_strain": et}
        else:
            got = _old_ligament(model, force)
            if got is None:
                continue
            rest, material = got
        if not rest > 0:
            model.skipped.append(f"{where}: rest length {rest!r} is not > 0")
            continue
        model.ligaments.append(OsimLigament(name, force.tag, points, wraps, rest, material))
