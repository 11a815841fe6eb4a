"""Benchmark of scale for the identification: wall time per metre driven and peak memory (issue 20, item 6).

Usage::

    python benchmarks/scale.py [--quick] [--lengths 50,200,...] [--stops none,start20,...] [--speed 0.7]
                               [--max-rss-gb 20] [--timeout 3600] [--json PATH] [--keep] [--seed 21]

Runs (built like :mod:`benchmarks.cases`, with the repository's track builder): a track of ``length`` m at 1:10
with the benchmark's S-bend then a straight, ERRI B176 high × 2 irregularities over 0.1–20 m, a calibration metre
ahead of the start mark, a 1 mm vertical dip and a 0.8 mm lateral kink; data from a vehicle off the nominal by up
to ±5 % with the vehicle file's sensor noise and constant biases (``au.simulate``, :mod:`auscultador.sensors`). The
velocity profile (``[[velocity.phases]]`` of the track definition) starts at rest at the mark, and

- ``none``: ramps to ``--speed`` in 2 s and holds it to 1 m before the track's end;
- ``startN``: first stands still N s at the mark (a hold at speed 0), then as ``none``;
- ``midN``: as ``none``, but halfway along the distance driven ramps down to 0 in 2 s, stands N s, ramps up again;
- ``startN+midM``: both.

Each ``au.identify`` (nominal vehicle, default options, the nine channels, the design ``trackInput.txt`` and the
start) runs in a fresh Python process (``python benchmarks/scale.py --child FOLDER``), which reads its own peak
resident set (``VmHWM`` of /proc/self/status, after the call) so that each run's peak is its own: interpreter,
imports, model build and identification, as the command would. The parent watches the child's resident set and
kills it above ``--max-rss-gb`` (or after ``--timeout`` s). Before a run, its peak is predicted from what ran: a
least-squares line of peak RSS against length over the runs of the same stop pattern (with one run: proportional
to length); a configuration predicted above ``--max-rss-gb``, or longer than one of its pattern already killed for
memory, is skipped and the table says so.

Columns: length (track, m), stop pattern, samples, metres driven, wall s (the ``identify`` call), s per metre
driven, s per minute of rest beyond the no-stop run of the same length (when that ran), peak RSS GB, the banded
system's bandwidth or the frontal solver's largest front (``stats["iterations"][-1]["bandwidth"]``), converged.
PASS/MISS against issue 20's targets:
peak RSS ≤ 2 GB up to 2 km with standstills up to 2 minutes, ≤ 0.25 s per metre driven at 0.7 m/s, a standstill
costs ≤ 1 s per minute of rest. ``--json`` dumps everything (and the machine). ``--quick``: 50 m, ``none`` and
``start20``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.cases import CHANNELS, CaseSpec, track_toml  # noqa: E402

DEFAULT_LENGTHS = (50.0, 200.0, 500.0, 1000.0, 2000.0)
DEFAULT_STOPS = ("none", "start20", "start120", "mid20", "mid120")
QUICK_LENGTHS, QUICK_STOPS = (50.0,), ("none", "start20")
TARGETS = {"peak_rss_gb": 2.0, "s_per_metre": 0.25, "s_per_rest_minute": 1.0}
#: Targets hold up to this length (m) and standstill (s); beyond, a figure is shown without a verdict.
TARGET_SCOPE = {"length": 2000.0, "stop": 120.0}
RAMP_TIME = 2.0
END_MARGIN = 1.0
_STOP = re.compile(r"^(start|mid)(\d+(?:\.\d+)?)$")


# ---- the runs --------------------------------------------------------------------------------------------------
def parse_stops(pattern: str) -> dict[str, float]:
    """``"none"``, ``"start20"``, ``"mid120"``, ``"start20+mid120"`` → ``{"start": s, "mid": s}``."""
    out = {"start": 0.0, "mid": 0.0}
    if pattern == "none":
        return out
    for part in pattern.split("+"):
        m = _STOP.match(part)
        if not m:
            raise ValueError(f"stop pattern {pattern!r}: {part!r} is not none, startN or midN (N in s)")
        out[m.group(1)] = float(m.group(2))
    return out


def velocity_toml(spec: CaseSpec, stops: dict[str, float]) -> str:
    """The ``[velocity]`` section: from rest at ``spec.start``, standstills at the start and/or halfway."""
    v, T = spec.speed, RAMP_TIME
    driven = spec.length - END_MARGIN - spec.start
    ramp = 0.5 * v * T                      # distance of a smoothstep ramp between 0 and v
    phases = []
    if stops["start"] > 0:
        phases.append(("hold", None, stops["start"]))
    phases.append(("ramp", v, T))
    if stops["mid"] > 0:
        first = 0.5 * driven - 2 * ramp      # cruise before the mid stop, so that the train halts at driven/2
        second = 0.5 * driven - ramp
        if first <= 0:
            raise ValueError(f"track of {spec.length:g} m too short for a stop in the middle at {v:g} m/s")
        phases += [("hold", None, first / v), ("ramp", 0.0, T), ("hold", None, stops["mid"]),
                   ("ramp", v, T), ("hold", None, second / v)]
    else:
        phases.append(("hold", None, (driven - ramp) / v))
    lines = ["[velocity]", f"start = {spec.start:g}", "dt = 0.01", ""]
    for kind, to, duration in phases:
        lines += ["[[velocity.phases]]", f'type = "{kind}"']
        if to is not None:
            lines.append(f"to = {to:g}")
        lines += [f"duration = {duration:.9g}", ""]
    return "\n".join(lines)


def build_run(spec: CaseSpec, stops: dict[str, float], folder: Path) -> dict:
    """Build, simulate and measure one run into ``folder`` (``design/``, ``measurements.csv``); returns its facts.

    The track is :func:`benchmarks.cases.track_toml`'s with its ``[velocity]`` section replaced; the rest follows
    :func:`benchmarks.cases.build_case` (defects, mismatched vehicle, noise, biases).
    """
    import auscultador as au
    from auscultador.io.track_files import TRACK_INPUT, TRACK_IRR, atomic_write_text, read_track_irr, write_table
    from auscultador.sensors import add_sensor_columns, write_measurements
    from auscultador.trackbuilder import build_track
    from auscultador.vehicle.parameters import load_vehicle

    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    text = track_toml(spec)
    text = text[:text.index("[velocity]")] + velocity_toml(spec, stops)
    toml = folder / "track.toml"
    atomic_write_text(toml, text)
    track_dir = build_track(toml, folder / "track")
    irr = read_track_irr(track_dir / TRACK_IRR)
    for d in spec.defect_list():
        irr[:, 1 + CHANNELS.index(d.channel)] += d.profile(irr[:, 0])
    write_table(track_dir / TRACK_IRR, irr)
    build_time = time.perf_counter() - t0

    nominal = load_vehicle()
    factors = spec.mismatch_factors() if spec.mismatch else {}
    vehicle = nominal.scaled(**factors) if factors else nominal
    t0 = time.perf_counter()
    model = au.VehicleModel(vehicle, au.load_track(track_dir))
    result = au.simulate(model)
    simulate_time = time.perf_counter() - t0
    add_sensor_columns(model, result, noise=spec.noise, seed=spec.seed)
    for name, b in (spec.bias_values() if spec.biases else {}).items():
        result.extra[name] = result.extra[name] + b
    write_measurements(result, folder / "measurements.csv")
    design = folder / "design"
    design.mkdir(exist_ok=True)
    shutil.copy2(track_dir / TRACK_INPUT, design / TRACK_INPUT)
    s_g2 = result.s[:, 5]
    return {"samples": len(result), "t_end": float(result.t[-1]), "driven": float(s_g2[-1] - s_g2[0]),
            "rest_s": stops["start"] + stops["mid"], "build_time": build_time, "simulate_time": simulate_time}


# ---- the child: one identify, its own peak RSS -----------------------------------------------------------------
def vm_hwm_bytes() -> int:
    """This process's peak resident set (VmHWM), bytes; ru_maxrss where /proc is missing."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child(folder: Path) -> int:
    """Identify the run in ``folder`` and write ``identify.json`` (wall, peak RSS, stats)."""
    import logging

    import auscultador as au

    # the iterations' lines in identify.log: what a run that did not converge did
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    meta = json.loads((folder / "run.json").read_text())
    # the resident set once a second, with the log's time stamps: which stage sets the peak
    timeline: list[tuple[float, int]] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(1.0):
            timeline.append((round(time.time(), 1), _rss(os.getpid())))

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    t0 = time.perf_counter()
    options = au.IdentificationOptions(**meta.get("options", {}))
    est = au.identify(folder / "measurements.csv", folder / "design", meta["start"], options=options)
    wall = time.perf_counter() - t0
    stop.set()
    its = est.stats.get("iterations") or [{}]
    out = {"wall": wall, "peak_rss": vm_hwm_bytes(), "converged": bool(est.stats.get("converged")),
           "bandwidth": its[-1].get("bandwidth"), "unknowns": its[-1].get("unknowns"), "iterations": len(its),
           "surveyed": float(est.s[-1] - est.s[0]), "stopped": est.stats.get("stopped"),
           "timing": est.stats.get("timing"), "iteration_log": its,
           "encoder": est.stats.get("encoder"), "delay": est.stats.get("delay"), "rss_timeline": timeline}
    tmp = folder / "identify.json.tmp"
    tmp.write_text(json.dumps(out, default=float))
    os.replace(tmp, folder / "identify.json")
    return 0


