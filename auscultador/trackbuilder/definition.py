"""The track definition: its TOML schema (``tracks/README.md``), read and validated into a
:class:`TrackDefinition`; every refusal an :class:`~auscultador.errors.InputError` naming the file, the entry and
the rule."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io.tomlfile import TomlReader, read_toml
from ..io.track_files import (
    MAX_ACCEL,
    MAX_SPEED,
    MIN_RADIUS,
    TRACK_IRR_COLUMNS,
)
from ..vehicle.parameters import VehicleParameters, vehicle_or_default
from . import geometry, irregularities, velocity
from .elements import CantElement, PiecewiseLinear, PlanElement, VerticalElement
from .irregularities import CHANNELS, ChannelSpec
from .velocity import Phase, VelocityProfile

#: Track kept beyond the vehicle's front contacts at the run's end (``VehicleParameters.footprint`` gives how
#: far they sit ahead of its position), m: the splines' end knots stay clear of the contacts.
END_MARGIN = 0.031  # 0.2 m beyond G2 for the thesis vehicle, as before

_TOP_KEYS = {"name", "description", "ds", "min_radius", "allow_curvature_jumps", "plan", "vertical", "cant",
             "irregularities", "velocity"}
_PLAN_KEYS = {"straight": {"type", "length"}, "arc": {"type", "length", "angle", "radius", "turn"},
              "clothoid": {"type", "length", "start_curvature", "end_curvature"}}
_VERTICAL_KEYS = {"grade": {"type", "length", "grade"}, "curve": {"type", "length", "radius"}}
_CANT_KEYS = {"constant": {"type", "length", "phi"}, "ramp": {"type", "length"}}
_CHANNEL_KEYS = {"type", "spectrum", "level", "class", "A", "omega_c", "omega_r", "omega_s", "sided", "scale",
                 "amplitude_factor", "wavelength_min", "wavelength_max", "components", "path", "column"}
_IRR_KEYS = _CHANNEL_KEYS - {"components", "path", "column"} | {"seed", "blend_start", "blend_length"} | set(
    CHANNELS)
_VEL_KEYS = {"start", "dt", "phases", "cruise", "duration", "ramp_time"}
_PHASE_KEYS = {"ramp": {"type", "duration", "to"}, "hold": {"type", "duration"}}


@dataclass(frozen=True)
class TrackDefinition:
    """A validated track definition (SI units).

    ``plan``, ``vertical``, ``cant`` are the element lists; ``channels`` the irregularity sources; the
    ``velocity`` profile starts at ``velocity.start``. ``files`` lists the files the definition refers to
    (measured irregularities), which are part of its cache key.
    """

    path: Path
    text: str
    name: str
    description: str
    ds: float
    min_radius: float
    allow_curvature_jumps: bool
    plan: list[PlanElement]
    vertical: list[VerticalElement]
    cant: list[CantElement]
    channels: dict[str, ChannelSpec]
    seed: int
    blend_start: float
    blend_length: float
    velocity: VelocityProfile
    dt: float
    files: list[Path] = field(default_factory=list)
    #: The vehicle whose footprint and limits the definition was checked against (the thesis's by default).
    vehicle: VehicleParameters | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class BuiltTrack:
    """The three tables of a built track: ``track_input`` (n, 11), ``track_irr`` (n, 5), ``vel_profile`` (m, 4)."""

    track_input: np.ndarray
    track_irr: np.ndarray
    vel_profile: np.ndarray


def _parse_plan(r: TomlReader, data: dict) -> list[PlanElement]:
    out = []
    items = r.array_of_tables(data, "plan")
    if not items:
        raise r.error("at least one [[plan]] element is required", "plan")
    for key, kind, e in r.typed_tables(items, "plan", _PLAN_KEYS):
        if kind == "straight":
            out.append(PlanElement("straight", r.number(e, "length", key), key=key))
        elif kind == "arc":
            radius = r.number(e, "radius", key)
            turn = r.choice(e, "turn", key, ("left", "right"))
            if ("length" in e) == ("angle" in e):
                raise r.error("give exactly one of 'length' (m) and 'angle' (degrees)", key)
            length = r.number(e, "length", key) if "length" in e else radius * np.radians(
                r.number(e, "angle", key))
            out.append(PlanElement("arc", length, (1.0 if turn == "left" else -1.0) / radius, key=key))
        else:
            k0 = r.number(e, "start_curvature", key, "any", None)
            k1 = r.number(e, "end_curvature", key, "any", None)
            out.append(PlanElement("clothoid", r.number(e, "length", key), start_curvature=k0, end_curvature=k1,
                                   key=key))
    return out


def _parse_vertical(r: TomlReader, data: dict) -> list[VerticalElement]:
    out = []
    for key, kind, e in r.typed_tables(r.array_of_tables(data, "vertical"), "vertical", _VERTICAL_KEYS):
        if kind == "grade":
            grade = r.number(e, "grade", key, "any")
            if abs(grade) > 0.1:
                raise r.error(f"grade {grade!r} is steeper than 0.1 (100 per mille): a grade is rise over run, "
                              "not per mille or percent", f"{key}.grade")
            out.append(VerticalElement("grade", r.number(e, "length", key), grade=grade, key=key))
        else:
            if ("length" in e) == ("radius" in e):
                raise r.error("give exactly one of 'length' (m) and 'radius' (m)", key)
            length = r.number(e, "length", key) if "length" in e else None
            radius = r.number(e, "radius", key) if "radius" in e else None
            out.append(VerticalElement("curve", length, radius=radius, key=key))
    return out


def _parse_cant(r: TomlReader, data: dict) -> list[CantElement]:
    out = []
    for key, kind, e in r.typed_tables(r.array_of_tables(data, "cant"), "cant", _CANT_KEYS):
        phi = r.number(e, "phi", key, "any", 0.0) if kind == "constant" else 0.0
        if abs(phi) > 0.2:
            raise r.error(f"cant angle {phi!r} rad exceeds 0.2 rad (11 degrees): phi is in radians",
                          f"{key}.phi")
        out.append(CantElement(kind, r.number(e, "length", key), phi=phi, key=key))
    return out


def _parse_channel(r: TomlReader, tbl: dict, base: dict, key: str, ds: float, length: float) -> ChannelSpec:
    """One channel's spec: its own keys over the [irregularities] defaults in ``base``."""
    merged = {k: v for k, v in base.items() if k in _CHANNEL_KEYS}
    merged.update(tbl)

    def where(name: str) -> str:
        return f"{key}.{name}" if name in tbl else f"irregularities.{name}"

    def num(name: str, rule: str, default: Any) -> Any:
        k = where(name)
        return r.number({name: merged[name]} if name in merged else {}, name, k.rsplit(".", 1)[0], rule,
                        default)

    kind = r.choice(merged, "type", where("type").rsplit(".", 1)[0], ("none", "psd", "sinusoids", "file"), "none")
    amplitude_factor = num("amplitude_factor", "nonneg", 1.0)
    if kind == "none":
        return ChannelSpec("none", key=key)
    if kind == "psd":
        return _psd_channel(r, merged, where, num, key, ds, length, amplitude_factor)
    if kind == "sinusoids":
        return _sinusoids_channel(r, tbl, key, ds, amplitude_factor)
    p = merged.get("path")
    if not isinstance(p, str):
        raise r.error("a 'file' channel needs path = \"...\" (a trackIrr.txt, relative to this file)",
                      f"{key}.path")
    fpath = (r.path.parent / p).resolve()
    if not fpath.is_file():
        if fpath.exists():
            kind = "a folder" if fpath.is_dir() else "not a regular file (a device, FIFO or socket)"
            raise r.error(f"measured irregularity file {fpath} is {kind}: only regular files are read",
                          where("path"))
        raise r.error(f"measured irregularity file {fpath} does not exist", where("path"))
    column = r.choice(merged, "column", where("column").rsplit(".", 1)[0], TRACK_IRR_COLUMNS[1:], None)
    return ChannelSpec("file", amplitude_factor=amplitude_factor, path=fpath, column=column, key=key)


