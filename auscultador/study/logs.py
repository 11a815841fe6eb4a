"""One recorded log of a campaign, identified where it is scheduled (a Dask worker): its files and figures.

:func:`identify_log` does what ``auscultador identify --measurements M [--map MAP] [--resample [HZ]] --track T
--start S [--vehicle V] --out est.csv --uncertainty sigma.csv`` does with the log's options, through the same calls
(:mod:`auscultador.identification.record`: the run-length check, the provenance, the files or the failed fit's
partial file) and with the same pre-checks of the record (:func:`auscultador.identification.checks.precheck`), so
its ``est.csv`` is the command's byte for byte and a log the command refuses (exit 2) or whose fit fails (exit 3)
fails the same way. It writes under ``DIR/cases/<name>/``: ``est.csv`` and ``sigma.csv`` with their JSON
sidecars, or for a failed fit only ``est.partial.csv`` and its sidecar (the log failed, its error the reason);
:func:`auscultador.study.run.run_case` adds ``case.json`` and the marker.

:func:`fit_figures` are the summary's columns of a log: the fit of each sensor channel (whitened residual RMS,
1 = the noise model; the robust loss's down-weighted samples and the missing ones, when the estimator reports
them), its warnings, the sections not estimated (``invalid_sections``: a nominal run failed there, valid = 0 in
``est.csv``; ``identify_valid_fraction`` the share of rows estimated), the estimated biases and sensor parameters
with their σ, and the estimator's scalar statistics (``identify_converged``, ``identify_time_per_metre``, ...).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

#: The estimate and its σ, in a log's folder.
ESTIMATE = "est.csv"
SIGMA = "sigma.csv"
#: A failed fit's estimate (``identify``'s partial file of ``est.csv``).
PARTIAL = "est.partial.csv"


def log_record(case: dict) -> dict:
    """What a log's ``case.json`` holds: its inputs (paths, start, options) and their digest."""
    keys = ("id", "index", "campaign", "campaign_file", "measurements", "map", "track", "vehicle", "start",
            "resample", "identify", "inputs_sha256")
    return {k: case.get(k) for k in keys}


def identify_log(case: dict, folder: Path, figures: dict) -> None:
    """Identify one log (a case of :func:`~auscultador.study.campaign.resolve_logs`) into ``folder``.

    Parameters
    ----------
    case
        The log's case.
    folder
        Its folder, ``DIR/cases/<name>/``.
    figures
        Updated with the log's figures (:func:`fit_figures`) and ``identify_s``.

    Raises
    ------
    InputError
        If the record cannot be read, is too short or fails a pre-check (the case fails, the others go on).
    FitFailedError
        If the fit failed: only ``est.partial.csv`` (and its sidecar) is written, ``figures`` has the fit's.
    """
    from ..identification import Measurements, identify
    from ..identification.checks import precheck
    from ..identification.record import check_advance, provenance, write_outcome
    from ..io.sidecar import sidecar_path
    from ..io.track_files import TRACK_INPUT, read_track_input
    from ..vehicle.parameters import load_vehicle
    from .campaign import options

    measurements = Path(case["measurements"])
    map_path = None if case["map"] is None else Path(case["map"])
    track = Path(case["track"])
    vehicle = load_vehicle(case["vehicle"])
    opts = options(case["identify"])
    resample = case.get("resample", False)
    # a log run again (its inputs changed, or --retry-failed) keeps no file of its previous run
    for name in (ESTIMATE, SIGMA, PARTIAL):
        for path in (folder / name, sidecar_path(folder / name)):
            path.unlink(missing_ok=True)
    meas = Measurements.from_file(measurements, map=map_path, resample=resample)
    # as identify: only a calibration length the user set is checked against the run's length
    check_advance(meas, measurements, (case["identify"] or {}).get("calibration_length"))
    precheck(meas, read_track_input(track / TRACK_INPUT), case["start"], vehicle, path=measurements)
    t0 = time.perf_counter()
    result = identify(meas, track, case["start"], vehicle=vehicle, options=opts)
    figures["identify_s"] = time.perf_counter() - t0
    sidecar = provenance(meas, measurements, map_path, track, vehicle.source, opts, case["start"], resample)
    try:
        write_outcome(result, folder / ESTIMATE, folder / SIGMA, sidecar)
    finally:
        figures.update(fit_figures(result))


def _scalar(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, float, np.integer, np.floating)):
        return v.item() if hasattr(v, "item") else v
    return None


def fit_figures(result) -> dict:
    """The summary's figures of an estimate (see the module's docstring), from its ``stats`` and biases.

    The fit per channel is ``stats["fit"]`` where the estimator gives it, else the last Gauss–Newton iteration's
    weighted residual RMS (the same figure); keys the estimator does not give are absent.
    """
    st = result.stats
    out: dict = {"rows": len(result.s), "s_first": float(result.s[0]), "s_last": float(result.s[-1])}
    for k, v in st.items():
        if k != "wall_time" and _scalar(v) is not None:
            out[f"identify_{k}"] = _scalar(v)
    out["identify_iterations"] = len(st.get("iterations", []))
    out["identify_stopped"] = str(st.get("stopped") or "")
    fit = st.get("fit")
    if isinstance(fit, dict) and fit:
        for ch, d in fit.items():
            for name in ("rms", "noise_sigma", "downweighted", "missing"):
                if isinstance(d, dict) and _scalar(d.get(name)) is not None:
                    out[f"fit_{name}_{ch}"] = _scalar(d[name])
    elif st.get("iterations"):
        for ch, v in st["iterations"][-1].get("residual_rms", {}).items():
            out[f"fit_rms_{ch}"] = float(v)
    out["fit_warnings"] = " | ".join(str(w) for w in st.get("fit_warnings", []))
    # the sections a nominal run could not be integrated on (valid = 0 in est.csv)
    out["invalid_sections"] = "; ".join(f"{d['s_from']:.3f} .. {d['s_to']:.3f} m"
                                        for d in st.get("invalid_sections") or [] if isinstance(d, dict))
    sigma = st.get("bias_sigma", {})
    for ch, v in (result.biases or {}).items():
        out[f"bias_{ch}"] = float(v)
        if ch in sigma:
            out[f"bias_sigma_{ch}"] = float(sigma[ch])
    for name, d in (st.get("sensor_parameters") or {}).items():
        if isinstance(d, dict):
            out[name] = _scalar(d.get("value"))
            out[f"{name}_sigma"] = _scalar(d.get("sigma"))
    return out
