"""Mesh repair: duplicate, degenerate and stray faces, holes, consistent outward normals."""

from __future__ import annotations

import numpy as np
import trimesh
from numba import njit


def unique_rows(rows: np.ndarray, **options):
    """``np.unique(rows, axis=0, **options)`` for a non-negative int array ``rows : (k, w)``,
    with the first result dropped (the rest: index, inverse, counts as asked).

    Each row becomes one int64, ordered as the rows are lexicographically, so that the
    1-D ``np.unique`` (a plain sort, tens of times faster on a million rows) groups them
    the same; rows whose values are too large for that go to the row-wise ``np.unique``.
    """
    rows = np.asarray(rows, dtype=np.int64)
    base = int(rows.max()) + 1 if rows.size else 1
    if base ** rows.shape[1] >= 2**63:
        return np.unique(rows, axis=0, **options)[1:]
    key = np.zeros(len(rows), dtype=np.int64)
    for k in range(rows.shape[1]):
        key = key * base + rows[:, k]
    return np.unique(key, **options)[1:]


def _edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edges of ``faces`` (3m, 2), their face index (3m,) and use count (3m,)."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    inverse, counts = unique_rows(edges, return_inverse=True, return_counts=True)
    face_of_edge = np.repeat(np.arange(len(faces)), 3)
    return edges, face_of_edge, counts[inverse.ravel()]


