"""auscultador: multibody model, simulation and track-irregularity identification of a scale
track-inspection vehicle, written once as CasADi graphs (thesis: Rodríguez Gómez, Univ. of Seville, 2021).

Layers, bottom up: ``rotations`` → ``kinematics`` → ``dynamics`` (vehicle only); ``splines`` →
``track_files`` → ``track`` (track only); ``model`` (vehicle on track); ``simulation``, ``sensors``,
``identification``; ``plotting``; ``cli``.
"""

from .errors import AuscultadorError, InputError, SimulationError
from .identification import IdentificationOptions, identify
from .model import VehicleModel
from .simulation import SolverOptions, simulate
from .study import Study
from .track import Track, load_track
from .vehicle.parameters import VehicleParameters, load_vehicle

__all__ = ["AuscultadorError", "IdentificationOptions", "InputError", "SimulationError", "SolverOptions", "Study",
           "Track", "VehicleModel", "VehicleParameters", "identify", "load_track", "load_vehicle", "simulate"]
__version__ = "0.1.0"
