"""All the figures of a run at once: built by name, or written to a folder (the ``plot`` command)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

from ..simulation import SimulationResult
from ..track import Track
from .animation import animate_run
from .base import G2_AHEAD_OF_T, HALF_GAUGE, W_NOMINAL, save_figure
from .motion import (
    body_angles_figure,
    g2_trajectory_figure,
    guide_deviation_figure,
    phi3_cross_level_figure,
    w_gauge_figure,
)
from .solver import constraint_residuals_figure, multipliers_figure
from .track_frame import check_run_on_track

if TYPE_CHECKING:
    from ..model import VehicleModel

#: Figures written by :func:`plot_run`, in order (``constraint_residuals`` only with a model).
FIGURES = ("g2_trajectory", "body2_angles", "body3_angles", "w_gauge", "phi3_cross_level", "guide_deviation",
           "constraint_residuals", "multipliers")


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
    check_run_on_track(result, track)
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
