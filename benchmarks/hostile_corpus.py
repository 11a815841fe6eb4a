"""A hostile but fair user's corpus (issue 21): each case runs a command on a mistaken input and its verdict is
counted.

Verdicts: ``refused`` (exit 2, one ``error:`` line naming the expected words), ``correct`` (exit 0 with the
expected output), ``failed`` (exit 3, one ``error:`` line, where a failed computation is the right answer), and
the defects ``silent wrong`` (exit 0 where the input should be refused), ``data loss`` (a file that must not
change changed), ``guarded crash`` ("unexpected failure"), ``misleading`` (refused, but the message misses the
cause), ``traceback``, ``signal``, ``hang``.

    python benchmarks/hostile_corpus.py                      # this checkout
    python benchmarks/hostile_corpus.py --root /work/main    # another checkout of the package (before/after)

Runs every case in one process (``auscultador.cli.main``; the signal cases as subprocesses) in a temporary
folder with its own compiled cache; about 1-3 minutes on two cores.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

DEFINITION = """
name = "corpus"
ds = 0.01
[[plan]]
type = "straight"
length = 2.5
[[plan]]
type = "clothoid"
length = 1.0
[[plan]]
type = "arc"
radius = 6.0
turn = "left"
length = 4.0
[velocity]
start = 0.5
cruise = 0.8
duration = 7.0
ramp_time = 1.5
[irregularities]
blend_start = 1.6
[irregularities.vertical]
type = "sinusoids"
components = [[0.0004, 0.9, 0.0]]
[irregularities.alignment]
type = "sinusoids"
components = [[0.0004, 1.3, 0.5]]
"""
STRAIGHT = """
name = "straight"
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


def digest(paths) -> dict:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths if Path(p).is_file()}


def run_main(argv, env: dict | None = None) -> tuple[int, str]:
    from auscultador.cli import main

    saved = {k: os.environ.get(k) for k in (env or {})}
    os.environ.update(env or {})
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main([str(a) for a in argv])
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
            except BaseException as exc:  # noqa: BLE001 - the corpus counts what escapes
                import traceback

                traceback.print_exc(file=err)
                code = f"escaped {type(exc).__name__}"
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return code, err.getvalue()


def verdict(case: dict, code, err: str, before: dict) -> str:
    if "Traceback" in err or isinstance(code, str):
        return "traceback"
    if isinstance(code, int) and code < 0:
        return "signal"
    if digest(before) != before:
        return "data loss"
    if "unexpected failure" in err:
        return "guarded crash"
    expect = case["expect"]
    words = case.get("words", [])
    if expect == "ok":
        ok = code == 0 and all(Path(p).exists() for p in case.get("outputs", []))
        return "correct" if ok else ("misleading" if code == 2 else "failed wrongly")
    if expect == "named":
        said = [ln for ln in err.splitlines() if ln.startswith(("warning:", "error:")) or ": error:" in ln]
        named = any(all(w.lower() in ln.lower() for w in words) for ln in said)
        if code == 0:
            return "correct (warned)" if named else "silent wrong"
        return ("refused" if code == 2 else "failed") if named else "misleading"
    if code == 0:
        return "silent wrong"
    if expect == "refuse" and code == 2:
        one = sum(line.startswith("error:") or ": error:" in line for line in err.splitlines()) == 1
        return "refused" if one and all(w.lower() in err.lower() for w in words) else "misleading"
    if expect == "fail" and code == 3:
        return "failed"
    if expect == "signal":
        return "refused" if code == case["code"] else "misleading"
    if code == 3 and expect == "refuse":
        return "misleading"
    return "misleading"


def setup(work: Path) -> dict:
    """The corpus's inputs: a built curved track, a straight one, a noisy sensor record, its estimate."""
    import numpy as np

    (work / "corpus.toml").write_text(DEFINITION)
    (work / "straight.toml").write_text(STRAIGHT)
    for name in ("corpus", "straight"):
        code, err = run_main(["track", "build", work / f"{name}.toml", "--out", work / name, "--quiet"])
        assert code == 0, err
    code, err = run_main(["simulate", "--track", work / "corpus", "--out", work / "run.csv", "--sensors", "--noise",
                          "--dt", "0.01", "--quiet"])
    assert code == 0, err
    code, err = run_main(["identify", "--measurements", work / "run.csv", "--track", work / "corpus", "--start",
                          "0.5", "--out", work / "est.csv", "--uncertainty", work / "sigma.csv", "--quiet"])
    if code != 0:
        print(f"note: identify on the clean record: exit {code}: {err.strip().splitlines()[-1:]}")
    import pandas as pd

    run = pd.read_csv(work / "run.csv")
    cols = ["t", "imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer", "encoder"]
    rec = run[cols].copy()
    rec.to_csv(work / "rec.csv", index=False)
    if not (work / "est.csv").exists():      # the before-state may refuse nothing and still fail; keep going
        s = np.arange(0.6, 6.0, 0.01)
        pd.DataFrame({"s": s, **{k: 1e-4 * np.sin(s * i) for i, k in
                                 enumerate(["alignment", "cross_level", "gauge", "vertical"], 3)}}).to_csv(
            work / "est.csv", index=False)
    return {"rec": rec}


