"""The knee demo's 61 steps: time, contacts, and the table and figures of docs/knee.md.

Runs the bundled knee scene (``fibrewrap demo knee``) into ``--out`` (default
``benchmarks/knee_out``, replaced; the sphere trees are kept in ``--trees``, default
``benchmarks/knee_trees``, so a second run measures the run with its trees cached),
then prints the run's totals, the contacts per step (ACL-PCL fibre pairs counted from the
saved contact sets), and a markdown table of each fibre's
wrapped length, straight line, the straight line's depth into bone and tension at 0, 30,
60 and 90 degrees.  ``--figures DIR`` also writes ``knee_figure.png`` (the figure of the
step with the most contacts) and ``knee_against_flexion.png``.

    python benchmarks/knee.py [--out DIR] [--figures docs]
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fibrewrap.cli import demo_scene  # noqa: E402
from fibrewrap.results.tables import read_table  # noqa: E402
from solver import machine  # noqa: E402  (benchmarks/solver.py: one machine line)


def contact_counts(out: Path, names: list[str]) -> np.ndarray:
    """(steps, 3): fibre-fibre contacts, of which ACL-PCL, and fibre-body contacts."""
    kinds = [n.rstrip("0123456789") for n in names]
    rows = []
    for path in sorted((out / "state").glob("step_*.npz")):
        d = np.load(path)
        ff = d["contacts_kind"] == 0
        pairs = zip(d["contacts_fibre_a"][ff], d["contacts_fibre_b"][ff], strict=True)
        acl_pcl = sum({kinds[a], kinds[b]} == {"ACL", "PCL"} for a, b in pairs)
        rows.append((int(ff.sum()), acl_pcl, int((~ff).sum())))
    return np.array(rows)


def table(out: Path, angles: np.ndarray) -> str:
    """Markdown: per fibre, length / straight line / depth / tension at 0, 30, 60, 90 deg."""
    fibres, straight = read_table(out / "fibres.csv"), read_table(out / "straight.csv")
    picks = [int(np.argmin(np.abs(angles - a))) for a in (0, 30, 60, 90)]
    head = "| fibre | " + " | ".join(f"{angles[s]:g} deg" for s in picks) + " |"
    lines = [head, "|---" * (len(picks) + 1) + "|"]
    for name in dict.fromkeys(fibres["fibre"]):
        cells = []
        for s in picks:
            r = (fibres["fibre"] == name) & (fibres["step"] == s)
            q = (straight["fibre"] == name) & (straight["step"] == s)
            cells.append(
                f"{fibres['length'][r][0]:.1f} / {straight['straight_length'][q][0]:.1f} / "
                f"{straight['straight_depth'][q][0]:.1f} / {fibres['max_force'][r][0]:.0f}"
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figures(out: Path, folder: Path, summary, trees: Path) -> None:
    """docs/knee_figure.png (the run's figure.png) and docs/knee_against_flexion.png (the
    report's wrapped length beside the straight line against the flexion)."""
    from fibrewrap.results.outputs import Run, derive
    from fibrewrap.results.plots import length_against_plot
    from fibrewrap.scene import build_bodies, load_bodies, load_scene

    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(out / "figure.png", folder / "knee_figure.png")
    scene = load_scene(demo_scene("knee"))
    bodies = build_bodies(scene, load_bodies(scene), cache_dir=trees)
    run = Run(scene, bodies, list(summary.steps), out)
    d = derive(run)
    length_against_plot(folder / "knee_against_flexion.png", d.axis, d.series, run.fibre_names,
                        scene.units, d.jumps)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).parent / "knee_out"))
    parser.add_argument("--trees", default=str(Path(__file__).parent / "knee_trees"),
                        help="the sphere tree cache (kept between runs)")  # fmt: skip
    parser.add_argument("--figures", default=None, help="write the docs figures here")
    args = parser.parse_args()
    from threadpoolctl import threadpool_limits

    from fibrewrap import run_scene

    out = Path(args.out)
    cached = Path(args.trees).is_dir()
    t0 = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"):
        summary = run_scene(demo_scene("knee"), out, quiet=True, force=True, cache_dir=args.trees)
    wall = time.perf_counter() - t0
    t = summary.totals
    print(machine())
    print(f"knee demo: {t.steps_converged} of {t.steps} steps converged; {wall:.1f} s for the "
          f"run ({'trees cached' if cached else 'trees built'}), {t.solve_time_s:.1f} s of "
          f"solving (median {t.median_step_ms:.0f} ms a step); max penetration "
          f"{t.max_penetration:.2g} mm, max KKT residual {t.max_kkt_residual:.2g} N, "
          f"smallest curvature {t.min_curvature:.2g} N/mm")  # fmt: skip
    c = contact_counts(out, list(summary.fibres))
    print(f"contacts per step: fibre-fibre {c[:, 0].min()} to {c[:, 0].max()} (median "
          f"{np.median(c[:, 0]):g}), of which ACL-PCL {c[:, 1].min()} to {c[:, 1].max()}; "
          f"fibre-body {c[:, 2].min()} to {c[:, 2].max()} (median {np.median(c[:, 2]):g}); "
          f"steps with ACL-PCL contact {int(np.sum(c[:, 1] > 0))}, with fibre-body contact "
          f"{int(np.sum(c[:, 2] > 0))} of {len(c)}")  # fmt: skip
    from fibrewrap.scene import load_scene

    angles = np.asarray(load_scene(demo_scene("knee")).coordinate.values)
    print("\nwrapped length / straight line / its depth into bone (mm) / tension (N):\n")
    print(table(out, angles))
    if args.figures:
        figures(out, Path(args.figures), summary, Path(args.trees))


if __name__ == "__main__":
    main()
