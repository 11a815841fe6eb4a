"""Linearization of the vehicle on its track about a nominal run: how each sensor and the support wheel's
slip dynamics respond, at every sample, to the irregularities at the five contacts.

The model's 65 equations R(x, v, a, λ; G) = 0 — position and velocity constraints and the augmented
system (eq. 4.45) — in the 67 unknowns w = (x, v, a, λ) leave z = (yS, ẏS) free. By the implicit-function
theorem, with AD Jacobians of R taken on the model's own SX core, every other perturbation follows from δz and
the rail-channel jets δG at the contacts: the sensors δy = H_z δz + H_G δG and the slip acceleration
δÿS = F_z δz + F_G δG. δG is linear in the irregularity coefficients through the B-spline basis at the
contact arc lengths (assembled in :mod:`.problem`).

The SX core sees the rails through local Taylor jets; its derivative with respect to a contact arc length
runs through the expansion point and the jets too: dR/ds_k = ∂R/∂s_k + ∂R/∂σ_k + Σ_o ∂R/∂g_o,k · g_(o+1),k,
with the third arc-length derivative of the channels from the spline (AD) as an input.

The Jacobian graph depends on the vehicle only (the track enters as jets), so it is compiled to C once per
vehicle (:func:`auscultador.simulation.compiled.function_library`, cached on disk) and evaluated in chunks of samples.
The implicit-function reduction is made backwards from the nine outputs (:func:`reduce_adjoint`), the track's jets
are evaluated by scipy on its splines (:func:`track_jets`), and the estimator evaluates the Jacobians on a subset
of the samples, interpolated between them (``every``, ``spacing``: ``IdentificationOptions.linearize_every``).
"""

from __future__ import annotations

import ctypes
import logging
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..caches import BoundedCache
from ..model import N_Q, N_S, VehicleModel
from ..model.rail_jets import RailJets
from ..sensors import sensor_function
from ..simulation.compiled import CompilationError, function_library

logger = logging.getLogger(__name__)

N_X = N_Q + N_S                 # coordinates x = (q, s)
N_W = 3 * N_X + 16              # unknowns w = (x, v, a, λ)
N_R = 65                        # equations: 16 position, 16 velocity, 33 of eq. 4.45
N_CONTACTS, N_ORDERS, N_CHANNELS = 5, 3, 4
N_G = N_CONTACTS * N_ORDERS * N_CHANNELS        # irregularity jets, ordered [contact, order, channel]
N_Y = 8                         # fitted sensor channels (all but the encoder)
N_ADV = 3                       # the advance s_V, v_V, a_V (the encoder's scale and offset act through it)
I_YS, I_VYS, I_AYS = N_Q, N_X + N_Q, 2 * N_X + N_Q
#: Rows of the rail-jet matrix G that hold the four irregularity channels (the others are design channels).
IRREGULARITY_ROWS = RailJets.IRREGULARITY_ROWS
CHUNK = 1000                    # samples per evaluation: bounds memory (the raw Jacobians, 65 x 190 each: 100 MB
                                # a chunk, one chunk per thread)


@dataclass
class Sensitivities:
    """The linearized run, per sample ``n`` (``n`` samples).

    Attributes
    ----------
    y
        (n, 8) nominal sensor readings (imu_ax .. inclinometer).
    Hz, HG
        (n, 8, 2), (n, 8, 60): sensor sensitivities to z = (yS, ẏS) and to the irregularity jets.
    Fz, FG
        (n, 2), (n, 60): sensitivities of the slip acceleration ÿS.
    Ha, Fa
        (n, 8, 3), (n, 3): sensitivities of the sensors and of ÿS to the advance (s_V, v_V, a_V) at the sample,
        the path through which the encoder's scale and offset act.
    z, a
        (n, 2) nominal (yS, ẏS) and (n,) nominal ÿS.
    jets, jets_next
        (n, 5, 3, 4) the nominal track's irregularity jets (g, g', g'') at the contacts and their s-derivative
        (g', g'', g'''), [contact, order, channel]: what moving the irregularities along the track changes.
    contacts
        (n, 5) contact arc lengths sP, sQ, sS, sT, sU, m.
    """

    y: np.ndarray
    Hz: np.ndarray
    HG: np.ndarray
    Fz: np.ndarray
    FG: np.ndarray
    Ha: np.ndarray
    Fa: np.ndarray
    z: np.ndarray
    a: np.ndarray
    contacts: np.ndarray
    jets: np.ndarray
    jets_next: np.ndarray


