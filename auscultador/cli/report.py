"""``auscultador report est.csv --out DIR [--truth trackIrr.txt]``: the survey report of an estimate (issue 13).

The estimate's sidecar (``est.csv.json``, written by ``identify``) names the measurements, map, design and
vehicle it came from; the handler returns 0 on success, 2 for a refused input, 3 if a computation failed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import AuscultadorError, InputError
from ._args import bounded_int, cannot_write, fail

#: Figure resolutions the report accepts (below 20 dpi matplotlib's text no longer fits the figure; above
#: 1200 a page of figures needs gigabytes).
DPI_RANGE = (20, 1200)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand."""
    p = sub.add_parser("report",
                       help="survey report of an estimate: figures, EN 13848-style indices, HTML, survey view",
                       description="Write the survey report of an estimate CSV (auscultador identify --out): "
                                   "the irregularities along the track with their trustworthy band, the sensor "
                                   "residuals, EN 13848-style indices on the 1:N track, and index.html. The "
                                   "inputs are found through the estimate's sidecar (est.csv.json).")
    p.add_argument("estimate", metavar="EST.csv", type=Path, help="estimate CSV written by identify")
    p.add_argument("--out", "-o", type=Path, default=Path("report"), metavar="DIR",
                   help="folder to write (default ./report)")
    p.add_argument("--truth", type=Path, default=None, metavar="trackIrr.txt",
                   help="true irregularities: adds the error band by band")
    p.add_argument("--track", type=Path, default=None, metavar="DIR",
                   help="design folder (default: the one in the estimate's sidecar)")
    p.add_argument("--uncertainty", type=Path, default=None, metavar="sigma.csv",
                   help="posterior σ table (identify --uncertainty): the ±2σ band and the exceedances' "
                        "probabilities (default: the one the estimate's sidecar names, if still there)")
    add_report_options(p)
    p.set_defaults(func=run)


def add_report_options(p: argparse.ArgumentParser) -> None:
    """``--limits``, ``--format``, ``--dpi``: shared by ``report`` and ``identify --report``."""
    p.add_argument("--limits", type=Path, default=None, metavar="LIMITS.toml",
                   help="report: track scale and alert/intervention limits "
                        "(example: models/survey_limits_example.toml)")
    p.add_argument("--format", default="png,pdf", help="report figure formats: png, pdf, svg, comma-separated "
                                                       "(default png,pdf)")
    p.add_argument("--dpi", type=bounded_int(*DPI_RANGE), default=150,
                   help=f"report figure resolution, {DPI_RANGE[0]}..{DPI_RANGE[1]} (default 150)")


def run(args: argparse.Namespace) -> int:
    """Handler of ``report``."""
    from ..io.outputs import check_output_dir
    from ..report import parse_formats, report_files, report_from_csv

    try:
        parse_formats(args.format)
        from ..io.sidecar import sidecar_path

        for what, path in (("estimate", args.estimate), ("--truth", args.truth), ("--limits", args.limits),
                           ("--uncertainty", args.uncertainty)):
            if path is not None and not Path(path).exists():
                raise InputError(f"{what}: file not found", path)
        check_output_dir(args.out, report_files(args.format, args.truth is not None), "--out",
                         [args.estimate, sidecar_path(args.estimate), args.truth, args.limits, args.uncertainty])
        page = report_from_csv(args.estimate, args.out, truth=args.truth, limits=args.limits, formats=args.format,
                               dpi=args.dpi, design=args.track, uncertainty=args.uncertainty)
    except InputError as exc:
        return fail(exc)
    except AuscultadorError as exc:
        return fail(exc, 3)
    except OSError as exc:
        return cannot_write(exc, args.out)
    print(f"wrote {page}")
    return 0