def _psd_channel(r: TomlReader, merged: dict, where, num, key: str, ds: float, length: float,
                 amplitude_factor: float) -> ChannelSpec:
    """A ``psd`` channel: its spectrum's keys and its wavelength band, checked against ``ds`` and the length."""
    spectrum = r.choice(merged, "spectrum", where("spectrum").rsplit(".", 1)[0], irregularities.SPECTRA,
                        "erri_b176")
    level = r.choice(merged, "level", where("level").rsplit(".", 1)[0], ("low", "high"), "high")
    fra_class = r.choice(merged, "class", where("class").rsplit(".", 1)[0], (1, 2, 3, 4, 5, 6), 4)
    A = num("A", "nonneg", None)
    wmin = num("wavelength_min", "positive", 0.3)
    wmax = num("wavelength_max", "positive", 10.0)
    if wmin >= wmax:
        raise r.error(f"wavelength_min ({wmin:.6g} m) must be smaller than wavelength_max ({wmax:.6g} m)",
                      where("wavelength_min"))
    if wmin < 4 * ds:
        raise r.error(f"wavelength_min ({wmin:.6g} m) must be at least 4 samples (4 ds = {4 * ds:.6g} m)",
                      where("wavelength_min"))
    if wmax > 2 * length:
        raise r.error(f"wavelength_max ({wmax:.6g} m) exceeds twice the track length ({2 * length:.6g} m)",
                      where("wavelength_max"))
    return ChannelSpec(
        "psd", spectrum=spectrum, level=level, fra_class=fra_class, A=A,
        omega_c=num("omega_c", "positive", None), omega_r=num("omega_r", "positive", None),
        omega_s=num("omega_s", "positive", None),
        sided=r.choice(merged, "sided", where("sided").rsplit(".", 1)[0], ("one", "two"), "one"),
        scale=num("scale", "positive", 1.0), amplitude_factor=amplitude_factor,
        wavelength_min=wmin, wavelength_max=wmax, key=key)


