"""The vehicle on the track as CasADi graphs: coordinates, kinematics, dynamics and the DAE of the run.

- :mod:`.kinematics`: positions, orientations and velocities of the four bodies and the five contact points as
  functions of the coordinates q (10) and the contact parameters s (7) (thesis ch. 3), and the names of both;
- :mod:`.dynamics`: mass matrix, gravity and spring forces (thesis ch. 4);
- :mod:`.rail_jets`: :class:`RailJets`, the ``(10, 15)`` matrix of spline jets at the five contacts through which
  the model's core sees the track: its layout, construction, Taylor polynomial and chain rule;
- :mod:`.vehicle_model`: :class:`VehicleModel`, the vehicle on a :class:`~auscultador.track.Track`: contact
  constraints, their Jacobians, the index-1 DAE and the initial state;
- :mod:`.lazy_functions`: the dict of ``model.functions``, its track-dependent entries built on first use.

May import :mod:`auscultador.vehicle`, :mod:`auscultador.track`, :mod:`auscultador.rotations` and
:mod:`auscultador.errors`; it knows nothing of the integrator, the sensors or plotting.
"""

from .rail_jets import RailJets
from .vehicle_model import N_Q, N_S, VehicleModel

__all__ = ["N_Q", "N_S", "RailJets", "VehicleModel"]
