"""How deep the straight line between a fibre's attachments goes into bone.

The straight line is the path OpenSim or MuJoCo gives a ligament with two path points and
no wrap object; this is how far it cuts through the bones fibrewrap wraps.
"""

from __future__ import annotations

import numpy as np


def straight_line_depths(origins, insertions, bodies, poses, samples: int = 32) -> np.ndarray:
    """The deepest point of each straight origin-insertion line inside any body, every step.

    Parameters
    ----------
    origins, insertions : (steps, fibres, 3) float
        World attachment points, scene unit.
    bodies : list of Body
        With ``mesh`` in the body frame (scene unit).
    poses : (steps, bodies, 4, 4) float
        World pose of each body at each step.
    samples : int
        Points along each line (both ends included).

    Returns
    -------
    (steps, fibres) float
        The largest distance from a point of the line inside a body to that body's
        surface, scene unit; 0 where the line stays outside every body.
    """
    from ..mesh.proximity import signed_distance  # noqa: PLC0415

    origins, insertions = np.asarray(origins, float), np.asarray(insertions, float)
    n_steps, n_fibres = origins.shape[:2]
    t = np.linspace(0.0, 1.0, samples)[None, None, :, None]
    line = origins[:, :, None, :] + t * (insertions - origins)[:, :, None, :]  # (s, f, k, 3)
    depth = np.zeros(line.shape[:3])  # 0 outside every body
    for b, body in enumerate(bodies):
        rot, shift = poses[:, b, :3, :3], poses[:, b, :3, 3]
        # world -> body frame, step by step: R^T (x - p)
        local = np.einsum("sji,sfkj->sfki", rot, line - shift[:, None, None, :]).reshape(-1, 3)
        lo, hi = body.mesh.bounds
        near = np.flatnonzero(np.all((local >= lo) & (local <= hi), axis=1))
        if len(near) == 0:
            continue
        # negative inside: the closest face's normal, or the winding number at an edge
        d = -signed_distance(body.mesh, local[near])
        flat = depth.reshape(-1)
        flat[near] = np.maximum(flat[near], d)
    return depth.max(axis=2)


def step_depths(scene, bodies, results) -> np.ndarray:
    """(steps, fibres) :func:`straight_line_depths` at the steps of ``results``, scene unit.

    Parameters
    ----------
    scene : Scene
    bodies : list of Body
    results : sequence of StepResult
        Their ``step`` numbers pick the poses.
    """
    from ..simulate import attachments, body_poses  # noqa: PLC0415

    if not results:
        return np.zeros((0, len(scene.fibres)))
    poses = np.stack([body_poses(scene, r.step) for r in results])
    ends = [attachments(scene, p) for p in poses]
    origins, inserts = np.stack([e[0] for e in ends]), np.stack([e[1] for e in ends])
    return straight_line_depths(origins, inserts, bodies, poses)
