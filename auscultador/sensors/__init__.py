"""The vehicle's sensors: what they read on a simulated run, and how a field logger's file maps onto them.

- :mod:`.virtual`: the nine virtual sensors (IMU, LVDT, inclinometer, encoder) as a CasADi graph on the model's
  kinematics, their ideal readings on a run, the noise of the vehicle file, and measurement files;
- :mod:`.logmap`: :class:`LoggerMap`, a logger's columns, units and scales mapped onto the sensor channels.

May import :mod:`auscultador.model` (the kinematics), :mod:`auscultador.vehicle` and :mod:`auscultador.io`;
a run enters as a :class:`~auscultador.simulation.SimulationResult`.
"""

from ..vehicle.parameters import SENSOR_DESCRIPTIONS, SENSOR_UNITS
from .logmap import LoggerMap
from .virtual import SENSORS, add_noise, add_sensor_columns, ideal_readings, sensor_function, write_measurements

__all__ = ["SENSORS", "SENSOR_DESCRIPTIONS", "SENSOR_UNITS", "LoggerMap", "add_noise", "add_sensor_columns",
           "ideal_readings", "sensor_function", "write_measurements"]
