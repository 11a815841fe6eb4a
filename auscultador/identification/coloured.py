"""The sensor noise as the residuals show it, and the posterior σ that noise adds to the white-noise one.

The estimation problem weights every sensor row by the vehicle file's white-noise σ. Bought sensors add noise
that is not white (vibration, a Gauss–Markov part correlated over tenths of a second) exactly in the band
where the irregularities are seen: the estimate then sits at what the data allow, but a white-noise posterior
claims more than it has. This module measures each channel's noise spectrum against the model's and adds what
the excess costs to σ, by the sandwich covariance of the same linear estimator:

    Cov(δ) = H⁻¹ (Jᵀ Σ J + P) H⁻¹ = H⁻¹ + H⁻¹ Jᵀ (Σ − I) J H⁻¹,

with H the normal matrix, J the whitened sensor rows, P the prior's precision and Σ the whitened noise's
covariance (I for the model's own noise). The second term is drawn: δ = H⁻¹ Jᵀ η, η Gaussian with each
channel's excess spectrum S(f) − 1 ≥ 0 (:func:`extra_sigma` for the irregularities,
:func:`extra_border_covariance` for the border unknowns: the sensor parameters' σ and the auto encoder's test).

S comes from the residuals after the fit, which the fit itself has thinned where it explains the data. The
thinning R(f) is measured with white draws of the model's noise through the estimator, R = PSD(ε − J δ)/PSD(ε).
Where R is small the residual is not the noise: per frequency, a channel that alone determines an unknown
leaves the residual (1 − h)(signal + noise), and the residual's spectrum over R is the noise's plus the signal's
(the two cannot be told apart from that channel; on true sensors the LVDT's reads ≈ 2 × white where R ≈ 0.001).
So each channel's spectrum is a parametric one, white plus a first-order Gauss–Markov part
(:func:`white_gm_spectrum`), fitted by the Whittle likelihood to PSD(residual)/R at the frequencies where
R ≥ :data:`MIN_RETAINED` (and below :data:`FIT_BELOW` of the sampling rate) only (:func:`fit_white_gm`), and
then used at every frequency. The residual's PSD is the median of its Welch segments: a burst (a wheel slip) is
not the stationary noise the sandwich spreads over the whole run.

A channel whose noise the fit absorbs over most of the low frequencies (R < :data:`MIN_RETAINED` on more than
half of the bins below :data:`IDENTIFY_BELOW`: the LVDT for gauge, the yaw and pitch gyros, the inclinometer)
cannot show its Gauss–Markov part: its high-R bins set its white level only, and it is lent the median
Gauss–Markov part (variance in units of the vehicle file's σ, correlation time) of the channels that show one
below :data:`IDENTIFY_BELOW`, if at least two and half of the fitted channels do — an assumption (the logger's
analog channels share the kind of correlated noise they have), not a measurement — capped by what its own
residual shows over R (the noise plus the signal: an upper bound). Narrow features the two-part model does not
carry (a vibration line) are added where the residual shows them (third-octave means that stand out of the model
by 2 standard errors, at high R).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps
from scipy.fft import irfft, next_fast_len, rfft
from scipy.signal import welch
from scipy.stats import chi2

from .linearization import N_CHANNELS, N_Y
from .result import FFT_WORKERS

#: Share of white noise the fit must leave in the residual at a frequency for that frequency to count in the
#: spectrum's fit: below it the residual is as much the signal as the noise.
MIN_RETAINED = 0.5
#: A channel is fitted on its own if at least half of its bins below this frequency (Hz) keep
#: :data:`MIN_RETAINED`; else its Gauss–Markov part is the median one of the channels that are.
IDENTIFY_BELOW = 2.0
#: Highest frequency of the spectrum's fit, as a share of the sampling rate (a quarter: half the Nyquist
#: frequency, below a logger's anti-alias roll-off, far above the irregularities' band).
FIT_BELOW = 0.25
#: 2 Δ(log-likelihood) the Gauss–Markov part must gain over white alone to be kept (χ²₂ at 99.9 %).
GM_SIGNIFICANCE = 13.8
#: Bytes of shaped noise draws alive at once (:func:`extra_sigma`, :func:`extra_border_covariance`).
NOISE_BYTES = 64 * 2**20
#: The same for the σ's draws at the end of the run (:func:`extra_sigma`), where the resident set is below the
#: iterations' peak (a 2 km run: 1.2–1.4 GB there against 1.8–2.0 GB in the iterations).
SIGMA_NOISE_BYTES = 2 * NOISE_BYTES
#: White draws through the estimator for the retained share R.
RETENTION_DRAWS = 8


def _psd(x: np.ndarray, dt: float, nperseg: int, average: str = "mean") -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of each column of ``x`` (n, k), normalized so that unit white noise reads 1; ``average``
    "median" for the segments' median (bias-corrected: a few bursts do not move it)."""
    f, p = welch(x, fs=1.0 / dt, nperseg=nperseg, axis=0, average=average)
    return f, p / (2.0 * dt)


