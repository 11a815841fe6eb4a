"""A study's cases: the sweep expanded (product or zip), each case's inputs resolved and its id.

A case is plain data (a dict that travels with its task): the axis values, the vehicle as run (vehicle file
text: base file, ``vehicle.<section>.<key>`` overrides, ``vehicle.scale.*`` factors, ``noise.scale`` on every
sigma), the vehicle identification inverts with, the track (definition text with the ``track.*`` overrides, or
a built folder), times, steps, noise seed and identification options. Its id is a hash of all of it, so the
same inputs give the same id (and the same folder) on every run, and any change gives a new one.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tempfile
from pathlib import Path
from types import MappingProxyType
from typing import Any

from ..errors import InputError
from ..io.tomlfile import read_toml
from ..io.tomlwrite import dumps
from ..io.track_files import TRACK_INPUT, TRACK_IRR, VEL_PROFILE
from ..vehicle.parameters import SensorNoise, VehicleParameters, load_vehicle
from ..vehicle.writer import vehicle_to_toml
from .spec import StudySpec

#: Bumped when the same inputs would be run differently; part of every case id.
CASE_FORMAT = 1


def _set(data: dict, dotted: str, value: Any) -> None:
    node = data
    parts = dotted.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value


def combinations(spec: StudySpec) -> list[dict[str, Any]]:
    """The axis values of every case, in order (``product``: last axis fastest; ``zip``: paired)."""
    names = list(spec.axes)
    if not names:
        return [{}]
    if spec.mode == "zip":
        rows = zip(*(spec.axes[n] for n in names), strict=True)
    else:
        rows = itertools.product(*(spec.axes[n] for n in names))
    return [dict(zip(names, row, strict=True)) for row in rows]


def _noise_scaled(vehicle: VehicleParameters, scale: float) -> VehicleParameters:
    if scale == 1.0:
        return vehicle
    return vehicle.replace(noise=MappingProxyType({
        k: SensorNoise(sigma=n.sigma * scale, bias=n.bias, quantization=n.quantization)
        for k, n in vehicle.noise.items()}))


def case_vehicle(spec: StudySpec, values: dict[str, Any], noise_scale: float) -> VehicleParameters:
    """The vehicle of a case: the base file with its ``vehicle.*`` axes and the noise scale applied.

    Raises
    ------
    InputError
        If an overridden value is refused by :func:`~auscultador.load_vehicle` (naming the axis).
    """
    overrides = {k.split(".", 1)[1]: v for k, v in values.items()
                 if k.startswith("vehicle.") and not k.startswith("vehicle.scale.")}
    if overrides:
        data, _ = read_toml(spec.vehicle, "vehicle file")
        for key, v in overrides.items():
            _set(data, key, v)
        with tempfile.TemporaryDirectory() as tmp:
            f = Path(tmp) / spec.vehicle.name
            f.write_text(dumps(data), encoding="utf-8")
            try:
                vehicle = load_vehicle(f)
            except InputError as exc:
                axes = ", ".join(f"vehicle.{k} = {v!r}" for k, v in overrides.items())
                raise InputError(f"the vehicle with {axes} is refused: {exc.reason}", spec.path,
                                 key=exc.key and f"vehicle.{exc.key}") from None
        vehicle = vehicle.replace(source=spec.vehicle)
    else:
        vehicle = load_vehicle(spec.vehicle)
    factors = {f: float(values.get(f"vehicle.scale.{f}", 1.0)) for f in ("mass", "inertia", "spring", "friction")}
    if any(v != 1.0 for v in factors.values()):
        vehicle = vehicle.scaled(**factors)
    return _noise_scaled(vehicle, noise_scale)


def case_track_definition(spec: StudySpec, values: dict[str, Any]) -> str:
    """The track definition text of a case: the base definition with its ``track.*`` axes set.

    The base text is kept as it is when nothing is overridden; otherwise the definition is written again
    (without its comments), with the paths of measured irregularity files made absolute.
    """
    overrides = {k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("track.")}
    data, text = read_toml(spec.track, "track definition")
    irr = data.get("irregularities", {})
    tables = [irr] + [v for v in irr.values() if isinstance(v, dict)] if isinstance(irr, dict) else []
    relative = [t for t in tables if isinstance(t.get("path"), str) and not Path(t["path"]).is_absolute()]
    if not overrides and not relative:
        return text
    for t in relative:
        t["path"] = str((spec.track.parent / t["path"]).resolve())
    for key, v in overrides.items():
        _set(data, key, v)
    lines = [f"{spec.track.name} with " + (", ".join(f"{k} = {v!r}" for k, v in overrides.items()) or
                                           "absolute file paths")]
    return dumps(data, header="\n".join(lines))


def _folder_digest(folder: Path) -> str:
    h = hashlib.sha256()
    for name in (TRACK_INPUT, TRACK_IRR, VEL_PROFILE):
        f = folder / name
        h.update(name.encode())
        h.update(f.read_bytes() if f.is_file() else b"(missing)")
    return h.hexdigest()


def case_id(inputs: dict) -> str:
    """The id of a case: the first 12 hex digits of the SHA-256 of its inputs (canonical JSON)."""
    blob = json.dumps({"format": CASE_FORMAT, **inputs}, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def resolve_cases(spec: StudySpec) -> list[dict]:
    """Every case of the study, resolved (plain data, JSON-serializable).

    Each dict has ``id``, ``index``, ``axes`` (axis -> value), ``noise`` (enabled, seed, scale), ``identify``
    (options), ``vehicle_toml`` and ``identify_vehicle_toml`` (vehicle file texts), ``track_kind`` and
    ``track_toml`` (a definition's text) or ``track_folder``, ``t_end``, ``dt``, ``start``, ``steps``, and
    ``error`` (a message when the case's inputs are refused, else ``None``; such a case fails without running).
    """
    folder_digest = _folder_digest(spec.track) if spec.track_kind == "folder" else None
    nominal_text = None
    out = []
    for index, values in enumerate(combinations(spec)):
        noise = dict(spec.noise)
        noise.update({k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("noise.")})
        ident = dict(spec.identify)
        ident.update({k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("identify.")})
        case = {"index": index, "axes": values, "noise": noise, "identify": ident, "t_end": spec.t_end,
                "dt": spec.dt, "start": spec.start, "allow_lift_off": spec.allow_lift_off, "steps": list(spec.steps),
                "track_kind": spec.track_kind, "track_source": str(spec.track), "vehicle_source": str(spec.vehicle),
                "study": spec.name, "vehicle_toml": None, "identify_vehicle_toml": None, "track_toml": None,
                "track_folder": None, "track_digest": folder_digest, "error": None}
        try:
            vehicle = case_vehicle(spec, values, float(noise["scale"]))
            case["vehicle_toml"] = vehicle_to_toml(vehicle, header=f"vehicle as run: {spec.vehicle.name} with "
                                                   + _describe(values, "vehicle."))
            if ident["vehicle"] == "case":
                case["identify_vehicle_toml"] = case["vehicle_toml"]
            else:
                if nominal_text is None or noise["scale"] != 1.0:
                    nominal = _noise_scaled(load_vehicle(spec.vehicle), float(noise["scale"]))
                    text = vehicle_to_toml(nominal, header=f"nominal vehicle: {spec.vehicle.name}, noise x "
                                                           f"{noise['scale']!r}")
                    if noise["scale"] == 1.0:
                        nominal_text = text
                else:
                    text = nominal_text
                case["identify_vehicle_toml"] = text
            if spec.track_kind == "definition":
                case["track_toml"] = case_track_definition(spec, values)
            else:
                case["track_folder"] = str(spec.track)
        except InputError as exc:
            case["error"] = f"InputError: {exc}"
        ident_inputs = {k: case[k] for k in ("axes", "noise", "identify", "t_end", "dt", "start", "allow_lift_off",
                                             "steps", "track_kind", "vehicle_toml", "identify_vehicle_toml",
                                             "track_toml", "track_digest", "error")}
        if case["error"] is not None:
            ident_inputs.update(track_source=case["track_source"], vehicle_source=case["vehicle_source"])
        case["id"] = case_id(ident_inputs)
        out.append(case)
    seen = {}
    for c in out:
        if c["id"] in seen:
            raise InputError(f"cases {seen[c['id']]} and {c['index']} have the same inputs ({c['axes']})",
                             spec.path, key="sweep")
        seen[c["id"]] = c["index"]
    return out


def _describe(values: dict, prefix: str) -> str:
    parts = [f"{k} = {v!r}" for k, v in values.items() if k.startswith(prefix) or k == "noise.scale"]
    return ", ".join(parts) or "no changes"
