"""Simulation results: named arrays, and their CSV (the run format fixed by issue 4) and MATLAB files.

CSV columns, in order: ``t``; the coordinates ``xG2 … sU``; their velocities ``dxG2 … dsU``; their
accelerations ``ddxG2 … ddsU``; ``lambda1 … lambda16`` (the thesis's sign); then any extra columns (sensors).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.outputs import atomic_write, atomic_write_text, written_together
from ..model.kinematics import Q_NAMES, S_NAMES
from ..vehicle.parameters import SENSOR_DESCRIPTIONS, SENSOR_UNITS

COORDINATES = Q_NAMES + S_NAMES
RUN_COLUMNS = (("t",) + COORDINATES + tuple("d" + c for c in COORDINATES)
               + tuple("dd" + c for c in COORDINATES) + tuple(f"lambda{i}" for i in range(1, 17)))

_ANGLES = ("phi2", "theta2", "psi2", "phi3", "theta3", "psi3")
_MEANING = {
    "xG2": "x of the chassis's centre of gravity G2 (global)", "yG2": "y of G2 (global)",
    "zG2": "z of G2 (global)", "phi2": "chassis roll angle", "theta2": "chassis pitch angle",
    "psi2": "chassis yaw angle", "phi3": "guide roll angle", "theta3": "guide pitch angle",
    "psi3": "guide yaw angle", "w": "distance between the suspensions (the LVDT's reading)",
    "yS": "support wheel S's lateral slip on its rail", "yT": "rear wheel T's lateral slip on its rail",
    "sP": "arc length of contact P (front, guide)", "sQ": "arc length of contact Q (front, guide)",
    "sS": "arc length of contact S (support wheel)", "sT": "arc length of contact T (rear left wheel)",
    "sU": "arc length of contact U (rear right wheel)",
}


def run_column_info(names) -> dict[str, dict]:
    """``{column: {"unit", "description"}}`` for columns of a run table (coordinates, rates, multipliers, sensors).

    Raises
    ------
    KeyError
        For a column the package does not know (every written column must be described).
    """
    out = {}
    for name in names:
        if name == "t":
            out[name] = {"unit": "s", "description": "time"}
        elif name in SENSOR_UNITS:
            out[name] = {"unit": SENSOR_UNITS[name], "description": SENSOR_DESCRIPTIONS[name]}
        elif name.startswith("lambda"):
            i = int(name[6:])
            what = "the driving force" if i == 1 else "a contact force"
            out[name] = {"unit": "N", "description": f"constraint multiplier {i}, the thesis's sign: {what}"}
        else:
            order = 2 if name.startswith("dd") else 1 if name.startswith("d") and name[1:] in COORDINATES else 0
            base = name[order:]
            if base not in COORDINATES:
                raise KeyError(name)
            unit = ("rad" if base in _ANGLES else "m") + ("", "/s", "/s^2")[order]
            prefix = ("", "rate of ", "second derivative of ")[order]
            out[name] = {"unit": unit, "description": prefix + _MEANING[base]}
    return out


@dataclass
class SimulationResult:
    """A run: time series of every coordinate, velocity, acceleration and multiplier.

    Attributes
    ----------
    t : (n,) array
    q, dq, ddq : (n, 10) arrays
    s, ds, dds : (n, 7) arrays
    lam : (n, 16) array, the thesis's sign
    extra : dict of name -> (n,) array (e.g. sensor channels)
    stats : dict of run statistics (wall time, steps, residuals)
    """

    t: np.ndarray
    q: np.ndarray
    s: np.ndarray
    dq: np.ndarray
    ds: np.ndarray
    ddq: np.ndarray
    dds: np.ndarray
    lam: np.ndarray
    extra: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, name: str) -> np.ndarray:
        """A column by its CSV name (``'psi3'``, ``'dw'``, ``'lambda1'``, a sensor...)."""
        return self.columns()[name]

    def columns(self) -> dict[str, np.ndarray]:
        """All columns by CSV name, in CSV order."""
        x = np.hstack([self.q, self.s])
        dx = np.hstack([self.dq, self.ds])
        ddx = np.hstack([self.ddq, self.dds])
        cols = {"t": self.t}
        for block, prefix in ((x, ""), (dx, "d"), (ddx, "dd")):
            for j, c in enumerate(COORDINATES):
                cols[prefix + c] = block[:, j]
        for i in range(16):
            cols[f"lambda{i + 1}"] = self.lam[:, i]
        cols.update(self.extra)
        return cols

    def __repr__(self) -> str:
        n = len(self.t)
        if n == 0:
            return "SimulationResult(0 rows)"
        span = f"t = {self.t[0]:.4g} .. {self.t[-1]:.4g} s"
        extra = f", extra: {', '.join(self.extra)}" if self.extra else ""
        res = self.stats.get("max_position_residual")
        res = f", max |C| {res:.2e} m" if res is not None else ""
        return f"SimulationResult({n} rows, {span}{res}{extra})"

    def _repr_html_(self) -> str:
        from html import escape

        return f"<pre>{escape(repr(self))}</pre>"

    def column_info(self) -> dict[str, dict]:
        """Unit and meaning of every column (see :func:`run_column_info`)."""
        return run_column_info(self.columns())

    def to_dataframe(self):
        """The run as a pandas DataFrame (CSV columns), units in ``df.attrs["units"]``, meanings in
        ``df.attrs["descriptions"]``."""
        from ..io.sidecar import to_dataframe

        return to_dataframe(self.columns(), self.column_info())

    def to_xarray(self):
        """The run as an xarray Dataset along ``t``; each variable's ``units`` and ``long_name`` as attributes.

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        from ..io.sidecar import to_xarray

        return to_xarray(self.columns(), self.column_info(), "t", self.stats)

    def to_csv(self, path: str | Path, provenance: dict | None = None) -> Path:
        """Write the run as CSV with a header row (atomic: a reader never sees half a file), and its sidecar
        ``<path>.json`` (columns with units, package version, ``provenance``: ``inputs``, ``options``,
        ``seeds``; see :mod:`auscultador.io.sidecar`)."""
        from ..io.sidecar import write_sidecar

        cols = self.columns()
        data = np.column_stack(list(cols.values()))
        buf = io.StringIO()
        buf.write(",".join(cols) + "\n")
        np.savetxt(buf, data, delimiter=",", fmt="%.15g")
        stats = {k: v for k, v in self.stats.items() if isinstance(v, int | float | str)}
        with written_together():
            atomic_write_text(path, buf.getvalue())
            write_sidecar(path, self.column_info(), kind="simulation run", extra={"stats": stats},
                          **(provenance or {}))
        return Path(path)

    def to_mat(self, path: str | Path) -> Path:
        """Write the run as a MATLAB ``.mat`` file (scipy.io, v5) as the thesis's MATLAB code holds it: one
        column vector per CSV column and the (n, k) blocks ``q, s, dq, ds, ddq, dds`` and ``lambda``."""
        from scipy.io import savemat

        path = Path(path)
        content = {k: np.asarray(v, dtype=float).reshape(-1, 1) for k, v in self.columns().items()}
        content.update(q=self.q, s=self.s, dq=self.dq, ds=self.ds, ddq=self.ddq, dds=self.dds)
        content["lambda"] = self.lam

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                savemat(fh, content, do_compression=True, oned_as="column")

        atomic_write(path, write, suffix=".mat.tmp")
        return path

    @classmethod
    def from_csv(cls, path: str | Path) -> SimulationResult:
        """Read a run CSV written by :meth:`to_csv` (extra columns go to ``extra``)."""
        path = Path(path)
        cols = read_csv_columns(path, required=RUN_COLUMNS)
        get = lambda names: np.column_stack([cols[n] for n in names])  # noqa: E731
        extra = {k: v for k, v in cols.items() if k not in RUN_COLUMNS}
        return cls(t=cols["t"], q=get(Q_NAMES), s=get(S_NAMES), dq=get(["d" + c for c in Q_NAMES]),
                   ds=get(["d" + c for c in S_NAMES]), ddq=get(["dd" + c for c in Q_NAMES]),
                   dds=get(["dd" + c for c in S_NAMES]), lam=get([f"lambda{i}" for i in range(1, 17)]),
                   extra=extra)


