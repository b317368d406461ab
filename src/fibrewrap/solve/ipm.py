"""A feasible primal-dual interior-point Newton method for the sphere-chain equilibrium.

The barrier problem (Nocedal & Wright, Numerical Optimization, 2nd ed., ch. 19)

    min_x  phi_mu(x) = E(x) - mu * sum_j log g_j(x)

is solved by Newton steps on the perturbed KKT conditions

    grad E(x) - J(x)^T lam = 0,    lam_j g_j(x) = mu,

eliminating d lam: (H_L + J^T Sigma J + rho I + delta I) dx = -(grad E - mu J^T g^-1),
d lam = mu / g - lam - Sigma J dx with Sigma = diag(lam / g) and H_L the Hessian of the
Lagrangian (springs, minus the multipliers times the contact curvature). The gaps are kept
positive at every iterate (the slack of N&W is the gap itself): the step length is cut by the
fraction-to-boundary rule on the actual gaps and on lam, and backtracked on phi_mu (Armijo).
mu is set each iteration by Mehrotra's probing: an affine-scaling predictor (mu = 0) with the same
factorisation gives mu_aff, and mu = mean(lam g) * (mu_aff / mean(lam g))^3 (Mehrotra 1992;
Nocedal, Waechter & Waltz 2009, "Adaptive barrier update strategies"); the corrector also takes
the predictor's second-order term dg_aff dlam_aff into the complementarity target. A matrix
that is not positive definite is corrected by delta I, and the multipliers are kept within a
factor of the central path, as in Waechter & Biegler (2006), Math. Program. 106, 25-57,
sec. 3.1, eq. 16.

Specific to fibres: the rows are node rows (sphere-sphere) and segment rows (a segment's
distance to an obstacle centre or to another fibre's node, :mod:`fibrewrap.contact.capsules`);
segment rows are not convex, so each trial point of the line search is corrected back to the
gaps the Newton step planned (:func:`_correct_segments`) before it is judged. The unknowns
are ordered by reverse Cuthill-McKee on the springs and fibre couplings so the matrix is
banded (banded Cholesky); each node moves at most 0.45 of its clearance (the smallest gap of
its pairs outside the candidate set; below one half, since both sides of a pair may move)
from where the set was found, so no fibre can pass through an obstacle between iterates;
candidate contacts are refreshed inside the loop when a fresh set, or a wider search shell
(for a long slide), would allow a much longer step (a refresh is a "cycle"), and a warm
step of the same fibres starts from the previous step's set (:func:`carry_candidates`); rho is a
proximal-point term (Rockafellar 1976) centred at the current iterate, larger on nodes whose
springs are all slack, so a slack tension-only fibre stays near its start shape. rho only
damps the step: it does not change the stationary points.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from ..contact.pairs import ContactSet, ObstacleIndex
from .linalg import BlockScatter
from .second_order import FAR_WEIGHT
from .system import ChainSystem, ContactRows

__all__ = [
    "interior_point",
    "IPMState",
    "CandidateState",
    "carry_candidates",
    "candidate_margin",
    "candidate_shell",
]

_TAU_MIN = 0.99  # fraction to the boundary
_KAPPA_SIGMA = 1e10  # multipliers stay within [mu/(k g), k mu/g]
_ARMIJO = 1e-4
_MAX_CORRECTED = 200  # rows a second-order correction restores at most (else: backtrack)
_CONTACT_GAP = 1e-3  # rows with a gap below this times the mean radius count as contacts
# mean complementarity below this times its floor, and stationarity below 1000 tol (the end
# game): no predictor step
_ENDGAME = 10.0
_MARGIN_COLD, _MARGIN_WARM = 1.2, 0.5  # candidate margins, in units of the largest radius
_SHELL_COLD, _SHELL_WARM = 4.0, 0.75  # search reach for the move budgets, same unit
_SHELL_CAP = 8.0  # the reach may grow up to this for long steps, same unit
# a grown shell covers the step: each node may move 0.45 of its clearance, so 1 / 0.45
_SHELL_GROWTH = 2.3
_MARGIN_GROWTH, _MARGIN_CAP = 1.5, 4.0  # the margin grows by this a wider refresh, up to this


@dataclass(frozen=True)
class CandidateState:
    """A candidate set and what the Newton iteration builds from it, for the next solve.

    A quasi-static step moves the obstacles a little; while the candidate set of the last
    step still holds (see :func:`carry_candidates`), the next solve starts from it instead
    of searching again, and keeps its node order, Jacobian pattern and matrix scatter.

    Attributes
    ----------
    cs : ContactSet
        Candidates, with the clearance (N,) valid for the obstacles at ``centers``.
    X_ref : (N, 3) float
        The nodes the candidates were searched at.
    free, pos : (n_free,), (N,) int
        The node order ``rows`` and ``scatter`` are for.
    rows : ContactRows
    scatter : BlockScatter
    index : ObstacleIndex
        The obstacle index of the search.
    centers : (k, 3) float
        The centres of the indexed obstacles (``index.index``) the clearance holds for.
    margin : float
        The candidate margin of the search, length unit.
    lam : (m,) float
        The final multipliers of the rows of ``cs`` (N).
    """

    cs: ContactSet
    X_ref: np.ndarray
    free: np.ndarray
    pos: np.ndarray
    rows: ContactRows
    scatter: BlockScatter
    index: ObstacleIndex
    centers: np.ndarray
    margin: float
    lam: np.ndarray


def carry_candidates(S: ChainSystem, state: CandidateState | None,
                     margin: float) -> CandidateState | None:  # fmt: skip
    """The candidates of a previous solve of the same fibres, for the obstacles of ``S`` now.

    Valid while ``S`` searches with the same obstacle index (so every obstacle that could
    come near was indexed, with the same radius): the clearance of every node drops by the
    largest move of an indexed obstacle since, which keeps it a lower bound on the gap of
    every unlisted pair. Returns None when the state cannot be carried, or when it was
    searched with a wider ``margin`` than this solve's (a cold start's many candidates would
    slow every iteration); a node whose clearance is used up makes the lift or the Newton
    loop search again.
    """
    if state is None or S.index is None or state.index is not S.index or state.margin > margin:
        return None
    now = S.index.current  # the indexed centres now (ObstacleIndex.update)
    if now.shape != state.centers.shape:
        return None
    d = now - state.centers
    drift = float(np.sqrt(np.einsum("ij,ij->i", d, d).max())) if len(d) else 0.0
    cs = copy.copy(state.cs)
    object.__setattr__(cs, "clearance", state.cs.clearance - drift)
    return CandidateState(cs, state.X_ref, state.free, state.pos, state.rows.moved(S),
                          state.scatter, state.index, now, state.margin, state.lam)  # fmt: skip


@dataclass
class IPMState:
    """The final iterate of :func:`interior_point`."""

    X: np.ndarray
    cs: object
    lam: np.ndarray
    iterations: int
    cycles: int
    converged: bool
    status: int
    message: str
    mu: float
    springs: tuple = None  # S.springs(X)
    gaps: tuple = None  # gaps (m,) and unit normals (m, 3) of ``cs`` at X
    energy: float = None  # S.energy(X)
    candidates: CandidateState = None  # the final candidates, for a warm-started next solve
    kkt: float = None  # max |grad E - J^T lam| at X (N), when the loop ended on its test


def _carry(old_key, old_lam, new_key, default):
    """Multipliers for the new candidate keys: the old value where the key was listed before."""
    lam = default.copy()
    if len(old_key) and len(new_key):
        i = np.searchsorted(old_key, new_key)
        i = np.minimum(i, len(old_key) - 1)
        hit = old_key[i] == new_key
        lam[hit] = old_lam[i[hit]]
    return lam


def interior_point(
    system: ChainSystem,
    X0: np.ndarray,
    cs0=None,
    X_ref0=None,
    tol: float = 1e-8,
    max_iterations: int = 200,
    warm: bool = False,
    lam0=None,
    carried: CandidateState | None = None,
    gaps0=None,
) -> IPMState:
    """Run the interior-point Newton method from the feasible nodes ``X0`` (N, 3).

    Parameters
    ----------
    system : ChainSystem
    X0 : (N, 3) float
        Start, all gaps > 0 (see :meth:`ChainSystem.lift`).
    cs0 : ContactSet, optional
        All candidates with gap < :func:`candidate_margin` (S, warm) at ``X_ref0`` (default
        X0), searched out to :func:`candidate_shell` (its ``clearance`` set); each node of X0
        is less than 0.45 of its clearance away from ``X_ref0``. Note: the free nodes of
        ``system`` are reordered (:meth:`ChainSystem.order_nodes`).
    tol : float
        Stop when the stationarity residual / force scale, and the complementarity
        max(lam g) / (force scale * mean radius), are both <= tol.
    max_iterations : int
    warm : bool
        The start is a previous solution: the barrier parameter starts from the
        estimated complementarity instead of a cold value.
    lam0 : tuple ((q,) int64, (q,) float), optional
        Initial multipliers by candidate key (sorted), e.g. the contact forces of a previous
        solution; rows not listed start on the central path.
    carried : CandidateState, optional
        The candidates of a previous solve (:func:`carry_candidates`), used instead of
        ``cs0`` and ``X_ref0`` together with their node order, rows and matrix scatter; its
        final multipliers are the initial ones (``lam0`` is not needed).
    gaps0 : tuple ((m,), (m, 3), (m,)), optional
        Gaps, normals and distances of ``carried.cs`` at ``X0``, if already computed.
    """
    S = system
    X = X0.copy()
    margin = candidate_margin(S, warm)  # candidates: gap below this
    shell = candidate_shell(S, warm)  # the search reach that sets each node's move budget
    shell_cap = _SHELL_CAP * float(S.radii.max())  # how far it may grow for a long step
    margin_cap = _MARGIN_CAP * float(S.radii.max())

    if carried is not None:
        # the previous step's candidates, node order, rows and matrix scatter
        cs, X_ref = carried.cs, carried.X_ref
        S.free, S.pos = carried.free, carried.pos
        rows, st = carried.rows, carried.scatter
        cycles = 0
    else:
        cs = S.candidates(X, margin, shell) if cs0 is None else cs0
        # a narrow band for this candidate set (after each refresh too)
        S.order_nodes(cs)
        rows, st = ContactRows(S, cs), S.newton_scatter(cs)
        cycles = 1
        X_ref = X.copy() if cs0 is None or X_ref0 is None else X_ref0
    free = S.free
    free3 = (3 * free[:, None] + np.arange(3)).ravel()
    rho_taut = np.full(S.n_free, 1e-8 * S.k_ref)  # the proximal term of a taut node
    # each free node may move 0.45 of its clearance away from X_ref: no unlisted pair can close
    budget, fresh, moved, room = _budgets(cs, free, X, X_ref, margin)
    sp, energy = S.springs_energy(X)
    G = S.free_gradient(sp)
    gap, geo = rows.gaps(X) if gaps0 is None or carried is None else gaps0
    log_sum = float(np.sum(np.log(gap)))
    f_scale = max(float(np.abs(sp[3]).max()), S.f_ref)
    c_scale = f_scale * S.r_ref

    # initial multipliers: the spring force at node a along each normal, given to the node's
    # nearest contacts (weights 1 / gap^2); mu from a tenth of their median complementarity
    # (warm) or a hundredth of the scale (cold)
    if carried is not None or lam0 is not None:
        # the previous solution's contact forces, where the pair is still a candidate
        if carried is not None:
            known = carried.lam
        else:
            known = _carry(lam0[0], lam0[1], cs.keys, np.full(cs.n_rows, -1.0))
        real = known > 1e-3 * f_scale
        lam_est = np.where(real, known, 0.0)
    else:
        # node rows only; segment rows start on the central path
        m = rows.m
        normal = geo.normal[:m]
        proj = np.maximum(np.einsum("ij,ij->i", G.reshape(-1, 3)[rows.a_pos], normal), 0.0)
        w = 1.0 / (gap[:m] + 1e-6 * S.r_ref) ** 2
        wsum = np.bincount(rows.a_pos, weights=w, minlength=S.n_free)
        lam_est = np.zeros(len(gap))
        lam_est[:m] = proj * w / wsum[rows.a_pos]
        real = lam_est > 1e-3 * f_scale
    # the median, as the middle of the sorted values (np.median costs several times more)
    c_real = np.sort(lam_est[real] * gap[real])
    n_real = len(c_real)
    mu = 0.5 * float(c_real[(n_real - 1) // 2] + c_real[n_real // 2]) if n_real else 0.0
    if warm:
        # a warm start is near the solution: a tenth of that saves about one iteration in 8
        mu *= 0.1
    mu = min(max(mu, 0.1 * tol * c_scale if warm else 1e-2 * c_scale), 0.1 * c_scale)
    # the other rows start on the central path, lam = mu / g, at most the force scale
    lam = np.where(real, lam_est, np.minimum(mu / gap, f_scale))

    delta_last, kkt = 0.0, None
    status, message, converged = 1, "maximum number of iterations reached", False
    it = 0
    for it in range(max_iterations + 1):  # noqa: B007 - the count is reported
        f_scale = max(float(np.abs(sp[3]).max()), S.f_ref)
        c_scale = f_scale * S.r_ref
        # the barrier's floor: lam = mu / g must fall below the stopping test on every row
        # that is not a contact (a slack fibre near an obstacle has nothing to balance the
        # barrier's push), so the floor shrinks with the smallest such gap
        far = gap[gap > _CONTACT_GAP * S.r_ref]
        near = min(1.0, float(far.min()) / S.r_ref) if far.size else 1.0
        mu_min = 0.1 * tol * c_scale * max(near, _CONTACT_GAP)
        # residuals of the KKT conditions
        r_d = G - rows.jt(geo, lam)
        err_d = float(np.abs(r_d).max()) / f_scale if r_d.size else 0.0
        comp = lam * gap
        err_0 = max(err_d, float(comp.max()) / c_scale if comp.size else 0.0)
        if err_0 <= tol:
            status, message, converged = 0, "converged", True
            kkt = err_d * f_scale  # max |grad E - J^T lam| at the final iterate, N
            break
        if it == max_iterations:
            kkt = err_d * f_scale
            break

        for attempt in range(2):
            # the Newton matrix: springs + barrier and contact curvature + proximal term
            sigma = lam / gap
            m = rows.m
            B = S.newton_stack(sp, geo.normal[:m], geo.dist[:m], lam[:m], sigma[:m])
            # segment rows far from contact (weights below 1e-10 of the nominal stiffness)
            # are left out of the matrix: an inexact Newton matrix, exact residuals
            slot = (rows.slot_blocks(geo, lam[m:], sigma[m:], FAR_WEIGHT * S.k_ref)
                    if rows.q else None)  # fmt: skip
            # nodes whose springs are all slack get a stronger proximal term: the trace of a
            # spring block is F'/l0 + 2 F / L, summed over the node's two springs
            tr = sp[4] / S.seg_l0 + 2.0 * sp[3] / sp[1]
            if tr.min() >= 1e-3 * S.k_ref:
                rho = rho_taut  # no node can be slack
            else:
                s_in, s_out = S.node_springs()
                stiff = tr.take(s_in) + tr.take(s_out)
                rho = np.where(stiff < 1e-3 * S.k_ref, 1e-2 * S.k_ref, 0.0) + rho_taut
            # inertia correction: add delta I until the matrix is positive definite (each try
            # factors a fresh assembly in place)
            delta = 0.0
            for attempt_pd in range(40):
                M = st.assemble(B, rho, slot)
                if M.factor(delta, overwrite=True):
                    break
                if delta == 0.0:
                    # relative to the spring stiffness (the barrier terms can be far larger)
                    scale = S.k_ref
                    delta = 1e-4 * scale if delta_last == 0 else max(1e-20 * scale, delta_last / 3)
                else:
                    # faster after ten tries: a badly stretched start has entries far above the
                    # nominal stiffness
                    delta *= 8.0 if attempt_pd < 10 else 1e4
            else:
                status, message = 2, "the Newton matrix could not be made positive definite"
                break
            if delta > 0:
                delta_last = delta

            # means as sums / count (what np.mean computes, with less overhead)
            mu_avg = float(np.add.reduce(comp)) / len(comp) if comp.size else 0.0
            if mu_avg <= _ENDGAME * mu_min and err_d <= 1e3 * tol:
                # the end game: complementarity is down at its floor and the iterate nearly
                # stationary (a set that changes needs the corrector); the predictor would
                # only return mu_min
                mu = mu_min
                target = np.full_like(gap, mu)
                grad_phi = G - rows.jt(geo, mu / gap)
                dx = M.solve(-grad_phi)
            else:
                # predictor (mu = 0): how far can the affine step go? sigma = (mu_aff / mu)^3
                dxa = M.solve(-G)
                Jdx = rows.jdx(geo, dxa)
                dla = -lam - sigma * Jdx
                aa = min(_max_step(gap, Jdx, 1.0), _max_step(lam, dla, 1.0))
                if comp.size:
                    mu_aff = float(np.add.reduce((gap + aa * Jdx) * (lam + aa * dla))) / len(comp)
                    mu = mu_avg * min(1.0, (mu_aff / max(mu_avg, 1e-300)) ** 3)
                mu = min(max(mu_min, mu), 0.1 * c_scale)
                # Mehrotra's corrector: the second-order term of the complementarity,
                # dg_aff dlam_aff
                target = mu - Jdx * dla
                rhs = rows.jt(geo, target / gap) - G
                dx = M.solve(rhs)
                grad_phi = G - rows.jt(geo, mu / gap)
            slope = float(grad_phi @ dx)
            if slope >= 0.0:
                # not a descent direction for phi_mu: the plain barrier step
                target = np.full_like(gap, mu)
                rhs = -grad_phi
                dx = M.solve(rhs)
                slope = float(grad_phi @ dx)
            # the move budget: no node leaves the region where the candidate set is complete
            d3 = dx.reshape(-1, 3)
            inv = 1.0 / np.maximum(np.sqrt(np.einsum("ij,ij->i", d3, d3)), 1e-300)
            alpha = min(1.0, float(np.min(room * inv)))
            # refresh the candidates when a fresh set would allow a much longer step (a fresh
            # set's clearance is at least the margin, its budget at least 0.45 of it), or
            # when a wider search shell could: a long slide (a fibre rolling round a sphere)
            # is not throttled by the budget of the default shell
            want = min(shell_cap, _SHELL_GROWTH * float(np.max(np.sqrt(np.einsum(
                "ij,ij->i", d3, d3)))))  # fmt: skip
            wider = want > shell
            if (
                attempt == 0
                and alpha < 0.7
                and (wider or alpha < 0.7 * min(1.0, float(np.min(fresh * inv))))
            ):
                # the pairs within the grown shell are listed too: an unlisted pair nearer
                # than the step would cut the budget again (the node sliding on a sphere
                # whose other nodes hover just off it)
                shell = max(shell, want)
                if wider:
                    # grown step by step: a Newton step that overshoots must not list every
                    # leaf sphere within its length
                    margin = max(margin, min(want, _MARGIN_GROWTH * margin, margin_cap))
                new = S.candidates(X, margin, shell)
                g_new = S.all_gaps(X, new)
                lam = _carry(cs.keys, lam, new.keys, mu / g_new)
                cs, X_ref = new, X.copy()
                S.order_nodes(cs)
                free = S.free
                free3 = (3 * free[:, None] + np.arange(3)).ravel()
                G = S.free_gradient(sp)
                rows = ContactRows(S, cs)
                budget, fresh, moved, room = _budgets(cs, free, X, X_ref, margin)
                st = S.newton_scatter(cs)
                cycles += 1
                gap, geo = rows.gaps(X)
                log_sum = float(np.sum(np.log(gap)))
                comp = lam * gap
                continue
            break
        if status == 2:
            break
        tau = max(_TAU_MIN, 1.0 - mu / c_scale)

        # fraction to the boundary for lam, and for the gaps: a node row is convex (a
        # distance), so g(x + alpha dx) >= g + alpha J dx >= (1 - tau) g holds for the
        # linearised step length; a segment row is not, and the line search corrects it
        Jdx = rows.jdx(geo, dx)
        dlam = target / gap - lam - sigma * Jdx
        alpha_lam = _max_step(lam, dlam, tau)
        alpha = min(alpha, _max_step(gap, Jdx, tau))

        # backtracking on phi_mu, keeping every gap above (1 - tau) of its value
        phi0 = energy - mu * log_sum
        accepted = False
        for _ in range(60):
            Xt = X.copy()
            # the free nodes' coordinates in the flat array (a 1-d index is the fast path)
            Xt.ravel()[free3] += alpha * dx
            trial = rows.gaps(Xt)
            if rows.q:
                planned = np.maximum(gap + alpha * Jdx, (1.0 - tau) * gap)
                trial = _correct_segments(rows, Xt, free3, trial, planned, (1.0 - tau) * gap)
            if np.all(trial[0] >= (1.0 - tau) * gap):
                sp_t, energy_t = S.springs_energy(Xt)
                log_t = float(np.sum(np.log(trial[0])))
                phit = energy_t - mu * log_t
                tiny = abs(slope) * alpha <= 1e-15 * max(1.0, abs(phi0))
                if phit <= phi0 + _ARMIJO * alpha * slope or tiny:
                    accepted = True
                    break
                # the minimiser of the quadratic through phi0, slope and phit, kept within
                # [0.1, 0.5] of the step (Nocedal & Wright, sec. 3.5)
                excess = phit - phi0 - slope * alpha
                if excess > 0.0:
                    alpha = min(max(-slope * alpha * alpha / (2.0 * excess), 0.1 * alpha),
                                0.5 * alpha)  # fmt: skip
                    continue
            alpha *= 0.5
        if not accepted:
            status, message = 2, "line search failed (no acceptable step)"
            break

        # the step taken (a second-order correction may have moved the trial point off the line)
        moved += Xt.take(free, axis=0) - X.take(free, axis=0) if rows.q else alpha * d3
        X, sp, energy, log_sum = Xt, sp_t, energy_t, log_t
        room = budget - np.sqrt(np.einsum("ij,ij->i", moved, moved))
        lam += alpha_lam * dlam
        G = S.free_gradient(sp)
        gap, geo = trial
        # keep the multipliers within a factor of the central path (W&B eq. 16)
        central = mu / gap
        np.maximum(lam, central * (1.0 / _KAPPA_SIGMA), out=lam)
        np.minimum(lam, central * _KAPPA_SIGMA, out=lam)

    carry = None
    if S.index is not None:
        carry = CandidateState(cs, X_ref, S.free, S.pos, rows, st, S.index,
                               S.index.current, margin, lam)  # fmt: skip
    return IPMState(
        X, cs, lam, it, cycles, converged, status, message, mu, sp, (gap, geo), energy, carry,
        kkt,
    )  # fmt: skip


def _correct_segments(rows: ContactRows, Xt, free3, trial, target, floor, rounds: int = 3):
    """A second-order correction of a trial point for the non-convex segment rows, in place.

    A segment row is not convex (a segment sliding along a sphere it touches moves into it at
    second order), so its gap at the trial point falls short of the linearised prediction
    that the Newton step and the fraction-to-boundary rule planned with. The segment rows
    whose gap falls below 0.9 of their ``target`` (n_rows,: the prediction, at least the
    fraction-to-boundary ``floor`` (n_rows,)), or below the floor itself (where 0.9 of the
    target would pass a point the line search must refuse), are restored together (to the
    target, and to at least twice the floor) by the least-norm move of the free
    coordinates that opens each linearised gap to its target (Delta = J_L^T (J_L J_L^T)^-1
    need, J_L the rows' Jacobian at the trial point; rows side by side, like the two leaf
    spheres of a crease, are served at once), at most ``rounds`` times; the corrected point
    is then judged like any other. Returns the gaps and geometry at ``Xt``.
    """
    m = rows.m
    for _ in range(rounds):
        g = trial[0][m:]
        low = np.flatnonzero((g < 0.9 * target[m:]) | (g < floor[m:]))
        if len(low) == 0 or len(low) > _MAX_CORRECTED:
            break
        JL = rows.segment_jacobian(trial[1], low)
        # a row at its floor is restored past it: a linear move falls short on a curved row
        need = np.maximum(target[m + low], 2.0 * floor[m + low]) - g[low]
        A = JL @ JL.T
        A[np.diag_indices_from(A)] += 1e-12 * max(1.0, float(np.trace(A)))
        Xt.ravel()[free3] += JL.T @ np.linalg.solve(A, need)
        trial = rows.gaps(Xt)
    return trial


def _budgets(cs, free, X, X_ref, margin):
    """Move budgets of the free nodes (band order) for the candidates ``cs`` found at X_ref.

    Returns each node's budget (0.45 of its clearance), the least budget a fresh search
    would give it (0.45 of max(clearance, margin)), how far it moved from X_ref (n_free, 3),
    and the room it has left.
    """
    budget = 0.45 * cs.clearance[free]
    moved = X.take(free, axis=0) - X_ref.take(free, axis=0)
    room = budget - np.sqrt(np.einsum("ij,ij->i", moved, moved))
    return budget, np.maximum(budget, 0.45 * margin), moved, room


def candidate_shell(S: ChainSystem, warm: bool = False) -> float:
    """How far candidate searches reach, length unit (see :meth:`ChainSystem.candidates`).

    Each node may move 0.45 of its clearance (up to this distance) between refreshes.
    """
    return (_SHELL_WARM if warm else _SHELL_COLD) * float(S.radii.max())


def candidate_margin(S: ChainSystem, warm: bool = False) -> float:
    """Pairs with a gap below this are candidate contacts, length unit.

    From a cold start nodes travel far: a margin of 1.2 r_max. A warm start moves little:
    half a radius keeps the candidate set small. Every node may move at least 0.45 of the
    margin between refreshes, more where its clearance is larger (see :func:`candidate_shell`).
    """
    return (_MARGIN_WARM if warm else _MARGIN_COLD) * float(S.radii.max())


def _max_step(v, dv, tau: float) -> float:
    """The largest alpha <= 1 with v + alpha dv >= (1 - tau) v, for v > 0."""
    # the most negative relative change dv / v limits the step
    rate = float((dv / v).min()) if len(v) else 0.0
    return 1.0 if rate >= -tau else -tau / rate
