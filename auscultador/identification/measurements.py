"""Sensor records read for identification: time and the nine channels, in SI units, on a uniform grid."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..parameters import SENSOR_NAMES
from ..results import read_csv_columns


@dataclass
class Measurements:
    """Sensor readings: time ``t`` and the nine channels by name."""

    t: np.ndarray
    channels: dict

    @classmethod
    def from_csv(cls, path: str | Path) -> Measurements:
        """Read ``t`` and the nine sensor columns (other columns are ignored)."""
        cols = read_csv_columns(path, required=("t",) + SENSOR_NAMES)
        t = cols["t"]
        dt = np.diff(t)
        if len(t) < 10:
            raise InputError("too few rows to identify anything", path)
        bad = np.flatnonzero(dt <= 0)
        if bad.size:
            raise InputError("t must increase strictly", path, line=int(bad[0]) + 3)
        if np.abs(dt - dt[0]).max() > 1e-6 * max(dt[0], 1e-9) + 1e-9:
            i = int(np.argmax(np.abs(dt - dt[0])))
            raise InputError(f"t must be uniformly sampled (step {dt[0]:.6g} s, then {dt[i]:.6g} s)", path,
                             line=i + 3)
        return cls(t=t, channels={k: cols[k] for k in SENSOR_NAMES})
