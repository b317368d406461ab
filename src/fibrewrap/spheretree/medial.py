"""Medial-axis spheres from the Voronoi diagram of surface samples, and the top-down hierarchy.

Shared by the Hubbard and Burst builders: the Voronoi vertices of points sampled on the
surface that lie inside the object approximate its medial axis, and the sphere at such a
vertex through its generating samples is (nearly) a maximal inscribed sphere (Hubbard 1996;
Bradshaw & O'Sullivan 2004, sec. 3).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import QhullError, Voronoi, cKDTree

from ..mesh.proximity import closest_point, signed_distance, surface_distance
from ..mesh.winding import contains
from .geometry import ritter_sphere


@dataclass(frozen=True)
class MedialSet:
    """Medial spheres of a mesh and the surface points they must cover.

    Attributes
    ----------
    centers : (m, 3) float
        Voronoi vertices inside the object.
    depth : (m,) float
        Distance of each centre to the surface (exact, to the triangles): a sphere of radius
        r there sticks out of the object by about ``r - depth``.
    points : (n, 3) float
        Surface points to cover (vertices of the small-triangle tiling).
    best : (n,) int
        For each point, the medial sphere that reaches it with the least error.
    samples : int
        Surface samples the Voronoi diagram was finally built from.
    """

    centers: np.ndarray
    depth: np.ndarray
    points: np.ndarray
    best: np.ndarray
    samples: int


QHULL_OPTIONS = ("Qbb Qz", "Qbb Qz Q12", "Qbb Qz QJ")
"""Qhull options tried in turn for the Voronoi diagram: the usual, then with wide merges
allowed (Q12), then with the input joggled (QJ), for nearly degenerate generators such as
the many coplanar vertices of a decimated flat-faced mesh."""


def _voronoi(samples: np.ndarray) -> Voronoi:
    """The Voronoi diagram of ``samples : (n, 3)`` by Qhull, retried with :data:`QHULL_OPTIONS`."""
    for options in QHULL_OPTIONS[:-1]:
        try:
            return Voronoi(samples, qhull_options=options)
        except QhullError:
            continue
    return Voronoi(samples, qhull_options=QHULL_OPTIONS[-1])


def _voronoi_inside(mesh: trimesh.Trimesh, samples: np.ndarray):
    """Voronoi vertices of ``samples`` inside ``mesh`` and each sample's cell vertices.

    Returns
    -------
    vertices : (m, 3) float
    cells : (len(samples), w) int
        Indices into ``vertices`` of the vertices of each sample's cell, padded with -1.
    """
    vor = _voronoi(samples)
    vertices = vor.vertices
    lo, hi = mesh.bounds
    index = np.flatnonzero(np.all((vertices >= lo) & (vertices <= hi), axis=1))
    index = index[contains(mesh, vertices[index])]
    new = np.full(len(vertices) + 1, -1)
    new[index] = np.arange(len(index))
    regions = [vor.regions[i] for i in vor.point_region]
    width = max(len(r) for r in regions)
    cells = np.full((len(samples), width), -1, dtype=np.int64)
    for g, region in enumerate(regions):
        cells[g, : len(region)] = region
    # -1 (the vertex at infinity) maps to the padding slot, which is -1
    return vertices[index], new[cells]


def _best_sphere(points, centers, depth, generators, cells, k: int = 16):
    """For each point the sphere of least error ``|x - c| - d`` (ties to deeper spheres).

    Candidates: the ``k`` nearest centres and the Voronoi vertices of the cell of the
    nearest generator (the medial spheres touching that sample, the deep ones included).

    Returns
    -------
    best : (n,) int
    error : (n,) float
    """
    k = min(k, len(centers))
    near = cKDTree(centers).query(points, k=k)[1].reshape(len(points), k)
    gen = cKDTree(generators).query(points)[1]
    # the deepest 24 vertices of each cell are enough (the deep spheres are the ones wanted)
    key = np.where(cells >= 0, -depth[np.maximum(cells, 0)], np.inf)
    order = np.argsort(key, axis=1)[:, :24]
    cells = np.take_along_axis(cells, order, axis=1)
    cand = np.hstack([near, cells[gen]])
    ok = cand >= 0
    safe = np.where(ok, cand, 0)
    score = np.linalg.norm(points[:, None, :] - centers[safe], axis=2) - 1.02 * depth[safe]
    pick = np.argmin(np.where(ok, score, np.inf), axis=1)
    best = safe[np.arange(len(points)), pick]
    error = np.linalg.norm(points - centers[best], axis=1) - depth[best]
    return best, error


def medial_spheres(
    mesh: trimesh.Trimesh,
    points: np.ndarray,
    samples: int = 500,
    seed: int = 0,
    rounds: int = 1,
    tolerance: float = 0.002,
    max_samples: int | None = None,
) -> MedialSet:
    """Adaptive medial-axis approximation (Bradshaw & O'Sullivan 2004, sec. 3.2).

    Start from the Voronoi diagram of ``samples`` uniform surface samples plus the mesh
    vertices; then, for ``rounds`` rounds, add the surface points no medial sphere reaches
    within ``tolerance * bbox diagonal`` as new samples and rebuild the diagram, so that the
    approximation is refined where it is poor. G. Bradshaw and C. O'Sullivan, "Adaptive
    medial-axis approximation for sphere-tree construction", ACM TOG 23(1) (2004) 1-26.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    points : (n, 3) float
        Surface points the spheres must come to cover.
    samples : int
    seed : int
    rounds : int
    tolerance : float
        Error (over the bounding-box diagonal) above which a point is resampled.
    max_samples : int, optional
        Cap on the samples (default ``6 * samples`` plus the vertices).

    Returns
    -------
    MedialSet
    """
    rng = np.random.default_rng(seed)
    diag = float(np.linalg.norm(mesh.extents))
    cap = 6 * samples if max_samples is None else max_samples
    base, _ = trimesh.sample.sample_surface(mesh, samples, seed=rng)
    gen = np.unique(np.vstack([base, mesh.vertices]), axis=0)
    for r in range(rounds + 1):
        centers, cells = _voronoi_inside(mesh, gen)
        depth = surface_distance(mesh, centers)
        # drop spheres far smaller than the sample spacing: sampling noise on flat faces
        spacing = np.sqrt(mesh.area / len(gen))
        keep = depth > 0.05 * spacing
        renumber = np.full(len(centers) + 1, -1)
        renumber[np.flatnonzero(keep)] = np.arange(int(keep.sum()))
        centers, depth, cells = centers[keep], depth[keep], renumber[cells]
        last = r == rounds or len(gen) >= cap + len(mesh.vertices)
        # intermediate rounds only look for poor points: a subset is enough
        probe = np.arange(len(points))
        if not last and len(points) > 10000:
            probe = np.sort(rng.choice(len(points), 10000, replace=False))
        best, error = _best_sphere(points[probe], centers, depth, gen, cells)
        poor = probe[error > tolerance * diag]
        if last or len(poor) == 0:
            if len(probe) < len(points):
                best, error = _best_sphere(points, centers, depth, gen, cells)
            break
        # refine where poor: the poorly reached points become samples
        add = rng.permutation(poor)[: max(0, cap + len(mesh.vertices) - len(gen))]
        gen = np.unique(np.vstack([gen, points[add]]), axis=0)
    # where the Voronoi vertices still miss (thin tips, sharp edges): small spheres below
    # the surface, at a few depths along the inward normal of the nearest face
    poor = np.flatnonzero(error > tolerance * diag)
    if len(poor):
        extra_c, extra_d = _hugging_spheres(mesh, points[poor], spacing)
        if len(extra_c):
            centers = np.vstack([centers, extra_c])
            depth = np.concatenate([depth, extra_d])
            # the poorly reached points may now have a better sphere among the new ones
            sub = np.arange(len(centers) - len(extra_c), len(centers))
            k = min(16, len(sub))
            near = sub[cKDTree(extra_c).query(points[poor], k=k)[1].reshape(len(poor), k)]
            err = np.linalg.norm(points[poor][:, None] - centers[near], axis=2) - depth[near]
            pick = np.argmin(err, axis=1)
            better = err[np.arange(len(poor)), pick] < error[poor]
            best[poor[better]] = near[better, pick[better]]
    return MedialSet(centers, depth, np.asarray(points, dtype=float), best, len(gen))


ON_EDGE = 1e-9
"""Barycentric coordinate below which a closest point is on the opposite edge."""


def _pseudo_normals(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Outward unit normal of ``mesh`` at the closest point to each point; (n, 3).

    The face's normal inside a face; on an edge the mean of its two faces' normals, at a
    vertex the vertex normal (the pseudo-normals of Baerentzen and Aanaes 2005), so that
    a point on an edge or a corner, where the closest face is a tie, gets one direction
    whichever face the query returned.
    """
    closest, _, triangle = closest_point(mesh, points)
    normal = mesh.face_normals[triangle].copy()
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[triangle], closest)
    # edge e of a face runs from its corner e to corner e + 1, opposite corner e + 2
    edge_normal = np.zeros((len(mesh.edges_unique), 3))
    np.add.at(edge_normal, mesh.faces_unique_edges.ravel(), np.repeat(mesh.face_normals, 3, 0))
    for k in range(3):
        on_edge = (bary[:, k] < ON_EDGE) & (bary.min(axis=1) == bary[:, k])
        edge = mesh.faces_unique_edges[triangle[on_edge], (k + 1) % 3]
        normal[on_edge] = edge_normal[edge]
    corner = bary.max(axis=1) > 1 - ON_EDGE
    vertex = mesh.faces[triangle[corner], np.argmax(bary[corner], axis=1)]
    normal[corner] = mesh.vertex_normals[vertex]
    return normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)


