"""Biases that drift: each biased channel's bias is its constant (the border, :mod:`.sensor_model`) plus a
random walk in time, carried as steps.

The record is cut into steps of at most ``spacing`` metres of advance and ``time_max`` seconds (a standstill
gets a step every ``time_max``); within a step the drift is constant, and consecutive steps differ by a random
walk's increment over the time between their centres (variance q² Δt, q the channel's rate from the vehicle
file's ``[sensors.model]``). The first step is zero, so the constant bias stays the bias at the start. The
steps are band unknowns placed along the track where the vehicle was during them, so the normal matrix stays
banded: a sample sees only its own step, and a step's neighbours are a fraction of the vehicle's footprint away.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps

from .sensor_model import BIAS_CHANNELS, BIAS_OF_CHANNEL

N_DRIFT = len(BIAS_CHANNELS)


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
