"""Virtual sensors of the vehicle (issue 5), as a CasADi graph on the model's kinematics.

Definitions (SI units, sampled with the run):

- ``imu_ax, imu_ay, imu_az``: specific force at the IMU point (``sensors.imu_position`` in body 3's axes,
  relative to G3) in the guide's axes, f = A3ᵀ(r̈ − g), g = [0, 0, −9.81]: a guide at rest reads +9.81 on z;
- ``imu_wx, imu_wy, imu_wz``: the guide's angular velocity in its own axes (ω̄3);
- ``lvdt``: w, the distance between the suspensions;
- ``inclinometer``: asin(cos θ3 sin φ3), the angle of the guide's Y axis above the horizontal;
- ``encoder``: sT(t) − sT(0), the rear left wheel's advance.

Noise per sensor from the vehicle file: y + bias + σ·N(0, 1), then quantization to a multiple of the step.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..caches import BoundedCache
from ..model.kinematics import build_kinematics
from ..vehicle.parameters import SENSOR_DESCRIPTIONS, SENSOR_NAMES, VehicleParameters

#: The nine sensor channels, in this order in every array and file.
SENSORS = SENSOR_NAMES

def sensor_function(vehicle: VehicleParameters) -> ca.Function:
    """``sensors(q, dq, ddq, s) -> y``: the first eight channels (all but the encoder) at one instant.

    The IMU point's acceleration r̈ = J q̈ + (∂(J q̇)/∂q) q̇ comes from AD of its position.
    ``y`` = [imu_ax, imu_ay, imu_az, imu_wx, imu_wy, imu_wz, lvdt, inclinometer].
    """
    return _SENSOR_FUNCTIONS.get(vehicle, lambda: _sensor_function(vehicle))


#: The sensor Function of each vehicle, built once (AD of the IMU point's position).
_SENSOR_FUNCTIONS = BoundedCache("sensor functions", 8)


def _sensor_function(vehicle: VehicleParameters) -> ca.Function:
    kin = build_kinematics(vehicle)
    q, dq, s = kin.q, kin.dq, kin.s
    ddq = ca.SX.sym("ddq", 10)
    A3 = kin.A[3]
    r = kin.rG[3] + A3 @ ca.DM(vehicle.imu_position)
    J = ca.jacobian(r, q)
    acc = J @ ddq + ca.jtimes(J @ dq, q, dq)
    f = A3.T @ (acc - ca.DM([0.0, 0.0, -vehicle.g]))
    phi3, theta3 = q[6], q[7]
    y = ca.vertcat(f, kin.omega[3], q[9], ca.asin(ca.cos(theta3) * ca.sin(phi3)))
    return ca.Function("sensors", [q, dq, ddq, s], [y], ["q", "dq", "ddq", "s"], ["y"])


def ideal_readings(vehicle: VehicleParameters, result) -> dict[str, np.ndarray]:
    """Noise-free sensor channels of a run (a :class:`~auscultador.simulation.SimulationResult`)."""
    q, dq, ddq, s = result.q, result.dq, result.ddq, result.s
    # a row equal to the one before (a standstill's held rows) reads the same: each distinct row once
    same = np.ones(max(len(result) - 1, 0), dtype=bool)
    for x in (q, dq, ddq, s):
        same &= np.all(x[1:] == x[:-1], axis=1)
    first = None
    if same.any():
        new = np.r_[True, ~same]
        first, q, dq, ddq, s = np.cumsum(new) - 1, q[new], dq[new], ddq[new], s[new]
    f = sensor_function(vehicle).map(len(q))
    y = np.asarray(f(q.T, dq.T, ddq.T, s.T)).T
    if first is not None:
        y = y[first]
    out = {name: y[:, i] for i, name in enumerate(SENSORS[:8])}
    out["encoder"] = result.s[:, 5] - result.s[0, 5]
    return out


def add_noise(readings: dict[str, np.ndarray], vehicle: VehicleParameters, seed: int = 0) -> dict[str, np.ndarray]:
    """Apply each sensor's noise model (bias, white noise σ, quantization), reproducibly from ``seed``."""
    rng = np.random.default_rng(seed)
    out = {}
    for name in SENSORS:
        y = np.asarray(readings[name], dtype=float)
        nz = vehicle.noise[name]
        y = y + nz.bias + (nz.sigma * rng.standard_normal(y.shape) if nz.sigma > 0 else 0.0)
        if nz.quantization > 0:
            y = np.round(y / nz.quantization) * nz.quantization
        out[name] = y
    return out


def add_sensor_columns(model, result, noise: bool = False, seed: int = 0) -> dict[str, np.ndarray]:
    """Add the nine sensor channels to ``result.extra`` (noisy if ``noise``); returns them."""
    readings = ideal_readings(model.vehicle, result)
    if noise:
        readings = add_noise(readings, model.vehicle, seed)
    result.extra.update(readings)
    return readings


def write_measurements(result, path, map=None, provenance: dict | None = None) -> None:
    """Write ``t`` and the nine sensor channels of ``result.extra`` as a CSV (what ``identify`` reads), and its
    sidecar ``<path>.json``.

    Parameters
    ----------
    result
        A run with the sensor channels (see :func:`add_sensor_columns`).
    path
        The CSV to write.
    map
        A logger map (path or :class:`~auscultador.sensors.logmap.LoggerMap`): write the channels the way that logger
        would (its column names, units, signs, time offsets and delimiter); ``None``: SI, the package's names.
    provenance
        ``inputs``, ``options``, ``seeds`` for the sidecar (see :func:`auscultador.io.sidecar.write_sidecar`).

    Raises
    ------
    KeyError
        If the result has no sensor channels (call :func:`add_sensor_columns` first).
    """
    from ..io.columnfiles import write_csv
    from ..io.outputs import written_together
    from ..io.sidecar import write_sidecar
    from .logmap import load_map, logger_columns

    lmap = load_map(map)
    channels = {name: result.extra[name] for name in SENSORS}
    cols = logger_columns(result.t, channels, lmap)
    info = {}
    for c in ("t",) + SENSORS:
        m = lmap[c]
        desc = "time" if c == "t" else SENSOR_DESCRIPTIONS[c]
        entry = {"unit": m.unit, "description": desc, "channel": c}
        if m.sign != 1.0 or m.offset != 0.0:
            entry.update(sign=m.sign, offset=m.offset)
        info[m.column] = entry
    prov = dict(provenance or {})
    if lmap.source is not None:
        prov.setdefault("inputs", {})["map"] = lmap.source
    with written_together():
        write_csv(path, cols, delimiter=lmap.delimiter)
        write_sidecar(path, info, kind="sensor record" if lmap.is_identity else "sensor record (logger map)",
                      **prov)
