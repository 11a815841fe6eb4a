"""The compiled library of a vehicle: its key (the vehicle's values, the formulation and the package's code, no
track) and its build through :mod:`auscultador.simulation.compiled`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import casadi as ca
import numpy as np

from ..model import VehicleModel
from ..track.tables import C_SOURCE as TABLES_C
from . import compiled
from .terms import TableTerms

#: The modules (below ``auscultador``) whose source is part of the compiled library's key.
_CODE_MODULES = ("model.kinematics", "model.dynamics", "rotations", "model.vehicle_model", "track.geometry",
                 "track.checks", "track.tables", "vehicle.parameters", "simulation.simulator", "simulation.terms",
                 "simulation.library", "simulation.compiled")


def _fingerprint(obj) -> str:
    """A text that changes with every value of ``obj`` (numbers in full precision)."""
    import dataclasses
    from collections.abc import Mapping

    if dataclasses.is_dataclass(obj):
        return "{" + ",".join(f"{f.name}={_fingerprint(getattr(obj, f.name))}" for f in dataclasses.fields(obj)
                              if f.name != "source") + "}"
    if isinstance(obj, Mapping):
        return "{" + ",".join(f"{k!r}:{_fingerprint(v)}" for k, v in sorted(obj.items(), key=lambda kv: str(kv[0])))\
            + "}"
    if isinstance(obj, np.ndarray):
        return f"a{obj.shape}{obj.astype(float).tobytes().hex()}"
    if isinstance(obj, (list, tuple)):
        return "[" + ",".join(_fingerprint(v) for v in obj) + "]"
    if isinstance(obj, float):
        return float(obj).hex()
    return repr(obj)


def _code_digest() -> str:
    from importlib import import_module

    h = hashlib.sha256()
    for name in _CODE_MODULES:
        mod = import_module(f"auscultador.{name}")
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()


def vehicle_key(model: VehicleModel, independent) -> str:
    """The compiled library's key: the vehicle's values, the formulation and the package's code, no track."""
    text = "|".join([_fingerprint(model.vehicle), f"driven={model.driven}", f"solver={model.linear_solver}",
                     f"ind={list(independent)}", _code_digest()])
    return hashlib.sha256(text.encode()).hexdigest()


def _table_functions() -> tuple[ca.Function, ca.Function]:
    key = hashlib.sha256(TABLES_C.encode()).hexdigest()
    lib = compiled.compile_library(lambda: ([], ()), "track-tables", key, extra_source=TABLES_C,
                                   why="first use of this package version")
    return ca.external("au_adv", str(lib)), ca.external("au_chan", str(lib))


def vehicle_library(model: VehicleModel, independent=None) -> Path:
    """The compiled library of ``model``'s vehicle (DAE residual, its forward derivative, output rows).

    Keyed by :func:`vehicle_key`: built once per vehicle and package version, whatever the track. Prints a
    line when it compiles.
    """
    ind = list(independent if independent is not None else model.independent)
    key = vehicle_key(model, ind)
    import re

    label = re.sub(r"[^A-Za-z0-9]+", "_", model.vehicle.name.encode("ascii", "ignore").decode()).strip("_")
    name = f"vehicle-{label[:40] or 'vehicle'}"
    adv, chan = _table_functions()

    def build():
        from .simulator import N_X, Simulator  # the simulator builds the graph it compiles

        sim = Simulator.__new__(Simulator)
        sim.model, sim.ind = model, ind
        sim.dep = np.array([i for i in range(N_X) if i not in ind])
        F, post = sim._functions(TableTerms(model, adv, chan))
        return [F, post], ("vehicle_dae",)

    return compiled.compile_library(build, name, key, extra_source=TABLES_C,
                                    why="first run of this vehicle with this package version")
