"""The two backends of the simulator's DAE: the model's own spline functions (interpreted) or the vehicle's
track-free cores fed by the C track tables (compiled). Both give the reference motion, the constraint Jacobians,
the augmented system (eq. 4.45: ``system -> (C, Cdot, A, b)``) and the DAE terms in the same signature, so
:class:`~auscultador.simulation.simulator.Simulator` builds one graph on either.
"""

from __future__ import annotations

import casadi as ca

from ..model import N_Q, N_S, VehicleModel
from ..model.kinematics import CONTACT_S_INDEX, CONTACTS


class InterpretedTerms:
    """The model's own MX functions (splines through CasADi ``bspline``): ``P`` is the irregularity ``p``."""

    def __init__(self, model: VehicleModel):
        self.model = model
        self.n_P = model.n_p

    def reference(self, t, P):
        return self.model.reference_motion(t)

    def jacobians(self, t, q, s, P):
        return self.model.functions["constraint_jacobians"](t, q, s, P)

    def system(self, t, q, s, dq, ds, P):
        f = self.model.functions
        adv, G = f["track_jets"](t, s, P)
        C, Cdot, _, A, b = f["model_core"](t, q, s, dq, ds, t, adv, s[2:], G)
        return C, Cdot, A, b


class TableTerms:
    """The vehicle's track-free cores fed by the C track tables: ``P`` is a :class:`TrackTable` address."""

    n_P = 1

    def __init__(self, model: VehicleModel, adv: ca.Function, chan: ca.Function):
        self.model = model
        self.adv, self.chan = adv, chan
        self.pcore, self.core = model.vehicle_cores

    def _jets(self, t, s, P):
        adv = self.adv(t, P)
        G = ca.horzcat(*[self.chan(s[CONTACT_S_INDEX[c]], P) for c in CONTACTS])
        return adv, G

    def reference(self, t, P):
        adv = self.adv(t, P)
        J = self.chan(adv[0], P)
        return self.model.reference_core(adv, J[:6, :])

    def jacobians(self, t, q, s, P):
        adv, G = self._jets(t, s, P)
        return self.pcore(t, q, s, t, adv, s[2:], G)

    def system(self, t, q, s, dq, ds, P):
        adv, G = self._jets(t, s, P)
        C, Cdot, _, A, b = self.core(t, q, s, dq, ds, t, adv, s[2:], G)
        return C, Cdot, A, b


def _null_space_projection(A, b, ind, dep):
    """``(M, Q, Cx, N, g, a_ind)`` of eq. 4.45's system ``A, b`` (see :func:`independent_accelerations`)."""
    n_x = N_Q + N_S
    M, Cx = A[:N_Q, :N_Q], A[n_x:, :n_x]
    Q, gamma = b[:N_Q], b[n_x:]
    ni = len(ind)
    sol = ca.solve(Cx[:, dep], ca.horzcat(Cx[:, ind], gamma), "qr")
    E_ind, E_dep = ca.DM.zeros(n_x, ni), ca.DM.zeros(n_x, len(dep))
    for k, i in enumerate(ind):
        E_ind[i, k] = 1
    for k, i in enumerate(dep):
        E_dep[i, k] = 1
    N, g = E_ind - E_dep @ sol[:, :ni], E_dep @ sol[:, ni]
    Nq, gq = N[:N_Q, :], g[:N_Q]      # only q carries mass: the s rows of M and Q are zero
    Mr, r = Nq.T @ M @ Nq, Nq.T @ (Q - M @ gq)
    a_ind = r / Mr if ni == 1 else ca.solve(Mr, r, "qr")
    return M, Q, Cx, N, g, a_ind


def independent_accelerations(A, b, ind, dep):
    """The accelerations of the independent coordinates ``ind`` that solve the augmented system ``A, b``.

    Equivalent to ``solve(A, b)[ind]`` (eq. 4.45) by projection onto the null space of the constraint
    Jacobian (Maggi's equations): the acceleration constraints C_x ẍ = γ give ẍ = N ẍ_ind + g with
    ``N[ind] = I``, ``N[dep] = −C_dep⁻¹ C_ind``, ``g[dep] = C_dep⁻¹ γ``; as Nᵀ C_xᵀ = 0, the multipliers drop out
    of Nᵀ (M ẍ − Q) = 0, leaving an ``n_ind``-square system. One 16×16 factorization (the one IDAS's Newton
    needs anyway to be regular: cond ≈ 75 for yS) replaces the 33×33 one.
    """
    return _null_space_projection(A, b, ind, dep)[-1]


def augmented_solution(A, b, ind, dep):
    """``(ddx, mu)``: the whole solution of the augmented system (eq. 4.45) through the same projection.

    ẍ = N ẍ_ind + g, then the multipliers from the dependent rows of C_xᵀ μ = [Q − M q̈; 0] (a transposed
    16×16 solve): two small factorizations instead of the 33×33 one, same solution up to rounding.
    """
    M, Q, Cx, N, g, a_ind = _null_space_projection(A, b, ind, dep)
    ddx = N @ a_ind + g
    f = ca.vertcat(Q - M @ ddx[:N_Q], ca.MX.zeros(N_S, 1))
    mu = ca.solve(Cx[:, dep].T, f[dep], "qr")
    return ddx, mu
