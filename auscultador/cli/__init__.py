"""The ``auscultador`` command line: a thin layer over the package's public API.

Subcommands live one per module in this package, each with ``register(subparsers)``:
``simulate`` (:mod:`.simulate`), ``plot`` (:mod:`.plot`), ``track`` (:mod:`.track`), ``identify``
(:mod:`.identify`), ``observability`` (:mod:`.observability`), ``cache`` (:mod:`.cache`) and ``batch``
(:mod:`.batch`). Every handler returns an exit code: 0 success, 2 refused input, 3 a run that failed part-way
(what was computed is saved).
"""

from __future__ import annotations

import argparse
import importlib
import sys

_COMMANDS = ("simulate", "plot", "track", "identify", "observability", "cache", "batch")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(prog="auscultador", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``auscultador`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
