"""The noise spectrum behind σ (identification/coloured.py): the white + Gauss–Markov fit against a known
spectrum seen through a known retention, and the sandwich σ on a small linear problem whose noise is white or
coloured (one channel's noise absorbed by the fit, its spectrum lent by the others)."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.signal import lfilter

from auscultador.identification import coloured
from auscultador.identification.linearization import N_CHANNELS, N_Y

DT = 0.01


def _gm(rng, n, var, tau, dt=DT):
    """A stationary first-order Gauss–Markov record of variance ``var`` (AR(1), started in its stationary law)."""
    a = np.exp(-dt / tau)
    e = rng.standard_normal(n) * np.sqrt(var * (1 - a * a))
    e[0] = rng.standard_normal() * np.sqrt(var)
    return lfilter([1.0], [1.0, -a], e)


def test_gm_shape_is_the_ar1_spectrum_of_unit_variance():
    f = np.fft.rfftfreq(4096, DT)
    g = coloured.gm_shape(f, 0.3, DT)
    # the two-sided spectrum of unit variance averages to 1 over the band
    assert np.mean(np.concatenate([g, g[1:-1]])) == pytest.approx(1.0, rel=1e-3)
    assert g[0] == pytest.approx((1 + np.exp(-DT / 0.3)) / (1 - np.exp(-DT / 0.3)))


def test_fit_recovers_white_and_gauss_markov_through_a_known_retention():
    """A residual = (white 1.0 + Gauss–Markov of variance 0.3, τ 0.25 s) thinned by a known R(f) that falls to
    1 % at low frequency: the fit on the bins where R ≥ 0.5 gives back the three numbers."""
    rng = np.random.default_rng(3)
    n, nperseg = 24000, 800
    noise = rng.standard_normal(n) + _gm(rng, n, 0.3, 0.25)
    m = 2 * n
    fk = np.fft.rfftfreq(m, DT)
    retention = lambda f: 0.01 + 0.99 * (f / 0.8) ** 4 / (1 + (f / 0.8) ** 4)  # noqa: E731
    spec = np.fft.rfft(np.concatenate([noise, np.zeros(n)]))
    residual = np.fft.irfft(spec * np.sqrt(retention(fk)), n=m)[:n]
    f, p = coloured._psd(residual[:, None], DT, nperseg)
    R = retention(f)
    use = (f > 0) & (f <= 25.0) & (R >= coloured.MIN_RETAINED)
    k = 2 * n // nperseg - 1
    fit = coloured.fit_white_gm(f[use], p[use, 0] / R[use], DT, dof=2 * k / 1.056)
    assert fit["white"] == pytest.approx(1.0, rel=0.08)
    assert fit["gm_var"] == pytest.approx(0.3, rel=0.3)
    assert fit["tau"] == pytest.approx(0.25, rel=0.3)
    assert fit["lr"] > coloured.GM_SIGNIFICANCE
    # white alone: no Gauss–Markov part
    f, p = coloured._psd(rng.standard_normal((n, 1)), DT, nperseg)
    white = coloured.fit_white_gm(f[1:-1], p[1:-1, 0], DT, dof=2 * k / 1.056)
    assert white["gm_var"] == 0.0 and white["white"] == pytest.approx(1.0, rel=0.05)


class _Toy:
    """A linear problem y = J x + ε with one coefficient per sample and irregularity (x ~ N(0, I)): channel 0
    sees alignment strongly (its noise is absorbed by the fit), channels 1–7 weakly (their residual is their
    noise). H = JᵀJ + I is block-diagonal per sample, so H⁻¹ is exact."""

    def __init__(self, n: int):
        self.n = n
        gain = np.full((N_Y, N_CHANNELS), 0.15)
        gain[0, 0] = 6.0
        self.gain = gain
        cols = 4 * np.arange(n)[:, None] + np.arange(N_CHANNELS)[None, :]
        self.blocks = SimpleNamespace(J=np.broadcast_to(gain, (n, N_Y, N_CHANNELS)).copy(), cols=cols)
        n_A = N_CHANNELS * n
        self.layout = SimpleNamespace(n_A=n_A, n_bias=0, position=np.arange(n_A), order=np.arange(n_A), n_t=0,
                                      extra0=n_A, basis=SimpleNamespace(n=n))
        self.h_inv = np.linalg.inv(gain.T @ gain + np.eye(N_CHANNELS))
        self.system = SimpleNamespace(solve=self._solve)

    def _solve(self, g, h):
        x = (self.h_inv @ g.reshape(self.n, N_CHANNELS, -1)).reshape(g.shape)
        return x, np.zeros((0,) + g.shape[1:])

    def residual(self, rng, noise):
        x = rng.standard_normal((self.n, N_CHANNELS))
        y = x @ self.gain.T + noise
        x_hat = (self.h_inv @ (self.gain.T @ y.T)).T
        return y - x_hat @ self.gain.T

    def extra_sigma(self, spectrum, rng):
        out = coloured.extra_sigma(self.system, self.layout, self.blocks, spectrum, np.ones((self.n, N_Y), bool),
                                   DT, lambda c: c, {}, None, rng, draws=40)
        return None if out is None else np.sqrt(np.mean(out[0] ** 2, axis=0))


@pytest.fixture(scope="module")
def toy():
    return _Toy(6000)


def test_sigma_widens_with_coloured_noise_and_not_with_white(toy):
    rng = np.random.default_rng(11)
    mask = np.ones((toy.n, N_Y), bool)
    white = toy.residual(rng, rng.standard_normal((toy.n, N_Y)))
    sp = coloured.noise_excess(toy.system, toy.layout, toy.blocks, white, mask, DT, rng)
    assert not any(ft["gm_var"] > 0 for ft in sp["fits"])
    add = toy.extra_sigma(sp, rng)
    assert add is None or np.all(add < 0.1 * np.sqrt(np.diag(toy.h_inv)))
    # every channel: white + a Gauss–Markov part of 0.5 × its σ over 0.3 s
    noise = rng.standard_normal((toy.n, N_Y)) + np.stack([_gm(rng, toy.n, 0.25, 0.3) for _ in range(N_Y)], axis=1)
    sp = coloured.noise_excess(toy.system, toy.layout, toy.blocks, toy.residual(rng, noise), mask, DT, rng)
    fits = sp["fits"]
    assert not fits[0]["own"] and fits[0]["pooled"]            # channel 0's noise is absorbed: lent to it
    assert all(ft["own"] for ft in fits[1:])
    assert fits[0]["gm_var"] == pytest.approx(0.25, rel=0.3) and fits[0]["tau"] == pytest.approx(0.3, rel=0.3)
    add = toy.extra_sigma(sp, rng)
    # against the σ the true spectrum adds
    true = {"f": sp["f"], "S": np.stack([coloured.white_gm_spectrum(sp["f"], 1.0, 0.25, 0.3, DT)] * N_Y)}
    add_true = toy.extra_sigma(true, rng)
    # alignment: the true spectrum adds 0.48 σ (σ 11 % wider; 0.477-0.492 σ over six seeds of 40 draws)
    assert add[0] > 0.4 * np.sqrt(toy.h_inv[0, 0])
    np.testing.assert_allclose(add, add_true, rtol=0.25)


class _ToyBias(_Toy):
    """The toy with one border unknown: a constant bias on channel 1 (prior σ 1), H solved by sparse LU."""

    def __init__(self, n: int):
        super().__init__(n)
        import scipy.sparse as sps
        from scipy.sparse.linalg import splu

        n_A = self.layout.n_A
        self.layout.n_bias = 1
        self.layout.position = np.arange(n_A + 1)
        J = np.zeros((n, N_Y, N_CHANNELS + 1))
        J[:, :, :N_CHANNELS] = self.gain
        J[:, 1, N_CHANNELS] = 1.0
        cols = np.concatenate([self.blocks.cols, np.full((n, 1), n_A)], axis=1)
        self.blocks = SimpleNamespace(J=J, cols=cols)
        c = J.shape[2]
        r_ids = np.broadcast_to(np.arange(n * N_Y).reshape(n, N_Y, 1), (n, N_Y, c))
        Jm = sps.csr_matrix((J.ravel(), (r_ids.ravel(), np.broadcast_to(cols[:, None, :], (n, N_Y, c)).ravel())),
                            shape=(n * N_Y, n_A + 1))
        self.lu = splu((Jm.T @ Jm + sps.identity(n_A + 1)).tocsc())
        self.system = SimpleNamespace(solve=self._solve_lu)

    def _solve_lu(self, g, h):
        x = self.lu.solve(np.concatenate([g, h]))
        return x[:self.layout.n_A], x[self.layout.n_A:]

    def residual(self, rng, noise):
        rows = coloured._Rows(self.blocks, self.layout.n_A + 1)
        x = rng.standard_normal((self.layout.n_A + 1, 1))
        y = rows.apply(x)[:, :, 0] + noise
        x_hat = self.lu.solve(rows.gather(y[:, :, None])[:, 0])
        return y - rows.apply(x_hat[:, None])[:, :, 0]


def test_border_covariance_widens_with_coloured_noise():
    """The sensor parameters' (border unknowns') covariance gains what coloured noise costs them, as the true
    spectrum would say, and nothing with white noise."""
    toy = _ToyBias(3000)
    rng = np.random.default_rng(5)
    mask = np.ones((toy.n, N_Y), bool)
    sp = coloured.noise_excess(toy.system, toy.layout, toy.blocks, toy.residual(rng, rng.standard_normal((toy.n, N_Y))),
                               mask, DT, rng)
    extra = coloured.extra_border_covariance(toy.system, toy.layout, toy.blocks, sp, mask, DT, rng)
    white_var = toy.lu.solve(np.eye(toy.layout.n_A + 1)[:, -1])[-1]
    assert extra is None or extra[0, 0] < 0.15 * white_var      # σ within 7 %: the white levels scatter
    noise = rng.standard_normal((toy.n, N_Y)) + np.stack([_gm(rng, toy.n, 0.25, 0.3) for _ in range(N_Y)], axis=1)
    sp = coloured.noise_excess(toy.system, toy.layout, toy.blocks, toy.residual(rng, noise), mask, DT, rng)
    extra = coloured.extra_border_covariance(toy.system, toy.layout, toy.blocks, sp, mask, DT, rng, draws=200)
    true = {"f": sp["f"], "S": np.stack([coloured.white_gm_spectrum(sp["f"], 1.0, 0.25, 0.3, DT)] * N_Y)}
    extra_true = coloured.extra_border_covariance(toy.system, toy.layout, toy.blocks, true, mask, DT, rng,
                                                  draws=200)
    # a constant bias sees the spectrum at f → 0: 0.25 × (1 + a)/(1 − a) ≈ 15 × white
    assert extra[0, 0] > 3.0 * white_var
    assert extra[0, 0] == pytest.approx(extra_true[0, 0], rel=0.4)


def test_draws_a_few_at_a_time_give_the_same_sigma(monkeypatch):
    """With the noise budget so small that every draw, residual and solve goes one column a pass, σ, R and the
    border's covariance are those of whole passes: the same draws in the same order."""
    toy = _ToyBias(1500)
    mask = np.ones((toy.n, N_Y), bool)
    noise = np.random.default_rng(2).standard_normal((toy.n, N_Y)) + np.stack(
        [_gm(np.random.default_rng(3 + c), toy.n, 0.25, 0.3) for c in range(N_Y)], axis=1)
    residual = toy.residual(np.random.default_rng(4), noise)

    def run():
        sp = coloured.noise_excess(toy.system, toy.layout, toy.blocks, residual, mask, DT, np.random.default_rng(6))
        cov = coloured.extra_border_covariance(toy.system, toy.layout, toy.blocks, sp, mask, DT,
                                               np.random.default_rng(7), draws=30)
        sig = coloured.extra_sigma(toy.system, toy.layout, toy.blocks, sp, mask, DT, lambda c: c, {}, None,
                                   np.random.default_rng(8), draws=12)
        return sp["R"], cov, sig[0]

    whole = run()
    monkeypatch.setattr(coloured, "NOISE_BYTES", 1)
    few = run()
    for a, b in zip(whole, few, strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-14)


