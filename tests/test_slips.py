"""The slip detector (identification/slips.py) on residuals made by hand: the predicted imu_ax's pulses of an
encoder reading that slips (its spline's smoothed acceleration) are a slip where the vehicle runs steadily, in
white or coloured noise, and a box in a ramp is not (a delay left in the model makes one there)."""

import numpy as np
import pytest
from scipy.signal import butter, lfilter

from auscultador.identification.slips import Slip, find_slips, undo_slips
from auscultador.track.splines import SplineBasis


def _spline_acceleration(t, reading, spacing=0.1):
    """The encoder's smoothed acceleration, as the estimator drives the vehicle by it (encoder_spline)."""
    basis = SplineBasis(t[0], t[-1], spacing)
    return basis.evaluate(basis.fit(t, reading), t, 2)[:, 0]


def _record(ramp_box: bool, seed: int = 0, speed: float = 1.2, ratio: float = 0.015, at=(10.0, 10.6),
            length: float = 20.0, white: float = 0.02):
    dt = 0.01
    t = np.arange(0.0, length, dt)
    v = np.clip(t / 2.0, 0.0, 1.0) * speed              # a 2 s ramp to cruise
    acc = np.where(t < 2.0, speed / 2.0, 0.0)
    enc = np.cumsum(v) * dt
    rng = np.random.default_rng(seed)
    res = white * rng.standard_normal(len(t))         # the accelerometer's white noise, m/s²
    if ramp_box:
        # a 10 ms delay left in the ramp: −τ a, a box in the integrated residual
        box = np.where((t > 0.0) & (t < 2.0), -0.01 * speed / 2.0, 0.0)
        res = res + np.gradient(box, dt)
    else:
        # the wheel reads (1 + ratio) times the advance over the episode: the predicted imu_ax (the reading's
        # smoothed acceleration) has the episode's pulses, the accelerometer none
        inside = (t > at[0]) & (t < at[1])
        read = np.cumsum(np.where(inside, 1.0 + ratio, 1.0) * v) * dt
        res = res + _spline_acceleration(t, enc) - _spline_acceleration(t, read)
    return t, res, v, enc, acc


def _coloured(n: int, seed: int, sigma: float, tau: float, dt: float = 0.01) -> np.ndarray:
    """A first-order Gauss–Markov noise of standard deviation ``sigma`` and correlation time ``tau``."""
    phi = np.exp(-dt / tau)
    e = np.random.default_rng(seed).standard_normal(n) * sigma * np.sqrt(1 - phi**2)
    return lfilter([1.0], [1.0, -phi], e)


def test_a_box_at_cruise_is_a_slip_and_one_in_the_ramp_is_not():
    t, res, v, enc, acc = _record(ramp_box=False)
    (slip,) = find_slips(t, res, v, enc, acc)
    assert abs(slip.ratio - 0.015) < 3 * slip.ratio_sigma + 1e-3, slip
    assert abs(slip.t_start - 10.0) < 0.05 and abs(slip.t_end - 10.6) < 0.05, slip
    t, res, v, enc, acc = _record(ramp_box=True)
    assert find_slips(t, res, v, enc, acc) == []
    t, res, v, enc, acc = _record(ramp_box=False, seed=1)
    res = 0.02 * np.random.default_rng(3).standard_normal(len(t))
    assert find_slips(t, res, v, enc, acc) == []      # noise alone


def test_impacts_of_opposite_sign_are_not_a_slip():
    """Two single-sample spikes of 40 σ, opposite in sign and 3.8 s apart at cruise (a world run's false +0.27 %
    slip) are no slip; a slip between them is still found, at its own size."""
    t, res, v, enc, acc = _record(ramp_box=False, seed=1)
    res = 0.02 * np.random.default_rng(3).standard_normal(len(t))
    spiked = res.copy()
    spiked[int(round(12.0 / 0.01))] += 40 * 0.02
    spiked[int(round(15.8 / 0.01))] -= 40 * 0.02
    assert find_slips(t, spiked, v, enc, acc) == []
    t, res, v, enc, acc = _record(ramp_box=False)
    res[int(round(12.0 / 0.01))] += 40 * 0.02
    res[int(round(15.8 / 0.01))] -= 40 * 0.02
    (slip,) = find_slips(t, res, v, enc, acc)
    assert abs(slip.ratio - 0.015) < 3 * slip.ratio_sigma + 1e-3, slip


