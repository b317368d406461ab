"""An independent check of any fibre configuration: penetration, pierced segments, link ratio.

The same measures as an :class:`~fibrewrap.solve.result.EquilibriumResult`'s certificate,
for nodes that come from anywhere (another solver, a hand-made start, a file): a fresh
search over all obstacles and fibre pairs, with the solver's attachment exemptions. And
:func:`inside_bones`, the check against the bones themselves that a sphere tree cannot
make: a tree's leaves cover a bone's surface, not always its inside, and the nodes next
to an attachment are exempt from their own bone, so a chain could slip in there and lie
inside the bone touching no leaf.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import check_obstacles
from ..errors import InputError
from ..fibre.chain import Fibre
from ..mesh.index import mesh_index
from ..mesh.winding import contains_indexed
from .result import pierced_segments
from .system import ChainSystem

__all__ = ["Certificate", "certify", "inside_bones"]


@dataclass(frozen=True)
class Certificate:
    """Feasibility of a configuration of fibres among obstacle spheres.

    Attributes
    ----------
    max_penetration : float
        The largest violation (>= 0, length unit) of any node or segment constraint.
    pierced : int
        Segments whose axis enters an obstacle sphere or a sphere of another fibre.
    max_link_ratio : float
        The largest |x_{i+1} - x_i| / (r_i + r_{i+1}).
    """

    max_penetration: float
    pierced: int
    max_link_ratio: float

    @property
    def feasible(self) -> bool:
        """Nothing penetrates and nothing passes through a fibre."""
        return self.max_penetration == 0.0 and self.pierced == 0


def certify(fibres, nodes, obstacles=None, obstacle_body=None,
            attachment_clearance=None, mesh=None) -> Certificate:  # fmt: skip
    """Check the nodes of fibres against obstacle spheres (or bone meshes) and each other.

    Parameters
    ----------
    fibres : list of Fibre
    nodes : list of (n_i, 3) float
        The nodes of each fibre (its ends are taken as given), length unit.
    obstacles, obstacle_body, attachment_clearance, mesh
        As for :func:`fibrewrap.solve_equilibrium` (with ``mesh``, against the meshes: a
        segment through a triangle is pierced, as a chain reaching inside a bone must be).

    Returns
    -------
    Certificate

    Examples
    --------
    >>> import numpy as np
    >>> from fibrewrap import Fibre, Funk, certify
    >>> fib = Fibre(origin=(-3, 0, 0), insertion=(3, 0, 0), n_spheres=4, radius=0.2,
    ...             material=Funk())
    >>> certify([fib], [fib.straight_nodes()], (np.zeros((1, 3)), np.array([0.5]))).pierced
    1
    """
    if isinstance(fibres, Fibre):
        fibres = [fibres]
    fibres = list(fibres)
    if not fibres or not all(isinstance(f, Fibre) for f in fibres):
        raise InputError("fibres: expected a non-empty list of Fibre")
    if len(nodes) != len(fibres):
        raise InputError(f"nodes: expected {len(fibres)} arrays (one per fibre), got {len(nodes)}")
    for i, (x, f) in enumerate(zip(nodes, fibres, strict=True)):
        x = np.asarray(x, dtype=float)
        if x.shape != (f.n_spheres, 3) or not np.all(np.isfinite(x)):
            raise InputError(f"nodes[{i}]: expected finite nodes of shape ({f.n_spheres}, 3)")
    centers, radii, body = check_obstacles(obstacles, obstacle_body)
    S = ChainSystem(fibres, centers, radii, body, attachment_clearance, mesh)
    X = np.concatenate([np.asarray(x, dtype=float) for x in nodes])
    S.build_index(X, pad=4.0 * float(S.radii.max()), reach=float(S.radii.max()))
    g = S.all_gaps(X, S.candidates(X, 0.0))
    _, L, _ = S.spring_geometry(X)
    link = float(np.max(L / (S.radii[S.seg_a] + S.radii[S.seg_b])))
    return Certificate(
        max_penetration=float(max(0.0, -g.min())) if g.size else 0.0,
        pierced=pierced_segments(S, X),
        max_link_ratio=link,
    )


def inside_bones(X, meshes, poses, exempt_end=None, end_body=None) -> np.ndarray:
    """The bone that holds each node's centre, by the bones' generalised winding numbers.

    Parameters
    ----------
    X : (N, 3) float
        Nodes in the world frame, length unit.
    meshes : list of trimesh.Trimesh or None
        Each body's mesh in its own frame (None: a body without a mesh, e.g. spheres).
    poses : (bodies, 4, 4) float
        Each body's pose (body frame to world).
    exempt_end : (N, 2) bool, optional
        Nodes exempt from contact with the body of their origin (column 0) or insertion
        (column 1), near that attachment (:class:`ChainSystem`'s ``exempt_end``).
    end_body : (N, 2) int, optional
        Those bodies (-1: none).

    Returns
    -------
    (N,) int
        The body whose mesh holds the node (:func:`fibrewrap.mesh.winding.contains`),
        -1 for none; a node is never inside a body it is exempt from.

    Examples
    --------
    >>> import numpy as np, trimesh
    >>> ball = trimesh.creation.icosphere(radius=10.0)
    >>> inside_bones(np.array([[0.0, 0, 0], [20.0, 0, 0]]), [ball], np.eye(4)[None]).tolist()
    [0, -1]
    """
    X = np.asarray(X, dtype=float)
    out = np.full(len(X), -1)
    for b, mesh in enumerate(meshes):
        if mesh is None or len(mesh.faces) == 0:
            continue
        R, t = poses[b][:3, :3], poses[b][:3, 3]
        local = (X - t) @ R
        # only points within the mesh's bounding box can be inside it
        index = mesh_index(mesh)
        check = (out < 0) & np.all((local >= index.lo) & (local <= index.hi), axis=1)
        if exempt_end is not None:
            check &= ~np.any(exempt_end & (end_body == b), axis=1)
        idx = np.flatnonzero(check)
        if len(idx):
            out[idx[contains_indexed(index, local[idx])]] = b
    return out
