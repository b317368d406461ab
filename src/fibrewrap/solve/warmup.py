"""Load the solver's compiled kernels before a run's first step needs them, in the background.

numba keeps each compiled kernel in a cache beside its module, but a process still loads
every kernel on its first call: about 5 ms each, 0.25 s for the 28 that the demo's first
step calls. :func:`warm_up` solves a tiny quasi-static sequence (two fibres over two bodies'
spheres, a cold step and two warm ones) in a daemon thread, so that the loading overlaps
with what a run does before its steps (reading the scene and meshes, building or reading
the sphere trees). The arrays have the types a scene's solve passes, so every kernel is
loaded from its cache, none compiled again; a run joins the thread before its first step,
and a run refused on the way before it returns.
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["warm_up"]


_started: list[threading.Thread] = []  # the process's one warm-up thread, once started
_lock = threading.Lock()


def warm_up() -> threading.Thread:
    """Start loading the compiled kernels in a daemon thread; returns it (to join).

    The first call in a process starts the thread; later calls return the same one.

    Examples
    --------
    >>> warm_up().join()
    """
    with _lock:
        if not _started:
            thread = threading.Thread(target=_tiny_sequence, name="fibrewrap-warm-up",
                                      daemon=True)  # fmt: skip
            thread.start()
            _started.append(thread)
        return _started[0]


def _tiny_sequence() -> None:
    """Two Funk fibres side by side, crossing the spheres of two bodies, attached to them:
    a cold solve (sweep start, presolve, lift, interior point, second-order test, the
    certificate) and two warm steps as the spheres move (carried candidates, the compiled
    lift rounds). Nothing is returned or kept; a failure only leaves the loading to the
    run (it is not the run's to report)."""
    from ..fibre import Fibre, Funk  # noqa: PLC0415
    from .equilibrium import solve_equilibrium  # noqa: PLC0415

    try:
        fibres = [
            Fibre(
                origin=(-6.0, y, 0.0),
                insertion=(6.0, y, 0.0),
                n_spheres=12,
                radius=0.4,
                material=Funk(A=2.0, B=20.0),
                rest_length=11.8,
                origin_body=0,
                insertion_body=1,
            )  # fmt: skip
            for y in (-0.45, 0.45)
        ]
        centers = np.array([[-2.0, 0.0, -1.2], [2.0, 0.0, -1.0]])
        radii = np.array([1.6, 1.5])
        body = np.array([0, 1])
        res = solve_equilibrium(fibres, obstacles=(centers, radii), obstacle_body=body)
        for k in (1, 2):
            # the spheres pushed a little into the fibres: shallow overlaps to lift
            moved = centers + [0.0, 0.02 * k, 0.05 * k]
            res = solve_equilibrium(fibres, obstacles=(moved, radii), obstacle_body=body,
                                    x0=res.nodes, warm=res)  # fmt: skip
    except Exception:  # noqa: BLE001 - a warm-up that fails leaves the loading to the run
        return
