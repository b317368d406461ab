"""Run a scene file into a results folder: ``fibrewrap run`` and ``fibrewrap demo``.

:func:`run_scene` validates the input, takes the folder's lock, builds (or reads from
the cache) the sphere trees, solves the steps with :func:`fibrewrap.simulate.iter_steps`,
writes each step as it finishes through :mod:`fibrewrap.results.store` and draws the
figure and the report from the step results it holds in memory.  It returns a
:class:`RunSummary`.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ._validation import check_bodies
from ._version import __version__
from .errors import InputError
from .results import outputs, store
from .results.tables import StepTables, fibres_columns, steps_columns
from .scene.bodies import Body, build_bodies, load_bodies
from .scene.schema import Scene, load_scene
from .simulate import StepResult, attachments, body_poses, iter_steps, to_world
from .solve.warmup import warm_up

TABLES = ("steps.csv", "nodes.csv", "segments.csv", "fibres.csv", "forces.csv")


@dataclass(frozen=True)
class RunTotals:
    """The totals of a run (every step, the resumed ones too).

    Attributes
    ----------
    steps, steps_converged : int
    solve_time_s : float
        Wall-clock time of all solves, s.
    median_step_ms : float
    max_penetration, max_kkt_residual : float
        The worst certificate over the steps (scene unit; N).
    max_pierced : int
        The most pierced segments in a step.
    min_curvature : float
        The smallest second-order eigenvalue over the steps (NaN if none converged).
    steps_with_fibre_fibre_contact, steps_with_fibre_body_contact : int
    """

    steps: int
    steps_converged: int
    solve_time_s: float
    median_step_ms: float
    max_penetration: float
    max_kkt_residual: float
    max_pierced: int
    min_curvature: float
    steps_with_fibre_fibre_contact: int
    steps_with_fibre_body_contact: int


@dataclass(frozen=True)
class RunSummary:
    """What a run did: the content of ``result.json``, and the step results.

    Attributes
    ----------
    out_dir : Path
        The results folder.
    scene : dict
        ``path``, ``units``, ``digest`` and ``text`` of the scene file.
    versions, machine : dict
    bodies : tuple of dict
        ``name``, ``leaf_spheres``, ``tree`` (built, cache, file, sphere), ``repair``.
    fibres : tuple of str
    totals : RunTotals
    figure_step : int
    files : dict of str to str
        The paths of everything written.
    command : str
    first_step : int
        The first step this run solved (> 0 for a resume).
    steps : tuple of StepResult
        Every step, in order (not in ``result.json``).
    timings : dict of str to float
        Seconds spent on ``solve``, ``depths`` (the straight lines' depths, the ``.sto``
        files), ``pictures``, ``animation`` and ``report``.
    """

    out_dir: Path
    scene: dict
    versions: dict
    machine: dict
    bodies: tuple
    fibres: tuple
    totals: RunTotals
    figure_step: int
    files: dict
    command: str
    first_step: int = 0
    steps: tuple = field(default=(), repr=False, compare=False)
    timings: dict = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        """0 when every step converged, else 1."""
        return 0 if self.totals.steps_converged == self.totals.steps else 1

    def as_dict(self) -> dict:
        """The content of ``result.json`` as plain data."""
        return {
            "scene": dict(self.scene),
            "versions": dict(self.versions),
            "machine": dict(self.machine),
            "bodies": [dict(b) for b in self.bodies],
            "fibres": list(self.fibres),
            "totals": asdict(self.totals),
            "figure_step": self.figure_step,
            "first_step": self.first_step,
            "files": dict(self.files),
            "command": self.command,
            "timings": dict(self.timings),
        }

    def to_json(self) -> str:
        """``result.json``: :meth:`as_dict` as indented JSON (NaN as ``NaN``)."""
        return json.dumps(self.as_dict(), indent=2)


def scene_label(scene: Scene) -> str:
    """A short name for a scene: its file name, or its folder's for a file named scene.toml."""
    return scene.path.parent.name if scene.path.stem == "scene" else scene.path.stem


