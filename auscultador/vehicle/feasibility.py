"""Whether a vehicle can run on a track at all: quasi-static checks made before a model is built or a run starts.

This module owns the refusals that need both the vehicle and the track tables (numpy only, no CasADi):

- an advance profile that takes the vehicle's footprint (:meth:`VehicleParameters.footprint`) off the rails;
- a horizontal curve tighter than the vehicle file's ``limits.min_curve_radius``;
- an advance speed at which a wheel would lift: the lateral acceleration v² ρ_h (less the cant's g φ) against
  the overturning limit g·(L ± y_G)/h_G of the vehicle's centre of mass at the straight start, and the vertical
  acceleration v² z'' the vehicle must follow over each rail's vertical irregularity against g. A quasi-static
  demand above :data:`SAFETY_FACTOR` of its limit is refused: the dynamic load transfer (pitch and roll of the
  chassis, the light guide bodies on their spring) adds about as much again; at 10 m/s on the default track the
  quasi-static demands are ~0.8 of the limits and the simulated vertical contact forces turn negative.

The builder refuses such a speed; for track files (which may come from a study of exactly that) it is a warning
when a model is built, and the simulator's run-time lift-off check (contact forces from the multipliers) decides.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from .parameters import VehicleParameters

#: Fraction of a quasi-static limit (overturning, or g for vertical following) a track may demand.
SAFETY_FACTOR = 0.5


def centre_of_mass(vehicle: VehicleParameters) -> tuple[float, float]:
    """Lateral position y_G and height h_G (m) of the whole vehicle's centre of mass above the rails' plane,
    at the spec's straight start (all angles 0)."""
    rG2 = vehicle.g2_start_offset
    rG3 = rG2 + vehicle.G2G3
    rG5 = rG3 + vehicle.G3G5
    rG4 = rG5 + np.array([vehicle.G5G4_xz[0], vehicle.w_nominal, vehicle.G5G4_xz[1]])
    m = np.array([vehicle.masses[i] for i in (2, 3, 4, 5)])
    r = np.array([rG2, rG3, rG4, rG5])
    g = (m[:, None] * r).sum(axis=0) / m.sum()
    return float(g[1]), float(g[2])


def check_curvature(track_input: np.ndarray, vehicle: VehicleParameters, path: str | Path | None = None,
                    lines: np.ndarray | None = None) -> None:
    """Refuse a horizontal curvature above ``1 / vehicle.min_curve_radius``.

    Parameters
    ----------
    track_input
        ``(n, 11)`` trackInput columns.
    vehicle
        The vehicle.
    path, lines
        The file and the 1-based line of each row, for the message.

    Raises
    ------
    InputError
        Naming the file, the line, the column ``rho_h`` and the vehicle's limit.
    """
    rho = np.abs(track_input[:, 4])
    bad = np.flatnonzero(rho > (1 + 1e-9) / vehicle.min_curve_radius)
    if bad.size:
        i = int(bad[np.argmax(rho[bad])])
        line = None if lines is None else int(lines[i])
        src = f" (vehicle file {vehicle.source})" if vehicle.source else ""
        raise InputError(f"column 5 (rho_h) = {track_input[i, 4]:.6g} 1/m at s = {track_input[i, 0]:.6g} m is a "
                         f"radius of {1 / rho[i]:.4g} m, below the vehicle's min_curve_radius "
                         f"{vehicle.min_curve_radius:g} m{src}", path, line=line)


def speed_demands(track_input: np.ndarray, track_irr: np.ndarray | None, vel_profile: np.ndarray,
                  vehicle: VehicleParameters) -> dict[str, tuple[float, float, float]]:
    """The worst quasi-static demand of each kind, as ``{kind: (ratio to its limit, s, speed)}``.

    Kinds: ``"lateral"`` (v² ρ_h − g φ against the overturning limit) and ``"vertical"`` (v² z'' of a rail's
    vertical irregularity against g). The speed at each s is the profile's, interpolated.
    """
    s_run, v_run = vel_profile[:, 0], np.abs(vel_profile[:, 1])
    out = {}
    y_g, h_g = centre_of_mass(vehicle)
    g = vehicle.g
    # The track where the vehicle runs, and the fastest it passes each sample.
    s = track_input[:, 0]
    inside = (s >= s_run.min()) & (s <= s_run.max())
    order = np.argsort(s_run, kind="stable")
    if inside.any():
        speed = np.interp(s[inside], s_run[order], v_run[order])
        a_y = speed**2 * track_input[inside, 4] - g * np.sin(track_input[inside, 1])
        # Centrifugal to the right (a_y > 0, left turn) tips the vehicle about the right rail, arm L + y_G.
        limit = np.where(a_y > 0, g * (vehicle.L + y_g) / h_g, g * (vehicle.L - y_g) / h_g)
        ratio = np.abs(a_y) / limit
        i = int(np.argmax(ratio))
        out["lateral"] = (float(ratio[i]), float(s[inside][i]), float(speed[i]))
    if track_irr is not None and len(track_irr) > 4:
        si = track_irr[:, 0]
        ins = (si >= s_run.min()) & (si <= s_run.max())
        if ins.sum() > 4:
            speed = np.interp(si[ins], s_run[order], v_run[order])
            worst = (0.0, float(si[ins][0]), float(speed[0]))
            for z in (track_irr[:, 4] + track_irr[:, 2] / 2, track_irr[:, 4] - track_irr[:, 2] / 2):
                d2 = np.gradient(np.gradient(z, si), si)[ins]
                # A rail falling away faster than g can pull the vehicle down leaves its wheels.
                ratio = np.maximum(-speed**2 * d2, 0.0) / g
                i = int(np.argmax(ratio))
                if ratio[i] > worst[0]:
                    worst = (float(ratio[i]), float(si[ins][i]), float(speed[i]))
            out["vertical"] = worst
    return out


