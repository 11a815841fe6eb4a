"""Symmetric positive-definite systems banded in arc length with a dense border: the whole-run normal
equations [[A, B], [Bᵀ, D]] of the identification, A banded (slip states and irregularity coefficients ordered
along the track), B and D the few global unknowns (sensor biases).

Solved by LAPACK's banded Cholesky (``scipy.linalg.cholesky_banded``) and a Schur complement for the border, so
time and memory grow linearly with the run. The posterior covariance within the band — what the irregularities'
standard deviations need — comes from the banded factor by the Takahashi recursion (selected inversion), plus the
border's low-rank correction; nothing is sampled.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve, cho_solve_banded, cholesky_banded, solve_triangular
from threadpoolctl import threadpool_limits

# One BLAS thread: OpenBLAS's threads make the banded factorization (small blocks) and the recursion's
# matrix-vector products 50-100x slower, more so on a busy machine.
_ONE_THREAD = {"limits": 1, "user_api": "blas"}


class BorderedBandedSystem:
    """``[[A, B], [Bᵀ, D]] [x; y] = [g; h]`` with A (n × n) given by its lower band.

    Parameters
    ----------
    band
        (bw + 1, n) lower band of A: ``band[i - j, j] = A[i, j]`` for i ≥ j.
    border
        (n, m) B.
    corner
        (m, m) D.
    """

    def __init__(self, band: np.ndarray, border: np.ndarray, corner: np.ndarray):
        with threadpool_limits(**_ONE_THREAD):
            self._factorize(band, border, corner)

    def _factorize(self, band: np.ndarray, border: np.ndarray, corner: np.ndarray) -> None:
        self.factor = cholesky_banded(band, lower=True, check_finite=False)
        self.n, self.m = band.shape[1], border.shape[1]
        self.B = border
        self.X = cho_solve_banded((self.factor, True), border, check_finite=False) if self.m else border
        self.schur = cho_factor(corner - border.T @ self.X) if self.m else None

    def solve(self, g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The solution (x, y) for right-hand sides g (n,) and h (m,)."""
        with threadpool_limits(**_ONE_THREAD):
            return self._solve(g, h)

    def _solve(self, g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = cho_solve_banded((self.factor, True), g, check_finite=False)
        if not self.m:
            return u, np.zeros(0)
        y = cho_solve(self.schur, h - self.B.T @ u)
        return u - self.X @ y, y

    def sample(self, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``k`` draws (x (n, k), y (m, k)) from N(0, M⁻¹), M the bordered matrix: with M = W Wᵀ,
        W = [[L, 0], [Bᵀ L⁻ᵀ, L_S]] (L_S L_Sᵀ the Schur complement), the draw is W⁻ᵀ z, z ~ N(0, I):
        y = L_S⁻ᵀ z_y and x = L⁻ᵀ z_x − A⁻¹ B y."""
        from scipy.linalg import solve_banded

        with threadpool_limits(**_ONE_THREAD):
            L = self.factor
            bw, n = L.shape[0] - 1, L.shape[1]
            U = np.zeros_like(L)                         # Lᵀ in LAPACK's upper band form: U[bw + i − j, j]
            for d in range(bw + 1):
                U[bw - d, d:] = L[d, :n - d]
            x = solve_banded((0, bw), U, rng.standard_normal((n, k)), check_finite=False)
            if not self.m:
                return x, np.zeros((0, k))
            c, _ = self.schur                            # upper: S = cᵀ c, so L_S⁻ᵀ z = c⁻¹ z
            y = solve_triangular(c, rng.standard_normal((self.m, k)), lower=False, check_finite=False)
            return x - self.X @ y, y

    def corner_covariance(self) -> np.ndarray:
        """(m, m) block of the inverse that belongs to the border unknowns (their posterior covariance)."""
        return cho_solve(self.schur, np.eye(self.m)) if self.m else np.zeros((0, 0))

    def inverse_band(self) -> np.ndarray:
        """(bw + 1, n) lower band of the top-left block of the inverse, ``out[d, j] = inv[j + d, j]``.

        The Takahashi recursion on the banded factor L (A = L Lᵀ), from the last column back: with l the
        sub-diagonal part of column j of L and Z the inverse's band already known below and right of j,
        Z[j+1:, j] = −Z[j+1:, j+1:] l / L_jj and Z_jj = 1/L_jj² − lᵀ Z[j+1:, j] / L_jj. Cost O(n bw²), in a
        sliding dense window of 2 bw + 2 rows so memory stays O(n bw). The border adds X S⁻¹ Xᵀ.
        """
        with threadpool_limits(**_ONE_THREAD):
            return self._inverse_band()

    def _inverse_band(self, block: int | None = None) -> np.ndarray:
        """Blocked Takahashi recursion: b columns J at a time, K the bw rows below them,
        Z[K, J] = −Z[K, K] L_KJ L_JJ⁻¹ and Z[J, J] = (L_JJ⁻ᵀ − Z[J, K] L_KJ) L_JJ⁻¹, in matrix products
        and triangular solves (BLAS 3) instead of one matrix-vector product per column."""
        L = self.factor
        bw, n = L.shape[0] - 1, L.shape[1]
        # 64 columns: BLAS-3 sized products without a window much wider than the band (0.6× the column
        # recursion's time on 8 000 × 300 and 17 500 × 400 bands, one BLAS thread)
        b = max(1, min(n, block or 64))
        out = np.zeros_like(L)
        # Z on the columns/rows [j0, j0 + b + bw) (dense, valid within the band), slid back block by block
        win = b + bw
        W = np.zeros((win, win))
        r = np.arange(win)[:, None]
        c = np.arange(b)[None, :]
        d = r - c
        band_ok = (d >= 0) & (d <= bw)
        dd = np.clip(d, 0, bw)
        out_d = np.arange(bw + 1)[:, None]
        for j1 in range(n, 0, -b):
            j0 = max(0, j1 - b)
            nb = j1 - j0
            m = min(bw, n - j1)                       # rows K below the block
            cols = j0 + c[:, :nb]
            ok = band_ok[:nb + m, :nb] & (j0 + r[:nb + m] < n)
            B = np.where(ok, L[dd[:nb + m, :nb], np.minimum(cols, n - 1)], 0.0)
            Ljj, Lkj = B[:nb], B[nb:]
            Ljj_inv = solve_triangular(Ljj, np.eye(nb), lower=True, check_finite=False)
            # shift the window so that it starts at j0: the old window started at j1
            W2 = np.zeros((win, win))
            keep = win - nb
            W2[nb:nb + keep, nb:nb + keep] = W[:keep, :keep]
            W = W2
            if m:
                Zkk = W[nb:nb + m, nb:nb + m]
                Zkj = -(Zkk @ Lkj) @ Ljj_inv
                W[nb:nb + m, :nb] = Zkj
                W[:nb, nb:nb + m] = Zkj.T
                Zjj = (Ljj_inv.T - Zkj.T @ Lkj) @ Ljj_inv
            else:
                Zjj = Ljj_inv.T @ Ljj_inv
            W[:nb, :nb] = 0.5 * (Zjj + Zjj.T)
            # out[d, j] = Z[j + d, j] for the block's columns
            rows = c[:, :nb] + out_d
            valid = (rows < nb + m)
            out[:, j0:j1] = np.where(valid, W[np.minimum(rows, win - 1), c[:, :nb]], 0.0)
        return self._with_border(out)

    def _with_border(self, out: np.ndarray) -> np.ndarray:
        """Add the border's low-rank term X S⁻¹ Xᵀ to the band ``out`` of A⁻¹ (in place, returned)."""
        if self.m:
            bw, n = out.shape[0] - 1, out.shape[1]
            XS = cho_solve(self.schur, self.X.T).T          # X S⁻¹
            for d in range(bw + 1):
                out[d, :n - d] += np.einsum("ij,ij->i", XS[d:], self.X[:n - d])
        return out

    def _inverse_band_columns(self) -> np.ndarray:
        """The column-by-column recursion (the reference for :meth:`_inverse_band`)."""
        L = self.factor
        bw, n = L.shape[0] - 1, L.shape[1]
        out = np.zeros_like(L)
        size = min(n, 2 * bw + 2)
        lo = n - size
        W = np.zeros((size, size))
        for j in range(n - 1, -1, -1):
            if j < lo:
                new_lo = max(0, j + bw + 1 - size)
                keep = new_lo + size - lo
                W2 = np.zeros((size, size))
                W2[lo - new_lo:, lo - new_lo:] = W[:keep, :keep]
                W, lo = W2, new_lo
            i = j - lo
            m = min(bw, n - 1 - j)
            ljj = L[0, j]
            if m:
                lcol = L[1:m + 1, j]
                col = -(W[i + 1:i + 1 + m, i + 1:i + 1 + m] @ lcol) / ljj
                W[i + 1:i + 1 + m, i] = col
                W[i, i + 1:i + 1 + m] = col
                W[i, i] = 1.0 / ljj**2 - (lcol @ col) / ljj
                out[1:m + 1, j] = col
            else:
                W[i, i] = 1.0 / ljj**2
            out[0, j] = W[i, i]
        return self._with_border(out)