def _rss(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def run_child(folder: Path, max_rss: float, timeout: float) -> dict:
    """Run :func:`child` in a fresh interpreter, killing it above ``max_rss`` bytes or after ``timeout`` s."""
    log = open(folder / "identify.log", "w")
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--child", str(folder)],
                            stdout=log, stderr=subprocess.STDOUT)
    peak, why = 0, None
    while proc.poll() is None:
        peak = max(peak, _rss(proc.pid))
        if peak > max_rss:
            why = f"killed: resident set above {max_rss / 1e9:g} GB"
        elif time.perf_counter() - t0 > timeout:
            why = f"killed: timeout {timeout:g} s"
        if why:
            proc.kill()
            proc.wait()
            break
        time.sleep(0.2)
    log.close()
    elapsed = time.perf_counter() - t0
    res = folder / "identify.json"
    if why is None and proc.returncode == 0 and res.exists():
        out = json.loads(res.read_text())
        out.update(status="ok", process_wall=elapsed)
        return out
    tail = (folder / "identify.log").read_text().strip().splitlines()[-1:] if why is None else []
    return {"status": why or f"failed (exit {proc.returncode}): {tail[0] if tail else ''}"[:120],
            "process_wall": elapsed, "peak_rss": peak or None, "killed_for_memory": bool(why and "resident" in why)}


