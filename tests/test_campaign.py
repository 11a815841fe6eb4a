"""Campaigns of recorded logs on Dask (issue 20 item 5): the file's checks, the logs identified as tasks with the
same files as `identify` alone, a failing log that stays local, resume and changed inputs."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

import auscultador as au
from auscultador.cli import main
from auscultador.errors import InputError
from auscultador.sensors import add_sensor_columns, write_measurements
from auscultador.study import Campaign
from auscultador.study.campaign import is_campaign
from auscultador.trackbuilder import default_track_dir

from .test_batch import external_scheduler  # noqa: F401 - the fixture: a `dask scheduler` and two workers

CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer", "encoder")

CAMPAIGN = """\
name = "two_runs"

[identify]
knot_spacing = 0.05

[[log]]
name = "run-a"
measurements = "logs/a.csv"
track = "design"
start = 0.5

[[log]]
name = "run-b"
measurements = "logs/b.csv"
track = "design"
start = 0.5
options = { prior = "fra_4" }

[[log]]
name = "too-short"                 # 0.4 s of the start ramp: the encoder hardly moves, the log fails alone
measurements = "logs/short.csv"
track = "design"
start = 0.5
"""


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, vehicle):
    """Two noisy 2.5 s runs (3 m) on the shipped default track, the second with the LVDT's noise doubled; a
    0.4 s one; the design folder and the campaign file."""
    root = tmp_path_factory.mktemp("campaign")
    (root / "logs").mkdir()
    (root / "design").mkdir()
    track = default_track_dir()     # built on first use
    shutil.copy(track / "trackInput.txt", root / "design" / "trackInput.txt")
    model = au.VehicleModel(vehicle, au.load_track(track))
    res = au.simulate(model, t_end=2.5, dt=0.01)
    add_sensor_columns(model, res, noise=True, seed=11)
    write_measurements(res, root / "logs" / "a.csv")
    short = res.t <= 0.4
    write_measurements(SimpleNamespace(t=res.t[short], extra={k: res.extra[k][short] for k in CHANNELS}),
                       root / "logs" / "short.csv")
    add_sensor_columns(model, res, noise=True, seed=12)
    sigma = vehicle.noise["lvdt"].sigma
    res.extra["lvdt"] = res.extra["lvdt"] + np.random.default_rng(3).normal(0, np.sqrt(3) * sigma, len(res.t))
    write_measurements(res, root / "logs" / "b.csv")
    path = root / "campaign.toml"
    path.write_text(CAMPAIGN)
    return root, path


@pytest.fixture(scope="module")
def alone(campaign):
    """`auscultador identify` on run-a alone, with the campaign's options: the reference files."""
    root, _ = campaign
    ref = root / "alone"
    ref.mkdir()
    code = main(["identify", "--measurements", str(root / "logs" / "a.csv"), "--track", str(root / "design"),
                 "--start", "0.5", "--knot-spacing", "0.05", "--out", str(ref / "est.csv"),
                 "--uncertainty", str(ref / "sigma.csv"), "--quiet"])
    assert code == 0
    return ref


@pytest.fixture(scope="module")
def batch(campaign, alone):
    """The campaign run by `auscultador batch` on a LocalCluster of two workers (once for the module)."""
    root, path = campaign
    out = root / "out"
    code = main(["batch", str(path), "--out", str(out), "--workers", "2", "--quiet"])
    return out, code


def test_campaign_file_is_told_from_a_study(campaign, tmp_path):
    _, path = campaign
    assert is_campaign(path)
    study = tmp_path / "study.toml"
    study.write_text("[base]\ntrack = 'straight'\n")
    assert not is_campaign(study)


