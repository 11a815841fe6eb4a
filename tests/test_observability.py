"""Observability (issue 5, item 3): the AD linearization of straight cruise against simulated runs, limits."""

import argparse

import numpy as np
import pytest

import auscultador as au
from auscultador import observability as ob

SENSORS = ob.SENSOR_CHANNELS
INERTIAL = [SENSORS.index(n) for n in ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz")]


@pytest.fixture(scope="module")
def lin(vehicle):
    return ob.linearize(vehicle, 1.0)


def test_nominal_cruise_is_a_solution(lin):
    assert lin.nominal_residual < 1e-10
    np.testing.assert_allclose(lin.contact_offsets, [0.169, 0.169, 0.12, -0.1, -0.1], atol=1e-12)


def test_harmonic_solution_satisfies_the_unused_equations(lin):
    # Velocity constraints and the acceleration equations of all 17 coordinates (only yS's was imposed).
    res = ob.linearization_residuals(lin, [0.05, 0.3, 1.0, 2.5, 20.0])
    assert res.max() < 1e-8


@pytest.mark.parametrize("speed, wavelengths", [(0.7, (0.45, 0.7, 0.55, 0.9)), (1.0, (1.2, 0.4, 1.5, 0.5))])
def test_linearization_matches_small_amplitude_simulation(vehicle, speed, wavelengths):
    sim = ob.simulated_response(vehicle, speed, wavelengths, amplitude=2e-5,
                                options=au.SolverOptions(compiled=False))
    lin = np.array([ob.frequency_response(vehicle, speed, [lam])["gains"][0, c]
                    for c, lam in enumerate(wavelengths)])                      # (4, 8)
    scale = np.abs(lin).max(axis=0)                                            # per sensor
    err = np.abs(sim - lin)
    # within 3 % of each gain, or 0.5 % of the sensor's largest gain in the run (for near-zero couplings)
    assert np.all(err <= 0.03 * np.abs(lin) + 5e-3 * scale), (err / np.maximum(np.abs(lin), 1e-30)).round(4)
    significant = np.abs(lin) > 0.05 * scale
    assert significant.sum() >= 14
    assert (err[significant] / np.abs(lin[significant])).max() < 0.03


def test_long_wavelength_limits(vehicle):
    lam = np.array([10.0, 100.0, 1000.0])
    fr = ob.frequency_response(vehicle, 1.0, lam)
    A = fr["amplitude"]
    al, cl, ga, vp = range(4)
    # alignment and vertical: every inertial gain -> 0 (at least ~ k: tilt through gravity), nothing else
    for r in (al, vp):
        g = A[:, r, INERTIAL].max(axis=1)
        assert g[2] < 1e-3 * A[:, r, INERTIAL].max() + 1e-12 or g[2] < 0.02 * g[0]
        assert g[1] < 0.15 * g[0] and g[2] < 0.15 * g[1]
        assert A[:, r, SENSORS.index("lvdt")].max() < 1e-12
    # alignment: accelerations and rates ~ k^2
    np.testing.assert_allclose(A[1:, al, SENSORS.index("imu_ay")] / A[:-1, al, SENSORS.index("imu_ay")], 1e-2,
                               rtol=1e-2)
    # vertical profile: imu_ax sees the slope through gravity, g k
    np.testing.assert_allclose(A[1:, vp, SENSORS.index("imu_ax")], vehicle.g * 2 * np.pi / lam[1:], rtol=1e-3)
    # gauge: the LVDT reads it exactly; the gauge's inertial gains vanish too
    np.testing.assert_allclose(A[:, ga, SENSORS.index("lvdt")], 1.0, rtol=1e-9)
    assert A[2, ga, INERTIAL].max() < 1e-3
    # cross level: the inclinometer reads cl / (2L) (and imu_ay the tilt, g / (2L))
    np.testing.assert_allclose(A[:, cl, SENSORS.index("inclinometer")], 1 / (2 * vehicle.L), rtol=1e-6)
    np.testing.assert_allclose(A[2, cl, SENSORS.index("imu_ay")], vehicle.g / (2 * vehicle.L), rtol=1e-3)


def test_short_wavelength_accelerations_follow_omega_squared(vehicle):
    lam, V = 0.05, 1.0
    fr = ob.frequency_response(vehicle, V, [lam])
    w2 = (2 * np.pi * V / lam) ** 2
    assert fr["amplitude"][0, 0, SENSORS.index("imu_ay")] == pytest.approx(w2, rel=0.05)   # guide follows P/Q
    assert fr["amplitude"][0, 3, SENSORS.index("imu_az")] == pytest.approx(w2, rel=0.05)


def test_noise_floor_and_trustworthy_band(vehicle):
    nf = ob.noise_floor(vehicle, 0.7, [0.5, 1.0, 5.0])
    i = SENSORS.index("lvdt")
    # LVDT: sigma * sqrt(2 dt V dnu) per metre of gauge (gain 1)
    expect = 1e-5 * np.sqrt(2 * 0.01 * 0.7 * ob.THIRD_OCTAVE / np.array([0.5, 1.0, 5.0]))
    np.testing.assert_allclose(nf["floor"][:, 2, i], expect, rtol=1e-6)
    assert np.all(np.isinf(nf["floor"][:, 0, i]))          # the LVDT does not see the alignment
    assert np.all(nf["combined"] <= nf["best"] * (1 + 1e-12))
    bands = ob.trustworthy_band(vehicle, 0.7)
    assert list(bands) == list(ob.IRREGULARITY_NAMES)
    for name in ("alignment", "vertical"):
        b = bands[name]
        assert 0.3 < b.hi < 20 and not b.open_hi       # bounded at long wavelengths
        assert b.lo <= 0.3
    assert bands["gauge"].open_hi and bands["gauge"].dominant[-1][2] == "lvdt"
    assert bands["cross_level"].open_hi and bands["cross_level"].dominant[-1][2] == "inclinometer"
    # faster runs resolve longer alignment wavelengths (gyro gain ~ V, band noise ~ sqrt(V))
    assert ob.trustworthy_band(vehicle, 1.8)["alignment"].hi > bands["alignment"].hi
    text = ob.summary(vehicle, 0.7)
    assert "not observable" in text and "alignment" in text


def test_bad_inputs(vehicle):
    with pytest.raises(au.InputError):
        ob.frequency_response(vehicle, -1.0, [1.0])
    with pytest.raises(au.InputError):
        ob.frequency_response(vehicle, 1.0, [0.0])


def _run_cli(argv):
    from auscultador.cli import observability as cli

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_writes_png(tmp_path, capsys):
    out = tmp_path / "obs.png"
    assert _run_cli(["observability", "--speed", "0.7", "--out", str(out)]) == 0
    assert out.exists() and out.read_bytes()[:4] == b"\x89PNG"
    text = capsys.readouterr().out
    for name in ob.IRREGULARITY_NAMES:
        assert name in text
    assert "trustworthy" in text and "not observable" in text


def test_cli_refuses_bad_speed(tmp_path, capsys):
    assert _run_cli(["observability", "--speed", "0", "--out", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.startswith("error:")


def test_yaw_mode_stiffness_grows_with_speed(vehicle):
    w1, z1, l1 = ob.linearize(vehicle, 0.7).yaw_mode()
    w2, z2, l2 = ob.linearize(vehicle, 1.8).yaw_mode()
    # stiffness mostly from the support wheel's friction as the guide advances (∝ V), plus a small static part
    assert 0.95 * np.sqrt(1.8 / 0.7) < w2 / w1 < np.sqrt(1.8 / 0.7)
    assert 0 < z2 < z1 < 1 and l2 > l1


# ---- Wiener bound ----------------------------------------------------------------------------------------------
def _with_noise(vehicle, factor=1.0, only=None, huge=1e6):
    """The vehicle with every σ times ``factor``; with ``only``, every other sensor made useless (σ = ``huge``)."""
    from types import MappingProxyType

    from auscultador.vehicle.parameters import SensorNoise

    noise = {}
    for name, nz in vehicle.noise.items():
        sigma = nz.sigma * factor if (only is None or name == only) else huge
        noise[name] = SensorNoise(sigma=sigma, bias=nz.bias, quantization=nz.quantization if name == only else 0.0)
    return vehicle.replace(noise=MappingProxyType(noise))


@pytest.fixture(scope="module")
def bound(vehicle):
    return ob.wiener_bound(vehicle, 1.2)


def test_bound_is_below_the_prior_and_informative(vehicle, bound):
    for name, rows in bound["irregularities"].items():
        for r in rows:
            assert 0 < r["bound"] < r["prior"], (name, r)
        # the D1 band is well observed: every irregularity to within a quarter of its prior RMS
        assert rows[0]["ratio"] < 0.25, (name, rows[0])
    # all sensors useless: the posterior is the prior
    blind = ob.wiener_bound(_with_noise(vehicle, only="encoder"), 1.2)
    for rows in blind["irregularities"].values():
        for r in rows:
            assert r["ratio"] == pytest.approx(1.0, abs=1e-3)


def test_bound_decreases_with_the_noise(vehicle, bound):
    quiet = ob.wiener_bound(_with_noise(vehicle, 0.5), 1.2)
    for name in ob.IRREGULARITY_NAMES:
        for loud, q in zip(bound["irregularities"][name], quiet["irregularities"][name], strict=True):
            assert q["bound"] < 0.9 * loud["bound"], (name, q, loud)


def test_gauge_bound_matches_the_scalar_wiener_filter(vehicle):
    from scipy.integrate import quad

    V, dt = 1.2, 0.01
    only_lvdt = _with_noise(vehicle, only="lvdt")
    got = ob.wiener_bound(only_lvdt, V, dt=dt, points=400)["irregularities"]["gauge"]
    S = ob.prior_psd("erri_b176_high", "gauge")
    N = vehicle.noise["lvdt"].sigma ** 2 * dt * V / np.pi        # one-sided, per rad/m; the LVDT's gain is 1
    for row in got:
        lo, hi = row["band"]
        var = quad(lambda w: S(w) * N / (S(w) + N), 2 * np.pi / hi, 2 * np.pi / lo, limit=200)[0]
        assert row["bound"] == pytest.approx(np.sqrt(var), rel=0.01)
        assert row["bound"] < 0.5 * row["prior"]          # the case is not trivial: the data matter


def test_prior_classes_and_bad_input(vehicle):
    for prior in ob.PRIOR_CLASSES:
        for name in ob.IRREGULARITY_NAMES:
            assert np.all(ob.prior_psd(prior, name)(np.array([2.0, 10.0])) > 0)
    # 1:10 scale: S_N(Ω) = S(Ω/N)/N³ (the track builder's)
    from auscultador.trackbuilder.irregularities import ERRI_A, erri_b176

    assert ob.prior_psd("erri_b176_low", "vertical")(5.0) == pytest.approx(erri_b176(0.5, ERRI_A["low"]["vertical"])
                                                                          / 1000)
    with pytest.raises(au.InputError, match="prior class"):
        ob.wiener_bound(vehicle, 1.0, prior="erri_medium")
    with pytest.raises(au.InputError, match="band"):
        ob.wiener_bound(vehicle, 1.0, bands=[(2.5, 0.3)])


def test_cli_bound(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _run_cli(["observability", "--speed", "0.7", "--bound", "--prior", "fra_6"]) == 0
    text = capsys.readouterr().out
    assert "Wiener error bound" in text and "fra_6" in text and "0.3-2.5 m" in text and "2.5-7 m" in text
    for name in ob.IRREGULARITY_NAMES:
        assert name in text
    assert not (tmp_path / "observability.png").exists()        # no plot unless --out
    assert _run_cli(["observability", "--speed", "0.7", "--bound", "--prior", "fra_9"]) == 2
    assert "prior class" in capsys.readouterr().err