def _sinusoids_channel(r: TomlReader, tbl: dict, key: str, ds: float, amplitude_factor: float) -> ChannelSpec:
    """A ``sinusoids`` channel: its components, each ``{amplitude, wavelength, phase}`` or a 3-list."""
    comps = tbl.get("components")
    if not isinstance(comps, list) or not comps:
        raise r.error("a 'sinusoids' channel needs components = [{amplitude, wavelength, phase}, ...] "
                      "(m, m, rad)", f"{key}.components")
    out = []
    for j, c in enumerate(comps):
        ck = f"{key}.components[{j}]"
        if isinstance(c, list):
            if len(c) != 3:
                raise r.error("expected [amplitude, wavelength, phase] (m, m, rad)", ck)
            c = dict(zip(("amplitude", "wavelength", "phase"), c, strict=True))
        c = r.table(c, ck)
        r.check_keys(c, {"amplitude", "wavelength", "phase"}, ck)
        a = r.number(c, "amplitude", ck, "any")
        wavelength = r.number(c, "wavelength", ck)
        if wavelength < 4 * ds:
            raise r.error(f"wavelength {wavelength:.6g} m is shorter than 4 samples (4 ds = {4 * ds:.6g} m)",
                          f"{ck}.wavelength")
        out.append((a, wavelength, r.number(c, "phase", ck, "any", 0.0)))
    return ChannelSpec("sinusoids", amplitude_factor=amplitude_factor, components=tuple(out), key=key)


def _parse_velocity(r: TomlReader, data: dict) -> tuple[VelocityProfile, float]:
    v = r.table(data.get("velocity", None), "velocity") if "velocity" in data else None
    if v is None:
        raise r.error("missing [velocity] table (the run's advance profile)", "velocity")
    r.check_keys(v, _VEL_KEYS, "velocity")
    start = r.number(v, "start", "velocity", "positive", 0.5)
    dt = r.number(v, "dt", "velocity", "positive", 0.01)
    if not 1e-4 <= dt <= 0.1:
        raise r.error(f"dt = {dt!r} s must be within 1e-4..0.1 s", "velocity.dt")
    if "phases" in v:
        if {"cruise", "duration", "ramp_time"} & set(v):
            raise r.error("give either [[velocity.phases]] or cruise/duration/ramp_time, not both", "velocity")
        items = v["phases"]
        if not isinstance(items, list) or not items or not all(isinstance(e, dict) for e in items):
            raise r.error("expected a non-empty array of tables ([[velocity.phases]])", "velocity.phases")
        phases = []
        for key, kind, e in r.typed_tables(items, "velocity.phases", _PHASE_KEYS):
            to = r.number(e, "to", key, "nonneg") if kind == "ramp" else 0.0
            if to > MAX_SPEED:
                raise r.error(f"speed {to!r} m/s exceeds {MAX_SPEED} m/s", f"{key}.to")
            phases.append(Phase(kind, r.number(e, "duration", key), to, key))
    else:
        cruise = r.number(v, "cruise", "velocity")
        if cruise > MAX_SPEED:
            raise r.error(f"speed {cruise!r} m/s exceeds {MAX_SPEED} m/s", "velocity.cruise")
        duration = r.number(v, "duration", "velocity")
        ramp = r.number(v, "ramp_time", "velocity", "positive", 2.0)
        if duration <= ramp:
            raise r.error(f"duration ({duration:.6g} s) must be longer than ramp_time ({ramp:.6g} s)",
                          "velocity.duration")
        phases = velocity.cruise_phases(cruise, duration, ramp)
    prof = VelocityProfile(start, phases)
    for p, dv in zip(phases, prof.speed_changes, strict=True):
        acc = abs(dv) * 1.875 / p.duration
        if acc > MAX_ACCEL:
            raise r.error(f"the speed change of {dv:.6g} m/s in {p.duration:.6g} s peaks at {acc:.6g} m/s^2, "
                          f"above {MAX_ACCEL} m/s^2: make it longer", f"{p.key}.duration" if "[" in p.key
                          else p.key)
    return prof, dt


