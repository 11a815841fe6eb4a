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
vehicle (:func:`auscultador.compiled.compile_function`, cached on disk) and evaluated in chunks of samples.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model import N_Q, N_S, VehicleModel
from ..sensors import sensor_function

logger = logging.getLogger(__name__)

N_X = N_Q + N_S                 # coordinates x = (q, s)
N_W = 3 * N_X + 16              # unknowns w = (x, v, a, λ)
N_R = 65                        # equations: 16 position, 16 velocity, 33 of eq. 4.45
N_CONTACTS, N_ORDERS, N_CHANNELS = 5, 3, 4
N_G = N_CONTACTS * N_ORDERS * N_CHANNELS        # irregularity jets, ordered [contact, order, channel]
N_Y = 8                         # fitted sensor channels (all but the encoder)
I_YS, I_VYS, I_AYS = N_Q, N_X + N_Q, 2 * N_X + N_Q
#: Rows of the rail-jet matrix G that hold the four irregularity channels (the others are design channels).
IRREGULARITY_ROWS = slice(6, 10)
CHUNK = 2000                    # samples per evaluation: bounds memory (the raw Jacobians are 65 x 127 each)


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
    z, a
        (n, 2) nominal (yS, ẏS) and (n,) nominal ÿS.
    contacts
        (n, 5) contact arc lengths sP, sQ, sS, sT, sU, m.
    """

    y: np.ndarray
    Hz: np.ndarray
    HG: np.ndarray
    Fz: np.ndarray
    FG: np.ndarray
    z: np.ndarray
    a: np.ndarray
    contacts: np.ndarray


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
        G, G3 = ca.SX.sym("G", 10, 3 * N_CONTACTS), ca.SX.sym("G3", 10, N_CONTACTS)
        C, Cdot, _, A, b = core(t, x[:N_Q], x[N_Q:], v[:N_Q], v[N_Q:], tau, adv, sig, G)
        R = ca.vertcat(C, Cdot, A @ ca.vertcat(a, -lam) - b)
        w = ca.vertcat(x, v, a, lam)
        Jw = ca.jacobian(R, w)
        cols = []
        for k in range(N_CONTACTS):
            jet = G[:, 3 * k:3 * k + 3]
            nxt = ca.horzcat(G[:, 3 * k + 1], G[:, 3 * k + 2], G3[:, k])
            cols.append(ca.jacobian(R, sig[k]) + ca.jtimes(R, ca.vec(jet), ca.vec(nxt)))
        Jw = Jw + ca.horzcat(ca.SX(N_R, N_Q + 2), *cols, ca.SX(N_R, N_W - N_X))
        irr = ca.vertcat(*[G[6 + c, 3 * k + o] for k in range(N_CONTACTS) for o in range(N_ORDERS)
                           for c in range(N_CHANNELS)])
        lin = ca.Function("identification_linearization", [t, x, v, a, lam, tau, adv, sig, G, G3],
                          [Jw, ca.jacobian(R, irr)],
                          ["t", "x", "v", "a", "lam", "tau", "adv", "sig", "G", "G3"], ["J_w", "J_G"])
        ys = sensor_function(model.vehicle)
        q, dq, ddq, s = (ca.SX.sym(n, k) for n, k in (("q", N_Q), ("dq", N_Q), ("ddq", N_Q), ("s", N_S)))
        y = ys(q, dq, ddq, s)
        sens = ca.Function("sensor_jacobian", [q, dq, ddq, s], [y, ca.jacobian(y, ca.vertcat(q, dq, ddq))],
                           ["q", "dq", "ddq", "s"], ["y", "J_y"])
        self.lin, self.sens = lin, sens
        if compiled:
            self.lin, self.sens = _compiled(lin), _compiled(sens)

    def __call__(self, model: VehicleModel, res) -> Sensitivities:
        """Linearize ``model`` (the nominal track) about its run ``res``; chunked over samples."""
        jets = model.functions["track_jets"]
        jet = model.track.channel_jet(False)
        ms = ca.MX.sym("s")
        jet3 = ca.Function("channel_jet3", [ms], [ca.jacobian(jet(ms, ca.MX(0, 1))[2], ms)])
        parts = [self._chunk(jets, jet3, res, slice(i, min(i + CHUNK, len(res))))
                 for i in range(0, len(res), CHUNK)]
        return Sensitivities(*(np.concatenate(p, axis=0) for p in zip(*parts, strict=True)))

    def _chunk(self, jets, jet3, res, rows):
        t = res.t[rows]
        n = len(t)
        qs = np.hstack([res.q[rows], res.s[rows]])
        x, v = qs.T, np.hstack([res.dq[rows], res.ds[rows]]).T
        a = np.hstack([res.ddq[rows], res.dds[rows]]).T
        adv, G = jets.map(n)(t, res.s[rows].T, np.zeros((0, n)))
        sig = res.s[rows, 2:].T
        g3 = jet3.map(N_CONTACTS * n)(sig.T.ravel())
        Jw, JG = self.lin.map(n)(t, x, v, a, res.lam[rows].T, t, adv, sig, G, g3)
        Jw = np.asarray(Jw).reshape(N_R, n, N_W).transpose(1, 0, 2)
        JG = np.asarray(JG).reshape(N_R, n, N_G).transpose(1, 0, 2)
        y, Jy = self.sens.map(n)(res.q[rows].T, res.dq[rows].T, res.ddq[rows].T, res.s[rows].T)
        y = np.asarray(y).T
        Jy = np.asarray(Jy).reshape(N_Y, n, 3 * N_Q).transpose(1, 0, 2)
        Hz, HG, Fz, FG = reduce(Jw, JG, Jy)
        z = np.column_stack([res.s[rows, 0], res.ds[rows, 0]])
        return y, Hz, HG, Fz, FG, z, res.dds[rows, 0], res.s[rows, 2:]


def reduce(Jw: np.ndarray, JG: np.ndarray, Jy: np.ndarray) -> tuple[np.ndarray, ...]:
    """Eliminate everything but z = (yS, ẏS) by the implicit-function theorem, per sample.

    Returns H_z (n, 8, 2), H_G (n, 8, 60), F_z (n, 2), F_G (n, 60).
    """
    free = [I_YS, I_VYS]
    rest = np.setdiff1d(np.arange(N_W), free)
    # δw_rest = −J_rest⁻¹ (J_free δz + J_G δG): one batched LU for both right-hand sides
    M = -np.linalg.solve(Jw[:, :, rest], np.concatenate([Jw[:, :, free], JG], axis=2))
    # sensors depend on (q, dq, ddq): w indices 0:10, 17:27, 34:44; none of them is free
    sel = np.r_[0:N_Q, N_X:N_X + N_Q, 2 * N_X:2 * N_X + N_Q]
    rows = np.searchsorted(rest, sel)
    Hw = np.einsum("nyk,nkj->nyj", Jy, M[:, rows, :])
    a_row = int(np.searchsorted(rest, I_AYS))
    return Hw[:, :, :2], Hw[:, :, 2:], M[:, a_row, :2], M[:, a_row, 2:]


_LINEARIZERS: dict[tuple, Linearizer] = {}
_MAX_LINEARIZERS = 4


def linearizer_for(model: VehicleModel, compiled: bool = True) -> Linearizer:
    """The :class:`Linearizer` of ``model``'s vehicle, built once per vehicle object in this process (a bounded
    cache owned by this module: the oldest entry goes first)."""
    key = (model.vehicle, compiled)
    if key not in _LINEARIZERS:
        if len(_LINEARIZERS) >= _MAX_LINEARIZERS:
            _LINEARIZERS.pop(next(iter(_LINEARIZERS)))
        _LINEARIZERS[key] = Linearizer(model, compiled)
    return _LINEARIZERS[key]


def _compiled(f: ca.Function) -> ca.Function:
    """``f`` compiled to C (on disk by its code's hash), or ``f`` itself with a warning if that fails."""
    from ..compiled import CompilationError, compile_function

    try:
        return compile_function(f)
    except CompilationError as exc:
        warnings.warn(f"identification runs interpreted (slower): {exc}", RuntimeWarning, stacklevel=3)
        return f
