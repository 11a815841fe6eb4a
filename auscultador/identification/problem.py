"""The whole-run estimation problem, linearized: one sparse regularized least-squares problem in the slip
state z = (yS, ẏS) at every sample, the irregularity coefficients and the sensor biases.

Residuals (each weighted by its standard deviation, so the cost is −2 log of the posterior):

- sensors, every sample: y_meas − y_nom − β − H_z δz − H_p δc (the linearized model, :mod:`.linearization`);
- slip dynamics, every interval: the linearized dynamics ż = A z + [0, 1]ᵀ F_p δc of z = (yS, ẏS)
  (A from F_z, the dynamics written once on the model's graph) discretized exactly by the matrix
  exponential; an acceleration σ_proc absorbs what the nominal vehicle does not model (mass, friction);
- the irregularities' Gaussian-process prior (:mod:`.prior`), the calibration section (irregularities zero),
  and weak priors on the biases and the initial slip state.

The irregularities are B-splines on a uniform (cardinal) basis, so every contact sees six coefficients per
channel. Each residual block sees one instant of the run, so the normal matrix is eliminated front by front in
time (:mod:`.frontal`); ordered along the track (each slip state next to the coefficients under the vehicle at
that sample) it is also banded, with the sensor parameters as its dense border (:class:`.banded.BorderedBandedSystem`,
the reference, whose band a standstill widens).

Samples at rest come in groups (:mod:`.rest`): a block may stand for several consecutive samples, with one slip
state, their weighted-mean sensor rows and the slip's dynamics over the group (:func:`group_dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps
from scipy.interpolate import BSpline, make_interp_spline

from .linearization import N_CHANNELS, N_CONTACTS, N_ORDERS, N_Y, Sensitivities
from .result import odd_padded_filter
from .sensor_model import INC as INCLINOMETER_ROW

DEGREE = 5


def _cardinal_pieces() -> np.ndarray:
    """(4, DEGREE + 1, DEGREE + 1): per derivative ν, the monomial coefficients (in the knot interval's fraction
    f, lowest power first) of the six pieces N⁽ν⁾(f + DEGREE − m), m = 0 … DEGREE, that are nonzero on one knot
    interval: :meth:`CardinalBasis.local` evaluates them as polynomials (scipy's spline evaluation, called six
    times per point, was most of the cost of a lagged inclinometer's rows)."""
    cardinal = BSpline.basis_element(np.arange(DEGREE + 2), extrapolate=False)
    derivatives = [cardinal] + [cardinal.derivative(k) for k in (1, 2, 3)]
    f = 0.5 - 0.5 * np.cos(np.pi * (np.arange(DEGREE + 1) + 0.5) / (DEGREE + 1))      # Chebyshev points
    V = np.vander(f, DEGREE + 1, increasing=True)
    out = np.zeros((len(derivatives), DEGREE + 1, DEGREE + 1))
    for nu, spline in enumerate(derivatives):
        for m in range(DEGREE + 1):
            out[nu, m] = np.linalg.solve(V, spline(f + DEGREE - m))
    return out


_PIECES = _cardinal_pieces()


@dataclass(frozen=True)
class CardinalBasis:
    """Quintic B-splines B_j(s) = N((s − s0)/h − j), j = 0 … n − 1, N the cardinal B-spline on [0, 6]."""

    s0: float
    h: float
    n: int

    #: Functions nonzero at a point.
    width = DEGREE + 1

    @classmethod
    def covering(cls, lo: float, hi: float, h: float, margin: float) -> CardinalBasis:
        """A basis whose every function seen on [lo, hi] is a full interior one, ``margin`` m beyond both ends."""
        s0 = lo - margin - DEGREE * h
        return cls(s0=s0, h=h, n=int(np.ceil((hi + margin - s0) / h)) + 1)

    def local(self, s: np.ndarray, nu: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """First coefficient index (…,) and the six basis values' ``nu``-th derivative (…, 6) at ``s``."""
        u = (np.asarray(s, dtype=float) - self.s0) / self.h
        i = np.floor(u)
        f = (u - i)[..., None]
        # Horner's scheme on every function's polynomial at once (half the time of the powers' matrix product)
        pieces = _PIECES[nu] / self.h**nu
        vals = np.broadcast_to(pieces[:, DEGREE], f.shape[:-1] + (DEGREE + 1,)).copy()
        for k in range(DEGREE - 1, -1, -1):
            vals *= f
            vals += pieces[:, k]
        return i.astype(int) - DEGREE, vals

    def evaluate(self, coeffs: np.ndarray, s: np.ndarray, nu: int = 0) -> np.ndarray:
        """The splines (…, channels) with ``coeffs`` (n, channels) at ``s``; zero where ``s`` leaves the basis."""
        i0, vals = self.local(s, nu)
        idx = i0[..., None] + np.arange(self.width)
        ok = (idx >= 0) & (idx < self.n)
        c = coeffs[np.clip(idx, 0, self.n - 1)] * ok[..., None]
        return np.einsum("...m,...mc->...c", vals, c)

    def matrix(self, s: np.ndarray, nu: int = 0) -> sps.csr_matrix:
        """The sparse (len(s), n) matrix B with B @ coeffs = :meth:`evaluate` (coeffs, s, nu), for many columns of
        coefficients at the same ``s`` (the σ's draws: a product instead of a gather of every draw's
        coefficients under every point)."""
        s = np.asarray(s, dtype=float).ravel()
        i0, vals = self.local(s, nu)
        idx = i0[:, None] + np.arange(self.width)
        ok = (idx >= 0) & (idx < self.n)
        rows = np.broadcast_to(np.arange(len(s))[:, None], idx.shape)
        return sps.csr_matrix((vals[ok], (rows[ok], idx[ok])), shape=(len(s), self.n))

    @property
    def centres(self) -> np.ndarray:
        """Arc length of the centre of each function's support."""
        return self.s0 + self.h * (np.arange(self.n) + 0.5 * (DEGREE + 1))

    def shifted(self, coeffs: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """Coefficients (n, channels) of the splines moved along by ``shift`` (n,) m, each function's own (a
        shift that varies slowly along the track): f(s) -> f(s − δ(s)).

        A cardinal spline is its coefficient sequence convolved with N, so moving the function by δ moves the
        sequence by δ/h; the sequence is read between its entries by a quintic interpolating spline: within 3e-4
        of a wave's amplitude for waves of 8 knots (0.2 m, the shortest the nominal runs see), 8e-5 at 16 knots,
        5e-3 at 4."""
        c = np.asarray(coeffs, dtype=float)
        u = np.asarray(shift, dtype=float) / self.h
        if not np.any(u):
            return c.copy()
        j = np.arange(self.n, dtype=float)
        return make_interp_spline(j, c, k=DEGREE)(np.clip(j - u, 0.0, self.n - 1.0))

    def low_pass(self, coeffs: np.ndarray, wavelength: float) -> np.ndarray:
        """Coefficients (n, channels) of the splines without their waves shorter than ``wavelength`` (m).

        A cardinal spline is its coefficient sequence convolved with N, so a zero-phase filter of the
        coefficients filters the function itself. FFT mask with a cosine taper from 1.3 ``wavelength`` down to
        ``wavelength``, on the sequence extended by its odd reflection at both ends (value and slope stay
        continuous there, so the ends do not ring).
        """
        c = np.asarray(coeffs, dtype=float)
        n = c.shape[0]
        pad = min(n - 1, int(np.ceil(3.0 * wavelength / self.h)))
        if pad < 1:
            return c.copy()
        hi, lo = 1.0 / wavelength, 1.0 / (1.3 * wavelength)
        return odd_padded_filter(c, self.h, pad,
                                 lambda k: 0.5 + 0.5 * np.cos(np.pi * np.clip((k - lo) / (hi - lo), 0.0, 1.0)))


@dataclass(frozen=True)
class IntegratedBasis(CardinalBasis):
    """Derivatives of degree-6 B-splines: x(s) = Σ_k d_k U_k′(s), U_k(s) = N₆((s − s0)/h − k + 1), k = 0 … n − 1.

    Each x is a quintic spline on the knots of :class:`CardinalBasis` (s0, h): U_k′ = (B_k−1 − B_k)/h with B
    the quintic B-splines, so x's quintic coefficients are the differences of d. The coefficients d are those
    of u = ∫x, which is what a prior with no power at the longest wavelengths needs: x = u′ has the spectrum
    Ω² S_u, zero at Ω = 0, while u stays a Gauss–Markov process with a banded precision (:mod:`.prior`).
    """

    width = DEGREE + 2

    @classmethod
    def covering(cls, lo: float, hi: float, h: float, margin: float) -> IntegratedBasis:
        """The basis over the knots of :meth:`CardinalBasis.covering` (one function more)."""
        q = CardinalBasis.covering(lo, hi, h, margin)
        return cls(s0=q.s0, h=q.h, n=q.n + 1)

    def local(self, s: np.ndarray, nu: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """First coefficient index (…,) and the seven functions' ``nu``-th derivative (…, 7) at ``s``."""
        i0, v = CardinalBasis.local(self, s, nu)
        zero = np.zeros_like(v[..., :1])
        # U_k′ = (B_k−1 − B_k)/h: the functions i0 … i0 + 6 from the quintic ones i0 … i0 + 5
        vals = (np.concatenate([zero, v], axis=-1) - np.concatenate([v, zero], axis=-1)) / self.h
        return i0, vals

    @property
    def centres(self) -> np.ndarray:
        """Arc length of the centre of each function's support."""
        return self.s0 + self.h * (np.arange(self.n) - 1 + 0.5 * (DEGREE + 2))

    def shifted(self, coeffs: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """:meth:`CardinalBasis.shifted` for x = u′: x's quintic coefficients (the differences of d) are moved and
        summed back from u's first, moved, so that x itself is moved (moving u's coefficients would give
        x(s − δ)(1 − δ′), a gain of 1 % where a delay moves the run through a speed change)."""
        d = np.asarray(coeffs, dtype=float)
        u = np.asarray(shift, dtype=float)
        if not np.any(u):
            return d.copy()
        a = np.diff(d, axis=0)                      # B_j's coefficient of x, times h: between U_j and U_j+1
        j = np.arange(len(a), dtype=float)
        moved = make_interp_spline(j, a, k=DEGREE)(np.clip(j - 0.5 * (u[:-1] + u[1:]) / self.h, 0.0, len(a) - 1.0))
        first = CardinalBasis.shifted(self, d, u)[:1]
        return np.concatenate([first, first + np.cumsum(moved, axis=0)])


def nominal_coefficients(basis: CardinalBasis, coeffs: np.ndarray, wavelength_min: float,
                         short_wave_rms: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The coefficients (n, channels) a nominal run is made with: ``coeffs`` without their waves shorter than
    ``wavelength_min`` (m; :meth:`CardinalBasis.low_pass`), except in the channels whose waves there have an
    RMS above ``short_wave_rms`` (m), which keep them: they are then track, not the estimate's following of the
    noise, and a linearization point without them is not where the iterate is, so the fixed point moves
    (the FRA class 4 truth's gauge, 120 µm below 0.2 m: 2.3 × its bound at 1.5 m/s when cut, 1.07 × kept; the
    ERRI truths' irregularities hold 5–36 µm there). ``None``: cut in every channel.

    Returns
    -------
    coefficients, rms, keep
        The coefficients, the RMS (channels,) of the waves cut or kept (m, at the functions' centres), and which
        channels kept them.
    """
    low = basis.low_pass(coeffs, wavelength_min)
    rms = np.sqrt(np.mean(basis.evaluate(coeffs - low, basis.centres) ** 2, axis=0))
    keep = np.zeros(rms.shape, dtype=bool) if short_wave_rms is None else rms > short_wave_rms
    low[:, keep] = np.asarray(coeffs, dtype=float)[:, keep]
    return low, rms, keep


@dataclass
class Blocks:
    """Residual blocks: ``rows`` weighted residuals r and Jacobians J (r − J δ is what remains), each block on
    its own few unknowns ``cols`` (global unknown ids)."""

    J: np.ndarray       # (n_blocks, rows, cols)
    r: np.ndarray       # (n_blocks, rows)
    cols: np.ndarray    # (n_blocks, cols) int


class Layout:
    """Unknown ids and their order along the track.

    Ids: z_k = (yS_k, ẏS_k) → 2k, 2k + 1 (k = 0 … n_t − 1); coefficient (j, channel) → 2 n_t + 4 j + channel;
    then the ``extra_keys`` band unknowns (the drifting biases' steps) → 2 n_t + 4 n_b + e; border unknown b →
    n_A + b. ``position[id]`` is the id's row in the banded system.
    """

    def __init__(self, n_t: int, basis: CardinalBasis, z_keys: np.ndarray, n_bias: int,
                 extra_keys: np.ndarray | None = None):
        extra = np.zeros(0) if extra_keys is None else np.asarray(extra_keys, dtype=float)
        self.n_t, self.basis, self.n_bias, self.n_extra = n_t, basis, n_bias, len(extra)
        self.extra0 = 2 * n_t + N_CHANNELS * basis.n
        self.n_A = self.extra0 + self.n_extra
        keys = np.concatenate([np.repeat(z_keys, 2), np.repeat(np.arange(basis.n, dtype=float), N_CHANNELS), extra])
        order = np.argsort(keys, kind="stable")
        self.position = np.empty(self.n_A + n_bias, dtype=np.int64)
        self.position[order] = np.arange(self.n_A)
        self.position[self.n_A:] = np.arange(self.n_A, self.n_A + n_bias)
        self.order = order

    def coeff_id(self, j: np.ndarray, channel: int | np.ndarray) -> np.ndarray:
        return 2 * self.n_t + N_CHANNELS * np.asarray(j) + channel

    def split(self, delta_pos: np.ndarray, bias: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(δz (n_t, 2), δc (n_b, 4), δβ) from the banded system's solution in position order."""
        d = self.by_id(delta_pos)
        return d[:2 * self.n_t].reshape(-1, 2), d[2 * self.n_t:self.extra0].reshape(-1, N_CHANNELS), bias

    def by_id(self, delta_pos: np.ndarray) -> np.ndarray:
        """The band part of a solution (position order, first axis) in id order."""
        d = np.empty((self.n_A,) + np.shape(delta_pos)[1:])
        d[self.order] = delta_pos
        return d

    def extra(self, delta_pos: np.ndarray) -> np.ndarray:
        """The extra band unknowns (drift steps) of a solution in position order."""
        return self.by_id(delta_pos)[self.extra0:]


def _whiten_groups(J: np.ndarray, r: np.ndarray, grouped: np.ndarray, Hz: np.ndarray, weights: np.ndarray,
                   dyn: GroupDynamics, w: np.ndarray, n: int) -> None:
    """Whiten the groups' blocks (in place): their sensor rows (weighted) and dynamics rows (weighted by one
    interval's ``w``) share the process noise inside the group, covariance [[I + H η̄ Hᵀ, H C], [Cᵀ Hᵀ, V]]
    in the weighted rows (H = weights × H_z, C = Cov(η̄, η), V = Cov(η)); the rows times its Cholesky
    factor's inverse are white."""
    k = len(grouped)
    cov = np.zeros((k, N_Y + 2, N_Y + 2))
    Hw = weights[grouped][:, :, None] * Hz[grouped]
    cov[:, :N_Y, :N_Y] = np.eye(N_Y) + np.matmul(np.matmul(Hw, dyn.mean_cov[grouped]), Hw.transpose(0, 2, 1))
    inner = grouped < n - 1                       # the last block has no dynamics rows
    g_in = grouped[inner]
    Wd = np.diag(w)
    cov[:, N_Y:, N_Y:] = np.eye(2)
    cov[inner, N_Y:, N_Y:] = Wd @ dyn.step_cov[g_in] @ Wd
    cov[inner, :N_Y, N_Y:] = np.matmul(Hw[inner], dyn.cross[g_in]) @ Wd
    cov[inner, N_Y:, :N_Y] = cov[inner, :N_Y, N_Y:].transpose(0, 2, 1)
    L = np.linalg.cholesky(cov)
    J[grouped] = np.linalg.solve(L, J[grouped])
    r[grouped] = np.linalg.solve(L, r[grouped][:, :, None])[:, :, 0]


def coefficient_window(basis: CardinalBasis, contacts: np.ndarray) -> tuple[np.ndarray, int]:
    """First coefficient under each sample's contacts (n,) and a window width (knots) holding all of them."""
    i0, _ = basis.local(contacts)
    lo = i0.min(axis=1)
    width = int((i0.max(axis=1) - lo).max()) + basis.width
    return lo, width


def _basis_matrix(basis: CardinalBasis, contacts: np.ndarray, lo: np.ndarray, width: int) -> np.ndarray:
    """Per sample, the basis values (and derivatives) of every contact (n, 5) and order on its window of
    ``width`` knots from ``lo`` (n,): (n, width, contacts × orders)."""
    n = len(contacts)
    ko = N_CONTACTS * N_ORDERS
    B = np.zeros((n, width, ko))
    ar = np.arange(n)[:, None]
    for k in range(N_CONTACTS):
        for o in range(N_ORDERS):
            i0, vals = basis.local(contacts[:, k], o)
            # the basis functions under one contact are distinct within a sample
            B[ar, i0[:, None] - lo[:, None] + np.arange(basis.width), k * N_ORDERS + o] = vals
    return B


def _lagged_basis_matrix(basis: CardinalBasis, contacts: np.ndarray, lo: np.ndarray, width: int,
                         taps: np.ndarray, index: np.ndarray | None) -> np.ndarray:
    """Σ_k h_k B(contacts_k) of :func:`irregularity_jacobian` (n, width, contacts × orders).

    A sample's taps are the contacts of the samples before it, the taps of its neighbours too: each distinct
    contact set's basis values are made once (n + K sets, not n (K + 1): a 40 ms lag has 40 taps at 200 Hz), as
    a sparse row on the absolute knots, and the taps' sums are one sparse product, L B with L[i, set] the
    weight of that set in sample i's taps. Summing the taps' rows one by one (or binning every tap's values)
    cost 0.6–0.8 s per 2000 samples with 43 taps; this, a tenth."""
    n, m = contacts.shape[:2]
    ko = N_CONTACTS * N_ORDERS
    if index is None:
        sets, index = np.unique(contacts.reshape(n * m, N_CONTACTS), axis=0, return_inverse=True)
    else:
        used, index = np.unique(index, return_inverse=True)
        sets = np.empty((len(used), N_CONTACTS))
        sets[index.ravel()] = contacts.reshape(n * m, N_CONTACTS)
    index = index.reshape(n, m)
    n_u = len(sets)
    cols, vals = [], []
    for k in range(N_CONTACTS):
        for o in range(N_ORDERS):
            i0, v = basis.local(sets[:, k], o)
            cols.append((i0[:, None] + np.arange(basis.width)) * ko + k * N_ORDERS + o)
            vals.append(v)
    cols = np.concatenate(cols, axis=1)
    vals = np.concatenate(vals, axis=1)
    first = int(cols.min())
    B_sets = sps.csr_matrix((vals.ravel(), (np.repeat(np.arange(n_u), cols.shape[1]), (cols - first).ravel())),
                            shape=(n_u, int(cols.max()) - first + 1))
    L = sps.csr_matrix((np.broadcast_to(taps, (n, m)).ravel(), (np.repeat(np.arange(n), m), index.ravel())),
                       shape=(n, n_u))
    P = (L @ B_sets).tocoo()
    col = P.col + first
    knot = col // ko - lo[P.row]
    if P.nnz and (knot.min() < 0 or knot.max() >= width):
        raise ValueError("internal: a lagged contact's basis functions leave its sample's window")
    B = np.zeros((n, width, ko))
    B[P.row, knot, col % ko] = P.data
    return B


def irregularity_jacobian(basis: CardinalBasis, contacts: np.ndarray, lo: np.ndarray, width: int,
                          HG: np.ndarray, taps: np.ndarray | None = None,
                          index: np.ndarray | None = None) -> np.ndarray:
    """Sensitivities to the coefficients of each sample's window: (n, rows, width, 4) from (n, rows, 60) jets.

    Per sample, the basis values (and their derivatives) of every contact and order are laid in one
    (width, contacts × orders) matrix B on the window, so the sensitivities are B times the jets' (contacts
    × orders, rows × 4) in one batched product. With ``taps`` h (K + 1,), ``contacts`` is (n, K + 1, 5), the
    contacts at K + 1 instants, and B is Σ_k h_k B(contacts_k) (a lagged reading's: :func:`sample_blocks`);
    ``index`` (n, K + 1), if given, numbers the distinct contact sets among them (equal numbers, equal sets: a
    sample's taps are the samples before it), found by value otherwise."""
    n, rows = HG.shape[0], HG.shape[1]
    if taps is None:
        B = _basis_matrix(basis, contacts, lo, width)
    else:
        B = _lagged_basis_matrix(basis, contacts, lo, width, taps, index)
    ko = N_CONTACTS * N_ORDERS
    # (n, rows, contacts, orders, 4) -> (n, contacts × orders, rows × 4)
    G = HG.reshape(n, rows, ko, N_CHANNELS).transpose(0, 2, 1, 3).reshape(n, ko, rows * N_CHANNELS)
    return np.matmul(B, G).reshape(n, width, rows, N_CHANNELS).transpose(0, 2, 1, 3)


def sample_blocks(layout: Layout, lin: Sensitivities, residual: np.ndarray, weights: np.ndarray,
                  border_H: np.ndarray, border_F: np.ndarray, dt: float, sigma_acc: float,
                  extra_cols: np.ndarray | None = None, extra_H: np.ndarray | None = None,
                  first: int = 0, dynamics: GroupDynamics | None = None,
                  lag: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> Blocks:
    """One block per sample k on (z_k, z_k+1; the coefficients under the vehicle then; the border unknowns).

    ``weights`` (n, 8) are each sample's and channel's 1/σ (zero for a missing sample, less than 1/σ where the
    robust loss down-weights it); ``border_H`` (n, 8, n_border) and ``border_F`` (n, n_border) the sensors' and
    the slip acceleration's sensitivities to the border unknowns (sensor parameters, the encoder's scale and
    offset). ``extra_cols`` (n, e) are band unknowns each sample's sensors also see, with sensitivities
    ``extra_H`` (n, 8, e) (the drifting biases' step at the sample's time).

    Rows: the 8 weighted sensor residuals on z_k = (δyS_k, δẏS_k), and the slip dynamics over the interval
    to k + 1 discretized exactly: z_k+1 = E_k z_k + Γ_k u_k, E_k = exp(A_k dt) with A = [[0, 1], F_z] and
    u_k = F_p δc averaged over the interval (Γ_k = ∫ exp(A τ) dτ [0, 1]ᵀ). The slip is stiff (its friction
    relaxes in a few ms, less than a sample), so finite differences of yS would misstate ẏS and with it the
    yaw rate; the exponential is exact for the linearized dynamics. The rows are weighted by an unmodelled
    acceleration ``sigma_acc`` over a step. The last sample's block holds (z_n−2, z_n−1) and no dynamics.
    The samples are the run's ``first`` … ``first + n − 1`` (a section of it: their slip states' ids).

    ``dynamics``: blocks may stand for groups of consecutive samples at rest (:mod:`.rest`), with the
    groups' weighted-mean sensor rows passed as ``residual`` and ``weights`` and their slip dynamics
    (:func:`group_dynamics`): a group's sensor rows see its mean slip, its dynamics rows reach the next block
    over all the intervals in between, and the block's ten rows are whitened together by the Cholesky factor
    of their covariance (the process noise inside the group moves both its mean slip and the next state).
    ``first`` then counts nodes (blocks), not samples.

    ``lag``: (contacts (n, K + 1, 5), taps h (K + 1,), samples (n, K + 1)), the contacts of each sample and
    of the K samples before it, the taps of the inclinometer's first-order lag (:func:`.sensor_model.lag_taps`)
    and which samples those are (equal contacts: :func:`irregularity_jacobian`'s ``index``). The
    inclinometer reads Σ_k h_k of what the motion gave k samples earlier, so its row on the coefficients is
    Σ_k h_k H_G B(contacts_k): the basis taken where the contacts were, with the sensitivity H_G of the sample
    itself (the vehicle's response changes over metres, the lag spans centimetres). The window then reaches
    back to the taps' contacts. Its slip columns stay the sample's own.
    """
    n = len(residual)
    basis = layout.basis
    lo, w0 = coefficient_window(basis, lin.contacts if lag is None else lag[0].reshape(n, -1))
    nxt = np.minimum(np.arange(n) + 1, n - 1)
    lo_b = np.minimum(lo, lo[nxt])
    width = w0 + int(np.abs(lo[nxt] - lo).max())
    nb = layout.n_bias
    ncoef = width * N_CHANNELS
    ne = 0 if extra_cols is None else extra_cols.shape[1]
    J = np.zeros((n, N_Y + 2, 4 + ncoef + ne + nb))
    r = np.zeros((n, N_Y + 2))
    # sensors on z_k: local columns 0, 1 (2, 3 in the last block, which is (z_n−2, z_n−1))
    last = np.arange(n) == n - 1
    Jc = J[:, :, 4:4 + ncoef].reshape(n, N_Y + 2, width, N_CHANNELS)
    J[~last, :N_Y, 0:2] = lin.Hz[~last]
    J[last, :N_Y, 2:4] = lin.Hz[last]
    rows = np.concatenate([lin.HG, lin.FG[:, None, :]], axis=1)
    Jp = irregularity_jacobian(basis, lin.contacts, lo, w0, rows)          # (n, 9, w0, 4)
    if lag is not None:
        Jp[:, INCLINOMETER_ROW] = irregularity_jacobian(basis, lag[0], lo, w0, rows[:, [INCLINOMETER_ROW]],
                                                        taps=lag[1], index=lag[2])[:, 0]
    Jp_sensor = Jp[:, :N_Y]
    grouped = np.zeros(0, dtype=np.int64) if dynamics is None else dynamics.grouped
    if grouped.size:
        # a group's sensors see its mean slip M z + μ u: its z columns through M, and u's through H_z μ
        J[grouped[~last[grouped]], :N_Y, 0:2] = np.matmul(lin.Hz, dynamics.M)[grouped[~last[grouped]]]
        J[grouped[last[grouped]], :N_Y, 2:4] = np.matmul(lin.Hz, dynamics.M)[grouped[last[grouped]]]
        hm = np.einsum("nrz,nz->nr", lin.Hz[grouped], dynamics.mu[grouped])             # (k, 8)
        Jp_sensor = Jp_sensor.copy()
        Jp_sensor[grouped] += hm[:, :, None, None] * Jp[grouped, N_Y][:, None]
        border_H = border_H.copy()
        border_H[grouped] += hm[:, :, None] * border_F[grouped][:, None, :]
    shift = lo - lo_b
    shift[last] = lo[last] - lo_b[np.maximum(n - 2, 0)] if n > 1 else 0
    for sh in np.unique(shift):
        sel = shift == sh
        Jc[sel, :N_Y, sh:sh + w0] = Jp_sensor[sel]
    J[:, :N_Y, 4 + ncoef + ne:] = border_H
    if ne:
        J[:, :N_Y, 4 + ncoef:4 + ncoef + ne] = extra_H
    J[:, :N_Y] *= weights[:, :, None]
    r[:, :N_Y] = residual * weights
    # dynamics over each interval k -> k + 1 (not in the last block)
    k = np.arange(n - 1)
    w = process_weights(dt, sigma_acc)
    if dynamics is None:
        P, G = slip_transition(lin.Fz, dt)
        g = g2 = 0.5 * G
    else:
        P, g, g2 = dynamics.P, dynamics.g, dynamics.g2
    Jd = J[k, N_Y:]                                   # copies; written back below
    Jd[:, :, 0:2] = P
    Jd[:, :, 2:4] = -np.eye(2)[None]
    Jdc = Jd[:, :, 4:4 + ncoef].reshape(n - 1, 2, width, N_CHANNELS)
    for part, gain in ((k, g), (k + 1, g2)):
        sh_part = lo[part] - lo_b[k]
        for sh in np.unique(sh_part):
            sel = sh_part == sh
            Jdc[sel, :, sh:sh + w0] += gain[sel][:, :, None, None] * Jp[part[sel], N_Y][:, None]
    Jd[:, :, 4 + ncoef + ne:] = (g[:, :, None] * border_F[k][:, None, :]
                                 + g2[:, :, None] * border_F[k + 1][:, None, :])
    Jd *= w[None, :, None]
    J[k, N_Y:] = Jd
    if grouped.size:
        _whiten_groups(J, r, grouped, lin.Hz, weights, dynamics, w, n)
    z_first = first + np.where(last, np.maximum(np.arange(n) - 1, 0), np.arange(n))
    win = lo_b[:, None] + np.arange(width)[None, :]
    if n > 1:
        win[last] = lo_b[n - 2] + np.arange(width)
    coeff_cols = layout.coeff_id(win[:, :, None], np.arange(N_CHANNELS)).reshape(n, -1)
    zc = np.column_stack([2 * z_first, 2 * z_first + 1, 2 * z_first + 2, 2 * z_first + 3])
    parts = [zc, coeff_cols] + ([extra_cols] if ne else [])
    cols = np.concatenate(parts + [np.broadcast_to(layout.n_A + np.arange(nb), (n, nb))], axis=1)
    return Blocks(J=J, r=r, cols=cols)


@dataclass
class GroupDynamics:
    """The slip dynamics of blocks that stand for groups of consecutive samples at rest (:mod:`.rest`), from
    :func:`group_dynamics`. A group's slip state is at its first sample; its sensor rows see the group's
    mean slip M z + μ u + η̄, and the next block's state is P z + g u + g′ u′ + η (u, u′ the slip
    accelerations' inputs F_p δc + F_θ δθ of the two blocks). η̄ and η are the process noise of the intervals
    in between, with covariances ``mean_cov``, ``step_cov`` and ``cross`` = Cov(η̄, η). A single sample is
    the case M = I, μ = 0, η̄ = 0 and one interval."""

    count: np.ndarray       # (m,) samples per block
    M: np.ndarray           # (m, 2, 2)
    mu: np.ndarray          # (m, 2)
    P: np.ndarray           # (m − 1, 2, 2)
    g: np.ndarray           # (m − 1, 2)
    g2: np.ndarray          # (m − 1, 2)
    mean_cov: np.ndarray    # (m, 2, 2)
    step_cov: np.ndarray    # (m − 1, 2, 2)
    cross: np.ndarray       # (m − 1, 2, 2)

    @property
    def grouped(self) -> np.ndarray:
        """Indices of the blocks that stand for more than one sample."""
        return np.flatnonzero(self.count > 1)


def process_weights(dt: float, sigma_acc: float) -> np.ndarray:
    """The slip dynamics rows' weights over one interval: an unmodelled acceleration ``sigma_acc`` held over
    ``dt`` moves yS by σ dt²/2 and ẏS by σ dt."""
    return np.array([1.0 / (0.5 * sigma_acc * dt**2), 1.0 / (sigma_acc * dt)])


def group_dynamics(Fz: np.ndarray, count: np.ndarray, dt: float, sigma_acc: float) -> GroupDynamics:
    """:class:`GroupDynamics` of blocks of ``count`` samples whose slip sensitivities are ``Fz`` (m, 2).

    Inside a group the G − 1 intervals hold the group's own F_z and u (E, Γ of :func:`slip_transition`),
    each with the process noise of one interval (covariance Q = diag(1/w²), :func:`process_weights`):
    z_j = Aⱼ z + bⱼ u + ξⱼ, Aⱼ = Eʲ, bⱼ = Σ_i<j Eⁱ Γ, ξⱼ₊₁ = E ξⱼ + εⱼ. The mean over the group is
    M = Σ Aⱼ / G, μ = Σ bⱼ / G and η̄ = Σ ξⱼ / G; the interval from the last sample to the next block is
    :func:`sample_blocks`' (E_k, Γ_k from both blocks' F_z), so P = E_k A_G−1, g = E_k b_G−1 + Γ_k / 2,
    g′ = Γ_k / 2 and η = E_k ξ_G−1 + ε. The covariances of (ξ, Σ ξ) follow from their joint recursion."""
    count = np.asarray(count, dtype=np.int64)
    m = len(count)
    w = process_weights(dt, sigma_acc)
    Q = np.diag(1.0 / w**2)
    E, G = slip_transition(Fz, dt)
    M = np.broadcast_to(np.eye(2), (m, 2, 2)).copy()
    mu = np.zeros((m, 2))
    A_last = M.copy()
    b_last = np.zeros((m, 2))
    mean_cov = np.zeros((m, 2, 2))
    xi_cov = np.zeros((m, 2, 2))
    sum_xi = np.zeros((m, 2, 2))            # Cov(Σ ξ / G, ξ_G−1)
    grouped = np.flatnonzero(count > 1)
    if grouped.size:
        # groups of equal F_z and size (a settled standstill's) have equal dynamics: each kind once
        _, first, kind = np.unique(np.column_stack([Fz[grouped], count[grouped]]), axis=0, return_index=True,
                                   return_inverse=True)
        kind = kind.ravel()
        idx = grouped[first]
        Ein, Gin = slip_transition(np.repeat(Fz[idx], 2, axis=0), dt)
        Ein, Gin = Ein[0::2], Gin[0::2]
        k, c = len(idx), count[idx]
        A = np.broadcast_to(np.eye(2), (k, 2, 2)).copy()
        b = np.zeros((k, 2))
        sA, sb = A.copy(), b.copy()
        # the joint covariance of (ξ_j, Σ_l≤j ξ_l): T = [[E, 0], [E, I]], noise [I; I] ε
        T = np.zeros((k, 4, 4))
        T[:, :2, :2] = T[:, 2:, :2] = Ein
        T[:, 2:, 2:] = np.eye(2)
        BQB = np.tile(Q, (2, 2))
        Pi = np.zeros((k, 4, 4))
        for j in range(int(c.max()) - 1):
            on = (j < c - 1)
            A_new = np.matmul(Ein, A)
            b_new = np.einsum("kab,kb->ka", Ein, b) + Gin
            Pi_new = np.matmul(np.matmul(T, Pi), T.transpose(0, 2, 1)) + BQB
            A = np.where(on[:, None, None], A_new, A)
            b = np.where(on[:, None], b_new, b)
            Pi = np.where(on[:, None, None], Pi_new, Pi)
            sA += on[:, None, None] * A
            sb += on[:, None] * b
        cf = c.astype(float)
        M[grouped], mu[grouped] = (sA / cf[:, None, None])[kind], (sb / cf[:, None])[kind]
        A_last[grouped], b_last[grouped] = A[kind], b[kind]
        mean_cov[grouped] = (Pi[:, 2:, 2:] / cf[:, None, None] ** 2)[kind]
        xi_cov[grouped] = Pi[:, :2, :2][kind]
        sum_xi[grouped] = (Pi[:, 2:, :2] / cf[:, None, None])[kind]
    Ek = E
    P = np.matmul(Ek, A_last[:-1])
    g = np.einsum("kab,kb->ka", Ek, b_last[:-1]) + 0.5 * G
    step_cov = np.matmul(np.matmul(Ek, xi_cov[:-1]), Ek.transpose(0, 2, 1)) + Q
    cross = np.matmul(sum_xi[:-1], Ek.transpose(0, 2, 1))
    return GroupDynamics(count=count, M=M, mu=mu, P=P, g=g, g2=0.5 * G, mean_cov=mean_cov, step_cov=step_cov,
                         cross=cross)


def group_sensor_factor(Hz: np.ndarray, weights: np.ndarray, dyn: GroupDynamics) -> np.ndarray:
    """(len(dyn.grouped), 8, 8) the lower Cholesky factor of each group's weighted sensor rows' covariance,
    I + H η̄ Hᵀ with H = weights × H_z: the group's mean slip moves with the process noise inside it. A
    group's weighted residual is this factor times its whitened rows' (:func:`sample_blocks`)."""
    idx = dyn.grouped
    Hw = weights[idx][:, :, None] * Hz[idx]
    cov = np.eye(N_Y)[None] + np.matmul(np.matmul(Hw, dyn.mean_cov[idx]), Hw.transpose(0, 2, 1))
    return np.linalg.cholesky(cov)


def slip_transition(Fz: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization of δż = A δz + [0, 1]ᵀ u over each interval, A = [[0, 1], F_z] averaged over its
    two samples: E (n − 1, 2, 2) = exp(A dt) and Γ (n − 1, 2) = ∫₀^dt exp(A τ) dτ [0, 1]ᵀ (u held constant),
    from one 3×3 matrix exponential per interval (:func:`batch_expm`)."""
    M = np.zeros((len(Fz) - 1, 3, 3))
    M[:, 0, 1] = 1.0
    M[:, 1, :2] = 0.5 * (Fz[:-1] + Fz[1:])
    M[:, 1, 2] = 1.0
    X = batch_expm(M * dt)
    return X[:, :2, :2], X[:, :2, 2]


def batch_expm(A: np.ndarray) -> np.ndarray:
    """exp of each of the small matrices ``A`` (n, k, k): Taylor to degree 16 on A / 2ˢ, ‖A / 2ˢ‖₁ ≤ 1/2 (the
    remainder below 1e-19 of the unit), squared back s times, s the largest any matrix needs. scipy's ``expm``
    of a stack does the same per matrix in Python (1.2 s of a 40 m run's 23 s, for 3×3 matrices)."""
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return A.copy()
    norm = float(np.abs(A).sum(axis=-2).max())
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = A / 2.0 ** s
    eye = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    out = eye + X
    term = X
    for k in range(2, 17):
        term = np.matmul(term, X) / k
        out = out + term
    for _ in range(s):
        out = np.matmul(out, out)
    return out


def value_blocks(layout: Layout, s: np.ndarray, current: np.ndarray, sigma: float) -> Blocks:
    """Pins of the irregularities' values at arc lengths ``s`` to zero, σ ``sigma`` (one block per point)."""
    basis = layout.basis
    i0, vals = basis.local(s)
    n = len(s)
    J = np.zeros((n, N_CHANNELS, basis.width, N_CHANNELS))
    for c in range(N_CHANNELS):
        J[:, c, :, c] = vals / sigma
    idx = i0[:, None] + np.arange(basis.width)
    cols = layout.coeff_id(idx[:, :, None], np.arange(N_CHANNELS)).reshape(n, -1)
    r = -basis.evaluate(current, s) / sigma
    return Blocks(J=J.reshape(n, N_CHANNELS, -1), r=r, cols=cols)


class BorderRows:
    """What the normal equations' accumulators (:class:`NormalEquations`, :class:`.frontal.FrontalEquations`)
    share: priors and residual rows on the border unknowns alone, into ``corner`` and the border's part of ``g``."""

    layout: Layout
    corner: np.ndarray
    g: np.ndarray

    def add_corner_prior(self, precision: np.ndarray, current: np.ndarray) -> None:
        """A Gaussian prior on the border unknowns (diagonal ``precision``) at current values."""
        self.corner += np.diag(precision)
        self.g[self.layout.n_A:] -= precision * current

    def add_corner_rows(self, J: np.ndarray, r: np.ndarray) -> None:
        """Residual rows on the border unknowns alone: r − J δ (J (rows, n_border), whitened)."""
        self.corner += J.T @ J
        self.g[self.layout.n_A:] += J.T @ r


class NormalEquations(BorderRows):
    """Accumulates JᵀJ and Jᵀr of residual blocks into a banded matrix with a dense border."""

    def __init__(self, layout: Layout, bandwidth: int):
        self.layout = layout
        self.bw = bandwidth
        nA, nb = layout.n_A, layout.n_bias
        self.band = np.zeros((bandwidth + 1) * nA)
        self.border = np.zeros(nA * nb)
        self.corner = np.zeros((nb, nb))
        self.g = np.zeros(nA + nb)

    def copy(self) -> NormalEquations:
        """An independent copy (the accumulated arrays copied)."""
        out = NormalEquations.__new__(NormalEquations)
        out.layout, out.bw = self.layout, self.bw
        out.band, out.border, out.corner, out.g = (a.copy() for a in (self.band, self.border, self.corner, self.g))
        return out

    @staticmethod
    def bandwidth(layout: Layout, blocks: list[Blocks]) -> int:
        """The band the blocks need (largest position spread of a block's band unknowns)."""
        bw = 0
        for b in blocks:
            pos = layout.position[b.cols]
            pos = np.where(b.cols < layout.n_A, pos, -1)
            hi = pos.max(axis=1)
            lo = np.where(pos >= 0, pos, np.iinfo(np.int64).max).min(axis=1)
            bw = max(bw, int((hi - lo).max()))
        return bw

    def add(self, blocks: Blocks, chunk: int = 1500) -> None:
        """Add the blocks' JᵀJ and Jᵀr (chunked, so memory stays bounded).

        A block's unknowns must be distinct; its border unknowns (biases) come last in ``cols``.
        """
        lay = self.layout
        nA, nb = lay.n_A, lay.n_bias
        n_band = int((blocks.cols[0] < nA).sum())
        if np.any(blocks.cols[:, :n_band] >= nA) or np.any(blocks.cols[:, n_band:] < nA):
            raise ValueError("internal: a block's border unknowns must come last")
        ia, ib = np.triu_indices(n_band)
        for i in range(0, len(blocks.r), chunk):
            J, r, cols = blocks.J[i:i + chunk], blocks.r[i:i + chunk], blocks.cols[i:i + chunk]
            pos = lay.position[cols]
            self.g += np.bincount(pos.ravel(), np.einsum("nrc,nr->nc", J, r).ravel(), minlength=nA + nb)
            JA, JB = J[:, :, :n_band], J[:, :, n_band:]
            JAt = JA.transpose(0, 2, 1)
            P = np.matmul(JAt, JA)[:, ia, ib]                  # batched BLAS: ~2x einsum's loop
            pa, pb = pos[:, ia], pos[:, ib]
            hi, lo = np.maximum(pa, pb), np.minimum(pa, pb)
            self._add_band((lo * (self.bw + 1) + (hi - lo)).ravel(), P.ravel())
            if n_band < J.shape[2]:
                X = np.matmul(JAt, JB)                                      # (n, n_band, n_border)
                idx = pos[:, :n_band, None] * nb + (pos[:, None, n_band:] - nA)
                self.border += np.bincount(idx.ravel(), X.ravel(), minlength=self.border.size)
                self.corner += np.einsum("nra,nrb->ab", JB, JB)

    def _add_band(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Accumulate into the band, stored column by column (entry (lo + d, lo) at lo (bw + 1) + d), so that
        a chunk of samples along the track touches one short stretch of it."""
        if not idx.size:
            return
        if idx.max() >= self.band.size or idx.min() < 0:
            raise ValueError("internal: an entry outside the band")
        start = int(idx.min())
        acc = np.bincount(idx - start, values)
        self.band[start:start + len(acc)] += acc

    def add_precision(self, ids: np.ndarray, Q, current: np.ndarray) -> None:
        """A Gaussian prior ½ (x + δ)ᵀ Q (x + δ) on unknowns ``ids`` (band only; Q sparse) at values ``current``."""
        lay = self.layout
        pos = lay.position[ids]
        Qc = Q.tocoo()
        pi, pj, v = pos[Qc.row], pos[Qc.col], Qc.data
        m = pi >= pj
        self._add_band(pj[m] * (self.bw + 1) + (pi[m] - pj[m]), v[m])
        self.g -= np.bincount(pos, Q @ current, minlength=len(self.g))

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        nA, nb = self.layout.n_A, self.layout.n_bias
        # column-major storage: its transpose is LAPACK's (bw + 1, n) lower band, already in Fortran order
        return (self.band.reshape(nA, self.bw + 1).T, self.border.reshape(nA, nb), self.corner,
                self.g[:nA], self.g[nA:])
