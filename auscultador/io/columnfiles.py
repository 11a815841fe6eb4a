"""Named numeric columns read from the files loggers write: CSV (``,`` ``;`` or tab, header row), MATLAB ``.mat``
(v5 through scipy.io, v7.3 through h5py) and HDF5.

This module owns the file formats only: which column means what, and in which unit, is the business of
:mod:`auscultador.sensors.logmap`. Errors name the file and the line (CSV) or the variable and row (MATLAB, HDF5).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

_DELIMITERS = (",", ";", "\t")
MAT_SUFFIXES = (".mat",)
HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf", ".he5")


@dataclass
class Columns:
    """Columns read from one file: ``data[name]`` (1-D float arrays of equal length) and where each row is.

    Attributes
    ----------
    path
        The file.
    kind
        ``"csv"``, ``"mat"`` (v5), ``"mat-v7.3"`` or ``"hdf5"``.
    data
        The requested columns by source name.
    lines
        For CSV, the 1-based file line of each row (for messages); ``None`` otherwise.
    """

    path: Path
    kind: str
    data: dict[str, np.ndarray]
    lines: np.ndarray | None = None

    def error(self, message: str, row: int, column: str | None = None) -> InputError:
        """An :class:`InputError` pointing at data row ``row`` (0-based) of ``column``."""
        if self.lines is not None:
            return InputError(message, self.path, line=int(self.lines[row]), key=column)
        return InputError(f"{message} (row {row + 1})", self.path, key=column)

    def where(self, row: int) -> str:
        """``"line N"`` (CSV) or ``"row N"`` of data row ``row`` (0-based)."""
        return f"line {int(self.lines[row])}" if self.lines is not None else f"row {row + 1}"


def file_kind(path: str | Path) -> str:
    """``"csv"``, ``"mat"`` or ``"hdf5"`` from the file's suffix (anything else is read as delimited text)."""
    suffix = Path(path).suffix.lower()
    if suffix in MAT_SUFFIXES:
        return "mat"
    if suffix in HDF5_SUFFIXES:
        return "hdf5"
    return "csv"


def read_columns(path: str | Path, names: tuple[str, ...] | list[str], missing_ok=()) -> Columns:
    """Read the columns ``names`` (source names) of a CSV, ``.mat`` or HDF5 file as float arrays.

    In MATLAB and HDF5 files a name is a variable, a dataset path (``group/name``) or a struct field
    (``log.AccX``); a vector of shape (n,), (n, 1) or (1, n) is one column.

    Raises
    ------
    InputError
        Missing file or column (listing what is there), a non-numeric or non-finite entry (naming its
        line or row), columns of different lengths.
    """
    path = Path(path)
    kind = file_kind(path)
    if kind != "csv" and not path.is_file():     # (text files are checked by read_input_text)
        raise InputError("cannot read file (not found, or not a regular file)", path)
    if kind == "csv":
        cols = _read_csv(path, list(names))
    elif kind == "mat":
        cols = _read_mat(path, list(names))
    else:
        cols = _read_hdf5(path, list(names), "hdf5")
    lengths = {n: len(v) for n, v in cols.data.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{n}: {k}" for n, k in lengths.items())
        raise InputError(f"columns of different lengths ({desc})", path)
    for name, v in cols.data.items():
        # NaN (or an empty CSV field) is a missing sample where the caller can carry one (``missing_ok``)
        bad = np.flatnonzero(np.isinf(v) if name in missing_ok else ~np.isfinite(v))
        if bad.size:
            raise cols.error(f"'{name}' is not finite ({v[bad[0]]})", int(bad[0]), name)
    return cols


def sniff_delimiter(header: str) -> str:
    """The delimiter of a header line: the most frequent of ``,`` ``;`` and tab (``,`` if none)."""
    counts = {d: header.count(d) for d in _DELIMITERS}
    best = max(counts, key=counts.get)
    return best if counts[best] else ","


def csv_header(path: str | Path) -> list[str]:
    """The column names of a delimited text file's header row."""
    return _csv_lines(Path(path))[1]


def _csv_lines(path: Path) -> tuple[list[str], list[str], str]:
    from .outputs import read_input_text

    lines = read_input_text(path, "file").lstrip("\ufeff").splitlines()
    if not lines:
        raise InputError("empty file", path)
    delim = sniff_delimiter(lines[0])
    header = [h.strip().strip('"') for h in lines[0].split(delim)]
    seen = set()
    for j, h in enumerate(header):
        if h in seen:
            raise InputError(f"column '{h}' appears twice in the header (column {j + 1})", path, line=1)
        if not h:
            raise InputError(f"column {j + 1} has an empty name in the header", path, line=1)
        seen.add(h)
    return lines, header, delim


def _read_csv(path: Path, names: list[str]) -> Columns:
    lines, header, delim = _csv_lines(path)
    missing = [n for n in names if n not in header]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)} (the header has: {', '.join(header)})", path,
                         line=1)
    idx = [header.index(n) for n in names]
    rows, where = [], []
    # a ';' or tab delimited file may use decimal commas (European loggers)
    decimal_comma = delim != ","
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(delim)
        if len(fields) != len(header):
            raise InputError(f"expected {len(header)} fields, found {len(fields)}", path, line=lineno)
        row = []
        for j in idx:
            f = fields[j].strip().strip('"')
            if decimal_comma:
                f = f.replace(",", ".")
            try:
                # an empty field is a missing sample (NaN): the reader of the columns decides what that means
                row.append(float(f) if f else np.nan)
            except ValueError:
                raise InputError(f"column '{header[j]}': '{fields[j].strip()}' is not a number", path,
                                 line=lineno) from None
        rows.append(row)
        where.append(lineno)
    if not rows:
        raise InputError("no data rows", path)
    data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return Columns(path, "csv", {n: data[:, k] for k, n in enumerate(names)}, np.array(where))


