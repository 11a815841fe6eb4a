"""The ``auscultador`` command line: a thin layer over the package's public API.

Subcommands live one per module in this package, each with ``register(subparsers)``:
``simulate`` (:mod:`.simulate`), ``plot`` (:mod:`.plot`), ``track`` (:mod:`.track`), ``identify``
(:mod:`.identify`), ``report`` (:mod:`.report`), ``observability`` (:mod:`.observability`), ``cache``
(:mod:`.cache`) and ``batch`` (:mod:`.batch`). Every handler returns an exit code: 0 success, 2 refused input,
3 a run that failed part-way (what was computed is saved).
:func:`main` guards every command: a known error is one ``error:`` line and its exit code, anything unexpected
one line and exit 3, its traceback only with ``--verbose`` (anywhere on the command line) or
``AUSCULTADOR_TRACEBACK=1``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
import warnings

_COMMANDS = ("simulate", "plot", "track", "identify", "report", "observability", "cache", "batch")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(prog="auscultador", description=__doc__.splitlines()[0])
    parser.add_argument("--verbose", action="store_true",
                        help="print the traceback of an unexpected error (also AUSCULTADOR_TRACEBACK=1)")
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
    """Entry point of the ``auscultador`` console script.

    Parameters
    ----------
    argv
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 success, 2 refused input, 3 failed computation, 130 interrupted, 143 terminated (argparse's own
        refusals exit 2 through ``SystemExit``).
    """
    from ..errors import InputError, SimulationError
    from ..io.outputs import Terminated, install_termination_handler, remove_pending, restore_termination_handler

    argv = list(sys.argv[1:] if argv is None else argv)
    verbose = "--verbose" in argv or os.environ.get("AUSCULTADOR_TRACEBACK", "") not in ("", "0")
    argv = [a for a in argv if a != "--verbose"]
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's refusal (its message is printed) or --help
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = install_termination_handler()
    # Warnings as one "warning: ..." line (the user's concern is the message, not our source line).
    formatwarning = warnings.formatwarning
    warnings.formatwarning = _format_warning
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        remove_pending()
        print("interrupted", file=sys.stderr)
        return 130
    except Terminated:
        remove_pending()
        print("terminated", file=sys.stderr)
        return 143
    except InputError as exc:
        return _report(f"error: {exc}", 2, verbose)
    except SimulationError as exc:
        return _report(f"error: {exc}", 3, verbose)
    except MemoryError:
        return _report("error: out of memory (a smaller --t-end, a larger --dt or a shorter track needs less)", 3,
                       verbose)
    except OSError as exc:
        where = exc.filename or ""
        return _report(f"error: {where}{': ' if where else ''}{exc.strerror or exc}", 2, verbose)
    except Exception as exc:  # the guard: whatever escapes a command is one line, not a traceback
        text = str(exc).splitlines()[0] if str(exc) else ""
        return _report(f"error: unexpected failure in '{args.command}': {type(exc).__name__}"
                       f"{': ' + text if text else ''} (rerun with --verbose for the traceback)", 3, verbose)
    finally:
        warnings.formatwarning = formatwarning
        restore_termination_handler(previous)


def _format_warning(message, category, filename, lineno, line=None) -> str:  # noqa: ARG001
    return f"warning: {message}\n"


def _report(message: str, code: int, verbose: bool) -> int:
    if verbose:
        traceback.print_exc()
    print(message, file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
