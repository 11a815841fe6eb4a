"""Logger maps: how a data logger's columns, units, signs and clocks relate to the model's nine channels.

A map is a TOML file with one table per channel (``t``, ``imu_ax`` … ``imu_wz``, ``lvdt``, ``inclinometer``,
``encoder``), each with ``column`` (the source column or variable name), ``unit`` and optionally ``sign``
(default 1) and ``offset`` (s, default 0)::

    [t]
    column = "Time_ms"
    unit = "ms"

    [imu_ay]
    column = "AccX"       # the logger's x axis is the guide's y axis (mounted turned)
    unit = "g"
    sign = -1
    offset = 0.005        # the IMU's clock: its value in the row at time t belongs to t + 0.005 s

The value the model sees is ``sign × value × unit factor``. ``offset`` is the channel's time offset: the
value logged in the row stamped ``t`` belongs to the instant ``t + offset`` (for ``t`` itself, it shifts the
whole record). An optional top-level ``delimiter`` (``","``, ``";"`` or ``"\\t"``) is used when writing.

This module owns the map's format, its validation and the unit conversions in both directions; reading
the files themselves is :mod:`auscultador.io.columnfiles`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.tomlfile import read_toml
from ..vehicle.parameters import SENSOR_NAMES

#: The ten mapped channels, in file order.
CHANNELS = ("t",) + SENSOR_NAMES

STANDARD_GRAVITY = 9.80665

_TIME = {"s": 1.0, "ms": 1e-3}
_ACCEL = {"m/s^2": 1.0, "g": STANDARD_GRAVITY}
_RATE = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
_LENGTH = {"m": 1.0, "mm": 1e-3}
_ANGLE = {"rad": 1.0, "deg": math.pi / 180.0}

#: Accepted units of each channel and their factors to SI (the first one is the SI unit).
UNITS: dict[str, dict[str, float]] = {
    "t": _TIME, "imu_ax": _ACCEL, "imu_ay": _ACCEL, "imu_az": _ACCEL, "imu_wx": _RATE, "imu_wy": _RATE,
    "imu_wz": _RATE, "lvdt": _LENGTH, "inclinometer": _ANGLE, "encoder": _LENGTH,
}

_DELIMITERS = (",", ";", "\t")


@dataclass(frozen=True)
class ChannelMap:
    """Where one channel comes from: source ``column``, its ``unit``, ``sign`` and time ``offset`` (s)."""

    name: str
    column: str
    unit: str
    sign: float = 1.0
    offset: float = 0.0

    @property
    def factor(self) -> float:
        """Unit factor to SI."""
        return UNITS[self.name][self.unit]

    def to_si(self, values: np.ndarray) -> np.ndarray:
        """The model's value: ``sign × value × factor``."""
        return self.sign * self.factor * np.asarray(values, dtype=float)

    def from_si(self, values: np.ndarray) -> np.ndarray:
        """The logger's value of an SI value (inverse of :meth:`to_si`)."""
        return np.asarray(values, dtype=float) / (self.sign * self.factor)


@dataclass(frozen=True)
class LoggerMap:
    """A map of the ten channels (see the module docstring); :meth:`identity` is the package's own SI files."""

    channels: dict[str, ChannelMap]
    source: Path | None = None
    delimiter: str = ","
    text: str = field(default="", repr=False, compare=False)

    def __getitem__(self, name: str) -> ChannelMap:
        return self.channels[name]

    @property
    def columns(self) -> tuple[str, ...]:
        """The source columns, in channel order (``t`` first)."""
        return tuple(self.channels[c].column for c in CHANNELS)

    @property
    def is_identity(self) -> bool:
        """True if the map changes nothing (the package's own column names, SI units, no sign, no offset)."""
        return all(m.column == c and m.factor == 1.0 and m.sign == 1.0 and m.offset == 0.0
                   for c, m in self.channels.items())

    @classmethod
    def identity(cls) -> LoggerMap:
        """The map of the files the package writes: each channel under its own name, in SI units."""
        return cls({c: ChannelMap(c, c, next(iter(UNITS[c]))) for c in CHANNELS})

    @classmethod
    def load(cls, path: str | Path) -> LoggerMap:
        """Read and check a map file.

        Parameters
        ----------
        path
            The TOML map.

        Returns
        -------
        LoggerMap

        Raises
        ------
        InputError
            Unreadable or invalid TOML, a missing channel table, an unknown table or key, a unit not
            accepted for that channel, a ``sign`` other than ±1 or an ``offset`` that is not a number,
            naming the file and the key.
        """
        path = Path(path)
        data, text = read_toml(path, "logger map")
        delimiter = data.pop("delimiter", ",")
        if delimiter not in _DELIMITERS:
            raise InputError(f"delimiter must be one of {', '.join(map(repr, _DELIMITERS))}, got {delimiter!r}",
                             path, key="delimiter")
        unknown = [k for k in data if k not in CHANNELS]
        if unknown:
            raise InputError(f"unknown table(s) {', '.join(unknown)}; a map has one table per channel: "
                             f"{', '.join(CHANNELS)}", path, key=unknown[0])
        missing = [c for c in CHANNELS if c not in data]
        if missing:
            raise InputError(f"missing channel table(s) {', '.join(f'[{m}]' for m in missing)}", path,
                             key=missing[0])
        channels = {c: _channel(path, c, data[c]) for c in CHANNELS}
        return cls(channels, source=path, delimiter=delimiter, text=text)

    def describe(self) -> dict:
        """The map as plain data (for a sidecar)."""
        return {c: {"column": m.column, "unit": m.unit, "sign": m.sign, "offset": m.offset}
                for c, m in self.channels.items()}


