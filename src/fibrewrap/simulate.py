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

import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from tqdm import tqdm

from ._validation import check_bodies
from ._version import __version__
from .errors import InputError
from .fibre import Fibre
from .results.figure import draw_step
from .results.report import write_report
from .results.tables import StepTables, read_nodes, read_table, truncate_after
from .results.vtk import write_pvd, write_step_vtp
from .scene.bodies import Body, build_bodies, load_bodies
from .scene.schema import Scene, load_scene
from .solve import solve_equilibrium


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


def _to_world(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ pose[:3, :3].T + pose[:3, 3]


def attachments(scene: Scene, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World origin and insertion points of every fibre, each (fibres, 3)."""
    origins = np.array([_to_world(poses[f.origin_body], f.origin_point) for f in scene.fibres])
    inserts = np.array(
        [_to_world(poses[f.insertion_body], f.insertion_point) for f in scene.fibres]
    )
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
    """Move the nodes that touched a body at the previous step rigidly with that body.

    A warm start from :func:`carry_nodes` alone leaves the nodes wrapped on a moving body
    behind it (inside it); a node in contact instead follows its body's motion, which keeps
    the start nearly feasible. A node touching several bodies follows the one pressing
    hardest. Nodes pressed against each other (fibre-fibre contacts, and chains of them)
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
    for j in rows[np.argsort(force[rows], kind="stable")]:
        b = int(contacts.body[j])
        rel = new_poses[b] @ np.linalg.inv(old_poses[b])
        for a in (node_a[j], node_a[j] + 1) if segment[j] else (node_a[j],):
            move[a] = rel[:3, :3] @ prev[a] + rel[:3, 3] - prev[a]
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


def _body_forces(res, fib_specs, origins, inserts, poses, obstacles, n_bodies) -> np.ndarray:
    """(bodies, 6): force and moment (about each body frame origin) the fibres put on each body."""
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
        point = centers[obstacle] + radii[obstacle] * normal  # the touching point on the body
        add(int(owner[obstacle]), point, -float(c.force[k]) * normal)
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
    start_nodes: list[np.ndarray] | None = None,
    start_nodes_step: int | None = None,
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
    start_nodes : list of (n_i, 3) float or None
        Equilibrium of step ``start_nodes_step`` to warm-start from; None: the straight line.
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

    last_nodes = start_nodes
    last_ends = None
    last_res = last_poses = None  # the previous solve, for its contacts and multipliers
    if start_nodes is not None and start_nodes_step is not None:
        last_ends = attachments(scene, body_poses(scene, start_nodes_step))
    for step in range(start_step, scene.motion.n_steps):
        poses = body_poses(scene, step)
        origins, inserts = attachments(scene, poses)
        centers = np.concatenate([_to_world(p, c) for p, c in zip(poses, local_c, strict=True)])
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
            np.array([_to_world(poses[b], p[None])[0] for b, p in f.via]).reshape(-1, 3)
            for f in scene.fibres
        ]
        x0 = None
        if last_nodes is not None and last_ends is not None:
            x0 = carry_nodes(last_nodes, last_ends, (origins, inserts))
            if last_res is not None:
                x0 = ride_bodies(x0, last_nodes, last_res.contacts, last_poses, poses)
        t0 = time.perf_counter()
        try:
            res = solve_equilibrium(
                fibres,
                obstacles=(centers, radii),
                obstacle_body=owner,
                x0=x0,
                warm=last_res,
                via=via,
                **options,
            )
            if not res.converged and x0 is not None:
                # a warm step that failed is solved again from a cold start of the same pose
                # before it is reported (a failed step is never the next step's start)
                cold = solve_equilibrium(fibres, obstacles=(centers, radii),
                                         obstacle_body=owner, via=via, **options)  # fmt: skip
                if cold.converged:
                    res = cold
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            # A failed step is recorded with its reason; the run goes on.
            yield _failed_step(step, time.perf_counter() - t0, str(exc), n_bodies, sizes)
            continue
        elapsed = time.perf_counter() - t0
        flags_f, flags_b = _contact_flags(res, sizes)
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
                res, scene.fibres, origins, inserts, poses, (centers, radii, owner), n_bodies
            ),
            contacts_fibre_fibre=int(np.sum(kinds == 0)),
            contacts_fibre_body=int(np.sum(kinds == 1)),
        )
        if result.converged:
            last_nodes, last_ends = list(result.nodes), (origins, inserts)
            last_res, last_poses = res, poses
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
        Passed to :func:`iter_steps` (``start_step``, ``start_nodes``, ``solve_options``).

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


