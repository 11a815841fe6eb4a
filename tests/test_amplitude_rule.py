"""The prior amplitudes' empirical-Bayes update (:func:`auscultador.identification.posterior.update_amplitudes`) on a
linear Gaussian problem small enough to solve densely: EM and MacKay's rule share the evidence's maximum as
their fixed point, and MacKay's gets there in fewer updates when the data determine only part of the
coefficients (as for gauge's short waves)."""

from types import SimpleNamespace

import numpy as np
import scipy.sparse as sps

from auscultador.identification.linearization import N_CHANNELS
from auscultador.identification.posterior import update_amplitudes

N = 120


def _problem(seed=3):
    rng = np.random.default_rng(seed)
    # a smoothness prior (second differences plus a little identity), as the irregularities' are
    D = sps.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(N - 2, N))
    Q = (D.T @ D + 0.05 * sps.identity(N)).tocsr()
    cov0 = np.linalg.inv(Q.toarray())
    true_amp = np.array([0.7, 1.5, 2.0, 3.0])
    coeffs = np.column_stack([rng.multivariate_normal(np.zeros(N), a**2 * cov0) for a in true_amp])
    # each channel sees a different share of its coefficients through noise
    seen = [rng.random(N) < f for f in (0.9, 0.6, 0.4, 0.25)]
    noise = 0.3
    y = coeffs + noise * rng.standard_normal(coeffs.shape)
    return Q, seen, noise, y


def _posterior(Q, seen, noise, y, amplitude):
    """Posterior mean (N, 4) and covariances, and a callable (ja, jb, c) -> Σ_c[ja, jb]."""
    mean, covs, Qd = np.zeros((N, N_CHANNELS)), [], Q.toarray()
    for c in range(N_CHANNELS):
        h = seen[c] / noise**2
        S = np.linalg.inv(Qd / amplitude[c] ** 2 + np.diag(h))
        mean[:, c] = S @ (h * y[:, c])
        covs.append(S)
    return mean, (lambda ja, jb, c: covs[c][ja, jb])


def _log_evidence(Q, seen, noise, y, c, a):
    idx = np.flatnonzero(seen[c])
    C = a**2 * np.linalg.inv(Q.toarray())[np.ix_(idx, idx)] + noise**2 * np.eye(len(idx))
    _, logdet = np.linalg.slogdet(C)
    return -0.5 * (logdet + y[idx, c] @ np.linalg.solve(C, y[idx, c]))


def _iterate(rule, updates, problem):
    Q, seen, noise, y = problem
    layout = SimpleNamespace(basis=SimpleNamespace(n=N))
    amp = np.ones(N_CHANNELS)
    for _ in range(updates):
        mean, cov = _posterior(Q, seen, noise, y, amp)
        amp = update_amplitudes(layout, cov, [Q] * N_CHANNELS, mean, amp, rule=rule)
    return amp


def test_em_and_mackay_share_the_evidence_maximum():
    problem = _problem()
    Q, seen, noise, y = problem
    em, mackay = _iterate("em", 80, problem), _iterate("mackay", 30, problem)
    np.testing.assert_allclose(mackay, em, rtol=2e-3)
    for c in range(N_CHANNELS):
        grid = mackay[c] * np.array([0.9, 0.97, 1.0, 1.03, 1.1])
        ev = [_log_evidence(Q, seen, noise, y, c, a) for a in grid]
        assert int(np.argmax(ev)) == 2, (c, ev)


def test_mackay_gets_there_in_fewer_updates():
    problem = _problem()
    fixed = _iterate("mackay", 30, problem)
    em3, mackay3 = _iterate("em", 3, problem), _iterate("mackay", 3, problem)
    err_em, err_mk = np.abs(em3 / fixed - 1), np.abs(mackay3 / fixed - 1)
    # the poorly seen channel is where EM lags
    assert err_em[3] > 0.05, err_em
    assert np.all(err_mk < 0.03), err_mk
    assert np.all(err_mk <= err_em + 1e-3), (err_mk, err_em)
