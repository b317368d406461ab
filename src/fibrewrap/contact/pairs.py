"""Candidate contact pairs (fibre-body and fibre-fibre) and their gaps, normals and Jacobian rows.

A constraint j keeps node a (a fibre sphere, radius r_a) outside either an obstacle sphere k
(centre c_k, radius R_k) or another fibre's sphere b:

    g_j = |x_a - p_j| - (r_a + rho_j) >= 0,   p_j = c_k or x_b,   rho_j = R_k or r_b,

with unit normal n_j = (x_a - p_j) / |x_a - p_j| (from the obstacle or b to a), gradient
+n_j at x_a, -n_j at x_b, and Hessian (I - n_j n_j^T) / |x_a - p_j| ([[+, -], [-, +]] for a pair).
Candidates are the pairs whose gap is below a margin: fibre-body pairs found with a box
hierarchy over the obstacles (:class:`ObstacleIndex`), fibre-fibre ones with a
``scipy.spatial.cKDTree`` over the nodes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .broad import build_bvh, near_pairs
from .capsules import SegmentSet
from .keys import SEG_KEY_OFFSET, body_keys, pair_keys

__all__ = ["Contacts", "ContactSet", "ObstacleIndex", "gaps_and_normals"]

# each free node may move this fraction of its clearance (ContactSet.clearance: the smallest
# gap of its pairs outside the candidate set) from where the set was found: below one half,
# since both nodes of a pair may move, so no unlisted pair can close before the next search
MOVE_FRACTION = 0.45


@dataclass(frozen=True)
class Contacts:
    """Active contacts at a solution, one row each (multiplier > 0 or gap ~ 0).

    Attributes
    ----------
    kind : (k,) int
        0 fibre-fibre, 1 fibre-body.
    fibre_a, node_a : (k,) int
        Fibre index and node index (within the fibre) of sphere a.
    fibre_b, node_b : (k,) int
        The same for sphere b; -1 for a body contact.
    obstacle : (k,) int
        Index into the solver's obstacle spheres; -1 for fibre-fibre.
    body : (k,) int
        Body id of the obstacle; -1 for fibre-fibre.
    gap : (k,) float
        Clearance |x_a - p| - (r_a + rho), length unit.
    force : (k,) float
        Contact force magnitude (the multiplier), N, >= 0.
    normal : (k, 3) float
        Unit normal from b (or the obstacle centre) to a. The force on sphere a is
        ``+force * normal``; on b (or the body) it is ``-force * normal``.
    segment_s : (k,) float
        0 for a node contact; for a contact of the segment from node a to node a + 1 (a
        capsule contact), the parameter s in [0, 1] of the touching point
        (1 - s) x_a + s x_{a+1}: the force on the fibre is shared (1 - s), s by the two nodes.
    segment : (k,) bool
        True for a capsule contact (the segment from node a), False for a node contact.
    segment_t : (k,) float or None
        For a contact of two fibres' segments (a pair row: the segment from node a against
        the segment from node b to node b + 1 of fibre b), the parameter t in [0, 1] of the
        touching point (1 - t) y_b + t y_{b+1} on fibre b; -1 for every other contact (None:
        a solution saved before pair rows existed).
    """

    kind: np.ndarray
    fibre_a: np.ndarray
    node_a: np.ndarray
    fibre_b: np.ndarray
    node_b: np.ndarray
    obstacle: np.ndarray
    body: np.ndarray
    gap: np.ndarray
    force: np.ndarray
    normal: np.ndarray
    segment_s: np.ndarray
    segment: np.ndarray
    segment_t: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.kind)


@dataclass(frozen=True)
class ContactSet:
    """Candidate constraints over the stacked nodes of all fibres.

    ``a`` (m,) global node index of sphere a; ``b`` (m,) global node of sphere b or -1;
    ``k`` (m,) obstacle index or -1. Body rows come first, then fibre-fibre rows.
    ``key`` (m,) int64 identifies a pair across refreshes (sorted ascending).
    ``clearance`` (N,) float or None: a lower bound, per node, on the gap of every pair with
    that node that is *not* listed (from the search that built the set): while each node
    moves less than half its clearance, no unlisted pair can close.
    ``body_clearance`` (N, bodies) float or None: the same bound for the pairs with each
    body's obstacles (its minimum over bodies is in ``clearance``), so that a carried set
    can be moved with the bodies (:func:`fibrewrap.solve.ipm.carry_candidates`).
    ``seg``: the candidate segment rows (:class:`~fibrewrap.contact.capsules.SegmentSet`),
    which keep obstacles and other fibres' nodes off the fibre between its nodes; their
    rows follow the node rows in every stacked array (gaps, multipliers). ``len`` counts the
    node rows only; :attr:`n_rows` counts both.
    """

    a: np.ndarray
    b: np.ndarray
    k: np.ndarray
    key: np.ndarray
    n_body: int
    clearance: np.ndarray | None = None
    seg: SegmentSet = field(default_factory=SegmentSet.empty)
    body_clearance: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.a)

    @property
    def n_rows(self) -> int:
        """Node rows and segment rows together."""
        return len(self.a) + len(self.seg)

    @property
    def keys(self) -> np.ndarray:
        """(n_rows,) int64 keys of the node rows, then of the segment rows (offset apart)."""
        return np.concatenate((self.key, SEG_KEY_OFFSET + self.seg.key))

    @staticmethod
    def build(a_body, k_body, a_pair, b_pair, n_nodes: int, n_obstacles: int,
              clearance=None, seg: SegmentSet | None = None,
              body_clearance=None) -> ContactSet:  # fmt: skip
        """Stack body rows (node, obstacle) and fibre rows (node a, node b), each sorted by key."""
        # fibre-fibre keys lie above every body key (fibrewrap.contact.keys)
        kb = body_keys(a_body, k_body, n_obstacles)
        kf = pair_keys(a_pair, b_pair, n_nodes, n_obstacles)
        ob, of = np.argsort(kb), np.argsort(kf)
        return ContactSet(
            a=np.concatenate([a_body[ob], a_pair[of]]).astype(np.intp),
            b=np.concatenate([np.full(len(ob), -1), b_pair[of]]).astype(np.intp),
            k=np.concatenate([k_body[ob], np.full(len(of), -1)]).astype(np.intp),
            key=np.concatenate([kb[ob], kf[of]]),
            n_body=len(ob),
            clearance=clearance,
            seg=SegmentSet.empty() if seg is None else seg,
            body_clearance=body_clearance,
        )

    def union(self, other: ContactSet) -> ContactSet:
        """The rows of ``self`` and ``other`` together, without duplicates."""
        key, idx = np.unique(np.concatenate([self.key, other.key]), return_index=True)
        a = np.concatenate([self.a, other.a])[idx]
        b = np.concatenate([self.b, other.b])[idx]
        k = np.concatenate([self.k, other.k])[idx]
        body = k >= 0
        order = np.concatenate((np.flatnonzero(body), np.flatnonzero(~body)))
        return ContactSet(a[order], b[order], k[order], key[order], int(body.sum()),
                          seg=self.seg.union(other.seg))  # fmt: skip

    def subset(self, mask) -> ContactSet:
        """The rows where ``mask`` (n_rows,) is True (node rows, then segment rows)."""
        m = len(self.a)
        node = np.asarray(mask[:m], bool)
        nb = int(node[: self.n_body].sum())
        return ContactSet(self.a[node], self.b[node], self.k[node], self.key[node], nb,
                          seg=self.seg.subset(mask[m:]))  # fmt: skip


def gaps_and_normals(X, radii, cs: ContactSet, centers, obst_radii, normals: bool = True):
    """Gaps, unit normals and centre distances of the candidate constraints.

    Parameters
    ----------
    X : (N, 3) float
        All nodes of all fibres.
    radii : (N,) float
        Their sphere radii.
    cs : ContactSet
    centers, obst_radii : (M, 3), (M,) float
        Obstacle spheres.
    normals : bool
        False: return the gaps only.

    Returns
    -------
    gap : (m,) float
    normal : (m, 3) float
    dist : (m,) float
        |x_a - p_j|.
    """
    nb = cs.n_body
    # the other point p_j and radius rho_j of each row: obstacle centre or the other node
    p = np.empty((len(cs), 3))
    rho = np.empty(len(cs))
    p[:nb] = centers.take(cs.k[:nb], axis=0)
    rho[:nb] = obst_radii[cs.k[:nb]]
    p[nb:] = X.take(cs.b[nb:], axis=0)
    rho[nb:] = radii[cs.b[nb:]]
    d = X.take(cs.a, axis=0) - p
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    if not normals:
        return dist - radii[cs.a] - rho
    # a coincident pair has no normal; any unit vector will do (the lift step avoids it)
    safe = np.where(dist > 0, dist, 1.0)
    normal = d / safe[:, None]
    normal[dist == 0] = (1.0, 0.0, 0.0)
    return dist - radii[cs.a] - rho, normal, dist


class ObstacleIndex:
    """A box hierarchy over the obstacle spheres, prefiltered to a box around the fibres.

    The hierarchy (:mod:`fibrewrap.contact.broad`) answers "every sphere within
    ``R_k + reach`` of each point" in one compiled pass, with each sphere's own radius
    (sphere-tree leaves range from a tenth of a millimetre to centimetres).

    Parameters
    ----------
    centers, radii : (M, 3), (M,) float
        All obstacle spheres.
    lo, hi : (3,) float
        The box the fibre nodes are expected to stay in; obstacles whose sphere does not
        reach into it (grown by ``reach``) are left out. :meth:`covers` says when nodes have
        left it and the index must be rebuilt.
    reach : float
        The largest surface distance a query will ask for.
    drift_limit : float
        How far the obstacles may move after the index is built (rigid bodies between
        quasi-static steps) before it must be rebuilt: the filter and every search are grown
        by the drift, measured by :meth:`update`, and gaps are then computed from the
        current centres. Default 0.
    """

    def __init__(self, centers, radii, lo, hi, reach: float, drift_limit: float = 0.0):
        self.lo, self.hi, self.reach = np.asarray(lo), np.asarray(hi), float(reach)
        self.drift_limit, self.drift = float(drift_limit), 0.0
        self.n_obstacles = len(centers)
        # keep obstacles whose sphere reaches into the box grown by the query reach
        grow = reach + drift_limit + radii[:, None]
        near = np.all(centers >= self.lo - grow, axis=1) & np.all(centers <= self.hi + grow, axis=1)
        self.index = np.flatnonzero(near)
        self.built = centers[self.index]  # the centres the trees hold
        self.current = self.built  # the indexed centres at the last update
        # the spheres left out, as built: one that moves in must invalidate the index
        self._out = np.flatnonzero(~near)
        self._out_built = centers[self._out]
        self._out_radii = radii[self._out].copy()
        self.radii = radii[self.index].copy()
        self.bvh = build_bvh(self.built, self.radii)

    def update(self, centers, radii) -> bool:
        """Measure how far the obstacles moved since the build; False if it is no longer valid.

        ``centers``, ``radii`` (M, 3), (M,) are the current obstacle spheres, in the order of
        the build. The index stays valid while no sphere changed its radius and none moved
        more than ``drift_limit``: neither an indexed one nor one the box filter left out (a
        sphere moving in from outside the box would otherwise never be found).
        """
        if len(centers) != self.n_obstacles or not np.array_equal(radii[self.index], self.radii):
            return False
        # the spheres left out at the build must still be out: none may have moved more
        # than the drift limit either (the filter's margin), nor grown
        if len(self._out):
            d = centers.take(self._out, axis=0) - self._out_built
            if (float(np.einsum("ij,ij->i", d, d).max()) > self.drift_limit**2
                    or not np.array_equal(radii[self._out], self._out_radii)):  # fmt: skip
                return False
        self.current = centers.take(self.index, axis=0)
        d = self.current - self.built
        self.drift = float(np.sqrt(np.einsum("ij,ij->i", d, d).max())) if len(d) else 0.0
        return self.drift <= self.drift_limit

    def covers(self, points) -> bool:
        """True when all ``points`` (n, 3) lie inside the box the index was filtered for."""
        return bool(np.all(points >= self.lo) and np.all(points <= self.hi))

    def near(self, points, reach: float):
        """Pairs (point i of ``points`` (n, 3), obstacle k) with centre distance <= R_k + ``reach``.

        Searched among the centres of the build, grown by how far they moved since (the
        drift), so that pairs up to twice the drift farther may be included. Returns two
        (q,) int arrays.
        """
        i, j = near_pairs(self.bvh, points, reach + self.drift)
        return i, self.index[j]
