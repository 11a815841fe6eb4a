"""The noise's Gauss–Markov parts from the data (issue 19): noise correlated over tenths of a second, made here
by an autoregression at the logger's rate (not the estimator's chain of step means), is read back at its level
and correlation time, pooled over the channels (the update itself against the evidence, and white noise taking
the parts down: tests/test_sensor_model.py)."""

import numpy as np
import pytest

from auscultador.identification import IdentificationOptions, identify
from auscultador.identification.estimator import FIT_CHANNELS

from .synthetic import (
    curved_design,
    ramped_sine_irregularities,
    simulated_record,
    smooth_start_profile,
)

#: The coloured part: its standard deviation in each channel's white σ, and its correlation time, s.
PART, TAU = 0.6, 0.25


@pytest.fixture(scope="module")
def coloured(tmp_path_factory, vehicle):
    """22 s (14 m at 0.7 m/s) with every channel's noise carrying PART × its white σ correlated over TAU."""
    root = tmp_path_factory.mktemp("coloured")
    design = curved_design(16.0, s_curve=7.0)
    s = design[:, 0]
    irr = ramped_sine_irregularities(s)
    profile = smooth_start_profile(22.0, 0.7, 1.5, 0.5)
    t = profile[:, 3]
    rng = np.random.default_rng(23)
    phi = np.exp(-0.01 / TAU)
    parts = {}
    for c in FIT_CHANNELS:
        nz = vehicle.noise[c]
        e = PART * nz.sigma * np.sqrt(1 - phi**2) * rng.standard_normal(len(t))
        g = np.empty(len(t))
        g[0] = PART * nz.sigma * rng.standard_normal()
        for k in range(1, len(t)):
            g[k] = phi * g[k - 1] + e[k]
        parts[c] = g
    meas, folder, _, _ = simulated_record(root, vehicle, design, irr, profile, biases=parts)
    opts = IdentificationOptions(verbose=False, band_sigma_draws=0, coloured_sigma_draws=0, coloured_states=True)
    return identify(meas, folder, start=0.5, vehicle=vehicle, options=opts)


def test_coloured_noise_is_read_at_its_level_and_correlation_time(coloured):
    parts = coloured.stats["coloured_noise"]
    assert set(parts) == set(FIT_CHANNELS)
    assert all(p["estimated"] for p in parts.values())
    level = np.array([p["sigma_white"] for p in parts.values()])
    tau = np.array([p["tau"] for p in parts.values()])
    # pooled: one level (in white σ) and one τ
    np.testing.assert_allclose(level, level[0], rtol=1e-12)
    np.testing.assert_allclose(tau, tau[0], rtol=1e-12)
    # a 22 s record holds ~90 correlation times of each of the eight channels
    assert level[0] == pytest.approx(PART, rel=0.3)
    assert tau[0] == pytest.approx(TAU, rel=0.4)
    # what each channel's part took is of its level (RMS of the posterior mean, below the prior's σ)
    for p in parts.values():
        assert 0.2 * p["sigma"] < p["rms"] < 1.2 * p["sigma"]
    assert coloured.stats["converged"]