def test_logs_are_identified_as_tasks_and_a_failure_stays_local(batch):
    out, code = batch
    assert code == 3                        # one log failed: the batch says so, the others are done
    df = pd.read_csv(out / "summary.csv", keep_default_na=False, na_values=[""])
    assert list(df["case"]) == ["run-a", "run-b", "too-short"]
    assert list(df["status"]) == ["done", "done", "failed"]
    assert list(df.columns[:4]) == ["case", "status", "error", "wall_s"]
    assert "encoder column advances only" in df.loc[2, "error"]
    done = df[df["status"] == "done"]
    assert (done["wall_s"] > 0).all() and (done["identify_s"] > 0).all()
    assert done["identify_converged"].astype(bool).all()
    a, b = done.iloc[0], done.iloc[1]
    for ch in ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wz", "lvdt", "inclinometer"):
        # whitened residuals of a twin run with the vehicle's own noise model: about 1
        assert 0.8 < a[f"fit_rms_{ch}"] < 1.3, (ch, a[f"fit_rms_{ch}"])
    # run-b's LVDT noise is twice the model's: its fit says so, and only for that channel
    assert 1.7 < b["fit_rms_lvdt"] / a["fit_rms_lvdt"] < 2.3
    assert 0.8 < b["fit_rms_imu_wz"] / a["fit_rms_imu_wz"] < 1.25
    stats = json.loads((out / "cases" / "run-a" / "est.csv.json").read_text())["stats"]
    fit = stats.get("fit") or {ch: {"rms": v} for ch, v in stats["iterations"][-1]["residual_rms"].items()}
    assert a["fit_rms_inclinometer"] == pytest.approx(fit["inclinometer"]["rms"])
    assert np.isfinite(done["bias_imu_ax"].astype(float)).all()
    assert (done["rows"] > 100).all()
    for name in ("run-a", "run-b"):
        folder = out / "cases" / name
        for f in ("est.csv", "est.csv.json", "sigma.csv", "sigma.csv.json", "case.json", "done.json"):
            assert (folder / f).is_file(), (name, f)
        assert json.loads((folder / "done.json").read_text())["status"] == "done"
    assert (out / "cases" / "too-short" / "failed.json").is_file()
    assert not (out / "cases" / "too-short" / "est.csv").exists()
    # the two logs' noise differs and run-b's prior is another class: their estimates differ
    est_a = pd.read_csv(out / "cases" / "run-a" / "est.csv")
    est_b = pd.read_csv(out / "cases" / "run-b" / "est.csv")
    both = est_a.merge(est_b, on="s", suffixes=("_a", "_b"))
    assert len(both) > 0.9 * min(len(est_a), len(est_b))
    assert not np.allclose(both["alignment_a"], both["alignment_b"])


def test_estimate_is_the_one_identify_writes_alone(batch, alone):
    out, _ = batch
    folder = out / "cases" / "run-a"
    assert (folder / "est.csv").read_bytes() == (alone / "est.csv").read_bytes()
    assert (folder / "sigma.csv").read_bytes() == (alone / "sigma.csv").read_bytes()
    side = json.loads((folder / "est.csv.json").read_text())
    ref = json.loads((alone / "est.csv.json").read_text())
    assert side["options"]["knot_spacing"] == ref["options"]["knot_spacing"] == 0.05
    assert side["options"]["start"] == 0.5
    case = json.loads((folder / "case.json").read_text())
    assert case["identify"] == {"knot_spacing": 0.05}
    assert json.loads((out / "cases" / "run-b" / "case.json").read_text())["identify"] == {
        "knot_spacing": 0.05, "prior": "fra_4"}


def test_second_run_skips_done_logs_and_reruns_a_changed_one(batch, campaign, capsys):
    out, _ = batch
    _, path = campaign
    markers = {n: (out / "cases" / n / m).read_text()
               for n, m in (("run-a", "done.json"), ("run-b", "done.json"), ("too-short", "failed.json"))}
    est_mtime = (out / "cases" / "run-a" / "est.csv").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["batch", str(path), "--out", str(out)]) == 3      # nothing to run: no cluster started
    assert "all 3 cases already complete" in capsys.readouterr().err
    assert (out / "cases" / "run-a" / "est.csv").stat().st_mtime_ns == est_mtime
    # the short log's start changes: its inputs' digest does, and only it runs again
    changed = path.with_name("changed.toml")
    changed.write_text(path.read_text().replace('measurements = "logs/short.csv"\ntrack = "design"\nstart = 0.5',
                                                'measurements = "logs/short.csv"\ntrack = "design"\nstart = 0.6'))
    assert main(["batch", str(changed), "--out", str(out), "--workers", "1", "--quiet"]) == 3
    for n in ("run-a", "run-b"):
        assert (out / "cases" / n / "done.json").read_text() == markers[n]
    again = json.loads((out / "cases" / "too-short" / "failed.json").read_text())
    assert again["inputs_sha256"] != json.loads(markers["too-short"])["inputs_sha256"]
    assert json.loads((out / "cases" / "too-short" / "case.json").read_text())["start"] == 0.6
    df = pd.read_csv(out / "summary.csv", keep_default_na=False, na_values=[""])
    assert list(df["status"]) == ["done", "done", "failed"]


def test_campaign_from_python_matches_its_cases(campaign):
    _, path = campaign
    c = Campaign.from_toml(path)
    cases = c.cases()
    assert [x["id"] for x in cases] == ["run-a", "run-b", "too-short"]
    assert cases[0]["inputs_sha256"] != cases[1]["inputs_sha256"]
    assert c.default_out == path.with_name("campaign.out")
    assert path in c.inputs() and len(c.inputs()) == 1 + 3 * 2


