"""Simulation results: named arrays, and their CSV (the run format fixed by issue 4) and MATLAB files.

CSV columns, in order: ``t``; the coordinates ``xG2 … sU``; their velocities ``dxG2 … dsU``; their
accelerations ``ddxG2 … ddsU``; ``lambda1 … lambda16`` (seed's sign); then any extra columns (sensors).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .kinematics import Q_NAMES, S_NAMES
from .outputs import atomic_write, atomic_write_text

COORDINATES = Q_NAMES + S_NAMES
RUN_COLUMNS = (("t",) + COORDINATES + tuple("d" + c for c in COORDINATES)
               + tuple("dd" + c for c in COORDINATES) + tuple(f"lambda{i}" for i in range(1, 17)))


@dataclass
class SimulationResult:
    """A run: time series of every coordinate, velocity, acceleration and multiplier.

    Attributes
    ----------
    t : (n,) array
    q, dq, ddq : (n, 10) arrays
    s, ds, dds : (n, 7) arrays
    lam : (n, 16) array, seed's sign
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

    def to_csv(self, path: str | Path) -> Path:
        """Write the run as CSV with a header row (atomic: a reader never sees half a file)."""
        cols = self.columns()
        data = np.column_stack(list(cols.values()))
        buf = io.StringIO()
        buf.write(",".join(cols) + "\n")
        np.savetxt(buf, data, delimiter=",", fmt="%.15g")
        atomic_write_text(path, buf.getvalue())
        return Path(path)

    def to_mat(self, path: str | Path) -> Path:
        """Write the run as a MATLAB ``.mat`` file (scipy.io), one variable per column plus q, s, … blocks."""
        from scipy.io import savemat

        path = Path(path)
        content = {k: v for k, v in self.columns().items()}
        content.update(q=self.q, s=self.s, dq=self.dq, ds=self.ds, ddq=self.ddq, dds=self.dds, lambda_=self.lam)

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                savemat(fh, content, do_compression=True)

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
    from .columnfiles import csv_header, read_columns

    path = Path(path)
    header = csv_header(path)
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}", path, line=1)
    return read_columns(path, header).data
