"""Identification: a twin experiment against a known truth (biases included), the banded solver and the prior
against dense linear algebra, and the command's files and input checks."""

import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import quad

import auscultador as au
from auscultador.errors import InputError
from auscultador.identification import IdentificationOptions, Measurements, band_pass, compare, identify
from auscultador.identification.banded import BorderedBandedSystem
from auscultador.identification.prior import CLASSES, track_class_prior
from auscultador.identification.problem import CardinalBasis, IntegratedBasis
from auscultador.io.track_files import write_track
from auscultador.sensors import add_sensor_columns, write_measurements
from auscultador.trackbuilder.irregularities import blend_weight

from .synthetic import (
    curved_design,
    ramped_sine_irregularities,
    simulated_record,
    sine_irregularities,
    smooth_start_profile,
)

BIASES = {"imu_ax": 0.03, "imu_ay": -0.02, "imu_az": 0.04, "imu_wx": 0.004, "imu_wy": -0.003, "imu_wz": 0.002,
          "inclinometer": 3e-4}


@pytest.fixture(scope="module")
def twin(tmp_path_factory, vehicle):
    """A noisy, biased run on a straight 6 m track: sinusoidal irregularities after a calibration section
    (zero up to 1.5 m, the run starts at rest at 0.5 m), and only what `identify` may see."""
    root = tmp_path_factory.mktemp("twin")
    design = curved_design(6.0, s_curve=7.0)
    s = design[:, 0]
    irr = ramped_sine_irregularities(s)
    meas, folder, model, res = simulated_record(root, vehicle, design, irr, smooth_start_profile(4.5, 0.9, 1.5, 0.5),
                                                biases=BIASES)
    return {"meas": meas, "design": folder, "track": model.track, "res": res}


@pytest.fixture(scope="module")
def estimate(twin, vehicle):
    return identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                    options=IdentificationOptions(verbose=False))


def test_twin_experiment_recovers_the_irregularities(twin, estimate):
    s = estimate.s
    assert s[0] == pytest.approx(0.67, abs=0.015)         # from the front wheels' start
    assert np.allclose(np.diff(s), 0.01)
    truth = twin["track"].irregularities_at(s)
    c = compare(estimate, truth, trim=(1.0, 0.3))
    assert c["gauge"]["rms"] < 1e-5 and c["cross_level"]["rms"] < 1e-5      # LVDT and inclinometer
    assert c["vertical"]["rms"] < 5e-5 and c["vertical"]["correlation"] > 0.99
    assert c["alignment"]["rms"] < 1e-4 and c["alignment"]["correlation"] > 0.97
    # the estimate is not just the prior: without the data the error would be the truth itself
    assert c["alignment"]["rms"] < 0.2 * c["alignment"]["truth_rms"]


def test_biases_are_estimated(estimate, vehicle):
    """What a record at rest determines: each channel's offset there. For the accelerometers that is the bias
    plus the gravity the estimated mount leaks into it (−θ_y g on ax, θ_x g on ay; a straight flat run cannot
    tell the two apart, and the prior splits them)."""
    g = vehicle.g
    par = estimate.stats["sensor_parameters"]
    leak = {"imu_ax": -par["misalignment_y"]["value"] * g, "imu_ay": par["misalignment_x"]["value"] * g}
    for name, b in BIASES.items():
        sigma = vehicle.noise[name].sigma
        assert estimate.biases[name] + leak.get(name, 0.0) == pytest.approx(b, abs=0.25 * sigma), name


def test_gauss_newton_converges(estimate):
    it = estimate.stats["iterations"]
    assert estimate.stats["converged"] and len(it) >= 2
    assert it[-1]["cost"] < 0.2 * it[0]["cost"]
    # after the first step the residual is near the noise level on every channel; it is taken at the
    # linearization point, the iterate without its waves under 0.2 m (nominal_wavelength_min), which leaves
    # the pitch rate 1.6 sigma here (1.0 about the iterate itself)
    assert max(it[-1]["residual_rms"].values()) < 2.0


def test_posterior_sigma_covers_the_error(twin, estimate, held):
    assert estimate.sigma is not None and estimate.sigma.shape == estimate.irregularities.shape
    truth = twin["track"].irregularities_at(estimate.s)
    keep = estimate.s <= estimate.s[-1] - 0.3        # the last stretch only the front wheels saw, as compare trims
    inside = np.abs(estimate.irregularities - truth)[keep] <= 2 * estimate.sigma[keep]
    # a 3 m survey of four sinusoids is no sample of a track class, and its error is one draw of a few
    # correlated modes: on this one the biases of ax, az, wy and wz all came out 1.6-2 σ off together and
    # their ramp dominates the last metre, so only gross overconfidence is tested here (benchmarks/identify.py
    # measures the calibration, 90-99.5 %, on track-like runs)
    assert np.all(inside.mean(axis=0) > 0.7), inside.mean(axis=0)
    z = [abs(estimate.biases[k] - b) / estimate.stats["bias_sigma"][k] for k, b in BIASES.items()]
    assert max(z) < 3.0, z
    # directly measured channels are known far better than the inertially seen ones, where the features stand
    # is not in question (the encoder trusted); with "auto"'s pins the encoder's possible miss, on a straight
    # that cannot show it (its test read κ to a few 0.1 %), moves every feature along the track, and σ widens
    # most where the measured channels' own σ was smallest
    med = np.median(held.sigma, axis=0)
    assert med[1] < 0.1 * med[0] and med[2] < 0.1 * med[3]
    assert np.all(np.median(estimate.sigma, axis=0)[1:3] > 2 * med[1:3])


def test_output_files_have_the_fixed_columns(estimate, tmp_path):
    path = estimate.to_csv(tmp_path / "est.csv")
    lines = path.read_text().splitlines()
    # the first five columns as they always were, then valid (1: estimated; issue 20, item 3)
    assert lines[0] == "s,alignment,cross_level,gauge,vertical,valid"
    assert len(lines) == len(estimate.s) + 1 and all(line.endswith(",1") for line in lines[1:])
    back = type(estimate).from_csv(path)
    np.testing.assert_allclose(back.irregularities, estimate.irregularities, rtol=1e-11, atol=1e-15)
    assert back.valid.all()
    sig = estimate.sigma_to_csv(tmp_path / "sigma.csv")
    # the estimate's header, then the σ of each band-passed estimate (issue 19, item 5)
    assert sig.read_text().splitlines()[0] == "s,alignment,cross_level,gauge,vertical," + ",".join(
        f"{n}_{b}" for b in ("0.3_2.5m", "2.5_7m") for n in ("alignment", "cross_level", "gauge", "vertical"))
    np.testing.assert_allclose(type(estimate).from_csv(sig).s, estimate.s)
    import json
    info = json.loads((tmp_path / "sigma.csv.json").read_text())["columns"]
    assert "0.3-2.5 m" in info["alignment_0.3_2.5m"]["description"]


def test_band_sigma_is_below_the_unfiltered_sigma_and_positive(estimate, held):
    """A band-pass keeps part of the error's variance: its σ lies below the unfiltered one, and above zero
    (the 3 m record is too short for the 2.5-7 m band to mean much: only its presence is checked); shown on
    the posterior's own draws (``held``: nothing pinned). With the pins' possible miss (``estimate``) σ is
    mostly the band-passed features' shift along the track, on a record whose waves are all in the band (the
    band-pass's detrending can then lift it a few percent above the unfiltered one at a point): the band's σ is
    widened, never narrowed."""
    assert set(estimate.band_sigma) == {"0.3_2.5m", "2.5_7m"}
    keep = slice(50, -50)
    med = np.median(held.band_sigma["0.3_2.5m"][keep], axis=0)
    assert np.all(med > 0) and np.all(med < np.median(held.sigma[keep], axis=0)), med
    widened = estimate.band_sigma["0.3_2.5m"][keep]
    assert np.all(np.median(widened, axis=0) >= med)
    assert np.all(np.median(widened, axis=0)[1:3] > 2 * med[1:3])


def test_fit_statistics_say_the_fit_is_good(estimate):
    """On data that match the estimator's model every channel's residual is near 1σ and nothing is flagged."""
    fit = estimate.stats["fit"]
    assert set(fit) == {"imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer"}
    for name, f in fit.items():
        assert 0.6 < f["rms"] < 1.4, (name, f)
        assert f["missing"] == 0 and f["downweighted"] < 0.02 * len(estimate.s) + 5, (name, f)
    assert estimate.stats["fit_warnings"] == [] and estimate.stats["fit_ok"]


