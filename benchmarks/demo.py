"""Benchmark of the ankle drawer demo's 61 steps: solve time, iterations and where they go.

Builds (or reads from ``--cache``) the demo's sphere trees, then solves the steps with
:func:`fibrewrap.simulate.iter_steps`, as ``fibrewrap demo`` does, without writing files.
Prints the totals (solve time, the cold first step, the median warm step), iterations,
contact searches (cycles), inertia retries, the certificate, and the slowest steps.

Run:  OPENBLAS_NUM_THREADS=1 python benchmarks/demo.py [--cache DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from fibrewrap.cli import demo_scene  # noqa: E402
from fibrewrap.scene import build_bodies, load_bodies, load_scene  # noqa: E402
from fibrewrap.simulate import iter_steps  # noqa: E402
from solver import machine  # noqa: E402  (benchmarks/solver.py: one machine line)


def run(cache: Path) -> dict:
    scene = load_scene(demo_scene())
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
        "inertia_retries": sum(s.inertia_retries for s in steps),
        "max_pierced": max(s.pierced for s in steps),
        "min_curvature": min(s.min_curvature for s in steps),
        "slowest": [(s.step, round(1e3 * s.time_s, 1), s.iterations, s.cycles) for s in slow],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(tempfile.gettempdir()) / "fibrewrap-demo-trees"
    p.add_argument("--cache", type=Path, default=default, help="tree cache (default: %(default)s)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    r = run(args.cache)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(machine())
    print(f"{r['converged']} of {r['steps']} steps converged; solve time {r['solve_s']:.2f} s "
          f"(first step {r['first_step_ms']:.0f} ms, median warm step {r['median_warm_ms']:.1f} "
          f"ms); {r['iterations']} iterations (median warm {r['median_warm_iterations']:g}), "
          f"{r['cycles']} contact searches, {r['inertia_retries']} inertia retries; pierced "
          f"{r['max_pierced']}, smallest curvature {r['min_curvature']:.3g}")  # fmt: skip
    print("slowest steps (step, ms, iterations, cycles):", r["slowest"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
