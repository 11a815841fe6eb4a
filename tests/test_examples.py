"""Issue 22, item 3: the shipped examples work, and the README's snippets run as written.

- ``models/logger_example.csv`` is what ``models/logger_example.py`` writes from the current default track (so a
  change of the track, vehicle or sensors that leaves it stale fails here), and identifying it through its map
  fits: whitened residuals near 1 on every channel, no bad-fit warning, and the estimate matches the default
  track's irregularities;
- every ``python`` block of the README runs; its ``toml`` study block is a valid study; its install line installs
  what the test command needs, as ``.ci/run`` does.
"""

import contextlib
import io
import json
import re
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import auscultador as au

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _report(*argv) -> tuple[int, str]:
    """``auscultador report ARGV`` in this process (the command's imports are the worker's, paid once; the
    identify fixture above runs the console command itself): its exit code and standard error."""
    from auscultador.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["report", *(str(a) for a in argv)])
    return code, err.getvalue()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


@pytest.fixture(scope="module")
def example_module():
    return runpy.run_path(str(ROOT / "models" / "logger_example.py"))


def test_logger_example_is_the_current_default_track(example_module):
    from auscultador.simulation.results import read_csv_columns

    shipped = read_csv_columns(ROOT / "models" / "logger_example.csv")
    fresh = example_module["logger_columns_of_default_track"]()
    assert list(shipped) == list(fresh)
    for name, values in fresh.items():
        np.testing.assert_allclose(shipped[name], values, rtol=1e-9, atol=1e-9, err_msg=name)


