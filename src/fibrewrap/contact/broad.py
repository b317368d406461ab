"""Compiled broad phase: a bounding-box hierarchy over obstacle spheres, and its range query.

The contact search asks, many times a solve, for every pair (point, obstacle sphere) with
centre distance at most R_k + reach: fibre nodes and segment midpoints against the leaf
spheres of the bones' trees, which range from a tenth of a millimetre to centimetres. One
KD-tree search per radius class paid scipy's call overhead a dozen times a query and
returned pairs up to the class's largest radius farther than asked; this hierarchy answers
the exact query in one compiled pass.

The hierarchy is a linear bounding volume hierarchy (Lauterbach et al. 2009, "Fast BVH
construction on GPUs"): the spheres sorted along a Morton curve, cut into blocks of
:data:`LEAF_SIZE`, and a complete binary tree over the blocks in heap layout (node ``i`` has
children ``2 i + 1`` and ``2 i + 2``), each node holding the axis-aligned box of its
spheres. A query descends into every box within ``reach`` of a packet of points (the box
around them), and tests each of its points against each sphere of the leaves it reaches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["SphereBVH", "build_bvh", "near_pairs", "LEAF_SIZE", "PACKET"]

LEAF_SIZE = 8  # spheres a leaf box holds: fewer boxes to test against more spheres each
PACKET = 8  # points that go down the tree together (16 x 100 bundles: 3.9 ms, one by one 5.9)
PAIRS_PER_POINT = 256  # the output's first size, per point (the demo: up to 180)
MORTON_BITS = 10  # bits per axis of the Morton code (a 1024^3 grid over the centres' box)


@dataclass(frozen=True)
class SphereBVH:
    """Boxes over spheres in Morton order (see the module docstring).

    Attributes
    ----------
    order : (M,) int
        The input index of each sphere in the hierarchy's order.
    centers, radii : (M, 3), (M,) float
        The spheres in that order.
    lo, hi : (2 L - 1, 3) float
        Each node's box (the spheres' centres -/+ radii); the L leaves (a power of two)
        follow the L - 1 inner nodes; leaf ``b`` holds spheres ``b * LEAF_SIZE`` onwards. A
        leaf past the last sphere has an empty box (lo = +inf, hi = -inf).
    """

    order: np.ndarray
    centers: np.ndarray
    radii: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @property
    def n_inner(self) -> int:
        """Inner nodes: the leaves start at this index."""
        return (len(self.lo) - 1) // 2


def _morton_codes(points) -> np.ndarray:
    """(n,) uint64 Morton codes of ``points`` (n, 3) on a grid over their bounding box."""
    lo = points.min(axis=0)
    span = np.maximum(points.max(axis=0) - lo, 1e-300)
    q = np.minimum(((points - lo) / span * (1 << MORTON_BITS)).astype(np.uint64),
                   (1 << MORTON_BITS) - 1)  # fmt: skip
    code = np.zeros(len(points), np.uint64)
    for bit in range(MORTON_BITS):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return code


def build_bvh(centers, radii) -> SphereBVH:
    """The hierarchy over spheres ``centers`` (M, 3), ``radii`` (M,) (M >= 0)."""
    centers = np.asarray(centers, float).reshape(-1, 3)
    radii = np.asarray(radii, float).reshape(-1)
    m = len(radii)
    order = np.argsort(_morton_codes(centers), kind="stable") if m else np.zeros(0, np.intp)
    c, r = np.ascontiguousarray(centers[order]), np.ascontiguousarray(radii[order])
    n_leaves = 1 << max(0, int(np.ceil(np.log2(max(1, -(-m // LEAF_SIZE))))))
    lo = np.full((2 * n_leaves - 1, 3), np.inf)
    hi = np.full((2 * n_leaves - 1, 3), -np.inf)
    if m:
        pad = n_leaves * LEAF_SIZE - m  # the last leaves' empty slots take no part
        box_lo = np.concatenate((c - r[:, None], np.full((pad, 3), np.inf)))
        box_hi = np.concatenate((c + r[:, None], np.full((pad, 3), -np.inf)))
        lo[n_leaves - 1 :] = box_lo.reshape(n_leaves, LEAF_SIZE, 3).min(axis=1)
        hi[n_leaves - 1 :] = box_hi.reshape(n_leaves, LEAF_SIZE, 3).max(axis=1)
        # each level's boxes from the level below (heap layout: level d starts at 2^d - 1)
        width = n_leaves // 2
        while width:
            start = width - 1
            kids = np.arange(2 * start + 1, 2 * start + 1 + 2 * width)
            lo[start : start + width] = np.minimum(lo[kids[0::2]], lo[kids[1::2]])
            hi[start : start + width] = np.maximum(hi[kids[0::2]], hi[kids[1::2]])
            width //= 2
    return SphereBVH(order.astype(np.intp), c, r, lo, hi)


def near_pairs(bvh: SphereBVH, points, reach: float):
    """Pairs (point i, sphere k) with |points[i] - c_k| <= r_k + ``reach``.

    ``points`` (n, 3) float; ``k`` indexes the spheres as given to :func:`build_bvh`.
    Returns two (q,) int arrays, grouped by packets of :data:`PACKET` consecutive points
    (the walk is fastest when those lie near each other: nodes in their order along the
    fibres, segment midpoints likewise).
    """
    points = np.ascontiguousarray(points, float).reshape(-1, 3)
    if len(bvh.radii) == 0 or len(points) == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    # the walk fills the arrays it is given and counts on past their end; a second walk
    # fills arrays of the counted size (growing arrays inside the loop cost four times more)
    cap = PAIRS_PER_POINT * len(points)
    for _ in range(2):
        out_i, out_j = np.empty(cap, np.intp), np.empty(cap, np.intp)
        q = _walk(points, float(reach), bvh.lo, bvh.hi, bvh.centers, bvh.radii, bvh.n_inner,
                  LEAF_SIZE, PACKET, out_i, out_j)  # fmt: skip
        if q <= cap:
            break
        cap = q
    return out_i[:q], bvh.order[out_j[:q]]


@njit(cache=True)
def _walk(points, reach, lo, hi, C, R, n_inner, leaf_size, packet, out_i,
          out_j):  # pragma: no cover - compiled  # fmt: skip
    """The pairs' count; the first ``len(out_i)`` pairs (points, spheres in the hierarchy's
    order) are written to ``out_i``, ``out_j``. The points go down the tree ``packet`` at a
    time, in the box of the packet, and meet each leaf's spheres one by one."""
    m, cap, n = len(R), len(out_i), len(points)
    stack = np.empty(64, np.intp)  # depth of a complete tree over < 2^63 leaves
    box_lo, box_hi = np.empty(3), np.empty(3)
    q = 0
    r2 = reach * reach
    for first_p in range(0, n, packet):
        last_p = min(first_p + packet, n)
        for ax in range(3):
            box_lo[ax] = box_hi[ax] = points[first_p, ax]
        for i in range(first_p + 1, last_p):
            for ax in range(3):
                box_lo[ax] = min(box_lo[ax], points[i, ax])
                box_hi[ax] = max(box_hi[ax], points[i, ax])
        top = 0
        stack[0] = 0
        while top >= 0:
            node = stack[top]
            top -= 1
            # squared distance between the packet's box and the node's
            d2 = 0.0
            for ax in range(3):
                t = lo[node, ax] - box_hi[ax]
                if t > 0.0:
                    d2 += t * t
                else:
                    t = box_lo[ax] - hi[node, ax]
                    if t > 0.0:
                        d2 += t * t
            if not d2 <= r2:  # an empty box is at infinite distance
                continue
            if node < n_inner:
                stack[top + 1] = 2 * node + 2
                stack[top + 2] = 2 * node + 1
                top += 2
                continue
            first = (node - n_inner) * leaf_size
            last = min(first + leaf_size, m)
            for i in range(first_p, last_p):
                p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
                for j in range(first, last):
                    dx, dy, dz = p0 - C[j, 0], p1 - C[j, 1], p2 - C[j, 2]
                    rr = R[j] + reach
                    if dx * dx + dy * dy + dz * dz <= rr * rr:
                        if q < cap:
                            out_i[q] = i
                            out_j[q] = j
                        q += 1
    return q
