"""solve_equilibrium: the front end of the solver, from checked input to a certified result."""

from __future__ import annotations

import numpy as np

from .._validation import check_obstacles, check_solve_options
from ..contact.keys import PAIR_KEY_OFFSET, SEG_KEY_OFFSET, body_keys, pair_keys
from ..contact.pairs import Contacts
from ..contact.triangles import winding_numbers
from ..errors import InputError
from ..fibre.chain import Fibre
from .ipm import candidate_margin, candidate_shell, carry_candidates, interior_point
from .lifting import SHALLOW_DEPTH, lift
from .result import EquilibriumResult, make_result
from .second_order import CURVATURE_TOL, second_order
from .start import sweep_start
from .system import ChainSystem

__all__ = ["solve_equilibrium", "EquilibriumResult", "ChainSystem"]

METHODS = ("ipm", "slsqp", "ipopt")
TOL_MAX = 1e-2  # a looser stopping test would not certify an equilibrium
MAX_ESCAPES = 8  # saddle escapes (steps along negative curvature) per solve
LEAF_ROUNDS = 100  # contact = "mesh": lifting rounds out of the leaf spheres, then the mesh


def _start(S: ChainSystem, x0):
    """(N, 3) start nodes: the straight lines, or ``x0`` with the ends reset to the attachments."""
    if x0 is None:
        return S.straight()
    if len(x0) != len(S.fibres):
        raise InputError(f"x0: expected {len(S.fibres)} arrays (one per fibre), got {len(x0)}")
    shapes = [np.shape(xi) for xi in x0]
    for i, f in enumerate(S.fibres):
        if shapes[i] != (f.n_spheres, 3):
            raise InputError(f"x0[{i}]: expected finite nodes of shape ({f.n_spheres}, 3)")
    X = np.concatenate(x0).astype(float, copy=False)
    if not np.all(np.isfinite(X)):
        bad = next(i for i, xi in enumerate(x0) if not np.all(np.isfinite(xi)))
        n = S.fibres[bad].n_spheres
        raise InputError(f"x0[{bad}]: expected finite nodes of shape ({n}, 3)")
    # the ends sit on their attachment points
    X[S.offsets[:-1]] = S.ends[:, 0]
    X[S.offsets[1:] - 1] = S.ends[:, 1]
    return X


def _check_via(via, n_fibres: int):
    """Checked via points: None, or a list of n_fibres (k_i, 3) float arrays (k_i may be 0)."""
    if via is None:
        return None
    if isinstance(via, np.ndarray) or not isinstance(via, list | tuple) or len(via) != n_fibres:
        raise InputError(f"via: expected a list of {n_fibres} entries (one per fibre, None "
                         "for none), each of shape (k, 3)")  # fmt: skip
    out = []
    for i, v in enumerate(via):
        if v is None:
            out.append(np.zeros((0, 3)))
            continue
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"via[{i}]: expected points of shape (k, 3), got {v!r}") from None
        if a.size == 0:
            a = np.zeros((0, 3))
        if a.ndim != 2 or a.shape[1] != 3 or not np.all(np.isfinite(a)):
            raise InputError(f"via[{i}]: expected finite points of shape (k, 3), got shape "
                             f"{a.shape}")  # fmt: skip
        out.append(a)
    return out


def _check_warm(S: ChainSystem, warm) -> Contacts:
    """The contacts of a previous solution ``warm``; refuse one of other fibres or obstacles."""
    if isinstance(warm, EquilibriumResult):
        c = warm.contacts
        same = len(warm.nodes) == len(S.fibres) and all(
            len(x) == f.n_spheres for x, f in zip(warm.nodes, S.fibres, strict=True)
        )
    elif isinstance(warm, Contacts):
        c, same = warm, True
    else:
        raise InputError(
            f"warm: expected an EquilibriumResult or Contacts, got {type(warm).__name__}"
        )
    if len(c):
        sizes = np.array([f.n_spheres for f in S.fibres])
        fa, na = np.asarray(c.fibre_a), np.asarray(c.node_a)
        same = same and int(fa.max()) < len(sizes) and bool(np.all(na < sizes[fa]))
        same = same and int(np.max(c.obstacle)) < max(len(S.centers), S.n_key)
    if not same:
        raise InputError("warm: expected a solution of the same fibres and obstacles")
    return c


