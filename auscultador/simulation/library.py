"""The compiled library of a vehicle: its key (the vehicle's values, the formulation and the package's code, no
track) and its build through :mod:`auscultador.simulation.compiled`.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from ..model import VehicleModel
from ..track.tables import C_SOURCE as TABLES_C
from . import compiled
from .graph import vehicle_functions
from .terms import TableTerms

#: A loop evaluating one generated function on many rows of contiguous buffers (input ``i`` of row ``k`` at
#: ``in[i] + k * in_step[i]``, a step 0 giving every row the same input), so that the simulator's output rows
#: cost one call from Python instead of a ``Function.map`` and its DM conversions. Returns 0, or 1 + the first
#: row whose evaluation failed.
ROWS_C = r"""
typedef int (*au_fun_t)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
AU_EXPORT int au_rows(void* fp, casadi_int n, casadi_int n_in, const casadi_real** in, const casadi_int* in_step,
                      casadi_int n_out, casadi_real** out, const casadi_int* out_step,
                      const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w) {
  au_fun_t f = (au_fun_t) fp;
  casadi_int k, i;
  for (k = 0; k < n; ++k) {
    for (i = 0; i < n_in; ++i) arg[i] = in[i] + k * in_step[i];
    for (i = 0; i < n_out; ++i) res[i] = out[i] + k * out_step[i];
    if (f(arg, res, iw, w, 0)) return (int) (k + 1);
  }
  return 0;
}
"""

#: The modules (below ``auscultador``) whose source is part of the compiled library's key.
_CODE_MODULES = ("model.kinematics", "model.dynamics", "rotations", "model.vehicle_model", "model.rail_jets",
                 "track.geometry",
                 "track.checks", "track.tables", "vehicle.parameters", "simulation.graph", "simulation.terms",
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
    # no linear_solver: the compiled graphs solve with "qr" whatever the model's own functions use
    text = "|".join([_fingerprint(model.vehicle), f"driven={model.driven}", f"ind={list(independent)}",
                     _code_digest()])
    return hashlib.sha256(text.encode()).hexdigest()


def _table_functions() -> tuple[ca.Function, ca.Function]:
    key = hashlib.sha256(TABLES_C.encode()).hexdigest()
    lib = compiled.compile_library(lambda: ([], ()), "track-tables", key, extra_source=TABLES_C,
                                   why="first use of this package version")
    return ca.external("au_adv", str(lib)), ca.external("au_chan", str(lib))


#: The run library's flags. Its code (no derivative) is small: -O3 compiles it in ~3 s instead of ~2 s at -O1 and
#: makes the residual and the output rows 15-20 % faster (benchmarks/README.md); the derivative library keeps
#: :data:`~auscultador.simulation.compiled.DEFAULT_FLAGS` (-O1), where -O2 and above cost several times longer.
RUN_FLAGS = ("-O3", "-fPIC", "-shared")


def vehicle_library(model: VehicleModel, independent=None, derivatives: bool = False) -> Path:
    """A compiled library of ``model``'s vehicle.

    Parameters
    ----------
    model
        The model (its vehicle, drive and linear solver; not its track).
    independent
        Indices in x = [q; s] of the differential coordinates (default the model's).
    derivatives
        ``False``: the run library, what a default run needs (``vehicle_dae``, ``vehicle_rows``,
        ``vehicle_position``, ``vehicle_reference``, no derivative; :data:`RUN_FLAGS`). ``True``: ``vehicle_dae``
        with its forward derivative (``SolverOptions(jacobian="ad")``) and the one-row ``vehicle_post``
        (:meth:`Simulator.postprocessor`), compiled only when one of them is asked for.

    Notes
    -----
    Keyed by :func:`vehicle_key`: built once per vehicle and package version, whatever the track. Prints a
    line when it compiles.
    """
    ind = list(independent if independent is not None else model.independent)
    key = vehicle_key(model, ind)
    import re

    label = re.sub(r"[^A-Za-z0-9]+", "_", model.vehicle.name.encode("ascii", "ignore").decode()).strip("_")
    name = f"vehicle-{label[:40] or 'vehicle'}" + ("-derivatives" if derivatives else "")
    def build():
        adv, chan = _table_functions()       # only when something is compiled
        dae, post, rows, position, reference = vehicle_functions(model, TableTerms(model, adv, chan), ind)
        if derivatives:
            return [dae, post], ("vehicle_dae",)
        return [dae, rows, position, reference], ()

    if derivatives:
        return compiled.compile_library(build, name, key, extra_source=TABLES_C,
                                        why="first use of its derivatives with this package version")
    return compiled.compile_library(build, name, key, extra_source=TABLES_C + ROWS_C, flags=RUN_FLAGS,
                                    why="first run of this vehicle with this package version")


class RowKernel:
    """A function of a compiled library evaluated on many rows of numpy buffers through :data:`ROWS_C`.

    Parameters
    ----------
    library
        The compiled library (built with :data:`ROWS_C`).
    f
        The function as ``casadi.external`` (for its name and sizes; every input and output dense).
    threads
        Threads sharing the rows (default: 2, or 1 on a single core). The generated code is re-entrant
        with its own work buffers, and ctypes releases the GIL.

    Notes
    -----
    Calling compiled code on numpy buffers through ``ctypes`` costs one call per batch; ``Function.map`` on
    DM inputs and outputs costs more in conversions than the evaluation itself. The GIL is released during
    the call.
    """

    def __init__(self, library: Path, f: ca.Function, threads: int | None = None):
        self.threads = max(1, min(2, os.cpu_count() or 1) if threads is None else int(threads))
        lib = ctypes.CDLL(str(library))
        name = f.name()
        self._lib = lib
        self._fn = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
        self._rows = lib.au_rows
        self._rows.restype = ctypes.c_int
        self._rows.argtypes = [ctypes.c_void_p, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_void_p,
                               ctypes.c_void_p, ctypes.c_longlong, ctypes.c_void_p, ctypes.c_void_p,
                               ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        work = getattr(lib, name + "_work")
        sz = [ctypes.c_longlong() for _ in range(4)]
        work(*[ctypes.byref(v) for v in sz])
        self._sizes = [max(int(v.value), 1) for v in sz]
        self.name = name
        dense = all(f.sparsity_in(i).is_dense() for i in range(f.n_in())) and \
            all(f.sparsity_out(i).is_dense() for i in range(f.n_out()))
        if not dense:
            raise ValueError(f"{name}: RowKernel needs dense inputs and outputs (densify them)")
        self.n_in = [f.numel_in(i) for i in range(f.n_in())]
        self.n_out = [f.numel_out(i) for i in range(f.n_out())]

    def __call__(self, n: int, *inputs: np.ndarray, threads: int | None = None) -> list[np.ndarray]:
        """Outputs ``(n, numel)`` for inputs ``(n, numel)`` (row ``k`` the ``k``-th evaluation) or ``(numel,)``
        (the same for every row); ``threads`` overrides the kernel's own number for this call.

        Raises
        ------
        RuntimeError
            If an evaluation fails (the row is named).
        """
        ins, steps = [], []
        for a, k in zip(inputs, self.n_in, strict=True):
            a = np.ascontiguousarray(a, dtype=float)
            if a.shape == (n, k) or (k == 1 and a.shape == (n,)):
                steps.append(k)
            elif a.shape == (k,):
                steps.append(0)
            else:
                raise ValueError(f"{self.name}: input of shape {a.shape}, expected ({n}, {k}) or ({k},)")
            ins.append(a)
        outs = [np.empty((n, k)) for k in self.n_out]
        parts = min(self.threads if threads is None else max(1, int(threads)), max(1, n // 128))
        bounds = np.linspace(0, n, parts + 1).astype(int)
        if parts == 1:
            bad = [self._call(0, n, ins, steps, outs)]
        else:
            with ThreadPoolExecutor(max_workers=parts) as pool:
                bad = list(pool.map(lambda ab: self._call(ab[0], ab[1], ins, steps, outs),
                                    zip(bounds[:-1], bounds[1:], strict=True)))
        for a, b in zip(bounds[:-1], bad, strict=True):
            if b:
                raise RuntimeError(f"{self.name} failed in compiled code at row {a + b - 1}")
        return outs

    def _call(self, a: int, b: int, ins, steps, outs) -> int:
        """Rows ``a`` to ``b`` (own work buffers: thread-safe); 0 or 1 + the failed row's offset from ``a``."""
        in_p = np.array([x.ctypes.data + 8 * a * st for x, st in zip(ins, steps, strict=True)], dtype=np.uint64)
        out_p = np.array([o.ctypes.data + 8 * a * k for o, k in zip(outs, self.n_out, strict=True)], dtype=np.uint64)
        in_s, out_s = np.array(steps, dtype=np.int64), np.array(self.n_out, dtype=np.int64)
        n_arg, n_res, n_iw, n_w = self._sizes
        arg, res = np.zeros(n_arg, dtype=np.uint64), np.zeros(n_res, dtype=np.uint64)
        iw, w = np.zeros(n_iw, dtype=np.int64), np.zeros(n_w)
        return self._rows(self._fn, b - a, len(ins), in_p.ctypes.data, in_s.ctypes.data, len(outs), out_p.ctypes.data,
                          out_s.ctypes.data, arg.ctypes.data, res.ctypes.data, iw.ctypes.data, w.ctypes.data)
