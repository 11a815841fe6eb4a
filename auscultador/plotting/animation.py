"""An animation of the vehicle on the track, from above and from behind (a GIF through pillow)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io.outputs import atomic_write
from ..model.kinematics import CONTACT_RAIL, CONTACT_S_INDEX, CONTACTS
from ..simulation import SimulationResult
from .base import new_figure
from .track_frame import frame_at, g2_arc_length

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from ..model import VehicleModel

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
        The run whose states place the points.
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


def _from_behind(track, sV: np.ndarray, pts: dict[str, np.ndarray]) -> np.ndarray:
    """The points in the track frame at G2's arc length, mm: ``(n_points, n, 3)``."""
    R, A = frame_at(track, sV)
    return np.stack([1e3 * np.einsum("nji,nj->ni", A, v - R) for v in pts.values()])


def _animation_axes(track, L: float, sV: np.ndarray, pts: dict[str, np.ndarray], window: float):
    """The animation's figure: the rails from above, the view from behind sized to the rails and the vehicle,
    and the empty artists each frame fills: ``(fig, ax_top, (top_lines, back_lines, rail_marks, stamp))``."""
    lo, hi = track.s_range
    s_rail = np.linspace(max(lo, sV.min() - window - 0.3), min(hi, sV.max() + window + 0.3),
                         max(200, int((sV.max() - sV.min() + 2 * window) / 0.005)))
    rails = track.rails(L).map(len(s_rail))
    left, right = (np.asarray(r).T for r in rails(s_rail[None, :], np.zeros((0, len(s_rail)))))

    fig, (ax_top, ax_back) = new_figure(1, 2, sharex=False, width=10.0, height=4.6)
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
    # The view from behind spans the rails and the vehicle's height over the run (points in the track frame).
    back = _from_behind(track, sV, pts)
    half_width = 1e3 * L + 40.0
    ax_back.set_xlim(half_width, -half_width)  # looking forward along +X: left (+Y) on the left
    ax_back.set_ylim(min(-30.0, back[..., 2].min() - 20.0), max(150.0, back[..., 2].max() + 20.0))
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

    return fig, ax_top, (top_lines, back_lines, rail_marks, stamp)


def animate_run(result: SimulationResult, model: VehicleModel, path: str | Path, *, max_frames: int = 120,
                fps: int = 20, window: float | None = None) -> Path | None:
    """Animate the vehicle on the track from above and from behind, saved as a GIF (pillow).

    The bodies are line segments between their centres of gravity, contact points and spring ends. The plan
    view follows G2 in global axes with the rails around it; the view from behind is in the track frame at
    G2's arc length (left rail on the left), with the rails' sections at the contacts' arc lengths.

    Parameters
    ----------
    result
        The run to animate.
    model
        The vehicle on the track of the run (its points and rails are drawn).
    path
        Destination ``.gif``.
    max_frames
        Frames at most (output rows are skipped evenly to fit).
    fps
        Frames per second of the GIF.
    window
        Half width of the plan view around G2, m (default 1.3 times the vehicle's length, 0.35 m for the
        thesis's).

    Returns
    -------
    pathlib.Path or None
        The file written, or ``None`` (with a logged warning) when pillow is not available.
    """
    from matplotlib import animation

    if not animation.writers.is_available("pillow"):
        log.warning("animation skipped: pillow is not installed (pip install pillow)")
        return None
    path = Path(path)
    track, L = model.track, model.vehicle.half_gauge
    if window is None:
        window = 1.3 * sum(model.vehicle.footprint())
    rows = np.unique(np.linspace(0, len(result) - 1, max(2, min(max_frames, len(result)))).astype(int))
    pts = vehicle_points(result, model)
    sV = g2_arc_length(result, model.vehicle)
    fig, ax_top, artists = _animation_axes(track, L, sV, pts, window)
    top_lines, back_lines, rail_marks, stamp = artists
    rail_fn = track.rails(L)

    def draw(i: int):
        g2 = pts["G2"][i]
        R, A = frame_at(track, np.array([sV[i]]))
        local = {k: 1e3 * (A[0].T @ (v[i] - R[0])) for k, v in pts.items()}
        for (a, b), line in top_lines.items():
            line.set_data([pts[a][i, 0], pts[b][i, 0]], [pts[a][i, 1], pts[b][i, 1]])
        for (a, b), line in back_lines.items():
            line.set_data([local[a][1], local[b][1]], [local[a][2], local[b][2]])
        marks = []
        for c in CONTACTS:
            rl, rr = rail_fn(result.s[i, CONTACT_S_INDEX[c]], np.zeros(0))
            rail = rl if CONTACT_RAIL[c] == "left" else rr
            marks.append(1e3 * (A[0].T @ (np.asarray(rail).ravel() - R[0])))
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
