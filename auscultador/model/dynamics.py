"""Mass matrix and generalized forces of the vehicle (thesis ch. 4.2), as SX graphs derived by AD.

L = [H2; Ḡ2; …; H5; Ḡ5] with H = ∂r_G/∂q and Ḡ = ∂ω̄/∂q̇; M = Lᵀ M̂ L (eq. 4.18); Q_g = Lᵀ Q̂_g (4.21);
Q_k = −(∂U/∂q)ᵀ (4.22); Q_v = Lᵀ(Q̂_v − M̂ l q̇) (4.35) where l q̇ = ∂(L q̇)/∂q · q̇ is the velocity-product
term; Q_roz = H_Sᵀ F_roz (4.32) with the creep-Coulomb law (4.28).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..vehicle.parameters import VehicleParameters
from .kinematics import BODIES, KinematicsGraph


@dataclass
class DynamicsGraph:
    """SX expressions of the dynamics in the symbols of a :class:`KinematicsGraph`."""

    L: ca.SX
    Ldot_dq: ca.SX      # l q̇ (24,)
    M_hat: ca.DM
    M: ca.SX
    Q_g: ca.SX
    Q_k: ca.SX
    Q_v: ca.SX
    Q_roz: ca.SX
    V: ca.SX            # gravitational potential energy
    U: ca.SX            # spring potential energy
    T: ca.SX            # kinetic energy
    slip_velocity: ca.SX
    functions: dict


def build_dynamics(vehicle: VehicleParameters, kin: KinematicsGraph) -> DynamicsGraph:
    """Build M(q), the generalized forces and energies, and their named SX Functions.

    Functions: ``mass_matrix(q) -> M``, ``transformation(q) -> L``,
    ``velocity_product(q, dq) -> l_dq`` (= l q̇), ``generalized_forces(q, dq, s) -> (Q_g, Q_k, Q_roz, Q_v, Q)``,
    ``energies(q, dq) -> (T, V, U)``.
    """
    q, dq, s = kin.q, kin.dq, kin.s
    rows, blocks, Qg_hat, Qv_hat = [], [], [], []
    for b in BODIES:
        H = ca.jacobian(kin.rG[b], q)
        G = ca.jacobian(kin.omega[b], dq)
        rows += [H, G]
        m, I = vehicle.masses[b], ca.DM(vehicle.inertia[b])
        blocks.append(ca.diagcat(m * ca.DM.eye(3), I))
        Qg_hat.append(ca.vertcat(0, 0, -m * vehicle.g, 0, 0, 0))
        w = kin.omega[b]
        Qv_hat.append(ca.vertcat(ca.DM.zeros(3), -ca.cross(w, I @ w)))
    L = ca.vertcat(*rows)
    M_hat = ca.diagcat(*blocks)
    Ldot_dq = ca.jtimes(L @ dq, q, dq)
    M = L.T @ M_hat @ L
    Q_g = L.T @ ca.vertcat(*Qg_hat)
    Q_v = L.T @ (ca.vertcat(*Qv_hat) - M_hat @ Ldot_dq)

    length = ca.norm_2(kin.rD - kin.rC)
    U = 0.5 * vehicle.k * (length - vehicle.l0) ** 2
    Q_k = -ca.gradient(U, q)
    V = sum(vehicle.masses[b] * vehicle.g * kin.rG[b][2] for b in BODIES)

    # Creep-Coulomb lateral friction at S (eq. 4.28–4.32). The slip is the velocity of S along the guide's
    # Y axis; min(1/v_lim, 1/|v|) keeps the law continuous and avoids |v| = sqrt(0) in the derivatives.
    rS = kin.contact["S"]
    H_S = ca.jacobian(rS, q)
    d = kin.A[4] @ ca.DM([0, 1, 0])
    slip = ca.dot(d, H_S @ dq)
    F_roz = -vehicle.mu * vehicle.normal_force * slip / ca.fmax(vehicle.v_lim, ca.fabs(slip)) * d
    Q_roz = H_S.T @ F_roz

    nu = L @ dq
    T = 0.5 * ca.dot(nu, M_hat @ nu)
    Q = Q_g + Q_k + Q_roz + Q_v
    functions = {
        "mass_matrix": ca.Function("mass_matrix", [q], [M], ["q"], ["M"]),
        "transformation": ca.Function("transformation", [q], [L], ["q"], ["L"]),
        "velocity_product": ca.Function("velocity_product", [q, dq], [Ldot_dq], ["q", "dq"], ["l_dq"]),
        "generalized_forces": ca.Function("generalized_forces", [q, dq, s], [Q_g, Q_k, Q_roz, Q_v, Q],
                                          ["q", "dq", "s"], ["Q_g", "Q_k", "Q_roz", "Q_v", "Q"]),
        "energies": ca.Function("energies", [q, dq], [T, V, U], ["q", "dq"], ["T", "V", "U"]),
        "slip_velocity": ca.Function("slip_velocity", [q, dq, s], [slip], ["q", "dq", "s"], ["v_slip"]),
    }
    return DynamicsGraph(L, Ldot_dq, M_hat, M, Q_g, Q_k, Q_v, Q_roz, V, U, T, slip, functions)