def _warm_multipliers(S: ChainSystem, c: Contacts):
    """Candidate keys (sorted) and forces of the contacts ``c`` of a previous solution.

    The keys are those of :attr:`ContactSet.keys` (node rows, and segment rows offset apart).
    """
    off = S.offsets
    a = off[c.fibre_a] + c.node_a
    body = c.kind == 1
    b = np.where(body, 0, off[np.maximum(c.fibre_b, 0)] + c.node_b)
    M, N = S.n_key, S.n_nodes
    # b is the other fibre's node of a fibre row or a node-segment row
    key = np.where(body, body_keys(a, c.obstacle, M), pair_keys(a, b, N, M))
    if c.segment_t is not None:
        # pair rows: b is the first node of the other segment
        key = np.where(np.asarray(c.segment_t) >= 0, PAIR_KEY_OFFSET + key, key)
    key = np.where(c.segment, SEG_KEY_OFFSET + key, key)
    order = np.argsort(key)
    return key[order], np.asarray(c.force, float)[order]


# an end sphere within this factor of an obstacle's reach touches it (the squared distances
# are expanded as |c|^2 - 2 c.p + |p|^2: round-off must not let a touching end through)
_TOUCH = 1.0 + 1e-12


def _check_ends(fibres, centers, radii, body, S: ChainSystem | None = None) -> None:
    """Refuse an end sphere (an attachment point and the fibre's radius there) that overlaps
    an obstacle sphere of a body the end is not attached to (with a mesh: an attachment
    point inside that body's mesh).

    A fixed end cannot be lifted, and a fibre starting inside another body has no
    non-penetrating configuration at all; say so at once instead of iterating to the limit.
    With ``S`` (the solve's system) and its obstacle index covering the attachment points,
    only the spheres the index holds are tested; else every sphere.
    """
    if len(radii) == 0:
        return
    points = np.array([p for f in fibres for p in (f.origin, f.insertion)], dtype=float)
    own = np.array([-1 if b is None else b for f in fibres
                    for b in (f.origin_body, f.insertion_body)])  # fmt: skip
    # the end spheres' radii (a mesh's rows take the point: the leaves only find candidates)
    r_end = (np.zeros(len(points)) if S is not None and S.mesh is not None
             else np.array([r for f in fibres for r in (f.radii[0], f.radii[-1])]))  # fmt: skip
    index = None if S is None else S.index
    # with an index covering the attachment points (a quasi-static step: they lie among the
    # fibre nodes it was built around), only the spheres it holds can reach them
    near = index.index if index is not None and index.covers(points) else np.arange(len(radii))
    # squared distances of every attachment point to every such centre, as one product
    # (|c|^2 - 2 c.p + |p|^2); hits are checked again exactly below
    C = centers[near]
    d2 = points @ (-2.0 * C.T)
    d2 += np.einsum("ij,ij->i", points, points)[:, None]
    d2 += np.einsum("ij,ij->i", C, C)
    reach = radii[near][None, :] + r_end[:, None]
    hit_p, hit_k = np.nonzero(d2 <= (reach * _TOUCH) ** 2 + 1e-9 * reach * reach)
    hit_k = near[hit_k]
    # touching counts: a fixed end's segment that starts on a sphere cannot be lifted off
    d = points[hit_p] - centers[hit_k]
    inside = np.einsum("ij,ij->i", d, d) <= ((radii[hit_k] + r_end[hit_p]) * _TOUCH) ** 2
    hit_p, hit_k = hit_p[inside], hit_k[inside]
    # inside an obstacle sphere of another body (or of any body for an unattached end);
    # the first offender, fibre by fibre, origin first
    bad = (own[hit_p] < 0) | (body[hit_k] != own[hit_p])
    mesh = None if S is None else S.mesh
    for j, k in zip(hit_p[bad], hit_k[bad], strict=True):
        if mesh is not None:
            # contact = "mesh": inside that body's mesh, not merely inside its leaf sphere
            tri = mesh.vertices[mesh.faces[mesh.face_body == body[k]]]
            inside = winding_numbers(points[j][None], tri)[0] > 0.5
        else:
            inside = np.linalg.norm(centers[k] - points[j]) <= (radii[k] + r_end[j]) * _TOUCH
        if inside:
            i, which = divmod(int(j), 2)
            which = ("origin", "insertion")[which]
            what = "point lies inside" if mesh is not None else "end sphere overlaps or touches"
            raise InputError(
                f"fibres[{i}].{which}: no feasible start: the {what} obstacle "
                f"sphere {int(k)} of body {int(body[k])}, which it is not attached to "
                f"(expected an end clear of the other bodies by the fibre's radius, or "
                f"{which}_body = {int(body[k])})"
            )


