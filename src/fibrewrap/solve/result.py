"""The result of an equilibrium solve and its certificate (penetration, KKT residual, contacts)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..contact.pairs import Contacts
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


def make_result(S: ChainSystem, X, cs, lam, *, iterations, cycles, converged, status, message,
                method, complete=False, springs=None, gaps=None,
                energy=None, candidates=None, kkt=None) -> EquilibriumResult:  # fmt: skip
    """Collect per-fibre quantities and the certificate at the nodes ``X`` (N, 3).

    ``complete``: ``cs`` is known to hold every pair that could penetrate at X (the
    interior-point method's refresh rule guarantees it), so the penetration check uses it;
    otherwise a fresh search over all obstacles and fibre pairs is made. ``springs``
    (``S.springs(X)``), ``gaps`` (gaps (m,) and unit normals (m, 3) of ``cs`` at X) and
    ``energy`` (``S.energy(X)``) and ``kkt`` (max |grad E - J^T lam| over the free
    coordinates, N) are computed here unless the caller already has them.
    """
    sp = S.springs(X) if springs is None else springs
    d, L, e, F, _ = sp
    gap, normal = S.gaps(X, cs)[:2] if gaps is None else gaps
    # certificate 1: the largest violation of any constraint
    g_all = gap if complete else S.gaps(X, S.candidates(X, 0.0))[0]
    max_pen = float(max(0.0, -g_all.min())) if g_all.size else 0.0
    # certificate 2: stationarity of the Lagrangian at the free nodes, grad E - J^T lam
    if kkt is None:
        G = S.energy_gradient(X, sp)
        # J^T lam: +lam n on node a, -lam n on node b (fixed nodes dropped below)
        nb = cs.n_body
        f = lam[:, None] * normal
        F_c = _scatter(np.concatenate((cs.a, cs.b[nb:])), np.concatenate((f, -f[nb:])),
                       S.n_nodes)  # fmt: skip
        R = (G - F_c)[S.free]
        kkt = float(np.abs(R).max()) if R.size else 0.0

    # active contacts: a multiplier above noise, or touching
    f_scale = max(float(np.abs(F).max()), S.f_ref)
    act = (lam > 1e-6 * f_scale) | (gap < 1e-6 * S.r_ref)
    a, b, k = cs.a[act], cs.b[act], cs.k[act]
    fib = S.fibre_of
    body = np.full(len(k), -1, dtype=np.intp)
    body[k >= 0] = S.body[k[k >= 0]]
    contacts = Contacts(
        kind=np.where(k >= 0, 1, 0),
        fibre_a=fib[a],
        node_a=S.local[a],
        fibre_b=np.where(b >= 0, fib[np.maximum(b, 0)], -1),
        node_b=np.where(b >= 0, S.local[np.maximum(b, 0)], -1),
        obstacle=k,
        body=body,
        gap=gap[act],
        force=np.maximum(lam[act], 0.0),
        normal=normal.compress(act, axis=0),
    )

    # the ends: the first and last spring pull their attachment towards the fibre, (nf, 2, 3)
    first, last = S.seg_offsets[:-1], S.seg_offsets[1:] - 1
    ends = np.stack(((F[first] / L[first])[:, None] * d.take(first, axis=0),
                     (-F[last] / L[last])[:, None] * d.take(last, axis=0)), axis=1)  # fmt: skip
    # contact forces on fixed end spheres (b of a fibre pair) go to their bodies
    nb = cs.n_body
    fixed_b = np.flatnonzero(~S.is_free[cs.b[nb:]]) + nb
    if len(fixed_b):
        node = cs.b[fixed_b]
        fib = S.fibre_of[node]
        which = (node == S.offsets[1:][fib] - 1).astype(int)  # 0 origin, 1 insertion
        np.add.at(ends, (fib, which), -lam[fixed_b, None] * normal[fixed_b])
    ends = list(ends)

    # per fibre: nodes, and per spring length, strain and tension (copies, split by fibre)
    def split(v, offsets):
        v = v.copy()
        return [v[i:j] for i, j in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True)]

    nodes = split(X, S.offsets)
    lengths, strains, tensions = (split(v, S.seg_offsets) for v in (L, e, F))
    x = X[S.free0_sorted].ravel()
    return EquilibriumResult(
        nodes=nodes,
        x=x,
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
        contacts=contacts,
        end_forces=ends,
        method=method,
        obstacle_index=S.index,
        system=S,
        candidates=candidates,
    )
