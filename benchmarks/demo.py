"""Benchmark of the ankle drawer demo's 61 steps: solve time, iterations and where they go.

Builds (or reads from ``--cache``) the demo's sphere trees, then solves the steps with
:func:`fibrewrap.simulate.iter_steps`, as ``fibrewrap demo`` does, without writing files.
Prints the totals (solve time, the cold first step, the median warm step), iterations,
contact searches (cycles), the warm steps that carried the last step's candidates without
any search, inertia retries, the certificate, and the slowest steps. ``--refine K`` solves
the same drawer sampled K times finer (each step's body motion split into K, translations
and rotations interpolated): smaller steps, which the carried candidates serve.

Run:  OPENBLAS_NUM_THREADS=1 python benchmarks/demo.py [--cache DIR] [--refine K] [--json]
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
from fibrewrap.scene import build_bodies, load_bodies, load_scene  # noqa: E402
from fibrewrap.simulate import iter_steps  # noqa: E402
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


def run(cache: Path, refine: int = 1) -> dict:
    scene = load_scene(demo_scene())
    if refine > 1:
        motion = dataclasses.replace(scene.motion, poses=refined(scene.motion.poses, refine))
        scene = dataclasses.replace(scene, motion=motion)
    bodies = build_bodies(scene, load_bodies(scene), cache_dir=cache)
    steps = list(iter_steps(scene, bodies))
    t = [s.time_s for s in steps]
    warm = steps[1:]
    slow = sorted(steps, key=lambda s: s.time_s, reverse=True)[:5]
    return {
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
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    r = run(args.cache, args.refine)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(machine())
    print(f"{r['converged']} of {r['steps']} steps converged; solve time {r['solve_s']:.2f} s "
          f"(first step {r['first_step_ms']:.0f} ms, median warm step {r['median_warm_ms']:.1f} "
          f"ms); {r['iterations']} iterations (median warm {r['median_warm_iterations']:g}), "
          f"{r['cycles']} contact searches, {r['carried_steps']} of {r['steps'] - 1} warm steps "
          f"without a search, {r['inertia_retries']} inertia retries; pierced "
          f"{r['max_pierced']}, smallest curvature {r['min_curvature']:.3g}")  # fmt: skip
    print("slowest steps (step, ms, iterations, cycles):", r["slowest"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
