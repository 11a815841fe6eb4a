"""A run's chunk loop: IDAS integrates the output grid chunk by chunk while a worker thread computes the previous
chunk's output rows; the failure paths (IDAS failing, a wheel lifting off) and their partial results.

Chunk k+1 starts from chunk k's last row put back on the constraint manifold: that one row is post-processed at
once, and chunk k's rows are computed by a worker thread while IDAS integrates chunk k+1 (both IDAS and the
compiled row loop run with the GIL released). The rows are taken in order, each chunk's before anything of the
next, so a run gives the same rows, warnings and errors as if each chunk were post-processed before the next were
integrated; a chunk integrated beyond a lift-off is discarded. Interpreted runs post-process each chunk at once
(their MX functions share evaluation memory, so they are not called from two threads).

Where the prescribed advance stands still, the vehicle settles onto an equilibrium in a few seconds (its slowest
mode, the support wheel's slip, relaxes in about 1.3 s on the thesis's vehicle); once every rate and acceleration is
within the integration's tolerance, the standstill's remaining rows are that state held, not integrated
(``SolverOptions.hold_at_rest``).
"""

from __future__ import annotations

import contextlib
import io
import sys
import time
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..errors import SimulationError
from .diagnosis import PhysicalWarning, idas_failure_time, idas_reason, likely_cause, physical_violation, state_summary
from .results import SimulationResult, concat_results, first_rows

if TYPE_CHECKING:
    from .simulator import Simulator

#: A standstill of the prescribed advance: speed (m/s), acceleration (m/s²) and travel (m) within these, for at
#: least ``REST_MIN_TIME`` s (:func:`rest_spans`). The acceleration's bound is the loosest: a smoothed encoder
#: standing at 250 m reads 1.3e-9 m/s² of rounding (the speed, 4e-11 m/s).
REST_SPEED, REST_ACCELERATION, REST_TRAVEL, REST_MIN_TIME = 1e-9, 1e-6, 1e-9, 2.0
#: At rest, seconds integrated between checks of whether the vehicle has settled.
SETTLE_CHECK = 2.0

LIFT_OFF_HINT = ("the run is not physically possible as modelled (bilateral contacts cannot pull); the rows up to "
                 "that time are in the error's 'partial' result; SolverOptions(physical_check='warn') (CLI: "
                 "--allow-lift-off) continues")


def integrate(F: ca.Function, state: tuple[np.ndarray, np.ndarray], p: np.ndarray, n: int
              ) -> tuple[np.ndarray, np.ndarray, int]:
    """IDAS's states ``(n, n_x)``, ``(n, n_z)`` on the grid of integrator ``F`` from ``state = (x0, z0)``, and its
    number of steps.

    Evaluated on numpy buffers (``Function.buffer``): no DM conversion of the inputs or of the ``n`` rows. Any
    other callable with an integrator's keywords (a test's stand-in) is called as one.

    Raises
    ------
    RuntimeError
        If IDAS fails (CasADi's message).
    """
    if not isinstance(F, ca.Function):
        out = F(x0=state[0], z0=state[1], p=p)
        return np.asarray(out["xf"]).T, np.asarray(out["zf"]).T, 0
    fb, evaluate = F.buffer()
    x0, z0, p = (np.ascontiguousarray(a, dtype=float) for a in (state[0], state[1], p))
    xs, zs = np.empty((n, x0.size)), np.empty((n, z0.size))
    for name, a in (("x0", x0), ("z0", z0), ("p", p)):
        fb.set_arg(F.index_in(name), memoryview(a))
    fb.set_res(F.index_out("xf"), memoryview(xs))   # column-major (n_x, n) is row-major (n, n_x)
    fb.set_res(F.index_out("zf"), memoryview(zs))
    evaluate()
    if fb.ret():
        raise RuntimeError(f"{F.name()} returned {fb.ret()}")
    return xs, zs, int(fb.stats().get("nsteps", 0))


