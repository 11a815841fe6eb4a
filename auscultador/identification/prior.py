"""Gaussian-process priors of the irregularities, shaped like track: ERRI B176 and FRA spectra as
Gauss–Markov processes in arc length, with banded precision on the B-spline coefficients.

Each spectrum of the track builder (:mod:`auscultador.trackbuilder.irregularities`, scaled to the 1:N track)
is, to the accuracy a prior needs, rational with two poles: S(Ω) = G / ((Ω² + p₁²)(Ω² + p₂²)) — exactly so
for the ERRI vertical and alignment forms and the FRA cross-level and gauge forms; the ERRI cross-level and
gauge forms drop their zero at Ω = 0 and the pole at Ω_r (they matter only at wavelengths far beyond the
estimate's band); the FRA vertical and alignment forms get a pole at p₁ = Ω_c/100 instead of their pole at
zero, which keeps the prior proper. G matches the class's spectrum at a 1 m wavelength. Two refinements
limit the class to the wavelengths a track has (:func:`track_class_prior`): the low pole is raised until the
long-wave variance up to ``wavelength_max`` is the class's, and a third pole at 2π/``wavelength_min`` rolls
off the short waves (then L has a third factor, by backward differences).

Such a process is x = L⁻¹ξ with L = (d/ds + p₁)(d/ds + p₂) and ξ white of intensity q = πG (one-sided PSD
per rad/m), so −log p(v) = (h/2q)·Σ_j ((Lv)_j)² on values v_j spaced h, L by central differences: a
banded precision on the spline's values at the knots (5 or 7 diagonals), hence a banded one on its
coefficients, which keeps the whole-run problem banded. The chain runs forward from the exact stationary
density of its first k values (a k × k block), so the values keep the class's variance up to both ends.
An amplitude factor α per channel (precision / α²) is estimated from the data by empirical Bayes (EM on the
marginal likelihood).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from math import comb

import numpy as np
import scipy.sparse as sps
from scipy.integrate import quad
from scipy.interpolate import BSpline
from scipy.optimize import brentq

from ..io.track_files import IRREGULARITY_NAMES
from ..trackbuilder.irregularities import (
    ERRI_OMEGA_C,
    ERRI_OMEGA_R,
    ERRI_OMEGA_S,
    FRA_OMEGA_C,
    FRA_TABLE,
    ChannelSpec,
    target_psd,
)

#: The estimated irregularities, in the order of trackIrr.txt's columns and of every array here.
CHANNELS = IRREGULARITY_NAMES
#: Track-quality classes a prior can take.
CLASSES = ("erri_b176_low", "erri_b176_high") + tuple(f"fra_{k}" for k in range(1, 7))


@dataclass(frozen=True)
class ChannelPrior:
    """One channel's Gauss–Markov prior: S(Ω) = gain / ((Ω² + p₁²)(Ω² + p₂²)(Ω² + p₃²)), one-sided,
    m²/(rad/m); the third pole ``cutoff`` (p₃, rad/m) is optional."""

    gain: float
    poles: tuple[float, float]
    cutoff: float | None = None
    highpass: float | None = None

    def psd(self, omega: np.ndarray) -> np.ndarray:
        """The spectrum at angular wavenumbers ``omega`` (rad/m)."""
        w2 = np.asarray(omega, dtype=float) ** 2
        extra = 1.0 if self.cutoff is None else w2 + self.cutoff**2
        hp = 1.0 if self.highpass is None else w2 / (w2 + self.highpass**2)
        return hp * self.gain / ((w2 + self.poles[0] ** 2) * (w2 + self.poles[1] ** 2) * extra)

    @property
    def variance(self) -> float:
        """∫₀^∞ S dΩ, m²: π G / (2 p₁ p₂ (p₁ + p₂)), or with p₃
        π G (p₁ + p₂ + p₃) / (2 p₁ p₂ p₃ (p₁ + p₂)(p₁ + p₃)(p₂ + p₃)); by quadrature with a high-pass."""
        p1, p2 = self.poles
        if self.highpass is not None:
            return _integral(self.psd)
        if self.cutoff is None:
            return np.pi * self.gain / (2 * p1 * p2 * (p1 + p2))
        p3 = self.cutoff
        return np.pi * self.gain * (p1 + p2 + p3) / (2 * p1 * p2 * p3 * (p1 + p2) * (p1 + p3) * (p2 + p3))

    @property
    def integral_variance(self) -> float:
        """Variance of u = ∫x (m² m²), whose coefficients a high-pass prior is put on: ∫ S/Ω² dΩ."""
        a2 = (self.highpass or 0.0) ** 2

        def s_u(w):       # S/Ω² written out, finite at Ω = 0
            w2 = np.asarray(w, dtype=float) ** 2
            extra = 1.0 if self.cutoff is None else w2 + self.cutoff**2
            return self.gain / ((w2 + a2) * (w2 + self.poles[0] ** 2) * (w2 + self.poles[1] ** 2) * extra)

        return _integral(s_u)

    def _operator(self, m: int, h: float) -> tuple[sps.csr_matrix, int]:
        """L on m values spaced ``h`` (rows: the innovations ξ_j, each on values j … j + k) and its order k."""
        p1, p2 = self.poles
        mm = m if self.highpass is None else m - 1
        # rows of L = D2 + (p1 + p2) D1 + p1 p2 I on the stencil (j-1, j, j+1)
        stencil = [1 / h**2 - (p1 + p2) / (2 * h), -2 / h**2 + p1 * p2, 1 / h**2 + (p1 + p2) / (2 * h)]
        L = sps.diags(stencil, [0, 1, 2], shape=(max(mm - 2, 0), mm))
        k = 2
        if self.cutoff is not None:
            # (d/ds + p₃) by backward differences: no null mode at the grid's Nyquist wavenumber
            L = sps.diags([-1 / h, 1 / h + self.cutoff], [0, 1], shape=(max(mm - 3, 0), max(mm - 2, 0))) @ L
            k = 3
        if self.highpass is not None:
            L = L @ sps.diags([-1 / h, 1 / h + self.highpass], [0, 1], shape=(max(mm, 0), m))
            k += 1
        return L.tocsr(), k

    def precision(self, n: int, h: float) -> sps.csr_matrix:
        """(n, n) banded precision (sparse) of n values spaced ``h`` (m): of x, or with a high-pass of u = ∫x,
        whose operator has the factor (d/ds + a) more (a the high-pass corner).

        (Lv)_j = ξ_j, ξ white of variance q/h, is an autoregression of order k run forward, so the density of
        the values is that of the first k (the chain's stationary marginal, :func:`_stationary_start`) times
        the k-step conditionals: exact at both ends, and nothing claimed about the last values that the chain
        does not say (independent end terms at both ends would pull the run's end towards zero)."""
        q = np.pi * self.gain
        L, k = self._operator(n, h)
        stencil = self._operator(k + 1, h)[0].toarray()[0]
        start = _stationary_start(stencil, q / h, h)
        if n <= k:
            return sps.csr_matrix(_values_precision(start, n))
        out = ((h / q) * (L.T @ L)).tolil()
        out[:k, :k] = out[:k, :k].toarray() + start
        return out.tocsr()

    def coefficient_precision(self, n: int, h: float) -> sps.csr_matrix:
        """(n, n) precision of the coefficients of n cardinal quintic B-splines spaced ``h``: the process's
        precision (:meth:`precision`) on the spline's values at the functions' centres, v = M c with M the
        banded collocation matrix [1, 26, 66, 26, 1] / 120. A B-spline smooths short waves (by 0.53 at 4 h),
        so its coefficients must be larger than the values they make; a prior on the coefficients themselves
        would call a track of the class too rough."""
        if self.highpass is not None:
            # coefficients of u = ∫x on :class:`.problem.IntegratedBasis`: degree-6 B-splines collocated
            # midway between knots (at the knots their 6-tap kernel vanishes at the grid's Nyquist wavenumber
            # and would leave that mode without a prior)
            w, var, den = _SEXTIC_MIDPOINTS, self.integral_variance, 1.0
        else:
            w, var, den = (1, 26, 66, 26, 1), self.variance, 120.0
        r = len(w) - 1
        M = sps.diags([np.full(max(n - r, 0), wk / den) for wk in w], list(range(len(w))),
                      shape=(max(n - r, 0), n))
        Q = self.precision(max(n - r, 0), h)
        ends = np.zeros(n)
        e = (r + 1) // 2
        ends[np.r_[0:min(e, n), max(n - e, 0):n]] = 1.0 / var    # the end coefficients M leaves free
        out = M.T @ Q @ M + sps.diags(ends)
        if self.highpass is not None and n > 2 * e + 1:
            # the end coefficients M leaves free make u's slope (x) there as free as u itself: with only the
            # weak pull above, u's last coefficients fall to zero beyond the data, a slope of millimetres that
            # any filter of the coefficients smears back into the survey. Hold those few differences at each
            # end to x's own variance (over a dozen rows, as before, they held x's long waves near the run's
            # end to ~0.3 σ of the class and pulled the estimate there towards zero; these take ≤ 11 % of
            # x's variance, within a few metres of the basis's ends)
            rows = np.r_[0:e, n - 1 - e:n - 1]
            D = sps.csr_matrix((np.r_[-np.ones(2 * e), np.ones(2 * e)] / h,
                                (np.r_[np.arange(2 * e), np.arange(2 * e)], np.r_[rows, rows + 1])), shape=(2 * e, n))
            out = out + (D.T @ D) / self.variance
        return out.tocsr()


#: The degree-6 cardinal B-spline at the midpoints 0.5 … 6.5 of its knot intervals.
_SEXTIC_MIDPOINTS = tuple(float(v) for v in
                          BSpline.basis_element(np.arange(8.0), extrapolate=False)(np.arange(7) + 0.5))


def _difference_transform(k: int, h: float) -> np.ndarray:
    """(k, k) T with (T v)_i the i-th forward difference of v_0 … v_k−1 at 0 over hⁱ (≈ the i-th derivative):
    well-scaled coordinates for the values of a chain smooth on the grid, whose value covariance is singular
    to working precision."""
    T = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1):
            T[i, j] = (-1) ** (i - j) * comb(i, j) / h**i
    return T


def _stationary_start(stencil: np.ndarray, noise_var: float, h: float) -> np.ndarray:
    """(k, k) precision of k consecutive values of the stationary autoregression Σ_i l_i v_j+i = ξ_j (l the
    ``stencil``, k + 1 weights; ξ of variance ``noise_var``): the discrete Lyapunov equation of its companion
    form, solved in difference coordinates (the values' own covariance is singular to ~1e-12 for a chain
    smooth on the grid)."""
    from scipy.linalg import solve_discrete_lyapunov

    lk = float(stencil[-1])
    k = len(stencil) - 1
    A = np.eye(k, k, 1)
    A[-1] = -np.asarray(stencil[:-1], dtype=float) / lk
    T = _difference_transform(k, h)
    Ti = np.linalg.inv(T)
    At = T @ A @ Ti
    g = T[:, -1] * np.sqrt(noise_var) / lk
    cov = solve_discrete_lyapunov(At, np.outer(g, g))
    cov = 0.5 * (cov + cov.T)
    return T.T @ np.linalg.solve(cov, T)


def _values_precision(start: np.ndarray, n: int) -> np.ndarray:
    """Precision of n ≤ k consecutive values: the leading block of the stationary covariance."""
    cov = np.linalg.inv(start)
    return np.linalg.inv(cov[:n, :n])


def _integral(f) -> float:
    """∫₀^∞ f dΩ of a spectrum, split where its features are."""
    edges = [0.0, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0]
    total = sum(quad(f, a, b, limit=200)[0] for a, b in zip(edges[:-1], edges[1:], strict=True))
    return total + quad(f, edges[-1], np.inf, limit=200)[0]


def track_class_prior(name: str = "erri_b176_high", scale: float = 10.0,
                      wavelength_max: float | Mapping[str, float | None] | None = 20.0,
                      wavelength_min: float | None = 0.1, highpass: bool = False) -> dict[str, ChannelPrior]:
    """The prior of each channel for a track-quality class on a 1:``scale`` track.

    Parameters
    ----------
    name
        One of :data:`CLASSES`.
    scale
        N of the 1:N track (amplitudes and wavelengths / N).
    wavelength_max
        Longest wavelength of the irregularities, m on the scale track (EN 13848's D3 band ends at 200 m full
        size): the low pole is raised until the prior's variance is the class's variance over wavelengths up
        to this one, so that the prior does not claim more unobservable long-wave content than the track
        holds. ``None``: the class's own low pole. A mapping gives it per channel (a channel it leaves
        out: 20 m).
    wavelength_min
        Shortest wavelength of the irregularities, m on the scale track (1 m full size): a third pole at
        2π/λ_min rolls the spectrum off below it, so that the estimate does not follow sensor noise into
        wavelengths the track does not have (nor make the nominal runs stiff). ``None``: no roll-off.
    highpass
        Limit the long waves by a high-pass factor Ω²/(Ω² + a²) (a zero at Ω = 0) instead of by raising the low
        pole, a chosen so that the prior's variance is the class's up to ``wavelength_max``: a track whose
        irregularities end at λ_max has no offset or trend, and a prior that is flat below its low pole
        claims one, with a σ that grows with the distance from the calibration section. The coefficients are
        then those of :class:`.problem.IntegratedBasis`.

    Raises
    ------
    ValueError
        For an unknown class.
    """
    if name not in CLASSES:
        raise ValueError(f"unknown prior class {name!r}; expected one of {', '.join(CLASSES)}")
    n = float(scale)
    if name.startswith("erri"):
        spec = ChannelSpec(kind="psd", spectrum="erri_b176", level=name.rsplit("_", 1)[1], scale=n)
        poles = {"alignment": (ERRI_OMEGA_R, ERRI_OMEGA_C), "vertical": (ERRI_OMEGA_R, ERRI_OMEGA_C),
                 "cross_level": (ERRI_OMEGA_S, ERRI_OMEGA_C), "gauge": (ERRI_OMEGA_S, ERRI_OMEGA_C)}
    else:
        k = int(name.rsplit("_", 1)[1])
        spec = ChannelSpec(kind="psd", spectrum="fra", fra_class=k, scale=n)
        os_ = FRA_TABLE[k][2]
        poles = {"alignment": (FRA_OMEGA_C / 100, FRA_OMEGA_C), "vertical": (FRA_OMEGA_C / 100, FRA_OMEGA_C),
                 "cross_level": (os_, FRA_OMEGA_C), "gauge": (os_, FRA_OMEGA_C)}
    out = {}
    omega0 = 2 * np.pi / 1.0        # match at a 1 m wavelength on the scale track
    limits = wavelength_max if isinstance(wavelength_max, Mapping) else dict.fromkeys(CHANNELS, wavelength_max)
    for ch in CHANNELS:
        psd = target_psd(spec, ch)
        w_max = limits.get(ch, 20.0)
        s0 = float(psd(np.array([omega0]))[0])

        p3 = None if wavelength_min is None else 2 * np.pi / wavelength_min

        def prior(p1: float, ch=ch, s0=s0, p3=p3, a=None) -> ChannelPrior:
            p2 = poles[ch][1] * n
            extra = 1.0 if p3 is None else omega0**2 + p3**2
            hp = 1.0 if a is None else (omega0**2 + a**2) / omega0**2
            return ChannelPrior(gain=s0 * (omega0**2 + p1**2) * (omega0**2 + p2**2) * extra * hp, poles=(p1, p2),
                                cutoff=p3, highpass=a)

        p1 = poles[ch][0] * n
        if highpass or w_max is not None:
            w_lo = 2 * np.pi / (w_max or 20.0)
            target, _ = quad(psd, w_lo, np.inf, limit=200)
        if highpass:
            a = brentq(lambda a, v=target, p1=p1: prior(p1, a=a).variance - v, 1e-3 * w_lo, omega0, xtol=1e-7)
            out[ch] = prior(p1, a=a)
            continue
        if w_max is not None:
            if prior(p1).variance > target and prior(omega0).variance < target:
                p1 = brentq(lambda p, v=target: prior(p).variance - v, p1, omega0, xtol=1e-6)
        out[ch] = prior(p1)
    return out
