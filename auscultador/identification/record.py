"""One recorded log identified to files, as ``auscultador identify`` does it: the ranges its options must keep
(:func:`option_problem`), the run-length check (:func:`check_advance`), the sidecars' provenance
(:func:`provenance`), the files written (:func:`write_estimate`) and, after the fit, the decision between them
and the partial file of a failed fit (:func:`write_outcome`, :class:`FitFailedError`).

Shared by the command (``cli/identify.py``) and the campaigns of recorded logs of ``auscultador batch``
(``study/logs.py``), so that a log identified in a campaign gets the same checks and the same ``est.csv``, byte
for byte, as the command gives it alone, and a failed fit fails the same way (its estimate only in
``<name>.partial.csv``). Imports the options' track classes, the fit's verdict (:mod:`.checks`) and nothing above
this layer.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import AuscultadorError, InputError

#: Shortest run (arc length the encoder covers, m) identification accepts.
MIN_ADVANCE = 0.5

#: The closed ranges (low, high, unit) of the options a user sets, by
#: :class:`~.options.IdentificationOptions` field: one table for ``identify``'s flags, a study's ``[identify]``
#: table and a campaign's options (twin front ends, one validation). ``None`` (an optional field unset) passes.
OPTION_RANGES: dict[str, tuple[float, float, str]] = {
    "knot_spacing": (0.01, 0.5, " m"),
    "max_iterations": (1, 100, ""),
    "prior_amplitude": (1e-6, 1e6, ""),
    "calibration_length": (0.0, 100.0, " m"),
    "prior_wavelength_max": (1.0, 1000.0, " m"),
    "vertical_wavelength_max": (1.0, 1000.0, " m"),
    "prior_wavelength_min": (0.02, 10.0, " m"),
    "nominal_wavelength_min": (0.0, 10.0, " m"),
    "nominal_short_wave_rms": (0.0, 1e-3, " m"),
}


def option_problem(name: str, value: Any, label: str | None = None) -> str | None:
    """Why ``value`` is refused for the :class:`~.options.IdentificationOptions` field ``name`` (``None``: it
    is accepted), as ``auscultador identify`` checks it: ``prior`` one of the track classes, the fields of
    :data:`OPTION_RANGES` within their range.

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
    label = label or name
    if name == "prior":
        from .prior import CLASSES

        return None if value in CLASSES else f"{label} must be one of {', '.join(CLASSES)}, got {value!r}"
    if name in OPTION_RANGES and value is not None:
        lo, hi, unit = OPTION_RANGES[name]
        ok = (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
              and lo <= value <= hi)
        return None if ok else f"{label} must be within {lo:g} .. {hi:g}{unit}, got {value!r}"
    return None


def check_advance(measurements, path: str | Path | None, calibration_length: float | None = None) -> float:
    """The arc length the record's encoder covers, m; refused below :data:`MIN_ADVANCE`, and shorter than an
    explicit ``calibration_length``.

    Parameters
    ----------
    measurements
        The :class:`~.measurements.Measurements` read.
    path
        The record's file, for messages.
    calibration_length
        The calibration length the user set (``None``: the default, which may cover a short run whole:
        measured to work down to 0.49 m, issue 11).

    Raises
    ------
    InputError
        Naming ``path`` and the encoder column.
    """
    advance = float(np.ptp(measurements.channels["encoder"]))
    if not np.isfinite(advance):
        raise InputError("the encoder column is not finite", path, key="encoder")
    if advance < MIN_ADVANCE:
        # Measured: runs covering <= 0.39 m failed inside the estimator, >= 0.49 m worked (issue 11 notes).
        raise InputError(f"the encoder column advances only {advance:.3g} m: identification needs a run over at "
                         f"least {MIN_ADVANCE} m of track (is the encoder in m? did the vehicle move?)",
                         path, key="encoder")
    if calibration_length is not None and calibration_length > advance:
        raise InputError(f"--calibration-length {calibration_length:g} m is longer than the run (the encoder "
                         f"advances {advance:.3g} m): nothing would be left to survey", path, key="encoder")
    return advance


def provenance(measurements, measurements_path, map_path, track: Path, vehicle_source, options, start: float,
               resample: Any = False, skip_checks: Iterable[str] = ()) -> dict:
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
    skip_checks
        The pre-checks passed over (``--skip-checks``).
    """
    from ..io.track_files import TRACK_INPUT

    return {"inputs": {"measurements": measurements_path, "map": map_path, "design": Path(track) / TRACK_INPUT,
                       "vehicle": vehicle_source},
            "options": {**asdict(options), "start": start, "resample": resample,
                        "skip_checks": sorted(skip_checks), "measurements_source": measurements.source}}


def write_estimate(result, out: str | Path, uncertainty: str | Path | None, provenance: dict | None) -> None:
    """``est.csv`` (and ``sigma.csv`` when ``uncertainty`` is a path), each with its sidecar, atomically."""
    result.to_csv(out, provenance=provenance)
    if uncertainty is not None:
        result.sigma_to_csv(uncertainty, provenance=provenance)


class FitFailedError(AuscultadorError):
    """A fit that failed (no convergence, or no iteration completed): its estimate is only in ``partial``.

    Parameters
    ----------
    message
        Why, naming the file not written and the partial file.
    partial
        The partial file written.
    """

    def __init__(self, message: str, partial: Path):
        super().__init__(message)
        self.partial = partial


def partial_path(out: str | Path) -> Path:
    """Where a failed fit's estimate goes: ``<name>.partial.csv`` next to ``out`` (``est.csv`` ->
    ``est.partial.csv``, the rule of ``simulate``'s partial file)."""
    out = Path(out)
    stem = out.name[:-4] if out.name.lower().endswith(".csv") else out.name
    return out.with_name(f"{stem}.partial.csv")


def write_outcome(result, out: str | Path, uncertainty: str | Path | None, provenance: dict | None) -> list[str]:
    """The fit's verdict (:func:`~.checks.fit_verdict`) recorded in ``result.stats`` (``fit_warnings``, and
    ``failure`` when it failed), then its files: :func:`write_estimate` for a fit that converged, else only the
    estimate to :func:`partial_path` (``out`` and ``uncertainty`` not written).

    Returns
    -------
    list of str
        The bad-fit warnings the estimator has not logged itself (for the caller to print).

    Raises
    ------
    FitFailedError
        If the fit failed, after writing the partial file.
    """
    from .checks import fit_verdict

    logged = set(result.stats.get("fit_warnings") or [])
    failure, warnings = fit_verdict(result.stats)
    result.stats["fit_warnings"] = warnings
    if failure:
        result.stats["failure"] = failure
        partial = partial_path(out)
        result.to_csv(partial, provenance=provenance)
        raise FitFailedError(f"{failure}; {out} was not written, the last estimate is in {partial}", partial)
    write_estimate(result, out, uncertainty, provenance)
    return [w for w in warnings if w not in logged]
