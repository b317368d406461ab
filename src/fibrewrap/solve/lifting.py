"""The lift: free nodes and segments pushed out of the obstacles and the other fibres.

The lift moves penetrating free nodes out of the obstacles and the other fibres before the
interior-point loop starts (every iterate must be strictly feasible): :func:`lift` and its
rounds in Python (shallow pushes, deep run-by-run pushes, the segment rounds), and compiled
rounds for a warm start. A warm start needs about ten rounds a demo step, each a few small
passes over the rows; :func:`lift_rounds` runs those rounds in one compiled call until a
fresh candidate search or a Python-side push is due, with the same arithmetic, in the same
order, as the rounds in Python (tested bit for bit).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..contact.capsules import SegmentSet, _row_geometry, segment_weights
from ..contact.pairs import MOVE_FRACTION
from ..contact.rows import ContactRows, _least_norm_move
from ..contact.triangles import winding_numbers
from ..errors import InputError
from .system import ChainSystem, _scatter

__all__ = [
    "lift",
    "push_segment_rows",
    "beyond",
    "shallow_pushes",
    "lift_rounds",
    "DONE",
    "SEARCH",
    "PYTHON",
    "OUT",
    "LIFT_ROUNDS",
    "SHALLOW_DEPTH",
]

# rounds of the lift before it gives up: crossing bundles of 64 fibres x 100 spheres, swept
# out of a bumpy field into each other, took 307 (each round moves a node by its own
# overlap, so a pile of overlaps clears a layer a round)
LIFT_ROUNDS = 1000
JOINT_ROWS = 200  # a joint lift round solves a (rows, rows) system: at most this many
# overlaps shallower than this times the smallest radius are pushed straight out in a lift
# round; deeper ones take the run-by-run push (and a saddle escape skips a move that deep)
SHALLOW_DEPTH = 0.25
# a node's shallow pushes cancel when their sum is below this fraction of their lengths
CANCELLED = 0.05
# fibres that cross in one plane can lock the lift in a cycle of in-plane pushes (three
# straight fibres through one point): when the deepest overlap has not shrunk by STALL_GAIN
# of the smallest radius in STALL_ROUNDS rounds, the fibre pairs are kicked out of the plane
STALL_ROUNDS, STALL_GAIN = 20, 1e-3
# the side a kick takes: +-(t_a x t_b), the sign that makes it point along this vector
# (a fixed direction, along no axis of a frame a user would pick), so that fibres crossing
# in one plane are stacked by their order, the first on top
KICK_SIDE = np.array([0.267, 0.535, 0.802])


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
    """The moves of :func:`_push_shallow` into ``move`` (N, 3): node a of every
    row of ``bad`` along +n, then the free node b of every fibre row along -n (half the
    need each when both are free), in that order.

    A node whose pushes cancel (its net move under CANCELLED of their summed lengths: two
    straight fibres that cross exactly in one plane, each node of one pushed along the
    other by the other's two nodes beside the crossing, symmetrically) moves out of that
    plane instead, by its largest need along t_a x t_b of its fibre rows (node a one way,
    node b the other): no push within the plane can part them."""
    N = X.shape[0]
    pushed = np.zeros(N)  # the summed lengths of each node's pushes
    largest = np.zeros(N)
    out = np.zeros((N, 3))  # the out-of-plane directions of its fibre rows, summed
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
            t0, t1, t2 = _tangent(X, i, prev, nxt)
            n0, n1, n2 = sign * normal[r, 0], sign * normal[r, 1], sign * normal[r, 2]
            nt = n0 * t0 + n1 * t1 + n2 * t2
            p0, p1, p2 = n0 - nt * t0, n1 - nt * t1, n2 - nt * t2
            cos2 = p0 * p0 + p1 * p1 + p2 * p2
            if np.sqrt(cos2) > 0.5:
                d0, d1, d2 = need * (p0 / cos2), need * (p1 / cos2), need * (p2 / cos2)
            else:
                d0, d1, d2 = need * n0, need * n1, need * n2
            move[i, 0] += d0
            move[i, 1] += d1
            move[i, 2] += d2
            pushed[i] += np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            largest[i] = max(largest[i], need)
            if r >= nb:
                # t_a x t_b, the same for both nodes of the row (node b takes it negated)
                u0, u1, u2 = _tangent(X, a[r], prev, nxt)
                v0, v1, v2 = _tangent(X, bf[r - nb], prev, nxt)
                out[i, 0] += sign * (u1 * v2 - u2 * v1)
                out[i, 1] += sign * (u2 * v0 - u0 * v2)
                out[i, 2] += sign * (u0 * v1 - u1 * v0)
    for i in range(N):
        if pushed[i] == 0.0:
            continue
        net = np.sqrt(move[i, 0] ** 2 + move[i, 1] ** 2 + move[i, 2] ** 2)
        size = np.sqrt(out[i, 0] ** 2 + out[i, 1] ** 2 + out[i, 2] ** 2)
        if net < CANCELLED * pushed[i] and size > 0.1:
            for k in range(3):
                move[i, k] = largest[i] * out[i, k] / size


@njit(cache=True, inline="always")
def _tangent(X, i, prev, nxt):  # pragma: no cover - compiled
    """The unit direction of node i's fibre there, from its neighbours."""
    t0 = X[nxt[i], 0] - X[prev[i], 0]
    t1 = X[nxt[i], 1] - X[prev[i], 1]
    t2 = X[nxt[i], 2] - X[prev[i], 2]
    tl = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    return t0 / tl, t1 / tl, t2 / tl


@njit(cache=True)
def lift_rounds(X, X_found, clearance, fraction, rounds, trigger, target, shallow, cap,
                joint_rows, geometry, push, joint):  # pragma: no cover - compiled  # fmt: skip
    """Lift rounds on ``X`` (N, 3, moved in place) with the candidates found at ``X_found``,
    as :func:`lift` takes them with ``joint`` segment rounds (contact =
    "leaves", unsigned): (why they stopped: DONE, SEARCH, PYTHON or OUT, rounds taken).

    Each round: stop for a search when a node is ``fraction`` of its ``clearance`` or more
    from ``X_found``; the gaps of every row (``geometry``: the arguments of
    :func:`~fibrewrap.contact.capsules.row_geometry` after X); node rows with gap <=
    ``trigger`` pushed straight out to ``target`` when all are shallower than ``shallow``
    (``push`` = (nb, is_free, prev, nxt): :func:`shallow_pushes`), else stop for
    Python's deep push; with none, the violated segment rows (at most ``joint_rows``, else
    stop) opened together by their least-norm move (``joint`` = (columns (q, 12), free-slot
    mask (q, 4), the free nodes in column order)), each node moving at most ``cap``.
    """
    a, bf, s_a = geometry[0], geometry[2], geometry[4]
    nb, is_free, prev, nxt = push
    cols, slot_free, free = joint
    m, q = a.shape[0], s_a.shape[0]
    gap, dist = np.empty(m + q), np.empty(m + q)
    normal = np.empty((m + q, 3))
    s, u, w = np.empty(q), np.empty((q, 3)), np.empty((q, 4))
    t, v = np.empty(q), np.empty((q, 3))
    move = np.zeros_like(X)
    for k in range(rounds):
        if beyond(X, X_found, clearance, fraction):
            return SEARCH, k
        _row_geometry(X, *geometry, gap, dist, normal, s, u, w, t, v)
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
    """The joint segment round of :func:`_lift_segments`: the segment rows
    ``bad`` (0-based among them) opened by 1.01 times their need to ``target`` with their
    least-norm move (:meth:`ContactRows.segment_correction`), scaled so that no node moves
    more than ``cap``; X moved in place."""
    r, e = bad.shape[0], cols.shape[1]
    vals = np.empty((r, e))
    need = np.empty(r)
    sub = np.empty((r, e), np.intp)
    for j in range(r):
        row = bad[j]
        need[j] = 1.01 * (target - gap[m + row])
        sub[j] = cols[row]
        for i in range(e // 3):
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


# The lift in Python: the driver and its rounds


def lift(S: ChainSystem, X, trigger: float, target: float, margin: float = 0.0, shell=None,
         max_rounds: int = LIFT_ROUNDS, found=None, X_found=None, rows=None,
         return_gaps: bool = False, signed: bool = False, joint: bool = False):  # fmt: skip
    """Move penetrating free nodes out of the obstacles and other fibres.

    Each round pushes every node with a gap <= ``trigger`` along the part of its
    constraints' normals perpendicular to the local fibre direction, far enough to reach a
    gap of ``target`` for the constraint it violates most. A run of consecutive penetrating
    nodes goes to one side, the nearer one (a straight fibre through the middle of an
    obstacle goes to a fixed side perpendicular to the fibre), so that the chain does not
    straddle the obstacle. Once no node row is violated, the segment rows are opened
    (see :func:`push_segment_rows`). Raises InputError when nodes still penetrate after
    ``max_rounds`` rounds (a cold start comes here after the whole-fibre sweep of
    :mod:`fibrewrap.solve.start`, a warm one with the carried nodes).
    Returns the lifted nodes (N, 3), the candidates with gap < reach =
    max(``trigger``, ``target``, ``margin``) (searched out to ``shell``, see
    :meth:`ChainSystem.candidates`) at the nodes of the last search (N, 3), the third return value;
    each lifted node is less than MOVE_FRACTION of its clearance away from those. ``found`` and
    ``X_found``: such candidates (with gap < reach) and their search nodes, from before
    (e.g. a previous step's, see :func:`~fibrewrap.solve.ipm.carry_candidates`); they are
    returned as they are when no node had to search again. ``rows``: the
    :class:`ContactRows` of ``found``, to evaluate its gaps faster. ``return_gaps``: also
    return the gaps, normals and distances of the returned candidates at the lifted nodes
    (a fourth value). ``signed`` (a mesh solve from a cold start): a node inside a bone
    is found by the bone's winding number and pushed out (a warm start moves too little
    for a node's centre to cross the surface, and skips that cost). ``joint`` (a warm
    start): the violated segment rows are opened together by their least-norm move
    (:meth:`ContactRows.segment_correction`) instead of each node taking the mean of its
    rows' moves: about 5 segment rounds a demo step instead of 9. A cold start keeps the
    mean move: from the straight start of crossing bundles the joint move led to another
    minimum, 25 % higher in energy (benchmarks/scale.py, 16 x 100). A warm start's rounds
    (``joint``, contact = "leaves") run compiled between searches
    (:func:`lift_rounds`), with the same numbers.
    """
    X = X.copy()
    idx = np.arange(S.n_nodes)
    prev, nxt = np.maximum(idx - 1, 0), np.minimum(idx + 1, S.n_nodes - 1)
    reach = max(trigger, target, margin)
    r_min = float(S.radii.min())
    if found is None:
        X_found = X
    compiled = joint and S.mesh is None  # (a warm start: the rounds compiled)
    rounds = 0
    stall = [np.inf, 0]  # the deepest node overlap so far, rounds since it last shrank
    gaps = None  # the rows' gaps at X when the stall test found them (the next round's)
    while rounds < max_rounds:
        # a fresh search, unless the nodes moved so little since the last one that no
        # pair outside it can have closed (each node less than half its clearance)
        fresh = found is None or beyond(X, X_found, found.clearance, MOVE_FRACTION)
        if fresh:
            found, X_found, rows, gaps = S.candidates(X, reach, shell), X.copy(), None, None
        if rows is None:
            rows = ContactRows(S, found)
        if compiled:
            # the rounds below, compiled, until a search or a Python-side push is due
            why, k = lift_rounds(
                X, X_found, found.clearance, MOVE_FRACTION, max_rounds - rounds, trigger,
                target, SHALLOW_DEPTH * r_min, 0.5 * r_min, JOINT_ROWS, rows.geometry_arrays,
                (rows.nb, S.is_free, prev, nxt),
                (rows.seg_cols, rows.slot_free, rows.free),
            )  # fmt: skip
            rounds += k
            if why == DONE:
                return (X, found, X_found) + ((rows.gaps(X),) if return_gaps else ())
            if why != PYTHON and not (why == SEARCH and k == 0 and fresh):
                continue  # (a node with no clearance at all takes its round here)
        rounds += 1
        if _lift_round(S, X, found, rows, trigger, target, signed, joint, prev, nxt, gaps):
            return (X, found, X_found) + ((rows.gaps(X),) if return_gaps else ())
        gaps = None
        if not compiled:
            gaps = rows.gaps(X)
            if _stalled(stall, gaps[0][: len(found)], r_min):
                _kick(S, X, found, gaps[0], trigger, target, prev, nxt)
                gaps = None  # (X moved)
    raise InputError(
        "solve_equilibrium: no feasible start found: fibre nodes still penetrate obstacles "
        f"or other fibres after {max_rounds} lifting rounds (check that the attachment points "
        "lie outside the obstacles or set origin_body / insertion_body)"
    )


def _stalled(stall: list, node_gaps, r_min: float) -> bool:
    """Whether the deepest overlap of ``node_gaps`` has not shrunk by STALL_GAIN r_min in
    STALL_ROUNDS rounds; ``stall`` = [deepest so far, rounds since] is updated (and reset
    when it says so)."""
    deepest = -float(node_gaps.min()) if len(node_gaps) else 0.0
    if deepest < stall[0] - STALL_GAIN * r_min:
        stall[0], stall[1] = deepest, 0
        return False
    stall[1] += 1
    if stall[1] < STALL_ROUNDS:
        return False
    stall[0], stall[1] = np.inf, 0
    return True


def _kick(S: ChainSystem, X, found, gap, trigger: float, target: float, prev, nxt) -> None:
    """Move the nodes of every violated fibre pair of ``found`` (``gap``: its rows' gaps at
    X) out of the pair's plane, ``X`` (N, 3) moved in place: half the pair's need each,
    along +-(t_a x t_b) (KICK_SIDE picks the sign), the node of the fibre that comes first
    the + way. In-plane pushes cannot part fibres that cross in one plane; out of it, the
    next rounds can."""
    nb, m = found.n_body, len(found)
    bad = nb + np.flatnonzero(gap[nb:m] <= trigger)
    if len(bad) == 0:
        return
    tan = X[nxt] - X[prev]
    tan /= np.linalg.norm(tan, axis=1)[:, None]
    ia, ib = found.a[bad], found.b[bad]
    side = np.cross(tan[ia], tan[ib])
    size = np.linalg.norm(side, axis=1)
    keep = size > 0.1  # not nearly parallel
    if not keep.any():
        return
    ia, ib, side, bad = ia[keep], ib[keep], side[keep] / size[keep, None], bad[keep]
    side *= np.where(side @ KICK_SIDE >= 0.0, 1.0, -1.0)[:, None]
    step = (0.5 * 1.01 * (target - gap[bad]))[:, None] * side
    step *= np.where(ia < ib, 1.0, -1.0)[:, None]  # the first fibre's node goes +
    for nodes, sign in ((ia, 1.0), (ib, -1.0)):
        free = S.is_free[nodes]
        np.add.at(X, nodes[free], sign * step[free])


def _lift_round(S: ChainSystem, X, found, rows, trigger: float, target: float, signed: bool,
                joint: bool, prev, nxt, gaps=None) -> bool:  # fmt: skip
    """One round of :func:`lift` in Python, ``X`` moved in place; True when no row of
    ``found`` (``rows`` its :class:`ContactRows`) is violated at X (the lift is over).
    ``gaps``: ``rows.gaps(X)``, when already computed."""
    # every row's gap in one compiled pass (node rows first, then segment rows)
    g_all, geo = rows.gaps(X) if gaps is None else gaps
    m = len(found)
    gap, normal, dist = g_all[:m], geo.normal[:m], geo.dist[:m]
    if signed and S.mesh is not None:
        gap, normal = _signed(S, X, found, gap, normal, dist)
    bad = gap <= trigger
    if not np.any(bad):
        # the node rows are clear: now the segments (the fibre between its nodes)
        return not _lift_segments(S, X, found.seg, trigger, target,
                                  (g_all[m:], geo.s, geo.normal[m:], geo.t),
                                  (rows, geo) if joint else None)  # fmt: skip
    if gap[bad].min() > -SHALLOW_DEPTH * float(S.radii.min()):
        _push_shallow(S, X, rows, np.flatnonzero(bad), gap, normal, target, prev, nxt)
    else:
        cs = S.subset(found, np.concatenate((bad, np.zeros(len(found.seg), bool))))
        _push_deep(S, X, cs, gap[bad], normal[bad], dist[bad], target, prev, nxt)
    return False


def _signed(S: ChainSystem, X, cs, gap, normal, dist):
    """``contact = "mesh"``: the body rows of nodes inside their triangle's bone (by its
    winding number) get the signed gap -(dist + r) and the outward normal, so that the
    lift pushes them out; the other rows are as they are."""
    nb = cs.n_body
    if nb == 0:
        return gap, normal
    a, body = cs.a[:nb], S.mesh.face_body[cs.k[:nb]]
    key, inv = np.unique(a.astype(np.int64) * (int(body.max()) + 1) + body,
                         return_inverse=True)  # fmt: skip
    inside = np.zeros(len(key), bool)
    nbody = int(body.max()) + 1
    for b in np.unique(key % nbody):
        sel = np.flatnonzero(key % nbody == b)
        tri = S.mesh.vertices[S.mesh.faces[S.mesh.face_body == b]]
        inside[sel] = winding_numbers(X[key[sel] // nbody], tri) > 0.5
    flip = np.flatnonzero(inside[inv])
    if len(flip) == 0:
        return gap, normal
    gap, normal = gap.copy(), normal.copy()
    gap[flip] = -dist[flip] - S.radii[a[flip]]
    normal[flip] = -normal[flip]
    return gap, normal


def _push_shallow(S: ChainSystem, X, rows: ContactRows, bad, gap, normal, target: float, prev,
                  nxt) -> None:  # fmt: skip
    """One lifting round for shallow overlaps only (a warm start after the obstacles
    moved), ``X`` (N, 3) moved in place: each node of a violated node row ``bad`` (r,)
    of ``rows`` (gaps ``gap``, normals ``normal`` of all rows) moves out by its overlap
    (half each for two free spheres of a pair), across the fibre where possible (the
    part of the normal perpendicular to the local direction, scaled to open the
    linearised gap). Compiled (:func:`~fibrewrap.solve.lifting.shallow_pushes`), all
    moves from the nodes before the round."""
    move = np.zeros_like(X)
    shallow_pushes(X, np.asarray(bad, np.intp), rows.a, rows.bf, rows.nb, S.is_free,
                   gap, np.ascontiguousarray(normal), float(target), prev, nxt,
                   move)  # fmt: skip
    X += move


def _push_deep(S: ChainSystem, X, cs, gap, normal, dist, target: float, prev, nxt) -> None:
    """One lifting round for deep overlaps, ``X`` moved in place: each node moves along
    its rows' normals without their part along the fibre, a run of consecutive nodes in
    obstacles to one side (see :func:`lift`)."""
    nb, m = cs.n_body, len(cs)
    side, idx = S.lift_sides(), np.arange(S.n_nodes)
    # every row moves node a along +n; a fibre pair also moves node b along -n
    row = np.concatenate((np.arange(m), np.arange(nb, m)))
    node = np.concatenate((cs.a, cs.b[nb:]))
    sign = np.concatenate((np.ones(m), -np.ones(m - nb)))
    both = np.zeros(m, bool)
    both[nb:] = S.is_free[cs.a[nb:]] & S.is_free[cs.b[nb:]]
    ok = S.is_free[node]
    row, node, sign = row[ok], node[ok], sign[ok]
    # the local direction of each node's fibre
    tan = X[nxt] - X[prev]
    tan /= np.linalg.norm(tan, axis=1)[:, None]
    # push along the normal without its part along the fibre; on the axis, to the side
    n = sign[:, None] * normal[row]
    t = tan[node]
    perp = n - np.einsum("ij,ij->i", n, t)[:, None] * t
    norm = np.linalg.norm(perp, axis=1)
    dirn = sign[:, None] * side[cs.a[row]]
    on = norm > 1e-8
    dirn[on] = perp[on] / norm[on, None]
    # the centre distance to gain: half each when both spheres of a pair are free
    need = np.where(both[row], 0.5, 1.0) * (target - gap[row]) * 1.01
    # a run of consecutive nodes in obstacles moves to one side: the violation-weighted
    # mean of its push directions, or, when those cancel (a straight fibre through the
    # middle of an obstacle), the fibre's fixed side
    body = row < nb
    wdir = _scatter(node[body], dirn[body] * need[body, None], S.n_nodes)
    wlen = np.linalg.norm(wdir, axis=1)
    pen = wlen > 0
    start = pen & ~(pen[prev] & (S.fibre_of[prev] == S.fibre_of) & (prev != idx))
    run = np.cumsum(start) - 1
    nrun = int(start.sum())
    d_run = _scatter(run[pen], wdir[pen], nrun)
    mag = np.bincount(run[pen], weights=wlen[pen], minlength=nrun)
    d_len = np.linalg.norm(d_run, axis=1)
    unit_run = d_run / np.maximum(d_len, 1e-300)[:, None]
    d_run = np.where((d_len > 0.2 * mag)[:, None], unit_run, side[np.flatnonzero(start)])
    # a node whose own mean direction agrees with its run's keeps its own
    own = wdir / np.maximum(wlen, 1e-300)[:, None]
    use = dirn.copy()
    mine, common = own[node[body]], d_run[run[node[body]]]
    agree = np.einsum("ij,ij->i", mine, common) > 0.5
    use[body] = np.where(agree[:, None], mine, common)
    # fibre pairs push their nodes apart along their own directions; a node in an
    # obstacle follows the obstacle's push only
    step = _push(use, n, dist[row], need)
    length = np.linalg.norm(step, axis=1)
    length[~body & pen[node]] = -1.0
    order = np.lexsort((-length, node))
    first = np.concatenate(([True], node[order][1:] != node[order][:-1]))
    pick = order[first]
    X[node[pick]] += step[pick]


def _lift_segments(S: ChainSystem, X, seg: SegmentSet, trigger: float, target: float,
                   geometry=None, joint=None) -> bool:  # fmt: skip
    """One round of lifting for the segment rows with gap <= ``trigger``; False if none.

    Each violated row is opened to ``target`` by :func:`push_segment_rows`, or, with
    ``joint`` = (rows, geometry) (:class:`ContactRows` of the candidates and their
    :class:`RowGeometry` at X), all of them at once by their least-norm move, each node
    moving at most half the smallest radius (nearly parallel rows with different needs
    would ask for a long move; the next round sees the rest); ``X`` (N, 3) is moved in
    place. ``geometry``: the rows' (gaps, s, normals, t) at X if known.
    """
    if len(seg) == 0:
        return False
    if geometry is None:
        gap, sv, n, _, tv = S.segment_gaps(X, seg)
    else:
        gap, sv, n, tv = geometry
    bad = np.flatnonzero(gap <= trigger)
    if len(bad) == 0:
        return False
    if joint is None or len(bad) > JOINT_ROWS:
        normal = _out_of_plane(S, X, seg, bad, n[bad])
        push_segment_rows(S, X, seg, bad, sv[bad], normal, target - gap[bad], tv[bad])
        return True
    rows, geo = joint
    delta = rows.segment_correction(geo, bad, 1.01 * (target - gap[bad])).reshape(-1, 3)
    longest = float(np.sqrt(np.einsum("ij,ij->i", delta, delta).max()))
    cap = 0.5 * float(S.radii.min())
    X[rows.free] += delta * (min(1.0, cap / longest) if longest > 0 else 1.0)
    return True


def _out_of_plane(S: ChainSystem, X, seg: SegmentSet, rows, normal) -> np.ndarray:
    """The push directions (r, 3) of the violated segment rows ``rows`` (r,): their
    normals, except for a node of one fibre against a segment of another that cross in
    one plane with the normal in it (two straight lines that intersect exactly): there
    no push within the plane can part them, and the normal is tilted out of it, by the
    cross product of the two fibres' directions (the node goes one way, the segment the
    other)."""
    p = seg.p[rows]
    fibre = np.flatnonzero(p >= 0)
    if len(fibre) == 0:
        return normal
    a, q = seg.a[rows][fibre], p[fibre]
    t_seg = X[a + 1] - X[a]
    t_node = X[np.minimum(q + 1, S.n_nodes - 1)] - X[np.maximum(q - 1, 0)]
    b = np.cross(t_seg, t_node)
    size = np.sqrt(np.einsum("ij,ij->i", b, b))
    scale = np.sqrt(np.einsum("ij,ij->i", t_seg, t_seg) * np.einsum("ij,ij->i", t_node, t_node))
    b_hat = b / np.maximum(size, 1e-300)[:, None]
    n = normal[fibre]
    flat = (size > 0.1 * scale) & (np.abs(np.einsum("ij,ij->i", n, b_hat)) < 1e-9)
    if not flat.any():
        return normal
    out = normal.copy()
    tilted = n[flat] + 0.5 * b_hat[flat]
    out[fibre[flat]] = tilted / np.linalg.norm(tilted, axis=1)[:, None]
    return out


def push_segment_rows(S: ChainSystem, X, seg: SegmentSet, rows, s, normal, need,
                      t=None) -> None:  # fmt: skip
    """Open the segment rows ``rows`` (r,) of ``seg`` by ``need`` (r,), moving X in place.

    Each row moves its free nodes along its normal (r, 3) by the least-norm change that
    opens the linearised gap by ``need`` (times 1.01): node i of the row by w_i t n with
    t = need / sum w_i^2 over the free slots (w = (-(1 - t), 1 - s, s, -t), t the pair
    rows' parameter on the other segment (``t``, default 0), see
    :mod:`fibrewrap.contact.capsules`); a node in several rows takes the mean of their
    moves.
    """
    t = np.zeros(len(rows)) if t is None else t
    w = segment_weights(s, np.where(seg.pair[rows], t, 0.0))
    p = seg.p[rows]
    p1 = np.where(seg.pair[rows], p + 1, -1)
    nodes = np.stack((np.where(p >= 0, p, 0), seg.a[rows], seg.a[rows] + 1,
                      np.maximum(p1, 0)), axis=1)  # fmt: skip
    free = S.is_free[nodes]
    free[:, 0] &= p >= 0
    free[:, 3] &= p1 >= 0
    w = w * free
    wsum = np.einsum("ij,ij->i", w, w)
    ok = wsum > 0
    amount = np.where(ok, need * 1.01 / np.where(ok, wsum, 1.0), 0.0)
    move = (w * amount[:, None])[:, :, None] * normal[:, None, :]  # (r, 4, 3)
    count = np.bincount(nodes.ravel(), weights=free.ravel(), minlength=S.n_nodes)
    X += _scatter(nodes.ravel(), move.reshape(-1, 3), S.n_nodes) / np.maximum(count, 1.0)[:, None]


def _push(dirn, n, dist, need):
    """Displacements s * dirn (q, 3) that increase a centre distance by ``need`` (q,).

    The centre lies at x - dist * n; s solves |dist n + s dirn| = dist + need.
    """
    b = dist * np.einsum("ij,ij->i", n, dirn)
    target = dist + need
    s = -b + np.sqrt(np.maximum(b * b - (dist * dist - target * target), 0.0))
    return s[:, None] * dirn
