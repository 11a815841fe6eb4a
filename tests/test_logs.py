"""Issue 13: logger maps and file formats in, self-describing files and a survey report out.

One short noisy run is simulated at 200 Hz by the command line, written twice: as the full run (SI, the
package's names) and through a logger map (other names, g, deg/s, mm, deg, ms, ';', swapped and reversed IMU
axes, a 5 ms IMU clock offset). The SI record at 100 Hz and the logger file resampled to 100 Hz must give the
same Measurements and the same estimate. The short test track has irregularities inside the estimator's
calibration section (the metre after the start mark), so the estimate itself is poor there: these tests check
files, conversions and reports, not the estimator's accuracy.
"""

import contextlib
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

import auscultador as au
from auscultador.identification import IdentificationOptions, IdentificationResult, Measurements, identify
from auscultador.io.track_files import write_track
from auscultador.sensors import SENSORS, write_measurements
from auscultador.sensors.logmap import LoggerMap
from auscultador.simulation import SimulationResult
from auscultador.trackbuilder.irregularities import blend_weight

from .synthetic import curved_design, sine_irregularities, smooth_start_profile

MAP = """
delimiter = ";"
[t]
column = "Time_ms"
unit = "ms"
[imu_ax]
column = "AccY"
unit = "g"
sign = -1
offset = 0.005
[imu_ay]
column = "AccX"
unit = "g"
offset = 0.005
[imu_az]
column = "AccZ"
unit = "g"
offset = 0.005
[imu_wx]
column = "GyrY"
unit = "deg/s"
sign = -1
offset = 0.005
[imu_wy]
column = "GyrX"
unit = "deg/s"
offset = 0.005
[imu_wz]
column = "GyrZ"
unit = "deg/s"
offset = 0.005
[lvdt]
column = "LVDT_mm"
unit = "mm"
[inclinometer]
column = "Incl_deg"
unit = "deg"
[encoder]
column = "Enc_mm"
unit = "mm"
sign = -1
"""
START = 0.5


def _console(*args, cwd=None):
    """The console command itself, in a fresh interpreter."""
    return subprocess.run([sys.executable, "-m", "auscultador", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


def _cli(*args):
    """The command in this process (what ``python -m auscultador`` runs, without a fresh interpreter's imports
    and compilation per call: the identify fixture below runs the console command): its exit code and
    standard error."""
    from auscultador.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(a) for a in args])
    return SimpleNamespace(returncode=code, stderr=err.getvalue())


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """The run at 200 Hz written by `simulate` in SI and through the map; the 100 Hz SI record; a design folder."""
    root = tmp_path_factory.mktemp("logs")
    # irregular after a calibration section (zero up to 1.5 m), as identify requires of a record
    design_table = curved_design(3.6, s_curve=4.6)
    irr = sine_irregularities(design_table[:, 0])
    irr[:, 1:] *= blend_weight(design_table[:, 0], 1.5, 0.4)[:, None]
    write_track(root / "track", design_table, irr, smooth_start_profile(3.0, 0.9, 2.0, START))
    track = root / "track"
    design = root / "design"
    design.mkdir()
    shutil.copy(track / "trackInput.txt", design / "trackInput.txt")
    (root / "logger.toml").write_text(MAP)
    common = ("simulate", "--track", track, "--sensors", "--noise", "--seed", 7, "--dt", 0.005, "--quiet")
    p1 = _cli(*common, "--out", root / "run200.csv")
    p2 = _cli(*common, "--map", root / "logger.toml", "--out", root / "log.csv")
    assert p1.returncode == 0 and p2.returncode == 0, p1.stderr + p2.stderr
    return {"root": root, "track": track, "design": design, "map": root / "logger.toml", "log": root / "log.csv",
            "run": root / "run200.csv"}


@pytest.fixture(scope="module")
def cli_estimate(logs):
    """`identify` on the logger file through the map, resampled to 100 Hz, with a report: est.csv and report/."""
    est_path, report = logs["root"] / "est.csv", logs["root"] / "report"
    p = _console("identify", "--measurements", logs["log"], "--map", logs["map"], "--resample", 100,
                 "--track", logs["design"], "--start", START, "--out", est_path, "--report", report, "--quiet")
    assert p.returncode == 0, p.stderr
    return {"csv": est_path, "report": report, "estimate": IdentificationResult.from_csv(est_path)}