# ---- the sweep -------------------------------------------------------------------------------------------------
def predict_rss(done: list[dict], pattern: str, length: float) -> float | None:
    """Peak RSS (bytes) of ``length`` from a line fitted to the completed runs of ``pattern``."""
    pts = [(r["length"], r["peak_rss"]) for r in done if r["stops"] == pattern and r.get("status") == "ok"]
    if not pts:
        return None
    x, y = np.array(pts, dtype=float).T
    if len(set(x)) < 2:
        return float(y.mean() * length / x.mean())
    b, a = np.polyfit(x, y, 1)
    return float(a + b * length)


def judge(rec: dict, none_wall: dict) -> None:
    """Add the derived figures and the PASS/MISS of each target to a completed run."""
    rec["s_per_metre"] = rec["wall"] / max(rec["driven"], 1e-9)
    ref = none_wall.get(rec["length"])
    rec["s_per_rest_minute"] = ((rec["wall"] - ref) / (rec["rest_s"] / 60.0)
                                if rec["rest_s"] > 0 and ref is not None else None)
    stops = parse_stops(rec["stops"])
    scope = rec["length"] <= TARGET_SCOPE["length"] and max(stops.values()) <= TARGET_SCOPE["stop"]
    checks = {}
    if scope:
        checks["peak_rss_gb"] = rec["peak_rss"] / 1e9 <= TARGETS["peak_rss_gb"]
        if abs(rec["speed"] - 0.7) < 1e-9:
            checks["s_per_metre"] = rec["s_per_metre"] <= TARGETS["s_per_metre"]
        if rec["s_per_rest_minute"] is not None:
            checks["s_per_rest_minute"] = rec["s_per_rest_minute"] <= TARGETS["s_per_rest_minute"]
    rec["targets"] = checks


def _f(v, fmt: str, width: int) -> str:
    return f"{v:{width}{fmt}}" if v is not None else f"{'-':>{width}s}"


