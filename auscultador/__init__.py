"""auscultador: multibody model, simulation and track-irregularity identification of a scale
track-inspection vehicle, written once as CasADi graphs (thesis: Rodríguez Gómez, Univ. of Seville, 2021).

Layers, bottom up, each a subpackage that imports only from those below it: ``io`` (files) ← ``vehicle``,
``track``, ``trackbuilder`` ← ``model`` (vehicle on track) ← ``simulation`` ← ``sensors`` ← ``observability``,
``identification`` ← ``plotting``, ``report`` ← ``study`` ← ``cli``; ``errors``, ``resources``, ``rotations``,
``ramps`` (the quintic smoothstep) and ``caches`` (the caches' registry, :func:`clear_cache`) are the foundations
every layer may use. The README's Architecture section shows the data flowing between them.
"""

from .caches import clear_cache
from .errors import AuscultadorError, InputError, SimulationError
from .identification import IdentificationOptions, identify
from .model import VehicleModel
from .simulation import SolverOptions, simulate
from .study import Study
from .track import Track, load_track
from .vehicle import VehicleParameters, load_vehicle

__all__ = ["AuscultadorError", "IdentificationOptions", "InputError", "SimulationError", "SolverOptions", "Study",
           "Track", "VehicleModel", "VehicleParameters", "clear_cache", "identify", "load_track", "load_vehicle",
           "simulate"]
__version__ = "0.1.0"
