"""``auscultador simulate``: a forward run on a track folder, written as the run CSV (issue 4)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError, SimulationError
from ._args import bounded_int, fail, track_inputs

#: Bytes per value of the run CSV (``%.15g`` and a comma), measured on the default track's run.
CSV_BYTES_PER_VALUE = 21


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = sub.add_parser("simulate", help="simulate a run on a track and write it as CSV",
                       description="Simulate the vehicle's run (IDAS) on a track folder holding trackInput.txt, "
                                   "trackIrr.txt and velProfile.txt; with no --track, the shipped default track.")
    p.add_argument("--track", type=Path, default=None, help="track folder (default: the shipped default track)")
    p.add_argument("--out", type=Path, default=Path("run.csv"), help="output CSV (default: run.csv)")
    p.add_argument("--t-end", type=float, default=None,
                   help="end time, s (default: the profile's last time)")
    p.add_argument("--dt", type=float, default=0.01, help="output interval, s (default 0.01)")
    p.add_argument("--vehicle", type=Path, default=None, help="vehicle file (default: the thesis's vehicle)")
    p.add_argument("--mat", type=Path, default=None, help="also write a MATLAB .mat file")
    p.add_argument("--sensors", action="store_true", help="add the nine virtual sensor columns")
    p.add_argument("--noise", action="store_true", help="add the vehicle file's sensor noise (needs --sensors)")
    p.add_argument("--seed", type=bounded_int(0, 2**63 - 1), default=0, help="random seed of the sensor noise")
    p.add_argument("--map", type=Path, default=None, metavar="MAP.toml",
                   help="with --sensors: write --out as that logger would (t and the nine channels under the "
                        "map's column names, units, signs and time offsets) instead of the full run")
    p.add_argument("--force", action="store_true",
                   help="write outputs larger than the size limit (AUSCULTADOR_MAX_OUTPUT, default 2 GB)")
    p.add_argument("--allow-lift-off", action="store_true",
                   help="go on (with a warning) when a wheel lifts off or the support wheel slips too far, "
                        "instead of stopping")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``simulate``."""
    import math
    import time

    from .. import load_track, load_vehicle
    from ..model import VehicleModel
    from ..simulation import SolverOptions, simulate

    if not (args.dt > 0 and math.isfinite(args.dt)):
        return fail(f"--dt must be positive and finite, got {args.dt}")
    if args.t_end is not None and not (args.t_end > 0 and math.isfinite(args.t_end)):
        return fail(f"--t-end must be positive and finite, got {args.t_end}")
    if args.map is not None and not args.sensors:
        return fail("--map writes sensor channels: add --sensors")
    if args.noise and not args.sensors:      # refused, not implied: the columns written are the ones asked for
        return fail("--noise adds noise to the sensor channels: add --sensors")
    lmap = None
    try:
        if args.track is None:
            from ..trackbuilder import default_track_dir

            track_dir = default_track_dir()
        else:
            track_dir = args.track
        _check_outputs(args, track_dir)
        wall0 = time.perf_counter()
        vehicle = load_vehicle(args.vehicle)
        track = load_track(track_dir, vehicle=vehicle)
        _check_size(args, track)
        model = VehicleModel(vehicle, track)
        if args.map is not None:
            from ..sensors.logmap import LoggerMap

            lmap = LoggerMap.load(args.map)
        build = time.perf_counter() - wall0
        options = SolverOptions(physical_check="warn" if args.allow_lift_off else "error")
        result = simulate(model, t_end=args.t_end, dt=args.dt, options=options,
                          progress=not args.quiet and sys.stderr.isatty())
    except InputError as exc:
        return fail(str(exc))
    except SimulationError as exc:
        from ..io.outputs import raise_if_signalled

        raise_if_signalled()        # a signal inside IDAS's callbacks comes back as a failed step: no partial file
        if exc.partial is not None and len(exc.partial):
            # never over --out: a good earlier result there stays
            partial_path = partial_path_for(args.out)
            exc.partial.to_csv(partial_path)
            print(f"partial run ({len(exc.partial)} rows, t = {exc.partial.t[0]:.3f} .. {exc.partial.t[-1]:.3f} s) "
                  f"written to {partial_path}; {args.out} was not written", file=sys.stderr)
        return fail(exc, 3)
    tw = time.perf_counter()
    _write_outputs(args, model, result, track_dir, vehicle, lmap)
    _print_summary(args, track_dir, result, build, time.perf_counter() - tw)
    return 0


