"""The coverage guarantee: grow leaf spheres until every point of the surface lies in one."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def fine_triangles(mesh: trimesh.Trimesh, count: int = 30000) -> np.ndarray:
    """The mesh surface tiled by small triangles, none with an edge over a bound; (m, 3, 3).

    The bound is the side of an equilateral triangle of area ``mesh.area / count``. Each
    triangle is bisected at the midpoint of its longest edge until no edge exceeds it
    (Rivara's longest-edge bisection, each triangle on its own: the tiling need not be
    conforming, only cover the surface), so that the long slivers of a bone mesh give a
    few times ``count`` triangles and not the hundreds of thousands of midpoint subdivision.
    """
    edge = float(np.sqrt(4.0 * mesh.area / (np.sqrt(3.0) * count)))
    tri = np.asarray(mesh.triangles, dtype=float)
    for _ in range(MAX_BISECTIONS):
        split = _longest(tri)[0] > edge
        if not split.any():
            break
        tri = _bisect(tri, split)
    return tri


MAX_BISECTIONS = 64
"""Rounds of longest-edge bisection at most (each halves the longest edges)."""


def _longest(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Length (m,) and index (m,) of each triangle's longest edge (edge k: corner k to k+1)."""
    length = np.linalg.norm(np.roll(tri, -1, axis=1) - tri, axis=2)
    k = np.argmax(length, axis=1)
    return length[np.arange(len(tri)), k], k


def _bisect(tri: np.ndarray, split: np.ndarray) -> np.ndarray:
    """``tri`` with the triangles of ``split`` cut in two at the midpoint of their longest
    edge; the halves keep the winding of the parent (they go last)."""
    t = tri[split]
    k = _longest(t)[1]
    rows = np.arange(len(t))
    a, b, c = t[rows, k], t[rows, (k + 1) % 3], t[rows, (k + 2) % 3]
    mid = (a + b) / 2
    return np.concatenate([tri[~split], np.stack([a, mid, c], 1), np.stack([mid, b, c], 1)])


def refine_near(
    triangles: np.ndarray, centres: np.ndarray, radii: np.ndarray, edges: np.ndarray
) -> np.ndarray:
    """Bisect the triangles that reach into given balls until their edges are short enough.

    A triangle whose bounding ball (centroid, farthest corner) meets ball i and whose
    longest edge exceeds ``edges[i]`` is bisected at the midpoint of its longest edge
    (as in :func:`fine_triangles`), again and again; the others are kept as they are. The
    result still tiles the surface the input tiled.

    Parameters
    ----------
    triangles : (m, 3, 3) float
    centres : (b, 3) float
    radii : (b,) float
        The balls, in length units.
    edges : (b,) float
        Longest edge allowed to a triangle meeting each ball.

    Returns
    -------
    (m', 3, 3) float
    """
    tri = np.asarray(triangles, dtype=float)
    if len(centres) == 0:
        return tri
    balls = cKDTree(centres)
    for _ in range(MAX_BISECTIONS):
        mid = tri.mean(axis=1)
        size = np.linalg.norm(tri - mid[:, None], axis=2).max(axis=1)
        # the least edge allowed by any ball the triangle's bounding ball meets
        near = balls.query_ball_point(mid, size + radii.max())
        allowed = np.full(len(tri), np.inf)
        counts = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(tri))
        which = np.fromiter((j for x in near for j in x), dtype=np.int64, count=int(counts.sum()))
        owner = np.repeat(np.arange(len(tri)), counts)
        meets = np.linalg.norm(mid[owner] - centres[which], axis=1) <= size[owner] + radii[which]
        np.minimum.at(allowed, owner[meets], edges[which[meets]])
        split = _longest(tri)[0] > allowed
        if not split.any():
            break
        tri = _bisect(tri, split)
    return tri


COVER_PAIRS = 1_000_000
"""(sphere, small triangle) pairs the coverage pass holds at once (about 100 MB)."""


def _sphere_chunks(counts: np.ndarray, limit: int) -> list[np.ndarray]:
    """Consecutive runs of sphere indices holding at most ``limit`` pairs each (one at least)."""
    bounds, total, start = [], 0, 0
    for j, c in enumerate(counts.tolist()):
        if total + c > limit and j > start:
            bounds.append(np.arange(start, j))
            start, total = j, 0
        total += c
    if start < len(counts):
        bounds.append(np.arange(start, len(counts)))
    return bounds


