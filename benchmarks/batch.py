"""Benchmark of ``auscultador batch`` (issue 14) against its targets: study wall time vs the same cases one after
another in one process, resume time, scheduling overhead per case.

Usage::

    python benchmarks/batch.py [--cases 12] [--t-end 20] [--workers 2] [--json PATH]

1. A study of ``--cases`` runs of ``--t-end`` s with noisy sensors on the shipped default track (noise seeds
   1..N at two noise scales, so each worker holds two vehicles), steps build-track, simulate, sensors.
2. Sequential: every case through :func:`auscultador.study.run.run_case` in this process, one after another
   (the same per-process model cache a worker has), after one warm-up case so that neither side pays the C
   compilation (both read the disk cache).
3. Batch: ``Study.run(workers=W)`` on a new LocalCluster (cluster start included), then again (resume: every case
   complete; the time of ``auscultador batch`` as a command too).
4. Overhead: a study of 40 trivial cases (build-track only, on the straight track): (batch wall - cluster
   start) x workers / cases - mean case wall.

Targets: batch <= 0.6 x sequential (two workers), resume < 2 s, overhead <= 0.2 s per case.
"""

from __future__ import annotations

import argparse
import json
import os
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=12, help="cases (even; default 12)")
    ap.add_argument("--t-end", type=float, default=20.0, help="run length, s (default 20)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    import auscultador as au
    from auscultador.study.run import run_case

    work = Path(tempfile.mkdtemp(prefix="bbatch_"))
    study_path = work / "study.toml"
    study_path.write_text(STUDY.format(t_end=args.t_end, seeds=list(range(1, args.cases // 2 + 1))))
    study = au.Study.from_toml(study_path)
    cases = study.cases()
    out = {"cases": len(cases), "t_end": args.t_end, "workers": args.workers, "nproc": os.cpu_count(),
           "loadavg_start": os.getloadavg()}

    run_case(cases[0], str(work / "warmup"))                # the compiled code into the disk cache
    from auscultador.study.run import clear_model_cache

    clear_model_cache()               # the sequential side builds its models like a fresh worker does
    t0 = time.perf_counter()
    seq_rows = [run_case(c, str(work / "sequential")) for c in cases]
    out["sequential_s"] = time.perf_counter() - t0
    out["sequential_cpu_s"] = sum(r["cpu_s"] for r in seq_rows)
    assert all(r["status"] == "done" for r in seq_rows), [r["error"] for r in seq_rows]
    print(f"sequential: {len(cases)} cases in {out['sequential_s']:.1f} s "
          f"(mean case {out['sequential_s'] / len(cases):.2f} s, CPU {out['sequential_cpu_s']:.1f} s)", flush=True)

    t0 = time.perf_counter()
    df = study.run(out=work / "batch", workers=args.workers, progress=True)
    out["batch_s"] = time.perf_counter() - t0
    assert (df["status"] == "done").all(), list(df["error"])
    out["ratio"] = out["batch_s"] / out["sequential_s"]
    out["batch_cpu_s"] = float(df["cpu_s"].sum())
    out["model_builds_batch"] = int((~df["model_reused"].astype(bool)).sum())
    print(f"batch ({args.workers} workers, cluster start included): {out['batch_s']:.1f} s = "
          f"{out['ratio']:.2f} x sequential (target <= 0.6); cases' CPU {out['batch_cpu_s']:.1f} s; models built "
          f"{out['model_builds_batch']}; load average {os.getloadavg()[0]:.1f}", flush=True)
    same = all((work / "batch" / "cases" / c["id"] / "run.csv").read_bytes()
               == (work / "sequential" / "cases" / c["id"] / "run.csv").read_bytes() for c in cases)
    out["batch_equals_sequential"] = same
    print(f"run.csv of batch == sequential for every case: {same}")

    t0 = time.perf_counter()
    study.run(out=work / "batch", workers=args.workers)
    out["resume_api_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "auscultador", "batch", str(study_path), "--out", str(work / "batch"),
                    "--quiet"], check=True, capture_output=True)
    out["resume_cli_s"] = time.perf_counter() - t0
    print(f"resume (all complete): {out['resume_api_s']:.2f} s in Python, {out['resume_cli_s']:.2f} s as the "
          "command (interpreter start and imports included; target < 2 s)", flush=True)

    n = 40
    triv_path = work / "trivial.toml"
    triv_path.write_text(TRIVIAL.format(seeds=list(range(n))))
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0")
    client = Client(cluster)
    client.run(lambda: __import__("auscultador.study.run"))     # imports on the workers: not per-case overhead
    out["cluster_start_s"] = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        tdf = au.Study.from_toml(triv_path).run(client=client, out=work / "trivial")
        wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    mean_case = float(tdf["wall_s"].mean())
    out["overhead_per_case_s"] = wall * args.workers / n - mean_case
    out["trivial_wall_s"], out["trivial_mean_case_s"] = wall, mean_case
    print(f"overhead: {n} trivial cases in {wall:.2f} s on {args.workers} workers (cluster start "
          f"{out['cluster_start_s']:.1f} s apart), mean case {mean_case * 1e3:.0f} ms -> "
          f"{out['overhead_per_case_s'] * 1e3:.0f} ms per case (target <= 200 ms)")
    out["loadavg_end"] = os.getloadavg()
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