def solve_equilibrium(fibres, obstacles=None, obstacle_body=None, x0=None, tol: float = 1e-8,
                      max_iterations: int = 200, attachment_clearance=None, method: str = "ipm",
                      warm=None, presolve: bool = True, via=None, obstacle_index=None,
                      candidates=None, mesh=None, outside=None,
                      system=None) -> EquilibriumResult:  # fmt: skip
    """Frictionless equilibrium of fibres with fixed ends over obstacle spheres or meshes.

    Minimises the fibres' elastic energy with every node and segment outside the obstacles
    and the other fibres, from a cold or warm start, and certifies it (docs/solver.md).

    Parameters
    ----------
    fibres : list of Fibre
    obstacles : tuple ((m, 3) float, (m,) float) or None
        Obstacle sphere centres and radii (e.g. all bodies' sphere-tree leaves, world frame).
    obstacle_body : (m,) int or None
        Body of each sphere (default 0); an end attached to it is exempt from it nearby.
    x0 : list of (n_i, 3) float or None
        Start nodes (ends reset, penetrating nodes lifted); None: straight or ``warm.nodes``.
    tol : float
        Stationarity and complementarity tolerance per node and row (``solve.scales``), <= 1e-2.
    max_iterations : int
        Newton iterations (``ipm``) or the back end's limit, per solve.
    attachment_clearance : float, (N,) float or None
        Nodes this near their attachment along the fibre (default 2 r) ignore its body.
    method : {"ipm", "slsqp", "ipopt"}
        This package's interior-point method, or SLSQP / IPOPT on the same formulation.
    warm : EquilibriumResult, Contacts or None
        A previous solution of the same fibres: start nodes and initial multipliers (a warm
        solve that does not converge is retried from a cold start).
    presolve : bool
        A cold ``ipm`` solve of stiffening fibres starts from their linear stand-ins'.
    via : list of (k_i, 3) float or None
        Per fibre, points a cold start passes through in order (not constraints).
    obstacle_index : ObstacleIndex or None
        An earlier result's ``obstacle_index`` over the same obstacles (a cache).
    candidates : CandidateState or None
        A previous solve's candidates (default ``warm.candidates``), while they hold.
    mesh : MeshContact or None
        ``contact = "mesh"``: exact distances to the bone meshes (the spheres find them).
    outside : callable or None
        ``outside(S, f, P)``: (c,) bool, the chains P (c, n, 3) of fibre f a sweep may take.
    system : ChainSystem or None
        An earlier result's ``system`` (a cache), reused where ``fibres`` differ from its
        own only in their attachment points (a quasi-static step; default ``warm.system``).

    Returns
    -------
    EquilibriumResult : nodes, energy, springs, contacts and the certificate.

    Examples
    --------
    >>> import numpy as np
    >>> from fibrewrap import Fibre, Funk, solve_equilibrium
    >>> f = Fibre(origin=(-30, 0, 0), insertion=(30, 0, 0), n_spheres=40, radius=0.5,
    ...           rest_length=58.0, material=Funk(A=5.0, B=40.0))
    >>> r = solve_equilibrium([f], obstacles=(np.array([[0.0, 0.0, -8.0]]), np.array([10.0])))
    >>> bool(r.converged), r.max_penetration <= 0.0
    (True, True)
    """
    args = (fibres, obstacles, obstacle_body, tol, max_iterations, attachment_clearance, method,
            presolve, via, obstacle_index, mesh, outside, system)  # fmt: skip
    res = _solve(*args, x0=x0, warm=warm, candidates=candidates)
    if res.converged or method != "ipm" or (x0 is None and warm is None):
        return res
    # a warm start that did not converge: the same pose from a cold start, which can succeed
    # where the warm one stalls (a slack fibre floating on a sphere that sweeps through it)
    cold = _solve(*args, x0=None, warm=None, candidates=None)
    return cold if cold.converged else res