def _read_mat(path: Path, names: list[str]) -> Columns:
    import h5py
    from scipy.io import loadmat

    if h5py.is_hdf5(path):                # v7.3 files are HDF5 (with a 512-byte MATLAB header)
        return _read_hdf5(path, names, "mat-v7.3")
    try:
        content = loadmat(path, simplify_cells=True)
    except NotImplementedError:           # scipy's answer to a v7.3 file h5py did not recognize
        return _read_hdf5(path, names, "mat-v7.3")
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(f"not a readable MATLAB file ({exc})", path) from None
    available = sorted(k for k in content if not k.startswith("__"))
    data = {}
    for name in names:
        node = content
        for part in _parts(name):
            if not isinstance(node, dict) or part not in node:
                raise InputError(f"no variable '{name}' (the file has: {', '.join(available)})", path, key=name)
            node = node[part]
        data[name] = _vector(node, path, name)
    return Columns(path, "mat", data)


def _read_hdf5(path: Path, names: list[str], kind: str) -> Columns:
    import h5py

    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"not a readable HDF5 file ({exc})", path) from None
    with fh:
        available = []

        def note(name, obj):
            if isinstance(obj, h5py.Dataset):
                available.append(name)

        try:
            fh.visititems(note)
        except (KeyError, OSError, RuntimeError):
            pass                               # a link to nothing somewhere: named below if it is read
        data = {}
        for name in names:
            node = fh
            parts = _parts(name)
            for k, part in enumerate(parts):
                if isinstance(node, h5py.Group) and node.get(part, getlink=True) is not None:
                    link = node.get(part, getlink=True)
                    try:
                        node = node[part]
                    except (KeyError, OSError, RuntimeError):
                        target = (f"a soft link to {link.path}" if isinstance(link, h5py.SoftLink) else
                                  f"an external link to {link.filename}:{link.path}"
                                  if isinstance(link, h5py.ExternalLink) else "a link")
                        raise InputError(f"'{name}' is {target}, which points to nothing", path,
                                         key=name) from None
                elif (isinstance(node, h5py.Dataset) and node.dtype.names and part in node.dtype.names
                      and k == len(parts) - 1):
                    node = node.fields(part)      # a column of a table (compound dataset)
                else:
                    raise InputError(f"no dataset '{name}' (the file has: {', '.join(available[:40])})", path,
                                     key=name)
            if isinstance(node, h5py.Group):
                raise InputError(f"'{name}' is a group, not a dataset", path, key=name)
            data[name] = _vector(node[()], path, name)
    return Columns(path, kind, data)


def _parts(name: str) -> list[str]:
    return [p for p in name.replace(".", "/").split("/") if p]


def _vector(value, path: Path, name: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError("not a numeric array", path, key=name) from None
    if a.ndim == 2 and 1 in a.shape:
        a = a.ravel()
    if a.ndim != 1:
        raise InputError(f"expected a vector, found shape {a.shape}", path, key=name)
    return a


def write_csv(path: str | Path, columns: dict[str, np.ndarray], delimiter: str = ",") -> Path:
    """Write named columns as a delimited text file with a header row (atomically, 0644 under umask 022)."""
    import io

    from .outputs import atomic_write_text

    buf = io.StringIO()
    buf.write(delimiter.join(columns) + "\n")
    np.savetxt(buf, np.column_stack([np.asarray(v, dtype=float) for v in columns.values()]),
               delimiter=delimiter, fmt="%.15g")
    atomic_write_text(path, buf.getvalue())
    return Path(path)
