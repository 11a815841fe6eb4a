"""The benchmark's sensor world (benchmarks/sensor_world.py) does what it says: its own kinematics agree with the
package's ideal readings, and each imperfection is the size and shape it claims."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import welch

from benchmarks.sensor_world import ANALOG, CHANNELS, IMU, World, WorldSpec, ideal_channels

DT, LOGGER_DT = 0.0025, 0.01


def synthetic_ideal(duration=120.0, dt=DT, speed=1.0):
    """Smooth made-up physical quantities on a uniform grid (the world never looks at their meaning)."""
    t = np.arange(0.0, duration, dt)
    out = {"t": t}
    for i, c in enumerate(ANALOG):
        out[c] = 0.5 * np.sin(0.7 * t + i) + (9.81 if c == "imu_az" else 0.0)
    out["encoder"] = speed * t
    return out


def quiet(**kw):
    """A world with nothing on, then ``kw``."""
    return WorldSpec(seed=3, white=False, constant_bias=0.0, **kw)


def test_own_kinematics_match_the_package(vehicle, running_state):
    from auscultador.sensors import ideal_readings

    mine = ideal_channels(running_state, vehicle)
    ref = ideal_readings(vehicle, running_state)
    for c in CHANNELS:
        scale = max(float(np.abs(ref[c]).max()), 1e-3)
        assert np.max(np.abs(mine[c] - ref[c])) <= 1e-9 * scale + 1e-12, c


def test_scale_factor_and_misalignment():
    ideal = synthetic_ideal(20.0)
    w = World(quiet(scale=0.01), _Vehicle())
    out = w.measure(None, LOGGER_DT, ideal=ideal)
    for c in IMU:
        k = w.scale[c]
        assert 0.005 <= abs(k) <= 0.01
        np.testing.assert_allclose(out.channels[c], (1 + k) * ideal[c][::4], rtol=1e-12)
        assert out.truth[f"scale_{c}"] == k
    np.testing.assert_array_equal(out.channels["lvdt"], ideal["lvdt"][::4])

    w = World(quiet(misalignment=np.deg2rad(0.5)), _Vehicle())
    out = w.measure(None, LOGGER_DT, ideal=ideal)
    ang = np.array([out.truth[f"misalignment_{a}"] for a in "xyz"])
    assert np.all((np.abs(ang) >= np.deg2rad(0.25)) & (np.abs(ang) <= np.deg2rad(0.5)))
    acc = np.column_stack([out.channels[c] for c in IMU[:3]])
    ref = np.column_stack([ideal[c][::4] for c in IMU[:3]])
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1), np.linalg.norm(ref, axis=1), rtol=1e-12)
    # to first order the IMU reads v − a × v (its axes turned by a from body 3's): the rotation's sense; the
    # first-order term is ~0.1 m/s², the second-order rest below 2e-3
    np.testing.assert_allclose(acc, ref - np.cross(ang, ref), atol=2e-3)
    assert np.abs(acc - ref).max() > 0.05


def test_lag_step_response():
    ideal = synthetic_ideal(2.0)
    step = (ideal["t"] >= 0.5).astype(float)
    ideal["inclinometer"] = step
    out = World(quiet(lag={"inclinometer": 0.04}), _Vehicle()).measure(None, LOGGER_DT, ideal=ideal)
    y, t = out.channels["inclinometer"], out.t
    # the sampled step rises between the samples either side of t = 0.5: it is a step half a step before
    for after in (0.04, 0.08, 0.2):
        i = np.argmin(np.abs(t - (0.5 + after)))
        assert y[i] == pytest.approx(1.0 - np.exp(-(after + 0.5 * DT) / 0.04), abs=2e-3)
    assert np.all(y[t < 0.5] == 0.0)
    assert out.truth["inclinometer_lag"] == 0.04


def test_coloured_noise_spectrum_and_correlation():
    ideal = {c: np.zeros(200_000) for c in CHANNELS}
    ideal["t"] = np.arange(200_000) * DT
    spec = quiet(coloured=0.5)
    w = World(spec, _Vehicle())
    out = w.measure(None, LOGGER_DT, ideal=ideal)
    x = out.channels["imu_ay"]
    sig = 0.5 * 0.02
    assert np.std(x) == pytest.approx(sig, rel=0.1)
    lag = int(round(0.3 / LOGGER_DT))
    r = np.mean(x[:-lag] * x[lag:]) / np.mean(x * x)
    assert r == pytest.approx(np.exp(-1.0), abs=0.08)
    f, p = welch(x, fs=1 / LOGGER_DT, nperseg=1024)
    band = (f > 0.2) & (f < 20)
    ratio = p[band] / w.noise_psd("imu_ay", f[band], LOGGER_DT, DT)
    assert np.median(ratio) == pytest.approx(1.0, abs=0.1)
    assert np.all((ratio > 0.6) & (ratio < 1.6))


def test_noise_spectrum_of_everything_at_the_logger():
    """The spectrum the Wiener bound is given is the one the data have: white, coloured, vibration (one line
    above the logger's Nyquist), drift, quantization, spikes through the anti-alias filter or aliased."""
    n = 240_000
    ideal = {c: np.zeros(n) for c in CHANNELS}
    ideal["t"] = np.arange(n) * DT
    base = WorldSpec.preset("all", seed=5)
    for aa in ((4, 0.4), None):
        spec = replace(base, constant_bias=0.0, lag={}, dropouts=0, antialias=aa)
        w = World(spec, _Vehicle())
        out = w.measure(None, LOGGER_DT, ideal=ideal)
        x = out.channels["imu_ax"]
        f, p = welch(x, fs=1 / LOGGER_DT, nperseg=2048)
        band = (f > 0.5) & (f < 45)
        ratio = p[band] / w.noise_psd("imu_ax", f[band], LOGGER_DT, DT, duration=n * DT)
        assert np.median(ratio) == pytest.approx(1.0, abs=0.15), aa
        assert np.percentile(ratio, 95) < 1.6 and np.percentile(ratio, 5) > 0.6, aa
    # with the filter, the white noise's density in the band is the vehicle file's σ at the logger's rate
    w = World(WorldSpec(seed=1, constant_bias=0.0, antialias=(4, 0.4)), _Vehicle())
    assert w.noise_psd("imu_ax", np.array([1.0]), LOGGER_DT, DT)[0] == pytest.approx(2 * 0.02**2 * LOGGER_DT,
                                                                                    rel=1e-3)
    # without the filter the 85 Hz vibration folds onto 15 Hz: twice the 15 Hz line's power
    spec = replace(base, constant_bias=0.0, white=False, coloured=0.0, bias_drift=0.0, spikes=0,
                   quantization=False, dropouts=0, lag={})
    p15 = []
    for aa in ((4, 0.4), None):
        w = World(replace(spec, antialias=aa), _Vehicle())
        x = w.measure(None, LOGGER_DT, ideal=ideal).channels["imu_ax"]
        f, p = welch(x, fs=1 / LOGGER_DT, nperseg=2048)
        p15.append(p[(f > 13) & (f < 17)].sum())
    assert p15[1] / p15[0] == pytest.approx(2.0, rel=0.25)


def test_encoder_wear_slip_and_start_offset():
    ideal = synthetic_ideal(60.0, speed=0.8)
    spec = quiet(encoder_wear=0.005, start_offset=0.04)
    w = World(spec, _Vehicle())
    out = w.measure(None, LOGGER_DT, ideal=ideal)
    k = out.truth["encoder_scale"]
    assert 0.0025 <= abs(k - 1) <= 0.005
    assert 0.02 <= abs(out.truth["encoder_offset"]) <= 0.04
    true = ideal["encoder"][::4]
    assert np.max(np.abs(k * out.channels["encoder"] - true)) <= 1e-4       # one count step, scaled
    assert out.channels["encoder"][0] == 0.0

    out = World(replace(spec, encoder_slip=(2, 0.02, 0.5)), _Vehicle()).measure(None, LOGGER_DT, ideal=ideal)
    enc = k * out.channels["encoder"]
    assert np.all(np.diff(enc) >= -1e-12)
    assert len(out.events["slip"]) == 2
    expected = sum(0.8 * d * slip for _, d, slip in out.events["slip"])
    assert enc[-1] - true[-1] == pytest.approx(expected, abs=2e-4)


def test_spikes_dropouts_quantization_and_biases():
    ideal = synthetic_ideal(60.0)
    out = World(quiet(dropouts=5), _Vehicle()).measure(None, LOGGER_DT, ideal=ideal)
    nan = {c: int(np.isnan(out.channels[c]).sum()) for c in ANALOG}
    assert sum(nan.values()) == sum(length for _, _, length in out.events["dropouts"]) > 0
    for c, r0, length in out.events["dropouts"]:
        assert np.isnan(out.channels[c][r0:r0 + length]).all()
    out = World(quiet(spikes=30, quantization=True), _Vehicle()).measure(None, LOGGER_DT, ideal=ideal)
    assert len(out.events["spikes"]) == 30
    assert np.isfinite(out.channels["encoder"]).all()
    clean = World(quiet(quantization=True), _Vehicle()).measure(None, LOGGER_DT, ideal=ideal)
    diff = out.channels["imu_ax"] - clean.channels["imu_ax"]
    spikes = np.abs(diff[np.isfinite(diff)]) > 0.1
    assert spikes.sum() == sum(c == "imu_ax" for c, _, _ in out.events["spikes"])
    from benchmarks.sensor_world import QUANTIZATION

    q = QUANTIZATION["lvdt"]
    v = clean.channels["lvdt"]
    np.testing.assert_allclose(v / q, np.round(v / q), atol=1e-6)

    out = World(WorldSpec(seed=3, white=False), _Vehicle()).measure(None, LOGGER_DT, ideal=ideal)
    for c, b in out.biases.items():
        np.testing.assert_allclose(out.channels[c] - ideal[c][::4], b, atol=1e-12)


class _Noise:
    def __init__(self, sigma, quantization=0.0):
        self.sigma, self.bias, self.quantization = sigma, 0.0, quantization


class _Vehicle:
    """The vehicle file's noise table (all the world reads of a vehicle when given ideal quantities)."""

    noise = {**{c: _Noise(0.02) for c in IMU[:3]}, **{c: _Noise(0.002) for c in IMU[3:]}, "lvdt": _Noise(1e-5),
             "inclinometer": _Noise(1e-4), "encoder": _Noise(0.0, 1e-4)}


def test_bound_with_the_world_noise(vehicle):
    """The benchmark's bound with a world's noise spectrum is the package's bound when the world is the estimator's
    (white noise of the vehicle file's σ), and the coloured part raises it."""
    from auscultador.observability import wiener_bound
    from benchmarks.world_bench import coloured_wiener_bound

    ref = wiener_bound(vehicle, 1.2, "erri_b176_high", amplitude_factor=2.0, points=40)
    white = coloured_wiener_bound(vehicle, 1.2, World(WorldSpec.preset("as_assumed"), vehicle), duration=40.0,
                                  points=40)
    coloured = coloured_wiener_bound(vehicle, 1.2, World(WorldSpec.preset("coloured"), vehicle), duration=40.0,
                                     points=40)
    for name, rows in ref["irregularities"].items():
        for r in rows:
            band = f"{r['band'][0]:g}-{r['band'][1]:g}"
            assert white[name][band] == pytest.approx(r["bound"], rel=1e-9)
            assert coloured[name][band] > 1.3 * white[name][band]


class _Estimate:
    """An estimate with a known error: truth + err, σ given (what evaluate() reads of an IdentificationResult)."""

    def __init__(self, s, irregularities, sigma, columns=None):
        self.s, self.irregularities, self.sigma, self._columns = s, irregularities, sigma, columns or {}

    def columns(self):
        return self._columns


def test_benchmark_sigma_figures_and_pooling():
    """RMS error / RMS σ and the ±2σ fraction come out of evaluate() and pooled() as constructed, band σ columns
    are found under the sigma table's names, and a missing σ stays missing."""
    from benchmarks.world_bench import _band_sigma, evaluate, pooled

    rng = np.random.default_rng(0)
    s = np.arange(0.0, 40.0, 0.01)
    truth = rng.standard_normal((len(s), 4)) * 1e-3
    sigma = np.full((len(s), 4), 2e-5)
    err = rng.standard_normal((len(s), 4)) * np.array([2e-5, 4e-5, 1e-5, 2e-5])      # ratios 1, 2, 0.5, 1
    band_key = "vertical_0.3_2.5m"
    est = _Estimate(s, truth + err, sigma, {band_key: np.full(len(s), 1e-5)})
    ev = evaluate(est, truth)
    for i, (ratio, inside) in enumerate(((1.0, 0.954), (2.0, 0.683), (0.5, 1.0), (1.0, 0.954))):
        r = ev[("alignment", "cross_level", "gauge", "vertical")[i]]["all"]
        assert r["sigma_ratio"] == pytest.approx(ratio, rel=0.05)
        assert r["within_2sigma"] == pytest.approx(inside, abs=0.02)
    assert "sigma_ratio" in ev["vertical"]["0.3-2.5"] and "sigma_ratio" not in ev["alignment"]["0.3-2.5"]
    assert _band_sigma(est, "vertical", (0.3, 2.5))[0] == 1e-5
    wide = _Estimate(s, truth, np.hstack([sigma, np.arange(8) * np.ones((len(s), 8))]))
    assert _band_sigma(wide, "cross_level", (2.5, 7.0))[0] == 3.0      # the table's order: al, al, cl, cl, ...
    recs = [{"world": "w", "errors": ev}, {"world": "w", "errors": evaluate(_Estimate(s, truth + 3 * err, sigma),
                                                                           truth)}]
    pool = pooled(recs)
    # pooled: √(Σerr² / Σσ²) over both runs = √((1 + 9)/2) × the single-run ratio
    assert pool["w"]["alignment"]["all"]["sigma_ratio"] == pytest.approx(np.sqrt(5.0), rel=0.05)
    assert pool["w"]["alignment"]["0.3-2.5"] is None
    assert not pool["w"]["alignment"]["all"]["pass"] and list(pool)[-1] == "ALL"


def test_imperfections_joined_by_plus_are_those_together_on_true_sensors():
    """``a+b`` is as_assumed with a's and b's settings (to find which imperfections together make an error);
    ``all`` is every one joined; an unknown piece is named."""
    both = WorldSpec.preset("lag+antialias", seed=3)
    assert both.lag == {"inclinometer": 0.04} and both.antialias == (4, 0.4)
    assert both.coloured == 0.0 and both.encoder_wear == 0.0 and both.seed == 3
    assert WorldSpec.preset("misalignment_scale+bias_drift") == replace(
        WorldSpec.preset("misalignment_scale"), bias_drift=1.0)
    assert WorldSpec.preset("+".join(("misalignment_scale", "bias_drift", "coloured", "vibration", "lag",
                                      "spikes", "dropouts", "quantization", "antialias", "lvdt_offset",
                                      "encoder"))) == WorldSpec.preset("all")
    with pytest.raises(ValueError, match="'wobble'"):
        WorldSpec.preset("lag+wobble")


def test_all_times_k_scales_every_imperfection():
    """``all*K``: every imperfection of ``all`` K times its size (counts rounded), the rest as ``all``."""
    one, two = WorldSpec.preset("all", seed=5), WorldSpec.preset("all*2", seed=5)
    assert two.misalignment == 2 * one.misalignment and two.scale == 2 * one.scale
    assert two.bias_drift == 2 * one.bias_drift and two.coloured == 2 * one.coloured
    assert two.lag == {"inclinometer": 0.08} and two.spikes == 2 * one.spikes and two.dropouts == 2 * one.dropouts
    assert [v[2] for v in two.vibration] == [2 * v[2] for v in one.vibration]
    assert two.encoder_wear == 2 * one.encoder_wear and two.start_offset == 2 * one.start_offset
    assert two.encoder_slip[1] == 2 * one.encoder_slip[1] and two.encoder_slip[0] == one.encoder_slip[0]
    assert WorldSpec.preset("all*1", seed=5) == one
    assert two.antialias == one.antialias and two.quantization and two.seed == 5
    with pytest.raises(ValueError, match="needs a number"):
        WorldSpec.preset("all*x")


def test_a_world_without_one_imperfection_keeps_every_other_ones_numbers():
    """Common random numbers: ``all_but_X`` differs from ``all`` by X alone (vibration only on the IMU; spikes,
    dropouts and slips where they were), so that a figure's change between them is X's, not a new record's."""
    ideal = synthetic_ideal(60.0)

    def measure(name):
        return World(WorldSpec.preset(name, seed=3), _Vehicle()).measure(None, LOGGER_DT, ideal=ideal)

    every = measure("all")
    no_vib, no_spikes, no_drop = measure("all_but_vibration"), measure("all_but_spikes"), measure("all_but_dropouts")
    for c in ("lvdt", "inclinometer", "encoder"):
        np.testing.assert_array_equal(no_vib.channels[c], every.channels[c])
    assert not np.allclose(np.nan_to_num(no_vib.channels["imu_ay"]), np.nan_to_num(every.channels["imu_ay"]))
    assert no_vib.events == every.events
    assert no_spikes.events["dropouts"] == every.events["dropouts"] and no_spikes.events["slip"] == every.events["slip"]
    assert "spikes" not in no_spikes.events
    assert no_drop.events["spikes"] == every.events["spikes"] and "dropouts" not in no_drop.events
    # away from the spikes and dropouts, the channels are the same numbers
    ok = np.isfinite(every.channels["imu_wz"]) & np.isfinite(no_spikes.channels["imu_wz"])
    spiked = [r for c, r, _ in every.events["spikes"] if c == "imu_wz"]
    ok[spiked] = False
    np.testing.assert_array_equal(no_spikes.channels["imu_wz"][ok], every.channels["imu_wz"][ok])