def print_table(records: list[dict]) -> None:
    print(f"\n{'length m':>8s} {'stops':16s} {'samples':>8s} {'driven m':>8s} {'wall s':>8s} {'s/m':>6s} "
          f"{'s/min rest':>10s} {'RSS GB':>7s} {'bw':>6s} {'conv':>5s}  verdict")
    for r in records:
        head = f"{r['length']:8g} {r['stops']:16s} {_f(r.get('samples'), 'd', 8)} {_f(r.get('driven'), '.1f', 8)}"
        if r.get("status") != "ok":
            rss = r.get("peak_rss")
            print(f"{head} {'':8s} {'':6s} {'':10s} {_f(rss / 1e9 if rss else None, '.2f', 7)} {'':6s} {'':5s}  "
                  f"{r.get('status')}")
            continue
        verdict = " ".join(f"{k} {'PASS' if ok else 'MISS'}" for k, ok in r["targets"].items()) or "(no target)"
        print(f"{head} {r['wall']:8.1f} {r['s_per_metre']:6.3f} {_f(r['s_per_rest_minute'], '.1f', 10)} "
              f"{r['peak_rss'] / 1e9:7.2f} {_f(r.get('bandwidth'), 'd', 6)} {'yes' if r['converged'] else 'no':>5s}  "
              f"{verdict}")


