"""Benchmark of fibrewrap sweep: 16 samples of the demo motion, serial against a LocalCluster.

The samples are the demo with its four origins perturbed by 1 mm (the design
``examples/ankle_drawer/origins.toml`` with 16 samples).  Serial: the 16 sample scenes
solved one after another in this process by the task the workers run
(:func:`fibrewrap.sweeps.task.run_sample`), without Dask.  Cluster: :func:`fibrewrap.sweep`
on the default LocalCluster (one worker process per core) into a temporary folder, as
``fibrewrap sweep`` runs, timed by phase.  Also measured: Dask's own cost of a task (empty
tasks on a fresh cluster), a worker's import of fibrewrap, and the client's work at the
scale of 1,000 samples (a real part written 1,000 times, the folder scanned as a resume
does, the joined tables and the report of 1,000 samples).  Prints the table, the
speed-up, the per-task overhead and an estimate for 1,000 samples on 100 cores, with its
terms.

Run:  OPENBLAS_NUM_THREADS=1 python benchmarks/sweep.py [--cache DIR] [--samples N] [--json]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from fibrewrap.cli import demo_scene  # noqa: E402
from solver import machine  # noqa: E402  (benchmarks/solver.py: one machine line)

DESIGN = demo_scene().parent / "origins.toml"
EMPTY_TASKS = 2000
"""Empty tasks timed to measure Dask's cost of a task."""
TARGET_SAMPLES, TARGET_CORES = 1000, 100


def _design(samples: int) -> dict:
    table = tomllib.loads(DESIGN.read_text())
    table["samples"] = samples
    return table


def serial(samples: int, cache: Path, tmp: Path) -> dict:
    """The samples one after another in this process: (prep and solve) per sample."""
    from fibrewrap.scene import build_bodies, load_bodies, load_scene
    from fibrewrap.sweeps import load_design
    from fibrewrap.sweeps.scenes import load_sample, read_scene_tables, write_sample
    from fibrewrap.sweeps.task import run_sample, shared_bodies

    scene = load_scene(demo_scene())
    data, loaded = read_scene_tables(scene.path), load_bodies(scene)
    design = load_design(_design(samples), scene, data, loaded)
    bodies = shared_bodies(build_bodies(scene, loaded, cache_dir=cache))
    drawn = design.draw()
    t0 = time.perf_counter()
    scenes = []
    for k in range(samples):
        path = tmp / f"sample_{k:04d}.toml"
        write_sample(path, data, scene.path.parent, design.assignments(drawn[k]), "")
        scenes.append(load_sample(path, loaded))
    prep = time.perf_counter() - t0
    load = os.getloadavg()[0]
    t0, cpu0 = time.perf_counter(), time.process_time()
    results = [run_sample(s, bodies) for s in scenes]
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return {
        "prep_s_per_sample": prep / samples,
        "wall_s": wall,
        "cpu_s": cpu,
        "load": (load, os.getloadavg()[0]),
        "task_s": [r["task_s"] for r in results],
        "task_cpu_s": [r["cpu_s"] for r in results],
        "solve_s": [r["solve_s"] for r in results],
        "status": [r["status"] for r in results],
    }


def _timed(module, name: str, into: dict):
    """Wrap ``module.name`` to add its wall time to ``into[name]``."""
    original = getattr(module, name)

    @functools.wraps(original)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            into[name] = into.get(name, 0.0) + time.perf_counter() - t0

    setattr(module, name, wrapper)
    return original


def cluster(samples: int, cache: Path, tmp: Path) -> dict:
    """fibrewrap.sweep on the default LocalCluster, timed by phase; Dask's cost of a task."""
    import fibrewrap
    from fibrewrap.sweeps import engine, runner

    phases: dict = {}
    saved = [
        (m, n, _timed(m, n, phases))
        for m, n in (
            (engine, "local_cluster"),
            (engine, "solve"),
            (runner, "_scenes"),
            (runner, "_finish"),
            (runner, "write_part"),
        )
    ]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    try:
        result = fibrewrap.sweep(demo_scene(), _design(samples), out=tmp / "out", cache_dir=cache)
    finally:
        for m, n, original in saved:
            setattr(m, n, original)
    wall = time.perf_counter() - t0
    s = result.samples
    return {
        "wall_s": wall,
        "phases": phases,
        "workers": int(s["worker"].nunique()),
        "task_s": s["task_s"].tolist(),
        "cpu_s": s["cpu_s"].tolist(),
        "solve_s": s["solve_s"].tolist(),
        "status": s["status"].tolist(),
        "load": (load, os.getloadavg()[0]),
        **dask_costs(),
    }