LOG = '[[log]]\nname = "{name}"\nmeasurements = "logs/a.csv"\ntrack = "design"\nstart = {start}\n{extra}'


@pytest.mark.parametrize("text, line, key, words", [
    (LOG.format(name="a", start=0.5, extra="") + LOG.format(name="A", start=0.5, extra=""), 7, "log[1].name",
     "ignoring case"),
    (LOG.format(name="../up", start=0.5, extra=""), 2, "log[0].name", "folder's name"),
    (LOG.format(name="a", start="nan", extra=""), 5, "log[0].start", "finite"),
    (LOG.format(name="a", start=0.5, extra="").replace("logs/a.csv", "logs/none.csv"), 3, "log[0].measurements",
     "not found"),
    (LOG.format(name="a", start=0.5, extra="").replace('"design"', '"logs"'), 4, "log[0].track", "trackInput.txt"),
    (LOG.format(name="a", start=0.5, extra="").replace("start = 0.5\n", ""), 1, "log[0]", "missing entry 'start'"),
    (LOG.format(name="a", start=0.5, extra="options = { knot_spacin = 0.05 }\n"), 6, "log[0].options.knot_spacin",
     "did you mean 'knot_spacing'"),
    (LOG.format(name="a", start=0.5, extra="\n[log.options]\nmax_iterations = 0\n"), 8,
     "log[0].options.max_iterations", "within 1 .. 100"),
    ("[identify]\nknot_spacing = 0.001\n" + LOG.format(name="a", start=0.5, extra=""), 2, "identify.knot_spacing",
     "within 0.01 .. 0.5 m"),
    ("[identify]\nprior = 'fra_9'\n" + LOG.format(name="a", start=0.5, extra=""), 2, "identify.prior", "fra_6"),
    (LOG.format(name="a", start=0.5, extra="map = 'logs/a.csv'\n"), 6, "log[0].map", "logger map is refused"),
    (LOG.format(name="a", start=0.5, extra="speed = 1\n"), 6, "log[0].speed", "unknown key"),
    (LOG.format(name="a", start=0.5, extra="resample = -100\n"), 6, "log[0].resample", "> 0"),
    ("name = 'x'\n", None, "log", "at least one [[log]]"),
])
def test_campaign_file_errors_name_file_line_and_key(campaign, text, line, key, words):
    root, _ = campaign
    path = root / "bad.toml"
    path.write_text(("log = []\n" if text == "name = 'x'\n" else "") + text)
    with pytest.raises(InputError) as err:
        Campaign.from_toml(path)
    e = err.value
    assert e.path == path and e.key == key and words in e.reason, str(e)
    if line is not None:
        assert e.line == line, str(e)


