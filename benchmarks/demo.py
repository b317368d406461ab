"""Benchmark of the ankle drawer demo's 61 steps: solve time, iterations and where they go.

Builds (or reads from ``--cache``) the demo's sphere trees, then solves the steps with
:func:`fibrewrap.simulate.iter_steps`, as ``fibrewrap demo`` does, without writing files.
Prints the totals (solve time, the cold first step, the median warm step), iterations,
contact searches (cycles), the warm steps that carried the last step's candidates without
any search, inertia retries, the certificate, and the slowest steps. ``--refine K`` solves
the same drawer sampled K times finer (each step's body motion split into K, translations
and rotations interpolated): smaller steps, which the carried candidates serve.
``--contact leaves|mesh|both`` picks the contact model (``[solver] contact``); each also
reports the largest step change of a fibre's force over its median change, and how far the
nodes in contact with a bone sit from its mesh beyond their radius.

Run:  OPENBLAS_NUM_THREADS=1 python benchmarks/demo.py [--cache DIR] [--refine K]
      [--contact leaves|mesh|both] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402

from fibrewrap.cli import demo_scene  # noqa: E402
from fibrewrap.contact.triangles import closest_point_triangle  # noqa: E402
from fibrewrap.scene import build_bodies, load_bodies, load_scene  # noqa: E402
from fibrewrap.simulate import body_poses, iter_steps, to_world  # noqa: E402
from fibrewrap.solve.warmup import warm_up  # noqa: E402
from solver import machine  # noqa: E402  (benchmarks/solver.py: one machine line)


def refined(poses: np.ndarray, k: int) -> np.ndarray:
    """(steps, bodies, 4, 4) poses sampled ``k`` times finer: (steps - 1) k + 1 steps."""
    n, nb = poses.shape[:2]
    t = np.arange((n - 1) * k + 1) / k
    out = np.tile(np.eye(4), (len(t), nb, 1, 1))
    for b in range(nb):
        slerp = Slerp(np.arange(n), Rotation.from_matrix(poses[:, b, :3, :3]))
        out[:, b, :3, :3] = slerp(t).as_matrix()
        for c in range(3):
            out[:, b, c, 3] = np.interp(t, np.arange(n), poses[:, b, c, 3])
    return out


def force_jump(steps) -> tuple[float, int, int]:
    """(ratio, step, fibre): the largest change of a fibre's force between two steps over
    that fibre's median change, and where."""
    F = np.array([[float(np.max(v)) for v in s.tensions] for s in steps])
    d = np.abs(np.diff(F, axis=0))
    ratio = d / np.maximum(np.median(d, axis=0), 1e-300)
    i, f = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return float(ratio[i, f]), int(i + 1), int(f)


def mesh_gaps(scene, bodies, steps) -> np.ndarray:
    """How far beyond its radius from the bone's mesh each fibre-bone contact point on the
    fibre's axis sits (a node, or a segment's point at its parameter s), at every step,
    length unit: the wrap's clearance from the real bone."""
    out = []
    for s in steps:
        if s.warm is None:
            continue
        c = s.warm.contacts
        poses = body_poses(scene, s.step)
        for j in np.flatnonzero(np.asarray(c["kind"]) == 1):
            b, f, i = int(c["body"][j]), int(c["fibre_a"][j]), int(c["node_a"][j])
            x, t = s.nodes[f], float(c["segment_s"][j])
            p = (1.0 - t) * x[i] + t * x[i + 1] if c["segment"][j] else x[i]
            tri = to_world(poses[b], np.asarray(bodies[b].mesh.triangles).reshape(-1, 3))
            tri = tri.reshape(-1, 3, 3)
            y = closest_point_triangle(np.repeat(p[None], len(tri), 0), tri)[0]
            out.append(float(np.linalg.norm(y - p, axis=1).min() - s.radii[f][i]))
    return np.array(out)


def run(cache: Path, refine: int = 1, contact: str = "leaves") -> dict:
    scene = load_scene(demo_scene())
    if refine > 1:
        motion = dataclasses.replace(scene.motion, poses=refined(scene.motion.poses, refine))
        scene = dataclasses.replace(scene, motion=motion, coordinate=None)  # steps renumbered
    scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, contact=contact))
    loading = warm_up()  # as a run does: the compiled kernels load while the meshes are read
    bodies = build_bodies(scene, load_bodies(scene), cache_dir=cache)
    loading.join()
    steps = list(iter_steps(scene, bodies))
    jump, jump_step, jump_fibre = force_jump(steps)
    gaps = mesh_gaps(scene, bodies, steps)
    t = [s.time_s for s in steps]
    warm = steps[1:]
    slow = sorted(steps, key=lambda s: s.time_s, reverse=True)[:5]
    return {
        "contact": contact,
        "force_jump": jump,
        "force_jump_at": (jump_step, scene.fibres[jump_fibre].name),
        "contact_gap_median": float(np.median(gaps)),
        "contact_gap_max": float(gaps.max()),
        "steps": len(steps),
        "converged": sum(s.converged for s in steps),
        "solve_s": sum(t),
        "first_step_ms": 1e3 * t[0],
        "median_warm_ms": 1e3 * statistics.median(s.time_s for s in warm),
        "iterations": sum(s.iterations for s in steps),
        "median_warm_iterations": statistics.median(s.iterations for s in warm),
        "cycles": sum(s.cycles for s in steps),
        "carried_steps": sum(s.cycles == 0 for s in warm),
        "inertia_retries": sum(s.inertia_retries for s in steps),
        "max_pierced": max(s.pierced for s in steps),
        "min_curvature": min(s.min_curvature for s in steps),
        "slowest": [(s.step, round(1e3 * s.time_s, 1), s.iterations, s.cycles) for s in slow],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(tempfile.gettempdir()) / "fibrewrap-demo-trees"
    p.add_argument("--cache", type=Path, default=default, help="tree cache (default: %(default)s)")
    p.add_argument("--refine", type=int, default=1, help="sample the motion K times finer")
    p.add_argument("--contact", choices=("leaves", "mesh", "both"), default="both")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    models = ("leaves", "mesh") if args.contact == "both" else (args.contact,)
    runs = [run(args.cache, args.refine, m) for m in models]
    if args.json:
        print(json.dumps(runs, indent=2))
        return 0
    print(machine())
    for r in runs:
        report(r)
    return 0


def report(r: dict) -> None:
    """Print one run's summary."""
    print(
        f"contact = {r['contact']}: largest force change {r['force_jump']:.1f} x the median "
        f"(step {r['force_jump_at'][0]}, {r['force_jump_at'][1]}); bone contacts sit "
        f"{1e3 * r['contact_gap_median']:.1f} um (median), "
        f"{1e3 * r['contact_gap_max']:.1f} um (max) beyond the radius from the mesh"
    )
    print(f"{r['converged']} of {r['steps']} steps converged; solve time {r['solve_s']:.2f} s "
          f"(first step {r['first_step_ms']:.0f} ms, median warm step {r['median_warm_ms']:.1f} "
          f"ms); {r['iterations']} iterations (median warm {r['median_warm_iterations']:g}), "
          f"{r['cycles']} contact searches, {r['carried_steps']} of {r['steps'] - 1} warm steps "
          f"without a search, {r['inertia_retries']} inertia retries; pierced "
          f"{r['max_pierced']}, smallest curvature {r['min_curvature']:.3g}")  # fmt: skip
    print("slowest steps (step, ms, iterations, cycles):", r["slowest"])


if __name__ == "__main__":
    sys.exit(main())
