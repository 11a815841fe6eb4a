"""``auscultador plot RUN.csv --out DIR``: the figures of a simulated run (issue 4), drawn by :mod:`..plotting`.

This module owns the command-line surface of the run plots only; the main CLI calls :func:`register`.
The handler returns 0 on success and 2 for a refused input (``error: <message>`` on stderr).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError
from ._args import bounded_int, cannot_write, fail, track_inputs


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``plot`` command.

    Parameters
    ----------
    subparsers
        The main parser's ``add_subparsers()`` object.

    Returns
    -------
    argparse.ArgumentParser
        The ``plot`` parser.
    """
    p = subparsers.add_parser("plot", help="draw a simulated run (figures 5.9-5.18 of the thesis) as PNG, PDF or SVG",
                              description="Draw a run CSV written by 'auscultador simulate': G2's trajectory, "
                                          "the angles of bodies 2 and 3, w against the gauge, phi3 against the "
                                          "cross level, the guide's yaw and pitch deviations, the constraint "
                                          "residuals and the multipliers, as PNG files in DIR.")
    p.add_argument("run", metavar="RUN.csv", type=Path, help="run CSV (auscultador simulate --out)")
    p.add_argument("--out", "-o", required=True, type=Path, metavar="DIR", help="folder to write (created if needed)")
    p.add_argument("--track", type=Path, default=None, metavar="DIR",
                   help="track folder the run was simulated on (default: the shipped default track)")
    p.add_argument("--vehicle", type=Path, default=None, metavar="FILE",
                   help="vehicle file the run was simulated with (default: the thesis's vehicle)")
    p.add_argument("--format", choices=("png", "pdf", "svg"), default="png", help="figure format (default png)")
    from .report import DPI_RANGE

    p.add_argument("--dpi", type=bounded_int(*DPI_RANGE), default=120,
                   help=f"figure resolution, {DPI_RANGE[0]}..{DPI_RANGE[1]} (default 120)")
    p.add_argument("--animate", action="store_true",
                   help="also write vehicle.gif, the vehicle seen from above and from behind (needs pillow)")
    p.set_defaults(func=handler)
    return p


def handler(args: argparse.Namespace) -> int:
    """Handler of ``plot``: read the run, load track and vehicle, write the PNGs and print their paths.

    Parameters
    ----------
    args
        Parsed arguments (``run``, ``out``, ``track``, ``vehicle``, ``animate``).

    Returns
    -------
    int
        0 on success, 2 for a refused input.
    """
    from .. import load_track, load_vehicle
    from ..io.outputs import check_output_dir
    from ..model import VehicleModel
    from ..plotting import FIGURES, constraint_residuals, plot_run
    from ..simulation import SimulationResult

    try:
        if args.dpi <= 0:
            raise InputError(f"--dpi must be positive, got {args.dpi}")
        if args.track is None:
            from ..trackbuilder import default_track_dir

            track_dir = default_track_dir()
        else:
            track_dir = args.track
        names = [f"{n}.{args.format}" for n in FIGURES] + (["vehicle.gif"] if args.animate else [])
        check_output_dir(args.out, names, "--out", [args.run, args.vehicle, *track_inputs(track_dir)])
        result = SimulationResult.from_csv(args.run)
        vehicle = load_vehicle(args.vehicle)
        track = load_track(track_dir, vehicle=vehicle)
        model = VehicleModel(vehicle, track)
        files = plot_run(result, track, args.out, model=model, animate=args.animate, dpi=args.dpi,
                         fmt=args.format)
        worst = float(np.abs(constraint_residuals(result, model)[0]).max())
    except InputError as exc:
        return fail(exc)
    except OSError as exc:
        return cannot_write(exc, args.out)
    for f in files:
        print(f"wrote {f}")
    if worst > 1e-6:
        print(f"warning: the run's constraint residuals reach {worst:.3g} m on this track and vehicle: are they the "
              "ones the run was simulated with? (--track, --vehicle)", file=sys.stderr)
    return 0
