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
per call (no Python in the right-hand side), the time offset of the chunk being a parameter. Compiled, the
residual needs one 16×16 factorization (:func:`~auscultador.simulation.terms.independent_accelerations`), IDAS's
iteration matrix comes from forward differences of it (``SolverOptions.jacobian``), and the output rows of a
chunk are one call of compiled code on numpy buffers (:class:`~auscultador.simulation.library.RowKernel`).
"""

from __future__ import annotations

import contextlib
import io
import sys
import time
import warnings

import casadi as ca
import numpy as np

from ..caches import BoundedCache
from ..errors import InputError, SimulationError
from ..model import N_Q, N_S, VehicleModel
from ..track.tables import TrackTable
from . import compiled
from .diagnosis import PhysicalWarning, idas_failure_time, idas_reason, likely_cause, physical_violation, state_summary
from .library import RowKernel, vehicle_library
from .options import SolverOptions
from .results import SimulationResult, concat_results, first_rows
from .terms import InterpretedTerms, augmented_solution, independent_accelerations

N_X = N_Q + N_S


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
    Compiled (the default when a C compiler exists), the residual and the output post-processing are one
    library per vehicle (:func:`vehicle_library`), reading the track from a :class:`TrackTable` whose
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
        self._integrators: dict[tuple, ca.Function] = {}
        self._compiled = False
        self._tables: dict[bytes, object] = {}
        t0 = time.perf_counter()
        n_events = len(compiled.EVENTS)
        self._dae, self._post, self._rows = self._build()
        self.build_time = time.perf_counter() - t0
        self.compile_time = sum(e.seconds for e in compiled.EVENTS[n_events:])

    # ---- construction ---------------------------------------------------------------------------------
    def _build(self) -> tuple[dict, ca.Function, object]:
        if self._want_compiled():
            try:
                F, post, rows = self._build_compiled()
                self._compiled = True
                return self._dae_dict(F), post, rows
            except compiled.CompilationError as exc:
                if self.options.compiled:
                    raise
                warnings.warn(f"running interpreted: {exc}", RuntimeWarning, stacklevel=3)
        F, post, rows, _, _ = self._functions(InterpretedTerms(self.model))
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

    def _functions(self, terms) -> tuple[ca.Function, ...]:
        """``vehicle_dae(x, z, p, t) -> (ode, alg)``, ``vehicle_post(t, x, v, P)``,
        ``vehicle_rows(t, x, z, P) -> row`` (the post-processing of IDAS's states),
        ``vehicle_position(t, x, P) -> [C; vec(C_x); C_t]`` and ``vehicle_reference(t, P) -> [x_ref; v_ref]``
        on a terms backend."""
        ind, dep = self.ind, [int(i) for i in self.dep]
        ni, nd = len(ind), len(dep)
        xd = ca.MX.sym("x", 2 * ni)             # [x_ind, v_ind]
        z = ca.MX.sym("z", 2 * nd)              # [x_dep, v_dep]
        par = ca.MX.sym("p", 1 + terms.n_P)     # [t_offset, P]
        t_rel = ca.MX.sym("t")
        t = par[0] + t_rel
        P = par[1:]
        x = [None] * N_X
        v = [None] * N_X
        for k, i in enumerate(ind):
            x[i], v[i] = xd[k], xd[ni + k]
        for k, i in enumerate(dep):
            x[i], v[i] = z[k], z[nd + k]
        # Unknowns are deviations from the moving reference (see VehicleModel.reference_motion).
        x_ref, v_ref, a_ref = terms.reference(t, P)
        x, v = ca.vertcat(*x) + x_ref, ca.vertcat(*v) + v_ref
        C, Cdot, A, b = terms.system(t, x[:N_Q], x[N_Q:], v[:N_Q], v[N_Q:], P)
        acc = independent_accelerations(A, b, ind, dep)
        F = ca.Function("vehicle_dae", [xd, z, par, t_rel], [ca.vertcat(xd[ni:], acc - a_ref[ind]),
                                                          ca.vertcat(C, Cdot)],
                        ["x", "z", "p", "t"], ["ode", "alg"])
        # Output rows: IDAS's steps satisfy the constraints to its Newton tolerance, but output times between
        # steps are interpolated, which leaves a residual of the order of the local error. One Newton step on
        # the position constraints (x_j held) and an exact solve of the velocity constraints (v_j held) put
        # each row back on the constraint manifold (|C| ~ 1e-14); the integration itself is not altered.
        tt, xx, vv = ca.MX.sym("t"), ca.MX.sym("x", N_X), ca.MX.sym("v", N_X)
        PP = ca.MX.sym("P", terms.n_P)
        E = ca.DM.zeros(N_X, nd)
        for k, i in enumerate(dep):
            E[i, k] = 1
        C, C_q, C_s, _ = terms.jacobians(tt, xx[:N_Q], xx[N_Q:], PP)
        xk = xx - E @ ca.solve(ca.horzcat(C_q, C_s)[:, dep], C, "qr")
        _, C_q, C_s, C_t = terms.jacobians(tt, xk[:N_Q], xk[N_Q:], PP)
        Cx = ca.horzcat(C_q, C_s)
        vk = vv - E @ ca.solve(Cx[:, dep], Cx @ vv + C_t, "qr")
        C, Cdot, A, b = terms.system(tt, xk[:N_Q], xk[N_Q:], vk[:N_Q], vk[N_Q:], PP)
        ddx, mu = augmented_solution(A, b, ind, dep)
        ddq, dds, lam = ddx[:N_Q], ddx[N_Q:], -mu        # λ with the thesis's sign
        if not self.model.driven:
            lam = ca.vertcat(0, lam)   # no driving force: λ1..λ16 numbered as in the thesis
        post = ca.Function("vehicle_post", [tt, xx, vv, PP], [xk, vk, ddq, dds, lam, C, Cdot],
                           ["t", "x", "v", "p"], ["x_out", "v_out", "ddq", "dds", "lam", "C", "Cdot"])
        # The same from IDAS's own states (deviations from the reference motion, which is evaluated here, in
        # the same graph), all outputs in one row: what the simulator evaluates for every output time.
        xr_, vr_, _ = terms.reference(tt, PP)
        xs, zs = ca.MX.sym("x", 2 * ni), ca.MX.sym("z", 2 * nd)
        xa, va = [None] * N_X, [None] * N_X
        for k, i in enumerate(ind):
            xa[i], va[i] = xs[k], xs[ni + k]
        for k, i in enumerate(dep):
            xa[i], va[i] = zs[k], zs[nd + k]
        row = ca.densify(ca.vertcat(*post(tt, ca.vertcat(*xa) + xr_, ca.vertcat(*va) + vr_, PP)))
        rows = ca.Function("vehicle_rows", [tt, xs, zs, PP], [row], ["t", "x", "z", "p"], ["row"])
        # What a run's start needs (the guess, Newton on the positions, the velocities), so that a compiled
        # run evaluates no interpreted graph of the model.
        C, C_q, C_s, C_t = terms.jacobians(tt, xx[:N_Q], xx[N_Q:], PP)
        pos_out = ca.densify(ca.vertcat(C, ca.vec(ca.horzcat(C_q, C_s)), C_t))
        position = ca.Function("vehicle_position", [tt, xx, PP], [pos_out], ["t", "x", "p"], ["C_Cx_Ct"])
        reference = ca.Function("vehicle_reference", [tt, PP], [ca.densify(ca.vertcat(xr_, vr_))], ["t", "p"], ["x_v"])
        return F, post, rows, position, reference

    def _build_compiled(self) -> tuple[ca.Function, ca.Function, RowKernel]:
        lib = vehicle_library(self.model, self.ind)
        rows = RowKernel(lib, ca.external("vehicle_rows", str(lib)))
        self._position = RowKernel(lib, ca.external("vehicle_position", str(lib)), threads=1)
        self._reference_kernel = RowKernel(lib, ca.external("vehicle_reference", str(lib)), threads=1)
        # "fd": CasADi differentiates the external by forward differences instead of its fwd1_ derivative
        fd = {"enable_fd": True, "enable_forward": False, "fd_method": "forward"} if self.options.jacobian == "fd" \
            else {}
        F = ca.external("vehicle_dae", str(lib), fd)
        return F, ca.external("vehicle_post", str(lib)), rows

    def _track_parameter(self, p: np.ndarray) -> tuple[np.ndarray, object]:
        """The ``P`` of the residual for irregularity coefficients ``p``, and the object to keep alive."""
        if not self._compiled:
            return p, None
        key = p.tobytes()
        if key not in self._tables:
            if len(self._tables) > 8:
                self._tables.clear()
            self._tables[key] = TrackTable(self.model.track, p if self.model.parametric else None)
        table = self._tables[key]
        return np.array([table.address]), table

    def integrator(self, n_out: int, dt: float) -> ca.Function:
        """The IDAS integrator over the relative grid ``0, dt, …, n_out·dt`` (built once, cached)."""
        key = (n_out, round(dt, 12))
        if key not in self._integrators:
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
                self._integrators[key] = ca.integrator("vehicle_run", "idas", self._dae, 0.0, grid, opts)
            except RuntimeError as exc:
                # No retry without the per-component tolerance: the algebraic states would then be solved to
                # atol only, and the constraints would drift far above atol_algebraic.
                if "Unknown option" in str(exc):
                    raise SimulationError(
                        f"CasADi {ca.__version__}'s IDAS refuses an option of the simulator "
                        f"({str(exc).splitlines()[0].split(': ')[-1]})",
                        hint="auscultador needs casadi >= 3.6.5 (per-component tolerances 'abstolv')") from exc
                raise
        return self._integrators[key]

    def postprocessor(self) -> ca.Function:
        """``post(t, x, v, P) -> (x, v, ddq, dds, lam, C, Cdot)`` for one output row (compiled if enabled).

        ``P`` is the irregularity coefficients ``p`` (interpreted) or the track table's address (compiled).
        """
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
        m = self.model
        t0, t_last = m.track.t_range
        t0 = t0 if t_start is None else float(t_start)
        t_end = t_last if t_end is None else float(t_end)
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"dt must be positive, got {dt}")
        if not np.isfinite(t_end):
            raise InputError(f"t_end must be a finite time, got {t_end}")
        if t_end > t_last + 1e-9:
            raise InputError(f"t_end = {t_end} s is past the velocity profile's last time {t_last} s",
                             m.track.source)
        if t_end <= t0:
            raise InputError(f"t_end = {t_end} s is not after the profile's first time {t0} s", m.track.source)
        p = m.p0 if p is None else np.asarray(p, float)
        wall0 = time.perf_counter()
        P, _keep = self._track_parameter(p)
        if initial is None:
            initial = self._initial_state(t0, P) if self._compiled else m.initial_state(t0, p)
        q0, s0, dq0, ds0 = initial
        n_total = int(np.floor((t_end - t0) / dt + 1e-9))
        x0, v0 = np.r_[q0, s0], np.r_[dq0, ds0]
        state = self._reduced(x0, v0, t0, P)
        rows = [self._post_rows(np.array([t0]), state[0][None, :], state[1][None, :], P)]
        timing = {"integrate": 0.0, "post": 0.0}
        steps, done, t_chunk = 0, 0, t0
        chunk = self.options.chunk
        warned: set[str] = set()

        def fail(message, t_fail, hint, extra=None):
            partial = concat_results(rows + ([extra] if extra is not None else []))
            partial.stats.update(wall_time=time.perf_counter() - wall0, steps=steps, failed=True,
                                 t_fail=t_fail, compiled=self._compiled)
            return SimulationError(message, t_fail=t_fail, partial=partial, hint=hint)

        while done < n_total:
            n = min(chunk, n_total - done)
            F = self.integrator(n, dt)
            ti = time.perf_counter()
            said = io.StringIO()
            try:
                with contextlib.redirect_stderr(said):     # IDAS's own messages carry its failure time
                    out = F(x0=state[0], z0=state[1], p=np.r_[t_chunk, P])
            except RuntimeError as exc:
                timing["integrate"] += time.perf_counter() - ti
                t_rel = idas_failure_time(said.getvalue())
                t_fail = None if t_rel is None else t_chunk + t_rel
                t_fail_known = t_fail is not None
                salvage = self._salvage(state, t_chunk, dt, n, P, t_fail)
                if salvage is not None:
                    rows.append(salvage)
                last = concat_results(rows)
                if t_fail is None:
                    t_fail = float(last.t[-1])
                reason = idas_reason(str(exc) + said.getvalue())
                where = "IDAS's own failure time" if t_fail_known else "last output time reached"
                message = (f"{reason}; {where}; last good row t = {last.t[-1]:.6g} s: "
                           f"{state_summary(last)}")
                raise fail(message, t_fail, likely_cause(m, last, t_fail)) from None
            timing["integrate"] += time.perf_counter() - ti
            steps += int(F.stats().get("nsteps", 0))
            tc = t_chunk + np.arange(1, n + 1) * dt
            tp = time.perf_counter()
            part = self._post_rows(tc, np.asarray(out["xf"]).T, np.asarray(out["zf"]).T, P)
            timing["post"] += time.perf_counter() - tp
            violation = physical_violation(part, self.options, m)
            if violation is not None:
                i, message = violation
                if self.options.physical_check == "error":
                    head = first_rows(part, i + 1)
                    raise fail(message, float(part.t[i]),
                               "the run is not physically possible as modelled (bilateral contacts cannot "
                               "pull); the rows up to that time are in the error's 'partial' result; "
                               "SolverOptions(physical_check='warn') (CLI: --allow-lift-off) continues",
                               extra=head)
                if self.options.physical_check == "warn" and message.split(" ")[0] not in warned:
                    warned.add(message.split(" ")[0])
                    warnings.warn(message, PhysicalWarning, stacklevel=2)
            rows.append(part)
            # restart from the chunk's last row put back on the constraint manifold (IDAS output between
            # steps is interpolated); a consistent start needs no IDACalcIC, which can fail in a curve
            state = self._reduced(np.r_[part.q[-1], part.s[-1]], np.r_[part.dq[-1], part.ds[-1]], tc[-1], P)
            t_chunk += n * dt
            done += n
            if progress:
                _progress(done, n_total, time.perf_counter() - wall0)
        if progress:
            sys.stderr.write("\n")
        result = concat_results(rows)
        result.stats.update(wall_time=time.perf_counter() - wall0, steps=steps, failed=False,
                            integrate_time=timing["integrate"], post_time=timing["post"],
                            build_time=self.build_time, compile_time=self.compile_time)
        return result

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

    def _post_rows(self, t: np.ndarray, xs: np.ndarray, zs: np.ndarray, P: np.ndarray) -> SimulationResult:
        """Output rows from IDAS's states ``xs`` ``(n, 2 n_ind)``, ``zs`` ``(n, 2 n_dep)`` at times ``t``.

        Compiled: one call of ``vehicle_rows`` over all rows on numpy buffers (:class:`RowKernel`);
        interpreted: ``vehicle_rows.map``.
        """
        n = len(t)
        t = np.asarray(t, float)
        if isinstance(self._rows, RowKernel):
            (out,) = self._rows(n, t, xs, zs, P)
        else:
            out = np.asarray(self._rows.map(n)(t, xs.T, zs.T, np.tile(P.reshape(-1, 1), (1, n)))).T
        k = np.cumsum([0, N_X, N_X, N_Q, N_S, 16, self.model.n_c, self.model.n_c])
        X, V, ddq, dds, lam, C, Cdot = (np.ascontiguousarray(out[:, a:b]) for a, b in zip(k[:-1], k[1:], strict=True))
        stats = {"max_position_residual": float(np.abs(C).max()) if n else 0.0,
                 "max_velocity_residual": float(np.abs(Cdot).max()) if n else 0.0,
                 "compiled": self._compiled}
        return SimulationResult(t=t, q=X[:, :N_Q], s=X[:, N_Q:], dq=V[:, :N_Q], ds=V[:, N_Q:],
                                ddq=ddq, dds=dds, lam=lam, stats=stats)

    def _salvage(self, state, t_chunk: float, dt: float, n: int, P: np.ndarray,
                 t_fail: float | None) -> SimulationResult | None:
        """The output rows of a failed chunk before the failure, by integrating the chunk again that far.

        IDAS is deterministic, so the same steps are taken up to the failure; when its failure time is not
        known, the largest successful number of rows is found by bisection.
        """
        def attempt(k):
            if k <= 0:
                return None
            try:
                with contextlib.redirect_stderr(io.StringIO()):
                    out = self.integrator(k, dt)(x0=state[0], z0=state[1], p=np.r_[t_chunk, P])
            except RuntimeError:
                return False
            tc = t_chunk + np.arange(1, k + 1) * dt
            return self._post_rows(tc, np.asarray(out["xf"]).T, np.asarray(out["zf"]).T, P)

        hi = n - 1
        if t_fail is not None:
            hi = min(hi, int(np.floor((t_fail - t_chunk) / dt - 1e-9)))
            got = attempt(hi)
            if got is not False:
                return got
            hi -= 1
        lo, best = 0, None
        while lo < hi:          # largest k in (lo, hi] that succeeds
            mid = (lo + hi + 1) // 2
            got = attempt(mid)
            if got is False:
                hi = mid - 1
            else:
                lo, best = mid, got
        return best


def _progress(done: int, total: int, wall: float) -> None:
    width = 30
    frac = done / total
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    sys.stderr.write(f"\r[{bar}] {100 * frac:5.1f}%  {wall:6.1f} s")
    sys.stderr.flush()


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