def _solve(fibres, obstacles, obstacle_body, tol, max_iterations, attachment_clearance, method,
           presolve, via, obstacle_index, mesh, outside, system, *, x0, warm,
           candidates):  # fmt: skip
    """One solve of :func:`solve_equilibrium` from the given start (no cold retry)."""
    fibres, tol, max_iterations, attachment_clearance = _check_arguments(
        fibres, method, tol, max_iterations, attachment_clearance)  # fmt: skip
    centers, radii, body = check_obstacles(obstacles, obstacle_body)
    via = _check_via(via, len(fibres))
    pre = None
    if presolve and method == "ipm" and x0 is None and warm is None:
        pre = _presolve(fibres, (centers, radii, body), tol, max_iterations,
                        attachment_clearance, via, mesh, outside)  # fmt: skip
        x0 = None if pre is None else pre.nodes
    S = _system(fibres, (centers, radii, body), attachment_clearance,
                getattr(warm, "system", None) if system is None else system, pre,
                obstacle_index, warm, mesh)  # fmt: skip
    warm_contacts, x0 = _warm_start(S, warm, x0)
    _check_ends(fibres, centers, radii, body, S)
    if candidates is None:
        candidates = getattr(warm, "candidates", None)
    X, cs, X_cs, gaps, carried, lam0 = _feasible_start(
        S, x0, warm, warm_contacts, via, candidates if method == "ipm" else None, outside
    )
    if method == "ipm":
        return _solve_ipm(S, X, cs, X_cs, gaps, tol=tol, max_iterations=int(max_iterations),
                          warm=x0 is not None, lam0=lam0, carried=carried, pre=pre)  # fmt: skip
    from .backends import solve_generic  # noqa: PLC0415 - scipy and IPOPT, for comparison

    return solve_generic(S, X, cs, candidate_margin(S, warm=x0 is not None), method=method,
                         tol=tol, max_iterations=int(max_iterations))  # fmt: skip


def _check_arguments(fibres, method, tol, max_iterations, attachment_clearance):
    """The checked fibres (a list), tol, max_iterations and attachment clearance."""
    if isinstance(fibres, Fibre):
        fibres = [fibres]
    fibres = list(fibres)
    if not fibres or not all(isinstance(f, Fibre) for f in fibres):
        raise InputError("fibres: expected a non-empty list of Fibre")
    if method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    tol, max_iterations, attachment_clearance = check_solve_options(
        tol, max_iterations, attachment_clearance, sum(f.n_spheres for f in fibres)
    )
    return fibres, tol, max_iterations, attachment_clearance


def _presolve(fibres, obstacles, tol, max_iterations, attachment_clearance, via, mesh,
              outside=None):  # fmt: skip
    """The equilibrium of the fibres' linear stand-ins (:meth:`Fibre.linearised`), or None
    when every fibre is linear already.

    The lifted straight lines can stretch a spring several times over, where an exponential
    law's forces (Funk, Blankevoort) are astronomical; the linear problem finds the wrap
    without them, and its last iterate is feasible and free of the huge forces even when it
    stopped early: the real solve starts from there.
    """
    soft = [f.linearised() for f in fibres]
    if all(s is f for s, f in zip(soft, fibres, strict=True)):
        return None
    centers, radii, body = obstacles
    return solve_equilibrium(
        soft, obstacles=(centers, radii), obstacle_body=body, tol=tol,
        max_iterations=max_iterations, attachment_clearance=attachment_clearance,
        presolve=False, via=via, mesh=mesh, outside=outside,
    )  # fmt: skip


def _warm_start(S: ChainSystem, warm, x0):
    """(contacts of ``warm`` or None, start nodes): ``warm.nodes`` unless ``x0`` is given."""
    if warm is None:
        return None, x0
    warm_contacts = _check_warm(S, warm)
    if x0 is None:
        if not isinstance(warm, EquilibriumResult):
            raise InputError("x0: expected the nodes to start from with warm contacts")
        x0 = warm.nodes
    return warm_contacts, x0