def _noop(i):
    return i


def _import_s() -> float:
    t0 = time.perf_counter()
    import fibrewrap.sweeps.task  # noqa: F401, PLC0415

    return time.perf_counter() - t0


def dask_costs() -> dict:
    """On a fresh default LocalCluster: a worker's import of fibrewrap (s), and the wall
    time per empty task (ms, submit to result)."""
    from distributed import Client, wait

    from fibrewrap.sweeps.engine import local_cluster

    with local_cluster(None) as c, Client(c) as client:
        imports = list(client.run(_import_s).values())
        wait(client.map(_noop, range(100)))  # warm
        t0 = time.perf_counter()
        wait(client.map(_noop, range(100, 100 + EMPTY_TASKS)))
        return {
            "worker_import_s": max(imports),
            "dask_task_ms": 1e3 * (time.perf_counter() - t0) / EMPTY_TASKS,
        }


def client_at_scale(out: Path, tmp: Path, samples: int = TARGET_SAMPLES) -> dict:
    """The client's work for ``samples`` samples, measured: a real sample's part written that
    many times, the folder scanned as a resume scans it, the joined tables and the report."""
    import pandas as pd

    from fibrewrap.scene import load_bodies, load_scene
    from fibrewrap.sweeps import load_design
    from fibrewrap.sweeps.folder import finished, write_part
    from fibrewrap.sweeps.report import write_sweep_report
    from fibrewrap.sweeps.scenes import read_scene_tables
    from fibrewrap.sweeps.tables import joined_tables, samples_table, write_csv, write_parquet

    stem = out / "parts" / "sample_0000"
    result = json.loads(stem.with_suffix(".json").read_text())
    for name in ("fibres", "bodies"):
        table = pd.read_parquet(f"{stem}.{name}.parquet")
        result[name] = {c: table[c].to_numpy() for c in table.columns}
    scene = load_scene(demo_scene())
    design = load_design(_design(samples), scene, read_scene_tables(scene.path), load_bodies(scene))
    recorded = design.recorded(design.draw())
    folder = tmp / "scale"
    (folder / "parts").mkdir(parents=True)
    t0 = time.perf_counter()
    for k in range(samples):
        write_part(folder, k, samples, result, scene.units)
    part_s = (time.perf_counter() - t0) / samples
    t0 = time.perf_counter()
    done = finished(folder, samples)
    scan_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    table = samples_table(design, recorded, done)
    fibres, bodies = joined_tables(folder, design, recorded, done)
    write_parquet(folder / "fibres.parquet", fibres, scene.units)
    write_parquet(folder / "bodies.parquet", bodies, scene.units)
    write_csv(folder / "samples.csv", table)
    ran = {"time_s": 0.0, "workers": TARGET_CORES, "dashboard": None, "solved": list(done)}
    write_sweep_report(folder / "sweep.html", scene, design, table, fibres, {"ok": samples}, ran)
    return {
        "part_s": part_s,
        "scan_s": scan_s,
        "finish_s": time.perf_counter() - t0,
        "rows": len(fibres),
        "fibres_mb": (folder / "fibres.parquet").stat().st_size / 2**20,
    }


