"""Figures of the vehicle's motion on the track (the thesis's figures 5.9-5.18): G2's trajectory, the bodies'
angles, w against the gauge, the guide's roll against the cross level and its deviation from the design frame."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..simulation import SimulationResult
from ..track import Track
from ..vehicle import VehicleParameters
from ..vehicle.parameters import vehicle_or_default
from .base import new_figure, single_axes
from .track_frame import centre_line_offset, g2_arc_length


def g2_trajectory_figure(result: SimulationResult, track: Track, *,
                         vehicle: VehicleParameters | None = None, fig: Figure | None = None) -> Figure:
    """G2's trajectory over the centre line: plan view (m) and lateral offset from the centre line (mm) vs s.

    Parameters
    ----------
    result
        The run whose G2 is drawn.
    track
        The track it ran on, whose centre line is drawn under G2.
    vehicle
        The vehicle that ran (G2's lead over the rear left contact T gives the first guess of G2's arc length);
        default the thesis's.
    fig
        An empty figure for the two axes (default: a new one on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"centre_line"``, ``"g2_plan"`` and ``"g2_lateral_offset"`` (mm).
    """
    rG2 = result.q[:, :3]
    s_g2, off = centre_line_offset(track, rG2, g2_arc_length(result, vehicle))
    lo, hi = track.s_range
    margin = 0.5
    s_line = np.linspace(max(lo, s_g2.min() - margin), min(hi, s_g2.max() + margin), 800)
    R = track.centre(s_line)
    fig, (ax1, ax2) = new_figure(2, 1, sharex=False, height=3.4, fig=fig)
    ax1.plot(R[:, 0], R[:, 1], "k--", lw=1, label="centre line", gid="centre_line")
    ax1.plot(rG2[:, 0], rG2[:, 1], "C0", lw=1.5, label="G2", gid="g2_plan")
    ax1.plot(rG2[0, 0], rG2[0, 1], "o", color="C0", ms=4)
    ax1.set_xlabel("X (m)")
    ax1.set_ylabel("Y (m)")
    ax1.set_title("Trajectory of G2 over the centre line (plan view)")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(loc="best")
    ax2.plot(s_g2, 1e3 * off[:, 1], "C0", label="lateral offset of G2 (left +)", gid="g2_lateral_offset")
    ax2.set_xlabel("arc length of G2, s (m)")
    ax2.set_ylabel("lateral offset (mm)")
    ax2.set_title("G2's lateral offset from the centre line (nominal: L − G2O1y)")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="best")
    return fig


def body_angles_figure(result: SimulationResult, track: Track | None = None, body: int = 2, *,
                       vehicle: VehicleParameters | None = None, fig: Figure | None = None) -> Figure:
    """The angles φ, θ, ψ of body 2 (chassis) or 3 (guide) against time.

    φ and θ are drawn in mrad, ψ in rad; with a track, the design angles φt, θt, ψt at G2's arc length are
    drawn dashed for reference.

    Parameters
    ----------
    result
        The run whose body angles are drawn.
    track
        The track it ran on (optional: the design angles for reference).
    body
        2 or 3.
    vehicle
        The vehicle that ran (G2's lead over the rear left contact T places the design angles under G2);
        default the thesis's.
    fig
        An empty figure for the three angles' axes (default: a new one on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"phi{body}"``, ``"theta{body}"``, ``"psi{body}"`` (in the axis units).
    """
    if body not in (2, 3):
        raise ValueError(f"body must be 2 or 3, got {body}")
    t = result.t
    design = None if track is None else np.atleast_2d(track.design_angles(g2_arc_length(result, vehicle)))
    fig, axes = new_figure(3, 1, height=2.4, fig=fig)
    what = "chassis" if body == 2 else "guide"
    specs = ((f"phi{body}", rf"roll $\varphi_{{{body}}}$ (mrad)", 1e3, r"$\varphi_t$", 0),
             (f"theta{body}", rf"pitch $\theta_{{{body}}}$ (mrad)", 1e3, r"$\theta_t$", 1),
             (f"psi{body}", rf"yaw $\psi_{{{body}}}$ (rad)", 1.0, r"$\psi_t$", 2))
    for ax, (name, label, scale, dlabel, j) in zip(axes, specs, strict=True):
        ax.plot(t, scale * result[name], "C0", label=label.split(" (")[0], gid=name)
        if design is not None:
            ax.plot(t, scale * design[:, j], "k--", lw=0.8, label=dlabel + r"$(s_V)$ design")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[0].set_title(f"Angles of body {body} ({what})")
    axes[-1].set_xlabel("t (s)")
    return fig


def w_gauge_figure(result: SimulationResult, track: Track, *, vehicle: VehicleParameters | None = None,
                   ax: Axes | None = None) -> Figure:
    """w − w_nominal (0.137 m for the thesis's vehicle) against the gauge deviation at the front contact sP, both
    in mm, against time.

    Parameters
    ----------
    result
        The run whose suspension opening w is drawn.
    track
        The track it ran on (its gauge irregularity at sP is the reference).
    vehicle
        The vehicle that ran (its w at the nominal gauge, :attr:`~VehicleParameters.w_nominal`); default the
        thesis's.
    ax
        The axes to draw in (default: a new figure on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"w_deviation"`` ((w − w_nominal) in mm) and ``"gauge_at_sP"`` (mm).
    """
    t = result.t
    gauge = track.irregularities_at(result["sP"])[:, 2]
    w_nominal = vehicle_or_default(vehicle).w_nominal
    return _reference_and_response(
        ax, t, (1e3 * gauge, "gauge deviation at $s_P$", "gauge_at_sP"),
        (1e3 * (result["w"] - w_nominal), f"w − {w_nominal:.4g} m", "w_deviation"),
        "(mm)", "Suspension opening w against the gauge deviation")


def _reference_and_response(ax: Axes | None, t: np.ndarray, reference: tuple, response: tuple, ylabel: str,
                            title: str) -> Figure:
    """A one-axes figure of a track quantity (dashed) and the vehicle's response to it against time; each of
    ``reference`` and ``response`` is ``(values, label, gid)``."""
    fig, ax = single_axes(ax, height=3.6)
    for (y, label, gid), style in zip((reference, response), (dict(color="k", ls="--", lw=1),
                                                              dict(color="C0", lw=1.2)), strict=True):
        ax.plot(t, y, label=label, gid=gid, **style)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return fig


def phi3_cross_level_figure(result: SimulationResult, track: Track, *, vehicle: VehicleParameters | None = None,
                            ax: Axes | None = None) -> Figure:
    """The guide's roll φ3 against φt + cross level/(2L) at the front contact sP, in mrad, against time.

    Parameters
    ----------
    result
        The run whose guide roll φ3 is drawn.
    track
        The track it ran on (its cant and cross level at sP are the reference).
    vehicle
        The vehicle that ran (its half gauge L); default the thesis's.
    ax
        The axes to draw in (default: a new figure on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"phi3"`` and ``"cross_level_roll"`` (mrad).
    """
    t, sP = result.t, result["sP"]
    half_gauge = vehicle_or_default(vehicle).half_gauge
    roll = np.atleast_2d(track.design_angles(sP))[:, 0] + track.irregularities_at(sP)[:, 1] / (2 * half_gauge)
    return _reference_and_response(
        ax, t, (1e3 * roll, r"$\varphi_t$ + cross level / (2L) at $s_P$", "cross_level_roll"),
        (1e3 * result["phi3"], r"$\varphi_3$", "phi3"), "roll (mrad)", "Roll of the guide against the cross level")


def guide_deviation_figure(result: SimulationResult, track: Track, *, station: str = "sV",
                           vehicle: VehicleParameters | None = None, fig: Figure | None = None) -> Figure:
    """The guide's yaw and pitch deviations from the track's design angles, ψ3 − ψt and θ3 − θt (mrad).

    Parameters
    ----------
    result
        The run whose guide angles are compared.
    track
        The track it ran on, whose design angles are subtracted.
    station
        Where the design angles are taken: ``"sV"`` (G2's arc length, as the thesis) or ``"sP"`` (the front
        contact, under the guide; in a curve of radius R the two differ by about 0.27 m / R).
    vehicle
        The vehicle that ran (G2's lead over the rear left contact T gives s_V); default the thesis's.
    fig
        An empty figure for the yaw and pitch axes (default: a new one on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"psi3_deviation"`` and ``"theta3_deviation"`` (mrad).
    """
    if station == "sV":
        s, where = g2_arc_length(result, vehicle), "s_V"
    elif station == "sP":
        s, where = result["sP"], "s_P"
    else:
        raise ValueError(f"station must be 'sV' or 'sP', got {station!r}")
    design = np.atleast_2d(track.design_angles(s))
    t = result.t
    fig, (ax1, ax2) = new_figure(2, 1, height=2.8, fig=fig)
    ax1.plot(t, 1e3 * (result["psi3"] - design[:, 2]), "C0", gid="psi3_deviation")
    ax1.set_ylabel(rf"$\psi_3 - \psi_t({where})$ (mrad)")
    ax1.set_title("Yaw and pitch of the guide relative to the track's design frame")
    ax2.plot(t, 1e3 * (result["theta3"] - design[:, 1]), "C1", gid="theta3_deviation")
    ax2.set_ylabel(rf"$\theta_3 - \theta_t({where})$ (mrad)")
    ax2.set_xlabel("t (s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    return fig