def _meshes_world(bodies: list[Body], poses: np.ndarray):
    """[(vertices (v, 3), faces (f, 3))] of every body at ``poses``, world frame."""
    return [
        (to_world(p, np.asarray(b.mesh.vertices)), np.asarray(b.mesh.faces))
        for b, p in zip(bodies, poses, strict=True)
    ]


def _straight(scene: Scene, step: int) -> np.ndarray:
    origins, inserts = attachments(scene, body_poses(scene, step))
    return np.linalg.norm(inserts - origins, axis=1)


def _worst(values: np.ndarray, pick) -> float:
    finite = values[np.isfinite(values)]
    return float(pick(finite)) if len(finite) else float("nan")


def _totals(steps: dict) -> RunTotals:
    return RunTotals(
        steps=int(len(steps["step"])),
        steps_converged=int(np.sum(steps["converged"] > 0)),
        solve_time_s=float(np.sum(steps["time_s"])),
        median_step_ms=float(1e3 * np.median(steps["time_s"])),
        max_penetration=_worst(steps["max_penetration"], np.max),
        max_kkt_residual=_worst(steps["kkt_residual"], np.max),
        max_pierced=int(np.max(steps["pierced"])),
        min_curvature=_worst(steps["min_curvature"], np.min),
        steps_with_fibre_fibre_contact=int(np.sum(steps["contacts_fibre_fibre"] > 0)),
        steps_with_fibre_body_contact=int(np.sum(steps["contacts_fibre_body"] > 0)),
    )


@contextlib.contextmanager
def _messages_above_bars():
    """Print warnings with ``tqdm.write``: on their own line, above any progress bar."""
    previous = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        text = warnings.formatwarning(message, category, filename, lineno, line).rstrip()
        tqdm.write(text, file=sys.stderr)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


def _plan(out: Path, scene: Scene, resume: bool, force: bool) -> tuple[str, str]:
    """How to write into ``out``: (mode, kind of what is there); call with the lock held.

    mode: ``new`` (write in place into a missing or empty folder), ``replace`` (write
    beside, swap in at the end) or ``resume`` (continue in place).
    """
    kind, info = store.inspect_out(out)
    if kind == "file":
        raise InputError(f"{out}: --out: expected a folder, got a file")
    if resume:
        if kind != "results":
            raise InputError(f"{out}: --resume: expected the output folder of an earlier run")
        if info.get("scene_digest") != scene.digest:
            raise InputError(f"{out}: --resume: expected results of this scene, found another's")
        return "resume", kind
    if kind in ("missing", "empty"):
        return "new", kind
    if force or (kind == "results" and info.get("scene_digest") == scene.digest):
        return "replace", kind
    what = "another scene's results" if kind == "results" else "files not from fibrewrap"
    raise InputError(
        f"{out}: --out: expected a new folder or this scene's results, found {what}; "
        "choose another folder, or give --force to replace it"
    )