def test_a_slip_in_a_coloured_residual_is_found_at_its_size():
    """A 1.4 % slip at 0.7 m/s (9.8 mm/s) in an accelerometer residual whose noise is mostly coloured (a
    Gauss–Markov part of 0.02 m/s² over 0.3 s on 0.01 white, like a world run with every imperfection): the
    whitened detector finds it, at its size within its σ, and nothing where there is no slip (a plain window
    difference of the integrated residual read that noise as 2.5 mm/s steps and found neither)."""
    found = 0
    for seed in range(4):
        t, res, v, enc, acc = _record(False, seed=seed, speed=0.7, ratio=0.014, at=(20.0, 20.5), length=40.0,
                                      white=0.01)
        noise = _coloured(len(t), 100 + seed, 0.02, 0.3)
        slips = find_slips(t, res + noise, v, enc, acc)
        for slip in slips:
            assert abs(slip.t_start - 20.0) < 0.05 and abs(slip.t_end - 20.5) < 0.05, slip
            assert abs(slip.ratio - 0.014) < 3 * slip.ratio_sigma + 5e-4, slip
        found += len(slips)
        quiet = 0.01 * np.random.default_rng(50 + seed).standard_normal(len(t)) + noise
        assert find_slips(t, quiet, v, enc, acc) == []
    assert found >= 3


def test_impacts_in_a_smooth_residual_are_taken_out():
    """A smooth residual (mostly coloured: the middle of three samples is their median more than half of the
    time, where the impacts' robust scale was zero and they were kept) with two impacts of opposite sign 3.8 s
    apart: no slip."""
    t, res, v, enc, acc = _record(False, seed=1)
    # a vibration's residual: white noise through a 2 Hz low-pass, 0.01 m/s²
    b, a = butter(2, 2.0, fs=100.0)
    res = lfilter(b, a, np.random.default_rng(7).standard_normal(len(t)))
    res = 0.01 * res / res.std() + 1e-4 * np.random.default_rng(3).standard_normal(len(t))
    res[int(round(12.0 / 0.01))] += 0.4
    res[int(round(15.8 / 0.01))] -= 0.4
    assert find_slips(t, res, v, enc, acc) == []


def test_undoing_a_slip_gives_the_true_reading_back():
    t = np.arange(0.0, 10.0, 0.01)
    true = 1.2 * t
    inc = np.diff(true, prepend=0.0)
    inside = (t > 4.0) & (t <= 4.6)
    read = np.cumsum(np.where(inside, 1.02 * inc, inc))
    episode = Slip(t_start=4.0, t_end=4.6, ratio=0.02, ratio_sigma=0.0, excess=0.0)
    back = undo_slips(t, read, [episode])
    assert np.abs(back - true).max() < 1e-9
    assert np.abs(read - true).max() > 0.014


def test_a_slip_found_again_where_one_was_is_composed_with_it():
    """What a first ratio left, found in the estimate without it, is the same episode: the ratios compose."""
    from auscultador.identification.slips import merge_slips

    first = Slip(t_start=10.0, t_end=10.5, ratio=0.012, ratio_sigma=0.001, excess=0.007)
    rest = Slip(t_start=10.02, t_end=10.49, ratio=0.003, ratio_sigma=0.001, excess=0.0018)
    other = Slip(t_start=30.0, t_end=30.5, ratio=-0.01, ratio_sigma=0.001, excess=-0.006)
    (both, far) = merge_slips([first], [other, rest])
    assert (both.t_start, both.t_end) == (10.0, 10.5) and far is other
    assert abs(both.ratio - (1.012 * 1.003 - 1)) < 1e-12 and abs(both.excess - 0.0088) < 1e-12


