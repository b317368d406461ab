"""Arguments of the Python API: :func:`fibrewrap.solve_equilibrium`, :class:`fibrewrap.Fibre`
and the materials. Every message names the argument the caller passed."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from ..errors import InputError
from .checker import show
from .limits import MAX_FORCE, MAX_ITERATIONS, MAX_LENGTH, MIN_FORCE, TOL_MAX


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def check_positive(value: Any, name: str, low: float = MIN_FORCE) -> float:
    """``value`` as a float when it is a finite real number >= ``low`` (> 0), else InputError."""
    if not _is_real(value) or not (np.isfinite(value) and low <= float(value)):
        raise InputError(f"{name}: expected a finite number >= {low:g}, got {show(value)}")
    return float(value)


def check_coefficients(coefficients: Any, name: str) -> tuple:
    """Polynomial coefficients: at least one, all finite real numbers, not all zero."""
    try:
        c = tuple(np.atleast_1d(coefficients))
    except (TypeError, ValueError):
        c = ()
    if not c or not all(_is_real(a) and np.isfinite(a) for a in c) or not any(c):
        raise InputError(f"{name}: expected at least one finite, not all zero, coefficient, got "
                         f"{show(coefficients)}")  # fmt: skip
    return tuple(float(a) for a in c)


def check_polynomial(coefficients: Any, tension_only: bool, name: str) -> tuple:
    """Polynomial coefficients (:func:`check_coefficients`) whose law passes
    :func:`polynomial_problem`."""
    c = check_coefficients(coefficients, name)
    problem = polynomial_problem(c, tension_only)
    if problem:
        raise InputError(f"{name}: expected {problem}, got {show(coefficients)}")
    return c


def polynomial_problem(coefficients, tension_only: bool = False) -> str | None:
    """Why a polynomial law F(e) = sum_j a_j e^j is refused, or None.

    Refused: all coefficients below MIN_FORCE, a force F(e) < 0 for some strain e > 0 (a
    spring that pushes when stretched has no equilibrium worth the name), or, unless
    ``tension_only``, a force F(e) > 0 for some strain -1 < e < 0 (a compressed spring that
    pulls: its energy falls as the spring collapses, to zero length, where no direction is
    defined; F = e + 100 e^2 pulls below e = -0.01).
    """
    a = np.asarray(coefficients, dtype=float)
    if not np.abs(a).max() >= MIN_FORCE:
        return f"at least one coefficient of magnitude >= {MIN_FORCE:g} N"
    # F(e) = e q(e) with q(e) = a1 + a2 e + ...: q must not be negative for e > 0 (and,
    # with compression, for -1 < e < 0)
    q = np.polynomial.Polynomial(a)
    floor = -1e-12 * np.abs(a).max()
    stretched = _samples(q, 0.0, None)
    values = q(stretched)
    if np.any(values < floor) or a[np.flatnonzero(a)[-1]] < 0:
        bad = float(stretched[np.argmin(values)])
        return f"a force >= 0 at every strain > 0 (it is {bad * q(bad):.3g} N at strain {bad:.3g})"
    if not tension_only:
        squeezed = _samples(q, -1.0, 0.0)
        values = q(squeezed)
        if np.any(values < floor):
            bad = float(squeezed[np.argmin(values)])
            return (f"a force <= 0 at every strain from -1 to 0, or tension_only = true (it is "
                    f"{bad * q(bad):.3g} N at strain {bad:.3g})")  # fmt: skip
    return None


def _samples(q, lo: float, hi: float | None) -> np.ndarray:
    """Strains in (lo, hi) (hi None: unbounded) where q's sign can be read: between and
    beside q's real roots there, and next to both ends."""
    roots = q.roots()
    real = roots.real[np.abs(roots.imag) <= 1e-9 * (1 + np.abs(roots))]
    top = hi if hi is not None else 2.0 * max(real.max(initial=lo), lo) + 1.0 - lo
    real = np.sort(real[(real > lo) & (real < top)])
    probes = np.concatenate([[lo], real, [top]])
    tests = np.concatenate([0.5 * (probes[:-1] + probes[1:]), [lo + 1e-12 * (top - lo)]])
    if hi is None:
        tests = np.append(tests, 10.0 * top + 10.0)
    else:
        tests = np.append(tests, hi - 1e-12 * (hi - lo))
    return tests[(tests > lo) & ((tests < hi) if hi is not None else True)]


