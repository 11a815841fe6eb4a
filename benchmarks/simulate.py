"""Benchmark of the forward simulation (issue 4, item 5): IDAS against a scipy BDF baseline, in one process.

Usage::

    python benchmarks/simulate.py [--quick] [--json PATH] [--keep-cache]

Sections (each one guarded: a failure is printed and the next section runs):

1. build    import, default-track build and load, model build, first ``au.simulate`` (compilation included,
            from an empty compiled-library cache: the first run ever), warm 50 s runs (best of 3) compiled
            (split IDAS / output rows) and interpreted (the MX formulation, no compiler), and the first 50 s
            run on a new track (other irregularities) with the vehicle already compiled (compilations: 0).
2. accuracy max coordinate difference (q and s, 10 s) of several tolerance pairs against a tight reference
            ``SolverOptions(rtol=1e-10, atol=1e-12)``, with warm wall times and steps.
3. scipy    the thesis's formulation (index-1, eq. 4.45, no stabilization: y = [q, s, dq, ds], 34 states)
            integrated by ``scipy.integrate.solve_ivp(method="BDF")``, rtol 1e-6, atol 1e-8, t_eval every
            0.01 s, over the same 50 s; wall time, nfev, constraint drift, ratio to the warm IDAS run. If it
            would take more than ``--scipy-budget`` seconds it stops there and is extrapolated linearly.
4. long     a ~1050 m track (written to a temp TOML, built with ``build_track``): first 50 s run (a new
            track: no compilation), warm 50 s and 500 s runs, time per simulated second.
5. memory   peak RSS (``resource.getrusage``).

The compiled-library cache is a fresh temporary folder (``AUSCULTADOR_CACHE`` is set before auscultador is
imported), so the first build really compiles; it is deleted at the end unless ``--keep-cache``.
``--quick`` shortens everything (smoke test, < 1 min): no 500 s run, 2 s scipy and accuracy spans.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path

LONG_TRACK_TOML = """\
# Benchmark track (benchmarks/simulate.py): ~1050 m at 1:10 scale, straights, 3-m clothoids, R >= 20 m arcs,
# the default track's irregularities, 500 s at 2 m/s from rest.
name = "bench_long"
description = "benchmark: 1050 m, seven S-bends (R 25 m left, 20 m right), ERRI B176 x2, 500 s at 2 m/s"
ds = 0.01
min_radius = 20.0

[[plan]]
type = "straight"
length = 5.0
{blocks}
[[plan]]
type = "straight"
length = 16.0

[irregularities]
type = "psd"
spectrum = "erri_b176"
level = "high"
scale = 10.0
amplitude_factor = 2.0
wavelength_min = 0.3
wavelength_max = 10.0
seed = 2021
blend_start = 1.0
blend_length = 0.5

[velocity]
start = 0.5
dt = 0.05                  # see LONG_PROFILE_SPACING
cruise = 2.0
ramp_time = 2.0
duration = {duration}
"""

# One S-bend, 147 m: clothoid, R 25 m left arc 30 m, clothoid, straight 40 m, clothoid, R 20 m right 25 m,
# clothoid, straight 40 m. Seven of them plus 5 m and 16 m straights: 1050 m.
_BLOCK = """
[[plan]]
type = "clothoid"
length = 3.0

[[plan]]
type = "arc"
radius = 25.0
turn = "left"
length = 30.0

[[plan]]
type = "clothoid"
length = 3.0

[[plan]]
type = "straight"
length = 40.0

[[plan]]
type = "clothoid"
length = 3.0

[[plan]]
type = "arc"
radius = 20.0
turn = "right"
length = 25.0

[[plan]]
type = "clothoid"
length = 3.0

