"""Vehicle kinematics, written once as CasADi SX graphs: rotations, body positions, angular velocities,
contact points and spring ends (thesis ch. 2–4.1; spec "Rotations and positions", "Constraints").

Coordinates: q = [xG2, yG2, zG2, φ2, θ2, ψ2, φ3, θ3, ψ3, w] (10), s = [yS, yT, sP, sQ, sS, sT, sU] (7).
Everything here depends on the vehicle only; the track enters in :mod:`auscultador.model.vehicle_model`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..rotations import euler_rotation, local_angular_velocity
from ..vehicle.parameters import VehicleParameters

Q_NAMES = ("xG2", "yG2", "zG2", "phi2", "theta2", "psi2", "phi3", "theta3", "psi3", "w")
S_NAMES = ("yS", "yT", "sP", "sQ", "sS", "sT", "sU")
CONTACTS = ("P", "Q", "S", "T", "U")
#: Rail of each contact point (thesis eq. 3.10–3.13).
CONTACT_RAIL = {"P": "left", "Q": "right", "S": "left", "T": "left", "U": "right"}
#: Index in s of each contact point's arc length.
CONTACT_S_INDEX = {"P": 2, "Q": 3, "S": 4, "T": 5, "U": 6}
BODIES = (2, 3, 4, 5)


@dataclass
class KinematicsGraph:
    """Symbols and SX expressions of the vehicle's kinematics (built by :func:`build_kinematics`)."""

    q: ca.SX
    s: ca.SX
    dq: ca.SX
    A: dict            # body -> 3×3 rotation (local -> global)
    rG: dict           # body -> centre of gravity
    omega: dict        # body -> angular velocity in local axes (linear in dq)
    contact: dict      # name -> contact point position
    rC: ca.SX
    rD: ca.SX
    functions: dict    # name -> casadi.Function


def build_kinematics(vehicle: VehicleParameters, q: ca.SX | None = None, s: ca.SX | None = None,
                     dq: ca.SX | None = None) -> KinematicsGraph:
    """Build the vehicle's kinematic expressions and their named Functions.

    Functions (all SX): ``body_frames(q) -> (rG2, rG3, rG4, rG5, A2, A3)``,
    ``contact_points(q, s) -> (rP, rQ, rS, rT, rU)``, ``spring_ends(q) -> (rC, rD)``,
    ``angular_velocities(q, dq) -> (w2, w3)`` (bodies 4 and 5 share body 3's rotation).
    Pass existing symbols ``q, s, dq`` to build into a larger SX graph.
    """
    q = ca.SX.sym("q", 10) if q is None else q
    s = ca.SX.sym("s", 7) if s is None else s
    dq = ca.SX.sym("dq", 10) if dq is None else dq
    xyz, ang2, ang3, w = q[0:3], q[3:6], q[6:9], q[9]
    A2 = euler_rotation(ang2[0], ang2[1], ang2[2])
    A3 = euler_rotation(ang3[0], ang3[1], ang3[2])
    A = {2: A2, 3: A3, 4: A3, 5: A3}  # eq. 4.5: the suspensions are parallel to the guide

    rG2 = xyz
    rG3 = rG2 + A2 @ ca.DM(vehicle.G2G3)
    rG5 = rG3 + A3 @ ca.DM(vehicle.G3G5)
    rG4 = rG5 + A3 @ ca.vertcat(vehicle.G5G4_xz[0], w, vehicle.G5G4_xz[1])
    rG = {2: rG2, 3: rG3, 4: rG4, 5: rG5}

    w2 = local_angular_velocity(A2, ang2, dq[3:6])
    w3 = local_angular_velocity(A3, ang3, dq[6:9])
    omega = {2: w2, 3: w3, 4: w3, 5: w3}

    R = vehicle.R
    yS, yT = s[0], s[1]
    down = lambda r: ca.DM([0.0, 0.0, -r])  # noqa: E731 - wheel centre to its lowest point
    uP = ca.DM(vehicle.G4O3) + down(R[2])
    uQ = ca.DM(vehicle.G5O4) + down(R[3])
    uS = ca.DM(vehicle.G4O5) + down(R[4]) + ca.vertcat(0, yS, 0)
    uT = ca.DM(vehicle.G2O1) + down(R[0]) + ca.vertcat(0, yT, 0)
    uU = ca.DM(vehicle.G2O2) + down(R[1])
    contact = {"P": rG4 + A3 @ uP, "Q": rG5 + A3 @ uQ, "S": rG4 + A3 @ uS,
               "T": rG2 + A2 @ uT, "U": rG2 + A2 @ uU}
    rC = rG4 + A3 @ ca.DM(vehicle.uC)
    rD = rG5 + A3 @ ca.DM(vehicle.uD)

    functions = {
        "body_frames": ca.Function("body_frames", [q], [rG2, rG3, rG4, rG5, A2, A3], ["q"],
                                   ["rG2", "rG3", "rG4", "rG5", "A2", "A3"]),
        "contact_points": ca.Function("contact_points", [q, s], [contact[c] for c in CONTACTS], ["q", "s"],
                                      [f"r{c}" for c in CONTACTS]),
        "spring_ends": ca.Function("spring_ends", [q], [rC, rD], ["q"], ["rC", "rD"]),
        "angular_velocities": ca.Function("angular_velocities", [q, dq], [w2, w3], ["q", "dq"],
                                          ["omega2", "omega3"]),
    }
    return KinematicsGraph(q, s, dq, A, rG, omega, contact, rC, rD, functions)
