"""What the pictures and the report plot, computed from the step results held in memory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene.motion import Coordinate

JUMP_FACTOR = 5.0
"""A change between two steps is a discontinuity above this many times the median change."""
JUMP_FLOOR = 1e-9
"""Changes below this fraction of the series' largest magnitude are never discontinuities."""
MOMENT_UNITS = {"mm": "N·mm", "m": "N·m"}
"""The unit of a moment, by the scene's length unit."""


def motion_axis(scene) -> Coordinate:
    """The plots' x axis: the scene's own coordinate, or the step number.

    Parameters
    ----------
    scene : Scene

    Returns
    -------
    Coordinate
        ``scene.coordinate``, or :meth:`Coordinate.steps` for a motion without one.
    """
    if scene.coordinate is not None:
        return scene.coordinate
    return Coordinate.steps(scene.motion.n_steps)


@dataclass(frozen=True)
class FibreSeries:
    """Per fibre and step: what ``fibres.csv`` holds, and the strain.

    Attributes
    ----------
    steps : (steps,) int
    force, length, straight, strain : (fibres, steps) float
        Largest segment force (N); length along the chain and origin-to-insertion
        distance (scene unit); strain of the whole fibre, ``length / rest - 1``.
    depth : (fibres, steps) float
        How deep the straight line goes into bone (``straight.csv``; scene unit).
    """

    steps: np.ndarray
    force: np.ndarray
    length: np.ndarray
    straight: np.ndarray
    strain: np.ndarray
    depth: np.ndarray

    @property
    def total_force(self) -> np.ndarray:
        """(steps,) the sum of the fibres' forces, N."""
        return self.force.sum(axis=0)


def fibre_series(results, straight_lengths, rest_lengths, depths) -> FibreSeries:
    """The series of every fibre over the steps.

    Parameters
    ----------
    results : sequence of StepResult
    straight_lengths : sequence of (fibres,) float
        Origin-to-insertion distance of every fibre at each result's step.
    rest_lengths : (fibres,) float
    depths : (steps, fibres) float
        The straight line's depth into bone at each result's step
        (:func:`fibrewrap.results.straight.step_depths`).

    Returns
    -------
    FibreSeries
    """
    force, length = [], []
    for r in results:
        t = [np.asarray(v, float) for v in r.tensions]
        force.append([np.max(v) if np.all(np.isfinite(v)) else np.nan for v in t])
        length.append([float(np.sum(v)) for v in r.lengths])
    length = np.array(length, float).T
    rest = np.asarray(rest_lengths, float)[:, None]
    return FibreSeries(
        steps=np.array([r.step for r in results], int),
        force=np.array(force, float).T,
        length=length,
        straight=np.array(straight_lengths, float).T,
        strain=length / rest - 1.0,
        depth=np.asarray(depths, float).reshape(len(results), -1).T,
    )


def body_loads(results, poses) -> np.ndarray:
    """(bodies, steps, 6): the fibres' force (N) and moment on each body in its own frame.

    Parameters
    ----------
    results : sequence of StepResult
        ``body_forces`` (bodies, 6): force and moment about the body frame's origin,
        world frame.
    poses : (steps, bodies, 4, 4) float
        The body poses at each result's step.

    Returns
    -------
    (bodies, steps, 6) float
        ``fx, fy, fz, mx, my, mz`` in the axes of the body's frame (moments about its
        origin, N times the scene unit).
    """
    loads = np.array([np.asarray(r.body_forces, float) for r in results])  # (steps, bodies, 6)
    rot = np.asarray(poses, float)[:, :, :3, :3]
    # the components along the body's axes: R^T v
    f = np.einsum("sbji,sbj->sbi", rot, loads[:, :, :3])
    m = np.einsum("sbji,sbj->sbi", rot, loads[:, :, 3:])
    return np.concatenate([f, m], axis=2).transpose(1, 0, 2)


