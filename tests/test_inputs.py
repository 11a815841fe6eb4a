"""Bad vehicle and track files are refused with a message naming the file, the line or key, and the rule."""

import shutil

import numpy as np
import pytest

import auscultador as au
from auscultador.io import track_files as tf
from auscultador.resources import default_vehicle_file


def test_default_vehicle_values_and_immutability(vehicle):
    assert vehicle.masses[2] == 6.0 and vehicle.L == 0.0675 and vehicle.k == 60.0
    np.testing.assert_allclose(vehicle.G2G3, [0.165, 0.005, -0.022])
    assert vehicle.inertia[4][0, 1] == 1.98e-5
    with pytest.raises(ValueError):
        vehicle.G2G3[0] = 1.0
    with pytest.raises(AttributeError):
        vehicle.k = 1.0


@pytest.mark.parametrize("old,new,key", [
    ("k = 60.0", "", "spring.k"),
    ("m3 = 0.3", "m3 = -0.3", "inertia.m3"),
    ("G2G3 = [0.165, 0.005, -0.022]", "G2G3 = [0.165, 0.005]", "geometry.G2G3"),
    ("I2 = [2.09e-2, 7.64e-5, 9.09e-4, 5.80e-2, 2.44e-4, 7.22e-2]", "I2 = [1, 0, 0, 1, 0, -1]", "inertia.I2"),
    ('v_lim = 0.05', 'v_lim = "fast"', "friction.v_lim"),
])
def test_bad_vehicle_entry_names_file_and_key(tmp_path, old, new, key):
    text = default_vehicle_file().read_text()
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new))
    with pytest.raises(au.InputError) as err:
        au.load_vehicle(bad)
    assert str(bad) in str(err.value) and key in str(err.value)


def test_vehicle_file_not_toml(tmp_path):
    bad = tmp_path / "v.toml"
    bad.write_text("[geometry\nG2G3 = 1\n")
    with pytest.raises(au.InputError, match="line 1"):
        au.load_vehicle(bad)


def _copy(track_dir, tmp_path):
    dst = tmp_path / "track"
    shutil.copytree(track_dir, dst)
    return dst


def _edit_line(path, lineno, transform):
    lines = path.read_text().splitlines()
    lines[lineno - 1] = transform(lines[lineno - 1])
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("fname,edit,message", [
    (tf.TRACK_INPUT, lambda l: l + " 7", "expected 11 columns"),
    (tf.TRACK_INPUT, lambda l: l.replace(l.split()[3], "abc", 1), "is not a number"),
    (tf.TRACK_IRR, lambda l: " ".join(l.split()[:2] + ["nan"] + l.split()[3:]), "not finite"),
    (tf.TRACK_IRR, lambda l: " ".join(l.split()[:1] + ["1.5"] + l.split()[2:]), "is the file in mm"),
    (tf.VEL_PROFILE, lambda l: " ".join(l.split()[:1] + ["700"] + l.split()[2:]), "is the file in mm"),
    (tf.VEL_PROFILE, lambda l: " ".join(l.split()[:3] + ["0.0"]), "t must increase"),
    (tf.TRACK_INPUT, lambda l: " ".join(["0.0"] + l.split()[1:]), "s must increase"),
])
def test_bad_track_file_names_file_and_line(straight_track_dir, tmp_path, fname, edit, message):
    folder = _copy(straight_track_dir, tmp_path)
    _edit_line(folder / fname, 40, edit)
    with pytest.raises(au.InputError) as err:
        au.load_track(folder)
    text = str(err.value)
    assert fname in text and "line 40" in text and message in text


def test_profile_leaving_the_track_is_refused(straight_track_dir, tmp_path):
    folder = _copy(straight_track_dir, tmp_path)
    prof = tf.read_vel_profile(folder / tf.VEL_PROFILE)
    prof[:, 0] += 7.5   # the run now ends beyond the 8 m track
    tf.write_table(folder / tf.VEL_PROFILE, prof)
    with pytest.raises(au.InputError, match="outside the track") as err:
        au.load_track(folder)
    assert tf.VEL_PROFILE in str(err.value) and "line" in str(err.value)


def test_inconsistent_profile_warns(straight_track_dir, tmp_path):
    folder = _copy(straight_track_dir, tmp_path)
    prof = tf.read_vel_profile(folder / tf.VEL_PROFILE)
    prof[:, 1] *= 1.5
    tf.write_table(folder / tf.VEL_PROFILE, prof)
    with pytest.warns(au.track.TrackWarning, match="v column"):
        au.load_track(folder)


def test_missing_folder_and_file(tmp_path):
    with pytest.raises(au.InputError, match="not found"):
        au.load_track(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(au.InputError, match=tf.TRACK_INPUT):
        au.load_track(tmp_path / "empty")


def test_advance_is_one_smooth_function_and_its_derivatives(straight_model):
    track = straight_model.track
    t = np.linspace(0.1, 4.9, 97)
    sva = track.advance_at(t)
    prof = track.profile
    np.testing.assert_allclose(sva[:, 0], np.interp(t, prof[:, 3], prof[:, 0]), atol=1e-6)
    np.testing.assert_allclose(sva[:, 1], np.interp(t, prof[:, 3], prof[:, 1]), atol=1e-4)
    np.testing.assert_allclose(sva[:, 2], np.interp(t, prof[:, 3], prof[:, 2]), atol=2e-2)
    h = 1e-4
    num = (track.advance_at(t + h)[:, 0] - track.advance_at(t - h)[:, 0]) / (2 * h)
    np.testing.assert_allclose(num, sva[:, 1], atol=1e-7)


def test_plain_and_annotated_tables_read_the_same(straight_track_dir, tmp_path):
    from auscultador.io import track_files as tf

    path = straight_track_dir / tf.TRACK_IRR
    fast, lines = tf.read_table(path, 5, tf.TRACK_IRR_COLUMNS)
    text = path.read_text().splitlines()
    annotated = tmp_path / "irr.txt"    # a comment, a blank line and commas: the line-by-line reader
    annotated.write_text("% header\n" + "\n".join(text[:3]) + "\n\n" + "\n".join(t.replace(" ", ",", 1)
                                                                               for t in text[3:]) + "\n")
    slow, slow_lines = tf.read_table(annotated, 5, tf.TRACK_IRR_COLUMNS)
    np.testing.assert_array_equal(fast, slow)
    np.testing.assert_array_equal(lines, np.arange(1, len(text) + 1))
    assert slow_lines[0] == 2 and slow_lines[3] == 6
    blank = tmp_path / "blank.txt"      # blank lines only: still the fast reader, lines counted
    blank.write_text("\n".join(text[:3]) + "\n\n" + "\n".join(text[3:]) + "\n")
    data, blank_lines = tf.read_table(blank, 5, tf.TRACK_IRR_COLUMNS)
    np.testing.assert_array_equal(data, fast)
    assert blank_lines[3] == 5