[[plan]]
type = "straight"
length = 40.0
"""


#: Knot spacing (s) of the long track's advance spline, instead of the default 0.05 s. Track.profile_coefficients
#: fits the profile by a dense least squares (O(rows x knots^2) time, O(rows x knots) memory): a 500 s profile
#: at 0.01 s and 0.05 s knots would need an 8 GB matrix and hours. With 0.05 s samples and 0.5 s knots the fit
#: costs what the default track's does. The 50 s and 500 s runs share this model, so their ratio is fair.
LONG_PROFILE_SPACING = 0.5


def peak_rss_mb() -> float:
    """Peak resident set size of this process, MiB (ru_maxrss is KiB on Linux, bytes on macOS)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / (1024 * 1024) if sys.platform == "darwin" else r / 1024


def machine() -> dict:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "platform": platform.platform(), "load_average_start": load}


class Report:
    """Figures by section, printed as they come and as a table at the end, and dumped to JSON."""

    def __init__(self):
        self.rows: list[tuple[str, str, object, str]] = []
        self.data: dict = {}
        self.errors: dict[str, str] = {}

    def add(self, section: str, key: str, value, unit: str = "", label: str | None = None) -> None:
        self.data.setdefault(section, {})[key] = value
        self.rows.append((section, label or key, value, unit))
        print(f"  {label or key:<46} {fmt(value):>14} {unit}", flush=True)

    def note(self, section: str, text: str) -> None:
        self.data.setdefault(section, {}).setdefault("notes", []).append(text)
        print(f"  note: {text}", flush=True)

    def table(self) -> str:
        w = min(60, max(len(r[1]) for r in self.rows)) if self.rows else 10
        out, last = [], None
        for section, label, value, unit in self.rows:
            if section != last:
                out.append(f"\n[{section}]")
                last = section
            out.append(f"  {label:<{w}}  {fmt(value):>14}  {unit}")
        for section, err in self.errors.items():
            out.append(f"\n[{section}] FAILED: {err}")
        return "\n".join(out)


def fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int):
        return f"{v:d}"
    if isinstance(v, float):
        if v == 0:
            return "0"
        if abs(v) >= 1e4 or abs(v) < 1e-3:
            return f"{v:.3e}"
        return f"{v:.4g}"
    return str(v)


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, out


def best_of(n: int, fn, *args, **kwargs):
    """(best wall time, times, last result) of n calls."""
    times, out = [], None
    for _ in range(n):
        dt, out = timed(fn, *args, **kwargs)
        times.append(dt)
    return min(times), times, out


