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


DEMOS = {
    "ankle": ("ankle_drawer", "fibrewrap demo: tibiocalcaneal ligament, anterior drawer"),
    "knee": (
        "knee",
        "fibrewrap demo knee: ACL, PCL and superficial MCL, 0 to 90 degrees of flexion",
    ),
}


def demo_scene(case: str = "ankle") -> Path:
    """A bundled demo scene: ``examples/ankle_drawer/scene.toml`` or ``examples/knee/...``."""
    return Path(__file__).parent / "examples" / DEMOS[case][0] / "scene.toml"


def _cmd_demo(args: argparse.Namespace) -> int:
    if args.out is None:
        args.out = "demo_out" if args.case == "ankle" else f"demo_{args.case}_out"
    return _run(demo_scene(args.case), args, title=DEMOS[args.case][1])


def _add_run_arguments(p: argparse.ArgumentParser, required: bool) -> None:
    """The options shared by run and demo."""
    if required:
        p.add_argument("--out", "-o", required=True, help="output folder")
    else:
        p.add_argument("--out", "-o", default=None,
                       help="output folder (default demo_out, demo_knee_out)")  # fmt: skip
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


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweeps import sweep  # noqa: PLC0415

    result = sweep(
        args.scene,
        args.design,
        out=args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        resume=args.resume,
        force=args.force,
        quiet=args.quiet,
    )
    status = result.samples["status"]
    if not args.quiet:
        counts = status.value_counts()
        text = ", ".join(f"{n} {s}" for s, n in counts.items())
        print(f"{len(status)} samples: {text}; results in {Path(args.out).resolve()}; "
              "open sweep.html")  # fmt: skip
    return 0 if bool((status == "ok").all()) else 1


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


def _cmd_from_opensim(args: argparse.Namespace) -> int:
    from .interop import import_opensim  # noqa: PLC0415

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: -o: expected a folder, got a file")
    written = [out / "scene.toml", out / "motion.csv"]
    if any(p.exists() for p in written) and not args.force:
        raise InputError(f"{out}: -o: expected a folder without scene.toml and motion.csv "
                         "(give --force to replace them)")  # fmt: skip
    result = import_opensim(
        args.model,
        out,
        motion=args.motion,
        ligaments=args.ligaments,
        spheres=args.spheres,
        radius=args.radius,
    )
    for line in result.skipped:
        print(f"fibrewrap: not imported: {line}", file=sys.stderr)
    if not args.quiet:
        print(
            f"{result.scene}: {len(result.bodies)} bodies ({', '.join(result.bodies)}), "
            f"{len(result.fibres)} fibres; {result.motion}: {result.steps} steps"
        )
        print(f"run it with: fibrewrap run {result.scene} --out RESULTS")
    return 0


def _add_from_opensim(sub, raw) -> None:
    p = sub.add_parser(
        "from-opensim",
        help="write a scene and motion from an OpenSim model (.osim) and motion (.mot/.sto)",
        description=(
            "Write DIR/scene.toml and DIR/motion.csv from an OpenSim model: every Mesh\n"
            "becomes a body, every Blankevoort1991Ligament (and Ligament whose force-length\n"
            "curve is a SimmSpline, PiecewiseLinearFunction or polynomial) a fibre; the\n"
            "motion's rows become steps, with the poses computed by OpenSim's own\n"
            "kinematics (the opensim package: pip install 'fibrewrap[opensim]'), or read\n"
            "from a file of body poses (BodyKinematics, frame outputs).  What is not\n"
            "imported is printed, one line each.\n"
            "See docs/opensim.md."
        ),
        epilog=(
            "example:\n  fibrewrap from-opensim knee.osim --motion flexion.mot -o knee_scene\n"
            "  fibrewrap run knee_scene/scene.toml --out knee_out\n\n" + EXIT_CODES
        ),
        formatter_class=raw,
    )
    p.add_argument("model", help="OpenSim model file (.osim)")
    p.add_argument("--motion", default=None,
                   help="coordinates or states file (.mot, .sto), or a file of body poses (a "
                   "BodyKinematics _pos_global.sto, a table of frame outputs)")  # fmt: skip
    p.add_argument("--ligaments", nargs="+", default=None, metavar="GLOB",
                   help="ligaments to import, by name pattern (default all)")  # fmt: skip
    p.add_argument("--spheres", type=int, default=40, help="spheres a fibre (default 40)")
    p.add_argument("--radius", type=float, default=None,
                   help="sphere radius, model unit (default 0.8 mm)")  # fmt: skip
    p.add_argument("-o", "--out", required=True, help="folder for scene.toml and motion.csv")
    p.add_argument("--force", action="store_true", help="replace scene.toml and motion.csv")
    p.add_argument("--quiet", action="store_true", help="print only what was not imported")
    p.set_defaults(func=_cmd_from_opensim)