def _parse_irregularities(r: TomlReader, data: dict, prof: VelocityProfile, b: float, ds: float,
                          length: float) -> tuple[int, float, float, dict[str, ChannelSpec], list[Path]]:
    """The ``[irregularities]`` table: seed, blend (after the vehicle's front contacts at ``b``), channels, files."""
    irr = r.table(data.get("irregularities", {}), "irregularities")
    r.check_keys(irr, _IRR_KEYS, "irregularities")
    seed = irr.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise r.error(f"seed must be an integer >= 0, got {seed!r}", "irregularities.seed")
    blend_start = r.number(irr, "blend_start", "irregularities", "positive", prof.start + 1.0)
    blend_length = r.number(irr, "blend_length", "irregularities", "positive", 0.5)
    if blend_start < b - 1e-12:
        raise r.error(f"blend_start = {blend_start:.6g} m is inside the vehicle's initial span (its front "
                      f"contacts are at s = {b:.6g} m): the irregularities must be zero under the vehicle at the "
                      "start", "irregularities.blend_start")
    if blend_start + blend_length >= length:
        raise r.error(f"blend_start + blend_length = {blend_start + blend_length:.6g} m is not inside the track "
                      f"(length {length:.6g} m): the track would have no irregularities at full size",
                      "irregularities.blend_start")
    channels = {}
    files = []
    for ch in CHANNELS:
        tbl = r.table(irr.get(ch, {}), f"irregularities.{ch}")
        r.check_keys(tbl, _CHANNEL_KEYS, f"irregularities.{ch}")
        spec = _parse_channel(r, tbl, irr, f"irregularities.{ch}", ds, length)
        channels[ch] = spec
        if spec.path is not None:
            files.append(spec.path)
    return seed, blend_start, blend_length, channels, files


def _check_flat_zero(r: TomlReader, f: PiecewiseLinear, a: float, b: float, what: str, key: str) -> None:
    """Refuse unless ``f`` is identically 0 on [a, b]."""
    pts = np.concatenate([[a, b], f.breaks[(f.breaks > a) & (f.breaks < b)]])
    left = np.clip(pts - 1e-12, a, b)
    if np.any(np.abs(f(pts)) > 1e-15) or np.any(np.abs(f(left)) > 1e-15) or np.any(
            np.abs(f.derivative(pts)) > 1e-15):
        raise r.error(f"the vehicle's initial span s = {a:.6g}..{b:.6g} m must lie on {what}, so its initial "
                      "state (at rest, all angles 0) satisfies the constraints; lengthen the first element or "
                      "move velocity.start", key)