def spline_points_problem(x: Any, y: Any, force_scale: Any, degree: Any):
    """(field, expected, got) of the first problem of a spline law's parameters, or None.

    ``x`` and ``y``: as many finite numbers each (at least 2, at most MAX_CURVE_POINTS, of
    magnitude <= MAX_CURVE_VALUE), ``x`` increasing by more than CURVE_MIN_SPACING;
    ``force_scale`` a number from MIN_FORCE to MAX_FORCE N; ``degree`` 3 or 1.
    """
    from .limits import CURVE_MIN_SPACING, MAX_CURVE_POINTS, MAX_CURVE_VALUE  # noqa: PLC0415

    for field, values in (("x", x), ("y", y)):
        if not isinstance(values, list | tuple | np.ndarray) or np.ndim(values) != 1:
            return field, "a list of numbers", values
        if not 2 <= len(values) <= MAX_CURVE_POINTS:
            return field, f"2 to {MAX_CURVE_POINTS} numbers", values
        for k, v in enumerate(values):
            if not _is_real(v) or not (np.isfinite(v) and abs(float(v)) <= MAX_CURVE_VALUE):
                return f"{field}[{k}]", f"a finite number of magnitude <= {MAX_CURVE_VALUE:g}", v
    if len(y) != len(x):
        return "y", f"{len(x)} numbers, one for each x", y
    steps = np.diff(np.asarray(x, dtype=float))
    if np.any(steps <= CURVE_MIN_SPACING):
        k = int(np.argmax(steps <= CURVE_MIN_SPACING)) + 1
        return (f"x[{k}]", f"a number more than {CURVE_MIN_SPACING:g} above x[{k - 1}] = "
                f"{float(x[k - 1])!r} (x increasing)", x[k])  # fmt: skip
    if not _is_real(force_scale) or not (
        np.isfinite(force_scale) and MIN_FORCE <= float(force_scale) <= MAX_FORCE
    ):
        return "force_scale", f"a number from {MIN_FORCE:g} to {MAX_FORCE:g} N", force_scale
    if not _is_int(degree) or int(degree) not in (1, 3):
        return "degree", "3 (OpenSim's SimmSpline) or 1 (its PiecewiseLinearFunction)", degree
    return None


def check_spline(x: Any, y: Any, force_scale: Any, degree: Any, name: str):
    """A spline law's parameters as (x tuple, y tuple, force_scale, degree), else InputError."""
    problem = spline_points_problem(x, y, force_scale, degree)
    if problem:
        field, expected, got = problem
        raise InputError(f"{name}.{field}: expected {expected}, got {show(got)}")
    xs = tuple(float(v) for v in x)
    return xs, tuple(float(v) for v in y), float(force_scale), int(degree)


def spline_curve_problem(material) -> str | None:
    """Why a spline law's curve f is refused, or None.

    Refused: f(1) != 0 (a force at the rest length: OpenSim's ``Ligament`` jumps there
    from 0, a fibrewrap law does not), f < 0 somewhere from x = 1 to the last point (or to
    CURVE_CHECKED_UP_TO, if further: a spring that pushes when stretched), or f = 0 there
    throughout.  Relative to the largest |y|, with a tolerance of 1e-12.
    """
    from .limits import CURVE_CHECKED_UP_TO  # noqa: PLC0415

    scale = max(abs(v) for v in material.y)
    at_one = float(material.curve(1.0))
    if not abs(at_one) <= 1e-12 * scale:
        return (f"a curve that is 0 at x = 1 (the rest length, where a fibrewrap law has no "
                f"force), got f(1) = {at_one:.6g}")  # fmt: skip
    hi = max(material.x[-1], CURVE_CHECKED_UP_TO)
    u = material.extremes(1.0, hi)
    f = material.curve(u)
    if f.min() < -1e-12 * scale:
        k = int(np.argmin(f))
        return f"a curve >= 0 from x = 1 to x = {hi:g}, got f({u[k]:.6g}) = {f[k]:.3g}"
    if not f.max() > 1e-12 * scale:
        return f"a curve that rises above 0 between x = 1 and x = {hi:g}, got 0 throughout"
    return None


def check_spline_curve(material, name: str) -> None:
    """Raise InputError ``NAME.y: expected ...`` where :func:`spline_curve_problem` finds one."""
    problem = spline_curve_problem(material)
    if problem:
        raise InputError(f"{name}.y: expected {problem}")