def run_scene(
    scene_path,
    out_dir,
    *,
    quiet: bool = False,
    resume: bool = False,
    force: bool = False,
    figure_step: int | None = None,
    title: str | None = None,
    cache_dir=None,
    workers: int | None = None,
    animation: bool = True,
) -> RunSummary:
    """Run a scene file and write every result into ``out_dir``.

    Validates the scene and reads its meshes before anything is written, takes the
    folder's lock, builds (or reads from the cache) the sphere trees, solves every step,
    writing each as it finishes (``state/step_NNNN.npz``, ``vtk/step_NNNN.vtp``, then the
    CSV rows), then writes ``vtk/steps.pvd``, ``figure.png``, ``pictures/``, the
    animation, ``report.html`` and, last, ``result.json``.  A folder with earlier results
    is replaced only once the new run is complete (:mod:`fibrewrap.results.store`).

    Parameters
    ----------
    scene_path : str or Path
    out_dir : str or Path
        The results folder: missing, empty, or holding results of this scene (replaced);
        anything else needs ``force``.
    quiet : bool
        No progress bars, no timings (messages are still printed).
    resume : bool
        Continue a run in ``out_dir`` that was cut short (same scene), after the last
        step that is complete in every file; the steps already there are read once.
    force : bool
        Replace whatever ``out_dir`` holds.
    figure_step : int or None
        The middle column of ``figure.png`` (with the first and the last step);
        default: the middle step.
    title : str or None
        Title of the report.
    cache_dir : str or Path or None
        Where the sphere trees are cached; default ``out_dir/cache``.
    workers : int or None
        Processes for building trees (default: the number of cores).
    animation : bool
        Write ``animation.mp4`` and ``animation.gif`` (``--no-animation``: False).

    Returns
    -------
    RunSummary

    Raises
    ------
    InputError
        Bad input (the CLI's exit code 2).
    EnvError, OSError
        The folder is in use, the disk is full, a permission (exit code 3).
    """
    # 1. everything that can be wrong with the input is found before anything is written
    if str(out_dir) == "":
        raise InputError("--out: expected a folder, got an empty string")
    if resume and force:
        raise InputError("--resume, --force: expected one of them, got both")
    scene = load_scene(scene_path)
    # the solver's compiled kernels load while the meshes and trees are read, and the
    # rendering probe runs on the other core
    loading = warm_up()
    outputs.prepare()
    try:
        return _run_read(scene, out_dir, quiet=quiet, resume=resume, force=force,
                         figure_step=figure_step, title=title, cache_dir=cache_dir,
                         workers=workers, animation=animation)  # fmt: skip
    finally:
        loading.join()  # a run, refused or done, leaves no thread of its own running


def _run_read(scene: Scene, out_dir, *, quiet, resume, force, figure_step, title, cache_dir,
              workers, animation) -> RunSummary:  # fmt: skip
    """:func:`run_scene` once its scene is read: the meshes read and checked, then the run."""
    loaded = load_bodies(scene)
    check_bodies(scene, loaded)
    n_steps = scene.motion.n_steps
    if figure_step is not None and not 0 <= figure_step < n_steps:
        raise InputError(
            f"--figure-step: expected a step from 0 to {n_steps - 1}, got {figure_step}"
        )
    out = Path(os.path.abspath(out_dir))
    _plan(out, scene, resume, force)  # refused before a lock file is made beside it
    if not out.parent.is_dir():
        out.parent.mkdir(parents=True, exist_ok=True)

    # 2. one run a folder at a time
    with store.FolderLock(out):
        store.remove_stale(out)
        mode, kind = _plan(out, scene, resume, force)  # again, now that no other run can write
        folder = store.staging_path(out) if mode == "replace" else out
        if cache_dir is None:
            keep_cache = mode == "replace" and kind == "results"
            cache_dir = out / "cache" if mode != "replace" or keep_cache else folder / "cache"
        try:
            summary = _run_into(
                scene, loaded, out, folder, mode, Path(cache_dir), quiet, figure_step, title,
                workers, animation,
            )  # fmt: skip
            if mode == "replace":
                old_cache, new_cache = out / "cache", folder / "cache"
                if old_cache.is_dir() and not new_cache.exists():
                    os.rename(old_cache, new_cache)
                store.swap_into_place(folder, out)
        except BaseException:
            # a failed new run leaves a partial run (resumable); a failed replacement
            # leaves the earlier results as they were
            if mode == "replace":
                shutil.rmtree(folder, ignore_errors=True)
            raise
    return summary


