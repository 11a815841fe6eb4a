"""``auscultador batch``: a study of many runs on Dask (issue 14), or a campaign of recorded logs to identify
(issue 20), and ``batch plot`` of its summary.

``auscultador batch STUDY.toml --out DIR [--scheduler ADDRESS] [--workers N]`` runs the study's cases not yet
complete in DIR (a ``LocalCluster`` by default, or a running ``dask scheduler``); a file of ``[[log]]`` tables
(:mod:`auscultador.study.campaign`) identifies each log as a task instead; ``auscultador batch plot DIR``
draws each figure of the summary against each swept axis. Exit codes: 0 every case done, 3 some case failed
(recorded in the summary), 2 refused input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError
from ._args import fail


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``batch`` subcommand."""
    p = sub.add_parser("batch", help="run a study (many cases) or a campaign of logs on Dask; 'batch plot DIR' "
                                     "for its figures",
                       description="Run a study file's cases on Dask, resumably: `batch STUDY.toml --out DIR "
                                   "[--scheduler ADDRESS] [--workers N]`; a campaign file ([[log]] tables: name, "
                                   "measurements, track, start, optional map and options) identifies each "
                                   "recorded log as a task. With no --scheduler a LocalCluster "
                                   "(one worker process per core) runs on this machine. `batch plot DIR "
                                   "[--figure F] [--axis A]` draws the summary's figures against the axes.")
    p.add_argument("study", metavar="STUDY.toml|CAMPAIGN.toml|plot",
                   help="the study or campaign file, or 'plot' followed by DIR")
    p.add_argument("folder", metavar="DIR", nargs="?", default=None, help="(batch plot) the study's output folder")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: STUDY.out next to the file)")
    p.add_argument("--scheduler", default=None, help="address of a running dask scheduler (tcp://host:8786)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: cores)")
    p.add_argument("--retry-failed", action="store_true", help="run again the cases recorded as failed")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--figure", action="append", default=None, help="(batch plot) a summary column to plot")
    p.add_argument("--axis", default=None, help="(batch plot) only against this axis")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``batch`` and ``batch plot``."""
    if args.study == "plot" and args.folder is not None:
        return _plot(args)
    if args.folder is not None:
        return fail(f"unexpected argument {args.folder!r} (usage: batch STUDY.toml --out DIR, or batch plot DIR)")
    if args.workers is not None and args.workers < 1:
        return fail(f"--workers must be at least 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        return fail("--workers sizes the LocalCluster; with --scheduler the running workers are used")
    from ..study import Campaign, Study
    from ..study.campaign import is_campaign

    try:
        if is_campaign(args.study):         # [[log]] tables: recorded logs to identify
            study = Campaign.from_toml(args.study)
            inputs, names = study.inputs(), study.output_names()
        else:
            study = Study.from_toml(args.study)
            inputs, names = [args.study, study.spec.vehicle], []
        out = args.out or study.default_out
        from ..io.outputs import check_output_dir

        check_output_dir(out, ["summary.csv", "summary.parquet", *names], "--out", inputs)
        df = study.run(out=out, scheduler=args.scheduler, workers=args.workers, progress=not args.quiet,
                       retry_failed=args.retry_failed)
    except InputError as exc:
        return fail(str(exc))
    except OSError as exc:
        # an unreachable scheduler shows up as OSError (timed out connecting)
        return fail(f"cannot run the study: {exc}")
    failed = df[df["status"] != "done"]
    print(f"{len(df) - len(failed)} of {len(df)} cases done -> {Path(out) / 'summary.csv'}")
    for _, r in failed.iterrows():
        print(f"failed {r['case']}: {r['error']}", file=sys.stderr)
    return 3 if len(failed) else 0


def _plot(args: argparse.Namespace) -> int:
    from ..study.summary import plot_summary

    try:
        files = plot_summary(args.folder, figures=args.figure, axis=args.axis)
    except InputError as exc:
        return fail(str(exc))
    for f in files:
        print(f"wrote {f}")
    return 0

