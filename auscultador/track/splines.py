"""B-splines: least-squares fits on uniform knots (scipy) and their CasADi graphs (``casadi.bspline``).

Every smooth function of the package (rails, frame angles, the prescribed advance) is one of these, so its
derivatives of any order come from automatic differentiation instead of finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class SplineBasis:
    """A clamped B-spline basis on uniform knots over ``[a, b]``.

    Attributes
    ----------
    a, b
        Domain. CasADi's ``bspline`` returns 0 outside it, so callers must stay inside.
    h
        Knot spacing (the last interval is stretched to end exactly at ``b``).
    degree
        Polynomial degree (5: the right-hand side stays C⁴ across knots).
    """

    a: float
    b: float
    h: float
    degree: int = 5

    @property
    def knots(self) -> np.ndarray:
        """Full clamped knot vector (boundary knots repeated ``degree + 1`` times)."""
        n = max(1, int(round((self.b - self.a) / self.h)))
        inner = np.linspace(self.a, self.b, n + 1)
        return np.r_[[self.a] * self.degree, inner, [self.b] * self.degree]

    @property
    def n_coefficients(self) -> int:
        return len(self.knots) - self.degree - 1

    def fit(self, x: np.ndarray, y: np.ndarray, dy: np.ndarray | None = None,
            derivative_weight: float = 0.0) -> np.ndarray:
        """Least-squares coefficients ``(n_coefficients, m)`` of the spline closest to samples ``y(x)``.

        Parameters
        ----------
        x, y
            Samples, ``y`` of shape ``(n,)`` or ``(n, m)``.
        dy
            Optional samples of the derivative, fitted with weight ``derivative_weight`` (a length or time
            scale): residual ``derivative_weight * (f'(x) - dy)``.

        Notes
        -----
        Sparse normal equations (banded, ``degree + 1`` bands), so the cost is linear in the number of
        samples and knots. A tiny ridge keeps knot intervals without samples determined.
        """
        import scipy.sparse as sps
        from scipy.interpolate import BSpline
        from scipy.sparse.linalg import spsolve

        y2 = y.reshape(len(x), -1)
        x = np.clip(x, self.a, self.b)      # samples on the ends may miss the domain by rounding
        B = BSpline.design_matrix(x, self.knots, self.degree).tocsr()
        AtA = B.T @ B
        Atb = B.T @ y2
        if dy is not None and derivative_weight != 0.0:
            dB = _derivative_design(x, self.knots, self.degree)
            AtA = AtA + derivative_weight**2 * (dB.T @ dB)
            Atb = Atb + derivative_weight**2 * (dB.T @ dy.reshape(len(x), -1))
        scale = AtA.diagonal().max()
        AtA = (AtA + 1e-12 * scale * sps.eye(AtA.shape[0])).tocsc()
        c = spsolve(AtA, Atb)
        return np.asarray(c).reshape(self.n_coefficients, -1)

    def evaluate(self, coeffs: np.ndarray, x: np.ndarray, nu: int = 0) -> np.ndarray:
        """Numpy evaluation (derivative order ``nu``) of the spline with ``coeffs``."""
        from scipy.interpolate import BSpline

        return BSpline(self.knots, coeffs, self.degree)(x, nu)

    def casadi(self, x: ca.MX, coeffs: ca.DM | ca.MX | np.ndarray, m: int) -> ca.MX:
        """The spline as a CasADi expression of ``x``; ``coeffs`` numeric (baked in) or symbolic (a parameter).

        ``coeffs`` is ``(n_coefficients, m)`` row-major, i.e. flattened with the output index fastest.
        """
        if isinstance(coeffs, np.ndarray):
            coeffs = ca.DM(np.ascontiguousarray(coeffs).reshape(-1))
        return ca.bspline(x, coeffs, [list(self.knots)], [self.degree], m, {})


def _derivative_design(x: np.ndarray, t: np.ndarray, k: int):
    """Sparse design matrix of the first derivative of the B-spline basis at ``x``."""
    import scipy.sparse as sps
    from scipy.interpolate import BSpline

    # d/dx B_{i,k} = k B_{i,k-1}/(t_{i+k}-t_i) - k B_{i+1,k-1}/(t_{i+k+1}-t_{i+1}); the degree k-1 basis on
    # the inner knots t[1:-1] is B_{i+1,k-1}, i = -1..n-1.
    n = len(t) - k - 1
    low = BSpline.design_matrix(np.clip(x, t[0], t[-1]), t[1:-1], k - 1).tocsc()      # (N, n - 1)
    low = sps.hstack([sps.csc_matrix((len(x), 1)), low, sps.csc_matrix((len(x), 1))]).tocsc()  # i = 0..n
    i = np.arange(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        w1 = np.where(t[i + k] > t[i], k / (t[i + k] - t[i]), 0.0)
        w2 = np.where(t[i + k + 1] > t[i + 1], k / (t[i + k + 1] - t[i + 1]), 0.0)
    return (low[:, :n] @ sps.diags(w1) - low[:, 1:] @ sps.diags(w2)).tocsr()