def _hugging_spheres(mesh: trimesh.Trimesh, points: np.ndarray, spacing: float):
    """Spheres centred at ``t`` below each point along the inward normal (the pseudo-normal
    on an edge or a corner), t in a few fractions of ``spacing``; those with their centre
    inside, with depth = exact distance."""
    inward = -_pseudo_normals(mesh, points)
    steps = spacing * np.array([0.125, 0.25, 0.5, 1.0])
    c = (points[:, None, :] + steps[None, :, None] * inward[:, None, :]).reshape(-1, 3)
    sd = signed_distance(mesh, c)
    keep = sd < -1e-3 * spacing
    return c[keep], -sd[keep]


def initial_radii(region_points: np.ndarray, centers: np.ndarray, depth: np.ndarray, owner):
    """Radius of each candidate sphere reaching its assigned points (at least its depth)."""
    radii = depth.copy()
    reach = np.linalg.norm(region_points - centers[owner], axis=1)
    np.maximum.at(radii, owner, reach)
    return radii


def balanced_partition(points: np.ndarray, centers, who: np.ndarray, count: int) -> np.ndarray:
    """Compact regions: k-means on the points, started from each child's points' mean."""
    from scipy.cluster.vq import kmeans2

    start = np.array(
        [points[who == j].mean(axis=0) if (who == j).any() else centers[j] for j in range(count)]
    )
    with warnings.catch_warnings():  # an emptied cluster is fine: that child is dropped
        warnings.simplefilter("ignore", UserWarning)
        _, label = kmeans2(points, start, iter=10, minit="matrix")
    return label


