"""Assembly of 3x3 node blocks into a banded (or dense) symmetric matrix, and its factorisation.

The Newton matrix of the chain problem is a sum of 3x3 blocks coupling two nodes. With the
unknowns ordered along the fibres it is banded, and LAPACK's banded Cholesky (dpbtrf, as in
``scipy.linalg.cholesky_banded``, called directly) factors it in O(n b^2). When contacts
couple far-apart unknowns the band is too wide and a dense Cholesky is used instead. A failed
factorisation means the matrix is not positive definite: the caller adds delta * I and
retries (inertia correction, Waechter & Biegler 2006, sec. 3.1).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.lapack import dpbtrf, dpbtrs

__all__ = ["BlockMatrix", "BlockScatter", "NewtonStructure", "SYM_I", "SYM_J", "SYM_DIAG"]

# a symmetric 3x3 block is stored as its upper triangle (xx, xy, xz, yy, yz, zz):
SYM_I, SYM_J = np.triu_indices(3)
SYM_DIAG = [0, 3, 5]  # the diagonal entries among the six
SYM_FULL = [0, 1, 2, 1, 3, 4, 2, 4, 5]  # the six expanded to the nine of a full block
_FULL_I, _FULL_J = np.divmod(np.arange(9), 3)  # (row, col) of the nine, row-major

# use the banded factorisation while the band holds less than this fraction of the columns
_BAND_FRACTION = 0.25


class BlockMatrix:
    """A symmetric positive definite candidate matrix built from node blocks, ready to factor.

    Parameters
    ----------
    n : int
        Number of unknowns (3 per free node).
    banded : bool
        ``storage`` is LAPACK upper banded storage with ``u`` superdiagonals, else dense.
    u : int
    storage : ((u + 1) * n,) or (n * n,) float
    """

    def __init__(self, n: int, banded: bool, u: int, storage: np.ndarray):
        self.n, self.banded, self.u = n, banded, u
        if banded:
            # upper banded storage: ab[u + i - j, j] = a[i, j], column-major as LAPACK keeps
            # it (so dpbtrf works in place, without a copy)
            self.ab = storage.reshape((u + 1, n), order="F")
            self.diag = self.ab[u]
        else:
            self.A = storage.reshape(n, n)
            self.diag = np.diag(self.A)
        self._fac = None

    @classmethod
    def from_storage(cls, st, storage) -> BlockMatrix:
        """Wrap the flat storage assembled for the structure ``st``."""
        return cls(st.n, st.banded, st.u, storage)

    def mean_diagonal(self) -> float:
        """Mean of the diagonal (a scale for the regularisation)."""
        return float(np.mean(np.abs(self.diag))) if self.n else 1.0

    def factor(self, delta: float, overwrite: bool = False) -> bool:
        """Cholesky factor of the matrix + delta * I; False when it is not positive definite.

        ``overwrite``: factor the banded storage in place (no copy); the matrix is then lost,
        also when the factorisation fails (assemble it again for a retry).
        """
        if self.banded:
            # LAPACK dpbtrf, on a copy unless told otherwise (a retry needs the matrix)
            ab = self.ab if overwrite else self.ab.copy(order="F")
            if delta:
                ab[self.u] += delta
            c, info = dpbtrf(ab, lower=0, overwrite_ab=1)
            self._fac = c if info == 0 else None
            return info == 0
        try:
            self._fac = cho_factor(self.A + delta * np.eye(self.n), check_finite=False)
        except LinAlgError:
            self._fac = None
            return False
        return True

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve with the last successful factorisation."""
        if self.banded:
            x, info = dpbtrs(self._fac, rhs, lower=0)
            if info != 0:  # pragma: no cover - a successful dpbtrf does not fail here
                raise LinAlgError(f"dpbtrs failed with info {info}")
            return x
        return cho_solve(self._fac, rhs, check_finite=False)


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
        return BlockMatrix.from_storage(self, A)


