"""build_tree: one entry point for the three builders, the coverage pass and the refit."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from .._validation import check_tree_arguments
from .._validation.tree import TREE_METHODS
from ..mesh.decimate import decimate
from ..mesh.proximity import signed_distance
from .cover import cover_surface, fine_triangles, refine_near, split_bare, tighten
from .medial import build_top_down, medial_spheres
from .tree import SphereTree, group_leaves, refit

METHODS = TREE_METHODS

BUILD_FACES_PER_LEAF = 8
"""Triangles of the working mesh per leaf of the budget (1,296 leaves: 10,368 triangles)."""

BUILD_FACES_MIN = 2000
"""Fewest triangles of the working mesh, whatever the budget."""

BUILDER_VERSION = 2
"""Changes whenever the trees built for the same mesh and parameters change: part of the
tree cache key (:func:`fibrewrap.scene.bodies.tree_cache_key`). 2: libigl's queries,
the decimated working mesh, the coverage pass over the full mesh."""

_PR_SET_PDEATHSIG = 1


def worker_init(parent_pid: int) -> None:
    """Initializer of tree-building worker processes: end with the parent process.

    On Linux the kernel sends SIGKILL to the worker when its parent dies (also by
    ``kill -9``), through ``prctl(PR_SET_PDEATHSIG)``; elsewhere a daemon thread polls
    ``os.getppid()`` and ends the worker once the parent is gone.

    Parameters
    ----------
    parent_pid : int
        The PID of the process that starts the workers.
    """
    import ctypes  # noqa: PLC0415
    import os  # noqa: PLC0415
    import signal  # noqa: PLC0415
    import sys  # noqa: PLC0415
    import threading  # noqa: PLC0415
    import time  # noqa: PLC0415

    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="fibrewrap-parent-watch", daemon=True).start()


def build_tree(
    mesh: trimesh.Trimesh,
    method: str = "burst",
    levels: int = 5,
    branching: int = 6,
    samples: int = 500,
    seed: int = 0,
    progress: bool = False,
    cover_triangles: int = 30000,
    build_faces: int | None = None,
) -> SphereTree:
    """Build a sphere tree of ``mesh``: builder, then the coverage pass, then refit.

    A mesh finer than the leaves can resolve (more than ``build_faces`` triangles) is
    built from a decimated copy (:func:`fibrewrap.mesh.decimate.decimate`), and the
    coverage pass then grows the leaves over the small triangles of the full mesh, so
    that the tree stays conservative for the mesh given: every point of its surface lies
    in a leaf.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        A closed surface (see :func:`fibrewrap.mesh.load_mesh`), in the units wanted.
    method : {"burst", "hubbard", "octree"}
        ``burst``: Bradshaw and O'Sullivan's adaptive medial-axis approximation, the
        leaves chosen over the whole surface by a set-cover optimiser
        (:func:`~fibrewrap.spheretree.burst.select_leaves`) and grouped into the levels
        above (:func:`~fibrewrap.spheretree.tree.group_leaves`), or, when the leaf budget
        is too small for that, per-node bursting
        (:func:`~fibrewrap.spheretree.burst.burst_optimised`); ``hubbard``:
        Hubbard's medial-axis spheres merged pairwise
        (:func:`~fibrewrap.spheretree.hubbard.merge_reduce`); ``octree``: bounding-cube
        subdivision, branching 8 whatever ``branching`` says.
    levels : int
        Levels including the root (5 gives up to ``branching**4`` leaves).
    branching : int
        Most children per node.
    samples : int
        Surface samples of the initial medial-axis approximation (hubbard, burst).
    seed : int
        Seed of every random choice: the same seed gives the same tree.
    progress : bool
        Show a tqdm progress bar, one step per stage of the build, naming the stage.
    cover_triangles : int
        Size of the small-triangle tiling: its corners are the surface points the hubbard
        and burst builders cover level by level, and the coverage pass makes every small
        triangle (of the full mesh) lie inside one leaf.
    build_faces : int, optional
        Most triangles the medial builders work on (default
        :func:`default_build_faces`: ``BUILD_FACES_PER_LEAF`` per leaf of the budget, at
        least ``BUILD_FACES_MIN``); a finer mesh is decimated to this many.

    Returns
    -------
    SphereTree
        Every point of the surface lies in at least one leaf, and every parent encloses
        its children (refit, the seed's eqs. 15-16).
    """
    method, levels, branching, samples, cover_triangles, build_faces = check_tree_arguments(
        method, levels, branching, samples, cover_triangles, build_faces
    )
    if build_faces is None:
        build_faces = default_build_faces(levels, branching)
    coarse = method != "octree" and len(mesh.faces) > build_faces
    stages = _stages(method, coarse, levels)
    bar = tqdm(total=len(stages), desc=f"{method} tree", disable=not progress, leave=False)
    step = _Stage(bar, stages)
    try:
        work, hard = mesh, None
        if coarse:
            with step("decimate"):
                work = decimate(mesh, build_faces)
        if method == "octree":
            from .octree import build_octree

            with step("octree"):
                layers = build_octree(mesh, levels)
            branching = 8
        else:
            with step("tiles"):
                tiles = fine_triangles(work, cover_triangles)
                points = _surface_points(work, tiles, cover_triangles, seed)
            if method == "hubbard":
                layers = _hubbard_layers(work, levels, branching, samples, seed, points, step)
            else:
                args = (work, levels, branching, samples, seed, points, tiles, step)
                layers, tiles, hard = _burst_layers(*args)
        with step("coverage"):
            full = method == "octree" or coarse
            layers[-1] = _cover(mesh, method, layers[-1], None if full else tiles, hard,
                                cover_triangles)  # fmt: skip
        with step("refit"):
            return refit(SphereTree.from_levels(layers, branching))
    finally:
        bar.close()


def _cover(mesh, method: str, leaves, tiles, hard, cover_triangles: int):
    """The coverage pass on the leaves ``(centers, radii, parent)``: every small triangle
    of the full ``mesh`` inside one leaf.

    ``tiles`` is the tiling the leaves were chosen on when that was the full mesh's; else
    (None) the full mesh is tiled, finer where the burst leaves were chosen on finer tiles
    (``hard``). The octree's spheres are its cells': only grown where needed; the medial
    builders' leaves are grown after the bare triangles are split, then tightened.
    """
    c, r, p = leaves
    if tiles is None:
        tiles = fine_triangles(mesh, cover_triangles)
        tiles = tiles if hard is None else refine_near(tiles, *hard)
    depth = -signed_distance(mesh, c)
    if method == "octree":
        r, _ = cover_surface(c, r, depth, tiles)
    else:
        tiles, inside = split_bare(c, r, tiles)
        r, _ = cover_surface(c, r, depth, tiles, inside)
        r = tighten(c, r, depth, tiles)
    return c, r, p


def default_build_faces(levels: int, branching: int) -> int:
    """Most triangles the medial builders work on for a leaf budget of ``branching**(levels-1)``.

    ``BUILD_FACES_PER_LEAF`` triangles per leaf, at least ``BUILD_FACES_MIN``: the Voronoi
    generators are the working mesh's vertices plus the samples, so their number follows
    the leaves asked for, not the mesh.
    """
    return max(BUILD_FACES_MIN, BUILD_FACES_PER_LEAF * branching ** (levels - 1))


def _stages(method: str, coarse: bool, levels: int) -> list[str]:
    """Names of the stages of a build, in order (the steps of its progress bar)."""
    names = ["decimate"] if coarse else []
    if method == "octree":
        names.append("octree")
    else:
        names += ["tiles", "medial axis"]
        names += ["leaves", "levels"] if method == "burst" else []
        names += [] if method == "burst" else ["levels"] * levels
    return names + ["coverage", "refit"]


class _Stage:
    """``with step(name):`` shows the stage's name on the bar, and steps the bar at its end.

    ``step(name)`` alone names a stage whose steps someone else makes through
    :meth:`update` (:func:`build_top_down` steps once per level).
    """

    def __init__(self, bar, names: list[str]) -> None:
        self.bar, self.names = bar, names

    def __call__(self, name: str):
        self.bar.set_postfix_str(name, refresh=True)
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.bar.update(1)

    def update(self, n: int = 1) -> None:
        """One more step (the per-level steps of :func:`build_top_down`)."""
        self.bar.update(n)


def _surface_points(work, tiles, cover_triangles: int, seed: int) -> np.ndarray:
    """Surface points the medial builders cover: the small triangles' corners and the vertices.

    A random subset of at most ``2 * cover_triangles`` corners, then the working mesh's
    vertices; (n, 3).
    """
    points = np.unique(tiles.reshape(-1, 3), axis=0)
    if len(points) > 2 * cover_triangles:
        pick = np.random.default_rng(seed).choice(len(points), 2 * cover_triangles, replace=False)
        points = np.unique(np.vstack([points[pick], work.vertices]), axis=0)
    return points


def _hubbard_layers(work, levels, branching, samples, seed, points, step):
    """Hubbard levels: medial spheres of the working mesh, merged top down, a step a level."""
    from .hubbard import merge_reduce

    with step("medial axis"):
        medial = medial_spheres(work, points, samples=samples, seed=seed, rounds=0)
    step("levels")  # names the stage; build_top_down steps the bar once per level
    return build_top_down(medial, levels, branching, merge_reduce, step, seed=seed)


def _burst_layers(mesh, levels, branching, samples, seed, points, tiles, step):
    """Burst levels: adaptive medial spheres, the leaves chosen over the whole surface.

    The leaves come from :func:`~fibrewrap.spheretree.burst.select_leaves` (the
    ``branching ** (levels - 1)`` leaves of the budget put where the error is, not the
    same number under every node), on a tiling refined where the candidates rather than
    the budget decided the error (:func:`~fibrewrap.spheretree.burst.refine_hard`), and
    the levels above from :func:`~fibrewrap.spheretree.tree.group_leaves`; should the
    budget be too small for the set cover, the per-node bursting of
    :func:`build_top_down` is used.

    Returns
    -------
    layers : list of (centers, radii, parent)
    tiles : (t, 3, 3) float
        The tiling the leaves were chosen on (refined where hard).
    hard : Hard
        The balls where it was refined, for the full mesh's tiling.
    """
    from .burst import Hard, burst_optimised, refine_hard, select_leaves

    with step("medial axis"):
        medial = medial_spheres(mesh, points, samples=samples, seed=seed, rounds=1)
        # candidates: the medial spheres that are the best for some point
        cand, owner = np.unique(medial.best, return_inverse=True)
        c, d = medial.centers[cand], medial.depth[cand]
        owner = owner.ravel()
        # an upper bound on each small triangle's least error: the best spheres of its corners
        corner = cKDTree(points).query(tiles.reshape(-1, 3))[1].reshape(-1, 3)
        bound = np.full(len(tiles), np.inf)
        for k in range(3):
            s = owner[corner[:, k]]
            far = np.linalg.norm(tiles - c[s][:, None, :], axis=2).max(axis=1)
            bound = np.minimum(bound, far - d[s])
    no_hard = Hard(np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    with step("leaves"):
        slack = 5e-4 * float(np.linalg.norm(mesh.extents))
        budget, top = branching ** (levels - 1), bound.max() + slack
        leaves = select_leaves(tiles, c, d, budget, slack, top)
        hard = no_hard
        if leaves is not None:
            tiles, leaves, hard = refine_hard(mesh, tiles, c, d, leaves, slack, budget, top)
    with step("levels"):
        if leaves is None:
            layers = build_top_down(medial, levels, branching, burst_optimised, None, seed=seed)
            return layers, tiles, no_hard
        return group_leaves(*leaves[:2], levels, branching), tiles, hard