def _system(fibres, obstacles, attachment_clearance, prev, pre, obstacle_index, warm,
            mesh=None):  # fmt: skip
    """The ChainSystem of this solve.

    The system ``prev`` of an earlier solve serves when it holds the same fibres (a
    quasi-static step through the API: :meth:`ChainSystem.with_obstacles`) or fibres that
    differ only in their attachment points (a simulation's step:
    :meth:`ChainSystem.with_ends`); otherwise a new system, searching with the obstacle index
    of the presolve, of ``warm`` or the one given (caches: the result does not depend on
    them).
    """
    centers, radii, body = obstacles
    S = None
    if isinstance(prev, ChainSystem) and (prev.mesh is None) == (mesh is None):
        if prev.same_fibres(fibres, attachment_clearance):
            S = prev.with_obstacles(centers, radii, body, mesh)
        elif prev.same_topology(fibres, attachment_clearance):
            S = prev.with_ends(fibres, centers, radii, body, mesh)
    if S is None:
        S = ChainSystem(fibres, centers, radii, body, attachment_clearance, mesh)
    if pre is not None:
        # the presolve searched the same obstacles: its index serves while it covers
        S.reuse_index(pre.obstacle_index)
    if warm is not None:
        S.reuse_index(getattr(warm, "obstacle_index", None))
    if obstacle_index is not None and S.index is None:
        S.reuse_index(obstacle_index)
    return S


def _feasible_start(S: ChainSystem, x0, warm, warm_contacts, via, candidates, outside=None):
    """A strictly feasible start and its candidates: (X, cs, X_cs, gaps, carried, lam0).

    Penetrating (or touching) nodes are lifted out, to a tenth of a radius from a cold start
    (tiny gaps would start the barrier with huge contact forces), to a hundredth from a warm
    one: small against a step's motion, and not so small that the log barrier of the lifted
    gaps dominates the first line search (at a thousandth, case (c) of the benchmark wasted
    its first iteration on a 0.01 step). A cold start is first swept out of the obstacles
    fibre by fibre (:func:`fibrewrap.solve.start.sweep_start`). ``candidates``: a previous
    solve's candidate state, tried first (:func:`carry_candidates`); the multipliers of a
    warm start come with it, or by candidate key from ``warm_contacts``.
    """
    X = _start(S, x0)
    margin = candidate_margin(S, warm=x0 is not None)
    carried = carry_candidates(S, candidates, margin, X) if x0 is not None else None
    lift_to = (1e-2 if x0 is not None else 0.1) * float(S.radii.min())
    shell = candidate_shell(S, warm=x0 is not None)
    if x0 is None:
        X = sweep_start(S, lift_to, via,
                        None if outside is None else lambda f, P: outside(S, f, P))  # fmt: skip
        if S.mesh is not None:
            # contact = "mesh": first out of the leaf spheres where that can be done (they
            # cover the surface, so a chain outside them is outside the bone), then the lift
            # against the mesh itself (its rows signed by the bones' winding numbers)
            leaves = S.with_obstacles(S.centers, S.obst_radii, S.body)
            try:
                X = lift(leaves, X, trigger=0.0, target=lift_to, margin=margin, shell=shell,
                         max_rounds=LEAF_ROUNDS)[0]  # fmt: skip
            except InputError:
                pass  # e.g. an attachment inside another body's leaf, outside its mesh
    X, cs, X_cs, gaps = lift(
        S, X, trigger=0.0, target=lift_to, margin=margin, shell=shell,
        found=None if carried is None else carried.cs,
        X_found=None if carried is None else carried.X_ref,
        rows=None if carried is None else carried.rows, return_gaps=True,
        signed=warm is None,  # a start of the user's own, or a cold one, may be inside a bone
        joint=x0 is not None,
    )  # fmt: skip
    if carried is not None and cs is not carried.cs:
        carried = None  # the lift had to search again
    lam0 = None
    if warm is not None and carried is None:
        # the previous contact forces by candidate key, for the new candidates
        lam0 = _warm_multipliers(S, warm_contacts)
    return X, cs, X_cs, gaps, carried, lam0


