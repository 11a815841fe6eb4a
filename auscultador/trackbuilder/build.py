"""A definition built into its three tables and written as the thesis's track files (plus a copy of the TOML)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.outputs import check_output_dir
from ..io.track_files import (
    MAX_IRREGULARITY,
    TRACK_INPUT,
    TRACK_IRR,
    TRACK_NOTE,
    VEL_PROFILE,
    atomic_write_text,
    write_track,
)
from ..vehicle.feasibility import check_speed
from ..vehicle.parameters import VehicleParameters, vehicle_or_default
from . import geometry, irregularities
from .definition import BuiltTrack, TrackDefinition, load_definition
from .irregularities import CHANNELS

#: Bumped whenever the same definition would build different files; part of the cache key.
BUILDER_VERSION = "2"   # 2: data files without comment headers (note in README.txt)
#: Copy of the definition written next to the three files, for provenance and plots.
DEFINITION_COPY = "definition.toml"


def build_arrays(definition: TrackDefinition) -> BuiltTrack:
    """Build the three tables of a definition.

    Parameters
    ----------
    definition
        From :func:`load_definition`.

    Returns
    -------
    BuiltTrack

    Raises
    ------
    InputError
        If a synthesized irregularity is larger than the track files accept.
    """
    d = definition
    length = float(sum(e.length for e in d.plan))
    rho_h = geometry.resolve_plan(d.plan, d.min_radius, d.allow_curvature_jumps, d.path)
    theta = geometry.resolve_vertical(d.vertical, length, d.min_radius, d.path)
    phi = geometry.resolve_cant(d.cant, length, d.path)
    s = geometry.sample_grid(length, d.ds)
    track_input = geometry.centre_line(rho_h, theta, phi, s)
    track_irr = irregularities.synthesize(s, d.channels, d.seed, d.blend_start, d.blend_length, d.path)
    for j, ch in enumerate(CHANNELS, start=1):
        peak = float(np.max(np.abs(track_irr[:, j])))
        if peak > MAX_IRREGULARITY:
            raise InputError(f"the {ch} irregularity reaches {peak * 1e3:.4g} mm, above the "
                             f"{MAX_IRREGULARITY * 1e3:g} mm a track file may hold: lower amplitude_factor or "
                             "check the scale", d.path, key=f"irregularities.{ch}")
    vel = d.velocity.table(d.dt)
    check_speed(track_input, track_irr, vel, vehicle_or_default(d.vehicle), d.path,
                key="velocity")
    return BuiltTrack(track_input, track_irr, vel)


def _note(d: TrackDefinition, digest: str) -> str:
    return (f"track '{d.name}' built by auscultador.trackbuilder {BUILDER_VERSION} from {d.path.name} "
            f"(sha256 {digest})\nconventions: A_t = Rz(psi) Ry(theta) Rx(phi); theta > 0 pitches X down; "
            "phi > 0 raises the left rail; rho_h > 0 turns left")


def definition_digest(d: TrackDefinition) -> str:
    h = hashlib.sha256()
    h.update(f"auscultador.trackbuilder {BUILDER_VERSION}\n".encode())
    h.update(d.text.encode("utf-8"))
    for f in d.files:
        h.update(f.read_bytes())
    return h.hexdigest()


def write_built(d: TrackDefinition, out_dir: str | Path, digest: str) -> Path:
    # Before the build: the folder must take the files, and none of them may be the definition or a
    # measured irregularity file it reads.
    check_output_dir(out_dir, (TRACK_INPUT, TRACK_IRR, VEL_PROFILE, TRACK_NOTE, DEFINITION_COPY), "out",
                     [d.path, *d.files])
    built = build_arrays(d)
    folder = write_track(out_dir, built.track_input, built.track_irr, built.vel_profile, _note(d, digest[:16]))
    atomic_write_text(Path(folder) / DEFINITION_COPY, d.text)
    return Path(folder)


def build_track(definition_path: str | Path, out_dir: str | Path, vehicle: VehicleParameters | None = None) -> Path:
    """Build a definition into ``out_dir``: trackInput.txt, trackIrr.txt, velProfile.txt (+ a copy of the TOML).

    Parameters
    ----------
    definition_path
        The TOML definition.
    out_dir
        Folder to write (created if needed; the files are replaced atomically).
    vehicle
        The vehicle the track is for (its footprint, curve and speed limits are checked; default the thesis's).

    Returns
    -------
    pathlib.Path
        ``out_dir``.

    Raises
    ------
    InputError
        If the definition is refused.
    """
    d = load_definition(definition_path, vehicle)
    return write_built(d, out_dir, definition_digest(d))
