"""The ``fibrewrap`` command: one sub-command a stage of the pipeline.

Every sub-command is a function ``_cmd_<name>(args) -> int``; the heavy modules (numpy,
scipy, trimesh, matplotlib, numba) are imported inside them, so that ``--help`` and
``--version`` answer at once.  :func:`main` turns what goes wrong into one line on
stderr and an exit code (:data:`EXIT_CODES`), never a bare traceback.
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

from ._version import __version__
from .errors import EnvError, InputError

EXIT_CODES = """\
exit codes:
  0  every step converged
  1  some steps did not converge (the run itself completed)
  2  bad input (scene, motion or mesh file, an option, --out that is a file)
  3  the environment (disk full, a permission, --out in use by another run)
  4  a bug in fibrewrap: one line and the path of a saved traceback log
  130 interrupted (Ctrl-C)
"""


def _print_steps(summary) -> None:
    """Print the steps table of a finished run (a RunSummary) and its totals."""
    from .results.tables import steps_columns  # noqa: PLC0415

    steps = steps_columns(summary.steps)
    print(
        f"{'step':>4} {'ms':>8} {'cycles':>6} {'iter':>5} {'conv':>4} {'energy':>11} "
        f"{'penetration':>11} {'kkt':>9} {'pierced':>7} {'curvature':>9} {'ff':>3} {'fb':>3}"
    )
    for i in range(len(steps["step"])):
        print(
            f"{int(steps['step'][i]):4d} {1e3 * steps['time_s'][i]:8.2f} "
            f"{int(steps['cycles'][i]):6d} {int(steps['iterations'][i]):5d} "
            f"{'yes' if steps['converged'][i] else 'NO':>4} {steps['energy'][i]:11.5g} "
            f"{steps['max_penetration'][i]:11.3g} {steps['kkt_residual'][i]:9.2g} "
            f"{int(steps['pierced'][i]):7d} {steps['min_curvature'][i]:9.2g} "
            f"{int(steps['contacts_fibre_fibre'][i]):3d} {int(steps['contacts_fibre_body'][i]):3d}"
        )
    t = summary.totals
    print(
        f"{t.steps_converged} of {t.steps} steps converged; solve time "
        f"{t.solve_time_s:.3f} s (median {t.median_step_ms:.2f} ms a step, "
        f"{summary.machine['cores']} cores); max penetration {t.max_penetration:.2g}, "
        f"max KKT residual {t.max_kkt_residual:.2g}; pierced segments {t.max_pierced}, "
        f"smallest curvature {t.min_curvature:.2g}"
    )
    print(f"results in {summary.out_dir}; open report.html or vtk/steps.pvd")


def _print_timings(summary) -> None:
    """One line: where the run's time went (solve, pictures, animation, report)."""
    parts = [f"{k} {v:.1f} s" for k, v in summary.timings.items()]
    if "animation" not in summary.timings:
        parts.append("no animation")
    print(f"time: {', '.join(parts)}")


def _run(scene: Path, args: argparse.Namespace, title: str | None = None) -> int:
    from .run import run_scene  # noqa: PLC0415

    summary = run_scene(
        scene,
        args.out,
        quiet=args.quiet,
        resume=args.resume,
        force=args.force,
        figure_step=args.figure_step,
        title=title,
        animation=not args.no_animation,
    )
    if not args.quiet:
        _print_steps(summary)
        _print_timings(summary)
    return summary.exit_code


def _cmd_run(args: argparse.Namespace) -> int:
    return _run(Path(args.scene), args)


def demo_scene() -> Path:
    """The bundled ankle drawer scene (``examples/ankle_drawer/scene.toml``)."""
    return Path(__file__).parent / "examples" / "ankle_drawer" / "scene.toml"


def _cmd_demo(args: argparse.Namespace) -> int:
    return _run(
        demo_scene(), args, title="fibrewrap demo: tibiocalcaneal ligament, anterior drawer"
    )


