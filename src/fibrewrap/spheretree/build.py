"""build_tree: one entry point for the three builders, the coverage pass and the refit."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from ..errors import InputError
from ..mesh.proximity import signed_distance
from .cover import cover_surface, fine_triangles
from .medial import build_medial_tree, build_top_down, medial_spheres
from .tree import SphereTree, group_leaves, refit

METHODS = ("octree", "hubbard", "burst")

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
) -> SphereTree:
    """Build a sphere tree of ``mesh``: builder, then the coverage pass, then refit.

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
        Show a tqdm progress bar (one step per level).
    cover_triangles : int
        Size of the small-triangle tiling: its corners are the surface points the hubbard
        and burst builders cover level by level, and the coverage pass makes every small
        triangle lie inside one leaf.

    Returns
    -------
    SphereTree
        Every point of the surface lies in at least one leaf, and every parent encloses
        its children (refit, the seed's eqs. 15-16).
    """
    if method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if int(levels) < 1 or int(branching) < 1 or int(samples) < 8:
        raise InputError(
            f"expected levels >= 1, branching >= 1, samples >= 8, got {levels}, {branching}, "
            f"{samples}"
        )
    levels, branching, samples = int(levels), int(branching), int(samples)
    tiles = fine_triangles(mesh, cover_triangles)
    # surface points the medial builders cover: the corners of the small triangles
    # (a random subset of at most 2 * cover_triangles of them) and the mesh vertices
    points = np.unique(tiles.reshape(-1, 3), axis=0)
    if len(points) > 2 * cover_triangles:
        pick = np.random.default_rng(seed).choice(len(points), 2 * cover_triangles, replace=False)
        points = np.unique(np.vstack([points[pick], mesh.vertices]), axis=0)
    bar = tqdm(total=levels + 1, desc=f"{method} tree", disable=not progress, leave=False)
    try:
        if method == "octree":
            from .octree import build_octree

            layers = build_octree(mesh, levels, progress=bar)
            branching = 8
        elif method == "hubbard":
            from .hubbard import merge_reduce

            layers = build_medial_tree(
                mesh, levels, branching, samples, seed, points, merge_reduce, False, bar
            )
        else:
            layers = _burst_layers(mesh, levels, branching, samples, seed, points, tiles, bar)
        # coverage pass on the leaves: every small triangle inside one leaf sphere
        c, r, p = layers[-1]
        depth = -signed_distance(mesh, c)
        r, _ = cover_surface(c, r, depth, tiles)
        layers[-1] = (c, r, p)
        bar.update(1)
        return refit(SphereTree.from_levels(layers, branching))
    finally:
        bar.close()


def _burst_layers(mesh, levels, branching, samples, seed, points, tiles, bar):
    """Burst levels: adaptive medial spheres, the leaves chosen over the whole surface.

    The leaves come from :func:`~fibrewrap.spheretree.burst.select_leaves` (the
    ``branching ** (levels - 1)`` leaves of the budget put where the error is, not the
    same number under every node) and the levels above from
    :func:`~fibrewrap.spheretree.tree.group_leaves`; should the budget be too small for
    the set cover, the per-node bursting of :func:`build_top_down` is used.
    """
    from .burst import burst_optimised, select_leaves

    medial = medial_spheres(mesh, points, samples=samples, seed=seed, rounds=1)
    bar.update(1)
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
    slack = 5e-4 * float(np.linalg.norm(mesh.extents))
    leaves = select_leaves(tiles, c, d, branching ** (levels - 1), slack, bound.max() + slack)
    if leaves is None:
        return build_top_down(medial, levels, branching, burst_optimised, bar, seed=seed)
    layers = group_leaves(*leaves[:2], levels, branching)
    bar.update(levels - 1)
    return layers