def remove_stray_faces(faces: np.ndarray) -> np.ndarray:
    """Drop fins: faces with an open edge and an edge shared by more than two faces.

    A stray triangle glued onto a closed surface makes one edge non-manifold (used three
    times) and leaves its other edges open; removing it restores the closed surface.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    keep : (m,) bool
    """
    keep = np.ones(len(faces), dtype=bool)
    for _ in range(len(faces)):
        index = np.flatnonzero(keep)
        _, face_of_edge, counts = _edge_counts(faces[index])
        # per face: does it have an open edge and a non-manifold edge?
        open_edge = np.zeros(len(index), dtype=bool)
        multi_edge = np.zeros(len(index), dtype=bool)
        open_edge[face_of_edge[counts == 1]] = True
        multi_edge[face_of_edge[counts > 2]] = True
        stray = np.flatnonzero(open_edge & multi_edge)
        if len(stray) == 0:
            break
        keep[index[stray]] = False
    return keep


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Closed loops of open edges (edges used by one face), each as an ordered vertex array."""
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, _, counts = _edge_counts(faces)
    open_directed = directed[counts == 1]
    # walk the open edges: from each vertex follow its outgoing open edge
    following: dict[int, list[int]] = {}
    for a, b in open_directed:
        following.setdefault(int(a), []).append(int(b))
    loops = []
    while following:
        start = next(iter(following))
        loop = [start]
        vertex = start
        while True:
            targets = following.get(vertex)
            if not targets:
                break
            nxt = targets.pop()
            if not targets:
                del following[vertex]
            if nxt == start:
                break
            loop.append(nxt)
            vertex = nxt
        if len(loop) >= 3:
            loops.append(np.asarray(loop))
    return loops


def fill_holes(
    vertices: np.ndarray, faces: np.ndarray, max_loop: int = 64
) -> tuple[np.ndarray, np.ndarray, int]:
    """Close each boundary loop of at most ``max_loop`` edges by a fan around its centroid.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int

    Returns
    -------
    vertices : (n + h, 3) float
        With one centroid vertex added per filled hole.
    faces : (m + k, 3) int
    filled : int
        Number of holes filled.
    """
    vertices = np.asarray(vertices, dtype=float)
    new_vertices = [vertices]
    new_faces = [faces]
    count = len(vertices)
    filled = 0
    for loop in boundary_loops(faces):
        if len(loop) > max_loop:
            continue
        # the open edges run a->b in their face; the patch must run b->a, so reverse
        ring = loop[::-1]
        if len(ring) == 3:
            new_faces.append(ring[None, :])
        else:
            new_vertices.append(vertices[ring].mean(axis=0)[None, :])
            fan = np.column_stack([ring, np.roll(ring, -1), np.full(len(ring), count)])
            new_faces.append(fan)
            count += 1
        filled += 1
    return np.vstack(new_vertices), np.vstack(new_faces).astype(np.int64), filled


def orient_faces(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Make the winding of each edge-connected patch consistent (breadth-first flips).

    Two faces sharing an edge are consistent when they traverse it in opposite directions.
    Each patch keeps the winding of its lowest-numbered face; the breadth-first walk is
    compiled (numba, :func:`_orient_walk`). (Before, the walk read a reversed face's
    edges in their old places and left faces flipped among flipped neighbours as they
    were.)

    Returns
    -------
    faces : (m, 3) int
    flipped : int
        Number of faces whose winding was reversed.
    """
    faces = np.array(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return faces, 0
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    (inverse,) = unique_rows(edges, return_inverse=True)
    inverse = inverse.ravel().astype(np.int64)
    # faces around each undirected edge
    order = np.argsort(inverse, kind="stable").astype(np.int64)
    starts = np.searchsorted(inverse[order], np.arange(inverse.max() + 2)).astype(np.int64)
    flipped = np.zeros(len(faces), dtype=np.bool_)
    _orient_walk(faces, inverse, order, starts, flipped)
    faces[flipped] = faces[flipped, ::-1]
    return faces, int(flipped.sum())


@njit(cache=True)
def _orient_walk(faces, inverse, order, starts, flipped):  # pragma: no cover - compiled
    """Breadth-first over the faces from each unseen one, in index order: a neighbour that
    traverses the shared edge the same way as the face it is reached from (as that face
    now runs) is marked in ``flipped``. Edge k of a face joins its corners k and k + 1 of
    ``faces`` as given; a flipped face runs each of its edges backwards."""
    m = len(faces)
    seen = np.zeros(m, dtype=np.bool_)
    queue = np.empty(m, dtype=np.int64)
    for seed in range(m):
        if seen[seed]:
            continue
        seen[seed] = True
        head, tail = 0, 1
        queue[0] = seed
        while head < tail:
            f = queue[head]
            head += 1
            for k in range(3):
                e = inverse[3 * f + k]
                a, b = faces[f, k], faces[f, (k + 1) % 3]
                if flipped[f]:
                    a, b = b, a
                for q in range(starts[e], starts[e + 1]):
                    slot = order[q]
                    g = slot // 3
                    if seen[g]:
                        continue
                    # g (not flipped yet) runs the same edge; the same way is inconsistent
                    j = slot % 3
                    if faces[g, j] == a and faces[g, (j + 1) % 3] == b:
                        flipped[g] = True
                    seen[g] = True
                    queue[tail] = g
                    tail += 1


def face_components(faces: np.ndarray) -> list[np.ndarray]:
    """Edge-connected components of a face array, largest (by face count) first.

    Returns
    -------
    components : list of (k,) int
        Face indices of each component.
    """
    adjacency = trimesh.graph.face_adjacency(faces)
    labels = trimesh.graph.connected_components(
        adjacency, nodes=np.arange(len(faces)), engine="scipy"
    )
    return sorted((np.sort(c) for c in labels), key=lambda c: (-len(c), c[0]))


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by ``faces`` (positive for outward normals): sum of origin tetrahedra."""
    tri = np.asarray(vertices, dtype=float)[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def orient_outward(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Reverse every component whose signed volume is negative (normals pointing inwards).

    Returns
    -------
    faces : (m, 3) int
    flipped : int
        Number of components reversed.
    """
    faces = np.array(faces)
    flipped = 0
    for component in face_components(faces):
        if signed_volume(vertices, faces[component]) < 0:
            faces[component] = faces[component, ::-1]
            flipped += 1
    return faces, flipped