def gm_shape(f: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """Spectrum of a unit-variance first-order Gauss–Markov process sampled at ``dt`` (the AR(1) with
    coefficient exp(−dt/τ)), in the units where unit white noise reads 1 (its mean over the band is 1).

    Parameters
    ----------
    f
        Frequencies, Hz.
    tau
        Correlation time, s.
    dt
        Sampling step, s.
    """
    a = np.exp(-dt / tau)
    return (1.0 - a * a) / (1.0 - 2.0 * a * np.cos(2.0 * np.pi * np.asarray(f) * dt) + a * a)


def white_gm_spectrum(f: np.ndarray, white: float, gm_var: float, tau: float, dt: float) -> np.ndarray:
    """White level ``white`` plus a Gauss–Markov part of variance ``gm_var`` and correlation time ``tau`` (s),
    whitened units (the model's noise reads 1)."""
    return white + gm_var * gm_shape(f, tau, dt)


def _whittle(q: np.ndarray, shapes: np.ndarray, iterations: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whittle fits of white + v·G to ``q`` (m,) for each shape G of ``shapes`` (T, m) at once, by Fisher
    scoring with w ≥ 1e-4, v ≥ 0: (nll, white, v), each (T,), nll = Σ log M + q/M."""
    T = len(shapes)
    w = np.full(T, max(float(np.median(q)), 1e-3))
    v = np.zeros(T)
    for _ in range(iterations):
        m = w[:, None] + v[:, None] * shapes
        r = (m - q) / m**2                      # d(log M + q/M)/dM
        i2 = 1.0 / m**2                         # its expectation's derivative: the Fisher information
        g0, g1 = r.sum(axis=1), (r * shapes).sum(axis=1)
        a, b, c = i2.sum(axis=1), (i2 * shapes).sum(axis=1), (i2 * shapes**2).sum(axis=1)
        det = np.maximum(a * c - b * b, 1e-300)
        dw, dv = -(c * g0 - b * g1) / det, -(a * g1 - b * g0) / det
        # v held at its bound: the step of w alone
        bound = (v <= 0.0) & (dv < 0.0)
        dw = np.where(bound, -g0 / a, dw)
        dv = np.where(bound, 0.0, dv)
        w_new, v_new = np.maximum(w + dw, 1e-4), np.maximum(v + dv, 0.0)
        done = np.all(np.abs(w_new - w) <= 1e-6 * w) and np.all(np.abs(v_new - v) <= 1e-6 * (v + w))
        w, v = w_new, v_new
        if done:
            break
    m = w[:, None] + v[:, None] * shapes
    return np.sum(np.log(m) + q / m, axis=1), w, v


def fit_white_gm(f: np.ndarray, q: np.ndarray, dt: float, dof: float, tau_max: float = 4.0,
                 trim: float = 0.999) -> dict:
    """White plus first-order Gauss–Markov spectrum fitted to a spectrum estimate by the Whittle likelihood.

    ``q`` is a Welch-type estimate with ``dof`` degrees of freedom per bin at frequencies ``f`` (Hz, > 0).
    The correlation time is profiled over a log grid from 2 ``dt`` to ``tau_max``; bins that stand out of
    the fit beyond the χ²(``dof``) ``trim`` quantile (a narrow line) are left out and the fit repeated. The
    Gauss–Markov part is kept only if it improves 2 Δ log L by :data:`GM_SIGNIFICANCE`.

    Parameters
    ----------
    f, q
        Frequencies (Hz) and the estimate there (whitened units).
    dt
        Sampling step, s.
    dof
        Degrees of freedom of each bin's estimate.
    tau_max
        Longest correlation time tried, s.
    trim
        Quantile beyond which a bin is an outlier.

    Returns
    -------
    dict
        ``white``, ``gm_var``, ``tau`` (s), ``lr`` (2 Δ log L of the Gauss–Markov part), ``bins`` (used),
        ``trimmed``, ``white_only`` (the white level fitted alone).
    """
    f = np.asarray(f, dtype=float)
    q = np.maximum(np.asarray(q, dtype=float), 1e-12)
    if f.size < 4:
        w = float(np.mean(q)) if q.size else 1.0
        return {"white": w, "gm_var": 0.0, "tau": 0.0, "lr": 0.0, "bins": int(f.size), "trimmed": 0,
                "white_only": w}
    taus = np.geomspace(2.0 * dt, max(tau_max, 4.0 * dt), 32)
    shapes = np.stack([gm_shape(f, t, dt) for t in taus])
    keep = np.ones(f.size, dtype=bool)
    limit = chi2.ppf(trim, dof) / dof
    for k in range(5):
        nlls, whites, variances = _whittle(q[keep], shapes[:, keep])
        i = int(np.argmin(nlls))
        nll, white, var = float(nlls[i]), float(whites[i]), float(variances[i])
        new = q / (white + var * shapes[i]) <= limit
        if k == 4 or np.array_equal(new, keep) or new.sum() < 4:
            break
        keep = new
    w0 = float(np.mean(q[keep]))
    nll0 = float(np.sum(np.log(w0) + q[keep] / w0))
    lr = dof * (nll0 - nll)            # 2 Δ log L: the Whittle log-likelihood of a bin is −dof/2 (log M + q/M)
    if lr < GM_SIGNIFICANCE or var <= 0.0:
        white, var = w0, 0.0
    return {"white": float(white), "gm_var": float(var), "tau": float(taus[i]) if var > 0 else 0.0,
            "lr": float(lr), "bins": int(keep.sum()), "trimmed": int((~keep).sum()), "white_only": w0}


def transpose_index(cols: np.ndarray, n_unknowns: int) -> tuple[np.ndarray, np.ndarray]:
    """The unknowns blocks on ``cols`` (m, c) touch (ascending), and each entry's place among them (m, c), for
    :func:`add_transpose_product`. By a mark over the unknowns, not a sort: a section's m c entries cost
    less than sorting them (a 500 m run's passes spent 8 s in ``np.unique``), and nothing is kept between passes
    (kept, a 2 km run's indices were 0.1 GB)."""
    mark = np.zeros(n_unknowns, dtype=bool)
    mark[cols] = True
    touched = np.flatnonzero(mark)
    lookup = np.empty(n_unknowns, dtype=np.int64)
    lookup[touched] = np.arange(len(touched))
    return touched, lookup[cols]


def add_transpose_product(out: np.ndarray, J: np.ndarray, cols: np.ndarray, e: np.ndarray) -> None:
    """``out`` (unknowns, k) += Jᵀ e for blocks J (m, rows, c) on unknowns ``cols`` (m, c) and draws e
    (m, rows, k): one sparse product on the unknowns the blocks touch (:func:`transpose_index`). Only those
    rows of ``out`` are read and written: a sum over the whole
    ``out`` per section (a bincount's ``minlength``) made a long run's passes quadratic in its length (a 500 m
    run's 19 passes over its sections: 23 s)."""
    m, rows, c = J.shape
    if not m:
        return
    touched, local = transpose_index(cols, len(out))
    M = sps.csc_matrix((np.ascontiguousarray(J, dtype=float).reshape(-1),
                        np.repeat(local, rows, axis=0).reshape(-1), np.arange(0, m * rows * c + 1, c)),
                       shape=(len(touched), m * rows))
    out[touched] += M @ np.ascontiguousarray(e).reshape(m * rows, -1)


class _Rows:
    """The whitened sensor rows J of the blocks: Jᵀη and J δ for many draws at once, section by section of the
    run (``blocks``: :class:`.problem.Blocks` of every sample, or the estimator's ``SensorBlocks``, whose
    sections are read back one at a time, so that no matrix of the whole run's rows is held)."""

    def __init__(self, blocks, n_unknowns: int):
        self.blocks = blocks
        self.n_unknowns = n_unknowns
        self.n = len(blocks.J) if hasattr(blocks, "J") else blocks.n

    def _sections(self):
        if hasattr(self.blocks, "J"):               # one set of blocks for every sample
            yield 0, len(self.blocks.J), self.blocks
        else:
            yield from self.blocks

    @property
    def m(self) -> int:
        """Rows a draw is held on (:meth:`reduce`): the nodes' when samples share a node's rows."""
        return self.blocks.n_nodes if hasattr(self.blocks, "gather_nodes") else self.n

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """A draw on the samples' rows (n, 8) as :meth:`gather_reduced` takes it ((m, 8))."""
        return self.blocks.reduce(x) if hasattr(self.blocks, "gather_nodes") else x

    def gather_reduced(self, eta: np.ndarray) -> np.ndarray:
        """Jᵀ η for draws made by :meth:`reduce` ((m, 8, k)): (unknowns, k) in id order."""
        if hasattr(self.blocks, "gather_nodes"):
            return self.blocks.gather_nodes(eta, self.n_unknowns)
        return self.gather(eta)

    def gather(self, eta: np.ndarray) -> np.ndarray:
        """Jᵀ η for draws ``eta`` (n, 8, k): (unknowns, k) in id order."""
        if hasattr(self.blocks, "gather"):          # rows that share a node's (:class:`.rest.SampleBlocks`)
            return self.blocks.gather(eta, self.n_unknowns)
        k = eta.shape[2]
        out = np.zeros((self.n_unknowns, k))
        for lo, hi, b in self._sections():
            add_transpose_product(out, b.J[:, :N_Y], b.cols, eta[lo:hi])
        return out

    def apply(self, d: np.ndarray, dtype=np.float64) -> np.ndarray:
        """J δ for solutions ``d`` (unknowns, k) in id order: (n, 8, k), stored as ``dtype``."""
        if hasattr(self.blocks, "apply"):
            return self.blocks.apply(d, dtype=dtype)
        out = np.zeros((self.n, N_Y, d.shape[1]), dtype=dtype)
        for lo, hi, b in self._sections():
            out[lo:hi] = np.matmul(b.J[:, :N_Y], d[b.cols])
        return out


def draws_per_pass(bytes_per_draw: int, draws: int, least: int = 5, budget: int = NOISE_BYTES) -> int:
    """How many of ``draws`` draws to take through the factor at once: as many as ``budget`` bytes (default
    :data:`NOISE_BYTES`) hold of ``bytes_per_draw`` each, at least ``least``. Each pass reads the whole factor
    (from disk on a long run): a 200 m run's 60 draws 5 at a time read it 24 times for the σ alone."""
    return int(min(draws, max(least, budget // max(int(bytes_per_draw), 1))))


def _solve_ids(system, layout, g_id: np.ndarray, overwrite: bool = False) -> np.ndarray:
    """H⁻¹ g for right-hand sides g (unknowns, k) in id order; the solutions in id order (``overwrite``: the
    caller is done with ``g_id``, which a solver in id order may solve in place). As many columns a solve as
    NOISE_BYTES holds: a solve keeps a few copies of its right-hand sides, and 20 columns of a 2 km run's 0.65 M
    unknowns are 0.1 GB each (its peak resident set was there)."""
    direct = getattr(system, "solve_ids", None)
    if direct is not None:
        # the frontal factor solves in id order: no copies into the layout's position order and back (four of
        # the right-hand sides were alive at once), so all the columns in one pass over the factor
        return direct(g_id, overwrite=overwrite)
    out = np.empty_like(g_id)
    k = g_id.shape[1] if g_id.ndim > 1 else 1
    per = int(min(k, max(1, NOISE_BYTES // max(8 * len(g_id), 1))))
    for j0 in range(0, k, per):
        cols = slice(j0, min(j0 + per, k)) if g_id.ndim > 1 else slice(None)
        g = np.empty_like(g_id[:, cols] if g_id.ndim > 1 else g_id)
        g[layout.position] = g_id[:, cols] if g_id.ndim > 1 else g_id
        d_pos, d_border = system.solve(g[:layout.n_A], g[layout.n_A:])
        del g
        part = out[:, cols] if g_id.ndim > 1 else out
        part[layout.order] = d_pos
        part[layout.n_A:] = d_border
    return out


def retained_share(system, layout, blocks, mask: np.ndarray, dt: float, rng: np.random.Generator, nperseg: int,
                   draws: int = RETENTION_DRAWS) -> np.ndarray:
    """R (nf, 8): the share of white noise of the model's level that the fit leaves in each channel's
    residual, PSD(ε − J H⁻¹ Jᵀ ε)/PSD(ε) from ``draws`` draws (not clipped: its scatter is the draws')."""
    n = len(mask)
    rows = _Rows(blocks, layout.n_A + layout.n_bias)
    share = np.maximum(mask.mean(axis=0), 1e-9)
    # the draws and their residuals in single precision (a spectrum from 8 draws), all through the rows in one
    # pass each way: in double precision, a few draws a pass, a 2 km run read its rows four times a call here
    eps = np.empty((n, N_Y, draws), dtype=np.float32)
    for k in range(draws):
        eps[:, :, k] = rng.standard_normal((n, N_Y)) * mask
    d = _solve_ids(system, layout, rows.gather(eps), overwrite=True)
    left = rows.apply(d, dtype=np.float32)
    del d
    left *= mask[:, :, None]
    np.subtract(eps, left, out=left)
    del eps
    kept = sum(_psd(left[:, :, k], dt, nperseg)[1] for k in range(draws))
    return np.maximum(kept / draws / share[None, :], 1e-12)


def _third_octaves(f: np.ndarray) -> list[np.ndarray]:
    """Boolean selections of ``f`` (Welch bins, f[0] = 0) in bands a third of an octave wide from f[1]."""
    if len(f) < 2:
        return []
    edges = [f[1]]
    while edges[-1] <= f[-1]:
        edges.append(edges[-1] * 1.26)
    return [(f >= lo) & (f < hi) for lo, hi in zip(edges[:-1], edges[1:], strict=False)
            if np.any((f >= lo) & (f < hi))]


def noise_excess(system, layout, blocks, residual: np.ndarray, mask: np.ndarray, dt: float,
                 rng: np.random.Generator, draws: int = RETENTION_DRAWS, segment: float = 8.0,
                 factor: np.ndarray | None = None, retained: np.ndarray | None = None) -> dict:
    """Each channel's whitened noise spectrum S(f) against the model's (1 = as the vehicle file says): white
    plus Gauss–Markov fitted where the fit leaves the noise in the residual, pooled over the channels for those
    whose noise the fit absorbs, with the narrow lines the residual shows (module docstring).

    Parameters
    ----------
    system, layout, blocks
        The last factorization, its layout and the sensor rows' blocks (whitened).
    residual
        (n, 8) whitened sensor residuals after the last step.
    mask
        (n, 8) samples that count (present and weighted).
    dt
        Sampling step, s.
    rng
        Random generator of the white draws for R.
    draws
        White draws for R.
    segment
        Welch segment, s.
    factor
        (8,) each channel's σ in the whitening over the vehicle file's (the empirical-Bayes widening; 1 if
        None): the Gauss–Markov part is lent between channels in units of the vehicle file's σ.
    retained
        R (nf, 8) of a factorization whose fit leaves the same share of the noise (the same weights, solved
        again: the returned ``R`` of a call with the same ``segment``), instead of drawing it anew.

    Returns
    -------
    dict
        ``f`` (Hz), ``S`` (8, nf), ``R`` (8, nf) the share of white noise the fit leaves in the residual,
        ``Q`` (8, nf) the residual's PSD (median of the segments) over R, ``fits`` one dict per channel
        (:func:`fit_white_gm`'s, with ``own``: fitted on its own residual, ``pooled``: the Gauss–Markov part
        lent by the other channels).
    """
    n = len(residual)
    nperseg = int(min(n, max(64, round(segment / dt))))
    x = np.where(mask, residual, 0.0)
    share = np.maximum(mask.mean(axis=0), 1e-9)
    R = (retained if retained is not None and retained.shape == (nperseg // 2 + 1, N_Y)
         else retained_share(system, layout, blocks, mask, dt, rng, nperseg, draws))
    # the fit and the lines on the segments' median: the residual's bursts (a wheel slip, an impact the robust
    # loss left) are not the stationary noise the sandwich spreads over the whole run; the upper bound on the
    # segments' mean (the expectation, bursts included)
    f, p_med = _psd(x, dt, nperseg, average="median")
    q = p_med / share[None, :] / R
    q_mean = _psd(x, dt, nperseg)[1] / share[None, :] / R
    segments = max(1, 2 * n // nperseg - 1)
    # a Welch bin of Hann segments overlapping by half has ≈ 2K/1.056 degrees of freedom, their median ≈ 2/π
    # of them; q divides the residual's by R's (``draws`` times as many)
    dof_mean = 2.0 * segments / 1.056
    dof = 1.0 / (np.pi / 2.0 / dof_mean + 1.0 / (dof_mean * draws))
    dof_cap = 1.0 / (1.0 / dof_mean + 1.0 / (dof_mean * draws))
    inner = (f > 0) & (f < 0.5 / dt)
    low = inner & (f <= IDENTIFY_BELOW)
    fits = []
    for c in range(N_Y):
        hi = inner & (R[:, c] >= MIN_RETAINED)
        if low.any() and hi[low].mean() >= 0.5:
            use = hi & (f <= FIT_BELOW / dt)
            fit = fit_white_gm(f[use], q[use, c], dt, dof, tau_max=0.5 * nperseg * dt)
            fit["own"] = True
        else:
            # its high-R bins lie where a Gauss–Markov part has faded: they set the white level only (a fit
            # of v and τ there is v/τ alone, and extrapolated into the band it can be anything)
            fit = fit_white_gm(f[hi], q[hi, c], dt, dof, tau_max=0.5 * nperseg * dt)
            fit.update(white=fit["white_only"], gm_var=0.0, tau=0.0, own=False)
        fit["pooled"] = False
        fits.append(fit)
    # the pool: the correlated parts the fitted channels show below IDENTIFY_BELOW (a part whose corner lies
    # above it is seen in every channel's own high-R bins, so it is not lent), relative to each channel's σ
    # in the vehicle file, not to its fitted white level (which a channel's few high-R bins, a vibration line
    # among them, may set far off) nor to its widened σ (which model errors widen)
    slow = 1.0 / (2.0 * np.pi * IDENTIFY_BELOW)
    n_own = sum(ft["own"] for ft in fits)
    fac2 = np.ones(N_Y) if factor is None else np.asarray(factor, dtype=float) ** 2
    lent = [(ft["gm_var"] * fac2[c], ft["tau"]) for c, ft in enumerate(fits)
            if ft["own"] and ft["gm_var"] > 0 and ft["tau"] >= slow]
    # lent only if at least two and half of the fitted channels show one (not one channel's quirk)
    rel, tau = (float(np.median([v for v, _ in lent])), float(np.median([t for _, t in lent]))) \
        if len(lent) >= max(2, 0.5 * n_own) else (0.0, 0.0)
    bands = _third_octaves(f)
    S = np.empty((N_Y, len(f)))
    for c, ft in enumerate(fits):
        if not ft["own"] and rel > 0:
            ft.update(gm_var=rel / fac2[c], tau=tau, pooled=True)
        S[c] = white_gm_spectrum(f, ft["white"], ft["gm_var"], ft["tau"] or 1.0, dt)
        hi = R[:, c] >= MIN_RETAINED
        for sel in bands:
            if ft["pooled"]:
                # what the residual shows over R is the noise plus the signal: an upper bound (with 2 standard
                # errors of a band's mean for the Welch scatter)
                se = 1.0 / np.sqrt(0.5 * dof_cap * sel.sum())
                S[c, sel] = np.minimum(S[c, sel], max(q_mean[sel, c].mean() * (1.0 + 2.0 * se), ft["white"]))
            s_hi = sel & hi
            if s_hi.any():
                # a line: a band's mean that stands out of the model by 2 standard errors
                se = 1.0 / np.sqrt(0.5 * dof * s_hi.sum())
                S[c, sel] = np.maximum(S[c, sel], q[s_hi, c].mean() * (1.0 - 2.0 * se))
    return {"f": f, "S": S, "R": R.T, "Q": q.T, "fits": fits}


def circular_length(n: int) -> int:
    """The period of the circular noise over a run of ``n`` samples (:func:`shaped_noise` draws it,
    :func:`border_covariance_exact` takes its covariance): a tenth longer than the run and a fast length. Its
    wrap-around correlates the run's last samples with its first only through the tenth cut off, far beyond the
    noise's correlation times; twice the run (a power of two, as before) cost 2-3x the transforms, the largest
    share of the σ's time."""
    return next_fast_len(int(1.1 * n) + 64, real=True)


def shaped_noise(rng: np.random.Generator, n: int, f: np.ndarray, excess: np.ndarray, dt: float) -> np.ndarray:
    """(n, 8) Gaussian noise whose whitened PSD per channel is ``excess`` (8, nf) at frequencies ``f``."""
    m = circular_length(n)
    fk = np.fft.rfftfreq(m, dt)
    white = rng.standard_normal((m, N_Y))
    gain = np.sqrt(np.maximum(np.stack([np.interp(fk, f, excess[c]) for c in range(N_Y)], axis=1), 0.0))
    return irfft(rfft(white, axis=0, workers=FFT_WORKERS) * gain, n=m, axis=0, workers=FFT_WORKERS)[:n]


def _gather_shaped(rows: _Rows, rng: np.random.Generator, n: int, f: np.ndarray, excess: np.ndarray, dt: float,
                   mask: np.ndarray, k: int, budget: int = NOISE_BYTES) -> np.ndarray:
    """Jᵀ η (unknowns, k) for ``k`` draws of :func:`shaped_noise`, as many draws a pass over the rows as
    :data:`NOISE_BYTES` holds: a long run's k draws of (n, 8) noise are not all alive at once (20 of a 2 km run
    would be 0.4 GB), and each pass reads the rows back (from disk, for a long run) once for several draws.
    The draws are the same, in the same order, however many a pass takes."""
    # the draws held in single precision (a σ from 60 draws has a Monte Carlo error of 9 %; rounding at 1e-7
    # changes nothing): twice the draws a pass over the rows, which a long run reads back from disk each pass
    # each draw held on the rows it is gathered by (a standstill's group: its samples' sum, :meth:`_Rows.reduce`)
    m = rows.m
    per_pass = int(min(k, max(1, budget // max(m * N_Y * 4, 1))))
    out = []
    for j0 in range(0, k, per_pass):
        kk = min(per_pass, k - j0)
        eta = np.empty((m, N_Y, kk), dtype=np.float32)
        for j in range(kk):
            eta[:, :, j] = rows.reduce(shaped_noise(rng, n, f, excess, dt) * mask)
        out.append(rows.gather_reduced(eta))
        del eta
    return out[0] if len(out) == 1 else np.concatenate(out, axis=1)


def extra_sigma(system, layout, blocks, spectrum: dict, mask: np.ndarray, dt: float, evaluate, bands: dict,
                band_pass, rng: np.random.Generator, draws: int = 60) -> tuple[np.ndarray, dict, np.ndarray] | None:
    """The σ the noise's excess over the model adds, unfiltered (n_s, 4) and per band ``{name: (n_s, 4)}``,
    and the border unknowns' covariance it adds (n_bias, n_bias, as :func:`extra_border_covariance`'s, from the
    same draws), from ``draws`` draws of δ = H⁻¹ Jᵀ η; ``evaluate(coeffs)`` maps coefficient draws side by side
    (n_b, 4k) to the output grid (n_s, 4k) and ``band_pass(x, band)`` band-passes such columns. ``None`` if
    no channel's noise exceeds the model's."""
    excess = np.clip(spectrum["S"] - 1.0, 0.0, None)
    if not np.any(excess > 0.05):
        return None
    n = len(mask)
    n_unknowns = layout.n_A + layout.n_bias
    rows = _Rows(blocks, n_unknowns)
    acc_border = None
    nc, ne = 2 * layout.n_t, layout.extra0
    # draws at a time: as many as their noise (float32) and their Jᵀη columns hold in twice SIGMA_NOISE_BYTES
    # (the end of the run, where the resident set is below the iterations' peak), each chunk through the rows
    # in one pass and solved in place. Each pass reads the whole rows and factor (from disk on a long run): a
    # 2 km run's 60 draws took 8 solves and as many passes over its rows. Mapped to the output grid a few at a
    # time (its 4 columns a draw, band-passed, a few copies alive).
    per_draw = 8 * n_unknowns + 4 * N_Y * rows.m
    chunk = draws_per_pass(per_draw, draws, budget=2 * SIGMA_NOISE_BYTES)
    # (at least one: a band-pass of k draws holds ~6 copies of their 4k columns, and at the least of five a 2 km
    # run's were 0.2 GB on top of the chunk's solutions, the σ stage's peak)
    n_s = len(evaluate(np.zeros((layout.basis.n, N_CHANNELS))))
    sub = draws_per_pass(4 * 8 * N_CHANNELS * n_s, draws, least=1)
    acc = {name: np.zeros((n_s, N_CHANNELS)) for name in ("all", *bands)}
    for k0 in range(0, draws, chunk):
        k_chunk = min(chunk, draws - k0)
        g = _gather_shaped(rows, rng, n, spectrum["f"], excess, dt, mask, k_chunk,
                           budget=max(SIGMA_NOISE_BYTES, k_chunk * 4 * N_Y * rows.m))
        d = _solve_ids(system, layout, g, overwrite=True)
        del g
        b = d[layout.n_A:]
        acc_border = b @ b.T if acc_border is None else acc_border + b @ b.T
        add_squared_draws(acc, d[nc:ne], layout.basis.n, evaluate, bands, band_pass, sub)
        del d
    out = {k: np.sqrt(v / draws) for k, v in acc.items()}
    return out.pop("all"), out, acc_border / draws


def add_squared_draws(acc: dict, coeffs: np.ndarray, n_b: int, evaluate, bands: dict, band_pass, sub: int) -> None:
    """Add the draws' squares on the output grid to ``acc`` ((n_s, 4) each): under ``"all"`` unfiltered (if
    that key is there) and under each band's name band-passed; ``coeffs`` (4 n_b, k) the draws' coefficients in
    id order, ``sub`` draws at a time (:func:`extra_sigma`'s and the band σ's)."""
    for j0 in range(0, coeffs.shape[1], sub):
        cj = coeffs[:, j0:j0 + sub]
        k = cj.shape[1]
        # the draws' coefficients side by side: (n_b, 4k), channel-major, so each call serves them all
        x = evaluate(np.ascontiguousarray(cj).reshape(n_b, N_CHANNELS * k))
        if "all" in acc:
            acc["all"] += np.sum(x.reshape(len(x), N_CHANNELS, k) ** 2, axis=2)
        for name, band in bands.items():
            xb = band_pass(x, band)
            acc[name] += np.sum(xb.reshape(len(xb), N_CHANNELS, k) ** 2, axis=2)



def extra_border_covariance(system, layout, blocks, spectrum: dict, mask: np.ndarray, dt: float,
                            rng: np.random.Generator, draws: int = 60) -> np.ndarray | None:
    """(n_bias, n_bias) covariance the noise's excess over the model adds to the border unknowns (sensor
    parameters and biases, :meth:`system.corner_covariance`'s), from ``draws`` draws of δ = H⁻¹ Jᵀ η as
    :func:`extra_sigma`'s; ``None`` if no channel's noise exceeds the model's."""
    excess = np.clip(spectrum["S"] - 1.0, 0.0, None)
    if not np.any(excess > 0.05) or not layout.n_bias:
        return None
    n = len(mask)
    rows = _Rows(blocks, layout.n_A + layout.n_bias)
    acc = np.zeros((layout.n_bias, layout.n_bias))
    chunk = draws_per_pass(8 * (layout.n_A + layout.n_bias), draws)
    for k0 in range(0, draws, chunk):
        k = min(chunk, draws - k0)
        b = _solve_ids(system, layout, _gather_shaped(rows, rng, n, spectrum["f"], excess, dt, mask, k))[layout.n_A:]
        acc += b @ b.T
    return acc / draws


def border_covariance_exact(system, layout, blocks, spectrum: dict, mask: np.ndarray, dt: float,
                            idx: np.ndarray) -> np.ndarray | None:
    """(p, p) what the noise's excess adds to the covariance of the border unknowns ``idx`` (p of them), exact:
    with X = H⁻¹ E (E their unit columns) and G = J X, it is Σ_c G_cᵀ M C_c M G_c, C_c the circulant of the
    excess spectrum that :func:`shaped_noise` draws from (the same covariance :func:`extra_border_covariance`
    estimates from its draws). p solves and p columns through the rows instead of 60 draws: for the "auto"
    tests, which need one or two parameters' σ (a 2 km run's delay test took 57 s of draws). ``None`` if no
    channel's noise exceeds the model's."""
    excess = np.clip(spectrum["S"] - 1.0, 0.0, None)
    idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
    if not np.any(excess > 0.05) or not layout.n_bias or not idx.size:
        return None
    n = len(mask)
    n_unknowns = layout.n_A + layout.n_bias
    E = np.zeros((n_unknowns, idx.size))
    E[layout.n_A + idx, np.arange(idx.size)] = 1.0
    X = _solve_ids(system, layout, E)
    G = _Rows(blocks, n_unknowns).apply(X) * mask[:, :, None]          # (n, 8, p), whitened, present rows
    m = circular_length(n)
    fk = np.fft.rfftfreq(m, dt)
    out = np.zeros((idx.size, idx.size))
    for c in range(N_Y):
        g = G[:, c, :]
        if not np.any(g):
            continue
        spec = np.interp(fk, spectrum["f"], excess[c])[:, None]
        cg = irfft(rfft(g, n=m, axis=0) * spec, n=m, axis=0)[:n]
        out += g.T @ cg
    return 0.5 * (out + out.T)

