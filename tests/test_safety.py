"""Issue 11's named defects, one test each: vehicle files, track-file units, impossible curves and speeds, safe
outputs and the command line's exit codes."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest

import auscultador as au
from auscultador.cli import main
from auscultador.errors import InputError
from auscultador.io import track_files as tf
from auscultador.io.outputs import atomic_write_text, check_output, check_size
from auscultador.resources import default_vehicle_file

VEHICLE = default_vehicle_file().read_text(encoding="utf-8")


def _run(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def _vehicle(tmp_path, old, new) -> Path:
    assert old in VEHICLE
    path = tmp_path / "vehicle.toml"
    path.write_text(VEHICLE.replace(old, new), encoding="utf-8")
    return path


# ---- vehicle files -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("old, new, key, words", [
    ("mu = 0.4", "mu = -0.4", "friction.mu", ">= 0"),
    ("half_gauge = 0.0675", "half_gauge = 67.5", "environment.half_gauge", "mm"),
    ("l0 = 0.01905", "l0 = 0.01905\ndamping = 3.0", "spring.damping", "unknown key"),
    ("m5 = 0.4", "m5 = 0.4\nm6 = 1.0", "inertia.m6", "unknown key"),
    ("m2 = 6.0", "m2 = 6000", "inertia.m2", "out of range"),
    ("l0 = 0.01905", "l0 = 19.05", "spring.l0", "mm"),
    ("imu_ax = { sigma = 0.02,", "imu_ax = { sgima = 0.02,", "sensors.noise.imu_ax.sgima", "did you mean 'sigma'"),
    ("[spring]", "[sprng]", "sprng", "did you mean 'spring'"),
    ("G4O3 = [0.045, -0.001, -0.027]", "G4O3 = [0.045, -0.001, -0.037]", "geometry.G4O3", "straight-start"),
    ("G2O2 = [-0.1, -0.063, -0.048]", "G2O2 = [-0.1, -0.083, -0.048]", "environment.half_gauge", "0.0775"),
    ("I2 = [2.09e-2, 7.64e-5, 9.09e-4, 5.80e-2, 2.44e-4, 7.22e-2]", "I2 = [209.0, 0.764, 9.09, 580.0, 2.44, 722.0]",
     "inertia.I2", "gyration"),
])
def test_vehicle_file_refusals(tmp_path, old, new, key, words):
    path = _vehicle(tmp_path, old, new)
    with pytest.raises(InputError) as e:
        au.load_vehicle(path)
    msg = str(e.value)
    assert str(path) in msg and f"'{key}'" in msg and words in msg, msg
    assert e.value.line is not None, msg


def test_thesis_vehicle_still_loads():
    v = au.load_vehicle()
    assert v.L == 0.0675 and v.mu == 0.4 and v.masses[2] == 6.0


def test_track_definition_and_vehicle_share_the_key_checker():
    from auscultador import trackbuilder
    from auscultador.io.tomlfile import TomlReader
    from auscultador.vehicle import parameters

    assert issubclass(parameters._Reader, TomlReader) and trackbuilder.definition.TomlReader is TomlReader


# ---- track files: units and curves ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A short track with a curve, a cant ramp and a grade, and its three tables."""
    root = tmp_path_factory.mktemp("safety")
    (root / "def.toml").write_text("""
name = "safety"
[[plan]]
type = "straight"
length = 2.0
[[plan]]
type = "clothoid"
length = 1.0
[[plan]]
type = "arc"
radius = 10.0
turn = "left"
length = 3.0
[[vertical]]
type = "grade"
length = 2.0
grade = 0.0
[[vertical]]
type = "curve"
length = 1.0
[[vertical]]
type = "grade"
length = 3.0
grade = 0.02
[[cant]]
type = "constant"
length = 2.0
[[cant]]
type = "ramp"
length = 1.0
[[cant]]
type = "constant"
length = 3.0
phi = 0.05
[velocity]
cruise = 1.0
duration = 4.0
ramp_time = 1.0
""")
    from auscultador.trackbuilder import build_track

    return build_track(root / "def.toml", root / "track")


def _variant(tmp_path, folder, change, which=tf.TRACK_INPUT) -> Path:
    out = tmp_path / "variant"
    shutil.copytree(folder, out)
    a = np.loadtxt(out / which)
    tf.write_table(out / which, change(a))
    return out / which


def _deg(col):
    def change(a):
        a[:, col] = np.degrees(a[:, col])
        return a
    return change


