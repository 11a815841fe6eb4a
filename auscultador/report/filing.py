"""What makes a survey report one that can be filed: its provenance and its verdicts, as one JSON-ready summary.

:func:`survey_summary` gathers the inputs (each file with its SHA-256), the track, the vehicle, the start mark,
the options, the package version and the date, the fit quality per sensor channel with a warning for each bad
fit, the estimated sensor parameters with their σ, and the exceedances counted by level, each with the
probability (from the posterior σ) that the track truly exceeds its limit there. The report writes it as
``summary.json`` and shows the same figures on ``index.html`` and ``survey.html``; this module owns the content,
not the pages.
"""

from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

#: Whitened residual RMS (1 = the noise model) above which a channel's fit is called bad.
BAD_FIT_RMS = 2.0
#: Channels whose fit is reported, in this order.
FIT_CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer")
#: Exceedance levels, mildest first.
LEVELS = ("alert", "intervention")


def fit_quality(stats: dict, residuals: dict | None = None) -> dict[str, dict]:
    """Fit per channel: ``{channel: {"rms": whitened residual RMS, ...}}``.

    Reads the identification's ``stats["fit"]`` (RMS, noise σ, down-weighted and missing samples); without it,
    the residuals of the final estimate when the report computed them
    (:func:`~auscultador.report.residuals.sensor_residuals`), else the last Gauss-Newton iteration's weighted
    residual RMS (taken before that iteration's step: an upper figure).
    """
    fit = stats.get("fit")
    if isinstance(fit, dict) and fit:
        return {c: dict(v) if isinstance(v, dict) else {"rms": float(v)} for c, v in fit.items()}
    if residuals is not None:
        out = {}
        for c, r in residuals["residuals"].items():
            r = np.asarray(r, dtype=float)
            sd = residuals["sigma"].get(c)
            ok = np.isfinite(r)
            rms = float(np.sqrt(np.mean((r[ok] / sd) ** 2))) if sd and ok.any() else None
            out[c] = {"rms": rms, "noise_sigma": sd, "missing": int((~ok).sum())}
        return out
    its = stats.get("iterations") or []
    last = its[-1].get("residual_rms") if its and isinstance(its[-1], dict) else None
    return {c: {"rms": float(v)} for c, v in (last or {}).items()}


def fit_warnings(stats: dict, fit: dict[str, dict]) -> list[str]:
    """The warnings of a bad fit: the identification's own (``stats["fit_warnings"]``), else one per channel whose
    whitened residual RMS exceeds :data:`BAD_FIT_RMS`; and a run that did not converge or stopped early."""
    out = [str(w) for w in stats.get("fit_warnings") or []]
    if "fit_warnings" not in stats:
        for c, v in fit.items():
            rms = v.get("rms")
            if rms is not None and math.isfinite(rms) and rms > BAD_FIT_RMS:
                out.append(f"{c}: weighted residual RMS {rms:.3g} (1 = the noise level, above {BAD_FIT_RMS:g}): "
                           "the model does not explain this channel (wrong track, start, map or vehicle?)")
    if stats.get("converged") is False:
        out.append("Gauss-Newton did not converge")
    if stats.get("stopped"):
        out.append(f"stopped early: {stats['stopped']}")
    return out


def sensor_parameters(estimate) -> dict[str, dict]:
    """Estimated sensor parameters ``{name: {"value", "sigma", "unit"}}``: ``stats["sensor_parameters"]`` and the
    constant biases (``bias_<channel>``, SI units, σ from ``stats["bias_sigma"]``)."""
    stats = getattr(estimate, "stats", {}) or {}
    out = {k: dict(v) for k, v in (stats.get("sensor_parameters") or {}).items()}
    biases = getattr(estimate, "biases", None) or stats.get("biases") or {}
    sd = stats.get("bias_sigma") or {}
    units = {"imu_ax": "m/s^2", "imu_ay": "m/s^2", "imu_az": "m/s^2", "imu_wx": "rad/s", "imu_wy": "rad/s",
             "imu_wz": "rad/s", "inclinometer": "rad", "lvdt": "m"}
    for c, v in biases.items():
        out.setdefault(f"bias_{c}", {"value": float(v), "sigma": None if c not in sd else float(sd[c]),
                                     "unit": units.get(c, "SI")})
    return out


def exceedance_probability(peak: float, limit: float, sigma: float | None) -> float | None:
    """Probability that the true value at a peak lies beyond ±``limit``, the estimate there being Gaussian with
    mean ``peak`` and standard deviation ``sigma`` (``None`` without σ)."""
    if sigma is None or not math.isfinite(sigma) or sigma <= 0:
        return None
    a = abs(peak)
    return float(0.5 * math.erfc((limit - a) / (sigma * math.sqrt(2))) + 0.5 * math.erfc((limit + a)
                                                                                          / (sigma * math.sqrt(2))))