def _solve_ipm(S: ChainSystem, X, cs, X_cs, gaps, *, tol, max_iterations, warm, lam0,
               carried, pre) -> EquilibriumResult:  # fmt: skip
    """The interior-point solve from the feasible start X, then the second-order test.

    A converged point whose smallest curvature on the active tangent space is negative (a
    saddle) is left along that direction and solved again (:func:`_escape`), at most
    MAX_ESCAPES times. ``pre``: the presolve, whose iterations and cycles are counted in.
    """
    st = interior_point(S, X, cs, X_cs, tol=tol, max_iterations=max_iterations, warm=warm,
                        lam0=lam0, carried=carried, gaps0=gaps)  # fmt: skip
    iterations, cycles, retries = st.iterations, st.cycles, st.retries
    curvature = float("nan")
    for _ in range(MAX_ESCAPES + 1):
        if not st.converged:
            break
        last = st.candidates  # the final rows and matrix scatter, in S's node order
        curvature, scale, v = second_order(
            S, st.X, st.cs, st.lam, rows=None if last is None else last.rows,
            scatter=None if last is None else last.scatter, vector=True,
            geometry=None if last is None else (st.gaps, st.springs),
        )  # fmt: skip
        if curvature >= -CURVATURE_TOL * scale:
            break
        if not np.isfinite(curvature):  # no eigensolver converged: nothing is certified
            st.converged, st.status = False, 2
            st.message = "second-order test: the smallest curvature was not found"
            break
        # a saddle: step along the negative curvature and solve again from there
        escaped = _escape(S, st, v, tol, max_iterations)
        if escaped is None:
            st.converged, st.status = False, 2
            st.message = "saddle point: no step along the negative curvature lowers the energy"
            break
        st, spent = escaped
        iterations, cycles = iterations + spent[0], cycles + spent[1]
        retries += spent[2]
    else:
        st.converged, st.status = False, 2
        st.message = f"still a saddle point after {MAX_ESCAPES} escapes"
    return make_result(
        S, st.X, st.cs, st.lam,
        iterations=iterations + (pre.iterations if pre is not None else 0),
        cycles=cycles + (pre.cycles if pre is not None else 0),
        converged=st.converged, status=st.status, message=st.message, method="ipm",
        complete=True, springs=st.springs, gaps=st.gaps, energy=st.energy,
        candidates=st.candidates, kkt=st.kkt, min_curvature=curvature, tol=tol,
        inertia_retries=retries + (pre.inertia_retries if pre is not None else 0),
    )  # fmt: skip


def _escape(S: ChainSystem, st, v, tol: float, max_iterations: int):
    """Leave the saddle ``st`` along the eigenvector ``v`` (band order of the free nodes).

    Tries both signs and shrinking lengths (from three mean radii: far enough off the saddle
    for the solve to leave it in a few steps, down to a tenth); each move that overlaps
    nothing by more than SHALLOW_DEPTH of the smallest radius (a fresh search) is lifted
    and solved again warm (a move along the tangent space leaves a curved contact at second
    order: skipping every overlapping move left a dome's saddle, -1.82 N/mm, with no
    candidate at all). Returns the
    first solve that converges to a lower energy than the saddle's, with the iterations,
    cycles and inertia retries it spent, or None.
    """
    d = v.reshape(-1, 3)
    d = d / max(float(np.abs(d).max()), 1e-300)
    e0 = float(st.energy)
    spent = [0, 0, 0]
    lift_to = 1e-2 * float(S.radii.min())
    margin, shell = candidate_margin(S, warm=True), candidate_shell(S, warm=True)
    for length in S.r_ref * np.array([3.0, 1.0, 0.3, 0.1]):
        for sign in (1.0, -1.0):
            X = st.X.copy()
            X[S.free] += sign * length * d
            g = S.all_gaps(X, S.candidates(X, 0.0))
            if g.size and g.min() <= -SHALLOW_DEPTH * float(S.radii.min()):
                # deep in an obstacle (the move may have carried a node through it); a
                # shallow overlap (the tangent move leaving a curved contact) is lifted
                continue
            X, cs, X_cs = lift(S, X, trigger=0.0, target=lift_to, margin=margin, shell=shell)
            new = interior_point(S, X, cs, X_cs, tol=tol, max_iterations=max_iterations,
                                 warm=True)  # fmt: skip
            spent[0] += new.iterations
            spent[1] += new.cycles
            spent[2] += new.retries
            if new.converged and new.energy < e0 - 1e-12 * max(1.0, abs(e0)):
                return new, spent
    return None
