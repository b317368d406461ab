"""Local force scales: what each node's balance and each row's complementarity are measured against.

A fibre's tension can span many orders of magnitude (an exponential law stretched at one end
and slack at the other, Funk B = 200 at 18 % strain against 5 %: 6e16 N against 1e6 N), so a
stationarity test relative to the largest force of the system passes nodes whose own forces
are out of balance by their whole size. Each free node is instead measured against the forces
it bears: its two springs' tensions and its contacts' forces, at least the system's nominal
force ``S.f_ref`` (the linearised force at 1 % strain); each constraint row against the
largest scale of its free nodes. The interior-point method stops, and the second-order test
and the reported contacts count a row as active, by these scales.
"""

from __future__ import annotations

import numpy as np

from ..contact.rows import ContactRows, RowGeometry
from .system import ChainSystem

__all__ = ["force_scales"]


def force_scales(S: ChainSystem, sp, rows: ContactRows, geo: RowGeometry, lam):
    """The local force scales at a configuration, N.

    Parameters
    ----------
    S : ChainSystem
        In the node order ``rows`` were built for.
    sp : tuple
        ``S.springs(X)``: its fourth entry holds the spring forces (n_springs,).
    rows, geo : ContactRows, RowGeometry
        The candidate rows and their geometry at X.
    lam : (n_rows,) float
        The rows' multipliers (contact forces), N.

    Returns
    -------
    node : (n_free,) float
        Per free node (band order): max(f_ref, |F| of its two springs, its contact forces).
    row : (n_rows,) float
        Per row: the largest ``node`` of its free nodes.
    """
    F = np.abs(sp[3])
    s_in, s_out = S.node_springs()
    node = np.maximum(np.maximum(F.take(s_in), F.take(s_out)), S.f_ref)
    row = rows.force_scales(geo, lam, node)
    return node, row
