"""What a standstill costs the identification, per minute of rest (issue 20: ≤ 1 s per minute).

Usage::

    python benchmarks/standstill.py [--length 50] [--rest 300] [--where mid|start] [--reps 4] [--speed 0.7]
                                    [--seed 21] [--json PATH] [--keep]

:mod:`benchmarks.scale` measures it as the difference of two runs of the same length, one with a stop: on a 200 m
or 2 km run a 2-minute stop is a few seconds against a run's own scatter of ±5 s on this shared machine, so its
figure is mostly noise. Here the standstill is long against the run (default 300 s on 50 m at 0.7 m/s: 30 000
samples at rest against 7 000 moving) and the two runs alternate ``--reps`` times, each ``au.identify`` in a fresh
interpreter (``python benchmarks/standstill.py --child FOLDER``: model build and identification, as the command
would), so that the machine's drift falls on both alike. The runs are :func:`benchmarks.scale.build_run`'s (the
repository's track builder and simulator, the vehicle off its file by up to ±5 %, the file's sensor noise).

Printed: each pair's walls, the median of the differences over the minutes of rest (s/min, PASS/MISS against
:data:`TARGET`), and the stages' medians (``stats["timing"]``) with their differences.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.cases import CaseSpec  # noqa: E402

#: s per minute of rest (issue 20).
TARGET = 1.0
STAGES = ("nominal", "linearize", "assemble", "solve", "uncertainty")


def child(folder: Path) -> int:
    """Identify the run in ``folder``; print one JSON line (wall, stages)."""
    import auscultador as au

    meta = json.loads((folder / "run.json").read_text())
    t0 = time.perf_counter()
    est = au.identify(folder / "measurements.csv", folder / "design", meta["start"],
                      options=au.IdentificationOptions(verbose=False))
    wall = time.perf_counter() - t0
    print(json.dumps({"wall": wall, "timing": est.stats["timing"], "rest": est.stats.get("rest", {}),
                      "converged": bool(est.stats.get("converged"))}))
    return 0


def _identify(folder: Path) -> dict:
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(folder)],
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"identify on {folder} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--length", type=float, default=50.0, help="track length, m")
    ap.add_argument("--rest", type=float, default=300.0, help="the standstill, s")
    ap.add_argument("--where", choices=("mid", "start"), default="mid")
    ap.add_argument("--reps", type=int, default=4)
    ap.add_argument("--speed", type=float, default=0.7)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--keep", action="store_true", help="keep the runs' folders (printed)")
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return child(a.child)
    from benchmarks.scale import build_run

    spec = CaseSpec(speed=a.speed, seed=a.seed, length=a.length)
    root = Path(tempfile.mkdtemp(prefix="standstill-"))
    folders = {}
    for name, rest in (("none", 0.0), ("rest", a.rest)):
        folder = root / name
        facts = build_run(spec, {"start": 0.0, "mid": 0.0, a.where: rest}, folder)
        (folder / "run.json").write_text(json.dumps({"start": spec.start}))
        folders[name] = folder
        print(f"[{name}] {facts['samples']} samples, {facts['driven']:.1f} m driven", flush=True)
    runs = {"none": [], "rest": []}
    try:
        for k in range(a.reps):
            for name in ("none", "rest"):
                runs[name].append(_identify(folders[name]))
            w0, w1 = runs["none"][-1]["wall"], runs["rest"][-1]["wall"]
            print(f"pair {k + 1}: {w0:.2f} s, with {a.rest:g} s at rest {w1:.2f} s: "
                  f"{(w1 - w0) / (a.rest / 60):+.2f} s/min", flush=True)
    finally:
        if a.keep:
            print(f"runs kept in {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)
    minutes = a.rest / 60.0
    diff = np.array([r["wall"] - n["wall"] for n, r in zip(runs["none"], runs["rest"], strict=True)]) / minutes
    per_min = float(np.median(diff))
    verdict = "PASS" if per_min <= TARGET else "MISS"
    print(f"\n{a.rest:g} s at rest ({a.where}) on {a.length:g} m at {a.speed:g} m/s, {a.reps} pairs: "
          f"{per_min:.2f} s per minute of rest (median; pairs {np.round(diff, 2).tolist()}), "
          f"target ≤ {TARGET:g}: {verdict}")
    print("\n| stage (median, s) | no stop | with the stop | per minute of rest |\n|---|---|---|---|")
    stages = {}
    for st in ("wall", *STAGES):
        def med(rs, st=st):
            return float(np.median([r["wall"] if st == "wall" else r["timing"].get(st, 0.0) for r in rs]))
        m0, m1 = med(runs["none"]), med(runs["rest"])
        stages[st] = {"none": m0, "rest": m1, "per_minute": (m1 - m0) / minutes}
        print(f"| {st} | {m0:.2f} | {m1:.2f} | {(m1 - m0) / minutes:+.2f} |")
    print(f"\nrest groups: {runs['rest'][-1]['rest']}")
    if a.json:
        a.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(a).items()}, "runs": runs,
                                      "s_per_rest_minute": per_min, "pairs": diff.tolist(), "stages": stages,
                                      "verdict": verdict}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
