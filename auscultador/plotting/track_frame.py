"""Where a run is relative to its track: G2's arc length, the track frame along the centre line and a point's
offset from it (numbers for the figures; nothing drawn here)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..rotations import euler_rotation_np
from ..simulation import SimulationResult
from ..track import Track
from ..vehicle import VehicleParameters
from ..vehicle.parameters import vehicle_or_default


def g2_arc_length(result: SimulationResult, vehicle: VehicleParameters | None = None) -> np.ndarray:
    """The arc length s_V of G2 along the run: sT plus G2's lead over the rear left contact T.

    Parameters
    ----------
    result
        The run, whose rear left contact's arc length sT is read.
    vehicle
        The vehicle that ran (its :attr:`~VehicleParameters.g2_ahead_of_t`, −G2O1x); default the thesis's.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` arc lengths, m.
    """
    return result["sT"] + vehicle_or_default(vehicle).g2_ahead_of_t


def frame_at(track: Track, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre-line points ``(n, 3)`` and frames ``(n, 3, 3)`` A_t = Rz(ψ) Ry(θ) Rx(φ) at ``s``."""
    ang = np.atleast_2d(track.design_angles(s))
    R = np.atleast_2d(track.centre(s))
    A = euler_rotation_np(ang[:, 0], ang[:, 1], ang[:, 2])
    return R, A


def centre_line_offset(track: Track, points: np.ndarray, s_guess: np.ndarray,
                       iterations: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Foot points and track-frame offsets of ``points`` from the centre line.

    The arc length of each point is refined by Newton steps on the longitudinal offset (the frame's X axis is
    the centre line's unit tangent), starting from ``s_guess``.

    Parameters
    ----------
    track
        The track.
    points
        ``(n, 3)`` positions, m.
    s_guess
        ``(n,)`` starting arc lengths, m.
    iterations
        Newton steps.

    Returns
    -------
    s : numpy.ndarray
        ``(n,)`` arc lengths of the foot points, m.
    offset : numpy.ndarray
        ``(n, 3)`` offset in the track frame [longitudinal (≈ 0), lateral (left +), vertical], m.
    """
    lo, hi = track.s_range
    s = np.clip(np.asarray(s_guess, float).copy(), lo, hi)
    for _ in range(iterations):
        R, A = frame_at(track, s)
        s = np.clip(s + np.einsum("ni,ni->n", A[:, :, 0], points - R), lo, hi)
    R, A = frame_at(track, s)
    return s, np.einsum("nij,ni->nj", A, points - R)


def check_run_on_track(result: SimulationResult, track: Track) -> None:
    lo, hi = track.s_range
    arc = result.s[:, 2:]
    if arc.min() < lo - 1e-9 or arc.max() > hi + 1e-9:
        raise InputError(f"the run's contact arc lengths span [{arc.min():.6g}, {arc.max():.6g}] m, outside the "
                         f"track's [{lo:.6g}, {hi:.6g}] m: is this the track the run was simulated on?",
                         track.source)
