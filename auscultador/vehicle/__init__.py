"""The vehicle: its parameters as read from (and written to) a vehicle file, and its limits on a track.

- :mod:`.parameters`: :class:`VehicleParameters` (geometry, masses, springs, friction, sensors, limits; SI units)
  and :func:`load_vehicle`, which checks a vehicle TOML file key by key;
- :mod:`.writer`: the inverse, a :class:`VehicleParameters` back to a vehicle TOML file;
- :mod:`.feasibility`: the quasi-static refusals (curve radius, wheel lift) made before a model is built.

May import :mod:`auscultador.io` and :mod:`auscultador.errors`; nothing here knows of CasADi graphs, tracks as
splines or simulation.
"""

from .parameters import SENSOR_NAMES, SensorNoise, VehicleParameters, load_vehicle

__all__ = ["SENSOR_NAMES", "SensorNoise", "VehicleParameters", "load_vehicle"]
