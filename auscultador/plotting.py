"""Figures of a simulated run, as the thesis's figures 5.9-5.18 show it, and an animation of the vehicle.

This module owns the drawing of a run only (the track's own figures are :mod:`auscultador.trackbuilder.plot`).
It reads a :class:`~auscultador.simulation.SimulationResult`, the :class:`~auscultador.track.Track` it ran on and,
where a figure needs the vehicle's geometry (constraint residuals, animation), the
:class:`~auscultador.model.VehicleModel`; nothing in the model or the results imports it.

Every figure function returns a ``matplotlib.figure.Figure`` built on the Agg canvas, without pyplot: no
window, no global figure registry, safe in threads and notebooks. Lines whose data the tests check carry a
``gid`` (e.g. ``"w_deviation"``); lengths are drawn in mm and small angles in mrad, as the labels say.

Figures (names of the PNG files written by :func:`plot_run`):

- ``g2_trajectory``: G2 over the centre line (plan view) and G2's lateral offset from it against s;
- ``body2_angles``, ``body3_angles``: φ, θ, ψ of the chassis and of the guide against t, with the track's
  design angles under G2;
- ``w_gauge``: w − 0.137 m against the gauge deviation at the front contact sP;
- ``phi3_cross_level``: φ3 against φt + cross level/(2L) at sP;
- ``guide_deviation``: ψ3 − ψt(s_V) and θ3 − θt(s_V), s_V = G2's arc length = sT − G2O1x;
- ``constraint_residuals``: |C| and |Ċ| per constraint group, recomputed with the model (only with a model);
- ``multipliers``: λ1 (driving force) and the contact forces λ2..λ16 (the thesis's sign).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .errors import InputError
from .io.outputs import atomic_write
from .simulation import SimulationResult
from .track import Track

if TYPE_CHECKING:  # the model is only needed by two figures; importing it costs nothing at run time
    from .model import VehicleModel

#: Design half gauge L of the thesis, m (the vehicle file's ``environment.half_gauge``).
HALF_GAUGE = 0.0675
#: Nominal w of the straight start, m (2L − G4O3y + G5O4y).
W_NOMINAL = 0.137
#: Arc length of G2 minus that of the rear left contact T at the straight start, m (−G2O1x).
G2_AHEAD_OF_T = 0.1

#: Figures written by :func:`plot_run`, in order (``constraint_residuals`` only with a model).
FIGURES = ("g2_trajectory", "body2_angles", "body3_angles", "w_gauge", "phi3_cross_level", "guide_deviation",
           "constraint_residuals", "multipliers")

_GROUPS = (("C_mov", slice(0, 1)), ("P", slice(1, 4)), ("Q", slice(4, 7)), ("S", slice(7, 10)),
           ("T", slice(10, 13)), ("U", slice(13, 16)))
_CONTACT_COLOURS = {"P": "C0", "Q": "C1", "S": "C2", "T": "C3", "U": "C4"}


# ---- helpers -----------------------------------------------------------------------------------------------
def _figure(nrows: int = 1, ncols: int = 1, *, height: float = 3.2, width: float = 8.0, sharex: bool = True):
    fig = Figure(figsize=(width, height * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes.ravel()


def g2_arc_length(result: SimulationResult, g2_ahead_of_t: float = G2_AHEAD_OF_T) -> np.ndarray:
    """The arc length s_V of G2 along the run: sT plus G2's lead over the rear left contact T.

    Parameters
    ----------
    result
        The run.
    g2_ahead_of_t
        −G2O1x, m (0.1 for the thesis's vehicle).

    Returns
    -------
    numpy.ndarray
        ``(n,)`` arc lengths, m.
    """
    return result["sT"] + g2_ahead_of_t


def _track_frame(track: Track, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre-line points ``(n, 3)`` and frames ``(n, 3, 3)`` A_t = Rz(ψ) Ry(θ) Rx(φ) at ``s``."""
    ang = np.atleast_2d(track.design_angles(s))
    R = np.atleast_2d(track.centre(s))
    ph, th, ps = ang[:, 0], ang[:, 1], ang[:, 2]
    cf, sf, ct, st, cp, sp = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    A = np.empty((len(s), 3, 3))
    A[:, 0] = np.column_stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf])
    A[:, 1] = np.column_stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf])
    A[:, 2] = np.column_stack([-st, ct * sf, ct * cf])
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
        R, A = _track_frame(track, s)
        s = np.clip(s + np.einsum("ni,ni->n", A[:, :, 0], points - R), lo, hi)
    R, A = _track_frame(track, s)
    return s, np.einsum("nij,ni->nj", A, points - R)


