"""JSON sidecars: what a written table is (``run.csv.json`` next to ``run.csv``).

A sidecar holds ``columns`` (each column's ``unit`` and ``description``), the package version, the ``inputs``
(role → absolute path and SHA-256 of the content at writing time), the ``options`` and ``seeds`` of the run
and any extra statistics. This module owns the sidecar's format; each writer supplies its own column
descriptions.
"""

from __future__ import annotations

import hashlib
import json
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import InputError

#: Suffix appended to the data file's name.
SUFFIX = ".json"


def sidecar_path(data_path: str | Path) -> Path:
    """``est.csv`` → ``est.csv.json``."""
    data_path = Path(data_path)
    return data_path.with_name(data_path.name + SUFFIX)


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's content."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def input_entry(path: str | Path) -> dict:
    """``{"path": absolute path, "sha256": content hash}`` of an input file (``sha256`` None if unreadable)."""
    path = Path(path).resolve()
    try:
        digest = file_sha256(path)
    except OSError:
        digest = None
    return {"path": str(path), "sha256": digest}


def _plain(value):
    """JSON-ready copy of options and statistics (paths, numpy scalars and arrays, tuples, dataclasses)."""
    from dataclasses import asdict, is_dataclass

    if is_dataclass(value) and not isinstance(value, type):
        return _plain(asdict(value))
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


def write_sidecar(data_path: str | Path, columns: dict[str, dict], *, kind: str, inputs: dict | None = None,
                  options: dict | None = None, seeds: dict | None = None, extra: dict | None = None) -> Path:
    """Write ``<data_path>.json`` (atomically) describing the table ``data_path``.

    Parameters
    ----------
    data_path
        The table written (its name is recorded, not its content).
    columns
        ``{column: {"unit": ..., "description": ...}}`` for every column of the table, in order.
    kind
        What the table is ("simulation run", "identification estimate", ...).
    inputs
        ``{role: path}`` of the files the table was computed from; each is hashed now.
    options, seeds, extra
        The settings, random seeds and any statistics worth keeping (made JSON-ready).

    Returns
    -------
    pathlib.Path
        The sidecar's path.
    """
    from .. import __version__
    from .outputs import atomic_write_text

    meta = {
        "file": Path(data_path).name,
        "kind": kind,
        "package": "auscultador",
        "version": __version__,
        "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "columns": _plain(columns),
        "inputs": {role: input_entry(p) for role, p in (inputs or {}).items() if p is not None},
        "options": _plain(options or {}),
        "seeds": _plain(seeds or {}),
    }
    if extra:
        meta.update(_plain(extra))
    out = sidecar_path(data_path)
    atomic_write_text(out, json.dumps(meta, indent=2, allow_nan=False) + "\n")
    return out


def read_sidecar(data_path: str | Path) -> dict | None:
    """The sidecar of ``data_path`` as a dict, or ``None`` if there is none.

    Raises
    ------
    InputError
        If the sidecar exists but is not valid JSON.
    """
    path = sidecar_path(data_path)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"unreadable sidecar ({exc})", path) from None


def to_dataframe(columns: dict[str, np.ndarray], info: dict[str, dict], **attrs):
    """A pandas DataFrame of named columns with ``attrs["units"]``, ``attrs["descriptions"]`` and ``attrs``."""
    import pandas as pd

    df = pd.DataFrame(columns)
    df.attrs["units"] = {k: v["unit"] for k, v in info.items()}
    df.attrs["descriptions"] = {k: v["description"] for k, v in info.items()}
    df.attrs.update(attrs)
    return df


def to_xarray(columns: dict[str, np.ndarray], info: dict[str, dict], dim: str, attrs: dict | None = None):
    """An xarray Dataset along the column ``dim``; each variable's ``units`` and ``long_name`` as attributes;
    the scalar entries of ``attrs`` as the dataset's attributes.

    Raises
    ------
    ImportError
        If xarray is not installed (a dependency of the package: a broken environment), naming the fix.
    """
    try:
        import xarray as xr
    except ModuleNotFoundError as exc:
        raise ImportError("to_xarray() needs xarray, a dependency of auscultador: pip install xarray (or reinstall "
                          "the package: pip install auscultador)") from exc

    var = {k: (dim, v, {"units": info[k]["unit"], "long_name": info[k]["description"]}) for k, v in columns.items()}
    coord = var.pop(dim)
    keep = {k: v for k, v in (attrs or {}).items() if isinstance(v, int | float | str | bool)}
    return xr.Dataset(var, coords={dim: coord}, attrs=keep)


def changed_inputs(meta: dict) -> list[str]:
    """The roles of a sidecar's inputs whose file is gone or whose content no longer matches its hash."""
    bad = []
    for role, entry in meta.get("inputs", {}).items():
        try:
            same = file_sha256(entry["path"]) == entry.get("sha256")
        except OSError:
            same = False
        if not same:
            bad.append(role)
    return bad
