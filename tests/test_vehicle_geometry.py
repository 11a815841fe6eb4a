"""A vehicle of another geometry than the thesis's: longer chassis, rear wheels nearer G2, other wheel radii,
guide offsets and half gauge. The initial state, the track-fit checks and the figures must follow its file,
not the thesis's numbers."""

from __future__ import annotations

import re

import numpy as np
import pytest

import auscultador as au
from auscultador import plotting
from auscultador.io import track_files as tf
from auscultador.resources import default_vehicle_file
from auscultador.track.geometry import BLEND_CLEARANCE, BLEND_ZERO, blend_shift

from .synthetic import write_test_track

#: Entries changed from models/thesis_vehicle.toml, chosen so that the straight start still puts every wheel on
#: its rail: the chassis 5 cm longer with its rear wheels 4 cm nearer G2 (behind 0.06 m, ahead 0.234 m against
#: the thesis's 0.1 and 0.169), larger wheels (heights compensated in G2G3z and the wheel offsets), the front
#: wheel 1.5 cm further ahead on its suspension, and a half gauge of 70 mm (the rear wheels and the guide's
#: lateral offset widened to match).
OTHER = {
    "G2G3": "[0.215, 0.005, -0.027]",
    "G3G5": "[0.003, -0.0715, -0.028]",
    "G2O1": "[-0.06, 0.0745, -0.048]",
    "G2O2": "[-0.06, -0.0655, -0.048]",
    "G4O3": "[0.060, -0.001, -0.025]",
    "G5O4": "[0.001, 0.001, -0.024]",
    "G4O5": "[-0.004, -0.001, -0.027]",
    "wheel_radii": "[0.045, 0.045, 0.014, 0.014, 0.012]",
    "half_gauge": "0.070",
}


@pytest.fixture(scope="module")
def other_vehicle(tmp_path_factory):
    text = default_vehicle_file().read_text(encoding="utf-8")
    for key, value in OTHER.items():
        text, n = re.subn(rf"(?m)^{key} = [^#\n]*", f"{key} = {value}  ", text)
        assert n == 1, key
    path = tmp_path_factory.mktemp("other_vehicle") / "other.toml"
    path.write_text(text, encoding="utf-8")
    return au.load_vehicle(path)


@pytest.fixture(scope="module")
def other_track_dir(tmp_path_factory):
    return write_test_track(tmp_path_factory.mktemp("other_track"), length=4.0, curve=False, t_end=2.0)


@pytest.fixture(scope="module")
def other_model(other_vehicle, other_track_dir):
    return au.VehicleModel(other_vehicle, au.load_track(other_track_dir, vehicle=other_vehicle))


@pytest.fixture(scope="module")
def other_run(other_model):
    return au.simulate(other_model, t_end=1.5, dt=0.01)


def test_derived_geometry_follows_the_file(other_vehicle):
    thesis = au.load_vehicle()
    assert thesis.footprint() == pytest.approx((0.1, 0.169))
    assert thesis.w_nominal == pytest.approx(0.137) and thesis.half_gauge == 0.0675
    assert other_vehicle.footprint() == pytest.approx((0.06, 0.234))
    assert other_vehicle.half_gauge == 0.07
    assert other_vehicle.w_nominal == pytest.approx(0.14 + 0.001 + 0.001)
    assert other_vehicle.g2_ahead_of_t == pytest.approx(0.06)


def test_initial_state_satisfies_the_constraints(other_model, other_vehicle):
    q0, s0, dq0, ds0 = other_model.initial_state()
    assert np.abs(other_model.constraints(0.0, q0, s0)).max() < 1e-12
    s_v = float(other_model.track.advance(0.0)[0])
    x = other_vehicle.contact_offsets()
    # At the straight-start guess: the start blend (eq. 5.5) moves ahead with this vehicle's front contacts
    # (0.234 m ahead of G2, past the thesis's 0.2 m), so no irregularity reaches any wheel at rest.
    assert other_model.track.blend_start == pytest.approx(s_v + 0.234 + BLEND_CLEARANCE - BLEND_ZERO)
    np.testing.assert_allclose(s0[2:], [s_v + x[c] for c in "PQSTU"], rtol=0, atol=1e-12)
    assert q0[9] == pytest.approx(other_vehicle.w_nominal, abs=1e-12)   # w: this vehicle's suspension opening
    assert q0[2] == pytest.approx(0.045 + 0.048, abs=1e-12)   # G2 height R1 - G2O1z (thesis: 0.088)