def _cmd_from_mujoco(args: argparse.Namespace) -> int:
    import numpy as np  # noqa: PLC0415

    from .interop.mujoco import load_model, sweep_joint, write_motion_csv  # noqa: PLC0415
    from .interop.toml_out import toml_value  # noqa: PLC0415

    out = Path(args.out)
    if out.is_dir():
        raise InputError(f"{out}: -o: expected a motion file (CSV), got a folder")
    if out.exists() and not args.force:
        raise InputError(f"{out}: -o: expected a new file (give --force to replace it)")
    if args.units not in ("m", "mm"):
        raise InputError(f"--units: expected m or mm, got {args.units!r}")
    pairs = [b.split("=", 1) if "=" in b else [b, b] for b in args.body]
    model = load_model(args.model)
    import mujoco  # noqa: PLC0415

    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, args.joint)
    hinge = jid >= 0 and int(model.jnt_type[jid]) == int(mujoco.mjtJoint.mjJNT_HINGE)
    shown = np.linspace(args.range[0], args.range[1], args.steps)
    values = np.radians(shown) if hinge else shown
    sweep = sweep_joint(model, args.joint, values, [m for _, m in pairs], frame=args.frame,
                        units=args.units, path=args.model)  # fmt: skip
    unit = "deg" if hinge else "m"
    comment = (
        f"fibrewrap from-mujoco {args.model}: {args.joint} from {args.range[0]:g} to "
        f"{args.range[1]:g} {unit} in {args.steps} steps, equality constraints solved "
        f"(largest residual {sweep.residual:.2g});\nposes of "
        + ", ".join(f"{n} (MuJoCo body {m})" for n, m in pairs)
        + f" in the frame of {args.frame or 'the world'}, translations in {args.units}"
    )
    write_motion_csv(out, [n for n, _ in pairs], sweep.poses, comment)
    if not args.quiet:
        coord = {"name": args.joint, "unit": unit, "values": [float(v) for v in shown]}
        print(f"{out}: {args.steps} steps of {len(pairs)} bodies; for the scene:")
        print(f"[motion]\nfile = {toml_value(out.name)}\ncoordinate = {toml_value(coord)}")
    return 0


