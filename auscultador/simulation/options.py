"""The integration settings of a run: :class:`SolverOptions`."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SolverOptions:
    """Integration settings.

    Attributes
    ----------
    rtol, atol
        IDAS tolerances of the differential states (atol in m and m/s). The defaults keep the
        coordinates within ~4e-6 m/rad of a run at rtol 1e-9 (benchmarks/simulate.py measures it); the
        constraints hold to ~1e-13 whatever the tolerance.
    atol_algebraic
        Tolerance of the algebraic states: the position/velocity residual level.
    chunk
        Output rows per integrator call: a failure loses at most one chunk. A chunk's output rows are computed
        while IDAS integrates the next, and a run longer than one chunk ends on a chunk of ``2 * chunk // 5`` rows
        (:func:`~auscultador.simulation.chunks.chunk_plan`); each chunk restarts IDAS (a few ms).
    independent
        Indices in x = [q; s] of the coordinates integrated as differential states (default: the model's
        ``independent``, i.e. yS, plus sT for an undriven model).
    max_order
        Maximum BDF order.
    compiled
        Compile the DAE residual and the output rows to C, cached on disk (:mod:`auscultador.simulation.compiled`;
        the residual's forward derivative, for ``jacobian="ad"``, only when asked for). ``None``: when a C compiler
        is available. Compiled once per vehicle (and package version), never per track: the track enters as
        a data table (:mod:`auscultador.track.tables`).
    jacobian
        How IDAS's iteration matrix is formed when compiled: ``"fd"`` (default) by forward differences of the
        compiled residual (one residual evaluation per state), ``"ad"`` by forward AD through the compiled
        derivative (one derivative evaluation per state, each about three residuals: the linear solves are
        differentiated). The matrix only drives Newton's iteration, so the solution and its accuracy are the
        same (benchmarks/simulate.py); interpreted runs always use AD.
    physical_check
        ``"error"`` (default): a wheel lifting off (a vertical contact force, from the multipliers, turning
        tensile) or the support wheel slipping more than ``max_slip`` stops the run with a
        :class:`~auscultador.errors.SimulationError`; ``"warn"``: a :class:`PhysicalWarning` and the run goes
        on; ``"off"``.
    max_slip
        Bound of the support wheel's lateral slip |yS|, m.
    force_tolerance
        A vertical contact force below ``−force_tolerance`` (N) is a lift-off.
    hold_at_rest
        Where the prescribed advance stands still, rows are held instead of integrated once the vehicle has
        settled (every coordinate's rate and acceleration within ``atol``): the state is then an equilibrium
        that only its own decay, already below what IDAS resolves, would move
        (:func:`~auscultador.simulation.chunks.rest_spans`). A standstill of minutes costs what its first
        seconds cost.
    """

    rtol: float = 1e-5
    atol: float = 1e-7
    atol_algebraic: float = 1e-11
    chunk: int = 2500
    independent: tuple[int, ...] | None = None
    max_order: int = 5
    max_num_steps: int = 200000
    nonlin_conv_coeff: float = 0.33
    compiled: bool | None = None
    jacobian: str = "fd"
    physical_check: str = "error"
    max_slip: float = 0.02
    force_tolerance: float = 1e-6
    hold_at_rest: bool = True