class Linearizer:
    """The per-sample Jacobians of a vehicle's model and sensors, built (and compiled) once per vehicle.

    Parameters
    ----------
    model
        Any :class:`~auscultador.model.VehicleModel` of the vehicle (its SX core does not depend on the track).
    compiled
        Compile the Jacobian graph to C (a few seconds, once per vehicle and package version, cached on
        disk); interpreted otherwise, or when no C compiler is found.
    """

    def __init__(self, model: VehicleModel, compiled: bool = True):
        self.vehicle = model.vehicle
        core = model.functions["model_core"]
        t, tau = ca.SX.sym("t"), ca.SX.sym("tau")
        x, v, a, lam = ca.SX.sym("x", N_X), ca.SX.sym("v", N_X), ca.SX.sym("a", N_X), ca.SX.sym("lam", 16)
        adv, sig = ca.SX.sym("adv", 3), ca.SX.sym("sig", N_CONTACTS)
        G, G3 = RailJets.symbol(), ca.SX.sym("G3", RailJets.N_CHANNELS, N_CONTACTS)
        C, Cdot, _, A, b = core(t, x[:N_Q], x[N_Q:], v[:N_Q], v[N_Q:], tau, adv, sig, G)
        R = ca.vertcat(C, Cdot, A @ ca.vertcat(a, -lam) - b)
        w = ca.vertcat(x, v, a, lam)
        Jw = ca.jacobian(R, w)
        cols = []
        for k in range(N_CONTACTS):
            jet = G[:, RailJets.columns(k)]
            nxt = RailJets.derivative_direction(G, G3, k)
            cols.append(ca.jacobian(R, sig[k]) + ca.jtimes(R, ca.vec(jet), ca.vec(nxt)))
        Jw = Jw + ca.horzcat(ca.SX(N_R, N_Q + 2), *cols, ca.SX(N_R, N_W - N_X))
        irr = RailJets.irregularity_entries(G)
        # the advance enters the constraints directly (C_mov and its derivatives): columns after the jets'
        JG = ca.horzcat(ca.jacobian(R, irr), ca.jacobian(R, adv))
        # the Jacobians leave as dense columns of their structural nonzeros: converting a sparse DM to numpy
        # costs more than evaluating it
        self.patterns = [(np.array(M.sparsity().get_triplet()[0]), np.array(M.sparsity().get_triplet()[1]))
                         for M in (Jw, JG)]
        lin = ca.Function("identification_linearization", [t, x, v, a, lam, tau, adv, sig, G, G3],
                          [ca.densify(ca.vertcat(*M.nonzeros())) for M in (Jw, JG)],
                          ["t", "x", "v", "a", "lam", "tau", "adv", "sig", "G", "G3"], ["J_w_nz", "J_G_nz"])
        ys = sensor_function(model.vehicle)
        q, dq, ddq, s = (ca.SX.sym(n, k) for n, k in (("q", N_Q), ("dq", N_Q), ("ddq", N_Q), ("s", N_S)))
        y = ys(q, dq, ddq, s)
        sens = ca.Function("sensor_jacobian", [q, dq, ddq, s],
                           [y, ca.densify(ca.jacobian(y, ca.vertcat(q, dq, ddq)))], ["q", "dq", "ddq", "s"],
                           ["y", "J_y"])
        self.lin, self.sens = _Batched(lin, CHUNK, compiled), _Batched(sens, CHUNK, compiled)
        # threads only around compiled code and numpy (CasADi's virtual machine is not shared across threads)
        self.threads = min(2, os.cpu_count() or 1) if self.lin.compiled and self.sens.compiled else 1

    def __call__(self, model: VehicleModel, res, every: int = 1, spacing: float | None = None,
                 threads: int | None = None) -> Sensitivities:
        """Linearize ``model`` (the nominal track) about its run ``res``; chunked over samples.

        ``every`` > 1 evaluates the Jacobians (H_z, H_G, H_a, F_z, F_G, F_a) on every ``every``-th row of ``res``
        at most, on rows at most ``spacing`` m apart along the track where the vehicle moves faster (``None``:
        ``every`` alone), and on its last row, and interpolates them linearly in time between those rows; the
        nominal readings, the slip, the contacts and the irregularity jets stay exact at every row (see
        :attr:`.options.IdentificationOptions.linearize_every`). ``threads``: at most this many threads (default
        :attr:`threads`).
        """
        if every < 1:
            raise ValueError(f"linearize every {every} samples: must be at least 1")
        if spacing is not None and not spacing > 0:
            raise ValueError(f"linearize at most {spacing} m apart: must be positive")
        n = len(res)
        chunks = [slice(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK)]
        # every sample's inputs (its jets are exact per sample)
        args = [np.concatenate(a, axis=0) for a in zip(*(self._inputs(model.track, res, rows) for rows in chunks),
                                                       strict=True)]
        anchors = _anchors(np.asarray(res.s[:, 2:], dtype=float).mean(axis=1), every, spacing)
        # compiled Jacobians and numpy reductions on the anchors in threads (both release the GIL), so the two
        # cores share the work
        parts = [anchors[i:i + CHUNK] for i in range(0, len(anchors), CHUNK)]
        workers = self.threads if threads is None else min(self.threads, threads)
        with ThreadPoolExecutor(max_workers=max(1, min(workers, len(parts)))) as pool:
            jac = list(pool.map(lambda rows: self._jacobians(res, rows, [a[rows] for a in args]), parts))
        jac = [np.concatenate(m, axis=0) for m in zip(*jac, strict=True)]
        if len(anchors) < n:
            jac = _interpolate(np.asarray(res.t, dtype=float)[anchors], jac, np.asarray(res.t, dtype=float))
        Hz, HG, Fz, FG, Ha, Fa = jac
        y = self.sens(res.q, res.dq, res.ddq, res.s)[0]
        z = np.column_stack([res.s[:, 0], res.ds[:, 0]])
        irr = RailJets.IRREGULARITY_ROWS
        jets_ = args[8].reshape(n, N_CONTACTS, N_ORDERS, RailJets.N_CHANNELS)[..., irr]
        third = args[9].reshape(n, N_CONTACTS, 1, RailJets.N_CHANNELS)[..., irr]
        nxt = np.concatenate([jets_[:, :, 1:], third], axis=2)
        # contiguous, as the per-chunk arrays were: the assembly's products read them many times
        return Sensitivities(y, Hz, HG, Fz, FG, Ha, Fa, z, np.ascontiguousarray(res.dds[:, 0]),
                             np.ascontiguousarray(res.s[:, 2:]), np.ascontiguousarray(jets_), nxt)

    def _inputs(self, track, res, rows):
        t = res.t[rows]
        n = len(t)
        qs = np.hstack([res.q[rows], res.s[rows]])
        adv, G, g3 = track_jets(track, t, res.s[rows, 2:])
        v = np.hstack([res.dq[rows], res.ds[rows]])
        a = np.hstack([res.ddq[rows], res.dds[rows]])
        # per-sample inputs as rows, matrices flattened column-major (CasADi's layout)
        return (t[:, None], qs, v, a, res.lam[rows], t[:, None], adv, res.s[rows, 2:], G.reshape(n, -1),
                g3.reshape(n, -1))

    def _jacobians(self, res, rows, args):
        """H_z, H_G, F_z, F_G, H_a, F_a at ``rows`` of ``res`` (``args``: the linearization's inputs there)."""
        nz = self.lin(*args)
        shapes = ((N_R, N_W), (N_R, N_G + N_ADV))
        Jw, JG = (_scatter(v_, pat, shape) for v_, pat, shape in zip(nz, self.patterns, shapes, strict=True))
        _, Jy = self.sens(res.q[rows], res.dq[rows], res.ddq[rows], res.s[rows])
        Jy = Jy.reshape(len(Jw), 3 * N_Q, N_Y).transpose(0, 2, 1)
        Hz, HG, Fz, FG = reduce_adjoint(Jw, JG, Jy)
        return Hz, HG[:, :, :N_G], Fz, FG[:, :N_G], HG[:, :, N_G:], FG[:, N_G:]


