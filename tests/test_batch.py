"""Studies on Dask (issue 14): the study file, cases, a LocalCluster, an external scheduler, resume, failures."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import auscultador as au
from auscultador.cli import main
from auscultador.errors import InputError
from auscultador.vehicle.writer import vehicle_to_dict, write_vehicle

STUDY_4 = """\
name = "four"
[base]
track = "straight"
t_end = 1.0
dt = 0.01
steps = ["build-track", "simulate", "sensors"]

[sweep]
mode = "zip"
"noise.seed" = [3, 4, 5, 6]
"noise.scale" = [1.0, 1.0, 2.0, 2.0]
"track.velocity.cruise" = [1.5, 9.5, 1.5, 9.5]     # 9.5 m/s runs past the track's end: those cases fail
"""


def _write(folder: Path, name: str, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def local_client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


# ---- vehicle file writer ------------------------------------------------------------------------------------
def test_vehicle_file_round_trips(tmp_path):
    base = au.load_vehicle()
    v = base.scaled(mass=1.1, inertia=0.9, spring=1.3, friction=0.7)
    back = au.load_vehicle(write_vehicle(v, tmp_path / "v.toml"))
    assert vehicle_to_dict(back) == vehicle_to_dict(v)
    assert back.masses[2] == pytest.approx(6.6, rel=1e-15) and back.mu == v.mu and back.k == v.k
    np.testing.assert_array_equal(back.inertia[4], v.inertia[4])
    assert vehicle_to_dict(back) != vehicle_to_dict(base)


# ---- study file validation ----------------------------------------------------------------------------------
@pytest.mark.parametrize("text, line, key, words", [
    ("[base]\ntrack = 'straight'\nt_ends = 1.0\n", 3, "base.t_ends", "did you mean 't_end'"),
    ("[base]\ntrack = 'straight'\n[sweep]\n\"vehicle.frictoin.mu\" = [0.3]\n", 4, "sweep.vehicle.frictoin.mu",
     "not a value of the base vehicle file"),
    ("[base]\ntrack = 'straight'\n[sweep]\n\"vehicle.scale.masss\" = [1.0]\n", 4, "sweep.vehicle.scale.masss",
     "unknown scale factor"),
    ("[base]\ntrack = 'straight'\n[sweep]\nmode = 'zip'\n\"noise.seed\" = [1, 2]\n\"noise.scale\" = [1.0]\n", 4,
     "sweep.mode", "same length"),
    ("[base]\ntrack = 'straight'\nsteps = ['build-track', 'sensors', 'simulate']\n", 3, "base.steps", "order"),
    ("[base]\ntrack = 'straight'\n[sweep]\nnoise.seed = [1.5]\n", 4, "sweep.noise.seed", "integers"),
    ("[base]\ntrack = 'straight'\n[sweep]\n\n'vehicle.scale.mass' = [1.0, 0.0]\n", 5, "sweep.vehicle.scale.mass",
     "> 0"),
    ("[base]\ntrack = 'straight'\n[sweep]\n\"track.velocity.cruse\" = [1.0]\n", 4, "sweep.track.velocity.cruse",
     "not a value of the base track definition"),
])
def test_study_file_errors_name_file_line_key(tmp_path, text, line, key, words):
    path = _write(tmp_path, "bad.toml", text)
    with pytest.raises(InputError) as info:
        au.Study.from_toml(path)
    err = info.value
    assert err.path == path.resolve() and err.line == line and err.key == key
    assert words in str(err)


def test_cases_product_zip_and_vehicle_axes(tmp_path):
    path = _write(tmp_path, "s.toml", """\
