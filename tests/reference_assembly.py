"""The tests' reference assembly of the Newton matrix: per node, by one bincount.

An independent layout for the node rows' blocks (springs and node contacts, no segment
rows), summed in the same order as the solver's one (:func:`fibrewrap.solve.assembly.
newton_scatter` into a :class:`fibrewrap.solve.linalg.BlockScatter`), so the two must give
the same matrix entry for entry.
"""

from __future__ import annotations

import numpy as np

from fibrewrap.solve.linalg import _BAND_FRACTION, SYM_DIAG, SYM_I, SYM_J, BlockMatrix

SYM_FULL = [0, 1, 2, 1, 3, 4, 2, 4, 5]  # the six of a symmetric block expanded to its nine


class NewtonStructure:
    """Where the 3x3 blocks of the Newton matrix go, fixed while the candidate set is.

    Diagonal contributions are summed per free node with one bincount over their six entries;
    off-diagonal blocks (springs, and fibre-fibre contacts) are scattered into the upper banded
    storage (or a dense matrix when the band is too wide) with precomputed flat indices.
    Contributions that touch a fixed node go to a dummy slot that is dropped.

    Parameters
    ----------
    n_free : int
        Number of free nodes (3 unknowns each).
    diag_pos : (q,) int
        The free-node position of each diagonal contribution (-1: a fixed node, dropped).
    off_i, off_j : (p,) int
        Free-node positions of the two nodes of each off-diagonal block (-1: dropped).
    """

    def __init__(self, n_free: int, diag_pos, off_i, off_j):
        self.n_free = n_free
        n = self.n = 3 * n_free
        # diagonal contributions: six entries each, a fixed node's into the dummy node n_free
        pos = np.where(diag_pos >= 0, diag_pos, n_free)
        self.diag_flat = ((6 * pos)[:, None] + np.arange(6)).ravel()
        keep = (off_i >= 0) & (off_j >= 0)
        pi, pj = np.where(keep, off_i, 0), np.where(keep, off_j, 0)
        lo, hi = np.minimum(pi, pj), np.maximum(pi, pj)
        self.u = int(3 * (hi - lo).max() + 2) if len(lo) else 2
        self.banded = self.u < max(8, _BAND_FRACTION * n)
        a = np.arange(3)
        # block entry (alpha, beta) of a block at (lo, hi) lands at (3 lo + alpha, 3 hi + beta)
        # (the blocks are symmetric, so a block below the diagonal is stored above it as is)
        r_off = ((3 * lo)[:, None, None] + a[None, :, None] + 0 * a[None, None, :]).ravel()
        c_off = ((3 * hi)[:, None, None] + 0 * a[None, :, None] + a[None, None, :]).ravel()
        drop = np.repeat(~keep, 9)
        # diagonal blocks: the upper six entries (alpha <= beta) of each node's block
        d = 3 * np.arange(n_free)
        r_d = (d[:, None] + SYM_I[None, :]).ravel()
        c_d = (d[:, None] + SYM_J[None, :]).ravel()
        r, c = np.concatenate([r_d, r_off]), np.concatenate([c_d, c_off])
        # the entries that exist (for a sparse triplet format), in the order of the values
        self.kept = np.flatnonzero(np.concatenate([np.zeros(len(r_d), bool), drop]) == 0)
        self.r, self.c = r[self.kept], c[self.kept]
        if self.banded:
            self.size = (self.u + 1) * n
            flat = (self.u + r - c) + c * (self.u + 1)  # column-major banded storage
        else:
            # dense: both triangles (the strictly upper entries mirrored)
            self.size = n * n
            flat = r * n + c
            strict = np.flatnonzero(r != c)
            self.mirror = strict
            mirror_flat = c[strict] * n + r[strict]
            mirror_flat[np.concatenate([np.zeros(len(r_d), bool), drop])[strict]] = self.size
        flat[len(r_d) :][drop] = self.size  # dropped entries: a dummy slot past the end
        self.flat = flat if self.banded else np.concatenate([flat, mirror_flat])

    def _values(self, diag_blocks, off_blocks, shift) -> np.ndarray:
        D = np.bincount(self.diag_flat, weights=diag_blocks.ravel(), minlength=6 * self.n_free + 6)[
            : 6 * self.n_free
        ].reshape(-1, 6)
        if shift is not None:
            D[:, SYM_DIAG] += shift[:, None]
        return np.concatenate([D.ravel(), off_blocks[:, SYM_FULL].ravel()])

    def values(self, diag_blocks, off_blocks, shift=None) -> np.ndarray:
        """Upper-triangle entries at (``self.r``, ``self.c``), each (row, col) once.

        ``diag_blocks`` (q, 6) and ``off_blocks`` (p, 6) are symmetric 3x3 blocks as their
        upper triangles (xx, xy, xz, yy, yz, zz), in the order of ``diag_pos`` and ``off_i``;
        ``shift`` (n_free,) is added to each node's three diagonal entries.
        """
        return self._values(diag_blocks, off_blocks, shift)[self.kept]

    def assemble(self, diag_blocks, off_blocks, shift=None) -> BlockMatrix:
        """The matrix (banded or dense) from the contributions, see :meth:`values`."""
        vals = self._values(diag_blocks, off_blocks, shift)
        if not self.banded:
            vals = np.concatenate([vals, vals[self.mirror]])
        A = np.bincount(self.flat, weights=vals, minlength=self.size + 1)[: self.size]
        return BlockMatrix(self.n, self.banded, self.u, A)


def newton_structure(S, cs) -> NewtonStructure:
    """Block positions of the Hessian for the candidates ``cs`` (see :func:`hessian_blocks`)."""
    nb = cs.n_body
    pos = S.pos
    diag = np.concatenate((pos[S.seg_a], pos[S.seg_b], pos[cs.a], pos[cs.b[nb:]]))
    off_i = np.concatenate((pos[S.seg_a], pos[cs.a[nb:]]))
    off_j = np.concatenate((pos[S.seg_b], pos[cs.b[nb:]]))
    return NewtonStructure(S.n_free, diag, off_i, off_j)


def newton_blocks(S, sp, normal, dist, lam, sigma, spring_factor=1.0):
    """Spring blocks K (S, 6) and contact blocks W (m, 6), see ``ChainSystem.newton_stack``."""
    out = S.newton_stack(sp, normal, dist, lam, sigma, spring_factor)
    return out[: len(S.seg_a)], out[len(S.seg_a) :]


def hessian_blocks(S, sp, cs, normal, dist, lam, sigma, spring_factor=1.0):
    """Diagonal and off-diagonal blocks of H_E - sum lam_j H(g_j) + J^T Sigma J.

    Springs contribute K = F'/l0 u u^T + F/L (I - u u^T) at both nodes and -K between
    them; a contact contributes W_j = sigma_j n n^T - lam_j (I - n n^T) / dist_j at node a
    (and b), and -W_j between a and b. All blocks are symmetric and returned as their upper
    triangles, (q, 6) diagonal and (p, 6) off-diagonal contributions in the order of
    :func:`newton_structure`.
    """
    K, W = newton_blocks(S, sp, normal, dist, lam, sigma, spring_factor)
    Wf = W[cs.n_body :]
    return np.concatenate([K, K, W, Wf]), -np.concatenate([K, Wf])
