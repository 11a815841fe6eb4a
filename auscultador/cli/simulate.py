"""``auscultador simulate``: a forward run on a track folder, written as the run CSV (issue 4)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError, SimulationError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = sub.add_parser("simulate", help="simulate a run on a track and write it as CSV",
                       description="Simulate the vehicle's run (IDAS) on a track folder holding trackInput.txt, "
                                   "trackIrr.txt and velProfile.txt; with no --track, the shipped default track.")
    p.add_argument("--track", type=Path, default=None, help="track folder (default: the shipped default track)")
    p.add_argument("--out", type=Path, default=Path("run.csv"), help="output CSV (default: run.csv)")
    p.add_argument("--t-end", type=float, default=None, help="end time, s (default: the profile's last time)")
    p.add_argument("--dt", type=float, default=0.01, help="output interval, s (default 0.01)")
    p.add_argument("--vehicle", type=Path, default=None, help="vehicle file (default: the thesis's vehicle)")
    p.add_argument("--mat", type=Path, default=None, help="also write a MATLAB .mat file")
    p.add_argument("--sensors", action="store_true", help="add the nine virtual sensor columns")
    p.add_argument("--noise", action="store_true", help="add the vehicle file's sensor noise (with --sensors)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the sensor noise")
    p.add_argument("--allow-lift-off", action="store_true",
                   help="go on (with a warning) when a wheel lifts off or the support wheel slips too far, "
                        "instead of stopping")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``simulate``."""
    import time

    from .. import load_track, load_vehicle
    from ..model import VehicleModel
    from ..simulation import SolverOptions, simulate

    if args.dt <= 0:
        return _fail(f"--dt must be positive, got {args.dt}")
    if args.t_end is not None and args.t_end <= 0:
        return _fail(f"--t-end must be positive, got {args.t_end}")
    try:
        if args.track is None:
            from ..trackbuilder import default_track_dir

            track_dir = default_track_dir()
        else:
            track_dir = args.track
        wall0 = time.perf_counter()
        vehicle = load_vehicle(args.vehicle)
        track = load_track(track_dir)
        model = VehicleModel(vehicle, track)
        build = time.perf_counter() - wall0
        options = SolverOptions(physical_check="warn" if args.allow_lift_off else "error")
        result = simulate(model, t_end=args.t_end, dt=args.dt, options=options,
                          progress=not args.quiet and sys.stderr.isatty())
    except InputError as exc:
        return _fail(str(exc))
    except SimulationError as exc:
        if exc.partial is not None and len(exc.partial):
            # never over --out: a good earlier result there stays
            partial_path = partial_path_for(args.out)
            exc.partial.to_csv(partial_path)
            print(f"partial run ({len(exc.partial)} rows, t = {exc.partial.t[0]:.3f} .. {exc.partial.t[-1]:.3f} s) "
                  f"written to {partial_path}; {args.out} was not written", file=sys.stderr)
        print(f"error: {exc}", file=sys.stderr)
        return 3
    tw = time.perf_counter()
    if args.sensors:
        from ..sensors import add_sensor_columns

        add_sensor_columns(model, result, noise=args.noise, seed=args.seed)
    result.to_csv(args.out)
    if args.mat:
        result.to_mat(args.mat)
    write = time.perf_counter() - tw
    st = result.stats
    compile_s = st.get("compile_time", 0.0)
    setup = st.get("build_time", 0.0) - compile_s
    print(f"track {track_dir}: {len(result)} rows, t = {result.t[0]:.3f} .. {result.t[-1]:.3f} s -> {args.out}")
    print(f"wall time {build + setup + compile_s + st['wall_time'] + write:.2f} s: build {build + setup:.2f} s, "
          f"compile {compile_s:.2f} s, integrate {st['wall_time']:.2f} s, write {write:.2f} s; "
          f"IDAS steps {st['steps']}, max |C| {st['max_position_residual']:.2e} m, "
          f"max |dC/dt| {st['max_velocity_residual']:.2e} m/s")
    return 0


def partial_path_for(out: Path) -> Path:
    """Where a failed run's rows go: ``<name>.partial.csv`` next to ``out`` (``run.csv`` -> ``run.partial.csv``)."""
    out = Path(out)
    stem = out.name[:-4] if out.name.lower().endswith(".csv") else out.name
    return out.with_name(f"{stem}.partial.csv")


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2