def variants(work: Path, rec) -> dict[str, Path]:
    """Mistaken copies of the record."""

    out = {}

    def save(name, df):
        path = work / f"{name}.csv"
        df.to_csv(path, index=False)
        out[name] = path

    d = rec.copy()
    d[["imu_ax", "imu_ay", "imu_az"]] /= 9.81
    save("in_g", d)
    d = rec.copy()
    d["t"] *= 1000
    save("in_ms", d)
    k = 250
    d = rec.iloc[k:].copy()
    d["t"] -= d["t"].iloc[0]
    d["encoder"] -= d["encoder"].iloc[0]
    save("cut", d)
    d = rec.copy()
    d["imu_wz"] *= -1
    save("wz_flipped", d)
    d = rec.copy()
    d.loc[300:305, "imu_az"] = 0.3
    save("lift_off", d)
    d = rec.copy()
    d.loc[200, "imu_ay"] = 1e300
    save("huge_sample", d)
    for ch in ("lvdt", "inclinometer", "imu_wx"):
        d = rec.copy()
        d[ch] *= 1e6
        save(f"{ch}_x1e6", d)
    d = rec.copy()
    d["t"], d["encoder"] = rec["encoder"].values, rec["t"].values
    save("encoder_is_time", d)
    # generated: each fitted channel scaled by 1e3 or with its sign flipped, the record cut at other rows, the
    # clock scaled
    for ch in ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer"):
        for factor, tag in ((1e3, "x1e3"), (-1.0, "neg")):
            d = rec.copy()
            d[ch] *= factor
            save(f"{ch}_{tag}", d)
    for k in (60, 150, 400):
        d = rec.iloc[k:].copy()
        d["t"] -= d["t"].iloc[0]
        d["encoder"] -= d["encoder"].iloc[0]
        save(f"cut{k}", d)
    for factor in (1e-3, 60.0):
        d = rec.copy()
        d["t"] *= factor
        save(f"clock_x{factor:g}", d)
    return out


