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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..identification import IdentificationOptions
from ..io.tomlfile import read_toml
from .axes import (
    IDENTIFY_FIELDS,
    IDENTIFY_KEYS,
    NOISE_KEYS,
    axis_line,
    check_axis_name,
    check_axis_values,
    flatten,
)

#: The steps a case can take, in the only order they can run.
STEPS = ("build-track", "simulate", "sensors", "identify", "compare")
#: What each step needs before it.
_NEEDS = {"sensors": "simulate", "identify": "sensors", "compare": "identify"}
_TOP_KEYS = {"name", "description", "base", "noise", "identify", "sweep"}
_BASE_KEYS = {"track", "vehicle", "t_end", "dt", "steps", "start", "allow_lift_off"}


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
    track_kind, track = _resolve_track(r, base, path.parent)
    vehicle_path, vehicle_data = _base_vehicle(r, base, path.parent)
    t_end = r.number(base, "t_end", "base", "positive", None)
    dt = r.number(base, "dt", "base", "positive", 0.01)
    start = r.number(base, "start", "base", "any", None)
    lift_off = base.get("allow_lift_off", False)
    if not isinstance(lift_off, bool):
        raise r.error(f"expected true or false, got {lift_off!r}", "base.allow_lift_off")
    steps = _base_steps(r, base, track_kind)
    noise = _noise_table(r, data)
    ident = _identify_table(r, data, path)
    mode, axes = _sweep(r, data, ident, vehicle_data, track_kind, track)
    return StudySpec(path=path, text=text, name=name, description=description, track_kind=track_kind,
                     track=track, vehicle=vehicle_path, t_end=t_end, dt=dt, allow_lift_off=lift_off,
                     steps=tuple(steps), start=start,
                     noise=noise, identify=ident, mode=mode, axes=axes)


def _base_vehicle(r, base: dict, folder: Path) -> tuple[Path, dict]:
    """``base.vehicle`` resolved (default the thesis's), checked by ``load_vehicle``, and its TOML data."""
    from ..vehicle.parameters import load_vehicle

    vehicle = base.get("vehicle")
    if vehicle is None:
        from ..resources import default_vehicle_file

        vehicle_path = default_vehicle_file()
    elif not isinstance(vehicle, str):
        raise r.error(f"expected a vehicle file's path, got {vehicle!r}", "base.vehicle")
    else:
        vehicle_path = (folder / vehicle).expanduser().resolve()
    try:
        load_vehicle(vehicle_path)
    except InputError as exc:
        raise r.error(f"the vehicle file is refused: {exc}", "base.vehicle") from None
    return vehicle_path, read_toml(vehicle_path, "vehicle file")[0]


def _base_steps(r, base: dict, track_kind: str) -> list[str]:
    """``base.steps``: known, distinct, in order, each after what it needs, and fitting the kind of track."""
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
    return steps


def _noise_table(r, data: dict) -> dict:
    """The ``[noise]`` table checked, with its defaults."""
    noise_tbl = r.table(data.get("noise", {}), "noise")
    r.check_keys(noise_tbl, NOISE_KEYS, "noise")
    enabled = noise_tbl.get("enabled", True)
    if not isinstance(enabled, bool):
        raise r.error(f"expected true or false, got {enabled!r}", "noise.enabled")
    seed = noise_tbl.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise r.error(f"seed must be an integer >= 0, got {seed!r}", "noise.seed")
    return {"enabled": enabled, "seed": seed, "scale": r.number(noise_tbl, "scale", "noise", "nonneg", 1.0)}


def _identify_table(r, data: dict, path: Path) -> dict:
    """The ``[identify]`` table checked (by ``IdentificationOptions``), with the study's defaults."""
    ident = dict(r.table(data.get("identify", {}), "identify"))
    r.check_keys(ident, IDENTIFY_KEYS, "identify")
    r.choice(ident, "vehicle", "identify", ("nominal", "case"), "nominal")
    ident.setdefault("vehicle", "nominal")
    if "workers" in IDENTIFY_FIELDS:
        ident.setdefault("workers", 1)     # a case is one task: the study's parallelism is across cases
    _identification_options(ident, path, r)
    return ident


def _sweep(r, data: dict, ident: dict, vehicle_data: dict, track_kind: str,
           track: Path) -> tuple[str, dict[str, list]]:
    """The ``[sweep]`` table: its mode and its axes, each name and value checked."""
    path, text = r.path, r.text
    sweep = r.table(data.get("sweep", {}), "sweep")
    mode = r.choice(sweep, "mode", "sweep", ("product", "zip"), "product")
    track_data = read_toml(track, "track definition")[0] if track_kind == "definition" else None
    axes = {}
    for axis, values in flatten({k: v for k, v in sweep.items() if k != "mode"}).items():
        check_axis_name(path, text, axis, vehicle_data, track_kind, track_data)
        axes[axis] = check_axis_values(path, text, axis, values, mode)
        if axis.startswith("identify."):
            for v in axes[axis]:
                _identification_options({**ident, axis.split(".", 1)[1]: v}, path, r, axis)
    if mode == "zip" and len({len(v) for v in axes.values()}) > 1:
        lengths = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise r.error(f"zip needs lists of the same length ({lengths})", "sweep.mode")
    return mode, axes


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
    from ..identification.record import option_problem

    defaults = _option_defaults()
    kwargs = {}
    for k, v in ident.items():
        where = axis or f"identify.{k}"
        if k == "vehicle":
            if v not in ("nominal", "case"):
                raise _where(r, path, where, f"must be 'nominal' or 'case', got {v!r}", axis)
            continue
        value, problem = _option_value(k, v, defaults[k])
        problem = problem or option_problem(k, value)        # the ranges `identify` accepts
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
    return InputError(message, path, line=axis_line(r.text, axis), key=f"sweep.{axis}")


def identification_options(ident: dict) -> IdentificationOptions:
    """The :class:`~auscultador.identification.IdentificationOptions` of a case's (checked) ``identify`` table."""
    defaults = _option_defaults()
    return IdentificationOptions(verbose=False, **{k: _option_value(k, v, defaults[k])[0]
                                                   for k, v in ident.items() if k != "vehicle"})
