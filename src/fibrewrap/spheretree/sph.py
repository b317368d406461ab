"""Reading and writing .sph files, the format of Bradshaw's Sphere Tree Construction Toolkit.

The first line is ``levels branching``; then the complete tree, breadth first, one node per
line ``x y z r`` (extra columns are ignored on reading), unused nodes with ``r <= 0``; the
children of node i are nodes ``i*B + 1 ... i*B + B``.
"""

from __future__ import annotations

import os

import numpy as np

from .._validation import check_sph_header, check_sph_rows
from ..errors import InputError
from .tree import SphereTree


def _complete_index(tree: SphereTree) -> np.ndarray:
    """Index of every node in the complete breadth-first layout; returns (n,) int."""
    B = tree.branching
    index = np.zeros(len(tree.radii), dtype=np.int64)
    for k in range(1, tree.levels):
        a, b = tree.level_offsets[k], tree.level_offsets[k + 1]
        node = np.arange(a, b)
        p = tree.parent[node]
        # position among the siblings
        rank = node - tree.child_start[p]
        if (rank >= B).any():
            raise ValueError(f"a node has more than branching={B} children")
        index[a:b] = index[p] * B + 1 + rank
    return index


def write_sph(path: str | os.PathLike, tree: SphereTree) -> None:
    """Write ``tree`` to ``path`` in the .sph format, in the tree's own coordinates.

    Parameters
    ----------
    path : str or path
    tree : SphereTree
    """
    B, L = tree.branching, tree.levels
    total = sum(B**k for k in range(L))
    rows = np.zeros((total, 4))
    index = _complete_index(tree)
    rows[index, :3] = tree.centers
    rows[index, 3] = tree.radii
    with open(path, "w", encoding="ascii") as fh:
        fh.write(f"{L} {B}\n")
        np.savetxt(fh, rows, fmt="%.17g")


def read_sph(path: str | os.PathLike, recenter: np.ndarray | object | None = None) -> SphereTree:
    """Read a .sph file into a SphereTree.

    A used node above the last level with no used children (the toolkit stops subdividing
    where one sphere is enough) gets a copy of itself as its only child, so that the leaf
    level still covers everything its parents cover.

    Parameters
    ----------
    path : str or path
    recenter : None, (3,) float or trimesh.Trimesh
        Offset added to every centre. Bradshaw's toolkit writes relative to the centre of
        the mesh's bounding box: pass that mesh (its bounding-box centre is used) or the
        offset; None (default) reads the coordinates as they are.

    Returns
    -------
    SphereTree

    Raises
    ------
    InputError
        A file that is not a .sph tree, naming the line.
    """
    path = os.fspath(path)
    name = os.path.basename(path)
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            lines = [line.split() for line in fh if line.strip()]
    except OSError as exc:
        raise InputError(f"{path}: cannot read the sphere tree ({exc.strerror})") from None
    L, B, total = check_sph_header(name, lines)
    rows = check_sph_rows(name, lines, total)
    offset = np.zeros(3)
    if recenter is not None:
        if hasattr(recenter, "bounds"):
            offset = np.asarray(recenter.bounds, dtype=float).mean(axis=0)
        else:
            offset = np.asarray(recenter, dtype=float).reshape(3)
    # walk the complete layout level by level, keeping used nodes
    levels = [(rows[:1, :3] + offset, rows[:1, 3], np.zeros(1, dtype=np.int64))]
    complete = np.array([0])
    for _ in range(1, L):
        valid = complete >= 0
        child = (np.where(valid, complete, 0)[:, None] * B + 1 + np.arange(B)[None, :]).ravel()
        owner = np.repeat(np.arange(len(complete)), B)
        used = (rows[child, 3] > 0) & valid[owner]
        # a parent without used children keeps a copy of itself (with no children in the file)
        lonely = np.setdiff1d(np.arange(len(complete)), owner[used])
        c = np.vstack([rows[child[used], :3] + offset, levels[-1][0][lonely]])
        r = np.concatenate([rows[child[used], 3], levels[-1][1][lonely]])
        p = np.concatenate([owner[used], lonely])
        levels.append((c, r, p))
        complete = np.concatenate([child[used], np.full(len(lonely), -1)])
        # from_levels orders each level by parent: follow the same order
        complete = complete[np.argsort(p, kind="stable")]
    return SphereTree.from_levels(levels, B)