def _run_into(scene, loaded, out, folder, mode, cache_dir, quiet, figure_step, title,
              workers, animation=True) -> RunSummary:  # fmt: skip
    """Solve and write the run into ``folder`` (``out`` itself or its staging folder)."""
    fibre_sizes = [(f.name, f.spheres) for f in scene.fibres]
    body_names = [b.name for b in scene.bodies]
    earlier: list[StepResult] = []
    start_warm = None
    if mode == "resume":
        store.remove_summary(folder)
        rec = store.recover(folder, fibre_sizes, body_names)
        if rec.dropped:
            tqdm.write(
                f"fibrewrap: --resume: dropped the incomplete tail after step {rec.n_steps - 1}"
                f" ({', '.join(rec.dropped[:5])}{', ...' if len(rec.dropped) > 5 else ''})",
                file=sys.stderr,
            )
        earlier = store.load_steps(folder, fibre_sizes, body_names)
        ok = [r.step for r in earlier if r.converged]
        if ok:
            start_warm = store.read_warm_state(folder, ok[-1])
    else:
        folder.mkdir(parents=True, exist_ok=True)
    store.write_marker(folder, scene.digest, __version__)
    (folder / "vtk").mkdir(exist_ok=True)
    (folder / "state").mkdir(exist_ok=True)
    start_step = len(earlier)

    with _messages_above_bars():
        # sphere trees, cached
        bar = tqdm(total=len(loaded), desc="sphere trees", disable=quiet, unit="body", leave=False)

        def tree_progress(label: str) -> None:
            bar.set_postfix_str(label)
            bar.update(1)

        try:
            bodies = build_bodies(
                scene, loaded, cache_dir=cache_dir, progress=tree_progress, workers=workers
            )
        finally:
            bar.close()
        warm_up().join()  # before the first step calls the kernels

        # the steps, each written as soon as it is solved
        results = list(earlier)
        names = [f for f, _ in fibre_sizes]
        tables = StepTables(folder, names, body_names, append=mode == "resume")
        steps_bar = tqdm(total=scene.motion.n_steps, initial=start_step, desc="steps",
                         disable=quiet, unit="step")  # fmt: skip
        try:
            for r in iter_steps(scene, bodies, start_step=start_step, start_warm=start_warm):
                poses = body_poses(scene, r.step)
                if r.warm is not None:
                    store.write_warm_state(folder, r.warm)
                store.atomic_save(
                    store.vtp_path(folder, r.step),
                    lambda tmp, r=r, poses=poses: _write_vtp(tmp, r, bodies, poses),
                )
                tables.write(r, _straight(scene, r.step))
                results.append(r)
                if not r.converged:
                    tqdm.write(
                        f"fibrewrap: step {r.step} did not converge: {r.message}",
                        file=sys.stderr,
                    )
                steps_bar.set_postfix_str(
                    f"{'ok' if r.converged else 'FAILED'} {1e3 * r.time_s:.1f} ms"
                )
                steps_bar.update(1)
        finally:
            tables.close()
            steps_bar.close()
        store.fsync_dir(folder / "vtk")
        store.fsync_dir(folder / "state")
        return _finish(scene, bodies, out, folder, results, figure_step, title, start_step,
                       quiet, animation)  # fmt: skip


def _write_vtp(tmp: Path, r, bodies, poses) -> None:
    from .results.vtk import write_step_vtp  # noqa: PLC0415

    write_step_vtp(tmp, r, _meshes_world(bodies, poses))


def _write_straight_and_sto(scene, bodies, folder, results, fibres) -> np.ndarray:
    """``straight.csv`` (its depths also into ``fibres``), ``lengths.sto``, ``forces.sto``.

    Returns
    -------
    (steps, fibres) float
        The straight line's depth into bone at each step, scene unit.
    """
    from .results.sto import write_sto_files  # noqa: PLC0415
    from .results.straight import step_depths  # noqa: PLC0415

    depths = step_depths(scene, bodies, results)
    fibres["straight_depth"] = depths.reshape(-1)  # fibres_columns' order: step, then fibre
    store.atomic_write_text(folder / "straight.csv", straight_csv(fibres))
    names = [f.name for f in scene.fibres]
    write_sto_files(folder, results, names, scene.units, scene.coordinate, scene.motion.n_steps)
    return depths