def check_speed(track_input: np.ndarray, track_irr: np.ndarray | None, vel_profile: np.ndarray,
                vehicle: VehicleParameters, path: str | Path | None = None, key: str | None = None) -> None:
    """Refuse a profile whose quasi-static demands exceed :data:`SAFETY_FACTOR` of their limits.

    Raises
    ------
    InputError
        Naming the file (and ``key``), the position, the speed and the reason.
    """
    y_g, h_g = centre_of_mass(vehicle)
    for kind, (ratio, s, speed) in speed_demands(track_input, track_irr, vel_profile, vehicle).items():
        if ratio <= SAFETY_FACTOR:
            continue
        v_ok = speed * np.sqrt(SAFETY_FACTOR / ratio)
        if kind == "lateral":
            why = (f"the lateral acceleration there is {ratio:.2f} of the {vehicle.g * vehicle.L / h_g:.3g} m/s^2 "
                   f"at which the vehicle overturns (half gauge {vehicle.L:g} m, centre of mass {h_g:.3g} m high)")
        else:
            why = (f"the rail's vertical irregularity falls away there at {ratio:.2f} g (v^2 z''): the wheels "
                   "cannot follow it")
        raise InputError(f"speed {speed:.3g} m/s at s = {s:.6g} m would lift a wheel: {why}; keep it below "
                         f"{v_ok:.3g} m/s (at most {SAFETY_FACTOR:g} of the quasi-static limit, as dynamic load "
                         "transfer adds about as much)", path, key=key)


class FeasibilityWarning(UserWarning):
    """A track file's speed profile that would likely lift a wheel (the run-time check decides)."""


def check_footprint(positions: np.ndarray, s_range: tuple[float, float], vehicle: VehicleParameters,
                    path: str | Path | None = None, lines: np.ndarray | None = None, *,
                    extension: float | None = None) -> None:
    """Refuse a position of G2 that puts one of the vehicle's contacts off the rails' arc-length domain.

    Parameters
    ----------
    positions
        Arc lengths of G2 (the velProfile's first column), m.
    s_range
        Where the rails are defined (the data continued at both ends), m.
    vehicle
        The vehicle, whose :meth:`~VehicleParameters.footprint` is checked.
    path, lines
        The profile file and the 1-based line of each row, for the message.
    extension
        How far the data are continued at each end (m), for the message.

    Raises
    ------
    InputError
        At the first position whose footprint leaves ``s_range``.
    """
    behind, ahead = vehicle.footprint()
    lo, hi = s_range
    positions = np.asarray(positions, dtype=float)
    bad = np.flatnonzero((positions - behind < lo) | (positions + ahead > hi))
    if bad.size:
        i = bad[0]
        cont = "" if extension is None else f"the data continued by {extension:g} m at both ends; "
        raise InputError(f"the profile puts the vehicle at s = {positions[i]:.6g} m, outside the track "
                         f"[{lo:.6g}, {hi:.6g}] m ({cont}the vehicle needs {behind:.6g} m behind and {ahead:.6g} m "
                         "ahead)", path, line=None if lines is None else int(lines[i]))


def check_vehicle_on_track(vehicle: VehicleParameters, track) -> None:
    """The checks for a :class:`~auscultador.track.Track` (called when a model is built on it).

    A profile that takes the vehicle's footprint off the rails is refused (:func:`check_footprint`: a track
    loaded for another vehicle), and so is a curve below the vehicle's ``min_curve_radius``; a speed above
    :data:`SAFETY_FACTOR` of the quasi-static limits is a :class:`FeasibilityWarning` only, because track files
    may come from studies of exactly that, and the simulator's run-time lift-off check (contact forces from the
    multipliers) decides.
    The builder (:func:`auscultador.trackbuilder.build_arrays`) refuses such speeds outright.

    Raises
    ------
    InputError
        A curve below the vehicle's ``min_curve_radius``, naming the file, the line and the column; a profile
        off the rails.
    """
    from ..io import track_files as tf

    folder = Path(track.source) if track.source is not None else None
    if track.profile is not None:
        check_footprint(track.profile[:, 0], track.s_range, vehicle,
                        None if folder is None else folder / tf.VEL_PROFILE, extension=track.extension)
    lines = None
    if folder is not None and (folder / tf.TRACK_INPUT).is_file():
        rho = np.abs(track.design[:, 4])
        if np.any(rho > (1 + 1e-9) / vehicle.min_curve_radius):
            # Only on a refusal: the file's line numbers (comments and blank lines are skipped).
            _, lines = tf.read_table(folder / tf.TRACK_INPUT, 11, tf.TRACK_INPUT_COLUMNS)
    check_curvature(track.design, vehicle, None if folder is None else folder / tf.TRACK_INPUT, lines)
    if track.profile is not None:
        try:
            check_speed(track.design, track.irregularities, track.profile, vehicle,
                        None if folder is None else folder / tf.VEL_PROFILE)
        except InputError as exc:
            warnings.warn(f"{exc} (the run stops if a wheel does lift off)", FeasibilityWarning, stacklevel=3)