def _add_run_arguments(p: argparse.ArgumentParser, required: bool) -> None:
    """The options shared by run and demo."""
    if required:
        p.add_argument("--out", "-o", required=True, help="output folder")
    else:
        p.add_argument("--out", "-o", default="demo_out", help="output folder (default demo_out)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a run that was cut short, after its last complete step",
    )
    p.add_argument(
        "--force", action="store_true", help="replace whatever --out holds (once the run is done)"
    )
    p.add_argument(
        "--figure-step",
        type=int,
        default=None,
        help="the middle column of figure.png (default: the middle step)",
    )
    p.add_argument(
        "--no-animation", action="store_true", help="skip animation.mp4 and animation.gif"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars, no table")


def _add_mesh_arguments(p: argparse.ArgumentParser) -> None:
    """The mesh argument and its unit and component options, shared by tree and quality."""
    p.add_argument("mesh", help="mesh file (STL, OBJ, PLY, OFF, VTP)")
    p.add_argument("--units", default="mm", help="units of the tree (default mm)")
    p.add_argument(
        "--mesh-units", default=None, help="units of the mesh file (default: the same as --units)"
    )
    p.add_argument("--component", type=int, default=None, help="keep the k-th component")


def _load_mesh(args: argparse.Namespace):
    """(mesh, report) for the options of :func:`_add_mesh_arguments`."""
    from .mesh import load_mesh

    return load_mesh(
        args.mesh,
        mesh_units=args.mesh_units or args.units,
        units=args.units,
        component=args.component,
    )


def _cmd_tree(args: argparse.Namespace) -> int:
    from .spheretree import build_tree, write_sph

    mesh, report = _load_mesh(args)
    if not args.quiet:
        print(report, file=sys.stderr)
    tree = build_tree(
        mesh,
        method=args.method,
        levels=args.levels,
        branching=args.branching,
        samples=args.samples,
        seed=args.seed,
        progress=not args.quiet,
    )
    write_sph(args.output, tree)
    if not args.quiet:
        sizes = " ".join(str(n) for n in tree.level_sizes())
        print(f"{args.output}: {args.method} tree, spheres per level {sizes}")
    return 0


def _cmd_quality(args: argparse.Namespace) -> int:
    import json

    from .spheretree import read_sph, tree_quality

    mesh, _ = _load_mesh(args)
    tree = read_sph(args.tree)
    quality = tree_quality(tree, mesh, samples=args.samples, seed=args.seed)
    if args.json:
        print(json.dumps(quality.as_dict(), indent=2))
    else:
        print(f"{args.tree} against {args.mesh} ({args.units}):")
        print(quality.table())
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``fibrewrap`` command, with all its sub-commands."""
    parser = argparse.ArgumentParser(
        prog="fibrewrap",
        description=(
            "Equilibrium of elastic sphere-chain fibres (ligaments, tendons, cables) "
            "wrapping around rigid bodies represented by sphere trees."
        ),
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"fibrewrap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    raw = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser(
        "run",
        help="simulate a scene file and write its results",
        description="Solve every step of a scene file and write its results into --out.",
        epilog=(
            "example:\n  fibrewrap run examples/ankle_drawer/scene.toml --out drawer_out\n\n"
            "The scene format and the files written are described in docs/scene.md.\n"
            "A folder with this scene's results is replaced once the new run is complete;\n"
            "a folder with anything else needs --force.\n\n" + EXIT_CODES
        ),
        formatter_class=raw,
    )
    p.add_argument("scene", help="scene file (TOML)")
    _add_run_arguments(p, required=True)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "demo",
        help="run the ankle drawer demo (bundled scene)",
        description=(
            "Run the bundled ankle drawer demo: four fibres of the tibiocalcaneal ligament\n"
            "wrapping the talus through 61 steps of a 10 mm anterior drawer, on the myo-sim\n"
            "bone meshes, with its pictures, animation and report.  About 25 s on 2 cores\n"
            "once the four sphere trees are cached in OUT/cache (solve 3 to 6 s, pictures 5 s,\n"
            "animation 8 s, report 2 s); 40 to 65 s the first time, building the trees."
        ),
        epilog=EXIT_CODES,
        formatter_class=raw,
    )
    _add_run_arguments(p, required=False)
    p.set_defaults(func=_cmd_demo)
    p = sub.add_parser("tree", help="build a sphere tree of a mesh and write it as .sph")
    _add_mesh_arguments(p)
    p.add_argument("--method", default="burst", choices=["burst", "hubbard", "octree"])
    p.add_argument("--levels", type=int, default=5, help="levels with the root (default 5)")
    p.add_argument("--branching", type=int, default=6, help="children per node (default 6)")
    p.add_argument("--samples", type=int, default=500, help="surface samples (default 500)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("-o", "--output", required=True, help="output .sph file")
    p.add_argument("--quiet", action="store_true", help="no progress bar or report")
    p.set_defaults(func=_cmd_tree)

    p = sub.add_parser("quality", help="measure a sphere tree against its mesh")
    _add_mesh_arguments(p)
    p.add_argument("tree", help=".sph file, in the same coordinates as the mesh")
    p.add_argument("--samples", type=int, default=10000, help="surface samples (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_quality)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``fibrewrap`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        from threadpoolctl import threadpool_limits  # noqa: PLC0415

        # The Newton systems are small: a threaded BLAS on a few cores makes them many
        # times slower (measured on 2 cores: 13 s instead of 0.3 s of factorisations).
        with threadpool_limits(limits=1, user_api="blas"):
            return int(args.func(args) or 0)
    except InputError as exc:
        print(f"fibrewrap: error: {exc}", file=sys.stderr)
        return 2
    except EnvError as exc:
        print(f"fibrewrap: error: {exc}", file=sys.stderr)
        return 3
    except OSError as exc:
        print(f"fibrewrap: error: {_os_message(exc)}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("fibrewrap: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, and the traceback saved for the report
        log = _save_traceback(exc)
        print(
            f"fibrewrap: internal error ({type(exc).__name__}: {_first_line(exc)}); "
            f"please report it with the traceback saved in {log}",
            file=sys.stderr,
        )
        return 4


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""


def _os_message(exc: OSError) -> str:
    """One line for an OSError: the path, what went wrong, and a hint for a full disk."""
    where = f"{exc.filename}: " if exc.filename else ""
    what = exc.strerror or _first_line(exc) or type(exc).__name__
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        what += " (free some space; earlier results in --out are kept)"
    return f"{where}{what}"


def _save_traceback(exc: BaseException) -> Path:
    """Write the traceback of ``exc`` into a log file in the temp folder; return its path."""
    text = "".join(traceback.format_exception(exc))
    header = f"fibrewrap {__version__}, {time.strftime('%Y-%m-%d %H:%M:%S')}, argv {sys.argv}\n"
    try:
        fd, name = tempfile.mkstemp(prefix=f"fibrewrap-crash-{os.getpid()}-", suffix=".log")
        with os.fdopen(fd, "w") as fh:
            fh.write(header + text)
        return Path(name)
    except OSError:
        return Path("(could not be saved)")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
