"""Fuzz suite (issue 11, item 6): malformed track files, vehicle files, measurement files and arguments.

Every case runs the command line in-process (``auscultador.cli.main``) and must end in success (0) or a clean
refusal (2) / failed computation (3) with an ``error:`` message naming the file or the argument concerned,
never a traceback, and never with an input file changed. A few cases run a subprocess to check signals.
Generation is derandomized so CI sees the same 260 cases on every run; runs are tiny (t_end 0.05 s).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auscultador.cli import main
from auscultador.io.track_files import TRACK_INPUT, TRACK_IRR, VEL_PROFILE
from auscultador.resources import default_vehicle_file


def fuzz(n: int) -> settings:
    """Reproducible settings: ``n`` cases, no deadline (a case may build a model), same cases every run."""
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

_DEFINITION = """
name = "fuzz"
ds = 0.01
[[plan]]
type = "straight"
length = 1.6
[[plan]]
type = "clothoid"
length = 0.4
[[plan]]
type = "arc"
radius = 5.0
turn = "left"
length = 0.6
[velocity]
start = 0.5
cruise = 0.4
duration = 3.0
ramp_time = 1.0
[irregularities]
blend_start = 1.0
[irregularities.vertical]
type = "sinusoids"
components = [[0.0005, 0.5, 0.0]]
"""

HOSTILE_TOKENS = ["nan", "inf", "-inf", "abc", "1e400", "", "0x10", "1,5", "--", "1e-320", "NaN", "1e308",
                  "-0", "½", "\x00", "1e", "+-1", "9" * 400]


def _digest(paths) -> dict:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths if Path(p).is_file()}


def _run(argv: list[str]) -> tuple[int, str]:
    """``main(argv)`` in-process: (exit code, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse's refusals
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _check_clean(code: int, err: str, names: list[str], inputs_before: dict) -> None:
    assert "Traceback" not in err, err
    assert code in (0, 2, 3), (code, err)
    if code != 0:
        assert "error" in err, err
        assert "unexpected failure" not in err, err
    if code == 2:  # a refused input names it; a failed computation (3) names the time and the cause instead
        assert any(n in err for n in names), (names, err)
    assert _digest(inputs_before) == inputs_before, "an input file changed"


@pytest.fixture(scope="module", autouse=True)
def interpreted_and_quick_identify():
    """Two speed-ups that leave the input handling under test untouched.

    - Runs interpreted: a compiled model costs a C compilation (~1 s) per new vehicle or track, the fuzzed
      object here being the files, not the compiler.
    - ``identify``'s Gauss-Newton solve (seconds per case; tests/test_identification.py covers it) is replaced
      by everything :func:`auscultador.identification.identify` does before it: read and check the
      measurements, the track folder and the design geometry, then return a zero estimate that the command
      writes through its real writer.
    """
    import auscultador.identification as ident
    import auscultador.simulation.compiled
    from auscultador.errors import InputError
    from auscultador.identification import IdentificationResult, Measurements
    from auscultador.io.track_files import read_track_input

    def quick_identify(measurements, track, start, vehicle=None, options=None):
        if not isinstance(measurements, Measurements):
            Measurements.from_csv(measurements)
        folder = Path(track)
        if not folder.is_dir():
            raise InputError("track folder not found", folder)
        design = read_track_input(folder / TRACK_INPUT)
        s = np.arange(max(start, design[0, 0]), min(start + 0.1, design[-1, 0]), 0.01)
        return IdentificationResult(s=s, irregularities=np.zeros((len(s), 4)),
                                    stats={"wall_time": 0.0, "time_per_metre": 0.0, "windows": 0,
                                           "iterations": [], "converged": True})

    mp = pytest.MonkeyPatch()
    mp.setattr(auscultador.simulation.compiled, "compiler_available", lambda: None)
    mp.setattr(ident, "identify", quick_identify)
    yield
    mp.undo()


@pytest.fixture(scope="session")
def fuzz_track(tmp_path_factory) -> Path:
    from auscultador.trackbuilder import build_track

    root = tmp_path_factory.mktemp("fuzz")
    (root / "fuzz.toml").write_text(_DEFINITION)
    return build_track(root / "fuzz.toml", root / "track")


@pytest.fixture(scope="session")
def fuzz_measurements(fuzz_track, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("meas") / "run.csv"
    # 2.5 s: the encoder covers ~0.8 m, more than the 0.5 m identify requires.
    code, err = _run(["simulate", "--track", fuzz_track, "--t-end", "2.5", "--out", out, "--sensors", "--quiet"])
    assert code == 0, err
    return out


# ---- track files ---------------------------------------------------------------------------------------------
@st.composite
def track_mutation(draw):
    which = draw(st.sampled_from([TRACK_INPUT, TRACK_IRR, VEL_PROFILE]))
    kind = draw(st.sampled_from(["token", "scale", "wrap", "delete", "duplicate", "swap", "truncate", "garbage",
                                 "columns", "header", "empty", "crlf", "comma", "offset"]))
    return which, kind, draw(st.integers(0, 10**6)), draw(st.sampled_from(HOSTILE_TOKENS)), draw(
        st.sampled_from([1000.0, 1e-3, 180 / math.pi, -1.0, 0.0, 2.0, 1e6]))


def _mutate_table(text: str, kind: str, r: int, token: str, factor: float) -> bytes:
    lines = text.splitlines()
    i = r % len(lines)
    if kind == "token":
        f = lines[i].split()
        f[(r // 7) % len(f)] = token
        lines[i] = " ".join(f)
    elif kind in ("scale", "offset", "wrap"):
        a = np.array([[float(x) for x in ln.split()] for ln in lines])
        col = (r // 7) % a.shape[1]
        if kind == "scale":
            a[:, col] *= factor
        elif kind == "offset":
            a[i:, col] += factor * 1e-3
        else:
            a[i:, col] += 2 * math.pi
        lines = [" ".join(f"{v:.12g}" for v in row) for row in a]
    elif kind == "delete":
        del lines[i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "swap":
        j = (r // 7) % len(lines)
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == "truncate":
        return "\n".join(lines).encode()[: r % (len(text) + 1)]
    elif kind == "garbage":
        raw = bytearray("\n".join(lines).encode())
        pos = r % len(raw)
        raw[pos:pos + 8] = bytes((r * k) % 256 for k in range(1, 9))
        return bytes(raw)
    elif kind == "columns":
        lines[i] = lines[i] + " 0" if r % 2 else " ".join(lines[i].split()[:-1])
    elif kind == "header":
        lines.insert(0, "s phi theta psi")
    elif kind == "empty":
        return b""
    elif kind == "crlf":
        return ("\r\n".join(lines) + "\r\n").encode()
    elif kind == "comma":
        lines = [ln.replace(" ", ", ") for ln in lines]
    return ("\n".join(lines) + "\n").encode()


@fuzz(90)
@given(track_mutation())
def test_fuzz_track_files(fuzz_track, mutation):
    which, kind, r, token, factor = mutation
    work = Path(tempfile.mkdtemp(prefix="fuzz-track-"))
    try:
        track = work / "track"
        shutil.copytree(fuzz_track, track)
        target = track / which
        target.write_bytes(_mutate_table(target.read_text(), kind, r, token, factor))
        inputs = _digest(track.iterdir())
        code, err = _run(["simulate", "--track", track, "--t-end", "0.05", "--quiet", "--out", work / "run.csv"])
        _check_clean(code, err, [str(track), "--track"], inputs)
        if code == 0:
            assert (work / "run.csv").is_file()
    finally:
        shutil.rmtree(work, ignore_errors=True)


# ---- vehicle files -------------------------------------------------------------------------------------------
_VEHICLE_TEXT = default_vehicle_file().read_text(encoding="utf-8")
_VEHICLE_LINES = [i for i, ln in enumerate(_VEHICLE_TEXT.splitlines()) if "=" in ln and not ln.startswith("#")]


@st.composite
def vehicle_mutation(draw):
    line = draw(st.sampled_from(_VEHICLE_LINES))
    kind = draw(st.sampled_from(["scale", "negate", "token", "delete", "unknown", "garbage", "string", "list"]))
    return line, kind, draw(st.sampled_from([1000.0, 1e-3, 0.0, 1.05, 10.0, 1e9])), draw(
        st.sampled_from(["nan", "inf", "-1", "true", '"x"', "[]", "{}", "1e400", "0", "-0.4"]))


def _mutate_vehicle(line: int, kind: str, factor: float, token: str) -> str:
    import re

    lines = _VEHICLE_TEXT.splitlines()
    key, _, value = lines[line].partition("=")
    value = value.split("#")[0].strip()
    if kind == "scale":
        value = re.sub(r"-?\d+\.?\d*(e-?\d+)?", lambda m: repr(float(m.group(0)) * factor), value, count=1)
    elif kind == "negate":
        value = re.sub(r"(?<![\w.])(\d)", r"-\1", value, count=1)
    elif kind == "token":
        value = token
    elif kind == "delete":
        lines[line] = ""
        return "\n".join(lines)
    elif kind == "unknown":
        lines.insert(line + 1, f"{key.strip()}x = 1")
        return "\n".join(lines)
    elif kind == "garbage":
        value = value[: len(value) // 2]
    elif kind == "string":
        value = f'"{value}"'
    elif kind == "list":
        value = f"[{value}]"
    lines[line] = f"{key}= {value}"
    return "\n".join(lines)


@fuzz(40)        # 60 took 24 s of the suite's 9 minutes (each accepted file builds and runs a model)
@given(vehicle_mutation())
def test_fuzz_vehicle_files(fuzz_track, mutation):
    work = Path(tempfile.mkdtemp(prefix="fuzz-vehicle-"))
    try:
        vehicle = work / "vehicle.toml"
        vehicle.write_text(_mutate_vehicle(*mutation), encoding="utf-8")
        inputs = _digest([vehicle, *fuzz_track.iterdir()])
        code, err = _run(["simulate", "--track", fuzz_track, "--vehicle", vehicle, "--t-end", "0.05", "--quiet",
                          "--out", work / "run.csv"])
        _check_clean(code, err, [str(vehicle), str(fuzz_track)], inputs)
    finally:
        shutil.rmtree(work, ignore_errors=True)


# ---- measurement files ---------------------------------------------------------------------------------------
@st.composite
def measurement_mutation(draw):
    kind = draw(st.sampled_from(["token", "drop_column", "duplicate_column", "rename", "delete_row", "swap_rows",
                                 "truncate", "garbage", "empty", "header_only", "fields", "nonuniform"]))
    return kind, draw(st.integers(0, 10**6)), draw(st.sampled_from(HOSTILE_TOKENS))


def _mutate_csv(text: str, kind: str, r: int, token: str) -> bytes:
    lines = text.splitlines()
    header = lines[0].split(",")
    i = 1 + r % (len(lines) - 1)
    j = (r // 11) % len(header)
    if kind == "token":
        f = lines[i].split(",")
        f[j] = token
        lines[i] = ",".join(f)
    elif kind in ("drop_column", "duplicate_column"):
        rows = [ln.split(",") for ln in lines]
        for row in rows:
            if kind == "drop_column":
                del row[j]
            else:
                row.append(row[j])
        lines = [",".join(row) for row in rows]
    elif kind == "rename":
        header[j] = header[j] + "_"
        lines[0] = ",".join(header)
    elif kind == "delete_row":
        del lines[i]
    elif kind == "swap_rows":
        k = 1 + (r // 13) % (len(lines) - 1)
        lines[i], lines[k] = lines[k], lines[i]
    elif kind == "truncate":
        return text.encode()[: r % (len(text) + 1)]
    elif kind == "garbage":
        raw = bytearray(text.encode())
        pos = r % len(raw)
        raw[pos:pos + 6] = bytes((r * k + 128) % 256 for k in range(1, 7))
        return bytes(raw)
    elif kind == "empty":
        return b""
    elif kind == "header_only":
        lines = lines[:1]
    elif kind == "fields":
        lines[i] += ",0"
    elif kind == "nonuniform":
        f = lines[i].split(",")
        f[0] = repr(float(f[0]) + 1e-3)
        lines[i] = ",".join(f)
    return ("\n".join(lines) + "\n").encode()


@fuzz(40)
@given(measurement_mutation())
def test_fuzz_measurement_files(fuzz_track, fuzz_measurements, mutation):
    work = Path(tempfile.mkdtemp(prefix="fuzz-meas-"))
    try:
        meas = work / "meas.csv"
        meas.write_bytes(_mutate_csv(fuzz_measurements.read_text(), *mutation))
        inputs = _digest([meas, *fuzz_track.iterdir()])
        code, err = _run(["identify", "--measurements", meas, "--track", fuzz_track, "--quiet",
                          "--out", work / "est.csv"])
        _check_clean(code, err, [str(meas), "--measurements"], inputs)
    finally:
        shutil.rmtree(work, ignore_errors=True)


# ---- arguments -----------------------------------------------------------------------------------------------
_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "1e-5", "1e-6", "1e9", "abc", "", "1e400", "0.05", "0.02", "2"]
_INTS = ["-1", "0", "1", "2.5", "abc", "99999999999999999999999", "", "3"]


@st.composite
def cli_arguments(draw, track: str, meas: str, work: str):
    paths = [f"{work}/out.csv", work, "/nonexistent/dir/out.csv", f"{track}/{VEL_PROFILE}",
             f"{track}/{TRACK_INPUT}", str(default_vehicle_file()), f"{work}/sub/out.csv", "", "/dev/null"]
    command = draw(st.sampled_from(["simulate", "identify", "observability", "plot", "track"]))
    if command == "simulate":
        argv = ["simulate", "--track", draw(st.sampled_from([track, work, "/nonexistent"])), "--quiet",
                "--t-end", draw(st.sampled_from(["0.05", "nan", "-1", "0", "inf", "abc", "1e9"])),
                "--dt", draw(st.sampled_from(_NUMBERS)), "--out", draw(st.sampled_from(paths))]
        if draw(st.booleans()):
            argv += ["--sensors", "--noise", "--seed", draw(st.sampled_from(_INTS))]
        if draw(st.booleans()):
            argv += ["--mat", draw(st.sampled_from(paths))]
        if draw(st.booleans()):
            argv += ["--vehicle", draw(st.sampled_from(paths))]
    elif command == "identify":
        argv = ["identify", "--quiet", "--measurements", draw(st.sampled_from([meas, work, "/nonexistent.csv"])),
                "--track", draw(st.sampled_from([track, work, "/nonexistent"])),
                "--out", draw(st.sampled_from(paths))]
        for opt, values in (("--knot-spacing", _NUMBERS), ("--max-iterations", _INTS), ("--start", _NUMBERS)):
            if draw(st.booleans()):
                argv += [opt, draw(st.sampled_from(values))]
        if "--knot-spacing" not in argv and "--max-iterations" not in argv:
            # A valid run would take seconds: keep at least one hostile option.
            argv += ["--knot-spacing", draw(st.sampled_from(["nan", "1e-5", "-1", "abc", "inf"]))]
    elif command == "observability":
        argv = ["observability", "--speed", draw(st.sampled_from(["nan", "-1", "0", "inf", "abc", "1e9"])),
                "--out", draw(st.sampled_from(paths + [f"{work}/obs.png"]))]
        if draw(st.booleans()):
            argv += ["--threshold", draw(st.sampled_from(_NUMBERS))]
    elif command == "plot":
        # (a valid run would draw ten figures: seconds; the plotting tests cover it)
        argv = ["plot", draw(st.sampled_from([f"{track}/{TRACK_INPUT}", "/nonexistent.csv", work])),
                "--out", draw(st.sampled_from([work, f"{work}/out.csv", track, "/dev/null", f"{work}/figs"])),
                "--track", draw(st.sampled_from([track, work, "/nonexistent"]))]
    else:
        sub = draw(st.sampled_from(["build", "plot", "bogus"]))
        outs = [f"{track}/{TRACK_INPUT}", "/dev/null"] + ([track, f"{work}/t"] if sub == "build" else [])
        argv = ["track", sub,
                draw(st.sampled_from([track, f"{track}/definition.toml", "/nonexistent.toml", "nosuchtrack"])),
                "--out", draw(st.sampled_from(outs))]
    return argv


@pytest.fixture(scope="session")
def arg_sandbox(fuzz_track, fuzz_measurements, tmp_path_factory):
    work = tmp_path_factory.mktemp("args")
    return str(fuzz_track), str(fuzz_measurements), str(work)


def _arg_names(argv: list[str]) -> list[str]:
    return [a for a in argv if a.startswith("--")] + [a for a in argv if "/" in a and a]


@fuzz(70)
@given(st.data())
def test_fuzz_arguments(arg_sandbox, data):
    track, meas, work = arg_sandbox
    argv = data.draw(cli_arguments(track, meas, work))
    inputs = _digest([meas, default_vehicle_file(), *Path(track).iterdir()])
    code, err = _run(argv)
    names = _arg_names(argv) + ["argument", "invalid choice"]
    _check_clean(code, err, names, inputs)


# ---- signals (subprocesses) ----------------------------------------------------------------------------------
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_interrupted_run_keeps_old_output_and_no_temp_files(tmp_path, sig, code):
    out = tmp_path / "run.csv"
    out.write_text("old\n")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "auscultador", "simulate", "--out", str(out), "--quiet",
                             "--dt", "0.0005"], stderr=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
    # past the start-up, inside the run: 100 001 rows take ~2 s to compute and ~4 s to write (at dt 0.001 the
    # whole process took ~4.1 s, and a signal at 4 s could land after the handler was restored)
    time.sleep(4.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    text = err.decode()
    # the signal's own code even when it lands inside IDAS's callbacks (CasADi reports it as a failed step)
    assert proc.returncode == code, text
    assert "error:" not in text, text
    assert "Traceback" not in text, text
    assert proc.returncode >= 0  # ended by its own exit, not killed by the signal
    # No temporary file left, and no partial file: the README promises one for a failed run, not a stopped one.
    assert {p.name for p in tmp_path.iterdir()} == {"run.csv"}, list(tmp_path.iterdir())
    assert out.read_text() == "old\n"
