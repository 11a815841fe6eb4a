"""Benchmark of the irregularity identification against issue 9's targets, with a baseline and the Wiener bound.

Usage::

    python benchmarks/identify.py [--quick] [--json PATH] [--cases NAME,...] [--no-identify] [--verbose] [--keep]
    python benchmarks/identify.py --world [--quick] [--world-cases NAME,...] [--world-runs V:L:SEED[:BENDS][:mMIS],...]
                                  [--json PATH]

``--world`` (issue 19, item 6; :mod:`benchmarks.world_bench`): the same true runs re-measured by sensors that are
not the estimator's (:mod:`benchmarks.sensor_world`: misalignment, scale factors, drifting biases, coloured and
vibration noise, lag, spikes, dropouts, quantization, anti-alias filter, a worn and slipping encoder, a start mark
off by a few cm), each imperfection alone and all together, against issue 19's targets and the Wiener bound of
each world's true noise spectrum. The rest of this docstring is the issue 9 mode.

Cases (:mod:`benchmarks.cases`, ``hard_cases``): 40 m tracks with an S-bend, ERRI B176 high × 2 irregularities over
0.1–20 m (1:10), speeds 0.7, 1.2 and 1.8 m/s, data from a vehicle off the nominal by up to ±5 % (masses, inertias,
spring, friction), the vehicle file's noise plus constant biases of a few σ on every IMU channel and on the
inclinometer, a 1 mm vertical dip and a 0.8 mm lateral kink; the run starts at rest at ``start`` and the first
metre ahead is a calibration section (no irregularities). ``--quick``: the 0.7 and 1.8 m/s hard cases. The full
list adds a case without biases, one without biases or defects, and a same-vehicle noise-free sanity case.

Per case, ``au.identify`` (the NOMINAL vehicle, default options) is given only ``t`` and the nine sensor columns,
the design ``trackInput.txt`` and ``start``; the inertial baseline
(:func:`auscultador.identification.inertial.inertial_estimate`) the same. Against the truth (the true track's
splines, defects included), with 0.5 m / 0.3 m trimmed at the start / end:

- per irregularity and band (0.3–2.5 m, 2.5–7 m; ``band_pass``): identify's error RMS and max, the baseline's
  RMS, identify / baseline, the Wiener bound (:func:`auscultador.observability.wiener_bound`, straight track at
  the case's speed, prior ERRI B176 high × the case's amplitude factor) and achieved / bound; gauge and cross level
  also unfiltered (``compare``'s figure, the target's);
- the error spectrum's largest peak over its neighbours' median (Welch, 10 m Hann segments; a bin's lobe against
  the median of those 3–6 bins away on both sides, 0.8–5 cycles/m; white noise gives 1.9, 99 % below 2.9), so
  that a window seam cannot hide;
- the fraction of samples whose error lies within ±2σ, each irregularity unfiltered, when the result has
  ``sigma`` (``(n, 4)`` like ``irregularities``);
- the error at each isolated defect, at its centre and the largest within ±0.6 m (unfiltered, less the error's
  line fitted 0.6–1 m either side);
- the sensor biases identify estimated (``result.biases``, when it has them) against the true ones;
- the wall time of ``identify`` per metre surveyed (the function call in this process: model build included,
  interpreter start-up not);
- PASS/MISS against issue 9's targets (below). ``--json`` dumps everything.

Targets (issue 9): alignment and vertical 0.3–2.5 m RMS ≤ 0.05 mm, max ≤ 0.2 mm; gauge and cross level RMS
≤ 0.01 mm; within 3× the Wiener bound in 0.3–2.5 m; 2.5–7 m alignment and vertical RMS ≤ 0.25 mm; ≥ 3× better
than the baseline on alignment and vertical (0.3–2.5 m), ≥ 2× on gauge and cross level; no error-spectrum peak
above 3× its neighbours' median; 90–99.5 % of samples within ±2σ; ≤ 0.5 s per metre at 0.7 m/s.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.cases import CaseSpec, build_case, hard_cases  # noqa: E402

CHANNELS = ("alignment", "cross_level", "gauge", "vertical")
BANDS = ((0.3, 2.5), (2.5, 7.0))
TRIM = (0.5, 0.3)
PRIOR = "erri_b176_high"
TARGETS = {
    "band_rms": 0.05e-3, "band_max": 0.2e-3, "gauge_cross_rms": 0.01e-3, "bound_ratio": 3.0, "band2_rms": 0.25e-3,
    "baseline_ratio_av": 1 / 3, "baseline_ratio_gc": 1 / 2, "peak_ratio": 3.0, "within_2sigma": (0.90, 0.995),
    "time_per_metre_0.7": 0.5,
}


def band_label(band: tuple[float, float]) -> str:
    return f"{band[0]:g}-{band[1]:g}"


def machine_info() -> dict:
    info = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "python": platform.python_version(),
            "platform": platform.platform(), "nproc": os.cpu_count()}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        info["loadavg_start"] = os.getloadavg()
    except OSError:
        pass
    try:
        import casadi
        import scipy
        info["casadi"] = casadi.__version__
        info["scipy"] = scipy.__version__
    except ImportError:
        pass
    try:
        here = Path(__file__).resolve().parent.parent
        info["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True,
                                        text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "auscultador"], cwd=here,
                               capture_output=True, text=True).stdout.strip()
        info["package_modified_files"] = dirty.splitlines()
    except OSError:
        pass
    return info


# ---- metrics -----------------------------------------------------------------------------------------------
def trimmed(s: np.ndarray) -> np.ndarray:
    return (s >= s[0] + TRIM[0]) & (s <= s[-1] - TRIM[1])


def band_errors(s: np.ndarray, est: np.ndarray, truth: np.ndarray) -> dict:
    """Per channel and band: error RMS and max of the band-passed estimate against the band-passed truth."""
    from auscultador.identification import band_pass

    keep = trimmed(s)
    ss = s[keep]
    out = {}
    for i, name in enumerate(CHANNELS):
        out[name] = {}
        for band in BANDS:
            e, t = band_pass(ss, est[keep, i], band), band_pass(ss, truth[keep, i], band)
            err = e - t
            out[name][band_label(band)] = {"rms": float(np.sqrt(np.mean(err**2))), "max": float(np.abs(err).max()),
                                           "truth_rms": float(np.sqrt(np.mean(t**2))),
                                           "correlation": float(np.corrcoef(e, t)[0, 1]) if np.std(e) > 0 else 0.0}
    return out


def spectrum_peak(s: np.ndarray, err: np.ndarray, segment: float = 10.0, f_range=(0.5, 5.0), near=(3, 6)) -> dict:
    """The error spectrum's largest peak over the median of its neighbours.

    Welch's estimate of the unfiltered error (``segment`` m Hann segments, 75 % overlap, linear detrend: 0.1
    cycle/m bins), summed over each bin's main lobe (±1 bin, so that a spectral line counts whole); each bin in
    ``f_range`` (cycles/m; a 1 m window's seams sit at 1, 2, 3 cycles/m) against the median of the lobe sums
    ``near`` bins away on BOTH sides (symmetric, so that a steep but smooth spectrum gives ≈ 1; bins without a
    full neighbourhood are skipped, so the lowest frequency judged is (near[1] + 2) bins). On 38 m of white noise
    the ratio is 1.9 (median), 2.3 (90 %), 2.9 (99 %): a ratio above 3 is a line.
    """
    from scipy.signal import welch

    ds = float(s[1] - s[0])
    nper = min(int(round(segment / ds)), len(err))
    f, p = welch(err, fs=1.0 / ds, window="hann", nperseg=nper, noverlap=(3 * nper) // 4, detrend="linear")
    q = np.convolve(p, np.ones(3), mode="same")
    best = {"ratio": 0.0, "frequency": float("nan"), "wavelength": float("nan")}
    a, b = near
    for i in np.flatnonzero((f >= f_range[0]) & (f <= f_range[1])):
        if i - b - 1 < 1 or i + b + 1 >= len(f):
            continue
        nb = [i + d for d in range(a, b + 1)] + [i - d for d in range(a, b + 1)]
        med = float(np.median(q[nb]))
        if med > 0 and q[i] / med > best["ratio"]:
            best = {"ratio": float(q[i] / med), "frequency": float(f[i]), "wavelength": float(1.0 / f[i])}
    best["resolution"] = float(f[1] - f[0])
    return best


def within_2sigma(s: np.ndarray, est: np.ndarray, truth: np.ndarray, sigma) -> dict | None:
    if sigma is None:
        return None
    sigma = np.asarray(sigma, dtype=float)
    keep = trimmed(s)
    out = {}
    for i, name in enumerate(CHANNELS):
        err = np.abs(est[keep, i] - truth[keep, i])
        out[name] = float(np.mean(err <= 2.0 * sigma[keep, i]))
    return out


def defect_errors(s: np.ndarray, est: np.ndarray, truth: np.ndarray, defects) -> list[dict]:
    """At each defect: the error at its centre and the largest within ±0.6 m, unfiltered, less the error's line
    fitted 0.6–1 m either side (the background's long waves are another metric's business)."""
    out = []
    for d in defects:
        i = CHANNELS.index(d.channel)
        x = s - d.position
        near, ref = np.abs(x) <= 0.6, (np.abs(x) >= 0.6) & (np.abs(x) <= 1.0)
        if near.sum() < 5 or ref.sum() < 5:
            continue
        err = est[:, i] - truth[:, i]
        e = err[near] - np.polyval(np.polyfit(x[ref], err[ref], 1), x[near])
        out.append({"channel": d.channel, "shape": d.shape, "position": d.position, "depth": d.depth,
                    "error_at_centre": float(e[np.argmin(np.abs(x[near]))]), "max_error": float(np.abs(e).max())})
    return out


def segment_errors(s: np.ndarray, est: np.ndarray, truth: np.ndarray, segments) -> dict:
    """0.3–2.5 m band error RMS per plan element, per channel (where along the track the errors sit)."""
    from auscultador.identification import band_pass

    keep = trimmed(s)
    ss = s[keep]
    out = {}
    for i, name in enumerate(CHANNELS):
        err = band_pass(ss, est[keep, i]) - band_pass(ss, truth[keep, i])
        out[name] = {n: float(np.sqrt(np.mean(err[(ss >= a) & (ss < b)] ** 2)))
                     for n, a, b in segments if np.any((ss >= a) & (ss < b))}
    return out


def evaluate(est, truth: np.ndarray, defects, segments) -> dict:
    """Every metric of one estimate against the truth on its grid."""
    from auscultador.identification import compare

    s, x = est.s, est.irregularities
    keep = trimmed(s)
    rec = {"s_range": [float(s[0]), float(s[-1])], "compare": compare(est, truth, trim=TRIM),
           "bands": band_errors(s, x, truth),
           "peaks": {n: spectrum_peak(s[keep], x[keep, i] - truth[keep, i]) for i, n in enumerate(CHANNELS)},
           "within_2sigma": within_2sigma(s, x, truth, getattr(est, "sigma", None)),
           "defects": defect_errors(s, x, truth, defects), "segments": segment_errors(s, x, truth, segments)}
    return rec


def check_targets(rec: dict, speed: float) -> dict:
    """PASS/MISS of every issue 9 target for one case (identify's figures)."""
    T = TARGETS
    idf, base, bound = rec["identify"], rec["baseline"], rec["bound"]
    b1, b2 = band_label(BANDS[0]), band_label(BANDS[1])
    checks = {}

    def put(key, value, limit, ok):
        checks[key] = {"value": value, "limit": limit, "pass": bool(ok)}

    for n in ("alignment", "vertical"):
        r = idf["bands"][n][b1]
        put(f"{n}_{b1}_rms", r["rms"], T["band_rms"], r["rms"] <= T["band_rms"])
        put(f"{n}_{b1}_max", r["max"], T["band_max"], r["max"] <= T["band_max"])
        r2 = idf["bands"][n][b2]["rms"]
        put(f"{n}_{b2}_rms", r2, T["band2_rms"], r2 <= T["band2_rms"])
        ratio = r["rms"] / max(base["bands"][n][b1]["rms"], 1e-300)
        put(f"{n}_vs_baseline", ratio, T["baseline_ratio_av"], ratio <= T["baseline_ratio_av"])
    for n in ("gauge", "cross_level"):
        v = idf["compare"][n]["rms"]
        put(f"{n}_rms", v, T["gauge_cross_rms"], v <= T["gauge_cross_rms"])
        ratio = v / max(base["compare"][n]["rms"], 1e-300)
        put(f"{n}_vs_baseline", ratio, T["baseline_ratio_gc"], ratio <= T["baseline_ratio_gc"])
    for n in CHANNELS:
        ratio = idf["bands"][n][b1]["rms"] / bound[n][b1]
        put(f"{n}_{b1}_vs_bound", ratio, T["bound_ratio"], ratio <= T["bound_ratio"])
        pk = idf["peaks"][n]["ratio"]
        put(f"{n}_spectrum_peak", pk, T["peak_ratio"], pk <= T["peak_ratio"])
        w = idf["within_2sigma"]
        lo, hi = T["within_2sigma"]
        if w is None:
            put(f"{n}_within_2sigma", None, [lo, hi], False)
        else:
            put(f"{n}_within_2sigma", w[n], [lo, hi], lo <= w[n] <= hi)
    if abs(speed - 0.7) < 1e-9:
        tpm = rec["identify_time_per_metre"]
        put("time_per_metre", tpm, T["time_per_metre_0.7"], tpm <= T["time_per_metre_0.7"])
    return checks


# ---- one case ------------------------------------------------------------------------------------------------
def run_case(au, spec: CaseSpec, work: Path, args) -> dict:
    from auscultador.identification import IdentificationOptions, identify
    from auscultador.identification.inertial import inertial_estimate
    from auscultador.observability import wiener_bound

    label = spec.name
    case = build_case(spec, work / label)
    tr = case.truth
    rec = {"label": label, "case": tr.describe(), "segments": spec.segments()}
    print(f"[{label}] built {tr.build_time:.1f} s, simulated {tr.simulate_time:.1f} s ({tr.rows} rows, t_end "
          f"{tr.extra['t_end']:.2f} s, G2 to s = {tr.extra['s_end']:.2f} m)", flush=True)

    bound = wiener_bound(case.nominal_vehicle, spec.speed, PRIOR, amplitude_factor=spec.amplitude_factor)
    rec["bound"] = {n: {band_label(r["band"]): r["bound"] for r in rows} for n, rows in bound["irregularities"].items()}
    rec["prior_rms"] = {n: {band_label(r["band"]): r["prior"] for r in rows}
                        for n, rows in bound["irregularities"].items()}

    t0 = time.perf_counter()
    base = inertial_estimate(case.measurements_csv, case.track_dir, case.start, case.nominal_vehicle)
    rec["baseline_wall"] = time.perf_counter() - t0
    rec["baseline"] = evaluate(base, tr.at(base.s), tr.defects, spec.segments())
    rec["baseline_stats"] = base.stats

    if args.no_identify:
        print_case(rec)
        return rec
    print(f"[{label}] identifying ...", flush=True)
    t0 = time.perf_counter()
    est = identify(case.measurements_csv, case.track_dir, case.start, vehicle=case.nominal_vehicle,
                   options=IdentificationOptions(verbose=args.verbose, **(args.identify_options or {})))
    wall = time.perf_counter() - t0
    rec["identify_wall"] = wall
    rec["identify_time_per_metre"] = wall / max(est.s[-1] - est.s[0], 1e-9)
    rec["identify_stats"] = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in est.stats.items()}
    rec["identify_has_sigma"] = getattr(est, "sigma", None) is not None
    rec["identify"] = evaluate(est, tr.at(est.s), tr.defects, spec.segments())
    est_biases = getattr(est, "biases", None) or {}
    rec["biases"] = {k: {"true": tr.biases.get(k, 0.0), "estimated": float(v)} for k, v in est_biases.items()}
    rec["targets"] = check_targets(rec, spec.speed)
    rec["pass"] = all(c["pass"] for c in rec["targets"].values())
    out = np.column_stack([est.s, est.irregularities, tr.at(est.s)])
    np.savetxt(work / label / "estimate_truth.csv", out, delimiter=",", comments="",
               header="s," + ",".join(CHANNELS) + "," + ",".join(f"true_{c}" for c in CHANNELS))
    print_case(rec)
    return rec


def _mm(v) -> str:
    return f"{v * 1e3:8.4f}" if v is not None and np.isfinite(v) else f"{'-':>8s}"


def print_case(rec: dict) -> None:
    has_id = "identify" in rec
    idf, base = rec.get("identify"), rec["baseline"]
    if has_id:
        print(f"[{rec['label']}] identify {rec['identify_wall']:.1f} s = {rec['identify_time_per_metre']:.3f} s/m; "
              f"baseline {rec['baseline_wall']:.2f} s (mm; ratios)")
    else:
        print(f"[{rec['label']}] baseline only, {rec['baseline_wall']:.2f} s (mm)")
    print(f"  {'irregularity':12s} {'band m':>8s} {'id RMS':>8s} {'id max':>8s} {'base RMS':>8s} {'base max':>8s} "
          f"{'id/base':>7s} {'bound':>8s} {'id/bnd':>7s} {'base/bnd':>8s} {'truth':>8s}")
    for n in CHANNELS:
        rows = [(band_label(b), (idf["bands"][n][band_label(b)] if has_id else None), base["bands"][n][band_label(b)],
                 rec["bound"][n][band_label(b)]) for b in BANDS]
        if n in ("gauge", "cross_level"):
            rows.append(("all", idf["compare"][n] if has_id else None, base["compare"][n], None))
        for lab, r, b, bd in rows:
            idr = r["rms"] if r else None
            ratio = f"{idr / b['rms']:7.3f}" if r else f"{'-':>7s}"
            idb = f"{idr / bd:7.2f}" if (r and bd) else f"{'-':>7s}"
            bb = f"{b['rms'] / bd:8.2f}" if bd else f"{'-':>8s}"
            print(f"  {n:12s} {lab:>8s} {_mm(idr)} {_mm(r['max'] if r else None)} {_mm(b['rms'])} {_mm(b['max'])} "
                  f"{ratio} {_mm(bd)} {idb} {bb} {_mm(b['truth_rms'])}")
    for who, r in (("identify", idf), ("baseline", base)):
        if r is None:
            continue
        pk = ", ".join(f"{n} {p['ratio']:.1f} at {p['wavelength']:.2f} m" for n, p in r["peaks"].items())
        print(f"  {who} error-spectrum peak / neighbours' median: {pk}")
        w = r["within_2sigma"]
        if who == "identify":
            print("  identify within ±2σ: " + (", ".join(f"{n} {100 * v:.1f} %" for n, v in w.items()) if w
                                               else "no sigma in the result"))
        for d in r["defects"]:
            print(f"  {who} {d['depth'] * 1e3:g} mm {d['shape']} on {d['channel']} at s = {d['position']:g}: error "
                  f"at its centre {d['error_at_centre'] * 1e3:.3f} mm, max within 0.6 m {d['max_error'] * 1e3:.3f} mm")
    if rec.get("biases"):
        print("  biases true / estimated: " + ", ".join(f"{k} {b['true']:.3g} / {b['estimated']:.3g}"
                                                       for k, b in rec["biases"].items()))
    if has_id:
        miss = [k for k, c in rec["targets"].items() if not c["pass"]]
        print(f"  targets: {len(rec['targets']) - len(miss)}/{len(rec['targets'])} PASS; MISS: "
              + (", ".join(miss) if miss else "none"), flush=True)
        for k in sorted(rec["identify_stats"]):
            if k.startswith("residual_rms"):
                print(f"  {k}: " + ", ".join(f"{a} {b:.2f}" for a, b in rec["identify_stats"][k].items()))


def print_summary(out: dict) -> None:
    b1 = band_label(BANDS[0])
    print("\nSummary, 0.3-2.5 m band for alignment and vertical, unfiltered for gauge and cross level (mm); "
          "identify / baseline / bound:")
    print(f"  {'case':34s} " + " ".join(f"{n[:11]:>26s}" for n in CHANNELS) + "    s/m  targets")
    for rec in out["cases"]:
        cells = []
        for n in CHANNELS:
            if n in ("alignment", "vertical"):
                i = rec["identify"]["bands"][n][b1]["rms"] if "identify" in rec else None
                b = rec["baseline"]["bands"][n][b1]["rms"]
            else:
                i = rec["identify"]["compare"][n]["rms"] if "identify" in rec else None
                b = rec["baseline"]["compare"][n]["rms"]
            cells.append(f"{_mm(i)}/{_mm(b)}/{_mm(rec['bound'][n][b1])}")
        if "identify" in rec:
            npass = sum(c["pass"] for c in rec["targets"].values())
            tail = f"{rec['identify_time_per_metre']:6.3f}  {npass}/{len(rec['targets'])} " \
                   f"{'PASS' if rec['pass'] else 'MISS'}"
        else:
            tail = f"{'-':>6s}  -"
        print(f"  {rec['label']:34s} " + " ".join(cells) + f"  {tail}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the 0.7 and 1.8 m/s hard cases only")
    ap.add_argument("--cases", default=None, help="comma-separated case names to run (of the full list)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--no-identify", action="store_true", help="baseline and bound only (fast)")
    ap.add_argument("--verbose", action="store_true", help="identify's progress lines")
    ap.add_argument("--keep", action="store_true", help="keep the temp folder (cases, estimates)")
    ap.add_argument("--world", action="store_true",
                    help="issue 19's mode: sensors that are not the estimator's (benchmarks/world_bench.py)")
    ap.add_argument("--world-cases", default=None, help="with --world: comma-separated worlds (default: every world, "
                    "--quick: as_assumed, coloured, lag, encoder, all, all_but_dropouts)")
    ap.add_argument("--world-runs", default=None,
                    help="with --world: runs as SPEED:LENGTH:SEED[:BENDS][:mMISMATCH][:fra],... "
                    "(SEED may be a range A-B: one run per seed; "
                    "BENDS: an S-bend every BENDS m; "
                    "MISMATCH: the data vehicle's largest relative difference from its file, default 0.05; "
                    "fra: the truth's irregularities from the FRA spectrum, not the prior's ERRI B176; "
                    "default 0.7:40:1,1.2:80:2,1.8:120:3,0.7:200:4:50,1.5:90:31,1.0:70:35; "
                    "--quick 1.2:40:2)")
    ap.add_argument("--identify-options", default=None, type=json.loads,
                    help='IdentificationOptions fields as JSON, e.g. \'{"estimate_sensor_model": true}\'')
    args = ap.parse_args(argv)
    if args.world:
        return _main_world(args)
    specs = hard_cases(quick=args.quick)
    if args.cases:
        want = [c.strip() for c in args.cases.split(",") if c.strip()]
        known = {s.name: s for s in hard_cases()}
        bad = [w for w in want if w not in known]
        if bad:
            raise SystemExit(f"unknown case(s) {bad}; known: {', '.join(known)}")
        specs = [known[w] for w in want]

    tmp_root = Path(tempfile.mkdtemp(prefix="bid_"))
    os.environ.setdefault("AUSCULTADOR_CACHE", str(tmp_root / "cache"))
    t_import = time.perf_counter()
    import auscultador as au
    out = {"machine": machine_info(),
           "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
           "targets": TARGETS, "bands": BANDS, "prior": PRIOR, "import_time": time.perf_counter() - t_import,
           "cases": [], "failures": []}
    print(f"temp folder {tmp_root}; machine {out['machine'].get('cpu')} x{out['machine'].get('nproc')}, "
          f"load {out['machine'].get('loadavg_start')}; cases: {', '.join(s.name for s in specs)}", flush=True)
    t_all = time.perf_counter()
    for spec in specs:
        try:
            out["cases"].append(run_case(au, spec, tmp_root, args))
        except Exception as exc:  # noqa: BLE001 - a benchmark reports and carries on
            traceback.print_exc()
            out["failures"].append({"case": spec.name, "error": f"{type(exc).__name__}: {exc}"})
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(out, indent=1, default=float))
    out["total_time"] = time.perf_counter() - t_all
    try:
        out["machine"]["loadavg_end"] = os.getloadavg()
    except OSError:
        pass
    print_summary(out)
    judged = [r for r in out["cases"] if "identify" in r]
    out["all_targets_met"] = bool(judged and all(r["pass"] for r in judged) and not out["failures"])
    print(f"verdict: {'all targets met' if out['all_targets_met'] else 'targets MISSED'}"
          + (f"; {len(out['failures'])} case(s) FAILED" if out["failures"] else "")
          + f"; total {out['total_time']:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))
        print(f"json -> {args.json}")
    if args.keep:
        print(f"kept {tmp_root}")
    else:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return 1 if out["failures"] else 0


def _main_world(args) -> int:
    tmp_root = Path(tempfile.mkdtemp(prefix="bidw_"))
    os.environ.setdefault("AUSCULTADOR_CACHE", str(tmp_root / "cache"))
    from benchmarks import world_bench
    from benchmarks.world_bench import main_world

    world_bench.IDENTIFY_OPTIONS.update(args.identify_options or {})

    info = machine_info()
    print(f"temp folder {tmp_root}; machine {info.get('cpu')} x{info.get('nproc')}, load {info.get('loadavg_start')}"
          f", commit {info.get('commit')}", flush=True)
    try:
        return main_world(args, tmp_root)
    finally:
        if args.keep:
            print(f"kept {tmp_root}")
        else:
            shutil.rmtree(tmp_root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
