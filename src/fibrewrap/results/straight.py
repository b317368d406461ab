"""How deep the straight line between a fibre's attachments goes into bone.

The straight line is the path OpenSim or MuJoCo gives a ligament with two path points and
no wrap object; this is how far it cuts through the bones fibrewrap wraps.
"""

from __future__ import annotations

import numpy as np


def straight_line_depths(origins, insertions, bodies, poses, samples: int = 96) -> np.ndarray:
    """The deepest point of each straight origin-insertion line inside any body.

    Parameters
    ----------
    origins, insertions : (fibres, 3) float
        World attachment points at one step, scene unit.
    bodies : list of Body
        With ``mesh`` in the body frame (scene unit).
    poses : (bodies, 4, 4) float
        World pose of each body at the step.
    samples : int
        Points along each line (both ends included).

    Returns
    -------
    (fibres,) float
        The largest distance from a point of the line inside a body to that body's
        surface, scene unit; 0 where the line stays outside every body.
    """
    from ..mesh import contains  # noqa: PLC0415
    from ..mesh.proximity import surface_distance  # noqa: PLC0415

    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    line = origins[:, None, :] + t * (insertions - origins)[:, None, :]  # (f, s, 3)
    pts = line.reshape(-1, 3)
    depth = np.zeros(len(pts))
    for body, pose in zip(bodies, poses, strict=True):
        local = (pts - pose[:3, 3]) @ pose[:3, :3]  # world -> body frame
        lo, hi = body.mesh.bounds
        near = np.flatnonzero(np.all((local >= lo) & (local <= hi), axis=1))
        if len(near) == 0:
            continue
        inside = near[contains(body.mesh, local[near])]
        if len(inside):
            depth[inside] = np.maximum(depth[inside], surface_distance(body.mesh, local[inside]))
    return depth.reshape(len(origins), samples).max(axis=1)
