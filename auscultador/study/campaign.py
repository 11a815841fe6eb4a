"""A campaign of recorded logs (TOML): its schema and validation, into a :class:`CampaignSpec`, and its cases.

``auscultador batch CAMPAIGN.toml --out DIR`` identifies each log as one Dask task, through the machinery of
the simulated studies (:mod:`~auscultador.study.execute`: cluster, markers, resume, summary); the worker's side
is :mod:`~auscultador.study.logs`. Schema (paths relative to the campaign file; SI units)::

    name = "april"                       # optional, default the file's stem
    description = "..."                  # optional
    vehicle = "my_vehicle.toml"          # optional: the nominal vehicle (identify --vehicle), default the thesis's

    [identify]                           # optional: IdentificationOptions fields shared by every log
    knot_spacing = 0.05

    [[log]]                              # one table per record
    name = "run-01"                      # the case id and its folder's name: DIR/cases/run-01/
    measurements = "logs/run01.csv"      # CSV, .mat or HDF5, as identify --measurements
    track = "design"                     # the folder holding trackInput.txt, as identify --track
    start = 0.5                          # G2's arc length at t = 0, m (identify --start)
    map = "logger.toml"                  # optional: the logger map (identify --map)
    resample = true                      # optional: true (the median step) or a rate in Hz (identify --resample)
    options = { max_iterations = 4 }     # optional: IdentificationOptions fields for this log (over [identify])

The whole file is checked before any log runs: names unique (also ignoring case) and usable as folder names,
every file present (the map and the vehicle also read by their loaders), ``start`` finite, every option a field
of :class:`~auscultador.identification.IdentificationOptions` of the right type and within the ranges
``auscultador identify`` accepts (:func:`auscultador.identification.record.option_problem`). Errors name the file,
the line and the key (``log[1].options.knot_spacing``).

A log's case carries a digest of its inputs (the files' bytes, its start and options): a case whose marker was
written for other inputs is run again.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..identification import IdentificationOptions
from ..io.tomlfile import TomlReader, read_toml
from ..io.track_files import TRACK_INPUT

#: Bumped when the same inputs would be identified differently; part of every log's input digest.
LOG_FORMAT = 1
_TOP_KEYS = {"name", "description", "vehicle", "identify", "log"}
_LOG_KEYS = {"name", "measurements", "track", "start", "map", "resample", "options"}
_LOG_REQUIRED = ("name", "measurements", "track", "start")
#: IdentificationOptions fields a campaign may set: σ is always computed (sigma.csv), the nominal runs' solver
#: options are not TOML data, the log lines are the worker's.
OPTION_KEYS = frozenset(f.name for f in dataclasses.fields(IdentificationOptions)) - {"verbose", "uncertainty",
                                                                                      "simulation"}
#: A log's name: a folder name on any file system (no separators, no leading dot or dash).
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign file.

    Attributes
    ----------
    path
        The campaign file.
    name, description
        Its name (default the file's stem) and description.
    vehicle
        The nominal vehicle file, or ``None`` (the thesis's).
    identify
        The ``[identify]`` table (options shared by every log), checked.
    logs
        One dict per ``[[log]]``: ``name``, ``measurements``, ``track``, ``map`` (resolved paths, ``map``
        possibly ``None``), ``start`` (m), ``resample`` (``False``, ``True`` or Hz) and ``options`` (the shared
        options with the log's own over them).
    """

    path: Path
    text: str
    name: str
    description: str
    vehicle: Path | None
    identify: dict
    logs: tuple[dict, ...]


def is_campaign(path: str | Path) -> bool:
    """Whether a batch file is a campaign of recorded logs (it has ``[[log]]`` tables) rather than a study.

    Raises
    ------
    InputError
        If the file cannot be read or is not valid TOML.
    """
    data, _ = read_toml(path, "batch file")
    return "log" in data


