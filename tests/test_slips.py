"""The slip detector (identification/slips.py) on residuals made by hand: a box in the integrated imu_ax residual
is a slip where the vehicle runs steadily, and not in a ramp (where a delay left in the model makes one too)."""

import numpy as np

from auscultador.identification.slips import Slip, find_slips, undo_slips


def _record(ramp_box: bool, seed: int = 0):
    dt = 0.01
    t = np.arange(0.0, 20.0, dt)
    v = np.clip(t / 2.0, 0.0, 1.0) * 1.2              # a 2 s ramp to 1.2 m/s
    acc = np.where(t < 2.0, 0.6, 0.0)
    enc = np.cumsum(v) * dt
    rng = np.random.default_rng(seed)
    res = 0.02 * rng.standard_normal(len(t))          # the accelerometer's white noise, m/s²
    box = np.zeros(len(t))
    if ramp_box:
        box[(t > 0.0) & (t < 2.0)] = -0.01 * 0.6      # a 10 ms delay left in the ramp: −τ a
    else:
        box[(t > 10.0) & (t < 10.6)] = -0.015 * 1.2   # a +1.5 % slip at cruise: −r v
    # the residual's integral is the box: its derivative, pulses at the edges
    res = res + np.gradient(box, dt)
    return t, res, v, enc, acc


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
