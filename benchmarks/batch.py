"""Benchmark of ``auscultador batch`` (issue 14) against its targets: study wall time vs the same cases one after
another in one process, resume time, scheduling overhead per case; with a breakdown of where the time goes.

Usage::

    python benchmarks/batch.py [--cases 12] [--t-end 20 [60 ...]] [--workers 2] [--commands] [--json PATH]

For each ``--t-end``:

1. A study of ``--cases`` runs of ``t_end`` s with noisy sensors on the shipped default track (noise seeds 1..N/2
   at two noise scales; the noise does not change the model, so each worker builds one), steps build-track,
   simulate, sensors.
2. Sequential: every case through :func:`auscultador.study.run.run_case` in this process, one after another,
   starting from empty per-process caches: the first case builds the model (and the track), the others reuse
   them, as a user's loop over the cases would. One warm-up case before puts the compiled code in the disk
   cache, so that neither side pays the C compiler.
3. Batch: ``Study.run(workers=W)``, the path of ``auscultador batch`` (a new LocalCluster, its start included),
   with this process's caches emptied first (forked workers would otherwise inherit them: the command's
   process has none).
4. The breakdown of both (wall and CPU), and the ratio an idle machine would give, estimated from CPU times:
   the machine's 2 cores are shared, so the measured walls include waits for a core (see the load average).

Then resume (every case complete: in Python, and as the command), and the scheduling overhead per case (a study
of 40 trivial cases, build-track only on the straight track). ``--commands`` also times the comparison as two
fresh commands (a Python loop over ``run_case`` vs ``auscultador batch``, interpreter start and imports included).

Targets: batch <= 0.6 x sequential (two workers, 20 s runs), resume < 2 s, overhead <= 0.2 s per case.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STUDY = """\
name = "bench_batch"
[base]
track = "default"
t_end = {t_end}
dt = 0.01
steps = ["build-track", "simulate", "sensors"]
[sweep]
mode = "product"
"noise.scale" = [1.0, 0.5]
"noise.seed" = {seeds}
"""

TRIVIAL = """\
name = "bench_overhead"
[base]
track = "straight"
steps = ["build-track"]
[sweep]
"noise.seed" = {seeds}
"""

LOOP = """\
import sys, time
t0 = time.perf_counter()
import auscultador as au
from auscultador.study.run import run_case
for c in au.Study.from_toml(sys.argv[1]).cases():
    r = run_case(c, sys.argv[2])
    assert r["status"] == "done", r["error"]
"""

#: Per-case steps timed by run_case (s); the rest of a case's wall is files and bookkeeping.
STEP_KEYS = ("build_s", "model_s", "simulate_s", "sensors_s")


def _cpu() -> tuple[float, float]:
    """CPU time (user + system, s) of this process, and of its children that have ended."""
    me, ch = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, ch.ru_utime + ch.ru_stime


def _split(rows) -> dict:
    """Sums over cases of the step times, the first model builds apart, and the rest of each case's wall."""
    first = sum(r["model_s"] for r in rows if not r["model_reused"])
    out = {"first_model_build_s": first, "model_lookup_s": sum(r["model_s"] for r in rows) - first}
    for k in ("build_s", "simulate_s", "sensors_s"):
        out[k] = sum(r.get(k) or 0.0 for r in rows)
    out["files_and_rest_s"] = sum(r["wall_s"] - sum(r.get(k) or 0.0 for k in STEP_KEYS) for r in rows)
    out["cases_wall_s"] = sum(r["wall_s"] for r in rows)
    out["cases_cpu_s"] = sum(r["cpu_s"] for r in rows)
    return out


def _fmt(d: dict) -> str:
    return ", ".join(f"{k.removesuffix('_s')} {v:.2f}" for k, v in d.items())