def chunk_plan(n_total: int, chunk: int, tail: int | None = None) -> list[int]:
    """Rows per integrator call: ``chunk`` at most, and a run longer than one chunk ends on a short chunk of
    ``tail`` rows (default ``2 * chunk // 5``), so that the rows computed after IDAS's last step are few.

    The tail's rows are the only ones not overlapped with integration; the chunk before it must take IDAS longer
    than the worker takes for the rows of the one before (rows cost ~0.4 of IDAS per output time, one thread):
    2500 rows, then 1500, then 1000 on the default 50 s run. Each extra chunk costs one IDAS restart (a few ms:
    BDF starts again at order 1).
    """
    chunk = max(1, int(chunk))
    tail = 2 * chunk // 5 if tail is None else int(tail)
    if n_total <= chunk:
        return [n_total] if n_total > 0 else []
    tail = tail if 0 < tail < chunk else 0
    body = n_total - tail
    return [chunk] * (body // chunk) + ([body % chunk] if body % chunk else []) + ([tail] if tail else [])


def rest_spans(advance: np.ndarray, dt: float, min_time: float = REST_MIN_TIME) -> list[tuple[int, int]]:
    """Stretches ``[i, j)`` of output rows where the prescribed advance stands still: its speed and acceleration
    within :data:`REST_SPEED` and :data:`REST_ACCELERATION` and its position within :data:`REST_TRAVEL` of the
    stretch's first, for ``min_time`` s or more. ``advance`` (n, 3): [s_V, v_V, a_V] at the rows.

    The bounds are tight: an advance that creeps, however slowly, is integrated (the smoothed encoder of a
    standstill is flat to ~1e-12 m/s inside it)."""
    s, v, a = np.asarray(advance, dtype=float).T
    still = (np.abs(v) <= REST_SPEED) & (np.abs(a) <= REST_ACCELERATION)
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    out = []
    for i, j in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        if (j - i) * dt >= min_time and float(np.ptp(s[i:j])) <= REST_TRAVEL:
            out.append((int(i), int(j)))
    return out


def _done(value) -> Future:
    f: Future = Future()
    f.set_result(value)
    return f


class ChunkLoop:
    """One run of a :class:`~auscultador.simulation.simulator.Simulator` from a consistent state, chunk by chunk.

    Parameters
    ----------
    sim
        The simulator (its integrators, output rows and options).
    P
        The track parameter of the residual.
    dt
        Output interval, s.
    wall0
        ``time.perf_counter()`` at the run's start (its wall time).
    progress
        Draw a progress bar on stderr.
    """

    #: Post-process in a worker thread while IDAS integrates (compiled runs); ``False``: each chunk at once, every
    #: thread (what the benchmark compares against).
    overlap = True
    #: Rows of a run's last chunk (``None``: :func:`chunk_plan`'s default).
    tail: int | None = None

    def __init__(self, sim: Simulator, P: np.ndarray, dt: float, wall0: float, progress: bool = False):
        self.sim, self.P, self.dt, self.wall0, self.progress = sim, P, dt, wall0, progress
        self.rows: list[SimulationResult] = []
        self.steps, self.n_rows, self.n_total, self.held = 0, 0, 0, 0
        self.timing = {"integrate": 0.0, "post": 0.0, "post_wait": 0.0}
        self.warned: set[str] = set()

    def run(self, t0: float, n_total: int, state: tuple[np.ndarray, np.ndarray]) -> SimulationResult:
        """The rows at ``t0`` and the ``n_total`` output times after it, from IDAS's ``state = (x, z)`` at ``t0``.

        Where the prescribed advance stands still (:func:`rest_spans`, with ``SolverOptions.hold_at_rest``),
        the run is integrated :data:`SETTLE_CHECK` s at a time until the vehicle has settled (:meth:`_settled`),
        and the rest of the standstill's rows are that state held; IDAS starts again from it where the vehicle
        drives off.

        Raises
        ------
        SimulationError
            As :meth:`Simulator.run`.
        """
        self.n_total = n_total
        last = self._post(np.array([t0]), state[0][None, :], state[1][None, :])[0]
        self.rows.append(last)
        done, pending = 0, None
        pool = ThreadPoolExecutor(1, thread_name_prefix="auscultador-rows") \
            if self.sim._compiled and self.overlap else None
        settle = max(1, int(round(SETTLE_CHECK / self.dt)))
        try:
            for n_seg, at_rest in self._segments(t0, n_total):
                plan = chunk_plan(n_seg, self.sim.options.chunk, self.tail) if not at_rest else None
                left = n_seg
                while left > 0:
                    hold = at_rest and self._settled(last)
                    n = left if hold else plan.pop(0) if plan is not None else min(settle, left)
                    # times from the start, not a running sum: the same times however the run is cut
                    tc = t0 + (done + np.arange(n + 1)) * self.dt
                    if hold:
                        state, pending, last = self._hold(last, tc, pending)
                    else:
                        state, pending, last = self._step(state, tc, pending, pool, done + n >= n_total)
                    done += n
                    left -= n
            self._collect(pending)
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
            if self.progress:
                sys.stderr.write("\n")
        return self._result()

    def _segments(self, t0: float, n_total: int) -> list[tuple[int, bool]]:
        """The output rows as ``(rows, at_rest)`` stretches, in order (one moving stretch without standstills)."""
        if not self.sim.options.hold_at_rest or n_total < 2:
            return [(n_total, False)] if n_total > 0 else []
        advance = self.sim.model.track.advance_at(t0 + np.arange(1, n_total + 1) * self.dt)
        out, at = [], 0
        for i, j in rest_spans(advance, self.dt):
            if i > at:
                out.append((i - at, False))
            out.append((j - i, True))
            at = j
        if at < n_total:
            out.append((n_total - at, False))
        return out

    def _settled(self, row: SimulationResult) -> bool:
        """Whether the vehicle in the last row ``row`` is at rest: every coordinate's rate and acceleration within
        the integration's ``atol`` (what is left of its decay, IDAS would not resolve)."""
        tol = self.sim.options.atol
        return all(float(np.abs(getattr(row, k)[-1]).max(initial=0.0)) <= tol for k in ("dq", "ds", "ddq", "dds"))

    def _step(self, state, tc: np.ndarray, pending: Future | None, pool, final: bool):
        """Integrate from ``state`` at ``tc[0]`` to the rows at ``tc[1:]``: the restart state, the chunk's pending
        rows and its last row (put back on the constraint manifold; ``None`` after the run's last chunk)."""
        t_chunk, tc, n = float(tc[0]), tc[1:], len(tc) - 1
        out, failure = self._integrate(state, t_chunk, n)
        self._collect(pending)          # chunk k's rows before anything of chunk k+1
        if failure is not None:
            raise self._idas_failure(state, t_chunk, n, *failure)
        xs, zs = out
        if final:
            return state, _done(self._post(tc, xs, zs)), None     # the last chunk: every thread
        # restart from the chunk's last row put back on the constraint manifold (IDAS output between
        # steps is interpolated); a consistent start needs no IDACalcIC, which can fail in a curve
        last = self._post(tc[-1:], xs[-1:], zs[-1:])[0]
        state = self.sim._reduced(np.r_[last.q[-1], last.s[-1]], np.r_[last.dq[-1], last.ds[-1]], tc[-1], self.P)
        pending = _done(self._post(tc, xs, zs)) if pool is None else pool.submit(self._post, tc, xs, zs, 1)
        return state, pending, last

    def _hold(self, last: SimulationResult, tc: np.ndarray, pending: Future | None):
        """The rows at ``tc[1:]`` holding the settled row ``last`` (at ``tc[0]``): the restart state, nothing
        pending, the last held row."""
        self._collect(pending)
        tc, n = tc[1:], len(tc) - 1
        rows = {k: np.repeat(getattr(last, k)[-1:], n, axis=0) for k in ("q", "s", "dq", "ds", "ddq", "dds", "lam")}
        part = SimulationResult(t=tc, **rows, stats=dict(last.stats))
        self._collect(_done((part, 0.0)))
        self.held += n
        held = SimulationResult(**{k: getattr(part, k)[-1:] for k in ("t", "q", "s", "dq", "ds", "ddq", "dds",
                                                                       "lam")}, stats=dict(last.stats))
        state = self.sim._reduced(np.r_[held.q[-1], held.s[-1]], np.r_[held.dq[-1], held.ds[-1]], tc[-1], self.P)
        return state, None, held

    # ---- steps --------------------------------------------------------------------------------------------------
    def _integrate(self, state, t_chunk: float, n: int):
        """``((xs, zs), None)``, or ``(None, (CasADi's message, IDAS's own messages))`` if IDAS fails."""
        F = self.sim.integrator(n, self.dt)
        said = io.StringIO()
        ti = time.perf_counter()
        try:
            with contextlib.redirect_stderr(said):     # IDAS's own messages carry its failure time
                xs, zs, steps = integrate(F, state, np.r_[t_chunk, self.P], n)
        except RuntimeError as exc:
            return None, (str(exc), said.getvalue())
        finally:
            self.timing["integrate"] += time.perf_counter() - ti
        self.steps += steps
        return (xs, zs), None

    def _post(self, t: np.ndarray, xs: np.ndarray, zs: np.ndarray, threads: int | None = None
              ) -> tuple[SimulationResult, float]:
        """The output rows of IDAS's states and the seconds they took (runs in the worker thread)."""
        tp = time.perf_counter()
        part = self.sim._post_rows(t, xs, zs, self.P, threads=threads)
        return part, time.perf_counter() - tp

    def _collect(self, pending: Future | None) -> None:
        """Take a chunk's rows: the physical checks (an error, or a warning once per kind), then keep them."""
        if pending is None:
            return
        tw = time.perf_counter()
        part, seconds = pending.result()
        self.timing["post_wait"] += time.perf_counter() - tw
        self.timing["post"] += seconds
        options = self.sim.options
        violation = physical_violation(part, options, self.sim.model)
        if violation is not None:
            i, message = violation
            if options.physical_check == "error":
                raise self._fail(message, float(part.t[i]), LIFT_OFF_HINT, extra=first_rows(part, i + 1))
            kind = message.split(" ")[0]
            if options.physical_check == "warn" and kind not in self.warned:
                self.warned.add(kind)
                warnings.warn(message, PhysicalWarning, stacklevel=5)   # the caller of Simulator.run
        self.rows.append(part)
        self.n_rows += len(part)
        if self.progress:
            _progress(self.n_rows - 1, self.n_total, time.perf_counter() - self.wall0)

    def _idas_failure(self, state, t_chunk: float, n: int, message: str, said: str) -> SimulationError:
        """The error of a chunk IDAS failed on, with the rows before the failure salvaged."""
        t_rel = idas_failure_time(said)
        t_fail = None if t_rel is None else t_chunk + t_rel
        t_fail_known = t_fail is not None
        salvage = self._salvage(state, t_chunk, n, t_fail)
        if salvage is not None:
            self.rows.append(salvage)
        last = concat_results(self.rows)
        if t_fail is None:
            t_fail = float(last.t[-1])
        where = "IDAS's own failure time" if t_fail_known else "last output time reached"
        text = f"{idas_reason(message + said)}; {where}; last good row t = {last.t[-1]:.6g} s: {state_summary(last)}"
        return self._fail(text, t_fail, likely_cause(self.sim.model, last, t_fail))

    def _fail(self, message: str, t_fail: float, hint: str, extra: SimulationResult | None = None
              ) -> SimulationError:
        partial = concat_results(self.rows + ([extra] if extra is not None else []))
        partial.stats.update(wall_time=time.perf_counter() - self.wall0, steps=self.steps, failed=True,
                             t_fail=t_fail, compiled=self.sim._compiled)
        return SimulationError(message, t_fail=t_fail, partial=partial, hint=hint)

    def _salvage(self, state, t_chunk: float, n: int, t_fail: float | None) -> SimulationResult | None:
        """The output rows of a failed chunk before the failure, by integrating the chunk again that far.

        IDAS is deterministic, so the same steps are taken up to the failure; when its failure time is not
        known, the largest successful number of rows is found by bisection.
        """
        dt = self.dt

        def attempt(k):
            if k <= 0:
                return None
            try:
                with contextlib.redirect_stderr(io.StringIO()):
                    xs, zs, _ = integrate(self.sim.integrator(k, dt), state, np.r_[t_chunk, self.P], k)
            except RuntimeError:
                return False
            return self._post(t_chunk + np.arange(1, k + 1) * dt, xs, zs)[0]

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

    def _result(self) -> SimulationResult:
        sim = self.sim
        result = concat_results(self.rows)
        result.stats.update(wall_time=time.perf_counter() - self.wall0, steps=self.steps, failed=False,
                            held_rows=self.held,
                            integrate_time=self.timing["integrate"], post_time=self.timing["post"],
                            post_wait_time=self.timing["post_wait"], build_time=sim.build_time,
                            compile_time=sim.compile_time)
        return result


def _progress(done: int, total: int, wall: float) -> None:
    width = 30
    frac = done / total
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    sys.stderr.write(f"\r[{bar}] {100 * frac:5.1f}%  {wall:6.1f} s")
    sys.stderr.flush()