class _Reader(TomlReader):
    """The TOML reader, with the lines of a ``[[log]]`` block's keys and of its options (inline or
    ``[log.options]``)."""

    def _line(self, key: str) -> int | None:
        m = re.match(r"^log\[(\d+)\](?:\.(\w+))?(?:\.(\w+))?$", key)
        if not m:
            return super()._line(key)
        idx, sub, leaf = int(m.group(1)), m.group(2), m.group(3)
        lines = self.text.splitlines()
        heads = [i for i, ln in enumerate(lines) if re.match(r"^\s*\[\[\s*log\s*\]\]", ln)]
        if idx >= len(heads):
            return None
        start = heads[idx]
        end = next((i for i in range(start + 1, len(lines))
                    if re.match(r"^\s*\[", lines[i]) and not re.match(r"^\s*\[\s*log\s*\.", lines[i])), len(lines))
        block = range(start + 1, end)
        if sub is None:
            return start + 1
        if leaf is not None:
            for i in block:        # options = { leaf = ... } or leaf = ... below [log.options]
                if re.search(r"(^|[\s{,.])" + re.escape(leaf) + r"\s*=", lines[i]) and (
                        "{" in lines[i] or any(re.match(r"^\s*\[\s*log\s*\.\s*" + re.escape(sub) + r"\s*\]",
                                                        lines[j]) for j in range(start + 1, i))):
                    return i + 1
        for i in block:
            if re.match(r"^\s*" + re.escape(sub) + r"\s*=", lines[i]) or re.match(
                    r"^\s*\[\s*log\s*\.\s*" + re.escape(sub) + r"\s*\]", lines[i]):
                return i + 1
        return start + 1


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign file (every log, before any runs).

    Parameters
    ----------
    path
        The campaign TOML.

    Returns
    -------
    CampaignSpec

    Raises
    ------
    InputError
        For a malformed or impossible entry; the message names the file, the line and the key.
    """
    path = Path(path).resolve()
    data, text = read_toml(path, "campaign file")
    r = _Reader(path, text)
    r.check_keys(data, _TOP_KEYS, "")
    name, description = r.name_and_description(data, path.stem)
    vehicle = _vehicle(r, data, path.parent)
    shared = dict(r.table(data.get("identify", {}), "identify"))
    _check_options(r, shared, "identify", {})
    items = r.array_of_tables(data, "log")
    if not items:
        raise r.error("a campaign needs at least one [[log]] table (name, measurements, track, start)", "log")
    logs, seen = [], {}
    for i, item in enumerate(items):
        key = f"log[{i}]"
        r.check_keys(item, _LOG_KEYS, key)
        for k in _LOG_REQUIRED:
            if k not in item:
                raise r.error(f"missing entry '{k}' (a log needs {', '.join(_LOG_REQUIRED)})", key)
        log_name = _log_name(r, item, key, seen)
        seen[log_name.lower()] = i
        own = dict(r.table(item.get("options", {}), f"{key}.options"))
        logs.append({"name": log_name,
                     "measurements": _file(r, item, "measurements", key, path.parent, "measurement file"),
                     "map": _map(r, item, key, path.parent),
                     "track": _track(r, item, key, path.parent),
                     "start": r.number(item, "start", key, "any"),
                     "resample": _resample(r, item, key),
                     "options": _check_options(r, own, f"{key}.options", shared)})
    return CampaignSpec(path=path, text=text, name=name, description=description, vehicle=vehicle,
                        identify=shared, logs=tuple(logs))


def _vehicle(r: _Reader, data: dict, folder: Path) -> Path | None:
    from ..vehicle.parameters import load_vehicle

    if "vehicle" not in data:
        return None
    value = data["vehicle"]
    if not isinstance(value, str) or not value:
        raise r.error(f"expected a vehicle file's path, got {value!r}", "vehicle")
    p = (folder / value).expanduser().resolve()
    try:
        load_vehicle(p)
    except InputError as exc:
        raise r.error(f"the vehicle file is refused: {exc}", "vehicle") from None
    return p


def _log_name(r: _Reader, item: dict, key: str, seen: dict) -> str:
    value = item["name"]
    if not isinstance(value, str) or not _NAME.match(value):
        raise r.error(f"a log's name is its folder's name: 1 to 100 letters, digits, '.', '_' or '-', starting with "
                      f"a letter or digit, got {value!r}", f"{key}.name")
    if value.lower() in seen:
        raise r.error(f"the name {value!r} is also log[{seen[value.lower()]}]'s (names must differ, also ignoring "
                      "case: they are folder names)", f"{key}.name")
    return value


def _path(r: _Reader, item: dict, name: str, key: str, folder: Path) -> Path:
    value = item[name]
    if not isinstance(value, str) or not value:
        raise r.error(f"expected a path (relative to the campaign file), got {value!r}", f"{key}.{name}")
    return (folder / value).expanduser().resolve()


def _file(r: _Reader, item: dict, name: str, key: str, folder: Path, what: str) -> Path:
    p = _path(r, item, name, key, folder)
    if not p.is_file():
        raise r.error(f"{what} not found: {p}", f"{key}.{name}")
    return p


def _map(r: _Reader, item: dict, key: str, folder: Path) -> Path | None:
    from ..sensors.logmap import load_map

    if "map" not in item:
        return None
    p = _file(r, item, "map", key, folder, "logger map")
    try:
        load_map(p)
    except InputError as exc:
        raise r.error(f"the logger map is refused: {exc}", f"{key}.map") from None
    return p


def _track(r: _Reader, item: dict, key: str, folder: Path) -> Path:
    p = _path(r, item, "track", key, folder)
    if not p.is_dir():
        raise r.error(f"track folder not found: {p}", f"{key}.track")
    if not (p / TRACK_INPUT).is_file():
        raise r.error(f"the track folder has no {TRACK_INPUT} (the design geometry): {p}", f"{key}.track")
    return p


def _resample(r: _Reader, item: dict, key: str) -> bool | float:
    """``resample``: false (default), true (onto the median step) or a positive rate in Hz, as ``--resample``."""
    value = item.get("resample", False)
    if isinstance(value, bool):
        return value
    return r.number(item, "resample", key, "positive")


def _check_options(r: _Reader, table: dict, key: str, shared: dict) -> dict:
    """``shared`` with ``table`` over it, each of ``table``'s options known, typed and in range."""
    from ..identification.record import option_problem
    from .spec import _option_defaults, _option_value

    defaults = _option_defaults()
    for k, v in table.items():
        if k not in OPTION_KEYS:
            close = difflib.get_close_matches(str(k), sorted(OPTION_KEYS), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise r.error(f"unknown option '{k}' (IdentificationOptions fields: {', '.join(sorted(OPTION_KEYS))})"
                          f"{hint}", f"{key}.{k}")
        value, problem = _option_value(k, v, defaults[k])
        problem = problem or option_problem(k, value)
        if problem:
            raise r.error(problem, f"{key}.{k}")
    merged = {**shared, **table}
    try:
        options(merged)
    except (TypeError, ValueError) as exc:
        raise r.error(f"refused by IdentificationOptions: {exc}", key) from None
    return merged


def options(table: dict) -> IdentificationOptions:
    """The :class:`~auscultador.identification.IdentificationOptions` of a log's (checked) options, with σ."""
    from .spec import identification_options

    return dataclasses.replace(identification_options(table), uncertainty=True)


def _digest(paths: list[Path | None], extra: dict) -> str:
    h = hashlib.sha256(json.dumps({"format": LOG_FORMAT, **extra}, sort_keys=True, default=str).encode())
    for p in paths:
        h.update(b"\0" if p is None else p.read_bytes())
    return h.hexdigest()


def resolve_logs(spec: CampaignSpec) -> list[dict[str, Any]]:
    """Every log of the campaign as a case (plain data, JSON-serializable, travelling with its task).

    Each dict has ``kind`` (``"log"``), ``id`` (the log's name), ``index``, ``axes`` (empty: a campaign sweeps
    nothing), ``campaign``, ``measurements``, ``map``, ``track``, ``vehicle`` (paths as text, or ``None``),
    ``start``, ``resample``, ``identify`` (the options), ``inputs_sha256`` (the digest of all of them) and ``error``
    (``None``).
    """
    cases = []
    for i, log in enumerate(spec.logs):
        track_input = Path(log["track"]) / TRACK_INPUT
        digest = _digest([log["measurements"], log["map"], track_input, spec.vehicle],
                         {"start": log["start"], "resample": log["resample"], "options": log["options"]})
        cases.append({"kind": "log", "id": log["name"], "index": i, "axes": {}, "campaign": spec.name,
                      "campaign_file": str(spec.path), "measurements": str(log["measurements"]),
                      "map": None if log["map"] is None else str(log["map"]), "track": str(log["track"]),
                      "vehicle": None if spec.vehicle is None else str(spec.vehicle), "start": log["start"],
                      "resample": log["resample"], "identify": dict(log["options"]), "inputs_sha256": digest,
                      "error": None})
    return cases


@dataclass(frozen=True)
class Campaign:
    """A validated campaign of recorded logs (see the module's docstring for the file's schema)."""

    spec: CampaignSpec

    @classmethod
    def from_toml(cls, path: str | Path) -> Campaign:
        """Read and validate a campaign file.

        Raises
        ------
        InputError
            For a malformed entry (naming the file, the line and the key).
        """
        return cls(load_campaign(path))

    @property
    def default_out(self) -> Path:
        """The output folder used when none is given: ``<campaign file stem>.out`` next to the file."""
        return self.spec.path.with_name(self.spec.path.stem + ".out")

    def inputs(self) -> list[Path]:
        """Every file the campaign reads (for the outputs' checks: none may be overwritten)."""
        files = [self.spec.path] + ([self.spec.vehicle] if self.spec.vehicle else [])
        for log in self.spec.logs:
            files += [log["measurements"], Path(log["track"]) / TRACK_INPUT] + ([log["map"]] if log["map"] else [])
        return files

    def output_names(self) -> list[str]:
        """The files a run writes under its output folder, relative to it (for the outputs' checks)."""
        from .logs import ESTIMATE, SIGMA
        from .run import DONE, FAILED

        files = [ESTIMATE, SIGMA, ESTIMATE + ".json", SIGMA + ".json", "case.json", DONE, FAILED, "traceback.txt"]
        return [f"cases/{log['name']}/{f}" for log in self.spec.logs for f in files]

    def cases(self) -> list[dict]:
        """Every log as a case (see :func:`resolve_logs`)."""
        return resolve_logs(self.spec)

    def run(self, client=None, out: str | Path | None = None, scheduler: str | None = None,
            workers: int | None = None, progress: bool = False, retry_failed: bool = False):
        """Identify the logs not yet complete in ``out`` and return the summary as a pandas DataFrame.

        Parameters are those of :meth:`auscultador.study.Study.run`.

        Returns
        -------
        pandas.DataFrame
            One row per log: ``case`` (its name), ``status``, ``error``, ``wall_s``, ``cpu_s``, the fit figures.
        """
        from .execute import run_cases

        return run_cases(self.cases(), [], f"campaign '{self.spec.name}'",
                         out if out is not None else self.default_out, client=client, scheduler=scheduler,
                         workers=workers, progress=progress, retry_failed=retry_failed)
