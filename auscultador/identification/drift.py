"""Biases that drift: each biased channel's bias is its constant (the border, :mod:`.sensor_model`) plus a
random walk in time, carried as steps.

The record is cut into steps of at most ``spacing`` metres of advance and ``time_max`` seconds (a standstill
gets a step every ``time_max``); within a step the drift is constant, and consecutive steps differ by a random
walk's increment over the time between their centres (variance q² Δt, q the channel's rate from the vehicle
file's ``[sensors.model]``). The first step is zero, so the constant bias stays the bias at the start. The
steps are band unknowns placed along the track where the vehicle was during them, so the normal matrix stays
banded: a sample sees only its own step, and a step's neighbours are a fraction of the vehicle's footprint away.

The rates can be estimated from the data (empirical Bayes, :meth:`DriftSteps.rate_update`): the fixed point of
each channel's rate from the posterior mean and variances of its increments (type-II maximum likelihood, with a
weak hyperprior of :data:`PRIOR_INCREMENTS` increments at the vehicle file's rate), bounded below by the file's
rate: a datasheet's random walk is a floor (a bought sensor on a warming vehicle drifts faster than its
datasheet, and below the file's rate the drift is lost in the noise anyway).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps

from .sensor_model import BIAS_CHANNELS, BIAS_OF_CHANNEL

N_DRIFT = len(BIAS_CHANNELS)
#: The rates' weak hyperprior: as many increments at the vehicle file's rate, added to those the data determine.
#: Where the data determine a fraction of one increment (a 12 s run's accelerometer without drift: γ 0.3) the
#: evidence alone swings the rate by 2x either way; one pseudo-increment holds it within 1.3x of the file's
#: there and moves a well-determined rate (γ 6-9) by 5-10 %.
PRIOR_INCREMENTS = 1.0
#: The highest rate the data may set, in the file's rates, where the updates also start from. Started from the
#: file's rate they can stay there: where the data hold the drift and a track's long waves alike (imu_az and the
#: vertical profile) the evidence is flat about a small rate; from above they come down to a file's rate the data
#: do not contradict in 4-5 updates (tests/test_sensor_model.py). Capped because whatever slow misfit the sensor
#: model leaves (coloured noise, a lag, a logger's delay, a worn encoder, a prior short of the track's longest
#: waves) the drift takes up as far as it is let: uncapped, the sensor world's "all" run (1.2 m/s, 120 m) drove
#: the rates to 100-1000x the file's and cross level to 0.57 mm (0.09 with the file's rates); at 10x, on 40 m,
#: cross level 0.050 mm against 0.038 with the file's and 0.026 at 5x, and with true sensors on 120 m the yaw
#: gyro's rate went to 8.6x (alignment's waves beyond the prior's corner), so 5x (benchmarks/README).
RATE_MAX = 5.0


class DriftSteps:
    """The steps of a record.

    Parameters
    ----------
    t
        (n,) sample times, s.
    advance
        (n,) the vehicle's advance at each sample, m.
    rates
        (7,) random-walk rates of the biases (:data:`.sensor_model.BIAS_CHANNELS` order), unit/√s; a zero rate
        holds that channel's drift at zero.
    spacing, time_max
        Longest step in advance (m) and in time (s).
    """

    def __init__(self, t: np.ndarray, advance: np.ndarray, rates: np.ndarray, spacing: float = 0.25,
                 time_max: float = 2.0):
        t = np.asarray(t, dtype=float)
        step = np.zeros(len(t), dtype=np.int64)
        j, s0, t0 = 0, advance[0], t[0]
        for k in range(len(t)):
            if abs(advance[k] - s0) >= spacing or t[k] - t0 >= time_max:
                j, s0, t0 = j + 1, advance[k], t[k]
            step[k] = j
        self.step = step
        self.m = j + 1
        counts = np.bincount(step, minlength=self.m)
        self.centre = np.bincount(step, t, minlength=self.m) / counts
        self.rates = np.asarray(rates, dtype=float)

    @property
    def n_unknowns(self) -> int:
        return self.m * N_DRIFT

    def keys(self, z_keys: np.ndarray) -> np.ndarray:
        """Band keys of the unknowns (step-major, 7 per step): where the vehicle was during each step."""
        counts = np.bincount(self.step, minlength=self.m)
        k = np.bincount(self.step, z_keys, minlength=self.m) / counts
        return np.repeat(k, N_DRIFT)

    def ids(self, extra0: int) -> np.ndarray:
        """(m, 7) unknown ids of the steps, given the first extra id of the layout."""
        return extra0 + np.arange(self.n_unknowns).reshape(self.m, N_DRIFT)

    def sample_columns(self, extra0: int) -> tuple[np.ndarray, np.ndarray]:
        """Each sample's step ids (n, 7) and the sensors' sensitivity to them (n, 8, 7): 1 on each biased
        channel's row."""
        cols = self.ids(extra0)[self.step]
        H = np.zeros((len(self.step), len(BIAS_OF_CHANNEL), N_DRIFT))
        for row, b in enumerate(BIAS_OF_CHANNEL):
            if b >= 0:
                H[:, row, b] = 1.0
        return cols, H

    def at_samples(self, drift: np.ndarray) -> np.ndarray:
        """(n, 8) the drift each fitted channel reads at each sample, from the steps' values ``drift`` (m, 7)."""
        out = np.zeros((len(self.step), len(BIAS_OF_CHANNEL)))
        rows = BIAS_OF_CHANNEL >= 0
        out[:, rows] = drift[self.step][:, BIAS_OF_CHANNEL[rows]]
        return out

    def precision(self) -> sps.csr_matrix:
        """The random walk's precision over the unknowns (step-major), the first step pinned at zero."""
        m, c = self.m, N_DRIFT
        dt = np.maximum(np.diff(self.centre), 1e-6)
        rows, cols, vals = [], [], []
        for ch in range(c):
            q = self.rates[ch]
            idx = np.arange(m) * c + ch
            if q <= 0 or m == 1:
                w = np.full(m, 1e12)             # held at zero
                rows.append(idx)
                cols.append(idx)
                vals.append(w)
                continue
            w = 1.0 / (q**2 * dt)                # (m − 1,) increments' precisions
            diag = np.zeros(m)
            diag[:-1] += w
            diag[1:] += w
            diag[0] += 1e6 / (q**2 * dt.min())   # the first step is the constant bias's: zero
            rows += [idx, idx[:-1], idx[1:]]
            cols += [idx, idx[1:], idx[:-1]]
            vals += [diag, -w, -w]
        return sps.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(m * c, m * c))

    def pairs(self, extra0: int) -> tuple[np.ndarray, np.ndarray]:
        """Unknown-id pairs (a, b) whose posterior covariances :meth:`rate_update` needs: per channel with a
        rate, each step's variance (a = b) then each pair of consecutive steps, channel-major:
        ``m`` variances then ``m − 1`` covariances per such channel."""
        ids = self.ids(extra0)
        a, b = [], []
        for ch in np.flatnonzero(self.rates > 0):
            col = ids[:, ch]
            a += [col, col[:-1]]
            b += [col, col[1:]]
        if not a:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return np.concatenate(a), np.concatenate(b)

    def rate_update(self, drift: np.ndarray, cov: np.ndarray, floor: np.ndarray, cap: float = RATE_MAX,
                    max_factor: float = 10.0, previous: tuple[np.ndarray, np.ndarray] | None = None,
                    pseudo: float = PRIOR_INCREMENTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One empirical-Bayes update of each channel's rate from the posterior.

        For a random walk whose increments d_j have variance q² Δt_j, the evidence's stationary point in q² is
        q² = Σ E[d_j²]/Δt_j / n (EM), with E[d_j²] = (μ_j+1 − μ_j)² + Var(d_j) the posterior's; written as
        q² = Σ (μ_j+1 − μ_j)²/Δt_j / γ with γ = n − Σ Var(d_j)/(q² Δt_j) (MacKay's form: γ counts the increments
        the data determine) it has the same fixed point and reaches it in a few updates where EM would need
        hundreds (a step of 0.2 s is mostly the prior's: γ/n is a few percent). Even so it contracts by only
        about a half per update where the data hold little, so with ``previous`` (the rates before and after the
        last update) the fixed point is extrapolated by a secant in log q² (Steffensen's), when the two updates
        say the map is monotone and contracting. The hyperprior (``pseudo``) adds its increments to both sums, so the
        fixed point is the rate's posterior mode rather than the evidence's maximum. Increments whose variance is
        not known (``nan``: the banded solver's eliminated standstills) are left out.

        Parameters
        ----------
        drift
            (m, 7) the steps' posterior mean.
        cov
            The posterior covariances of :meth:`pairs`, in its order.
        floor
            (7,) the lowest rate allowed (the vehicle file's), unit/√s.
        cap, max_factor
            The rate stays below ``cap`` × ``floor``, and one update changes q² by at most ``max_factor``.
        previous
            (7,) × 2: the rates before and after the last update, for the extrapolation (``None``: none).
        pseudo
            The weak hyperprior (:data:`PRIOR_INCREMENTS`): ``pseudo`` increments at the ``floor`` rate, added to
            both sums (q² = (Σ (μ_j+1 − μ_j)²/Δt_j + pseudo floor²) / (γ + pseudo)); 0: the evidence alone.

        Returns
        -------
        rates, sigma, gamma
            (7,) each: the new rates, their standard deviations q/√(2(γ + pseudo)) (the curvature of the
            evidence with γ increments determined by the data, and the hyperprior's; 0 for channels without a
            rate) and γ.
        """
        m = self.m
        rates = self.rates.copy()
        sigma = np.zeros_like(rates)
        gamma = np.zeros_like(rates)
        dt = np.maximum(np.diff(self.centre), 1e-6)
        k = 0
        for ch in np.flatnonzero(self.rates > 0):
            var, cn = cov[k:k + m], cov[k + m:k + 2 * m - 1]
            k += 2 * m - 1
            if m < 2:
                continue
            v_d = var[1:] + var[:-1] - 2.0 * cn
            ok = np.isfinite(v_d)
            n = int(ok.sum())
            if not n:
                continue
            q2 = self.rates[ch] ** 2
            d = np.diff(drift[:, ch])[ok]
            s_mean = float(np.sum(d**2 / dt[ok]))
            s_var = float(np.sum(np.maximum(v_d[ok], 0.0) / dt[ok]))
            g = float(np.clip(n - s_var / q2, 1e-3 * n, n))
            new = (s_mean + pseudo * floor[ch] ** 2) / (g + pseudo)
            if previous is not None and previous[0][ch] > 0 and previous[1][ch] == self.rates[ch]:
                # x_{k-1} -> x_k = f(x_{k-1}) -> f(x_k) in log q²: the secant of f(x) − x through them
                x0, x1, f1 = (2.0 * np.log(v) for v in (previous[0][ch], self.rates[ch], np.sqrt(max(new, 1e-300))))
                if abs(x1 - x0) > 1e-9:
                    r = (f1 - x1) / (x1 - x0)       # f's slope: f(x_{k-1}) = x_k
                    if 0.0 < r < 0.9:
                        new = float(np.exp(x1 + (f1 - x1) / (1.0 - r)))
            new = float(np.clip(new, q2 / max_factor, q2 * max_factor))
            lo, hi = floor[ch] ** 2, (cap * floor[ch]) ** 2
            new = float(np.clip(new, lo, hi))
            rates[ch] = np.sqrt(new)
            gamma[ch] = g
            sigma[ch] = rates[ch] / np.sqrt(2.0 * (g + pseudo))
        return rates, sigma, gamma
