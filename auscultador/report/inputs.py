"""What ``report`` reads, checked before it draws anything: the estimate's grid and kind, its sidecar's fields,
and the limits file against the grid.

This module owns the report's input checks. The band-pass and the section indices assume a uniform, increasing
arc-length grid of at least a few rows; a σ table (``identify --uncertainty``) has the estimate's header but is
not an estimate; a sidecar edited by hand (or written by another version) may carry fields of the wrong type,
which are ignored with a warning naming the key rather than failing deep inside a figure.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from ..errors import InputError

log = logging.getLogger(__name__)

#: Fewest rows of an estimate the report accepts (its band-pass and indices need a few wavelengths of data).
MIN_ROWS = 8
#: Relative tolerance of a uniform grid step.
GRID_RTOL = 1e-3
#: What a σ table's sidecar calls it (``IdentificationResult.sigma_to_csv``).
SIGMA_KIND = "posterior standard deviation"


def check_grid(s: np.ndarray, path: str | Path | None = None) -> float:
    """Refuse an estimate grid the report cannot band-pass: fewer than :data:`MIN_ROWS` rows, not finite, not
    increasing, or not uniform; returns the step (m).

    Raises
    ------
    InputError
        Naming the file and the CSV line (the header is line 1).
    """
    s = np.asarray(s, dtype=float)
    if len(s) < MIN_ROWS:
        raise InputError(f"the estimate has {len(s)} row{'s' if len(s) != 1 else ''}: the report needs at least "
                         f"{MIN_ROWS} on a uniform grid", path)
    bad = np.flatnonzero(~np.isfinite(s))
    if bad.size:
        raise InputError("s is not finite", path, line=int(bad[0]) + 2, key="s")
    ds = np.diff(s)
    back = np.flatnonzero(ds <= 0)
    if back.size:
        i = int(back[0]) + 1
        what = "repeats" if ds[i - 1] == 0 else "goes back"
        raise InputError(f"s {what} ({s[i]:.6g} after {s[i - 1]:.6g}): an estimate's grid must increase (a "
                         "shuffled, reversed or concatenated file?)", path, line=i + 2, key="s")
    step = float(np.median(ds))
    off = np.flatnonzero(np.abs(ds - step) > GRID_RTOL * step)
    if off.size:
        i = int(off[0]) + 1
        kind = "a gap" if ds[i - 1] > step else "an irregular step"
        raise InputError(f"the grid is not uniform: the step is {step:.6g} m, but {ds[i - 1]:.6g} m from the "
                         f"previous row ({kind}); the band-pass needs a uniform grid", path, line=i + 2, key="s")
    return step


def check_kind(meta: dict | None, path: str | Path | None = None) -> None:
    """Refuse a σ table (or another kind of table) given as an estimate, from its sidecar's ``kind``, or
    without a sidecar from its header (a σ table's band-passed columns, ``alignment_0.3_2.5m`` ...)."""
    if path is not None and Path(path).is_file():
        import re

        with open(path, encoding="utf-8", errors="replace") as fh:
            header = fh.readline()
        if any(re.fullmatch(r"[a-z_]+_\d[\d.]*_\d[\d.]*m", c.strip()) for c in re.split(r"[,;\t]", header)):
            raise InputError("is a table of posterior standard deviations (its band-passed sigma columns), not an "
                             "estimate: give the --out of identify", path)
    if not meta:
        return
    kind = meta.get("kind")
    if isinstance(kind, str) and SIGMA_KIND in kind:
        raise InputError("is a table of posterior standard deviations (identify --uncertainty), not an estimate: "
                         "give the --out of identify", path)
    if isinstance(kind, str) and kind != "identification estimate":
        raise InputError(f"is a {kind}, not an identification estimate (its sidecar says so)", path)


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def sidecar_fields(meta: dict | None, path: str | Path | None = None) -> dict:
    """The sidecar's fields the report uses, each of the right type and range; a wrong one is ignored with a
    warning naming the key.

    Returns
    -------
    dict
        ``stats`` (dict: ``cruise_speed`` only if a positive number), ``biases`` ({channel: float}),
        ``inputs`` ({role: {"path": str, "sha256": str}}), ``start`` (float or None), ``resample`` (bool or a
        positive rate).
    """
    meta = meta if isinstance(meta, dict) else {}
    where = f"{path}.json" if path is not None else "the sidecar"

    def ignored(key: str, why: str) -> None:
        log.warning("%s: '%s' %s; ignored", where, key, why)

    out: dict = {"stats": {}, "biases": {}, "inputs": {}, "start": None, "resample": False}
    stats = meta.get("stats", {})
    if not isinstance(stats, dict):
        ignored("stats", "is not a table")
        stats = {}
    out["stats"] = dict(stats)
    if "cruise_speed" in stats and not (_number(stats["cruise_speed"]) and 0 < stats["cruise_speed"] < 100):
        ignored("stats.cruise_speed", f"must be a speed in m/s, got {stats['cruise_speed']!r}")
        out["stats"].pop("cruise_speed")
    biases = meta.get("biases", {})
    if not isinstance(biases, dict):
        ignored("biases", "is not a table")
        biases = {}
    for k, v in biases.items():
        if _number(v):
            out["biases"][str(k)] = float(v)
        else:
            ignored(f"biases.{k}", f"is not a number ({v!r})")
    inputs = meta.get("inputs", {})
    if not isinstance(inputs, dict):
        ignored("inputs", "is not a table")
        inputs = {}
    for role, entry in inputs.items():
        if isinstance(entry, dict) and isinstance(entry.get("path"), str) and entry["path"]:
            out["inputs"][role] = entry
        else:
            ignored(f"inputs.{role}", "has no file path")
    options = meta.get("options", {})
    if not isinstance(options, dict):
        ignored("options", "is not a table")
        options = {}
    start = options.get("start")
    if start is not None:
        if _number(start):
            out["start"] = float(start)
        else:
            ignored("options.start", f"must be an arc length in m, got {start!r}")
    resample = options.get("resample", False)
    if isinstance(resample, bool) or (_number(resample) and resample > 0):
        out["resample"] = resample
    else:
        ignored("options.resample", f"must be true, false or a rate in Hz, got {resample!r}")
    return out


def check_limits_for_grid(limits, s: np.ndarray, step: float, path: str | Path | None = None) -> None:
    """Refuse a limits file whose band or sections the estimate cannot represent: a band's shortest wavelength
    below two grid steps (Nyquist), its longest beyond the surveyed length."""
    lo, hi = limits.wavelength_band
    length = float(s[-1] - s[0])
    where = limits.source if limits.source is not None else path
    if lo < 2 * step:
        raise InputError(f"band starts at {lo:g} m, below the {2 * step:.3g} m the estimate's {step:.3g} m grid "
                         "resolves", where, key="band")
    if lo >= length:
        raise InputError(f"band starts at {lo:g} m, beyond the {length:.3g} m the estimate covers", where,
                         key="band")
    if hi > 10 * length:
        log.warning("%s: band's longest wavelength %g m is more than ten times the %.3g m the estimate covers; "
                    "the band-pass keeps waves up to the record's length only", where, hi, length)
