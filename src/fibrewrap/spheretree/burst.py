"""The Burst builder: adaptive medial-axis spheres reduced by bursting (Bradshaw & O'Sullivan)."""

from __future__ import annotations

import heapq
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.spatial import cKDTree


def burst_reduce(
    points: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    depth: np.ndarray,
    count: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Reduce spheres covering ``points`` to ``count`` spheres by bursting them one at a time.

    Bursting a sphere removes it; the points only it covered go to the remaining sphere
    that can take each with the least error and that sphere grows (about its centre) to
    reach them. The error of a sphere is ``radius - depth``, how far it can stick out of
    the object. The sphere burst next is the one whose burst makes the smallest error
    (lazy greedy: a popped sphere's cost is recomputed and it is put back if it grew).
    G. Bradshaw and C. O'Sullivan, "Adaptive medial-axis approximation for sphere-tree
    construction", ACM TOG 23(1) (2004), sec. 4.3 (the Burst algorithm).

    Parameters
    ----------
    points : (n, 3) float
        Surface points of the region; every one lies in at least one input sphere.
    centers : (m, 3) float
    radii : (m,) float
    depth : (m,) float
    count : int

    Returns
    -------
    centers : (k, 3) float
    radii : (k,) float
        k = min(m, count) spheres that still cover every point.
    keep : (k,) int
        Their indices in the input.
    """
    m = len(radii)
    if m <= count:
        return centers, radii, np.arange(m)
    radii = radii.copy()
    kd = cKDTree(points)
    tol = 1e-9 * (1.0 + float(np.abs(points).max()))
    # which points each sphere covers, and how many spheres cover each point
    cover = [np.asarray(b, dtype=np.int64) for b in kd.query_ball_point(centers, radii + tol)]
    covered = np.bincount(np.concatenate(cover), minlength=len(points))
    alive = np.ones(m, dtype=bool)
    error = radii - depth

    # receivers considered for a bare point: its nearest candidate centres (all if few)
    k = min(m, 24)
    near = cKDTree(centers).query(points, k=k)[1].reshape(len(points), k)

    def evaluate(s: int):
        """Cost of bursting s, the points left bare, their receivers and needed radii."""
        own = cover[s]
        bare = own[covered[own] == 1]
        if len(bare) == 0:
            return 0.0, bare, bare, np.zeros(0)
        cand = near[bare]
        ok = alive[cand] & (cand != s)
        if not ok.any(axis=1).all():
            # some bare point has no live neighbour left: consider every live sphere
            others = np.flatnonzero(alive)
            cand = np.broadcast_to(others[others != s], (len(bare), len(others) - 1))
            ok = np.ones(cand.shape, dtype=bool)
        # distance of each bare point to each candidate receiver, and the error it would make
        reach = np.linalg.norm(points[bare][:, None, :] - centers[cand], axis=2)
        new_error = np.where(ok, np.maximum(reach - depth[cand], error[cand]), np.inf)
        pick = np.argmin(new_error, axis=1)
        rows = np.arange(len(bare))
        return float(new_error[rows, pick].max()), bare, cand[rows, pick], reach[rows, pick]

    heap = [(evaluate(s)[0], float(depth[s]), s) for s in range(m)]
    heapq.heapify(heap)
    alive_count = m
    while alive_count > count and heap:
        cost, d_s, s = heapq.heappop(heap)
        if not alive[s]:
            continue
        new_cost, bare, receiver, need = evaluate(s)
        if new_cost > cost + tol and heap and new_cost > heap[0][0]:
            heapq.heappush(heap, (new_cost, d_s, s))
            continue
        # burst s: its points lose one cover; receivers grow to take the bare ones
        alive[s] = False
        alive_count -= 1
        covered[cover[s]] -= 1
        cover[s] = np.zeros(0, dtype=np.int64)
        for t in np.unique(receiver):
            radii[t] = max(radii[t], float(need[receiver == t].max()))
            error[t] = radii[t] - depth[t]
            grown = np.asarray(kd.query_ball_point(centers[t], radii[t] + tol), dtype=np.int64)
            covered[cover[t]] -= 1
            covered[grown] += 1
            cover[t] = grown
    keep = np.flatnonzero(alive)
    return centers[keep], radii[keep], keep


def _greedy_cover(slack: np.ndarray, bound: float, count: int) -> np.ndarray | None:
    """Greedy set cover where sphere j covers point i if ``slack[j, i] <= bound``.

    Returns the chosen sphere indices, or None if ``count`` spheres do not suffice.
    """
    A = (slack <= bound).astype(np.float32)
    bare = np.ones(slack.shape[1], dtype=np.float32)
    chosen = []
    while bare.any():
        if len(chosen) == count:
            return None
        # the sphere covering most of the points still bare
        gain = A @ bare
        best = int(np.argmax(gain))
        if gain[best] == 0:
            return None
        chosen.append(best)
        bare[A[best] > 0] = 0
    return np.array(chosen)


def optimise_cover(
    points: np.ndarray,
    centers: np.ndarray,
    depth: np.ndarray,
    count: int,
    bound: float,
    steps: int = 8,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Try to cover ``points`` with ``count`` medial spheres of error below ``bound``.

    Bisection on the error e: every candidate grown to ``depth + e`` covers a set of points,
    and a greedy set cover says whether ``count`` of them suffice. Plays the part of the
    toolkit's optimisers, which rebalance a burst set before it enters the tree
    (Bradshaw & O'Sullivan 2004, sec. 5).

    Returns
    -------
    centers, radii : (k, 3), (k,) float, or None when no better cover was found.
    """
    # error each sphere would have to reach each point: |x - c| - d, (m, n)
    reach = np.linalg.norm(centers[:, None, :] - points[None, :, :], axis=2)
    need = reach - depth[:, None]
    lo, hi, found = 0.0, bound, None
    for _ in range(steps):
        mid = (lo + hi) / 2
        chosen = _greedy_cover(need, mid, count)
        if chosen is None:
            lo = mid
        else:
            hi, found = mid, chosen
    if found is None:
        return None
    # shrink each chosen sphere to the points it must take (least error first)
    c, d = centers[found], depth[found]
    slack = np.where(need[found] <= hi, need[found], np.inf)
    owner = np.argmin(slack, axis=0)
    r = d.copy()
    np.maximum.at(r, owner, reach[found][owner, np.arange(len(points))])
    return c, r


def burst_optimised(points, centers, radii, depth, count):
    """:func:`burst_reduce`, then :func:`optimise_cover` if it lowers the largest error."""
    bc, br, keep = burst_reduce(points, centers, radii, depth, count)
    if len(radii) <= count:
        return bc, br
    better = optimise_cover(points, centers, depth, count, float(np.max(br - depth[keep])))
    return (bc, br) if better is None else better


def _reach_pairs(triangles, centers, depth, bound: float, limit: int):
    """Every (sphere, triangle) pair with error ``max_corner |x - c| - d <= bound``.

    None when more than ``limit`` pairs would have to be looked at.

    Returns
    -------
    sphere, triangle : (k,) int
        Sorted by sphere.
    need : (k,) float
        The error each sphere makes holding each whole triangle (its farthest corner).
    """
    # the centroid is no farther than the farthest corner: only spheres within depth +
    # bound of a centroid can hold its triangle within the bound
    centre = triangles.mean(axis=1)
    tiles, reach = cKDTree(centre), np.maximum(depth + bound, 0.0)
    counts = tiles.query_ball_point(centers, reach, return_length=True).astype(np.int64)
    if counts.sum() > limit:
        return None
    balls = tiles.query_ball_point(centers, reach, return_sorted=False)
    tri = np.concatenate(
        [np.zeros(0, dtype=np.int64)] + [np.asarray(b, dtype=np.int64) for b in balls]
    )
    sphere = np.repeat(np.arange(len(centers)), counts)
    # the farthest corner decides (a sphere is convex)
    need = np.empty(len(tri))
    _pair_needs(tri, counts, np.ascontiguousarray(triangles), centers, depth, need)
    keep = need <= bound
    return sphere[keep], tri[keep], need[keep]


@njit(cache=True)
def _pair_needs(tri, counts, triangles, centers, depth, need):  # pragma: no cover - compiled
    """``need[p] = max_k |triangles[tri[p], k] - c_j| - depth[j]`` for the pairs of sphere j,
    ``counts[j]`` of them in a row (compiled: no (pairs, 3) temporaries)."""
    p = 0
    for j in range(len(counts)):
        cx, cy, cz = centers[j, 0], centers[j, 1], centers[j, 2]
        for _ in range(counts[j]):
            t = tri[p]
            far = 0.0
            for k in range(3):
                dx = triangles[t, k, 0] - cx
                dy = triangles[t, k, 1] - cy
                dz = triangles[t, k, 2] - cz
                far = max(far, dx * dx + dy * dy + dz * dz)
            need[p] = np.sqrt(far) - depth[j]
            p += 1


def _lazy_greedy_cover(sphere, point, m: int, n: int, count: int) -> np.ndarray | None:
    """Greedy set cover of ``n`` elements by at most ``count`` of ``m`` sets, lazily evaluated.

    Set j holds ``point[sphere == j]`` (pairs sorted by sphere). The set covering most of
    the elements still bare is taken first; a set's gain only falls as elements get covered,
    so a popped set whose recomputed gain still tops the heap is the best (lazy greedy).
    Returns the chosen sets, or None if ``count`` do not cover every element. The loop is
    compiled (numba, :func:`_greedy_kernel`).
    """
    start = np.r_[0, np.cumsum(np.bincount(sphere, minlength=m))].astype(np.int64)
    if np.bincount(point, minlength=n).min() == 0:
        return None
    chosen = np.empty(max(0, min(count, m)), dtype=np.int64)
    k = _greedy_kernel(start, np.ascontiguousarray(point, dtype=np.int64), n, chosen)
    return None if k < 0 else chosen[:k]


@njit(cache=True)
def _sift_down(key, idx, size, pos):  # pragma: no cover - compiled
    """Restore the min-heap order (key, idx) below ``pos``."""
    while True:
        a, b = 2 * pos + 1, 2 * pos + 2
        least = pos
        if a < size and (key[a] < key[least] or (key[a] == key[least] and idx[a] < idx[least])):
            least = a
        if b < size and (key[b] < key[least] or (key[b] == key[least] and idx[b] < idx[least])):
            least = b
        if least == pos:
            return
        key[pos], key[least] = key[least], key[pos]
        idx[pos], idx[least] = idx[least], idx[pos]
        pos = least


@njit(cache=True)
def _greedy_kernel(start, point, n, chosen):  # pragma: no cover - compiled
    """The lazy greedy loop of :func:`_lazy_greedy_cover` on a binary heap of (-gain, set).

    Every set is in the heap at most once, so the order the sets come out in does not
    depend on the heap's layout. Returns the number of sets written into ``chosen``, or -1
    when more than ``len(chosen)`` are needed.
    """
    m = len(start) - 1
    key = np.empty(m, dtype=np.int64)
    idx = np.empty(m, dtype=np.int64)
    size = 0
    for j in range(m):
        if start[j + 1] > start[j]:
            key[size], idx[size] = start[j] - start[j + 1], j
            size += 1
    for pos in range(size // 2 - 1, -1, -1):
        _sift_down(key, idx, size, pos)
    bare = np.ones(n, dtype=np.bool_)
    left, taken = n, 0
    while left > 0:
        j = idx[0]
        size -= 1
        key[0], idx[0] = key[size], idx[size]
        _sift_down(key, idx, size, 0)
        gain = 0
        for q in range(start[j], start[j + 1]):
            gain += bare[point[q]]
        if gain == 0:
            continue
        if size > 0 and gain < -key[0]:
            # back in with its true gain: sift up from the end
            pos = size
            key[pos], idx[pos] = -gain, j
            size += 1
            while pos > 0:
                up = (pos - 1) // 2
                if key[pos] < key[up] or (key[pos] == key[up] and idx[pos] < idx[up]):
                    key[pos], key[up] = key[up], key[pos]
                    idx[pos], idx[up] = idx[up], idx[pos]
                    pos = up
                else:
                    break
            continue
        if taken == len(chosen):
            return -1
        chosen[taken] = j
        taken += 1
        for q in range(start[j], start[j + 1]):
            bare[point[q]] = False
        left -= gain
    return taken


class Leaves(NamedTuple):
    """The leaves :func:`select_leaves` chose, and what decided their error.

    Attributes
    ----------
    centers : (k, 3) float
    radii : (k,) float
        k <= count spheres; every triangle some candidate holds within the bound is inside
        one of them.
    held : (t,) bool
        Those triangles (the rest are left to :func:`~fibrewrap.spheretree.cover.cover_surface`).
    error : float
        The least error bound e the budget allows (bisection), in length units.
    least : (t,) float
        The least error any candidate makes holding each triangle (inf where none does
        within the bound): where ``least + slack > error`` the candidates, not the budget,
        decided the error.
    pairs : tuple of (k,) arrays
        The (sphere, triangle, error) pairs the choice was made from, sorted by sphere.
    bound : float
        The bound they were found for.
    """

    centers: np.ndarray
    radii: np.ndarray
    held: np.ndarray
    error: float
    least: np.ndarray
    pairs: tuple
    bound: float


def select_leaves(
    triangles: np.ndarray,
    centers: np.ndarray,
    depth: np.ndarray,
    count: int,
    slack: float,
    bound: float,
    steps: int = 7,
    pairs: tuple | None = None,
) -> Leaves | None:
    """At most ``count`` medial spheres holding the small triangles with the least error.

    The leaf budget goes where the error is: rather than giving every node of the tree the
    same number of children, the whole surface is covered at once. A sphere holds a
    triangle when it holds its three corners, with error ``radius - depth``. Triangle i may
    be held with error at most ``max(e, best_i + slack)``, where ``best_i`` is the least
    error any candidate makes there (a part of the surface the medial approximation reaches
    poorly does not hold the bound up for the rest); bisection on e, with a greedy set
    cover deciding whether ``count`` spheres suffice, finds the smallest e. This is the
    set-cover optimiser of :func:`optimise_cover` over the whole surface, in the part of
    the toolkit's optimisers that rebalance a sphere set (Bradshaw & O'Sullivan 2004,
    sec. 5). Each chosen sphere then shrinks to the triangles it holds with least error.

    Parameters
    ----------
    triangles : (t, 3, 3) float
        Small triangles tiling the surface.
    centers : (m, 3) float
        Candidate medial sphere centres.
    depth : (m,) float
        Distance of each centre below the surface.
    count : int
        Most spheres.
    slack : float
        Error allowed above a triangle's best, in length units.
    bound : float
        Largest error looked at first. If the cover needs N > ``count`` spheres, the bound
        grows by N / count (twice at most, and only for N <= 8 count, while the pairs to
        look at stay below 100 per triangle or 4 million).
    steps : int
        Bisection steps.
    pairs : tuple, optional
        The (sphere, triangle, error) pairs of error at most ``bound``, sorted by sphere,
        if already known (:attr:`Leaves.pairs` of an earlier call, extended).

    Returns
    -------
    Leaves
        ``(centers, radii, held, error, least)``, or None when even the largest bound
        needs more than ``count`` spheres (or too many pairs).
    """
    triangles = np.asarray(triangles, dtype=float)
    if triangles.ndim != 3 or triangles.shape[1:] != (3, 3) or centers.shape != (len(depth), 3):
        raise ValueError(f"triangles must be (t, 3, 3), centers (m, 3), got {triangles.shape}")
    m, n = len(depth), len(triangles)
    found = None
    for _ in range(3):
        if pairs is None:
            pairs = _reach_pairs(triangles, centers, depth, bound, max(100 * n, 4_000_000))
            if pairs is None:
                return None
        used_pairs, used_bound = pairs, bound
        sphere, tri, need = pairs
        pairs = None  # a larger bound needs its own
        # the least error any candidate makes holding each triangle
        best = np.full(n, np.inf)
        np.minimum.at(best, tri, need)
        held = np.isfinite(best)
        # only triangles some candidate holds take part (renumbered 0..)
        number = np.cumsum(held) - 1
        tri, k = number[tri], int(held.sum())
        if k == 0:
            return None
        floor = best[held] + slack
        hi = max(float(floor.max()), bound)
        keep = need <= hi
        cover = _lazy_greedy_cover(sphere[keep], tri[keep], m, k, m)
        if len(cover) <= count:
            found = cover
            break
        # too many: the spheres needed fall about as the error allowed grows
        if len(cover) > 8 * count:
            return None
        bound = hi * len(cover) / count
    if found is None:
        return None
    sphere, tri, need = sphere[keep], tri[keep], need[keep]
    # a pair is allowed when within the bound or within its triangle's floor
    floor_of = floor[tri]
    lo = 0.0
    for _ in range(steps):
        mid = (lo + hi) / 2
        ok = (need <= mid) | (need <= floor_of)
        chosen = _lazy_greedy_cover(sphere[ok], tri[ok], m, k, count)
        if chosen is None:
            lo = mid
        else:
            hi, found = mid, chosen
    taken = np.zeros(m, dtype=bool)
    taken[found] = True
    ok = ((need <= hi) | (need <= floor_of)) & taken[sphere]
    error = _assign(sphere[ok], tri[ok], need[ok], m, k)
    used = np.flatnonzero(np.isfinite(error))
    return Leaves(centers[used], error[used] + depth[used], held, hi, best, used_pairs, used_bound)


def _assign(s, t, e, m: int, k: int) -> np.ndarray:
    """Each of the ``k`` triangles to the sphere of the pairs ``(s, t, e)`` (sorted by
    sphere) that holds it with the least error, each sphere's error the largest it is given,
    then :func:`_shrink`; returns (m,) errors, -inf for the spheres left holding nothing."""
    order = np.lexsort((e, t))
    first = order[np.r_[True, t[order][1:] != t[order][:-1]]]
    error = np.full(m, -np.inf)
    np.maximum.at(error, s[first], e[first])
    return _shrink(s, t, e, error, k)


def _shrink(sphere, tri, need, error, n: int) -> np.ndarray:
    """Shrink each sphere to the triangles no other sphere holds, largest error first.

    A triangle that another sphere already holds (within that sphere's radius) costs
    nothing; the least-error assignment alone lets several spheres grow for the same part
    of the surface. Sphere j holds triangle t when ``need[t] <= error[j]``; a sphere left
    holding nothing alone is removed (error -inf). Pairs are sorted by sphere.
    """
    error = error.copy()
    start = np.r_[0, np.cumsum(np.bincount(sphere, minlength=len(error)))]
    held = need <= error[sphere]
    holders = np.bincount(tri[held], minlength=n)
    for j in np.argsort(-error, kind="stable"):
        if not np.isfinite(error[j]):
            continue
        sl = slice(start[j], start[j + 1])
        mine, e = tri[sl], need[sl]
        inside = e <= error[j]
        alone = inside & (holders[mine] == 1)
        new = float(e[alone].max()) if alone.any() else -np.inf
        # triangles j no longer holds lose a holder
        holders[mine[inside & (e > new)]] -= 1
        error[j] = new
    return error


REFINE_ROUNDS = 1
"""Rounds of :func:`refine_hard` after the first choice of leaves."""

HUG_DEPTHS = (0.5, 1.0, 2.0)
"""Depths, in circumradii of a refined small triangle, below its centroid along its inward
normal, of the candidate spheres made for it."""


HARD_SHARE = 0.75
"""Small triangles whose least error bound is at least this share of the worst are refined."""

HARD_MOST = 0.02
"""Most small triangles refined in a round, as a share of them all (the worst first)."""


class Hard(NamedTuple):
    """Balls around the small triangles whose error the candidates decided, and the edge
    wanted there: the tiling of the coverage pass is refined the same way."""

    centres: np.ndarray
    radii: np.ndarray
    edges: np.ndarray


def _extend_pairs(pairs, hard, tiles, small, old: int, centers, depth, bound: float):
    """The pairs of :func:`select_leaves` once the ``hard`` triangles of ``tiles`` are
    replaced by the ``small`` ones (put last) and candidates appended after the first
    ``old`` of ``centers`` (with their ``depth``).

    The pairs of the kept triangles with the old candidates stay (renumbered); those of
    the small triangles with every candidate and of the new candidates with the kept
    triangles are found as in :func:`_reach_pairs`; all sorted by sphere.
    """
    sphere, tri, need = pairs
    keep = ~hard[tri]
    number = np.cumsum(~hard) - 1
    kept = tiles[~hard]
    s2, t2, n2 = _reach_pairs(small, centers, depth, bound, np.inf)
    s3, t3, n3 = _reach_pairs(kept, centers[old:], depth[old:], bound, np.inf)
    sphere = np.concatenate([sphere[keep], s2, s3 + old])
    tri = np.concatenate([number[tri[keep]], t2 + len(kept), t3])
    need = np.concatenate([need[keep], n2, n3])
    order = np.argsort(sphere, kind="stable")
    return sphere[order], tri[order], need[order]


def _hard(leaves: Leaves, slack: float, worst: float) -> np.ndarray:
    """The small triangles worth refining; (t,) bool.

    Those whose least error, not the budget, decided (``least + slack > error``), that
    some candidate holds at all, whose least error is more than the slack (a triangle held
    within the slack is held as well as asked) and within :data:`HARD_SHARE` of the worst
    bound; at most :data:`HARD_MOST` of the triangles, the worst first.
    """
    least = leaves.least
    floor = np.where(np.isfinite(least), least + slack, -np.inf)
    hard = (floor > leaves.error) & (least > slack) & (floor >= HARD_SHARE * worst)
    most = int(HARD_MOST * len(least))
    if hard.sum() > most:
        hard[:] = False
        hard[np.argsort(-floor, kind="stable")[:most]] = True
    return hard


def _balls(t: np.ndarray) -> Hard:
    """Bounding balls (centroid, farthest corner) of triangles ``t : (h, 3, 3)``, and half
    their longest edge."""
    mid = t.mean(axis=1)
    radius = np.linalg.norm(t - mid[:, None], axis=2).max(axis=1)
    longest = np.linalg.norm(np.roll(t, -1, axis=1) - t, axis=2).max(axis=1)
    return Hard(mid, radius, 0.5 * longest)


def refine_hard(mesh, tiles, centers, depth, leaves: Leaves, slack: float, count: int, bound):
    """Refine the tiling where the candidates, not the leaf budget, decided the error.

    Where no candidate holds a small triangle within the bound the budget allows
    (``least + slack > error``), a sphere must hold the whole triangle, and the smallest
    error it can have grows with the triangle: such triangles (the worst of them,
    :func:`_hard`) are bisected twice at the
    midpoint of their longest edge (four smaller ones each), each new one gets
    candidates below its centroid (:data:`HUG_DEPTHS` circumradii along the inward normal,
    those inside ``mesh``, at their exact depth), and the leaves are chosen again. Done
    :data:`REFINE_ROUNDS` times, keeping a round only if it lowers the largest error bound
    ``max(error, least + slack)``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The working mesh the tiles tile.
    tiles : (t, 3, 3) float
    centers : (m, 3) float
    depth : (m,) float
    leaves : Leaves
        :func:`select_leaves` on these.
    slack, bound : float
    count : int
        See :func:`select_leaves`.

    Returns
    -------
    tiles : (t', 3, 3) float
    leaves : Leaves
    hard : Hard
        Bounding balls of the triangles refined, and half their longest edge (empty when no
        round was kept): the coverage pass refines the full mesh's tiling there
        (:func:`~fibrewrap.spheretree.cover.refine_near`).
    """
    from ..mesh.proximity import signed_distance  # noqa: PLC0415
    from .cover import _bisect  # noqa: PLC0415

    def worst(ls: Leaves) -> float:
        return max(ls.error, float(ls.least[np.isfinite(ls.least)].max()) + slack)

    kept = Hard(np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    for _ in range(REFINE_ROUNDS):
        hard = _hard(leaves, slack, worst(leaves))
        if not hard.any():
            break
        ball = _balls(tiles[hard])
        # the hard triangles bisected twice (four smaller ones each, as they go last)
        s = _bisect(tiles[hard], np.ones(int(hard.sum()), dtype=bool))
        s = _bisect(s, np.ones(len(s), dtype=bool))
        finer = np.concatenate([tiles[~hard], s])
        # candidates for the smaller triangles, below their centroids
        mid = s.mean(axis=1)
        normal = np.cross(s[:, 1] - s[:, 0], s[:, 2] - s[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        size = np.linalg.norm(s - mid[:, None], axis=2).max(axis=1)
        steps = np.asarray(HUG_DEPTHS)[None, :, None] * size[:, None, None]
        c = (mid[:, None, :] - steps * normal[:, None, :]).reshape(-1, 3)
        sd = signed_distance(mesh, c)
        c, d = np.vstack([centers, c[sd < 0]]), np.concatenate([depth, -sd[sd < 0]])
        pairs = _extend_pairs(leaves.pairs, hard, tiles, s, len(centers), c, d, leaves.bound)
        if len(pairs[0]) > max(100 * len(finer), 4_000_000):
            break
        again = select_leaves(finer, c, d, count, slack, leaves.bound, pairs=pairs)
        if again is None or worst(again) >= worst(leaves):
            break
        tiles, centers, depth, leaves = finer, c, d, again
        kept = Hard(*(np.concatenate([a, b]) for a, b in zip(kept, ball, strict=True)))
    return tiles, leaves, kept
