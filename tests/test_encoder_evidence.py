"""The "auto" tests' odds: the encoder's of a true reading
(:func:`auscultador.identification.posterior.log_bayes_factor_nested`) and the logger delay's of none. Savage–Dickey's
ratio from the posterior equals the evidence ratio computed from the data directly (for the delay under a
half-normal prior, by quadrature), and the encoder's decision separates a worn wheel that a 3 σ test took for true
from a true one read as well."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from auscultador.identification import sensor_model as sm
from auscultador.identification.estimator import Identifier
from auscultador.identification.posterior import log_bayes_factor_nested


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_savage_dickey_equals_the_evidence_ratio_of_a_linear_gaussian_model(seed):
    # d = H θ + e, e ~ N(0, R); H1: θ ~ N(θ0, P); H0: θ = θ0
    rng = np.random.default_rng(seed)
    n, k = 30, 2
    H = rng.normal(size=(n, k))
    R = np.diag(rng.uniform(0.5, 2.0, n))
    A = rng.normal(size=(k, k))
    P = A @ A.T + 0.5 * np.eye(k)
    theta0 = np.array([1.0, 0.0])
    theta = theta0 + rng.multivariate_normal(np.zeros(k), 0.3 * P)
    d = H @ theta + rng.multivariate_normal(np.zeros(n), R)
    direct = (multivariate_normal(H @ theta0, R).logpdf(d)
              - multivariate_normal(H @ theta0, H @ P @ H.T + R).logpdf(d))
    Rinv = np.linalg.inv(R)
    post = np.linalg.inv(np.linalg.inv(P) + H.T @ Rinv @ H)
    mean = theta0 + post @ H.T @ Rinv @ (d - H @ theta0)
    assert log_bayes_factor_nested(mean - theta0, post, P) == pytest.approx(direct, abs=1e-9)


def _odds(miss, sigma, prior=(0.01, 0.05), odds=1.0, floor=(0.0, 0.0)):
    s = np.zeros(sm.N_PARAMETERS)
    s[[sm.I_ENC_SCALE, sm.I_ENC_OFFSET]] = prior
    ident = SimpleNamespace(options=SimpleNamespace(encoder_true_odds=odds), sensor_prior=SimpleNamespace(sigma=s))
    return Identifier._encoder_evidence(ident, np.asarray(miss), np.diag(np.square(sigma)), np.asarray(floor))


def test_the_odds_free_a_worn_wheel_the_z_test_held_and_keep_a_true_one():
    # a world run at 1.5 m/s, every imperfection: a wheel 0.4 % large read 1.0029 ± 0.0011, start error
    # −2.1 ± 2.0 cm (z 2.6, 1.1: within 3 σ, so held at 1 by the z-scores alone)
    assert _odds([0.0029, -0.0213], [0.00113, 0.0201]) < 0
    # a true encoder read as well, at the largest z-scores the world runs showed on a true one (1.5, 1.4)
    assert _odds([1.5 * 0.00113, 1.4 * 0.0201], [0.00113, 0.0201]) > 0
    # the prior odds shift the decision by their logarithm; None leaves the z-scores alone to decide
    assert _odds([0.0029, -0.0213], [0.00113, 0.0201], odds=10.0) == pytest.approx(
        _odds([0.0029, -0.0213], [0.00113, 0.0201]) + np.log(10.0))
    assert _odds([0.0029, -0.0213], [0.00113, 0.0201], odds=None) == np.inf
    # the same z-scores from sharper data are more evidence for a true reading (the prior's spread pays more)
    assert _odds([2.0 * 1e-4, 0.0], [1e-4, 0.002]) > _odds([2.0 * 1e-3, 0.0], [1e-3, 0.02])
    # the test's floor widens the posterior like the data's σ does
    assert _odds([0.0029, -0.0213], [1e-4, 0.0201], floor=(0.00112, 0.0)) == pytest.approx(
        _odds([0.0029, -0.0213], [np.hypot(1e-4, 0.00112), 0.0201]))


@pytest.mark.parametrize("d", [-1.5, 0.3, 2.0, 4.0])
def test_the_delays_odds_are_the_evidence_ratio_under_a_half_normal_prior(d):
    # one reading d = h τ + e, e ~ N(0, r²); H1: τ half-normal of σ P (a filter never advances); H0: τ = 0
    from scipy.integrate import quad
    from scipy.stats import norm

    h, r, P = 1.7, 0.9, 2.5
    h1 = quad(lambda tau: norm.pdf(d, h * tau, r) * 2.0 * norm.pdf(tau, 0.0, P), 0.0, np.inf)[0]
    direct = np.log(norm.pdf(d, 0.0, r) / h1)
    # the Gaussian posterior under the two-sided prior, as the estimator has it
    s2 = 1.0 / (1.0 / P**2 + h**2 / r**2)
    m = s2 * h * d / r**2
    prior = np.zeros(sm.N_PARAMETERS)
    prior[sm.I_IMU_LAG] = P
    ident = SimpleNamespace(options=SimpleNamespace(delay_none_odds=1.0), sensor_prior=SimpleNamespace(sigma=prior))
    got = Identifier._delay_evidence(ident, m / np.sqrt(s2), np.sqrt(s2))
    assert got == pytest.approx(direct, abs=1e-7)
