"""auscultador: multibody model, simulation and track-irregularity identification of a scale
track-inspection vehicle, written once as CasADi graphs (thesis: Rodríguez Gómez, Univ. of Seville, 2021).

Layers, bottom up, each a subpackage that imports only from those below it: ``io`` (files) ← ``vehicle``,
``track``, ``trackbuilder`` ← ``model`` (vehicle on track) ← ``simulation`` ← ``sensors`` ← ``observability``,
``identification`` ← ``plotting``, ``report`` ← ``study`` ← ``cli``; ``errors``, ``resources``, ``rotations``,
``ramps`` (the quintic smoothstep) and ``caches`` (the caches' registry, :func:`clear_cache`) are the foundations
every layer may use. The README's Architecture section shows the data flowing between them.


The public names below are imported on first use (PEP 562), so that ``import auscultador`` and the command
line's ``--version`` and ``--help`` start at once; each command imports only the layers it uses.
"""

import importlib

__version__ = "0.1.0"

#: Public name -> the module that defines it (imported when the name is first used).
_PUBLIC = {
    "AuscultadorError": ".errors", "InputError": ".errors", "SimulationError": ".errors",
    "IdentificationOptions": ".identification", "identify": ".identification",
    "VehicleModel": ".model", "SolverOptions": ".simulation", "simulate": ".simulation", "Study": ".study",
    "Track": ".track", "load_track": ".track", "VehicleParameters": ".vehicle", "load_vehicle": ".vehicle",
    "clear_cache": ".caches",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name], __name__), name)
        globals()[name] = value      # later look-ups skip this function
        return value
    raise AttributeError(f"module 'auscultador' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_PUBLIC])
