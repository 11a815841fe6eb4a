"""Writing TOML: the small subset the package's data files use (tables, arrays of tables, scalars, arrays).

Reading is :mod:`auscultador.io.tomlfile`'s (the standard library's ``tomllib``); the standard library has no
writer, and this one only needs to produce what ``tomllib`` reads back to the same values: floats are written
with ``repr`` (exact round trip), strings as JSON strings (a subset of TOML's basic strings).
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k, ensure_ascii=False)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }" if v else "{}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if hasattr(v, "tolist"):          # numpy scalars and arrays
        return _value(v.tolist())
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def dumps(data: dict, header: str | None = None, inline: tuple[str, ...] = ()) -> str:
    """TOML text of ``data`` (nested dicts become ``[tables]``, lists of dicts ``[[arrays of tables]]``).

    Parameters
    ----------
    data
        Keys are strings; values bool, int, float, str, list/tuple, dict or numpy arrays/scalars.
    header
        Comment lines put first (without the ``#``).
    inline
        Dotted paths of tables whose sub-tables are written as inline tables (``key = { a = 1 }``).

    Returns
    -------
    str
        Text that ``tomllib.loads`` reads back to ``data`` (tuples and arrays as lists).
    """
    lines = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []
    _emit(data, [], lines, array=False, inline=set(inline))
    return "\n".join(lines).lstrip("\n") + "\n"


def _emit(table: dict, path: list[str], lines: list[str], array: bool, inline: set[str]) -> None:
    flat = ".".join(path) in inline
    scalars = [(k, v) for k, v in table.items() if (flat or not isinstance(v, dict)) and not _is_table_array(v)]
    subtables = [(k, v) for k, v in table.items() if isinstance(v, dict) and not flat]
    arrays = [(k, v) for k, v in table.items() if _is_table_array(v)]
    name = ".".join(_key(p) for p in path)
    if path and (scalars or array or not (subtables or arrays)):
        lines.append("")
        lines.append(f"[[{name}]]" if array else f"[{name}]")
    for k, v in scalars:
        lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in subtables:
        _emit(v, path + [k], lines, array=False, inline=inline)
    for k, items in arrays:
        for item in items:
            _emit(item, path + [k], lines, array=True, inline=inline)
