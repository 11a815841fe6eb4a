"""``auscultador identify``: estimate the track's irregularities from a run's sensor channels (issue 5)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..errors import AuscultadorError, InputError, SimulationError
from ._args import bounded_float, bounded_int, fail, finite_float, track_inputs

#: Rates ``--resample`` accepts, Hz: below 20 Hz the IMU no longer resolves the vehicle's motion (the guide's
#: yaw and roll modes reach 5 Hz), above 2 kHz a record of a minute outgrows the estimation's memory.
RESAMPLE_HZ = (20.0, 2000.0)
#: ``--follow``'s defaults: rows written 10 m behind the vehicle, an update per metre driven at most, a file that
#: has not grown for 10 s has ended (a logger writes every ~0.1 s), windows from 8 m behind the last row written,
#: an update at most every 2 of the last one's wall times of record (half the machine left to the logger).
# 10 m: the streamed 0.3–2.5 m band is then within 0.1–0.2 band σ of the whole record's answer at the 95th
# percentile (0.4–0.7 at most) on 300 m at 1.8 m/s; with 3 m, 0.25–0.43 (1.1–2.1) (benchmarks/README, follow.py)
FOLLOW_LAG, FOLLOW_EVERY, FOLLOW_IDLE, FOLLOW_BURN_IN, FOLLOW_PACE, FOLLOW_BLEND = 10.0, 1.0, 10.0, 8.0, 2.0, 2.5


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``identify`` subcommand."""
    p = sub.add_parser("identify", help="estimate the irregularities from measured sensor channels",
                       description="Estimate alignment, cross level, gauge and vertical profile from the nine "
                                   "sensor columns of a run (t, imu_ax..imu_wz, lvdt, inclinometer, encoder), "
                                   "given the design geometry (DIR/trackInput.txt) and G2's arc length at t=0. "
                                   "The run must start at rest at the --start mark, and the first metre ahead of "
                                   "that mark (--calibration-length) must be a calibration section without "
                                   "irregularities: that is what makes the sensor biases, estimated jointly, "
                                   "observable.")
    p.add_argument("--measurements", type=Path, required=True,
                   help="sensor record: CSV (',' ';' or tab), MATLAB .mat (v5, v7.3) or HDF5; without --map the "
                        "columns t, imu_ax..imu_wz, lvdt, inclinometer, encoder in SI units")
    p.add_argument("--map", type=Path, default=None, metavar="MAP.toml",
                   help="logger map: source column, unit, sign and time offset of each channel "
                        "(example: models/logger_map_example.toml)")
    p.add_argument("--resample", nargs="?", const=True, default=False,
                   type=bounded_float(*RESAMPLE_HZ, " Hz"), metavar="HZ",
                   help="interpolate a non-uniform or gapped record onto a uniform grid (at HZ; default: the "
                        "median step)")
    p.add_argument("--track", type=Path, required=True, help="folder holding the design trackInput.txt")
    p.add_argument("--start", type=finite_float, default=None,
                   help="arc length S0 of G2 at t = 0, m (default: the profile's first s if DIR has one)")
    p.add_argument("--start-sigma", type=bounded_float(1e-6, 10.0, " m"), default=None, metavar="M",
                   help="tolerance (1 sigma) of --start, m (default: the vehicle file's encoder_offset_sigma, "
                        "0.05): the start's error is estimated with the encoder's scale")
    p.add_argument("--marks", type=Path, default=None, metavar="FILE",
                   help="known positions: CSV with s (G2's arc length, m) and t (s) or encoder (m), optionally "
                        "sigma (m, default 0.005); they tie the encoder's scale and offset to the track")
    p.add_argument("--encoder", choices=("auto", "estimate", "trust"), default="auto",
                   help="the encoder's scale and start error: auto (estimated, and taken as exact where they "
                        "are within 3 sigma of a true reading and the data favour one; default), estimate "
                        "(always), trust (never)")
    p.add_argument("--delay", choices=("auto", "estimate", "none"), default="auto",
                   help="the logger's delay of the analog channels against the encoder (an anti-alias filter): "
                        "auto (default: estimated, and taken as none unless it is 2 sigma above zero), "
                        "estimate, or none")
    p.add_argument("--held-sigma", choices=("full", "odds"), default="full",
                   help="what sigma carries of a parameter the auto tests took as exact (encoder, delay): full "
                        "(default: its whole miss under the test's posterior) or odds (that miss times the "
                        "posterior probability that the exact value is wrong: honest where it is right, too "
                        "narrow where a worn wheel could not be told from a true one)")
    p.add_argument("--held-value", choices=("averaged", "nominal"), default="averaged",
                   help="where the auto test holds an encoder it cannot tell from a true one: averaged (default: "
                        "the posterior mean over both hypotheses, the reading weighted by the odds of a worn "
                        "wheel) or nominal (scale 1, offset 0)")
    p.add_argument("--estimate-scale-factors", action="store_true",
                   help="also estimate the scale factors of imu_ax, imu_az and imu_wy (held at 1 by default: on "
                        "a level straight they trade with the encoder's scale, a bias and the vertical profile's "
                        "amplitude)")
    p.add_argument("--out", type=Path, default=Path("est.csv"), help="output CSV (default est.csv)")
    p.add_argument("--vehicle", type=Path, default=None, help="nominal vehicle file")
    p.add_argument("--uncertainty", type=Path, default=None,
                   help="also write each irregularity's posterior standard deviation (1 sigma), same header and "
                        "grid as --out")
    p.add_argument("--knot-spacing", type=finite_float, default=None,
                   help="B-spline knot spacing of the estimate, m (0.01 .. 0.5)")
    p.add_argument("--prior", default=None,
                   help="track class of the prior: erri_b176_low, erri_b176_high (default), fra_1 .. fra_6")
    p.add_argument("--wavelength-max", type=finite_float, default=None, metavar="M",
                   help="longest wavelength the track's irregularities reach, m on the scale track (default 20, "
                        "EN 13848's D3 limit of 200 m at 1:10); the prior's long-wave limits follow from it")
    p.add_argument("--prior-amplitude", type=finite_float, default=None,
                   help="fixed factor on the prior's amplitude (default: estimated from the data)")
    p.add_argument("--calibration-length", type=finite_float, default=None,
                   help="arc length ahead of --start known to be free of irregularities, m (default 1)")
    p.add_argument("--max-iterations", type=bounded_int(1, 100), default=None,
                   help="most Gauss-Newton iterations (default 6)")
    p.add_argument("--skip-checks", action="append", default=None, metavar="NAME",
                   help="pass over a pre-check of the record (repeatable or comma-separated): rest (starts at "
                        "rest), accel-units (|f| at rest is g), time-units (a plausible speed), yaw (yaw rate "
                        "follows the design curvature from --start), lift-off, signs (imu_wy's sign against "
                        "the vertical motion), or all")
    p.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="also write a survey report (figures, EN 13848-style indices, index.html, the "
                        "interactive survey.html and summary.json) into DIR")
    from .report import add_report_options

    add_report_options(p)
    p.add_argument("--follow", action="store_true",
                   help="read a record that is still being written (a CSV file that grows, or standard input "
                        "with --measurements -, header first) and append each stretch's estimate (and sigma) to "
                        "--out once the vehicle is --lag metres past it; when the record ends, --out is replaced "
                        "by the whole record's estimate (what identify without --follow writes)")
    p.add_argument("--lag", type=bounded_float(0.0, 1000.0, " m"), default=FOLLOW_LAG, metavar="M",
                   help=f"with --follow: how far behind the vehicle a row is written, m (default {FOLLOW_LAG:g})")
    p.add_argument("--every", type=bounded_float(0.05, 1000.0, " m"), default=FOLLOW_EVERY, metavar="M",
                   help=f"with --follow: least distance driven between two updates, m (default {FOLLOW_EVERY:g})")
    p.add_argument("--burn-in", type=bounded_float(0.0, 1000.0, " m"), default=FOLLOW_BURN_IN, metavar="M",
                   help="with --follow: a window of the record is estimated from where G2 was M metres behind the "
                        f"last row written (default {FOLLOW_BURN_IN:g}; benchmarks/README, follow.py)")
    p.add_argument("--pace", type=bounded_float(0.0, 100.0, ""), default=FOLLOW_PACE, metavar="X",
                   help="with --follow: the next update waits for X times the last one's wall time of record "
                        f"(default {FOLLOW_PACE:g}: updates take at most 1/X of the record time; 0: back to back)")
    p.add_argument("--blend", type=bounded_float(0.0, 100.0, " m"), default=FOLLOW_BLEND, metavar="M",
                   help="with --follow: an update's first M metres of rows are faded in from the last update's "
                        f"estimate of them, so the series has no steps (at most --lag; default {FOLLOW_BLEND:g})")
    p.add_argument("--idle", type=bounded_float(0.1, 86400.0, " s"), default=FOLLOW_IDLE, metavar="S",
                   help="with --follow: a file that has not grown for S seconds has ended (default "
                        f"{FOLLOW_IDLE:g}; standard input ends at its end)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``identify``: every input and output checked, then the pre-checks of the record, then the
    estimation; a fit that failed is exit 3 with its estimate only in ``<out>.partial.csv``. With ``--follow``,
    the record is estimated as it grows (:func:`_follow`), then as a whole."""
    if args.follow:
        return _follow(args)
    if str(args.measurements) == "-":
        return fail(InputError("--measurements -: standard input is read with --follow"))
    return _run_whole(args)


def _run_whole(args: argparse.Namespace, follow_stats: dict | None = None) -> int:
    """The whole record's estimation (``follow_stats``: what ``--follow`` did before, for the sidecar)."""
    from dataclasses import replace

    import numpy as np

    from ..identification import Measurements, identify
    from ..identification.checks import precheck
    from ..identification.record import FitFailedError, check_advance, provenance, write_outcome
    from ..io.track_files import TRACK_INPUT, read_track_input
    from ..vehicle.parameters import load_vehicle

    try:
        inputs, start = _check_inputs(args)
        opts = _options(args)
        skip = _skip_checks(args)
        # the report draws the ±2σ band
        opts = replace(opts, uncertainty=args.uncertainty is not None or args.report is not None)
        limits = None
        if args.report is not None:
            from ..report import parse_formats
            from ..report.indices import SurveyLimits

            parse_formats(args.format)
            limits = SurveyLimits.load(args.limits)
        elif args.limits is not None:
            raise InputError("--limits is used by the report: pass --report DIR too", args.limits)
        _check_outputs(args, inputs)
        vehicle = load_vehicle(args.vehicle)
        design = read_track_input(args.track / TRACK_INPUT)
        meas = Measurements.from_file(args.measurements, map=args.map, resample=args.resample)
        if args.resample and meas.source["largest_step"] > 5 * meas.source["median_step"]:
            print(f"warning: {args.measurements}: resampling bridges a gap of {meas.source['largest_step']:.4g} s "
                  "by linear interpolation", file=sys.stderr)
        advance = check_advance(meas, args.measurements, args.calibration_length)
        precheck(meas, design, start, vehicle, skip, path=args.measurements)
        if limits is not None:
            from ..report.inputs import check_limits_for_grid

            # the estimate's grid is 1 cm over (about) the encoder's advance
            check_limits_for_grid(limits, np.array([start, start + advance]), 0.01, args.limits)
        marks = None
        if args.marks is not None:
            from ..identification.marks import Marks

            enc = np.asarray(meas.channels["encoder"], dtype=float)
            marks = Marks.read(args.marks, meas.t, enc - enc[np.isfinite(enc)][0])
        # (marks only when given: the identify of a study or a test may be a plain function of the older form)
        result = identify(meas, args.track, start, vehicle=vehicle, options=opts,
                          **({"marks": marks} if marks is not None else {}))
    except InputError as exc:
        return fail(exc)
    except np.linalg.LinAlgError as exc:
        # a singular system: the record says nothing about some unknown (a channel of the wrong sign or scale
        # the pre-checks could not see, a run too short for the knots)
        return fail(f"the estimation's linear system is singular ({exc}): nothing was written; check the record's "
                    "channels (units, signs: the map), --knot-spacing and the run's length", 3)
    except SimulationError as exc:
        from ..io.outputs import raise_if_signalled

        raise_if_signalled()
        # the simulator's hint speaks of its own partial rows, which identify does not write
        first = str(exc).split("\nhint:")[0]
        return fail(f"the estimation's nominal run failed ({first}); nothing was written (check the record's "
                    "units and map, --track and --start)", 3)
    from ..io.outputs import raise_if_signalled

    raise_if_signalled()            # a nominal run stopped by a signal is not a failed fit: no partial file
    # the campaigns of `batch` write their logs' files (or a failed fit's partial file) through the same calls
    sidecar = provenance(meas, args.measurements, args.map, args.track, vehicle.source, opts, start, args.resample,
                         skip)
    # where σ went, so that `report est.csv` finds it
    sidecar["options"]["uncertainty_file"] = None if args.uncertainty is None else args.uncertainty.resolve()
    if follow_stats is not None:
        result.stats["follow"] = follow_stats
    try:
        fit_warnings = write_outcome(result, args.out, args.uncertainty, sidecar)
    except FitFailedError as exc:
        return fail(f"{exc} (check the record's units, map, --track and --start)", 3)
    for text in fit_warnings:
        print(f"warning: {text} (recorded in {args.out}.json)", file=sys.stderr)
    _print_summary(result, args)
    _print_trust(vehicle, result.stats.get("cruise_speed"))
    if args.report is not None:
        from ..report import write_report

        try:
            page = write_report(result, args.report, vehicle=vehicle, design=args.track, measurements=meas,
                                start=start, limits=limits, formats=args.format, dpi=args.dpi,
                                estimate_path=args.out, provenance=sidecar)
        except InputError as exc:
            return fail(exc)
        except AuscultadorError as exc:      # e.g. the residuals' nominal run failed: the estimate is saved
            return fail(f"the report failed ({exc}); the estimate is in {args.out}", 3)
        print(f"report: {page}")
    return 0


def _follow(args: argparse.Namespace) -> int:
    """``--follow``: the record estimated as it grows (:mod:`auscultador.identification.follow`), each update's
    rows appended to ``--out`` (and ``--uncertainty``) and flushed; when the record ends, the whole record's
    estimation (:func:`_run_whole`) replaces them. A record read from standard input is kept as
    ``<out>.record.csv``."""
    import logging
    import shutil
    import tempfile
    from dataclasses import replace

    import numpy as np

    from ..identification import Measurements, identify
    from ..identification.checks import precheck
    from ..identification.estimator import Identifier, estimate_undoing_slips
    from ..identification.follow import Follower, follow_record, window_options
    from ..identification.result import ESTIMATE_COLUMNS
    from ..identification.sensor_model import I_ENC_OFFSET, I_ENC_SCALE
    from ..io.growing import GrowingRecord
    from ..io.track_files import TRACK_INPUT, read_track_input
    from ..vehicle.parameters import load_vehicle

    stdin = str(args.measurements) == "-"
    kept = record_path_for(args.out) if stdin else None
    try:
        inputs, start = _check_inputs(args)
        opts = _options(args)
        opts = replace(opts, uncertainty=args.uncertainty is not None or args.report is not None)
        skip = _skip_checks(args)
        _check_outputs(args, inputs, [("the record read from standard input", kept)] if stdin else [])
        vehicle = load_vehicle(args.vehicle)
        design = read_track_input(args.track / TRACK_INPUT)
        scratch = Path(tempfile.mkdtemp(prefix=".follow-", dir=Path(args.out).resolve().parent))
        record = GrowingRecord(None if stdin else args.measurements, kept or scratch / "record.csv",
                               idle=args.idle)
    except InputError as exc:
        return fail(exc)
    name = "<stdin>" if stdin else args.measurements
    prefix_opts = replace(opts, verbose=False)     # an update's progress lines would drown the rows written
    checked = []
    log = logging.getLogger("auscultador.follow")

    def marks_within(meas, window: bool = False):
        """The marks passed by the end of ``meas`` (and, for a window, after its start), or ``None``: an encoder
        reading counts from the record's first."""
        if args.marks is None:
            return None
        from ..identification.marks import Marks

        enc = np.asarray(meas.channels["encoder"], dtype=float)
        marks = Marks.read(args.marks, meas.t, enc - follower.encoder_start, beyond_ok=True, before_ok=window)
        return marks if len(marks) else None

    def estimate(meas):
        if not checked:
            checked.append(True)
            try:
                precheck(meas, design, start, vehicle, skip, path=name)
            except InputError as exc:
                log.warning("follow: the record's first %.1f s fail a pre-check (the whole record decides): %s",
                            meas.t[-1], exc)
        marks = marks_within(meas)
        return identify(meas, args.track, start, vehicle=vehicle, options=prefix_opts,
                        **({"marks": marks} if marks is not None else {}))

    def window(meas, s_a, prior):
        wopts = window_options(prefix_opts, prior)
        marks = marks_within(meas, window=True) if prior.free[[I_ENC_SCALE, I_ENC_OFFSET]].all() else None
        return estimate_undoing_slips(
            lambda m: Identifier(vehicle, design, s_a, m, wopts, source=args.track, marks=marks,
                                 sensor_prior=prior), meas, wopts.undo_slips)

    follower = Follower(estimate, lag=args.lag, every=args.every, calibration_length=opts.calibration_length,
                        window=window, burn_in=args.burn_in, pace=args.pace, blend=args.blend)
    files: dict = {}

    def on_update(upd) -> None:
        if "out" not in files:
            files["out"] = open(args.out, "w", encoding="utf-8")     # noqa: SIM115 (closed below)
            files["out"].write(",".join(ESTIMATE_COLUMNS) + "\n")
        if upd.sigma is not None and args.uncertainty is not None and "sigma" not in files:
            files["sigma"] = open(args.uncertainty, "w", encoding="utf-8")     # noqa: SIM115
            files["sigma"].write(",".join(upd.sigma_columns) + "\n")
        for key, values in (("out", upd.estimate), ("sigma", upd.sigma)):
            if key in files and values is not None and len(upd.s):
                np.savetxt(files[key], np.column_stack([upd.s, values]), delimiter=",", fmt="%.12g")
                files[key].flush()
        if not args.quiet:
            done = f"s <= {upd.s[-1]:.2f} m written" if len(upd.s) else "nothing new written"
            print(f"follow: t = {upd.record_time:.1f} s, front wheels at s = {upd.s_vehicle:.2f} m: {done} "
                  f"(update {upd.wall_s:.1f} s" + ("" if upd.converged else ", not converged") + ")", flush=True)

    record.start()
    try:
        follow_record(record, follower, lambda p: Measurements.from_file(p, map=args.map, resample=args.resample),
                      scratch / "prefix.csv", on_update, source=name, tails=not args.resample)
    except InputError as exc:
        return fail(exc)
    except KeyboardInterrupt:
        where = f"; the record so far is in {kept}" if kept else ""
        return fail(f"interrupted: the rows written so far are in {args.out}{where}", 130)
    finally:
        for f in files.values():
            f.close()
        shutil.rmtree(scratch, ignore_errors=True)
    summary = follower.summary()
    if summary["kept_up"] is False:
        print(f"warning: --follow fell behind the vehicle (at most {summary['max_behind_m']:.1f} m behind, "
              f"--lag {args.lag:g} m; updates took {1 / summary['margin_median']:.2f} of the record time they "
              "added)", file=sys.stderr)
    if stdin:
        args.measurements = kept
    code = _run_whole(args, follow_stats=summary)
    if code != 0 and Path(args.out).exists() and "out" in files:
        # the whole record's fit failed: what was written while following is not its estimate
        streamed = Path(args.out).with_name(Path(args.out).stem + ".streamed.csv")
        Path(args.out).replace(streamed)
        print(f"the rows written while following are in {streamed}", file=sys.stderr)
    return code


def record_path_for(out: Path) -> Path:
    """Where ``--follow --measurements -`` keeps the record it read: ``<name>.record.csv`` next to ``out``."""
    out = Path(out)
    stem = out.name[:-4] if out.name.lower().endswith(".csv") else out.name
    return out.with_name(f"{stem}.record.csv")


def partial_path_for(out: Path) -> Path:
    """Where a failed fit's estimate goes: ``<name>.partial.csv`` next to ``out`` (``est.csv`` ->
    ``est.partial.csv``)."""
    from ..identification.record import partial_path

    return partial_path(out)


def _skip_checks(args: argparse.Namespace) -> set[str]:
    """The names of ``--skip-checks`` (repeatable, comma-separated), each one of the pre-checks."""
    from ..identification.checks import CHECKS

    names = {n.strip() for item in (args.skip_checks or []) for n in item.split(",") if n.strip()}
    unknown = sorted(names - set(CHECKS) - {"all"})
    if unknown:
        raise InputError(f"--skip-checks: unknown check {unknown[0]!r} (one of {', '.join(CHECKS)}, or all)")
    return set(CHECKS) if "all" in names else names


def _check_outputs(args: argparse.Namespace, inputs: list, extra: list | None = None) -> None:
    """Before any work: every file the command may write (the estimate, σ, their sidecars, the partial estimate
    and its sidecar, the report's files, ``extra``'s ``(what, path)``) writable, none an input, no two the
    same."""
    from ..io.outputs import check_output_dir, check_outputs
    from ..io.sidecar import sidecar_path

    partial = partial_path_for(args.out)
    outputs = [("--out", args.out), ("--out's sidecar", sidecar_path(args.out)),
               ("--out's partial file (written if the fit fails)", partial),
               ("the partial file's sidecar", sidecar_path(partial)), *(extra or [])]
    if args.uncertainty is not None:
        outputs += [("--uncertainty", args.uncertainty), ("--uncertainty's sidecar", sidecar_path(args.uncertainty))]
    if args.report is not None:
        from ..report import report_files

        names = report_files(args.format)
        check_output_dir(args.report, names, "--report", [*inputs, args.limits])
        outputs += [(f"--report's {name}", args.report / name) for name in names]
    check_outputs(outputs, [*inputs, args.limits])


def _check_inputs(args: argparse.Namespace) -> tuple[list, float]:
    """The input files (refused when missing), the outputs checked against them, and the start mark: ``--start``
    or the track's velProfile's first s. Returns ``(inputs, start)``."""
    from ..io.track_files import TRACK_INPUT, VEL_PROFILE, read_vel_profile

    if not args.track.is_dir():
        raise InputError("--track: track folder not found", args.track)
    if not (args.track / TRACK_INPUT).is_file():
        raise InputError(f"--track: the folder has no {TRACK_INPUT} (the design geometry)", args.track)
    stream = str(args.measurements) == "-"
    if not stream and not args.measurements.exists():
        raise InputError("--measurements: file not found", args.measurements)
    if args.marks is not None and not args.marks.is_file():
        raise InputError("--marks: file not found", args.marks)
    if args.map is not None and not args.map.exists():
        raise InputError("--map: file not found", args.map)
    if args.limits is not None and not args.limits.exists():
        raise InputError("--limits: file not found", args.limits)
    inputs = [None if stream else args.measurements, args.map, args.vehicle, args.marks, *track_inputs(args.track)]
    start = args.start
    if start is None:
        prof = args.track / VEL_PROFILE
        if not prof.exists():
            raise InputError(f"--start is required: {args.track} has no {VEL_PROFILE} to take G2's arc "
                             "length at t = 0 from")
        start = float(read_vel_profile(prof)[0, 0])
    return inputs, start


def _options(args: argparse.Namespace):
    """The :class:`~auscultador.identification.IdentificationOptions` of the command line, each value checked."""
    from dataclasses import replace

    from ..identification import IdentificationOptions
    from ..identification.record import option_problem

    opts = IdentificationOptions(verbose=not args.quiet, start_sigma=args.start_sigma,
                                 estimate_encoder={"auto": "auto", "estimate": True, "trust": False}[args.encoder],
                                 estimate_delay={"auto": "auto", "estimate": True, "none": False}[args.delay],
                                 pinned_weight=args.held_sigma, pinned_value=args.held_value)
    if args.estimate_scale_factors:
        opts = replace(opts, hold_parameters=tuple(n for n in opts.hold_parameters if not n.startswith("scale_")))
    if args.marks is not None and args.encoder == "trust":
        raise InputError("--marks tie the encoder to the track: they need --encoder auto or estimate", args.marks)
    if args.wavelength_max is not None:
        if not (math.isfinite(args.wavelength_max) and 2.0 <= args.wavelength_max <= 1000.0):
            raise InputError(f"--wavelength-max must be within 2 .. 1000 m, got {args.wavelength_max}")
        opts = opts.for_track_wavelength_max(args.wavelength_max)
    # the ranges a campaign's options are checked against too (identification/record.py)
    for name in ("knot_spacing", "max_iterations", "prior", "prior_amplitude", "calibration_length"):
        value = getattr(args, name)
        if value is not None:
            problem = option_problem(name, value, "--" + name.replace("_", "-"))
            if problem:
                raise InputError(problem)
            opts = replace(opts, **{name: value})
    return opts


def _print_summary(result, args: argparse.Namespace) -> None:
    """The estimate's rows and files, the solver's effort and the estimated sensor biases, on stdout."""
    st = result.stats
    print(f"{len(result.s)} rows, s = {result.s[0]:.3f} .. {result.s[-1]:.3f} m -> {args.out}"
          + (f" (1 sigma -> {args.uncertainty})" if args.uncertainty is not None else ""))
    print(f"wall time {st['wall_time']:.1f} s ({st['time_per_metre']:.2f} s per metre), "
          f"{len(st['iterations'])} Gauss-Newton iterations" + ("" if st["converged"] else " (not converged)"))
    if result.biases:
        sd = result.stats.get("bias_sigma", {})
        print("estimated sensor biases (± 1σ): " + ", ".join(
            f"{k} {v:+.4g}" + (f" ± {sd[k]:.2g}" if k in sd else "") for k, v in result.biases.items())
              + " (SI units)")
    est = {k: v for k, v in st.get("sensor_parameters", {}).items() if v.get("estimated")}
    if est:
        print("estimated sensor model (± 1σ): " + ", ".join(
            f"{k} {v['value']:.6g} ± {v['sigma']:.2g} {v['unit']}" for k, v in est.items()))
    enc = st.get("encoder")
    if enc and enc.get("pinned"):
        print(f"encoder: reads true (scale {enc['scale']:.5f} ± {enc['scale_sigma']:.2g}, start error "
              f"{enc['offset'] * 1e3:.1f} ± {enc['offset_sigma'] * 1e3:.1f} mm are within 3σ of it, z "
              f"{enc['z'][0]:.1f} and {enc['z'][1]:.1f}" + _odds_text(enc.get("log_odds_true"))
              + "): taken as exact")
    for slip in st.get("encoder_slips") or []:
        print(f"encoder slipped: {slip['ratio'] * 1e2:+.2f} ± {slip['ratio_sigma'] * 1e2:.2f} % over t = "
              f"{slip['t_start']:.2f} .. {slip['t_end']:.2f} s ({slip['excess_m'] * 1e3:+.1f} mm): taken out of "
              "its reading")
    pos = st.get("position_sigma")
    if pos:
        print(f"where the features stand (1σ, from the encoder's scale and start): {pos['start_m'] * 1e3:.1f} mm "
              f"at the start, {pos['middle_m'] * 1e3:.1f} mid-run, {pos['end_m'] * 1e3:.1f} at the end")
    fit = st.get("fit") or {}
    if fit:
        print("fit, whitened residual RMS per channel (1 = the vehicle file's noise; down-weighted/missing "
              "samples): " + ", ".join(f"{c} {f['rms']:.2f} ({f['downweighted']}/{f['missing']})"
                                       for c, f in fit.items()))


def _odds_text(log_odds) -> str:
    """", odds 9:1 for it" for a test's log posterior odds (nothing if the z-scores alone decided)."""
    if log_odds is None or not math.isfinite(log_odds):
        return ""
    odds = math.exp(min(log_odds, 50.0))
    return f", odds {odds:.2g}:1 for it" if odds >= 1 else f", odds 1:{1 / odds:.2g} against it"


def _print_trust(vehicle, speed) -> None:
    """Which wavelengths of each estimate the sensors resolve at the run's cruise speed."""
    if not speed or speed <= 0:
        return
    from ..observability import trustworthy_band

    bands = trustworthy_band(vehicle, speed)
    parts = []
    for name, b in bands.items():
        lo = f"<= {b.lo:.2g}" if b.open_lo else f"{b.lo:.2g}"
        hi = f">= {b.hi:.3g}" if b.open_hi else f"{b.hi:.3g}"
        parts.append(f"{name} {lo} .. {hi} m")
    print(f"trustworthy wavelengths at {speed:.2f} m/s: " + "; ".join(parts) + ". A constant offset and slope of "
          "alignment and vertical profile are not observable from inertial sensors: outside the band those "
          "estimates come from the prior (see `auscultador observability --speed V`).")