def partition(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Give every point to the sphere it lies deepest inside (relative to the radius)."""
    d = np.linalg.norm(points[:, None, :] - centers[None, :, :], axis=2) / radii[None, :]
    return np.argmin(d, axis=1)


Reducer = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int], tuple]


def build_top_down(
    medial: MedialSet,
    levels: int,
    branching: int,
    reduce: Reducer,
    progress=None,
    region_points: int = 500,
    seed: int = 0,
    candidates: int = 150,
    balance: bool = True,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Top-down hierarchy: each node's children approximate the surface points it covers.

    The root is the Ritter sphere of all points. For each node, its points' best medial
    spheres are the candidates (radius grown to reach their points), and ``reduce`` turns
    them into at most ``branching`` spheres covering those points (a region of more than
    ``region_points`` points is represented by a random subset of that many, so that the
    upper levels stay cheap: only the leaves must cover everything, and the coverage pass
    sees to that), and at most ``candidates`` spheres, those best for most points, enter
    the reduction; each point then goes to
    the child it lies deepest in, and that child's points are its region at the next level.

    With ``balance``, the points of a node above the last two levels are split among its
    children by k-means started from each child's share (compact regions of similar size,
    so that no grandchild is left a large patch); the children's spheres stay as the
    reducer made them (refit rebuilds them from the leaves in the end).

    ``reduce(points (n, 3), centers (m, 3), radii (m,), depth (m,), branching)`` returns
    ``(centers (b, 3), radii (b,))`` covering all ``points``.

    Returns
    -------
    levels : list of (centers, radii, parent)
    """
    points = medial.points
    rng = np.random.default_rng(seed)
    center, radius = ritter_sphere(points)
    out = [(center[None, :], np.array([radius]), np.zeros(1, dtype=np.int64))]
    regions = [np.arange(len(points))]
    if progress is not None:
        progress.update(1)
    for level in range(1, levels):
        cs, rs, ps, next_regions = [], [], [], []
        for node, region in enumerate(regions):
            x = points[region]
            sub = region
            if len(region) > region_points:
                sub = np.sort(rng.choice(region, region_points, replace=False))
            cand, owner, uses = np.unique(medial.best[sub], return_inverse=True, return_counts=True)
            owner = owner.ravel()
            if len(cand) > candidates:
                # keep the spheres that are best for most points; the rest of the points
                # go to the kept sphere that reaches them with the least error
                cand = cand[np.sort(np.argsort(-uses, kind="stable")[:candidates])]
                need = (
                    np.linalg.norm(
                        points[sub][:, None, :] - medial.centers[cand][None, :, :], axis=2
                    )
                    - medial.depth[cand][None, :]
                )
                owner = np.argmin(need, axis=1)
            c, d = medial.centers[cand], medial.depth[cand]
            r = initial_radii(points[sub], c, d, owner)
            c, r = reduce(points[sub], c, r, d, branching)
            # each point to one child; children left with no point are redundant
            who = partition(x, c, r)
            if balance and level < levels - 2:
                who = balanced_partition(x, c, who, len(r))
            used = np.unique(who)
            for j in used:
                cs.append(c[j])
                rs.append(r[j])
                ps.append(node)
                next_regions.append(region[who == j])
        out.append((np.array(cs), np.array(rs), np.array(ps, dtype=np.int64)))
        regions = next_regions
        if progress is not None:
            progress.update(1)
    return out