[base]
track = "straight"
[sweep]
mode = "zip"
"vehicle.scale.mass" = [1.0, 1.2]
"vehicle.friction.mu" = [0.4, 0.3]
"noise.scale" = [1.0, 0.5]
""")
    cases = au.Study.from_toml(path).cases()
    assert [c["axes"]["vehicle.scale.mass"] for c in cases] == [1.0, 1.2]
    ids = [c["id"] for c in cases]
    assert len(set(ids)) == 2 and ids == [c["id"] for c in au.Study.from_toml(path).cases()]   # stable ids
    v = au.load_vehicle(_write(tmp_path, "v1.toml", cases[1]["vehicle_toml"]))
    base = au.load_vehicle()
    assert v.masses[3] == pytest.approx(1.2 * base.masses[3]) and v.mu == 0.3
    assert v.noise["imu_ax"].sigma == pytest.approx(0.5 * base.noise["imu_ax"].sigma)
    nominal = au.load_vehicle(_write(tmp_path, "n1.toml", cases[1]["identify_vehicle_toml"]))
    assert nominal.masses[3] == base.masses[3] and nominal.mu == base.mu        # the inverse uses the nominal
    product = _write(tmp_path, "p.toml", path.read_text().replace('"zip"', '"product"'))
    assert len(au.Study.from_toml(product).cases()) == 8


# ---- a 4-case study on a LocalCluster ----------------------------------------------------------------------
def test_four_cases_on_local_cluster(tmp_path, local_client):
    study = au.Study.from_toml(_write(tmp_path, "four.toml", STUDY_4))
    out = tmp_path / "out"
    df = study.run(client=local_client, out=out)
    assert list(df.columns[:7]) == ["case", "noise.seed", "noise.scale", "track.velocity.cruise", "status", "error",
                                    "wall_s"]
    assert len(df) == 4
    assert list(df["status"]) == ["done", "failed", "done", "failed"]
    failed = df[df.status == "failed"]
    assert all("run ends at s" in e for e in failed["error"]) and all(df[df.status == "done"]["error"] == "")
    for name in ("summary.csv", "summary.parquet"):
        assert (out / name).is_file()
    csv = pd.read_csv(out / "summary.csv", keep_default_na=False)
    assert list(csv["case"]) == list(df["case"]) and list(csv.columns) == list(df.columns)
    pq = pd.read_parquet(out / "summary.parquet")
    assert list(pq["case"]) == list(df["case"]) and (pq["rows"].dropna() == 101).all()
    for _, r in df[df.status == "done"].iterrows():
        folder = out / "cases" / r["case"]
        record = json.loads((folder / "case.json").read_text())
        assert record["axes"]["noise.seed"] == r["noise.seed"] and record["seeds"]["noise"] == r["noise.seed"]
        # the same case alone through `auscultador simulate` gives the same run.csv, byte for byte
        alone = tmp_path / f"alone-{r['case']}.csv"
        assert main(["simulate", "--track", str(folder / "track"), "--vehicle", str(folder / "vehicle.toml"),
                     "--t-end", "1.0", "--dt", "0.01", "--sensors", "--noise", "--seed", str(r["noise.seed"]),
                     "--out", str(alone), "--quiet"]) == 0
        assert alone.read_bytes() == (folder / "run.csv").read_bytes()
    # the same run, another seed and twice the noise: same motion, noise twice as large
    a, b = (au.simulation.SimulationResult.from_csv(out / "cases" / c / "run.csv")
            for c in df[df.status == "done"].case)
    np.testing.assert_array_equal(a.q, b.q)
    from auscultador.sensors import ideal_readings

    ideal = ideal_readings(au.load_vehicle(), a)
    sa, sb = (np.std(r.extra["imu_ax"] - ideal["imu_ax"]) for r in (a, b))
    assert sa == pytest.approx(0.02, rel=0.25) and sb == pytest.approx(0.04, rel=0.25)
    # a second run skips every complete case (markers untouched) and gives the same table
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("cases/*/*.json")}
    again = study.run(client=local_client, out=out)
    assert {p: p.stat().st_mtime_ns for p in out.glob("cases/*/*.json")} == stamps
    pd.testing.assert_frame_equal(again, df)
    # `batch plot` draws the figures against the axes
    assert main(["batch", "plot", str(out), "--figure", "simulate_s"]) == 0
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == ["simulate_s_vs_noise.scale.png",
                                                                   "simulate_s_vs_noise.seed.png"]


def test_identify_and_compare_steps(tmp_path):
    from distributed import Client, LocalCluster

    _write(tmp_path, "short.toml", """\
name = "short"
[[plan]]
type = "straight"
length = 4.0
[irregularities]
type = "psd"
scale = 10.0
amplitude_factor = 2.0
wavelength_max = 8.0
seed = 7
blend_start = 1.0
[velocity]
start = 0.5
cruise = 1.0
ramp_time = 1.0
duration = 3.0
""")
    study = au.Study.from_toml(_write(tmp_path, "s.toml", "[base]\ntrack = 'short.toml'\n"
                                                          "[identify]\nmax_iterations = 2\nuncertainty = false\n"
                                                          "[sweep]\n'track.irregularities.seed' = [7]\n"))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        df = study.run(client=client, out=tmp_path / "out")
    r = df.iloc[0]
    assert r["status"] == "done", r["error"]
    folder = tmp_path / "out" / "cases" / r["case"]
    for name in ("case.json", "vehicle.toml", "run.csv", "est.csv", "compare.json", "done.json"):
        assert (folder / name).is_file(), name
    assert json.loads((folder / "case.json").read_text())["identify"]["max_iterations"] == 2
    cmp = json.loads((folder / "compare.json").read_text())
    # the figures are those of the estimate written, against the case's own truth (the built track, unblended)
    from auscultador.identification import IdentificationResult, compare

    est = IdentificationResult.from_csv(folder / "est.csv")
    again = compare(est, au.load_track(folder / "track", blend=False).irregularities_at(est.s))
    for ch in ("alignment", "cross_level", "gauge", "vertical"):
        assert r[f"{ch}_band_rms"] == cmp[ch]["rms"] and r[f"{ch}_band_max"] == cmp[ch]["max"]
        assert cmp[ch]["rms"] == pytest.approx(again[ch]["rms"], rel=1e-9, abs=1e-12)
        assert 0 < r[f"{ch}_band_rms"] <= r[f"{ch}_band_max"]
        assert r[f"{ch}_truth_rms"] > 1e-5          # the track has irregularities to find


# ---- an external scheduler and two workers ----------------------------------------------------------------
@pytest.fixture
def external_scheduler(tmp_path):
    dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
    assert dask, "the dask command (dask[distributed]) is a dependency"
    sched_file = tmp_path / "scheduler.json"
    procs = []
    logs = []

    def start(args, name):
        log = open(tmp_path / f"{name}.log", "w")
        logs.append(log)
        procs.append(subprocess.Popen([dask, *args], stdout=log, stderr=subprocess.STDOUT,
                                      cwd=tmp_path, start_new_session=True))

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
               str(sched_file)], "scheduler")
        deadline = time.monotonic() + 60
        address = None
        while address is None and time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            try:
                # the scheduler writes its file in place: it can be there and still empty or partial
                address = json.loads(sched_file.read_text())["address"]
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                time.sleep(0.1)
        assert address, (tmp_path / "scheduler.log").read_text()
        for i in range(2):
            start(["worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1",
                   "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}")], f"worker{i}")
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for log in logs:
            log.close()


def test_four_cases_on_external_scheduler(tmp_path, external_scheduler, capsys):
    path = _write(tmp_path, "four.toml", STUDY_4)
    out = tmp_path / "out"
    assert main(["batch", str(path), "--out", str(out), "--scheduler", external_scheduler]) == 3   # a case failed
    df = pd.read_csv(out / "summary.csv", keep_default_na=False)
    assert list(df["status"]) == ["done", "failed", "done", "failed"]
    assert df[df.status == "done"]["worker"].nunique() >= 1
    err = capsys.readouterr().err
    assert "cases: 2/4 complete" in err and "2 failed" in err
    # same inputs, same ids and the same run.csv as a LocalCluster gives (ids are a hash of the inputs)
    study = au.Study.from_toml(path)
    assert list(df["case"]) == [c["id"] for c in study.cases()]


# ---- resume after killing the batch ------------------------------------------------------------------------
def test_resume_after_kill(tmp_path, local_client):
    path = _write(tmp_path, "six.toml", """\
