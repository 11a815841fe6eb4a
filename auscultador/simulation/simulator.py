"""Forward simulation through SUNDIALS IDAS (``casadi.integrator``), drift-free by construction.

Formulation: coordinate partitioning written as a semi-explicit index-1 DAE. The 17 coordinates
x = [q; s] obey 16 position constraints and the driving constraint, leaving one degree of freedom. One
coordinate x_j (default: the support wheel's lateral slip yS, well conditioned everywhere: cond(C_x,dep) ≈ 75
at the start) and its velocity v_j are the differential states; the other 16 coordinates and 16 velocities
are algebraic states defined by the constraints themselves:

    ẋ_j = v_j,   v̇_j = ẍ_j(t, x, ẋ)         (eq. 4.45 projected on the constraints' null space: Maggi)
    0   = C(t, x)                              (16 position constraints)
    0   = C_x(t, x) ẋ + C_t(t)                 (16 velocity constraints)

IDAS solves the algebraic equations to its Newton tolerance at every step, so position and velocity
residuals stay at that level for the whole run (no Baumgarte parameters, no drift, no projection step):
unlike index-1 + Baumgarte, nothing is integrated that the constraints already determine. The state is 34
(2 differential, 32 algebraic), the algebraic variables are excluded from the error test
(``suppress_algebraic``) since their accuracy is that of the constraint solve.

The integrator is built once per (model, chunk grid) and cached; it integrates one chunk of output times
per call (no Python in the right-hand side), the time offset of the chunk being a parameter; a worker thread
computes a chunk's output rows while IDAS integrates the next (:mod:`.chunks`). Compiled, the residual needs one
16×16 factorization (:func:`~auscultador.simulation.terms.independent_accelerations`), IDAS's iteration matrix
comes from forward differences of it (``SolverOptions.jacobian``), and the output rows of a chunk are one call of
compiled code on numpy buffers (:class:`~auscultador.simulation.library.RowKernel`). The graphs are in
:mod:`.graph`.
"""

from __future__ import annotations

import time
import warnings

import casadi as ca
import numpy as np

from ..caches import BoundedCache
from ..errors import InputError, SimulationError
from ..model import N_Q, N_S, VehicleModel
from ..track.tables import TrackTable
from . import compiled
from .chunks import ChunkLoop
from .graph import N_X, vehicle_functions
from .library import RowKernel, vehicle_library
from .options import SolverOptions
from .results import SimulationResult
from .terms import InterpretedTerms