def _wrap(a):
    a[len(a) // 2:, 3] -= 2 * np.pi
    return a


def _mm(a):
    a[:, [0, 8, 9, 10]] *= 1000
    a[:, 4:8] /= 1000
    return a


def _small_cant_deg(a):
    a[:, [1, 6]] *= 0.05
    a[:, 1] = np.degrees(a[:, 1])
    return a


@pytest.mark.parametrize("change, words", [
    (_deg(3), "column 4 (psi_t) is in degrees"), (_deg(2), "theta_t"), (_deg(1), "phi_t"),
    (_wrap, "wrapped"), (_mm, "in mm"), (_small_cant_deg, "column 2 (phi_t) changes 57.3 times"),
])
def test_track_input_unit_mistakes_are_named(tmp_path, built, change, words):
    path = _variant(tmp_path, built, change)
    with pytest.raises(InputError) as e:
        tf.read_track_input(path)
    assert words in str(e.value) and e.value.line is not None and e.value.path == path, str(e.value)


def test_good_track_input_passes_the_unit_checks(built):
    assert tf.read_track_input(built / tf.TRACK_INPUT).shape[1] == 11


def test_curve_below_min_curve_radius_refused_for_track_files(tmp_path, built):
    def tight(a):
        a[:, 4] *= 6  # R = 10 m -> 1.67 m
        return a

    path = _variant(tmp_path, built, tight)
    track = au.load_track(path.parent)
    with pytest.raises(InputError, match="below the vehicle's min_curve_radius 2 m") as e:
        au.model.VehicleModel(au.load_vehicle(), track)
    assert e.value.path == path and e.value.line is not None


def test_curve_below_min_curve_radius_refused_by_builder(tmp_path):
    text = (Path(au.__file__).parent.parent / "tracks" / "default.toml").read_text()
    (tmp_path / "d.toml").write_text(text.replace("min_radius = 10.0", "min_radius = 1.0"))
    with pytest.raises(InputError, match="below the vehicle's min_curve_radius"):
        au.trackbuilder.load_definition(tmp_path / "d.toml")


def test_wheel_lifting_speed_refused_by_builder_and_thesis_speed_accepted(tmp_path):
    from auscultador.trackbuilder import build_arrays, load_definition
    from auscultador.vehicle.feasibility import speed_demands

    text = (Path(au.__file__).parent.parent / "tracks" / "default.toml").read_text()
    fast = text.replace("cruise = 2.0", "cruise = 10.0").replace("duration = 50.0", "duration = 9.0")
    assert fast != text
    (tmp_path / "fast.toml").write_text(fast)
    with pytest.raises(InputError, match="would lift a wheel") as e:
        build_arrays(load_definition(tmp_path / "fast.toml"))
    assert e.value.key == "velocity"
    # The default run (2 m/s) uses a few per cent of the limits.
    (tmp_path / "ok.toml").write_text(text)
    b = build_arrays(load_definition(tmp_path / "ok.toml"))
    worst = speed_demands(b.track_input, b.track_irr, b.vel_profile, au.load_vehicle())
    assert max(r for r, _, _ in worst.values()) < 0.1


# ---- safe outputs --------------------------------------------------------------------------------------------
def test_atomic_write_through_symlink_and_permissions(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    atomic_write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    fresh = tmp_path / "fresh.csv"
    atomic_write_text(fresh, "x")
    assert stat.S_IMODE(fresh.stat().st_mode) == 0o666 & ~_umask()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh.csv", "link.csv", "real.csv"]


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_special_files_and_directories_refused(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for bad, words in ((fifo, "FIFO"), (tmp_path, "directory"), (Path("/dev/null"), "device")):
        with pytest.raises(InputError, match=words):
            atomic_write_text(bad, "x")
        with pytest.raises(InputError, match=words):
            check_output(bad)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_output_equal_to_an_input_refused(tmp_path):
    inp = tmp_path / "velProfile.txt"
    inp.write_text("1 2 3 4\n")
    link = tmp_path / "alias.txt"
    link.symlink_to(inp)
    hard = tmp_path / "hard.txt"
    os.link(inp, hard)
    for out in (inp, link, hard, tmp_path / "." / "velProfile.txt"):
        with pytest.raises(InputError, match="refusing to overwrite an input"):
            check_output(out, "--out", [inp])
    with pytest.raises(InputError, match="Not a directory|not a folder"):
        check_output(inp / "x.csv", "--out")


def test_interrupted_write_leaves_old_file_and_no_temp(tmp_path):
    from auscultador.io.outputs import atomic_write

    out = tmp_path / "run.csv"
    out.write_text("old")

    def write(tmp):
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(out, write)
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["run.csv"]


def test_table_and_sidecar_are_written_together(tmp_path):
    """A signal after the table's temporary file is complete but before the sidecar's leaves both old and no
    temporary; without one both are new; a SIGTERM that lands during the renames is delivered after them."""
    import os
    import signal

    from auscultador.io.outputs import (
        Terminated,
        install_termination_handler,
        restore_termination_handler,
        written_together,
    )

    table, side = tmp_path / "run.csv", tmp_path / "run.csv.json"
    table.write_text("old")
    side.write_text("old side")
    previous = install_termination_handler()
    try:
        with pytest.raises(Terminated):
            with written_together():
                atomic_write_text(table, "new")
                os.kill(os.getpid(), signal.SIGTERM)  # the handler raises here, before the sidecar
                atomic_write_text(side, "new side")
        assert table.read_text() == "old" and side.read_text() == "old side"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.csv.json"]

        real_replace = os.replace
        calls = []

        def replace(a, b):
            if not calls:
                os.kill(os.getpid(), signal.SIGTERM)  # held off until both renames are done
            calls.append(b)
            real_replace(a, b)

        with pytest.raises(Terminated):
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(os, "replace", replace)
                with written_together():
                    atomic_write_text(table, "new")
                    atomic_write_text(side, "new side")
        assert len(calls) == 2
        assert table.read_text() == "new" and side.read_text() == "new side"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.csv.json"]
    finally:
        restore_termination_handler(previous)


def test_size_limit(monkeypatch):
    with pytest.raises(InputError, match="would write ~71.4 GB"):
        check_size(71.4e9, "run.csv")
    check_size(71.4e9, "run.csv", force=True)
    monkeypatch.setenv("AUSCULTADOR_MAX_OUTPUT", "1e3")
    with pytest.raises(InputError):
        check_size(2e3, "x")


# ---- command line --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, code, words", [
    (["simulate", "--t-end", "nan"], 2, "--t-end"),
    (["simulate", "--dt", "0"], 2, "--dt"),
    (["simulate", "--seed", "-1", "--t-end", "0.05"], 2, "--seed"),
    (["simulate", "--dt", "1e-6"], 2, "would write ~71.4 GB"),
    (["identify", "--measurements", "m.csv", "--track", "/nonexistent", "--knot-spacing", "0.05"], 2,
     "track folder not found"),
    (["identify", "--measurements", "m.csv", "--track", "TRACK", "--knot-spacing", "nan"], 2, "--knot-spacing"),
    (["identify", "--measurements", "m.csv", "--track", "TRACK", "--knot-spacing", "1e-5"], 2, "--knot-spacing"),
    (["observability", "--speed", "1", "--out", "x.csv"], 2, "not an image format"),
])
def test_cli_refusals(tmp_path, monkeypatch, built, argv, code, words):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "m.csv").write_text("t\n0\n")
    argv = [str(built) if a == "TRACK" else a for a in argv]
    got, err = _run(argv)
    assert got == code and words in err and "Traceback" not in err, err