def straight_csv(fibres: dict) -> str:
    """``straight.csv``: step, fibre, straight_length, straight_depth (scene unit)."""
    lines = ["step,fibre,straight_length,straight_depth"]
    for s, f, length, depth in zip(fibres["step"], fibres["fibre"], fibres["straight_length"],
                                   fibres["straight_depth"], strict=True):  # fmt: skip
        lines.append(f"{int(s)},{f},{float(length)!r},{float(depth)!r}")
    return "\n".join(lines) + "\n"


def _totals_table(scene, t: RunTotals) -> dict:
    """The report's totals: label -> text."""
    return {
        "scene": scene.path.name,
        "steps converged": f"{t.steps_converged} of {t.steps}",
        "solve time": f"{t.solve_time_s:.3f} s (median {t.median_step_ms:.2f} ms a step)",
        "max penetration": f"{t.max_penetration:.3g} {scene.units}",
        "max KKT residual": f"{t.max_kkt_residual:.3g} N",
        "pierced segments (most in a step)": f"{t.max_pierced}",
        "smallest curvature (>= 0: minima)": f"{t.min_curvature:.3g} N/{scene.units}",
        "machine": f"{os.cpu_count()} cores",
    }


def _finish(scene, bodies, out, folder, results, figure_step, title, first_step, quiet=True,
            animation=True) -> RunSummary:  # fmt: skip
    """Series, pictures, animation, report and result.json, from the step results in memory."""
    import scipy  # noqa: PLC0415
    import trimesh  # noqa: PLC0415

    from .results.outputs import Run, write_outputs  # noqa: PLC0415
    from .results.vtk import write_pvd  # noqa: PLC0415

    steps = steps_columns(results)
    vtk_files = [(r.step, store.vtp_path(folder, r.step)) for r in results]
    pvd = folder / "vtk" / "steps.pvd"
    store.atomic_save(pvd, lambda tmp: write_pvd(tmp, vtk_files))
    fig_step = figure_step if figure_step is not None else (len(results) - 1) // 2
    t = _totals(steps)
    straight = [_straight(scene, r.step) for r in results]
    fibres = fibres_columns(results, [f.name for f in scene.fibres], straight)
    t0 = time.perf_counter()
    depths = _write_straight_and_sto(scene, bodies, folder, results, fibres)
    t_depths = time.perf_counter() - t0
    made = write_outputs(
        Run(scene, bodies, results, folder, depths),
        title=title or f"fibrewrap: {scene_label(scene)}",
        figure_step=figure_step,
        quiet=quiet,
        animation=animation,
        totals=_totals_table(scene, t),
    )
    summary = RunSummary(
        out_dir=out,
        scene={
            "path": str(scene.path),
            "units": scene.units,
            "digest": scene.digest,
            "text": scene.path.read_text(),
        },
        versions={
            "fibrewrap": __version__,
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "trimesh": trimesh.__version__,
        },
        machine={"cores": os.cpu_count(), "platform": platform.platform()},
        bodies=tuple(
            {
                "name": b.name,
                "leaf_spheres": int(len(b.leaf_radii)),
                "tree": b.tree_source,
                "repair": b.repair,
            }
            for b in bodies
        ),
        fibres=tuple(f.name for f in scene.fibres),
        totals=t,
        figure_step=fig_step,
        files={
            **{f: str(out / f) for f in TABLES},
            "straight.csv": str(out / "straight.csv"),
            "lengths.sto": str(out / "lengths.sto"),
            "forces.sto": str(out / "forces.sto"),
            "vtk": str(out / "vtk" / pvd.name),
            **{k: str(out / Path(p).relative_to(folder)) for k, p in made.files.items()},
            "figure": str(out / "figure.png"),
            "report": str(out / "report.html"),
            "result": str(out / "result.json"),
        },
        command=" ".join(sys.argv),
        first_step=first_step,
        steps=tuple(results),
        timings={"solve": t.solve_time_s, "depths": t_depths, **made.timings},
    )
    store.atomic_write_text(folder / "result.json", summary.to_json())  # last: the run is done
    store.fsync_dir(folder)
    return summary
