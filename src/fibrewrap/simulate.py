"""Steps of a simulation: place the bodies, solve each step's equilibrium, record it.

Each step puts every body at its pose, moves the fibre attachments with their bodies,
starts from the previous step's equilibrium (the first step from the straight line,
which the solver lifts out of the bodies), solves, and records lengths, tensions,
contacts and the resultant force and moment that the fibres put on each body.  A step
that fails warm is solved again from a cold start of its pose; one that still fails is
recorded as not converged with its reason, and the next step starts from the last
converged one.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .contact import Contacts
from .contact.triangles import mesh_contact
from .fibre import Fibre
from .scene.bodies import Body
from .scene.schema import Scene
from .solve import solve_equilibrium
from .solve.ipm import CandidateState


@dataclass(frozen=True, eq=False)
class StepResult:
    """The equilibrium of one step.

    Attributes
    ----------
    step : int
    time_s : float
        Wall-clock time of the solve, s.
    converged : bool
    message : str
    iterations, cycles : int
        Newton iterations; contact-candidate refreshes (the seed's "cycles").
    energy : float
        Elastic energy, N * scene unit.
    max_penetration, kkt_residual : float
        The certificate: largest constraint violation (scene unit), stationarity residual (N).
    pierced : int
        Segments whose axis enters an obstacle or another fibre's sphere (0 when converged).
    max_link_ratio, min_curvature : float
        The largest segment length over the sum of its spheres' radii; the second-order
        test's smallest eigenvalue (N / scene unit, >= 0 at a minimum).
    nodes : tuple of (n_i, 3) float
        Fibre nodes, world frame, scene unit.
    radii : tuple of (n_i,) float
    lengths, strains, tensions : tuple of (n_i - 1,) float
        Per segment: length (scene unit), strain, force (N).
    node_contact_fibre, node_contact_body : tuple of (n_i,) bool
        Whether each sphere touches another fibre / a body.
    body_forces : (bodies, 6) float
        ``fx, fy, fz`` (N) and ``mx, my, mz`` (N * scene unit, about the body's frame
        origin), world frame: the resultant the fibres put on each body (attachment
        forces plus contact forces).
    contacts_fibre_fibre, contacts_fibre_body : int
        Number of active contacts of each kind.
    inertia_retries : int
        Factorisations of the Newton matrix that were not positive definite (inertia
        corrections) over the step's solves.
    """

    step: int
    time_s: float
    converged: bool
    message: str
    iterations: int
    cycles: int
    energy: float
    max_penetration: float
    kkt_residual: float
    pierced: int
    max_link_ratio: float
    min_curvature: float
    nodes: tuple
    radii: tuple
    lengths: tuple
    strains: tuple
    tensions: tuple
    node_contact_fibre: tuple
    node_contact_body: tuple
    body_forces: np.ndarray
    contacts_fibre_fibre: int
    contacts_fibre_body: int
    inertia_retries: int = 0
    warm: WarmState | None = None


_CONTACT_FIELDS = tuple(f.name for f in fields(Contacts))  # the arrays a WarmState keeps


@dataclass(frozen=True, eq=False)
class WarmState:
    """Everything the step after a converged step starts from: saved with each step.

    The next step is a function of this state alone, so that a run resumed from a saved
    state lands on the equilibria of the uninterrupted run.  :meth:`to_arrays` and
    :meth:`from_arrays` turn it into a flat dict of arrays (``numpy.savez``) and back.

    Attributes
    ----------
    step : int
        The step whose equilibrium this is.
    nodes : tuple of (n_i, 3) float
        Its fibre nodes, world frame, scene unit.
    origins, insertions : (fibres, 3) float
        Its attachment points, world frame.
    poses : (bodies, 4, 4) float
        Its body poses.
    contacts : dict of str to array
        Its contacts, the arrays of :class:`fibrewrap.Contacts` by field name.
    candidates : dict of str to array, or None
        Its solve's candidate contacts, node order and multipliers
        (:meth:`fibrewrap.solve.ipm.CandidateState.to_arrays`), which the next step carries
        instead of searching again while they hold.
    """

    step: int
    nodes: tuple
    origins: np.ndarray
    insertions: np.ndarray
    poses: np.ndarray
    contacts: dict
    candidates: dict | None = None

    def to_arrays(self) -> dict[str, np.ndarray]:
        """A flat dict of arrays (names ``nodes_0 ...``, ``contacts_kind ...``)."""
        out = {
            "step": np.array(self.step),
            "n_fibres": np.array(len(self.nodes)),
            "origins": self.origins,
            "insertions": self.insertions,
            "poses": self.poses,
        }
        out.update({f"nodes_{i}": np.asarray(x) for i, x in enumerate(self.nodes)})
        out.update({f"contacts_{k}": np.asarray(v) for k, v in self.contacts.items()})
        out.update({f"candidates_{k}": v for k, v in (self.candidates or {}).items()})
        return out

    @classmethod
    def from_arrays(cls, arrays) -> WarmState:
        """The state saved by :meth:`to_arrays` (a dict or an ``np.load`` archive)."""
        n = int(arrays["n_fibres"])
        return cls(
            step=int(arrays["step"]),
            nodes=tuple(np.asarray(arrays[f"nodes_{i}"], float) for i in range(n)),
            origins=np.asarray(arrays["origins"], float),
            insertions=np.asarray(arrays["insertions"], float),
            poses=np.asarray(arrays["poses"], float),
            contacts={k: np.asarray(arrays[f"contacts_{k}"]) for k in _CONTACT_FIELDS},
            candidates={
                k[len("candidates_") :]: np.asarray(arrays[k])
                for k in arrays
                if k.startswith("candidates_")
            }
            or None,  # fmt: skip
        )


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """All steps of a simulation.

    Attributes
    ----------
    scene : Scene
    steps : tuple of StepResult
    rest_lengths : (fibres,) float
        Rest length of each whole fibre, scene unit.
    time_s : float
        Wall-clock time of all solves, s.
    """

    scene: Scene
    steps: tuple
    rest_lengths: np.ndarray
    time_s: float

    @property
    def n_converged(self) -> int:
        return sum(s.converged for s in self.steps)


def body_poses(scene: Scene, step: int) -> np.ndarray:
    """(bodies, 4, 4): the world pose of every body frame at ``step``."""
    return np.stack([scene.body_pose(step, b) for b in range(len(scene.bodies))])


def to_world(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (k, 3) or (3,) of a body placed at ``pose`` (4, 4), in the world frame."""
    return points @ pose[:3, :3].T + pose[:3, 3]


def attachments(scene: Scene, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World origin and insertion points of every fibre, each (fibres, 3)."""
    origins = np.array([to_world(poses[f.origin_body], f.origin_point) for f in scene.fibres])
    inserts = np.array([to_world(poses[f.insertion_body], f.insertion_point) for f in scene.fibres])
    return origins, inserts


def rest_lengths(scene: Scene) -> np.ndarray:
    """(fibres,) rest length of each whole fibre: given, or from the first step's straight line."""
    origins, inserts = attachments(scene, body_poses(scene, 0))
    straight = np.linalg.norm(inserts - origins, axis=1)
    out = []
    for f, d in zip(scene.fibres, straight, strict=True):
        out.append(f.rest_length if f.rest_length is not None else d / (1.0 + f.reference_strain))
    return np.array(out)


def carry_nodes(nodes, old_ends, new_ends):
    """Move a previous equilibrium with its attachments: a warm start for the next step.

    Node k of n moves by ``(1 - t) d_origin + t d_insertion`` with ``t = k / (n - 1)``,
    so the ends land exactly on the new attachment points.

    Parameters
    ----------
    nodes : list of (n_i, 3) float
    old_ends, new_ends : tuple of two (fibres, 3) float
        (origins, insertions) at the previous and the new step.
    """
    out = []
    for f, x in enumerate(nodes):
        t = np.linspace(0.0, 1.0, len(x))[:, None]
        d0 = new_ends[0][f] - old_ends[0][f]
        d1 = new_ends[1][f] - old_ends[1][f]
        out.append(x + (1.0 - t) * d0 + t * d1)
    return out


def ride_bodies(x0, previous, contacts, old_poses, new_poses):
    """Push the nodes that touched a body at the previous step out with that body.

    A warm start from :func:`carry_nodes` alone leaves the nodes wrapped on a moving body
    behind it (inside it); a node in contact (both nodes of a capsule contact) instead
    moves with the body's motion at the node along the contact normal, where that exceeds
    its carried motion, which keeps the start nearly feasible; the body's tangential motion
    does not drag it (frictionless contact). A node touching several bodies follows the one
    pressing hardest. Nodes pressed against each other (fibre-fibre contacts, and chains of them)
    move together: with the mean motion of their riding nodes if there are any, else with
    the mean of their carried motions. The other nodes are interpolated along the fibre
    between these and the ends.

    Parameters
    ----------
    x0 : list of (n_i, 3) float
        The carried start (from :func:`carry_nodes`); not modified.
    previous : list of (n_i, 3) float
        The previous equilibrium.
    contacts : Contacts
        Its contacts.
    old_poses, new_poses : (bodies, 4, 4) float
        The body poses at the previous and at the new step.
    """
    sizes = [len(x) for x in previous]
    offsets = np.r_[0, np.cumsum(sizes)]
    prev = np.concatenate([np.asarray(x, dtype=float) for x in previous])
    move = np.concatenate([np.asarray(x, dtype=float) for x in x0]) - prev  # (N, 3)
    rides = np.zeros(len(prev), bool)
    kind, force = np.asarray(contacts.kind), np.asarray(contacts.force)
    node_a = offsets[np.asarray(contacts.fibre_a)] + np.asarray(contacts.node_a)
    segment = np.asarray(contacts.segment, bool)
    rows = np.flatnonzero((kind == 1) & (force > 0))
    # ascending force: the hardest pressing body is applied last and wins; a capsule
    # contact (a segment on the body) carries both nodes of its segment
    normal = np.asarray(contacts.normal, dtype=float)
    for j in rows[np.argsort(force[rows], kind="stable")]:
        b = int(contacts.body[j])
        rel = new_poses[b] @ np.linalg.inv(old_poses[b])
        for a in (node_a[j], node_a[j] + 1) if segment[j] else (node_a[j],):
            # frictionless: the body pushes the node along the contact normal only; its
            # sliding does not drag the node along (a rigid ride cost the demo a fifth
            # more iterations)
            body_move = rel[:3, :3] @ prev[a] + rel[:3, 3] - prev[a]
            push = float((body_move - move[a]) @ normal[j])
            move[a] = move[a] + max(push, 0.0) * normal[j]
            rides[a] = True
    # groups of nodes joined by fibre-fibre contacts (between free nodes) move together
    pair = np.flatnonzero((kind == 0) & (force > 0))
    node_b = offsets[np.asarray(contacts.fibre_b)[pair]] + np.asarray(contacts.node_b)[pair]
    local_b = np.asarray(contacts.node_b)[pair]
    free_b = (local_b > 0) & (local_b < np.asarray(sizes)[np.asarray(contacts.fibre_b)[pair]] - 1)
    a, b = node_a[pair][free_b], node_b[free_b]
    if len(a):
        n = len(prev)
        graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
        n_groups, group = connected_components(graph, directed=False)
        # per group: the mean motion of its riding nodes, or of all its nodes
        count = np.bincount(group, minlength=n_groups)
        riders = np.bincount(group, weights=rides, minlength=n_groups)
        weight = np.where(riders[group] > 0, rides, 1.0)
        total = np.stack(
            [np.bincount(group, weights=weight * move[:, c], minlength=n_groups) for c in range(3)],
            axis=1,
        )
        norm = np.bincount(group, weights=weight, minlength=n_groups)
        joined = count[group] > 1
        move[joined] = total[group[joined]] / norm[group[joined], None]
        rides |= joined & (riders[group] > 0)
    # the other nodes of each fibre: interpolated along the fibre between its riding or
    # grouped nodes and its ends (the wrapped part moves with the body, free spans follow)
    for f in range(len(sizes)):
        sl = slice(offsets[f], offsets[f + 1])
        anchor = rides[sl].copy()
        anchor[[0, -1]] = True
        k = np.arange(sizes[f])
        m = move[sl]
        for c in range(3):
            m[~anchor, c] = np.interp(k[~anchor], k[anchor], m[anchor, c])
    out = prev + move
    return [out[offsets[f] : offsets[f + 1]] for f in range(len(sizes))]


def _body_forces(res, fib_specs, origins, inserts, poses, obstacles, n_bodies,
                 mesh=None) -> np.ndarray:  # fmt: skip
    """(bodies, 6): force and moment (about each body frame origin) the fibres put on each body.

    A contact's force acts at its touching point on the body: the obstacle sphere's surface
    point along the normal, or with a mesh (``contact = "mesh"``) the closest point of the
    mesh, the contact point on the fibre's axis less its gap and radius along the normal.
    """
    forces = np.zeros((n_bodies, 6))

    def add(body, point, force):
        forces[body, :3] += force
        forces[body, 3:] += np.cross(point - poses[body][:3, 3], force)

    for f, spec in enumerate(fib_specs):
        ends = np.asarray(res.end_forces[f])
        add(spec.origin_body, origins[f], ends[0])
        add(spec.insertion_body, inserts[f], ends[1])
    c = res.contacts
    centers, radii, owner = obstacles
    for k in np.flatnonzero(np.asarray(c.kind) == 1):
        normal = np.asarray(c.normal[k])
        obstacle = int(c.obstacle[k])
        if mesh is None:
            point = centers[obstacle] + radii[obstacle] * normal  # the touching point
        else:
            x = res.nodes[int(c.fibre_a[k])]
            i, s = int(c.node_a[k]), float(c.segment_s[k])
            axis = (1.0 - s) * x[i] + s * x[i + 1] if c.segment[k] else x[i]
            r = float(fib_specs[int(c.fibre_a[k])].radius)
            point = axis - (float(c.gap[k]) + r) * normal
        add(int(c.body[k]), point, -float(c.force[k]) * normal)
    return forces


def _contact_flags(res, sizes):
    fibre_flags = [np.zeros(n, bool) for n in sizes]
    body_flags = [np.zeros(n, bool) for n in sizes]
    c = res.contacts
    kinds = np.asarray(c.kind)
    for k in range(len(kinds)):
        fa, na = int(c.fibre_a[k]), int(c.node_a[k])
        if kinds[k] == 0:
            fibre_flags[fa][na] = True
            fibre_flags[int(c.fibre_b[k])][int(c.node_b[k])] = True
        else:
            body_flags[fa][na] = True
    return tuple(fibre_flags), tuple(body_flags)


def _failed_step(step, time_s, message, n_bodies, sizes) -> StepResult:
    empty = tuple(np.full((n, 3), np.nan) for n in sizes)
    seg = tuple(np.full(n - 1, np.nan) for n in sizes)
    flags = tuple(np.zeros(n, bool) for n in sizes)
    return StepResult(
        step=step,
        time_s=time_s,
        converged=False,
        message=message,
        iterations=0,
        cycles=0,
        energy=float("nan"),
        max_penetration=float("nan"),
        kkt_residual=float("nan"),
        pierced=0,
        max_link_ratio=float("nan"),
        min_curvature=float("nan"),
        nodes=empty,
        radii=tuple(np.full(n, np.nan) for n in sizes),
        lengths=seg,
        strains=seg,
        tensions=seg,
        node_contact_fibre=flags,
        node_contact_body=flags,
        body_forces=np.full((n_bodies, 6), np.nan),
        contacts_fibre_fibre=0,
        contacts_fibre_body=0,
    )


def iter_steps(
    scene: Scene,
    bodies: list[Body],
    *,
    start_step: int = 0,
    start_warm: WarmState | None = None,
    solve_options: dict | None = None,
) -> Iterator[StepResult]:
    """Solve the steps of a scene one after another, yielding each as it is done.

    Parameters
    ----------
    scene : Scene
    bodies : list of Body
        From :func:`fibrewrap.scene.build_bodies`, in the scene's body order.
    start_step : int
        First step to solve (``--resume`` starts after the last step on disk).
    start_warm : WarmState or None
        The saved state of the last converged step before ``start_step`` (``StepResult.warm``
        of an earlier run) to warm-start from; None: a cold start. Every warm step is a
        function of this state alone, so a resumed run repeats the uninterrupted one.
    solve_options : dict or None
        Extra keyword arguments for :func:`fibrewrap.solve_equilibrium`.

    Yields
    ------
    StepResult
    """
    n_bodies = len(bodies)
    sizes = [f.spheres for f in scene.fibres]
    lengths0 = rest_lengths(scene)
    owner = np.concatenate([np.full(len(b.leaf_radii), i) for i, b in enumerate(bodies)])
    local_c = [np.asarray(b.leaf_centers, float) for b in bodies]
    radii = np.concatenate([np.asarray(b.leaf_radii, float) for b in bodies])
    options = {
        "tol": scene.solver.tolerance,
        "max_iterations": scene.solver.max_iterations,
        "attachment_clearance": scene.solver.attachment_clearance,
    }
    options.update(solve_options or {})
    # contact = "mesh": the bones' meshes, with what each leaf meets (in the body frames:
    # the maps hold in the world too), moved to each step's poses below
    mesh0 = local_v = None
    if scene.solver.contact == "mesh":
        mesh0 = mesh_contact([(b.mesh.vertices, b.mesh.faces, b.leaf_centers, b.leaf_radii)
                              for b in bodies])  # fmt: skip
        local_v = [np.asarray(b.mesh.vertices, float) for b in bodies]

    last = start_warm  # what the next step starts from: the last converged step's state
    index = None  # the last solve's obstacle index: a cache, the results do not depend on it
    for step in range(start_step, scene.motion.n_steps):
        poses = body_poses(scene, step)
        origins, inserts = attachments(scene, poses)
        centers = np.concatenate([to_world(p, c) for p, c in zip(poses, local_c, strict=True)])
        mesh = (
            None
            if mesh0 is None
            else mesh0.moved(
                np.concatenate([to_world(p, v) for p, v in zip(poses, local_v, strict=True)])
            )
        )
        fibres = [
            Fibre(
                origin=origins[i],
                insertion=inserts[i],
                n_spheres=f.spheres,
                radius=f.radius,
                material=f.material,
                rest_length=float(lengths0[i]),
                name=f.name,
                origin_body=f.origin_body,
                insertion_body=f.insertion_body,
            )
            for i, f in enumerate(scene.fibres)
        ]
        # via points in the world at this step (for cold starts)
        via = [
            np.array([to_world(poses[b], p[None])[0] for b, p in f.via]).reshape(-1, 3)
            for f in scene.fibres
        ]
        x0 = warm = carried = None
        if last is not None:
            warm = Contacts(**last.contacts)
            x0 = carry_nodes(last.nodes, (last.origins, last.insertions), (origins, inserts))
            x0 = ride_bodies(x0, last.nodes, warm, last.poses, poses)
            if last.candidates is not None:
                # the last step's candidates, for its obstacle centres (the same arrays as
                # its solve had, in the uninterrupted run and in a resumed one alike)
                points = local_c if mesh0 is None else local_v
                before = [to_world(p, c) for p, c in zip(last.poses, points, strict=True)]
                carried = CandidateState.from_arrays(last.candidates, np.concatenate(before))
        t0 = time.perf_counter()
        try:
            res = solve_equilibrium(
                fibres,
                obstacles=(centers, radii),
                obstacle_body=owner,
                x0=x0,
                warm=warm,
                via=via,
                obstacle_index=index,
                candidates=carried,
                mesh=mesh,
                **options,
            )
            index = res.obstacle_index
            if not res.converged and x0 is not None:
                # a warm step that failed is solved again from a cold start of the same pose
                # before it is reported (a failed step is never the next step's start)
                cold = solve_equilibrium(fibres, obstacles=(centers, radii),
                                         obstacle_body=owner, via=via, mesh=mesh,
                                         **options)  # fmt: skip
                if cold.converged:
                    res = cold
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            # A failed step is recorded with its reason; the run goes on.
            yield _failed_step(step, time.perf_counter() - t0, str(exc), n_bodies, sizes)
            continue
        elapsed = time.perf_counter() - t0
        flags_f, flags_b = _contact_flags(res, sizes)
        state = None
        if res.converged:
            state = WarmState(
                step=step,
                nodes=tuple(np.array(x, float) for x in res.nodes),
                origins=origins,
                insertions=inserts,
                poses=poses,
                contacts={k: np.asarray(getattr(res.contacts, k)) for k in _CONTACT_FIELDS},
                candidates=None if res.candidates is None else res.candidates.to_arrays(),
            )
        kinds = np.asarray(res.contacts.kind)
        result = StepResult(
            step=step,
            time_s=elapsed,
            converged=bool(res.converged),
            message=str(res.message),
            iterations=int(res.iterations),
            cycles=int(res.cycles),
            energy=float(res.energy),
            max_penetration=float(res.max_penetration),
            kkt_residual=float(res.kkt_residual),
            pierced=int(res.pierced),
            max_link_ratio=float(res.max_link_ratio),
            min_curvature=float(res.min_curvature),
            nodes=tuple(np.asarray(x) for x in res.nodes),
            radii=tuple(np.full(n, f.radius) for n, f in zip(sizes, scene.fibres, strict=True)),
            lengths=tuple(np.asarray(v) for v in res.lengths),
            strains=tuple(np.asarray(v) for v in res.strains),
            tensions=tuple(np.asarray(v) for v in res.tensions),
            node_contact_fibre=flags_f,
            node_contact_body=flags_b,
            body_forces=_body_forces(
                res,
                scene.fibres,
                origins,
                inserts,
                poses,
                (centers, radii, owner),
                n_bodies,
                mesh,
            ),
            contacts_fibre_fibre=int(np.sum(kinds == 0)),
            contacts_fibre_body=int(np.sum(kinds == 1)),
            inertia_retries=int(res.inertia_retries),
            warm=state,
        )
        if state is not None:
            last = state
        yield result


def simulate(
    scene: Scene,
    bodies: list[Body],
    *,
    on_step: Callable[[StepResult], None] | None = None,
    **kwargs,
) -> SimulationResult:
    """Solve every step of ``scene`` and collect the results.

    Parameters
    ----------
    scene : Scene
    bodies : list of Body
    on_step : callable or None
        Called with each StepResult as soon as it is done (writers, progress bars).
    **kwargs
        Passed to :func:`iter_steps` (``start_step``, ``start_warm``, ``solve_options``).

    Returns
    -------
    SimulationResult
    """
    steps = []
    for result in iter_steps(scene, bodies, **kwargs):
        steps.append(result)
        if on_step is not None:
            on_step(result)
    return SimulationResult(
        scene=scene,
        steps=tuple(steps),
        rest_lengths=rest_lengths(scene),
        time_s=float(sum(s.time_s for s in steps)),
    )


def __getattr__(name: str):
    # run_scene moved to fibrewrap.run (the results store); kept here for old imports
    if name == "run_scene":
        from .run import run_scene  # noqa: PLC0415

        return run_scene
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
