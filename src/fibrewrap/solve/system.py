"""The equilibrium problem of several fibres and obstacle spheres, shared by all back ends.

min_x E(x) = sum_springs l0 W(e)  subject to  g_j(x) >= 0 for the candidate contacts,

over the free nodes of all fibres (the end nodes are fixed and eliminated). The free nodes are
ordered by their position along the fibres, fibres interleaved side by side, so that springs and
contacts between neighbouring fibres couple nearby unknowns and the Newton matrix is banded.
"""

from __future__ import annotations

import copy
import hashlib

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import reverse_cuthill_mckee

from ..contact.candidates import candidates, fibre_clearance
from ..contact.capsules import COARSE_LINK, SegmentSet, fibre_segment_geometry, segment_geometry
from ..contact.pairs import ContactSet, ObstacleIndex, gaps_and_normals
from ..contact.search import (
    exempt_mask,
    shared_attachment_mask,
)
from ..contact.triangles import (
    node_mesh_gaps,
    segment_mesh_gaps,
)
from ..fibre.compiled import law_table, springs_kernel
from .linalg import SYM_DIAG, SYM_I, SYM_J

__all__ = ["ChainSystem"]


def _scatter(index, values, n: int) -> np.ndarray:
    """(n, 3) sums of the rows ``values`` (q, 3) by ``index`` (q,)."""
    out = np.empty((n, 3))
    for c in range(3):
        out[:, c] = np.bincount(index, weights=values[:, c], minlength=n)
    return out


@njit(cache=True)
def _stack_blocks(d, L, F, dF, l0, normal, dist, lam, sigma, out):  # pragma: no cover
    """:meth:`ChainSystem.newton_stack` without a mesh's curvature: each block c v v^T + b I
    as its upper triangle (xx, xy, xz, yy, yz, zz), springs then contact rows."""
    ns = L.shape[0]
    for s in range(ns + dist.shape[0]):
        if s < ns:
            b = F[s] / L[s]
            c = dF[s] / l0[s] - b
            v0, v1, v2 = d[s, 0] / L[s], d[s, 1] / L[s], d[s, 2] / L[s]
        else:
            r = s - ns
            curv = lam[r] / dist[r]
            c, b = sigma[r] + curv, -curv
            v0, v1, v2 = normal[r, 0], normal[r, 1], normal[r, 2]
        out[s, 0] = v0 * v0 * c + b
        out[s, 1] = v0 * v1 * c
        out[s, 2] = v0 * v2 * c
        out[s, 3] = v1 * v1 * c + b
        out[s, 4] = v1 * v2 * c
        out[s, 5] = v2 * v2 * c + b


@njit(cache=True)
def _free_gradient(d, L, F, s_in, s_out):  # pragma: no cover - compiled
    """(3 n_free,) the spring forces (F / L) d of each free node's spring in less the one
    out (see :meth:`ChainSystem.free_gradient`)."""
    out = np.empty(3 * s_in.shape[0])
    for i in range(s_in.shape[0]):
        a, b = s_in[i], s_out[i]
        fa, fb = F[a] / L[a], F[b] / L[b]
        for k in range(3):
            out[3 * i + k] = fa * d[a, k] - fb * d[b, k]
    return out


def _csr(rows, cols, vals, shape) -> csr_matrix:
    """A CSR matrix from (row, col, value) triplets without duplicates, sorted by row.

    Builds the index arrays with numpy (the COO conversion of ``scipy.sparse`` costs several
    times more for the few hundred entries here).
    """
    order = np.argsort(rows, kind="stable")
    indptr = np.concatenate(([0], np.cumsum(np.bincount(rows, minlength=shape[0]))))
    # 32-bit indices: scipy would check and downcast 64-bit ones (half the cost here)
    idx = np.int32 if max(shape) < 2**31 - 1 and len(rows) < 2**31 - 1 else np.int64
    return csr_matrix((vals[order], cols[order].astype(idx), indptr.astype(idx)), shape=shape)