def test_bordered_banded_system_matches_dense_algebra(rng):
    n, bw, m = 240, 9, 4
    A = np.zeros((n, n))
    for d in range(bw + 1):
        v = rng.standard_normal(n - d) * 0.3
        A[np.arange(d, n), np.arange(n - d)] = v
        A[np.arange(n - d), np.arange(d, n)] = v
    A += np.eye(n) * 6
    B = rng.standard_normal((n, m)) * 0.2
    D = np.eye(m) * 5 + 0.1
    band = np.array([np.r_[np.diag(A, -d), np.zeros(d)] for d in range(bw + 1)])
    system = BorderedBandedSystem(band, B, D)
    full = np.block([[A, B], [B.T, D]])
    g, h = rng.standard_normal(n), rng.standard_normal(m)
    x, y = system.solve(g, h)
    np.testing.assert_allclose(np.r_[x, y], np.linalg.solve(full, np.r_[g, h]), rtol=1e-10, atol=1e-12)
    inv = np.linalg.inv(full)
    zb = system.inverse_band()
    for d in range(bw + 1):
        np.testing.assert_allclose(zb[d, :n - d], np.diag(inv[:n, :n], -d), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(system.corner_covariance(), inv[n:, n:], rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("n, bw, m, block", [(50, 7, 2, 5), (301, 40, 3, 64), (257, 37, 0, 16), (90, 12, 1, 200)])
def test_blocked_selected_inversion_matches_the_column_recursion(rng, n, bw, m, block):
    band = np.zeros((bw + 1, n))
    band[0] = 4.0 * bw + rng.random(n)
    for d in range(1, bw + 1):
        band[d, :n - d] = 0.5 * rng.normal(size=n - d)
    system = BorderedBandedSystem(band, 0.1 * rng.normal(size=(n, m)), 50.0 * n * np.eye(m))
    ref = system._inverse_band_columns()
    np.testing.assert_allclose(system._inverse_band(block=block), ref, rtol=0, atol=1e-13 * np.abs(ref).max())


@pytest.mark.parametrize("name", CLASSES)
def test_prior_precision_has_the_spectrum_variance(name):
    h, n = 0.05, 1200
    for prior in track_class_prior(name).values():
        cov = np.linalg.inv(prior.precision(n, h).toarray())
        # the discrete Gauss-Markov chain's stationary variance is the spectrum's integral
        assert cov[n // 2, n // 2] == pytest.approx(prior.variance, rel=0.08)
        # and its correlation decays as the spectrum's (cosine transform) says
        lag = int(round(1.0 / prior.poles[0] / h))
        tau = lag * h
        rho, _ = quad(lambda w, p=prior, t=tau: p.psd(w) * np.cos(w * t), 0, np.inf, limit=400)
        assert cov[n // 2, n // 2 + lag] / cov[n // 2, n // 2] == pytest.approx(rho / prior.variance, abs=0.08)


@pytest.mark.parametrize("highpass", [False, True])
def test_prior_is_stationary_up_to_both_ends(highpass):
    # the chain's density is its stationary start times its conditionals: x keeps the class's variance at the
    # last values as in the middle (end terms that treat the last values as independent draws held x near a
    # run's end to 0.3-0.8 of it and pulled the estimate there towards zero)
    prior = track_class_prior(highpass=highpass)["vertical"]
    n, h = 1200, 0.025
    P = prior.coefficient_precision(n, h).toarray()
    basis = (IntegratedBasis if highpass else CardinalBasis)(0.0, h, n)
    end = h * (n - 3)
    s = np.array([0.4, 15.0, end - 1.0, end - 0.4, end - 0.2, end - 0.1])
    i0, vals = basis.local(s)
    B = np.zeros((len(s), n))
    for r in range(len(s)):
        B[r, i0[r]:i0[r] + basis.width] = vals[r]
    var = np.einsum("ij,ji->i", B, np.linalg.solve(P, B.T))
    np.testing.assert_allclose(var / prior.variance, 1.0, rtol=0.05 if highpass else 0.01)
    if highpass:
        # the hold on the end coefficients' differences takes at most ~11 % of x's variance over the next
        # metres
        i0, vals = basis.local(np.array([1.0, 2.0, 4.0]))
        B = np.zeros((3, n))
        for r in range(3):
            B[r, i0[r]:i0[r] + basis.width] = vals[r]
        var = np.einsum("ij,ji->i", B, np.linalg.solve(P, B.T))
        assert np.all((var / prior.variance > 0.85) & (var / prior.variance < 1.02))
    # and so does the chain on the values, at its first, middle and last value
    if not highpass:
        cov = np.diag(np.linalg.inv(prior.precision(n, h).toarray()))
        np.testing.assert_allclose(cov[[0, n // 2, n - 1]] / prior.variance, 1.0, rtol=0.01)


def test_prior_limit_per_channel():
    both = track_class_prior(wavelength_max={"alignment": 15.0, "vertical": 10.0}, highpass=True)
    one = track_class_prior(wavelength_max=15.0, highpass=True)
    assert both["alignment"] == one["alignment"]
    # a shorter limit moves the high-pass corner up and leaves less variance beyond 20 m
    assert both["vertical"].highpass > one["vertical"].highpass
    tail = [quad(p.psd, 1e-6, 2 * np.pi / 20.0, limit=200)[0] for p in (both["vertical"], one["vertical"])]
    assert tail[0] < 0.8 * tail[1]
    assert both["gauge"] == track_class_prior(wavelength_max=20.0, highpass=True)["gauge"]   # left out: 20 m


def test_bad_prior_limit_is_refused(twin, vehicle):
    with pytest.raises(au.InputError, match="vertical_wavelength_max"):
        identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                 options=IdentificationOptions(vertical_wavelength_max=-3.0))


def test_prior_limited_to_long_wavelengths_has_less_variance():
    free, limited = track_class_prior(wavelength_max=None), track_class_prior(wavelength_max=20.0)
    assert limited["vertical"].variance < 0.6 * free["vertical"].variance
    # at a 1 m wavelength both are the class's spectrum
    w = np.array([2 * np.pi])
    assert limited["vertical"].psd(w)[0] == pytest.approx(free["vertical"].psd(w)[0], rel=1e-9)


def test_cardinal_basis_reproduces_polynomials_and_derivatives():
    basis = CardinalBasis.covering(0.0, 2.0, 0.05, 0.3)
    c = basis.centres
    # quintic B-splines reproduce cubics exactly when the coefficients are the polynomial at the
    # (shifted) Greville points corrected by the second-derivative term; linear functions need no correction
    coeffs = np.column_stack([2.0 + 3.0 * c])
    s = np.linspace(0.1, 1.9, 57)
    np.testing.assert_allclose(basis.evaluate(coeffs, s)[:, 0], 2.0 + 3.0 * s, atol=1e-12)
    np.testing.assert_allclose(basis.evaluate(coeffs, s, 1)[:, 0], 3.0, atol=1e-9)
    np.testing.assert_allclose(basis.evaluate(coeffs, s, 2)[:, 0], 0.0, atol=1e-6)


def test_cardinal_basis_pieces_are_scipys_b_splines():
    # the polynomial pieces CardinalBasis.local evaluates are the uniform quintic B-spline and its derivatives
    from scipy.interpolate import BSpline

    basis = CardinalBasis(s0=-0.3, h=0.05, n=40)
    s = np.random.default_rng(3).uniform(0.0, 1.4, 300)
    knots = basis.s0 + basis.h * np.arange(basis.n + basis.width + 1)
    for nu in range(4):
        i0, vals = basis.local(s, nu)
        for j in range(basis.width):
            ref = np.array([BSpline.basis_element(knots[i + j:i + j + basis.width + 1], extrapolate=False)(x, nu)
                            for i, x in zip(i0, s, strict=True)])
            np.testing.assert_allclose(vals[:, j], ref, rtol=1e-9, atol=1e-9 * basis.h**-nu)
    # a partition of unity whose derivatives sum to zero
    np.testing.assert_allclose(basis.local(s)[1].sum(axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(basis.local(s, 2)[1].sum(axis=1), 0.0, atol=1e-9)


def test_lagged_irregularity_rows_are_the_taps_sum_of_the_instants_rows():
    # irregularity_jacobian with taps h is linear in the basis: Σ_k h_k (rows at the contacts of instant k)
    from auscultador.identification.linearization import N_CHANNELS, N_CONTACTS, N_ORDERS
    from auscultador.identification.problem import coefficient_window, irregularity_jacobian

    rng = np.random.default_rng(5)
    basis = CardinalBasis.covering(0.0, 3.0, 0.05, 0.3)
    n, rows, m = 7, 2, 4
    h = np.array([0.4, 0.3, 0.2, 0.1])
    contacts = 1.0 + rng.uniform(0.0, 0.2, (n, m, N_CONTACTS))
    HG = rng.normal(size=(n, rows, N_CONTACTS * N_ORDERS * N_CHANNELS))
    i0 = basis.local(contacts.min(axis=(1, 2)))[0]
    lo = i0 - 2
    width = int((basis.local(contacts.max(axis=(1, 2)))[0] - lo).max()) + basis.width + 2
    lagged = irregularity_jacobian(basis, contacts, lo, width, HG, taps=h)
    summed = sum(h[k] * irregularity_jacobian(basis, np.ascontiguousarray(contacts[:, k]), lo, width, HG)
                 for k in range(m))
    np.testing.assert_allclose(lagged, summed, rtol=1e-12, atol=1e-12)
    assert np.abs(lagged).max() > 0.1
    # as the run has them: each sample's taps are the samples before it (numbered, and found by value)
    samples = 1.0 + np.sort(rng.uniform(0.0, 0.3, n + m - 1))[:, None] + rng.uniform(-0.05, 0.05, N_CONTACTS)
    index = np.arange(m - 1, n + m - 1)[:, None] - np.arange(m)[None, :]
    shared = samples[index]
    lo, width = coefficient_window(basis, shared.reshape(n, -1))
    summed = sum(h[k] * irregularity_jacobian(basis, np.ascontiguousarray(shared[:, k]), lo, width, HG)
                 for k in range(m))
    for idx in (index, None):
        np.testing.assert_allclose(irregularity_jacobian(basis, shared, lo, width, HG, taps=h, index=idx), summed,
                                   rtol=1e-12, atol=1e-12)


def test_low_pass_of_the_coefficients_filters_the_spline():
    # a cardinal spline is its coefficients convolved with N: filtering them filters the function, and the
    # odd-reflection padding keeps a trend and a long wave intact up to the ends
    basis = CardinalBasis.covering(0.0, 10.0, 0.025, 0.3)
    c = basis.centres
    long_wave = 1e-3 * np.sin(2 * np.pi * c / 2.0) + 2e-4 * c
    coeffs = np.column_stack([long_wave + 1e-4 * np.sin(2 * np.pi * c / 0.1), long_wave])
    out = basis.low_pass(coeffs, 0.2)
    s = np.linspace(0.0, 10.0, 1001)
    kept = basis.evaluate(np.column_stack([long_wave, long_wave]), s)
    inner = (s > 0.5) & (s < 9.5)      # near the ends the reflected short wave leaks by < 10 %
    np.testing.assert_allclose(basis.evaluate(out, s)[inner], kept[inner], atol=3e-6)
    np.testing.assert_allclose(basis.evaluate(out, s), kept, atol=1.2e-5)
    assert np.abs(basis.evaluate(coeffs, s)[:, 0] - kept[:, 0]).max() > 5e-5    # the short wave was there


def test_nominal_runs_keep_the_short_waves_that_are_track():
    """A channel whose waves below ``nominal_wavelength_min`` are above ``nominal_short_wave_rms`` keeps them in
    the nominal run; one below it is low-passed; their RMS is the short waves' own (a sine's amplitude / √2)."""
    from auscultador.identification.problem import nominal_coefficients

    basis = CardinalBasis.covering(0.0, 10.0, 0.025, 0.3)
    c = basis.centres
    long_wave = 1e-3 * np.sin(2 * np.pi * c / 2.0)
    coeffs = np.column_stack([long_wave + a * np.sin(2 * np.pi * c / 0.12) for a in (5e-6, 2e-5, 1e-4, 0.0)])
    out, rms, keep = nominal_coefficients(basis, coeffs, 0.2, 4e-5)
    assert keep.tolist() == [False, False, True, False]
    # the 0.12 m wave's spline values are its coefficients smoothed by N (×0.65 at 4.8 knots); the long wave
    # leaks 3 µm of RMS through the filter's ends on these 10 m
    assert rms[2] == pytest.approx(0.65 * 1e-4 / np.sqrt(2), rel=0.1)
    assert rms[3] < 4e-6 and rms[0] < rms[1] < rms[2]
    np.testing.assert_array_equal(out[:, 2], coeffs[:, 2])
    np.testing.assert_allclose(out[:, [0, 1, 3]], basis.low_pass(coeffs, 0.2)[:, [0, 1, 3]])
    low, _, none = nominal_coefficients(basis, coeffs, 0.2, None)
    assert not none.any() and np.allclose(low, basis.low_pass(coeffs, 0.2))


@pytest.mark.parametrize("kind", [CardinalBasis, IntegratedBasis])
def test_a_shifted_spline_is_the_spline_moved_along(kind):
    # the logger delay's transport (Identifier._transport): the coefficients moved by a shift that varies
    # slowly along the track give the function moved by it, f(s) -> f(s − δ(s)), for waves of 8 knots and up
    basis = kind.covering(0.0, 10.0, 0.025, 0.3)
    s_fit = np.linspace(basis.s0 + 0.1, basis.s0 + basis.h * basis.n - 0.1, 6000)

    def f(s):
        return 1e-3 * np.sin(2 * np.pi * s / 2.0) + 4e-4 * np.sin(2 * np.pi * s / 0.2 + 1.0)

    B = basis.matrix(s_fit).toarray()
    coeffs = np.linalg.lstsq(B, f(s_fit), rcond=None)[0][:, None]
    centres = CardinalBasis.centres.fget(basis)

    def delta(s):
        return 0.008 + 0.004 * np.sin(2 * np.pi * s / 25.0)     # 4-12 mm, a delay through a speed change

    moved = basis.shifted(coeffs, delta(centres))
    s = np.linspace(0.5, 9.5, 2001)
    before = basis.evaluate(coeffs, s)[:, 0]
    np.testing.assert_allclose(before, f(s), atol=2e-7)                     # the fit itself
    np.testing.assert_allclose(basis.evaluate(moved, s)[:, 0], f(s - delta(s)), atol=3e-7)
    assert np.abs(before - f(s - delta(s))).max() > 1e-4                    # and the move was there
    np.testing.assert_array_equal(basis.shifted(coeffs, np.zeros(basis.n)), coeffs)


def test_band_pass_keeps_the_band_only():
    s = np.arange(0, 20, 0.01)
    inside, outside = np.sin(2 * np.pi * s / 1.0), np.sin(2 * np.pi * s / 8.0) + 0.5 * s
    out = band_pass(s, inside + outside)
    mid = slice(300, -300)
    np.testing.assert_allclose(out[mid], inside[mid], atol=0.05)


def test_missing_column_is_named(twin, tmp_path):
    text = twin["meas"].read_text().splitlines()
    header = text[0].split(",")
    drop = header.index("imu_wz")
    rows = [",".join(v for k, v in enumerate(line.split(",")) if k != drop) for line in text]
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(rows) + "\n")
    with pytest.raises(au.InputError, match="imu_wz"):
        Measurements.from_csv(bad)


def test_run_that_does_not_fit_the_track(twin, vehicle):
    with pytest.raises(au.InputError, match="does not fit the track"):
        identify(twin["meas"], twin["design"], start=4.5, vehicle=vehicle)


def test_cli_identify_errors_are_clear(twin, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "auscultador", "identify", "--measurements", str(twin["meas"]),
                           "--track", str(tmp_path / "none"), "--start", "0.5", "--out", str(tmp_path / "e.csv")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "not found" in proc.stderr and "Traceback" not in proc.stderr


def test_track_wavelength_sets_the_prior_limits(twin, tmp_path):
    o = IdentificationOptions().for_track_wavelength_max(40.0)
    assert (o.prior_wavelength_max, o.vertical_wavelength_max) == (30.0, 20.0)
    d = IdentificationOptions()
    assert d.for_track_wavelength_max(20.0) == d            # the defaults are those of a 20 m track
    proc = subprocess.run([sys.executable, "-m", "auscultador", "identify", "--measurements", str(twin["meas"]),
                           "--track", str(twin["design"]), "--start", "0.5", "--wavelength-max", "0.5",
                           "--out", str(tmp_path / "e.csv")], capture_output=True, text=True)
    assert proc.returncode == 2 and "--wavelength-max must be within" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "e.csv").exists()


def test_prior_on_coefficients_gives_the_spline_values_the_process_variance():
    prior = track_class_prior()["vertical"]
    n, h = 800, 0.05
    cov = np.linalg.inv(prior.coefficient_precision(n, h).toarray())
    basis = CardinalBasis(0.0, h, n)
    for offset in (3.0, 3.37, 3.81):
        i0, vals = basis.local(np.array([h * (n // 2 + offset)]))
        idx = i0[0] + np.arange(6)
        assert vals[0] @ cov[np.ix_(idx, idx)] @ vals[0] == pytest.approx(prior.variance, rel=0.03)


@pytest.mark.parametrize("kind", [CardinalBasis, IntegratedBasis])
def test_basis_matrix_is_the_evaluation(kind):
    """B @ c is :meth:`evaluate` (c, s), derivatives and points outside the basis (zero there) included."""
    basis = kind.covering(0.0, 2.0, 0.05, 0.3)
    rng = np.random.default_rng(5)
    c = rng.standard_normal((basis.n, 7))
    s = np.r_[np.linspace(-1.0, 3.5, 401), rng.uniform(-0.5, 2.5, 50)]
    for nu in (0, 2):
        np.testing.assert_allclose(basis.matrix(s, nu) @ c, basis.evaluate(c, s, nu), rtol=1e-12, atol=1e-12)
    assert np.all(basis.matrix(np.array([-5.0, 9.0])) @ c == 0.0)


def test_integrated_basis_is_the_derivative_of_degree_six_splines():
    # x = Σ d_k U_k' with U_k the degree-6 B-splines: x is the derivative of u = Σ d_k U_k (scipy's B-spline)
    from scipy.interpolate import BSpline

    basis = IntegratedBasis.covering(0.0, 2.0, 0.05, 0.3)
    d = np.random.default_rng(3).normal(size=basis.n)
    # U_k(s) = N6((s - s0)/h - k + 1): knots s0 + h (j - 1), j = 0 ... n + 7
    u = BSpline(basis.s0 + basis.h * (np.arange(basis.n + 7) - 1.0), d, 6, extrapolate=False)
    s = np.linspace(0.1, 1.9, 181)
    for nu in range(3):
        np.testing.assert_allclose(basis.evaluate(d[:, None], s, nu)[:, 0], u.derivative(nu + 1)(s),
                                   rtol=1e-9, atol=1e-9 * np.abs(u.derivative(nu + 1)(s)).max())
    assert basis.local(np.array([1.0]))[1].shape == (1, basis.width) == (1, 7)


def test_highpass_prior_has_no_long_waves_and_the_class_variance_up_to_its_limit():
    hp = track_class_prior(wavelength_max=20.0, highpass=True)["vertical"]
    flat = track_class_prior(wavelength_max=20.0)["vertical"]
    w = np.array([2 * np.pi / 1.0, 2 * np.pi / 200.0])
    assert hp.psd(w)[0] == pytest.approx(flat.psd(w)[0], rel=1e-9)      # the class at 1 m
    assert hp.psd(w)[1] < 0.1 * flat.psd(w)[1]                           # little left at 200 m
    assert hp.variance == pytest.approx(flat.variance, rel=1e-4)         # both: the class up to 20 m
    # the coefficients of u = ∫x: x's values (differences of u's spline) have the process's variance and its
    # correlation. u's precision is too ill-conditioned to invert densely (its spectrum spans 16 decades on a
    # 2.5 cm grid), so the stationary chain is evaluated in the wavenumber domain: var = (1/2π)∫|b(θ)|²/q(θ) dθ,
    # q the symbol of an interior row of the precision and b that of the seven evaluation weights
    n, h = 400, 0.025
    row = hp.coefficient_precision(n, h).toarray()[n // 2]
    offsets = np.arange(n) - n // 2
    nz = np.abs(row) > 0
    theta = np.linspace(-np.pi, np.pi, 400001)[1:]
    q = (row[nz][None, :] * np.cos(np.outer(theta, offsets[nz]))).sum(axis=1)
    assert q.min() > 0
    basis = IntegratedBasis(0.0, h, n)
    for frac, lag in ((0.0, 0.0), (0.37, 0.0), (0.0, 10.0), (0.0, 2.0)):
        _, vals = basis.local(np.array([h * (n // 2 + frac)]))
        b = (vals[0][None, :] * np.exp(1j * np.outer(theta, np.arange(basis.width)))).sum(axis=1)
        cov = np.trapezoid(np.abs(b) ** 2 * np.cos(theta * lag / h) / q, theta) / (2 * np.pi)
        expected, _ = quad(lambda w, t=lag: hp.psd(w) * np.cos(w * t), 0, np.inf, limit=800)
        assert cov == pytest.approx(expected, rel=0.05, abs=0.03 * hp.variance)


SENSOR_ORDER = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer")


@pytest.fixture(scope="module")
def small_irregularity_runs(vehicle):
    """Two IDAS runs on a 6 m curved design with 0.3 mm of alignment and vertical profile (a linearization
    point whose Jacobians move with the waves, as an estimate's do), and with 10 µm more; ``dp``: the
    perturbation's spline coefficients (on ``track1``'s basis)."""
    from auscultador.sensors import ideal_readings
    from auscultador.simulation import Simulator, SolverOptions
    from auscultador.track import Track

    design = curved_design(6.0, s_curve=2.5, l_clothoid=1.5, radius=15.0)
    s = design[:, 0]
    weight = blend_weight(s, 1.3, 0.3)

    def irregularities(amplitude):
        out = np.zeros((len(s), 5))
        out[:, 0] = s
        out[:, 1] = amplitude * weight * np.sin(2 * np.pi * s / 0.6)
        out[:, 4] = amplitude * weight * np.cos(2 * np.pi * s / 0.9)
        return out

    profile = smooth_start_profile(3.5, 1.2, 1.0, 0.5)
    runs = []
    for amplitude in (3e-4, 3e-4 + 1e-5):
        track = Track.from_arrays(design, irregularities(amplitude), profile, blend=False)
        model = au.VehicleModel(vehicle, track)
        res = Simulator(model, SolverOptions(rtol=1e-10, atol=1e-12, compiled=False)).run(t_end=3.5, dt=0.01)
        runs.append((track, model, res))
    (track0, model0, res0), (track1, _, res1) = runs
    y0, y1 = (np.column_stack([ideal_readings(vehicle, r)[k] for k in SENSOR_ORDER]) for r in (res0, res1))
    return {"model": model0, "res": res0, "track1": track1, "dp": track1.p0 - track0.p0, "actual": y1 - y0,
            "dz": res1.s[:, 0] - res0.s[:, 0]}


def _predicted_response(lin, run: dict, dt: float):
    """The readings' (and the slip's) response the linearization ``lin`` predicts to ``run``'s perturbation of
    the irregularities: its jets at the nominal contacts, ordered [contact, order, channel] as the
    linearization, the slip propagated by the exact discretization."""
    from auscultador.identification.problem import slip_transition

    track1, coeffs = run["track1"], run["dp"].reshape(-1, 4)
    dG = np.stack([np.stack([track1.irregularity_basis.evaluate(coeffs, lin.contacts[:, k], o) for o in range(3)],
                            axis=1) for k in range(5)], axis=1).reshape(len(lin.contacts), -1)
    u = np.einsum("ng,ng->n", lin.FG, dG)
    E, G = slip_transition(lin.Fz, dt)
    z = np.zeros((len(lin.contacts), 2))
    for k in range(len(z) - 1):
        z[k + 1] = E[k] @ z[k] + G[k] * 0.5 * (u[k] + u[k + 1])
    return np.einsum("nyz,nz->ny", lin.Hz, z) + np.einsum("nyg,ng->ny", lin.HG, dG), z


def test_linearization_predicts_the_sensors_response_to_a_small_irregularity(vehicle, small_irregularity_runs):
    """The estimator's linear model against the nonlinear one: implicit-function sensitivities of the sensors
    and of the slip dynamics (AD on the model's graph), the slip propagated by the exact discretization,
    predict the sensors' response to 10 µm of alignment and vertical profile that two IDAS runs give."""
    from auscultador.identification.linearization import Linearizer

    run = small_irregularity_runs
    lin = Linearizer(run["model"], compiled=False)(run["model"], run["res"])
    predicted, z = _predicted_response(lin, run, 0.01)
    actual = run["actual"]
    for j, name in enumerate(SENSOR_ORDER):
        scale = np.sqrt(np.mean(actual[:, j] ** 2))
        miss = np.sqrt(np.mean((predicted[:, j] - actual[:, j]) ** 2))
        sigma = vehicle.noise[name].sigma
        if scale > 0.01 * sigma:          # a response the sensor sees: predicted to 1 % (0.01-0.4 % here)
            assert miss < 0.01 * scale, (name, miss / scale)
        else:                             # cross-couplings far below the noise (LVDT, inclinometer here)
            assert miss < 1e-3 * sigma, (name, miss, sigma)
    # the slip itself responds, and the prediction follows it
    dz = run["dz"]
    assert np.sqrt(np.mean((z[:, 0] - dz) ** 2)) < 0.05 * np.sqrt(np.mean(dz**2))


def test_subsampled_linearization_predicts_the_response_as_the_full_one(vehicle, small_irregularity_runs):
    """``linearize_every``: the Jacobians on every 4th sample, interpolated, predict the readings' response to
    the 10 µm irregularity as the per-sample ones do (to 1 % of each response the sensor sees, the same bound as
    the full linearization's against IDAS: 0.04 % here; every 40th sample misses it, 1.5 %), every
    per-sample quantity exact; and the numpy track jets are CasADi's."""
    from auscultador.identification.linearization import Linearizer, track_jets

    run = small_irregularity_runs
    model, res = run["model"], run["res"]
    linearizer = Linearizer(model, compiled=False)
    full = linearizer(model, res)
    sub = linearizer(model, res, every=4)
    for name in ("y", "z", "a", "contacts", "jets", "jets_next"):
        np.testing.assert_array_equal(getattr(sub, name), getattr(full, name), err_msg=name)
    for name in ("Hz", "HG", "Fz", "FG", "Ha", "Fa"):      # exact on the evaluated samples
        np.testing.assert_allclose(getattr(sub, name)[::4], getattr(full, name)[::4], rtol=0, atol=0, err_msg=name)
    p_full, z_full = _predicted_response(full, run, 0.01)
    actual = run["actual"]
    for every, ok in ((4, True), (40, False)):
        lin = sub if every == 4 else linearizer(model, res, every=every)
        p_sub, z_sub = _predicted_response(lin, run, 0.01)
        misses = []
        for j, name in enumerate(SENSOR_ORDER):
            scale = np.sqrt(np.mean(actual[:, j] ** 2))
            if scale > 0.01 * vehicle.noise[name].sigma:
                misses.append(np.sqrt(np.mean((p_sub[:, j] - p_full[:, j]) ** 2)) / scale)
        assert (max(misses) < 0.01) == ok, (every, misses)
    with pytest.raises(ValueError, match="at least 1"):
        linearizer(model, res, every=0)
    # the estimator's rule (every 4th, at most 3 cm apart): every 4th sample at 0.7 m/s, every 2nd at 1.2 m/s,
    # each at 1.8 m/s (10 ms samples), every 4th at rest; the last row always
    from auscultador.identification.linearization import _anchors

    for step, gap in ((0.007, 4), (0.012, 2), (0.018, 1), (0.0, 4)):
        a = _anchors(step * np.arange(41), 4, 0.03)
        assert a[0] == 0 and a[-1] == 40 and set(np.diff(a)[:-1]) == {gap}, (step, a)
    # the jets the linearization reads, against the model's own CasADi function
    adv, G, _ = track_jets(model.track, res.t, res.s[:, 2:])
    adv_c, G_c = model.functions["track_jets"].map(len(res))(res.t, res.s.T, np.zeros((0, len(res))))
    np.testing.assert_allclose(adv, np.asarray(adv_c).T, rtol=1e-10, atol=1e-10)
    G_c = np.asarray(G_c).reshape(10, len(res), 15).transpose(1, 2, 0).reshape(len(res), 5, 3, 10)
    np.testing.assert_allclose(G, G_c, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kind", ["offset", "scale"])
def test_linearization_predicts_the_response_to_the_encoders_scale_and_offset(vehicle, kind):
    """The sensitivities to the advance (through which the encoder's scale κ and offset o act) against two IDAS
    runs whose advance differs by δo = 0.1 mm or δκ = 1e-4: every channel predicted to 1 %."""
    from auscultador.identification.linearization import Linearizer
    from auscultador.identification.problem import slip_transition
    from auscultador.sensors import ideal_readings
    from auscultador.simulation import Simulator, SolverOptions
    from auscultador.track import Track

    design = curved_design(6.0, s_curve=2.5, l_clothoid=1.5, radius=15.0)
    s = design[:, 0]
    irr = np.zeros((len(s), 5))
    irr[:, 0] = s
    w = blend_weight(s, 1.3, 0.3)
    irr[:, 1] = 1e-3 * w * np.sin(2 * np.pi * s / 0.6)
    irr[:, 4] = 1e-3 * w * np.cos(2 * np.pi * s / 0.9)
    prof = smooth_start_profile(3.5, 1.2, 1.0, 0.5)
    eps = 1e-4
    runs = []
    for e in (0.0, eps):
        p = prof.copy()
        if kind == "offset":
            p[:, 0] += e
        else:
            p[:, 0] = 0.5 + (1 + e) * (p[:, 0] - 0.5)
            p[:, 1:3] *= 1 + e
        model = au.VehicleModel(vehicle, Track.from_arrays(design, irr, p, blend=False))
        runs.append((model, Simulator(model, SolverOptions(rtol=1e-10, atol=1e-12, compiled=False)).run(
            t_end=3.5, dt=0.01)))
    (m0, r0), (_, r1) = runs
    names = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer")
    y0, y1 = (np.column_stack([ideal_readings(vehicle, r)[k] for k in names]) for r in (r0, r1))
    lin = Linearizer(m0, compiled=False)(m0, r0)
    jet = np.column_stack([np.interp(r0.t, prof[:, 3], prof[:, i]) for i in range(3)])
    jet[:, 0] -= 0.5
    dadv = np.zeros_like(jet)
    if kind == "offset":
        dadv[:, 0] = eps
    else:
        dadv = eps * jet
    u = np.einsum("na,na->n", lin.Fa, dadv)
    E, G = slip_transition(lin.Fz, 0.01)
    z = np.zeros((len(r0), 2))
    for k in range(len(r0) - 1):
        z[k + 1] = E[k] @ z[k] + G[k] * 0.5 * (u[k] + u[k + 1])
    predicted = np.einsum("nyz,nz->ny", lin.Hz, z) + np.einsum("nya,na->ny", lin.Ha, dadv)
    actual = y1 - y0
    for j, name in enumerate(names):
        scale = np.sqrt(np.mean(actual[:, j] ** 2))
        assert scale > 0, name
        assert np.sqrt(np.mean((predicted[:, j] - actual[:, j]) ** 2)) < 0.01 * scale, name


def test_spikes_and_missing_samples_move_nothing_beyond_their_own(twin, estimate, vehicle, tmp_path):
    """Impact spikes (60σ) on the IMU and LVDT and NaN samples on one channel: the robust loss down-weights the
    spikes, the NaN are missing for their channel only, and the estimate stays within a fraction of its σ."""
    import pandas as pd

    df = pd.read_csv(twin["meas"])
    rng = np.random.default_rng(3)
    rows = rng.choice(np.arange(60, len(df) - 20), 12, replace=False)
    for i, r in enumerate(rows):
        ch = ("imu_ay", "imu_az", "imu_wz", "lvdt")[i % 4]
        df.loc[r, ch] += 60 * vehicle.noise[ch].sigma * (1 if i % 2 else -1)
    df.loc[rows[:5] + 3, "imu_wx"] = np.nan
    path = tmp_path / "spiky.csv"
    df.to_csv(path, index=False)
    est = identify(path, twin["design"], start=0.5, vehicle=vehicle, options=IdentificationOptions(verbose=False))
    fit = est.stats["fit"]
    assert fit["imu_wx"]["missing"] == 5
    assert all(fit[c]["downweighted"] >= 2 for c in ("imu_ay", "imu_az", "imu_wz", "lvdt")), fit
    plain = identify(path, twin["design"], start=0.5, vehicle=vehicle,
                     options=IdentificationOptions(verbose=False, robust=None))

    def moved(e):
        n = min(len(e.s), len(estimate.s))
        return np.quantile(np.abs(e.irregularities[:n] - estimate.irregularities[:n]) / estimate.sigma[:n], 0.95,
                           axis=0)

    robust, lsq = moved(est), moved(plain)
    # 12 spikes of 60σ on a 3 m record: least squares moves alignment by 1-2σ, the robust loss by a fraction
    assert np.all(robust < 1.0) and robust[0] < 0.5 * lsq[0], (robust, lsq)


#: what the worn encoder of worn_encoder_run reads per metre driven
WORN = 1.01


@pytest.fixture(scope="module")
def worn_encoder_run(tmp_path_factory, vehicle):
    """A 14 m run through a clothoid into a 15 m arc, its encoder's wheel 1 % small (it reads 1 % long) and the
    start mark 2 cm off: what a worn wheel and a rough mark do. (The scale's σ on so short a run is 0.2 %: a
    wheel 0.6 % small is at the test's edge, and the 0.2 s advance read it at 2.7 σ.)"""
    root = tmp_path_factory.mktemp("worn")
    design = curved_design(16.0, s_curve=4.0, l_clothoid=2.0, radius=15.0)
    s = design[:, 0]
    irr = ramped_sine_irregularities(s)
    write_track(root / "track", design, irr, smooth_start_profile(14.0, 1.0, 1.5, 0.5))
    model = au.VehicleModel(vehicle, au.load_track(root / "track", blend=False))
    res = au.simulate(model)
    add_sensor_columns(model, res, noise=True, seed=9)
    res.extra["encoder"] = res.extra["encoder"] * WORN
    meas = root / "measurements.csv"
    write_measurements(res, meas)
    (root / "design").mkdir()
    shutil.copy(root / "track" / "trackInput.txt", root / "design" / "trackInput.txt")
    return {"meas": meas, "design": root / "design", "track": model.track, "start": 0.5 + 0.02}


def test_drift_rates_on_auto_go_back_to_the_files_when_the_encoder_is_corrected(worn_encoder_run, vehicle):
    """``drift_rates="auto"``: rates from the data, unless the encoder's test says it must be corrected; then the
    file's (a freer drift trades with the encoder's scale), and the encoder is read as with the file's rates."""
    run = worn_encoder_run
    est = identify(run["meas"], run["design"], start=run["start"], vehicle=vehicle,
                   options=IdentificationOptions(verbose=False, drift_rates="auto", band_sigma_draws=0,
                                                 coloured_sigma_draws=0))
    assert not est.stats["encoder"]["pinned"] and est.stats["drift_rates_reverted"]
    rates = est.stats["bias_drift_rate"]
    assert all(r["rate"] == r["file"] and not r["estimated"] for r in rates.values()), rates
    par = est.stats["sensor_parameters"]
    assert abs(par["encoder_scale"]["value"] - 1 / WORN) < 4 * par["encoder_scale"]["sigma"] + 1e-4
    assert est.stats["converged"]
    with pytest.raises(InputError, match="drift_rates"):
        identify(run["meas"], run["design"], start=run["start"], vehicle=vehicle,
                 options=IdentificationOptions(verbose=False, drift_rates="sometimes"))


def test_a_worn_encoder_is_detected_and_corrected(worn_encoder_run, vehicle):
    """The encoder's scale and the start's error come from where the design's curve begins and how fast the
    yaw rate says the vehicle goes through it: found, kept (far beyond 3σ of a true reading) and the
    irregularities put back where they are."""
    run = worn_encoder_run
    est = identify(run["meas"], run["design"], start=run["start"], vehicle=vehicle,
                   options=IdentificationOptions(verbose=False))
    trusted = identify(run["meas"], run["design"], start=run["start"], vehicle=vehicle,
                       options=IdentificationOptions(verbose=False, estimate_encoder=False))
    enc = est.stats["encoder"]
    assert not enc["pinned"] and max(enc["z"]) > 3
    par = est.stats["sensor_parameters"]
    assert abs(par["encoder_scale"]["value"] - 1 / WORN) < 4 * par["encoder_scale"]["sigma"] + 1e-4
    assert abs(par["encoder_offset"]["value"] + 0.02) < 4 * par["encoder_offset"]["sigma"] + 2e-3

    def error(e):
        c = compare(e, run["track"].irregularities_at(e.s), trim=(1.0, 0.3))
        return c["alignment"]["rms"], c["cross_level"]["rms"]

    (al, cl), (al_t, cl_t) = error(est), error(trusted)
    assert al < 0.5 * al_t and cl < 0.5 * cl_t, (al, al_t, cl, cl_t)
    # where the features stand is known to σ_s(u)² = [u − start, 1] Σ [u − start, 1]ᵀ: between the bounds the
    # scale's and the offset's own σ give, and σ widened by the slope times it
    pos = est.stats["position_sigma"]
    k, o = par["encoder_scale"]["sigma"], par["encoder_offset"]["sigma"]
    reach = est.s[-1] - run["start"]
    assert abs(reach * k - o) - 1e-6 <= pos["end_m"] <= reach * k + o + 1e-6, (pos, k, o)
    assert "position_sigma" not in trusted.stats
    slope = np.gradient(est.irregularities, est.s[1] - est.s[0], axis=0)
    steep = np.abs(slope[:, 0]) > np.percentile(np.abs(slope[:, 0]), 90)
    # on the steepest tenth of the alignment, σ holds at least the slope times the least σ_s
    least = min(pos.values())
    assert np.all(est.sigma[steep, 0] >= np.abs(slope[steep, 0]) * least * 0.999)


def test_a_held_encoder_offset_widens_sigma_by_its_response(twin, estimate, held, vehicle):
    """What a pinned encoder may be off by enters σ through the estimate's response to it, computed from the
    last factorization (the conditional mean's shift, plus the features' shift along the track). For the start
    error that response is what moving ``start`` does to the held problem's fixed point: a finite difference of
    two whole identifications, against the linear algebra."""
    pin = estimate.stats["pinned_sigma"]
    assert pin["parameters"][:2] == ["encoder_scale", "encoder_offset"] and "imu_lag" in pin["parameters"]
    # (1 mm: with the prior amplitudes at the evidence's maximum, MacKay's, alignment's finite difference over
    # 2 mm read its response 0.83 × the linear one, over 1 mm 0.88: the estimate's short waves are not linear in
    # a shift of a few mm; the tolerance's 2e-5 m is 2 % of it)
    d = 1e-3
    moved = identify(twin["meas"], twin["design"], start=0.5 + d, vehicle=vehicle,
                     options=IdentificationOptions(verbose=False, estimate_encoder=False, estimate_delay=False,
                                                   uncertainty=False))
    s = held.s
    inner = (s > s[0] + 0.5) & (s < min(s[-1], moved.s[-1]) - 0.5)
    fd = np.column_stack([np.interp(s[inner], moved.s, moved.irregularities[:, i]) - held.irregularities[inner, i]
                          for i in range(4)]) / d
    fd_rms = np.sqrt(np.mean(fd**2, axis=0))
    resp = np.array(list(pin["response_rms"]["encoder_offset"].values()))
    # the irregularities' response to a start error is mostly their slope: of the order of their amplitude
    # over their wavelength (1e-4..1e-3 here), far from zero
    assert np.all(fd_rms > 1e-5), fd_rms
    assert np.all(np.abs(resp / fd_rms - 1) < 0.15), (resp, fd_rms)
    # what the pin may be off by (Σ + δδᵀ under the test's posterior) is at least the test's own variance
    m = np.array(pin["second_moment"])
    enc = estimate.stats["encoder"]
    assert m[1, 1] >= enc["offset_sigma"] ** 2 * (1 - 1e-9) and m[0, 0] >= enc["scale_sigma"] ** 2 * (1 - 1e-9)


def test_a_lagging_inclinometer_is_fitted_to_its_noise(vehicle, tmp_path):
    """An inclinometer with a first-order lag of 40 ms (its reading the lag of the true one, its noise after
    it): the lag is found, the inclinometer's residual after the step is its noise, and cross level's short
    waves (0.15 m: 7 Hz at this speed, where the lag halves them) are estimated as well as the lag allows. Its
    rows are lagged (``lag_rows``: the basis where the contacts were over the lag's span). With lag-free rows
    the step trusts the inclinometer in the waves its lag takes out: taking the step's change through the lag
    afterwards (``lag_post``) fits the residual but leaves the 0.15 m waves biased towards the lag's halving
    (28 µm RMS here); with neither, the residual stays 7 σ, empirical Bayes widens the inclinometer's σ as much
    and the waves come from the IMU alone. With the rows lagged the residual is the inclinometer's noise and the
    waves' error is that of the IMU-only estimate (1.8 µm RMS both), with the inclinometer still in the fit."""
    from auscultador.identification import sensor_model as sm
    from auscultador.sensors import ideal_readings

    design = curved_design(6.0, s_curve=7.0)
    s = design[:, 0]
    irr = sine_irregularities(s)
    # cross level waves of 0.15 m too, which the nominal runs leave out (7 Hz at this speed, where the lag
    # halves them): their 89 µm RMS would make the nominal runs keep them (nominal_short_wave_rms), so the test
    # holds them out (nominal_short_wave_rms=None) to see the rows' lag at work in the step alone
    irr[:, 2] += 2e-4 * np.sin(2 * np.pi * s / 0.15)
    irr[:, 1:] *= blend_weight(s, 1.5, 0.4)[:, None]
    path, folder, _, res = simulated_record(tmp_path, vehicle, design, irr, smooth_start_profile(4.5, 1.0, 1.5, 0.5),
                                            biases=BIASES)
    meas = Measurements.from_csv(path)
    ideal = np.asarray(ideal_readings(vehicle, res)["inclinometer"], dtype=float)
    assert len(ideal) == len(meas.t)
    channels = dict(meas.channels)
    channels["inclinometer"] = channels["inclinometer"] + sm.first_order_lag(ideal, 0.04, meas.dt) - ideal
    lagged = Measurements(t=meas.t, channels=channels)
    fit, lag, err = {}, {}, {}
    variants = {"rows": {}, "post": {"lag_rows": False}, "free": {"lag_rows": False, "lag_post": False}}
    for name, opts in variants.items():
        # the encoder held at its nominal values where its test holds it: on 6 m its odds are e^0.7, and the
        # average over both hypotheses (pinned_value="averaged") moves 0.15 m waves by 4 % of their length
        est = identify(lagged, folder, start=0.5, vehicle=vehicle,
                       options=IdentificationOptions(verbose=False, uncertainty=False, nominal_short_wave_rms=None,
                                                     pinned_value="nominal", **opts))
        fit[name] = est.stats["fit"]["inclinometer"]["rms"]
        lag[name] = est.stats["sensor_parameters"]["inclinometer_lag"]
        # the short waves' error, away from the run's ends
        short = band_pass(est.s, est.irregularities[:, 1] - np.interp(est.s, s, irr[:, 2]), (0.1, 0.3))
        err[name] = float(np.sqrt(np.mean(short[(est.s > 2.0) & (est.s < 3.6)] ** 2)))
    assert abs(lag["rows"]["value"] - 0.04) < 3 * lag["rows"]["sigma"] + 2e-3, lag
    assert 0.7 < fit["rows"] < 1.3, fit
    assert fit["free"] > 1.2 * fit["rows"] and fit["post"] < 0.5 * fit["free"], fit
    assert err["rows"] < 0.25 * err["post"] and err["rows"] < 1.25 * err["free"] and err["rows"] < 3e-6, (err, fit)


def test_frontal_and_banded_solvers_give_the_same_estimate(twin, estimate, vehicle):
    """The frontal elimination is the banded Cholesky in another order: the same estimate, parameters and σ
    (the band-passed σ, from posterior draws through each factor, agree in their RMS). Compared with every
    sample's Jacobians: with every 4th (the default) the two solvers' last Gauss–Newton steps differ by 1 % of
    their 1 µm, and their estimates by 2e-8 m, as the sub-sampling moves the estimate itself."""
    assert estimate.stats["iterations"][-1]["bandwidth"] > 0
    exact = {solver: identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                              options=IdentificationOptions(verbose=False, solver=solver, linearize_every=1))
             for solver in ("frontal", "banded")}
    ref, estimate = exact["banded"], exact["frontal"]
    # (5 nm: the prior amplitudes come from each factor's covariances through MacKay's α² = cᵀQc/γ, which passes
    # their rounding on n/γ-fold (2.5 for gauge): with EM the two estimates agreed within 1 nm, with it the
    # largest difference is 1.01 nm)
    np.testing.assert_allclose(ref.irregularities, estimate.irregularities, rtol=0, atol=5e-9)
    np.testing.assert_allclose(ref.sigma, estimate.sigma, rtol=1e-3)
    for name, v in ref.band_sigma.items():
        rms = np.sqrt(np.mean(v**2, axis=0)) / np.sqrt(np.mean(estimate.band_sigma[name] ** 2, axis=0))
        np.testing.assert_allclose(rms, 1.0, atol=0.2)           # 100 draws each, a 6 m run
    # (a held encoder, σ 0, is held at nominal + a share of its test's reading, which the two solvers' factors
    # read alike to 1e-9)
    for name, p in ref.stats["sensor_parameters"].items():
        assert p["value"] == pytest.approx(estimate.stats["sensor_parameters"][name]["value"],
                                           abs=max(1e-3 * p["sigma"], 1e-8))


# ---- a nominal run's failure stays local (issue 20, item 3) ---------------------------------------------------
@pytest.fixture()
def inject_failure(monkeypatch):
    """``identify`` as the command calls it, with ``IdentificationOptions.inject_failure`` set to
    ``holder["hook"]`` (the test hook that makes the nominal runs fail where and when it says)."""
    from dataclasses import replace

    import auscultador.identification as ident

    real = ident.identify
    holder = {"hook": None}

    def wrapped(measurements, track, start, vehicle=None, options=None, **kw):
        return real(measurements, track, start, vehicle=vehicle,
                    options=replace(options or IdentificationOptions(), inject_failure=holder["hook"]), **kw)

    monkeypatch.setattr(ident, "identify", wrapped)
    return holder


def _cli(argv) -> tuple[int, str]:
    import contextlib
    import io

    from auscultador.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(a) for a in argv])
    return code, err.getvalue()


def test_a_section_whose_nominal_run_fails_is_left_out_and_the_rest_estimated(twin, estimate, held, vehicle,
                                                                               tmp_path, inject_failure):
    """The second nominal run fails (and fails again on its retry) when the vehicle reaches s = 2.40 m: the
    stretch under the vehicle is left out, marked valid = 0 with the prior's σ, named in a warning, and the rest
    is estimated as without the failure; the command exits 0."""
    import json

    assert estimate.stats["encoder"]["pinned"]
    inject_failure["hook"] = (1, 2.40, 2.45)
    out, sig = tmp_path / "est.csv", tmp_path / "sigma.csv"
    # the encoder trusted (the undisturbed estimate's "auto" pinned it: the same fixed point): leaving a metre of
    # this 3 m run out moves the "auto" test from 2.0 to 3.3 sigma, across its threshold (as masking those samples
    # does with no failure at all), and a free encoder scale moves every feature of the run
    code, err = _cli(["identify", "--measurements", twin["meas"], "--track", twin["design"], "--start", "0.5",
                      "--out", out, "--uncertainty", sig, "--encoder", "trust", "--report", tmp_path / "report",
                      "--format", "png", "--dpi", "30", "--quiet"])
    assert code == 0, err
    meta = json.loads((tmp_path / "est.csv.json").read_text())
    (section,) = meta["stats"]["invalid_sections"]
    lo, hi = section["s_from"], section["s_to"]
    assert lo < 2.40 and hi > 2.45 and hi - lo < 1.3, section      # the vehicle's footprint about the failure
    assert f"s = {lo:.3f} .. {hi:.3f} m not estimated" in err
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert meta["stats"]["nominal_failures"][0]["recovered"] == "left out"
    assert "valid" in meta["columns"] and meta["stats"]["converged"]
    lines = out.read_text().splitlines()
    assert lines[0] == "s,alignment,cross_level,gauge,vertical,valid"
    est = type(estimate).from_csv(out)
    s = est.s
    assert np.array_equal(~est.valid, (s >= lo - 1e-9) & (s <= hi + 1e-9))
    # the report says so (its first and last grid rows), and reports no exceedance there
    first, last = s[~est.valid][[0, -1]]
    assert any(f"s = {first:.3f} .. {last:.3f} m" in note for note in summary["notes"] if "not estimated" in note)
    assert not any(lo <= r["peak_position"] <= hi for r in summary["exceedances"])
    # σ of the rows not estimated is the prior's (its stationary σ at the estimated amplitude)
    sigma = np.loadtxt(sig, delimiter=",", skiprows=1)[:, 1:5]
    prior = track_class_prior("erri_b176_high", 10.0, {"alignment": 15.0, "cross_level": 15.0, "gauge": 15.0,
                                                        "vertical": 10.0}, 0.1, highpass=True)
    amp = np.array([meta["stats"]["prior_amplitude"][c] for c in ("alignment", "cross_level", "gauge", "vertical")])
    prior_sd = np.array([np.sqrt(prior[c].variance) for c in prior]) * amp
    np.testing.assert_allclose(sigma[~est.valid], np.broadcast_to(prior_sd, sigma[~est.valid].shape), rtol=1e-6)
    n = min(len(s), len(estimate.s))
    assert np.allclose(s[:n], estimate.s[:n])
    # (vertical: 3.2e-4 against up to 1.1e-4 near the run's end, where the undisturbed estimate has least data
    # and its coloured share is drawn: 2.97-3.1x from one set of draws to another)
    # (against the σ the encoder trusted gives: --encoder trust here)
    assert np.all(sigma[:n][~est.valid[:n]] > 2.5 * held.sigma[:n][~est.valid[:n]])
    # elsewhere, against the undisturbed estimate in its σ
    z = np.abs(est.irregularities[:n] - estimate.irregularities[:n]) / estimate.sigma[:n]
    before, after = est.valid[:n] & (s[:n] < lo), est.valid[:n] & (s[:n] > hi)
    assert np.all(z[before].max(axis=0) < 1.0), z[before].max(axis=0)
    # the directly measured gauge stays within 0.1 σ (the target); so do alignment and vertical profile ahead of
    # the section, up to an offset and a slope: a stretch without data breaks the inertial chain, and those two are
    # what inertial sensors cannot see (they fall back to the prior beyond the gap)
    assert np.quantile(z[after, 2], 0.95) < 0.1 and np.quantile(z[before, 2], 0.95) < 0.1
    assert z[after, 1].max() < 1.0
    d = est.irregularities[:n][after] - estimate.irregularities[:n][after]
    trend = np.polynomial.polynomial.polyval(s[:n][after], np.polynomial.polynomial.polyfit(s[:n][after], d, 1)).T
    zd = np.abs(d - trend) / estimate.sigma[:n][after]
    assert zd[:, 0].max() < 0.5 and zd[:, 3].max() < 0.5, zd.max(axis=0)


def test_a_failure_everywhere_is_exit_3_and_a_retry_that_works_leaves_nothing_out(twin, vehicle, tmp_path,
                                                                                   inject_failure):
    """Nothing can be estimated when every nominal run of an iteration fails wherever the vehicle is: exit 3,
    only the partial file, every row valid = 0; a failure only the first try meets is recovered by the retry."""
    import json

    inject_failure["hook"] = (1, 0.0, 10.0)
    out = tmp_path / "est.csv"
    code, err = _cli(["identify", "--measurements", twin["meas"], "--track", twin["design"], "--start", "0.5",
                      "--out", out, "--quiet"])
    assert code == 3 and "nothing could be estimated" in err, err
    partial = tmp_path / "est.partial.csv"
    assert not out.exists() and partial.exists()
    from auscultador.identification import IdentificationResult

    back = IdentificationResult.from_csv(partial)
    assert not back.valid.any()
    assert json.loads((tmp_path / "est.partial.csv.json").read_text())["stats"]["valid_fraction"] == 0.0
    # the retry (faded estimate, tighter tolerances) goes through: nothing is left out
    est = identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                   options=IdentificationOptions(verbose=False, uncertainty=False, inject_failure=(1, 2.40, 2.45, 1)))
    assert est.valid.all() and est.stats["converged"]
    assert [f["recovered"] for f in est.stats["nominal_failures"]] == ["retry"]


def test_a_pieced_nominal_run_costs_the_estimate_no_more_than_the_samples_left_out(twin, vehicle):
    """The run made of pieces around a failed stretch (its rows held on the constraints, a restart past it) gives
    the estimate that the same samples left out of whole integrated runs give: what the rest of the estimate loses
    is those samples' data, nothing of the way the failure is handled (measured: within 0.06 σ)."""
    from dataclasses import replace

    from auscultador.identification.estimator import Identifier
    from auscultador.io.track_files import read_track_input

    meas = Measurements.from_csv(twin["meas"])
    design = read_track_input(twin["design"] / "trackInput.txt")
    # the encoder trusted: its "auto" test sits near its threshold on this 3 m run and may flip either way
    opts = IdentificationOptions(verbose=False, estimate_encoder=False, band_sigma_draws=0, coloured_sigma_draws=0)
    failed = Identifier(vehicle, design, 0.5, meas, replace(opts, inject_failure=(1, 2.40, 2.45)),
                        source=twin["design"])
    a = failed.run()
    assert failed.excluded.any() and not a.valid.all()
    masked = Identifier(vehicle, design, 0.5, meas, opts, source=twin["design"])
    masked.present &= ~failed.excluded[:, None]
    b = masked.run()
    assert a.stats["converged"] and b.stats["converged"], [[r["step"] for r in x.stats["iterations"]] for x in (a, b)]
    n = min(len(a.s), len(b.s))
    z = np.abs(a.irregularities[:n] - b.irregularities[:n]) / b.sigma[:n]
    assert np.all(z[a.valid[:n]].max(axis=0) < 0.1), z[a.valid[:n]].max(axis=0)


@pytest.mark.filterwarnings("ignore::auscultador.vehicle.feasibility.FeasibilityWarning")   # the spike's, on purpose
def test_a_real_idas_failure_on_a_wild_iterate_is_recovered_by_the_retry(twin, vehicle):
    """What an outlier leaves: an iterate with a cross-level spike at s = 2.4 m on which IDAS's Newton iteration
    fails when the vehicle reaches it. The retry, with the iterate faded out under the vehicle there and tighter
    tolerances, goes through; the iterate it linearizes about is the faded one, unchanged elsewhere."""
    from auscultador.identification import estimator as est
    from auscultador.io.track_files import read_track_input

    meas = Measurements.from_csv(twin["meas"])
    design = read_track_input(twin["design"] / "trackInput.txt")
    ident = est.Identifier(vehicle, design, 0.5, meas, IdentificationOptions(verbose=False), source=twin["design"])
    basis = IntegratedBasis.covering(0.3, 4.3, 0.025, est.MARGIN)
    rng = np.random.default_rng(7)
    d = np.cumsum(1e-4 * basis.h * rng.normal(size=(basis.n, 4)), axis=0)        # 0.1 mm of noise
    j0 = int(np.searchsorted(basis.centres, 2.4))
    d[j0, 1] += 0.3 * basis.h                                                       # the spike
    state = est._State(coeffs=d, params=ident.sensor_prior.mean.copy(), amplitude=np.ones(4), drift=np.zeros((0, 7)))
    with pytest.raises(au.SimulationError, match="Newton"):
        ident.nominal_run(ident._irregularity_samples(basis, d, state.params), state.params)
    model, res, ran, left_out = ident._nominal(basis, state, 1)
    assert not left_out and len(res) == len(meas.t)
    (event,) = ident.failures
    assert event["recovered"] == "retry" and event["s_from"] < 2.4 < event["s_to"]
    s = np.linspace(0.8, 4.0, 3201)
    reach = 0.5 * (basis.width - 1) * basis.h                # a coefficient's reach from its centre
    inner = (s > event["s_from"] + est.FAILURE_RAMP + reach) & (s < event["s_to"] - est.FAILURE_RAMP - reach)
    outer = (s < event["s_from"] - reach) | (s > event["s_to"] + reach)
    x0, x1 = basis.evaluate(d, s), basis.evaluate(ran.coeffs, s)
    np.testing.assert_allclose(x1[outer], x0[outer], rtol=0, atol=1e-12)
    assert np.abs(x1[inner]).max() < 1e-12
    assert np.abs(x1[:, 1]).max() < 0.05 * np.abs(x0[:, 1]).max(), (np.abs(x1[:, 1]).max(), np.abs(x0[:, 1]).max())


def test_the_loggers_delay_is_the_motion_driven_by_the_advance_it_lags(vehicle):
    """The logger's delay ``imu_lag`` enters the advance (``Estimator._profile``): a run driven by the encoder's
    jet at t − τ reads, at t, what the undelayed run read at t − τ (the dynamics do not depend on time itself),
    for every channel, with an exact τ of two samples; and the delay's column of ``predict`` (−ẏ) gives two
    IDAS runs' difference for δτ = ±0.2 ms to 3 % (2.2 % on imu_az: what its 10–20 Hz content leaves of the
    fourth-order stencil; 4.8 % with second-order differences). Reading the measurements later by interpolation
    instead (the model before) halves white noise at half a sample, and the fit chose that: 5.4 ms for a true
    10 ms."""
    from auscultador.identification import Measurements
    from auscultador.identification import sensor_model as sm
    from auscultador.identification.estimator import advance_profile, delayed_jet, encoder_spline
    from auscultador.sensors import ideal_readings
    from auscultador.simulation import Simulator, SolverOptions
    from auscultador.track import Track

    design = curved_design(6.0, s_curve=2.5, l_clothoid=1.5, radius=15.0)
    s = design[:, 0]
    irr = np.zeros((len(s), 5))
    irr[:, 0] = s
    w = blend_weight(s, 1.3, 0.3)
    irr[:, 1] = 1e-3 * w * np.sin(2 * np.pi * s / 0.6)
    irr[:, 2] = 5e-4 * w * np.sin(2 * np.pi * s / 0.45)
    irr[:, 4] = 1e-3 * w * np.cos(2 * np.pi * s / 0.9)
    dt = 0.01
    prof = smooth_start_profile(3.5, 1.2, 1.0, 0.5, dt=dt)
    t = prof[:, 3]
    enc = prof[:, 0] - 0.5
    meas = Measurements(t=t, channels={"encoder": enc})
    spline = encoder_spline(meas, 0.1)
    names = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer")

    def readings(tau):
        p = advance_profile(delayed_jet(spline, t, tau), t, 0.5)
        model = au.VehicleModel(vehicle, Track.from_arrays(design, irr, p, blend=False))
        res = Simulator(model, SolverOptions(rtol=1e-10, atol=1e-12, compiled=False)).run(t_end=t[-1], dt=dt)
        return np.column_stack([ideal_readings(vehicle, res)[k] for k in names])

    # before the record the vehicle stood at rest, after it it goes on: the jet's extrapolation
    jet0, early, late = (delayed_jet(spline, t, d) for d in (0.0, 0.05, -0.05))
    assert np.allclose(early[:5, 1:], [jet0[0, 1], 0.0], atol=1e-12) and abs(jet0[0, 1]) < 1e-3
    assert np.allclose(early[:5, 0], jet0[0, 0] - jet0[0, 1] * (0.05 - t[:5]), atol=1e-12)
    assert np.allclose(late[-1], [jet0[-1, 0] + 0.05 * jet0[-1, 1], jet0[-1, 1], 0.0], atol=1e-12)
    assert np.allclose(early[10:], np.column_stack([spline[0].evaluate(spline[1], t[10:] - 0.05, nu)[:, 0]
                                                     for nu in range(3)]), atol=1e-12)
    y0, y2 = readings(0.0), readings(2 * dt)
    for j, name in enumerate(names):
        scale = np.sqrt(np.mean(y0[:, j] ** 2)) + 1e-12
        # past the record's first 0.1 s, where the spline's edge and the rest before it meet
        assert np.abs(y2[12:, j] - y0[10:-2, j]).max() < 1e-3 * scale, name
    h = 2e-4
    params = np.zeros(sm.N_PARAMETERS)
    params[sm.I_ENC_SCALE] = 1.0
    _, J = sm.predict(y0, params, dt)
    actual = 0.5 * (readings(h) - readings(-h))[10:]
    rel = {}
    for j, name in enumerate(names):
        scale = np.sqrt(np.mean(actual[:, j] ** 2))
        assert scale > 0, name
        rel[name] = np.sqrt(np.mean((J[10:, j, sm.I_IMU_LAG] * h - actual[:, j]) ** 2)) / scale
    assert max(rel.values()) < 0.03, rel


def test_the_vehicles_friction_is_estimated_where_the_guide_follows_a_curve(tmp_path, vehicle):
    """A vehicle whose support wheel grips 10 % less than its file says: vehicle_friction reads it (the column is
    a difference of the nominal run, so this is the only check that it has the sign and size of the physics)."""
    design = curved_design(10.0, s_curve=2.5, l_clothoid=1.5, radius=8.0)
    s = design[:, 0]
    irr = ramped_sine_irregularities(s, 3e-4)
    meas, folder, _, _ = simulated_record(tmp_path, vehicle, design, irr, smooth_start_profile(8.0, 1.1, 1.5, 0.5),
                                          seed=9, true_vehicle=vehicle.scaled(friction=0.9))
    est = identify(meas, folder, start=0.5, vehicle=vehicle,
                   options=IdentificationOptions(verbose=False, uncertainty=False))
    f = est.stats["sensor_parameters"]["vehicle_friction"]
    assert f["estimated"] and f["sigma"] < 0.3 * f["prior_sigma"]         # the data, not the prior
    assert abs(f["value"] - (-0.1)) < 3 * f["sigma"] + 0.01, f


def test_the_loggers_delay_is_kept_only_where_the_data_show_one(twin, estimate, vehicle):
    """``estimate_delay="auto"``: on sensors read at their stamps the delay is held at zero (one-sided: a
    logger's filter delays, it never advances), so the estimate is the held one; the same record with its
    analog channels read 30 ms late (three samples) keeps a delay, near 30 ms, and places the irregularities
    better than holding it at zero does."""
    from auscultador.identification import Measurements

    assert estimate.stats["delay"]["pinned"]
    assert estimate.stats["sensor_parameters"]["imu_lag"]["value"] == 0.0
    meas = twin["meas"] if isinstance(twin["meas"], Measurements) else Measurements.from_csv(twin["meas"])
    k = 3
    late = {name: (v if name == "encoder" else np.concatenate([np.full(k, v[0]), v[:-k]]))
            for name, v in meas.channels.items()}
    delayed = Measurements(t=meas.t, channels=late)
    opts = dict(verbose=False, band_sigma_draws=0, coloured_sigma_draws=0, undo_slips=False)
    auto = identify(delayed, twin["design"], start=0.5, vehicle=vehicle, options=IdentificationOptions(**opts))
    held = identify(delayed, twin["design"], start=0.5, vehicle=vehicle,
                    options=IdentificationOptions(estimate_delay=False, **opts))
    d = auto.stats["delay"]
    assert not d["pinned"] and abs(d["value"] - k * meas.dt) < 3 * d["sigma"], d

    def error(e):
        c = compare(e, twin["track"].irregularities_at(e.s), trim=(1.0, 0.3))
        return max(c[n]["rms"] for n in ("alignment", "vertical", "cross_level"))

    assert error(auto) < 0.8 * error(held), (error(auto), error(held))


def test_a_slip_is_found_through_a_smoother_advance(twin, vehicle):
    """With the advance's spline at 0.2 s (``encoder_spacing``, which spreads a slip's edge), the slip detector
    reads the imu_ax residual as the 0.1 s spline leaves it (``estimator.SLIP_SPACING``): the twin's 0.6 s, 2 %
    slip is found where it is, its ratio read."""
    from auscultador.identification import Measurements

    meas = twin["meas"] if isinstance(twin["meas"], Measurements) else Measurements.from_csv(twin["meas"])
    enc = np.asarray(meas.channels["encoder"], dtype=float)
    inc = np.diff(enc, prepend=enc[0])
    slipped = np.cumsum(np.where((meas.t > 2.6) & (meas.t <= 3.2), 1.02 * inc, inc)) + enc[0]
    bad = Measurements(t=meas.t, channels={**meas.channels, "encoder": slipped})
    est = identify(bad, twin["design"], start=0.5, vehicle=vehicle,
                   options=IdentificationOptions(verbose=False, band_sigma_draws=0, coloured_sigma_draws=0,
                                                 estimate_encoder=False, encoder_spacing=0.2))
    (slip,) = est.stats["encoder_slips"]
    assert abs(slip["t_start"] - 2.6) < 0.1 and abs(slip["t_end"] - 3.2) < 0.1, slip
    assert abs(slip["ratio"] - 0.02) < max(3 * slip["ratio_sigma"], 0.002), slip


def test_an_encoder_that_slips_for_a_moment_is_found_and_undone(twin, estimate, vehicle):
    """The twin's encoder reading 2 % long for 0.6 s (a wheel slipping) leaves every feature after it 11 mm
    off: the imu_ax residual shows the episode (the predicted acceleration's pulses at its edges, which the
    accelerometer has not), its ratio is read, the reading corrected and the record estimated again, and the
    irregularities come back where they are. A record without a slip shows none."""
    from auscultador.identification import Measurements

    assert estimate.stats["encoder_slips"] == []
    meas = twin["meas"] if isinstance(twin["meas"], Measurements) else Measurements.from_csv(twin["meas"])
    enc = np.asarray(meas.channels["encoder"], dtype=float)
    inc = np.diff(enc, prepend=enc[0])
    inside = (meas.t > 2.6) & (meas.t <= 3.2)
    slipped = np.cumsum(np.where(inside, 1.02 * inc, inc)) + enc[0]
    bad = Measurements(t=meas.t, channels={**meas.channels, "encoder": slipped})
    opts = dict(verbose=False, band_sigma_draws=0, coloured_sigma_draws=0, estimate_encoder=False)
    fixed = identify(bad, twin["design"], start=0.5, vehicle=vehicle, options=IdentificationOptions(**opts))
    kept = identify(bad, twin["design"], start=0.5, vehicle=vehicle,
                    options=IdentificationOptions(undo_slips=False, **opts))
    (slip,) = fixed.stats["encoder_slips"]
    assert abs(slip["ratio"] - 0.02) < max(3 * slip["ratio_sigma"], 0.002), slip
    # the estimate that found the slip computes no σ (it is thrown away); the one after the slip's undoing does
    assert fixed.sigma is not None and "uncertainty_skipped" not in fixed.stats
    from auscultador.identification.estimator import Identifier
    from auscultador.io.track_files import TRACK_INPUT, read_track_input

    probe = Identifier(vehicle, read_track_input(twin["design"] / TRACK_INPUT), 0.5, bad,
                       IdentificationOptions(**opts), source=twin["design"])
    probe.slip_probe = True
    first = probe.run()
    assert first.sigma is None and "encoder slips" in first.stats["uncertainty_skipped"]
    # it stopped where it found them (after the second step), not at convergence
    assert first.stats["slips_found_after"] == 2 and len(first.stats["iterations"]) == 2, first.stats["iterations"]
    assert abs(slip["t_start"] - 2.6) < 0.1 and abs(slip["t_end"] - 3.2) < 0.1, slip
    excess = float(slipped[-1] - enc[-1])
    assert abs(slip["excess_m"] - excess) < 0.15 * excess, (slip, excess)

    def error(e):
        c = compare(e, twin["track"].irregularities_at(e.s), trim=(1.0, 0.3))
        return max(c[n]["rms"] for n in ("alignment", "vertical", "cross_level"))

    # most of what the slip cost is given back (the twin read true: its own error is the floor)
    floor = error(estimate)
    assert error(fixed) - floor < 0.3 * (error(kept) - floor), (error(fixed), error(kept), floor)
    # the second estimate takes the first's prior amplitudes (no EM sweeps of its own), and it is the estimate of
    # the corrected record made afresh but for a small part of its error
    from auscultador.identification.slips import undo_slips

    assert "amplitude" in fixed.stats["reused_from_slipped_estimate"]
    assert fixed.stats["iterations"][0]["amplitude_sweeps"] == 0
    np.testing.assert_allclose(fixed.stats["iterations"][0]["amplitude"], np.round(probe.reusable["amplitude"], 3))
    corrected = Measurements(t=meas.t, channels={**bad.channels, "encoder": undo_slips(
        meas.t, np.asarray(bad.channels["encoder"], dtype=float), probe.encoder_slips())})
    afresh = identify(corrected, twin["design"], start=0.5, vehicle=vehicle,
                      options=IdentificationOptions(undo_slips=False, **opts))
    assert "reused_from_slipped_estimate" not in afresh.stats
    assert afresh.stats["iterations"][0]["amplitude_sweeps"] > 0
    trim = (afresh.s > afresh.s[0] + 1.0) & (afresh.s < afresh.s[-1] - 0.3)
    diff = np.sqrt(np.mean((fixed.irregularities[trim] - afresh.irregularities[trim]) ** 2, axis=0))
    # 6 % measured (alignment; 2 % before the irregularities rode with the delay's step), and no worse for it
    assert diff.max() < 0.1 * error(afresh), (diff, error(afresh))
    assert error(fixed) < 1.05 * error(afresh), (error(fixed), error(afresh))


@pytest.fixture(scope="module")
def held(twin, vehicle):
    """The twin identified with the encoder trusted and no delay: what "auto" pins them to, from the start."""
    return identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                    options=IdentificationOptions(verbose=False, estimate_encoder=False, estimate_delay=False))


@pytest.fixture(scope="module")
def estimate_nominal(twin, vehicle):
    """The twin identified as by default, but with a held encoder held at the nominal values themselves."""
    return identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                    options=IdentificationOptions(verbose=False, pinned_value="nominal"))


def test_a_pinned_encoder_and_delay_land_where_trusting_them_does(twin, estimate_nominal, held, vehicle):
    """"auto" pins the encoder after the first step and the delay once settled, each from the conditional mean
    of the last linear step (:meth:`Identifier._condition_on_pins`; at convergence that linearization solved
    again with the pin, its σ the held problem's): the estimate is then the fixed point of the
    problem with them held, as trusting the encoder and holding the delay from the start gives, to within the
    convergence tolerance (2e-5 m), not a point one step short of it (the encoder held at its nominal values:
    ``pinned_value="nominal"``)."""
    estimate = estimate_nominal
    assert estimate.stats["encoder"]["pinned"] and estimate.stats["delay"]["pinned"]
    assert held.stats["converged"] and estimate.stats["converged"]
    assert np.allclose(estimate.s, held.s)
    gap = np.abs(estimate.irregularities - held.irregularities).max()
    assert gap < 2e-5, gap
    # σ is the held problem's widened by what the pins may be off by (Identifier._pinned_sigma), to within the
    # coloured draws' Monte Carlo spread (a few percent here)
    est_sd, held_sd = np.asarray(estimate.sigma), np.asarray(held.sigma)
    assert np.all(est_sd >= 0.95 * held_sd), (est_sd / held_sd).min()
    gained = np.array(list(estimate.stats["pinned_sigma"]["gained"].values()))
    ratio = np.mean(est_sd**2, axis=0) / (np.mean(held_sd**2, axis=0) + gained**2)
    assert np.abs(ratio - 1).max() < 0.1, ratio
    # and the conditioning is not a no-op: the first step's free encoder moved the estimate by more than that
    first = estimate.stats["iterations"][0]
    assert abs(first["encoder_scale"] - 1.0) > 0 or abs(first["encoder_offset"]) > 0


def test_a_held_encoder_is_held_at_its_mean_over_both_hypotheses(estimate, estimate_nominal):
    """``pinned_value="averaged"`` (the default) holds an encoder the test could not tell from a true one at
    nominal + (1 − p) × its reading's miss, p the posterior probability of a true reading from the test's log
    odds; ``"nominal"`` at scale 1 and offset 0. The final estimate is the held problem's either way, and the
    two differ by what the held values' difference moves."""
    enc = estimate.stats["encoder"]
    assert enc["pinned"] and np.isfinite(enc["log_odds_true"])
    alt = 1.0 / (1.0 + np.exp(enc["log_odds_true"]))
    miss = np.array([enc["scale"] - 1.0, enc["offset"]])
    assert np.all(np.abs(miss) > 0)
    # the stats' odds are rounded to 0.01: 1 % on the share
    np.testing.assert_allclose(np.array(enc["held_at"]) - [1.0, 0.0], alt * miss, rtol=0.011)
    assert estimate_nominal.stats["encoder"]["held_at"] == [1.0, 0.0]
    assert estimate.stats["converged"] and estimate_nominal.stats["converged"]
    # a scale moved by δκ and a start by δo move the features by at most |δκ| × the run + |δo|; each irregularity
    # moves by at most its largest slope times that, with the convergence tolerance on top
    shift = np.abs(alt * miss[0]) * (estimate.s[-1] - estimate.s[0]) + np.abs(alt * miss[1])
    slope = np.abs(np.gradient(estimate_nominal.irregularities, estimate.s, axis=0)).max(axis=0)
    gap = np.abs(estimate.irregularities - estimate_nominal.irregularities).max(axis=0)
    assert np.all(gap <= 1.5 * slope * shift + 4e-5), (gap, slope * shift)


def test_a_held_parameter_widens_sigma_by_the_odds_that_it_is_wrong(twin, estimate, vehicle):
    """With ``pinned_weight="odds"`` each held block's second moment enters σ² times the posterior probability
    that the held value is wrong, 1/(1 + e^log_odds) from its test's odds: σ² is the squared miss averaged over
    both hypotheses. ``"full"`` (the default) takes weight 1: the same estimate, σ gaining more, by no less than
    the smallest weight and no more than the largest allows (σ² gains a positive sum over the blocks)."""
    from auscultador.identification.posterior import alternative_probability

    assert alternative_probability(0.0) == 0.5 and alternative_probability(np.inf) == 0.0
    assert alternative_probability(np.log(3.0)) == pytest.approx(0.25)
    full = estimate.stats["pinned_sigma"]
    assert full["weights"] == [1.0] * len(full["parameters"])
    odds = identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                    options=IdentificationOptions(verbose=False, pinned_weight="odds"))
    pin = odds.stats["pinned_sigma"]
    enc, dl = odds.stats["encoder"], odds.stats["delay"]
    assert enc["pinned"] and dl["pinned"] and enc["log_odds_true"] > 0 and dl["log_odds_none"] > 0
    # the stats' odds are rounded to 0.01
    want = {"encoder_scale": 1 / (1 + np.exp(enc["log_odds_true"])),
            "encoder_offset": 1 / (1 + np.exp(enc["log_odds_true"])), "imu_lag": 1 / (1 + np.exp(dl["log_odds_none"]))}
    weights = dict(zip(pin["parameters"], pin["weights"], strict=True))
    for name, w in want.items():
        assert weights[name] == pytest.approx(w, rel=0.01), (name, weights)
    np.testing.assert_array_equal(odds.irregularities, estimate.irregularities)
    g_odds = np.array(list(pin["gained"].values()))
    g_full = np.array(list(full["gained"].values()))
    w = np.array(pin["weights"])
    assert np.all(g_full > 0) and np.all(g_odds < g_full)
    assert np.all(g_odds**2 >= 0.999 * w.min() * g_full**2) and np.all(g_odds**2 <= 1.001 * w.max() * g_full**2)
    with pytest.raises(InputError, match="pinned_weight"):
        identify(twin["meas"], twin["design"], start=0.5, vehicle=vehicle,
                 options=IdentificationOptions(verbose=False, pinned_weight="half"))


def test_the_irregularities_ride_with_the_delay_on_a_slow_run(tmp_path):
    """A 40 m run at 1.0 m/s, sensors as the estimator assumes, its analog channels read one sample (10 ms) late,
    the delay on "auto": the delay's column about the design makes a step in which the irregularities ride with
    the delay, and the iterate carries them along (:meth:`Identifier._transport`). Left where they were, the
    next nominal run saw them 5 mm off the data, the cost rose, the line search took the step back, and the
    delay's test read it where it had stood: held at zero (1.3 ± 1.0 ms), cross level 0.035 mm."""
    from auscultador.identification import Measurements
    from benchmarks.sensor_world import ANALOG, World, WorldSpec
    from benchmarks.world_bench import LOGGER_DT, Run, simulate_run

    sim = simulate_run(Run(1.0, 40.0, 7), tmp_path)
    out = World(WorldSpec.preset("as_assumed", seed=7), sim["nominal"]).measure(sim["result"], LOGGER_DT)
    late = {c: (np.concatenate([v[:1], v[:-1]]) if c in ANALOG else v) for c, v in out.channels.items()}
    est = identify(Measurements(t=out.t, channels=late), sim["design"], sim["spec"].start, vehicle=sim["nominal"],
                   options=IdentificationOptions(verbose=False, band_sigma_draws=0, coloured_sigma_draws=0))
    delay = est.stats["delay"]
    assert not delay["pinned"] and delay["value"] > 4e-3, delay
    assert est.stats["converged"]
    c = compare(est, sim["truth_track"].irregularities_at(est.s), trim=(0.5, 0.3))
    assert c["cross_level"]["rms"] < 0.02e-3, c["cross_level"]


def test_a_pure_delay_is_read_whole_with_its_column_about_the_design(tmp_path):
    """A 40 m run at 1.8 m/s on the benchmark's ERRI irregularities (`benchmarks/world_bench.py`, sensors as
    the estimator assumes) with its analog channels read one sample (10 ms) late, the delay free and every wave
    in the nominal runs (``nominal_wavelength_min=None``, where its column about each iterate errs most): with
    the column about the design (``delay_column="design"``) the delay reads the 10 ms within 2σ and cross level
    is at its noise floor. About each iterate the column also holds the irregularities' own rate, the step moves
    them along the tangent of a shift, the prior charges the tangent's growth, and that false curvature held
    the delay near where it started: 3.6 ms on this record after 8 iterations, cross level 0.040 mm against
    0.0041."""
    from auscultador.identification import Measurements
    from benchmarks.sensor_world import ANALOG, World, WorldSpec
    from benchmarks.world_bench import LOGGER_DT, Run, simulate_run

    sim = simulate_run(Run(1.8, 40.0, 3), tmp_path)
    out = World(WorldSpec.preset("as_assumed", seed=3), sim["nominal"]).measure(sim["result"], LOGGER_DT)
    late = {c: (np.concatenate([v[:1], v[:-1]]) if c in ANALOG else v) for c, v in out.channels.items()}
    est = identify(Measurements(t=out.t, channels=late), sim["design"], sim["spec"].start, vehicle=sim["nominal"],
                   options=IdentificationOptions(verbose=False, estimate_delay=True, nominal_wavelength_min=None,
                                                 band_sigma_draws=0, coloured_sigma_draws=0))
    p = est.stats["sensor_parameters"]["imu_lag"]
    assert abs(p["value"] - LOGGER_DT) < 2 * p["sigma"] and p["sigma"] < 2e-3, p
    assert est.stats["converged"] and len(est.stats["iterations"]) <= 5
    c = compare(est, sim["truth_track"].irregularities_at(est.s), trim=(0.5, 0.3))
    assert c["cross_level"]["rms"] < 6e-6, c["cross_level"]


def test_the_delay_counts_as_settled_in_a_two_cycle_between_its_bound_and_a_value():
    """A delay that the step holds at zero and the next step takes as far up again (a two-cycle that ran a 50 m
    run with a 120 s standstill to its iteration limit) lets the delay's test run; a delay still on its way up
    (steps of one sign) or one that swings past where it came from does not."""
    from types import SimpleNamespace

    from auscultador.identification import sensor_model as sm
    from auscultador.identification.estimator import DELAY_SETTLED, Identifier

    sd = 1.7e-3
    cov = np.zeros((sm.N_PARAMETERS, sm.N_PARAMETERS))
    cov[sm.I_IMU_LAG, sm.I_IMU_LAG] = sd**2
    system = SimpleNamespace(corner_covariance=lambda: cov)
    ident = Identifier.__new__(Identifier)
    ident.options = IdentificationOptions(estimate_delay="auto")
    ident.sensor_prior = SimpleNamespace(free=np.ones(sm.N_PARAMETERS, dtype=bool))

    def steps(*moves):
        ident._last_delay_step = 0.0
        out = []
        for m in moves:
            d = np.zeros(sm.N_PARAMETERS)
            d[sm.I_IMU_LAG] = m
            out.append(ident._delay_settled(system, d, {"encoder": {}}))
        return out

    big = 3.0 * DELAY_SETTLED * sd
    assert steps(-0.98e-3, 1.14e-3) == [False, True]          # down to the bound, back up: the cycle
    assert steps(big, big) == [False, False]                  # still moving one way
    assert steps(big, -2.0 * big) == [False, False]           # past where it came from: not a cycle
    assert steps(big, 0.1 * DELAY_SETTLED * sd) == [False, True]   # settled the usual way
    # without the encoder decided, nothing runs the test
    ident._last_delay_step = big
    d = np.zeros(sm.N_PARAMETERS)
    d[sm.I_IMU_LAG] = -big
    assert not ident._delay_settled(system, d, {})


def test_the_encoders_scale_and_offset_settle_against_their_own_sigma():
    """A step that moves the start error by 0.5 mm counts as a move where the data hold it to 5 mm, and not
    where they hold it to 34 mm (:data:`~.estimator.POSITION_SETTLED` of its σ); the scale likewise, and the
    absolute floors hold without a σ."""
    from types import SimpleNamespace

    from auscultador.identification import sensor_model as sm
    from auscultador.identification.estimator import FEATURE_SHIFT, POSITION_SETTLED, Identifier

    ident = Identifier.__new__(Identifier)
    ident.options = IdentificationOptions()
    ident.encoder_jet = np.array([[0.0, 1.0, 0.0]])                 # 1 m/s: the delay's own tolerance
    prior_sigma = np.full(sm.N_PARAMETERS, 1.0)
    ident.sensor_prior = SimpleNamespace(sigma=prior_sigma, free=np.zeros(sm.N_PARAMETERS, dtype=bool))
    ident.sensor_prior.free[[sm.I_ENC_SCALE, sm.I_ENC_OFFSET]] = True
    step = np.zeros(sm.N_PARAMETERS)
    step[sm.I_ENC_OFFSET] = 5e-4
    sd = np.zeros(sm.N_PARAMETERS)
    assert ident._params_moved(step)                              # beyond FEATURE_SHIFT
    sd[sm.I_ENC_OFFSET] = 0.005
    assert ident._params_moved(step, sd=sd)                       # 0.1 σ
    sd[sm.I_ENC_OFFSET] = 0.034
    assert not ident._params_moved(step, sd=sd)                   # 0.015 σ
    step[sm.I_ENC_OFFSET] = 0.5 * FEATURE_SHIFT
    assert not ident._params_moved(step)
    step[sm.I_ENC_SCALE] = 3e-5
    assert ident._params_moved(step)
    sd[sm.I_ENC_SCALE] = 1.1 * 3e-5 / POSITION_SETTLED
    assert not ident._params_moved(step, sd=sd)