class Simulator:
    """Builds and caches the IDAS integrator of a :class:`~auscultador.model.vehicle_model.VehicleModel`.

    Parameters
    ----------
    model
        The model (its track's profile drives the run).
    options
        :class:`SolverOptions`.

    Notes
    -----
    Compiled (the default when a C compiler exists), the residual and the output rows are one library per
    vehicle (:func:`vehicle_library`; the residual's derivative and the one-row post-processing in a second one,
    built only if asked for), reading the track from a :class:`TrackTable` whose
    address is a parameter: a new track, or new irregularities ``p``, need no compiler. Interpreted
    (``compiled=False``), the same graph runs through CasADi's MX virtual machine with the model's own
    spline functions.
    """

    def __init__(self, model: VehicleModel, options: SolverOptions | None = None):
        self.model = model
        self.options = options or SolverOptions()
        if self.options.jacobian not in ("fd", "ad"):
            raise InputError(f"SolverOptions.jacobian must be 'fd' or 'ad', got {self.options.jacobian!r}")
        self.ind = list(self.options.independent or model.independent)
        self.dep = np.array([i for i in range(N_X) if i not in self.ind])
        self._integrators = BoundedCache("integrators", self.MAX_GRIDS, register=False)
        self._compiled = False
        self._tables = BoundedCache("track tables", 9, register=False)
        t0 = time.perf_counter()
        n_events = len(compiled.EVENTS)
        self._dae, self._post, self._rows = self._build()
        self.build_time = time.perf_counter() - t0
        self.compile_time = sum(e.seconds for e in compiled.EVENTS[n_events:])

    # ---- construction ---------------------------------------------------------------------------------
    def _build(self) -> tuple[dict, ca.Function | None, object]:
        if self._want_compiled():
            try:
                F, post, rows = self._build_compiled()
                self._compiled = True
                return self._dae_dict(F), post, rows
            except compiled.CompilationError as exc:
                if self.options.compiled:
                    raise
                warnings.warn(f"running interpreted: {exc}", RuntimeWarning, stacklevel=3)
        F, post, rows, _, _ = vehicle_functions(self.model, InterpretedTerms(self.model), self.ind)
        return self._dae_dict(F), post, rows

    def _want_compiled(self) -> bool:
        c = self.options.compiled
        return bool(compiled.compiler_available()) if c is None else bool(c)

    def _dae_dict(self, F: ca.Function) -> dict:
        ni = len(self.ind)
        sx, sz = ca.MX.sym("x", 2 * ni), ca.MX.sym("z", F.size1_in(1))
        sp, st = ca.MX.sym("p", F.size1_in(2)), ca.MX.sym("t")
        ode, alg = F(sx, sz, sp, st)
        return {"x": sx, "z": sz, "p": sp, "t": st, "ode": ode, "alg": alg}

    def _build_compiled(self) -> tuple[ca.Function, None, RowKernel]:
        lib = vehicle_library(self.model, self.ind)
        rows = RowKernel(lib, ca.external("vehicle_rows", str(lib)))
        self._position = RowKernel(lib, ca.external("vehicle_position", str(lib)), threads=1)
        self._reference_kernel = RowKernel(lib, ca.external("vehicle_reference", str(lib)), threads=1)
        if self.options.jacobian == "fd":
            # CasADi differentiates the external by forward differences (the run library has no derivative)
            fd = {"enable_fd": True, "enable_forward": False, "fd_method": "forward"}
            return ca.external("vehicle_dae", str(lib), fd), None, rows
        derivatives = vehicle_library(self.model, self.ind, derivatives=True)
        return ca.external("vehicle_dae", str(derivatives)), None, rows

    def _track_parameter(self, p: np.ndarray) -> tuple[np.ndarray, object]:
        """The ``P`` of the residual for irregularity coefficients ``p``, and the object to keep alive."""
        if not self._compiled:
            return p, None
        coeffs = p if self.model.parametric else None
        table = self._tables.get(p.tobytes(), lambda: TrackTable(self.model.track, coeffs))
        return np.array([table.address]), table

    #: Integrators kept per simulator (a run uses two grids: its chunk and the remainder; a failure's salvage more).
    MAX_GRIDS = 4

    def integrator(self, n_out: int, dt: float) -> ca.Function:
        """The IDAS integrator over the relative grid ``0, dt, …, n_out·dt`` (built once, the :attr:`MAX_GRIDS` most
        recently used kept)."""
        return self._integrators.get((n_out, round(dt, 12)), lambda: self._build_integrator(n_out, dt))

    def _build_integrator(self, n_out: int, dt: float) -> ca.Function:
        o = self.options
        grid = list(np.arange(1, n_out + 1) * dt)
        nz = 2 * len(self.dep)
        opts = {
            "abstol": o.atol, "reltol": o.rtol, "max_num_steps": o.max_num_steps,
            "suppress_algebraic": True, "calc_ic": False, "max_multistep_order": o.max_order,
            "nonlin_conv_coeff": o.nonlin_conv_coeff,
            "abstolv": [o.atol] * (2 * len(self.ind)) + [o.atol_algebraic] * nz,
        }
        try:
            return ca.integrator("vehicle_run", "idas", self._dae, 0.0, grid, opts)
        except RuntimeError as exc:
            # No retry without the per-component tolerance: the algebraic states would then be solved to
            # atol only, and the constraints would drift far above atol_algebraic.
            if "Unknown option" in str(exc):
                raise SimulationError(
                    f"CasADi {ca.__version__}'s IDAS refuses an option of the simulator "
                    f"({str(exc).splitlines()[0].split(': ')[-1]})",
                    hint="auscultador needs casadi >= 3.6.5 (per-component tolerances 'abstolv')") from exc
            raise

    def postprocessor(self) -> ca.Function:
        """``post(t, x, v, P) -> (x, v, ddq, dds, lam, C, Cdot)`` for one output row (compiled if enabled).

        ``P`` is the irregularity coefficients ``p`` (interpreted) or the track table's address (compiled). Compiled,
        it is in the vehicle's derivative library, built on first use.
        """
        if self._post is None:
            lib = vehicle_library(self.model, self.ind, derivatives=True)
            self._post = ca.external("vehicle_post", str(lib))
        return self._post

    # ---- running ------------------------------------------------------------------------------------------
    def run(self, t_end: float | None = None, dt: float = 0.01, p: np.ndarray | None = None,
            initial: tuple | None = None, progress: bool = False, t_start: float | None = None
            ) -> SimulationResult:
        """Integrate from the profile's first time to ``t_end`` with outputs every ``dt``.

        Parameters
        ----------
        t_end
            End time (default: the profile's last time).
        dt
            Output interval, s.
        p
            Irregularity parameters (parametric models only).
        initial
            ``(q0, s0, dq0, ds0)``; default :meth:`VehicleModel.initial_state`.
        progress
            Draw a progress bar on stderr.
        t_start
            Start time (default the profile's first).

        Raises
        ------
        SimulationError
            If IDAS fails (``t_fail`` the time IDAS reports, ``partial`` every output row before it) or, unless
            ``SolverOptions.physical_check`` says otherwise, if a wheel lifts off or the support wheel slips
            beyond ``max_slip`` (``partial`` up to that row).
        """
        t0, t_end = self._span(t_start, t_end, dt)
        p = self.model.p0 if p is None else np.asarray(p, float)
        wall0 = time.perf_counter()
        P, _keep = self._track_parameter(p)     # _keep: the track table P points to, alive for the run
        if initial is None:
            initial = self._initial_state(t0, P) if self._compiled else self.model.initial_state(t0, p)
        q0, s0, dq0, ds0 = initial
        n_total = int(np.floor((t_end - t0) / dt + 1e-9))
        state = self._reduced(np.r_[q0, s0], np.r_[dq0, ds0], t0, P)
        return ChunkLoop(self, P, dt, wall0, progress).run(t0, n_total, state)

    def _span(self, t_start: float | None, t_end: float | None, dt: float) -> tuple[float, float]:
        """The run's checked start and end times."""
        track = self.model.track
        t0, t_last = track.t_range
        t0 = t0 if t_start is None else float(t_start)
        t_end = t_last if t_end is None else float(t_end)
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"dt must be positive, got {dt}")
        if not np.isfinite(t_end):
            raise InputError(f"t_end must be a finite time, got {t_end}")
        if t_end > t_last + 1e-9:
            raise InputError(f"t_end = {t_end} s is past the velocity profile's last time {t_last} s", track.source)
        if t_end <= t0:
            raise InputError(f"t_end = {t_end} s is not after the profile's first time {t0} s", track.source)
        return t0, t_end

    def _reduced(self, x: np.ndarray, v: np.ndarray, t: float, P: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """IDAS's (x, z) of a full state: deviations from the reference motion at ``t``."""
        xr, vr = self._reference(t, P)
        ind, dep = self.ind, self.dep
        return np.r_[x[ind] - xr[ind], v[ind] - vr[ind]], np.r_[x[dep] - xr[dep], v[dep] - vr[dep]]

    def _reference(self, t: float, P: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref, v_ref)`` at ``t``: compiled from the track table ``P`` when there is one."""
        if self._compiled and P is not None:
            (xv,) = self._reference_kernel(1, np.array([float(t)]), P)
            return xv[0, :N_X], xv[0, N_X:]
        xr, vr, _ = (np.asarray(o).ravel() for o in self.model.reference_motion(t))
        return xr, vr

    def _initial_state(self, t0: float, P: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`VehicleModel.initial_state` (driven or undriven at rest) in compiled code.

        The same rule: from the straight-start guess at s_V(t0) (the reference motion's position), Newton on
        the position constraints with the independent coordinates held, then the velocity constraints with
        their rates zero.
        """
        m = self.model
        xg, _ = self._reference(t0, P)
        x = xg.copy()
        dep, n_c = np.array([i for i in range(N_X) if i not in m.independent]), m.n_c   # the model's rule
        tt = np.array([float(t0)])

        def evaluate(x):
            (out,) = self._position(1, tt, x, P)
            out = out[0]
            return out[:n_c], out[n_c:n_c + n_c * N_X].reshape(N_X, n_c).T, out[n_c + n_c * N_X:]

        for _ in range(50):
            C, Cx, Ct = evaluate(x)
            if not np.all(np.isfinite(C)) or np.abs(C).max() <= 1e-14:
                break
            step = np.linalg.solve(Cx[:, dep], C)
            x[dep] -= step
            if np.abs(step).max() <= 1e-16:
                break
        C, Cx, Ct = evaluate(x)
        res = np.abs(C).max()
        if not np.isfinite(res) or res > 1e-10:
            sV = float(m.track.advance_at(np.array([t0]))[0, 0])
            raise InputError(f"no consistent initial position near the straight-start guess at s = {sV:.6g} m "
                             f"(residual {res:.3g}); is the start too close to a curve or the track's end?",
                             m.track.source)
        dx = np.zeros(N_X)
        if np.abs(Ct).max() > 0:
            dx[dep] = np.linalg.solve(Cx[:, dep], -Ct)
        return x[:N_Q], x[N_Q:], dx[:N_Q], dx[N_Q:]

    def held_rows(self, t: np.ndarray, p: np.ndarray | None = None, guess: np.ndarray | None = None
                  ) -> tuple[SimulationResult, np.ndarray]:
        """Rows on the constraint manifold at times ``t`` without integrating: at each time the position
        constraints solved with the independent coordinates held (at ``guess``'s, then each row's), the velocity
        constraints with their rates zero, and the accelerations of the equations of motion there.

        What fills a stretch a run could not integrate (identification leaves it out): its rows place the contacts
        where the vehicle is and keep the model's sensitivities finite, but they are no trajectory.

        Parameters
        ----------
        t
            Output times (increasing), s.
        p
            Irregularity parameters (parametric models only).
        guess
            ``x = [q; s]`` (17,) to start the first row's Newton iteration from (default: the reference motion
            at ``t[0]``); each later row starts from the one before.

        Returns
        -------
        rows : SimulationResult
        x_last : numpy.ndarray
            The last row's ``[q; s]`` (a guess for what follows).

        Raises
        ------
        SimulationError
            If the constraints have no solution near the guess at some time (``t_fail`` that time).
        """
        t = np.asarray(t, dtype=float)
        p = self.model.p0 if p is None else np.asarray(p, float)
        P, _keep = self._track_parameter(p)
        x = None if guess is None else np.asarray(guess, dtype=float).copy()
        xs, zs = [], []
        for tk in t:
            if x is None:
                x = self._reference(tk, P)[0].copy() if self._compiled else np.concatenate(
                    self.model.straight_start_guess(float(self.model.track.advance(tk)[0])))
            x, v = self._held_state(tk, x, P, p)
            xr, zr = self._reduced(x, v, tk, P)
            xs.append(xr)
            zs.append(zr)
        rows = self._post_rows(t, np.array(xs), np.array(zs), P)
        rows.stats.update(held=True, wall_time=0.0, steps=0, failed=False)
        return rows, x

    def _held_state(self, t: float, x: np.ndarray, P: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x, v)`` consistent at ``t``: Newton on the position constraints from ``x`` with the independent
        coordinates held, then the velocity constraints with the independent rates zero."""
        m = self.model
        dep, n_c = np.array([i for i in range(N_X) if i not in m.independent]), m.n_c
        tt = np.array([float(t)])

        def evaluate(x):
            if self._compiled:
                (out,) = self._position(1, tt, x, P)
                out = out[0]
                return out[:n_c], out[n_c:n_c + n_c * N_X].reshape(N_X, n_c).T, out[n_c + n_c * N_X:]
            C, C_q, C_s, C_t = (np.asarray(o) for o in m.functions["constraint_jacobians"](t, x[:N_Q], x[N_Q:], p))
            return C.ravel(), np.hstack([C_q, C_s]), C_t.ravel()

        x = x.copy()
        for _ in range(30):
            C, Cx, Ct = evaluate(x)
            if not np.all(np.isfinite(C)) or np.abs(C).max() <= 1e-13:
                break
            step = np.linalg.solve(Cx[:, dep], C)
            x[dep] -= step
            if np.abs(step).max() <= 1e-15:
                break
        C, Cx, Ct = evaluate(x)
        res = np.abs(C).max()
        if not np.isfinite(res) or res > 1e-10:
            raise SimulationError(f"no consistent position at t = {t:.6g} s (constraint residual {res:.3g})",
                                  t_fail=float(t))
        v = np.zeros(N_X)
        if np.abs(Ct).max() > 0:
            v[dep] = np.linalg.solve(Cx[:, dep], -Ct)
        return x, v

    def _post_rows(self, t: np.ndarray, xs: np.ndarray, zs: np.ndarray, P: np.ndarray, threads: int | None = None
                   ) -> SimulationResult:
        """Output rows from IDAS's states ``xs`` ``(n, 2 n_ind)``, ``zs`` ``(n, 2 n_dep)`` at times ``t``.

        Compiled: one call of ``vehicle_rows`` over all rows on numpy buffers (:class:`RowKernel`);
        interpreted: ``vehicle_rows.map``. ``threads``: the row kernel's threads for this call.
        """
        n = len(t)
        t = np.asarray(t, float)
        if isinstance(self._rows, RowKernel):
            (out,) = self._rows(n, t, xs, zs, P, threads=threads)
        else:
            out = np.asarray(self._rows.map(n)(t, xs.T, zs.T, np.tile(P.reshape(-1, 1), (1, n)))).T
        k = np.cumsum([0, N_X, N_X, N_Q, N_S, 16, self.model.n_c, self.model.n_c])
        X, V, ddq, dds, lam, C, Cdot = (np.ascontiguousarray(out[:, a:b]) for a, b in zip(k[:-1], k[1:], strict=True))
        stats = {"max_position_residual": float(np.abs(C).max()) if n else 0.0,
                 "max_velocity_residual": float(np.abs(Cdot).max()) if n else 0.0,
                 "compiled": self._compiled}
        return SimulationResult(t=t, q=X[:, :N_Q], s=X[:, N_Q:], dq=V[:, :N_Q], ds=V[:, N_Q:],
                                ddq=ddq, dds=dds, lam=lam, stats=stats)


def simulate(model: VehicleModel, t_end: float | None = None, dt: float = 0.01, *,
             options: SolverOptions | None = None, progress: bool = False) -> SimulationResult:
    """Simulate a run of ``model`` on its track's velocity profile.

    The simulator (and its integrators) of each (model, options) is kept in a cache owned by this module (the
    4 most recently used; :func:`auscultador.clear_cache` empties it), so repeated calls pay the build once.

    Parameters
    ----------
    model
        Vehicle on a track.
    t_end
        End time, s (default the profile's last time).
    dt
        Output interval, s (default 0.01).
    options
        :class:`SolverOptions` (default tolerances give residuals ≤ 1e-9).
    progress
        Progress bar on stderr.

    Returns
    -------
    SimulationResult
    """
    key = options or SolverOptions()
    simulator = _SIMULATORS.get((model, key), lambda: Simulator(model, key))
    return simulator.run(t_end=t_end, dt=dt, progress=progress)


#: Simulators of :func:`simulate` by (model, options).
_SIMULATORS = BoundedCache("simulators", 4)