def check_bool(value: Any, name: str) -> bool:
    """``value`` when it is a real bool (Python or numpy), else InputError naming ``name``."""
    if not isinstance(value, bool | np.bool_):
        raise InputError(f"{name}: expected True or False, got {show(value)}")
    return bool(value)


def _array(value: Any, name: str, what: str) -> np.ndarray:
    """``value`` as a float array, refusing strings, objects and ragged lists."""
    if isinstance(value, str | bytes) or (
        isinstance(value, np.ndarray) and not np.issubdtype(value.dtype, np.number)
    ):
        raise InputError(f"{name}: expected {what}, got {show(value)}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {what}, got {show(value)}") from None
    return a


def _finite_within(a: np.ndarray, name: str, what: str, high: float = MAX_LENGTH) -> None:
    # one reduction: a NaN or an infinity fails the comparison as a large value does
    if a.size and not float(np.abs(a).max()) <= high:
        raise InputError(f"{name}: expected {what}, finite and of magnitude <= {high:g}")


def check_point(value: Any, name: str) -> np.ndarray:
    """A (3,) point, finite, each coordinate of magnitude <= MAX_LENGTH."""
    p = _array(value, name, "3 coordinates")
    if p.shape != (3,):
        raise InputError(f"{name}: expected 3 coordinates, got shape {p.shape}")
    _finite_within(p, name, "3 coordinates")
    return p


def check_fibre_arguments(label: str, origin, insertion, n_spheres, radius, material,
                          reference_strain, rest_length, origin_body, insertion_body):  # fmt: skip
    """Check the arguments of :class:`fibrewrap.Fibre`; return (origin, insertion, radii).

    ``label`` is ``Fibre`` or ``Fibre 'NAME'``; every message is ``LABEL.ARGUMENT: ...``.
    Returns the (3,) points and the (n,) radii as float arrays.
    """
    from ..fibre.materials import Material  # noqa: PLC0415 (fibre imports this module)

    o = check_point(origin, f"{label}.origin")
    i = check_point(insertion, f"{label}.insertion")
    n = n_spheres
    if not _is_int(n) or n < 3:
        raise InputError(f"{label}.n_spheres: expected an integer >= 3, got {show(n)}")
    from .limits import BYTES_PER_NODE, fits_in_memory  # noqa: PLC0415

    refusal = fits_in_memory(int(n) * BYTES_PER_NODE)
    if refusal:
        raise InputError(f"{label}.n_spheres: expected a size that fits in memory, got {n} "
                         f"({refusal})")  # fmt: skip
    r = _array(radius, f"{label}.radius", f"a number > 0 or ({n},) numbers > 0")
    if r.ndim == 0:
        r = np.full(int(n), float(r))
    if r.shape != (n,):
        raise InputError(
            f"{label}.radius: expected a number > 0 or ({n},) numbers > 0, got shape {r.shape}"
        )
    if not (float(r.min()) > 0 and float(r.max()) <= MAX_LENGTH):  # NaN fails both
        bad = float(r[~(np.isfinite(r) & (r > 0) & (r <= MAX_LENGTH))][0])
        raise InputError(f"{label}.radius: expected numbers > 0 and <= {MAX_LENGTH:g}, got {bad!r}")
    if not isinstance(material, Material):
        raise InputError(
            f"{label}.material: expected Funk, Blankevoort, Polynomial or Spline, got "
            f"{show(material)}"
        )
    span = float(np.sqrt((i - o) @ (i - o)))
    if span == 0.0:
        raise InputError(f"{label}.insertion: expected a point different from the origin, "
                         f"got the origin {o.tolist()}")  # fmt: skip
    if rest_length is not None and reference_strain is not None:
        raise InputError(f"{label}: expected reference_strain or rest_length, not both")
    if rest_length is not None and (
        not _is_real(rest_length) or not 0 < float(rest_length) <= MAX_LENGTH
    ):
        raise InputError(f"{label}.rest_length: expected a number > 0 and <= {MAX_LENGTH:g}, "
                         f"got {show(rest_length)}")  # fmt: skip
    if reference_strain is not None and (
        not _is_real(reference_strain) or not -1.0 < float(reference_strain) < np.inf
    ):
        raise InputError(f"{label}.reference_strain: expected a finite number > -1, got "
                         f"{show(reference_strain)}")  # fmt: skip
    strain = (
        span / float(rest_length) - 1.0
        if rest_length is not None
        else float(reference_strain or 0.0)
    )
    force = float(material.force(strain))
    if not abs(force) <= MAX_FORCE:
        name = "rest_length" if rest_length is not None else "reference_strain"
        raise InputError(f"{label}.{name}: expected a strain of the straight fibre at which its "
                         f"force is <= {MAX_FORCE:g} N, got strain {strain:.3g} "
                         f"(force {force:.3g} N)")  # fmt: skip
    for name, b in (("origin_body", origin_body), ("insertion_body", insertion_body)):
        if b is not None and (not _is_int(b) or b < 0):
            raise InputError(
                f"{label}.{name}: expected an integer body id >= 0 or None, got {show(b)}"
            )
    return o, i, r


