"""Forward simulation: the vehicle model's index-1 DAE integrated by SUNDIALS IDAS, and the run's results.

- :mod:`.options`: :class:`SolverOptions`, the integration settings;
- :mod:`.simulator`: :class:`Simulator` (builds and caches the integrator, checks a run's inputs, finds its
  consistent start) and :func:`simulate`;
- :mod:`.chunks`: a run's chunk loop (a chunk's output rows computed while IDAS integrates the next), its
  failures and partial results;
- :mod:`.graph`: the CasADi graphs of a run (DAE residual, output rows, start), interpreted or compiled;
- :mod:`.terms`: the DAE's two backends (interpreted splines, or compiled cores on C track tables);
- :mod:`.library`: the compiled library of a vehicle and its key; :mod:`.compiled`: the on-disk cache of
  compiled CasADi functions (``auscultador cache``);
- :mod:`.diagnosis`: lift-off and slip checks, and the diagnosis of an IDAS failure;
- :mod:`.results`: :class:`SimulationResult` and its CSV and MATLAB files.

May import :mod:`auscultador.model` and everything below it (track, vehicle, io); it knows nothing of the sensors,
identification or plotting.
"""

from .diagnosis import PhysicalWarning
from .options import SolverOptions
from .results import RUN_COLUMNS, SimulationResult
from .simulator import Simulator, simulate

__all__ = ["RUN_COLUMNS", "PhysicalWarning", "SimulationResult", "Simulator", "SolverOptions", "simulate"]
