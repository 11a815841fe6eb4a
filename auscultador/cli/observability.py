"""``auscultador observability --speed V``: what each sensor can see, by wavelength (issue 5, item 3).

Writes the gain / noise-floor plot of :func:`auscultador.plotting.plot_observability` and prints, per
irregularity, the trustworthy wavelength band and which sensor dominates where, and why a constant offset and
slope of the alignment and of the vertical profile are not observable from the inertial sensors.
With ``--bound`` it prints instead the Wiener (posterior) error bound per band of every irregularity
(:func:`auscultador.observability.wiener_bound`), and writes the plot only if ``--out`` is given.
The handler returns 0 on success and 2 for a refused input (``error: <message>`` on stderr).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ..io.track_files import MAX_SPEED
from ._args import cannot_write, fail


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``observability`` command.

    Parameters
    ----------
    subparsers
        The main parser's ``add_subparsers()`` object.

    Returns
    -------
    argparse.ArgumentParser
        The ``observability`` parser.
    """
    p = subparsers.add_parser(
        "observability", help="gain from each irregularity to each sensor by wavelength, and the trustworthy band",
        description="Linearize the model about straight, level cruise at --speed (AD on the model's graph), plot "
                    "the gain from each irregularity (alignment, cross level, gauge, vertical profile) to each "
                    "sensor against the wavelength with each sensor's noise floor, and print the wavelength band "
                    "each irregularity is resolved in.")
    p.add_argument("--speed", type=float, required=True, metavar="V",
                   help=f"cruise speed, m/s (up to {MAX_SPEED:g})")
    p.add_argument("--out", type=Path, default=None, metavar="PNG",
                   help="plot to write (default: observability.png; with --bound, no plot unless given)")
    p.add_argument("--vehicle", type=Path, default=None, metavar="FILE",
                   help="vehicle file (default: the thesis's vehicle)")
    p.add_argument("--threshold", type=float, default=None, metavar="M",
                   help="trustworthy if the best sensor's noise floor is at most this irregularity RMS per "
                        "third-octave band, m (default 1e-5)")
    p.add_argument("--bound", action="store_true",
                   help="print the Wiener (posterior) error bound per band (0.3-2.5 m, 2.5-7 m) of each "
                        "irregularity: the linearized gains, the vehicle file's sensor noise at --dt and --speed, "
                        "and the prior spectrum --prior; what no estimator from these sensors beats on average")
    p.add_argument("--prior", default="erri_b176_high", metavar="CLASS",
                   help="prior track spectrum of --bound: erri_b176_low, erri_b176_high, fra_1 .. fra_6, scaled "
                        "1:10 as the track builder's (default erri_b176_high)")
    p.add_argument("--amplitude-factor", type=float, default=1.0, metavar="F",
                   help="multiplies the prior's irregularities (as a track definition's amplitude_factor; default 1)")
    p.add_argument("--dt", type=float, default=0.01, metavar="S", help="sampling interval of the run, s (0.01)")
    p.set_defaults(func=handler)
    return p


def handler(args: argparse.Namespace) -> int:
    """Handler of ``observability``: write the plot, print the trustworthy bands (or the Wiener bound).

    Parameters
    ----------
    args
        Parsed arguments (``speed``, ``out``, ``vehicle``, ``threshold``, ``bound``, ``prior``,
        ``amplitude_factor``, ``dt``).

    Returns
    -------
    int
        0 on success, 2 for a refused input.
    """
    from .. import load_vehicle
    from .. import observability as ob
    from ..plotting.observability import plot_observability

    threshold = ob.DEFAULT_THRESHOLD if args.threshold is None else args.threshold
    bound = args.bound
    out = args.out if args.out is not None or bound else Path("observability.png")
    path = None
    try:
        if not (args.speed > 0 and args.speed <= MAX_SPEED):
            raise InputError(f"--speed must be a positive number of m/s up to {MAX_SPEED:g}, got {args.speed}")
        if not (threshold > 0 and threshold < float("inf")):
            raise InputError(f"--threshold must be positive, got {threshold}")
        from ..io.outputs import check_image_name, check_output

        if out is not None:
            check_image_name(out)
            check_output(out, "--out", [args.vehicle])
        vehicle = load_vehicle(args.vehicle)
        if bound:
            prior = args.prior
            if prior not in ob.PRIOR_CLASSES:
                raise InputError(f"--prior {prior!r} is not a prior class: choose one of {', '.join(ob.PRIOR_CLASSES)}")
            factor, dt = args.amplitude_factor, args.dt
            if not (factor > 0 and factor < float("inf")):
                raise InputError(f"--amplitude-factor must be a positive number, got {factor}")
            if not (dt > 0 and dt < float("inf")):
                raise InputError(f"--dt must be a positive number of s, got {dt}")
            text = ob.bound_summary(ob.wiener_bound(vehicle, args.speed, prior, amplitude_factor=factor, dt=dt))
        else:
            text = ob.summary(vehicle, args.speed, threshold=threshold)
        if out is not None:
            path = plot_observability(vehicle, args.speed, out, threshold=threshold)
    except InputError as exc:
        return fail(exc)
    except OSError as exc:
        return cannot_write(exc, out)
    print(text)
    if path is not None:
        print(f"wrote {path}")
    return 0
