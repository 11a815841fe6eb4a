"""Rotation matrices and angular velocities, as CasADi expressions (SX or MX) or numpy arrays.

Convention of the thesis (eq. 3.7, 4.2): A(φ, θ, ψ) = Rz(ψ) Ry(θ) Rx(φ), rotating local axes to global.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def rot_x(a):
    """Elementary rotation about X by ``a`` (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def rot_y(a):
    """Elementary rotation about Y by ``a`` (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def rot_z(a):
    """Elementary rotation about Z by ``a`` (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def euler_rotation(phi, theta, psi):
    """A = Rz(ψ) Ry(θ) Rx(φ): roll φ, pitch θ, yaw ψ (thesis eq. 3.7 and 4.2)."""
    return rot_z(psi) @ rot_y(theta) @ rot_x(phi)


def euler_rotation_np(phi, theta, psi) -> np.ndarray:
    """:func:`euler_rotation` in numpy, vectorized: ``(..., 3, 3)`` matrices for angle arrays of shape ``(...)``."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.stack([np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], axis=-1),
                     np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], axis=-1),
                     np.stack([-st, ct * sf, ct * cf], axis=-1)], axis=-2)


def unskew(S):
    """The vector [S32, S13, S21] of a skew-symmetric matrix (thesis eq. 4.13)."""
    return ca.vertcat(S[2, 1], S[0, 2], S[1, 0])


def skew(v):
    """The skew-symmetric matrix of ``v`` (so that ``skew(a) @ b = a × b``)."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def local_angular_velocity(A, angles, dangles):
    """ω̄ = unskew(Aᵀ Ȧ), Ȧ = Σ ∂A/∂αᵢ α̇ᵢ (thesis eq. 4.12–4.14), in the body's own axes.

    Parameters
    ----------
    A
        Rotation matrix as an expression of the symbols ``angles``.
    angles, dangles
        The angle symbols (column) and their time derivatives.
    """
    Adot = 0
    for i in range(angles.numel()):
        Adot = Adot + ca.jacobian(ca.vec(A), angles[i]).reshape((3, 3)) * dangles[i]
    return unskew(A.T @ Adot)