def _add_from_mujoco(sub, raw) -> None:
    p = sub.add_parser(
        "from-mujoco",
        help="write a motion file from a sweep of one joint of a MuJoCo model",
        description=(
            "Write a motion CSV: the poses of the named bodies over a sweep of one joint\n"
            "of a MuJoCo model (MJCF, or myo-sim:NAME for myo-sim's composed models),\n"
            "with the model's equality constraints (coupled joints) solved at each step."
        ),
        epilog=(
            "example:\n  fibrewrap from-mujoco myo-sim:myolegs --joint knee_angle_r "
            "--range 0 90 --steps 61 \\\n      --body tibia=tibia_r --frame femur_r "
            "--units mm -o flexion.csv\n\n" + EXIT_CODES
        ),
        formatter_class=raw,
    )
    p.add_argument("model", help="MuJoCo model (MJCF file, or myo-sim:myolegs)")
    p.add_argument("--joint", required=True, help="the hinge or slide joint swept")
    p.add_argument("--range", type=float, nargs=2, required=True, metavar=("A", "B"),
                   help="from A to B (degrees for a hinge, model unit for a slide)")  # fmt: skip
    p.add_argument("--steps", type=int, required=True, help="number of steps (A and B included)")
    p.add_argument("--body", nargs="+", required=True, metavar="[SCENE=]BODY",
                   help="MuJoCo bodies whose poses are written (SCENE=: named so)")  # fmt: skip
    p.add_argument("--frame", default=None, help="express poses in this body's frame")
    p.add_argument("--units", default="m", help="unit of the translations: m (default) or mm")
    p.add_argument("-o", "--out", required=True, help="motion file to write (CSV)")
    p.add_argument("--force", action="store_true", help="replace the motion file")
    p.add_argument("--quiet", action="store_true", help="print nothing")
    p.set_defaults(func=_cmd_from_mujoco)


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
        help="run a bundled demo: the ankle drawer (default) or the knee",
        description=(
            "Run a bundled demo on the myo-sim bone meshes, with its pictures, animation\n"
            "and report.\n"
            "ankle (default): four fibres of the tibiocalcaneal ligament wrapping the talus\n"
            "  through 61 steps of a 10 mm anterior drawer; about 12 s on 2 cores once the\n"
            "  four sphere trees are cached in OUT/cache (solve 2 s, pictures 3.5 s,\n"
            "  animation 3 s, report 1 s), about 20 s the first time, building the trees\n"
            "  (26 s and 64 s on a heavily loaded machine).\n"
            "knee: three fibres each of the ACL, PCL and superficial MCL of the right knee,\n"
            "  flexed from 0 to 90 degrees in 61 steps (docs/knee.md); about 35 s on 2\n"
            "  cores (solve 15 to 22 s), the trees cached in OUT/cache or built.\n"
            "--no-animation skips animation.mp4 and animation.gif (about 3 s)."
        ),
        epilog=EXIT_CODES,
        formatter_class=raw,
    )
    p.add_argument("case", nargs="?", default="ankle", choices=sorted(DEMOS),
                   help="which demo (default ankle)")  # fmt: skip
    _add_run_arguments(p, required=False)
    p.set_defaults(func=_cmd_demo)
    p = sub.add_parser(
        "sweep",
        help="run a scene for every sample of a design (a parameter study, on Dask)",
        description=(
            "Solve a scene's motion for every sample of a design file: scene fields (by path)\n"
            "sampled at random, by latin hypercube or on a grid, one Dask task a sample, on a\n"
            "LocalCluster of one worker per core or on an existing cluster (--scheduler)."
        ),
        epilog=(
            "example:\n  fibrewrap sweep examples/ankle_drawer/scene.toml "
            "--design examples/ankle_drawer/origins.toml --out drawer_sweep\n\n"
            "The design format and the files written are described in docs/sweeps.md.\n"
            "exit codes: 0 every sample ok; 1 some samples not ok (the sweep completed);\n"
            "2, 3, 4, 130 as for run.\n"
        ),
        formatter_class=raw,
    )
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--design", required=True, help="design file (TOML)")
    p.add_argument("--out", "-o", required=True, help="output folder")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes of the LocalCluster (default: one per core)",
    )
    engine.add_argument(
        "--scheduler",
        default=None,
        help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a sweep that was cut short: only unfinished samples run",
    )
    p.add_argument(
        "--force", action="store_true", help="replace whatever --out holds (once the sweep is done)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars, no summary")
    p.set_defaults(func=_cmd_sweep)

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
    _add_from_opensim(sub, raw)
    _add_from_mujoco(sub, raw)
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
