"""The sensor model of identification (issue 19): its readings and Jacobian, the drifting biases' prior, the
noise excess's shaping, the encoder's checks and the vehicle file's priors."""

import numpy as np
import pytest

import auscultador as au
from auscultador.errors import InputError
from auscultador.identification import Measurements
from auscultador.identification import sensor_model as sm
from auscultador.identification.coloured import _psd, shaped_noise
from auscultador.identification.drift import DriftSteps
from auscultador.identification.estimator import check_encoder


def _nominal(n=400, dt=0.01, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    y = np.column_stack([0.3 * np.sin(2 * t), 0.2 * np.cos(3 * t), 9.81 + 0.1 * np.sin(5 * t),
                         0.05 * np.sin(4 * t), 0.03 * np.cos(6 * t), 0.04 * np.sin(t),
                         0.13 + 1e-4 * np.sin(7 * t), 0.01 * np.sin(3 * t)])
    return y + 1e-3 * rng.standard_normal(y.shape), dt


def test_prediction_jacobian_matches_finite_differences():
    y, dt = _nominal()
    p = np.zeros(sm.N_PARAMETERS)
    p[sm.I_BIAS] = [0.01, -0.02, 0.03, 1e-3, -2e-3, 3e-3, 1e-4]
    p[sm.I_SCALE] = [0.01, -0.02, 0.005, 0.015, -0.01, 0.02]
    p[sm.I_MIS] = [0.008, -0.005, 0.01]
    p[sm.I_LVDT] = 2e-4
    p[sm.I_LAG] = 0.03
    p[sm.I_IMU_LAG] = 0.01
    p[sm.I_ENC_SCALE] = 1.0
    _, J = sm.predict(y, p, dt)
    for i, name in enumerate(sm.NAMES):
        if name.startswith("encoder"):
            assert np.all(J[:, :, i] == 0), name        # the encoder acts through the advance
            continue
        if name == "imu_lag":
            continue        # acts on the measurements: test_imu_delay_reads_the_measurements_later_...
        h = 1e-6 if i not in sm.I_LAGS else 1e-5
        up, dn = p.copy(), p.copy()
        up[i] += h
        dn[i] -= h
        fd = (sm.predict(y, up, dt)[0] - sm.predict(y, dn, dt)[0]) / (2 * h)
        scale = np.abs(fd).max() + 1e-12
        # the mount's Jacobian is its small-angle form: exact to the angle's size (1 %)
        tol = 2e-2 if name.startswith("misalignment") else 1e-4
        assert np.abs(J[:, :, i] - fd).max() < tol * scale, name


def test_prediction_is_the_sensor_model():
    """Scale, mount, offset and bias as the module docstring defines them; the lag's step response."""
    y, dt = _nominal()
    p = np.zeros(sm.N_PARAMETERS)
    p[sm.I_ENC_SCALE] = 1.0
    p[sm.INDEX["scale_imu_ay"]] = 0.01
    p[sm.INDEX["bias_imu_wz"]] = 0.002
    p[sm.I_LVDT] = 1e-4
    out, _ = sm.predict(y, p, dt)
    np.testing.assert_allclose(out[:, 1], 1.01 * y[:, 1])
    np.testing.assert_allclose(out[:, 5], y[:, 5] + 0.002)
    np.testing.assert_allclose(out[:, 6], y[:, 6] + 1e-4)
    # the IMU axes turned about x by θ: gravity (on z) appears on y as g sin θ (a vector reads Rᵀ v)
    q = np.zeros(sm.N_PARAMETERS)
    q[sm.I_ENC_SCALE] = 1.0
    q[sm.INDEX["misalignment_x"]] = 0.01
    out, _ = sm.predict(np.tile([0, 0, 9.81, 0, 0, 0, 0.13, 0], (5, 1)).astype(float), q, dt)
    assert out[0, 1] == pytest.approx(9.81 * np.sin(0.01), rel=1e-9)
    step = np.r_[np.zeros(10), np.ones(300)]
    lagged = sm.first_order_lag(step, 0.05, dt)
    # the input rises linearly from sample 9 to 10; after that the exact lag of that ramp is
    # 1 − (τ/dt)(e^(dt/τ) − 1) e^(−(t − t9)/τ)
    tau = 0.05
    k = np.arange(10, 40)
    exact = 1 - tau / dt * (np.exp(dt / tau) - 1) * np.exp(-(k - 9) * dt / tau)
    np.testing.assert_allclose(lagged[k], exact, atol=1e-12)
    assert lagged[-1] == pytest.approx(1.0, abs=1e-6)


def test_drift_prior_is_a_random_walk_from_zero():
    t = np.arange(0, 60, 0.01)
    advance = np.where(t < 10, 0.0, 0.5 * (t - 10))          # 10 s at rest, then 0.5 m/s
    rates = np.array([1e-3] * 3 + [1e-4] * 3 + [2e-5])
    d = DriftSteps(t, advance, rates, spacing=0.25, time_max=2.0)
    assert d.m == pytest.approx(5 + 25 * 0.5 / 0.25 * 2, abs=3)
    assert np.all(np.diff(d.step) >= 0)
    cov = np.linalg.inv(d.precision().toarray())
    for ch, q in enumerate(rates):
        var = np.diag(cov)[ch::7]
        expect = q**2 * (d.centre - d.centre[0])
        assert var[0] < 1e-4 * expect[-1]
        np.testing.assert_allclose(var[1:], expect[1:], rtol=1e-3)


def test_shaped_noise_has_the_asked_spectrum():
    rng = np.random.default_rng(1)
    dt, n = 0.01, 60000
    f = np.linspace(0, 50, 200)
    excess = np.tile(np.where(f < 2.0, 4.0, 0.5), (8, 1))
    x = shaped_noise(rng, n, f, excess, dt)
    fw, p = _psd(x, dt, 2000)
    lo, hi = (fw > 0.3) & (fw < 1.5), (fw > 5) & (fw < 40)
    assert p[lo].mean() == pytest.approx(4.0, rel=0.1)
    assert p[hi].mean() == pytest.approx(0.5, rel=0.1)


def _measurements(encoder):
    t = np.arange(len(encoder)) * 0.01
    ch = {name: np.zeros(len(t)) for name in au.vehicle.SENSOR_NAMES}
    ch["encoder"] = np.asarray(encoder, dtype=float)
    return Measurements(t=t, channels=ch)


def test_encoder_checks():
    meas, notes = check_encoder(_measurements(0.2 + np.linspace(0, 3, 300)), None)
    assert meas.channels["encoder"][0] == 0.0 and notes and "zeroed" in notes[0]
    with pytest.raises(InputError, match="sign"):
        check_encoder(_measurements(-np.linspace(0, 3, 300)), None)
    enc = np.linspace(0, 3, 300)
    enc[150:160] -= 0.05
    _, notes = check_encoder(_measurements(enc), None)
    assert any("runs back" in n for n in notes)


def test_vehicle_file_sets_the_sensor_priors(tmp_path):
    from auscultador.vehicle.parameters import SENSOR_MODEL_DEFAULTS, default_vehicle_file

    v = au.load_vehicle()
    assert dict(v.sensor_model) == pytest.approx(SENSOR_MODEL_DEFAULTS) or set(v.sensor_model) == set(
        SENSOR_MODEL_DEFAULTS)
    text = default_vehicle_file().read_text()
    own = tmp_path / "v.toml"
    own.write_text(text + "\n[sensors.model]\nencoder_scale_sigma = 0.002\n" if "[sensors.model]" not in text
                   else text.replace("encoder_scale_sigma = 0.01", "encoder_scale_sigma = 0.002"))
    assert au.load_vehicle(own).sensor_model["encoder_scale_sigma"] == 0.002
    prior = sm.SensorPrior.from_vehicle(au.load_vehicle(own), (0.5, 0.05, 0.02))
    assert prior.sigma[sm.I_ENC_SCALE] == 0.002
    bad = tmp_path / "bad.toml"
    bad.write_text(own.read_text().replace("encoder_scale_sigma = 0.002", "encoder_scale_sigma = -1"))
    with pytest.raises(InputError, match="encoder_scale_sigma"):
        au.load_vehicle(bad)


def test_marks_file_by_time_and_by_encoder(tmp_path):
    from auscultador.identification.marks import DEFAULT_SIGMA, Marks

    t = np.arange(0, 10, 0.01)
    enc = 0.5 * t
    (tmp_path / "a.csv").write_text("t,s,sigma\n2.0,3.5,0.002\n8.0,6.5,0.004\n")
    m = Marks.read(tmp_path / "a.csv", t, enc)
    np.testing.assert_allclose(m.t, [2.0, 8.0])
    np.testing.assert_allclose(m.sigma, [0.002, 0.004])
    (tmp_path / "b.csv").write_text("encoder;s\n1.0;3.5\n4,5;6.5\n")
    m = Marks.read(tmp_path / "b.csv", t, enc)
    np.testing.assert_allclose(m.t, [2.0, 9.0])
    assert np.all(m.sigma == DEFAULT_SIGMA)
    (tmp_path / "c.csv").write_text("t,s\n2.0,3.5\n20.0,6.5\n")
    with pytest.raises(InputError, match="line 3.*outside the record"):
        Marks.read(tmp_path / "c.csv", t, enc)
    (tmp_path / "d.csv").write_text("when,s\n2.0,3.5\n")
    with pytest.raises(InputError, match="'t' or 'encoder'"):
        Marks.read(tmp_path / "d.csv", t, enc)
    # a window of the record (identify --follow): marks before it and past it are dropped, by time or reading
    w = (t >= 3.0) & (t <= 8.5)
    m = Marks.read(tmp_path / "c.csv", t[w], enc[w], beyond_ok=True, before_ok=True)
    assert len(m) == 0
    m = Marks.read(tmp_path / "a.csv", t[w], enc[w], beyond_ok=True, before_ok=True)
    np.testing.assert_allclose(m.t, [8.0])
    m = Marks.read(tmp_path / "b.csv", t[w], enc[w], beyond_ok=True, before_ok=True)
    assert len(m) == 0                               # readings 1.0 (t = 2 s) and 4.5 (t = 9 s) are outside
    with pytest.raises(InputError, match="outside the record"):
        Marks.read(tmp_path / "a.csv", t[w], enc[w], beyond_ok=True)


def test_the_delays_column_is_minus_the_readings_rate_to_fourth_order():
    """predict's column for the logger's delay is −ẏ (the readings of the motion δτ later): against the exact
    derivative of sines of 1.5 and 12 Hz at 100 Hz, to the fourth-order stencil's ω⁴dt⁴/30 (0.4 % at 12 Hz,
    where second-order differences are 4.6 % low); every analog channel, none of the others."""
    from auscultador.identification import sensor_model as sm

    dt = 0.01
    t = np.arange(0, 2, dt)
    f = np.where(np.arange(8) % 2 == 0, 1.5, 12.0)
    y = np.sin(2 * np.pi * f * t[:, None] + np.arange(8))
    params = sm.SensorPrior.from_vehicle(au.load_vehicle(), (0.5, 0.05, 0.02)).mean.copy()
    yp, J = sm.predict(y, params, dt)
    exact = 2 * np.pi * f * np.cos(2 * np.pi * f * t[:, None] + np.arange(8))
    err = np.abs(-J[2:-2, :, sm.I_IMU_LAG] - exact[2:-2]).max(axis=0) / (2 * np.pi * f)
    assert np.all(err < 1.2 * (2 * np.pi * f * dt) ** 4 / 30 + 1e-9), err
    assert not np.any(J[:, :, sm.I_IMU_LAG][:, sm.DELAYED:])
    assert np.all(err[f > 10] > 0.05 * (2 * np.pi * 12 * dt) ** 2 / 6)   # 2nd-order differences would fail


def test_parameter_jacobian_rows_are_the_whole_runs():
    # rows made per section (slices, masks, index arrays) are the whole run's rows (to BLAS's rounding)
    y, dt = _nominal()
    p = np.zeros(sm.N_PARAMETERS)
    p[sm.I_SCALE] = [0.01, -0.02, 0.005, 0.015, -0.01, 0.02]
    p[sm.I_MIS] = [0.008, -0.005, 0.01]
    p[sm.I_LAG] = 0.03
    _, J = sm.predict(y, p, dt)
    _, rows = sm.predict_rows(y, p, dt)
    n = len(y)
    assert rows.shape == J.shape and len(rows) == n
    np.testing.assert_allclose(np.concatenate([rows[lo:lo + 7] for lo in range(0, n, 7)]), J, rtol=1e-14, atol=1e-14)
    mask = np.arange(n) % 3 == 1
    np.testing.assert_allclose(rows[mask], J[mask], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(rows[np.array([4, 0, n - 1])], J[[4, 0, n - 1]], rtol=1e-14, atol=1e-14)


def _drift_posterior(d: DriftSteps, ch: int, H: np.ndarray, y: np.ndarray, s: float):
    """Exact posterior of channel ``ch``'s steps observed as y = H x + N(0, s²): mean and the covariances of
    :meth:`DriftSteps.pairs` (one channel with a rate)."""
    idx = np.arange(d.m) * 7 + ch
    Q = d.precision().toarray()[np.ix_(idx, idx)]
    cov = np.linalg.inv(H.T @ H / s**2 + Q)
    mean = np.zeros((d.m, 7))
    mean[:, ch] = cov @ (H.T @ y) / s**2
    return mean, np.concatenate([np.diag(cov), np.diag(cov, 1)])


@pytest.mark.parametrize("factor", [6.0, 1.0])
def test_drift_rate_update_reaches_the_evidence_maximum(factor):
    """The rate update's fixed point is the rate that maximizes the evidence p(y | q) of a random walk read
    through white noise (brute force over a grid of q): a drift at 6x the file's rate is found within its σ, one
    at the file's rate is not inflated (the floor, the file's rate, and the hyperprior are taken away here so that
    the estimate is the evidence's alone and can fall below the file's); the extrapolated updates get there in a
    few."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 40, 0.01)
    advance = 0.8 * t
    ch, q_file, s = 6, 2e-6, 2e-4
    q_true = factor * q_file
    d = DriftSteps(t, advance, np.r_[np.zeros(6), q_file], spacing=0.25)
    dt = np.diff(d.centre)
    walk = np.concatenate([[0.0], np.cumsum(q_true * np.sqrt(dt) * rng.standard_normal(d.m - 1))])
    # each step's readings averaged: one reading per step
    sy = s / np.sqrt(np.bincount(d.step).mean())
    y = walk + sy * rng.standard_normal(d.m)
    floor = np.r_[np.zeros(6), 1e-3 * q_file]
    previous = None
    for updates in range(1, 30):  # noqa: B007 - the count is checked after the loop
        mean, cov = _drift_posterior(d, ch, np.eye(d.m), y, sy)
        rates, sd, gamma = d.rate_update(mean, cov, floor, cap=1e6, previous=previous, pseudo=0.0)
        done = abs(rates[ch] / d.rates[ch] - 1) < 1e-3
        previous = (d.rates.copy(), rates.copy())
        d.rates = rates
        if done:
            break
    assert done and updates <= 10
    grid = q_file * np.exp(np.linspace(np.log(0.2), np.log(30), 120))        # 4 % apart
    evidence = []
    idx = np.arange(d.m) * 7 + ch
    found = d.rates.copy()
    for q in grid:
        d.rates = np.r_[np.zeros(6), q]
        C = np.linalg.inv(d.precision().toarray()[np.ix_(idx, idx)]) + sy**2 * np.eye(d.m)
        evidence.append(-0.5 * (y @ np.linalg.solve(C, y)) - 0.5 * np.linalg.slogdet(C)[1])
    q_ml = grid[int(np.argmax(evidence))]
    assert found[ch] == pytest.approx(q_ml, rel=0.04)
    # the truth within the estimate's own 2.5σ (γ increments determined: σ = q/√(2γ))
    assert abs(rates[ch] - q_true) < 2.5 * sd[ch]
    assert 0 < gamma[ch] < d.m - 1


def test_lag_adjoint_is_the_lags_transpose():
    """Lᵀ of the inclinometer's lag (what Gauss–Newton's gradient takes the inclinometer's residual through):
    ⟨L x, r⟩ = ⟨x, Lᵀ r⟩ for a record that starts at rest, and the gradient of ½‖y − L x‖² is −Lᵀ(y − L x)
    (a finite difference of the cost, sample by sample)."""
    rng = np.random.default_rng(7)
    dt, tau, n = 0.01, 0.04, 400
    x = np.concatenate([[0.0], rng.standard_normal(n - 1)])
    r = rng.standard_normal(n)
    lx = sm.first_order_lag(x, tau, dt)
    assert abs(lx @ r - x @ sm.lag_adjoint(r, tau, dt)) < 1e-10 * np.abs(lx).sum()
    y = rng.standard_normal(n)
    grad = -sm.lag_adjoint(y - lx, tau, dt)
    h = 1e-6
    for k in (1, 50, 200, n - 1):
        up, dn = x.copy(), x.copy()
        up[k] += h
        dn[k] -= h
        cost = [0.5 * np.sum((y - sm.first_order_lag(v, tau, dt)) ** 2) for v in (up, dn)]
        assert (cost[0] - cost[1]) / (2 * h) == pytest.approx(grad[k], rel=1e-5, abs=1e-9)
    # it is not the lag itself: run forwards, the same residual gives another gradient
    assert np.abs(sm.lag_adjoint(r, tau, dt) - sm.first_order_lag(r, tau, dt)).max() > 0.1


@pytest.mark.parametrize("tau", [0.0, 0.02, 0.08])
def test_lag_taps_are_the_lags_impulse_response(tau):
    # the taps a lagged Jacobian row is made with: summing to 1 (a constant passes whole), holding what
    # LAG_TAPS_MASS says of the impulse response, and their convolution is first_order_lag to that cut
    dt = 0.01
    h = sm.lag_taps(tau, dt)
    assert h.sum() == pytest.approx(1.0, abs=1e-12) and np.all(h > 0)
    t = np.arange(0.0, 6.0, dt)
    x = np.sin(2 * np.pi * 1.5 * t) * np.minimum(t, 1.0)        # from rest, 1.5 Hz
    conv = np.convolve(x, h)[:len(x)]
    ref = sm.first_order_lag(x, tau, dt)
    tol = (1.0 - sm.LAG_TAPS_MASS) * 2.5 if tau > 0 else 1e-15
    assert np.max(np.abs(conv - ref)) < tol, (np.max(np.abs(conv - ref)), tol)
    if tau > 0:
        # the lag is in the taps: a 1.5 Hz wave is delayed by about τ
        assert np.sum(h * np.arange(len(h)) * dt) == pytest.approx(tau, rel=0.15)


def test_coloured_prior_is_the_gauss_markov_step_means():
    """The Gauss–Markov part's prior over the steps: its inverse has the step means' variances and consecutive
    covariances of a unit process (against the process's own kernel averaged over the steps, with a standstill's
    long step among short ones), and its log determinant is the matrix's."""
    from auscultador.identification.drift import coloured_logdet, coloured_precision

    t = np.arange(0, 8, 0.01)
    advance = np.where(t < 2, 0.0, 0.7 * (t - 2))                # 2 s at rest, then 0.7 m/s
    d = DriftSteps(t, advance, np.zeros(7), spacing=0.25, time_max=2.0, moving_time=0.1,
                   coloured=np.column_stack([np.ones(8), np.full(8, 0.3)]))
    assert d.duration[0] == pytest.approx(2.0, abs=0.02) and np.all(np.abs(d.duration[1:-1] - 0.1) < 1e-9)
    assert d.n_columns == 15 and d.n_unknowns == 15 * d.m
    tau = 0.3
    diag, off = coloured_precision(d.duration, tau)
    P = np.diag(diag) + np.diag(off, 1) + np.diag(off, -1)
    C = np.linalg.inv(P)
    K = np.exp(-np.abs(t[:, None] - t[None, :]) / tau)
    M = np.zeros((d.m, len(t)))
    M[d.step, np.arange(len(t))] = 1.0
    M /= M.sum(axis=1, keepdims=True)
    exact = M @ K @ M.T
    # the sample-held means (0.01 s samples) against the continuous ones the prior is written for
    np.testing.assert_allclose(np.diag(C), np.diag(exact), atol=0.02)
    np.testing.assert_allclose(np.diag(C, 1), np.diag(exact, 1), atol=0.02)
    assert coloured_logdet(d.duration, tau) == pytest.approx(np.linalg.slogdet(P)[1], rel=1e-9)
    # the prior's precision matrix carries it on each channel's own column, scaled by its σ²
    d.coloured[3, 0] = 2.0
    Q = d.precision().toarray()
    idx = np.arange(d.m) * 15 + 7 + 3
    np.testing.assert_allclose(Q[np.ix_(idx, idx)], P / 4.0, rtol=1e-12)


def _coloured_posterior(d: DriftSteps, ybar: np.ndarray, counts: np.ndarray, chans: list[int]):
    """Exact posterior of the Gauss–Markov columns ``chans`` observed through their steps' means of unit white
    noise: mean (m, c) and the covariances of :meth:`DriftSteps.pairs` (no random walk carried)."""
    mean = np.zeros((d.m, d.n_columns))
    cov_pairs = []
    Q = d.precision().tocsr()
    for k, ch in enumerate(chans):
        idx = np.arange(d.m) * d.n_columns + 7 + ch
        cov = np.linalg.inv(np.diag(counts.astype(float)) + Q[idx][:, idx].toarray())
        mean[:, 7 + ch] = cov @ (counts * ybar[k])
        cov_pairs += [np.diag(cov), np.diag(cov, 1)]
    return mean, np.concatenate(cov_pairs)


def test_coloured_update_reaches_the_evidence_maximum():
    """The pooled update's fixed point is the (σ, τ) that maximizes the evidence of the steps' chain read through
    white noise (brute force over a grid), the truth within the sampling error of a 40 s record; white noise takes
    σ down to where the part holds next to nothing."""
    rng = np.random.default_rng(5)
    dt = 0.01
    t = np.arange(0, 40, dt)
    chans = [0, 4]
    sd_true, tau_true = 0.5, 0.3
    d = DriftSteps(t, 0.7 * t, np.zeros(7), spacing=0.25, moving_time=0.1,
                   coloured=np.column_stack([np.where(np.isin(np.arange(8), chans), 0.7, 0.0), np.full(8, 0.3)]))
    counts = np.bincount(d.step)
    phi = np.exp(-dt / tau_true)
    ybar = []
    for _ in chans:
        g = np.zeros(len(t))
        g[0] = sd_true * rng.standard_normal()
        e = sd_true * np.sqrt(1 - phi**2) * rng.standard_normal(len(t))
        for k in range(1, len(t)):
            g[k] = phi * g[k - 1] + e[k]
        ybar.append(np.bincount(d.step, g + rng.standard_normal(len(t))) / counts)
    for updates in range(1, 30):  # noqa: B007 - the count is checked after the loop
        mean, cov = _coloured_posterior(d, ybar, counts, chans)
        new, gamma = d.coloured_update(mean, cov, np.ones(8), (0.02, 1.5))
        done = np.all(np.abs(new[chans] / d.coloured[chans] - 1) < 1e-3)
        d.coloured = new
        if done:
            break
    assert done and updates <= 12
    found = d.coloured[chans[0]].copy()
    assert np.all(d.coloured[chans] == found) and np.all(d.coloured[[1, 2, 3, 5, 6, 7], 0] == 0)
    best = None
    # the evidence around the fixed point, on a grid 2 % and 4 % apart
    for sd in found[0] * np.exp(np.linspace(-0.06, 0.06, 7)):
        for tau in found[1] * np.exp(np.linspace(-0.12, 0.12, 7)):
            d.coloured[chans] = sd, tau
            ev = 0.0
            for k, ch in enumerate(chans):
                idx = np.arange(d.m) * d.n_columns + 7 + ch
                C = np.linalg.inv(d.precision().tocsr()[idx][:, idx].toarray()) + np.diag(1.0 / counts)
                ev += -0.5 * ybar[k] @ np.linalg.solve(C, ybar[k]) - 0.5 * np.linalg.slogdet(C)[1]
            if best is None or ev > best[0]:
                best = (ev, sd, tau)
    assert found[0] == pytest.approx(best[1], rel=0.021) and found[1] == pytest.approx(best[2], rel=0.041)
    assert found[0] == pytest.approx(sd_true, rel=0.2) and found[1] == pytest.approx(tau_true, rel=0.35)
    assert np.all(gamma[chans] > 0.3 * d.m)
    # white noise alone: σ comes down from the start (0.7) to a part of a few % of the white variance
    d.coloured[chans] = 0.7, 0.3
    white = [rng.standard_normal(len(t)) for _ in chans]
    ybar = [np.bincount(d.step, w) / counts for w in white]
    for _ in range(8):
        mean, cov = _coloured_posterior(d, ybar, counts, chans)
        d.coloured, gamma = d.coloured_update(mean, cov, np.ones(8), (0.02, 1.5))
    assert d.coloured[chans[0], 0] < 0.2