def test_cli_refuses_a_bad_campaign_before_running(campaign, capsys):
    root, _ = campaign
    path = root / "bad_cli.toml"
    path.write_text(LOG.format(name="a", start=0.5, extra="") + LOG.format(name="a", start=0.5, extra=""))
    assert main(["batch", str(path), "--out", str(root / "never")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "bad_cli.toml, line 7, 'log[1].name'" in err[0]
    assert not (root / "never").exists()


def test_campaign_on_an_external_scheduler(campaign, alone, request):
    address = request.getfixturevalue("external_scheduler")
    root, path = campaign
    two = path.with_name("external.toml")
    two.write_text(path.read_text().split('[[log]]\nname = "run-b"')[0])      # run-a alone
    out = root / "external"
    assert main(["batch", str(two), "--out", str(out), "--scheduler", address, "--quiet"]) == 0
    df = pd.read_csv(out / "summary.csv", keep_default_na=False, na_values=[""])
    assert list(df["case"]) == ["run-a"] and list(df["status"]) == ["done"]
    assert df.loc[0, "worker"].split(":")[1] != str(os.getpid())
    assert (out / "cases" / "run-a" / "est.csv").read_bytes() == (alone / "est.csv").read_bytes()


def test_a_study_checks_its_options_with_the_same_ranges(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text("[base]\ntrack = 'straight'\n[identify]\nknot_spacing = 0.001\n")
    with pytest.raises(InputError) as err:
        au.Study.from_toml(path)
    assert err.value.line == 4 and err.value.key == "identify.knot_spacing"
    assert "within 0.01 .. 0.5 m" in err.value.reason


def test_cli_refuses_a_campaign_that_would_overwrite_its_input(campaign, capsys):
    root, _ = campaign
    inside = root / "collide" / "cases" / "a"
    inside.mkdir(parents=True)
    shutil.copy(root / "logs" / "a.csv", inside / "est.csv")
    path = root / "collide.toml"
    path.write_text(LOG.format(name="a", start=0.5, extra="resample = true\n").replace(
        "logs/a.csv", "collide/cases/a/est.csv"))
    assert Campaign.from_toml(path).spec.logs[0]["resample"] is True
    assert main(["batch", str(path), "--out", str(root / "collide")]) == 2
    err = capsys.readouterr().err
    assert "refusing to overwrite an input" in err and "cases/a/est.csv" in err
    assert not (root / "collide" / "summary.csv").exists()


def test_batch_plot_draws_a_campaign_per_log(batch, capsys):
    out, _ = batch
    assert main(["batch", "plot", str(out)]) == 0          # by default the channels' fit
    written = [ln.split(" ", 1)[1] for ln in capsys.readouterr().out.splitlines() if ln.startswith("wrote ")]
    assert sorted(Path(p).name for p in written) == sorted(f"fit_rms_{ch}_by_case.png" for ch in CHANNELS[:-1])
    assert all(Path(p).stat().st_size > 1000 for p in written)
    assert main(["batch", "plot", str(out), "--figure", "identify_s"]) == 0
    assert (out / "plots" / "identify_s_by_case.png").is_file()


def test_a_log_whose_fit_fails_fails_as_identify_does(campaign, tmp_path, monkeypatch):
    """A fit that does not converge: the log fails with the fit's reason, and its folder holds only the partial
    estimate (no est.csv, no sigma.csv, nothing left of a previous run), as `identify` exits 3 with only
    est.partial.csv."""
    import auscultador.identification as ident
    from auscultador.identification import IdentificationResult
    from auscultador.study.run import case_dir, run_case

    def not_converged(measurements, track, start, vehicle=None, options=None):
        s = np.arange(start, start + 1.0, 0.01)
        stats = {"wall_time": 0.0, "time_per_metre": 0.0, "converged": False,
                 "iterations": [{"residual_rms": {"imu_ax": 1.0, "lvdt": 80.0}}]}
        return IdentificationResult(s=s, irregularities=np.zeros((len(s), 4)), stats=stats,
                                    sigma=np.ones((len(s), 4)) * 1e-4)

    monkeypatch.setattr(ident, "identify", not_converged)
    _, path = campaign
    case = next(c for c in Campaign.from_toml(path).cases() if c["id"] == "run-a")
    folder = case_dir(tmp_path, "run-a")
    folder.mkdir(parents=True)
    (folder / "est.csv").write_text("a previous run's estimate\n")
    row = run_case(case, str(tmp_path))
    assert row["status"] == "failed"
    assert "FitFailedError" in row["error"] and "did not converge" in row["error"] and "lvdt" in row["error"]
    assert "est.partial.csv" in row["error"]
    assert row["fit_rms_lvdt"] == 80.0 and row["identify_converged"] is False
    assert sorted(p.name for p in folder.glob("*.csv*")) == ["est.partial.csv", "est.partial.csv.json"]
    meta = json.loads((folder / "est.partial.csv.json").read_text())
    assert "did not converge" in meta["stats"]["failure"] and meta["options"]["skip_checks"] == []
    assert json.loads((folder / "failed.json").read_text())["error"] == row["error"]


@pytest.mark.parametrize("name, value, words", [
    ("knot_spacing", 0.001, "--knot-spacing must be within 0.01 .. 0.5 m, got 0.001"),
    ("max_iterations", 0, "within 1 .. 100"),
    ("max_iterations", 101, "within 1 .. 100"),
    ("prior_amplitude", -1.0, "within 1e-06 .. 1e+06"),
    ("prior_amplitude", float("nan"), "within 1e-06 .. 1e+06"),
    ("calibration_length", 101.0, "within 0 .. 100 m"),
    ("prior_wavelength_min", 0.001, "within 0.02 .. 10 m"),
    ("vertical_wavelength_max", 5000.0, "within 1 .. 1000 m"),
    ("prior", "fra_9", "one of"),
    ("knot_spacing", True, "within"),
])
def test_one_option_check_for_identify_studies_and_campaigns(name, value, words):
    from auscultador.identification import checks, record

    problem = record.option_problem(name, value, "--" + name.replace("_", "-"))
    assert problem is not None and problem.startswith("--" + name.replace("_", "-")) and words in problem
    assert record.option_problem(name, None if name != "prior" else "fra_4") is None
    assert not hasattr(checks, "option_problem")          # one table, in record.py
