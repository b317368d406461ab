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

import dataclasses
import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from .contact import Contacts
from .contact.triangles import mesh_contact
from .fibre import Fibre
from .scene.bodies import Body
from .scene.schema import Scene
from .solve import solve_equilibrium
from .solve.certificate import inside_bones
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
RIDE_FORCE = 1e-6  # contacts pressing harder than this times the largest contact force ride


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
    motion : tuple of (n_i, 3) float, or None
        How its nodes moved from the step before (when that one converged too) beyond
        what the attachments carried them (:func:`secant_motion`): the next step's start
        moves on by as much (a secant predictor).
    """

    step: int
    nodes: tuple
    origins: np.ndarray
    insertions: np.ndarray
    poses: np.ndarray
    contacts: dict
    candidates: dict | None = None
    motion: tuple | None = None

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
        out.update({f"motion_{i}": np.asarray(x) for i, x in enumerate(self.motion or ())})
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
            # (a state saved before pair contacts has no segment_t: Contacts' default)
            contacts={
                k: np.asarray(arrays[f"contacts_{k}"])
                for k in _CONTACT_FIELDS
                if f"contacts_{k}" in arrays
            },  # fmt: skip
            candidates={
                k[len("candidates_") :]: np.asarray(arrays[k])
                for k in arrays
                if k.startswith("candidates_")
            }
            or None,  # fmt: skip
            motion=tuple(np.asarray(arrays[f"motion_{i}"], float) for i in range(n))
            if "motion_0" in arrays
            else None,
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


def secant_motion(nodes, carried) -> tuple | None:
    """How the nodes of a step moved since the last step beyond their attachments' carry.

    ``nodes`` (list of (n_i, 3)) is the equilibrium of a step, ``carried`` the last step's
    equilibrium moved with the attachments to this step's (:func:`carry_nodes`), or None
    when the last converged step is not the one just before (no motion). Returns
    ``nodes - carried`` per fibre. The next step starts from its carried nodes moved on by
    this much: the secant predictor of a continuation, exact for a motion at constant speed.
    On the demo it takes 689 iterations where the carried nodes alone took 708, and lifts
    less; the equilibria are the same.
    """
    if carried is None:
        return None
    return tuple(np.asarray(x, float) - c for x, c in zip(nodes, carried, strict=True))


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
    # pressing: a force above RIDE_FORCE of the largest (the reported contacts also hold
    # the barrier's residue, tiny forces at a small distance, which must not ride)
    pressing = force > RIDE_FORCE * (float(force.max()) if len(force) else 0.0)
    rows = np.flatnonzero((kind == 1) & pressing)
    # ascending force: the hardest pressing body is applied last and wins; a capsule
    # contact (a segment on the body) carries both nodes of its segment
    normal = np.asarray(contacts.normal, dtype=float)
    # each body's motion between the steps, and where it moves each contact's nodes
    rel = np.asarray(new_poses, float) @ np.linalg.inv(np.asarray(old_poses, float))
    order = rows[np.argsort(force[rows], kind="stable")]
    nodes = np.stack((node_a[order], node_a[order] + segment[order]), axis=1)  # (r, 2)
    R = rel[np.asarray(contacts.body)[order].astype(np.intp)]
    body_move = np.einsum("rij,rkj->rki", R[:, :3, :3], prev[nodes]) + R[:, None, :3, 3] \
        - prev[nodes]  # fmt: skip
    # frictionless: the body pushes the node along the contact normal only; its sliding does
    # not drag the node along (a rigid ride cost the demo a fifth more iterations)
    _push_along_normals(move, rides, nodes, 1 + segment[order].astype(np.intp),
                        np.ascontiguousarray(normal[order]), body_move)  # fmt: skip
    # groups of nodes joined by fibre-fibre contacts (between free nodes) move together
    pair = np.flatnonzero((kind == 0) & pressing)
    node_b = offsets[np.asarray(contacts.fibre_b)[pair]] + np.asarray(contacts.node_b)[pair]
    local_b = np.asarray(contacts.node_b)[pair]
    free_b = (local_b > 0) & (local_b < np.asarray(sizes)[np.asarray(contacts.fibre_b)[pair]] - 1)
    a, b = node_a[pair][free_b], node_b[free_b]
    if len(a):
        n = len(prev)
        n_groups, group = _components(n, a, b)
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
    _interpolate_spans(move, rides, offsets)
    out = prev + move
    return [out[offsets[f] : offsets[f + 1]] for f in range(len(sizes))]


@njit(cache=True)
def _components(n, a, b):  # pragma: no cover - compiled; tested through ride_bodies
    """Connected components of the graph on ``n`` nodes with the edges (a[j], b[j]):
    (the number of components, (n,) the component of each node, numbered from 0 in the
    order of their smallest node). Union-find with path halving."""
    parent = np.arange(n)
    for j in range(len(a)):
        u, v = a[j], b[j]
        while parent[u] != u:
            parent[u] = parent[parent[u]]
            u = parent[u]
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        if u != v:
            parent[max(u, v)] = min(u, v)
    group = np.empty(n, np.intp)
    count = 0
    for i in range(n):
        root = i
        while parent[root] != root:
            root = parent[root]
        if root == i:
            group[i] = count
            count += 1
        else:
            group[i] = group[root]  # the root is the component's smallest node: numbered
    return count, group


@njit(cache=True)
def _interpolate_spans(move, anchor, offsets):  # pragma: no cover - compiled; tested
    """Per fibre (nodes offsets[f] to offsets[f + 1] - 1), the moves (N, 3) of the nodes
    that are not ``anchor`` (N,) bool (the ends always are) interpolated linearly, by node
    index, between the nearest anchors on either side; in place."""
    for f in range(len(offsets) - 1):
        lo, hi = offsets[f], offsets[f + 1] - 1
        left = lo
        for i in range(lo + 1, hi + 1):
            if i < hi and not anchor[i]:
                continue
            # i is the next anchor after left: fill the nodes between them
            for c in range(3):
                slope = (move[i, c] - move[left, c]) / (i - left)  # as np.interp computes
                for j in range(left + 1, i):
                    move[j, c] = slope * (j - left) + move[left, c]
            left = i


@njit(cache=True)
def _push_along_normals(move, rides, nodes, sides, normal, body_move):  # pragma: no cover
    """For each contact j in turn (ascending force), its first ``sides[j]`` nodes
    ``nodes[j]`` (r, 2) move on along ``normal[j]`` (r, 3) to where the body's motion at the
    node (``body_move[j, side]`` (r, 2, 3)) takes them, if that is farther than their own
    motion ``move`` (N, 3) (updated in place); ``rides`` (N,) marks them."""
    for j in range(nodes.shape[0]):
        for side in range(sides[j]):
            a = nodes[j, side]
            push = 0.0
            for c in range(3):
                push += (body_move[j, side, c] - move[a, c]) * normal[j, c]
            if push > 0.0:
                for c in range(3):
                    move[a, c] += push * normal[j, c]
            rides[a] = True


def _body_forces(res, fib_specs, origins, inserts, poses, obstacles, n_bodies,
                 mesh=None) -> np.ndarray:  # fmt: skip
    """(bodies, 6): force and moment (about each body frame origin) the fibres put on each body.

    A contact's force acts at its touching point on the body: the obstacle sphere's surface
    point along the normal, or with a mesh (``contact = "mesh"``) the closest point of the
    mesh, the contact point on the fibre's axis less its gap and radius along the normal.
    """
    c = res.contacts
    centers, radii, owner = obstacles
    # the fibre ends: each end force acts at its attachment point on its body
    body = [spec.origin_body for spec in fib_specs] + [spec.insertion_body for spec in fib_specs]
    point = [np.asarray(origins, float).reshape(-1, 3), np.asarray(inserts, float).reshape(-1, 3)]
    ends = np.asarray(res.end_forces, float).reshape(len(fib_specs), 2, 3)
    force = [ends[:, 0], ends[:, 1]]
    # the contacts with a body, at their touching points
    rows = np.flatnonzero(np.asarray(c.kind) == 1)
    if len(rows):
        normal = np.asarray(c.normal, float)[rows].reshape(-1, 3)
        obstacle = np.asarray(c.obstacle)[rows].astype(np.intp)
        if mesh is None:
            at = centers[obstacle] + radii[obstacle, None] * normal
        else:
            fib = np.asarray(c.fibre_a)[rows].astype(np.intp)
            offsets = np.r_[0, np.cumsum([len(x) for x in res.nodes])]
            X = np.concatenate([np.asarray(x, float) for x in res.nodes])
            i = offsets[fib] + np.asarray(c.node_a)[rows].astype(np.intp)
            s = np.where(np.asarray(c.segment, bool)[rows], np.asarray(c.segment_s, float)[rows],
                         0.0)  # fmt: skip
            nxt = np.minimum(i + 1, len(X) - 1)
            axis = (1.0 - s)[:, None] * X[i] + s[:, None] * X[nxt]
            r = np.array([float(spec.radius) for spec in fib_specs])[fib]
            at = axis - (np.asarray(c.gap, float)[rows] + r)[:, None] * normal
        body += list(np.asarray(c.body)[rows].astype(int))
        point.append(at)
        force.append(-np.asarray(c.force, float)[rows, None] * normal)
    body, point, force = np.asarray(body, np.intp), np.concatenate(point), np.concatenate(force)
    forces = np.zeros((n_bodies, 6))
    origin = np.asarray(poses, float)[body, :3, 3]
    np.add.at(forces[:, :3], body, force)
    np.add.at(forces[:, 3:], body, np.cross(point - origin, force))
    return forces


def _contact_flags(res, sizes):
    """Per fibre, (n_i,) bool: the nodes touching another fibre, and those touching a body."""
    offsets = np.r_[0, np.cumsum(sizes)]
    touch_f, touch_b = np.zeros(offsets[-1], bool), np.zeros(offsets[-1], bool)
    c = res.contacts
    kind = np.asarray(c.kind)
    if len(kind):
        a = offsets[np.asarray(c.fibre_a, np.intp)] + np.asarray(c.node_a, np.intp)
        # a capsule contact touches node a, node a + 1, or the segment between (both)
        seg = np.asarray(c.segment, bool)
        s = np.where(seg, np.asarray(c.segment_s, float), 0.0)
        first, second = ~seg | (s < 1.0), seg & (s > 0.0)
        pair = kind == 0
        for touch, rows in ((touch_f, pair), (touch_b, ~pair)):
            touch[a[rows & first]] = True
            touch[a[rows & second] + 1] = True
        b = offsets[np.asarray(c.fibre_b, np.intp)[pair]] + np.asarray(c.node_b, np.intp)[pair]
        # a pair contact touches the other fibre's segment from node b at t (-1: node b)
        t = (np.full(len(kind), -1.0) if c.segment_t is None
             else np.asarray(c.segment_t, float))[pair]  # fmt: skip
        touch_f[b[t < 1.0]] = True
        touch_f[b[t > 0.0] + 1] = True
    split = offsets[1:-1]
    return tuple(np.split(touch_f, split)), tuple(np.split(touch_b, split))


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


INSIDE_BONE = "nodes inside a bone"  # bone_certificate's message, which _solve_pose looks for


def bone_certificate(res, meshes, poses, names):
    """``res``, or a copy that is not converged when a node lies inside a bone's mesh.

    A sphere tree covers a bone's surface, not always its inside, and the nodes next to an
    attachment are exempt from their own bone: a chain that slipped in there could lie
    inside the bone touching no leaf sphere, which no check on the spheres sees. The
    nodes are tested against every body's mesh (:func:`fibrewrap.solve.certificate.inside_bones`,
    attachment exemptions applied); each segment with a node inside counts as pierced.
    """
    S = res.system
    if S is None or all(m is None for m in meshes):
        return res
    inside = inside_bones(np.concatenate(res.nodes), meshes, poses, S.exempt_end, S.end_body)
    bad = inside >= 0
    if not bad.any():
        return res
    n_seg = int(np.count_nonzero(bad[S.seg_a] | bad[S.seg_b]))
    where = ", ".join(f"{int(np.count_nonzero(inside == b))} in {names[b]}"
                      for b in np.unique(inside[bad]))  # fmt: skip
    return dataclasses.replace(
        res, converged=False, status=2, pierced=int(res.pierced) + n_seg,
        message=f"certificate failed: {int(bad.sum())} {INSIDE_BONE} ({where})",
    )  # fmt: skip


def _solve_checked(fibres, obstacles, owner, via, options, bones, **kw):
    """:func:`solve_equilibrium` of a step's pose, then :func:`bone_certificate` (``bones``:
    the meshes, poses and names of the bodies)."""
    res = solve_equilibrium(fibres, obstacles=obstacles, obstacle_body=owner, via=via,
                            **options, **kw)  # fmt: skip
    return bone_certificate(res, *bones)


def _outside_bones(bones, S, f: int, P) -> np.ndarray:
    """(c,) bool: which chains P (c, n, 3) of fibre ``f`` of the system ``S`` have no node
    inside a bone (``bones``: meshes and poses), its attachment exemptions applied."""
    lo, hi = S.offsets[f], S.offsets[f + 1]
    c, n = P.shape[:2]
    ends = np.tile(S.exempt_end[lo:hi], (c, 1)), np.tile(S.end_body[lo:hi], (c, 1))
    inside = inside_bones(P.reshape(-1, 3), *bones, *ends).reshape(c, n)
    return ~np.any(inside >= 0, axis=1)


def _solve_pose(solve, x0, warm: dict, bones, via) -> object:
    """One step's solve, and the retries that make a failed step rarer.

    ``solve(**kw)``: the pose solved (:func:`_solve_checked`). First from ``x0`` with the
    ``warm`` keywords (a previous step's state); a warm solve that does not converge is
    solved again from a cold start by :func:`fibrewrap.solve_equilibrium` itself (a failed
    step is never the next step's start). A result with nodes inside a bone (``bones``: the
    meshes and poses) is solved once more from a cold start swept out of the bones as well
    as the spheres (:func:`_outside_bones`).
    """
    res = solve(x0=x0, **warm) if x0 is not None else solve()
    if not res.converged and x0 is not None and INSIDE_BONE in res.message:
        # the bones' check comes after the solve: a warm result inside a bone, cold again
        cold = solve()
        res = cold if cold.converged else res
    if not res.converged and INSIDE_BONE in res.message:
        again = solve(outside=functools.partial(_outside_bones, bones))
        res = again if again.converged else res
    return res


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

    # the bones' own meshes, for the check no sphere tree can make (bone_certificate)
    meshes = [getattr(b, "mesh", None) for b in bodies]
    names = [b.name for b in bodies]
    last = start_warm  # what the next step starts from: the last converged step's state
    system = None  # the last solve's ChainSystem: a cache, as the index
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
        x0 = warm = carried = carried_nodes = None
        if last is not None:
            warm = Contacts(**last.contacts)
            carried_nodes = carry_nodes(last.nodes, (last.origins, last.insertions),
                                        (origins, inserts))  # fmt: skip
            x0 = carried_nodes
            if last.motion is not None:
                x0 = [x + v for x, v in zip(x0, last.motion, strict=True)]
            x0 = ride_bodies(x0, last.nodes, warm, last.poses, poses)
            if last.candidates is not None:
                # the last step's candidates, for its obstacle centres (the same arrays as
                # its solve had, in the uninterrupted run and in a resumed one alike)
                points = local_c if mesh0 is None else local_v
                before = [to_world(p, c) for p, c in zip(last.poses, points, strict=True)]
                carried = CandidateState.from_arrays(last.candidates, np.concatenate(before))
        t0 = time.perf_counter()
        try:
            solve = functools.partial(_solve_checked, fibres, (centers, radii), owner, via,
                                      options, (meshes, poses, names))  # fmt: skip
            res = _solve_pose(functools.partial(solve, mesh=mesh), x0,
                              dict(warm=warm, obstacle_index=index, candidates=carried,
                                   system=system),
                              (meshes, poses), via)  # fmt: skip
            index, system = res.obstacle_index, res.system
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            # A failed step is recorded with its reason; the run goes on.
            yield _failed_step(step, time.perf_counter() - t0, str(exc), n_bodies, sizes)
            continue
        elapsed = time.perf_counter() - t0
        flags_f, flags_b = _contact_flags(res, sizes)
        state = None
        if res.converged:
            follows = last is not None and last.step == step - 1  # the step just before
            motion = secant_motion(res.nodes, carried_nodes if follows else None)
            state = WarmState(
                step=step,
                nodes=tuple(np.array(x, float) for x in res.nodes),
                origins=origins,
                insertions=inserts,
                poses=poses,
                contacts={k: np.asarray(getattr(res.contacts, k)) for k in _CONTACT_FIELDS},
                candidates=None if res.candidates is None else res.candidates.to_arrays(),
                motion=motion,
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