def loaded_bodies(loads: np.ndarray, poses) -> list[int]:
    """The bodies worth a plot: those that move and carry a load (else all that carry one).

    Parameters
    ----------
    loads : (bodies, steps, 6) float
    poses : (steps, bodies, 4, 4) float
    """
    carry = np.nanmax(np.abs(np.nan_to_num(loads[:, :, :3])), axis=(1, 2)) > 0
    poses = np.asarray(poses, float)
    moves = np.array([np.ptp(poses[:, b], axis=0).max() > 0 for b in range(poses.shape[1])])
    pick = np.flatnonzero(carry & moves)
    return [int(b) for b in (pick if len(pick) else np.flatnonzero(carry))]


def leaf_gaps(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(k,) distance from each of ``points`` (k, 3) to a union of spheres (``centers`` (m, 3),
    ``radii`` (m,)), negative inside; inf for no spheres."""
    if not len(radii):
        return np.full(len(points), np.inf)
    gaps = np.linalg.norm(points[:, None, :] - centers[None, :, :], axis=2) - radii[None, :]
    return gaps.min(axis=1)


def polyline_gaps(points: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(k,) distance from each of ``points`` (k, 3) to the polyline through ``nodes`` (n, 3)."""
    a, ab = nodes[:-1], nodes[1:] - nodes[:-1]
    rel = points[:, None, :] - a[None, :, :]  # (k, n - 1, 3)
    t = np.einsum("kij,ij->ki", rel, ab) / np.maximum((ab * ab).sum(1), 1e-300)
    near = a[None] + np.clip(t, 0.0, 1.0)[:, :, None] * ab[None]
    return np.linalg.norm(near - points[:, None, :], axis=2).min(axis=1)


def contact_partners(result, leaves_world) -> tuple[list, list]:
    """Which body and which fibre each sphere touches at one step.

    A sphere flagged as touching a body touches the body whose leaf spheres come nearest
    to it; one flagged as touching a fibre, the other fibre whose chain comes nearest.

    Parameters
    ----------
    result : StepResult
    leaves_world : list of (centers (m, 3), radii (m,)) per body, world frame, this step.

    Returns
    -------
    body, fibre : list of (n_i,) int
        Per fibre and node: the index of the body / of the other fibre touched, -1 for none.
    """
    nodes = [np.asarray(x, float) for x in result.nodes]
    bodies, fibres = [], []
    for f, x in enumerate(nodes):
        body = np.full(len(x), -1)
        fibre = np.full(len(x), -1)
        k = np.flatnonzero(result.node_contact_body[f])
        if len(k):
            gaps = np.array([leaf_gaps(x[k], c, r) for c, r in leaves_world])  # (bodies, k)
            body[k] = np.argmin(gaps, axis=0)
        k = np.flatnonzero(result.node_contact_fibre[f])
        if len(k):
            gaps = np.array([np.full(len(k), np.inf) if g == f else polyline_gaps(x[k], y)
                             for g, y in enumerate(nodes)])  # fmt: skip
            fibre[k] = np.argmin(gaps, axis=0)
        bodies.append(body)
        fibres.append(fibre)
    return bodies, fibres


@dataclass(frozen=True)
class ContactMap:
    """Per fibre, step and node: what the sphere touches.

    Attributes
    ----------
    body, fibre : list of (steps, n_i) int
        Per fibre: the body touched / the other fibre touched, -1 for none.
    """

    body: list
    fibre: list


def contact_map(results, leaves_at) -> ContactMap:
    """The contact map of a run.

    Parameters
    ----------
    results : sequence of StepResult
    leaves_at : callable
        ``leaves_at(step)``: the bodies' leaf spheres in the world at that step, as
        :func:`contact_partners` takes them.

    Returns
    -------
    ContactMap
    """
    per_step = [contact_partners(r, leaves_at(r.step)) for r in results]
    n_fibres = len(results[0].nodes) if results else 0
    body = [np.array([p[0][f] for p in per_step]) for f in range(n_fibres)]
    fibre = [np.array([p[1][f] for p in per_step]) for f in range(n_fibres)]
    return ContactMap(body=body, fibre=fibre)


@dataclass(frozen=True)
class Jump:
    """A discontinuity: a change between two consecutive steps far above the usual one.

    Attributes
    ----------
    step : int
        The step after the jump (the change is from ``step - 1``).
    fibre : str
    quantity : str
        ``"force"`` or ``"length"``.
    before, after : float
    ratio : float
        The change over the median change of that fibre's series.
    contacts : str
        The contacts of the fibre that changed between the two steps.
    """

    step: int
    fibre: str
    quantity: str
    before: float
    after: float
    ratio: float
    contacts: str


def jumps_in(values: np.ndarray, factor: float = JUMP_FACTOR) -> tuple[np.ndarray, np.ndarray]:
    """Where a series changes by more than ``factor`` times its median change.

    Parameters
    ----------
    values : (steps,) float
        NaN where a step failed (changes into or out of it are left out).
    factor : float

    Returns
    -------
    index : (k,) int
        ``i`` for a jump from ``values[i - 1]`` to ``values[i]``.
    ratio : (k,) float
        Each jump's change over the median change.
    """
    change = np.abs(np.diff(np.asarray(values, float)))
    ok = np.isfinite(change)
    if ok.sum() < 2:
        return np.zeros(0, int), np.zeros(0)
    median = float(np.median(change[ok]))
    scale = float(np.nanmax(np.abs(values)))
    floor = max(factor * median, JUMP_FLOOR * scale)
    index = np.flatnonzero(ok & (change > floor))
    with np.errstate(divide="ignore"):
        ratio = change[index] / median if median > 0 else np.full(len(index), np.inf)
    return index + 1, ratio


def _runs(nodes: np.ndarray) -> str:
    """Node numbers as ranges, e.g. ``"3-5, 9"``."""
    out, start = [], None
    for i, k in enumerate(nodes):
        if start is None:
            start = k
        if i + 1 == len(nodes) or nodes[i + 1] != k + 1:
            out.append(f"{start}" if start == k else f"{start}-{k}")
            start = None
    return ", ".join(out)


def contact_change(before: np.ndarray, after: np.ndarray, names) -> list[str]:
    """What changed in one fibre's contacts with one kind of partner between two steps.

    Parameters
    ----------
    before, after : (n,) int
        Per node: the partner touched (an index into ``names``), -1 for none.
    names : list of str

    Returns
    -------
    list of str
        E.g. ``["talus +nodes 12-14", "TiCa2 -nodes 20"]``.
    """
    out = []
    for p, name in enumerate(names):
        gained = np.flatnonzero((after == p) & (before != p))
        lost = np.flatnonzero((before == p) & (after != p))
        if len(gained):
            out.append(f"{name} +nodes {_runs(gained)}")
        if len(lost):
            out.append(f"{name} -nodes {_runs(lost)}")
    return out


def find_jumps(series: FibreSeries, contacts: ContactMap, fibre_names, body_names) -> list[Jump]:
    """Every discontinuity in the fibres' forces and lengths, with the contacts that changed.

    Parameters
    ----------
    series : FibreSeries
    contacts : ContactMap
    fibre_names, body_names : list of str

    Returns
    -------
    list of Jump
        In step order.
    """
    out = []
    for f, name in enumerate(fibre_names):
        for quantity, values in (("force", series.force[f]), ("length", series.length[f])):
            index, ratio = jumps_in(values)
            for i, q in zip(index, ratio, strict=True):
                changed = contact_change(
                    contacts.body[f][i - 1], contacts.body[f][i], body_names
                ) + contact_change(contacts.fibre[f][i - 1], contacts.fibre[f][i], fibre_names)
                out.append(
                    Jump(
                        step=int(series.steps[i]),
                        fibre=str(name),
                        quantity=quantity,
                        before=float(values[i - 1]),
                        after=float(values[i]),
                        ratio=float(q),
                        contacts="; ".join(changed) or "none",
                    )
                )
    return sorted(out, key=lambda j: (j.step, j.fibre, j.quantity))
