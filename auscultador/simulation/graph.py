"""The CasADi graphs of a run, built once on a terms backend (:mod:`.terms`): the DAE residual IDAS integrates,
the post-processing of its states into output rows, and what a run's start needs.

The same graphs are interpreted (the model's MX splines) or compiled into the vehicle's library
(:func:`~auscultador.simulation.library.vehicle_library`, track tables as data).
"""

from __future__ import annotations

import casadi as ca

from ..model import N_Q, N_S, VehicleModel
from .terms import augmented_solution, independent_accelerations

N_X = N_Q + N_S


def _full(xs: ca.MX, zs: ca.MX, ind: list[int], dep: list[int]) -> tuple[list, list]:
    """Coordinates and velocities in x = [q; s] order from IDAS's ``x = [x_ind, v_ind]``, ``z = [x_dep, v_dep]``."""
    ni, nd = len(ind), len(dep)
    x, v = [None] * N_X, [None] * N_X
    for k, i in enumerate(ind):
        x[i], v[i] = xs[k], xs[ni + k]
    for k, i in enumerate(dep):
        x[i], v[i] = zs[k], zs[nd + k]
    return x, v


def dae_function(terms, ind: list[int], dep: list[int]) -> ca.Function:
    """``vehicle_dae(x, z, p, t) -> (ode, alg)``: Maggi's independent accelerations and the constraints.

    ``p = [t_offset, P]`` (the chunk's start time and the track parameter); the unknowns are deviations from the
    moving reference (see :meth:`VehicleModel.reference_motion`).
    """
    ni, nd = len(ind), len(dep)
    xd, z = ca.MX.sym("x", 2 * ni), ca.MX.sym("z", 2 * nd)
    par, t_rel = ca.MX.sym("p", 1 + terms.n_P), ca.MX.sym("t")
    t, P = par[0] + t_rel, par[1:]
    x, v = _full(xd, z, ind, dep)
    x_ref, v_ref, a_ref = terms.reference(t, P)
    x, v = ca.vertcat(*x) + x_ref, ca.vertcat(*v) + v_ref
    C, Cdot, A, b = terms.system(t, x[:N_Q], x[N_Q:], v[:N_Q], v[N_Q:], P)
    acc = independent_accelerations(A, b, ind, dep)
    return ca.Function("vehicle_dae", [xd, z, par, t_rel], [ca.vertcat(xd[ni:], acc - a_ref[ind]),
                                                             ca.vertcat(C, Cdot)],
                       ["x", "z", "p", "t"], ["ode", "alg"])


def post_function(model: VehicleModel, terms, ind: list[int], dep: list[int]) -> ca.Function:
    """``vehicle_post(t, x, v, P) -> (x, v, ddq, dds, lam, C, Cdot)`` for one full state.

    IDAS's steps satisfy the constraints to its Newton tolerance, but output times between steps are
    interpolated, which leaves a residual of the order of the local error. One Newton step on the position
    constraints (x_j held) and an exact solve of the velocity constraints (v_j held) put each row back on the
    constraint manifold (|C| ~ 1e-14); the integration itself is not altered.
    """
    nd = len(dep)
    tt, xx, vv = ca.MX.sym("t"), ca.MX.sym("x", N_X), ca.MX.sym("v", N_X)
    PP = ca.MX.sym("P", terms.n_P)
    E = ca.DM.zeros(N_X, nd)
    for k, i in enumerate(dep):
        E[i, k] = 1
    C, C_q, C_s, _ = terms.jacobians(tt, xx[:N_Q], xx[N_Q:], PP)
    xk = xx - E @ ca.solve(ca.horzcat(C_q, C_s)[:, dep], C, "qr")
    _, C_q, C_s, C_t = terms.jacobians(tt, xk[:N_Q], xk[N_Q:], PP)
    Cx = ca.horzcat(C_q, C_s)
    vk = vv - E @ ca.solve(Cx[:, dep], Cx @ vv + C_t, "qr")
    C, Cdot, A, b = terms.system(tt, xk[:N_Q], xk[N_Q:], vk[:N_Q], vk[N_Q:], PP)
    ddx, mu = augmented_solution(A, b, ind, dep)
    ddq, dds, lam = ddx[:N_Q], ddx[N_Q:], -mu        # λ with the thesis's sign
    if not model.driven:
        lam = ca.vertcat(0, lam)   # no driving force: λ1..λ16 numbered as in the thesis
    return ca.Function("vehicle_post", [tt, xx, vv, PP], [xk, vk, ddq, dds, lam, C, Cdot],
                       ["t", "x", "v", "p"], ["x_out", "v_out", "ddq", "dds", "lam", "C", "Cdot"])


def rows_function(post: ca.Function, terms, ind: list[int], dep: list[int]) -> ca.Function:
    """``vehicle_rows(t, x, z, P) -> row``: :func:`post_function` from IDAS's own states (deviations from the
    reference motion, evaluated in the same graph), all outputs in one dense row: what the simulator evaluates
    for every output time."""
    tt, PP = ca.MX.sym("t"), ca.MX.sym("P", terms.n_P)
    xs, zs = ca.MX.sym("x", 2 * len(ind)), ca.MX.sym("z", 2 * len(dep))
    xr, vr, _ = terms.reference(tt, PP)
    xa, va = _full(xs, zs, ind, dep)
    row = ca.densify(ca.vertcat(*post(tt, ca.vertcat(*xa) + xr, ca.vertcat(*va) + vr, PP)))
    return ca.Function("vehicle_rows", [tt, xs, zs, PP], [row], ["t", "x", "z", "p"], ["row"])


def start_functions(terms) -> tuple[ca.Function, ca.Function]:
    """``vehicle_position(t, x, P) -> [C; vec(C_x); C_t]`` and ``vehicle_reference(t, P) -> [x_ref; v_ref]``: what
    a run's start needs (the guess, Newton on the positions, the velocities), so that a compiled run evaluates no
    interpreted graph of the model."""
    tt, xx, PP = ca.MX.sym("t"), ca.MX.sym("x", N_X), ca.MX.sym("P", terms.n_P)
    C, C_q, C_s, C_t = terms.jacobians(tt, xx[:N_Q], xx[N_Q:], PP)
    pos_out = ca.densify(ca.vertcat(C, ca.vec(ca.horzcat(C_q, C_s)), C_t))
    position = ca.Function("vehicle_position", [tt, xx, PP], [pos_out], ["t", "x", "p"], ["C_Cx_Ct"])
    xr, vr, _ = terms.reference(tt, PP)
    reference = ca.Function("vehicle_reference", [tt, PP], [ca.densify(ca.vertcat(xr, vr))], ["t", "p"], ["x_v"])
    return position, reference


def vehicle_functions(model: VehicleModel, terms, ind: list[int]) -> tuple[ca.Function, ...]:
    """``(vehicle_dae, vehicle_post, vehicle_rows, vehicle_position, vehicle_reference)`` of ``model`` with the
    independent coordinates ``ind`` (indices in x = [q; s]) on a terms backend."""
    ind = [int(i) for i in ind]
    dep = [i for i in range(N_X) if i not in ind]
    post = post_function(model, terms, ind, dep)
    return (dae_function(terms, ind, dep), post, rows_function(post, terms, ind, dep), *start_functions(terms))