def section(rep: Report, name: str, title: str):
    """Decorator running a section, printing and recording its failure."""

    def deco(fn):
        def run(*args, **kwargs):
            print(f"\n== {name}: {title}", flush=True)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            except BaseException as exc:  # noqa: BLE001 - a benchmark section must not stop the others
                if isinstance(exc, KeyboardInterrupt):
                    raise
                rep.errors[name] = f"{type(exc).__name__}: {exc}"
                print(f"  FAILED: {type(exc).__name__}: {exc}", flush=True)
                traceback.print_exc()
                return None
            finally:
                print(f"  ({name} section: {time.perf_counter() - t0:.1f} s)", flush=True)
        return run
    return deco


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke test (< 1 min): short spans, no 500 s run")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--keep-cache", action="store_true", help="keep the temporary compiled-library cache")
    ap.add_argument("--scipy-budget", type=float, default=120.0,
                    help="stop the scipy run after this wall time and extrapolate (default 120 s)")
    ap.add_argument("--sections", default="build,accuracy,scipy,long",
                    help="comma-separated sections to run (default all; accuracy/scipy need build)")
    args = ap.parse_args(argv)
    wanted = set(args.sections.split(","))
    quick = args.quick

    # A fresh cache BEFORE importing auscultador, so that the first build compiles (and rebuilds the track).
    cache = tempfile.mkdtemp(prefix="bench_auscultador_cache_")
    os.environ["AUSCULTADOR_CACHE"] = cache
    work = Path(tempfile.mkdtemp(prefix="bench_simulate_"))

    rep = Report()
    rep.data["meta"] = {"date": datetime.now(timezone.utc).astimezone().isoformat(timespec="seconds"),
                        "quick": quick, "argv": sys.argv, "cache": cache, **machine()}
    print(f"benchmarks/simulate.py {'--quick ' if quick else ''}on {rep.data['meta']['nproc']} x "
          f"{rep.data['meta']['cpu']}, {rep.data['meta']['date']}")

    state: dict = {}
    T_RUN = 50.0
    T_ACC = 2.0 if quick else 10.0
    T_SCIPY = 2.0 if quick else T_RUN
    N_BEST = 3

    @section(rep, "build", "default track, build, first and warm 50 s runs")
    def s_build():
        t0 = time.perf_counter()
        import casadi as ca
        import numpy as np

        import auscultador as au
        from auscultador.trackbuilder import default_track_dir
        rep.add("build", "import_s", time.perf_counter() - t0, "s", "import numpy, casadi, auscultador")
        rep.data["meta"]["casadi"] = ca.__version__
        rep.data["meta"]["auscultador"] = str(Path(au.__file__).parent)
        rep.data["meta"]["git"] = git_state(Path(au.__file__).parent.parent)
        dt_track, folder = timed(default_track_dir)
        rep.add("build", "track_build_s", dt_track, "s", "default track build (fresh cache)")
        rep.data["build"]["track_dir"] = str(folder)
        dt_load, track = timed(au.load_track, folder)
        rep.add("build", "track_load_s", dt_load, "s", "track load (splines)")
        vehicle = au.load_vehicle()
        dt_model, model = timed(au.VehicleModel, vehicle, track)
        rep.add("build", "model_build_s", dt_model, "s", "model build (CasADi graphs)")
        rep.add("build", "track_rows", int(track_rows(folder)), "", "track rows (trackInput.txt)")
        state.update(au=au, model=model, track=track, vehicle=vehicle)
        dt_first, r = timed(au.simulate, model, T_RUN, 0.01)
        rep.add("build", "first_simulate_s", dt_first, "s", "first au.simulate 50 s (compiles)")
        rep.add("build", "first_build_total_s", dt_track + dt_load + dt_model + dt_first, "s",
                "track + model + first simulate")
        rep.add("build", "compiled", bool(r.stats.get("compiled")), "", "compiled")
        best, times, r = best_of(N_BEST, au.simulate, model, T_RUN, 0.01)
        state["warm"] = best
        rep.add("build", "warm_50s_s", best, "s", f"warm 50 s run, compiled (best of {N_BEST})")
        rep.add("build", "warm_50s_times_s", " ".join(f"{x:.3f}" for x in times), "s", "  all runs")
        rep.add("build", "idas_steps", int(r.stats["steps"]), "", "IDAS steps")
        rep.add("build", "output_rows", int(len(r.t)), "", "output rows")
        rep.add("build", "max_position_residual", r.stats["max_position_residual"], "m", "max |C|")
        rep.add("build", "max_velocity_residual", r.stats["max_velocity_residual"], "m/s", "max |Cdot|")
        rep.add("build", "warm_integrate_s", r.stats["integrate_time"], "s", "  of which IDAS")
        rep.add("build", "warm_post_s", r.stats["post_time"], "s", "  of which output rows (projection, lambda)")
        # the same run with the iteration matrix by AD (the fwd1 derivative) instead of forward differences
        ad = au.SolverOptions(jacobian="ad")
        au.simulate(model, T_RUN, 0.01, options=ad)
        best_ad, _, r_ad = best_of(N_BEST, au.simulate, model, T_RUN, 0.01, options=ad)
        rep.add("build", "warm_50s_ad_s", best_ad, "s", f"warm 50 s, iteration matrix by AD (best of {N_BEST})")
        rep.add("build", "warm_50s_ad_integrate_s", r_ad.stats["integrate_time"], "s", "  of which IDAS")
        rep.add("build", "warm_50s_ad_max_dx", max(np.abs(r_ad.q - r.q).max(), np.abs(r_ad.s - r.s).max()),
                "m/rad", "  max |dx| from the forward-difference run")
        from auscultador.simulation import compiled
        rep.add("build", "compilations", len(compiled.EVENTS), "", "compilations so far (vehicle + track tables)")
        rep.add("build", "compile_s", sum(e.seconds for e in compiled.EVENTS), "s", "  their wall time")
        # A track never seen: the default design with other irregularities (shifted, scaled): the vehicle's
        # library is reused, no compiler call (issue 10's "first run on a new track").
        n_ev = len(compiled.EVENTS)
        t0 = time.perf_counter()
        irr = track.irregularities.copy()
        irr[:, 1:] = 0.8 * np.roll(irr[:, 1:], 137, axis=0)
        new_track = au.Track.from_arrays(track.design, irr, track.profile, blend=True, source=None)
        new_model = au.VehicleModel(vehicle, new_track)
        r_new = au.simulate(new_model, T_RUN, 0.01)
        dt_new = time.perf_counter() - t0
        rep.add("build", "new_track_first_50s_s", dt_new, "s", "new track: fit + model + first 50 s run")
        rep.add("build", "new_track_extra_over_warm_s", dt_new - best, "s", "  more than a warm run (target <= 1 s)")
        rep.add("build", "new_track_compilations", len(compiled.EVENTS) - n_ev, "", "  compilations (target 0)")
        rep.add("build", "new_track_max_position_residual", r_new.stats["max_position_residual"], "m", "  max |C|")
        opts = au.SolverOptions(compiled=False)
        dt_i, ri = timed(au.simulate, model, T_RUN, 0.01, options=opts)
        rep.add("build", "interpreted_first_s", dt_i, "s", "interpreted: first 50 s run (no compilation)")
        n_i = 1 if quick else 2
        best_i, times_i, ri = best_of(n_i, au.simulate, model, T_RUN, 0.01, options=opts)
        rep.add("build", "interpreted_warm_50s_s", best_i, "s", f"interpreted: warm 50 s run (best of {n_i})")
        rep.add("build", "interpreted_steps", int(ri.stats["steps"]), "", "interpreted: IDAS steps")
        rep.add("build", "interpreted_over_compiled", best_i / best, "", "interpreted / compiled wall time")
        rep.add("build", "peak_rss_mb", peak_rss_mb(), "MiB", "peak RSS so far")

    @section(rep, "accuracy", f"tolerances vs rtol 1e-10 / atol 1e-12, {T_ACC:g} s")
    def s_accuracy():
        import numpy as np
        au, model = state["au"], state["model"]
        ref_opts = au.SolverOptions(rtol=1e-10, atol=1e-12)
        dt_ref, ref = timed(au.simulate, model, T_ACC, 0.01, options=ref_opts)
        dt_ref2, ref = timed(au.simulate, model, T_ACC, 0.01, options=ref_opts)
        state["ref"] = ref
        rep.add("accuracy", "reference_wall_s", dt_ref2, "s", "reference 1e-10/1e-12: warm wall")
        rep.add("accuracy", "reference_steps", int(ref.stats["steps"]), "", "reference: IDAS steps")
        Xref = np.hstack([ref.q, ref.s])
        names = list(model.q_names) + list(model.s_names)
        rows = []
        for rtol, atol in ((1e-5, 1e-7), (1e-6, 1e-8), (1e-7, 1e-9)):
            opts = au.SolverOptions(rtol=rtol, atol=atol)
            au.simulate(model, T_ACC, 0.01, options=opts)
            best, _, r = best_of(2, au.simulate, model, T_ACC, 0.01, options=opts)
            d = np.abs(np.hstack([r.q, r.s]) - Xref)
            err = float(d.max())
            worst = names[int(np.unravel_index(d.argmax(), d.shape)[1])]
            tag = f"{rtol:.0e}/{atol:.0e}" + (" (default)" if opts == au.SolverOptions() else "")
            rep.add("accuracy", f"maxdiff_{rtol:.0e}_{atol:.0e}", err, "m/rad", f"{tag}: max |dx| ({worst})")
            rep.add("accuracy", f"wall_{rtol:.0e}_{atol:.0e}", best, "s", f"{tag}: warm wall (best of 2)")
            rep.add("accuracy", f"steps_{rtol:.0e}_{atol:.0e}", int(r.stats["steps"]), "", f"{tag}: IDAS steps")
            rows.append({"rtol": rtol, "atol": atol, "max_diff": err, "worst": worst, "wall_s": best,
                         "steps": int(r.stats["steps"])})
        rep.data["accuracy"]["table"] = rows

    @section(rep, "scipy", f"seed's index-1 formulation with solve_ivp BDF, {T_SCIPY:g} s")
    def s_scipy():
        import numpy as np
        from scipy.integrate import solve_ivp
        model = state["model"]
        f_acc = model.functions["accelerations"]
        p = np.zeros(0)
        q0, s0, dq0, ds0 = model.initial_state()
        y0 = np.r_[q0, s0, dq0, ds0]
        t0 = model.track.t_range[0]

        def rhs(t, y):
            ddq, dds, _ = f_acc(t, y[:10], y[10:17], y[17:27], y[27:34], p)
            return np.r_[y[17:34], np.asarray(ddq).ravel(), np.asarray(dds).ravel()]

        budget = args.scipy_budget
        start = time.perf_counter()

        def over_budget(t, y):        # terminal event: stop when the wall-time budget is spent
            return budget - (time.perf_counter() - start)
        over_budget.terminal = True

        t_end = t0 + T_SCIPY
        t_eval = t0 + 0.01 * np.arange(int(round(T_SCIPY / 0.01)) + 1)
        start = time.perf_counter()
        sol = solve_ivp(rhs, (t0, t_end), y0, method="BDF", rtol=1e-6, atol=1e-8, t_eval=t_eval,
                        events=over_budget)
        wall = time.perf_counter() - start
        reached = float(sol.t[-1]) if sol.t.size else t0
        rep.add("scipy", "tolerances", "rtol 1e-6, atol 1e-8", "", "solve_ivp BDF tolerances")
        rep.add("scipy", "status", int(sol.status), "", "solve_ivp status (0 = reached the end)")
        rep.note("scipy", f"solve_ivp: {sol.message}")
        rep.add("scipy", "t_reached_s", reached - t0, "s", "simulated span reached")
        rep.add("scipy", "wall_s", wall, "s", "wall time")
        rep.add("scipy", "nfev", int(sol.nfev), "", "nfev")
        rep.add("scipy", "njev", int(sol.njev), "", "njev (finite-difference Jacobians)")
        rep.add("scipy", "nlu", int(sol.nlu), "", "nlu")
        span = reached - t0
        if sol.status == 1 or span < T_SCIPY - 1e-9:
            wall50 = wall * T_RUN / span
            rep.note("scipy", f"stopped at {span:.3g} s of {T_SCIPY:g} s (budget {budget:g} s or failure); "
                              f"50 s wall time extrapolated linearly: {wall50:.1f} s")
        else:
            wall50 = wall * T_RUN / T_SCIPY
            if T_SCIPY < T_RUN:
                rep.note("scipy", f"quick mode: {T_SCIPY:g} s run, 50 s wall extrapolated linearly")
        rep.add("scipy", "wall_50s_s", wall50, "s", "wall time for 50 s" + (" (extrapolated)" if span < T_RUN
                                                                          else ""))
        # Drift of the unstabilized index-1 solution.
        T, Y = sol.t, sol.y
        n = T.size
        P = np.zeros((0, n))
        C = np.asarray(model.functions["constraints"].map(n)(T, Y[:10], Y[10:17], P))
        Cd = np.asarray(model.functions["velocity_constraints"].map(n)(T, Y[:10], Y[10:17], Y[17:27],
                                                                         Y[27:34], P))
        rep.add("scipy", "max_position_residual", float(np.abs(C).max()), "m", "max |C| (drift)")
        rep.add("scipy", "max_velocity_residual", float(np.abs(Cd).max()), "m/s", "max |Cdot| (drift)")
        rep.add("scipy", "final_position_residual", float(np.abs(C[:, -1]).max()), "m", "|C| at the end")
        if "warm" in state:
            rep.add("scipy", "ratio_to_idas", wall50 / state["warm"], "", "scipy 50 s / warm IDAS 50 s")
        if "ref" in state:
            ref = state["ref"]
            k = min(n, len(ref.t))
            d = np.abs(Y[:17, :k].T - np.hstack([ref.q, ref.s])[:k]).max()
            rep.add("scipy", "maxdiff_vs_reference", float(d), "m/rad",
                    f"max |dx| vs IDAS 1e-10 reference (first {float(ref.t[k - 1] - t0):g} s)")
        rep.add("scipy", "peak_rss_mb", peak_rss_mb(), "MiB", "peak RSS so far")

    @section(rep, "long", "~1050 m track: warm 50 s and 500 s runs")
    def s_long():
        import auscultador as au
        from auscultador.trackbuilder import build_track
        # --quick: one S-bend (168 m, 60 s), to smoke-test the path without the long load and compilation.
        duration, blocks = (60.0, 1) if quick else (500.0, 7)
        if quick:
            rep.note("long", "quick mode: a 168 m track (one S-bend) instead of 1050 m, no 500 s run")
        toml = work / "bench_long.toml"
        toml.write_text(LONG_TRACK_TOML.format(blocks=_BLOCK * blocks, duration=duration))
        dt_b, folder = timed(build_track, toml, work / "bench_long")
        rep.add("long", "track_build_s", dt_b, "s", "build_track (TOML -> files)")
        rep.add("long", "track_rows", int(track_rows(folder)), "", "track rows")
        rep.note("long", f"velProfile every 0.05 s and load_track(profile_spacing={LONG_PROFILE_SPACING}) "
                         "(the default 0.05 s knots make the dense profile fit intractable at 500 s)")
        dt_l, track = timed(au.load_track, folder, profile_spacing=LONG_PROFILE_SPACING)
        rep.add("long", "track_load_s", dt_l, "s", "track load (splines)")
        dt_m, model = timed(au.VehicleModel, state.get("vehicle") or au.load_vehicle(), track)
        rep.add("long", "model_build_s", dt_m, "s", "model build (CasADi graphs)")
        from auscultador.simulation import compiled
        n_ev = len(compiled.EVENTS)
        dt_f, r = timed(au.simulate, model, 50.0, 0.01)
        rep.add("long", "first_50s_s", dt_f, "s", "first 50 s run on this new track")
        rep.add("long", "first_50s_compilations", len(compiled.EVENTS) - n_ev, "", "  compilations (target 0)")
        best50, _, r50 = best_of(2, au.simulate, model, 50.0, 0.01)
        rep.add("long", "warm_50s_s", best50, "s", "warm 50 s (best of 2)")
        rep.add("long", "new_track_extra_over_warm_s", dt_f + dt_l + dt_m - best50, "s",
                "load + model + first run, more than warm (target <= 1 s)")
        rep.add("long", "steps_50s", int(r50.stats["steps"]), "", "50 s: IDAS steps")
        rep.add("long", "per_sim_second_50s_ms", 1e3 * best50 / 50.0, "ms/s", "50 s: wall per simulated second")
        if quick:
            return
        try:
            best500, _, r500 = best_of(2, au.simulate, model, 500.0, 0.01)
        except au.SimulationError as exc:
            # Seen on this track: IDACalcIC fails at a chunk boundary (t = 50 s). Retry in one chunk.
            rep.note("long", f"500 s run with the default options FAILED: {str(exc).splitlines()[0]}; "
                             "retrying 50 s and 500 s with SolverOptions(chunk=100000) (one integrator call)")
            rep.data["long"]["default_500s_error"] = str(exc).splitlines()[0]
            one = au.SolverOptions(chunk=100000)
            au.simulate(model, 50.0, 0.01, options=one)
            best50, _, r50 = best_of(2, au.simulate, model, 50.0, 0.01, options=one)
            rep.add("long", "warm_50s_one_chunk_s", best50, "s", "warm 50 s, one chunk (best of 2)")
            rep.add("long", "per_sim_second_50s_one_chunk_ms", 1e3 * best50 / 50.0, "ms/s",
                    "50 s one chunk: wall per simulated second")
            best500, _, r500 = best_of(2, au.simulate, model, 500.0, 0.01, options=one)
        rep.add("long", "warm_500s_s", best500, "s", "warm 500 s (best of 2)")
        rep.add("long", "steps_500s", int(r500.stats["steps"]), "", "500 s: IDAS steps")
        rep.add("long", "output_rows_500s", int(len(r500.t)), "", "500 s: output rows")
        rep.add("long", "per_sim_second_500s_ms", 1e3 * best500 / 500.0, "ms/s",
                "500 s: wall per simulated second")
        rep.add("long", "ratio_500_over_50", best500 / best50, "", "500 s / 50 s wall (10 = linear)")
        rep.add("long", "max_position_residual_500s", r500.stats["max_position_residual"], "m", "500 s: max |C|")
        rep.add("long", "max_velocity_residual_500s", r500.stats["max_velocity_residual"], "m/s",
                "500 s: max |Cdot|")
        rep.add("long", "distance_500s_m", float(r500.s[-1, 5] - r500.s[0, 5]), "m", "500 s: distance run (sT)")

    t_all = time.perf_counter()
    for name, fn in (("build", s_build), ("accuracy", s_accuracy), ("scipy", s_scipy), ("long", s_long)):
        if name in wanted:
            fn()
    print("\n== memory")
    rep.add("memory", "peak_rss_mb", peak_rss_mb(), "MiB", "peak RSS (getrusage ru_maxrss)")
    rep.add("memory", "total_benchmark_s", time.perf_counter() - t_all, "s", "whole benchmark wall time")
    if hasattr(os, "getloadavg"):
        rep.add("memory", "load_average", " ".join(f"{x:.1f}" for x in os.getloadavg()), "",
                f"load average (1, 5, 15 min) at the end; at the start {rep.data['meta'].get('load_average_start')}")

    print("\n" + "=" * 78)
    print("Summary" + (" (--quick)" if quick else ""))
    print(rep.table())
    if args.json:
        out = {**rep.data, "errors": rep.errors}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps(out, indent=2, default=str))
        os.replace(tmp, args.json)
        print(f"\nfigures written to {args.json}")
    shutil.rmtree(work, ignore_errors=True)
    if not args.keep_cache:
        shutil.rmtree(cache, ignore_errors=True)
    else:
        print(f"compiled-library cache kept in {cache}")
    return 1 if rep.errors else 0


def git_state(root: Path) -> str | None:
    """``<commit>`` (``+dirty`` if the package's files differ from it) of the checkout the package runs from."""
    import subprocess

    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "auscultador"],
                               capture_output=True, text=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def track_rows(folder) -> int:
    with open(Path(folder) / "trackInput.txt") as fh:
        return sum(1 for line in fh if line.strip() and not line.lstrip().startswith(("#", "%")))


if __name__ == "__main__":
    sys.exit(main())
