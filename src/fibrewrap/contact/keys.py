"""Candidate keys: one int64 per constraint row, the same in every search, to carry multipliers.

Over N stacked fibre nodes and M obstacle spheres: a body row (node or segment a, obstacle k)
is ``a (M + 1) + k``; a fibre row (node or segment a, node b of another fibre) is
``(N + 1) (M + 1) + a (N + 1) + b``, above every body row; segment rows are offset by
``SEG_KEY_OFFSET`` above every node row (:attr:`fibrewrap.contact.pairs.ContactSet.keys`),
and pair rows by ``PAIR_KEY_OFFSET`` above the node-segment rows.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SEG_KEY_OFFSET", "PAIR_KEY_OFFSET", "body_keys", "pair_keys", "in_sorted"]

# segment-row keys follow every node-row key (those stay below (N + 1)^2 (M + 1) + ...)
SEG_KEY_OFFSET = np.int64(1) << np.int64(60)
# among the segment rows, the pair rows (segment a, the other segment's first node p) follow
# the node-segment rows (segment a, node p): the same pair key, offset
PAIR_KEY_OFFSET = np.int64(1) << np.int64(58)


def body_keys(a, k, n_obstacles: int) -> np.ndarray:
    """(q,) int64 keys of the body rows (node or segment ``a``, obstacle ``k``)."""
    return np.asarray(a).astype(np.int64) * (n_obstacles + 1) + k


def pair_keys(a, b, n_nodes: int, n_obstacles: int) -> np.ndarray:
    """(q,) int64 keys of the fibre rows (node or segment ``a``, node ``b``)."""
    offset = np.int64(n_nodes + 1) * np.int64(n_obstacles + 1)
    return offset + (np.asarray(a).astype(np.int64) * (n_nodes + 1) + b)


def in_sorted(keys, sorted_keys) -> np.ndarray:
    """(q,) bool: which of ``keys`` (q,) are in ``sorted_keys`` (m,), sorted ascending.

    A binary search per key (``np.searchsorted``): the candidate sets keep their keys sorted
    (:meth:`fibrewrap.contact.pairs.ContactSet.build`), so this replaces ``np.isin`` and its
    sort of both arrays.
    """
    keys = np.asarray(keys)
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), bool)
    i = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    return sorted_keys[i] == keys
