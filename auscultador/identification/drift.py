"""Biases that drift, and noise that is not white: each biased channel's bias is its constant (the border,
:mod:`.sensor_model`) plus a random walk in time, and each channel's noise may hold a first-order Gauss–Markov
part beside its white noise; both are carried as steps.

The record is cut into steps of at most ``spacing`` metres of advance and ``time_max`` seconds (a standstill
gets a step every ``time_max``); within a step the drift is constant, and consecutive steps differ by a random
walk's increment over the time between their centres (variance q² Δt, q the channel's rate from the vehicle
file's ``[sensors.model]``). The first step is zero, so the constant bias stays the bias at the start. The
steps are band unknowns placed along the track where the vehicle was during them, so the normal matrix stays
banded: a sample sees only its own step, and a step's neighbours are a fraction of the vehicle's footprint away.

The Gauss–Markov parts (``coloured``) are columns of the same steps, one per fitted channel (the LVDT too):
each step holds the part's mean over the step, and consecutive means are a Markov chain with the variances and
correlations of a process of standard deviation σ and correlation time τ (:func:`coloured_precision`; exact for
the variances and consecutive pairs, the longer lags a chain's). Carried, they make the fit weight each channel by
the noise it has (generalized least squares, kept banded) instead of by white noise: vibration correlated over
tenths of a second sits in the band where the irregularities are read. While the vehicle moves the steps are then
a fraction of τ long (``moving_time``); at rest they stay ``time_max`` long, and a step's mean holds little of
the part there. σ and τ are estimated from the data, pooled over the channels (:meth:`DriftSteps.coloured_update`).

The rates can be estimated from the data (empirical Bayes, :meth:`DriftSteps.rate_update`): the fixed point of
each channel's rate from the posterior mean and variances of its increments (type-II maximum likelihood, with a
weak hyperprior of :data:`PRIOR_INCREMENTS` increments at the vehicle file's rate), bounded below by the file's
rate: a datasheet's random walk is a floor (a bought sensor on a warming vehicle drifts faster than its
datasheet, and below the file's rate the drift is lost in the noise anyway).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps
from scipy.optimize import minimize_scalar

from .sensor_model import BIAS_CHANNELS, BIAS_OF_CHANNEL, CHANNELS

N_DRIFT = len(BIAS_CHANNELS)
#: The Gauss–Markov part's channels (every fitted one, the LVDT too), columns N_DRIFT … of a step.
N_COLOURED = len(CHANNELS)
#: A step's advance above which the vehicle counts as moving in it (m): a step that moves is cut at
#: ``moving_time``, one at rest only at ``time_max`` (a standstill's groups, :mod:`.rest`, stay long).
MOVED = 1e-3
#: The Gauss–Markov part's correlation time may go no lower than this many steps' median duration (below it a
#: step's mean holds nothing of it) and no higher than :data:`TAU_MAX`, s: a slower part is the random walk's
#: (:class:`DriftSteps`' rates), and there it trades with the track's own long waves and the encoder's scale.
TAU_MIN_STEPS = 1.0
TAU_MAX = 1.0
#: The fewest steps (while moving) whose Gauss–Markov parts the data may set: a shorter record cannot tell a
#: part correlated over tenths of a second from the track's own waves (the parts stay where they start, small).
#: On 3 m records the pooled estimate moved with which samples a failed nominal run left out, and the estimate
#: with it by up to 0.5 σ.
COLOURED_MIN_STEPS = 200
#: The correlation times the update's profile likelihood is searched over, per decade.
TAU_GRID_PER_DECADE = 12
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
    moving_time
        Longest step while the vehicle moves (s; ``None``: ``time_max``): the Gauss–Markov part needs steps
        a fraction of its correlation time long.
    coloured
        (8, 2) each fitted channel's (:data:`.sensor_model.CHANNELS`) Gauss–Markov part, its standard deviation
        (channel unit) and correlation time (s), carried as columns :data:`N_DRIFT` … of each step; ``None``:
        no such columns. A zero standard deviation holds that channel's part at zero.
    """

    def __init__(self, t: np.ndarray, advance: np.ndarray, rates: np.ndarray, spacing: float = 0.25,
                 time_max: float = 2.0, moving_time: float | None = None, coloured: np.ndarray | None = None):
        t = np.asarray(t, dtype=float)
        moving_time = time_max if moving_time is None else min(moving_time, time_max)
        step = np.zeros(len(t), dtype=np.int64)
        j, s0, t0 = 0, advance[0], t[0]
        # times compared to a µs: a step of exactly n samples is n samples however the clock's roundoff falls
        # (a record read as SI and through a logger's map, equal to 1e-12, had steps of 10 and 11 samples)
        time_max, moving_time = time_max - 1e-6, moving_time - 1e-6
        for k in range(len(t)):
            moved = abs(advance[k] - s0)
            if moved >= spacing or t[k] - t0 >= time_max or (t[k] - t0 >= moving_time and moved > MOVED):
                j, s0, t0 = j + 1, advance[k], t[k]
            step[k] = j
        self.step = step
        self.m = j + 1
        counts = np.bincount(step, minlength=self.m)
        self.centre = np.bincount(step, t, minlength=self.m) / counts
        # each step's duration: its samples' share of the record (a sample stands for the time to the next)
        held = np.diff(t, append=t[-1] + (t[-1] - t[-2] if len(t) > 1 else 1.0))
        self.duration = np.maximum(np.bincount(step, held, minlength=self.m), 1e-6)
        self.rates = np.asarray(rates, dtype=float)
        self.coloured = None if coloured is None else np.array(coloured, dtype=float).reshape(N_COLOURED, 2)

    @property
    def n_columns(self) -> int:
        """Unknowns per step: the 7 biases' random walks, then the 8 channels' Gauss–Markov parts if carried."""
        return N_DRIFT + (N_COLOURED if self.coloured is not None else 0)

    @property
    def n_unknowns(self) -> int:
        return self.m * self.n_columns

    def keys(self, z_keys: np.ndarray) -> np.ndarray:
        """Band keys of the unknowns (step-major, :attr:`n_columns` per step): where the vehicle was during each
        step."""
        counts = np.bincount(self.step, minlength=self.m)
        k = np.bincount(self.step, z_keys, minlength=self.m) / counts
        return np.repeat(k, self.n_columns)

    def ids(self, extra0: int) -> np.ndarray:
        """(m, :attr:`n_columns`) unknown ids of the steps, given the first extra id of the layout."""
        return extra0 + np.arange(self.n_unknowns).reshape(self.m, self.n_columns)

    def sample_columns(self, extra0: int) -> tuple[np.ndarray, np.ndarray]:
        """Each sample's step ids (n, c) and the sensors' sensitivity to them (n, 8, c): 1 on each biased
        channel's row for the random walks, on each channel's own row for the Gauss–Markov parts."""
        cols = self.ids(extra0)[self.step]
        H = np.zeros((len(self.step), len(BIAS_OF_CHANNEL), self.n_columns))
        for row, b in enumerate(BIAS_OF_CHANNEL):
            if b >= 0:
                H[:, row, b] = 1.0
            if self.coloured is not None:
                H[:, row, N_DRIFT + row] = 1.0
        return cols, H

    def at_samples(self, drift: np.ndarray) -> np.ndarray:
        """(n, 8) what each fitted channel reads of the steps at each sample, from their values ``drift``
        (m, :attr:`n_columns`): its bias's drift, plus its Gauss–Markov part."""
        rows = BIAS_OF_CHANNEL >= 0
        # the steps' values gathered once per sample (an (n, columns) copy: 2 km of samples hold millions)
        at = drift[self.step]
        out = np.zeros((len(self.step), len(BIAS_OF_CHANNEL)))
        out[:, rows] = at[:, BIAS_OF_CHANNEL[rows]]
        if self.coloured is not None and drift.shape[1] > N_DRIFT:
            out += at[:, N_DRIFT:N_DRIFT + N_COLOURED]
        return out

    def coloured_at_samples(self, drift: np.ndarray) -> np.ndarray:
        """(n, 8) each channel's Gauss–Markov part at each sample (zeros without the columns)."""
        if self.coloured is None or drift.shape[1] <= N_DRIFT:
            return np.zeros((len(self.step), len(BIAS_OF_CHANNEL)))
        return drift[self.step][:, N_DRIFT:N_DRIFT + N_COLOURED]

    def precision(self) -> sps.csr_matrix:
        """The prior precision over the unknowns (step-major): the random walks' with the first step pinned at
        zero, and the Gauss–Markov parts' (:func:`coloured_precision`)."""
        m, c = self.m, self.n_columns
        dt = np.maximum(np.diff(self.centre), 1e-6)
        rows, cols, vals = [], [], []
        for ch in range(N_DRIFT):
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
        for ch in range(N_COLOURED if self.coloured is not None else 0):
            sd, tau = self.coloured[ch]
            idx = np.arange(m) * c + N_DRIFT + ch
            if sd <= 0:
                rows.append(idx)
                cols.append(idx)
                vals.append(np.full(m, 1e12))
                continue
            diag, off = coloured_precision(self.duration, tau)
            rows += [idx, idx[:-1], idx[1:]]
            cols += [idx, idx[1:], idx[:-1]]
            vals += [diag / sd**2, off / sd**2, off / sd**2]
        return sps.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(m * c, m * c))

    def _estimated(self) -> list[tuple[str, int]]:
        """The columns whose prior the data set, in :meth:`pairs`' order: ("rate", bias) then ("coloured",
        channel)."""
        out = [("rate", int(ch)) for ch in np.flatnonzero(self.rates > 0)]
        if self.coloured is not None:
            out += [("coloured", int(ch)) for ch in np.flatnonzero(self.coloured[:, 0] > 0)]
        return out

    def pairs(self, extra0: int) -> tuple[np.ndarray, np.ndarray]:
        """Unknown-id pairs (a, b) whose posterior covariances :meth:`rate_update` and :meth:`coloured_update`
        need: per column with a rate (then per Gauss–Markov column carried), each step's variance (a = b) then
        each pair of consecutive steps: ``m`` variances then ``m − 1`` covariances per such column."""
        ids = self.ids(extra0)
        a, b = [], []
        for kind, ch in self._estimated():
            col = ids[:, ch if kind == "rate" else N_DRIFT + ch]
            a += [col, col[:-1]]
            b += [col, col[1:]]
        if not a:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return np.concatenate(a), np.concatenate(b)

    def _blocks(self, cov: np.ndarray) -> dict[tuple[str, int], tuple[np.ndarray, np.ndarray]]:
        """:meth:`pairs`' covariances per column: (variances (m,), consecutive covariances (m − 1,))."""
        m, out = self.m, {}
        for i, key in enumerate(self._estimated()):
            k = i * (2 * m - 1)
            out[key] = cov[k:k + m], cov[k + m:k + 2 * m - 1]
        return out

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
        blocks = self._blocks(cov)
        for ch in np.flatnonzero(self.rates > 0):
            var, cn = blocks[("rate", int(ch))]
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

    def coloured_update(self, drift: np.ndarray, cov: np.ndarray, white: np.ndarray, sd_range: tuple[float, float],
                        max_factor: float = 10.0, tau_max: float = TAU_MAX) -> tuple[np.ndarray, np.ndarray]:
        """One empirical-Bayes update of the carried Gauss–Markov parts from the posterior (type-II maximum
        likelihood), pooled over the channels: one standard deviation, in each channel's white σ, and one
        correlation time for all.

        Pooled because a channel's part can trade with what the channel reads: the yaw gyro's with the curves'
        yaw rate (on its own it went to its bounds, σ 3 × white and τ 2.5 s, and took the encoder's scale with
        it), the LVDT's and the inclinometer's with gauge and cross level, imu_ax's with a slip. The channels
        whose noise the data show decide for all (what a channel determines counts, γ).

        The correlation time is the EM step's: the expected complete-data likelihood of the steps' chains,
        the variance profiled out, maximized over a grid of τ (:data:`TAU_GRID_PER_DECADE`, within
        [:data:`TAU_MIN_STEPS` median steps, ``tau_max``]), then within the best point's bracket. The variance, at
        that τ, is MacKay's fixed point r² = Σ μᵀΛ₁μ/w² / Σ γ, γ = m − tr(Λ₁ Σ)/(r² w²) per channel (Λ₁ the chain's
        precision at unit variance, μ and Σ the posterior's mean and covariance, w the channel's white σ): EM's
        fixed point, reached in a few updates where the data hold little.

        Parameters
        ----------
        drift
            (m, :attr:`n_columns`) the steps' posterior mean.
        cov
            The posterior covariances of :meth:`pairs`, in its order.
        white
            (8,) each channel's white-noise σ (the vehicle file's), the unit of the standard deviation.
        sd_range
            The lowest and highest standard deviation allowed, in units of ``white``.
        max_factor
            One update changes the variance by at most this factor.
        tau_max
            The longest correlation time, s (:data:`TAU_MAX`).

        Returns
        -------
        coloured, gamma
            (8, 2) the new standard deviations and correlation times; (8,) γ, each channel's steps' worth the
            data determine.
        """
        out = self.coloured.copy()
        gamma = np.zeros(N_COLOURED)
        m = self.m
        chans = np.flatnonzero(self.coloured[:, 0] > 0)
        if m < 3 or not len(chans):
            return out, gamma
        blocks = self._blocks(cov)
        stats = []
        for ch in chans:
            var, cn = blocks[("coloured", int(ch))]
            mu = drift[:, N_DRIFT + ch]
            if np.isfinite(var).all() and np.isfinite(cn).all():
                stats.append((int(ch), mu * mu, mu[:-1] * mu[1:], var, cn))
        if not stats:
            return out, gamma
        lo_tau = max(TAU_MIN_STEPS * float(np.median(self.duration)), 1e-3)     # a standstill's long steps aside
        n_grid = max(int(np.ceil(np.log10(tau_max / lo_tau) * TAU_GRID_PER_DECADE)), 2)
        grid = np.geomspace(lo_tau, max(tau_max, 1.01 * lo_tau), n_grid)

        def sums(tau):
            """Σ μᵀΛ₁μ/w², Σ tr(Λ₁Σ)/w² per channel at τ, and log det Λ₁."""
            diag, off = coloured_precision(self.duration, tau)
            mp = np.array([(diag @ mm + 2.0 * off @ mn) / white[ch] ** 2 for ch, mm, mn, _, _ in stats])
            tr = np.array([(diag @ v + 2.0 * off @ c) / white[ch] ** 2 for ch, _, _, v, c in stats])
            return mp, tr, coloured_logdet(self.duration, tau)

        def objective(tau):
            mp, tr, logdet = sums(tau)
            k = len(stats)
            return k * m * np.log(max(float(np.sum(mp + tr)) / (k * m), 1e-300)) - k * logdet

        objs = np.array([objective(tau) for tau in grid])
        i = int(np.argmin(objs))
        tau = float(grid[i])
        if 0 < i < len(grid) - 1:
            # the minimum itself within the grid's bracket (Brent's, in log τ): a parabola through three grid
            # points moved by a percent when the best point changed from one to its neighbour, and a record read
            # in two ways (SI and through a logger's map, equal to 1e-9) gave estimates 0.7 % of their RMS apart
            found = minimize_scalar(lambda x: objective(float(np.exp(x))), method="bounded",
                                    bounds=(np.log(grid[i - 1]), np.log(grid[i + 1])),
                                    options={"xatol": 1e-6})
            tau = float(np.exp(found.x))
        r2 = float(np.median([self.coloured[ch, 0] ** 2 / white[ch] ** 2 for ch, *_ in stats]))
        mp, tr, _ = sums(tau)
        g = np.clip(m - tr / r2, 1e-3 * m, m)
        new = float(np.clip(np.sum(mp) / np.sum(g), r2 / max_factor, r2 * max_factor))
        new = float(np.clip(new, sd_range[0] ** 2, sd_range[1] ** 2))
        for k, (ch, *_) in enumerate(stats):
            out[ch] = np.sqrt(new) * white[ch], tau
            gamma[ch] = g[k]
        return out, gamma


