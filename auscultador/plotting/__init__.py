"""Figures: of a simulated run, as the thesis's figures 5.9-5.18 show it, an animation of the vehicle, and the
observability figure. One module per family:

- :mod:`.motion`: the vehicle's motion on the track (G2's trajectory, the bodies' angles, w, φ3, the guide);
- :mod:`.solver`: constraint residuals and multipliers;
- :mod:`.observability`: each sensor's gain and noise floor by wavelength;
- :mod:`.animation`: the vehicle seen from above and from behind (GIF);
- :mod:`.run`: all of a run's figures by name, and their writing to a folder (the ``plot`` command);
- :mod:`.track_frame`: where a run is relative to its track (numbers for the figures);
- :mod:`.base`: the Agg figure every function builds, the vehicle a figure uses (the thesis's without one), and
  :func:`save_figure`.

Plotting is the top of the computing layers: it may import anything below it (io, track, model, simulation,
sensors, observability), and nothing but the report, the study and the CLI imports it. The track's own figures
(design, irregularities, profile) are :mod:`auscultador.trackbuilder.plot`.
It reads a :class:`~auscultador.simulation.SimulationResult`, the :class:`~auscultador.track.Track` it ran on and,
where a figure needs the vehicle's geometry (constraint residuals, animation), the
:class:`~auscultador.model.VehicleModel`; nothing in the model or the results imports it.

Every figure function returns a ``matplotlib.figure.Figure`` built on the Agg canvas, without pyplot: no
window, no global figure registry, safe in threads and notebooks; or draws in the caller's axes (``ax=``, one-axes
figures) or empty figure (``fig=``, figures of several axes) and returns that figure. Lines whose data the
tests check carry a ``gid`` (e.g. ``"w_deviation"``); lengths are drawn in mm and small angles in mrad, as the
labels say.

Figures (names of the PNG files written by :func:`plot_run`):

- ``g2_trajectory``: G2 over the centre line (plan view) and G2's lateral offset from it against s;
- ``body2_angles``, ``body3_angles``: φ, θ, ψ of the chassis and of the guide against t, with the track's
  design angles under G2;
- ``w_gauge``: w − w_nominal (0.137 m for the thesis's vehicle) against the gauge deviation at the front contact sP;
- ``phi3_cross_level``: φ3 against φt + cross level/(2L) at sP;
- ``guide_deviation``: ψ3 − ψt(s_V) and θ3 − θt(s_V), s_V = G2's arc length = sT − G2O1x;
- ``constraint_residuals``: |C| and |Ċ| per constraint group, recomputed with the model (only with a model);
- ``multipliers``: λ1 (driving force) and the contact forces λ2..λ16 (the thesis's sign).
"""

from .animation import animate_run, vehicle_points
from .base import save_figure
from .motion import (
                     body_angles_figure,
                     g2_trajectory_figure,
                     guide_deviation_figure,
                     phi3_cross_level_figure,
                     w_gauge_figure,
)
from .observability import observability_figure, plot_observability
from .run import FIGURES, plot_run, run_figures
from .solver import constraint_residuals, constraint_residuals_figure, multipliers_figure
from .track_frame import centre_line_offset, g2_arc_length

__all__ = ["FIGURES", "animate_run", "body_angles_figure", "centre_line_offset", "constraint_residuals",
           "constraint_residuals_figure", "g2_arc_length", "g2_trajectory_figure", "guide_deviation_figure",
           "multipliers_figure", "observability_figure", "phi3_cross_level_figure", "plot_observability", "plot_run",
           "run_figures", "save_figure", "vehicle_points", "w_gauge_figure"]