def one_length(t_end: float, n: int, workers: int, work: Path, commands: bool) -> dict:
    import auscultador as au
    from auscultador.study import execute
    from auscultador.study.run import clear_model_cache, run_case

    work.mkdir(parents=True)
    study_path = work / "study.toml"
    study_path.write_text(STUDY.format(t_end=t_end, seeds=list(range(1, n // 2 + 1))))
    study = au.Study.from_toml(study_path)
    cases = study.cases()
    out = {"t_end": t_end, "cases": len(cases), "workers": workers, "loadavg_start": os.getloadavg()}
    print(f"\n== {len(cases)} cases of {t_end:g} s, {workers} workers; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores", flush=True)

    run_case(cases[0], str(work / "warmup"))                # the compiled code into the disk cache

    # -- sequential: one process, caches as a user's loop has them (built by the first case, then reused)
    clear_model_cache()
    c0, t0 = _cpu(), time.perf_counter()
    seq = [run_case(c, str(work / "sequential")) for c in cases]
    out["sequential_s"] = time.perf_counter() - t0
    out["sequential_cpu_s"] = _cpu()[0] - c0[0]
    assert all(r["status"] == "done" for r in seq), [r["error"] for r in seq]
    out["sequential"] = _split(seq)
    print(f"sequential: {out['sequential_s']:.2f} s wall, {out['sequential_cpu_s']:.2f} s CPU; per step (sum over "
          f"cases): {_fmt(out['sequential'])}", flush=True)

    # -- batch: the `auscultador batch` path, timed by phase
    clear_model_cache()
    marks: dict = {}
    cpu: dict = {}
    start_client, close = execute.start_client, execute._close

    def timed_start(*a, **k):
        marks["prep"], cpu["prep"] = time.perf_counter(), _cpu()[0]
        r = start_client(*a, **k)
        marks["cluster"], cpu["cluster"] = time.perf_counter(), _cpu()[0]
        return r

    def timed_close(*a, **k):
        marks["collected"], cpu["collected"] = time.perf_counter(), _cpu()[0]
        close(*a, **k)
        marks["closed"], cpu["closed"] = time.perf_counter(), _cpu()[0]

    execute.start_client, execute._close = timed_start, timed_close
    try:
        c0, t0 = _cpu(), time.perf_counter()
        df = study.run(out=work / "batch", workers=workers, progress=False)
        out["batch_s"] = time.perf_counter() - t0
        c1 = _cpu()
    finally:
        execute.start_client, execute._close = start_client, close
    assert (df["status"] == "done").all(), list(df["error"])
    rows = df.to_dict("records")
    out["batch_parent_cpu_s"], out["batch_workers_cpu_s"] = c1[0] - c0[0], c1[1] - c0[1]
    out["batch"] = _split(rows)
    per_worker = df.groupby("worker")
    busy = per_worker["wall_s"].sum()
    out["model_builds_batch"] = int((~df["model_reused"].astype(bool)).sum())
    phases = {"prepare (resolve, markers)": marks["prep"] - t0, "cluster start": marks["cluster"] - marks["prep"],
              "cases (first submit to last row)": marks["collected"] - marks["cluster"],
              "close": marks["closed"] - marks["collected"], "summary, return": t0 + out["batch_s"] - marks["closed"]}
    out["batch_phases_s"] = phases
    out["batch_phases_parent_cpu_s"] = pcpu = {
        "prepare": cpu["prep"] - c0[0], "cluster start": cpu["cluster"] - cpu["prep"],
        "cases": cpu["collected"] - cpu["cluster"], "close": cpu["closed"] - cpu["collected"],
        "summary, return": c1[0] - cpu["closed"]}
    cases_phase = phases["cases (first submit to last row)"]
    # what the cases phase adds to the busiest worker's own case walls: submission, worker warm-up, imbalance
    out["batch_gap_s"] = cases_phase - float(busy.max())
    out["overhead_per_case_study_s"] = (cases_phase * workers - float(busy.sum())) / len(cases)
    out["ratio"] = out["batch_s"] / out["sequential_s"]
    print(f"batch: {out['batch_s']:.2f} s wall = {out['ratio']:.2f} x sequential (target <= 0.6); CPU: parent "
          f"{out['batch_parent_cpu_s']:.2f} s, workers {out['batch_workers_cpu_s']:.2f} s (their start included); "
          f"models built {out['model_builds_batch']}", flush=True)
    print("  phases: " + ", ".join(f"{k} {v:.2f} s" for k, v in phases.items()))
    print("  parent CPU by phase: " + ", ".join(f"{k} {v:.2f} s" for k, v in pcpu.items()))
    print(f"  busiest worker's cases {busy.max():.2f} s of wall ({per_worker.size().to_dict()} cases each); the "
          f"cases phase adds {out['batch_gap_s']:.2f} s to it; overhead per case "
          f"{out['overhead_per_case_study_s'] * 1e3:.0f} ms")
    print(f"  per step (sum over cases): {_fmt(out['batch'])}")
    same = all((work / "batch" / "cases" / c["id"] / "run.csv").read_bytes()
               == (work / "sequential" / "cases" / c["id"] / "run.csv").read_bytes() for c in cases)
    out["batch_equals_sequential"] = same
    print(f"  run.csv of batch == sequential for every case: {same}")

    # -- what an idle machine would give: the workers' case walls replaced by their CPU times (a case is one
    # thread: on an idle core its wall is its CPU time), the phases around them kept as measured (upper bounds)
    # the cases spread evenly over the workers (on a loaded machine one worker may take more than its share)
    cpu_busy = out["batch"]["cases_cpu_s"] / workers
    seq_idle = out["sequential_cpu_s"]
    fixed = max(cases_phase - float(busy.max()), 0.0) + sum(v for k, v in phases.items() if not k.startswith("cases"))
    batch_idle = fixed + cpu_busy
    mean_case = out["sequential"]["cases_cpu_s"] / len(cases)
    out["idle_estimate"] = {"sequential_s": seq_idle, "batch_s": batch_idle, "ratio": batch_idle / seq_idle,
                            "fixed_s": fixed, "mean_case_cpu_s": mean_case,
                            "batch_cases_cpu_s": out["batch"]["cases_cpu_s"]}
    print(f"idle-machine estimate (CPU times): sequential {seq_idle:.2f} s, batch at most {batch_idle:.2f} s -> "
          f"ratio {batch_idle / seq_idle:.2f}; the batch's fixed cost {fixed:.2f} s (phases around the cases, and "
          f"the cases phase beyond its busiest worker) + its cases' CPU {out['batch']['cases_cpu_s']:.2f} s / "
          f"{workers} workers; mean case {mean_case:.2f} s CPU")

    # -- resume: every case complete
    t0 = time.perf_counter()
    study.run(out=work / "batch", workers=workers)
    out["resume_api_s"] = time.perf_counter() - t0
    c0, t0 = _cpu(), time.perf_counter()
    subprocess.run([sys.executable, "-m", "auscultador", "batch", str(study_path), "--out", str(work / "batch"),
                    "--quiet"], check=True, capture_output=True)
    out["resume_cli_s"], out["resume_cli_cpu_s"] = time.perf_counter() - t0, _cpu()[1] - c0[1]
    print(f"resume (all complete): {out['resume_api_s']:.2f} s in Python; as the command {out['resume_cli_s']:.2f} s "
          f"wall, {out['resume_cli_cpu_s']:.2f} s CPU (interpreter start and imports included; target < 2 s)",
          flush=True)

    if commands:
        # -- the same comparison as two fresh commands: interpreter start and imports on both sides
        c0, t0 = _cpu(), time.perf_counter()
        subprocess.run([sys.executable, "-c", LOOP, str(study_path), str(work / "loop")], check=True)
        out["command_sequential_s"], out["command_sequential_cpu_s"] = time.perf_counter() - t0, _cpu()[1] - c0[1]
        c0, t0 = _cpu(), time.perf_counter()
        subprocess.run([sys.executable, "-m", "auscultador", "batch", str(study_path), "--out", str(work / "cmd"),
                        "--workers", str(workers), "--quiet"], check=True, capture_output=True)
        out["command_batch_s"], out["command_batch_cpu_s"] = time.perf_counter() - t0, _cpu()[1] - c0[1]
        out["command_ratio"] = out["command_batch_s"] / out["command_sequential_s"]
        print(f"as commands: loop {out['command_sequential_s']:.2f} s ({out['command_sequential_cpu_s']:.2f} s CPU), "
              f"batch {out['command_batch_s']:.2f} s ({out['command_batch_cpu_s']:.2f} s CPU) -> ratio "
              f"{out['command_ratio']:.2f}", flush=True)
    out["loadavg_end"] = os.getloadavg()
    return out


def overhead(workers: int, work: Path) -> dict:
    """Scheduling overhead per case: 40 trivial cases on a started cluster."""
    import auscultador as au
    from auscultador.study.execute import start_client

    n = 40
    triv_path = work / "trivial.toml"
    triv_path.write_text(TRIVIAL.format(seeds=list(range(n))))
    t0 = time.perf_counter()
    client, cluster = start_client(workers=workers)
    client.run(lambda: __import__("auscultador.study.run"))     # imports on the workers: not per-case overhead
    start = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        tdf = au.Study.from_toml(triv_path).run(client=client, out=work / "trivial")
        wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    mean_case = float(tdf["wall_s"].mean())
    per_case = wall * workers / n - mean_case
    print(f"\noverhead: {n} trivial cases in {wall:.2f} s on {workers} workers (cluster start {start:.2f} s "
          f"apart), mean case {mean_case * 1e3:.0f} ms -> {per_case * 1e3:.0f} ms per case (target <= 200 ms)")
    return {"cluster_start_s": start, "trivial_wall_s": wall, "trivial_mean_case_s": mean_case,
            "overhead_per_case_s": per_case}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=12, help="cases (even; default 12)")
    ap.add_argument("--t-end", type=float, nargs="+", default=[20.0], help="run lengths, s (default 20)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--commands", action="store_true", help="also time both sides as fresh commands")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    from auscultador.study import execute

    # (getattr: the benchmark also measures the code before the LocalCluster forked its workers)
    start_method = getattr(execute, "start_method", lambda: "spawn")
    work = Path(tempfile.mkdtemp(prefix="bbatch_"))
    res = {"nproc": os.cpu_count(), "start_method": start_method(),
           "lengths": [one_length(t, args.cases, args.workers, work / f"t{t:g}", args.commands)
                       for t in args.t_end]}
    res.update(overhead(args.workers, work))
    if len(res["lengths"]) > 1:
        print("\nratio vs run length: " + "; ".join(
            f"{r['t_end']:g} s runs: measured {r['ratio']:.2f}, idle estimate {r['idle_estimate']['ratio']:.2f}"
            for r in res["lengths"]))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
