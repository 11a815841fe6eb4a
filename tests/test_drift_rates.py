"""Drift rates from the data (issue 19): biases that drift faster than the vehicle file says are found at their
rates, those that do not drift keep the file's, and the estimate loses nothing by it."""

import numpy as np
import pytest

from auscultador.identification import IdentificationOptions, compare, identify

from .synthetic import (
    curved_design,
    ramped_sine_irregularities,
    simulated_record,
    smooth_start_profile,
)

BIASES = {"imu_ax": 0.03, "imu_ay": -0.02, "imu_az": 0.04, "imu_wx": 0.004, "imu_wy": -0.003, "imu_wz": 0.002,
          "inclinometer": 3e-4}
#: The drifting channels and the factor on their file's rate (below the cap, drift_rate_max = 5). A minute at rest
#: first: there the track cannot take the drift up, so its increments are determined (γ ≈ 12 of the 30
#: two-second steps at 4x, 20-26 at 10x); on a 12 s run without it only 0-6 are (an accelerometer's at best: a
#: gyro's or the inclinometer's drift is a track's long waves to within the noise), and the rate is not pinned
#: down. Measured here: imu_az 1.02x its true rate, the inclinometer 0.58x (σ 19 %).
DRIFTING, FACTOR, HOLD = ("imu_az", "inclinometer"), 4.0, 60.0
FILE_KEY = {"imu_az": "accelerometer_bias_drift", "inclinometer": "inclinometer_bias_drift"}


@pytest.fixture(scope="module")
def drifting(tmp_path_factory, vehicle):
    """A minute at rest, then 8 s on a straight 8 m track; DRIFTING's biases drift as random walks at FACTOR ×
    the file's rates. Identified with the rates from the data and with the file's."""
    root = tmp_path_factory.mktemp("drift")
    design = curved_design(8.0, s_curve=9.0)
    s = design[:, 0]
    irr = ramped_sine_irregularities(s)
    moving = smooth_start_profile(8.0, 0.7, 1.5, 0.5)
    n_rest = int(round(HOLD / 0.01))
    rest = np.column_stack([np.full(n_rest, 0.5), np.zeros(n_rest), np.zeros(n_rest), np.arange(n_rest) * 0.01])
    moving[:, 3] += HOLD
    profile = np.vstack([rest, moving])
    t = profile[:, 3]
    rng = np.random.default_rng(11)
    biases, q = dict(BIASES), {}
    for c in DRIFTING:
        q[c] = FACTOR * vehicle.sensor_model[FILE_KEY[c]]
        walk = np.concatenate([[0.0], np.cumsum(q[c] * np.sqrt(np.diff(t)) * rng.standard_normal(len(t) - 1))])
        biases[c] = biases[c] + walk
    meas, folder, model, _ = simulated_record(root, vehicle, design, irr, profile, biases=biases)
    out = {"q": q, "track": model.track}
    for rates in ("data", "file", "auto"):
        out[rates] = identify(meas, folder, start=0.5, vehicle=vehicle,
                              options=IdentificationOptions(verbose=False, drift_rates=rates, drift_rate_sweeps=8,
                                                            band_sigma_draws=0, coloured_sigma_draws=0))
    return out


def test_drifts_faster_than_the_file_are_found_at_their_rates(drifting, vehicle):
    """Each drifting channel's rate within 0.55-1.2 of the truth and above twice the file's; the others stay within
    1.3x the file's (the floor). Why 0.55-1.2: the steps carry the drift's means over each step, whose increments
    have 2/3 of the walk's variance (the rate reads √(2/3) = 0.82 of the truth, documented in benchmarks/README),
    and γ ≈ 12 determined increments give the rate a σ of about 19 %: 0.82 ± 1.5σ."""
    rates = drifting["data"].stats["bias_drift_rate"]
    for c in DRIFTING:
        r = rates[c]
        assert r["estimated"] and not r["at_floor"] and r["file"] == vehicle.sensor_model[FILE_KEY[c]]
        assert 0.55 < r["rate"] / drifting["q"][c] < 1.2, (c, r)
        assert r["rate"] > 2 * r["file"] and r["rate_sigma"] < 0.3 * r["rate"], (c, r)
    for c, r in rates.items():
        if c not in DRIFTING:
            assert r["rate"] < 1.3 * r["file"], (c, r)
    # with the file's rates nothing is estimated and the rates are reported as the file's
    held = drifting["file"].stats["bias_drift_rate"]
    assert all(not r["estimated"] and r["rate"] == r["file"] for r in held.values())


def test_the_estimated_rates_lose_nothing(drifting):
    """Alignment, gauge and the vertical profile are no worse than with the file's rates (within 5 %), cross level
    within 15 %: there the inclinometer's looser drift prior trades with cross level's long waves (3.4 against
    3.3 µm on this run, both at the noise floor)."""
    truth = drifting["track"].irregularities_at(drifting["data"].s)
    data = compare(drifting["data"], truth, trim=(1.0, 0.3))
    file = compare(drifting["file"], truth, trim=(1.0, 0.3))
    for name in ("cross_level", "vertical", "alignment", "gauge"):
        assert data[name]["rms"] <= (1.15 if name == "cross_level" else 1.05) * file[name]["rms"], name


def test_auto_rates_are_the_datas_when_the_encoder_reads_true(drifting):
    """``drift_rates="auto"`` on a true encoder (pinned by its test): the rates from the data, as ``"data"``."""
    auto, data = drifting["auto"].stats, drifting["data"].stats
    assert auto["encoder"]["pinned"] and not auto.get("drift_rates_reverted")
    for c, r in auto["bias_drift_rate"].items():
        assert r["estimated"] == data["bias_drift_rate"][c]["estimated"]
        assert r["rate"] == pytest.approx(data["bias_drift_rate"][c]["rate"], rel=1e-6), c
