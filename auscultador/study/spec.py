"""The study file (TOML): its schema and validation, into a :class:`StudySpec`.

Schema (paths relative to the study file; SI units)::

    name = "speed_noise"                 # optional, default the file's stem
    description = "..."                  # optional

    [base]
    track = "default"                    # a track folder, a track definition .toml, or a shipped track's name
    vehicle = "my_vehicle.toml"          # optional, default the thesis's vehicle
    t_end = 20.0                         # optional, s (default the profile's last time)
    dt = 0.01                            # optional, s
    steps = ["build-track", "simulate", "sensors", "identify", "compare"]
    start = 0.5                          # optional: identify's S0 (default the profile's first s)
    allow_lift_off = false               # optional: as `simulate --allow-lift-off` (a wheel lifting off warns)

    [noise]                              # optional: the sensors step's noise (defaults of the noise.* axes)
    enabled = true
    seed = 0
    scale = 1.0                          # factor on every sigma of the vehicle file

    [identify]                           # optional: IdentificationOptions fields, and which vehicle inverts
    vehicle = "nominal"                  # "nominal" (the base vehicle, the case's noise) or "case"
    knot_spacing = 0.05                  # ... any IdentificationOptions field but verbose (checked by type)

    [sweep]
    mode = "product"                     # or "zip"
    "vehicle.scale.mass" = [0.95, 1.0, 1.05]
    "noise.seed" = [1, 2]

Axes: ``vehicle.scale.{mass,inertia,spring,friction}`` (factors), ``vehicle.<section>.<key>`` (a value of the
vehicle file, e.g. ``vehicle.friction.mu``), ``noise.{seed,scale,enabled}``, ``identify.<option>`` and, when
the base track is a definition, ``track.<key>`` (a value of the definition, e.g. ``track.velocity.cruise``,
``track.irregularities.seed``, ``track.irregularities.amplitude_factor``). Values swept are checked again by
the loader they go to (``load_vehicle``, the track builder) when a case is resolved; a refused value fails
that case only.

Errors name the file, the line and the key, through the track builder's reader (the same messages as the
track definitions).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..identification import IdentificationOptions
from ..io.tomlfile import read_toml

#: The steps a case can take, in the only order they can run.
STEPS = ("build-track", "simulate", "sensors", "identify", "compare")
#: What each step needs before it.
_NEEDS = {"sensors": "simulate", "identify": "sensors", "compare": "identify"}
_TOP_KEYS = {"name", "description", "base", "noise", "identify", "sweep"}
_BASE_KEYS = {"track", "vehicle", "t_end", "dt", "steps", "start", "allow_lift_off"}
_NOISE_KEYS = {"enabled", "seed", "scale"}
_SCALES = ("mass", "inertia", "spring", "friction")
_IDENTIFY_FIELDS = {f.name for f in dataclasses.fields(IdentificationOptions)} - {"verbose"}
_IDENTIFY_KEYS = _IDENTIFY_FIELDS | {"vehicle"}
#: Keys of a track definition that may be swept although the base definition does not set them (defaults).
TRACK_DEFAULT_KEYS = ("irregularities.seed", "irregularities.amplitude_factor", "irregularities.blend_start",
                      "irregularities.blend_length", "velocity.dt", "velocity.start", "velocity.ramp_time")


@dataclass(frozen=True)
class StudySpec:
    """A validated study file.

    Attributes
    ----------
    path
        The study file.
    track_kind
        ``"definition"`` (a track definition TOML) or ``"folder"`` (a built track folder).
    track
        The definition file or the folder, resolved.
    vehicle
        The base vehicle file, resolved.
    axes
        Axis name -> list of values, in the file's order.
    """

    path: Path
    text: str
    name: str
    description: str
    track_kind: str
    track: Path
    vehicle: Path
    t_end: float | None
    dt: float
    allow_lift_off: bool
    steps: tuple[str, ...]
    start: float | None
    noise: dict
    identify: dict
    mode: str
    axes: dict[str, list] = field(default_factory=dict)


def _reader(path: Path, text: str):
    # The track definitions' reader: the same file/line/key messages.
    from ..io.tomlfile import TomlReader

    return TomlReader(path, text)


def _axis_line(text: str, axis: str) -> int | None:
    """The line of a sweep axis, written quoted (``"a.b" = [...]``) or as a dotted key (``a.b = [...]``)."""
    pats = [re.compile(r'^\s*["\']' + re.escape(axis) + r'["\']\s*='),
            re.compile(r"^\s*" + r"\s*\.\s*".join(map(re.escape, axis.split("."))) + r"\s*=")]
    for i, ln in enumerate(text.splitlines()):
        if any(p.match(ln) for p in pats):
            return i + 1
    return None


def _flatten(tbl: dict, prefix: str = "") -> dict[str, Any]:
    """``{"vehicle": {"scale": {"mass": [...]}}}`` -> ``{"vehicle.scale.mass": [...]}``."""
    out = {}
    for k, v in tbl.items():
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(_flatten(v, name))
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


def _resolve_track(r, base: dict, folder: Path) -> tuple[str, Path]:
    from ..resources import data_dir

    value = base.get("track", "default")
    if not isinstance(value, str) or not value:
        raise r.error(f"expected a track folder, a track definition (.toml) or a shipped track's name, got "
                      f"{value!r}", "base.track")
    p = (folder / value).expanduser()
    if p.is_dir():
        return "folder", p.resolve()
    if p.is_file():
        return "definition", p.resolve()
    if p.suffix:
        raise r.error(f"no such file: {p}", "base.track")
    shipped = data_dir("tracks") / f"{value}.toml"
    if shipped.is_file():
        return "definition", shipped.resolve()
    known = sorted(q.stem for q in data_dir("tracks").glob("*.toml"))
    raise r.error(f"'{value}' is neither a folder, a file nor a shipped track (shipped: {', '.join(known)})",
                  "base.track")


def _check_axis_name(r, spec_path: Path, text: str, axis: str, vehicle_data: dict, track_kind: str,
                     track_data: dict | None) -> None:
    def fail(message: str):
        return InputError(message, spec_path, line=_axis_line(text, axis), key=f"sweep.{axis}")

    head, _, rest = axis.partition(".")
    if head == "vehicle":
        sub, _, leaf = rest.partition(".")
        if sub == "scale":
            if leaf not in _SCALES:
                raise fail(f"unknown scale factor '{leaf}' (allowed: {', '.join(_SCALES)})")
            return
        found, node = _get(vehicle_data, rest)
        if not rest or not found or isinstance(node, dict):
            raise fail(f"'{rest}' is not a value of the base vehicle file (axes 'vehicle.scale.<factor>' or "
                       "'vehicle.<section>.<key>' naming an entry of the file, e.g. 'vehicle.friction.mu')")
        return
    if head == "noise":
        if rest not in _NOISE_KEYS:
            raise fail(f"unknown noise axis '{rest}' (allowed: {', '.join(sorted(_NOISE_KEYS))})")
        return
    if head == "identify":
        if rest not in _IDENTIFY_KEYS:
            close = difflib.get_close_matches(rest, sorted(_IDENTIFY_KEYS), n=1)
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


def _check_axis_values(spec_path: Path, text: str, axis: str, values: Any, mode: str) -> list:
    def fail(message: str):
        return InputError(message, spec_path, line=_axis_line(text, axis), key=f"sweep.{axis}")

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


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study file.

    Parameters
    ----------
    path
        The study TOML.

    Returns
    -------
    StudySpec

    Raises
    ------
    InputError
        For a malformed or impossible entry; the message names the file, the line and the key.
    """
    path = Path(path).resolve()
    data, text = read_toml(path, "study file")
    r = _reader(path, text)
    r.check_keys(data, _TOP_KEYS, "")
    name, description = r.name_and_description(data, path.stem)
    if "base" not in data:
        raise r.error("missing [base] table (track, vehicle, t_end, dt, steps)", "base")
    base = r.table(data["base"], "base")
    r.check_keys(base, _BASE_KEYS, "base")
    folder = path.parent
    track_kind, track = _resolve_track(r, base, folder)

    vehicle = base.get("vehicle")
    if vehicle is None:
        from ..resources import default_vehicle_file

        vehicle_path = default_vehicle_file()
    elif not isinstance(vehicle, str):
        raise r.error(f"expected a vehicle file's path, got {vehicle!r}", "base.vehicle")
    else:
        vehicle_path = (folder / vehicle).expanduser().resolve()
    from ..vehicle.parameters import load_vehicle

    try:
        load_vehicle(vehicle_path)
    except InputError as exc:
        raise r.error(f"the vehicle file is refused: {exc}", "base.vehicle") from None
    vehicle_data, _ = read_toml(vehicle_path, "vehicle file")

    t_end = r.number(base, "t_end", "base", "positive", None)
    dt = r.number(base, "dt", "base", "positive", 0.01)
    start = r.number(base, "start", "base", "any", None)
    lift_off = base.get("allow_lift_off", False)
    if not isinstance(lift_off, bool):
        raise r.error(f"expected true or false, got {lift_off!r}", "base.allow_lift_off")
    default_steps = list(STEPS) if track_kind == "definition" else list(STEPS[1:])
    steps = base.get("steps", default_steps)
    if not isinstance(steps, list) or not steps or not all(isinstance(s, str) for s in steps):
        raise r.error(f"expected a non-empty list of step names ({', '.join(STEPS)}), got {steps!r}", "base.steps")
    for s in steps:
        if s not in STEPS:
            close = difflib.get_close_matches(s, STEPS, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise r.error(f"unknown step '{s}' (steps: {', '.join(STEPS)}){hint}", "base.steps")
    if len(set(steps)) != len(steps) or [s for s in STEPS if s in steps] != steps:
        raise r.error(f"steps must be distinct and in the order {', '.join(STEPS)}", "base.steps")
    for s in steps:
        if s in _NEEDS and _NEEDS[s] not in steps:
            raise r.error(f"step '{s}' needs '{_NEEDS[s]}' before it", "base.steps")
    if track_kind == "definition" and "simulate" in steps and "build-track" not in steps:
        raise r.error("base.track is a track definition: the steps need 'build-track' before 'simulate'",
                      "base.steps")
    if track_kind == "folder" and "build-track" in steps:
        raise r.error("base.track is a built folder: there is no 'build-track' step to take", "base.steps")

    noise_tbl = r.table(data.get("noise", {}), "noise")
    r.check_keys(noise_tbl, _NOISE_KEYS, "noise")
    enabled = noise_tbl.get("enabled", True)
    if not isinstance(enabled, bool):
        raise r.error(f"expected true or false, got {enabled!r}", "noise.enabled")
    seed = noise_tbl.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise r.error(f"seed must be an integer >= 0, got {seed!r}", "noise.seed")
    noise = {"enabled": enabled, "seed": seed, "scale": r.number(noise_tbl, "scale", "noise", "nonneg", 1.0)}

    ident = dict(r.table(data.get("identify", {}), "identify"))
    r.check_keys(ident, _IDENTIFY_KEYS, "identify")
    r.choice(ident, "vehicle", "identify", ("nominal", "case"), "nominal")
    ident.setdefault("vehicle", "nominal")
    if "workers" in _IDENTIFY_FIELDS:
        ident.setdefault("workers", 1)     # a case is one task: the study's parallelism is across cases
    _identification_options(ident, path, r)

    sweep = r.table(data.get("sweep", {}), "sweep")
    mode = r.choice(sweep, "mode", "sweep", ("product", "zip"), "product")
    track_data = read_toml(track, "track definition")[0] if track_kind == "definition" else None
    axes = {}
    for axis, values in _flatten({k: v for k, v in sweep.items() if k != "mode"}).items():
        _check_axis_name(r, path, text, axis, vehicle_data, track_kind, track_data)
        axes[axis] = _check_axis_values(path, text, axis, values, mode)
        if axis.startswith("identify."):
            for v in axes[axis]:
                _identification_options({**ident, axis.split(".", 1)[1]: v}, path, r, axis)
    if mode == "zip" and len({len(v) for v in axes.values()}) > 1:
        lengths = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise r.error(f"zip needs lists of the same length ({lengths})", "sweep.mode")
    return StudySpec(path=path, text=text, name=name, description=description, track_kind=track_kind,
                     track=track, vehicle=vehicle_path, t_end=t_end, dt=dt, allow_lift_off=lift_off,
                     steps=tuple(steps), start=start,
                     noise=noise, identify=ident, mode=mode, axes=axes)


def _option_defaults() -> dict[str, Any]:
    """Default value of every IdentificationOptions field (but ``verbose``): their types are the schema."""
    defaults = IdentificationOptions()
    return {f.name: getattr(defaults, f.name) for f in dataclasses.fields(IdentificationOptions)
            if f.name != "verbose"}


def _option_value(name: str, value: Any, default: Any) -> tuple[Any, str | None]:
    """The option's value converted to its field's type, or an error message."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(default, bool):
        return (value, None) if isinstance(value, bool) else (None, f"expected true or false, got {value!r}")
    if isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
        return (value, None) if ok else (None, f"expected an integer >= 0, got {value!r}")
    if isinstance(default, str):
        return (value, None) if isinstance(value, str) else (None, f"expected a string, got {value!r}")
    if isinstance(default, tuple):
        ok = isinstance(value, list) and len(value) == len(default) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        return (tuple(float(v) for v in value), None) if ok else (
            None, f"expected a list of {len(default)} numbers, got {value!r}")
    if number and math.isfinite(value):          # float fields, and the optional ones (default None)
        return float(value), None
    return None, f"expected a finite number, got {value!r}"


def _identification_options(ident: dict, path: Path, r, axis: str | None = None) -> IdentificationOptions:
    """``IdentificationOptions`` from the ``[identify]`` table (and a swept value), checked."""
    defaults = _option_defaults()
    kwargs = {}
    for k, v in ident.items():
        where = axis or f"identify.{k}"
        if k == "vehicle":
            if v not in ("nominal", "case"):
                raise _where(r, path, where, f"must be 'nominal' or 'case', got {v!r}", axis)
            continue
        value, problem = _option_value(k, v, defaults[k])
        if problem:
            raise _where(r, path, where, problem, axis)
        kwargs[k] = value
    try:
        return IdentificationOptions(verbose=False, **kwargs)
    except (TypeError, ValueError) as exc:
        raise _where(r, path, axis or "identify", f"refused by IdentificationOptions: {exc}", axis) from None


def _where(r, path: Path, key: str, message: str, axis: str | None) -> InputError:
    if axis is None:
        return r.error(message, key)
    return InputError(message, path, line=_axis_line(r.text, axis), key=f"sweep.{axis}")


def identification_options(ident: dict) -> IdentificationOptions:
    """The :class:`~auscultador.identification.IdentificationOptions` of a case's (checked) ``identify`` table."""
    defaults = _option_defaults()
    return IdentificationOptions(verbose=False, **{k: _option_value(k, v, defaults[k])[0]
                                                   for k, v in ident.items() if k != "vehicle"})
