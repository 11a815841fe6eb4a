"""``auscultador identify``: estimate the track's irregularities from a run's sensor channels (issue 5)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..errors import AuscultadorError, InputError
from ._args import fail, finite_float, track_inputs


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
    p.add_argument("--resample", nargs="?", const=True, default=False, type=float, metavar="HZ",
                   help="interpolate a non-uniform or gapped record onto a uniform grid (at HZ; default: the "
                        "median step)")
    p.add_argument("--track", type=Path, required=True, help="folder holding the design trackInput.txt")
    p.add_argument("--start", type=finite_float, default=None,
                   help="arc length S0 of G2 at t = 0, m (default: the profile's first s if DIR has one)")
    p.add_argument("--out", type=Path, default=Path("est.csv"), help="output CSV (default est.csv)")
    p.add_argument("--vehicle", type=Path, default=None, help="nominal vehicle file")
    p.add_argument("--uncertainty", type=Path, default=None,
                   help="also write each irregularity's posterior standard deviation (1 sigma), same header and "
                        "grid as --out")
    p.add_argument("--knot-spacing", type=float, default=None,
                   help="B-spline knot spacing of the estimate, m (0.01 .. 0.5)")
    p.add_argument("--prior", default=None,
                   help="track class of the prior: erri_b176_low, erri_b176_high (default), fra_1 .. fra_6")
    p.add_argument("--wavelength-max", type=float, default=None, metavar="M",
                   help="longest wavelength the track's irregularities reach, m on the scale track (default 20, "
                        "EN 13848's D3 limit of 200 m at 1:10); the prior's long-wave limits follow from it")
    p.add_argument("--prior-amplitude", type=float, default=None,
                   help="fixed factor on the prior's amplitude (default: estimated from the data)")
    p.add_argument("--calibration-length", type=float, default=None,
                   help="arc length ahead of --start known to be free of irregularities, m (default 1)")
    p.add_argument("--max-iterations", type=int, default=None, help="most Gauss-Newton iterations (default 6)")
    p.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="also write a survey report (figures, EN 13848-style indices, index.html, the "
                        "interactive survey.html and summary.json) into DIR")
    from .report import add_report_options

    add_report_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``identify``."""
    from dataclasses import replace

    from ..identification import Measurements, identify
    from ..identification.record import check_advance, provenance, write_estimate
    from ..vehicle.parameters import load_vehicle

    try:
        inputs, start = _check_inputs(args)
        opts = _options(args)
        # the report draws the ±2σ band
        opts = replace(opts, uncertainty=args.uncertainty is not None or args.report is not None)
        if args.report is not None:
            from ..io.outputs import check_output_dir
            from ..report import parse_formats, report_files

            parse_formats(args.format)
            if args.dpi <= 0:
                raise InputError(f"--dpi must be positive, got {args.dpi}")
            check_output_dir(args.report, report_files(args.format), "--report", [*inputs, args.limits])
        vehicle = load_vehicle(args.vehicle)
        meas = Measurements.from_file(args.measurements, map=args.map, resample=args.resample)
        if args.resample and meas.source["largest_step"] > 5 * meas.source["median_step"]:
            print(f"warning: {args.measurements}: resampling bridges a gap of {meas.source['largest_step']:.4g} s "
                  "by linear interpolation", file=sys.stderr)
        check_advance(meas, args.measurements)
        result = identify(meas, args.track, start, vehicle=vehicle, options=opts)
    except InputError as exc:
        return fail(exc)
    # the campaigns of `batch` write their logs' files through the same two calls
    sidecar = provenance(meas, args.measurements, args.map, args.track, vehicle.source, opts, start, args.resample)
    # where σ went, so that `report est.csv` finds it
    sidecar["options"]["uncertainty_file"] = None if args.uncertainty is None else args.uncertainty.resolve()
    write_estimate(result, args.out, args.uncertainty, sidecar)
    _print_summary(result, args)
    _print_trust(vehicle, result.stats.get("cruise_speed"))
    if args.report is not None:
        from ..report import write_report

        try:
            page = write_report(result, args.report, vehicle=vehicle, design=args.track, measurements=meas,
                                start=start, limits=args.limits, formats=args.format, dpi=args.dpi,
                                estimate_path=args.out, provenance=sidecar)
        except InputError as exc:
            return fail(exc)
        except AuscultadorError as exc:      # e.g. the residuals' nominal run failed: the estimate is saved
            return fail(f"the report failed ({exc}); the estimate is in {args.out}", 3)
        print(f"report: {page}")
    return 0


def _check_inputs(args: argparse.Namespace) -> tuple[list, float]:
    """The input files (refused when missing), the outputs checked against them, and the start mark: ``--start``
    or the track's velProfile's first s. Returns ``(inputs, start)``."""
    from ..io.outputs import check_output
    from ..io.track_files import TRACK_INPUT, VEL_PROFILE, read_vel_profile

    if not args.track.is_dir():
        raise InputError("--track: track folder not found", args.track)
    if not (args.track / TRACK_INPUT).is_file():
        raise InputError(f"--track: the folder has no {TRACK_INPUT} (the design geometry)", args.track)
    if not args.measurements.exists():
        raise InputError("--measurements: file not found", args.measurements)
    inputs = [args.measurements, args.map, args.vehicle, *track_inputs(args.track)]
    out = check_output(args.out, "--out", inputs)
    if args.uncertainty is not None and check_output(args.uncertainty, "--uncertainty", inputs) == out:
        raise InputError("--uncertainty and --out are the same file", args.uncertainty)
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

    opts = IdentificationOptions(verbose=not args.quiet)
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