[base]
track = "straight"
t_end = 10.0
steps = ["build-track", "simulate", "sensors"]
[sweep]
"noise.seed" = [1, 2, 3, 4, 5, 6]
""")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "auscultador", "batch", str(path), "--out", str(out),
                             "--workers", "1", "--quiet"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while not list(out.glob("cases/*/done.json")) and time.monotonic() < deadline:
            assert proc.poll() is None, "the batch ended before any case was done"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)       # the batch and its LocalCluster's worker processes
        proc.wait()
    before = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("cases/*/done.json")}
    assert 1 <= len(before) < 6
    df = au.Study.from_toml(path).run(client=local_client, out=out)
    assert list(df["status"]) == ["done"] * 6
    after = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("cases/*/done.json")}
    assert all(after[k] == v for k, v in before.items())          # finished cases were not run again
    assert len(after) == 6
    assert len(pd.read_csv(out / "summary.csv")) == 6
    # one vehicle on one track: each worker process built its model once and reused it for its other cases
    rerun = df[df.case.isin(set(after) - set(before))]
    assert all(rerun.groupby("worker")["model_reused"].apply(lambda r: (~r).sum() <= 1))
    assert rerun["model_reused"].sum() >= len(rerun) - rerun["worker"].nunique()


# ---- per-process caches and the LocalCluster made by the study ----------------------------------------------
def test_track_built_once_per_process_same_files(tmp_path):
    from auscultador.study.run import clear_model_cache, run_case
    from auscultador.trackbuilder import build_track

    study = au.Study.from_toml(_write(tmp_path, "two.toml", "[base]\ntrack = 'straight'\nsteps = ['build-track']\n"
                                                            "[sweep]\n'noise.seed' = [1, 2]\n"))
    clear_model_cache()
    rows = [run_case(c, str(tmp_path / "out")) for c in study.cases()]
    assert [r["status"] for r in rows] == ["done", "done"]
    assert [r["track_reused"] for r in rows] == [False, True]
    fresh = build_track(tmp_path / "out" / "cases" / rows[0]["case"] / "track.toml", tmp_path / "fresh")
    for r in rows:        # the reused build writes the files a build writes, byte for byte
        folder = tmp_path / "out" / "cases" / r["case"] / "track"
        assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in fresh.iterdir())
        for f in fresh.iterdir():
            assert (folder / f.name).read_bytes() == f.read_bytes(), f.name


def test_own_local_cluster_leaves_dask_config_as_it_was(tmp_path):
    import dask
    import distributed  # noqa: F401 - its configuration defaults

    from auscultador.study.execute import start_method

    before = dask.config.get("distributed.worker.multiprocessing-method")
    study = au.Study.from_toml(_write(tmp_path, "one.toml", "[base]\ntrack = 'straight'\nsteps = ['build-track']\n"))
    df = study.run(out=tmp_path / "out", workers=1)
    assert list(df["status"]) == ["done"]
    assert dask.config.get("distributed.worker.multiprocessing-method") == before
    assert dask.config.get("distributed.comm.timeouts.connect")      # the defaults of distributed are still there
    assert start_method() == ("fork" if sys.platform.startswith("linux") else "spawn")