def estimate(ser: dict, clu: dict, scale: dict) -> dict:
    """1,000 samples on 100 cores, from the measured terms (see docs/sweeps.md).

    The client's and the scheduler's work per sample runs while the workers solve (each
    sample is submitted when its scene is made, each result written when it comes), so
    the solving phase lasts the longer of the two.
    """
    # a sample on a core of its own: its CPU time here (the wall time stretches with the
    # load of a shared machine; a single-threaded task on a free core has wall = CPU)
    task = statistics.mean(ser["task_cpu_s"])
    spread = max(ser["task_cpu_s"]) - statistics.median(ser["task_cpu_s"])
    rounds = -(-TARGET_SAMPLES // TARGET_CORES)
    solving = rounds * task + spread
    per_sample = ser["prep_s_per_sample"] + scale["part_s"] + clu["dask_task_ms"] / 1e3
    start = clu["phases"].get("local_cluster", 0.0) + clu["worker_import_s"]
    terms = {
        "cluster start and a worker's import": start,
        f"solving: {rounds} rounds of the mean sample (CPU) + the slowest's excess": solving,
        "client + scheduler per sample, overlapped with solving": TARGET_SAMPLES * per_sample,
        "joined tables, samples.csv and the report of 1,000 samples": scale["finish_s"],
    }
    total = start + max(solving, TARGET_SAMPLES * per_sample) + scale["finish_s"]
    return {"terms": terms, "total_s": total, "serial_s": TARGET_SAMPLES * task}


def report(ser: dict, clu: dict, scale: dict, samples: int) -> str:
    est = estimate(ser, clu, scale)
    n = clu["workers"]
    ideal = sum(clu["task_s"]) / n
    solve_phase = clu["phases"].get("solve", float("nan"))
    per_task = (solve_phase * n - sum(clu["task_s"])) / samples
    lines = [
        machine(),
        f"load average (1 min) before and after: serial {ser['load'][0]:.1f}, "
        f"{ser['load'][1]:.1f}; cluster {clu['load'][0]:.1f}, {clu['load'][1]:.1f} "
        "(a shared machine: wall times stretch with the load, CPU times far less)",
        f"{samples} samples of the demo (61 steps, origins perturbed by 1 mm, sd per axis)",
        "",
        f"{'':34} {'serial':>10} {'LocalCluster':>13}",
        f"{'workers':34} {1:>10} {n:>13}",
        f"{'wall time, s':34} {ser['wall_s']:>10.1f} {clu['wall_s']:>13.1f}",
        f"{'  of which solving the samples, s':34} {ser['wall_s']:>10.1f} {solve_phase:>13.1f}",
        f"{'sum of task times, s':34} {sum(ser['task_s']):>10.1f} {sum(clu['task_s']):>13.1f}",
        f"{'sum of task CPU times, s':34} {sum(ser['task_cpu_s']):>10.1f} "
        f"{sum(clu['cpu_s']):>13.1f}",
        f"{'median task, s':34} {statistics.median(ser['task_s']):>10.2f} "
        f"{statistics.median(clu['task_s']):>13.2f}",
        f"{'samples ok':34} {ser['status'].count('ok'):>10} {clu['status'].count('ok'):>13}",
        "",
        f"speed-up, whole sweep (cluster start, trees from cache, tables, report): "
        f"{ser['wall_s'] / clu['wall_s']:.2f}x",
        f"speed-up, solving phase: {ser['wall_s'] / solve_phase:.2f}x (ideal {n}x); CPU time a "
        f"sample, cluster / serial: {sum(clu['cpu_s']) / sum(ser['task_cpu_s']):.2f}",
        f"per-task overhead (solving phase x workers - sum of tasks) / samples: "
        f"{per_task:.2f} s; ideal phase {ideal:.1f} s",
        f"Dask's own cost of an empty task: {clu['dask_task_ms']:.2f} ms; a worker's import of "
        f"fibrewrap: {clu['worker_import_s']:.1f} s",
        "phases of the cluster run, s: "
        + ", ".join(f"{k} {v:.1f}" for k, v in clu["phases"].items()),
        f"client work per sample: scene file written and read back "
        f"{1e3 * ser['prep_s_per_sample']:.1f} ms, part written {1e3 * scale['part_s']:.1f} ms; "
        f"for {TARGET_SAMPLES} samples: a resume's scan {scale['scan_s']:.1f} s, tables and "
        f"report {scale['finish_s']:.1f} s ({scale['rows']} rows, fibres.parquet "
        f"{scale['fibres_mb']:.1f} MB)",
        "",
        f"estimate, {TARGET_SAMPLES} samples on {TARGET_CORES} cores "
        f"(serial here: {est['serial_s'] / 3600:.1f} h):",
    ]
    lines += [f"  {k}: {v:.0f} s" for k, v in est["terms"].items()]
    lines.append(f"  total: start + max(solving, client) + tables: about {est['total_s']:.0f} s")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(tempfile.gettempdir()) / "fibrewrap-demo-trees"
    p.add_argument("--cache", type=Path, default=default, help="tree cache (default: %(default)s)")
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--json", action="store_true", help="print the measurements as JSON")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="fibrewrap-bench-sweep-") as tmp:
        ser = serial(args.samples, args.cache, Path(tmp))
        clu = cluster(args.samples, args.cache, Path(tmp))
        scale = client_at_scale(Path(tmp) / "out", Path(tmp))
    if args.json:
        print(json.dumps({"serial": ser, "cluster": clu, "client_at_scale": scale,
                          "estimate": estimate(ser, clu, scale)}, indent=2))  # fmt: skip
    else:
        print(report(ser, clu, scale, args.samples))
    return 0


if __name__ == "__main__":
    sys.exit(main())