def check_obstacles(obstacles, obstacle_body):
    """Checked obstacle arrays (m, 3) float, (m,) float, (m,) int; m = 0 for None."""
    if obstacles is None:
        if obstacle_body is not None and np.size(obstacle_body):
            raise InputError("obstacle_body: expected None without obstacles")
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.intp)
    if isinstance(obstacles, str | bytes | dict) or not hasattr(obstacles, "__len__"):
        raise InputError(f"obstacles: expected a pair (centers (m, 3), radii (m,)), got "
                         f"{show(obstacles)}")  # fmt: skip
    if len(obstacles) != 2:
        raise InputError(f"obstacles: expected a pair (centers (m, 3), radii (m,)), got "
                         f"{len(obstacles)} items")  # fmt: skip
    centers, radii = obstacles
    c = _array(centers, "obstacles[0] (centers)", "an (m, 3) array of numbers")
    r = _array(radii, "obstacles[1] (radii)", "an (m,) array of numbers")
    if c.size == 0 and r.size == 0:
        c, r = np.zeros((0, 3)), np.zeros(0)
    if c.ndim != 2 or c.shape[1] != 3:
        raise InputError(f"obstacles[0] (centers): expected shape (m, 3), got {c.shape}")
    if r.shape != (len(c),):
        raise InputError(
            f"obstacles[1] (radii): expected shape ({len(c)},) for {len(c)} centres, got {r.shape}"
        )
    _finite_within(c, "obstacles[0] (centers)", "coordinates")
    if r.size and not (float(r.min()) > 0 and float(r.max()) <= MAX_LENGTH):  # NaN fails both
        raise InputError(f"obstacles[1] (radii): expected numbers > 0 and <= {MAX_LENGTH:g}")
    if obstacle_body is None:
        body = np.zeros(len(c), dtype=np.intp)
    else:
        try:
            body = None if isinstance(obstacle_body, str) else np.asarray(obstacle_body).ravel()
        except (TypeError, ValueError):
            body = None
        if (
            body is None
            or body.shape != (len(c),)
            or not np.issubdtype(body.dtype, np.integer)
            or (body.size and body.min() < 0)
        ):
            raise InputError(
                f"obstacle_body: expected ({len(c)},) integer body ids >= 0, got "
                f"{show(obstacle_body)}"
            )
    return c, r, body.astype(np.intp)


def check_solve_options(tol, max_iterations, attachment_clearance, n_nodes: int):
    """Check ``tol``, ``max_iterations`` and ``attachment_clearance`` of solve_equilibrium.

    Returns ``(tol, max_iterations, attachment_clearance)``: a float, an int, and None,
    a float or an (n_nodes,) float array.
    """
    if not _is_real(tol) or not (np.isfinite(tol) and 0 < tol <= TOL_MAX):
        raise InputError(f"tol: expected a number in (0, {TOL_MAX:g}], got {show(tol)}")
    if not _is_int(max_iterations) or not 1 <= max_iterations <= MAX_ITERATIONS:
        raise InputError(f"max_iterations: expected an integer from 1 to {MAX_ITERATIONS}, got "
                         f"{show(max_iterations)}")  # fmt: skip
    clear = attachment_clearance
    if clear is not None:
        what = f"a number >= 0 or ({n_nodes},) numbers >= 0 (one per node of all fibres)"
        a = _array(clear, "attachment_clearance", what)
        if a.ndim != 0 and a.shape != (n_nodes,):
            raise InputError(f"attachment_clearance: expected {what}, got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > MAX_LENGTH):
            raise InputError(f"attachment_clearance: expected {what}, finite and <= "
                             f"{MAX_LENGTH:g}, got {show(clear)}")  # fmt: skip
        clear = float(a) if a.ndim == 0 else a
    return float(tol), int(max_iterations), clear