def read_csv_columns(path: str | Path, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read a numeric CSV with a header row into ``{column: array}`` (delimiter ``,``, ``;`` or tab).

    Raises
    ------
    InputError
        Missing or unreadable file, a duplicate or empty column name, missing required columns, or a
        non-numeric entry (naming the line and column).
    """
    from ..io.columnfiles import csv_header, read_columns

    path = Path(path)
    header = csv_header(path)
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}", path, line=1)
    return read_columns(path, header).data


def concat_results(parts: list[SimulationResult]) -> SimulationResult:
    """The rows of ``parts`` one after another, with the worst residuals of all."""
    cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ("t", "q", "s", "dq", "ds", "ddq", "dds",
                                                                       "lam")}
    stats = {"max_position_residual": max(p.stats["max_position_residual"] for p in parts),
             "max_velocity_residual": max(p.stats["max_velocity_residual"] for p in parts),
             "compiled": parts[0].stats.get("compiled", False)}
    return SimulationResult(**cat, stats=stats)


def first_rows(res: SimulationResult, n: int) -> SimulationResult:
    """The first ``n`` rows of ``res``."""
    part = SimulationResult(t=res.t[:n], q=res.q[:n], s=res.s[:n], dq=res.dq[:n], ds=res.ds[:n], ddq=res.ddq[:n],
                            dds=res.dds[:n], lam=res.lam[:n], stats=dict(res.stats))
    return part