def test_cli_out_is_directory_or_input(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    vehicle = tmp_path / "v.toml"
    vehicle.write_text(VEHICLE)
    got, err = _run(["simulate", "--out", tmp_path, "--t-end", "0.05"])
    assert got == 2 and "--out is a directory" in err
    got, err = _run(["simulate", "--out", vehicle, "--vehicle", vehicle, "--t-end", "0.05"])
    assert got == 2 and "refusing to overwrite an input" in err and vehicle.read_text() == VEHICLE


def test_duplicated_csv_column(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("t,imu_ax,imu_ax\n0,1,2\n")
    with pytest.raises(InputError, match="'imu_ax' appears twice"):
        au.simulation.results.read_csv_columns(path)


def test_unexpected_error_is_one_line_and_exit_3(monkeypatch, tmp_path):
    import auscultador.cli.observability as obs

    def boom(args):
        raise ZeroDivisionError("deep inside")

    monkeypatch.setattr(obs, "handler", boom)
    parser_argv = ["observability", "--speed", "1", "--out", str(tmp_path / "o.png")]
    got, err = _run(parser_argv)
    assert got == 3 and "ZeroDivisionError: deep inside" in err and "Traceback" not in err
    got, err = _run(["--verbose", *parser_argv])
    assert got == 3 and "Traceback" in err


def test_wheel_lifting_speed_in_track_files_warns_when_the_model_is_built(built):
    from auscultador.track import Track
    from auscultador.vehicle.feasibility import FeasibilityWarning

    design = tf.read_track_input(built / tf.TRACK_INPUT)
    t = np.linspace(0.0, 0.6, 61)
    fast = np.column_stack([0.5 + 7.0 * t, np.full_like(t, 7.0), np.zeros_like(t), t])  # 7 m/s into R = 10 m
    with pytest.warns(FeasibilityWarning, match="would lift a wheel"):
        au.model.VehicleModel(au.load_vehicle(), Track.from_arrays(design, None, fast, source=built))
    slow = fast * np.array([1.0, 1 / 7, 1.0, 1.0])
    slow[:, 0] = 0.5 + t
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", FeasibilityWarning)
        au.model.VehicleModel(au.load_vehicle(), Track.from_arrays(design, None, slow, source=built))


def test_special_input_files_are_refused_not_read(tmp_path):
    """A FIFO as an input would block the command forever: it is refused without being opened."""
    fifo = tmp_path / "in.toml"
    os.mkfifo(fifo)
    for read in (au.load_vehicle, au.simulation.results.read_csv_columns,
                 lambda p: tf.read_table(p, 4, tf.VEL_PROFILE_COLUMNS)):
        with pytest.raises(InputError, match="FIFO"):
            read(fifo)
    with pytest.raises(InputError, match="Is a directory"):
        au.load_vehicle(tmp_path)


def test_identify_refuses_a_run_that_barely_moves(tmp_path, built):
    meas = tmp_path / "m.csv"
    code, err = _run(["simulate", "--track", built, "--t-end", "0.3", "--sensors", "--quiet", "--out", meas])
    assert code == 0, err
    code, err = _run(["identify", "--measurements", meas, "--track", built, "--out", tmp_path / "e.csv", "--quiet"])
    assert code == 2 and "'encoder'" in err and "advances only" in err and str(meas) in err, err
