"""Small synthetic scenes for the solver's tests and benchmark: a bumpy sheet of spheres."""

from __future__ import annotations

import numpy as np

from ..fibre.chain import Fibre
from ..fibre.materials import Funk

__all__ = [
    "bumpy_surface",
    "fibres_over_surface",
    "bed_of_spheres",
    "octree_ball",
    "dome_sheet",
    "sphere_sweep",
    "crossing_bundles",
]

BUNDLE_SPACING = 2.2  # between the fibres of a bundle of crossing_bundles (radius 1)


def bumpy_surface(half_width: float = 19.0, spacing: float = 1.0, radius: float = 0.8,
                  ridge: float = 1.2, ridge_width: float = 30.0, bumps: float = 0.35,
                  shift: float = 0.0):  # fmt: skip
    """A square sheet of overlapping spheres over z = 0: a ridge along y plus bumps.

    Parameters
    ----------
    half_width : float
        The sheet spans [-half_width, half_width]^2 (length unit).
    spacing, radius : float
        Grid spacing of the sphere centres and their radius.
    ridge, ridge_width : float
        Height and width (variance, length^2) of the Gaussian ridge exp(-x^2 / ridge_width).
    bumps : float
        Amplitude of the bumps sin(1.3 x) cos(1.1 y).
    shift : float
        Slide the whole relief by this much along x (for quasi-static sequences).

    Returns
    -------
    centers : (m, 3) float
    radii : (m,) float
    """
    g = np.arange(-half_width, half_width + 1e-9, spacing)
    X, Y = np.meshgrid(g, g, indexing="ij")
    x = X - shift
    Z = ridge * np.exp(-(x**2) / ridge_width) + bumps * np.sin(1.3 * x) * np.cos(1.1 * Y)
    return np.c_[X.ravel(), Y.ravel(), Z.ravel()], np.full(X.size, radius)


def fibres_over_surface(ys, length: float = 32.0, height: float = 1.6, n_spheres: int = 40,
                        converge: float = 0.8):  # fmt: skip
    """Funk fibres (A = 5 N, B = 40, 2 % reference strain) side by side across the ridge.

    Fibre i runs from (-length/2, ys[i], height) to (length/2, converge * ys[i], height), so
    neighbours press against each other towards their insertions; both ends are attached to
    body 0 (the sheet).
    """
    return [
        Fibre(
            origin=(-length / 2, y, height),
            insertion=(length / 2, converge * y, height),
            n_spheres=n_spheres,
            radius=1.0,
            material=Funk(A=5.0, B=40.0),
            reference_strain=0.02,
            name=f"f{i}",
            origin_body=0,
            insertion_body=0,
        )  # fmt: skip
        for i, y in enumerate(ys)
    ]


def _funk_fibre(origin, insertion, *, n_spheres=40, radius=1.0, B=40.0, rest_factor=0.99,
                name="", body=0):  # fmt: skip
    """A Funk fibre (A = 5 N) with rest length ``rest_factor`` times its straight length."""
    o, i = np.asarray(origin, float), np.asarray(insertion, float)
    return Fibre(origin=o, insertion=i, n_spheres=n_spheres, radius=radius,
                 material=Funk(A=5.0, B=B), rest_length=rest_factor * float(np.linalg.norm(i - o)),
                 name=name, origin_body=body, insertion_body=body)  # fmt: skip


def bed_of_spheres(seed: int = 0, spacing: float = 1.6, radius: float = 1.2, noise: float = 0.2):
    """Four fibres through a bumpy bed of overlapping spheres (the straight start cuts it).

    The bed: centres on a grid of ``spacing`` over [-32, 32] x [-9, 9] at
    z = -1.5 + 0.35 |y| + 0.5 sin(x / 4) + uniform noise of +-``noise``; the fibres (40
    spheres, r = 1, rest length 0.99 of the straight length) run from (-30, y, -1) to
    (30, y, -1), y = -3.3 + 2.2 k, both ends attached to the bed (body 0).

    Returns
    -------
    fibres : list of Fibre
    obstacles : ((m, 3) float, (m,) float)
    """
    rng = np.random.default_rng(seed)
    gx = np.arange(-32.0, 32.0 + 1e-9, spacing)
    gy = np.arange(-9.0, 9.0 + 1e-9, spacing)
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    Z = -1.5 + 0.35 * np.abs(Y) + 0.5 * np.sin(X / 4) + rng.uniform(-noise, noise, X.shape)
    centers = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    fibres = [_funk_fibre((-30, y, -1), (30, y, -1), name=f"f{k}")
              for k, y in enumerate(-3.3 + 2.2 * np.arange(4))]  # fmt: skip
    return fibres, (centers, np.full(len(centers), radius))


