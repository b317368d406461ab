"""The Python API checks its arguments: InputError naming the argument the caller passed."""

from __future__ import annotations

import numpy as np
import pytest

from fibrewrap import Blankevoort, Fibre, Funk, Polynomial, solve_equilibrium
from fibrewrap.errors import InputError


def fibre(**kw) -> Fibre:
    args = dict(origin=(-20, 0, 0), insertion=(20, 0, 0), n_spheres=8, radius=1.0, material=Funk())
    return Fibre(**(args | kw))


BALL = (np.zeros((1, 3)), np.array([8.0]))


@pytest.mark.parametrize(
    "kw,argument",
    [
        (
            {"obstacles": (np.zeros((3, 4)), np.ones(4))},
            "obstacles[0] (centers): expected shape (m, 3)",
        ),
        ({"obstacles": (np.zeros((2, 4)), np.ones(2))}, "obstacles[0] (centers)"),
        ({"obstacles": ("abc", "def")}, "obstacles[0] (centers)"),
        ({"obstacles": (np.zeros((1, 3)), "8")}, "obstacles[1] (radii)"),
        (
            {"obstacles": (np.zeros((2, 3)), np.ones(3))},
            "obstacles[1] (radii): expected shape (2,)",
        ),
        ({"obstacles": (np.zeros((1, 3)), np.array([-1.0]))}, "obstacles[1] (radii)"),
        ({"obstacles": "ball"}, "obstacles: expected a pair"),
        ({"obstacles": BALL, "obstacle_body": [-1]}, "obstacle_body"),
        ({"tol": "1e-8"}, "tol:"),
        ({"tol": float("nan")}, "tol:"),
        ({"max_iterations": "abc"}, "max_iterations:"),
        ({"max_iterations": 2.7}, "max_iterations:"),
        ({"max_iterations": True}, "max_iterations:"),
        (
            {"attachment_clearance": np.ones(3)},
            "attachment_clearance: expected a number >= 0 or (8,)",
        ),
        ({"attachment_clearance": -1.0}, "attachment_clearance:"),
        ({"attachment_clearance": float("nan")}, "attachment_clearance:"),
        ({"attachment_clearance": "wide"}, "attachment_clearance:"),
    ],
)
def test_solve_equilibrium_names_the_bad_argument(kw, argument):
    with pytest.raises(InputError) as info:
        solve_equilibrium([fibre()], **({"obstacles": BALL} | kw))
    assert str(info.value).startswith(argument.split(":")[0])
    assert argument in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "kw,argument",
    [
        ({"origin_body": -3}, "Fibre.origin_body"),
        ({"insertion_body": 1.5}, "Fibre.insertion_body"),
        ({"origin_body": True}, "Fibre.origin_body"),
        ({"radius": 1e300}, "Fibre.radius"),
        ({"radius": np.ones(3)}, "Fibre.radius"),
        ({"radius": "thick"}, "Fibre.radius"),
        ({"origin": (0, 0, np.nan)}, "Fibre.origin"),
        ({"origin": (0, 0, 1e300)}, "Fibre.origin"),
        ({"insertion": "far"}, "Fibre.insertion"),
        ({"insertion": (-20, 0, 0)}, "Fibre.insertion"),
        ({"n_spheres": 1_000_000_000_000}, "Fibre.n_spheres"),
        ({"n_spheres": 2}, "Fibre.n_spheres"),
        ({"rest_length": "long"}, "Fibre.rest_length"),
        ({"reference_strain": -2.0}, "Fibre.reference_strain"),
        ({"material": "funk"}, "Fibre.material"),
    ],
)
def test_fibre_names_the_bad_argument(kw, argument):
    with pytest.raises(InputError) as info:
        fibre(**kw)
    assert str(info.value).startswith(argument + ":"), str(info.value)


def test_a_huge_radius_does_not_blame_x0():
    with pytest.raises(InputError) as info:
        solve_equilibrium([fibre(radius=1e300)], obstacles=BALL)
    assert "x0" not in str(info.value) and "Fibre.radius" in str(info.value)


def test_a_memory_estimate_is_given_for_a_huge_fibre():
    with pytest.raises(InputError, match=r"Fibre\.n_spheres: .*needs ~"):
        fibre(n_spheres=10**12)


@pytest.mark.parametrize(
    "make,argument",
    [
        (lambda: Funk(tension_only="no"), "Funk.tension_only"),
        (lambda: Funk(tension_only=1), "Funk.tension_only"),
        (lambda: Blankevoort(stiffness=10.0, tension_only="yes"), "Blankevoort.tension_only"),
        (lambda: Polynomial((1.0,), tension_only="false"), "Polynomial.tension_only"),
        (lambda: Funk(A=float("inf")), "Funk.A"),
        (lambda: Funk(B="40"), "Funk.B"),
        (lambda: Polynomial((0.0,)), "Polynomial.coefficients"),
        (lambda: Polynomial(("a",)), "Polynomial.coefficients"),
    ],
)
def test_materials_want_real_bools_and_numbers(make, argument):
    with pytest.raises(InputError) as info:
        make()
    assert str(info.value).startswith(argument + ":")


def test_good_arguments_still_solve():
    assert Funk(tension_only=np.bool_(False)).tension_only is False
    res = solve_equilibrium(
        [fibre(origin_body=1, insertion_body=1)],
        obstacles=BALL,
        obstacle_body=np.array([0]),
        tol=np.float64(1e-8),
        max_iterations=np.int64(100),
        attachment_clearance=np.full(8, 1.0),
    )
    assert res.converged