def corpus(work: Path, var: dict) -> list[dict]:
    t, rec, est, sig = work / "corpus", work / "rec.csv", work / "est.csv", work / "sigma.csv"
    ident = ["identify", "--measurements"]
    cases = []

    def add(name, argv, expect="refuse", words=(), protect=(), outputs=(), env=None, prepare=None):
        cases.append({"name": name, "argv": argv, "expect": expect, "words": list(words), "protect": list(protect),
                      "outputs": list(outputs), "env": env, "prepare": prepare})

    def out(name):
        return work / "out" / name

    # identify: records with the usual mistakes
    for name, words in (("in_g", ["g"]), ("in_ms", ["ms"]), ("cut", ["rest"]), ("wz_flipped", ["imu_wz"]),
                        ("lift_off", ["lift"]), ("huge_sample", ["imu_ay"]), ("lvdt_x1e6", ["lvdt"]),
                        ("inclinometer_x1e6", ["inclinometer"]), ("imu_wx_x1e6", ["imu_wx"]),
                        ("encoder_is_time", [])):
        add(f"identify {name}", [*ident, var[name], "--track", t, "--start", "0.5", "--out", out(f"{name}.csv")],
            words=words)
    import pandas as pd

    from auscultador.vehicle.parameters import load_vehicle

    noise = load_vehicle().noise
    clean = pd.read_csv(rec)
    for name in [n for n in var if n.endswith(("_x1e3", "_neg"))]:
        ch = name.rsplit("_", 1)[0]
        # refused before the work, a failed fit (3), or a fit that says which channel it cannot explain; a
        # channel whose signal on this record is within 3 sigma of its noise cannot show a flipped sign (and
        # the estimate does not depend on it): exit 0 is right there
        quiet = (ch not in ("imu_az", "lvdt")          # a flip of these moves their mean far from g, w
                 and float((clean[ch] - clean[ch].median()).std()) < 3 * noise[ch].sigma)
        add(f"identify {name}", [*ident, var[name], "--track", t, "--start", "0.5", "--out", out(f"{name}.csv")],
            expect="ok" if quiet and name.endswith("_neg") else "named", words=[ch],
            outputs=[out(f"{name}.csv")])
    for name in ("cut60", "cut150", "cut400"):
        add(f"identify {name}", [*ident, var[name], "--track", t, "--start", "0.5", "--out", out(f"{name}.csv")],
            words=["rest"])
    for name in ("clock_x0.001", "clock_x60"):
        add(f"identify {name}", [*ident, var[name], "--track", t, "--start", "0.5", "--out", out(f"{name}.csv")],
            words=["'t'"])
    for start in ("-0.25", "0.75", "1.25", "2.0"):
        add(f"identify --start {start}", [*ident, rec, "--track", t, "--start", start, "--out", out("s.csv")],
            expect="named", words=["--start"])
    for start in ("0.0", "1.0", "-0.5"):
        add(f"identify --start {start}", [*ident, rec, "--track", t, "--start", start, "--out", out("s.csv")],
            words=["--start"])
    add("identify wrong track", [*ident, rec, "--track", work / "straight", "--start", "0.5", "--out",
                                 out("w.csv")], words=["track"])
    for opt, value, word in (("--resample", "0", "--resample"), ("--resample", "12", "--resample"),
                             ("--resample", "1e9", "--resample"), ("--calibration-length", "50", "calibration"),
                             ("--knot-spacing", "5", "--knot-spacing"), ("--max-iterations", "100000",
                                                                         "--max-iterations"),
                             ("--skip-checks", "bogus", "bogus"), ("--prior", "none", "--prior"),
                             ("--wavelength-max", "inf", "--wavelength-max"), ("--start", "nan", "--start")):
        add(f"identify {opt} {value}", [*ident, rec, "--track", t, "--start", "0.5", opt, value, "--out",
                                        out("o.csv")], words=[word])
    # identify: outputs against outputs and inputs
    keep = work / "keep"
    keep.mkdir(exist_ok=True)
    (keep / "est.csv").write_text("s,alignment,cross_level,gauge,vertical\n0,0,0,0,0\n")
    (keep / "est.csv.json").write_text('{"kind": "identification estimate"}\n')
    (keep / "index.html").write_text("<p>an older report</p>\n")
    add("identify --uncertainty over the sidecar", [*ident, rec, "--track", t, "--start", "0.5", "--out",
                                                    keep / "est.csv", "--uncertainty", keep / "est.csv.json"],
        words=["same file"], protect=[keep / "est.csv", keep / "est.csv.json"])
    add("identify --out over the report page", [*ident, rec, "--track", t, "--start", "0.5", "--out",
                                                keep / "index.html", "--report", keep], words=["same file"],
        protect=[keep / "index.html"])
    add("identify --uncertainty over the partial file", [*ident, rec, "--track", t, "--start", "0.5", "--out",
                                                         keep / "est.csv", "--uncertainty",
                                                         keep / "est.partial.csv"], words=["same file"],
        protect=[keep / "est.csv"])
    add("identify --out over the measurements", [*ident, rec, "--track", t, "--start", "0.5", "--out", rec],
        words=["input"], protect=[rec])
    add("identify --limits missing", [*ident, rec, "--track", t, "--start", "0.5", "--out", out("l.csv"),
                                      "--report", out("rep"), "--limits", work / "missing.toml"],
        words=["missing.toml"])
    add("identify --report --dpi 1", [*ident, rec, "--track", t, "--start", "0.5", "--out", out("d.csv"),
                                      "--report", out("rep"), "--dpi", "1"], words=["--dpi"])
    add("identify a clean record", [*ident, rec, "--track", t, "--start", "0.5", "--out", out("good.csv"),
                                    "--quiet"], expect="ok", outputs=[out("good.csv")])
    add("identify /dev/zero", [*ident, "/dev/zero", "--track", t, "--start", "0.5", "--out", out("z.csv")],
        words=["/dev/zero"])
    # report
    lines = est.read_text().splitlines()
    bad_est = {"one_row": lines[:2], "reversed": [lines[0], *lines[1:][::-1]],
               "shuffled": [lines[0], *sorted(lines[1:], key=lambda r: hashlib.md5(r.encode()).hexdigest())],
               "gap": lines[:100] + lines[170:], "repeated": lines[:100] + lines[99:]}
    for name, rows in bad_est.items():
        p = work / f"est_{name}.csv"
        p.write_text("\n".join(rows) + "\n")
        add(f"report {name} estimate", ["report", p, "--out", out(f"rep_{name}"), "--format", "png"],
            words=[p.name])
    add("report sigma table", ["report", sig, "--out", out("rep_sig"), "--format", "png"], words=["not an estimate"])
    for name, text, word in (("mm", "[gauge]\nalert = 0.8\n", "mm"), ("inf", "[gauge]\nalert = inf\n", "finite"),
                             ("scale", "scale = 1e12\n", "scale"), ("band", "band = [0.001, 2.5]\n", "band"),
                             ("nanband", "band = [0.3, nan]\n", "band")):
        p = work / f"lim_{name}.toml"
        p.write_text(text)
        add(f"report limits {name}", ["report", est, "--out", out(f"rep_l{name}"), "--format", "png", "--limits", p],
            words=[p.name, word])
    add("report --dpi 1", ["report", est, "--out", out("rep_dpi"), "--dpi", "1"], words=["--dpi"])
    add("report good", ["report", est, "--out", out("rep_good"), "--format", "png", "--dpi", "40"], expect="ok",
        outputs=[out("rep_good") / "index.html"])
    odd = work / "est_odd.csv"
    shutil.copy(est, odd)

    def odd_sidecar():
        meta = json.loads((work / "est.csv.json").read_text()) if (work / "est.csv.json").exists() else {}
        meta.setdefault("stats", {})["cruise_speed"] = "fast"
        meta["biases"] = {"imu_ax": "x"}
        meta.setdefault("options", {})["start"] = [1, 2]
        (work / "est_odd.csv.json").write_text(json.dumps(meta))

    add("report sidecar of the wrong types", ["report", odd, "--out", out("rep_odd"), "--format", "png", "--dpi",
                                              "40"], expect="ok", outputs=[out("rep_odd") / "index.html"],
        prepare=odd_sidecar)
    # simulate
    (keep / "run.csv").write_text("old\n")
    (keep / "run.csv.json").write_text("{}\n")
    add("simulate --mat over the sidecar", ["simulate", "--track", t, "--out", keep / "run.csv", "--mat",
                                            keep / "run.csv.json", "--t-end", "0.2"], words=["same file"],
        protect=[keep / "run.csv", keep / "run.csv.json"])
    add("simulate --dt 5 --t-end 1", ["simulate", "--track", t, "--out", out("r.csv"), "--dt", "5", "--t-end", "1"],
        words=["--dt"])
    add("simulate AUSCULTADOR_MAX_OUTPUT=abc", ["simulate", "--track", t, "--out", out("r2.csv"), "--t-end", "0.2"],
        env={"AUSCULTADOR_MAX_OUTPUT": "abc"}, words=["AUSCULTADOR_MAX_OUTPUT"])
    # cache and environment
    for value in ("x", "-1"):
        add(f"cache info AUSCULTADOR_CACHE_MAX_MB={value}", ["cache", "info"],
            env={"AUSCULTADOR_CACHE_MAX_MB": value}, words=["AUSCULTADOR_CACHE_MAX_MB"])
    cache = work / "cache" / "compiled"

    def foreign():
        cache.mkdir(parents=True, exist_ok=True)
        (cache / "users_own.so").write_bytes(b"\0" * 100)
        (cache / "notes.json").write_text("{}\n")
        if not os.path.lexists(cache / "dangling.so"):
            os.symlink(work / "nowhere", cache / "dangling.so")

    add("cache info with a dangling link", ["cache", "info"], expect="ok", prepare=foreign)
    add("cache clear with foreign files", ["cache", "clear"], expect="ok", prepare=foreign,
        protect=[cache / "users_own.so", cache / "notes.json"])
    # track build
    bom = work / "bom.toml"
    bom.write_bytes("\ufeff".encode() + STRAIGHT.encode())
    add("track build with a BOM", ["track", "build", bom, "--out", out("bom")], expect="ok",
        outputs=[out("bom") / "trackInput.txt"])
    big = work / "big.toml"
    big.write_text(STRAIGHT.replace("length = 8.0", "length = 1000.0").replace("ds = 0.01", "ds = 1e-4"))
    add("track build 1000 m at ds 1e-4", ["track", "build", big, "--out", out("big")], words=["limit"])
    blend = work / "blend.toml"
    blend.write_text(STRAIGHT + "[irregularities]\nblend_start = 20.0\n")
    add("track build blend_start past the end", ["track", "build", blend, "--out", out("blend")],
        words=["blend_start"])
    fifo = work / "irr.fifo"
    if not fifo.exists():
        os.mkfifo(fifo)
    ff = work / "fifo.toml"
    ff.write_text(STRAIGHT + "[irregularities.vertical]\ntype = \"file\"\npath = \"irr.fifo\"\n")
    add("track build FIFO irregularity file", ["track", "build", ff, "--out", out("fifo")],
        words=["regular file"])
    # batch
    st = work / "ks.toml"
    st.write_text(f"[base]\ntrack = '{work / 'corpus.toml'}'\nt_end = 0.5\n[identify]\nknot_spacing = 5\n")
    add("batch [identify] knot_spacing = 5", ["batch", st, "--out", out("ks")], words=["knot_spacing"])
    nov = work / "novel"
    nov.mkdir(exist_ok=True)
    for f in ("trackInput.txt", "trackIrr.txt"):
        shutil.copy(t / f, nov / f)
    st2 = work / "nov.toml"
    st2.write_text(f"[base]\ntrack = '{nov}'\nsteps = ['simulate']\nt_end = 0.2\n")
    add("batch base folder without velProfile", ["batch", st2, "--out", out("nov")], words=["velProfile"])
    add("batch plot without DIR", ["batch", "plot"], words=["DIR"])
    add("batch --scheduler not an address", ["batch", st2, "--scheduler", "not an address", "--out", out("sch")],
        words=["--scheduler"])
    summ = work / "summ"
    summ.mkdir(exist_ok=True)
    (summ / "summary.parquet").write_bytes(b"PAR1 not really")
    (summ / "summary.csv").write_text("case,noise.seed,status,error,wall_s\na,1,done,,1.0\nb,2,done,,2.0\n")
    add("batch plot with a corrupt parquet", ["batch", "plot", summ], expect="ok")
    return cases


