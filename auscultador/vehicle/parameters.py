"""Vehicle parameters: the TOML vehicle file read, validated and frozen into ``VehicleParameters``.

The numbers live in ``models/*.toml`` with their units and sources; this module owns only their schema.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..io.tomlfile import TomlReader, read_toml
from ..resources import default_vehicle_file

SENSOR_NAMES = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer", "encoder")

#: SI unit of each sensor channel (what the model sees and the package writes).
SENSOR_UNITS = {"imu_ax": "m/s^2", "imu_ay": "m/s^2", "imu_az": "m/s^2", "imu_wx": "rad/s", "imu_wy": "rad/s",
                "imu_wz": "rad/s", "lvdt": "m", "inclinometer": "rad", "encoder": "m"}

#: What each channel measures (for the files' sidecars and the report's labels).
SENSOR_DESCRIPTIONS = {
    "imu_ax": "IMU specific force along the guide's x axis (A3^T (r'' - g))",
    "imu_ay": "IMU specific force along the guide's y axis",
    "imu_az": "IMU specific force along the guide's z axis (+9.81 at rest)",
    "imu_wx": "angular velocity of the guide about its x axis (roll rate)",
    "imu_wy": "angular velocity of the guide about its y axis (pitch rate)",
    "imu_wz": "angular velocity of the guide about its z axis (yaw rate)",
    "lvdt": "LVDT: w, the distance between the suspensions",
    "inclinometer": "angle of the guide's y axis above the horizontal, asin(cos theta3 sin phi3)",
    "encoder": "rear left wheel's advance sT(t) - sT(0)",
}


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class SensorNoise:
    """White noise ``sigma``, constant ``bias`` and ``quantization`` step of one sensor (SI units)."""

    sigma: float = 0.0
    bias: float = 0.0
    quantization: float = 0.0


#: Priors of identification's sensor model (``[sensors.model]`` in the vehicle file): what a MEMS IMU's and a
#: cheap inclinometer's datasheet would give, SI units. ``*_sigma`` are prior standard deviations about the
#: ideal value (scale 1, no misalignment, offset 0); ``*_drift`` are random-walk rates of the biases
#: (units/√s; 0: a constant bias); ``inclinometer_lag`` is the prior mean of its first-order time constant.
SENSOR_MODEL_DEFAULTS = {
    "accelerometer_scale_sigma": 0.02,      # 1 (2 % per axis)
    "gyroscope_scale_sigma": 0.02,          # 1
    "misalignment_sigma": 0.02,             # rad (~1.1 deg per axis)
    "lvdt_offset_sigma": 1e-3,              # m
    "accelerometer_bias_drift": 2e-4,       # m/s^2/sqrt(s): ~0.002 m/s^2 over 100 s
    "gyroscope_bias_drift": 2e-5,           # rad/s/sqrt(s): ~0.01 deg/s over 100 s
    "inclinometer_bias_drift": 2e-6,        # rad/sqrt(s): ~0.001 deg over 100 s
    "inclinometer_lag": 0.0,                # s
    "inclinometer_lag_sigma": 0.05,         # s
    "imu_lag_sigma": 0.02,                  # s: the logger's delay on every analog channel (anti-alias filter)
    "encoder_scale_sigma": 0.01,            # 1 (1 %: a worn or mis-sized wheel)
    "encoder_offset_sigma": 0.05,           # m: the start mark's tolerance
    "friction_sigma": 0.1,                  # 1: the support wheel's friction coefficient, relative (rail condition)
}


@dataclass(frozen=True, eq=False)
class VehicleParameters:
    """Immutable parameters of the vehicle (SI units), named as in the thesis (Tables 2.1–2.5).

    Compared and hashed by identity (it holds arrays), so it can key caches of built functions.

    Vectors are numpy arrays (read-only) in the local axes of the first body of their name.
    ``inertia[i]`` is the 3×3 tensor of body ``i`` (2..5) about its centre of gravity.
    """

    name: str
    G2G3: np.ndarray
    G3G5: np.ndarray
    G5G4_xz: np.ndarray
    G2O1: np.ndarray
    G2O2: np.ndarray
    G4O3: np.ndarray
    G5O4: np.ndarray
    G4O5: np.ndarray
    wheel_radii: np.ndarray
    uC: np.ndarray
    uD: np.ndarray
    k: float
    l0: float
    masses: MappingProxyType
    inertia: MappingProxyType
    g: float
    L: float
    mu: float
    normal_force: float
    v_lim: float
    min_curve_radius: float
    imu_position: np.ndarray
    noise: MappingProxyType
    source: Path | None = field(default=None, compare=False)
    #: The sensor model's priors (:data:`SENSOR_MODEL_DEFAULTS` keys).
    sensor_model: MappingProxyType = field(default_factory=lambda: MappingProxyType(SENSOR_MODEL_DEFAULTS),
                                           compare=False)

    @property
    def R(self) -> np.ndarray:
        """Wheel radii R1..R5 as an array indexed 0..4."""
        return self.wheel_radii

    @property
    def half_gauge(self) -> float:
        """L, m: the design distance from the centre line to each rail (the file's ``environment.half_gauge``)."""
        return float(self.L)

    @property
    def w_nominal(self) -> float:
        """w at the straight start (the LVDT's reading at rest on a straight), m: 2L − G4O3y + G5O4y."""
        return float(2 * self.L - self.G4O3[1] + self.G5O4[1])

    @property
    def g2_ahead_of_t(self) -> float:
        """Arc length of G2 minus that of the rear left contact T at the straight start, m (−G2O1x)."""
        return float(-self.G2O1[0])

    @property
    def g2_start_offset(self) -> np.ndarray:
        """G2 relative to the centre line at the straight start (all angles 0, wheel 1 on the left rail), m."""
        return np.array([0.0, self.L - self.G2O1[1], self.R[0] - self.G2O1[2]])

    def contact_offsets(self) -> dict[str, float]:
        """Arc length of each contact point P, Q, S (front), T, U (rear) minus G2's at the straight start, m.

        With all angles 0 every body's x axis runs along the track, so these are sums of the geometry's x
        components (the initial-state guess and the footprint both use them).
        """
        to_g5 = self.G2G3[0] + self.G3G5[0]
        to_g4 = to_g5 + self.G5G4_xz[0]
        return {"P": float(to_g4 + self.G4O3[0]), "Q": float(to_g5 + self.G5O4[0]), "S": float(to_g4 + self.G4O5[0]),
                "T": float(self.G2O1[0]), "U": float(self.G2O2[0])}

    def footprint(self) -> tuple[float, float]:
        """How far the contacts reach behind and ahead of G2 along the track at the straight start, m.

        Returns
        -------
        tuple of float
            ``(behind, ahead)``: the rear wheels' distance behind G2 and the farthest front contact's (P, Q or S)
            ahead of it (:meth:`contact_offsets`).
        """
        x = self.contact_offsets()
        return -min(x["T"], x["U"]), max(x["P"], x["Q"], x["S"])

    def replace(self, **changes: Any) -> VehicleParameters:
        """A copy with some fields changed (e.g. a perturbed vehicle for a twin experiment)."""
        from dataclasses import replace

        return replace(self, **changes)

    def scaled(self, mass: float = 1.0, inertia: float = 1.0, spring: float = 1.0,
               friction: float = 1.0) -> VehicleParameters:
        """A copy with masses, inertias, spring stiffness and friction coefficient multiplied by factors."""
        return self.replace(
            masses=MappingProxyType({i: m * mass for i, m in self.masses.items()}),
            inertia=MappingProxyType({i: _frozen(I * inertia) for i, I in self.inertia.items()}),
            k=self.k * spring, mu=self.mu * friction)


#: The vehicle file's schema: table -> allowed keys (``sensors.noise`` entries are the sensor names).
_SCHEMA = {
    "": {"name", "geometry", "spring", "inertia", "environment", "friction", "limits", "sensors"},
    "geometry": {"G2G3", "G3G5", "G5G4", "G2O1", "G2O2", "G4O3", "G5O4", "G4O5", "wheel_radii", "uC", "uD"},
    "spring": {"k", "l0"},
    "inertia": {"m2", "m3", "m4", "m5", "I2", "I3", "I4", "I5"},
    "environment": {"g", "half_gauge"},
    "friction": {"mu", "normal_force", "v_lim"},
    "limits": {"min_curve_radius"},
    "sensors": {"imu_position", "noise", "model"},
    "sensors.noise": set(SENSOR_NAMES),
    "sensors.model": set(SENSOR_MODEL_DEFAULTS),
}

#: Plausible ranges for the 1:10 scale vehicle (SI). They are wide (a factor ~10-100 around the thesis's
#: values) but catch unit slips: a length in mm is 1000 times too large, a mass in g likewise.
MAX_LENGTH = 1.0          # m, any geometry vector component (the vehicle is ~0.3 m long)
WHEEL_RADIUS = (1e-3, 0.2)
HALF_GAUGE = (0.01, 0.5)  # m; the 1:10 track's is 0.0675
SPRING_K = (1e-3, 1e5)    # N/m
SPRING_L0 = (0.0, 0.3)    # m
MASS = (1e-3, 100.0)      # kg per body
GRAVITY = (0.0, 30.0)     # m/s^2
MU = (0.0, 2.0)
V_LIM = (1e-5, 10.0)      # m/s
#: Largest mismatch (m) of a contact point with its rail at the straight start (angles 0): the initial
#: position solve starts there and only absorbs small inconsistencies.
START_TOLERANCE = 1e-3


class _Reader(TomlReader):
    def get(self, dotted: str, default: Any = ...):
        node: Any = self.data
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is not ...:
                    return default
                raise self.error("missing entry", dotted)
            node = node[part]
        return node

    def number(self, dotted: str, lo: float = 0.0, hi: float = np.inf, default: Any = ..., *,
               unit: str = "", open_lo: bool = True) -> float:
        value = self.get(dotted, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"expected a number, got {value!r}", dotted)
        value = float(value)
        if not np.isfinite(value):
            raise self.error(f"expected a finite number, got {value!r}", dotted)
        if (value <= lo if open_lo else value < lo) or value > hi:
            rng = f"{'>' if open_lo else '>='} {lo:g}" + ("" if hi == np.inf else f" and <= {hi:g}")
            raise self.error(f"{value!r}{unit} is out of range: must be {rng}{unit}{_unit_hint(value, lo, hi)}",
                             dotted)
        return value

    def vector(self, dotted: str, n: int = 3, default: Any = ..., bound: float = MAX_LENGTH) -> np.ndarray:
        value = self.get(dotted, default)
        ok = isinstance(value, list) and len(value) == n and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok or not np.all(np.isfinite(np.asarray(value, dtype=float))):
            raise self.error(f"expected a list of {n} finite numbers, got {value!r}", dotted)
        arr = np.asarray(value, dtype=float)
        if np.abs(arr).max() > bound:
            raise self.error(f"{value!r} m has a component larger than {bound:g} m, implausible for the scale "
                             "vehicle (~0.3 m long): is it in mm?", dotted)
        return _frozen(arr)


def _unit_hint(value: float, lo: float, hi: float) -> str:
    if hi < np.inf and lo < value / 1000 <= hi:
        return " (is it in mm or g? 1/1000 of it would be in range)"
    return ""


def _inertia_tensor(r: _Reader, key: str, mass: float) -> np.ndarray:
    xx, xy, xz, yy, yz, zz = r.vector(key, 6, bound=np.inf)
    tensor = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    eig = np.linalg.eigvalsh(tensor)
    if eig.min() <= 0:
        raise r.error(f"inertia tensor is not positive definite (eigenvalues {eig})", key)
    srt = np.sort(eig)
    if srt[0] + srt[1] < srt[2] * (1 - 1e-9):
        raise r.error(f"principal moments {eig} violate the triangle inequality", key)
    # The radius of gyration sqrt(I/m) of a body of the scale vehicle is centimetres, never metres.
    gyration = float(np.sqrt(srt[2] / mass))
    if gyration > MAX_LENGTH:
        raise r.error(f"radius of gyration sqrt(I/m) = {gyration:.3g} m (mass {mass:g} kg) is larger than the "
                      f"vehicle: check the units (kg m^2) and the mass", key)
    return _frozen(tensor)


def _check_keys(r: _Reader) -> None:
    for table, allowed in _SCHEMA.items():
        node = r.get(table, {}) if table else r.data
        if table and not isinstance(node, dict):
            raise r.error(f"expected a table, got {node!r}", table)
        r.check_keys(node, allowed, table)


def _check_straight_start(r: _Reader, geo: dict, L: float) -> None:
    """The spec's straight-start configuration (angles 0, G2 over s0) must put every contact on its rail."""
    R1, R2, R3, R4, R5 = geo["wheel_radii"]
    zero = np.zeros(3)
    rG2 = np.array([0.0, L - geo["G2O1"][1], R1 - geo["G2O1"][2]])
    w0 = 2 * L - geo["G4O3"][1] + geo["G5O4"][1]
    rG5 = rG2 + geo["G2G3"] + geo["G3G5"]
    rG4 = rG5 + np.array([geo["G5G4"][0], w0, geo["G5G4"][1]])
    # contact: (position, rail side, whether its lateral slip absorbs y, keys involved)
    down = lambda R: np.array([0.0, 0.0, -R])  # noqa: E731
    contacts = {
        "P (wheel 3)": (rG4 + geo["G4O3"] + down(R3), 1, False, "geometry.G4O3"),
        "Q (wheel 4)": (rG5 + geo["G5O4"] + down(R4), -1, False, "geometry.G5O4"),
        "S (wheel 5)": (rG4 + geo["G4O5"] + down(R5), 1, True, "geometry.G4O5"),
        "U (wheel 2)": (rG2 + geo["G2O2"] + down(R2) + zero, -1, False, "geometry.G2O2"),
    }
    for name, (pos, side, slips, key) in contacts.items():
        dy = 0.0 if slips else pos[1] - side * L
        dz = pos[2]
        if max(abs(dy), abs(dz)) > START_TOLERANCE:
            rail = "left" if side > 0 else "right"
            extra = ""
            if name.startswith("U") and abs(dy) > START_TOLERANCE:
                extra = (f"; the rear wheels are {geo['G2O1'][1] - geo['G2O2'][1]:.6g} m apart (G2O1.y - G2O2.y), "
                         f"which needs half_gauge = {(geo['G2O1'][1] - geo['G2O2'][1]) / 2:.6g} m")
            raise r.error(f"the straight-start configuration (all angles 0) puts contact {name} off the {rail} "
                          f"rail by {dy * 1e3:.4g} mm sideways and {dz * 1e3:.4g} mm vertically (half_gauge = {L:g} "
                          f"m): the geometry, the wheel radii and the half gauge do not fit together{extra}",
                          key if abs(dz) > START_TOLERANCE or not name.startswith("U") else
                          "environment.half_gauge")


def vehicle_or_default(vehicle: VehicleParameters | None) -> VehicleParameters:
    """``vehicle``, or the thesis's (:func:`load_vehicle`) where none was given."""
    return vehicle if vehicle is not None else load_vehicle()


def load_vehicle(path: str | Path | None = None) -> VehicleParameters:
    """Read a vehicle file (TOML) into validated, immutable parameters.

    Every key is checked: unknown keys are refused (with the closest known one suggested), every number
    must be finite and within a plausible range for the 1:10 scale vehicle (catching mm/g slips), and the
    spec's straight-start configuration must put every wheel on its rail.

    Parameters
    ----------
    path
        A vehicle file; ``None`` for the thesis's vehicle shipped in ``models/``.

    Returns
    -------
    VehicleParameters

    Raises
    ------
    InputError
        If the file is missing, is not valid TOML, or an entry is missing, unknown, malformed or out of range
        (the message names the file, the key and, where it can be found, the line).
    """
    path = Path(path) if path is not None else default_vehicle_file()
    data, text = read_toml(path, "vehicle file")
    r = _Reader(path, text)
    r.data = data
    _check_keys(r)
    radii = r.vector("geometry.wheel_radii", 5)
    if np.any(radii < WHEEL_RADIUS[0]) or np.any(radii > WHEEL_RADIUS[1]):
        raise r.error(f"wheel radii must be within {WHEEL_RADIUS[0]:g}..{WHEEL_RADIUS[1]:g} m, got "
                      f"{list(radii)}", "geometry.wheel_radii")
    noise = {}
    for name in SENSOR_NAMES:
        key = f"sensors.noise.{name}"
        entry = r.get(key, {})
        if not isinstance(entry, dict):
            raise r.error("expected a table {sigma, bias, quantization}", key)
        r.check_keys(entry, {"sigma", "bias", "quantization"}, key)
        vals = {}
        for f in ("sigma", "bias", "quantization"):
            v = entry.get(f, 0.0)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (
                    f != "bias" and v < 0):
                raise r.error(f"expected a finite number{'' if f == 'bias' else ' >= 0'}, got {v!r}", f"{key}.{f}")
            vals[f] = float(v)
        noise[name] = SensorNoise(**vals)
    name = r.get("name", path.stem)
    if not isinstance(name, str):
        raise r.error("expected a string", "name")
    geo = {k: r.vector(f"geometry.{k}") for k in ("G2G3", "G3G5", "G2O1", "G2O2", "G4O3", "G5O4", "G4O5", "uC",
                                                  "uD")}
    geo["G5G4"] = r.vector("geometry.G5G4", 2)
    geo["wheel_radii"] = radii
    L = r.number("environment.half_gauge", *HALF_GAUGE, unit=" m")
    _check_straight_start(r, geo, L)
    masses = {i: r.number(f"inertia.m{i}", *MASS, unit=" kg") for i in (2, 3, 4, 5)}
    total_weight = sum(masses.values()) * GRAVITY[1]
    return VehicleParameters(
        name=name,
        G2G3=geo["G2G3"], G3G5=geo["G3G5"], G5G4_xz=geo["G5G4"],
        G2O1=geo["G2O1"], G2O2=geo["G2O2"], G4O3=geo["G4O3"],
        G5O4=geo["G5O4"], G4O5=geo["G4O5"], wheel_radii=radii,
        uC=geo["uC"], uD=geo["uD"],
        k=r.number("spring.k", *SPRING_K, unit=" N/m"), l0=r.number("spring.l0", *SPRING_L0, unit=" m"),
        masses=MappingProxyType(masses),
        inertia=MappingProxyType({i: _inertia_tensor(r, f"inertia.I{i}", masses[i]) for i in (2, 3, 4, 5)}),
        g=r.number("environment.g", *GRAVITY, unit=" m/s^2"), L=L,
        mu=r.number("friction.mu", *MU, open_lo=False),
        # A normal force of more than ten times the vehicle's weight is a unit slip, not a vehicle.
        normal_force=r.number("friction.normal_force", 0.0, 10 * total_weight, unit=" N", open_lo=False),
        v_lim=r.number("friction.v_lim", *V_LIM, unit=" m/s"),
        min_curve_radius=r.number("limits.min_curve_radius", 0.5, 1e4, default=2.0, unit=" m", open_lo=False),
        imu_position=r.vector("sensors.imu_position", default=[0.0, 0.0, 0.0]),
        noise=MappingProxyType(noise), source=path,
        sensor_model=MappingProxyType({k: r.number(f"sensors.model.{k}", 0.0, 1.0, default=d, open_lo=False)
                                       for k, d in SENSOR_MODEL_DEFAULTS.items()}))
