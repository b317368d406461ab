"""The result of an equilibrium solve and its certificate (penetration, KKT residual, contacts)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..contact.pairs import Contacts
from ..contact.rows import ContactRows
from .scales import force_scales
from .system import ChainSystem, _scatter

__all__ = ["EquilibriumResult", "make_result"]


@dataclass(frozen=True)
class EquilibriumResult:
    """Equilibrium of fibres over obstacles, in the style of ``scipy.optimize.OptimizeResult``.

    Attributes
    ----------
    nodes : list of (n_i, 3) float
        Node positions of each fibre, length unit.
    x : (3 * n_free,) float
        The free coordinates (fibre by fibre, node by node, x y z), flattened.
    energy : float
        Total elastic energy, N * length unit (also ``fun``).
    iterations : int
        Newton iterations (also ``nit``); for ``slsqp`` / ``ipopt`` the back end's iterations.
    cycles : int
        Candidate-contact refreshes (``ipm``) or outer re-solves with an enlarged contact set.
    converged : bool
        The stopping test was met (also ``success``).
    status : int
        0 converged, 1 iteration limit, 2 failure (see ``message``).
    message : str
    lengths, strains, tensions : list of (n_i - 1,) float
        Per fibre, per spring: length (length unit), strain, force (N; 0 when slack and
        tension-only).
    max_penetration : float
        The largest violation (>= 0, length unit) of any sphere constraint at the solution,
        from a fresh search over all obstacles and fibre pairs.
    kkt_residual : float
        max over free-node coordinates of |grad E - J^T lam|, N (unscaled; the stopping test
        divides it by the force scale max(largest spring force, 1 % strain force)).
    contacts : Contacts
        One row per active contact (see :class:`fibrewrap.contact.Contacts`).
    end_forces : list of (2, 3) float
        Force each fibre exerts on its origin body (row 0, at the origin point) and on its
        insertion body (row 1), N, world frame: the end springs' tension plus contact forces
        on the end spheres.
    method : str
        The back end: ``ipm``, ``slsqp`` or ``ipopt``.
    max_link_ratio : float
        The largest |x_{i+1} - x_i| / (r_i + r_{i+1}) over all segments (for information: a
        ratio above 1 leaves gaps between the spheres, which the segment rows cover).
    pierced : int
        Segments whose axis enters an obstacle sphere, a sphere of another fibre or the
        capsule of another fibre's segment (attachment exemptions applied); 0 at every
        converged result.
    min_curvature : float
        The smallest eigenvalue of the Hessian of the Lagrangian on the tangent space of the
        strongly active constraints, N / length unit (the second-order test; >= 0 up to
        round-off at a minimum, negative at a saddle; NaN where it was not computed).
    inertia_retries : int
        Factorisations of the Newton matrix that failed (not positive definite) before an
        added delta I made it so (``ipm``; 0 for the other methods): a measure of how far
        from convex the iterates were.
    obstacle_index : ObstacleIndex or None
        The obstacle search structure of this solve; a warm-started solve
        (``solve_equilibrium(..., warm=this)``) reuses it while the obstacles moved little.
    system : ChainSystem or None
        The fibres' stacked arrays of this solve; a warm-started solve of the same Fibre
        objects reuses them (:meth:`ChainSystem.with_obstacles`).
    candidates : CandidateState or None
        The final candidate contacts of an ``ipm`` solve; a warm-started solve of the same
        fibres starts from them while the obstacles moved little
        (:func:`fibrewrap.solve.ipm.carry_candidates`).
    """

    nodes: list
    x: np.ndarray
    energy: float
    iterations: int
    cycles: int
    converged: bool
    status: int
    message: str
    lengths: list
    strains: list
    tensions: list
    max_penetration: float
    kkt_residual: float
    contacts: Contacts
    end_forces: list
    method: str = "ipm"
    max_link_ratio: float = float("nan")
    pierced: int = 0
    min_curvature: float = float("nan")
    inertia_retries: int = 0
    obstacle_index: object = field(default=None, repr=False, compare=False)
    system: object = field(default=None, repr=False, compare=False)
    candidates: object = field(default=None, repr=False, compare=False)

    @property
    def fun(self) -> float:
        """The energy, N * length unit."""
        return self.energy

    @property
    def nit(self) -> int:
        """The number of iterations."""
        return self.iterations

    @property
    def success(self) -> bool:
        """Same as ``converged``."""
        return self.converged


def contact_forces(S: ChainSystem, X, cs, lam, geo=None) -> np.ndarray:
    """(N, 3) force of the contact rows on every node, fixed ones included: sum lam grad g, N.

    ``geo``: the :class:`~fibrewrap.solve.system.RowGeometry` of ``cs`` at X (computed here
    when None).
    """
    if geo is None:
        geo = ContactRows(S, cs).gaps(X)[1]
    nb, m = cs.n_body, len(cs)
    f = lam[:m, None] * geo.normal[:m]
    idx = [cs.a, cs.b[nb:]]
    val = [f, -f[nb:]]
    seg = cs.seg
    if len(seg):
        snb = seg.n_body
        fs = lam[m:, None] * geo.normal[m:]
        w = geo.w
        # a point row's fourth slot has weight 0 (its index is a stand-in)
        p1 = np.maximum(seg.other_end(), 0)
        idx += [seg.p[snb:], seg.a, seg.a + 1, p1]
        val += [w[snb:, 0, None] * fs[snb:], w[:, 1, None] * fs, w[:, 2, None] * fs,
                w[snb:, 3, None] * fs[snb:]]  # fmt: skip
    return _scatter(np.concatenate(idx), np.concatenate(val), S.n_nodes)


def make_result(S: ChainSystem, X, cs, lam, *, iterations, cycles, converged, status, message,
                method, complete=False, springs=None, gaps=None,
                energy=None, candidates=None, kkt=None, min_curvature=float("nan"),
                tol=None, inertia_retries=0) -> EquilibriumResult:  # fmt: skip
    """Collect per-fibre quantities and the certificate at the nodes ``X`` (N, 3).

    ``complete``: ``cs`` is known to hold every pair that could penetrate at X (the
    interior-point method's refresh rule guarantees it), so the penetration check uses it;
    otherwise a fresh search over all obstacles and fibre pairs is made. ``springs``
    (``S.springs(X)``), ``gaps`` (gaps (n_rows,) and the RowGeometry of ``cs`` at X),
    ``energy`` (``S.energy(X)``) and ``kkt`` (max |grad E - J^T lam| over the free
    coordinates, N) are computed here unless the caller already has them.
    ``min_curvature``: the second-order test's smallest eigenvalue (N / length unit).
    The number of pierced segments comes from ``cs`` when it is ``complete``, else from
    :func:`pierced_segments`. ``tol``: with ``converged``, the certificate is checked here
    too: a result is converged only when no segment is pierced and nothing penetrates (to
    tol times the mean radius, at least 1e-8 of it: what IPOPT leaves).
    """
    sp = S.springs(X) if springs is None else springs
    d, L, e, F, _ = sp
    rows = getattr(candidates, "rows", None)  # the rows of cs, in S's order, if the solve has them
    if rows is None or rows.m + rows.q != len(lam):
        rows = ContactRows(S, cs)
    gap, geo = rows.gaps(X) if gaps is None or gaps[1] is None else gaps
    Fc = contact_forces(S, X, cs, lam, geo)
    max_pen, kkt, n_pierced, link = _certificate(S, X, cs, sp, gap, geo, Fc, complete, kkt)
    node_scale, row_scale = force_scales(S, sp, rows, geo, lam)
    if converged and tol is not None:
        if n_pierced or max_pen > max(tol, 1e-8) * S.r_ref:
            converged, status = False, 2
            message = (f"certificate failed: {n_pierced} pierced segments, max penetration "
                       f"{max_pen:.3g}")  # fmt: skip

    # per fibre: nodes, and per spring length, strain and tension (copies, split by fibre)
    def split(v, offsets):
        v = v.copy()
        return [v[i:j] for i, j in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True)]

    lengths, strains, tensions = (split(v, S.seg_offsets) for v in (L, e, F))
    return EquilibriumResult(
        nodes=split(X, S.offsets),
        x=X[S.free0_sorted].ravel(),
        energy=S.energy(X) if energy is None else float(energy),
        iterations=int(iterations),
        cycles=int(cycles),
        converged=bool(converged),
        status=int(status),
        message=message,
        lengths=lengths,
        strains=strains,
        tensions=tensions,
        max_penetration=max_pen,
        kkt_residual=kkt,
        # reported where a row matters to any node it touches: a slack fibre pressed by a
        # taut one balances against forces far below the taut fibre's scale
        contacts=_active_contacts(S, cs, lam, gap, geo, rows.weakest_scales(node_scale), tol),
        end_forces=_end_forces(S, sp, Fc),
        method=method,
        max_link_ratio=link,
        pierced=int(n_pierced),
        min_curvature=float(min_curvature),
        inertia_retries=int(inertia_retries),
        obstacle_index=S.index,
        system=S,
        candidates=candidates,
    )


def _certificate(S: ChainSystem, X, cs, sp, gap, geo, Fc, complete: bool, kkt):
    """(max penetration, KKT residual (N), pierced segments, max link ratio) at X.

    1: the largest violation of any constraint (node and segment rows), from the listed rows
    when they are ``complete``, else from a fresh search; 2: stationarity of the Lagrangian
    at the free nodes, max |grad E - J^T lam| (``kkt`` if the caller has it); 3: continuity,
    the segments whose axis enters a sphere (listed rows or :func:`pierced_segments`); and
    the largest segment length over the sum of its spheres' radii.
    """
    g_all = gap if complete else S.all_gaps(X, S.candidates(X, 0.0))
    max_pen = float(max(0.0, -g_all.min())) if g_all.size else 0.0
    if kkt is None:
        R = (S.energy_gradient(X, sp) - Fc)[S.free]
        kkt = float(np.abs(R).max()) if R.size else 0.0
    if complete:
        m = len(cs)
        seg = cs.seg
        rho = _pierce_radii(S, seg)
        # the axis inside a sphere; with a mesh, also a segment through one of its triangles
        # (no distance row sees that: see fibrewrap.contact.triangles)
        through = _through_mesh(S, X) if S.mesh is not None else np.zeros(0, np.intp)
        through = np.concatenate((through, _crossing_segments(S, X)))
        n_pierced = int(len(np.unique(np.concatenate((seg.a[geo.dist[m:] < rho], through)))))
    else:
        n_pierced = pierced_segments(S, X)
    L = sp[1]
    r_link = S.radii[S.seg_a] + S.radii[S.seg_b]
    link = float(np.max(L / r_link)) if len(L) else 0.0
    return max_pen, kkt, n_pierced, link


def _active_contacts(S: ChainSystem, cs, lam, gap, geo, row_scale, tol=None) -> Contacts:
    """The contacts among the rows of ``cs``: a multiplier above noise, or touching.

    Noise is the stationarity tolerance ``tol`` (default 1e-8, at most 1e-6) times the row's
    force scale ``row_scale`` (n_rows,), N: the smallest scale of its free nodes
    (:meth:`ContactRows.weakest_scales`); a row with a larger force is reported, so that the
    reported forces balance the springs of each node to the tolerance the solve met (at 1e-6
    of the largest tension, three weak rows left out of the demo's mesh step 1 unbalanced its
    bone forces by 3e-6 of it; by the largest scale of a row's nodes, a slack fibre pressed by
    a taut one was left 2e-5 of its own forces out of balance).
    Node rows: node a against an obstacle or node b; segment rows: segment (a, a + 1) at
    parameter s against an obstacle or the node p of another fibre (as node b), or, a pair
    row, against the segment (p, p + 1) of another fibre at its parameter t (``segment_t``).
    """
    noise = 1e-8 if tol is None else min(float(tol), 1e-6)
    act = (lam > noise * row_scale) | (gap < 1e-6 * S.r_ref)
    m = len(cs)
    seg = cs.seg
    act_n, act_s = act[:m], act[m:]
    fib = S.fibre_of
    a = np.concatenate((cs.a[act_n], seg.a[act_s]))
    b = np.concatenate((cs.b[act_n], seg.p[act_s]))
    k = np.concatenate((cs.k[act_n], seg.k[act_s]))
    t = np.concatenate((np.zeros(int(act_n.sum())), geo.s[act_s]))
    # pair rows: the parameter on the other fibre's segment (from node b); -1 elsewhere
    t_other = np.concatenate((np.full(int(act_n.sum()), -1.0),
                              np.where(seg.pair[act_s], geo.t[act_s], -1.0)))  # fmt: skip
    # normals from the obstacle (or b) to the fibre of a (a segment row's point is b)
    normal = np.concatenate((geo.normal[:m][act_n], geo.normal[m:][act_s]))
    body = np.full(len(k), -1, dtype=np.intp)
    n_node = int(act_n.sum())
    node_body = (k >= 0) & (np.arange(len(k)) < n_node)
    body[node_body] = S.row_body(k[node_body])
    body[(k >= 0) & ~node_body] = S.row_body(k[(k >= 0) & ~node_body], segment=True)
    return Contacts(
        kind=np.where(k >= 0, 1, 0),
        fibre_a=fib[a],
        node_a=S.local[a],
        fibre_b=np.where(b >= 0, fib[np.maximum(b, 0)], -1),
        node_b=np.where(b >= 0, S.local[np.maximum(b, 0)], -1),
        obstacle=k,
        body=body,
        gap=gap[act],
        force=np.maximum(lam[act], 0.0),
        normal=normal,
        segment_s=t,
        segment_t=t_other,
        segment=np.arange(len(a)) >= int(act_n.sum()),
    )


def _end_forces(S: ChainSystem, sp, Fc) -> list:
    """Per fibre, (2, 3) the forces on its origin and insertion, N: the first and last spring
    pull their attachment towards the fibre, plus the contact forces on the fixed end
    spheres, which their bodies take."""
    d, L, _, F, _ = sp
    first, last = S.seg_offsets[:-1], S.seg_offsets[1:] - 1
    ends = np.stack(((F[first] / L[first])[:, None] * d.take(first, axis=0),
                     (-F[last] / L[last])[:, None] * d.take(last, axis=0)), axis=1)  # fmt: skip
    ends[:, 0] += Fc[S.offsets[:-1]]
    ends[:, 1] += Fc[S.offsets[1:] - 1]
    return list(ends)


def pierced_segments(S: ChainSystem, X) -> int:
    """Number of segments whose axis enters an obstacle sphere, a sphere of another fibre or
    the capsule of another fibre's segment.

    A fresh search at the nodes X (N, 3), independent of any candidate set: the segment rows
    with a negative capsule gap, kept where the axis itself is inside (distance below the
    obstacle's or the other node's radius), and :func:`_crossing_segments`. The attachment
    exemptions apply.
    """
    cs = S.candidates(X, 0.0)
    seg = cs.seg
    # segments of two fibres passing through each other between their nodes
    through = _crossing_segments(S, X)
    if S.mesh is not None:
        # a segment through a triangle (with a mesh, the axis inside the bone)
        through = np.concatenate((through, _through_mesh(S, X)))
    if len(seg) == 0:
        return int(len(np.unique(through)))
    dist = S.segment_gaps(X, seg)[3]
    rho = _pierce_radii(S, seg)
    return int(len(np.unique(np.concatenate((seg.a[dist < rho], through)))))


def _pierce_radii(S: ChainSystem, seg) -> np.ndarray:
    """(q,) the radius that a segment row's axis must not come within: the obstacle's, the
    other fibre's node's, or for a pair row the other segment's smaller end radius."""
    r_seg = np.minimum(S.radii[seg.a], S.radii[seg.a + 1])
    return S.segment_rsum(seg) - r_seg


def _crossing_segments(S: ChainSystem, X) -> np.ndarray:
    """The first nodes of the segments whose axis enters the capsule of another fibre's
    segment (the two axes closer than the larger of their radii): fibres passing through
    each other between their nodes. No constraint row keeps segments of two fibres apart
    (node-segment rows keep every node off the other fibre's axis), so this is checked
    here; fibres whose end spheres overlap are exempt from each other near those ends."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    from ..contact.triangles import crossing_pairs  # noqa: PLC0415

    sa = S.seg_a
    if len(S.fibres) < 2 or len(sa) < 2:
        return np.zeros(0, np.intp)
    P, Q = X[sa], X[sa + 1]
    r = np.maximum(S.radii[sa], S.radii[sa + 1])
    # midpoints and half lengths
    m, h = 0.5 * (P + Q), 0.5 * np.sqrt(np.einsum("ij,ij->i", Q - P, Q - P))
    pairs = cKDTree(m).query_pairs(2.0 * float(h.max()) + float(r.max()), output_type="ndarray")
    # the exact test of every pair found, compiled (crossing_pairs)
    return crossing_pairs(pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp),
                          np.asarray(sa, np.intp), P, Q, m, h, r, S.fibre_of, S.exempt_any,
                          S.exempt_end, S.end_point, S.end_radius)  # fmt: skip


def _through_mesh(S: ChainSystem, X) -> np.ndarray:
    """The first nodes of the segments (inner and end ones) that pass through a triangle of
    ``S.mesh`` (the triangles the obstacle spheres near each segment meet), attachment
    exemptions applied."""
    from ..contact.triangles import expand_pairs, segments_cross  # noqa: PLC0415

    mesh = S.mesh
    sa = S.seg_a
    mid = 0.5 * (X[sa] + X[sa + 1])
    half = 0.5 * float(np.linalg.norm(X[sa + 1] - X[sa], axis=1).max())
    if S.index is None or not S.index.covers(X):
        S.build_index(X, pad=4.0 * float(S.radii.max()), reach=half)
    j, k = S.index.near(mid, half)
    j, f = expand_pairs(j, k, mesh.leaf_faces, len(mesh.faces))
    a = sa[j]
    keep = ~(S.exempt_from(a, f) | S.exempt_from(a + 1, f))
    a, f = a[keep], f[keep]
    hit = segments_cross(X[a], X[a + 1], np.ascontiguousarray(mesh.vertices[mesh.faces[f]]))
    return a[hit]