def track_jets(track, t: np.ndarray, sig: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's ``track_jets`` and the channels' third derivative, in numpy on the track's own splines.

    Returns the advance ``(n, 3)`` [s_V, v_V, a_V] at ``t`` (zeros without a speed profile), the rail jets
    ``(n, 5, 3, 10)`` [contact, order, channel] (``G`` transposed; the channels before the start blend, as the
    SX core takes them) and their third arc-length derivative ``(n, 5, 10)``, at the contact arc lengths
    ``sig`` ``(n, 5)``. The splines are CasADi's ``bspline`` ones (:meth:`.track.geometry.Track.channel_jet`),
    evaluated by scipy: a tenth of the interpreted call's cost.
    """
    n = len(t)
    x = np.asarray(sig, dtype=float).reshape(-1)
    irr = track.p0.reshape(-1, 4)
    chan = np.stack([np.hstack([track.design_basis.evaluate(track.design_coefficients, x, nu),
                                track.irregularity_basis.evaluate(irr, x, nu)]) for nu in range(N_ORDERS + 1)])
    chan = chan.reshape(N_ORDERS + 1, n, N_CONTACTS, RailJets.N_CHANNELS)
    G = chan[:N_ORDERS].transpose(1, 2, 0, 3)
    if track.profile is not None:
        tt = np.asarray(t, dtype=float)
        adv = np.column_stack([track.profile_basis.evaluate(track.profile_coefficients, tt, nu).reshape(n)
                               for nu in range(N_ADV)])
    else:
        adv = np.zeros((n, N_ADV))
    return adv, np.ascontiguousarray(G), chan[N_ORDERS]


def _anchors(x: np.ndarray, every: int, spacing: float | None) -> np.ndarray:
    """The rows the Jacobians are evaluated on: the first, then each next one ``every`` rows on or, if the track
    position ``x`` (m) moves more than ``spacing`` over those rows, the farthest within ``spacing`` (at least the
    next row), and the last."""
    n = len(x)
    if every <= 1 or n <= 2:
        return np.arange(n)
    if spacing is None:
        return np.unique(np.r_[0:n:every, n - 1])
    out, i = [0], 0
    while i < n - 1:
        d = np.abs(x[i + 1:i + every + 1] - x[i])
        over = np.flatnonzero(d > spacing)
        i += max(int(over[0]), 1) if over.size else len(d)
        out.append(i)
    return np.asarray(out, dtype=np.int64)


def _interpolate(t_a: np.ndarray, values: list[np.ndarray], t: np.ndarray) -> list[np.ndarray]:
    """``values`` (arrays with one row per time ``t_a``, increasing) linearly interpolated to times ``t``."""
    j = np.clip(np.searchsorted(t_a, t, side="right") - 1, 0, len(t_a) - 2)
    span = t_a[j + 1] - t_a[j]
    w = np.clip((t - t_a[j]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    out = []
    for v in values:
        wb = w.reshape((-1,) + (1,) * (v.ndim - 1))
        out.append(v[j] + wb * (v[j + 1] - v[j]))
    return out


def _scatter(nonzeros: np.ndarray, pattern: tuple[np.ndarray, np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """(n, *shape) dense matrices from their nonzeros (n, n_nz) in ``pattern`` (rows, cols)."""
    out = np.zeros((len(nonzeros),) + shape)
    out[:, pattern[0], pattern[1]] = nonzeros
    return out


def reduce(Jw: np.ndarray, JG: np.ndarray, Jy: np.ndarray) -> tuple[np.ndarray, ...]:
    """Eliminate everything but z = (yS, ẏS) by the implicit-function theorem, per sample.

    The equations are block lower-triangular in (x, v, (a, λ)) — positions do not depend on velocities,
    velocity constraints not on accelerations — so three small solves (16, 16 and 33 unknowns) replace one of
    65. Returns H_z (n, 8, 2), H_G (n, 8, k), F_z (n, 2), F_G (n, k) for JG's k perturbation columns.
    """
    n = len(Jw)
    ys = I_YS
    dep = np.r_[0:ys, ys + 1:N_X]                               # x (or v) but the free slip
    rC, rCd, rD = slice(0, 16), slice(16, 32), slice(32, N_R)
    Jx, Jv, Jal = Jw[:, :, :N_X], Jw[:, :, N_X:2 * N_X], Jw[:, :, 2 * N_X:]
    # right-hand sides over (δyS, δẏS, δG): 2 + 60 columns
    k = JG.shape[2]
    dX = np.zeros((n, N_X, 2 + k))
    dX[:, ys, 0] = 1.0
    rhs = np.concatenate([Jx[:, rC, ys:ys + 1], np.zeros((n, 16, 1)), JG[:, rC]], axis=2)
    dX[:, dep] = -np.linalg.solve(Jx[:, rC][:, :, dep], rhs)
    dV = np.zeros((n, N_X, 2 + k))
    dV[:, ys, 1] = 1.0
    rhs = np.matmul(Jx[:, rCd], dX)
    rhs[:, :, 1] += Jv[:, rCd, ys]
    rhs[:, :, 2:] += JG[:, rCd]
    dV[:, dep] = -np.linalg.solve(Jv[:, rCd][:, :, dep], rhs)
    rhs = np.matmul(Jx[:, rD], dX) + np.matmul(Jv[:, rD], dV)
    rhs[:, :, 2:] += JG[:, rD]
    dAL = -np.linalg.solve(Jal[:, rD], rhs)
    # batched BLAS (np.matmul), several times faster than einsum's loop on these (n, r, k) stacks
    H = (np.matmul(Jy[:, :, :N_Q], dX[:, :N_Q]) + np.matmul(Jy[:, :, N_Q:2 * N_Q], dV[:, :N_Q])
         + np.matmul(Jy[:, :, 2 * N_Q:], dAL[:, :N_Q]))
    F = dAL[:, ys]
    return H[:, :, :2], H[:, :, 2:], F[:, :2], F[:, 2:]


def reduce_adjoint(Jw: np.ndarray, JG: np.ndarray, Jy: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`reduce` by the adjoint: the same H_z, H_G, F_z, F_G (to rounding), several times cheaper.

    Only nine outputs are wanted (the eight sensors and ÿS) of 2 + k perturbations, so the three block solves
    are made backwards, on the nine output rows (W = C A⁻¹, nine right-hand sides instead of 2 + k), from the
    accelerations to the velocities to the positions, and each perturbation's response is then one product
    −W J_G with the whole column of equations it enters.
    """
    n = len(Jw)
    ys = I_YS
    dep = np.r_[0:ys, ys + 1:N_X]
    rC, rCd, rD = slice(0, 16), slice(16, 32), slice(32, N_R)
    Jx, Jv, Jal = Jw[:, :, :N_X], Jw[:, :, N_X:2 * N_X], Jw[:, :, 2 * N_X:]
    n_out = N_Y + 1
    # the outputs' direct dependence on the accelerations (a, λ), velocities and positions: the sensors read
    # (q, q̇, q̈), the last output is the slip's acceleration
    C3 = np.zeros((n, n_out, N_R - 32))
    C3[:, :N_Y, :N_Q] = Jy[:, :, 2 * N_Q:]
    C3[:, N_Y, ys] = 1.0
    W3 = np.linalg.solve(Jal[:, rD].transpose(0, 2, 1), C3.transpose(0, 2, 1)).transpose(0, 2, 1)
    D2 = -np.matmul(W3, Jv[:, rD])
    D2[:, :N_Y, :N_Q] += Jy[:, :, N_Q:2 * N_Q]
    W2 = np.linalg.solve(Jv[:, rCd][:, :, dep].transpose(0, 2, 1), D2[:, :, dep].transpose(0, 2, 1)).transpose(0, 2, 1)
    D1 = -np.matmul(W3, Jx[:, rD]) - np.matmul(W2, Jx[:, rCd])
    D1[:, :N_Y, :N_Q] += Jy[:, :, :N_Q]
    W1 = np.linalg.solve(Jx[:, rC][:, :, dep].transpose(0, 2, 1), D1[:, :, dep].transpose(0, 2, 1)).transpose(0, 2, 1)
    O_z = np.stack([D1[:, :, ys] - np.matmul(W1, Jx[:, rC, ys:ys + 1])[:, :, 0],
                    D2[:, :, ys] - np.matmul(W2, Jv[:, rCd, ys:ys + 1])[:, :, 0]], axis=2)
    O_G = -np.matmul(np.concatenate([W1, W2, W3], axis=2), JG)
    return O_z[:, :N_Y], O_G[:, :N_Y], O_z[:, N_Y], O_G[:, N_Y]


_LINEARIZERS = BoundedCache("identification linearizers", 4)


def linearizer_for(model: VehicleModel, compiled: bool = True) -> Linearizer:
    """The :class:`Linearizer` of ``model``'s vehicle, built once per vehicle object in this process (a bounded
    cache owned by this module: the least recently used entry goes first)."""
    return _LINEARIZERS.get((model.vehicle, compiled), lambda: Linearizer(model, compiled))


class _Batched:
    """A Function of one sample evaluated on many: inputs and outputs are numpy arrays with one row per sample
    (matrices flattened column-major), all outputs dense.

    Compiled: ``f.map(chunk)`` is compiled to C once (cached on disk) and called through ``ctypes`` on numpy
    buffers, one call per chunk — converting CasADi's DM results to numpy would cost more than the evaluation.
    Interpreted (or when compiling fails, with a warning): ``f.map`` on the CasADi virtual machine.
    """

    def __init__(self, f: ca.Function, chunk: int, compiled: bool):
        self.f, self.chunk = f, chunk
        self.n_in = [f.numel_in(i) for i in range(f.n_in())]
        self.n_out = [f.numel_out(i) for i in range(f.n_out())]
        self._c = None
        if compiled:
            try:
                self._c = self._load(f.map(chunk))
            except CompilationError as exc:
                warnings.warn(f"identification runs interpreted (slower): {exc}", RuntimeWarning, stacklevel=3)

    @staticmethod
    def _load(fm: ca.Function):
        lib = ctypes.CDLL(str(function_library(fm, why="first identification with this vehicle")))
        fn, work = getattr(lib, fm.name()), getattr(lib, fm.name() + "_work")
        fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        fn.restype = ctypes.c_int
        sz = [ctypes.c_longlong() for _ in range(4)]
        work(*[ctypes.byref(v) for v in sz])
        return fn, [v.value for v in sz], lib

    @property
    def compiled(self) -> bool:
        return self._c is not None

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        n = len(inputs[0])
        args = [np.asarray(a, dtype=float).reshape(n, k) for a, k in zip(inputs, self.n_in, strict=True)]
        if self._c is None:
            shapes = [self.f.size_in(i) for i in range(self.f.n_in())]
            out = self.f.map(n)(*[a.reshape(n, c, r).transpose(2, 0, 1).reshape(r, n * c)
                                  for a, (r, c) in zip(args, shapes, strict=True)])
            out = out if isinstance(out, tuple) else (out,)
            return [np.asarray(o).reshape(r, n, c).transpose(1, 2, 0).reshape(n, r * c)
                    for o, (r, c) in zip(out, [self.f.size_out(i) for i in range(self.f.n_out())], strict=True)]
        fn, sz, _ = self._c
        iw, w = np.zeros(max(sz[2], 1), dtype=np.int64), np.zeros(max(sz[3], 1))     # per call: thread-safe
        outs = [np.zeros((n, k)) for k in self.n_out]
        P = ctypes.POINTER(ctypes.c_double)
        for i in range(0, n, self.chunk):
            m = min(self.chunk, n - i)
            # the library is mapped over exactly `chunk` samples: pad the last chunk with its last sample
            blk = [np.ascontiguousarray(a[i:i + m] if m == self.chunk else np.vstack([a[i:i + m]] + [a[i + m - 1:i + m]]
                   * (self.chunk - m))) for a in args]
            res = [np.zeros((self.chunk, k)) for k in self.n_out]
            argp = (P * max(sz[0], len(blk)))(*[b.ctypes.data_as(P) for b in blk])
            resp = (P * max(sz[1], len(res)))(*[r.ctypes.data_as(P) for r in res])
            if fn(argp, resp, iw.ctypes.data, w.ctypes.data, 0) != 0:
                raise RuntimeError(f"{self.f.name()} failed in compiled code")
            for o, r in zip(outs, res, strict=True):
                o[i:i + m] = r[:m]
        return outs
