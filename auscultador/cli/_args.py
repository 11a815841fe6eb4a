"""Argument types and checks shared by the commands: numbers refused at parse time (argparse's exit 2 with
the argument's name), the input files of a track folder, the output checks run before any work, and the one
``error: ...`` line (and exit code) of a refusal.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..io.track_files import TRACK_INPUT, TRACK_IRR, VEL_PROFILE


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number")
    return value


def finite_float(text: str) -> float:
    """A finite number (``nan`` and ``inf`` refused)."""
    return _number(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def bounded_float(lo: float, hi: float, unit: str = ""):
    """A type accepting finite numbers within ``[lo, hi]``."""
    def parse(text: str) -> float:
        value = _number(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be within {lo:g}..{hi:g}{unit}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def bounded_int(lo: int, hi: int | None = None):
    """A type accepting integers ``>= lo`` (and ``<= hi``)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not an integer") from None
        if value < lo or (hi is not None and value > hi):
            rng = f">= {lo}" if hi is None else f"within {lo}..{hi}"
            raise argparse.ArgumentTypeError(f"must be an integer {rng}, got {text}")
        return value

    parse.__name__ = "integer"
    return parse


def track_inputs(folder: Path | None) -> list[Path]:
    """The files of a track folder a command reads (outputs must not be any of them)."""
    if folder is None:
        return []
    folder = Path(folder)
    return [folder / TRACK_INPUT, folder / TRACK_IRR, folder / VEL_PROFILE, folder / "definition.toml"]


def fail(message: object, code: int = 2) -> int:
    """Print ``error: <message>`` on stderr and return the exit code (2: a refused input)."""
    print(f"error: {message}", file=sys.stderr)
    return code


def cannot_write(exc: OSError, out: object) -> int:
    """:func:`fail` for an output that could not be written (the file, else the output argument)."""
    return fail(f"{exc.filename or out}: cannot write ({exc.strerror})")