def signal_cases(work: Path, root: Path | None) -> list[tuple[str, str]]:
    """SIGTERM and SIGINT during an integration: (name, verdict)."""
    out = []
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if root is not None:
        env["PYTHONPATH"] = str(root)
    for sig, code in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
        target = work / f"sig{code}.csv"
        target.write_text("old\n")
        proc = subprocess.Popen([sys.executable, "-m", "auscultador", "simulate", "--out", str(target), "--quiet",
                                 "--dt", "0.0005"], stderr=subprocess.PIPE,
                                stdout=subprocess.PIPE, env=env)
        time.sleep(4.0)
        proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out.append((f"simulate {sig.name}", "hang"))
            continue
        text = err.decode()
        partial = (work / f"sig{code}.partial.csv").exists()
        if "Traceback" in text:
            v = "traceback"
        elif proc.returncode < 0:
            v = "signal"
        elif target.read_text() != "old\n":
            v = "data loss"
        elif proc.returncode == code and not partial:
            v = "refused"
        else:
            v = "misleading"
        out.append((f"simulate {sig.name} (exit {proc.returncode}{', partial file' if partial else ''})", v))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=None, help="checkout whose package to run (default: this one)")
    parser.add_argument("--keep", action="store_true", help="keep the work folder")
    parser.add_argument("--no-signals", action="store_true", help="skip the two signal cases (8 s)")
    args = parser.parse_args()
    root = args.root.resolve() if args.root else Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    work = Path(tempfile.mkdtemp(prefix="hostile-"))
    os.environ["AUSCULTADOR_CACHE"] = str(work / "cache")
    shutil.copytree(Path.home() / ".cache" / "auscultador" / "compiled", work / "cache" / "compiled",
                    dirs_exist_ok=True, ignore=shutil.ignore_patterns("*.lock", ".*"))
    import auscultador

    print(f"package: {Path(auscultador.__file__).parent}; work folder {work}")
    t0 = time.perf_counter()
    try:
        data = setup(work)
        var = variants(work, data["rec"])
        counts: Counter = Counter()
        rows = []
        for case in corpus(work, var):
            if case["prepare"]:
                case["prepare"]()
            before = digest(case["protect"])
            c0 = time.perf_counter()
            code, err = run_main(case["argv"], case["env"])
            v = verdict(case, code, err, before)
            counts[v] += 1
            last = next((ln for ln in reversed(err.splitlines()) if ln.strip()), "")
            rows.append((case["name"], code, v, round(time.perf_counter() - c0, 1), last[:150]))
        if not args.no_signals:
            for name, v in signal_cases(work, args.root):
                counts[v] += 1
                rows.append((name, "-", v, "-", ""))
        for name, code, v, secs, last in rows:
            print(f"{v:14s} exit {code!s:3s} {secs!s:>5s} s  {name}: {last}")
        print(f"\n{sum(counts.values())} cases in {time.perf_counter() - t0:.0f} s: "
              + ", ".join(f"{k} {n}" for k, n in counts.most_common()))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
