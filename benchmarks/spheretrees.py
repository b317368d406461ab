"""Sphere trees of the myo-sim bones and of fine bone meshes: build time, memory and quality.

Run: ``.venv/bin/python benchmarks/spheretrees.py [--bones l_talus ...] [--methods burst ...]
[--fine 1472 94208 ...] [--skip-myosim] [--skip-fine] [--skip-query]``.

1. The four myo-sim bones, per builder: leaves, build time, peak memory, coverage, leaf
   protrusion (max, mean), union volume over mesh volume, enclosure, with Bradshaw's
   toolkit (C++, Merge / Burst) and this code before issue 16 beside them.
2. Fine meshes, burst: the myo-sim tibia midpoint-subdivided (1,472 to 376,832 triangles,
   the same shape as the coarse tibia) and closed CT-like tibiae made by code (Loop
   subdivision, quadric decimation to an irregular triangulation, smooth normal noise) of
   50,000 and 500,000 triangles: build time, peak memory, leaves, coverage (sampled, and
   exact: every small triangle of the full mesh inside one leaf), enclosure, protrusion,
   and the time of the leaf-to-triangle map (``leaf_triangles``) and of ``tree_quality``.
3. The overlap query timed both ways (hierarchical descent, KD-tree over the leaves).

Each build runs in a process of its own, so that its peak memory (``ru_maxrss``, the
process from start to the end of the build, Python and the mesh included) is its own.
Meshes in mm; 5 levels, branching 6, 500 samples, seed 0.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.sparse
import trimesh

from fibrewrap.mesh import load_mesh
from fibrewrap.mesh.decimate import decimate
from fibrewrap.spheretree import (
    build_tree,
    leaf_triangles,
    parents_enclose,
    query_overlaps,
    tree_quality,
)

BONES = {"l_tibia": None, "l_fibula": None, "l_talus": None, "l_foot": 0}
# Bradshaw's toolkit on the same meshes (issue 4): leaf max protrusion, mm, Merge / Burst
BRADSHAW = {
    "l_tibia": (2.78, 3.20),
    "l_fibula": (2.46, 1.88),
    "l_talus": (1.16, 1.31),
    "l_foot": (3.12, 4.64),
}
# before issue 16 (main at f7a7193, brute-force winding numbers, every vertex a Voronoi
# generator), measured on this machine by the same per-process runs: build s, peak MB,
# leaf max protrusion mm
BEFORE = {
    ("l_tibia", "burst"): (4.8, 513, 1.54),
    ("l_tibia", "hubbard"): (6.3, 649, 6.80),
    ("l_tibia", "octree"): (0.4, 170, 75.95),
    ("l_fibula", "burst"): (5.2, 640, 1.29),
    ("l_fibula", "hubbard"): (9.0, 929, 3.73),
    ("l_fibula", "octree"): (0.6, 194, 38.40),
    ("l_talus", "burst"): (4.6, 544, 0.40),
    ("l_talus", "hubbard"): (6.3, 585, 2.53),
    ("l_talus", "octree"): (0.5, 184, 17.21),
    ("l_foot", "burst"): (6.8, 633, 0.57),
    ("l_foot", "hubbard"): (8.3, 628, 3.10),
    ("l_foot", "octree"): (0.7, 184, 23.76),
    ("tibia/1472", "burst"): (10.3, 537, 1.45),
    ("tibia/5888", "burst"): (40.1, 763, 1.32),
}
FINE = ("tibia/1472", "tibia/5888", "tibia/23552", "tibia/94208", "tibia/376832")
CT = ("ct/50000", "ct/500000")
CT_NOISE = 0.15
"""RMS of the CT-like surface noise, mm (about a third of a 0.5 mm voxel)."""


def mesh_dir() -> str:
    import myo_sim

    return os.path.join(os.path.dirname(myo_sim.__file__), "models", "meshes")


def machine() -> str:
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()}"
    )


def bone_mesh(bone: str) -> trimesh.Trimesh:
    """A myo-sim bone (mm), repaired by load_mesh; l_foot is its calcaneus."""
    return load_mesh(os.path.join(mesh_dir(), bone + ".stl"), component=BONES[bone])[0]


def subdivided(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """``mesh`` midpoint-subdivided until it has ``faces`` triangles (4^k times its own)."""
    while len(mesh.faces) < faces:
        mesh = trimesh.Trimesh(*trimesh.remesh.subdivide(mesh.vertices, mesh.faces), process=False)
    if len(mesh.faces) != faces:
        raise ValueError(f"{faces} is not the tibia's faces times a power of 4")
    return mesh


def _smooth(mesh: trimesh.Trimesh, values: np.ndarray, rounds: int) -> np.ndarray:
    """``values`` (one per vertex) averaged over each vertex and its neighbours, ``rounds``
    times."""
    e = mesh.edges_unique
    n = len(mesh.vertices)
    adj = scipy.sparse.coo_matrix((np.ones(2 * len(e)), (e.ravel(), e[:, ::-1].ravel())), (n, n))
    adj = (adj + scipy.sparse.identity(n)).tocsr()
    adj = scipy.sparse.diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj
    for _ in range(rounds):
        values = adj @ values
    return values


def ct_like(faces: int, seed: int = 0) -> trimesh.Trimesh:
    """A closed CT-like tibia of about ``faces`` triangles, made from the myo-sim tibia.

    Loop subdivision smooths the visualisation mesh's facets away; quadric decimation
    (to ``faces``, or to a quarter of it then one midpoint subdivision above 200,000)
    leaves the irregular triangulation of a decimated segmentation; every vertex then
    moves along its normal by smooth noise (random values averaged over neighbours three
    times, scaled to an RMS of ``CT_NOISE`` mm), the ripple of a segmented surface.
    """
    mesh = bone_mesh("l_tibia")
    base = faces if faces <= 200_000 else faces // 4
    loops = int(np.ceil(np.log(base / len(mesh.faces)) / np.log(4)))
    v, f = trimesh.remesh.subdivide_loop(mesh.vertices, mesh.faces, iterations=loops)
    mesh = decimate(trimesh.Trimesh(v, f), base)
    if base != faces:
        mesh = trimesh.Trimesh(*trimesh.remesh.subdivide(mesh.vertices, mesh.faces), process=False)
    rng = np.random.default_rng(seed)
    noise = _smooth(mesh, rng.normal(size=len(mesh.vertices)), 3)
    noise *= CT_NOISE / np.sqrt(np.mean(noise**2))
    out = trimesh.Trimesh(mesh.vertices + noise[:, None] * mesh.vertex_normals, mesh.faces)
    if not out.is_watertight or out.volume <= 0:
        raise RuntimeError("the CT-like mesh is not closed and outward")
    return out


def make_mesh(name: str) -> trimesh.Trimesh:
    """A mesh by name: a myo-sim bone, ``tibia/FACES`` (subdivided) or ``ct/FACES``."""
    if name in BONES:
        return bone_mesh(name)
    kind, faces = name.split("/")
    if kind == "tibia":
        return subdivided(bone_mesh("l_tibia"), int(faces))
    return ct_like(int(faces))


def run_one(path: str, method: str, samples: int) -> dict:
    """Build one tree of the mesh saved at ``path`` (in this process) and measure it."""
    data = np.load(path)
    mesh = trimesh.Trimesh(data["vertices"], data["faces"], process=False)
    t0 = time.perf_counter()
    tree = build_tree(mesh, method=method, levels=5, branching=6, samples=500, seed=0)
    build = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    start, _ = leaf_triangles(tree, mesh)
    leaf_map = time.perf_counter() - t0
    t0 = time.perf_counter()
    quality = tree_quality(tree, mesh, samples=samples, seed=1, levels=[tree.levels - 1])
    leaf = quality.levels[0]
    return {
        "faces": len(mesh.faces),
        "build": build,
        "peak_mb": peak,
        "leaf_map": leaf_map,
        "map_pairs": int(start[-1]),
        "quality_s": time.perf_counter() - t0,
        "leaves": leaf.spheres,
        "coverage": leaf.coverage,
        "exact": quality.exact_coverage,
        "enclose": float(parents_enclose(tree).mean()),
        "max": leaf.protrusion_max,
        "mean": leaf.protrusion_mean,
        "vol": leaf.volume_ratio,
        "vol_err": leaf.volume_ratio_error,
    }


def measure(name: str, method: str, samples: int, folder: str) -> dict:
    """:func:`run_one` in a fresh process, on the mesh ``name`` saved once to ``folder``."""
    path = os.path.join(folder, name.replace("/", "-") + ".npz")
    if not os.path.exists(path):
        mesh = make_mesh(name)
        np.savez(path, vertices=mesh.vertices, faces=mesh.faces)
    cmd = [sys.executable, __file__, "--one", path, method, str(samples)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def myosim_table(args, folder: str) -> None:
    """Part 1: the four myo-sim bones, every builder, against Bradshaw and the code before."""
    print("meshes in mm, levels 5, branching 6, samples 500, seed 0; l_foot = its calcaneus")
    head = (
        f"{'bone':<9} {'method':<8} {'leaves':>6} {'build s':>7} {'peak MB':>7} "
        f"{'coverage':>8} {'max mm':>7} {'mean mm':>7} {'vol ratio':>13} {'enclose':>7} "
        f"{'Bradshaw M/B max':>16} {'before: s, MB, max mm':>22}"
    )
    print(head)
    print("-" * len(head))
    for bone in args.bones:
        for method in args.methods:
            q = measure(bone, method, args.samples, folder)
            merge, burst = BRADSHAW[bone]
            s, mb, mx = BEFORE[bone, method]
            print(
                f"{bone:<9} {method:<8} {q['leaves']:>6} {q['build']:>7.1f} {q['peak_mb']:>7.0f} "
                f"{100 * q['coverage']:>7.2f}% {q['max']:>7.2f} {q['mean']:>7.2f} "
                f"{q['vol']:>6.3f}+-{q['vol_err']:.3f} {100 * q['enclose']:>6.1f}% "
                f"{merge:>8.2f} / {burst:.2f} {s:>9.1f}, {mb:>4d}, {mx:>5.2f}",
                flush=True,
            )


def fine_table(args, folder: str) -> None:
    """Part 2: subdivided and CT-like meshes, burst, with the coarse tibia beside them."""
    print()
    print("fine meshes, burst: tibia/F = the myo-sim tibia midpoint-subdivided to F triangles")
    print(
        f"(the coarse tibia's shape); ct/F = a CT-like tibia of F triangles ({CT_NOISE} mm noise)"
    )
    head = (
        f"{'mesh':<13} {'triangles':>9} {'build s':>7} {'peak MB':>7} {'leaves':>6} "
        f"{'coverage':>8} {'exact':>7} {'enclose':>7} {'max mm':>7} {'mean mm':>7} "
        f"{'map s':>5} {'quality s':>9} {'before: s, MB, max mm':>22}"
    )
    print(head)
    print("-" * len(head))
    for name in ["l_tibia", *args.fine]:
        q = measure(name, "burst", args.samples, folder)
        before = BEFORE.get((name, "burst"))
        was = "-" if before is None else f"{before[0]:.1f}, {before[1]}, {before[2]:.2f}"
        if name == "tibia/23552":  # the 24,960 triangles (the tibia before repair)
            was = "over 600 s"
        print(
            f"{name:<13} {q['faces']:>9} {q['build']:>7.1f} {q['peak_mb']:>7.0f} "
            f"{q['leaves']:>6} {100 * q['coverage']:>7.2f}% {100 * q['exact']:>6.2f}% "
            f"{100 * q['enclose']:>6.1f}% {q['max']:>7.2f} {q['mean']:>7.2f} "
            f"{q['leaf_map']:>5.1f} {q['quality_s']:>9.1f} {was:>22}",
            flush=True,
        )


def query_table(args) -> None:
    """Part 3: the overlap query, fibre-like spheres (r 0.5-1.5 mm) near each burst tree."""
    print()
    print("overlap query, 5000 spheres near the surface, margin 1 mm (mean of 5 runs)")
    print(f"{'bone':<9} {'method':<8} {'pairs':>7} {'tree ms':>8} {'kdtree ms':>9}")
    rng = np.random.default_rng(0)
    for bone in args.bones:
        tree = build_tree(bone_mesh(bone), method="burst", levels=5, branching=6, seed=0)
        leaf_c, leaf_r = tree.leaves
        pick = rng.integers(len(leaf_c), size=5000)
        centers = leaf_c[pick] + rng.normal(scale=leaf_r[pick, None] * 1.2, size=(5000, 3))
        radii = rng.uniform(0.5, 1.5, 5000)
        timing = {}
        for how in ("tree", "kdtree"):
            query_overlaps(tree, centers, radii, 1.0, method=how)  # warm-up (KD-tree cache)
            t0 = time.perf_counter()
            for _ in range(5):
                pairs = query_overlaps(tree, centers, radii, 1.0, method=how)
            timing[how] = (time.perf_counter() - t0) / 5 * 1000
        print(
            f"{bone:<9} {'burst':<8} {len(pairs):>7} {timing['tree']:>8.1f} "
            f"{timing['kdtree']:>9.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bones", nargs="+", default=list(BONES))
    parser.add_argument("--methods", nargs="+", default=["octree", "hubbard", "burst"])
    parser.add_argument("--fine", nargs="+", default=[*FINE, *CT], help="tibia/F or ct/F")
    parser.add_argument("--samples", type=int, default=20000, help="quality surface samples")
    parser.add_argument("--skip-myosim", action="store_true")
    parser.add_argument("--skip-fine", action="store_true")
    parser.add_argument("--skip-query", action="store_true")
    parser.add_argument(
        "--one", nargs=3, metavar=("NPZ", "METHOD", "SAMPLES"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one[0], args.one[1], int(args.one[2]))))
        return
    print(f"machine: {machine()} (shared with other work; times are wall clock)")
    with tempfile.TemporaryDirectory(prefix="fibrewrap-bench-") as folder:
        if not args.skip_myosim:
            myosim_table(args, folder)
        if not args.skip_fine:
            fine_table(args, folder)
    if not args.skip_query:
        query_table(args)


if __name__ == "__main__":
    main()