def test_thesis_vehicle_keeps_the_thesis_blend(other_track_dir):
    thesis = au.load_vehicle()
    assert blend_shift(thesis) == 0.0 and blend_shift(None) == 0.0
    s_v = float(tf.read_vel_profile(other_track_dir / tf.VEL_PROFILE)[0, 0])
    assert au.load_track(other_track_dir, vehicle=thesis).blend_start == s_v
    assert au.load_track(other_track_dir).blend_start == s_v


def _shifted_track(src, dst, shift: float):
    """A copy of the track folder whose run is moved by ``shift`` metres along the track."""
    dst.mkdir()
    for name in (tf.TRACK_INPUT, tf.TRACK_IRR):
        (dst / name).write_bytes((src / name).read_bytes())
    prof = tf.read_vel_profile(src / tf.VEL_PROFILE)
    prof[:, 0] += shift
    tf.write_table(dst / tf.VEL_PROFILE, prof)
    return dst


def test_track_fit_check_follows_the_vehicle(other_vehicle, other_track_dir, tmp_path):
    thesis = au.load_vehicle()
    prof = tf.read_vel_profile(other_track_dir / tf.VEL_PROFILE)
    lo, hi = -au.Track.extension, 4.0 + au.Track.extension
    # G2 starts 0.08 m inside the continued rails: the thesis's rear wheels (0.1 m behind) are off them, the
    # other vehicle's (0.06 m) are on.
    rear = _shifted_track(other_track_dir, tmp_path / "rear", lo + 0.08 - prof[0, 0])
    with pytest.raises(au.InputError, match="needs 0.1 m behind"):
        au.load_track(rear)
    au.load_track(rear, vehicle=other_vehicle)
    # G2 ends 0.2 m before the rails' end: the thesis's front contacts (0.169 m ahead) stay on, the other's
    # (0.234 m) do not.
    front = _shifted_track(other_track_dir, tmp_path / "front", hi - 0.2 - prof[:, 0].max())
    au.load_track(front, vehicle=thesis)
    with pytest.raises(au.InputError, match="0.234 m ahead"):
        au.load_track(front, vehicle=other_vehicle)
    # A model checks its own vehicle again, whichever vehicle the track was loaded for.
    with pytest.raises(au.InputError, match="outside the track"):
        au.VehicleModel(other_vehicle, au.load_track(front))


def test_simulate_and_figures_follow_the_vehicle(other_run, other_model, other_vehicle):
    assert other_run.t[-1] == pytest.approx(1.5)
    assert np.abs(other_model.constraints(other_run.t[-1], other_run.q[-1], other_run.s[-1])).max() < 1e-6
    figs = plotting.run_figures(other_run, other_model.track, other_model)
    w = figs["w_gauge"].axes[0]
    line = next(ln for ln in w.get_lines() if ln.get_gid() == "w_deviation")
    np.testing.assert_allclose(line.get_ydata(), 1e3 * (other_run["w"] - other_vehicle.w_nominal))
    assert abs(line.get_ydata()[0]) < 0.05   # mm, at rest: w is this vehicle's nominal (the thesis's is 5 mm off)
    assert "0.142" in line.get_label()
    # G2's arc length from the rear contact uses this vehicle's G2O1x: at t = 0 it is the profile's start.
    s_v = plotting.g2_arc_length(other_run, other_vehicle)
    assert s_v[0] == pytest.approx(float(other_model.track.advance(0.0)[0]), abs=1e-9)
    # The cross-level roll reference divides by this vehicle's 2L.
    roll = next(ln for ln in figs["phi3_cross_level"].axes[0].get_lines() if ln.get_gid() == "cross_level_roll")
    sP = other_run["sP"]
    track = other_model.track
    expect = np.atleast_2d(track.design_angles(sP))[:, 0] + track.irregularities_at(sP)[:, 1] / (2 * 0.07)
    np.testing.assert_allclose(roll.get_ydata(), 1e3 * expect)


def test_track_builder_follows_the_vehicle(other_vehicle, tmp_path):
    # velocity.start = 0.08 m: the thesis's rear wheels (0.1 m behind G2) would stand before the track's start,
    # this vehicle's (0.06 m) do not.
    from auscultador.resources import data_dir
    from auscultador.trackbuilder import load_definition

    text = (data_dir("tracks") / "straight.toml").read_text(encoding="utf-8")
    path = tmp_path / "early.toml"
    path.write_text(re.sub(r"(?m)^start = 0.5", "start = 0.08", text), encoding="utf-8")
    with pytest.raises(au.InputError, match="must be >= 0.1 m"):
        load_definition(path)
    assert load_definition(path, other_vehicle).vehicle is other_vehicle