#: Largest time offset (s) between a channel's clock and the logger's: loggers drift by milliseconds; an offset
#: of minutes is a unit slip (ms written as s) that would leave no common rows.
MAX_OFFSET = 60.0


def _channel(path: Path, name: str, table) -> ChannelMap:
    if not isinstance(table, dict):
        raise InputError("must be a table with 'column' and 'unit'", path, key=name)
    extra = [k for k in table if k not in ("column", "unit", "sign", "offset")]
    if extra:
        raise InputError(f"unknown key(s) {', '.join(extra)} (allowed: column, unit, sign, offset)", path,
                         key=f"{name}.{extra[0]}")
    column = table.get("column")
    if not isinstance(column, str) or not column.strip():
        raise InputError("'column' must be the source column or variable name (a string)", path,
                         key=f"{name}.column")
    unit = table.get("unit")
    if not isinstance(unit, str) or unit not in UNITS[name]:
        raise InputError(f"unit {unit!r} not accepted for {name}: use one of {', '.join(UNITS[name])}", path,
                         key=f"{name}.unit")
    sign = table.get("sign", 1)
    if isinstance(sign, bool) or sign not in (1, -1):
        raise InputError(f"sign must be 1 or -1, got {sign!r}", path, key=f"{name}.sign")
    offset = table.get("offset", 0.0)
    if (isinstance(offset, bool) or not isinstance(offset, int | float) or not math.isfinite(offset)
            or abs(offset) > MAX_OFFSET):
        raise InputError(f"offset must be a number of seconds within ±{MAX_OFFSET:g}, got {offset!r}", path,
                         key=f"{name}.offset")
    return ChannelMap(name, column.strip(), unit, float(sign), float(offset))


def logger_columns(t: np.ndarray, channels: dict, lmap: LoggerMap) -> dict[str, np.ndarray]:
    """The columns a logger described by ``lmap`` would have written for SI channels sampled at ``t``."""
    t = np.asarray(t, dtype=float)
    offsets = [lmap[c].offset for c in CHANNELS[1:]]
    tol = 1e-9 * max(abs(t[-1]), 1.0)
    # a row at time t carries channel c's value at t + offset_c: keep rows where every one is inside the run
    keep = (t + min(offsets) >= t[0] - tol) & (t + max(offsets) <= t[-1] + tol)
    tr = t[keep]
    tm = lmap["t"]
    out = {tm.column: tm.from_si(tr - tm.offset)}
    for c in CHANNELS[1:]:
        m = lmap[c]
        y = np.asarray(channels[c], dtype=float)
        y = y[keep] if m.offset == 0.0 else np.interp(tr + m.offset, t, y)
        if m.column in out:
            raise InputError(f"two channels map to the column '{m.column}'", lmap.source, key=f"{c}.column")
        out[m.column] = m.from_si(y)
    return out


def load_map(map: str | Path | LoggerMap | None) -> LoggerMap:
    """A :class:`LoggerMap` from a path, a map, or ``None`` (the identity map)."""
    if map is None:
        return LoggerMap.identity()
    if isinstance(map, LoggerMap):
        return map
    return LoggerMap.load(map)