def _step_means(duration: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """A unit-variance first-order Gauss–Markov process (correlation time ``tau``) averaged over consecutive,
    contiguous steps of ``duration``: each mean's variance f(T/τ) = 2(x − 1 + e⁻ˣ)/x², and each consecutive
    pair's correlation ρ (exact for the means of contiguous intervals)."""
    x = np.asarray(duration, dtype=float) / tau
    small = x < 1e-4
    xs = np.where(small, 1.0, x)
    f = np.where(small, 1.0 - x / 3.0, 2.0 * (xs + np.expm1(-xs)) / xs**2)
    g = np.where(small, 1.0 - x / 2.0, -np.expm1(-xs) / xs)          # (1 − e⁻ˣ)/x
    rho = g[:-1] * g[1:] / np.sqrt(f[:-1] * f[1:])
    return f, np.minimum(rho, 1.0 - 1e-9)


def coloured_precision(duration: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The precision (diagonal (m,), first off-diagonal (m − 1,)) of a unit-variance Gauss–Markov process's step
    means (:func:`_step_means`), taken as a Markov chain: the chain with those variances and consecutive
    correlations (the means of a Gauss–Markov process are close to one; exact for steps short against τ)."""
    f, rho = _step_means(duration, tau)
    a = np.sqrt(f)
    r2 = 1.0 / (1.0 - rho**2)
    diag = np.ones(len(f))
    diag[1:] = r2
    diag[:-1] += rho**2 * r2
    return diag / f, -rho * r2 / (a[:-1] * a[1:])


def coloured_logdet(duration: np.ndarray, tau: float) -> float:
    """log det of :func:`coloured_precision`'s matrix."""
    f, rho = _step_means(duration, tau)
    return float(-np.sum(np.log(f)) - np.sum(np.log1p(-rho**2)))