def _check_run_on_track(result: SimulationResult, track: Track) -> None:
    lo, hi = track.s_range
    arc = result.s[:, 2:]
    if arc.min() < lo - 1e-9 or arc.max() > hi + 1e-9:
        raise InputError(f"the run's contact arc lengths span [{arc.min():.6g}, {arc.max():.6g}] m, outside the "
                         f"track's [{lo:.6g}, {hi:.6g}] m: is this the track the run was simulated on?",
                         track.source)


# ---- figures ---------------------------------------------------------------------------------------------
def g2_trajectory_figure(result: SimulationResult, track: Track, *,
                         g2_ahead_of_t: float = G2_AHEAD_OF_T) -> Figure:
    """G2's trajectory over the centre line: plan view (m) and lateral offset from the centre line (mm) vs s.

    Parameters
    ----------
    result
        The run.
    track
        The track it ran on.
    g2_ahead_of_t
        −G2O1x, m: G2's lead over the rear left contact T (gives the first guess of G2's arc length).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"centre_line"``, ``"g2_plan"`` and ``"g2_lateral_offset"`` (mm).
    """
    rG2 = result.q[:, :3]
    s_g2, off = centre_line_offset(track, rG2, g2_arc_length(result, g2_ahead_of_t))
    lo, hi = track.s_range
    margin = 0.5
    s_line = np.linspace(max(lo, s_g2.min() - margin), min(hi, s_g2.max() + margin), 800)
    R = track.centre(s_line)
    fig, (ax1, ax2) = _figure(2, 1, sharex=False, height=3.4)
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
                       g2_ahead_of_t: float = G2_AHEAD_OF_T) -> Figure:
    """The angles φ, θ, ψ of body 2 (chassis) or 3 (guide) against time.

    φ and θ are drawn in mrad, ψ in rad; with a track, the design angles φt, θt, ψt at G2's arc length are
    drawn dashed for reference.

    Parameters
    ----------
    result
        The run.
    track
        The track it ran on (optional: the design angles for reference).
    body
        2 or 3.
    g2_ahead_of_t
        −G2O1x, m.

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"phi{body}"``, ``"theta{body}"``, ``"psi{body}"`` (in the axis units).
    """
    if body not in (2, 3):
        raise ValueError(f"body must be 2 or 3, got {body}")
    t = result.t
    design = None if track is None else np.atleast_2d(track.design_angles(g2_arc_length(result, g2_ahead_of_t)))
    fig, axes = _figure(3, 1, height=2.4)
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


def w_gauge_figure(result: SimulationResult, track: Track, *, w_nominal: float = W_NOMINAL) -> Figure:
    """w − 0.137 m against the gauge deviation at the front contact sP, both in mm, against time.

    Parameters
    ----------
    result
        The run.
    track
        The track it ran on.
    w_nominal
        w at the nominal gauge, m.

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"w_deviation"`` ((w − w_nominal) in mm) and ``"gauge_at_sP"`` (mm).
    """
    t = result.t
    gauge = track.irregularities_at(result["sP"])[:, 2]
    fig, (ax,) = _figure(1, 1, height=3.6)
    ax.plot(t, 1e3 * gauge, "k--", lw=1, label="gauge deviation at $s_P$", gid="gauge_at_sP")
    ax.plot(t, 1e3 * (result["w"] - w_nominal), "C0", lw=1.2, label=f"w − {w_nominal:g} m", gid="w_deviation")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("(mm)")
    ax.set_title("Suspension opening w against the gauge deviation")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return fig


