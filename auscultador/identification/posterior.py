"""What the posterior covariance gives, from the band of its inverse
(:meth:`.banded.BorderedBandedSystem.inverse_band`, or the frontal factor's selected inverse,
:meth:`.frontal.FrontalSystem.coefficient_covariance`): the covariances of coefficient pairs, each
irregularity's standard deviation along the track, the empirical-Bayes update of the prior amplitudes (MacKay's
or EM), and the covariances of any unknown pairs the band holds (the drift steps' rates,
:meth:`.drift.DriftSteps.rate_update`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps
from scipy.special import expit, log_ndtr

from ..errors import AuscultadorError
from .linearization import N_CHANNELS
from .problem import Layout


def coefficient_covariance(layout: Layout, zb: np.ndarray, ja: np.ndarray, jb: np.ndarray,
                           channel: int) -> np.ndarray:
    """Posterior covariances of the coefficient pairs (``ja``, ``jb``) of ``channel``, from the inverse's band
    ``zb`` (``zb[d, j]`` = Σ[j + d, j] in the banded system's order)."""
    pa = layout.position[layout.coeff_id(ja, channel)]
    pb = layout.position[layout.coeff_id(jb, channel)]
    hi, lo = np.maximum(pa, pb), np.minimum(pa, pb)
    d = hi - lo
    if d.max(initial=0) >= zb.shape[0]:
        raise AuscultadorError("internal: a covariance outside the band was asked for")
    return zb[d, lo]


def _covariance(layout: Layout, zb):
    """A function (ja, jb, channel) -> covariances from the inverse's band ``zb`` or, as it is, from a
    :class:`.frontal.CoefficientCovariance`."""
    if isinstance(zb, np.ndarray):
        return lambda ja, jb, c: coefficient_covariance(layout, zb, ja, jb, c)
    return zb


#: Largest factor by which one MacKay update may change an amplitude (its fixed point is EM's; far from it, with
#: few coefficients determined, q/γ can overshoot).
MACKAY_MAX_FACTOR = 3.0


def update_amplitudes(layout: Layout, zb, precisions: list[sps.spmatrix], coeffs: np.ndarray,
                      amplitude: np.ndarray, rule: str = "em") -> np.ndarray:
    """Empirical-Bayes update of each channel's prior amplitude α (precision Q/α²), clipped to 0.05 … 200 (a
    truth drawn from the FRA class 4 spectrum read gauge at 27 once 20 no longer held it), with ``coeffs`` (n, 4)
    the posterior mean and Σ from ``zb``.

    ``rule``: ``"em"``, α² = (cᵀQc + tr(QΣ)) / n; or ``"mackay"``, MacKay's fixed point α² = cᵀQc / γ with
    γ = n − tr(QΣ)/α² the number of coefficients the data determine. Both have the evidence's maximum as their
    fixed point, but EM moves by only γ/n of the way there per update: for gauge, whose short waves the data
    hardly see (γ/n ≈ 0.4–0.55 on the benchmarks' runs), three EM updates from 1 left the amplitude at 1.79
    against 2.03, where MacKay's is within 2 % after three (it is limited to a factor ``MACKAY_MAX_FACTOR`` per
    update, and falls back to EM where γ is not positive)."""
    out = np.asarray(amplitude, dtype=float).copy()
    cov = _covariance(layout, zb)
    n = layout.basis.n
    for c in range(N_CHANNELS):
        Q = precisions[c].tocoo()
        tr = float(np.sum(Q.data * cov(Q.row, Q.col, c)))
        q = float(coeffs[:, c] @ (precisions[c] @ coeffs[:, c]))
        a2 = (q + tr) / n
        if rule == "mackay":
            gamma = n - tr / max(out[c] ** 2, 1e-300)
            if gamma > 0:
                a2 = float(np.clip(q / gamma, out[c] ** 2 / MACKAY_MAX_FACTOR**2, out[c] ** 2 * MACKAY_MAX_FACTOR**2))
        elif rule != "em":
            raise ValueError(f"unknown amplitude rule {rule!r}")
        out[c] = float(np.clip(np.sqrt(max(a2, 0.0)), 0.05, 200.0))
    return out


def posterior_sigma(layout: Layout, zb, s: np.ndarray, chunk: int = 20000) -> np.ndarray:
    """(len(s), 4) posterior standard deviation of each irregularity at ``s``: σ² = b(s)ᵀ Σ_c b(s), b the basis
    functions' values there (``chunk`` points at a time: the pairs' indices are 49 per point)."""
    out = np.zeros((len(s), N_CHANNELS))
    width = layout.basis.width
    m = np.arange(width)
    covariance = _covariance(layout, zb)
    for a in range(0, len(s), chunk):
        i0, vals = layout.basis.local(s[a:a + chunk])
        ja = (i0[:, None, None] + m[None, :, None]) * np.ones((1, 1, width), dtype=int)
        jb = (i0[:, None, None] + m[None, None, :]) * np.ones((1, width, 1), dtype=int)
        weights = vals[:, :, None] * vals[:, None, :]
        for c in range(N_CHANNELS):
            cov = covariance(ja.ravel(), jb.ravel(), c).reshape(ja.shape)
            out[a:a + chunk, c] = np.sqrt(np.maximum(np.sum(weights * cov, axis=(1, 2)), 0.0))
    return out


def pair_covariance(layout: Layout, zb, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Posterior covariances of the unknown-id pairs (``a``, ``b``) (band unknowns): from the inverse's band
    ``zb`` (``nan`` for a pair beyond it), or from a :class:`.frontal.CoefficientCovariance` made with these
    pairs (:meth:`.frontal.FrontalSystem.coefficient_covariance`)."""
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    if not isinstance(zb, np.ndarray):
        ids = zb.pair_ids
        if ids is None or not (np.array_equal(ids[0], a) and np.array_equal(ids[1], b)):
            raise AuscultadorError("internal: the selected inverse was not made for these pairs")
        return zb.pairs
    pa, pb = layout.position[a], layout.position[b]
    lo, d = np.minimum(pa, pb), np.abs(pa - pb)
    out = np.full(len(a), np.nan)
    ok = d < zb.shape[0]
    out[ok] = zb[d[ok], lo[ok]]
    return out


def log_bayes_factor_nested(miss: np.ndarray, posterior_cov: np.ndarray, prior_cov: np.ndarray) -> float:
    """log B₀₁ of a point hypothesis θ = θ₀ (the prior's mean) against the Gaussian prior N(θ₀, ``prior_cov``),
    from the Gaussian posterior under that prior: Savage–Dickey's density ratio, the posterior density at θ₀
    over the prior's, ``miss`` the posterior mean minus θ₀. Positive favours θ₀.

    Parameters
    ----------
    miss
        ``(k,)`` posterior mean minus the point hypothesis.
    posterior_cov
        ``(k, k)`` posterior covariance (the prior included).
    prior_cov
        ``(k, k)`` the prior's covariance about θ₀.
    """
    miss = np.asarray(miss, dtype=float)
    post = np.asarray(posterior_cov, dtype=float)
    prior = np.asarray(prior_cov, dtype=float)
    lp = np.linalg.cholesky(post)
    w = np.linalg.solve(lp, miss)
    log_det_post = 2.0 * np.sum(np.log(np.diag(lp)))
    log_det_prior = 2.0 * np.sum(np.log(np.diag(np.linalg.cholesky(prior))))
    return float(0.5 * (log_det_prior - log_det_post) - 0.5 * w @ w)


def log_bayes_factor_half_normal(z: float, sd: float, prior_sigma: float) -> float:
    """log B₀₁ of θ = 0 against a half-normal prior of σ ``prior_sigma`` on θ ≥ 0, from a Gaussian posterior of
    mean ``z``·``sd`` and σ ``sd`` (under the two-sided prior; cut at zero it is the half-normal's): Savage–Dickey's
    ratio, the cut posterior's density at 0 over the prior's. Positive favours θ = 0."""
    return float(np.log(prior_sigma / sd) - 0.5 * z * z - np.log(2.0) - log_ndtr(z))


def alternative_probability(log_odds: float) -> float:
    """The posterior probability of the alternative to a hypothesis whose log posterior odds are ``log_odds``
    (the odds p/(1 − p) of it): 1/(1 + e^log_odds), without overflow (0 at +inf)."""
    return float(expit(-float(log_odds)))