def _umask_is_022() -> bool:
    old = os.umask(0o022)
    os.umask(old)
    return old == 0o022


@pytest.fixture(scope="module")
def mapped(logs):
    return Measurements.from_file(logs["log"], map=logs["map"], resample=100.0)


@pytest.fixture(scope="module")
def si_record(logs, mapped):
    """The same run's sensor channels in SI at 100 Hz, over the span the logger's channels share."""
    run = SimulationResult.from_csv(logs["run"])
    keep = np.isin(np.round(run.t / 0.005).astype(int), np.round(mapped.t / 0.005).astype(int))
    sub = SimpleNamespace(t=run.t[keep], extra={k: run.extra[k][keep] for k in SENSORS})
    path = logs["root"] / "si100.csv"
    write_measurements(sub, path)
    return path


def test_logger_file_is_written_as_the_map_says(logs):
    lines = logs["log"].read_text().splitlines()
    assert lines[0] == "Time_ms;AccY;AccX;AccZ;GyrY;GyrX;GyrZ;LVDT_mm;Incl_deg;Enc_mm"
    row = np.array(lines[10].split(";"), dtype=float)
    assert row[0] == pytest.approx(9 * 5.0)                        # ms, 200 Hz (line 10 is the 10th row)
    assert row[3] == pytest.approx(1.0, abs=0.01)                   # imu_az ≈ +1 g at rest
    assert 130 < row[7] < 145                                       # w ≈ 0.137 m in mm
    meta = json.loads((logs["log"].parent / "log.csv.json").read_text())
    assert meta["columns"]["AccZ"]["unit"] == "g" and meta["columns"]["AccY"]["channel"] == "imu_ax"
    assert meta["seeds"] == {"sensor_noise": 7}


def test_mapped_record_equals_the_si_one(mapped, si_record):
    si = Measurements.from_file(si_record)
    assert abs(si.dt - 0.01) < 1e-12 and abs(mapped.dt - 0.01) < 1e-12
    np.testing.assert_allclose(mapped.t, si.t, atol=1e-12)
    for name in SENSORS:
        a, b = mapped.channels[name], si.channels[name]
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(b).max() + 1e-15, err_msg=name)


