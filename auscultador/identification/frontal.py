"""The whole-run normal equations eliminated front by front along the run (a frontal Cholesky in time).

The unknowns of :mod:`.problem` — a slip state per sample, the irregularity coefficients, the drifting biases'
steps and the dense border of sensor parameters — meet in residual blocks that each see one instant of the run.
Ordered along the track and stored as one band (:mod:`.banded`), the band is set by the densest stretch: every
slip state of the samples that fall in one knot span lies between two coefficients, so a standstill or a crawl
widens the band of the whole matrix (4 485 instead of 415 for a 20 s stop).

Here the run is cut into steps of a few samples ("clock" unknowns: the slip states, given a step each). Every
unknown is activated at the first step whose residuals see it and eliminated at the last one; the border stays to
the end. At each step the current front — the unknowns active then, a few slip states, the coefficients under the
vehicle and within the prior's reach, the drift steps, the border — is a small dense matrix: the step's residuals
are added, its finished unknowns eliminated (a dense Cholesky), and the Schur complement carried to the next step.
That is an exact Cholesky of the whole matrix in that elimination order; its fill never leaves the front, so
time and memory grow with the number of samples times the front (about 210) squared, however the samples fall
along the track. The posterior covariances the estimator needs (coefficient pairs within the basis' and the
prior's reach, the border's block) come from the same factor by a backward sweep (the Takahashi recursion on
fronts), posterior draws by back substitution.

Unknown ids are those of :class:`.problem.Layout` (band unknowns 0 … n_A − 1, then the border); the
right-hand sides and solutions at the interface are in the layout's position order, as the banded solver's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps
from scipy.linalg import blas, cho_solve, lapack
from threadpoolctl import threadpool_limits

from ..errors import AuscultadorError
from .banded import _ONE_THREAD
from .linearization import N_CHANNELS
from .problem import Blocks, BorderRows, Layout
from .spill import Spill

#: Knots of a margin coefficient step (only the prior sees them).
_MARGIN_KNOTS = 8
#: The integer type of the priors' entries' ids and steps.
_ID = np.int32


@dataclass
class _Step:
    """One step's elimination: the unknowns eliminated (ids, in the order of L11), the unknowns left in the front
    (ids, rows of L21) and the factor's blocks."""

    E: np.ndarray
    R: np.ndarray
    L11: np.ndarray
    L21: np.ndarray