def _pairs(tiles: cKDTree, triangles, centers, reach, spheres):
    """(sphere, triangle, farthest-corner distance) for the spheres ``spheres`` and the
    triangles whose centre lies within ``reach`` of the sphere's centre, sorted by sphere."""
    balls = tiles.query_ball_point(centers[spheres], reach[spheres], return_sorted=False)
    counts = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(balls))
    tri = np.fromiter((i for b in balls for i in b), dtype=np.int64, count=int(counts.sum()))
    sph = np.repeat(spheres, counts)
    return sph, tri, _farthest(triangles, tri, centers[sph])


def _farthest(triangles: np.ndarray, tri: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Distance from each point ``at[i]`` to the farthest corner of ``triangles[tri[i]]``
    (one formula everywhere, so that a radius grown to it passes the containment test)."""
    far = np.zeros(len(tri))
    for k in range(3):
        gap = triangles[tri, k] - at
        far = np.maximum(far, np.einsum("ij,ij->i", gap, gap))
    return np.sqrt(far)


def inside_one_sphere(centers: np.ndarray, radii: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Whether each triangle lies inside at least one sphere (its three corners in the same one).

    Exact (a sphere is convex), in runs of spheres of at most :data:`COVER_PAIRS`
    candidate pairs: the triangles whose centre lies within ``radius + largest triangle
    radius`` of a sphere's centre (a KD-tree of the triangle centres).

    Parameters
    ----------
    centers : (n, 3) float
    radii : (n,) float
    triangles : (m, 3, 3) float

    Returns
    -------
    inside : (m,) bool
    """
    centers = np.asarray(centers, dtype=float)
    radii = np.asarray(radii, dtype=float)
    tri_centre = triangles.mean(axis=1)
    tri_radius = np.linalg.norm(triangles - tri_centre[:, None], axis=2).max(axis=1)
    # (sphere, triangle) pairs where the sphere reaches the triangle's bounding ball
    reach = radii + tri_radius.max()
    tiles = cKDTree(tri_centre)
    counts = tiles.query_ball_point(centers, reach, return_length=True)
    inside = np.zeros(len(triangles), dtype=bool)
    for run in _sphere_chunks(np.asarray(counts), COVER_PAIRS):
        sph, tri, far = _pairs(tiles, triangles, centers, reach, run)
        inside[tri[far <= radii[sph]]] = True
    return inside


def cover_surface(
    centers: np.ndarray,
    radii: np.ndarray,
    depth: np.ndarray,
    triangles: np.ndarray,
    inside: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Grow spheres so that every small triangle lies inside at least one of them.

    A sphere is convex, so a triangle whose three corners are inside it is inside it; since
    the small triangles tile the surface, the grown spheres cover every point of the
    surface, not just samples. Each uncovered triangle goes to the sphere whose resulting
    error, new radius minus the depth of its centre below the surface, is least (ties to
    the lower index); that sphere's radius grows to reach the triangle's farthest corner.
    Candidate pairs come from a KD-tree of the triangle centres, a run of spheres at a
    time (:data:`COVER_PAIRS` pairs at most), so that the memory does not grow with the
    mesh.

    Parameters
    ----------
    centers : (n, 3) float
    radii : (n,) float
    depth : (n,) float
        Distance of each centre inside the surface (negative outside).
    triangles : (m, 3, 3) float
    inside : (m,) bool, optional
        Which triangles already lie in one sphere, if known (:func:`split_bare`).

    Returns
    -------
    radii : (n,) float
        Grown radii (never smaller than the input).
    grown : int
        Number of spheres that grew.
    """
    radii = np.asarray(radii, dtype=float).copy()
    centers = np.asarray(centers, dtype=float)
    if inside is None:
        inside = inside_one_sphere(centers, radii, triangles)
    bare = np.flatnonzero(~inside)
    if len(bare) == 0:
        return radii, 0
    tri_centre = triangles.mean(axis=1)
    tri_radius = np.linalg.norm(triangles - tri_centre[:, None], axis=2).max(axis=1)
    reach = radii + tri_radius.max()
    # for each bare triangle, the pair of least error (new radius minus depth)
    best_error = np.full(len(bare), np.inf)
    chosen = np.full(len(bare), -1)
    new_r = np.zeros(len(bare))
    near = cKDTree(tri_centre[bare])
    counts = near.query_ball_point(centers, reach, return_length=True)
    for run in _sphere_chunks(np.asarray(counts), COVER_PAIRS):
        sph, owner, far = _pairs(near, triangles[bare], centers, reach, run)
        error = far - depth[sph]
        order = np.lexsort((error, owner))
        first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]] if len(order) else order
        o = owner[first]
        better = error[first] < best_error[o]
        o, first = o[better], first[better]
        best_error[o], chosen[o], new_r[o] = error[first], sph[first], far[first]
    lost = chosen < 0
    if lost.any():  # no sphere near: the nearest centre grows
        t = bare[lost]
        _, nearest = cKDTree(centers).query(tri_centre[t])
        chosen[lost] = nearest
        new_r[lost] = _farthest(triangles, t, centers[nearest])
    np.maximum.at(radii, chosen, new_r)
    return radii, int(len(np.unique(chosen)))


COVER_BISECTIONS = 4
"""Rounds in which a small triangle lying in no single sphere is bisected before the
coverage pass grows a sphere for it (each round halves the longest edges)."""


def split_bare(
    centers: np.ndarray, radii: np.ndarray, triangles: np.ndarray, rounds: int = COVER_BISECTIONS
) -> np.ndarray:
    """The tiling with each triangle that lies in no single sphere bisected, up to ``rounds``
    times (longest edge first, as in :func:`fine_triangles`); the rest kept as they are.

    A triangle across the border of two overlapping spheres lies in their union but in
    neither; its halves often lie in one each, and then no sphere has to grow for it.

    Returns
    -------
    triangles : (m', 3, 3) float
        Still a tiling of the same surface.
    inside : (m',) bool
        Which of them lie in one sphere (for :func:`cover_surface`).
    """
    tri = np.asarray(triangles, dtype=float)
    inside = inside_one_sphere(centers, radii, tri)
    for _ in range(rounds):
        if inside.all():
            break
        # the halves go last: test only them
        tri = _bisect(tri, ~inside)
        halves = inside_one_sphere(centers, radii, tri[int(inside.sum()) :])
        inside = np.concatenate([np.ones(int(inside.sum()), dtype=bool), halves])
    return tri, inside


TIGHT_FLOOR = 1e-9
"""Radius, over the largest |coordinate| + 1, left to a sphere that holds no triangle
as the best holder and whose centre is not inside (a radius must stay positive)."""


def tighten(
    centers: np.ndarray, radii: np.ndarray, depth: np.ndarray, triangles: np.ndarray
) -> np.ndarray:
    """Shrink each sphere to the triangles it holds with less error than any other sphere.

    Every small triangle held by some sphere (its three corners inside) goes to the holder
    of least error (farthest corner minus the depth of the centre; ties to the lower
    index), and each sphere shrinks to the farthest corner of the triangles it was given
    (one given none shrinks to its depth: it then lies inside the surface). No radius
    grows, and every triangle held before is held after, by its holder: the coverage the
    pass made stays, the union sticks out less where spheres overlapped. In runs of at
    most :data:`COVER_PAIRS` pairs.

    Parameters
    ----------
    centers : (n, 3) float
    radii : (n,) float
    depth : (n,) float
        Distance of each centre inside the surface (negative outside).
    triangles : (m, 3, 3) float

    Returns
    -------
    radii : (n,) float
    """
    centers = np.asarray(centers, dtype=float)
    radii = np.asarray(radii, dtype=float)
    tri_centre = triangles.mean(axis=1)
    tri_radius = np.linalg.norm(triangles - tri_centre[:, None], axis=2).max(axis=1)
    reach = radii + tri_radius.max()
    tiles = cKDTree(tri_centre)
    counts = np.asarray(tiles.query_ball_point(centers, reach, return_length=True))
    best = np.full(len(triangles), np.inf)
    owner = np.full(len(triangles), -1)
    need = np.zeros(len(triangles))
    for run in _sphere_chunks(counts, COVER_PAIRS):
        sph, tri, far = _pairs(tiles, triangles, centers, reach, run)
        held = far <= radii[sph]
        sph, tri, far = sph[held], tri[held], far[held]
        error = far - depth[sph]
        order = np.lexsort((sph, error, tri))
        first = order[np.r_[True, tri[order][1:] != tri[order][:-1]]] if len(order) else order
        t = tri[first]
        better = error[first] < best[t]
        t, first = t[better], first[better]
        best[t], owner[t], need[t] = error[first], sph[first], far[first]
    floor = TIGHT_FLOOR * (1.0 + float(np.abs(centers).max()))
    new = np.maximum(depth, floor)
    given = owner >= 0
    fit = np.full(len(radii), -np.inf)
    np.maximum.at(fit, owner[given], need[given])
    new = np.where(np.isfinite(fit), fit, new)
    return np.minimum(radii, new)