def test_same_estimate_in_si_and_through_the_map(logs, cli_estimate, si_record, vehicle):
    """The literal check of issue 13: the CLI on the logger file, the library on the SI file."""
    est_path, report, cli = cli_estimate["csv"], cli_estimate["report"], cli_estimate["estimate"]
    lib = identify(si_record, logs["design"], start=START, vehicle=vehicle,
                   options=IdentificationOptions(verbose=False))
    assert cli.irregularities.shape == lib.irregularities.shape
    np.testing.assert_allclose(cli.s, lib.s, atol=1e-9)
    for i in range(4):
        rms = np.sqrt(np.mean(lib.irregularities[:, i] ** 2))
        assert np.abs(cli.irregularities[:, i] - lib.irregularities[:, i]).max() < 1e-3 * rms
    # est.csv.json: every column with its unit; inputs hashed as they are on disk
    meta = json.loads((logs["root"] / "est.csv.json").read_text())
    header = est_path.read_text().splitlines()[0].split(",")
    assert set(meta["columns"]) == set(header) and header[-1] == "valid" and meta["columns"]["valid"]["unit"] == ""
    assert all(meta["columns"][c]["unit"] == "m" for c in header[:-1])
    assert meta["version"] == au.__version__ and meta["options"]["start"] == START
    for role, path in (("measurements", logs["log"]), ("map", logs["map"]),
                       ("design", logs["design"] / "trackInput.txt")):
        assert meta["inputs"][role]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest(), role
        assert os.path.samefile(meta["inputs"][role]["path"], path)
    # the report: at least one PNG, one PDF and the page, files 0644
    names = {f.name for f in report.iterdir()}
    assert {"index.html", "irregularities.png", "irregularities.pdf", "residuals.png", "indices.pdf"} <= names
    page = (report / "index.html").read_text()
    assert "irregularities.png" in page and "residuals.png" in page and "Indices" in page
    assert (report / "irregularities.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (report / "indices.pdf").read_bytes()[:5] == b"%PDF-"
    if _umask_is_022():
        for f in [est_path, logs["root"] / "est.csv.json", *report.iterdir()]:
            assert f.stat().st_mode & 0o777 == 0o644, f


def test_report_command_with_truth(logs, cli_estimate, tmp_path):
    """`auscultador report est.csv --truth` finds the inputs through the sidecar and adds the error by band."""
    est_path = cli_estimate["csv"]
    out = tmp_path / "rep"
    p = _cli("report", est_path, "--truth", logs["track"] / "trackIrr.txt", "--out", out, "--format", "svg,png",
             "--dpi", 60)
    assert p.returncode == 0, p.stderr
    assert "changed or missing" not in p.stderr          # inputs found and unchanged
    assert {"truth.svg", "error_by_band.png", "residuals.svg", "error_by_band.csv", "error_by_band.csv.json"} <= {
        f.name for f in out.iterdir()}
    rows = (out / "error_by_band.csv").read_text().splitlines()
    assert rows[0] == "band,irregularity,rms,max,truth_rms,correlation"
    from auscultador.report import TRUTH_BANDS, error_by_band, truth_at

    est = cli_estimate["estimate"]
    expected = error_by_band(est, truth_at(logs["track"] / "trackIrr.txt", est.s))
    assert len(rows) == 1 + 2 * len(TRUTH_BANDS) + 2 == 1 + len(expected)
    for line, want in zip(rows[1:], expected, strict=True):
        band, name, *vals = line.split(",")
        assert (band, name) == (want["band"], want["irregularity"])
        np.testing.assert_allclose([float(v) for v in vals], [want[k] for k in ("rms", "max", "truth_rms",
                                                                               "correlation")], rtol=1e-8)
    # the truth is the track's own: interpolated from trackIrr.txt onto the estimate's grid
    np.testing.assert_allclose(truth_at(logs["track"] / "trackIrr.txt", est.s),
                               au.load_track(logs["track"], blend=False).irregularities_at(est.s), atol=2e-6)
    assert _cli("report", est_path, "--out", out, "--format", "jpg").returncode == 2


def test_report_figures_have_axis_labels_with_units(logs, cli_estimate, mapped, vehicle):
    from auscultador.report import figures
    from auscultador.report.indices import SurveyLimits, section_indices
    from auscultador.report.residuals import sensor_residuals

    est = cli_estimate["estimate"]
    lim = SurveyLimits.load(au.resources.data_dir("models") / "survey_limits_example.toml")
    figs = [figures.irregularities_figure(est.s, est.irregularities, sigma=np.full_like(est.irregularities, 1e-5),
                                          design=np.loadtxt(logs["design"] / "trackInput.txt"), limits=lim),
            figures.residuals_figure(sensor_residuals(est, mapped, logs["design"], START, vehicle)),
            figures.indices_figure(section_indices(est.s, est.irregularities, lim), lim)]
    unit = re.compile(r"\((mm|m|1/m|m/s²|mrad/s|mrad|number)\)$")
    for fig in figs:
        axes = [ax for ax in fig.axes if ax.get_visible()]
        assert axes
        for ax in axes:
            assert unit.search(ax.get_ylabel()), ax.get_ylabel()
        assert any(unit.search(ax.get_xlabel()) for ax in axes)


def test_resampling_corrects_an_off_grid_offset(logs, tmp_path):
    """An IMU offset of 2.3 ms (not a sample): after resampling, within linear interpolation error."""
    run = SimulationResult.from_csv(logs["run"])
    text = MAP.replace("offset = 0.005", "offset = 0.0023")
    (tmp_path / "m.toml").write_text(text)
    lmap = LoggerMap.load(tmp_path / "m.toml")
    write_measurements(run, tmp_path / "log.csv", map=lmap)
    got = Measurements.from_file(tmp_path / "log.csv", map=lmap, resample=100.0)
    ref = {k: np.interp(got.t, run.t, run.extra[k]) for k in SENSORS}
    for k in ("imu_az", "imu_wy", "lvdt", "encoder"):
        err = np.abs(got.channels[k] - ref[k]).max()
        # noisy channels: the interpolation mixes neighbouring samples, bounded by their difference
        assert err <= np.abs(np.diff(run.extra[k])).max() + 1e-12, k
    np.testing.assert_allclose(got.channels["encoder"], ref["encoder"], atol=1e-6)   # smooth: near exact


def test_mat_v5_v73_and_hdf5_inputs(logs, mapped, tmp_path):
    import h5py
    from scipy.io import savemat

    from auscultador.io.columnfiles import read_columns

    raw = read_columns(logs["log"], LoggerMap.load(logs["map"]).columns).data
    # MATLAB v5, the channels as fields of a struct "log"
    savemat(tmp_path / "v5.mat", {"log": {k: v.reshape(-1, 1) for k, v in raw.items()}})
    # MATLAB v7.3: HDF5 with a 512-byte user block, column vectors stored as (1, n)
    with h5py.File(tmp_path / "v73.mat", "w", userblock_size=512) as f:
        for k, v in raw.items():
            f.create_dataset(k, data=v.reshape(1, -1))
    with open(tmp_path / "v73.mat", "r+b") as fh:                 # MATLAB's text header in the user block
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Tue Dec 15 20:00:00 2026 HDF5 schema 1.00 .")
    # HDF5 with the channels in a group
    with h5py.File(tmp_path / "log.h5", "w") as f:
        g = f.create_group("logger")
        for k, v in raw.items():
            g.create_dataset(k, data=v)
    maps = {"v5.mat": MAP.replace('column = "', 'column = "log.'), "v73.mat": MAP,
            "log.h5": MAP.replace('column = "', 'column = "logger/')}
    for name, text in maps.items():
        (tmp_path / f"{name}.toml").write_text(text)
        got = Measurements.from_file(tmp_path / name, map=tmp_path / f"{name}.toml", resample=100.0)
        assert got.source["format"] == {"v5.mat": "mat", "v73.mat": "mat-v7.3", "log.h5": "hdf5"}[name]
        for k in SENSORS:
            np.testing.assert_allclose(got.channels[k], mapped.channels[k], rtol=1e-12, atol=1e-15, err_msg=name)
    with pytest.raises(au.InputError, match="no dataset 'Time_ms' .the file has: logger/AccX"):
        Measurements.from_file(tmp_path / "log.h5", map=logs["map"])


def test_gapped_timestamps_are_refused_with_the_row(logs, tmp_path):
    lines = logs["log"].read_text().splitlines()
    del lines[101]                                      # file line 102: one sample lost
    bad = tmp_path / "gap.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(au.InputError, match=r"gap\.csv, line 102.*not uniformly sampled.*a gap.*--resample"):
        Measurements.from_file(bad, map=logs["map"])
    p = _cli("identify", "--measurements", bad, "--map", logs["map"], "--track", logs["design"], "--start", START,
             "--out", tmp_path / "e.csv")
    assert p.returncode == 2 and "line 102" in p.stderr and "Traceback" not in p.stderr
    fixed = Measurements.from_file(bad, map=logs["map"], resample=True)
    assert np.allclose(np.diff(fixed.t), 0.005)
    # jitter in an HDF5 record: the row is named
    import h5py

    raw = np.loadtxt(logs["log"], delimiter=";", skiprows=1)
    raw[50, 0] += 1.0                                   # 1 ms late
    with h5py.File(tmp_path / "j.h5", "w") as f:
        for j, k in enumerate(lines[0].split(";")):
            f.create_dataset(k, data=raw[:, j])
    with pytest.raises(au.InputError, match=r"irregular step.*\(row 51\)"):
        Measurements.from_file(tmp_path / "j.h5", map=logs["map"])
    with pytest.raises(au.InputError, match="increase strictly"):
        raw[50, 0] = raw[49, 0]
        with h5py.File(tmp_path / "j.h5", "w") as f:
            for j, k in enumerate(lines[0].split(";")):
                f.create_dataset(k, data=raw[:, j])
        Measurements.from_file(tmp_path / "j.h5", map=logs["map"])


def test_csv_delimiters(logs, tmp_path):
    lmap = LoggerMap.load(logs["map"])
    ref = Measurements.from_file(logs["log"], map=lmap)
    text = logs["log"].read_text()
    (tmp_path / "tab.txt").write_text(text.replace(";", "\t"))
    (tmp_path / "comma.csv").write_text(text.replace(";", ","))
    (tmp_path / "decimal_comma.csv").write_text(text.replace(".", ","))      # ';' with decimal commas
    for name in ("tab.txt", "comma.csv", "decimal_comma.csv"):
        got = Measurements.from_file(tmp_path / name, map=lmap)
        np.testing.assert_array_equal(got.channels["imu_az"], ref.channels["imu_az"])


@pytest.mark.parametrize("edit, key", [
    (lambda m: m.replace('unit = "g"', 'unit = "G"', 1), "imu_ax.unit"),
    (lambda m: m.replace("sign = -1", "sign = 2", 1), "imu_ax.sign"),
    (lambda m: m.replace("[lvdt]", "[lvdt_mm]"), "lvdt_mm"),
    (lambda m: m.replace('unit = "mm"\n[inclinometer]', 'unit = "mm"\nscale = 2\n[inclinometer]'), "lvdt.scale"),
    (lambda m: m.replace("offset = 0.005", 'offset = "5 ms"', 1), "imu_ax.offset"),
])
def test_bad_maps_name_the_key(tmp_path, edit, key):
    (tmp_path / "m.toml").write_text(edit(MAP))
    with pytest.raises(au.InputError, match=re.escape(f"'{key}'")):
        LoggerMap.load(tmp_path / "m.toml")


def test_shipped_example_map_reads_the_shipped_example_file():
    models = au.resources.data_dir("models")
    got = Measurements.from_file(models / "logger_example.csv", map=models / "logger_map_example.toml")
    assert got.dt == pytest.approx(0.005)
    assert np.median(got.channels["imu_az"]) == pytest.approx(9.81, abs=0.1)
    assert np.median(got.channels["lvdt"]) == pytest.approx(0.137, abs=2e-3)


def test_run_tables_describe_themselves(logs, tmp_path):
    run = SimulationResult.from_csv(logs["run"])
    meta = json.loads((logs["run"].parent / "run200.csv.json").read_text())
    header = logs["run"].read_text().splitlines()[0].split(",")
    assert list(meta["columns"]) == header
    assert meta["columns"]["psi3"]["unit"] == "rad" and meta["columns"]["ddw"]["unit"] == "m/s^2"
    assert meta["columns"]["imu_wz"]["unit"] == "rad/s" and meta["columns"]["lambda1"]["unit"] == "N"
    assert meta["inputs"]["track_irregularities"]["sha256"] == hashlib.sha256(
        (logs["track"] / "trackIrr.txt").read_bytes()).hexdigest()
    df = run.to_dataframe()
    assert list(df.columns) == header and df.attrs["units"]["dpsi3"] == "rad/s"
    ds = run.to_xarray()
    assert ds["imu_ax"].attrs["units"] == "m/s^2" and ds["t"].attrs["units"] == "s"
    assert len(repr(run)) < 200 and "rows" in repr(run)
    from scipy.io import loadmat

    run.to_mat(tmp_path / "run.mat")
    m = loadmat(tmp_path / "run.mat")
    assert m["lambda"].shape == (len(run), 16) and m["t"].shape == (len(run), 1)
    assert m["psi3"].shape == (len(run), 1)
    back = Measurements.from_file(tmp_path / "run.mat")          # identify reads the package's own .mat
    np.testing.assert_array_equal(back.channels["imu_wz"], run.extra["imu_wz"])
    if _umask_is_022():
        assert (tmp_path / "run.mat").stat().st_mode & 0o777 == 0o644


def test_estimate_frames_and_repr(cli_estimate):
    est = cli_estimate["estimate"]
    df = est.to_dataframe()
    assert list(df.columns) == ["s", "alignment", "cross_level", "gauge", "vertical", "valid"]
    assert df.attrs["units"] == {**dict.fromkeys(df.columns[:-1], "m"), "valid": ""} and df["valid"].all()
    ds = est.to_xarray()
    assert ds["gauge"].attrs["units"] == "m" and ds.sizes["s"] == len(est.s)
    r = repr(est)
    assert r.startswith("IdentificationResult(") and len(r) < 300 and "\n" not in r


def test_figures_in_every_format(tmp_path):
    from auscultador.plotting.base import new_figure, save_figure

    fig, axes = new_figure(1)
    axes[0].plot([0, 1], [0, 1])
    magic = {"png": b"\x89PNG", "pdf": b"%PDF", "svg": b"<?xml"}
    for fmt, head in magic.items():
        path = save_figure(fig, tmp_path / f"f.{fmt}", dpi=50)
        assert path.read_bytes()[:len(head)] == head, fmt
        if _umask_is_022():
            assert path.stat().st_mode & 0o777 == 0o644
    assert not list(tmp_path.glob(".*"))                 # no temporary files left


def test_cli_refuses_map_without_sensors_and_bad_formats(tmp_path):
    (tmp_path / "m.toml").write_text(MAP)
    p = _cli("simulate", "--map", tmp_path / "m.toml", "--out", tmp_path / "x.csv")
    assert p.returncode == 2 and "--sensors" in p.stderr and not (tmp_path / "x.csv").exists()
    p = _cli("plot", tmp_path / "run.csv", "--out", tmp_path, "--format", "jpg")
    assert p.returncode == 2 and "invalid choice" in p.stderr


def test_estimate_with_sigma_describes_itself(cli_estimate, tmp_path):
    e = cli_estimate["estimate"]
    est = IdentificationResult(e.s, e.irregularities, {"iterations": [{"residual_rms": {"imu_ax": 1.2, "lvdt": 0.9}}],
                                                        "wall_time": 2.0}, sigma=np.full_like(e.irregularities, 1e-5),
                               biases={"imu_ax": 0.01})
    r = repr(est)
    assert "median sigma 0.01 mm" in r and "imu_ax 1.2" in r and len(r) < 300
    df = est.to_dataframe()
    assert df.attrs["units"]["sigma_gauge"] == "m" and df.attrs["biases"] == {"imu_ax": 0.01}
    assert est.to_xarray().attrs["bias_imu_ax"] == 0.01
    est.sigma_to_csv(tmp_path / "sigma.csv")
    meta = json.loads((tmp_path / "sigma.csv.json").read_text())
    assert meta["columns"]["gauge"]["unit"] == "m" and "standard deviation" in meta["columns"]["gauge"]["description"]
    est.to_csv(tmp_path / "est.csv")
    assert json.loads((tmp_path / "est.csv.json").read_text())["biases"] == {"imu_ax": 0.01}


def test_report_can_be_filed(logs, cli_estimate, tmp_path):
    """Issue 22: the page and summary.json name the inputs (SHA-256), track, vehicle, start, version and date, the
    fit per channel and the sensor parameters (the σ table and exceedances: tests/test_examples.py)."""
    report = cli_estimate["report"]
    summary = json.loads((report / "summary.json").read_text())
    digest = hashlib.sha256(logs["log"].read_bytes()).hexdigest()
    assert summary["inputs"]["measurements"]["sha256"] == digest
    assert summary["version"] == au.__version__ and summary["start"] == START and summary["track"] == "design"
    assert summary["vehicle"]["name"] == au.load_vehicle().name and summary["report_written_utc"][:2] == "20"
    assert set(summary["fit"]) >= {"imu_ax", "imu_wz", "lvdt", "inclinometer"}
    assert all(v["rms"] > 0 for v in summary["fit"].values())
    assert summary["sensor_parameters"]["bias_imu_ax"]["sigma"] > 0
    assert summary["indices_band"]["alignment"] == [0.3, 2.5] and summary["indices_band"]["gauge"] == "unfiltered"
    page = (report / "index.html").read_text()
    for text in (digest, f"auscultador {au.__version__}", "survey.html", "design", "Fit per channel",
                 "band-passed to 0.3–2.5 m"):
        assert text in page, text
