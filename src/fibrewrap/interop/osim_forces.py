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


# OpenSim's Ligament::constructProperties: the force_length_curve of a Ligament whose file
# leaves it out (OpenSim writes no default value), a SimmSpline through these points
DEFAULT_LIGAMENT_CURVE = (
    (-5.0, 0.998, 0.999, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.601, 1.602, 5.0),
    (0.0, 0.0, 0.0, 0.0, 0.035, 0.12, 0.26, 0.55, 1.17, 2.0, 2.0, 2.0, 2.0),
)
# curve types that are OpenSim's SimmSpline (the two older names are renamed to it on load)
SIMM_SPLINES = ("SimmSpline", "NaturalCubicSpline", "natCubicSpline")
EXPRESSIBLE = (*SIMM_SPLINES, "PiecewiseLinearFunction", "PolynomialFunction", "LinearFunction")


def _curve(force: ET.Element) -> ET.Element | None:
    """The force_length_curve element of a Ligament, or None where the file leaves it out."""
    # OpenSim 4 writes an object property as <Type name="force_length_curve">; older
    # files as <force_length_curve><Type/></force_length_curve>
    fn = next((c for c in force if c.get("name") == "force_length_curve"), None)
    if fn is None:
        holder = force.find("force_length_curve")
        fn = None if holder is None else next(iter(holder), None)
    return fn


def _polynomial_law(model, where: str, fn: ET.Element, pcsa: float) -> dict | None:
    """A PolynomialFunction or LinearFunction (a x + b) curve as a polynomial law in strain."""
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
    return {"law": "polynomial", "coefficients": coefficients, "tension_only": True}


def _spline_law(model, where: str, points, pcsa: float, degree: int) -> dict | None:
    """A SimmSpline (degree 3) or PiecewiseLinearFunction (1) curve as a spline law."""
    from .._validation.api import spline_curve_problem, spline_points_problem  # noqa: PLC0415
    from ..fibre.materials import Spline  # noqa: PLC0415

    x, y = (tuple(float(v) for v in p) for p in points)
    problem = spline_points_problem(x, y, pcsa, degree)
    if problem is None:
        spline = Spline.__new__(Spline)
        spline._setup(x, y, pcsa, degree)
        curve = spline_curve_problem(spline)
        problem = None if curve is None else ("force_length_curve", curve, None)
    if problem:
        field, expected, _got = problem
        part = "" if field == "force_length_curve" else f" ({field})"
        model.skipped.append(
            f"{where}: force_length_curve{part} cannot be expressed: expected {expected}"
        )
        return None
    law = {"law": "spline", "x": list(x), "y": list(y), "force_scale": pcsa}
    return law if degree == Spline.degree else {**law, "degree": degree}


def _number(model: OsimModel, force: ET.Element, key: str, where: str) -> float:
    """A number property of a force, 0 where the file leaves it out (OpenSim's default)."""
    el = force.find(key)
    return 0.0 if el is None else osim_float(el, model.path, f"{where}: {key}")


def _old_ligament(model: OsimModel, force: ET.Element) -> tuple[float, dict] | None:
    """(rest length, material) of an OpenSim ``Ligament``, or None where it cannot be expressed.

    Its force is pcsa_force * f(L / resting_length) above the resting length, else 0, with
    f its force_length_curve; resting_length and pcsa_force default to 0, the curve to
    OpenSim's default SimmSpline (:data:`DEFAULT_LIGAMENT_CURVE`), as OpenSim reads them.
    """
    where = f"Ligament {force.get('name')!r}"
    rest, pcsa = (_number(model, force, k, where) for k in ("resting_length", "pcsa_force"))
    if not pcsa > 0:
        model.skipped.append(f"{where}: pcsa_force is {pcsa!r}: it carries no tension")
        return None
    fn = _curve(force)
    if fn is None:
        material = _spline_law(model, where, DEFAULT_LIGAMENT_CURVE, pcsa, 3)
    elif fn.tag in ("PolynomialFunction", "LinearFunction"):
        material = _polynomial_law(model, where, fn, pcsa)
    elif fn.tag in EXPRESSIBLE and not all((fn.findtext(k) or "").strip() for k in "xy"):
        model.skipped.append(f"{where}: force_length_curve {fn.tag} has no points")
        return None
    elif fn.tag in EXPRESSIBLE:
        points = [
            osim_floats(fn.find(k), model.path, f"{where}: force_length_curve {k}", None)
            for k in ("x", "y")
        ]
        degree = 1 if fn.tag == "PiecewiseLinearFunction" else 3
        material = _spline_law(model, where, points, pcsa, degree)
    else:
        model.skipped.append(
            f"{where}: force_length_curve is a {fn.tag}, which a fibrewrap law cannot express "
            f"(only {', '.join(EXPRESSIBLE)} can be)"
        )
        return None
    return None if material is None else (rest, material)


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