def scene_label(scene: Scene) -> str:
    """A short name for a scene: its file name, or its folder's for a file named scene.toml."""
    return scene.path.parent.name if scene.path.stem == "scene" else scene.path.stem


def _meshes_world(bodies: list[Body], poses: np.ndarray):
    """[(vertices (v, 3), faces (f, 3))] of every body at ``poses``, world frame."""
    return [
        (_to_world(p, np.asarray(b.mesh.vertices)), np.asarray(b.mesh.faces))
        for b, p in zip(bodies, poses, strict=True)
    ]


def _pick_figure_step(steps_table: dict) -> int:
    """The step drawn by default: the most contacts, preferring steps with both kinds."""
    ff, fb = steps_table["contacts_fibre_fibre"], steps_table["contacts_fibre_body"]
    score = (ff > 0) * (fb > 0) * 1e6 + ff + fb
    score = np.where(steps_table["converged"] > 0, score, -1)
    return int(steps_table["step"][int(np.argmax(score))])


def run_scene(
    scene_path,
    out_dir,
    *,
    quiet: bool = False,
    resume: bool = False,
    figure_step: int | None = None,
    title: str | None = None,
) -> dict:
    """Run a scene file and write every result into ``out_dir``.

    Validates the scene and reads its meshes before anything is written, builds (or
    reads from ``out_dir/cache``) the sphere trees, solves every step, writing each as
    it finishes (CSV files and ``vtk/step_NNNN.vtp``), then writes ``vtk/steps.pvd``,
    ``figure.png``, ``result.json`` and ``report.html``.

    Parameters
    ----------
    scene_path : str or Path
    out_dir : str or Path
    quiet : bool
        No progress bars.
    resume : bool
        Continue a run in ``out_dir`` that was cut short (same scene), after its last step.
    figure_step : int or None
        The step drawn in ``figure.png``; default: the step with the most contacts.
    title : str or None
        Title of the report.

    Returns
    -------
    dict
        The content of ``result.json``.
    """
    # 1. everything that can be wrong with the input is found before anything is written
    scene = load_scene(scene_path)
    loaded = load_bodies(scene)
    check_bodies(scene, loaded)
    out = Path(out_dir)
    n_steps = scene.motion.n_steps
    if figure_step is not None and not 0 <= figure_step < n_steps:
        raise InputError(
            f"--figure-step: expected a step from 0 to {n_steps - 1}, got {figure_step}"
        )
    start_step, start_nodes, start_nodes_step = 0, None, None
    run_file = out / "run.json"
    if resume:
        if not run_file.is_file() or not (out / "steps.csv").is_file():
            raise InputError(f"{out}: --resume: expected the output folder of an earlier run")
        if json.loads(run_file.read_text()).get("scene_digest") != scene.digest:
            raise InputError(f"{out}: --resume: expected results of this scene, found another's")
        done = read_table(out / "steps.csv")
        if len(done["step"]):
            last = int(done["step"].max())
            truncate_after(out, last)
            start_step = last + 1
            ok = done["step"][done["converged"] > 0]
            if len(ok):
                start_nodes_step = int(ok.max())
                start_nodes = read_nodes(out, start_nodes_step, [f.name for f in scene.fibres])

    # 2. sphere trees, cached next to the output
    out.mkdir(parents=True, exist_ok=True)
    (out / "vtk").mkdir(exist_ok=True)
    bar = tqdm(total=len(loaded), desc="sphere trees", disable=quiet, unit="body", leave=False)

    def tree_progress(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    bodies = build_bodies(scene, loaded, cache_dir=out / "cache", progress=tree_progress)
    bar.close()
    run_file.write_text(json.dumps({"scene_digest": scene.digest, "version": __version__}))

    # 3. the steps, each written as soon as it is solved
    tables = StepTables(
        out, [f.name for f in scene.fibres], [b.name for b in scene.bodies], append=resume
    )
    steps_bar = tqdm(total=n_steps, initial=start_step, desc="steps", disable=quiet, unit="step")
    try:
        for r in iter_steps(
            scene,
            bodies,
            start_step=start_step,
            start_nodes=start_nodes,
            start_nodes_step=start_nodes_step,
        ):
            poses = body_poses(scene, r.step)
            origins, inserts = attachments(scene, poses)
            tables.write(r, np.linalg.norm(inserts - origins, axis=1))
            write_step_vtp(out / "vtk" / f"step_{r.step:04d}.vtp", r, _meshes_world(bodies, poses))
            steps_bar.set_postfix_str(
                f"{'ok' if r.converged else 'FAILED'} {1e3 * r.time_s:.1f} ms"
            )
            steps_bar.update(1)
    finally:
        tables.close()
        steps_bar.close()

    # 4. series, figure, totals and the report, from what is on disk
    steps = read_table(out / "steps.csv")
    vtk_files = [(int(s), out / "vtk" / f"step_{int(s):04d}.vtp") for s in steps["step"]]
    pvd = write_pvd(out / "vtk" / "steps.pvd", vtk_files)
    fig_step = figure_step if figure_step is not None else _pick_figure_step(steps)
    nodes = read_table(out / "nodes.csv")
    sel = nodes["step"] == fig_step
    per = [sel & (nodes["fibre"] == f.name) for f in scene.fibres]
    figure = draw_step(
        out / "figure.png",
        [np.column_stack([nodes[k][rows] for k in "xyz"]) for rows in per],
        [nodes["radius"][rows] for rows in per],
        [nodes["contact_fibre"][rows] > 0 for rows in per],
        [nodes["contact_body"][rows] > 0 for rows in per],
        _meshes_world(bodies, body_poses(scene, fig_step)),
        title=f"{scene_label(scene)}: step {fig_step} (lengths in {scene.units})",
    )
    converged = int(np.sum(steps["converged"] > 0))
    summary = {
        "scene": {
            "path": str(scene.path),
            "units": scene.units,
            "digest": scene.digest,
            "text": scene.path.read_text(),
        },
        "versions": {
            "fibrewrap": __version__,
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "trimesh": trimesh.__version__,
        },
        "machine": {"cores": os.cpu_count(), "platform": platform.platform()},
        "bodies": [
            {
                "name": b.name,
                "leaf_spheres": int(len(b.leaf_radii)),
                "tree": b.tree_source,
                "repair": b.repair,
            }
            for b in bodies
        ],
        "fibres": [f.name for f in scene.fibres],
        "totals": {
            "steps": int(len(steps["step"])),
            "steps_converged": converged,
            "solve_time_s": float(np.sum(steps["time_s"])),
            "median_step_ms": float(1e3 * np.median(steps["time_s"])),
            "max_penetration": float(np.nanmax(steps["max_penetration"])),
            "max_kkt_residual": float(np.nanmax(steps["kkt_residual"])),
            "max_pierced": int(np.nanmax(steps["pierced"])),
            "min_curvature": float(np.nanmin(steps["min_curvature"]))
            if np.isfinite(steps["min_curvature"]).any()
            else float("nan"),
            "steps_with_fibre_fibre_contact": int(np.sum(steps["contacts_fibre_fibre"] > 0)),
            "steps_with_fibre_body_contact": int(np.sum(steps["contacts_fibre_body"] > 0)),
        },
        "figure_step": fig_step,
        "files": {},
        "command": " ".join(sys.argv),
    }
    t = summary["totals"]
    report = write_report(
        out,
        title or f"fibrewrap: {scene_label(scene)}",
        {
            "scene": scene.path.name,
            "steps converged": f"{converged} of {t['steps']}",
            "solve time": f"{t['solve_time_s']:.3f} s (median {t['median_step_ms']:.2f} ms a step)",
            "max penetration": f"{t['max_penetration']:.3g} {scene.units}",
            "max KKT residual": f"{t['max_kkt_residual']:.3g} N",
            "pierced segments (most in a step)": f"{t['max_pierced']}",
            "smallest curvature (>= 0: minima)": f"{t['min_curvature']:.3g} N/{scene.units}",
            "machine": f"{os.cpu_count()} cores",
        },
        figure,
    )
    files = ["steps.csv", "nodes.csv", "segments.csv", "fibres.csv", "forces.csv"]
    summary["files"] = {
        **{f: str(out / f) for f in files},
        "vtk": str(pvd),
        "figure": str(figure),
        "report": str(report),
        "result": str(out / "result.json"),
    }
    (out / "result.json").write_text(json.dumps(summary, indent=2))
    return summary
