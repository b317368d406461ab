"""Where the Newton matrix's blocks go: its one layout, built once per candidate set.

The blocks themselves are the problem's (:meth:`.system.ChainSystem.newton_stack`: each
spring's K, each node row's W, and the segment rows' 12 x 12 blocks from
:mod:`fibrewrap.contact.capsules`); the storage and its factorisation are
:mod:`.linalg`'s and :mod:`.ldl`'s. This module says, for one candidate set, which
free-node block each stacked block adds to: the layout a :class:`.linalg.BlockScatter`
then fills every iteration.
"""

from __future__ import annotations

import numpy as np

from ..contact.capsules import segment_slots
from ..contact.pairs import ContactSet
from .linalg import BlockScatter

__all__ = ["newton_scatter"]


def newton_scatter(S, cs: ContactSet) -> BlockScatter:
    """Where the blocks of ``S.newton_stack`` go in the Newton matrix for the candidates ``cs``.

    Parameters
    ----------
    S : ChainSystem
        The problem: its free-node positions ``S.pos`` (N,) int (-1: a fixed node) and its
        springs ``S.seg_a``, ``S.seg_b`` (s,) int.
    cs : ContactSet
        The candidate rows: node rows (body rows first, then fibre pairs) and segment rows.

    Returns
    -------
    BlockScatter
        Each spring's K at both its nodes and -K between them; each contact's W at node a
        (and a free node b) and -W between a and b; each segment row's full block over its
        four node slots (point or y_p, x_a, x_{a+1}, y_{p+1}; -1 where fixed, an obstacle or
        none).
    """
    nb, m, ns = cs.n_body, len(cs), len(S.seg_a)
    pos = S.pos
    fib = ns + nb + np.arange(m - nb)  # the W rows of the fibre pairs
    springs = np.arange(ns)
    diag = np.concatenate((pos[S.seg_a], pos[S.seg_b], pos[cs.a], pos[cs.b[nb:]]))
    diag_src = np.concatenate((springs, springs, ns + np.arange(m), fib))
    off_i = np.concatenate((pos[S.seg_a], pos[cs.a[nb:]]))
    off_j = np.concatenate((pos[S.seg_b], pos[cs.b[nb:]]))
    off_src = np.concatenate((springs, fib))
    slots = segment_slots(pos, cs.seg) if len(cs.seg) else None
    return BlockScatter(S.n_free, diag, diag_src, off_i, off_j, off_src, ns + m, slots)
