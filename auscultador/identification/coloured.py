"""The sensor noise as the residuals show it, and the posterior σ that noise adds to the white-noise one.

The estimation problem weights every sensor row by the vehicle file's white-noise σ. Bought sensors add noise
that is not white (vibration, a Gauss–Markov part correlated over tenths of a second) exactly in the band
where the irregularities are seen: the estimate then sits at what the data allow, but a white-noise posterior
claims more than it has. This module measures each channel's noise spectrum against the model's and adds what
the excess costs to σ, by the sandwich covariance of the same linear estimator:

    Cov(δ) = H⁻¹ (Jᵀ Σ J + P) H⁻¹ = H⁻¹ + H⁻¹ Jᵀ (Σ − I) J H⁻¹,

with H the normal matrix, J the whitened sensor rows, P the prior's precision and Σ the whitened noise's
covariance (I for the model's own noise). The second term is drawn: δ = H⁻¹ Jᵀ η, η Gaussian with each
channel's excess spectrum S(f) − 1 ≥ 0.

S comes from the residuals after the fit, which the fit itself has thinned where it explains the data (the
irregularities absorb part of the noise in their band). The thinning R(f) is measured the same way: white
draws of the model's noise through the estimator, R = PSD(ε − J δ)/PSD(ε), and S = PSD(residual)/R.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import welch

from .linearization import N_CHANNELS, N_Y

#: Below this share of the noise left after the fit, the residual says too little about the noise: S is not
#: taken above what that share gives.
MIN_RETAINED = 0.05


def _psd(x: np.ndarray, dt: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of each column of ``x`` (n, k), normalized so that unit white noise reads 1."""
    f, p = welch(x, fs=1.0 / dt, nperseg=nperseg, axis=0)
    return f, p / (2.0 * dt)


class _Rows:
    """The whitened sensor rows J of the blocks: Jᵀη and J δ for many draws at once, section by section of the
    run (``blocks``: :class:`.problem.Blocks` of every sample, or the estimator's ``SensorBlocks``, whose
    sections are read back one at a time, so that no matrix of the whole run's rows is held)."""

    def __init__(self, blocks, n_unknowns: int):
        self.blocks = blocks
        self.n_unknowns = n_unknowns
        self.n = len(blocks.r) if hasattr(blocks, "r") else blocks.n

    def _sections(self):
        if hasattr(self.blocks, "r"):
            yield 0, len(self.blocks.r), self.blocks
        else:
            yield from self.blocks

    def gather(self, eta: np.ndarray) -> np.ndarray:
        """Jᵀ η for draws ``eta`` (n, 8, k): (unknowns, k) in id order."""
        if hasattr(self.blocks, "gather"):          # rows that share a node's (:class:`.rest.SampleBlocks`)
            return self.blocks.gather(eta, self.n_unknowns)
        k = eta.shape[2]
        out = np.zeros((self.n_unknowns, k))
        for lo, hi, b in self._sections():
            part = np.einsum("nrc,nrk->nck", b.J[:, :N_Y], eta[lo:hi])
            flat = b.cols.ravel()
            for j in range(k):
                out[:, j] += np.bincount(flat, part[:, :, j].ravel(), minlength=self.n_unknowns)
        return out

    def apply(self, d: np.ndarray) -> np.ndarray:
        """J δ for solutions ``d`` (unknowns, k) in id order: (n, 8, k)."""
        if hasattr(self.blocks, "apply"):
            return self.blocks.apply(d)
        out = np.zeros((self.n, N_Y, d.shape[1]))
        for lo, hi, b in self._sections():
            out[lo:hi] = np.einsum("nrc,nck->nrk", b.J[:, :N_Y], d[b.cols])
        return out


def _solve_ids(system, layout, g_id: np.ndarray) -> np.ndarray:
    """H⁻¹ g for right-hand sides g (unknowns, k) in id order; the solutions in id order."""
    g = np.empty_like(g_id)
    g[layout.position] = g_id
    d_pos, d_border = system.solve(g[:layout.n_A], g[layout.n_A:])
    out = np.empty_like(g_id)
    out[layout.order] = d_pos
    out[layout.n_A:] = d_border
    return out


