"""Reading TOML data files (vehicles, track definitions) with errors that name the file, the key and its line.

:func:`read_toml` parses; :class:`TomlReader` gives typed, checked access to the parsed tables (unknown keys
refused with a suggestion, numbers range-checked), shared by the vehicle file and the track definition.
"""

from __future__ import annotations

import difflib
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def read_toml(path: str | Path, what: str) -> tuple[dict, str]:
    """Parse a TOML file; returns ``(data, text)``.

    Parameters
    ----------
    path
        The file.
    what
        What the file is, for messages ("vehicle file", "track definition").

    Raises
    ------
    InputError
        If the file cannot be read or is not valid TOML (with its line).
    """
    path = Path(path)
    from .outputs import read_input_text

    text = read_input_text(path, what)
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", path, line=getattr(exc, "lineno", None)) from None


class TomlReader:
    """Typed access to parsed TOML data with messages naming the file, the entry (and its line) and the rule.

    Parameters
    ----------
    path
        The file, for messages.
    text
        Its text, to find the line of an entry.
    """

    def __init__(self, path: Path, text: str):
        self.path = path
        self.text = text

    def error(self, message: str, key: str) -> InputError:
        """An :class:`InputError` for entry ``key`` (dotted, ``table[i].name`` for arrays of tables)."""
        return InputError(message, self.path, line=self._line(key), key=key)

    def _line(self, key: str) -> int | None:
        # The line of the n-th [[table]] header, or of "name =" inside the file, when it can be found.
        m = re.match(r"^([\w.]+)\[(\d+)\](?:\.(\w+))?", key)
        lines = self.text.splitlines()
        if m:
            table, idx, sub = m.group(1), int(m.group(2)), m.group(3)
            pat = re.compile(r"^\s*\[\[\s*" + re.escape(table) + r"\s*\]\]")
            hits = [i for i, ln in enumerate(lines) if pat.match(ln)]
            if idx < len(hits):
                start = hits[idx]
                if sub:
                    for j in range(start + 1, len(lines)):
                        if lines[j].lstrip().startswith("["):
                            break
                        if re.match(r"^\s*" + re.escape(sub) + r"\s*=", lines[j]):
                            return j + 1
                return start + 1
            return None
        header = re.compile(r"^\s*\[\s*" + re.escape(key) + r"\s*\]")
        for i, ln in enumerate(lines):
            if header.match(ln):
                return i + 1
        leaf = key.rsplit(".", 1)[-1]
        parent = key.rsplit(".", 1)[0] if "." in key else ""
        section = None if not parent else re.compile(r"^\s*\[\s*" + re.escape(parent) + r"\s*\]")
        inside = section is None
        for i, ln in enumerate(lines):
            if section is not None and section.match(ln):
                inside = True
                continue
            if inside and section is not None and re.match(r"^\s*\[", ln):
                inside = False
            if inside and re.match(r"^\s*" + re.escape(leaf) + r"\s*=", ln):
                return i + 1
        # An inline table (name = { ... }) or a dotted key: the line naming the leaf anywhere.
        for i, ln in enumerate(lines):
            if re.search(r"(^|[\s{,.])" + re.escape(leaf) + r"\s*=", ln):
                return i + 1
        return None

    def table(self, data: Any, key: str) -> dict:
        """``data`` if it is a table, else an error naming ``key``."""
        if not isinstance(data, dict):
            raise self.error(f"expected a table, got {data!r}", key)
        return data

    def check_keys(self, data: dict, allowed: set[str] | frozenset[str], key: str) -> None:
        """Refuse any key of ``data`` not in ``allowed``, suggesting the closest allowed one."""
        for k in data:
            if k not in allowed:
                close = difflib.get_close_matches(str(k), sorted(allowed), n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                where = f"{key}.{k}" if key else k
                raise self.error(f"unknown key '{k}' (allowed here: {', '.join(sorted(allowed))}){hint}", where)

    def number(self, data: dict, name: str, key: str, rule: str = "positive", default: Any = ...) -> float:
        """The number ``data[name]``; ``rule`` is ``positive``, ``nonneg``, ``nonneg_or_inf`` or ``any`` (finite)."""
        where = f"{key}.{name}" if key else name
        if name not in data:
            if default is ...:
                raise self.error("missing entry", where)
            return default
        v = data[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(f"expected a number, got {v!r}", where)
        v = float(v)
        if rule == "nonneg_or_inf":
            if np.isnan(v) or v < 0:
                raise self.error(f"must be >= 0, got {v!r}", where)
            return v
        if not np.isfinite(v):
            raise self.error(f"must be finite, got {v!r}", where)
        if rule == "positive" and v <= 0:
            raise self.error(f"must be > 0, got {v!r}", where)
        if rule == "nonneg" and v < 0:
            raise self.error(f"must be >= 0, got {v!r}", where)
        return v

    def choice(self, data: dict, name: str, key: str, options: tuple, default: Any = ...) -> Any:
        """``data[name]``, which must be one of ``options``."""
        where = f"{key}.{name}" if key else name
        if name not in data:
            if default is ...:
                raise self.error(f"missing entry (one of {', '.join(map(repr, options))})", where)
            return default
        v = data[name]
        if v not in options or isinstance(v, bool):
            raise self.error(f"must be one of {', '.join(map(repr, options))}, got {v!r}", where)
        return v

    def array_of_tables(self, data: dict, name: str) -> list[dict]:
        """``data[name]`` as a list of tables (``[[name]]`` blocks); empty if absent."""
        v = data.get(name, [])
        if not isinstance(v, list) or not all(isinstance(e, dict) for e in v):
            raise self.error("expected an array of tables ([[...]] blocks)", name)
        return v

    def name_and_description(self, data: dict, default_name: str) -> tuple[str, str]:
        """The file's top-level ``name`` (default ``default_name``) and ``description`` (default empty), strings."""
        name, description = data.get("name", default_name), data.get("description", "")
        for key, value in (("name", name), ("description", description)):
            if not isinstance(value, str):
                raise self.error(f"expected a string, got {value!r}", key)
        return name, description

    def typed_tables(self, items: list[dict], name: str, schema: dict[str, set[str]]):
        """Each table of ``items`` (the ``[[name]]`` blocks) as ``(key, kind, table)``: its ``type`` checked
        against ``schema``'s keys and its keys against ``schema[type]``; ``key`` is ``name[i]``."""
        for i, e in enumerate(items):
            key = f"{name}[{i}]"
            kind = self.choice(e, "type", key, tuple(schema))
            self.check_keys(e, schema[kind], key)
            yield key, kind, e
