"""Writing a vehicle file: :class:`~auscultador.vehicle.parameters.VehicleParameters` back to the TOML that
:func:`~auscultador.vehicle.parameters.load_vehicle` reads (same schema as ``models/thesis_vehicle.toml``).

Every number is written with ``repr``, so ``load_vehicle(write_vehicle(v, path))`` gives parameters equal to
``v`` bit for bit: a study's ``vehicle.toml`` is the vehicle exactly as run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.tomlwrite import dumps
from ..io.track_files import atomic_write_text
from .parameters import SENSOR_NAMES, VehicleParameters


def _floats(a) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=float).ravel()]


def _tensor(I) -> list[float]:
    """[xx, xy, xz, yy, yz, zz] of a symmetric 3x3 tensor (the vehicle file's order)."""
    I = np.asarray(I, dtype=float)
    return [float(I[0, 0]), float(I[0, 1]), float(I[0, 2]), float(I[1, 1]), float(I[1, 2]), float(I[2, 2])]


def vehicle_to_dict(vehicle: VehicleParameters) -> dict:
    """The vehicle file's tables (``geometry``, ``spring``, ``inertia``, ...) as plain data.

    Parameters
    ----------
    vehicle
        The parameters.

    Returns
    -------
    dict
        Nested dicts of floats and lists, in the vehicle file's schema and SI units.
    """
    v = vehicle
    return {
        "name": v.name,
        "geometry": {"G2G3": _floats(v.G2G3), "G3G5": _floats(v.G3G5), "G5G4": _floats(v.G5G4_xz),
                     "G2O1": _floats(v.G2O1), "G2O2": _floats(v.G2O2), "G4O3": _floats(v.G4O3),
                     "G5O4": _floats(v.G5O4), "G4O5": _floats(v.G4O5), "wheel_radii": _floats(v.wheel_radii),
                     "uC": _floats(v.uC), "uD": _floats(v.uD)},
        "spring": {"k": float(v.k), "l0": float(v.l0)},
        "inertia": {**{f"m{i}": float(v.masses[i]) for i in (2, 3, 4, 5)},
                    **{f"I{i}": _tensor(v.inertia[i]) for i in (2, 3, 4, 5)}},
        "environment": {"g": float(v.g), "half_gauge": float(v.L)},
        "friction": {"mu": float(v.mu), "normal_force": float(v.normal_force), "v_lim": float(v.v_lim)},
        "limits": {"min_curve_radius": float(v.min_curve_radius)},
        "sensors": {"imu_position": _floats(v.imu_position),
                    "noise": {n: {"sigma": float(v.noise[n].sigma), "bias": float(v.noise[n].bias),
                                  "quantization": float(v.noise[n].quantization)} for n in SENSOR_NAMES},
                    "model": {k: float(x) for k, x in v.sensor_model.items()}},
    }


def vehicle_to_toml(vehicle: VehicleParameters, header: str | None = None) -> str:
    """The vehicle file text of ``vehicle`` (``header``: comment lines put first)."""
    return dumps(vehicle_to_dict(vehicle), header=header, inline=("sensors.noise",))


def write_vehicle(vehicle: VehicleParameters, path: str | Path, header: str | None = None) -> Path:
    """Write ``vehicle`` as a vehicle file (atomically); returns the path.

    Parameters
    ----------
    vehicle
        The parameters.
    path
        The file to write.
    header
        Comment lines put first (e.g. where the vehicle comes from).
    """
    atomic_write_text(path, vehicle_to_toml(vehicle, header))
    return Path(path)
