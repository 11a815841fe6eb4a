"""Issue 21: no wrong answer that exits 0, no output over another output, every input checked before the work.

The pre-checks of a record (identification/checks.py) on a simulated run of the session's curved track with
the usual mistakes made to it; the verdict on a fit; identify's exit 3 and partial file for a failed fit (the
estimator replaced by a stub returning the statistics under test, the estimator being covered elsewhere);
output collisions; the report's input checks; the batch lock.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from auscultador.cli import main
from auscultador.errors import InputError
from auscultador.identification import IdentificationResult, Measurements
from auscultador.identification.checks import CHECKS, fit_verdict, precheck
from auscultador.io.track_files import TRACK_INPUT, read_track_input

from .synthetic import curved_design


def _run(argv) -> tuple[int, str, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def record(model):
    """8 s on the curved track (rest at 0.5 m, a clothoid from 4 m, R = 20 m), noisy sensors, 50 Hz."""
    from auscultador.sensors import add_sensor_columns
    from auscultador.simulation import simulate

    res = simulate(model, t_end=8.0, dt=0.02)
    add_sensor_columns(model, res, noise=True, seed=3)
    return Measurements(t=res.t.copy(), channels={k: np.asarray(res.extra[k], float).copy() for k in
                                                  ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz",
                                                   "lvdt", "inclinometer", "encoder")})


@pytest.fixture(scope="module")
def design(curved_track_dir):
    return read_track_input(curved_track_dir / TRACK_INPUT)


def _changed(meas: Measurements, **scale) -> Measurements:
    m = copy.deepcopy(meas)
    for name, factor in scale.items():
        m.channels[name] = m.channels[name] * factor
    return m


def test_a_correct_record_passes_every_check(record, design, vehicle):
    assert sorted(precheck(record, design, 0.5, vehicle)) == sorted(["ranges", *CHECKS])


@pytest.mark.parametrize("mistake, words, check", [
    ("g", "g read as m/s", "accel-units"),
    ("ms", "is t in ms", "time-units"),
    ("cut", "does not start at rest", "rest"),
    ("start", "is --start", "yaw"),
    ("straight", "wrong --track", "yaw"),
    ("flipped", "opposite sign", "yaw"),
    ("free_fall", "lifting off", "lift-off"),
    ("pitch", "imu_wy's sign", "signs"),
])
def test_each_mistake_is_refused_naming_its_cause_and_can_be_skipped(record, design, vehicle, mistake, words,
                                                                     check):
    meas, des, start = record, design, 0.5
    if mistake == "g":
        meas = _changed(record, imu_ax=1 / 9.81, imu_ay=1 / 9.81, imu_az=1 / 9.81)
    elif mistake == "ms":
        meas = copy.deepcopy(record)
        meas.t = meas.t * 1000
    elif mistake == "cut":
        k = 150          # 3 s in, at ~0.9 m/s
        meas = Measurements(t=record.t[k:] - record.t[k], channels={
            c: v[k:] - (v[k] if c == "encoder" else 0.0) for c, v in record.channels.items()})
        start = 0.5 + record.channels["encoder"][k]
    elif mistake == "start":
        start = 0.0       # 0.5 m off
    elif mistake == "straight":
        des = curved_design(12.0, s_curve=13.0)
    elif mistake == "flipped":
        meas = _changed(record, imu_wz=-1.0)
    elif mistake == "pitch":
        meas = _changed(record, imu_wy=-1.0)
    elif mistake == "free_fall":
        meas = copy.deepcopy(record)
        meas.channels["imu_az"][200:210] = 0.5
    with pytest.raises(InputError, match=words) as info:
        precheck(meas, des, start, vehicle, path="rec.csv")
    assert f"--skip-checks {check}" in str(info.value) and "rec.csv" in str(info.value)
    # skipped, the check lets the record through (a mistake may trip a second check too: g read as m/s^2 looks
    # like free fall, time in ms turns the heading the yaw rate integrates to a thousand times over)
    also = {"g": ["lift-off"], "ms": ["yaw"]}.get(mistake, [])
    assert check not in precheck(meas, des, start, vehicle, skip=[check, *also])


def test_a_start_within_the_tolerance_passes(record, design, vehicle):
    precheck(record, design, 0.6, vehicle)


def test_fit_verdict():
    good = {"converged": True, "iterations": [{"residual_rms": {"imu_ax": 1.1, "lvdt": 2.0}}]}
    assert fit_verdict(good) == (None, [])
    failure, _ = fit_verdict({"converged": False, "iterations": [{"residual_rms": {"imu_ax": 1.1, "lvdt": 40.0}}]})
    assert "did not converge" in failure and "lvdt" in failure and "40" in failure
    failure, _ = fit_verdict({"converged": True, "stopped": "integration failed at t = 3 s",
                              "iterations": [{"residual_rms": {"imu_wz": 3.0}}]})
    assert "stopped" in failure and "imu_wz" in failure
    failure, _ = fit_verdict({"converged": False, "iterations": []})
    assert "linearization point" in failure
    # the lead's figures, when present, win over the iteration record
    _, warn = fit_verdict({"converged": True, "fit": {"imu_az": {"rms": 55.0, "noise_sigma": 0.02}},
                           "fit_warnings": ["lvdt: 30 % down-weighted"],
                           "iterations": [{"residual_rms": {"imu_az": 1.0}}]})
    assert warn[0] == "lvdt: 30 % down-weighted" and "imu_az" in warn[1] and "55" in warn[1]


# ---- identify: a failed fit, a bad fit, collisions ----------------------------------------------------------
@pytest.fixture()
def stub_identify(monkeypatch):
    """Replace the estimation by a zero estimate carrying ``stats`` (set by the test)."""
    import auscultador.identification as ident

    holder = {"stats": {"converged": True, "iterations": [{"residual_rms": {"imu_ax": 1.0}}]}}

    def quick(measurements, track, start, vehicle=None, options=None):
        s = np.arange(start, start + 1.0, 0.01)
        stats = {"wall_time": 0.0, "time_per_metre": 0.0, **holder["stats"]}
        return IdentificationResult(s=s, irregularities=np.zeros((len(s), 4)), stats=stats,
                                    sigma=np.ones((len(s), 4)) * 1e-4)

    monkeypatch.setattr(ident, "identify", quick)
    return holder


@pytest.fixture(scope="module")
def record_csv(record, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "rec.csv"
    record.write(path)
    return path


def _identify(record_csv, track, out, *extra):
    return _run(["identify", "--measurements", record_csv, "--track", track, "--start", "0.5", "--out", out,
                 "--quiet", *extra])


def test_a_fit_that_did_not_converge_is_exit_3_and_only_a_partial_file(stub_identify, record_csv, curved_track_dir,
                                                                       tmp_path):
    stub_identify["stats"] = {"converged": False, "iterations": [{"residual_rms": {"imu_ax": 1.0, "lvdt": 80.0}}]}
    out = tmp_path / "est.csv"
    code, _, err = _identify(record_csv, curved_track_dir, out)
    assert code == 3 and err.count("error:") == 1 and "lvdt" in err and "80" in err
    assert not out.exists() and (tmp_path / "est.partial.csv").exists()
    meta = json.loads((tmp_path / "est.partial.csv.json").read_text())
    assert "did not converge" in meta["stats"]["failure"]


def test_a_converged_fit_far_above_the_noise_warns_and_says_so_in_the_sidecar(stub_identify, record_csv,
                                                                             curved_track_dir, tmp_path):
    stub_identify["stats"] = {"converged": True, "iterations": [{"residual_rms": {"imu_ax": 1.0, "imu_az": 120.0}}]}
    out = tmp_path / "est.csv"
    code, _, err = _identify(record_csv, curved_track_dir, out)
    assert code == 0 and "warning: imu_az" in err
    assert any("imu_az" in w for w in json.loads((tmp_path / "est.csv.json").read_text())["stats"]["fit_warnings"])


def test_a_precheck_refusal_comes_before_the_work_and_can_be_skipped(stub_identify, record, curved_track_dir,
                                                                     tmp_path):
    bad = tmp_path / "g.csv"
    _changed(record, imu_ax=1 / 9.81, imu_ay=1 / 9.81, imu_az=1 / 9.81).write(bad)
    code, _, err = _identify(bad, curved_track_dir, tmp_path / "est.csv")
    assert code == 2 and "accel-units" in err and not (tmp_path / "est.csv").exists()
    code, _, err = _identify(bad, curved_track_dir, tmp_path / "est.csv", "--skip-checks", "accel-units,lift-off")
    assert code == 0, err
    code, _, err = _identify(bad, curved_track_dir, tmp_path / "e2.csv", "--skip-checks", "nonsense")
    assert code == 2 and "nonsense" in err


@pytest.mark.parametrize("extra, words", [
    (["--uncertainty", "{out}.json"], "same file"),
    (["--uncertainty", "{dir}/est.partial.csv"], "same file"),
    (["--report", "{dir}", "--format", "png"], "same file"),
    (["--report", "{dir}/r", "--limits", "{dir}/missing.toml"], "--limits: file not found"),
    (["--resample", "0"], "--resample"),
    (["--resample", "1e9"], "--resample"),
    (["--calibration-length", "50"], "--calibration-length"),
])
def test_identify_refuses_before_any_work(stub_identify, record_csv, curved_track_dir, tmp_path, extra, words):
    out = tmp_path / ("index.html" if "--report" in extra and "--limits" not in extra else "est.csv")
    extra = [e.format(out=out, dir=tmp_path) for e in extra]
    code, _, err = _identify(record_csv, curved_track_dir, out, *extra)
    assert code == 2 and words in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_simulate_mat_over_the_sidecar_is_refused(tmp_path, straight_track_dir):
    out = tmp_path / "run.csv"
    code, _, err = _run(["simulate", "--track", straight_track_dir, "--out", out, "--mat", f"{out}.json",
                         "--t-end", "0.1"])
    assert code == 2 and "same file" in err and not list(tmp_path.iterdir())
    code, _, err = _run(["simulate", "--track", straight_track_dir, "--out", out, "--t-end", "1", "--dt", "5"])
    assert code == 2 and "single row" in err


# ---- report ---------------------------------------------------------------------------------------------------
@pytest.fixture()
def estimate_csv(tmp_path):
    s = np.arange(0.5, 6.0, 0.01)
    irr = 1e-4 * np.column_stack([np.sin(s * k) for k in (3, 5, 7, 11)])
    res = IdentificationResult(s=s, irregularities=irr, stats={"cruise_speed": 1.0}, sigma=np.full_like(irr, 1e-4))
    res.to_csv(tmp_path / "est.csv")
    res.sigma_to_csv(tmp_path / "sigma.csv")
    return tmp_path / "est.csv"


def _edit_rows(path, change):
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], *change(lines[1:])]) + "\n")


@pytest.mark.parametrize("change, words", [
    (lambda r: r[:1], "1 row"),
    (lambda r: r[::-1], "goes back"),
    (lambda r: r[:100] + r[170:], "not uniform"),
    (lambda r: r[:100] + r[99:], "repeats"),
])
def test_report_refuses_a_grid_it_cannot_band_pass(estimate_csv, tmp_path, change, words):
    _edit_rows(estimate_csv, change)
    code, _, err = _run(["report", estimate_csv, "--out", tmp_path / "rep", "--format", "png"])
    assert code == 2 and words in err and "est.csv" in err, err
    assert not (tmp_path / "rep").exists()


def test_report_refuses_a_sigma_table(estimate_csv, tmp_path):
    code, _, err = _run(["report", tmp_path / "sigma.csv", "--out", tmp_path / "rep", "--format", "png"])
    assert code == 2 and "not an estimate" in err
    # without its sidecar, a sigma table with band-passed columns is known by its header
    lines = (tmp_path / "sigma.csv").read_text().splitlines()
    bare = tmp_path / "bare.csv"
    bare.write_text("\n".join([lines[0] + ",alignment_0.3_2.5m", *(r + ",0.0001" for r in lines[1:])]) + "\n")
    code, _, err = _run(["report", bare, "--out", tmp_path / "rep", "--format", "png"])
    assert code == 2 and "not an estimate" in err


@pytest.mark.parametrize("text, words", [
    ("[gauge]\nalert = 0.8\n", "in mm"),
    ("[gauge]\nalert = inf\n", "finite"),
    ("scale = 1e12\n", "scale"),
    ("band = [0.001, 2.5]\n", "grid resolves"),
    ("band = [0.3, nan]\n", "band"),
])
def test_report_refuses_implausible_limits(estimate_csv, tmp_path, text, words):
    (tmp_path / "lim.toml").write_text(text)
    code, _, err = _run(["report", estimate_csv, "--out", tmp_path / "rep", "--format", "png",
                         "--limits", tmp_path / "lim.toml"])
    assert code == 2 and words in err and "lim.toml" in err, err


def test_report_ignores_a_sidecar_field_of_the_wrong_type_with_a_warning(estimate_csv, tmp_path):
    side = tmp_path / "est.csv.json"
    meta = json.loads(side.read_text())
    meta["stats"]["cruise_speed"] = "fast"
    meta["biases"] = {"imu_ax": "x"}
    meta["options"] = {"start": [1, 2]}
    side.write_text(json.dumps(meta))
    code, _, err = _run(["report", estimate_csv, "--out", tmp_path / "rep", "--format", "png", "--dpi", "30"])
    assert code == 0, err
    for key in ("stats.cruise_speed", "biases.imu_ax", "options.start"):
        assert key in err


def test_report_dpi_is_bounded(estimate_csv, tmp_path):
    code, _, err = _run(["report", estimate_csv, "--out", tmp_path / "rep", "--dpi", "1"])
    assert code == 2 and "--dpi" in err


# ---- batch lock -----------------------------------------------------------------------------------------------
def test_two_batch_runs_on_one_folder_are_kept_apart(tmp_path):
    from auscultador.study.lock import study_lock

    with study_lock(tmp_path):
        probe = subprocess.run([sys.executable, "-c", "from auscultador.study.lock import study_lock\n"
                                f"with study_lock({str(tmp_path)!r}): pass"], capture_output=True, text=True)
        assert probe.returncode != 0 and "another batch run" in probe.stderr
    with study_lock(tmp_path):      # released with its holder
        pass


# ---- named refusals instead of guarded crashes or misleading messages ------------------------------------------
_STRAIGHT = """name = "s"
ds = 0.01
[[plan]]
type = "straight"
length = 8.0
[velocity]
start = 0.5
cruise = 0.8
duration = 7.0
ramp_time = 1.5
"""


def test_track_build_refusals_and_a_bom(tmp_path):
    import os

    big = tmp_path / "big.toml"
    big.write_text('ds = 1e-4\n[[plan]]\ntype = "straight"\nlength = 1000.0\n[velocity]\ncruise = 1.0\n')
    code, _, err = _run(["track", "build", big, "--out", tmp_path / "big"])
    assert code == 2 and "limit" in err and not (tmp_path / "big").exists()
    blend = tmp_path / "blend.toml"
    blend.write_text(_STRAIGHT + "[irregularities]\nblend_start = 20.0\n")
    code, _, err = _run(["track", "build", blend, "--out", tmp_path / "blend"])
    assert code == 2 and "blend_start" in err
    os.mkfifo(tmp_path / "irr.fifo")
    fifo = tmp_path / "fifo.toml"
    fifo.write_text(_STRAIGHT + '[irregularities.vertical]\ntype = "file"\npath = "irr.fifo"\n')
    code, _, err = _run(["track", "build", fifo, "--out", tmp_path / "fifo"])
    assert code == 2 and "not a regular file" in err
    bom = tmp_path / "bom.toml"
    bom.write_bytes("\ufeff".encode() + _STRAIGHT.encode())
    code, _, err = _run(["track", "build", bom, "--out", tmp_path / "bom"])
    assert code == 0 and (tmp_path / "bom" / "trackInput.txt").is_file(), err


def test_study_checks_before_any_case(tmp_path, curved_track_dir):
    import shutil

    (tmp_path / "ks.toml").write_text("[base]\ntrack = 'straight'\nsteps = ['build-track']\n"
                                      "[identify]\nknot_spacing = 5\n")
    code, _, err = _run(["batch", tmp_path / "ks.toml", "--out", tmp_path / "o1"])
    assert code == 2 and "identify.knot_spacing" in err and "line 5" in err
    (tmp_path / "half").mkdir()
    shutil.copy(curved_track_dir / "trackInput.txt", tmp_path / "half")
    (tmp_path / "half.toml").write_text(f"[base]\ntrack = '{tmp_path / 'half'}'\nsteps = ['simulate']\n")
    code, _, err = _run(["batch", tmp_path / "half.toml", "--out", tmp_path / "o2"])
    assert code == 2 and "velProfile.txt" in err and not (tmp_path / "o2").exists()
    code, _, err = _run(["batch", "plot"])
    assert code == 2 and "batch plot DIR" in err
    code, _, err = _run(["batch", tmp_path / "ks.toml", "--scheduler", "not an address"])
    assert code == 2 and "--scheduler" in err


def test_a_corrupt_parquet_summary_falls_back_to_the_csv(tmp_path):
    from auscultador.study.summary import read_summary

    (tmp_path / "summary.parquet").write_bytes(b"PAR1 broken")
    (tmp_path / "summary.csv").write_text("case,noise.seed,status,error,wall_s\na,1,done,,1.0\n")
    df, _ = read_summary(tmp_path)
    assert list(df["case"]) == ["a"]
    (tmp_path / "summary.csv").unlink()
    with pytest.raises(InputError, match="unreadable summary"):
        read_summary(tmp_path)


def test_hdf5_links_to_nothing_are_named(tmp_path):
    import h5py

    from auscultador.io.columnfiles import read_columns

    with h5py.File(tmp_path / "r.h5", "w") as f:
        f["t"] = np.arange(20.0)
        f["soft"] = h5py.SoftLink("/nothing")
        f["ext"] = h5py.ExternalLink(str(tmp_path / "gone.h5"), "/x")
    for name, words in (("soft", "soft link to /nothing"), ("ext", "external link")):
        with pytest.raises(InputError, match=words):
            read_columns(tmp_path / "r.h5", ["t", name])


def test_record_values_beyond_any_reading_are_refused(record, design, vehicle):
    for name, factor in (("lvdt", 1e6), ("inclinometer", 1e6), ("imu_wx", 1e6)):
        with pytest.raises(InputError, match=f"'{name}'.*beyond any plausible"):
            precheck(_changed(record, **{name: factor}), design, 0.5, vehicle)
    m = copy.deepcopy(record)
    m.channels["imu_ay"][50] = 1e300
    with pytest.raises(InputError, match="row 51"):
        precheck(m, design, 0.5, vehicle)
    m.channels["imu_ay"][50] = np.nan        # a missing sample is the estimator's to handle, not a refusal
    precheck(m, design, 0.5, vehicle)
