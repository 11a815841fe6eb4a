"""The inertial baseline (classical double integration) recovers known sinusoids from a simulated run."""

import numpy as np
import pytest

import auscultador as au
from auscultador.errors import InputError
from auscultador.identification import Measurements, band_pass
from auscultador.identification.inertial import inertial_estimate
from auscultador.io.track_files import write_track
from auscultador.sensors import add_sensor_columns

from .synthetic import curved_design, smooth_start_profile

START = 0.5
# (amplitude m, wavelength m) per channel: alignment, cross level, gauge, vertical, all inside 0.3-2.5 m
SINES = ((1.5e-3, 1.7), (0.4e-3, 1.9), (0.2e-3, 1.1), (1.5e-3, 1.6))
BIASES = {"imu_ay": 0.03, "imu_az": -0.03, "inclinometer": 3e-4, "imu_wz": 0.004}


def _irregularities(s):
    w = np.clip((s - START - 1.0) / 0.5, 0, 1)        # zero on the calibration metre, then blended in
    w = w**3 * (10 - 15 * w + 6 * w * w)
    return np.column_stack([s] + [w * a * np.sin(2 * np.pi * s / lam) for a, lam in SINES])


@pytest.fixture(scope="module")
def run(tmp_path_factory, vehicle):
    """9.5 s at 1.5 m/s on a 16 m track with a clothoid and an R = 20 m arc from s = 4 m; noise and biases."""
    root = tmp_path_factory.mktemp("inertial")
    design = curved_design(16.0)
    write_track(root / "track", design, _irregularities(design[:, 0]), smooth_start_profile(9.5, 1.5, 2.0, START))
    model = au.VehicleModel(vehicle, au.load_track(root / "track", blend=False))
    res = au.simulate(model, options=au.SolverOptions(compiled=False))
    y = add_sensor_columns(model, res, noise=True, seed=3)
    for k, b in BIASES.items():
        y[k] = y[k] + b
    meas = Measurements(t=res.t, channels=y)
    return {"meas": meas, "design": design, "track": model.track}


@pytest.fixture(scope="module")
def estimate(run, vehicle):
    return inertial_estimate(run["meas"], run["design"], START, vehicle)


def test_recovers_the_sinusoids_in_the_band(run, estimate):
    s = estimate.s
    keep = (s > START + 2.0) & (s < s[-1] - 0.5)
    truth = run["track"].irregularities_at(s[keep])
    for j, (a, lam) in enumerate(SINES):
        est = band_pass(s[keep], estimate.irregularities[keep, j])
        tru = band_pass(s[keep], truth[:, j])
        err = np.sqrt(np.mean((est - tru) ** 2)) / np.sqrt(np.mean(tru**2))
        # the double-integrated accelerometer noise (σ = 0.02 m/s² at 100 Hz, 1.5 m/s) is ~0.1 mm RMS in the band
        # on this short record: 25 % of alignment (with the guide's yaw dynamics), 20 % of the vertical profile;
        # gauge and cross level are read directly: 5 % (seen: 12, 10, 1.5, 2 %)
        assert err < (0.25, 0.05, 0.05, 0.2)[j], (j, err)
        # the fitted amplitude of the known sinusoid, within 10 % (20 % alignment), in phase
        B = np.column_stack([np.sin(2 * np.pi * s[keep] / lam), np.cos(2 * np.pi * s[keep] / lam)])
        c = np.linalg.lstsq(B, est, rcond=None)[0]
        assert abs(np.hypot(*c) / a - 1) < (0.2 if j == 0 else 0.1), (j, np.hypot(*c) / a)
        assert abs(np.arctan2(c[1], c[0])) < 0.15, (j, c)


def test_biases_are_found_on_the_calibration_section(estimate, vehicle):
    off = estimate.stats["offsets"]
    assert off["inclinometer"] == pytest.approx(BIASES["inclinometer"], abs=5e-5)
    assert off["imu_ay"] == pytest.approx(BIASES["imu_ay"], abs=0.01)
    assert off["imu_az"] == pytest.approx(BIASES["imu_az"], abs=0.01)
    # zeroed at rest: no constant offset left in gauge and cross level
    s = estimate.s
    m = (s > START + 2.0) & (s < s[-1] - 0.5)
    assert abs(estimate.irregularities[m, 1].mean()) < 0.05e-3
    assert abs(estimate.irregularities[m, 2].mean()) < 0.02e-3


def test_too_short_a_run_is_refused(run, vehicle):
    m = run["meas"]
    short = Measurements(t=m.t[:80], channels={k: v[:80] for k, v in m.channels.items()})
    with pytest.raises(InputError, match="too short"):
        inertial_estimate(short, run["design"], START, vehicle)
