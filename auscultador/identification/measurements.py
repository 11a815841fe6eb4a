"""Sensor records read for identification: time and the nine channels, in SI units, on a uniform grid.

:meth:`Measurements.from_file` reads a CSV (``,`` ``;`` or tab), a MATLAB ``.mat`` (v5 or v7.3) or an HDF5 file,
through a logger map (:mod:`auscultador.sensors.logmap`: source names, units, signs, per-channel time offsets) or, with
no map, the package's own column names in SI units. The grid must be uniform: a gap or a jittered
timestamp is refused naming its row, unless ``resample`` asks for linear interpolation onto a uniform grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..vehicle.parameters import SENSOR_NAMES

#: Relative tolerance on the time step of a "uniform" record (timestamps written with 6+ digits pass).
UNIFORM_RTOL = 1e-4


@dataclass
class Measurements:
    """Sensor readings: time ``t`` (s, uniform) and the nine channels by name, in SI units.

    Attributes
    ----------
    t
        (n,) sample times, s.
    channels
        ``{name: (n,) array}`` for the nine sensors (``imu_ax`` … ``encoder``), SI units.
    source
        Where the record came from (file, format, map, resampling), for provenance; empty if built in memory.
    """

    t: np.ndarray
    channels: dict
    source: dict = field(default_factory=dict, compare=False)

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        n = len(self.t)
        if n < 2:
            return f"Measurements({n} samples)"
        rate = 1.0 / (self.t[1] - self.t[0])
        where = f", from {self.source['path']}" if self.source.get("path") else ""
        return f"Measurements({n} samples at {rate:.4g} Hz, t = {self.t[0]:.4g} .. {self.t[-1]:.4g} s{where})"

    @property
    def dt(self) -> float:
        """The sampling step, s."""
        return float(self.t[1] - self.t[0])

    @classmethod
    def from_csv(cls, path: str | Path) -> Measurements:
        """Read ``t`` and the nine sensor columns in SI units (other columns are ignored)."""
        return cls.from_file(path)

    @classmethod
    def from_file(cls, path: str | Path, map=None, resample: bool | float = False) -> Measurements:
        """Read a record through a logger map.

        Parameters
        ----------
        path
            CSV (any of ``,`` ``;`` tab, header row), ``.mat`` (v5 or v7.3) or HDF5 (``.h5``, ``.hdf5``).
        map
            A map file (TOML, see :mod:`auscultador.sensors.logmap`), a
            :class:`~auscultador.sensors.logmap.LoggerMap`, or
            ``None`` for the columns ``t, imu_ax … encoder`` in SI units.
        resample
            ``False``: the time stamps must be uniform (any rate). ``True``: interpolate (linearly) onto a
            uniform grid at the record's median step; a number: onto a grid of that rate, Hz. The grid's
            times are whole multiples of its step.

        Returns
        -------
        Measurements
            On the file's own time stamps (or the resampled grid), restricted to the span every channel
            covers once its ``offset`` is applied; values ``sign × value × unit factor``.

        Raises
        ------
        InputError
            Bad map, missing column or variable, non-numeric entry, time not strictly increasing, or (without
            ``resample``) a non-uniform step, naming the file and the first bad line (CSV) or row.
        """
        from ..io.columnfiles import read_columns
        from ..sensors.logmap import CHANNELS, load_map

        lmap = load_map(map)
        path = Path(path)
        cols = read_columns(path, list(dict.fromkeys(lmap.columns)),
                            missing_ok={lmap[c].column for c in CHANNELS[1:]} - {lmap["t"].column})
        tm = lmap["t"]
        t = tm.to_si(cols.data[tm.column]) + tm.offset
        if len(t) < 10:
            raise InputError(f"too few rows to identify anything ({len(t)})", path)
        bad_t = np.flatnonzero(~np.isfinite(t))
        if bad_t.size:
            raise cols.error(f"time must be a finite number, got {cols.data[tm.column][bad_t[0]]!s}",
                             int(bad_t[0]) + 1, tm.column)
        dt = np.diff(t)
        bad = np.flatnonzero(dt <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise cols.error(f"time must increase strictly: {tm.column} = {cols.data[tm.column][i]:.12g} after "
                             f"{cols.data[tm.column][i - 1]:.12g}", i, tm.column)
        step = float(np.median(dt))
        if not resample:
            off = np.abs(dt - step) > UNIFORM_RTOL * step
            if off.any():
                i = int(np.flatnonzero(off)[0]) + 1
                kind = "a gap" if dt[i - 1] > 1.5 * step else "an irregular step"
                raise cols.error(f"time is not uniformly sampled: the step is {step:.6g} s, but {dt[i - 1]:.6g} s "
                                 f"from the previous row ({kind}); pass --resample (resample=True) to "
                                 "interpolate onto a uniform grid", i, tm.column)
        values = {c: lmap[c].to_si(cols.data[lmap[c].column]) for c in CHANNELS[1:]}
        shifted = any(lmap[c].offset != 0.0 for c in CHANNELS[1:])
        if resample or shifted:
            lo = max(t[0] + lmap[c].offset for c in CHANNELS[1:])
            hi = min(t[-1] + lmap[c].offset for c in CHANNELS[1:])
            if resample:
                h = step if resample is True else 1.0 / float(resample)
                if not np.isfinite(h) or h <= 0:
                    raise InputError(f"resample rate must be positive, got {resample}", path)
                # whole multiples of the step: records resampled alike share their grid
                k0, k1 = int(np.ceil(lo / h - 1e-9)), int(np.floor(hi / h + 1e-9))
                grid = h * np.arange(k0, k1 + 1)
            else:
                keep = (t >= lo - 1e-9 * step) & (t <= hi + 1e-9 * step)
                grid = t[keep]
            if len(grid) < 10:
                raise InputError("the channels' time offsets leave too few common rows", path)
            values = {c: np.interp(grid, t + lmap[c].offset, v) for c, v in values.items()}
            t = grid
        source = {"path": str(path), "format": cols.kind, "map": str(lmap.source) if lmap.source else None,
                  "resampled": bool(resample), "rate": 1.0 / float(t[1] - t[0]),
                  "largest_step": float(dt.max()), "median_step": step,
                  "rows_read": len(cols.data[tm.column])}
        return cls(t=t, channels={k: values[k] for k in SENSOR_NAMES}, source=source)

    def write(self, path: str | Path, map=None) -> Path:
        """Write the record as a logger would through ``map`` (inverse of :meth:`from_file`; CSV only).

        Each channel is stored as ``value / (sign × factor)`` under its source column; a channel with an
        ``offset`` is interpolated at ``t + offset`` (rows where some channel would need extrapolation are
        dropped).
        """
        from ..io.columnfiles import write_csv
        from ..sensors.logmap import load_map, logger_columns

        lmap = load_map(map)
        return write_csv(path, logger_columns(self.t, self.channels, lmap), delimiter=lmap.delimiter)
