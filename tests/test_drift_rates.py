"""Drift rates from the data (issue 19): a bias that drifts faster than the vehicle file says is found at its
rate, those that do not drift keep the file's."""

import numpy as np
import pytest

from auscultador.identification import IdentificationOptions, compare, identify
from auscultador.ramps import blend_weight

from .synthetic import curved_design, simulated_record, sine_irregularities, smooth_start_profile

BIASES = {"imu_ax": 0.03, "imu_ay": -0.02, "imu_az": 0.04, "imu_wx": 0.004, "imu_wy": -0.003, "imu_wz": 0.002,
          "inclinometer": 3e-4}
#: The vertical accelerometer's drift in the data: 10x the vehicle file's rate (the sensor world's is 2.5-5x). On a
#: 12 s run only an accelerometer's drift is determined by the data (γ ≈ 6 increments of imu_az's, against
#: 0.4 of imu_wx's and 0 of the inclinometer's at 10x their rates: the gyro's and the inclinometer's drifts are
#: cross level's long waves to within their noise, and their rates stay near the file's).
CHANNEL, FACTOR = "imu_az", 10.0


@pytest.fixture(scope="module")
def drifting(tmp_path_factory, vehicle):
    """12 s on a straight 10 m track whose CHANNEL's bias drifts as a random walk at FACTOR × the file's rate;
    identified with the rates from the data and with the file's."""
    root = tmp_path_factory.mktemp("drift")
    design = curved_design(10.0, s_curve=11.0)
    s = design[:, 0]
    irr = sine_irregularities(s)
    irr[:, 1:] *= blend_weight(s, 1.5, 0.4)[:, None]
    profile = smooth_start_profile(12.0, 0.7, 1.5, 0.5)
    q = FACTOR * vehicle.sensor_model["accelerometer_bias_drift"]
    t = profile[:, 3]
    rng = np.random.default_rng(11)
    walk = np.concatenate([[0.0], np.cumsum(q * np.sqrt(np.diff(t)) * rng.standard_normal(len(t) - 1))])
    biases = {**BIASES, CHANNEL: BIASES[CHANNEL] + walk}
    meas, folder, model, _ = simulated_record(root, vehicle, design, irr, profile, biases=biases)
    out = {"q": q, "track": model.track}
    for rates in ("data", "file"):
        out[rates] = identify(meas, folder, start=0.5, vehicle=vehicle,
                              options=IdentificationOptions(verbose=False, drift_rates=rates, band_sigma_draws=0,
                                                            coloured_sigma_draws=0))
    return out


def test_a_drift_faster_than_the_file_is_found_at_its_rate(drifting, vehicle):
    """CHANNEL's estimated rate within 2.5 of its own σ of the truth, and well above the file's; the channels
    whose biases do not drift stay near the file's rate (the floor), none inflated by half."""
    rates = drifting["data"].stats["bias_drift_rate"]
    inc = rates[CHANNEL]
    assert inc["estimated"] and not inc["at_floor"]
    assert inc["file"] == vehicle.sensor_model["accelerometer_bias_drift"]
    assert abs(inc["rate"] - drifting["q"]) < 2.5 * inc["rate_sigma"]
    assert inc["rate"] > 0.3 * drifting["q"] and inc["rate_sigma"] < 0.5 * inc["rate"]
    for c, r in rates.items():
        if c != CHANNEL:
            assert r["rate"] < 1.5 * r["file"], c
    # with the file's rates nothing is estimated and the rates are reported as the file's
    held = drifting["file"].stats["bias_drift_rate"]
    assert all(not r["estimated"] and r["rate"] == r["file"] for r in held.values())


def test_the_estimated_rate_leaves_the_vertical_profile_no_worse(drifting):
    """With the drift's rate from the data, the vertical profile (which imu_az's drift would go into) is no worse
    than with the file's rate."""
    truth = drifting["track"].irregularities_at(drifting["data"].s)
    data = compare(drifting["data"], truth, trim=(1.0, 0.3))["vertical"]["rms"]
    file = compare(drifting["file"], truth, trim=(1.0, 0.3))["vertical"]["rms"]
    assert data <= 1.05 * file