def phi3_cross_level_figure(result: SimulationResult, track: Track, *, half_gauge: float = HALF_GAUGE) -> Figure:
    """The guide's roll φ3 against φt + cross level/(2L) at the front contact sP, in mrad, against time.

    Parameters
    ----------
    result
        The run.
    track
        The track it ran on.
    half_gauge
        L, m.

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"phi3"`` and ``"cross_level_roll"`` (mrad).
    """
    t, sP = result.t, result["sP"]
    roll = np.atleast_2d(track.design_angles(sP))[:, 0] + track.irregularities_at(sP)[:, 1] / (2 * half_gauge)
    fig, (ax,) = _figure(1, 1, height=3.6)
    ax.plot(t, 1e3 * roll, "k--", lw=1, label=r"$\varphi_t$ + cross level / (2L) at $s_P$", gid="cross_level_roll")
    ax.plot(t, 1e3 * result["phi3"], "C0", lw=1.2, label=r"$\varphi_3$", gid="phi3")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("roll (mrad)")
    ax.set_title("Roll of the guide against the cross level")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return fig


def guide_deviation_figure(result: SimulationResult, track: Track, *, station: str = "sV",
                           g2_ahead_of_t: float = G2_AHEAD_OF_T) -> Figure:
    """The guide's yaw and pitch deviations from the track's design angles, ψ3 − ψt and θ3 − θt (mrad).

    Parameters
    ----------
    result
        The run.
    track
        The track it ran on.
    station
        Where the design angles are taken: ``"sV"`` (G2's arc length, as the thesis) or ``"sP"`` (the front
        contact, under the guide; in a curve of radius R the two differ by about 0.27 m / R).
    g2_ahead_of_t
        −G2O1x, m.

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"psi3_deviation"`` and ``"theta3_deviation"`` (mrad).
    """
    if station == "sV":
        s, where = g2_arc_length(result, g2_ahead_of_t), "s_V"
    elif station == "sP":
        s, where = result["sP"], "s_P"
    else:
        raise ValueError(f"station must be 'sV' or 'sP', got {station!r}")
    design = np.atleast_2d(track.design_angles(s))
    t = result.t
    fig, (ax1, ax2) = _figure(2, 1, height=2.8)
    ax1.plot(t, 1e3 * (result["psi3"] - design[:, 2]), "C0", gid="psi3_deviation")
    ax1.set_ylabel(rf"$\psi_3 - \psi_t({where})$ (mrad)")
    ax1.set_title("Yaw and pitch of the guide relative to the track's design frame")
    ax2.plot(t, 1e3 * (result["theta3"] - design[:, 1]), "C1", gid="theta3_deviation")
    ax2.set_ylabel(rf"$\theta_3 - \theta_t({where})$ (mrad)")
    ax2.set_xlabel("t (s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    return fig


def constraint_residuals(result: SimulationResult, model: VehicleModel) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity constraint residuals of every output row, recomputed with the model.

    Parameters
    ----------
    result
        The run.
    model
        The vehicle on the track of the run.

    Returns
    -------
    C : numpy.ndarray
        ``(n, 16)`` position residuals [C_mov (m), C_P, C_Q, C_S, C_T, C_U (m)].
    Cdot : numpy.ndarray
        ``(n, 16)`` velocity residuals (m/s).
    """
    n = len(result)
    _check_run_on_track(result, model.track)
    p = np.tile(np.asarray(model.p0).reshape(-1, 1), (1, n))
    C = model.functions["constraints"].map(n)(result.t[None, :], result.q.T, result.s.T, p)
    Cdot = model.functions["velocity_constraints"].map(n)(result.t[None, :], result.q.T, result.s.T,
                                                          result.dq.T, result.ds.T, p)
    return np.asarray(C).T, np.asarray(Cdot).T


def constraint_residuals_figure(result: SimulationResult, model: VehicleModel) -> Figure:
    """Constraint residuals over time: |C| (position) and |Ċ| (velocity) per constraint group, log scale.

    Parameters
    ----------
    result
        The run.
    model
        The vehicle on the track of the run (:meth:`VehicleModel.constraints` recomputes the residuals).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"C_<group>"`` and ``"Cdot_<group>"`` (groups C_mov, P, Q, S, T, U; Euclidean norm
        of each group, m and m/s, floored at 1e-18 for the log scale).
    """
    C, Cdot = constraint_residuals(result, model)
    t = result.t
    fig, (ax1, ax2) = _figure(2, 1, height=3.0)
    for ax, R, tag in ((ax1, C, "C"), (ax2, Cdot, "Cdot")):
        for k, (name, sl) in enumerate(_GROUPS):
            norm = np.maximum(np.linalg.norm(R[:, sl], axis=1), 1e-18)
            label = "mov" if name == "C_mov" else name
            ax.semilogy(t, norm, color=f"C{k}", lw=0.9, label=label, gid=f"{tag}_{name}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    ax1.set_ylabel(r"$|C|$ (m)")
    ax1.set_title(f"Constraint residuals (max |C| = {np.abs(C).max():.2e} m, "
                  f"max |Ċ| = {np.abs(Cdot).max():.2e} m/s)")
    ax2.set_ylabel(r"$|\dot C|$ (m/s)")
    ax2.set_xlabel("t (s)")
    return fig


def multipliers_figure(result: SimulationResult) -> Figure:
    """The multipliers (the thesis's sign): λ1, the driving force, and the contact forces λ2..λ16.

    The contact forces are drawn by component in global axes: vertical (λ of the Z rows of C_P … C_U) and
    lateral (Y rows); the longitudinal ones are small and left out.

    Parameters
    ----------
    result
        The run.

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"lambda1"`` and ``"lambda<i>"`` for the drawn contact components (N).
    """
    t = result.t
    fig, (ax1, ax2, ax3) = _figure(3, 1, height=2.6)
    ax1.plot(t, result["lambda1"], "k", lw=1, gid="lambda1")
    ax1.set_ylabel(r"$\lambda_1$ (N)")
    ax1.set_title(r"Driving force $\lambda_1$ and contact forces (the thesis's sign, global axes)")
    for k, c in enumerate("PQSTU"):
        base = 2 + 3 * k  # lambda index of the contact's X row
        ax2.plot(t, result[f"lambda{base + 2}"], color=_CONTACT_COLOURS[c], lw=0.9,
                 label=rf"{c} ($\lambda_{{{base + 2}}}$)", gid=f"lambda{base + 2}")
        ax3.plot(t, result[f"lambda{base + 1}"], color=_CONTACT_COLOURS[c], lw=0.9,
                 label=rf"{c} ($\lambda_{{{base + 1}}}$)", gid=f"lambda{base + 1}")
    ax2.set_ylabel("vertical, Z (N)")
    ax3.set_ylabel("lateral, Y (N)")
    ax3.set_xlabel("t (s)")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    for ax in (ax2, ax3):
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    return fig


# ---- writing -----------------------------------------------------------------------------------------------
def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write a figure atomically (:func:`auscultador.io.outputs.atomic_write`) in the format of the path's suffix
    (``.png``, ``.pdf``, ``.svg``).

    Parameters
    ----------
    fig
        The figure.
    path
        Destination; its suffix chooses the format.
    dpi
        Resolution (of the raster parts for PDF and SVG).

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi), suffix=f".{fmt}.tmp")
    return path


def run_figures(result: SimulationResult, track: Track, model: VehicleModel | None = None) -> dict[str, Figure]:
    """All the run's figures by name (see :data:`FIGURES`), without writing them.

    Parameters
    ----------
    result
        The run.
    track
        The track it ran on.
    model
        The vehicle on that track; without it the constraint residuals are omitted and the thesis's vehicle
        dimensions (L, G2O1x) are assumed.

    Returns
    -------
    dict of str to matplotlib.figure.Figure

    Raises
    ------
    InputError
        If the run's contact arc lengths leave the track (a run plotted against another track).
    """
    _check_run_on_track(result, track)
    L, ahead = HALF_GAUGE, G2_AHEAD_OF_T
    w_nominal = W_NOMINAL
    if model is not None:
        v = model.vehicle
        L, ahead = float(v.L), -float(v.G2O1[0])
        w_nominal = float(2 * v.L - v.G4O3[1] + v.G5O4[1])
    figs = {
        "g2_trajectory": g2_trajectory_figure(result, track, g2_ahead_of_t=ahead),
        "body2_angles": body_angles_figure(result, track, 2, g2_ahead_of_t=ahead),
        "body3_angles": body_angles_figure(result, track, 3, g2_ahead_of_t=ahead),
        "w_gauge": w_gauge_figure(result, track, w_nominal=w_nominal),
        "phi3_cross_level": phi3_cross_level_figure(result, track, half_gauge=L),
        "guide_deviation": guide_deviation_figure(result, track, g2_ahead_of_t=ahead),
    }
    if model is not None:
        figs["constraint_residuals"] = constraint_residuals_figure(result, model)
    figs["multipliers"] = multipliers_figure(result)
    return figs


def plot_run(result: SimulationResult, track: Track, out_dir: str | Path, model: VehicleModel | None = None, *,
             animate: bool = False, dpi: int = 120, max_frames: int = 120, fmt: str = "png") -> list[Path]:
    """Write every figure of a run as ``<out_dir>/<name>.<fmt>`` (and, on request, ``vehicle.gif``).

    Parameters
    ----------
    result
        The run.
    track
        The track it ran on.
    out_dir
        Folder to write (created if needed).
    model
        The vehicle on that track: adds the constraint residuals (and is needed for the animation).
    animate
        Also write the animation :func:`animate_run` as ``vehicle.gif`` (needs ``model`` and pillow; skipped
        with a message on stdout otherwise).
    dpi
        Resolution of the figures.
    max_frames
        Frames of the animation at most.
    fmt
        ``"png"``, ``"pdf"`` or ``"svg"``.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    out_dir = Path(out_dir)
    paths = []
    for name, fig in run_figures(result, track, model).items():
        paths.append(save_figure(fig, out_dir / f"{name}.{fmt}", dpi=dpi))
    if animate:
        if model is None:
            print("animation skipped: it needs the vehicle model")
        else:
            gif = animate_run(result, model, out_dir / "vehicle.gif", max_frames=max_frames)
            if gif is not None:
                paths.append(gif)
    return paths


# ---- animation ---------------------------------------------------------------------------------------------
#: Segments drawn for each body, as pairs of point names.
_SEGMENTS = {
    "chassis (2)": (("T", "G2"), ("G2", "U"), ("T", "U"), ("G2", "G3")),
    "guide (3)": (("G3", "G5"),),
    "suspension 4": (("G4", "P"), ("G4", "S"), ("G5", "G4")),
    "suspension 5": (("G5", "Q"),),
    "spring": (("C", "D"),),
}
_BODY_STYLE = {"chassis (2)": "C0", "guide (3)": "C1", "suspension 4": "C2", "suspension 5": "C3",
               "spring": "C7"}


def vehicle_points(result: SimulationResult, model: VehicleModel) -> dict[str, np.ndarray]:
    """Global positions of the bodies' centres of gravity, the contact points and the spring ends.

    Parameters
    ----------
    result
        The run.
    model
        The vehicle (its ``body_frames``, ``contact_points`` and ``spring_ends`` functions).

    Returns
    -------
    dict of str to numpy.ndarray
        ``{"G2", "G3", "G4", "G5", "P", "Q", "S", "T", "U", "C", "D"}`` -> ``(n, 3)``, m.
    """
    n = len(result)
    q, s = result.q.T, result.s.T
    frames = model.functions["body_frames"].map(n)(q)
    contacts = model.functions["contact_points"].map(n)(q, s)
    springs = model.functions["spring_ends"].map(n)(q)
    pts = {name: np.asarray(v).T for name, v in zip(("G2", "G3", "G4", "G5"), frames[:4], strict=True)}
    pts.update({name: np.asarray(v).T for name, v in zip("PQSTU", contacts, strict=True)})
    pts.update({name: np.asarray(v).T for name, v in zip("CD", springs, strict=True)})
    return pts


def animate_run(result: SimulationResult, model: VehicleModel, path: str | Path, *, max_frames: int = 120,
                fps: int = 20, window: float = 0.35) -> Path | None:
    """Animate the vehicle on the track from above and from behind, saved as a GIF (pillow).

    The bodies are line segments between their centres of gravity, contact points and spring ends. The plan
    view follows G2 in global axes with the rails around it; the view from behind is in the track frame at
    G2's arc length (left rail on the left), with the rails' sections at the contacts' arc lengths.

    Parameters
    ----------
    result
        The run.
    model
        The vehicle on the track of the run.
    path
        Destination ``.gif``.
    max_frames
        Frames at most (output rows are skipped evenly to fit).
    fps
        Frames per second of the GIF.
    window
        Half width of the plan view around G2, m.

    Returns
    -------
    pathlib.Path or None
        The file written, or ``None`` (with a message on stdout) when pillow is not available.
    """
    from matplotlib import animation

    if not animation.writers.is_available("pillow"):
        print("animation skipped: pillow is not installed (pip install pillow)")
        return None
    path = Path(path)
    track, L = model.track, float(model.vehicle.L)
    rows = np.unique(np.linspace(0, len(result) - 1, max(2, min(max_frames, len(result)))).astype(int))
    pts = vehicle_points(result, model)
    sV = g2_arc_length(result, -float(model.vehicle.G2O1[0]))
    lo, hi = track.s_range
    s_rail = np.linspace(max(lo, sV.min() - window - 0.3), min(hi, sV.max() + window + 0.3),
                         max(200, int((sV.max() - sV.min() + 2 * window) / 0.005)))
    rails = track.rails(L).map(len(s_rail))
    left, right = (np.asarray(r).T for r in rails(s_rail[None, :], np.zeros((0, len(s_rail)))))
    rail_fn = track.rails(L)

    fig, (ax_top, ax_back) = _figure(1, 2, sharex=False, width=10.0, height=4.6)
    ax_top.plot(left[:, 0], left[:, 1], "k", lw=1.5)
    ax_top.plot(right[:, 0], right[:, 1], "k", lw=1.5)
    ax_top.set_aspect("equal")
    ax_top.set_xlabel("X (m)")
    ax_top.set_ylabel("Y (m)")
    ax_top.set_title("from above")
    ax_back.set_aspect("equal")
    ax_back.set_xlabel("lateral, track frame (mm, left +)")
    ax_back.set_ylabel("vertical, track frame (mm)")
    ax_back.set_title("from behind")
    ax_back.set_xlim(110, -110)  # looking forward along +X: left (+Y) on the left
    ax_back.set_ylim(-30, 150)
    ax_back.grid(alpha=0.3)
    top_lines, back_lines = {}, {}
    for body, segs in _SEGMENTS.items():
        for seg in segs:
            top_lines[seg] = ax_top.plot([], [], "-o", color=_BODY_STYLE[body], ms=3, lw=2)[0]
            back_lines[seg] = ax_back.plot([], [], "-o", color=_BODY_STYLE[body], ms=3, lw=2)[0]
        ax_back.plot([], [], color=_BODY_STYLE[body], lw=2, label=body)
    ax_back.legend(loc="upper right", fontsize="x-small")
    rail_marks = ax_back.plot([], [], "ks", ms=6)[0]
    stamp = ax_top.text(0.02, 0.97, "", transform=ax_top.transAxes, va="top")

    def draw(i: int):
        g2 = pts["G2"][i]
        R, A = _track_frame(track, np.array([sV[i]]))
        local = {k: 1e3 * (A[0].T @ (v[i] - R[0])) for k, v in pts.items()}
        for (a, b), line in top_lines.items():
            line.set_data([pts[a][i, 0], pts[b][i, 0]], [pts[a][i, 1], pts[b][i, 1]])
        for (a, b), line in back_lines.items():
            line.set_data([local[a][1], local[b][1]], [local[a][2], local[b][2]])
        marks = []
        for c in "PQSTU":
            rl, rr = rail_fn(result.s[i, 2 + "PQSTU".index(c)], np.zeros(0))
            marks.append(1e3 * (A[0].T @ (np.asarray(rl if c in "PST" else rr).ravel() - R[0])))
        marks = np.array(marks)
        rail_marks.set_data(marks[:, 1], marks[:, 2])
        ax_top.set_xlim(g2[0] - window, g2[0] + window)
        ax_top.set_ylim(g2[1] - window * 0.8, g2[1] + window * 0.8)
        stamp.set_text(f"t = {result.t[i]:.2f} s")
        return [*top_lines.values(), *back_lines.values(), rail_marks, stamp]

    draw(rows[0])
    fig.canvas.draw()
    fig.set_layout_engine("none")  # lay out once: constrained layout on every frame would triple the cost
    anim = animation.FuncAnimation(fig, draw, frames=rows, blit=False, cache_frame_data=False)
    atomic_write(path, lambda tmp: anim.save(tmp, writer=animation.PillowWriter(fps=fps), dpi=80), suffix=".gif")
    return path


__all__: Sequence[str] = ("FIGURES", "animate_run", "body_angles_figure", "centre_line_offset",
                          "constraint_residuals", "constraint_residuals_figure", "g2_arc_length",
                          "g2_trajectory_figure", "guide_deviation_figure", "multipliers_figure",
                          "phi3_cross_level_figure", "plot_run", "run_figures", "save_figure", "vehicle_points",
                          "w_gauge_figure")
