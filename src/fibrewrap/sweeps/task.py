"""One sample, one task: the whole motion of a sample's scene, solved as ``fibrewrap run`` does.

:func:`run_sample` runs on a Dask worker (or in this process): it solves every step of
the scene with :func:`fibrewrap.simulate.iter_steps`, warm-started step by step, against
the bodies' leaf spheres built once for the whole sweep, and returns the sample's rows
(one per step and fibre, one per step and body) with its status.  It never raises: a
failure is the sample's status and reason.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
import warnings
from dataclasses import replace

import numpy as np

from ..scene.bodies import Body, build_bodies
from ..scene.schema import Scene
from ..simulate import attachments, body_poses, iter_steps, rest_lengths

OK, NOT_CONVERGED, INVALID, ERROR, LOST = "ok", "not converged", "invalid", "error", "lost"
STATUSES = (OK, NOT_CONVERGED, INVALID, ERROR, LOST)
"""A sample's status: every step converged; some did not; its scene was refused; the task
raised (a bug); the workers running it died more often than the scheduler allows."""
DONE = (OK, NOT_CONVERGED, INVALID, ERROR)
"""Statuses of finished samples (``--resume`` redoes the others)."""

FIBRE_COLUMNS = (
    "step", "fibre", "converged", "length", "straight_length", "rest_length", "strain",
    "max_force", "nodes_touching_fibre", "nodes_touching_body", "energy", "iterations",
    "max_penetration", "kkt_residual", "pierced", "max_link_ratio", "min_curvature",
)  # fmt: skip
"""Columns of a sample's rows per step and fibre (lengths in the scene unit, forces N)."""
BODY_COLUMNS = ("step", "body", "converged", "fx", "fy", "fz", "mx", "my", "mz")
"""Columns of a sample's rows per step and body (N; N * scene unit, world frame)."""
MAX_WARNINGS = 20
"""Distinct warnings a sample keeps (in its part's status)."""
STEP_FIELDS = ("energy", "iterations", "max_penetration", "kkt_residual", "pierced",
               "max_link_ratio", "min_curvature")  # fmt: skip


def shared_bodies(bodies: list[Body]) -> list[Body]:
    """The bodies as the workers get them: leaf spheres and meshes, without the trees' levels
    above the leaves (a solve needs the leaves, and the meshes for ``contact = "mesh"``)."""
    return [replace(b, tree=None) for b in bodies]


def _sample_bodies(scene: Scene, shared: list[Body]) -> list[Body]:
    """The sweep's bodies, with the exact-sphere bodies built from this sample's scene."""
    out = []
    for spec, body in zip(scene.bodies, shared, strict=True):
        if spec.sphere_radius is not None:  # its centre or radius may be sampled
            body = build_bodies(scene, [(spec, None, "")])[0]
        out.append(body)
    return out


def _max_force(tension: np.ndarray) -> float:
    return float(np.max(tension)) if np.all(np.isfinite(tension)) else float("nan")


def _step_rows(scene, r, rest: np.ndarray, fibres: dict, bodies: dict) -> None:
    """Append one StepResult's rows to the column lists ``fibres`` and ``bodies``."""
    origins, inserts = attachments(scene, body_poses(scene, r.step))
    straight = np.linalg.norm(inserts - origins, axis=1)
    for f, spec in enumerate(scene.fibres):
        length = float(np.sum(r.lengths[f]))
        row = {
            "step": r.step,
            "fibre": spec.name,
            "converged": bool(r.converged),
            "length": length,
            "straight_length": float(straight[f]),
            "rest_length": float(rest[f]),
            "strain": length / float(rest[f]) - 1.0,
            "max_force": _max_force(np.asarray(r.tensions[f])),
            "nodes_touching_fibre": int(np.sum(r.node_contact_fibre[f])),
            "nodes_touching_body": int(np.sum(r.node_contact_body[f])),
            **{k: getattr(r, k) for k in STEP_FIELDS},
        }
        for k in FIBRE_COLUMNS:
            fibres[k].append(row[k])
    for b, spec in enumerate(scene.bodies):
        values = [r.step, spec.name, bool(r.converged), *(float(v) for v in r.body_forces[b])]
        for k, v in zip(BODY_COLUMNS, values, strict=True):
            bodies[k].append(v)


def _where() -> str:
    """The worker's address, or this host and process."""
    try:
        from distributed import get_worker  # noqa: PLC0415

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def run_sample(scene: Scene, bodies: list[Body]) -> dict:
    """Solve every step of one sample's scene; its rows and status.

    Parameters
    ----------
    scene : Scene
        The sample's scene (:func:`fibrewrap.sweeps.scenes.load_sample`).
    bodies : list of Body
        The sweep's bodies (:func:`shared_bodies`); exact spheres are rebuilt from the scene.

    Returns
    -------
    dict
        ``status`` (:data:`OK` or :data:`NOT_CONVERGED`, :data:`ERROR` if it raised),
        ``reason`` (one line, "" when ok), ``detail`` (a traceback for an error),
        ``steps``, ``steps_converged``, ``solve_s`` (the solves' wall time, s), ``task_s``
        (the task's), ``cpu_s`` (the task's CPU time, s), ``worker``, ``warnings`` (the
        distinct warnings of its solves, at most :data:`MAX_WARNINGS`), and the rows:
        ``fibres`` and ``bodies``, dicts of columns (:data:`FIBRE_COLUMNS`,
        :data:`BODY_COLUMNS`) as numpy arrays.
    """
    from threadpoolctl import threadpool_limits  # noqa: PLC0415

    t0, cpu0 = time.perf_counter(), time.thread_time()
    fibres = {k: [] for k in FIBRE_COLUMNS}
    rows_b = {k: [] for k in BODY_COLUMNS}
    failed, solve_s, n = [], 0.0, 0
    out = {"status": OK, "reason": "", "detail": "", "worker": _where()}
    caught: list = []
    try:
        # one BLAS thread a worker: the Newton systems are small (see fibrewrap.cli.main);
        # warnings are the sample's (a worker's stderr is not above the sweep's bar)
        with (
            threadpool_limits(limits=1, user_api="blas"),
            warnings.catch_warnings(record=True) as caught,
        ):
            warnings.simplefilter("default")  # each once per place in the code
            rest = rest_lengths(scene)
            for r in iter_steps(scene, _sample_bodies(scene, bodies)):
                _step_rows(scene, r, rest, fibres, rows_b)
                solve_s += r.time_s
                n += 1
                if not r.converged:
                    failed.append((r.step, " ".join(r.message.split())))
    except Exception as exc:  # a bug: the sample records it, the sweep goes on
        out.update(status=ERROR, reason=f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                   detail="".join(traceback.format_exception(exc)))  # fmt: skip
    if failed and out["status"] == OK:
        steps = ", ".join(str(s) for s, _ in failed[:5]) + (", ..." if len(failed) > 5 else "")
        which = f"step {steps}" if len(failed) == 1 else f"{len(failed)} steps ({steps})"
        out.update(status=NOT_CONVERGED, reason=f"{which} did not converge "
                   f"(step {failed[0][0]}: {failed[0][1]})")  # fmt: skip
    out.update(
        warnings=list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))[
            :MAX_WARNINGS
        ],
        steps=n,
        steps_converged=n - len(failed),
        solve_s=solve_s,
        task_s=time.perf_counter() - t0,
        cpu_s=time.thread_time() - cpu0,
        fibres={k: np.asarray(v) for k, v in fibres.items()},
        bodies={k: np.asarray(v) for k, v in rows_b.items()},
    )
    return out