def noise_excess(system, layout, blocks, residual: np.ndarray, mask: np.ndarray, dt: float,
                 rng: np.random.Generator, draws: int = 3, segment: float = 8.0) -> dict:
    """Each channel's whitened noise spectrum S(f) against the model's (1 = as the vehicle file says), from
    the residuals after the fit corrected for the fit's thinning.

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

    Returns
    -------
    dict
        ``f`` (Hz), ``S`` (8, nf) and ``R`` (8, nf) the share of white noise the fit leaves in the residual.
    """
    n = len(residual)
    nperseg = int(min(n, max(64, round(segment / dt))))
    n_unknowns = layout.n_A + layout.n_bias
    f, p_res = _psd(np.where(mask, residual, 0.0), dt, nperseg)
    share = np.maximum(mask.mean(axis=0), 1e-9)
    p_res = p_res / share[None, :]
    rows = _Rows(blocks, n_unknowns)
    eps = rng.standard_normal((n, N_Y, draws)) * mask[:, :, None]
    left = eps - rows.apply(_solve_ids(system, layout, rows.gather(eps))) * mask[:, :, None]
    kept = np.zeros_like(p_res)
    for k in range(draws):
        kept += _psd(left[:, :, k], dt, nperseg)[1] / share[None, :]
    R = np.clip(kept / draws, MIN_RETAINED, 1.0)
    # a Welch estimate of a few segments scatters by tens of per cent from bin to bin: average over bands a
    # third of an octave or wider and keep only what stands out of that scatter (2 standard errors)
    segments = max(1, 2 * n // nperseg - 1)
    S = np.empty_like(p_res)
    edges = [f[1]] if len(f) > 1 else [0.0]
    while edges[-1] < f[-1]:
        edges.append(edges[-1] * 1.26)
    for lo, hi in zip(edges[:-1], edges[1:], strict=False):
        sel = (f >= lo) & (f < hi)
        if not sel.any():
            continue
        se = 1.0 / np.sqrt(segments * sel.sum())
        ratio = p_res[sel].mean(axis=0) / R[sel].mean(axis=0)
        S[sel] = np.maximum(ratio * (1.0 - 2.0 * se), np.minimum(ratio, 1.0))
    S[f < edges[0]] = S[f >= edges[0]][0] if (f >= edges[0]).any() else 1.0
    return {"f": f, "S": S.T, "R": R.T}


def shaped_noise(rng: np.random.Generator, n: int, f: np.ndarray, excess: np.ndarray, dt: float) -> np.ndarray:
    """(n, 8) Gaussian noise whose whitened PSD per channel is ``excess`` (8, nf) at frequencies ``f``."""
    m = int(2 ** np.ceil(np.log2(2 * n)))
    fk = np.fft.rfftfreq(m, dt)
    white = rng.standard_normal((m, N_Y))
    spec = np.fft.rfft(white, axis=0)
    gain = np.sqrt(np.maximum(np.stack([np.interp(fk, f, excess[c]) for c in range(N_Y)], axis=1), 0.0))
    return np.fft.irfft(spec * gain, n=m, axis=0)[:n]


def extra_sigma(system, layout, blocks, spectrum: dict, mask: np.ndarray, dt: float, evaluate, bands: dict,
                band_pass, rng: np.random.Generator, draws: int = 60) -> tuple[np.ndarray, dict] | None:
    """The σ the noise's excess over the model adds, unfiltered (n_s, 4) and per band ``{name: (n_s, 4)}``,
    from ``draws`` draws of δ = H⁻¹ Jᵀ η; ``evaluate(coeffs)`` maps coefficient draws side by side
    (n_b, 4k) to the output grid (n_s, 4k) and ``band_pass(x, band)`` band-passes such columns. ``None`` if
    no channel's noise exceeds the model's."""
    excess = np.clip(spectrum["S"] - 1.0, 0.0, None)
    if not np.any(excess > 0.05):
        return None
    n = len(mask)
    n_unknowns = layout.n_A + layout.n_bias
    rows = _Rows(blocks, n_unknowns)
    acc = None
    acc_b = {}
    nc, ne = 2 * layout.n_t, layout.extra0
    chunk = 5                   # draws at a time: (n, 8, 5) noise and the output grid × 20 columns alive
    for k0 in range(0, draws, chunk):
        k = min(chunk, draws - k0)
        eta = np.stack([shaped_noise(rng, n, spectrum["f"], excess, dt) for _ in range(k)], axis=2)
        d = _solve_ids(system, layout, rows.gather(eta * mask[:, :, None]))
        # all k draws' coefficients side by side: (n_b, 4k), channel-major, so each call serves the chunk
        x = evaluate(d[nc:ne].reshape(layout.basis.n, N_CHANNELS * k))
        sq = np.sum(x.reshape(len(x), N_CHANNELS, k) ** 2, axis=2)
        acc = sq if acc is None else acc + sq
        for name, band in bands.items():
            xb = band_pass(x, band)
            sq = np.sum(xb.reshape(len(xb), N_CHANNELS, k) ** 2, axis=2)
            acc_b[name] = sq if name not in acc_b else acc_b[name] + sq
    return np.sqrt(acc / draws), {k: np.sqrt(v / draws) for k, v in acc_b.items()}

