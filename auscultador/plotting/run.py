"""All the figures of a run at once: built by name, or written to a folder (the ``plot`` command)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

from ..simulation import SimulationResult
from ..track import Track
from ..vehicle import VehicleParameters
from ..vehicle.parameters import vehicle_or_default
from .animation import animate_run
from .base import save_figure
from .motion import (
    body_angles_figure,
    g2_trajectory_figure,
    guide_deviation_figure,
    phi3_cross_level_figure,
    w_gauge_figure,
)
from .solver import constraint_residuals_figure, multipliers_figure
from .track_frame import check_run_on_track

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from ..model import VehicleModel

#: Figures written by :func:`plot_run`, in order (``constraint_residuals`` only with a model).
FIGURES = ("g2_trajectory", "body2_angles", "body3_angles", "w_gauge", "phi3_cross_level", "guide_deviation",
           "constraint_residuals", "multipliers")


def run_figures(result: SimulationResult, track: Track, model: VehicleModel | None = None, *,
                vehicle: VehicleParameters | None = None) -> dict[str, Figure]:
    """All the run's figures by name (see :data:`FIGURES`), without writing them.

    Parameters
    ----------
    result
        The run, every figure of which is built.
    track
        The track it ran on (the run's contacts must lie on it).
    model
        The vehicle on that track; without it the constraint residuals are omitted.
    vehicle
        The vehicle whose geometry (L, w at the straight start, G2O1x) the figures use, when no ``model`` is
        given (default the thesis's).

    Returns
    -------
    dict of str to matplotlib.figure.Figure

    Raises
    ------
    InputError
        If the run's contact arc lengths leave the track (a run plotted against another track).
    """
    check_run_on_track(result, track)
    vehicle = model.vehicle if model is not None else vehicle_or_default(vehicle)
    figs = {
        "g2_trajectory": g2_trajectory_figure(result, track, vehicle=vehicle),
        "body2_angles": body_angles_figure(result, track, 2, vehicle=vehicle),
        "body3_angles": body_angles_figure(result, track, 3, vehicle=vehicle),
        "w_gauge": w_gauge_figure(result, track, vehicle=vehicle),
        "phi3_cross_level": phi3_cross_level_figure(result, track, vehicle=vehicle),
        "guide_deviation": guide_deviation_figure(result, track, vehicle=vehicle),
    }
    if model is not None:
        figs["constraint_residuals"] = constraint_residuals_figure(result, model)
    figs["multipliers"] = multipliers_figure(result)
    return figs


def plot_run(result: SimulationResult, track: Track, out_dir: str | Path, model: VehicleModel | None = None, *,
             vehicle: VehicleParameters | None = None, animate: bool = False, dpi: int = 120, max_frames: int = 120,
             fmt: str = "png") -> list[Path]:
    """Write every figure of a run as ``<out_dir>/<name>.<fmt>`` (and, on request, ``vehicle.gif``).

    Parameters
    ----------
    result
        The run to draw into files.
    track
        The track it ran on, as for :func:`run_figures`.
    out_dir
        Folder to write (created if needed).
    model
        The vehicle on that track: adds the constraint residuals (and is needed for the animation).
    vehicle
        Without a model, the vehicle whose geometry the figures use (default the thesis's).
    animate
        Also write the animation :func:`animate_run` as ``vehicle.gif`` (needs ``model`` and pillow; skipped
        with a logged warning otherwise).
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
    for name, fig in run_figures(result, track, model, vehicle=vehicle).items():
        paths.append(save_figure(fig, out_dir / f"{name}.{fmt}", dpi=dpi))
    if animate:
        if model is None:
            log.warning("animation skipped: it needs the vehicle model")
        else:
            gif = animate_run(result, model, out_dir / "vehicle.gif", max_frames=max_frames)
            if gif is not None:
                paths.append(gif)
    return paths