def test_the_exact_border_covariance_is_what_the_draws_estimate():
    """:func:`coloured.border_covariance_exact` (the "auto" tests' σ: p solves and a circulant product) against
    2 000 draws of :func:`coloured.extra_border_covariance` on the same spectrum: within the draws' own scatter
    (their variance estimate's relative σ is √(2/2000) = 3 %)."""
    toy = _ToyBias(1500)
    mask = np.ones((toy.n, N_Y), bool)
    mask[::7, 3] = False                                   # missing samples are left out of both
    f = np.fft.rfftfreq(4096, DT)
    sp = {"f": f, "S": np.stack([coloured.white_gm_spectrum(f, 1.0, 0.25 * (1 + c % 3), 0.3, DT)
                                 for c in range(N_Y)])}
    exact = coloured.border_covariance_exact(toy.system, toy.layout, toy.blocks, sp, mask, DT, np.array([0]))
    drawn = coloured.extra_border_covariance(toy.system, toy.layout, toy.blocks, sp, mask, DT,
                                             np.random.default_rng(9), draws=2000)
    assert exact.shape == (1, 1) and exact[0, 0] > 0
    assert exact[0, 0] == pytest.approx(drawn[0, 0], rel=0.06)            # (1.4 % apart with this seed)
    # white noise adds nothing
    white = {"f": f, "S": np.ones((N_Y, len(f)))}
    assert coloured.border_covariance_exact(toy.system, toy.layout, toy.blocks, white, mask, DT, [0]) is None
