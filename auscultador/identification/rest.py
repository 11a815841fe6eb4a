"""Samples at rest condensed: a standstill costs what a few samples cost, not what its thousands would.

At rest the vehicle's state does not change, so consecutive samples have the same linearization: the same
sensor Jacobian rows, the same slip dynamics, the same coefficients under the contacts. Such samples are
gathered in groups (:class:`RestGroups`), each inside one drift step (:mod:`.drift`: a group sees one bias
step) and at most ``GROUP_TIME`` long, and each group becomes one *node* of the estimation problem
(:func:`.problem.sample_blocks` with :func:`.problem.group_dynamics`), linearized at one of its samples:

- one slip state z, at the group's first sample;
- per channel, the group's sensor residuals r_k with weights w_k enter as one row: the weighted mean
  r̄ = Σ w_k² r_k / Σ w_k² with weight W = √(Σ w_k²). With equal Jacobian rows h this is exact:
  Σ w_k² (r_k − h z_k …)² = W² (r̄ − h z̄ …)² + terms in the slip's wander within the group alone;
- the slip is not frozen: at rest it still moves (its slow mode relaxes in about a second on the thesis's
  vehicle, and the process noise σ_acc drives it), so the group's sensor rows see its *mean* slip z̄, carried
  exactly from z through the group's own dynamics, the next node's state is reached over every interval in
  between, and the process noise inside the group — which moves both z̄ and that state — whitens the node's
  ten rows together. What is dropped is only what the data say about the slip's wander inside a group
  (1 s: σ within 0.3 % of the sample-by-sample problem's on a 3 s standstill, 2 s: 1.2 %).

A moving sample is a node of its own, so with no standstill nothing changes. Rest is read from the encoder's
smoothed jet, which is what drives the nominal run: speed and acceleration near zero and the advance within
``REST_TRAVEL`` of the group's first sample. Each original sample's residual after a step (for the robust
loss's reweighting, the fit statistics and :mod:`.coloured`) is rebuilt from its own residual and its node's
step (:meth:`RestGroups.expand_post`, :meth:`RestGroups.expand_blocks`).

The banded solver (:mod:`.banded`) would still see every group's slip state and every drift step of a
standstill next to the same coefficients, so its band would grow by 9 unknowns per 2 s of rest: for it they are
eliminated beforehand (:class:`Elimination`, exact). The frontal solver (:mod:`.frontal`) needs nothing more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coloured import add_transpose_product
from .problem import Blocks

#: Rest: the smoothed encoder's speed (m/s) and acceleration (m/s²) below these, and a group's advance within
#: ``REST_TRAVEL`` m of its first sample (1e-5 m moves a contact by 4e-4 of a 25 mm knot span).
REST_SPEED, REST_ACCELERATION, REST_TRAVEL = 1e-4, 1e-3, 1e-5
#: Longest group, s.
GROUP_TIME = 1.0


@dataclass(frozen=True)
class RestGroups:
    """Which samples form one node of the problem.

    Attributes
    ----------
    node
        (n,) each sample's node (non-decreasing, consecutive samples of a node are consecutive).
    rep
        (m,) the sample each node is linearized at and its slip state is at (its first).
    count
        (m,) samples per node.
    """

    node: np.ndarray
    rep: np.ndarray
    count: np.ndarray

    @classmethod
    def identity(cls, n: int) -> RestGroups:
        """Every sample a node of its own (no condensation)."""
        k = np.arange(n)
        return cls(node=k, rep=k, count=np.ones(n, dtype=np.int64))

    @classmethod
    def from_advance(cls, t: np.ndarray, jet: np.ndarray, step: np.ndarray | None = None,
                     group_time: float = GROUP_TIME, travel: float = REST_TRAVEL, speed: float = REST_SPEED,
                     acceleration: float = REST_ACCELERATION) -> RestGroups:
        """Groups of consecutive samples at rest.

        Parameters
        ----------
        t
            (n,) sample times, s.
        jet
            (n, 3) the advance and its first two time derivatives (the smoothed encoder's, as it drives the
            nominal run), m, m/s, m/s².
        step
            (n,) each sample's drift step (:class:`.drift.DriftSteps`), or ``None``: a group stays inside one.
        group_time, travel, speed, acceleration
            Longest group (s), largest advance within a group (m), and the speed and acceleration below which
            a sample is at rest.

        The first sample stays a node of its own (the initial slip's pin is on it).
        """
        t = np.asarray(t, dtype=float)
        n = len(t)
        if n < 3:
            return cls.identity(n)
        s, v, a = np.asarray(jet, dtype=float).T
        still = (np.abs(v) < speed) & (np.abs(a) < acceleration)
        still[0] = False
        step = np.zeros(n, dtype=np.int64) if step is None else np.asarray(step)
        first = np.ones(n, dtype=bool)              # sample starts a new node
        # only stretches of rest need the (sequential) grouping: everything else is a node per sample
        idx = np.flatnonzero(still)
        if idx.size:
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
            for run in runs:
                k0 = run[0]
                for k in run[1:]:
                    if (step[k] == step[k0] and t[k] - t[k0] < group_time - 1e-9
                            and abs(s[k] - s[k0]) < travel):
                        first[k] = False
                    else:
                        k0 = k
        node = np.cumsum(first) - 1
        return cls(node=node, rep=np.flatnonzero(first), count=np.bincount(node).astype(np.int64))

    @property
    def n_nodes(self) -> int:
        return len(self.rep)

    @property
    def condensed(self) -> bool:
        """Whether any node holds more than one sample."""
        return len(self.rep) < len(self.node)

    def condense(self, residual: np.ndarray, weights: np.ndarray, J: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The nodes' rows: weighted mean residual (m, 8), weight √(Σ w²) (m, 8), and the weighted mean of
        per-sample Jacobian rows ``J`` (n, 8, k) (the sensor model's, which lags may still move at the start of
        a standstill) (m, 8, k), as a :class:`NodeJacobian` (rows made on indexing). ``residual`` (n, 8)
        unweighted, ``weights`` (n, 8) 1/σ."""
        if not self.condensed:
            return residual, weights, J
        m = self.n_nodes
        w2 = weights**2
        W2 = _sum_by(self.node, w2, m)
        safe = np.where(W2 > 0, W2, 1.0)
        r = _sum_by(self.node, w2 * residual, m) / safe
        return r, np.sqrt(W2), NodeJacobian(self, J, w2, W2, self.uniform(J))

    def uniform(self, J) -> np.ndarray:
        """(m,) the nodes all of whose samples have the same rows of ``J`` (n, 8, k) (a settled standstill's,
        whose nominal rows are held): their mean row is any one's, and nothing is left to spread."""
        if hasattr(J, "same_as_previous"):
            same = J.same_as_previous()
        else:
            J = np.asarray(J)
            same = np.r_[False, np.all((J[1:] == J[:-1]).reshape(len(J) - 1, -1), axis=1)] if len(J) else \
                np.zeros(0, dtype=bool)
        same = same.copy()
        same[self.rep] = True                   # a node's first sample has nothing before it to equal
        return (_sum_by(self.node, same.astype(np.int64), self.n_nodes) == self.count) & (self.count > 1)

    def spread_rows(self, residual: np.ndarray, weights: np.ndarray, J: np.ndarray, r_node: np.ndarray,
                    J_node: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the nodes' mean rows leave out of the grouped samples' rows on the border unknowns ``J`` (the
        sensor model's parameters, whose rows the lags still move at the start of a standstill): rows
        w_k (J_k − J̄) with residuals w_k (r_k − r̄), (rows, k) and (rows,). With them the grouped samples' data
        are exact on those unknowns: Σ w_k² (r_k − J_k δ)² = W² (r̄ − J̄ δ)² + Σ w_k² (r_k − r̄ − (J_k − J̄) δ)²,
        the cross term vanishing as J̄ and r̄ are the w²-weighted means."""
        k = J.shape[2]
        grouped = self.count[self.node] > 1
        if isinstance(J_node, NodeJacobian):
            grouped &= ~J_node.uniform[self.node]          # equal rows: w_k (J_k − J̄) is zero
        if not grouped.any():
            return np.zeros((0, k)), np.zeros(0)
        node = self.node[grouped]
        w = weights[grouped]
        dJ = (J[grouped] - J_node[node]) * w[:, :, None]
        dr = (residual[grouped] - r_node[node]) * w
        keep = np.abs(dJ).max(axis=2) > 0
        return dJ[keep], dr[keep]

    def node_rows(self, x: np.ndarray) -> np.ndarray:
        """Per-sample ``x`` (n, …) at the nodes' representatives (m, …)."""
        return x if not self.condensed else x[self.rep]

    def expand_post(self, post: np.ndarray, r_node: np.ndarray, residual: np.ndarray, weights: np.ndarray,
                    rows: NodeRows, J: np.ndarray | None = None, J_node: np.ndarray | None = None,
                    d_border: np.ndarray | None = None) -> np.ndarray:
        """(n, 8) each sample's weighted residual after the step, from the nodes' whitened ``post`` (m, 8) and
        whitened rows ``r_node`` (m, 8) (so J δ = r_node − post), the samples' own ``residual`` and ``weights``
        and the nodes' :class:`NodeRows`."""
        if not self.condensed:
            return post
        step = rows.unwhiten(r_node - post)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit_step = np.where(rows.weights > 0, step / np.where(rows.weights > 0, rows.weights, 1.0), 0.0)
        out = weights * (residual - unit_step[self.node])
        if J is not None and d_border is not None:
            # the grouped samples' own border rows (:meth:`spread_rows`)
            grouped = self.count[self.node] > 1
            if isinstance(J_node, NodeJacobian):
                grouped &= ~J_node.uniform[self.node]
            out[grouped] -= weights[grouped] * ((J[grouped] - J_node[self.node[grouped]]) @ d_border)
        return out

    def expand_blocks(self, sensor, residual: np.ndarray, weights: np.ndarray, rows: NodeRows, n_rows: int):
        """Per-sample sensor blocks from the nodes' ``sensor`` (the estimator's section-by-section blocks, or
        one :class:`.problem.Blocks`), as :class:`SampleBlocks`: what :mod:`.coloured` draws noise through,
        sample by sample (``sensor`` itself when nothing is condensed)."""
        if not self.condensed:
            return sensor
        return SampleBlocks(self, sensor, residual, weights, rows, n_rows)

    def stats(self, dt: float) -> dict:
        """What was condensed, for the sidecar."""
        big = self.count > 1
        return {"samples": int(len(self.node)), "nodes": int(self.n_nodes), "groups": int(big.sum()),
                "samples_condensed": int(self.count[big].sum()), "rest_time": float(self.count[big].sum() * dt)}


class NodeJacobian:
    """The nodes' w²-weighted mean rows (m, 8, k) of a per-sample Jacobian ``J`` (n, 8, k), made on indexing
    (``Jn[lo:hi]``, ``Jn[index_array]``) from their samples' rows: ``J`` may itself make its rows when asked
    (:class:`.sensor_model.ParameterJacobian`), and a long run's (m, 8, k) need never be whole. A channel
    missing in every sample of a node takes its representative's row (its weight is zero anyway)."""

    def __init__(self, groups: RestGroups, J, w2: np.ndarray, W2: np.ndarray, uniform: np.ndarray | None = None):
        self.groups, self.J, self.w2, self.W2 = groups, J, w2, W2
        #: (m,) nodes whose samples' rows are equal (:meth:`RestGroups.uniform`): their representative's row
        self.uniform = np.zeros(groups.n_nodes, dtype=bool) if uniform is None else uniform
        node = groups.node
        self.first = np.r_[np.flatnonzero(np.r_[True, node[1:] != node[:-1]]), len(node)]
        self.shape = (groups.n_nodes, *J.shape[1:])

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, idx) -> np.ndarray:
        if not self.uniform.any():
            return self._mean_rows(idx)
        nodes = np.arange(self.shape[0])[idx]
        plain = self.uniform[nodes]
        if plain.any():
            # equal rows: the representative's; the others as below
            out = np.empty((len(nodes), *self.shape[1:]))
            if plain.all():
                out[:] = self.J[self.groups.rep[nodes]]
            else:
                out[plain] = self.J[self.groups.rep[nodes[plain]]]
                out[~plain] = self._mean_rows(nodes[~plain])
            return out
        return self._mean_rows(idx)

    def _mean_rows(self, idx) -> np.ndarray:
        """The w²-weighted mean rows of nodes ``idx`` (a slice or an index array) from their samples' rows."""
        m = self.shape[0]
        if isinstance(idx, slice) and idx.step in (None, 1):
            lo, hi, _ = idx.indices(m)
            hi = max(hi, lo)
            u, inv = np.arange(lo, hi), None
            samples = slice(int(self.first[lo]), int(self.first[hi]))
            starts = self.first[lo:hi] - self.first[lo]
        else:
            u, inv = np.unique(np.arange(m)[idx], return_inverse=True)
            count = self.first[u + 1] - self.first[u]
            starts = np.r_[0, np.cumsum(count)[:-1]]
            samples = np.repeat(self.first[u] - starts, count) + np.arange(int(count.sum()))
        if not len(u):
            return np.zeros((0, *self.shape[1:]))
        w2 = self.w2[samples]
        out = np.add.reduceat(w2[:, :, None] * self.J[samples], starts, axis=0)
        W2 = self.W2[u]
        out /= np.where(W2 > 0, W2, 1.0)[:, :, None]
        gone = W2 <= 0
        if gone.any():
            out[gone] = self.J[self.groups.rep[u]][gone]
        return out if inv is None else out[inv.ravel()]


@dataclass(frozen=True)
class NodeRows:
    """The nodes' sensor rows as assembled: their weights (m, 8), for the nodes of several samples
    (``grouped``) the Cholesky factors (k, 8, 8) that whitened them with the group's slip noise
    (:func:`.problem.group_sensor_factor`), and their mean rows on the sensor model's parameters."""

    weights: np.ndarray
    grouped: np.ndarray
    factor: np.ndarray
    border: np.ndarray | None = None     # (m, 8, k) the nodes' mean rows on the sensor model's parameters

    def unwhiten(self, x: np.ndarray, first: int = 0) -> np.ndarray:
        """Whitened sensor rows ``x`` of the nodes ``first`` … (len(x), 8, …) back to weighted ones (a copy)."""
        out = np.array(x, dtype=float, copy=True)
        sel = (self.grouped >= first) & (self.grouped < first + len(x))
        if sel.any():
            g = self.grouped[sel] - first
            out[g] = np.einsum("kab,kb...->ka...", self.factor[sel], out[g])
        return out


class SampleBlocks:
    """The sensor rows of every sample (n samples) from the nodes' (:meth:`RestGroups.expand_blocks`): a
    sample's rows are its node's (unwhitened), scaled from the node's weight to the sample's, on the node's
    columns. :meth:`gather` and :meth:`apply`, what :mod:`.coloured` needs, work on the nodes' rows section by
    section without spreading them, so a standstill costs there what its groups cost."""

    def __init__(self, groups: RestGroups, sensor, residual: np.ndarray, weights: np.ndarray, rows: NodeRows,
                 n_rows: int):
        self.groups, self.sensor, self.residual, self.weights = groups, sensor, residual, weights
        self.rows, self.n_rows = rows, n_rows
        self.n = len(groups.node)
        self._f = None                  # (n, 8) each sample's scale f = w / W, made on first use

    def _scale(self) -> np.ndarray:
        """(n, 8) each sample's scale f = w / W from its weight to its node's, made once."""
        if self._f is None:
            w_node = self.rows.weights[self.groups.node]
            with np.errstate(invalid="ignore", divide="ignore"):
                self._f = np.where(w_node > 0, self.weights / np.where(w_node > 0, w_node, 1.0), 0.0)
        return self._f

    def _node_sections(self):
        """Per section: its nodes' (lo, hi), samples (s_lo, s_hi), the nodes' whitened rows (a view), their
        columns, the Cholesky factors of the section's groups (local indices, factors) and each sample's scale
        f = w / W (s_hi − s_lo, 8)."""
        g = self.groups
        first = np.r_[np.flatnonzero(np.r_[True, g.node[1:] != g.node[:-1]]), self.n]
        sections = [(0, len(self.sensor.r), self.sensor)] if hasattr(self.sensor, "r") else self.sensor
        f = self._scale()
        for lo, hi, b in sections:
            s_lo, s_hi = int(first[lo]), int(first[hi])
            sel = (self.rows.grouped >= lo) & (self.rows.grouped < hi)
            yield (lo, s_lo, s_hi, b.J[:, :self.n_rows], b.cols, self.rows.grouped[sel] - lo,
                   self.rows.factor[sel], f[s_lo:s_hi])

    @property
    def n_nodes(self) -> int:
        return self.groups.n_nodes

    def _sum(self, x: np.ndarray, f: np.ndarray, lo: int, s_lo: int, count: int) -> np.ndarray:
        """Draws ``x`` on the samples from ``s_lo`` on (each scaled by its ``f``) summed over the ``count`` nodes
        from ``lo`` on."""
        e = x * f.reshape(f.shape + (1,) * (x.ndim - 2))
        if len(x) > count:                  # nodes holding several samples: their draws summed
            e = np.add.reduceat(e, self.groups.rep[lo:lo + count] - s_lo, axis=0)
        return e

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """Draws ``x`` (n, 8, …) on the samples' rows as the nodes take them (n_nodes, 8, …): each node's samples'
        draws, each scaled by its f, summed. What :meth:`gather_nodes` takes: a draw held per node, not per
        sample (a standstill's 100 samples a second are one row)."""
        return self._sum(x, self._scale(), 0, 0, self.n_nodes)

    def gather(self, eta: np.ndarray, n_unknowns: int) -> np.ndarray:
        """Jᵀ η (unknowns, k) for draws ``eta`` (n, 8, k) on the samples' rows: a node's samples share its rows,
        so their draws are summed (each scaled by its f, as :meth:`reduce`, a section at a time) before the
        node's rows take them."""
        out = np.zeros((n_unknowns, eta.shape[2]))
        for lo, s_lo, s_hi, J, cols, gi, L, f in self._node_sections():
            self._take(out, J, cols, gi, L, self._sum(eta[s_lo:s_hi], f, lo, s_lo, len(J)))
        return out

    def gather_nodes(self, e_nodes: np.ndarray, n_unknowns: int) -> np.ndarray:
        """Jᵀ η (unknowns, k) for draws already summed per node (:meth:`reduce`), (n_nodes, 8, k)."""
        out = np.zeros((n_unknowns, e_nodes.shape[2]))
        for lo, _s_lo, _s_hi, J, cols, gi, L, _f in self._node_sections():
            self._take(out, J, cols, gi, L, np.array(e_nodes[lo:lo + len(J)], dtype=float))
        return out

    @staticmethod
    def _take(out: np.ndarray, J: np.ndarray, cols: np.ndarray, gi: np.ndarray, L: np.ndarray, e: np.ndarray):
        """``out`` += J̃ᵀ Lᵀ e for a section's nodes' draws ``e``: through each group's factor ((L J̃)ᵀ e =
        J̃ᵀ Lᵀ e), then the nodes' whitened rows J̃."""
        if gi.size:
            e[gi] = np.einsum("kba,kbj->kaj", L, e[gi])
        add_transpose_product(out, J, cols, e)

    def apply(self, d: np.ndarray, dtype=np.float64) -> np.ndarray:
        """J δ (n, 8, k) on the samples' rows for solutions ``d`` (unknowns, k) in id order, stored as
        ``dtype``."""
        g = self.groups
        out = np.zeros((self.n, self.n_rows, d.shape[1]), dtype=dtype)
        for lo, s_lo, s_hi, J, cols, gi, L, f in self._node_sections():
            node = np.matmul(J, d[cols])                                  # (nodes, 8, k), whitened
            if gi.size:
                node[gi] = np.einsum("kab,kbj->kaj", L, node[gi])
            if s_hi - s_lo > len(node):
                node = node[g.node[s_lo:s_hi] - lo]
            out[s_lo:s_hi] = node * f[:, :, None]
        return out


def _sum_by(node: np.ndarray, x: np.ndarray, m: int) -> np.ndarray:
    """Sums of the rows of ``x`` (n, …) over each node (m, …); ``node`` non-decreasing."""
    starts = np.flatnonzero(np.r_[True, node[1:] != node[:-1]])
    out = np.add.reduceat(x, starts, axis=0)
    if len(out) != m:
        raise ValueError("internal: every node must hold a sample")
    return out


# ---- the standstills' own unknowns eliminated -----------------------------------------------------------------
@dataclass(frozen=True)
class RestPlan:
    """Which unknowns a standstill keeps to itself: the slip states of its groups and the drift steps none of
    whose samples move (:func:`rest_plan`). They are eliminated before the banded solve (:class:`Elimination`):
    every group at rest sees the same coefficients under the vehicle, so in the band they would all sit next
    to those and widen the band of the whole problem by their number (9 per two seconds of rest).

    Attributes
    ----------
    chains
        (k, 2) first and last node of each run of consecutive groups.
    steps
        Per chain, the drift steps (indices) it eliminates.
    """

    chains: np.ndarray
    steps: list

    @property
    def nodes(self) -> np.ndarray:
        """Every node whose slip state is eliminated."""
        if not len(self.chains):
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([np.arange(a, b + 1) for a, b in self.chains])

    @property
    def all_steps(self) -> np.ndarray:
        return np.concatenate(self.steps) if self.steps else np.zeros(0, dtype=np.int64)


def rest_plan(groups: RestGroups, step: np.ndarray | None) -> RestPlan:
    """The :class:`RestPlan` of ``groups``; ``step`` (n,) each sample's drift step (``None``: no drift)."""
    grouped = np.flatnonzero(groups.count > 1)
    if not grouped.size:
        return RestPlan(chains=np.zeros((0, 2), dtype=np.int64), steps=[])
    cut = np.flatnonzero(np.diff(grouped) > 1)
    chains = np.column_stack([grouped[np.r_[0, cut + 1]], grouped[np.r_[cut, len(grouped) - 1]]])
    steps = []
    if step is None:
        steps = [np.zeros(0, dtype=np.int64) for _ in chains]
    else:
        step = np.asarray(step)
        m = int(step.max()) + 1
        starts = np.flatnonzero(np.r_[True, step[1:] != step[:-1]])
        lo = np.full(m, np.iinfo(np.int64).max)
        hi = np.full(m, -1)
        np.minimum.at(lo, step[starts], np.minimum.reduceat(groups.node, starts))
        np.maximum.at(hi, step[starts], np.maximum.reduceat(groups.node, starts))
        for a, b in chains:
            steps.append(np.flatnonzero((lo >= a) & (hi <= b)))
    return RestPlan(chains=chains, steps=steps)


@dataclass
class _Chain:
    e: np.ndarray           # eliminated ids
    b: np.ndarray           # the ids they couple to (band ids first, border last)
    factor: tuple           # Cholesky factor of K_ee
    Keb: np.ndarray         # (|e|, |b|)
    g_e: np.ndarray         # (|e|,)


class Elimination:
    """The standstills' own unknowns (:class:`RestPlan`) eliminated from the normal equations: each chain's
    blocks and drift prior become one dense block on the unknowns they couple to (its Schur complement, as
    whitened rows: :attr:`blocks`), and its eliminated unknowns follow from the solution by
    back-substitution (:meth:`complete`, :meth:`solve_ids`). The posterior of every other unknown is exact.
    The eliminated unknowns stay in the :class:`.problem.Layout` (at the end of its order, decoupled: a unit
    precision, :attr:`ids`), so the blocks keep their columns.

    Parameters
    ----------
    layout, plan
        The problem's layout and the standstills' plan.
    sensor
        The sensor blocks of every node (:func:`.problem.sample_blocks`).
    drift_ids, drift_Q, drift_current
        The drift steps' ids (m, 7), their prior precision (step-major) and current values, or ``None``.
    """

    def __init__(self, layout, plan: RestPlan, sensor: Blocks, drift_ids: np.ndarray | None = None,
                 drift_Q=None, drift_current: np.ndarray | None = None):
        from scipy.linalg import cho_factor, cho_solve

        self.n_A = layout.n_A
        self.chains: list[_Chain] = []
        self.blocks: list[Blocks] = []
        m = len(sensor.r)
        touched_all = np.zeros(m, dtype=bool)
        Q = None if drift_Q is None else drift_Q.tocsr()
        Q_local_all = None
        for (a, b), steps in zip(plan.chains, plan.steps, strict=True):
            e = [2 * np.arange(a, b + 1), 2 * np.arange(a, b + 1) + 1]
            d_e = drift_ids[steps].ravel() if drift_ids is not None and len(steps) else np.zeros(0, dtype=np.int64)
            e = np.sort(np.concatenate(e + [d_e]))
            z_first = np.where(np.arange(m) == m - 1, max(m - 2, 0), np.arange(m))
            touched = np.flatnonzero((z_first >= a - 1) & (z_first <= b))
            touched_all[touched] = True
            ids = [sensor.cols[touched].ravel()]
            Ql = None
            if len(d_e):
                # the random walk's increments that touch the chain's steps, and their share of the
                # neighbouring steps' diagonal
                loc = d_e - drift_ids[0, 0]
                rows = Q[loc]
                nb_loc = np.setdiff1d(rows.indices, loc)
                all_loc = np.concatenate([loc, nb_loc])
                Ql = Q[all_loc][:, all_loc].toarray()
                ne_ = len(loc)
                Ql[ne_:, ne_:] = 0.0
                Ql[ne_:, ne_:][np.diag_indices(len(nb_loc))] = -Ql[ne_:, :ne_].sum(axis=1)
                d_all = all_loc + drift_ids[0, 0]
                ids.append(d_all)
                Q_local_all = _accumulate(Q_local_all, Ql, all_loc, Q.shape)
            U = np.unique(np.concatenate(ids))
            L = len(U)
            K = np.zeros((L, L))
            g = np.zeros(L)
            for k in touched:
                ix = np.searchsorted(U, sensor.cols[k])
                Jk = sensor.J[k]
                K[np.ix_(ix, ix)] += Jk.T @ Jk
                g[ix] += Jk.T @ sensor.r[k]
            if Ql is not None:
                ix = np.searchsorted(U, d_all)
                K[np.ix_(ix, ix)] += Ql
                g[ix] -= Ql @ drift_current.ravel()[all_loc]
            ie = np.searchsorted(U, e)
            ib = np.setdiff1d(np.arange(L), ie)
            fac = cho_factor(K[np.ix_(ie, ie)], lower=True)
            Keb = K[np.ix_(ie, ib)]
            X = cho_solve(fac, np.column_stack([Keb, g[ie]]))
            S = K[np.ix_(ib, ib)] - Keb.T @ X[:, :-1]
            gt = g[ib] - Keb.T @ X[:, -1]
            # as rows: S = Jᵀ J, Jᵀ r = g̃, from the eigenvectors of S scaled to a unit diagonal (its entries
            # span many decades: the encoder's and the gyroscopes' columns)
            D = np.sqrt(np.maximum(np.diag(S), 1e-300))
            lam, V = np.linalg.eigh(0.5 * (S + S.T) / np.outer(D, D))
            keep = lam > 1e-14 * max(lam.max(initial=0.0), 1e-300)
            lam, V = lam[keep], V[:, keep]
            Jb = (np.sqrt(lam)[:, None] * V.T) * D[None, :]
            rb = (V.T @ (gt / D)) / np.sqrt(lam)
            self.blocks.append(Blocks(J=Jb[None], r=rb[None], cols=U[ib][None]))
            self.chains.append(_Chain(e=e, b=U[ib], factor=fac, Keb=Keb, g_e=g[ie]))
        self.ids = (np.concatenate([c.e for c in self.chains]) if self.chains else np.zeros(0, dtype=np.int64))
        #: the sensor blocks the chains took, and the drift prior's share they took (to be left out of the rest)
        self.touched = touched_all
        self.drift_Q_main = None
        if Q is not None:
            self.drift_Q_main = (Q - Q_local_all).tocsr() if Q_local_all is not None else Q
            self.drift_Q_main.eliminate_zeros()

    def kept_blocks(self, sensor: Blocks) -> list[Blocks]:
        """The sensor blocks no chain took, as views of contiguous runs (no copy of the bulk)."""
        keep = ~self.touched
        edges = np.flatnonzero(np.diff(np.r_[0, keep.astype(np.int8), 0]))
        return [Blocks(J=sensor.J[i:j], r=sensor.r[i:j], cols=sensor.cols[i:j])
                for i, j in zip(edges[0::2], edges[1::2], strict=True)]

    def complete(self, d: np.ndarray) -> np.ndarray:
        """The solution ``d`` (ids, …) with the eliminated unknowns back-substituted from the others."""
        from scipy.linalg import cho_solve

        d = np.array(d, copy=True)
        for c in self.chains:
            rhs = c.g_e.reshape((-1,) + (1,) * (d.ndim - 1)) - np.tensordot(c.Keb, d[c.b], axes=(1, 0))
            d[c.e] = cho_solve(c.factor, rhs)
        return d

    def solve_ids(self, system, layout, g_id: np.ndarray) -> np.ndarray:
        """H⁻¹ g of the whole problem (eliminated unknowns included) for right-hand sides ``g_id`` (ids, k),
        through the reduced ``system``."""
        from scipy.linalg import cho_solve

        from .coloured import _solve_ids

        g = np.array(g_id, dtype=float, copy=True)
        ge = []
        for c in self.chains:
            ge.append(g[c.e].copy())
            g[c.b] -= c.Keb.T @ cho_solve(c.factor, g[c.e])
            g[c.e] = 0.0
        d = _solve_ids(system, layout, g)
        for c, g_e in zip(self.chains, ge, strict=True):
            d[c.e] = cho_solve(c.factor, g_e - c.Keb @ d[c.b])
        return d


def _accumulate(acc, Ql: np.ndarray, loc: np.ndarray, shape):
    """``acc`` plus the dense ``Ql`` on rows and columns ``loc`` of a sparse matrix of ``shape``."""
    import scipy.sparse as sps

    r, c = np.meshgrid(loc, loc, indexing="ij")
    part = sps.csr_matrix((Ql.ravel(), (r.ravel(), c.ravel())), shape=shape)
    return part if acc is None else acc + part


class FullSystem:
    """A factorization of the reduced problem (:class:`Elimination`) that solves the whole one: ``solve`` as
    :class:`.banded.BorderedBandedSystem`'s (position order), the eliminated unknowns back-substituted; every
    other method is the reduced system's (exact for the unknowns it keeps)."""

    def __init__(self, system, layout, elimination: Elimination):
        self.system, self.layout, self.elimination = system, layout, elimination

    def solve(self, g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lay = self.layout
        g_id = np.concatenate([np.asarray(g)[lay.position[:lay.n_A]], np.asarray(h)], axis=0)
        d = self.elimination.solve_ids(self.system, lay, g_id)
        return d[:lay.n_A][lay.order], d[lay.n_A:]

    def __getattr__(self, name):
        return getattr(self.system, name)