def _slipped(episodes, speed: float, length: float = 20.0, white: float = 0.02, seed: int = 0):
    """A record at cruise after a 2 s ramp whose wheel slips over each (start, end, ratio) of ``episodes``;
    the acceleration handed to the detector is the slipped reading's own smoothed one (the estimator's
    encoder jet), whose slips ring in it."""
    dt = 0.01
    t = np.arange(0.0, length, dt)
    v = np.clip(t / 2.0, 0.0, 1.0) * speed
    enc = np.cumsum(v) * dt
    factor = np.ones_like(t)
    for a, b, r in episodes:
        factor[(t > a) & (t < b)] = 1.0 + r
    read = np.cumsum(factor * v) * dt
    res = white * np.random.default_rng(seed).standard_normal(len(t))
    res = res + _spline_acceleration(t, enc) - _spline_acceleration(t, read)
    return t, res, v, read, _spline_acceleration(t, read)


def test_slips_whose_pulses_ring_beside_them_are_found_at_their_sizes():
    """A world run's two misses. A 1.8 % slip at 2 m/s rings 0.05 m/s² in the encoder's acceleration 0.3 s
    after it, which read as a ramp (:data:`~.slips.STEADY`). Two slips of 1.6 and 1.2 % 0.12 s apart at 0.9 m/s
    each stood in the other's window. Each is found now, at its size."""
    for episodes, speed in (([(9.7, 10.2, -0.018)], 2.0), ([(5.26, 5.76, -0.016), (5.88, 6.38, -0.012)], 0.9)):
        t, res, v, enc, acc = _slipped(episodes, speed)
        found = find_slips(t, res, v, enc, acc)
        assert len(found) == len(episodes), found
        for slip, (a, b, r) in zip(found, episodes, strict=True):
            assert abs(slip.t_start - a) < 0.05 and abs(slip.t_end - b) < 0.05, slip
            assert abs(slip.ratio - r) < 3 * slip.ratio_sigma + 1e-3, (slip, r)


def test_a_slip_in_a_ramp_is_found_and_a_delays_box_across_the_ramp_is_not():
    """In a ramp a slip's edges are speed steps of r times the speed at each, so their sizes follow the speed;
    the box a delay leaves across a ramp (−τ a) rises and falls by as much. A 1.5 % slip 0.6 … 1.4 s into a
    2 s start ramp (0.36 → 0.84 m/s) is found at its size (the steady-running test alone refused it: a
    start-ramp slip left in read a 1.8 m/s world's delay 2.1 ms for none); a 10 ms delay's box across a ramp
    from 1 to 3 s is not a slip; :func:`~.slips._ramp_ratio` takes edges whose sizes follow the speed and
    refuses equal ones and ones that do not."""
    from auscultador.identification import slips as sl

    t, res, v, enc, acc = _record(ramp_box=False, at=(0.6, 1.4))
    (slip,) = find_slips(t, res, v, enc, acc)
    assert abs(slip.ratio - 0.015) < 3 * slip.ratio_sigma + 5e-4, slip
    assert abs(slip.t_start - 0.6) < 0.05 and abs(slip.t_end - 1.4) < 0.05, slip
    assert sl._ramp_ratio(-0.015 * 0.36, 0.015 * 0.84, 0.36, 0.84, 1e-3)[0] == pytest.approx(0.015)
    assert sl._ramp_ratio(-0.006, 0.006, 0.6, 1.2, 1e-3) is None           # equal edges: a box, not a slip
    assert sl._ramp_ratio(-0.006, 0.020, 0.6, 1.2, 1e-3) is None           # sizes that do not follow the speed
    dt = 0.01
    t = np.arange(0.0, 20.0, dt)
    speed = 1.2
    v = np.clip((t - 1.0) / 2.0, 0.0, 1.0) * speed
    acc = np.where((t > 1.0) & (t < 3.0), speed / 2.0, 0.0)
    enc = np.cumsum(v) * dt
    box = np.where((t > 1.0) & (t < 3.0), -0.01 * speed / 2.0, 0.0)
    res = 0.02 * np.random.default_rng(5).standard_normal(len(t)) + np.gradient(box, dt)
    assert find_slips(t, res, v, enc, acc) == []