def octree_ball(radius: float = 20.0, fibre_radius: float = 1.0, B: float = 40.0,
                n_spheres: int = 40):  # fmt: skip
    """A fibre straight through a ball made of 64 equal spheres on a 4 x 4 x 4 grid.

    The level-2 cells of an octree of the ball of ``radius`` (each sphere circumscribes its
    cell); the fibre runs along x through the middle, 0.1 off the centre line in y, from
    -2.5 to 2.5 ball radii, unattached.
    """
    h = radius / 2.0
    g = (np.arange(4) - 1.5) * h
    C = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    fib = _funk_fibre((-2.5 * radius, 0.1, 0.0), (2.5 * radius, 0.1, 0.0), n_spheres=n_spheres,
                      radius=fibre_radius, B=B, body=None)  # fmt: skip
    return [fib], (C, np.full(len(C), h * np.sqrt(3.0) / 2.0))


def dome_sheet(radius: float = 20.0, sphere: float = 1.5, spacing: float = 2.0):
    """A dome (a spherical cap sheet of spheres) that the straight fibre crosses twice.

    Sphere centres on the upper half of a sphere of ``radius`` about the origin (polar angle
    up to 80 degrees), about ``spacing`` apart; the fibre (40 spheres, r = 1) runs along x at
    z = 8, from -30 to 30, so it enters and leaves the dome; unattached.
    """
    pts = []
    n_lat = int(np.ceil(radius * np.radians(80) / spacing))
    for i in range(n_lat + 1):
        th = np.radians(80) * i / n_lat
        ring = 2 * np.pi * radius * np.sin(th)
        n = max(1, int(np.ceil(ring / spacing)))
        ph = 2 * np.pi * (np.arange(n) + 0.5 * (i % 2)) / n
        pts.append(radius * np.c_[np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph),
                                  np.full(n, np.cos(th))])  # fmt: skip
    C = np.concatenate(pts)
    fib = _funk_fibre((-30.0, 0.0, 8.0), (30.0, 0.0, 8.0), body=None)
    return [fib], (C, np.full(len(C), sphere))


def sphere_sweep(n_steps: int = 61, step: float = 0.4, R: float = 10.0):
    """One fibre (40 spheres, r = 0.5, Funk 5 N / 40) and a sphere crossing its line.

    The sphere (radius ``R``) moves along z from -(n_steps - 1) step / 2 to +..., passing
    exactly through the fibre's line (from (-30, 0, 0) to (30, 0, 0)) at the middle step.

    Returns
    -------
    fibre : Fibre
    centers : (n_steps, 3) float
        The sphere's centre at each step.
    R : float
    """
    fib = Fibre(origin=(-30.0, 0.0, 0.0), insertion=(30.0, 0.0, 0.0), n_spheres=40, radius=0.5,
                material=Funk(A=5.0, B=40.0), reference_strain=0.0)  # fmt: skip
    z = (np.arange(n_steps) - (n_steps - 1) / 2) * step
    return fib, np.c_[np.zeros(n_steps), np.zeros(n_steps), z], R


def crossing_bundles(n_fibres: int, n_spheres: int, shift: float = 0.0):
    """(fibres, (centers, radii)): two crossing bundles over a field sized to them
    (``benchmarks/scale.py``'s scenes).

    Bundle one (the first half, at least one fibre) runs along x at height 1.6, bundle two
    along y at height 3.8; fibres of a bundle are BUNDLE_SPACING apart. Both ends of every fibre
    are attached to body 0 (the field): Funk fibres (A = 5 N, B = 40) of radius 1 at 2 %
    reference strain. ``shift`` slides the field along x (:func:`bumpy_surface`).
    """
    length = 0.8 * n_spheres
    n_a = max(1, n_fibres // 2) if n_fibres > 4 else n_fibres
    n_b = n_fibres - n_a
    half = 0.5 * length + 2.0
    centers, radii = bumpy_surface(half_width=half, shift=shift)
    kw = dict(n_spheres=n_spheres, radius=1.0, material=Funk(A=5.0, B=40.0),
              reference_strain=0.02, origin_body=0, insertion_body=0)  # fmt: skip
    fibres = []
    for i, c in enumerate(BUNDLE_SPACING * (np.arange(n_a) - 0.5 * (n_a - 1))):
        fibres.append(Fibre(origin=(-length / 2, c, 1.6), insertion=(length / 2, c, 1.6),
                            name=f"a{i}", **kw))  # fmt: skip
    for i, c in enumerate(BUNDLE_SPACING * (np.arange(n_b) - 0.5 * (n_b - 1))):
        fibres.append(Fibre(origin=(c, -length / 2, 3.8), insertion=(c, length / 2, 3.8),
                            name=f"b{i}", **kw))  # fmt: skip
    return fibres, (centers, radii)