def summary(records: list[dict]) -> dict:
    """Per target: PASS when every run judged on it passed (and at least one was), with the worst figure."""
    out = {}
    keys = {"peak_rss_gb": lambda r: r["peak_rss"] / 1e9, "s_per_metre": lambda r: r["s_per_metre"],
            "s_per_rest_minute": lambda r: r["s_per_rest_minute"]}
    for k, get in keys.items():
        judged = [r for r in records if r.get("status") == "ok" and k in r["targets"]]
        if judged:
            worst = max(judged, key=get)
            out[k] = {"pass": all(r["targets"][k] for r in judged), "limit": TARGETS[k], "worst": get(worst),
                      "worst_run": f"{worst['length']:g} m {worst['stops']}", "runs": len(judged)}
    not_run = [r for r in records if r.get("status") != "ok"]
    if not_run:
        # a run that did not complete cannot pass the memory target (killed or skipped for its predicted memory)
        out["not_completed"] = [f"{r['length']:g} m {r['stops']}: {r.get('status')}" for r in not_run]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--quick", action="store_true", help="50 m: none and start20")
    p.add_argument("--lengths", help="track lengths, m, comma-separated (default 50,200,500,1000,2000)")
    p.add_argument("--stops", help="stop patterns, comma-separated: none, startN, midN, startN+midM "
                                   "(default none,start20,start120,mid20,mid120)")
    p.add_argument("--speed", type=float, default=0.7, help="cruise speed, m/s (default 0.7)")
    p.add_argument("--seed", type=int, default=21, help="seed of the irregularities, noise, biases, mismatch")
    p.add_argument("--max-rss-gb", type=float, default=20.0, help="skip runs predicted above this and kill "
                                                                   "any that grows past it (default 20)")
    p.add_argument("--timeout", type=float, default=3600.0, help="per-run timeout of identify, s (default 3600)")
    p.add_argument("--json", type=Path, help="dump everything here")
    p.add_argument("--keep", action="store_true", help="keep the run folders (printed)")
    p.add_argument("--identify-options", type=json.loads, default={},
                   help='IdentificationOptions fields as JSON, e.g. \'{"solver": "banded"}\' (the reference solver)')
    args = p.parse_args(argv)
    if args.child is not None:
        return child(args.child)

    from benchmarks.identify import machine_info

    try:
        try:
            lengths = ([float(x) for x in args.lengths.split(",")] if args.lengths
                       else list(QUICK_LENGTHS if args.quick else DEFAULT_LENGTHS))
        except ValueError:
            raise ValueError(f"--lengths {args.lengths!r}: not a comma-separated list of metres") from None
        stops = args.stops.split(",") if args.stops else list(QUICK_STOPS if args.quick else DEFAULT_STOPS)
        for s in stops:
            parse_stops(s)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if any(x < 40.0 for x in lengths):
        print("error: --lengths: a run's track must be at least 40 m long", file=sys.stderr)
        return 2
    info = machine_info()
    max_rss = args.max_rss_gb * 1e9
    work = Path(tempfile.mkdtemp(prefix="scale_bench_"))
    # no-stop runs first (the reference of the rest cost), shorter before longer (the memory prediction)
    order = sorted(((L, st) for st in stops for L in lengths), key=lambda c: (c[1] != "none", c[1], c[0]))
    records: list[dict] = []
    none_wall: dict[float, float] = {}
    t_all = time.perf_counter()
    try:
        for length, pattern in order:
            spec = CaseSpec(speed=args.speed, seed=args.seed, length=length)
            rec = {"length": length, "stops": pattern, "speed": args.speed, "seed": args.seed, "spec": asdict(spec)}
            records.append(rec)
            killed = [r["length"] for r in records[:-1] if r["stops"] == pattern and r.get("killed_for_memory")]
            guess = predict_rss(records[:-1], pattern, length)
            rec["predicted_rss"] = guess
            if killed and length >= min(killed):
                rec["status"] = f"skipped: the {min(killed):g} m run of this pattern went above {args.max_rss_gb:g} GB"
            elif guess is not None and guess > max_rss:
                rec["status"] = f"skipped: predicted {guess / 1e9:.1f} GB > --max-rss-gb {args.max_rss_gb:g}"
            if "status" in rec:
                print(f"[{length:g} m {pattern}] {rec['status']}", flush=True)
                continue
            folder = work / f"L{length:g}_{pattern}"
            try:
                rec.update(build_run(spec, parse_stops(pattern), folder))
            except Exception as exc:  # a run that cannot be built is reported, the sweep goes on
                rec["status"] = f"not built: {type(exc).__name__}: {exc}"[:160]
                print(f"[{length:g} m {pattern}] {rec['status']}", flush=True)
                continue
            (folder / "run.json").write_text(json.dumps({"start": spec.start, "options": args.identify_options}))
            print(f"[{length:g} m {pattern}] {rec['samples']} samples, {rec['driven']:.1f} m driven, built "
                  f"{rec['build_time']:.1f} s, simulated {rec['simulate_time']:.1f} s; identifying"
                  + (f" (predicted {guess / 1e9:.1f} GB)" if guess else "") + " ...", flush=True)
            rec.update(run_child(folder, max_rss, args.timeout))
            if rec["status"] != "ok":
                print(f"[{length:g} m {pattern}] {rec['status']}", flush=True)
                continue
            if pattern == "none":
                none_wall[length] = rec["wall"]
            judge(rec, none_wall)
            print(f"[{length:g} m {pattern}] identify {rec['wall']:.1f} s ({rec['s_per_metre']:.3f} s/m), peak RSS "
                  f"{rec['peak_rss'] / 1e9:.2f} GB, bandwidth (front) {rec['bandwidth']}", flush=True)
    finally:
        try:
            info["loadavg_end"] = os.getloadavg()
        except OSError:
            pass
        info["total_wall"] = time.perf_counter() - t_all
        if args.keep:
            print(f"run folders kept in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print_table(records)
    summ = summary(records)
    print("\nissue 20 targets (runs up to 2 km, standstills up to 2 min):")
    names = {"peak_rss_gb": "peak RSS <= 2 GB", "s_per_metre": "<= 0.25 s per metre driven at 0.7 m/s",
             "s_per_rest_minute": "a standstill costs <= 1 s per minute of rest"}
    for k, label in names.items():
        if k in summ:
            v = summ[k]
            print(f"  {label}: {'PASS' if v['pass'] else 'MISS'} (worst {v['worst']:.3g}, {v['worst_run']}; "
                  f"{v['runs']} runs)")
        else:
            print(f"  {label}: not judged (no run)")
    if "s_per_rest_minute" in summ:
        # a 2-minute stop is a few seconds against the single runs' scatter (±5 s on 200 m, ±10 s on 2 km here)
        print("  (the standstill's figure here is two single runs' difference; benchmarks/standstill.py measures it "
              "from alternating pairs)")
    for line in summ.get("not_completed", []):
        print(f"  not completed: {line}")
    print(f"total {info['total_wall']:.0f} s, load average {info.get('loadavg_start')} -> {info.get('loadavg_end')}")
    if args.json:
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps({"machine": info, "targets": TARGETS, "runs": records, "summary": summ},
                                  indent=1, default=float))
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
