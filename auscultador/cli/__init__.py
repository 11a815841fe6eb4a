"""The ``auscultador`` command line: a thin layer over the package's public API.

Subcommands live one per module in this package, each with ``register(subparsers)``:
``simulate`` (:mod:`.simulate`), ``plot`` (:mod:`.plot`), ``track`` (:mod:`.track`), ``identify``
(:mod:`.identify`), ``report`` (:mod:`.report`), ``observability`` (:mod:`.observability`), ``cache``
(:mod:`.cache`) and ``batch`` (:mod:`.batch`). Every handler returns an exit code: 0 success, 2 refused input,
3 a run that failed part-way (what was computed is saved).
:func:`main` guards every command: a known error is one ``error:`` line and its exit code, anything unexpected
one line and exit 3, its traceback only with ``--verbose`` or ``AUSCULTADOR_TRACEBACK=1``.

Every command takes ``--quiet`` (warnings and errors only: no progress or compile lines) and ``--verbose``
(debug lines, and the traceback of an unexpected error), before or after the command name; ``--version``
prints the package's version. The library logs to the logger ``auscultador`` (a child per module); :func:`main`
gives it one handler on stderr, so its lines read as before: ``compiling ...``, ``warning: ...``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import traceback
import warnings

#: Each command and its one-line help, as its module registers it: ``auscultador --help`` and ``--version`` list
#: them without importing any command's module (that module imports numpy, CasADi ... as its command needs).
_COMMANDS = {
    "simulate": "simulate a run on a track and write it as CSV",
    "plot": "draw a simulated run (figures 5.9-5.18 of the thesis) as PNG, PDF or SVG",
    "track": "build and plot track definitions",
    "identify": "estimate the irregularities from measured sensor channels",
    "report": "survey report of an estimate: figures, EN 13848-style indices, HTML, survey view",
    "observability": "gain from each irregularity to each sensor by wavelength, and the trustworthy band",
    "cache": "show or clear the compiled-library cache",
    "batch": "run a study (many cases) or a campaign of logs on Dask; 'batch plot DIR' for its figures",
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser: every subcommand registered by its module, or (``command`` given) only that one, the
    others as their one-line help (``""``: none, for the top level's ``--help`` and ``--version``)."""
    from .. import __version__

    parser = argparse.ArgumentParser(prog="auscultador", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"auscultador {__version__}")
    _add_output_options(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, text in _COMMANDS.items():
        if command is not None and name != command:
            sub.add_parser(name, help=text)
            continue
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        module.register(sub)
    _add_output_options_below(parser)
    return parser


#: The options every command takes, before or after its name (:func:`main` takes them out of the command line
#: before parsing, so a subcommand's defaults never override the top level's).
_OUTPUT_OPTIONS = {
    "--quiet": "warnings and errors only (no progress or compile lines)",
    "--verbose": "debug lines, and the traceback of an unexpected error (also AUSCULTADOR_TRACEBACK=1)",
}


def _add_output_options(parser: argparse.ArgumentParser) -> None:
    for flag, text in _OUTPUT_OPTIONS.items():
        if flag not in parser._option_string_actions:   # a command's own --quiet keeps its help text
            parser.add_argument(flag, action="store_true", help=text)


def _add_output_options_below(parser: argparse.ArgumentParser) -> None:
    """:data:`_OUTPUT_OPTIONS` on every subcommand, nested ones included (their ``--help`` lists them)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _add_output_options(sub)
                _add_output_options_below(sub)


class _CliFormatter(logging.Formatter):
    """The library's log lines as the CLI prints its own: bare for information, ``warning: ...`` and
    ``error: ...`` above it."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if record.levelno >= logging.ERROR:
            return f"error: {text}"
        if record.levelno >= logging.WARNING:
            return f"warning: {text}"
        return text


def configure_logging(quiet: bool = False, verbose: bool = False) -> logging.Logger:
    """Give the ``auscultador`` logger one handler on (the current) stderr: INFO by default, WARNING with
    ``quiet``, DEBUG with ``verbose``.

    Parameters
    ----------
    quiet, verbose
        The command line's ``--quiet`` and ``--verbose``.

    Returns
    -------
    logging.Logger
        The package's logger.
    """
    logger = logging.getLogger("auscultador")
    _remove_cli_handlers(logger)
    handler = logging.StreamHandler(sys.stderr)
    handler._auscultador_cli = True
    handler.setFormatter(_CliFormatter())
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)
    return logger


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
    from ..io.outputs import (
        Terminated,
        install_termination_handler,
        remove_pending,
        restore_termination_handler,
        signalled,
    )

    argv = list(sys.argv[1:] if argv is None else argv)
    options = argv[:argv.index("--")] if "--" in argv else argv
    quiet, verbose = "--quiet" in options, "--verbose" in options
    argv = [a for i, a in enumerate(argv) if not (i < len(options) and a in _OUTPUT_OPTIONS)]
    traceback_wanted = verbose or os.environ.get("AUSCULTADOR_TRACEBACK", "") not in ("", "0")
    # only the command asked for is imported (the first word that names one; none for --help, --version)
    head = argv[:argv.index("--")] if "--" in argv else argv
    parser = build_parser(next((a for a in head if a in _COMMANDS), ""))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's refusal (its message is printed) or --help
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    args.quiet, args.verbose = quiet, verbose
    logger = configure_logging(quiet, verbose)
    previous = install_termination_handler()
    # Warnings as one "warning: ..." line (the user's concern is the message, not our source line).
    formatwarning = warnings.formatwarning
    warnings.formatwarning = _format_warning
    try:
        _check_environment()
        code = int(args.func(args) or 0)
    except KeyboardInterrupt:
        code = 130
    except Terminated:
        code = 143
    except InputError as exc:
        code = _interrupted(signalled()) or _report(f"error: {exc}", 2, traceback_wanted)
    except SimulationError as exc:
        code = _interrupted(signalled()) or _report(f"error: {exc}", 3, traceback_wanted)
    except MemoryError:
        code = _report("error: out of memory (a smaller --t-end, a larger --dt or a shorter track needs less)", 3,
                       traceback_wanted)
    except OSError as exc:
        where = exc.filename or ""
        code = _interrupted(signalled()) or _report(f"error: {where}{': ' if where else ''}{exc.strerror or exc}",
                                                    2, traceback_wanted)
    except Exception as exc:  # the guard: whatever escapes a command is one line, not a traceback
        text = str(exc).splitlines()[0] if str(exc) else ""
        code = _interrupted(signalled()) or _report(
            f"error: unexpected failure in '{args.command}': {type(exc).__name__}{': ' + text if text else ''} "
            "(rerun with --verbose for the traceback)", 3, traceback_wanted)
    else:
        # a signal that landed in a CasADi callback may have come back as a failure the command handled
        code = _interrupted(signalled()) or code
    finally:
        warnings.formatwarning = formatwarning
        restore_termination_handler(previous)
        _remove_cli_handlers(logger)
    if code in (130, 143):
        remove_pending()
        print("interrupted" if code == 130 else "terminated", file=sys.stderr)
    return code


def _interrupted(sig: int | None) -> int:
    """130 for SIGINT, 143 for SIGTERM, 0 for no signal."""
    import signal

    return {signal.SIGINT: 130, signal.SIGTERM: 143}.get(sig, 0)


def _check_environment() -> None:
    """The package's environment variables, refused (exit 2, naming the variable) before any work."""
    from ..io.outputs import size_limit
    from ..simulation.compiled import max_cache_bytes

    size_limit(strict=True)
    max_cache_bytes(strict=True)


def _remove_cli_handlers(logger: logging.Logger) -> None:
    """Take off the stderr handlers :func:`configure_logging` put on ``logger`` (the library's own stay)."""
    for handler in list(logger.handlers):
        if getattr(handler, "_auscultador_cli", False):
            logger.removeHandler(handler)


def _format_warning(message, category, filename, lineno, line=None) -> str:  # noqa: ARG001
    return f"warning: {message}\n"


def _report(message: str, code: int, verbose: bool) -> int:
    if verbose:
        traceback.print_exc()
    print(message, file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
