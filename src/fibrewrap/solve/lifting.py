"""Compiled rounds of the lift (:meth:`ChainSystem.lift`): nodes and segments pushed out.

The lift moves penetrating free nodes out of the obstacles and the other fibres before the
interior-point loop starts (every iterate must be strictly feasible). A warm start needs
about ten rounds a demo step, each a few small passes over the rows; here those rounds run
in one compiled call until a fresh candidate search or a Python-side push is due, with the
same arithmetic, in the same order, as the rounds in Python (tested bit for bit).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..contact.capsules import _row_geometry
from ..contact.rows import _least_norm_move

__all__ = ["beyond", "shallow_pushes", "lift_rounds", "DONE", "SEARCH", "PYTHON", "OUT"]

# what ended a call of lift_rounds
DONE = 0  # no row is violated: the lift is over
SEARCH = 1  # a node has used up its clearance: the candidates must be searched again
PYTHON = 2  # a deep overlap, or more violated segment rows than a joint round takes
OUT = 3  # the rounds allowed are used up


@njit(cache=True)
def beyond(X, X_ref, clearance, fraction) -> bool:  # pragma: no cover - compiled
    """Whether a node of X (N, 3) lies ``fraction`` of its clearance (N,) or more from
    X_ref: the candidates found at X_ref may then miss a pair (a fresh search is due)."""
    for i in range(X.shape[0]):
        d0, d1, d2 = X[i, 0] - X_ref[i, 0], X[i, 1] - X_ref[i, 1], X[i, 2] - X_ref[i, 2]
        if np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= fraction * clearance[i]:
            return True
    return False


@njit(cache=True)
def shallow_pushes(X, bad, a, bf, nb, is_free, gap, normal, target, prev, nxt,
                   move):  # pragma: no cover - compiled  # fmt: skip
    """The moves of :meth:`ChainSystem._push_shallow` into ``move`` (N, 3): node a of every
    row of ``bad`` along +n, then the free node b of every fibre row along -n (half the
    need each when both are free), in that order."""
    for side in range(2):
        for r in bad:
            i, sign = a[r], 1.0
            both = r >= nb and is_free[bf[r - nb]]
            if side == 1:
                if not both:
                    continue
                i, sign = bf[r - nb], -1.0
            need = (target - gap[r]) * 1.01
            if both:
                need *= 0.5
            t0 = X[nxt[i], 0] - X[prev[i], 0]
            t1 = X[nxt[i], 1] - X[prev[i], 1]
            t2 = X[nxt[i], 2] - X[prev[i], 2]
            tl = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            t0, t1, t2 = t0 / tl, t1 / tl, t2 / tl
            n0, n1, n2 = sign * normal[r, 0], sign * normal[r, 1], sign * normal[r, 2]
            nt = n0 * t0 + n1 * t1 + n2 * t2
            p0, p1, p2 = n0 - nt * t0, n1 - nt * t1, n2 - nt * t2
            cos2 = p0 * p0 + p1 * p1 + p2 * p2
            if np.sqrt(cos2) > 0.5:
                move[i, 0] += need * (p0 / cos2)
                move[i, 1] += need * (p1 / cos2)
                move[i, 2] += need * (p2 / cos2)
            else:
                move[i, 0] += need * n0
                move[i, 1] += need * n1
                move[i, 2] += need * n2


@njit(cache=True)
def lift_rounds(X, X_found, clearance, fraction, rounds, trigger, target, shallow, cap,
                joint_rows, geometry, push, joint):  # pragma: no cover - compiled  # fmt: skip
    """Lift rounds on ``X`` (N, 3, moved in place) with the candidates found at ``X_found``,
    as :meth:`ChainSystem.lift` takes them with ``joint`` segment rounds (contact =
    "leaves", unsigned): (why they stopped: DONE, SEARCH, PYTHON or OUT, rounds taken).

    Each round: stop for a search when a node is ``fraction`` of its ``clearance`` or more
    from ``X_found``; the gaps of every row (``geometry``: the arguments of
    :func:`~fibrewrap.contact.capsules.row_geometry` after X); node rows with gap <=
    ``trigger`` pushed straight out to ``target`` when all are shallower than ``shallow``
    (``push`` = (nb, is_free, prev, nxt): :func:`shallow_pushes`), else stop for
    Python's deep push; with none, the violated segment rows (at most ``joint_rows``, else
    stop) opened together by their least-norm move (``joint`` = (columns (q, 9), free-slot
    mask (q, 3), the free nodes in column order)), each node moving at most ``cap``.
    """
    a, p_body, bf, rsum, s_a, s_p, p_seg_body, s_rsum = geometry
    nb, is_free, prev, nxt = push
    cols, slot_free, free = joint
    m, q = a.shape[0], s_a.shape[0]
    gap, dist = np.empty(m + q), np.empty(m + q)
    normal = np.empty((m + q, 3))
    s, u, w = np.empty(q), np.empty((q, 3)), np.empty((q, 3))
    move = np.zeros_like(X)
    for k in range(rounds):
        if beyond(X, X_found, clearance, fraction):
            return SEARCH, k
        _row_geometry(X, a, p_body, bf, rsum, s_a, s_p, p_seg_body, s_rsum, gap, dist, normal,
                      s, u, w)  # fmt: skip
        bad = np.flatnonzero(gap[:m] <= trigger)
        if bad.shape[0]:
            if gap[bad].min() <= -shallow:
                return PYTHON, k
            move[:] = 0.0
            shallow_pushes(X, bad, a, bf, nb, is_free, gap, normal, target, prev, nxt, move)
            X += move
            continue
        bad = np.flatnonzero(gap[m:] <= trigger)
        if bad.shape[0] == 0:
            return DONE, k
        if bad.shape[0] > joint_rows:
            return PYTHON, k
        _joint_push(X, bad, m, gap, normal, w, cols, slot_free, free, target, cap)
    return OUT, rounds


@njit(cache=True)
def _joint_push(X, bad, m, gap, normal, w, cols, slot_free, free, target,
                cap):  # pragma: no cover - compiled  # fmt: skip
    """The joint segment round of :meth:`ChainSystem._lift_segments`: the segment rows
    ``bad`` (0-based among them) opened by 1.01 times their need to ``target`` with their
    least-norm move (:meth:`ContactRows.segment_correction`), scaled so that no node moves
    more than ``cap``; X moved in place."""
    r = bad.shape[0]
    vals = np.empty((r, 9))
    need = np.empty(r)
    sub = np.empty((r, 9), np.intp)
    for j in range(r):
        row = bad[j]
        need[j] = 1.01 * (target - gap[m + row])
        sub[j] = cols[row]
        for i in range(3):
            wi = w[row, i] * slot_free[row, i]
            for k in range(3):
                vals[j, 3 * i + k] = wi * normal[m + row, k]
    delta = _least_norm_move(sub, vals, need, 3 * free.shape[0])
    longest = 0.0
    for p in range(free.shape[0]):
        d0, d1, d2 = delta[3 * p], delta[3 * p + 1], delta[3 * p + 2]
        # summed as numpy's einsum("ij,ij->i") sums three products: x z first, then y
        longest = max(longest, (d0 * d0 + d2 * d2) + d1 * d1)
    longest = np.sqrt(longest)
    factor = min(1.0, cap / longest) if longest > 0 else 1.0
    for p in range(free.shape[0]):
        for k in range(3):
            X[free[p], k] += delta[3 * p + k] * factor
