"""One case of a study, run where it is scheduled (a Dask worker, or this process): its steps and its files.

``run_case(case, out)`` writes under ``out/cases/<id>/``: ``case.json`` (the resolved inputs and seeds),
``vehicle.toml`` (the vehicle as run), ``identify_vehicle.toml``, ``track.toml`` and ``track/`` (a definition
built), ``run.csv`` (simulate, with the sensor columns after ``sensors``; ``run.partial.csv`` the rows of a run
that failed), ``est.csv`` (identify),
``compare.json`` (compare), and last the completion marker ``done.json`` (the case's summary row) or
``failed.json`` (the row with its error). Every file is written atomically; a failing step keeps what the
steps before it wrote (a partial run.csv included).

The simulation is the one ``auscultador simulate --track T --vehicle vehicle.toml --t-end .. --dt .. --sensors
--noise --seed N [--allow-lift-off]`` makes: the same vehicle file read by :func:`~auscultador.load_vehicle`, the same
:func:`~auscultador.simulate` call and :func:`auscultador.sensors.add_sensor_columns`, so their ``run.csv``
agree byte for byte.

Models are kept in a small per-process cache keyed by the vehicle file (without its sensor noise, which the
model does not use) and the track files, so a worker builds (and compiles or loads from the disk cache) each
vehicle on each track once, not once per case; the sensor channels are computed with the case's own vehicle
(:func:`auscultador.sensors.ideal_readings` and :func:`~auscultador.sensors.add_noise`, what
:func:`~auscultador.sensors.add_sensor_columns` does).
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
import traceback
from pathlib import Path

import numpy as np

from ..caches import BoundedCache
from ..io.track_files import IRREGULARITY_NAMES, TRACK_INPUT, TRACK_IRR, VEL_PROFILE, atomic_write_text

#: Completion marker of a case (its summary row), written last.
DONE = "done.json"
#: Marker of a failed case (its row, with the error).
FAILED = "failed.json"
#: Models kept per worker process.
MODEL_CACHE_SIZE = 4
#: Built tracks (their files' bytes) kept per worker process.
TRACK_CACHE_SIZE = 4
CHANNELS = IRREGULARITY_NAMES

_MODELS = BoundedCache("study models", MODEL_CACHE_SIZE)
_TRACKS = BoundedCache("study tracks", TRACK_CACHE_SIZE)


def case_dir(out: str | Path, case_id: str) -> Path:
    """The folder of a case: ``out/cases/<id>``."""
    return Path(out) / "cases" / case_id


def _track_digest(folder: Path) -> str:
    h = hashlib.sha256()
    for name in (TRACK_INPUT, TRACK_IRR, VEL_PROFILE):
        h.update((folder / name).read_bytes())
    return h.hexdigest()


def _model_key(vehicle_text: str, track_dir: Path) -> tuple[str, str]:
    """Cache key of a model: the vehicle file without its sensor noise (the model does not depend on it), and
    the track files."""
    from ..io.tomlfile import tomllib

    data = tomllib.loads(vehicle_text)
    data.get("sensors", {}).pop("noise", None)
    blob = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest(), _track_digest(track_dir)


def _model(vehicle, vehicle_text: str, track_dir: Path):
    """The cached model of (vehicle file text without noise, track files), built on first use in this process.

    Returns ``(model, reused)``.
    """
    import auscultador as au

    key = _model_key(vehicle_text, track_dir)
    reused = key in _MODELS
    model = _MODELS.get(key, lambda: au.VehicleModel(vehicle, au.load_track(track_dir, vehicle=vehicle)))
    return model, reused


def clear_model_cache() -> None:
    """Forget the models and built tracks this process keeps (the next case builds them again)."""
    _MODELS.clear()
    _TRACKS.clear()


def _build_track(definition: Path, out_dir: Path) -> bool:
    """``build_track(definition, out_dir)``, or the same files written again when this process has built the
    same definition before (same text, same measured files, same builder: :func:`definition_digest`).

    The build is deterministic (its seeds are in the text), so the files are those a build would write, byte
    for byte; the cases of a study mostly share their track and the build costs as much as a fifth of a 20 s
    run. Returns whether the files came from the cache.
    """
    from ..io.outputs import atomic_write
    from ..io.track_files import TRACK_NOTE
    from ..trackbuilder.build import DEFINITION_COPY, definition_digest, write_built
    from ..trackbuilder.definition import load_definition

    d = load_definition(definition)
    key = definition_digest(d)
    names = (TRACK_INPUT, TRACK_IRR, VEL_PROFILE, TRACK_NOTE, DEFINITION_COPY)
    reused = key in _TRACKS

    def build():
        write_built(d, out_dir, key)
        return {n: (out_dir / n).read_bytes() for n in names if (out_dir / n).is_file()}

    files = _TRACKS.get(key, build)
    if reused:
        out_dir.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            atomic_write(out_dir / name, lambda tmp, data=data: tmp.write_bytes(data))
    return reused


def _json(path: Path, data) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_plain) + "\n")


def _plain(v):
    if hasattr(v, "tolist"):
        return v.tolist()
    return str(v)


def case_record(case: dict) -> dict:
    """What ``case.json`` holds: the resolved axis values, seeds, times, steps and options of a case."""
    seeds = {"noise": case["noise"]["seed"]}
    if case.get("track_toml"):
        from ..io.tomlfile import tomllib

        irr = tomllib.loads(case["track_toml"]).get("irregularities", {})
        seeds["irregularities"] = irr.get("seed", 0) if isinstance(irr, dict) else 0
    keys = ("id", "index", "study", "axes", "noise", "identify", "t_end", "dt", "start", "allow_lift_off", "steps",
            "track_kind", "track_source", "vehicle_source")
    return {k: case.get(k) for k in keys} | {"seeds": seeds}


def run_case(case: dict, out: str) -> dict:
    """Run one case's steps and write its files; returns its summary row (also in the marker file).

    Never raises for a failure of the case itself: the row's ``status`` is ``"failed"`` and ``error`` says why.
    A campaign's log (``case["kind"] == "log"``) is identified by :func:`auscultador.study.logs.identify_log`.

    Parameters
    ----------
    case
        A case from :func:`~auscultador.study.cases.resolve_cases`.
    out
        The study's output folder (shared by every worker).

    Returns
    -------
    dict
        ``case``, ``status``, ``error``, ``wall_s``, ``cpu_s`` (this process's CPU time during the case, the C
        compiler's excluded: on a shared machine the wall time also counts the waits for a core) and the
        figures of the steps.
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    folder = case_dir(out, case["id"])
    folder.mkdir(parents=True, exist_ok=True)
    for marker in (DONE, FAILED):
        (folder / marker).unlink(missing_ok=True)
    figures: dict = {"worker": f"{socket.gethostname()}:{os.getpid()}"}
    log = case.get("kind") == "log"        # a campaign's recorded log (study/logs.py), else a simulated case
    if log:
        figures["inputs_sha256"] = case["inputs_sha256"]
    error = ""
    try:
        if log:
            from .logs import identify_log, log_record

            _json(folder / "case.json", log_record(case))
            identify_log(case, folder, figures)
        else:
            _json(folder / "case.json", case_record(case))
            if case["error"]:
                raise _RefusedError(case["error"])
            _steps(case, folder, figures)
    except _RefusedError as exc:
        error = str(exc)
    except Exception as exc:  # noqa: BLE001 - a case's failure is recorded, the study goes on
        error = f"{type(exc).__name__}: {exc}".strip()
        atomic_write_text(folder / "traceback.txt", traceback.format_exc())
    row = {"case": case["id"], "status": "failed" if error else "done", "error": " | ".join(error.splitlines()),
           "wall_s": time.perf_counter() - wall0, "cpu_s": time.process_time() - cpu0, **figures}
    _json(folder / (FAILED if error else DONE), row)
    return row


class _RefusedError(Exception):
    pass


def _steps(case: dict, folder: Path, figures: dict) -> None:
    """The case's steps in their order: the track, the simulation with its sensors, the identification."""
    steps = case["steps"]
    vehicle_file = folder / "vehicle.toml"
    atomic_write_text(vehicle_file, case["vehicle_toml"])
    atomic_write_text(folder / "identify_vehicle.toml", case["identify_vehicle_toml"])
    track_dir = _track_step(case, folder, figures)
    if "simulate" in steps:
        _simulate_step(case, folder, figures, vehicle_file, track_dir)
    if "identify" in steps:
        _identify_step(case, folder, figures, track_dir)


def _track_step(case: dict, folder: Path, figures: dict) -> Path:
    """The case's track folder: its definition built (``build-track``) or the study's built folder."""
    if case["track_kind"] != "definition":
        return Path(case["track_folder"])
    atomic_write_text(folder / "track.toml", case["track_toml"])
    track_dir = folder / "track"
    if "build-track" in case["steps"]:
        t0 = time.perf_counter()
        figures["track_reused"] = _build_track(folder / "track.toml", track_dir)
        figures["build_s"] = time.perf_counter() - t0
    return track_dir


def _simulate_step(case: dict, folder: Path, figures: dict, vehicle_file: Path, track_dir: Path) -> None:
    """``simulate`` (and ``sensors``): ``run.csv`` in the case's folder, its figures in ``figures``."""
    import auscultador as au
    from auscultador.errors import SimulationError
    from auscultador.sensors import add_noise, ideal_readings

    t0 = time.perf_counter()
    vehicle = au.load_vehicle(vehicle_file)
    model, reused = _model(vehicle, case["vehicle_toml"], track_dir)
    figures["model_reused"] = reused
    figures["model_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # the options `simulate` uses (--allow-lift-off: "warn")
    options = au.SolverOptions(physical_check="warn" if case.get("allow_lift_off") else "error")
    try:
        result = au.simulate(model, t_end=case["t_end"], dt=case["dt"], options=options)
    except SimulationError as exc:
        if exc.partial is not None and len(exc.partial):
            exc.partial.to_csv(folder / "run.partial.csv")     # as `simulate` does: never as run.csv
        raise
    figures["simulate_s"] = time.perf_counter() - t0
    st = result.stats
    figures.update(rows=len(result), t_final=float(result.t[-1]), idas_steps=int(st["steps"]),
                   max_position_residual=st["max_position_residual"],
                   max_velocity_residual=st["max_velocity_residual"])
    if "sensors" in case["steps"]:
        t0 = time.perf_counter()
        # add_sensor_columns(model, ...) of `simulate --sensors --noise --seed`, with this case's vehicle: the
        # cached model may carry another case's sensor noise
        readings = ideal_readings(vehicle, result)
        if case["noise"]["enabled"]:
            readings = add_noise(readings, vehicle, int(case["noise"]["seed"]))
        result.extra.update(readings)
        figures["sensors_s"] = time.perf_counter() - t0
    result.to_csv(folder / "run.csv")


def _identify_step(case: dict, folder: Path, figures: dict, track_dir: Path) -> None:
    """``identify`` (and ``compare``) on the case's ``run.csv``: ``est.csv``, ``compare.json``, their figures."""
    import auscultador as au
    from auscultador.identification import compare
    from auscultador.io.track_files import read_vel_profile
    from auscultador.study.spec import identification_options

    start = case["start"]
    if start is None:
        start = float(read_vel_profile(track_dir / VEL_PROFILE)[0, 0])
    nominal = au.load_vehicle(folder / "identify_vehicle.toml")
    t0 = time.perf_counter()
    est = au.identify(folder / "run.csv", track_dir, start, vehicle=nominal,
                      options=identification_options(case["identify"]))
    figures["identify_s"] = time.perf_counter() - t0
    est.to_csv(folder / "est.csv")
    for k, v in est.stats.items():        # its scalar statistics (time per metre, convergence, ...)
        if isinstance(v, (bool, int, float, np.integer, np.floating)) and k != "wall_time":
            figures[f"identify_{k}"] = v.item() if hasattr(v, "item") else v
    if "compare" in case["steps"]:
        truth = au.load_track(track_dir, blend=False).irregularities_at(est.s)
        cmp = compare(est, truth)
        _json(folder / "compare.json", cmp)
        for name in CHANNELS:
            c = cmp[name]
            figures.update({f"{name}_band_rms": c["rms"], f"{name}_band_max": c["max"],
                            f"{name}_correlation": c["correlation"], f"{name}_truth_rms": c["truth_rms"]})
