"""Benchmark of ``identify --follow`` (issue 20, item 6): a record written at the real rate, the estimate behind it.

Usage::

    python benchmarks/follow.py [--length 40] [--speed 1.8] [--lag 10] [--every 1] [--stdin] [--rate 1.0]
                                [--json PATH] [--keep DIR] [--identify-args ARGS]

One run is built like :mod:`benchmarks.scale`'s (:func:`benchmarks.scale.build_run`: the benchmark's S-bend, ERRI
B176 high × 2, the defects, a vehicle off the nominal by ±5 %, noise and biases). A writer then hands the record to
``python -m auscultador identify --follow`` at ``--rate`` × the real rate (its own time stamps): appended to a file
row block by row block every 0.1 s of record, or (``--stdin``) piped into its standard input. A watcher reads
``--out`` every 0.2 s while it grows.

Printed: per update (the sidecar's ``stats.follow.updates``) the record time, where the front wheels were, the
last row handed on, how far behind the vehicle that was, the update's wall time; the time from the record's end
to the whole record's answer; peak RSS of the command (``/usr/bin/time``-free: ``resource.getrusage`` of the
child); and every row handed on while the record grew against the final answer: ``|streamed − final| / σ_final``
per irregularity (max, 95th percentile, RMS) and by distance behind the vehicle at the time it was written.
Per update also its kind (``prefix``: the record so far; ``window``: the record's tail from ``--burn-in`` metres
behind the last row written), the window's record time and the margin (record time added since the last update /
the update's wall time; ``--pace``, 2 by default, when the updates' cost does not grow). Targets (issue 20): every
row within 0.1 σ of the final one; keeps up at 1.8 m/s with a 2× margin.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.cases import CaseSpec  # noqa: E402
from benchmarks.scale import build_run  # noqa: E402

NAMES = ("alignment", "cross_level", "gauge", "vertical")


def _write(lines: list[bytes], sink, t: np.ndarray, rate: float, block: float = 0.1) -> float:
    """Write ``lines`` (header first) to ``sink`` (a file path or a pipe) at ``rate`` × real time; returns the
    wall time the last line went out."""
    head, rows = lines[0], lines[1:]
    pipe = not isinstance(sink, Path)
    out = sink if pipe else open(sink, "ab")        # noqa: SIM115
    out.write(head)
    out.flush()
    t0 = time.monotonic()
    k = 0
    while k < len(rows):
        due = t0 + (t[k] - t[0]) / rate
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        j = int(np.searchsorted(t, t[k] + block))
        out.write(b"".join(rows[k:max(j, k + 1)]))
        out.flush()
        k = max(j, k + 1)
    end = time.monotonic()
    out.close()
    return end


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--length", type=float, default=40.0)
    ap.add_argument("--speed", type=float, default=1.8)
    ap.add_argument("--lag", type=float, default=10.0)
    ap.add_argument("--every", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=1.0, help="record time per wall second")
    ap.add_argument("--stdin", action="store_true")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--identify-args", default="", help="more arguments of identify, e.g. '--encoder trust'")
    args = ap.parse_args(argv)
    folder = args.keep or Path(tempfile.mkdtemp(prefix="follow-bench-"))
    spec = CaseSpec(speed=args.speed, seed=args.seed, length=args.length)
    facts = build_run(spec, {"start": 0.0, "mid": 0.0}, folder / "run")
    meas = folder / "run" / "measurements.csv"
    lines = meas.read_bytes().splitlines(keepends=True)
    t = np.loadtxt(meas, delimiter=",", skiprows=1, usecols=0)
    out, sig = folder / "est.csv", folder / "sigma.csv"
    grow = folder / "growing.csv"
    cmd = [sys.executable, "-m", "auscultador", "identify", "--follow", "--measurements",
           "-" if args.stdin else str(grow), "--track", str(folder / "run" / "design"), "--start", str(spec.start),
           "--out", str(out), "--uncertainty", str(sig), "--lag", str(args.lag), "--every", str(args.every),
           "--idle", "3", "--quiet", *args.identify_args.split()]
    if not args.stdin:
        grow.write_bytes(b"")
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE if args.stdin else None, stderr=subprocess.PIPE, text=False)
    seen: list[tuple[float, str]] = []
    seen_sigma: list[str] = []
    done = threading.Event()

    def watch():
        while not done.is_set():
            if out.exists():
                try:
                    seen.append((time.monotonic(), out.read_text()))
                    seen_sigma.append(sig.read_text() if sig.exists() else "")
                except OSError:
                    pass
            time.sleep(0.2)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    end = _write(lines, proc.stdin if args.stdin else grow, t, args.rate)
    _, err = proc.communicate()
    finished = time.monotonic()
    done.set()
    watcher.join()
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20      # kB -> GB
    if proc.returncode != 0:
        print(err.decode(errors="replace"))
        return proc.returncode
    final = np.loadtxt(out, delimiter=",", skiprows=1)
    sigma = np.loadtxt(sig, delimiter=",", skiprows=1)
    follow = json.loads((folder / "est.csv.json").read_text())["stats"]["follow"]
    print(f"run: {args.length:g} m at {args.speed:g} m/s, {facts['samples']} samples, {facts['t_end']:.1f} s of "
          f"record written at {args.rate:g}x real time ({'stdin' if args.stdin else 'a growing file'}); "
          f"--lag {args.lag:g} --every {args.every:g}")
    print(f"{'t rec':>7} {'front s':>8} {'handed to':>9} {'behind m':>8} {'wall s':>7} {'rec s':>6} {'kind':>6} "
          f"{'window s':>8} {'margin':>6}")
    prev_t = 0.0
    for u in follow["updates"]:
        def num(v):
            return np.nan if v is None else v
        print(f"{u['record_time']:7.1f} {u['s_vehicle']:8.2f} {num(u['handed_to']):9.2f} "
              f"{num(u.get('behind_m')):8.2f} {u['wall_s']:7.1f} {u['record_time'] - prev_t:6.1f} "
              f"{u.get('kind', ''):>6} {u.get('window_s', np.nan):8.1f} {u.get('margin', np.nan):6.2f}"
              + ("" if u["converged"] else "  not converged"))
        prev_t = u["record_time"]
    print(f"record ended -> whole record's answer: {finished - end:.1f} s; peak RSS {peak:.2f} GB; "
          f"kept up: {follow['kept_up']} (max {follow['max_behind_m']} m behind; margin median "
          f"{follow.get('margin_median')}, least {follow.get('margin_min')}, pace {follow.get('pace')})")
    # the last streamed state of --out before the final answer replaced it
    final_text = out.read_text()
    streamed = [text for _, text in seen if text != final_text and text.count("\n") > 1]
    report = {"follow": follow, "finish_s": finished - end, "peak_rss_gb": peak, "facts": facts}
    if streamed:
        rows = np.loadtxt(streamed[-1].splitlines()[1:], delimiter=",", ndmin=2)
        idx = np.searchsorted(final[:, 0], rows[:, 0] - 1e-9)
        ok = np.abs(final[np.minimum(idx, len(final) - 1), 0] - rows[:, 0]) < 1e-6
        z = np.abs(rows[ok, 1:5] - final[idx[ok], 1:5]) / sigma[idx[ok], 1:5]
        print(f"{ok.sum()} rows streamed; |streamed - final| / sigma_final per irregularity:")
        for i, name in enumerate(NAMES):
            print(f"  {name:12s} max {z[:, i].max():7.2f}  p95 {np.percentile(z[:, i], 95):7.2f}  "
                  f"RMS {np.sqrt(np.mean(z[:, i] ** 2)):7.2f}  within 0.1 sigma {100 * np.mean(z[:, i] <= 0.1):5.1f} %")
        report["z_max"] = dict(zip(NAMES, z.max(0).tolist(), strict=True))
        # what the σ's themselves allow: for a Gaussian posterior the estimate from less data minus the one from
        # all of it has variance σ_streamed² − σ_final², so |streamed − final| / σ_final is ~0.1 or less only where
        # the data ahead no longer narrow σ (σ_streamed ≤ 1.005 σ_final)
        sig_text = [txt for (_, o), txt in zip(seen, seen_sigma, strict=True) if o == streamed[-1] and txt]
        if sig_text:
            srows = np.loadtxt(sig_text[-1].splitlines()[1:], delimiter=",", ndmin=2)
            if len(srows) == len(rows):
                ratio = srows[ok, 1:5] / sigma[idx[ok], 1:5]
                expect = np.sqrt(np.maximum(ratio**2 - 1.0, 0.0))
                print("  expected from the sigmas, sqrt(sigma_streamed^2 / sigma_final^2 - 1): " + ", ".join(
                    f"{name} p50 {np.percentile(expect[:, i], 50):.2f} p95 {np.percentile(expect[:, i], 95):.2f} "
                    f"(sigma_streamed / sigma_final p50 {np.percentile(ratio[:, i], 50):.3f})"
                    for i, name in enumerate(NAMES)))
                report["z_expected_p95"] = dict(zip(NAMES, np.percentile(expect, 95, axis=0).tolist(), strict=True))
        # what a track engineer compares with limits: the 0.3-2.5 m band of the streamed series (seams and all)
        # against the final's, over the streamed range less a longest wavelength at each end
        from auscultador.identification.result import band_pass

        s_ok, j = rows[ok, 0], idx[ok]
        inner = (s_ok >= s_ok[0] + 2.5) & (s_ok <= s_ok[-1] - 2.5)
        if inner.sum() > 100:
            bp_s = band_pass(s_ok, rows[ok, 1:5])
            bp_f = band_pass(s_ok, final[j, 1:5])
            zb = np.abs(bp_s - bp_f)[inner] / sigma[j[inner], 5:9]
            print("0.3-2.5 m band: |streamed - final| / its band sigma: " + ", ".join(
                f"{name} max {zb[:, i].max():.2f} p95 {np.percentile(zb[:, i], 95):.2f}"
                for i, name in enumerate(NAMES)))
            report["z_band_max"] = dict(zip(NAMES, zb.max(0).tolist(), strict=True))
        print("by update (the rows it wrote): max |streamed - final| / sigma_final, " + ", ".join(NAMES))
        lo = -np.inf
        s_rows = rows[ok, 0]
        for u in follow["updates"]:
            if not u["rows"]:
                continue
            sel = (s_rows > lo + 1e-9) & (s_rows <= u["handed_to"] + 1e-9)
            lo = u["handed_to"]
            if sel.any():
                print(f"  t {u['record_time']:6.1f} s, s {s_rows[sel][0]:6.2f} .. {s_rows[sel][-1]:6.2f} m: "
                      + "  ".join(f"{v:5.2f}" for v in z[sel].max(0)))
    else:
        print("no rows were streamed before the record ended")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
