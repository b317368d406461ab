"""Bodies of a scene: their meshes read, their sphere trees built (and cached) or read.

:func:`load_bodies` reads every mesh (so that a bad mesh is reported before any work);
:func:`build_bodies` then turns each into the leaf spheres the fibres are tested
against, building sphere trees or reading them from a cache keyed by the mesh content
and the tree parameters, so that a second run does not rebuild them.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from .._version import __version__
from ..errors import InputError
from .schema import BodySpec, Scene


@dataclass(frozen=True, eq=False)
class Body:
    """A body ready for simulation, in its own frame and the scene's unit.

    Attributes
    ----------
    name : str
    mesh : trimesh.Trimesh
        For drawing and VTK output (a sphere body gets an icosphere).
    leaf_centers : (m, 3) float
    leaf_radii : (m,) float
        The spheres fibres must not penetrate (the leaves of the sphere tree).
    tree : SphereTree or None
    tree_source : str
        ``"built"``, ``"cache"``, ``"file"`` or ``"sphere"``.
    repair : str
        What loading the mesh repaired (one line), or "".
    """

    name: str
    mesh: trimesh.Trimesh
    leaf_centers: np.ndarray
    leaf_radii: np.ndarray
    tree: object = None
    tree_source: str = ""
    repair: str = ""


def load_bodies(scene: Scene) -> list[tuple[BodySpec, trimesh.Trimesh | None, str]]:
    """Read every body's mesh in the scene's unit: (spec, mesh or None, repair note).

    Raises
    ------
    InputError
        A mesh that cannot be read, is open (unless the body's ``repair = "close"``) or
        cannot enclose a volume, naming the scene field.
    """
    from ..mesh import load_mesh  # noqa: PLC0415

    out = []
    for i, spec in enumerate(scene.bodies):
        if spec.mesh is None:
            out.append((spec, None, ""))
            continue
        close = spec.repair == "close"
        try:
            mesh, note = load_mesh(
                spec.mesh,
                mesh_units=spec.mesh_units,
                units=scene.units,
                component=spec.component,
                close=close,
            )
        except InputError as exc:
            hint = "" if close or "closed surface, got" not in str(exc) else (
                f' (body[{i}].repair = "close" closes it)'
            )  # fmt: skip
            raise InputError(f"{scene.path}: body[{i}].mesh: {exc}{hint}") from None
        out.append((spec, scale_mesh(mesh, spec.mesh_scale), note))
    return out


def scale_mesh(mesh: trimesh.Trimesh, scale) -> trimesh.Trimesh:
    """The mesh with its vertices scaled by ``scale`` (3,) along x, y, z.

    OpenSim's ``scale_factors``; an odd number of negative factors mirrors the mesh, so
    its faces are turned over to keep their normals pointing out.
    """
    scale = np.asarray(scale, float)
    if np.all(scale == 1.0):
        return mesh
    faces = np.asarray(mesh.faces)
    if np.prod(np.sign(scale)) < 0:
        faces = faces[:, ::-1]
    return trimesh.Trimesh(np.asarray(mesh.vertices) * scale, faces, process=False)


def tree_cache_key(spec: BodySpec, units: str) -> str:
    """A key for a body's sphere tree: mesh bytes, units, component, tree parameters, versions.

    The package version and the builder's own
    (:data:`fibrewrap.spheretree.build.BUILDER_VERSION`, raised whenever the trees built
    for the same input change) are part of it, so that a cached tree of an older builder
    is never read back as this one's.
    """
    from ..spheretree.build import BUILDER_VERSION  # noqa: PLC0415

    h = hashlib.sha256()
    h.update(Path(spec.mesh).read_bytes())
    t = spec.tree
    h.update(
        f"{units}|{spec.mesh_units}|{spec.component}|{t.method}|{t.levels}|{t.branching}"
        f"|{t.samples}|{t.seed}|{__version__}|builder {BUILDER_VERSION}".encode()
    )
    if tuple(spec.mesh_scale) != (1.0, 1.0, 1.0):  # unscaled keys stay as they were
        h.update(f"|scale {tuple(float(s) for s in spec.mesh_scale)}".encode())
    return h.hexdigest()[:16]


def _build(mesh: trimesh.Trimesh, spec: BodySpec):
    """Build one body's tree (runs in a worker process)."""
    from ..spheretree import build_tree  # noqa: PLC0415

    t = spec.tree
    return build_tree(
        mesh,
        method=t.method,
        levels=t.levels,
        branching=t.branching,
        samples=t.samples,
        seed=t.seed,
    )


def build_bodies(
    scene: Scene,
    loaded: list[tuple[BodySpec, trimesh.Trimesh | None, str]],
    cache_dir: Path | None = None,
    progress: Callable[[str], None] | None = None,
    workers: int | None = None,
) -> list[Body]:
    """Turn loaded bodies into leaf spheres: build trees (or reuse the cache) or read them.

    Trees that are not in the cache are built in parallel, one process a tree, on up to
    ``workers`` processes (default: the number of cores); each tree is deterministic for
    its seed, so the result does not depend on the number of workers.

    Parameters
    ----------
    scene : Scene
    loaded : list
        What :func:`load_bodies` returned.
    cache_dir : Path or None
        Where built trees are kept as ``NAME-KEY.sph``; None: no cache.
    progress : callable or None
        Called with a short label as each body's tree is done.
    workers : int or None
        Processes for tree building.

    Returns
    -------
    list of Body
    """
    from ..spheretree import read_sph, write_sph  # noqa: PLC0415

    trees: dict[int, tuple[object, str]] = {}
    to_build: list[int] = []
    caches: dict[int, Path] = {}  # where each built tree goes (the key reads the mesh once)
    for i, (spec, _mesh, _note) in enumerate(loaded):
        if spec.sphere_radius is not None:
            continue
        if spec.spheres is not None:
            try:
                trees[i] = (read_sph(spec.spheres), "file")
            except (InputError, ValueError, OSError) as exc:
                raise InputError(f"{scene.path}: body[{i}].spheres: {exc}") from None
            continue
        if cache_dir is not None:
            cache = Path(cache_dir) / f"{spec.name}-{tree_cache_key(spec, scene.units)}.sph"
            caches[i] = cache
            if cache.is_file():
                try:
                    trees[i] = (read_sph(cache), "cache")
                    continue
                except (InputError, ValueError, OSError):
                    pass  # a damaged cache entry is rebuilt
        to_build.append(i)

    def done(i: int, tree) -> None:
        spec = loaded[i][0]
        trees[i] = (tree, "built")
        if i in caches:
            cache = caches[i]
            cache.parent.mkdir(parents=True, exist_ok=True)
            tmp = cache.with_suffix(".tmp")
            write_sph(tmp, tree)
            tmp.replace(cache)
        if progress is not None:
            progress(f"{spec.name}: {spec.tree.method} tree built")

    n_workers = min(len(to_build), workers or os.cpu_count() or 1)
    if n_workers > 1:
        # one process a tree: the builders are numpy/scipy code that holds the GIL
        from ..spheretree.build import worker_init  # noqa: PLC0415

        # workers end with this process, even when it is killed (kill -9); they are spawned,
        # not forked: a fork copies the locks other threads hold (a run loads the solver's
        # compiled kernels in a thread meanwhile, fibrewrap.solve.warmup) and can deadlock
        init = {"initializer": worker_init, "initargs": (os.getpid(),)}
        spawn = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=spawn, **init) as pool:
            futures = {pool.submit(_build, loaded[i][1], loaded[i][0]): i for i in to_build}
            for future in as_completed(futures):
                done(futures[future], future.result())
    else:
        for i in to_build:
            done(i, _build(loaded[i][1], loaded[i][0]))

    bodies = []
    for i, (spec, mesh, note) in enumerate(loaded):
        if spec.sphere_radius is not None:
            centers = np.asarray(spec.sphere_center, float).reshape(1, 3)
            radii = np.array([spec.sphere_radius])
            shape = trimesh.creation.icosphere(subdivisions=3, radius=spec.sphere_radius)
            shape.apply_translation(centers[0])
            bodies.append(Body(spec.name, shape, centers, radii, None, "sphere"))
            continue
        tree, source = trees[i]
        c, r = (np.asarray(a) for a in tree.leaves)
        if mesh is None:  # a ready .sph tree: draw its leaves
            mesh = trimesh.util.concatenate(
                [
                    trimesh.creation.icosphere(1, radius=ri).apply_translation(ci)
                    for ci, ri in zip(c, r, strict=True)
                ]
            )
        bodies.append(Body(spec.name, mesh, c, r, tree, source, note))
    return bodies