def _check_run_fits(r: TomlReader, prof: VelocityProfile, length: float, vehicle: VehicleParameters,
                    angles: tuple, elements: tuple) -> float:
    """The vehicle's footprint at the start must lie on a straight, level, uncanted stretch of the track, and at
    the run's end on the track; returns where its front contacts start (s, m)."""
    rho_h, theta, phi = angles
    vertical, cant = elements
    # The vehicle's contact points, relative to its position s_V (= xG2 on the straight start), from its geometry.
    behind, ahead = vehicle.footprint()
    a, b = prof.start - behind, prof.start + ahead
    if a < 0:
        raise r.error(f"velocity.start = {prof.start:.6g} m puts the rear wheels at s = {a:.6g} m, before the "
                      f"track's start: it must be >= {behind:.6g} m", "velocity.start")
    _check_flat_zero(r, rho_h, a, b, "a straight", "plan[0]")
    _check_flat_zero(r, theta, a, b, "level track", "vertical[0]" if vertical else "vertical")
    _check_flat_zero(r, phi, a, b, "uncanted track", "cant[0]" if cant else "cant")
    if prof.end + ahead + END_MARGIN > length + 1e-9:
        raise r.error(f"the run ends at s = {prof.end:.6g} m but the track is {length:.6g} m long and the vehicle "
                      f"needs {ahead + END_MARGIN:.6g} m beyond its position (its front contacts {ahead:.6g} m ahead "
                      f"of G2, plus {END_MARGIN:g} m): shorten the run or lengthen the track", "velocity")
    return b


def load_definition(path: str | Path, vehicle: VehicleParameters | None = None) -> TrackDefinition:
    """Read and validate a track definition (TOML; schema in ``tracks/README.md``).

    Parameters
    ----------
    path
        A track definition (TOML), e.g. one of the shipped ``tracks/*.toml``.
    vehicle
        The vehicle to run on it: its footprint must fit the straight, level start and the track's end, and its
        ``min_curve_radius`` bounds ``min_radius`` (default the thesis's, :func:`~auscultador.load_vehicle`).

    Returns
    -------
    TrackDefinition
        The parsed elements, irregularity channels and velocity profile, and the text they came from.

    Raises
    ------
    InputError
        For any impossible or malformed entry; the message names the file, the entry and the rule.
    """
    vehicle = vehicle_or_default(vehicle)
    path = Path(path)
    data, text = read_toml(path, "track definition")
    r = TomlReader(path, text)
    r.check_keys(data, _TOP_KEYS, "")
    name, description = r.name_and_description(data, path.stem)
    ds = r.number(data, "ds", "", "positive", 0.01)
    if not 1e-4 <= ds <= 0.1:
        raise r.error(f"ds = {ds!r} m must be within 1e-4..0.1 m", "ds")
    min_radius = r.number(data, "min_radius", "", "positive", vehicle.min_curve_radius)
    if min_radius < vehicle.min_curve_radius:
        raise r.error(f"min_radius = {min_radius!r} m is below the vehicle's min_curve_radius "
                      f"{vehicle.min_curve_radius:g} m ({vehicle.source}): the vehicle is not allowed on tighter "
                      "curves", "min_radius")
    if min_radius < MIN_RADIUS:
        raise r.error(f"min_radius = {min_radius!r} m is below {MIN_RADIUS} m, the smallest radius a track file "
                      "may contain", "min_radius")
    jumps = data.get("allow_curvature_jumps", False)
    if not isinstance(jumps, bool):
        raise r.error(f"expected true or false, got {jumps!r}", "allow_curvature_jumps")

    plan = _parse_plan(r, data)
    vertical = _parse_vertical(r, data)
    cant = _parse_cant(r, data)
    length = float(sum(e.length for e in plan))
    # Resolving here reports joining errors at load time.
    try:
        rho_h = geometry.resolve_plan(plan, min_radius, jumps, path)
        theta = geometry.resolve_vertical(vertical, length, min_radius, path)
        phi = geometry.resolve_cant(cant, length, path)
    except InputError as exc:
        if exc.key is None or exc.line is not None:
            raise
        raise r.error(exc.reason, exc.key) from None

    prof, dt = _parse_velocity(r, data)
    b = _check_run_fits(r, prof, length, vehicle, (rho_h, theta, phi), (vertical, cant))

    seed, blend_start, blend_length, channels, files = _parse_irregularities(r, data, prof, b, ds, length)
    return TrackDefinition(path=path, text=text, name=name, description=description, ds=ds, min_radius=min_radius,
                           allow_curvature_jumps=jumps, plan=plan, vertical=vertical, cant=cant, channels=channels,
                           seed=seed, blend_start=blend_start, blend_length=blend_length, velocity=prof, dt=dt,
                           files=files, vehicle=vehicle)
