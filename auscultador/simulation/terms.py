"""The two backends of the simulator's DAE: the model's own spline functions (interpreted) or the vehicle's
track-free cores fed by the C track tables (compiled). Both give the reference motion, the constraint Jacobians
and the DAE terms in the same signature, so :class:`~auscultador.simulation.simulator.Simulator` builds one graph
on either.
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

    def dae_terms(self, t, q, s, dq, ds, P):
        return self.model.functions["dae_terms"](t, q, s, dq, ds, P)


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

    def dae_terms(self, t, q, s, dq, ds, P):
        adv, G = self._jets(t, s, P)
        C, Cdot, _, A, b = self.core(t, q, s, dq, ds, t, adv, s[2:], G)
        sol = ca.solve(A, b, self.model.linear_solver)
        lam = -sol[N_Q + N_S:]
        if not self.model.driven:
            lam = ca.vertcat(0, lam)
        return C, Cdot, sol[:N_Q], sol[N_Q:N_Q + N_S], lam