def _smooth_ramp_record(slip_at, ratio: float, delay: float, seed: int, speed: float = 1.5, ramp: float = 2.0,
                        length: float = 12.0):
    """A smoothstep start ramp to ``speed`` (the worlds' ramp), a logger delay ``delay`` the fit left in it (the
    residual −τ ȧ), and a slip of ``ratio`` over ``slip_at`` (or none)."""
    from auscultador.ramps import smoothstep, smoothstep_parts

    dt = 0.01
    t = np.arange(0.0, length, dt)
    u = t / ramp
    v = speed * smoothstep(u)
    acc = speed / ramp * smoothstep_parts(u)[2]
    enc = np.cumsum(v) * dt
    res = 0.02 * np.random.default_rng(seed).standard_normal(len(t)) - delay * np.gradient(acc, dt)
    read = enc
    if slip_at is not None:
        inside = (t > slip_at[0]) & (t < slip_at[1])
        read = np.cumsum(np.where(inside, 1.0 + ratio, 1.0) * v) * dt
        res = res + _spline_acceleration(t, enc) - _spline_acceleration(t, read)
    # what the estimator gives the detector: the encoder's reading, its speed and smoothed acceleration
    return t, res, np.gradient(read, dt), read, _spline_acceleration(t, read)


def test_a_slip_across_a_ramps_end_is_found_by_its_steady_edge():
    """A slip that starts in the ramp and ends at cruise, a 10 ms delay's leftover in the ramp beside it: its
    end stands where the vehicle runs steadily, where no leftover makes an edge, and gives its ratio (1.5:90:31's
    start-ramp slip in the world with every imperfection; refused before as a ramp's box whose edges' sizes
    differ by only r Δv). The delay's leftover alone, whose edges are in the ramp, is still no slip."""
    for seed in range(3):
        t, res, v, enc, acc = _smooth_ramp_record((1.63, 2.13), 0.018, 0.01, seed)
        (slip,) = find_slips(t, res, v, enc, acc)
        assert abs(slip.ratio - 0.018) < 3 * slip.ratio_sigma + 5e-4, slip
        assert abs(slip.t_start - 1.63) < 0.05 and abs(slip.t_end - 2.13) < 0.05, slip
        t, res, v, enc, acc = _smooth_ramp_record(None, 0.0, 0.01, seed)
        assert find_slips(t, res, v, enc, acc) == []
        t, res, v, enc, acc = _smooth_ramp_record(None, 0.0, 0.03, seed)
        assert find_slips(t, res, v, enc, acc) == []


def test_a_stray_edge_inside_an_episode_does_not_hide_the_slip():
    """A third, weaker edge between a slip's two (coloured noise or an impact the median left: 0.7:40:1 with every
    imperfection doubled read +8.9 σ 0.14 s after a 2.9 % slip's −14.6 σ start) made neither neighbouring pair an
    episode there (one too short, one of one sign), and the slip was missed; here, 0.3 s in, the start paired with
    it into a slip of half the length. The slip's own edges pair across it."""
    from auscultador.identification.slips import edge_template

    t, res, v, enc, acc = _record(ramp_box=False)
    (clean,) = find_slips(t, res, v, enc, acc)
    dt = t[1] - t[0]
    pulse = edge_template(dt, 0.1, 0.5)
    k, half = int(round(10.3 / dt)), len(pulse) // 2
    stray = res.copy()
    stray[k - half:k + half + 1] += 0.8 * (0.015 * 1.2) * pulse
    (slip,) = find_slips(t, stray, v, enc, acc)
    assert abs(slip.t_start - 10.0) < 0.05 and abs(slip.t_end - 10.6) < 0.05, slip
    assert abs(slip.ratio - clean.ratio) < 2 * slip.ratio_sigma, (slip, clean)