def _write_outputs(args: argparse.Namespace, model, result, track_dir: Path, vehicle, lmap) -> None:
    """--out (the run, or with --map the logger's file) with its provenance, the sensors' columns, --mat."""
    from ..io.track_files import TRACK_INPUT, TRACK_IRR, VEL_PROFILE

    provenance = {"inputs": {"track_input": track_dir / TRACK_INPUT, "track_irregularities": track_dir / TRACK_IRR,
                             "velocity_profile": track_dir / VEL_PROFILE, "vehicle": vehicle.source},
                  "options": {"t_end": args.t_end, "dt": args.dt, "sensors": args.sensors, "noise": args.noise},
                  "seeds": {"sensor_noise": args.seed} if args.noise else {}}
    if args.sensors:
        from ..sensors import add_sensor_columns, write_measurements

        add_sensor_columns(model, result, noise=args.noise, seed=args.seed)
        if lmap is not None:
            write_measurements(result, args.out, map=lmap, provenance=provenance)
    if lmap is None:
        result.to_csv(args.out, provenance=provenance)
    if args.mat:
        result.to_mat(args.mat)


def _print_summary(args: argparse.Namespace, track_dir: Path, result, build: float, write: float) -> None:
    """The run's two lines on stdout: what was written, and where the wall time went."""
    st = result.stats
    compile_s = st.get("compile_time", 0.0)
    # a compilation that began before the simulator's build (the model's, on another thread) is counted in
    # compile_time but not in build_time: never a negative setup time
    setup = max(0.0, st.get("build_time", 0.0) - compile_s)
    print(f"track {track_dir}: {len(result)} rows, t = {result.t[0]:.3f} .. {result.t[-1]:.3f} s -> {args.out}")
    print(f"wall time {build + setup + compile_s + st['wall_time'] + write:.2f} s: build {build + setup:.2f} s, "
          f"compile {compile_s:.2f} s, integrate {st['wall_time']:.2f} s, write {write:.2f} s; "
          f"IDAS steps {st['steps']}, max |C| {st['max_position_residual']:.2e} m, "
          f"max |dC/dt| {st['max_velocity_residual']:.2e} m/s")


def partial_path_for(out: Path) -> Path:
    """Where a failed run's rows go: ``<name>.partial.csv`` next to ``out`` (``run.csv`` -> ``run.partial.csv``)."""
    out = Path(out)
    stem = out.name[:-4] if out.name.lower().endswith(".csv") else out.name
    return out.with_name(f"{stem}.partial.csv")


def _check_outputs(args: argparse.Namespace, track_dir: Path) -> None:
    """Before any work: --out, its sidecar, the partial file and its sidecar, and --mat writable, distinct, and
    none of the inputs."""
    from ..io.outputs import check_outputs
    from ..io.sidecar import sidecar_path

    inputs = [args.vehicle, args.map, *track_inputs(track_dir)]
    partial = partial_path_for(args.out)
    check_outputs([("--out", args.out), ("--out's sidecar", sidecar_path(args.out)),
                   ("--out's partial file (written if the run fails)", partial),
                   ("the partial file's sidecar", sidecar_path(partial)), ("--mat", args.mat)], inputs)


def _check_size(args: argparse.Namespace, track) -> None:
    """Refuse a run whose CSV would exceed the size limit (unless --force), before it starts."""
    from ..io.outputs import check_size
    from ..simulation import RUN_COLUMNS

    t0, t1 = track.t_range
    # A t_end past the profile is the simulator's refusal, with its own message.
    t_end = t1 if args.t_end is None else min(args.t_end, t1)
    rows = max(t_end - t0, 0.0) / args.dt + 1
    if t_end > t0 and args.dt > t_end - t0:
        raise InputError(f"--dt {args.dt:g} s is longer than the run ({t_end - t0:.6g} s from t = {t0:.6g} s): it "
                         "would write a single row; give a smaller --dt")
    columns = len(RUN_COLUMNS) + (9 if args.sensors else 0)
    check_size(rows * columns * CSV_BYTES_PER_VALUE, f"--dt {args.dt:g} s over {t_end - t0:.6g} s ({rows:.3g} rows)",
               args.force, "use a larger --dt or a smaller --t-end")

