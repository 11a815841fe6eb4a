"""The track as geometry: the thesis's three files turned into smooth rails and a smooth advance.

- :mod:`.geometry`: :class:`Track`, the design, irregularities and advance as quintic B-splines and the CasADi
  functions of the rails r_left(s, p), r_right(s, p) and of the advance s_V(t);
- :mod:`.loading`: :func:`load_track`, a track folder read and checked (the vehicle's footprint on the data);
- :mod:`.checks`: the consistency warnings of a track's redundant columns (:class:`TrackWarning`);
- :mod:`.splines`: :class:`SplineBasis`, least-squares B-splines on uniform knots (numpy and CasADi);
- :mod:`.tables`: the same splines as piecewise Taylor tables in C, for the compiled simulator.

May import :mod:`auscultador.io`, :mod:`auscultador.rotations`, :mod:`auscultador.errors` and, for the footprint
check only, :mod:`auscultador.vehicle` (its parameters and feasibility checks). The track knows nothing of the
vehicle's dynamics, of simulation or of plotting.
"""

from ..io.track_files import IRREGULARITY_NAMES
from .checks import TrackWarning
from .geometry import Track, seed_blend
from .loading import load_track

__all__ = ["IRREGULARITY_NAMES", "Track", "TrackWarning", "load_track", "seed_blend"]