class FrontalEquations(BorderRows):
    """The normal equations as contributions, each to be added at one step of the run.

    Replaces :class:`.problem.NormalEquations` (same ``add…`` methods): nothing is summed into a global matrix.
    Blocks that see a slip state (the sensor samples) are grouped by step as they are added — the dense JᵀJ of
    each step's blocks on the unknowns they touch — and kept in a :class:`.spill.Spill` (on disk for a long
    run), so that the blocks can be added section by section and dropped; the few others (the calibration
    section's pins) and the priors are grouped at the factorization, which adds everything front by front.

    Parameters
    ----------
    layout
        The unknowns' ids.
    clock
        (n_A,) the step of each band unknown that fixes one (the slip states), −1 for the others.
    """

    def __init__(self, layout: Layout, clock: np.ndarray):
        self.layout = layout
        self.n = layout.n_A + layout.n_bias
        self.clock = np.concatenate([np.asarray(clock, dtype=np.int64), np.full(layout.n_bias, -1)])
        big = np.iinfo(np.int64).max
        self._first = np.full(self.n, big)          # first and last step of a clocked block that sees each one
        self._last = np.full(self.n, -1)
        self._records = Spill(kind="normal_equations")     # per step: (ids, JᵀJ on them), possibly several
        self._index: dict[int, list[int]] = {}
        self.unclocked: list[Blocks] = []
        self.sparse: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []   # (row ids, col ids, values), both halves
        self.corner = np.zeros((layout.n_bias, layout.n_bias))
        self.g = np.zeros(self.n)
        self._data: dict = {}           # the elimination order: shared by copies, cleared by add()

    @property
    def bw(self) -> int:
        """The largest front of the last factorization (for the iteration record; 0 before one)."""
        return getattr(self, "_front_max", 0)

    def copy(self) -> FrontalEquations:
        """A copy that shares the data (never modified once added) and the elimination order, and copies what a
        prior adds."""
        out = FrontalEquations.__new__(FrontalEquations)
        # the same dict: one elimination order for this object and its copies (the amplitude sweeps factorize copies)
        out.__dict__.update(self.__dict__)
        out.sparse = list(self.sparse)
        out.corner = self.corner.copy()
        out.g = self.g.copy()
        return out

    def add(self, blocks: Blocks) -> None:
        """Residual blocks r − J δ (their JᵀJ and Jᵀr). A block that sees a slip state steps at the latest one
        it sees; blocks may come in any number of calls (a run's sections), in any order."""
        np.add.at(self.g, blocks.cols.ravel(), np.einsum("nrc,nr->nc", blocks.J, blocks.r).ravel())
        self._data = {}
        c = self.clock[blocks.cols]
        step = c.max(axis=1)
        clocked = step >= 0
        if not clocked.all():
            sel = ~clocked
            self.unclocked.append(Blocks(J=blocks.J[sel], r=blocks.r[sel], cols=blocks.cols[sel]))
        if not clocked.any():
            return
        J, cols, step = blocks.J[clocked], blocks.cols[clocked], step[clocked]
        rep = np.repeat(step, cols.shape[1])
        np.minimum.at(self._first, cols.ravel(), rep)
        np.maximum.at(self._last, cols.ravel(), rep)
        for t, ids, M in _group(J, cols, step):
            self._index.setdefault(t, []).append(self._records.append(ids, M))

    def add_precision(self, ids: np.ndarray, Q, current: np.ndarray) -> None:
        """A Gaussian prior ½ (x + δ)ᵀ Q (x + δ) on band unknowns ``ids`` (Q sparse) at values ``current``."""
        Qc = sps.coo_matrix(Q)
        # 32-bit ids: a 2 km run's priors hold millions of entries, kept until the factorization (their
        # ids count the unknowns, far below 2³¹)
        ids = np.asarray(ids).astype(_ID, copy=False)
        self.sparse.append((ids[Qc.row], ids[Qc.col], Qc.data.astype(float)))
        np.add.at(self.g, ids, -(Q @ np.asarray(current, dtype=float)))

    def rhs(self) -> tuple[np.ndarray, np.ndarray]:
        """The right-hand side (g, h) in the layout's position order, as :meth:`.problem.NormalEquations.matrices`."""
        lay = self.layout
        g = np.empty(lay.n_A)
        g[lay.position[:lay.n_A]] = self.g[:lay.n_A]
        return g, self.g[lay.n_A:].copy()

    # ---- the elimination order ------------------------------------------------------------------------------
    def _homes(self) -> tuple[np.ndarray, int]:
        """Each unknown's first step and the shift applied to the clock's steps: the clock's for the slip
        states, the first clocked block that sees it for the others; unseen band unknowns take the step of the
        last one seen before them in id order (coefficients and drift steps are numbered along the run)."""
        nA = self.layout.n_A
        big = np.iinfo(np.int64).max
        home = np.where(self.clock >= 0, self.clock, self._first)
        unseen = home == big
        filled = np.where(unseen, -1, home)
        filled[:nA] = np.maximum.accumulate(np.maximum(filled[:nA], 0))
        home = np.where(unseen, filled, home)
        # the coefficients only the prior sees (the basis' margins beyond the contacts, room for the encoder's
        # scale to move them) are stepped outwards from the seen ones, a few knots a step, the far ends
        # first and last: one front holding a long margin at once would be a large dense block
        lay = self.layout
        c0, c1 = 2 * lay.n_t, lay.extra0
        knot = (np.arange(c0, c1) - c0) // N_CHANNELS
        seen_c = ~unseen[c0:c1]
        if seen_c.any() and not seen_c.all():
            j_first, j_last = knot[seen_c].min(), knot[seen_c].max()
            hc = home[c0:c1]
            t_first, t_last = hc[seen_c].min(), hc[seen_c].max()
            before, after = ~seen_c & (knot < j_first), ~seen_c & (knot > j_last)
            hc[before] = t_first - -(-(j_first - knot[before]) // _MARGIN_KNOTS)
            hc[after] = t_last + -(-(knot[after] - j_last) // _MARGIN_KNOTS)
            home[c0:c1] = hc
        shift = -min(int(home[:nA].min(initial=0)), 0)
        home[:nA] += shift
        home[nA:] = 0                    # the border is in every front
        return home, shift

    def _order(self):
        """The elimination order, once per set of data: each unknown's home, first and last step (before the
        priors), the clock's shift and the unclocked blocks grouped by step."""
        if self._data:
            return self._data["order"]
        home, shift = self._homes()
        seen = self._last >= 0
        first = np.where(seen, np.minimum(self._first + shift, home), home)
        last = np.where(seen, np.maximum(self._last + shift, home), home)
        extra: dict[int, list] = {}
        for b in self.unclocked:
            step = home[b.cols].max(axis=1)
            rep = np.repeat(step, b.cols.shape[1])
            np.minimum.at(first, b.cols.ravel(), rep)
            np.maximum.at(last, b.cols.ravel(), rep)
            for t, ids, M in _group(b.J, b.cols, step):
                extra.setdefault(t, []).append((ids, M))
        self._data["order"] = (home, first, last, shift, extra)
        return self._data["order"]

    def _step_data(self, t: int, shift: int, extra: dict, records=None) -> list[tuple[np.ndarray, np.ndarray]]:
        """The data's (ids, JᵀJ) contributions to step ``t`` (read through ``records``, default the store)."""
        records = self._records if records is None else records
        out = [records[i] for i in self._index.get(t - shift, ())]
        return out + extra.get(t, [])

    # ---- factorization ----------------------------------------------------------------------------------------
    def factorize(self) -> FrontalSystem:
        """The frontal Cholesky factor of the whole matrix (data, priors, border)."""
        with threadpool_limits(**_ONE_THREAD):
            return self._factorize()

    def _factorize(self) -> FrontalSystem:
        home, first0, last0, shift, extra = self._order()
        n, nA = self.n, self.layout.n_A
        # in the entries' step type: ufunc.at with values of another type takes a casting path 20 times slower
        # (four passes over a 100 m run's 363 000 prior entries took 0.19 s a factorization, a quarter of it)
        first, last = first0.astype(_ID), last0.astype(_ID)
        if self.sparse:
            ri = np.concatenate([s[0] for s in self.sparse])
            ci = np.concatenate([s[1] for s in self.sparse])
        else:
            ri = ci = np.zeros(0, dtype=_ID)
        home_id = home.astype(_ID)          # the unknowns' steps: the entries' gathered in 32 bits too
        sstep = home_id[ri]
        np.maximum(sstep, home_id[ci], out=sstep)
        del home_id
        np.minimum.at(first, ri, sstep)
        np.maximum.at(last, ri, sstep)
        np.minimum.at(first, ci, sstep)
        np.maximum.at(last, ci, sstep)
        T = int(last.max(initial=0))
        last[nA:] = T
        first[nA:] = 0
        # the priors' entries put in step order one array at a time, the values only then gathered: a long run's
        # priors hold millions of entries, and all of them reordered at once were the iterations' peak
        order = np.argsort(sstep, kind="stable")
        sstep = sstep[order]
        ri = ri[order]
        ci = ci[order]
        vals = np.concatenate([s[2] for s in self.sparse])[order] if self.sparse else np.zeros(0)
        del order
        s_bounds = np.searchsorted(sstep, np.arange(T + 2))
        act_order = np.argsort(first, kind="stable")
        a_bounds = np.searchsorted(first[act_order], np.arange(T + 2))
        slot = np.full(n, -1, dtype=np.int64)
        front = np.zeros(0, dtype=np.int64)
        F = np.zeros((0, 0))
        factor = Spill(kind="factor")
        records = self._records.read_ahead()
        front_max = 0
        for t in range(T + 1):
            new = act_order[a_bounds[t]:a_bounds[t + 1]]
            S = np.concatenate([front, new])
            f = len(S)
            front_max = max(front_max, f)
            F2 = np.zeros((f, f))
            k = len(front)
            F2[:k, :k] = F
            slot[S] = np.arange(f)
            if t == 0 and self.corner.size:
                _scatter_add(F2, slot[nA:], self.corner)
            for ids, M in self._step_data(t, shift, extra, records):
                _scatter_add(F2, slot[ids], M)
            a, z = s_bounds[t], s_bounds[t + 1]
            if z > a:
                np.add.at(F2.ravel(), slot[ri[a:z]] * f + slot[ci[a:z]], vals[a:z])
            done = last[S] <= t
            iE, iR = np.flatnonzero(done), np.flatnonzero(~done)
            rows_E = F2[iE]
            L11, info = lapack.dpotrf(rows_E[:, iE], lower=1, clean=1, overwrite_a=1)
            if info:
                raise AuscultadorError(f"internal: the normal equations are not positive definite at step {t} "
                                       f"(front {f}, info {info})")
            L21 = _tri(L11, rows_E[:, iR]).T
            F = F2[iR][:, iR]
            F -= L21 @ L21.T
            # L11 (Fortran order from LAPACK) kept as its C-ordered transpose: no copy now, and read back its
            # transpose is Fortran-ordered again, which the triangular solves take as it is
            factor.append(S[iE], S[iR], L11.T, L21)
            slot[S] = -1
            front = S[iR]
        if front.size:
            raise AuscultadorError("internal: unknowns left in the front after the last step")
        self._front_max = front_max
        return FrontalSystem(self.layout, factor)


class FrontalSystem:
    """The frontal factor: solves, posterior draws, the border's covariance and the coefficients' covariances
    (the interface of :class:`.banded.BorderedBandedSystem`, in the layout's position order)."""

    def __init__(self, layout: Layout, factor: Spill):
        self.layout = layout
        self._factor = factor
        self.n = layout.n_A + layout.n_bias
        self._cov = None

    def _steps(self, reverse: bool = False):
        """The factor's steps, read one at a time (from disk for a long run)."""
        for record in self._factor.records(reverse):
            yield _step(record)

    def _solve_ids(self, g: np.ndarray, overwrite: bool = False) -> np.ndarray:
        """A⁻¹ g, g (n,) or (n, k) in id order (``overwrite``: in ``g``'s memory if it is a C-ordered float
        array)."""
        own = overwrite and g.dtype == np.float64 and g.flags.c_contiguous
        x = g if own else np.array(g, dtype=float, copy=True)
        for st in self._steps():
            y = _tri(st.L11, x[st.E])
            if st.R.size:
                x[st.R] -= st.L21 @ y
            x[st.E] = y              # L⁻¹ g, in place: each step's entries are written once, then read back
        for st in self._steps(reverse=True):
            y = x[st.E]
            rhs = y - st.L21.T @ x[st.R] if st.R.size else y
            x[st.E] = _tri(st.L11, rhs, trans=1)
        return x

    def solve_ids(self, g: np.ndarray, overwrite: bool = False) -> np.ndarray:
        """A⁻¹ g for right-hand sides g (n,) or (n, k) in id order (band unknowns, then the border); the
        solution in id order. ``overwrite``: solved in ``g``'s memory (a C-ordered float array; else a copy),
        so that a caller done with its right-hand sides holds one set of columns, not two (a 2 km run's σ draws:
        8 MB a column)."""
        with threadpool_limits(**_ONE_THREAD):
            return self._solve_ids(g, overwrite)

    def _back(self, w: np.ndarray) -> np.ndarray:
        """L⁻ᵀ w (id order), in ``w``'s memory: a draw from N(0, A⁻¹) when w ~ N(0, I). In place because each
        id is written once, at its own step, after the ids left in its front (eliminated later) are final."""
        for st in self._steps(reverse=True):
            rhs = w[st.E] - st.L21.T @ w[st.R] if st.R.size else w[st.E]
            w[st.E] = _tri(st.L11, rhs, trans=1)
        return w

    def solve(self, g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The solution (x in position order, y) for right-hand sides g (position order) and h (border)."""
        lay = self.layout
        with threadpool_limits(**_ONE_THREAD):
            gi = np.concatenate([np.asarray(g)[lay.position[:lay.n_A]], np.asarray(h)])
            x = self._solve_ids(gi, overwrite=True)
        return x[lay.order], x[lay.n_A:]

    def sample(self, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``k`` draws (x (n_A, k) in position order, y (m, k)) from N(0, A⁻¹)."""
        x = self.sample_ids(rng, k)
        return x[self.layout.order], x[self.layout.n_A:]

    def sample_ids(self, rng: np.random.Generator, k: int) -> np.ndarray:
        """``k`` draws from N(0, A⁻¹), (n, k) in id order, one set of columns alive (no copies into position
        order and back). Each draw takes its own ``n`` normals from ``rng`` in turn, so the draws are the same
        however many a call takes."""
        w = np.empty((self.n, k))
        for j in range(k):
            w[:, j] = rng.standard_normal(self.n)
        with threadpool_limits(**_ONE_THREAD):
            return self._back(w)

    def corner_covariance(self) -> np.ndarray:
        """(m, m) the border unknowns' posterior covariance (from the last front, where they are eliminated)."""
        lay = self.layout
        m = lay.n_bias
        if not m:
            return np.zeros((0, 0))
        last = _step(self._factor[len(self._factor) - 1])
        where = {int(i): p for p, i in enumerate(last.E)}
        idx = np.array([where[lay.n_A + b] for b in range(m)])
        # the last step eliminates everything left: its block of the inverse is (L11 L11ᵀ)⁻¹, exact for the
        # unknowns it holds (nothing is eliminated after them)
        Z = cho_solve((last.L11, True), np.eye(len(last.E)), check_finite=False)
        return Z[np.ix_(idx, idx)]

    def coefficient_covariance(self, reach: int, pairs: tuple[np.ndarray, np.ndarray] | None = None
                               ) -> CoefficientCovariance:
        """The posterior covariances of every coefficient pair of one channel up to ``reach`` knots apart (by a
        backward sweep over the fronts; cached), and of the unknown-id ``pairs`` (a, b) in the same sweep
        (``.pairs`` of the result: ``nan`` for a pair never in one front, which no prior or residual couples)."""
        stale = self._cov is None or self._cov.reach < reach
        if pairs is not None and not stale:
            have = self._cov.pair_ids
            stale = have is None or not (np.array_equal(have[0], pairs[0]) and np.array_equal(have[1], pairs[1]))
        if stale:
            with threadpool_limits(**_ONE_THREAD):
                self._cov = self._selected_inverse(max(reach, 0 if self._cov is None else self._cov.reach), pairs)
        return self._cov

    def _selected_inverse(self, reach: int, pairs: tuple[np.ndarray, np.ndarray] | None = None
                          ) -> CoefficientCovariance:
        """Takahashi's recursion, front by front from the last: with Z known on the unknowns left after step t
        (all eliminated later), Z[R, E] = −Z[R, R] L21 L11⁻¹ and Z[E, E] = L11⁻ᵀ (L11⁻¹ − L21ᵀ Z[R, E]).
        Z is exact on each front, so a pair is read at any step that eliminates one of it while the other is in
        the front."""
        lay = self.layout
        nb = lay.basis.n
        c0 = 2 * lay.n_t
        out = np.full((N_CHANNELS, reach + 1, nb), np.nan)
        pa = pb = pair_cov = None
        if pairs is not None:
            pa, pb = (np.asarray(p, dtype=np.int64) for p in pairs)
            pair_cov = np.full(len(pa), np.nan)
            in_e = np.zeros(self.n, dtype=bool)
        Z = np.zeros((0, 0))
        ids = np.zeros(0, dtype=np.int64)
        slot = np.full(self.n, -1, dtype=np.int64)
        for st in self._steps(reverse=True):
            e = len(st.E)
            Li = lapack.dtrtri(st.L11, lower=1)[0] if e else np.zeros((0, 0))
            if st.R.size:
                slot[ids] = np.arange(len(ids))
                pr = slot[st.R]
                slot[ids] = -1
                ZRR = Z[pr][:, pr]
                # the products with the triangular L11⁻¹ as such (BLAS dtrmm): half a full product's work
                ZRE = blas.dtrmm(-1.0, Li, ZRR @ st.L21, side=1, lower=1)
                ZEE = blas.dtrmm(1.0, Li, Li - st.L21.T @ ZRE, side=0, lower=1, trans_a=1)
                Z = np.empty((e + len(pr), e + len(pr)))
                Z[:e, :e] = ZEE
                Z[:e, :e] += ZEE.T
                Z[:e, :e] *= 0.5
                Z[:e, e:] = ZRE.T
                Z[e:, :e] = ZRE
                Z[e:, e:] = ZRR
            else:
                Z = Li.T @ Li
                Z = 0.5 * (Z + Z.T)
            ids = np.concatenate([st.E, st.R])
            self._extract(out, Z, ids, e, c0, lay.extra0, reach)
            if pa is not None and pa.size:
                in_e[st.E] = True
                sel = np.flatnonzero(in_e[pa] | in_e[pb])
                in_e[st.E] = False
                if sel.size:
                    slot[ids] = np.arange(len(ids))
                    ia, ib = slot[pa[sel]], slot[pb[sel]]
                    slot[ids] = -1
                    both = (ia >= 0) & (ib >= 0)
                    pair_cov[sel[both]] = Z[ia[both], ib[both]]
        if np.isnan(out[:, 0]).any():
            raise AuscultadorError("internal: a coefficient's variance was not reached by the backward sweep")
        return CoefficientCovariance(out, reach, pair_cov, None if pa is None else (pa, pb))

    @staticmethod
    def _extract(out: np.ndarray, Z: np.ndarray, ids: np.ndarray, e: int, c0: int, c1: int, reach: int) -> None:
        """Copy the coefficient pairs (one eliminated at this step, the other in the front) into ``out``."""
        is_c = (ids >= c0) & (ids < c1)
        ce = np.flatnonzero(is_c[:e])
        if not ce.size:
            return
        ca = np.flatnonzero(is_c)
        ja, cha = np.divmod(ids[ce] - c0, N_CHANNELS)
        jb, chb = np.divmod(ids[ca] - c0, N_CHANNELS)
        d = jb[None, :] - ja[:, None]
        ok = (cha[:, None] == chb[None, :]) & (np.abs(d) <= reach)
        r, c = np.nonzero(ok)
        lo = np.minimum(ja[r], jb[c])
        out[cha[r], np.abs(d[r, c]), lo] = Z[ce[r], ca[c]]


def _step(record: tuple) -> _Step:
    """A factor record (E, R, L11ᵀ, L21) as its step."""
    E, R, L11T, L21 = record
    return _Step(E, R, L11T.T, L21)


def _tri(L: np.ndarray, b: np.ndarray, trans: int = 0) -> np.ndarray:
    """L⁻¹ b (``trans`` 1: L⁻ᵀ b), L lower triangular: LAPACK's dtrtrs without scipy's checks, which cost ten
    times the solve of a front's few dozen unknowns (a factor's solve is thousands of them)."""
    if not b.size:
        return np.zeros(b.shape)             # LAPACK calls an empty side an illegal argument
    x, info = lapack.dtrtrs(L, b, lower=1, trans=trans)
    if info:
        raise AuscultadorError(f"internal: a singular factor block (dtrtrs info {info})")
    return x


def _scatter_add(F: np.ndarray, loc: np.ndarray, M: np.ndarray) -> None:
    """F[loc, loc] += M (``loc`` distinct), row by row through one (len(loc), F's width) scratch: five times
    faster than the same through ``np.ix_`` on a front of 214."""
    rows = np.zeros((len(loc), F.shape[1]))
    rows[:, loc] = M
    F[loc] += rows


def _group(J: np.ndarray, cols: np.ndarray, step: np.ndarray):
    """Per step of the blocks: (step, the ids its blocks touch, the dense Σ JᵀJ on them).

    A step's blocks share most of their columns (the coefficients under the vehicle, the border), so their
    rows are scattered into one dense matrix A on the step's ids and Σ JᵀJ = AᵀA is one matrix product; blocks
    whose columns repeat an id (none of :func:`.problem.sample_blocks`') are summed block by block instead.
    """
    order = np.argsort(step, kind="stable")
    bounds = np.flatnonzero(np.diff(step[order])) + 1
    srt = np.sort(cols, axis=1)
    distinct = bool(np.all(srt[:, 1:] != srt[:, :-1]))
    n_rows = J.shape[1]
    r_idx = np.arange(n_rows)[None, :, None]
    for sel in np.split(order, bounds):
        if not sel.size:
            continue
        c = cols[sel]
        ids, loc = np.unique(c, return_inverse=True)
        loc = loc.reshape(c.shape)
        m = len(ids)
        if distinct:
            A = np.zeros((len(sel), n_rows, m))
            A[np.arange(len(sel))[:, None, None], r_idx, loc[:, None, :]] = J[sel]
            A = A.reshape(-1, m)
            M = A.T @ A
        else:
            P = np.matmul(J[sel].transpose(0, 2, 1), J[sel])
            M = np.bincount((loc[:, :, None] * m + loc[:, None, :]).ravel(), P.ravel(),
                            minlength=m * m).reshape(m, m)
        yield int(step[sel[0]]), ids, M


@dataclass
class CoefficientCovariance:
    """Posterior covariances of coefficient pairs of one channel: ``cov[c, d, j]`` = Σ(j, j + d), d ≤ reach."""

    cov: np.ndarray
    reach: int
    pairs: np.ndarray | None = None                             # the covariances of ``pair_ids``
    pair_ids: tuple[np.ndarray, np.ndarray] | None = None       # (a, b) unknown ids

    def __call__(self, ja: np.ndarray, jb: np.ndarray, channel: int) -> np.ndarray:
        ja, jb = np.asarray(ja), np.asarray(jb)
        d = np.abs(jb - ja)
        if d.max(initial=0) > self.reach:
            raise AuscultadorError("internal: a covariance beyond the reach of the selected inverse was asked for")
        out = self.cov[channel, d, np.minimum(ja, jb)]
        if np.isnan(out).any():
            raise AuscultadorError("internal: a covariance of two coefficients never in one front was asked for")
        return out
