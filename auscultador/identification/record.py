"""One recorded log identified to files, as ``auscultador identify`` does it: the ranges its options must keep
(:func:`option_problem`), the run-length check (:func:`check_advance`), the sidecars' provenance
(:func:`provenance`) and the files written (:func:`write_estimate`).

Shared by the command (``cli/identify.py``) and the campaigns of recorded logs of ``auscultador batch``
(``study/logs.py``), so that a log identified in a campaign gets the same checks and the same ``est.csv``, byte
for byte, as the command gives it alone. Imports the options' track classes and nothing above this layer.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

#: Shortest run (arc length the encoder covers, m) identification accepts.
MIN_ADVANCE = 0.5

#: The closed ranges of the options ``identify`` accepts: field -> (low, high, unit).
OPTION_RANGES: dict[str, tuple[float, float, str]] = {
    "knot_spacing": (0.01, 0.5, "m"),
    "calibration_length": (0.0, 100.0, "m"),
}


def option_problem(name: str, value: Any, label: str | None = None) -> str | None:
    """Why ``value`` is refused for the :class:`~.options.IdentificationOptions` field ``name`` (``None``: it
    is accepted), as ``auscultador identify`` checks it.

    Parameters
    ----------
    name
        The field.
    value
        Its value (already of the field's type).
    label
        How the message names the option (default ``name``; the command line's ``--knot-spacing``).

    Returns
    -------
    str or None
        The message, e.g. ``"--knot-spacing must be within 0.01 .. 0.5 m, got 0.001"``.
    """
    from .prior import CLASSES

    label = label or name
    if name in OPTION_RANGES:
        lo, hi, unit = OPTION_RANGES[name]
        ok = isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi
        return None if ok else f"{label} must be within {lo:g} .. {hi:g} {unit}, got {value}"
    if name == "max_iterations":
        return None if value >= 1 else f"{label} must be at least 1, got {value}"
    if name == "prior":
        return None if value in CLASSES else f"{label} must be one of {', '.join(CLASSES)}, got {value!r}"
    if name == "prior_amplitude":
        ok = value is None or (value > 0 and math.isfinite(value))
        return None if ok else f"{label} must be positive, got {value}"
    return None


def check_advance(measurements, path: str | Path | None) -> float:
    """The arc length the record's encoder covers, m; refused below :data:`MIN_ADVANCE`.

    Raises
    ------
    InputError
        Naming ``path`` and the encoder column.
    """
    advance = float(np.ptp(measurements.channels["encoder"]))
    if advance < MIN_ADVANCE:
        # Measured: runs covering <= 0.39 m failed inside the estimator, >= 0.49 m worked (issue 11 notes).
        raise InputError(f"the encoder column advances only {advance:.3g} m: identification needs a run over at "
                         f"least {MIN_ADVANCE} m of track (is the encoder in m? did the vehicle move?)",
                         path, key="encoder")
    return advance


def provenance(measurements, measurements_path, map_path, track: Path, vehicle_source, options, start: float,
               resample: Any = False) -> dict:
    """The sidecars' ``inputs`` and ``options`` of an estimate (see :func:`auscultador.io.sidecar.write_sidecar`).

    Parameters
    ----------
    measurements
        The :class:`~.measurements.Measurements` read (its ``source`` is recorded).
    measurements_path, map_path
        The record and its logger map (or ``None``).
    track
        The folder of the design geometry.
    vehicle_source
        The nominal vehicle's file.
    options
        The :class:`~.options.IdentificationOptions` used.
    start
        G2's arc length at t = 0, m.
    resample
        As ``--resample``.
    """
    from ..io.track_files import TRACK_INPUT

    return {"inputs": {"measurements": measurements_path, "map": map_path, "design": Path(track) / TRACK_INPUT,
                       "vehicle": vehicle_source},
            "options": {**asdict(options), "start": start, "resample": resample,
                        "measurements_source": measurements.source}}


def write_estimate(result, out: str | Path, uncertainty: str | Path | None, provenance: dict | None) -> None:
    """``est.csv`` (and ``sigma.csv`` when ``uncertainty`` is a path), each with its sidecar, atomically."""
    result.to_csv(out, provenance=provenance)
    if uncertainty is not None:
        result.sigma_to_csv(uncertainty, provenance=provenance)