def _perpendicular(t: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to the unit vector ``t`` (3,), the same every time."""
    e = np.eye(3)[np.argmin(np.abs(t))]
    p = e - (e @ t) * t
    return p / np.linalg.norm(p)


class ChainSystem:
    """Stacked nodes, springs and candidate contacts of fibres over obstacle spheres.

    Parameters
    ----------
    fibres : list of Fibre
    centers, radii : (M, 3), (M,) float
        Obstacle spheres (M may be 0).
    body : (M,) int
        Body id of each obstacle sphere.
    attachment_clearance : float or None
        Nodes closer than this to an attachment point (measured along the fibre at rest: node
        k of n is k l0 / (n - 1) from the origin) are exempt from contact with the body of that
        attachment; None: 2 r of the node.
    """

    def __init__(self, fibres, centers, radii, body, attachment_clearance=None, mesh=None):
        self.fibres = list(fibres)
        # contact = "mesh": the bone meshes (fibrewrap.contact.triangles.MeshContact); the
        # obstacle spheres then only find candidates
        self.mesh = mesh
        nf = len(self.fibres)
        sizes = np.array([f.n_spheres for f in self.fibres])
        self.offsets = np.concatenate(([0], np.cumsum(sizes)))
        N = self.n_nodes = int(self.offsets[-1])
        self.radii = np.concatenate([f.radii for f in self.fibres])
        self.fibre_of = np.repeat(np.arange(nf), sizes)
        self.local = np.arange(N) - self.offsets[self.fibre_of]
        self.is_free = (self.local > 0) & (self.local < sizes[self.fibre_of] - 1)
        self.centers, self.obst_radii, self.body = centers, radii, body

        # order free nodes by the parameter t = j / (n - 1) along their fibre, fibres interleaved
        t = self.local / (sizes[self.fibre_of] - 1)
        free = np.flatnonzero(self.is_free)
        self.free = free[np.lexsort((self.fibre_of[free], t[free]))]
        # the free nodes fibre by fibre, node by node (the order of a result's x)
        self.free0_sorted = free
        self.pos = np.full(N, -1, dtype=np.intp)
        self.pos[self.free] = np.arange(len(self.free))
        self.n_free = len(self.free)

        # springs: node a = i, node b = i + 1 within each fibre
        self.seg_a = np.flatnonzero(self.local < sizes[self.fibre_of] - 1)
        self.seg_b = self.seg_a + 1
        self.seg_l0 = np.repeat([f.rest_segment_length for f in self.fibres], sizes - 1)
        # (N,) by first node: the segments longer at rest than their end spheres' radii, which
        # take pair rows (fibrewrap.contact.capsules)
        self.coarse = np.zeros(N, bool)
        self.coarse[self.seg_a] = self.seg_l0 > COARSE_LINK * (
            self.radii[self.seg_a] + self.radii[self.seg_b]
        )
        self.seg_offsets = np.concatenate(([0], np.cumsum(sizes - 1)))
        # group fibres by material so that each law is evaluated once per call
        self.groups = []
        for f_idx, f in enumerate(self.fibres):
            sl = np.arange(self.seg_offsets[f_idx], self.seg_offsets[f_idx + 1])
            for g in self.groups:
                if g[0] == f.material:
                    g[1].append(sl)
                    break
            else:
                self.groups.append([f.material, [sl]])
        self.groups = [(m, np.concatenate(s)) for m, s in self.groups]
        # every spring's law for the compiled pass (None: a law without one, numpy per group)
        self._laws = law_table([f.material for f in self.fibres], sizes - 1)
        if len(self.groups) == 1:
            # one material: evaluate it on all springs at once, without gathering
            self.groups = [(self.groups[0][0], slice(None))]

        ends = np.stack([[f.origin, f.insertion] for f in self.fibres])  # (nf, 2, 3)
        self._t, self._ends = t[:, None], ends
        self._exemptions(attachment_clearance, sizes, ends)

        # scales: a nominal spring stiffness (N / length) and the mean radius
        k01 = np.array([float(m.stiffness(0.01)) for m, _ in self.groups])
        mat_of = [next(i for i, (m, _) in enumerate(self.groups) if m == f.material)
                  for f in self.fibres]  # fmt: skip
        self.k_ref = float(
            max(k01[g] / f.rest_segment_length for g, f in zip(mat_of, self.fibres, strict=True))
        )
        self.r_ref = float(self.radii.mean())
        # a nominal force (the linearised force at 1 % strain), N: the floor of the force scale
        self.f_ref = 0.01 * float(k01.max())
        self.index: ObstacleIndex | None = None
        # the start order, restored by with_obstacles (order_nodes changes free and pos)
        self._free0, self._pos0 = self.free.copy(), self.pos.copy()
        self._clearance_arg = attachment_clearance
        self._side = None  # each node's fibre's fixed side for the lift (see lift)
        self._grad_free = None  # the node order free_gradient's spring indices are for
        self._signature = None  # carry_signature, once computed
        self._shared = None  # its part the attachment points move (_shared_near_ends)

    def same_fibres(self, fibres, attachment_clearance=None) -> bool:
        """True when ``fibres`` are this system's Fibre objects, with the same clearance."""
        return (
            self._same_clearance(attachment_clearance)
            and len(fibres) == len(self.fibres)
            and all(f is g for f, g in zip(fibres, self.fibres, strict=True))
        )

    def _same_clearance(self, attachment_clearance) -> bool:
        """Whether ``attachment_clearance`` is the one this system was built with."""
        a, b = self._clearance_arg, attachment_clearance
        return (a is None and b is None) or (
            a is not None and b is not None and np.array_equal(np.asarray(a), np.asarray(b))
        )

    def same_topology(self, fibres, attachment_clearance=None) -> bool:
        """True when ``fibres`` differ from this system's fibres at most in their attachment
        points: the same sphere radii, materials, rest segment lengths and attachment bodies,
        with the same clearance (see :meth:`with_ends`)."""
        if len(fibres) != len(self.fibres) or not self._same_clearance(attachment_clearance):
            return False
        return all(
            f.n_spheres == g.n_spheres
            and np.array_equal(f.radii, g.radii)
            and f.material == g.material
            and f.rest_segment_length == g.rest_segment_length
            and f.origin_body == g.origin_body
            and f.insertion_body == g.insertion_body
            for f, g in zip(fibres, self.fibres, strict=True)
        )

    def with_ends(self, fibres, centers, radii, body, mesh=None) -> ChainSystem:
        """The same chains with the attachment points of ``fibres`` (of the same topology:
        :meth:`same_topology`) over other obstacles, as :meth:`with_obstacles`.

        A simulation's step moves the bodies and with them the attachment points; the
        springs, exemptions (measured along the fibre at rest) and scales stay as they are;
        the ends, the lift's sides (from the chords) and the carry signature (whether end
        spheres overlap) are the new fibres'.
        """
        S = self._over(centers, radii, body, mesh)
        S.fibres = list(fibres)
        S._ends = np.stack([[f.origin, f.insertion] for f in S.fibres])  # (nf, 2, 3)
        S.end_point = S._ends[S.fibre_of]
        S._side = None
        self._keep_signature(S)
        return S

    def _exemptions(self, attachment_clearance, sizes, ends) -> None:
        """The attachment exemptions: ``exempt_end`` (N, 2), ``exempt_any`` (N,), the ends'
        bodies ``end_body`` (N, 2) and points ``end_point`` (N, 2, 3), ``clear`` (N,).

        A node is exempt near an end by its distance from it along the fibre at rest (node
        k of n lies k l0 / (n - 1) from the origin): material, so a node keeps its exemption
        while the bones move (measured on the straight line between the ends, node 4 of
        the demo's fibre 0 lost it at step 55 as the line lengthened, and was kicked out of
        the tibia it had rested in).
        """
        N = self.n_nodes
        clear = 2.0 * self.radii if attachment_clearance is None else attachment_clearance
        clear = np.broadcast_to(np.asarray(clear, dtype=float), (N,))
        spacing = np.array([f.rest_segment_length for f in self.fibres])[self.fibre_of]
        last = sizes[self.fibre_of] - 1
        d_end = np.stack((self.local, last - self.local), axis=1) * spacing[:, None]  # (N, 2)
        self.exempt_end = d_end < clear[:, None]  # (N, 2)
        self.exempt_any = self.exempt_end.any(axis=1)
        end_body = np.array(
            [[-1 if f.origin_body is None else f.origin_body,
              -1 if f.insertion_body is None else f.insertion_body] for f in self.fibres]
        )  # fmt: skip
        self.end_body = end_body[self.fibre_of]  # (N, 2)
        self.end_point = ends[self.fibre_of]  # (N, 2, 3)
        self.end_radius = np.array([[f.radii[0], f.radii[-1]] for f in self.fibres])[self.fibre_of]
        self.clear = np.ascontiguousarray(clear)

    def carry_signature(self) -> str:
        """What a carried candidate set depends on besides positions: a digest of the fibre
        sizes, node and obstacle radii, obstacle bodies and the contact exemptions.

        Two systems with the same signature list the same pairs for the same nodes and
        obstacle centres, so the candidates of one serve the other while the positions stay
        within the clearances (:func:`fibrewrap.solve.ipm.carry_candidates`); the
        attachment points may differ (a quasi-static step moves them).
        """
        if self._signature is None:
            h = hashlib.blake2b(digest_size=16)
            near = np.flatnonzero(self.exempt_any)
            self._shared = self._shared_near_ends()
            for v in (
                self.offsets,
                self.radii,
                self.obst_radii,
                self.body,
                self.exempt_end,
                self.end_body,
                self.clear,
                near,
                self._shared,
                *(
                    ()
                    if self.mesh is None
                    else (self.mesh.faces, self.mesh.edges, self.mesh.face_body)
                ),  # fmt: skip
            ):
                h.update(np.ascontiguousarray(v).tobytes())
            self._signature = f"{self.n_nodes}:{len(self.obst_radii)}:{h.hexdigest()}"
        return self._signature

    def _shared_near_ends(self) -> np.ndarray:
        """(p,) bool: :meth:`_shared_attachment` of every pair of exempt nodes (the part of
        the carry signature that the attachment points move)."""
        near = np.flatnonzero(self.exempt_any)
        return self._shared_attachment(np.repeat(near, len(near)), np.tile(near, len(near)))

    def _keep_signature(self, S: ChainSystem) -> None:
        """Give ``S`` (this system with other attachment points and obstacle positions)
        this system's carry signature where its inputs are the same: the obstacle radii and
        bodies, the mesh's topology (the same arrays), and which end spheres overlap."""
        if self._signature is None or (S.mesh is None) != (self.mesh is None):
            return
        if S.mesh is not None and not all(
            getattr(S.mesh, k) is getattr(self.mesh, k) for k in ("faces", "edges", "face_body")
        ):  # fmt: skip
            return
        same = np.array_equal(S.obst_radii, self.obst_radii) and np.array_equal(S.body, self.body)
        if not same:
            return
        shared = S._shared_near_ends()
        if np.array_equal(shared, self._shared):
            S._signature, S._shared = self._signature, shared

    def with_obstacles(self, centers, radii, body, mesh=None) -> ChainSystem:
        """The same fibres over other obstacle spheres (M, 3), (M,), (M,) int, in the start order.

        Skips the fibre set-up of the constructor (a quasi-static sequence moves only the
        obstacles); the copy has no obstacle index and its own node order.
        """
        S = self._over(centers, radii, body, mesh)
        self._keep_signature(S)  # a quasi-static step's obstacles move, their radii do not
        return S

    def _over(self, centers, radii, body, mesh) -> ChainSystem:
        """A shallow copy over other obstacles, in the start order, without an obstacle index
        or a carry signature (:meth:`with_obstacles` and :meth:`with_ends` keep this one's
        where their inputs allow)."""
        S = copy.copy(self)
        S.centers, S.obst_radii, S.body, S.mesh = centers, radii, body, mesh
        S.free, S.pos = self._free0.copy(), self._pos0.copy()
        S.index = None
        S._signature = None
        return S

    @property
    def ends(self) -> np.ndarray:
        """(fibres, 2, 3) the attachment points (origin, insertion) of every fibre."""
        return self._ends

    def in_order(self, free, pos) -> ChainSystem:
        """A shallow copy of the system with its free nodes in the order ``free`` (n_free,)
        (``pos`` (N,) their positions in it): an earlier solve's band order, in which a
        carried candidate set's rows and matrix scatter are built."""
        S = copy.copy(self)
        S.free, S.pos = free, pos
        return S

    def order_nodes(self, cs: ContactSet) -> None:
        """Reorder the free nodes by reverse Cuthill-McKee on the springs and fibre pairs of ``cs``.

        Interleaving the fibres by position along them keeps the band narrow for fibres side
        by side, but crossing fibres touch at different positions along each; RCM (Cuthill &
        McKee 1969, via ``scipy.sparse.csgraph``) on the coupling graph of this candidate set
        keeps the band of the Newton matrix narrow in both cases. Sets ``free`` and ``pos``.
        """
        nb = cs.n_body
        seg = cs.seg
        sp = seg.p[seg.n_body :]
        sa = seg.a[seg.n_body :]
        # a pair row couples the other segment's second node too
        p1 = seg.other_end()
        sq, aq = p1[p1 >= 0], sa[p1 >= 0]
        pi = self.pos[np.concatenate((self.seg_a, cs.a[nb:], sp, sp, sq, sq))]
        pj = self.pos[np.concatenate((self.seg_b, cs.b[nb:], sa, sa + 1, aq, aq + 1))]
        keep = (pi >= 0) & (pj >= 0)
        n = self.n_free
        r, c = np.concatenate((pi[keep], pj[keep])), np.concatenate((pj[keep], pi[keep]))
        perm = reverse_cuthill_mckee(_csr(r, c, np.ones(len(r)), (n, n)), symmetric_mode=True)
        # new arrays, never written in place: a previous result's candidate state keeps the
        # order its rows and matrix scatter were built for (a warm start may reuse it again)
        self.free = self.free[perm]
        pos = self.pos.copy()
        pos[self.free] = np.arange(n)
        self.pos = pos

    # -- geometry of the nodes ------------------------------------------------------------
    def straight(self) -> np.ndarray:
        """(N, 3) all nodes on the straight lines between the ends, evenly spaced."""
        ends = self._ends[self.fibre_of]
        return (1.0 - self._t) * ends[:, 0] + self._t * ends[:, 1]

    def set_free(self, X: np.ndarray, xf: np.ndarray) -> np.ndarray:
        """A copy of X (N, 3) with the free nodes replaced by ``xf`` (n_free, 3), band order."""
        Y = X.copy()
        Y[self.free] = xf
        return Y

    # -- energy ----------------------------------------------------------------------------
    def spring_geometry(self, X):
        """Segment vectors d (S, 3), lengths L (S,) and strains e (S,) at the nodes X (N, 3)."""
        # differences of consecutive nodes, less those that join two fibres
        # (take: a row gather several times faster than fancy indexing)
        d = (X[1:] - X[:-1]).take(self.seg_a, axis=0)
        L = np.sqrt(np.einsum("ij,ij->i", d, d))
        return d, L, L / self.seg_l0 - 1.0

    def springs(self, X):
        """Segment vectors d (S, 3), lengths L, strains e, forces F and stiffnesses dF (S,)."""
        if self._laws is not None:
            return springs_kernel(X, self.seg_a, self.seg_l0, *self._laws)[:5]
        d, L, e = self.spring_geometry(X)
        if len(self.groups) == 1:
            F, dF = self.groups[0][0].force_stiffness(e)
            return d, L, e, F, dF
        F = np.empty_like(e)
        dF = np.empty_like(e)
        for mat, s in self.groups:
            F[s], dF[s] = mat.force_stiffness(e[s])
        return d, L, e, F, dF

    def springs_energy(self, X):
        """``springs(X)`` and the total elastic energy (N * length unit) in one evaluation
        (one compiled pass where every law has one: :mod:`fibrewrap.fibre.compiled`)."""
        if self._laws is not None:
            d, L, e, F, dF, W = springs_kernel(X, self.seg_a, self.seg_l0, *self._laws)
            return (d, L, e, F, dF), float(W @ self.seg_l0)
        d, L, e = self.spring_geometry(X)
        if len(self.groups) == 1:
            F, dF, W = self.groups[0][0].evaluate(e)
            return (d, L, e, F, dF), float(W @ self.seg_l0)
        F, dF, W = np.empty_like(e), np.empty_like(e), np.empty_like(e)
        for mat, s in self.groups:
            F[s], dF[s], W[s] = mat.evaluate(e[s])
        return (d, L, e, F, dF), float(W @ self.seg_l0)

    def energy(self, X) -> float:
        """Total elastic energy, N * length unit."""
        d = X[self.seg_b] - X[self.seg_a]
        return self.strain_energy(np.sqrt(np.einsum("ij,ij->i", d, d)) / self.seg_l0 - 1.0)

    def strain_energy(self, e) -> float:
        """Total elastic energy for the spring strains ``e`` (S,), N * length unit."""
        if len(self.groups) == 1:
            return float(np.sum(self.groups[0][0].energy(e, self.seg_l0)))
        return float(sum(np.sum(m.energy(e[s], self.seg_l0[s])) for m, s in self.groups))

    def energy_gradient(self, X, sp=None) -> np.ndarray:
        """(N, 3) gradient of the energy at every node (fixed ones included), N."""
        d, L, _, F, _ = self.springs(X) if sp is None else sp
        f = (F / L)[:, None] * d
        G = np.zeros((self.n_nodes, 3))
        # each node is the b end of at most one spring and the a end of at most one
        G[self.seg_b] += f
        G[self.seg_a] -= f
        return G

    def node_springs(self):
        """The springs into and out of each free node, band order: two (n_free,) int arrays.

        A free node is the b end of one spring and the a end of the next.
        """
        if self._grad_free is not self.free:
            # spring j joins global nodes j + i and j + i + 1 of fibre i
            s_in = self.free - self.fibre_of[self.free] - 1
            self._grad_springs, self._grad_free = (s_in, s_in + 1), self.free
        return self._grad_springs

    def free_gradient(self, sp) -> np.ndarray:
        """The gradient at the free nodes, band order, flattened (3 n_free,), N.

        The same values as ``energy_gradient(X, sp)[free].ravel()``: a free node is the b end
        of one spring and the a end of the next, so no scatter is needed.
        """
        d, L, _, F, _ = sp
        s_in, s_out = self.node_springs()
        return _free_gradient(np.ascontiguousarray(d), L, F, s_in, s_out)

    # -- contacts --------------------------------------------------------------------------
    @property
    def n_key(self) -> int:
        """The obstacle count of the candidate keys (:mod:`fibrewrap.contact.keys`): the
        obstacle spheres, or with a mesh its triangles and its vertices and edges."""
        if self.mesh is None:
            return len(self.centers)
        return max(len(self.mesh.faces), self.mesh.n_features)

    @property
    def n_bodies(self) -> int:
        """The number of bodies the obstacles belong to (ids 0 ... n_bodies - 1)."""
        ids = [self.body] if self.mesh is None else [self.body, self.mesh.vertex_body]
        return max((int(b.max()) + 1 for b in ids if len(b)), default=0)

    def contact_point_bodies(self) -> np.ndarray:
        """(M,) the body of each of :meth:`contact_points`."""
        return self.body if self.mesh is None else self.mesh.vertex_body

    def contact_point_radii(self) -> np.ndarray:
        """(M,) the radius each of :meth:`contact_points` adds to a gap (0 for mesh vertices)."""
        return self.obst_radii if self.mesh is None else np.zeros(len(self.mesh.vertices))

    def contact_points(self) -> np.ndarray:
        """(M, 3) what the constraints' obstacles move with: the obstacle centres, or the
        mesh's vertices (a carried candidate set's clearance drops by their largest move)."""
        return self.centers if self.mesh is None else self.mesh.vertices

    def obstacle_points(self, k) -> np.ndarray:
        """(q, 3) the centres of obstacle spheres ``k`` (zeros with a mesh: body rows are
        triangles, segment body rows vertices or edges, see
        :class:`~fibrewrap.contact.rows.ContactRows`)."""
        if self.mesh is not None:
            return np.zeros((len(k), 3))
        return np.ascontiguousarray(self.centers.take(k, axis=0).reshape(-1, 3), dtype=float)

    def obstacle_radii(self, k) -> np.ndarray:
        """(q,) the radii of obstacle spheres ``k`` (0 for mesh features)."""
        return np.zeros(len(k)) if self.mesh is not None else self.obst_radii[k]

    def row_body(self, k, segment: bool = False) -> np.ndarray:
        """(q,) the body of the obstacles ``k`` of node rows (spheres, or with a mesh its
        triangles) or of segment rows (spheres, or mesh vertices then edges)."""
        return self.body_table(segment)[k]

    def body_table(self, segment: bool = False) -> np.ndarray:
        """The body of every obstacle a node row (``segment`` False) or a segment row can
        name: the obstacle spheres' bodies, or with a mesh its triangles' (node rows) or its
        vertices' then edges' (segment rows)."""
        mesh = self.mesh
        if mesh is None:
            return self.body
        return mesh.feature_body if segment else mesh.face_body

    def gaps(self, X, cs: ContactSet):
        """Gaps (m,), unit normals (m, 3) and centre distances (m,) of the candidates (with
        a mesh, the body rows' distances to their triangles)."""
        if self.mesh is None:
            return gaps_and_normals(X, self.radii, cs, self.centers, self.obst_radii)
        nb = cs.n_body
        fib = ContactSet(cs.a[nb:], cs.b[nb:], cs.k[nb:], cs.key[nb:], 0)
        g, n, d = gaps_and_normals(X, self.radii, fib, self.centers, self.obst_radii)
        gb, nb_, db = node_mesh_gaps(X, self.radii, cs.a[:nb], cs.k[:nb], self.mesh)
        return np.concatenate((gb, g)), np.concatenate((nb_, n)), np.concatenate((db, d))

    def segment_rsum(self, seg: SegmentSet) -> np.ndarray:
        """(q,) r_seg + rho of the segment rows ``seg``: the segment's smaller end radius
        plus the obstacle's radius, the other fibre's node's, or the smaller end radius of
        the other segment (pair rows)."""
        snb = seg.n_body
        r_seg = np.minimum(self.radii[seg.a], self.radii[seg.a + 1])
        p, p1 = seg.p[snb:], seg.other_end()
        rho = np.where(p1 >= 0, np.minimum(self.radii[p], self.radii[np.maximum(p1, 0)]),
                       self.radii[p])  # fmt: skip
        return r_seg + np.concatenate((self.obstacle_radii(seg.k[:snb]), rho))

    def segment_gaps(self, X, seg: SegmentSet):
        """Gaps (q,), closest-point parameters s (q,), normals (q, 3) (from the point, or the
        other segment's closest point, to the segment), distances (q,) and the pair rows'
        parameters t on the other segment (q,) (0 elsewhere) of the segment rows ``seg`` at
        X (N, 3)."""
        snb = seg.n_body
        rsum = self.segment_rsum(seg)
        sf, tf, nf, df = fibre_segment_geometry(X, seg.a[snb:], seg.p[snb:], seg.other_end())
        if self.mesh is not None:
            # vertex and edge rows, then the fibre rows
            r_seg = np.minimum(self.radii[seg.a], self.radii[seg.a + 1])
            gb, sb, nb_, db = segment_mesh_gaps(X, r_seg[:snb], seg.a[:snb], seg.k[:snb],
                                                self.mesh)  # fmt: skip
            return (np.concatenate((gb, df - rsum[snb:])), np.concatenate((sb, sf)),
                    np.concatenate((nb_, nf)), np.concatenate((db, df)),
                    np.concatenate((np.zeros(snb), tf)))  # fmt: skip
        a = seg.a[:snb]
        s, n, d, _ = segment_geometry(self.centers.take(seg.k[:snb], axis=0), X.take(a, axis=0),
                                      X.take(a + 1, axis=0))  # fmt: skip
        d, s = np.concatenate((d, df)), np.concatenate((s, sf))
        return d - rsum, s, np.concatenate((n, nf)), d, np.concatenate((np.zeros(snb), tf))

    def all_gaps(self, X, cs: ContactSet) -> np.ndarray:
        """(n_rows,) gaps of the node rows and then the segment rows of ``cs`` at X."""
        if self.mesh is None:
            g = gaps_and_normals(X, self.radii, cs, self.centers, self.obst_radii, normals=False)
        else:
            g = self.gaps(X, cs)[0]
        if len(cs.seg) == 0:
            return g
        return np.concatenate((g, self.segment_gaps(X, cs.seg)[0]))

    def build_index(self, X, pad: float, reach: float):
        """(Re)build the obstacle index for nodes staying within ``pad`` of X's bounding box.

        The index tolerates obstacle moves of up to two fibre radii (see ``reuse_index``).
        """
        lo, hi = X.min(axis=0) - pad, X.max(axis=0) + pad
        drift = 2.0 * float(self.radii.max())
        self.index = ObstacleIndex(self.centers, self.obst_radii, lo, hi, reach, drift)

    def reuse_index(self, index: ObstacleIndex | None) -> None:
        """Search with the obstacle index of a previous solve if the obstacles moved little.

        ``index`` (e.g. ``EquilibriumResult.obstacle_index`` of the previous quasi-static
        step) must have been built over the same obstacle spheres, in the same order; it is
        used while no obstacle moved more than its drift limit since it was built.
        """
        if index is not None and index.update(self.centers, self.obst_radii):
            self.index = index

    def candidates(self, X, margin: float, shell: float | None = None) -> ContactSet:
        """All constraints with gap < ``margin`` at X, searched out to ``shell``, and the
        clearances of the rest: :func:`fibrewrap.contact.candidates.candidates`."""
        return candidates(self, X, margin, shell)

    def fibre_clearance(self, X, cs: ContactSet, margin: float, shell: float):
        """The fibre pairs of a carried set searched again at X:
        :func:`fibrewrap.contact.candidates.fibre_clearance`."""
        return fibre_clearance(self, X, cs, margin, shell)

    def exempt_from(self, nodes, k, segment: bool = False, spheres: bool = False) -> np.ndarray:
        """(q,) bool: node ``nodes[i]`` is exempt from the body of obstacle ``k[i]`` (of a
        node row, or of a segment row: see :meth:`row_body`; ``spheres``: k are obstacle
        spheres whatever the contact model)."""
        table = self.body if spheres else self.body_table(segment)
        return exempt_mask(np.asarray(nodes, np.intp), np.asarray(k, np.intp), table,
                           self.exempt_any, self.exempt_end, self.end_body)  # fmt: skip

    def _shared_attachment(self, pa, pb) -> np.ndarray:
        """Pairs of nodes both next to attachment points whose end spheres overlap."""
        return shared_attachment_mask(np.asarray(pa, np.intp), np.asarray(pb, np.intp),
                                      self.exempt_any, self.exempt_end, self.end_point,
                                      self.end_radius)  # fmt: skip

    @staticmethod
    def subset(cs: ContactSet, mask) -> ContactSet:
        """The rows of ``cs`` where ``mask`` (n_rows,) is True."""
        return cs.subset(mask)

    def newton_stack(self, sp, normal, dist, lam, sigma, spring_factor=1.0,
                     curvature=None) -> np.ndarray:  # fmt: skip
        """The spring blocks K (S, 6) and contact blocks W (m, 6) stacked, (S + m, 6).

        K = (F'/l0 - F/L) u u^T + (F/L) I and W = (sigma + lam / dist) n n^T - (lam / dist) I,
        both of the form c v v^T + b I, computed together.
        ``curvature`` (a mesh solve, :attr:`RowGeometry.curvature`): each row's factor kappa
        (m,) and edge tangent t (m, 3): W = sigma n n^T - lam kappa (I - n n^T - t t^T) / dist.
        Springs contribute K at both their nodes and -K between them; a contact W at node a
        (and a free node b) and -W between a and b (:func:`.assembly.newton_scatter` puts
        them there).
        """
        d, L, _, F, dF = sp
        if curvature is None and spring_factor == 1.0:
            # the common case in one compiled pass (the same numbers as below)
            out = np.empty((len(L) + len(dist), 6))
            _stack_blocks(np.ascontiguousarray(d), L, F, dF, self.seg_l0,
                          np.ascontiguousarray(normal), np.ascontiguousarray(dist),
                          np.ascontiguousarray(lam), np.ascontiguousarray(sigma), out)  # fmt: skip
            return out
        b = F / L
        c = dF / self.seg_l0 - b
        if spring_factor != 1.0:
            c, b = c * spring_factor, b * spring_factor
        curv = lam / dist
        if curvature is not None:
            kappa, tan = curvature
            curv = kappa * curv
        # every block is c v v^T + b I, v the unit spring direction u or the contact normal n
        v = np.concatenate((d / L[:, None], normal))
        c = np.concatenate((c, sigma + curv))
        b = np.concatenate((b, -curv))
        out = v[:, SYM_I]
        out *= v[:, SYM_J]
        out *= c[:, None]
        for k in SYM_DIAG:
            out[:, k] += b
        if curvature is not None:
            # + lam kappa t t^T / dist: an edge is not curved along itself
            out[len(L) :] += curv[:, None] * tan[:, SYM_I] * tan[:, SYM_J]
        return out

    # -- a feasible start -------------------------------------------------------------------

    def lift_sides(self) -> np.ndarray:
        """(N, 3) each node's fibre's fixed side for the lift: a unit vector perpendicular to
        the fibre's chord (:func:`fibrewrap.solve.lifting.lift`), computed once."""
        if self._side is None:
            chords = np.stack([f.insertion - f.origin for f in self.fibres])
            chords /= np.linalg.norm(chords, axis=1)[:, None]
            self._side = np.stack([_perpendicular(c) for c in chords])[self.fibre_of]
        return self._side