class BlockScatter:
    """The Newton matrix from stacked blocks in one ``np.bincount``, fixed per candidate set.

    The same matrix as :class:`NewtonStructure` (entry for entry, summed in the same order),
    but each value of the stacked source blocks goes straight to its place in the banded (or
    dense) storage through one precomputed index map, without the intermediate per-node sums.

    Parameters
    ----------
    n_free : int
        Number of free nodes (3 unknowns each).
    diag_pos, diag_src : (q,) int
        Free-node position of each diagonal contribution (-1: a fixed node, dropped) and the
        row of the stacked blocks it takes, added as is.
    off_i, off_j, off_src : (p,) int
        Free-node positions of the two nodes of each off-diagonal contribution (-1: dropped)
        and its source row, entered with a minus sign.
    n_src : int
        Number of rows of the stacked blocks (see :meth:`assemble`).
    """

    def __init__(self, n_free: int, diag_pos, diag_src, off_i, off_j, off_src, n_src: int,
                 slots=None):  # fmt: skip
        self.n_free, n = n_free, 3 * n_free
        self.n = n
        # contributions touching a fixed node are dropped
        kd = diag_pos >= 0
        dp, ds = diag_pos[kd], diag_src[kd]
        ko = (off_i >= 0) & (off_j >= 0)
        lo, hi, os_ = np.minimum(off_i, off_j)[ko], np.maximum(off_i, off_j)[ko], off_src[ko]
        self.u = int(3 * (hi - lo).max() + 2) if len(lo) else 2
        # full 9 x 9 blocks over three node slots (segment rows), (q, 3) free positions or -1
        slots = np.zeros((0, 3), np.intp) if slots is None else np.asarray(slots, np.intp)
        self.n_slots = len(slots)
        if len(slots):
            pi = np.repeat(slots, 3, axis=1)  # (q, 9): the node of each of the nine unknowns
            R = np.where(pi >= 0, 3 * pi + np.tile(np.arange(3), 3), -1)
            valid = (R[:, :, None] >= 0) & (R[:, None, :] >= 0)
            Rr = np.broadcast_to(R[:, :, None], valid.shape)
            Cc = np.broadcast_to(R[:, None, :], valid.shape)
            span = np.abs(Rr - Cc)[valid]
            if span.size:
                self.u = max(self.u, int(span.max()))
        self.banded = self.u < max(8, _BAND_FRACTION * n)
        unknowns = np.arange(n)  # node p's diagonal shift goes to unknowns 3 p .. 3 p + 2
        # (row, col, source value) of every entry: the upper six of each diagonal block, then
        # each node's three diagonal shifts (after its blocks, as NewtonStructure adds them),
        # then the nine of each off-diagonal block (lo < hi: all above the diagonal)
        r = np.concatenate(
            (((3 * dp)[:, None] + SYM_I).ravel(), unknowns, ((3 * lo)[:, None] + _FULL_I).ravel())
        )
        c = np.concatenate(
            (((3 * dp)[:, None] + SYM_J).ravel(), unknowns, ((3 * hi)[:, None] + _FULL_J).ravel())
        )
        self.src = np.concatenate(
            (
                ((6 * ds)[:, None] + np.arange(6)).ravel(),
                6 * n_src + unknowns // 3,
                ((6 * os_)[:, None] + np.array(SYM_FULL)).ravel(),
            )
        )
        self.n_plus = 6 * len(dp) + 3 * n_free  # the entries before these are added, then minus
        if self.banded:
            self.size = (self.u + 1) * n
            self.flat = (self.u + r - c) + c * (self.u + 1)  # column-major banded storage
        else:
            # dense: both triangles, the strictly upper entries mirrored after all the others
            self.size = n * n
            strict = np.flatnonzero(r != c)
            self.flat = np.concatenate((r * n + c, c[strict] * n + r[strict]))
            self.src = np.concatenate((self.src, self.src[strict]))
            self._minus = np.concatenate((np.arange(len(r)) >= self.n_plus, strict >= self.n_plus))
        self.slot_map = np.zeros((0, 81), np.intp)
        if len(slots):
            # where each of the 81 entries of a row's full block lands in the storage, -1 where
            # it does not: an unknown fixed, or (banded) below the diagonal
            keep = valid & (Rr <= Cc) if self.banded else valid
            if self.banded:
                flat = (self.u + Rr - Cc) + Cc * (self.u + 1)
            else:
                flat = Rr * n + Cc
            self.slot_map = np.where(keep, flat, -1).reshape(len(slots), 81)

    def assemble(self, blocks, shift, slot_blocks=None) -> BlockMatrix:
        """The matrix from ``blocks`` (n_src, 6), symmetric 3x3 blocks as their upper triangles
        (xx, xy, xz, yy, yz, zz), ``shift`` (n_free,) added to each node's diagonal, and the
        full symmetric blocks over the node slots given at construction, as ``slot_blocks`` =
        (rows (r,) int, blocks (r, 9, 9)) for the rows that carry any (see
        :func:`fibrewrap.contact.capsules.segment_blocks`)."""
        w = np.concatenate((blocks.ravel(), shift))[self.src]
        if self.banded:
            np.negative(w[self.n_plus :], out=w[self.n_plus :])
        else:
            np.negative(w, out=w, where=self._minus)
        A = np.bincount(self.flat, weights=w, minlength=self.size)
        if self.n_slots and slot_blocks is not None and len(slot_blocks[0]):
            near, full = slot_blocks
            _add_slots(A, self.slot_map, np.asarray(near, np.intp),
                       np.ascontiguousarray(full).reshape(len(near), 81))  # fmt: skip
        return BlockMatrix(self.n, self.banded, self.u, A)


@njit(cache=True)
def _add_slots(A, slot_map, near, full):  # pragma: no cover - compiled
    """A[slot_map[near[o], e]] += full[o, e] where the map is not -1."""
    for o in range(near.shape[0]):
        row = slot_map[near[o]]
        for e in range(81):
            t = row[e]
            if t >= 0:
                A[t] += full[o, e]
