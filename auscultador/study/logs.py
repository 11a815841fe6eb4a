"""One recorded log of a campaign, identified where it is scheduled (a Dask worker): its files and figures.

:func:`identify_log` does what ``auscultador identify --measurements M [--map MAP] [--resample [HZ]] --track T
--start S [--vehicle V] --out est.csv --uncertainty sigma.csv`` does with the log's options, through the same calls
(:mod:`auscultador.identification.record`: the run-length check, the provenance, the files), so its
``est.csv`` is the command's byte for byte. It writes under ``DIR/cases/<name>/``: ``est.csv`` and
``sigma.csv`` with their JSON sidecars; :func:`auscultador.study.run.run_case` adds ``case.json`` and the marker.

:func:`fit_figures` are the summary's columns of a log: the fit of each sensor channel (whitened residual RMS,
1 = the noise model; the robust loss's down-weighted samples and the missing ones, when the estimator reports
them), its warnings, the estimated biases and sensor parameters with their σ, and the estimator's scalar
statistics (``identify_converged``, ``identify_time_per_metre``, ...).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

#: The estimate and its σ, in a log's folder.
ESTIMATE = "est.csv"
SIGMA = "sigma.csv"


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
        If the record cannot be read or is too short (the case fails, the others go on).
    """
    from ..identification import Measurements, identify
    from ..identification.record import check_advance, provenance, write_estimate
    from ..vehicle.parameters import load_vehicle
    from .campaign import options

    measurements = Path(case["measurements"])
    map_path = None if case["map"] is None else Path(case["map"])
    track = Path(case["track"])
    vehicle = load_vehicle(case["vehicle"])
    opts = options(case["identify"])
    resample = case.get("resample", False)
    meas = Measurements.from_file(measurements, map=map_path, resample=resample)
    check_advance(meas, measurements)
    t0 = time.perf_counter()
    result = identify(meas, track, case["start"], vehicle=vehicle, options=opts)
    figures["identify_s"] = time.perf_counter() - t0
    sidecar = provenance(meas, measurements, map_path, track, vehicle.source, opts, case["start"], resample)
    write_estimate(result, folder / ESTIMATE, folder / SIGMA, sidecar)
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
