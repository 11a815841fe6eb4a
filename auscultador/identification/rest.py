"""Samples at rest condensed: a standstill costs what a few samples cost, not what its thousands would.

At rest the vehicle's state does not change, so consecutive samples have the same linearization: the same
sensor Jacobian rows, the same slip dynamics, the same coefficients under the contacts. Such samples are
gathered in groups (:class:`RestGroups`), each inside one drift step (:mod:`.drift`: a group sees one bias
step) and at most ``group_time`` long, and each group becomes one *node* of the estimation problem:

- one slip state z, shared by the group's samples (at rest the slip does not move);
- per channel, the group's sensor residuals r_k with weights w_k enter as one row: the weighted mean
  r̄ = Σ w_k² r_k / Σ w_k² with weight W = √(Σ w_k²). With equal Jacobian rows h this is exact:
  Σ w_k² (r_k − h δ)² = W² (r̄ − h δ)² + a constant;
- the slip dynamics over the group's G − 1 inner intervals, z = E z + Γ u each, as one row (E − I) z + Γ u = 0
  weighted √(G − 1) (:func:`.problem.tied_interval_blocks`); the interval to the next node keeps its real dt.

A moving sample is a node of its own, so with no standstill nothing changes. Rest is read from the encoder's
smoothed jet, which is what drives the nominal run: speed and acceleration near zero and the advance within
``travel`` of the group's first sample. Each original sample's residual after a step (for the robust loss's
reweighting, the fit statistics and :mod:`.coloured`) is rebuilt from its own residual and its node's step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
        a standstill) (m, 8, k). ``residual`` (n, 8) unweighted, ``weights`` (n, 8) 1/σ."""
        if not self.condensed:
            return residual, weights, J
        m = self.n_nodes
        w2 = weights**2
        W2 = _sum_by(self.node, w2, m)
        safe = np.where(W2 > 0, W2, 1.0)
        r = _sum_by(self.node, w2 * residual, m) / safe
        Jn = _sum_by(self.node, w2[:, :, None] * J, m) / safe[:, :, None]
        # a channel missing in every sample of a node: its representative's row (weight zero anyway)
        gone = W2 <= 0
        if gone.any():
            Jn[gone] = J[self.rep][gone]
        return r, np.sqrt(W2), Jn

    def node_rows(self, x: np.ndarray) -> np.ndarray:
        """Per-sample ``x`` (n, …) at the nodes' representatives (m, …)."""
        return x if not self.condensed else x[self.rep]

    def expand_post(self, post: np.ndarray, r_node: np.ndarray, residual: np.ndarray, weights: np.ndarray,
                    rows: NodeRows) -> np.ndarray:
        """(n, 8) each sample's weighted residual after the step, from the nodes' whitened ``post`` (m, 8) and
        whitened rows ``r_node`` (m, 8) (so J δ = r_node − post), the samples' own ``residual`` and ``weights``
        and the nodes' :class:`NodeRows`."""
        if not self.condensed:
            return post
        step = rows.unwhiten(r_node - post)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit_step = np.where(rows.weights > 0, step / np.where(rows.weights > 0, rows.weights, 1.0), 0.0)
        return weights * (residual - unit_step[self.node])

    def expand_blocks(self, blocks: Blocks, residual: np.ndarray, weights: np.ndarray, rows: NodeRows,
                      n_rows: int) -> Blocks:
        """Per-sample sensor blocks (n, ``n_rows``, cols) from the nodes' (the first ``n_rows`` rows of each
        node's block, unwhitened and scaled from the node's weight to the sample's ``weights``; r the sample's
        own weighted ``residual``): what :mod:`.coloured` draws noise through, sample by sample."""
        if not self.condensed:
            return blocks
        w_node = rows.weights[self.node]
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(w_node > 0, weights / np.where(w_node > 0, w_node, 1.0), 0.0)
        J = rows.unwhiten(blocks.J[:, :n_rows])[self.node] * f[:, :, None]
        return Blocks(J=J, r=weights * residual, cols=blocks.cols[self.node])

    def stats(self, dt: float) -> dict:
        """What was condensed, for the sidecar."""
        big = self.count > 1
        return {"samples": int(len(self.node)), "nodes": int(self.n_nodes), "groups": int(big.sum()),
                "samples_condensed": int(self.count[big].sum()), "rest_time": float(self.count[big].sum() * dt)}


@dataclass(frozen=True)
class NodeRows:
    """The nodes' sensor rows as assembled: their weights (m, 8) and, for the nodes of several samples
    (``grouped``), the Cholesky factors (k, 8, 8) that whitened them with the group's slip noise
    (:func:`.problem.group_sensor_factor`)."""

    weights: np.ndarray
    grouped: np.ndarray
    factor: np.ndarray

    def unwhiten(self, x: np.ndarray) -> np.ndarray:
        """Whitened sensor rows ``x`` (m, 8, …) back to weighted ones (a copy)."""
        out = np.array(x, dtype=float, copy=True)
        if self.grouped.size:
            g = self.grouped
            out[g] = np.einsum("kab,kb...->ka...", self.factor, x[g])
        return out


def _sum_by(node: np.ndarray, x: np.ndarray, m: int) -> np.ndarray:
    """Sums of the rows of ``x`` (n, …) over each node (m, …); ``node`` non-decreasing."""
    starts = np.flatnonzero(np.r_[True, node[1:] != node[:-1]])
    out = np.add.reduceat(x, starts, axis=0)
    if len(out) != m:
        raise ValueError("internal: every node must hold a sample")
    return out
