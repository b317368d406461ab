"""Quality of a sphere tree against its mesh: coverage, protrusion, Hausdorff, volume, enclosure."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..mesh.proximity import signed_distance
from .geometry import fibonacci_sphere, union_distance
from .tree import SphereTree, parents_enclose

SETTLED = 0.02  # protrusion and Hausdorff estimates that move less than this have settled
MAX_BOUNDARY_SAMPLES = 2_560_000  # the boundary samples stop doubling here


@dataclass(frozen=True)
class LevelQuality:
    """Quality of one level of a sphere tree (lengths in the mesh's units).

    Attributes
    ----------
    level, spheres : int
    coverage : float
        Fraction of uniform surface samples inside the union of the spheres.
    max_gap : float
        Largest distance from an uncovered surface sample to the union (0 if none).
    protrusion_max, protrusion_mean : float
        How far the union's boundary sticks out of the mesh (one-sided Hausdorff from the
        boundary to the mesh), over boundary samples; the mean counts samples inside as 0.
    protrusion_max_rel, protrusion_mean_rel : float
        The same over the mesh's bounding-box diagonal.
    hausdorff : float
        Symmetric Hausdorff distance between the union's boundary and the mesh surface.
    boundary_samples : int
        The boundary samples the protrusion and Hausdorff estimates settled at: they are
        doubled until neither moves by more than ``SETTLED`` (relative) from one count to
        the next (:func:`level_quality`).
    volume_ratio, volume_ratio_error : float
        Union volume over mesh volume, Monte Carlo, and its standard error.
    parents_enclose : float
        Fraction of this level's spheres inside their parent (1.0 for the root level).
    """

    level: int
    spheres: int
    coverage: float
    max_gap: float
    protrusion_max: float
    protrusion_mean: float
    protrusion_max_rel: float
    protrusion_mean_rel: float
    hausdorff: float
    volume_ratio: float
    volume_ratio_error: float
    parents_enclose: float
    boundary_samples: int = 0


@dataclass(frozen=True)
class TreeQuality:
    """Per-level quality of a tree; ``levels[k]`` is a :class:`LevelQuality`."""

    levels: list[LevelQuality]
    bbox_diagonal: float
    mesh_volume: float

    def as_dict(self) -> dict:
        """Plain dictionary (for JSON)."""
        return {
            "bbox_diagonal": self.bbox_diagonal,
            "mesh_volume": self.mesh_volume,
            "levels": [asdict(q) for q in self.levels],
        }

    def table(self) -> str:
        """A text table, one row per level."""
        head = (
            f"{'level':>5} {'spheres':>7} {'coverage':>8} {'gap':>7} {'prot max':>8} "
            f"{'prot mean':>9} {'max/diag':>8} {'Hausdorff':>9} {'vol ratio':>15} {'enclose':>7} "
            f"{'boundary samples':>16}"
        )
        rows = [head]
        for q in self.levels:
            rows.append(
                f"{q.level:>5} {q.spheres:>7} {100 * q.coverage:>7.2f}% {q.max_gap:>7.3f} "
                f"{q.protrusion_max:>8.3f} {q.protrusion_mean:>9.3f} {q.protrusion_max_rel:>8.4f} "
                f"{q.hausdorff:>9.3f} {q.volume_ratio:>7.3f} +- {q.volume_ratio_error:<5.3f} "
                f"{100 * q.parents_enclose:>6.1f}% {q.boundary_samples:>16,}"
            )
        return "\n".join(rows)


def union_boundary_samples(centers: np.ndarray, radii: np.ndarray, count: int) -> np.ndarray:
    """About ``count`` points on the boundary of the union of spheres; returns (k, 3).

    Each sphere gets points in proportion to its area (at least 12, golden-angle spiral);
    points strictly inside another sphere are dropped.
    """
    area = radii**2
    per = np.maximum(12, np.round(count * area / area.sum()).astype(int))
    points = np.vstack(
        [c + r * fibonacci_sphere(n) for c, r, n in zip(centers, radii, per, strict=False)]
    )
    d = union_distance(centers, radii, points)
    return points[d >= -1e-9 * (1.0 + radii.max())]


def level_quality(
    mesh: trimesh.Trimesh,
    centers: np.ndarray,
    radii: np.ndarray,
    surface: np.ndarray,
    boundary_count: int = 20000,
    volume_samples: int = 20000,
    rng: np.random.Generator | None = None,
    level: int = 0,
    enclose: float = 1.0,
) -> LevelQuality:
    """Quality of one sphere set against ``mesh``; ``surface : (n, 3)`` uniform surface samples."""
    rng = np.random.default_rng(0) if rng is None else rng
    diag = float(np.linalg.norm(mesh.extents))
    tol = 1e-9 * diag
    # coverage: surface samples inside the union
    d_surface = union_distance(centers, radii, surface)
    covered = d_surface <= tol
    # protrusion and Hausdorff from samples of the union's boundary, doubled until they
    # settle: too few under-state the protrusion and over-state the distance from the
    # surface to the boundary (a cylinder's leaves read 12.4 mm at 20,000 and 2.8 at 200,000)
    count, prev = boundary_count, None
    while True:
        boundary = union_boundary_samples(centers, radii, count)
        sd = signed_distance(mesh, boundary)
        # symmetric Hausdorff: boundary -> surface, and surface -> boundary (exact outside)
        to_boundary, _ = cKDTree(boundary).query(surface)
        surface_side = np.where(covered, to_boundary, d_surface)
        hausdorff = max(float(np.abs(sd).max()), float(surface_side.max()))
        now = np.array([hausdorff, max(float(sd.max()), 0.0)])
        if prev is not None and np.all(np.abs(now - prev) <= SETTLED * np.maximum(now, tol)):
            break
        if count >= MAX_BOUNDARY_SAMPLES:
            break
        prev, count = now, 2 * count
    protrusion = np.maximum(sd, 0.0)
    # volume: Monte Carlo in a box holding the union and the mesh
    lo = np.minimum(mesh.bounds[0], (centers - radii[:, None]).min(axis=0))
    hi = np.maximum(mesh.bounds[1], (centers + radii[:, None]).max(axis=0))
    box = float(np.prod(hi - lo))
    inside = union_distance(centers, radii, rng.uniform(lo, hi, (volume_samples, 3))) <= 0
    f = float(inside.mean())
    volume = abs(float(mesh.volume))
    return LevelQuality(
        level=level,
        spheres=len(radii),
        coverage=float(covered.mean()),
        max_gap=float(max(0.0, d_surface.max())),
        protrusion_max=float(protrusion.max()),
        protrusion_mean=float(protrusion.mean()),
        protrusion_max_rel=float(protrusion.max()) / diag,
        protrusion_mean_rel=float(protrusion.mean()) / diag,
        hausdorff=hausdorff,
        volume_ratio=f * box / volume,
        volume_ratio_error=box * np.sqrt(f * (1 - f) / volume_samples) / volume,
        parents_enclose=enclose,
        boundary_samples=int(count),
    )


def tree_quality(
    tree: SphereTree,
    mesh: trimesh.Trimesh,
    samples: int = 10000,
    seed: int = 0,
    boundary_samples: int = 20000,
    volume_samples: int = 20000,
    levels: list[int] | None = None,
) -> TreeQuality:
    """Per-level quality of ``tree`` against ``mesh`` (both in the same units).

    Parameters
    ----------
    tree : SphereTree
    mesh : trimesh.Trimesh
    samples : int
        Uniform surface samples for coverage and the surface-to-union Hausdorff side.
    seed : int
    boundary_samples : int
        Samples on the union's boundary to start from, for protrusion and Hausdorff; doubled
        until the estimates settle (see :class:`LevelQuality`).
    volume_samples : int
        Monte Carlo points for the volume ratio (its standard error is reported).
    levels : list of int, optional
        Which levels (default all).

    Returns
    -------
    TreeQuality
    """
    rng = np.random.default_rng(seed)
    surface, _ = trimesh.sample.sample_surface(mesh, samples, seed=rng)
    enclosed = parents_enclose(tree)
    owner_level = np.searchsorted(tree.level_offsets, np.flatnonzero(tree.parent >= 0), "right") - 1
    out = []
    for k in range(tree.levels) if levels is None else levels:
        c, r = tree.level(k)
        frac = float(enclosed[owner_level == k].mean()) if k > 0 else 1.0
        out.append(
            level_quality(mesh, c, r, surface, boundary_samples, volume_samples, rng, k, frac)
        )
    return TreeQuality(out, float(np.linalg.norm(mesh.extents)), abs(float(mesh.volume)))
