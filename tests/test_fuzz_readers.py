"""Fuzz suite of issue 21: the logger map, the estimate and its sidecar (through ``report``), the limits file
and the study file, each mutated by hypothesis, against the exit-code contract.

The contract: a reader either returns values that are usable (finite, in range) or refuses with an
:class:`~auscultador.errors.InputError` naming the file; the command exits 0 only with its output written, 2
for a refused input naming the file, 3 for a failed computation, one ``error:`` line, never a traceback or an
"unexpected failure", and no input or other output changed. Derandomized (the same cases on every run) and
sized to ~30 s of CI time; ``report`` cases that pass draw one PNG figure set at 20 dpi.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auscultador.cli import main
from auscultador.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12), st.booleans(),
                   st.text(max_size=6), st.lists(st.floats(-1e3, 1e3), max_size=3), st.none())


def fuzz(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _toml_value(v) -> str | None:
    """``v`` as a TOML literal (``None``: leave the key out)."""
    if v is None:
        return None
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _digest(paths) -> dict:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths if Path(p).is_file()}


def _run(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _contract(code: int, err: str, names: list[str], before: dict) -> None:
    assert "Traceback" not in err and "unexpected failure" not in err, err
    assert code in (0, 2, 3), (code, err)
    if code:
        assert sum(line.startswith("error:") or ": error:" in line for line in err.splitlines()) == 1, err
    if code == 2:
        assert any(n in err for n in names), (names, err)
    assert _digest(before) == before, "an input or another output changed"


# ---- limits files ----------------------------------------------------------------------------------------------
@fuzz(60)
@given(st.dictionaries(st.sampled_from(["scale", "band", "alignment.alert", "gauge.intervention", "vertical.std_alert",
                                        "cross_level.alert", "gauge.alert", "bogus"]), VALUES, max_size=4))
def test_fuzz_limits_file(entries):
    from auscultador.report.indices import SurveyLimits
    from auscultador.report.inputs import check_limits_for_grid

    top = {k: v for k, v in entries.items() if "." not in k}
    tables: dict = {}
    for k, v in entries.items():
        if "." in k:
            name, key = k.split(".")
            tables.setdefault(name, {})[key] = v
    lines = [f"{k} = {_toml_value(v)}" for k, v in top.items() if _toml_value(v) is not None]
    for name, kv in tables.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in kv.items() if _toml_value(v) is not None]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "limits.toml"
        path.write_text("\n".join(lines) + "\n")
        try:
            lim = SurveyLimits.load(path)
            s = np.arange(0.5, 30.0, 0.01)
            check_limits_for_grid(lim, s, 0.01)
        except InputError as exc:
            assert str(path) in str(exc)
            return
    # accepted: every number usable
    assert 1 <= lim.scale <= 100
    lo, hi = lim.wavelength_band
    assert math.isfinite(lo) and math.isfinite(hi) and 0.02 <= lo < hi
    for table in lim.limits.values():
        for value in table.values():
            assert math.isfinite(value) and 0 < value <= 0.1 / lim.scale


# ---- logger maps -----------------------------------------------------------------------------------------------
_MAP = (ROOT / "models" / "logger_map_example.toml").read_text()
_LOG = ROOT / "models" / "logger_example.csv"


@fuzz(50)
@given(st.sampled_from(["t", "imu_ax", "imu_wz", "lvdt", "inclinometer", "encoder"]),
       st.sampled_from(["column", "unit", "sign", "offset", "extra"]), VALUES)
def test_fuzz_logger_map(channel, key, value):
    from auscultador.identification import Measurements

    text = _MAP.replace(f"[{channel}]\n", f"[{channel}]\n{key} = {_toml_value(value) or '0'}\n", 1)
    # a key given twice is a TOML error; drop the original line so that the mutation replaces it
    lines, seen, out = text.splitlines(), False, []
    inside = False
    for line in lines:
        if line.startswith("["):
            inside = line.strip() == f"[{channel}]"
            seen = False
        if inside and line.split("=")[0].strip() == key:
            if seen:
                continue
            seen = True
        out.append(line)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "map.toml"
        path.write_text("\n".join(out) + "\n")
        try:
            meas = Measurements.from_file(_LOG, map=path)
        except InputError as exc:
            assert str(path) in str(exc) or str(_LOG) in str(exc), exc
            return
    assert np.all(np.diff(meas.t) > 0)
    assert all(np.isfinite(v).all() for v in meas.channels.values())


# ---- study files -----------------------------------------------------------------------------------------------
_STUDY = """[base]
track = "straight"
t_end = 1.0
dt = 0.01
steps = ["build-track", "simulate"]
[noise]
seed = 0
scale = 1.0
[identify]
knot_spacing = 0.05
max_iterations = 3
[sweep]
"noise.seed" = [1, 2]
"""


@fuzz(60)
@given(st.sampled_from(["base.t_end", "base.dt", "base.steps", "base.allow_lift_off", "noise.scale", "noise.seed",
                        "identify.knot_spacing", "identify.max_iterations", "identify.calibration_length",
                        "identify.prior", "identify.prior_amplitude", "sweep.mode", "sweep.\"noise.scale\"",
                        "sweep.\"identify.knot_spacing\""]), VALUES)
def test_fuzz_study_file(entry, value):
    from auscultador.identification.record import option_problem
    from auscultador.study import Study

    table, key = entry.split(".", 1)
    literal = _toml_value(value)
    lines, out, inside = _STUDY.splitlines(), [], False
    for line in lines:
        if line.startswith("["):
            inside = line.strip() == f"[{table}]"
            out.append(line)
            if inside and literal is not None:
                out.append(f"{key} = {literal}")
            continue
        if inside and line.split("=")[0].strip() == key:
            continue
        out.append(line)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "study.toml"
        path.write_text("\n".join(out) + "\n")
        try:
            study = Study.from_toml(path)
        except InputError as exc:
            assert str(path) in str(exc), exc
            return
    # accepted: every identification option within the ranges identify's flags accept
    for case in study.cases():
        for k, v in case.get("identify", {}).items():
            assert option_problem(k, v) is None, (k, v)
    spec = study.spec
    assert math.isfinite(spec.t_end or 0.0) and spec.dt > 0


# ---- estimates and sidecars through `report` -------------------------------------------------------------------
@pytest.fixture(scope="module")
def estimate_files(tmp_path_factory):
    from auscultador.identification import IdentificationResult

    root = tmp_path_factory.mktemp("est")
    s = np.arange(0.5, 4.0, 0.01)
    irr = 1e-4 * np.column_stack([np.sin(s * k) for k in (3, 5, 7, 11)])
    IdentificationResult(s=s, irregularities=irr, stats={"cruise_speed": 1.0, "converged": True},
                         biases={"imu_ax": 0.01}).to_csv(root / "est.csv")
    return root / "est.csv"


@st.composite
def estimate_mutation(draw):
    kind = draw(st.sampled_from(["token", "delete_row", "swap_rows", "duplicate_row", "truncate", "header",
                                 "reverse", "sidecar_field", "sidecar_garbage", "sidecar_list", "few_rows"]))
    return kind, draw(st.integers(0, 10**6)), draw(VALUES), draw(st.sampled_from(
        ["stats", "stats.cruise_speed", "biases", "biases.imu_ax", "inputs", "inputs.measurements", "options",
         "options.start", "options.resample", "kind"]))


def _mutate_estimate(csv: Path, side: Path, kind: str, r: int, value, field: str) -> None:
    lines = csv.read_text().splitlines()
    i = 1 + r % (len(lines) - 1)
    if kind == "token":
        f = lines[i].split(",")
        f[r % len(f)] = str(value)
        lines[i] = ",".join(f)
    elif kind == "delete_row":
        del lines[i]
    elif kind == "swap_rows":
        k = 1 + (r // 7) % (len(lines) - 1)
        lines[i], lines[k] = lines[k], lines[i]
    elif kind == "duplicate_row":
        lines.insert(i, lines[i])
    elif kind == "truncate":
        csv.write_bytes(csv.read_bytes()[: r % (len(csv.read_bytes()) + 1)])
        return
    elif kind == "header":
        lines[0] = lines[0].replace("gauge", str(value))
    elif kind == "reverse":
        lines = [lines[0], *lines[1:][::-1]]
    elif kind == "few_rows":
        lines = lines[: 1 + r % 9]
    elif kind.startswith("sidecar"):
        meta = json.loads(side.read_text())
        if kind == "sidecar_garbage":
            side.write_bytes(side.read_bytes()[: r % 200] + b"\x00{")
            return
        if kind == "sidecar_list":
            side.write_text("[1, 2]")
            return
        head, _, tail = field.partition(".")
        safe = value if not (isinstance(value, float) and not math.isfinite(value)) else str(value)
        if tail and isinstance(meta.get(head), dict):
            meta[head][tail] = safe
        else:
            meta[head] = safe
        side.write_text(json.dumps(meta))
        return
    csv.write_text("\n".join(lines) + "\n")


@fuzz(14)        # 30 took 50 s of the suite's 10 minutes; the noise's coloured parts' own test took 23
@given(estimate_mutation())
def test_fuzz_estimate_and_sidecar_through_report(estimate_files, mutation):
    work = Path(tempfile.mkdtemp(prefix="fuzz-est-"))
    try:
        csv, side = work / "est.csv", work / "est.csv.json"
        shutil.copy(estimate_files, csv)
        shutil.copy(estimate_files.with_name("est.csv.json"), side)
        _mutate_estimate(csv, side, *mutation)
        other = work / "rep" / "notes.txt"           # another file in the report folder: never touched
        other.parent.mkdir()
        other.write_text("mine\n")
        before = _digest([csv, side, other])
        code, err = _run(["report", csv, "--out", work / "rep", "--format", "png", "--dpi", "20", "--quiet"])
        _contract(code, err, [str(csv), str(side), "est.csv"], before)
        if code == 0:
            assert (work / "rep" / "index.html").is_file()
            from auscultador.identification import IdentificationResult

            s = IdentificationResult.from_csv(csv).s
            assert len(s) >= 8 and np.all(np.diff(s) > 0)
    finally:
        shutil.rmtree(work, ignore_errors=True)