def annotate_exceedances(over: list[dict], s: np.ndarray, sigma_of: dict[str, np.ndarray | None]) -> list[dict]:
    """Each exceedance with ``sigma`` at its peak (m, the σ of the signal the limit applies to) and
    ``probability`` that it truly exceeds its limit (:func:`exceedance_probability`)."""
    out = []
    for r in over:
        sig = sigma_of.get(r["irregularity"])
        sd = None if sig is None else float(np.interp(r["peak_position"], s, sig))
        out.append({**r, "sigma": sd, "probability": exceedance_probability(r["peak"], r["limit"], sd)})
    return out


def count_exceedances(over: list[dict]) -> dict[str, dict[str, int]]:
    """``{level: {irregularity: count, "total": count}}`` for every level."""
    out = {}
    for level in LEVELS:
        mine = [r for r in over if r["level"] == level]
        counts = {}
        for r in mine:
            counts[r["irregularity"]] = counts.get(r["irregularity"], 0) + 1
        out[level] = {**counts, "total": len(mine)}
    return out


def input_files(inputs: dict) -> dict[str, dict]:
    """``{role: {"path", "sha256"}}`` from paths (hashed now) or sidecar entries (kept as recorded)."""
    from ..io.sidecar import input_entry

    out = {}
    for role, v in inputs.items():
        if v is None:
            continue
        out[role] = dict(v) if isinstance(v, dict) else input_entry(v)
    return out


def survey_summary(estimate, *, inputs: dict, options: dict | None = None, vehicle=None, start: float | None = None,
                   limits=None, exceedances: list[dict] | None = None, bands: dict | None = None,
                   index_band: tuple[float, float] | None = None, notes: list[str] | None = None,
                   estimate_written: str | None = None, residuals: dict | None = None) -> dict:
    """The filing summary of a report (JSON-ready).

    Parameters
    ----------
    estimate
        :class:`~auscultador.identification.IdentificationResult`.
    inputs
        ``{role: path or {"path", "sha256"}}``: measurements, map, design, vehicle, estimate, uncertainty, truth,
        limits (missing roles left out).
    options
        The identification's options as recorded.
    vehicle
        :class:`~auscultador.vehicle.VehicleParameters` (its name and file).
    start
        G2's arc length at the record's start, m.
    limits
        :class:`~auscultador.report.SurveyLimits`.
    exceedances
        Rows of :func:`annotate_exceedances`.
    bands
        Trustworthy bands by irregularity (:func:`~auscultador.observability.trustworthy_band`).
    index_band
        The wavelength band (m) of the band-passed indices.
    notes
        Remarks of the report (missing figures, changed inputs).
    estimate_written
        When the estimate was written (UTC, ISO 8601), from its sidecar.
    residuals
        :func:`~auscultador.report.residuals.sensor_residuals` of the estimate: the fit per channel when the
        identification's statistics do not give it.

    Returns
    -------
    dict
    """
    from .. import __version__
    from ..io.sidecar import _plain

    stats = getattr(estimate, "stats", {}) or {}
    files = input_files(inputs)
    design = files.get("design", {}).get("path")
    fit = fit_quality(stats, residuals)
    over = exceedances or []
    s = estimate.s
    summary = {
        "package": "auscultador", "version": __version__,
        "report_written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "estimate_written_utc": estimate_written,
        "track": None if design is None else Path(design).parent.name,
        "track_folder": None if design is None else str(Path(design).parent),
        "vehicle": None if vehicle is None else {"name": vehicle.name,
                                                 "file": None if vehicle.source is None else str(vehicle.source)},
        "start": start,
        "survey": {"s_first": float(s[0]), "s_last": float(s[-1]), "length": float(s[-1] - s[0]),
                   "points": int(len(s)), "cruise_speed": stats.get("cruise_speed")},
        "inputs": files,
        "options": options or {},
        "converged": stats.get("converged"), "stopped": stats.get("stopped"),
        "iterations": len(stats.get("iterations") or []),
        "fit": fit, "fit_warnings": fit_warnings(stats, fit),
        "sensor_parameters": sensor_parameters(estimate),
        "exceedance_counts": count_exceedances(over),
        "exceedances": over,
        "indices_band": None if index_band is None else {
            "alignment": list(index_band), "vertical": list(index_band), "cross_level": "unfiltered",
            "gauge": "unfiltered"},
        "limits": None if limits is None else {"scale": limits.scale, "file": None if limits.source is None
                                               else str(limits.source), "values": limits.limits},
        "trustworthy_bands": {k: b.describe() for k, b in (bands or {}).items()},
        "notes": list(notes or []),
    }
    return _plain(summary)