@pytest.fixture(scope="module")
def example_report(tmp_path_factory):
    from auscultador.trackbuilder import default_track_dir

    out = tmp_path_factory.mktemp("example")
    p = subprocess.run([sys.executable, "-m", "auscultador", "identify", "--measurements",
                        ROOT / "models" / "logger_example.csv", "--map", ROOT / "models" / "logger_map_example.toml",
                        "--track", default_track_dir(), "--out", out / "est.csv", "--uncertainty", out / "sigma.csv",
                        "--report", out / "report",
                        "--format", "png", "--dpi", "40", "--quiet"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return out


def test_logger_example_fits_and_recovers_the_track(example_report):
    from auscultador.identification import IdentificationResult, compare
    from auscultador.trackbuilder import default_track_dir

    summary = json.loads((example_report / "report" / "summary.json").read_text())
    assert summary["converged"] is True and summary["fit_warnings"] == []
    assert summary["start"] == pytest.approx(0.5)
    rms = {c: v["rms"] for c, v in summary["fit"].items()}
    assert len(rms) == 8 and all(0.8 < v < 1.6 for v in rms.values()), rms
    est = IdentificationResult.from_csv(example_report / "est.csv")
    truth = au.load_track(default_track_dir(), blend=False).irregularities_at(est.s)
    for name, c in compare(est, truth).items():
        assert c["rms"] < 0.1 * c["truth_rms"] and c["correlation"] > 0.95, (name, c)


def test_report_finds_sigma_through_the_sidecar(example_report):
    """identify records where σ went; `report est.csv` finds it there and draws the ±2σ band."""
    meta = json.loads((example_report / "est.csv.json").read_text())
    assert Path(meta["options"]["uncertainty_file"]) == (example_report / "sigma.csv").resolve()
    out = example_report / "again"
    code, err = _report(example_report / "est.csv", "--out", out, "--format", "png", "--dpi", "40")
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["uncertainty"]["path"] == str((example_report / "sigma.csv").resolve())
    assert not [n for n in summary["notes"] if "no posterior" in n]
    assert "trace_alignment_band" in (out / "survey.html").read_text()
    (example_report / "sigma.csv").rename(example_report / "moved.csv")
    code, err = _report(example_report / "est.csv", "--out", out / "without", "--format", "png", "--dpi", "40")
    assert code == 0 and "the σ table the estimate's sidecar names is gone" in err, err
    (example_report / "moved.csv").rename(example_report / "sigma.csv")


def test_readme_python_snippets_run(tmp_path, monkeypatch):
    blocks = _blocks("python")
    assert blocks
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        scope: dict = {}
        exec(compile(code, "README.md", "exec"), scope)   # noqa: S102 - the README's own snippet
    assert (tmp_path / "run.csv").is_file() and (tmp_path / "run.csv.json").is_file()
    assert np.abs(scope["C"]).max() < 1e-8                 # the run's last state satisfies the constraints


def test_readme_study_block_is_a_valid_study(tmp_path):
    (toml,) = [b for b in _blocks("toml") if "[sweep]" in b]
    path = tmp_path / "study.toml"
    path.write_text(toml)
    study = au.Study.from_toml(path)
    assert len(study.cases()) == 2 * 2 * 3


def test_readme_install_line_installs_what_the_tests_need():
    install, test = _blocks("bash")[:2]
    ci = (ROOT / ".ci" / "run").read_text()
    extras = re.search(r'pip install "\.\[([a-z,]+)\]"', install).group(1)
    assert extras == re.search(r'pip install --quiet "\.\[([a-z,]+)\]"', ci).group(1) == "test,notebooks"
    assert test.strip() == "python -m pytest -q -n 2" and "python -m pytest -q -n 2" in ci
    assert "apt-get install -y -q chromium chromium-driver" in ci
    assert "IPOPT" not in README and "../shared" not in README


def test_report_with_sigma_table_limits_and_browser(example_report, tmp_path):
    """`report --uncertainty sigma.csv --limits` on the example's estimate: exceedances counted and coloured by
    level, each with its probability from σ; a σ table of another grid refused; the view of this real report loads
    in Chromium with no console error and the residuals drawn."""
    import hashlib

    from auscultador.identification import IdentificationResult

    from .test_survey_view import _RENDERERS_JS, _open, chromium_driver

    est_path = example_report / "est.csv"
    est = IdentificationResult.from_csv(est_path)
    sigma = tmp_path / "sigma.csv"
    sigma.write_text("s,alignment,cross_level,gauge,vertical\n"
                     + "".join(f"{x:.12g},1e-5,1e-5,1e-5,1e-5\n" for x in est.s))
    limits = tmp_path / "limits.toml"
    peak = float(np.abs(est.irregularities[:, 2]).max())
    assert peak > 0
    limits.write_text(f"scale = 10\n[gauge]\nalert = {0.5 * peak:.6g}\nintervention = {0.8 * peak:.6g}\n")
    out = tmp_path / "rep"
    code, err = _report(est_path, "--uncertainty", sigma, "--limits", limits, "--out", out, "--format", "png",
                        "--dpi", "40")
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["uncertainty"]["sha256"] == hashlib.sha256(sigma.read_bytes()).hexdigest()
    counts = summary["exceedance_counts"]
    assert counts["alert"]["total"] >= 1 and counts["intervention"]["total"] >= 1
    for r in summary["exceedances"]:
        assert r["irregularity"] == "gauge" and r["sigma"] == pytest.approx(1e-5) and 0.5 < r["probability"] <= 1
    rows = (out / "exceedances.csv").read_text().splitlines()
    assert rows[0].endswith(",sigma,probability") and len(rows) == 1 + len(summary["exceedances"])
    page = (out / "index.html").read_text()
    assert "<tr class='intervention'>" in page and "<tr class='alert'>" in page
    assert f"{counts['intervention']['total']} intervention" in page
    # a σ table of another grid is refused, naming it
    bad = tmp_path / "bad_sigma.csv"
    bad.write_text("s,alignment,cross_level,gauge,vertical\n0,1,1,1,1\n1,1,1,1,1\n")
    code, err = _report(est_path, "--uncertainty", bad, "--out", tmp_path / "rep2")
    assert code == 2 and "bad_sigma.csv" in err and "grid" in err, err
    with chromium_driver() as browser:
        _open(browser, out / "survey.html")
        assert not [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
        traces = browser.execute_script(_RENDERERS_JS)
        assert {"trace_residual_imu_ax", "trace_residual_lvdt", "trace_speed", "trace_gauge_band"} <= set(traces)
        assert all(t["n"] > 0 for n, t in traces.items() if n.startswith("trace_"))
        assert traces["exceedances_gauge"]["n"] == len(summary["exceedances"])
