"""The study file's sweep axes: their names (what each may vary) and their values, checked.

Used by :mod:`auscultador.study.spec` only; imports the errors and the identification's options (their fields
are the ``identify.*`` axes).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..identification import IdentificationOptions

#: Keys of the ``[noise]`` table, which are also the ``noise.*`` axes.
NOISE_KEYS = {"enabled", "seed", "scale"}
SCALES = ("mass", "inertia", "spring", "friction")
IDENTIFY_FIELDS = {f.name for f in dataclasses.fields(IdentificationOptions)} - {"verbose"}
IDENTIFY_KEYS = IDENTIFY_FIELDS | {"vehicle"}
#: Keys of a track definition that may be swept although the base definition does not set them (defaults).
TRACK_DEFAULT_KEYS = ("irregularities.seed", "irregularities.amplitude_factor", "irregularities.blend_start",
                      "irregularities.blend_length", "velocity.dt", "velocity.start", "velocity.ramp_time")


def axis_line(text: str, axis: str) -> int | None:
    """The line of a sweep axis, written quoted (``"a.b" = [...]``) or as a dotted key (``a.b = [...]``)."""
    pats = [re.compile(r'^\s*["\']' + re.escape(axis) + r'["\']\s*='),
            re.compile(r"^\s*" + r"\s*\.\s*".join(map(re.escape, axis.split("."))) + r"\s*=")]
    for i, ln in enumerate(text.splitlines()):
        if any(p.match(ln) for p in pats):
            return i + 1
    return None


def flatten(tbl: dict, prefix: str = "") -> dict[str, Any]:
    """``{"vehicle": {"scale": {"mass": [...]}}}`` -> ``{"vehicle.scale.mass": [...]}``."""
    out = {}
    for k, v in tbl.items():
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(flatten(v, name))
        else:
            out[name] = v
    return out


def _get(data: dict, dotted: str) -> tuple[bool, Any]:
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False, None
        node = node[part]
    return True, node


def check_axis_name(spec_path: Path, text: str, axis: str, vehicle_data: dict, track_kind: str,
                     track_data: dict | None) -> None:
    """Refuse an axis that names nothing the case could vary.

    Parameters
    ----------
    spec_path, text
        The study file and its text (for the axis's line).
    axis
        The axis's dotted name, e.g. ``"vehicle.friction.mu"``.
    vehicle_data, track_kind, track_data
        The base vehicle file's data, ``"definition"`` or ``"folder"``, the base track definition's data (or None).

    Raises
    ------
    InputError
        Naming the study file, the axis's line and ``sweep.<axis>``.
    """
    def fail(message: str):
        return InputError(message, spec_path, line=axis_line(text, axis), key=f"sweep.{axis}")

    head, _, rest = axis.partition(".")
    if head == "vehicle":
        sub, _, leaf = rest.partition(".")
        if sub == "scale":
            if leaf not in SCALES:
                raise fail(f"unknown scale factor '{leaf}' (allowed: {', '.join(SCALES)})")
            return
        found, node = _get(vehicle_data, rest)
        if not rest or not found or isinstance(node, dict):
            raise fail(f"'{rest}' is not a value of the base vehicle file (axes 'vehicle.scale.<factor>' or "
                       "'vehicle.<section>.<key>' naming an entry of the file, e.g. 'vehicle.friction.mu')")
        return
    if head == "noise":
        if rest not in NOISE_KEYS:
            raise fail(f"unknown noise axis '{rest}' (allowed: {', '.join(sorted(NOISE_KEYS))})")
        return
    if head == "identify":
        if rest not in IDENTIFY_KEYS:
            close = difflib.get_close_matches(rest, sorted(IDENTIFY_KEYS), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(f"unknown identification option '{rest}'{hint}")
        return
    if head == "track":
        if track_kind != "definition":
            raise fail("track axes need a track definition (.toml or a shipped name) as base.track, not a "
                       "built folder")
        found, node = _get(track_data or {}, rest)
        if not (found and not isinstance(node, (dict, list))) and rest not in TRACK_DEFAULT_KEYS:
            raise fail(f"'{rest}' is not a value of the base track definition (sweepable: its own entries and "
                       f"{', '.join(TRACK_DEFAULT_KEYS)})")
        return
    raise fail("an axis is 'vehicle.…', 'noise.…', 'identify.…' or 'track.…'")


def check_axis_values(spec_path: Path, text: str, axis: str, values: Any, mode: str) -> list:
    """The axis's values as a list, refused where one cannot be a value of that axis.

    Parameters
    ----------
    spec_path, text
        The study file and its text (for the axis's line).
    axis
        The axis's dotted name.
    values
        What the file gives it.
    mode
        ``"product"`` (a value twice is refused) or ``"zip"``.

    Returns
    -------
    list
        The values, in the file's order.
    """
    def fail(message: str):
        return InputError(message, spec_path, line=axis_line(text, axis), key=f"sweep.{axis}")

    if not isinstance(values, list) or not values:
        raise fail(f"expected a non-empty list of values, got {values!r}")
    if axis == "noise.seed" or axis == "track.irregularities.seed":
        bad = [v for v in values if isinstance(v, bool) or not isinstance(v, int) or v < 0]
        if bad:
            raise fail(f"seeds are integers >= 0, got {bad[0]!r}")
    elif axis.startswith("vehicle.scale.") or axis == "noise.scale":
        least = 0.0 if axis == "noise.scale" else None      # no noise is a case; a massless vehicle is not
        bad = [v for v in values if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
               or (v < 0 if least == 0.0 else v <= 0)]
        if bad:
            rule = ">= 0" if least == 0.0 else "> 0"
            raise fail(f"scale factors are finite numbers {rule}, got {bad[0]!r}")
    elif axis == "noise.enabled":
        bad = [v for v in values if not isinstance(v, bool)]
        if bad:
            raise fail(f"expected true or false, got {bad[0]!r}")
    if mode == "product" and len({repr(v) for v in values}) != len(values):
        raise fail("a value appears twice (the product would run the same cases twice)")
    return list(values)
