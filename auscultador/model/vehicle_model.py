"""The vehicle on a track: constraints, their Jacobians, and the augmented equations of motion (eq. 4.45).

``VehicleModel(vehicle, track)`` assembles the CasADi graph once and exposes it two ways:

- named ``casadi.Function`` objects in ``model.functions`` (inputs ``t, q, s, dq, ds, p``), the building
  blocks of the simulator and of the estimation NLP — ``p`` being the track's irregularity coefficients;
- numpy conveniences ``constraints``, ``accelerations`` and ``initial_state`` at the track's own ``p0``.

Constraints (thesis eq. 3.10–3.17): C = [C_mov; C_P; C_Q; C_S; C_T; C_U] with C_mov = sT − sT_exp(t),
sT_exp(t) = s_V(t) + G2O1_x: the profile's s is the arc length of G2 at the straight start, where the rear
left contact T sits G2O1_x = −0.1 m behind it (spec, "Initial state"). Multipliers are reported with the
the thesis's sign, λ = −x (PostProceso.m).
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from ..errors import InputError
from ..rotations import euler_rotation
from ..track import Track
from ..vehicle.parameters import VehicleParameters
from .dynamics import build_dynamics
from .kinematics import CONTACT_RAIL, CONTACT_S_INDEX, CONTACTS, Q_NAMES, S_NAMES, build_kinematics
from .lazy_functions import LazyFunctions
from .rail_jets import RailJets

N_Q, N_S, N_C = 10, 7, 16


class VehicleModel:
    """The thesis's vehicle on a track, as CasADi graphs built once.

    Parameters
    ----------
    vehicle
        Vehicle parameters (:func:`auscultador.load_vehicle`).
    track
        Track (:func:`auscultador.load_track`); its profile drives ``C_mov``.
    linear_solver
        CasADi linear solver plugin for the augmented system (``"qr"`` is exact and code-generable).
    parametric
        If true, the irregularity spline coefficients are the input ``p`` of every track-dependent function
        (for estimation); if false (default, fast) the track's own are baked in and ``p`` is empty.
    driven
        If false, the driving constraint C_mov is dropped (15 constraints, 2 degrees of freedom: the vehicle
        coasts). For conservation checks; the thesis's model is driven.

    Notes
    -----
    ``functions`` holds, among others:

    ``constraints(t, q, s, p) -> C``
        The 16 constraints.
    ``constraint_jacobians(t, q, s, p) -> (C, C_q, C_s, C_t)``
        By AD.
    ``constraint_rhs(t, q, s, dq, ds, p) -> gamma``
        −Ċ_q q̇ − Ċ_s ṡ − Ċ_t, the right-hand side of the acceleration-level constraints.
    ``augmented_system(t, q, s, dq, ds, p) -> (A, b)``
        The 33×33 matrix and right-hand side of eq. 4.45.
    ``accelerations(t, q, s, dq, ds, p) -> (ddq, dds, lam)``
        Its solution, λ with the thesis's sign.
    ``dae_terms(t, q, s, dq, ds, p) -> (C, Cdot, ddq, dds, lam)``
        All of the above from one evaluation of the graph (what a DAE residual needs).
    ``mass_matrix``, ``transformation``, ``velocity_product``, ``generalized_forces``, ``energies``,
    ``body_frames``, ``contact_points``, ``spring_ends``, ``angular_velocities``
        Vehicle-only SX functions (see :mod:`auscultador.model.kinematics`, :mod:`auscultador.model.dynamics`).
    """

    q_names = Q_NAMES
    s_names = S_NAMES

    def __init__(self, vehicle: VehicleParameters, track: Track, linear_solver: str = "qr",
                 parametric: bool = False, driven: bool = True):
        from ..vehicle.feasibility import check_vehicle_on_track

        check_vehicle_on_track(vehicle, track)  # a curve below min_curve_radius, a speed lifting a wheel
        self.vehicle = vehicle
        self.track = track
        self.parametric = parametric
        self.driven = driven
        self.n_c = N_C if driven else N_C - 1
        self.n_p = track.n_p if parametric else 0
        self.linear_solver = linear_solver
        self.sT_offset = float(vehicle.G2O1[0])
        self._build_graphs()

    # ---- graph construction ----------------------------------------------------------------------------
    # The splines (rails, advance) exist only as MX (CasADi's bspline has no SX form), while everything
    # else is cheapest as one SX graph. The SX core therefore sees each spline through its local quadratic
    # Taylor polynomial about an expansion point that the MX wrapper sets equal to the current argument:
    # g(σ) ≈ g0 + g1 (σ − σ0) + g2 (σ − σ0)²/2 with g_k = g^(k)(σ0). At σ = σ0 the core's values and its
    # AD derivatives up to second order are those of the spline itself, and when the MX wrapper is
    # differentiated (e.g. the DAE Jacobian), the chain rule through σ0 and g_k(σ0) restores the exact
    # higher derivatives. So every derivative still comes from AD, and the track costs a few spline calls.
    def _build_graphs(self) -> None:
        sym = {"t": ca.SX.sym("t"), "q": ca.SX.sym("q", N_Q), "s": ca.SX.sym("s", N_S),
               "dq": ca.SX.sym("dq", N_Q), "ds": ca.SX.sym("ds", N_S)}
        t, q, s, dq, ds = (sym[k] for k in ("t", "q", "s", "dq", "ds"))
        tau = ca.SX.sym("tau")          # expansion time of the advance
        adv = ca.SX.sym("adv", 3)       # s_V, v_V, a_V at tau
        sig = ca.SX.sym("sig", 5)       # expansion points of the five contacts' rail channels
        G = RailJets.symbol()           # [g, g', g''] of each contact's channels, side by side

        kin = build_kinematics(self.vehicle, q=q, s=s, dq=dq)
        dyn = build_dynamics(self.vehicle, kin)
        self.kin, self.dyn = kin, dyn
        self._core_symbols = (t, q, s, dq, ds, tau, adv, sig, G)
        pcore, core = self._cores(self.track.rail_geometry(self.vehicle.L))
        # The MX wrappers of the track's splines cost more than the rest on a long track, and the compiled
        # simulator never needs them: built on the first use of one of them.
        self.functions = LazyFunctions({**kin.functions, **dyn.functions, "model_core": core,
                                         "position_core": pcore}, lambda: self._track_functions(pcore, core))

    def _track_functions(self, pcore: ca.Function, core: ca.Function) -> dict[str, ca.Function]:
        """The track-dependent functions of :attr:`functions` (MX: spline jets, then the SX cores)."""
        # MX wrapper: spline jets at the current arguments, then the SX core.
        mt, mq, ms = ca.MX.sym("t"), ca.MX.sym("q", N_Q), ca.MX.sym("s", N_S)
        mdq, mds, mp = ca.MX.sym("dq", N_Q), ca.MX.sym("ds", N_S), ca.MX.sym("p", self.n_p)
        jet = self.track.channel_jet(self.parametric)
        mG = RailJets.from_track(jet, [ms[CONTACT_S_INDEX[name]] for name in CONTACTS], mp)
        if self.track.profile is not None:
            madv = ca.vertcat(*self.track.advance(mt))
        else:
            madv = ca.MX.zeros(3)
        msig = ms[2:]
        oC, oCq, oCs, oCt = pcore(mt, mq, ms, mt, madv, msig, mG)
        oC2, oCdot, ogamma, oA, ob = core(mt, mq, ms, mdq, mds, mt, madv, msig, mG)
        sol = ca.solve(oA, ob, self.linear_solver)
        ddq, dds, lam = sol[:N_Q], sol[N_Q:N_Q + N_S], -sol[N_Q + N_S:]
        if not self.driven:
            lam = ca.vertcat(0, lam)   # no driving force: keep λ1..λ16 numbered as in the thesis

        f = {}
        pos, pos_n = [mt, mq, ms, mp], ["t", "q", "s", "p"]
        full, full_n = [mt, mq, ms, mdq, mds, mp], ["t", "q", "s", "dq", "ds", "p"]
        f["track_jets"] = ca.Function("track_jets", [mt, ms, mp], [madv, mG], ["t", "s", "p"], ["adv", "G"])
        f["constraints"] = ca.Function("constraints", pos, [oC], pos_n, ["C"])
        f["constraint_jacobians"] = ca.Function("constraint_jacobians", pos, [oC, oCq, oCs, oCt], pos_n,
                                                ["C", "C_q", "C_s", "C_t"])
        f["velocity_constraints"] = ca.Function("velocity_constraints", full, [oCdot], full_n, ["Cdot"])
        f["constraint_rhs"] = ca.Function("constraint_rhs", full, [ogamma], full_n, ["gamma"])
        f["augmented_system"] = ca.Function("augmented_system", full, [oA, ob], full_n, ["A", "b"])
        f["accelerations"] = ca.Function("accelerations", full, [ddq, dds, lam], full_n, ["ddq", "dds", "lam"])
        # Everything a DAE residual needs from one spline-jet evaluation and one SX core call.
        f["dae_terms"] = ca.Function("dae_terms", full, [oC2, oCdot, ddq, dds, lam], full_n,
                                     ["C", "Cdot", "ddq", "dds", "lam"])
        return f

    def _cores(self, rail_geometry: ca.Function) -> tuple[ca.Function, ca.Function]:
        """``position_core`` and ``model_core`` (SX) with the rails given by ``rail_geometry(s, g)``."""
        t, q, s, dq, ds, tau, adv, sig, G = self._core_symbols
        kin, dyn = self.kin, self.dyn
        dt = t - tau
        sV = adv[0] + adv[1] * dt + adv[2] * dt**2 / 2
        parts = [s[5] - (sV + self.sT_offset)] if self.driven else []
        for k, name in enumerate(CONTACTS):
            sx = s[CONTACT_S_INDEX[name]]
            d = sx - sig[k]
            g = RailJets.taylor(G, k, d)
            left, right = rail_geometry(sx, g)
            parts.append(kin.contact[name] - (left if CONTACT_RAIL[name] == "left" else right))
        C = ca.vertcat(*parts)
        x = ca.vertcat(q, s)
        dx = ca.vertcat(dq, ds)
        C_x = ca.jacobian(C, x)
        C_q, C_s = C_x[:, :N_Q], C_x[:, N_Q:]
        C_t = ca.jacobian(C, t)
        Cdot = C_x @ dx + C_t
        # C̈ = C_x ẍ + ∂Ċ/∂x ẋ + ∂Ċ/∂t, so the acceleration constraints read C_x ẍ = −(∂Ċ/∂x ẋ + ∂Ċ/∂t).
        gamma = -(ca.jtimes(Cdot, x, dx) + ca.jacobian(Cdot, t))
        A = ca.blockcat([[dyn.M, ca.SX(N_Q, N_S), C_q.T],
                         [ca.SX(N_S, N_Q), ca.SX(N_S, N_S), C_s.T],
                         [C_q, C_s, ca.SX(self.n_c, self.n_c)]])
        Q = dyn.Q_g + dyn.Q_k + dyn.Q_roz + dyn.Q_v
        b = ca.vertcat(Q, ca.SX(N_S, 1), gamma)

        pcore = ca.Function("position_core", [t, q, s, tau, adv, sig, G], [C, C_q, C_s, C_t],
                            ["t", "q", "s", "tau", "adv", "sig", "G"], ["C", "C_q", "C_s", "C_t"])
        core = ca.Function("model_core", [t, q, s, dq, ds, tau, adv, sig, G], [C, Cdot, gamma, A, b],
                           ["t", "q", "s", "dq", "ds", "tau", "adv", "sig", "G"], ["C", "Cdot", "gamma", "A", "b"])
        return pcore, core

    @cached_property
    def vehicle_cores(self) -> tuple[ca.Function, ca.Function]:
        """``(position_core, model_core)`` free of any track: the start blend is left to the caller's jets.

        Same signatures as ``functions["position_core"]`` / ``["model_core"]``, but the irregularity
        channels of ``G`` must already include the start blend (as :mod:`auscultador.track.tables` gives
        them), so the graph depends on the vehicle only and is compiled once per vehicle.
        """
        return self._cores(self.track.rail_geometry(self.vehicle.L, blend=False))

    @cached_property
    def reference_core(self) -> ca.Function:
        """``reference_core(adv, J) -> (x_ref, v_ref, a_ref)`` (SX): :attr:`reference_motion` from jets.

        ``adv`` = [s_V, v_V, a_V] at t and ``J`` the ``(6, 3)`` jet [g, g', g''] of the design channels
        [Rx, Ry, Rz, φt, θt, ψt] at s_V. As in the model core, the design is seen through its local Taylor
        polynomial about s_V, so values and derivatives are exact (and exact again under AD of a caller
        whose jets come with their own derivatives).
        """
        adv, J, s0 = ca.SX.sym("adv", 3), ca.SX.sym("J", 6, 3), ca.SX.sym("s0")
        d = s0 - adv[0]
        g = J[:, 0] + J[:, 1] * d + J[:, 2] * d**2 / 2
        x0 = self._start_configuration_expr(s0, g[:3], g[3:])
        dx = ca.jacobian(x0, s0)
        ddx = ca.jacobian(dx, s0)
        x, dx, ddx = (ca.substitute(e, s0, adv[0]) for e in (x0, dx, ddx))
        return ca.Function("reference_core", [adv, J], [x, dx * adv[1], ddx * adv[1] ** 2 + dx * adv[2]],
                           ["adv", "J"], ["x_ref", "v_ref", "a_ref"])

    def _start_configuration_expr(self, s0, R0, ang):
        v = self.vehicle
        At = euler_rotation(ang[0], ang[1], ang[2])
        rG2 = R0 + At @ ca.DM(v.g2_start_offset)
        x = v.contact_offsets()
        return ca.vertcat(rG2, ang, ang, v.w_nominal, 0, 0, *(s0 + x[c] for c in "PQSTU"))

    # ---- numpy API ---------------------------------------------------------------------------------------
    @property
    def p0(self) -> np.ndarray:
        """The default ``p``: the track's own irregularity coefficients (empty unless ``parametric``)."""
        return self.track.p0 if self.parametric else np.zeros(0)

    def constraints(self, t: float, q: np.ndarray, s: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """The 16 constraints [C_mov, C_P, C_Q, C_S, C_T, C_U] at a state.

        Parameters
        ----------
        t
            Time, s (enters only through C_mov).
        q, s
            Generalized (10) and non-generalized (7) coordinates.
        p
            Irregularity coefficients; the track's own by default.

        Returns
        -------
        numpy.ndarray
            ``(16,)``.
        """
        self._check_in_track(s)
        p = self.p0 if p is None else p
        return np.asarray(self.functions["constraints"](t, q, s, p)).ravel()

    def accelerations(self, t: float, q: np.ndarray, s: np.ndarray, dq: np.ndarray, ds: np.ndarray,
                      p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Solve the augmented system (eq. 4.45) at a state.

        Returns
        -------
        ddq : numpy.ndarray
            ``(10,)`` generalized accelerations.
        dds : numpy.ndarray
            ``(7,)`` accelerations of the non-generalized coordinates.
        lam : numpy.ndarray
            ``(16,)`` multipliers with the thesis's sign (λ = −x): λ1 the driving force, λ2..16 contact forces.
        """
        self._check_in_track(s)
        p = self.p0 if p is None else p
        out = self.functions["accelerations"](t, q, s, dq, ds, p)
        return tuple(np.asarray(o).ravel() for o in out)

    def _check_in_track(self, s) -> None:
        lo, hi = self.track.s_range
        arc = np.asarray(s, dtype=float).ravel()[2:]
        if np.any(arc < lo) or np.any(arc > hi):
            raise InputError(f"contact arc lengths {arc} leave the track's domain [{lo:.6g}, {hi:.6g}] m",
                             self.track.source)

    # ---- initial state -------------------------------------------------------------------------------
    @cached_property
    def start_configuration(self) -> ca.Function:
        """``start_configuration(s0) -> x``: the spec's straight-start configuration x = [q; s], placed in
        the track frame at the centre-line arc length ``s0`` (G2 over ``s0``, bodies aligned with the frame).

        On a straight, level, irregularity-free start along X it is exact (C = 0); elsewhere it is the
        initial guess of :meth:`initial_state` and the moving reference of the simulator.
        """
        s0 = ca.MX.sym("s0")
        R0, ang = self.track.centre_line(s0)
        x = self._start_configuration_expr(s0, R0, ang)
        return ca.Function("start_configuration", [s0], [x], ["s0"], ["x"])

    @cached_property
    def reference_motion(self) -> ca.Function:
        """``reference_motion(t) -> (x_ref, v_ref, a_ref)``: the start configuration carried along the
        advance, x_ref(t) = start_configuration(s_V(t)), and its first two time derivatives (by AD).

        The simulator's algebraic unknowns are deviations from it, which keeps them small (mm, mrad), so
        IDAS's relative tolerance does not loosen the constraint solve on a long track.
        """
        t = ca.MX.sym("t")
        sV, vV, aV = self.track.advance(t)
        s0 = ca.MX.sym("s0")
        x0 = self.start_configuration(s0)
        dx = ca.jacobian(x0, s0)
        jet = ca.Function("start_configuration_jet", [s0], [x0, dx, ca.jacobian(dx, s0)])
        x, dx_ds, d2x_ds2 = jet(sV)
        v = dx_ds * vV
        a = d2x_ds2 * vV**2 + dx_ds * aV
        return ca.Function("reference_motion", [t], [x, v, a], ["t"], ["x_ref", "v_ref", "a_ref"])

    def straight_start_guess(self, s0: float) -> tuple[np.ndarray, np.ndarray]:
        """Numpy ``(q, s)`` of :attr:`start_configuration` at ``s0``."""
        x = np.asarray(self.start_configuration(s0)).ravel()
        return x[:N_Q], x[N_Q:]

    @property
    def independent(self) -> tuple[int, ...]:
        """Coordinates (indices in x = [q; s]) left free by the constraints: yS, and sT if not driven."""
        return (N_Q + 0,) if self.driven else (N_Q + 0, N_Q + 5)

    @cached_property
    def _initial_solver(self) -> ca.Function:
        ind = self.independent
        dep = [i for i in range(N_Q + N_S) if i not in ind]
        xd = ca.MX.sym("x_dep", len(dep))
        par = ca.MX.sym("par", 1 + len(ind) + self.n_p)  # t, x_ind, p
        x = [None] * (N_Q + N_S)
        for k, i in enumerate(dep):
            x[i] = xd[k]
        for k, i in enumerate(ind):
            x[i] = par[1 + k]
        x = ca.vertcat(*x)
        C = self.functions["constraints"](par[0], x[:N_Q], x[N_Q:], par[1 + len(ind):])
        G = ca.Function("initial_position_residual", [xd, par], [C])
        return ca.rootfinder("initial_position", "newton", G,
                             {"abstol": 1e-14, "abstolStep": 1e-16, "max_iter": 50, "error_on_fail": False})

    def initial_state(self, t0: float | None = None, p: np.ndarray | None = None, speed: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A consistent initial state at the profile's first time (or ``t0``).

        The position constraints are solved by Newton (CasADi ``rootfinder``) from the straight-start guess
        placed at s_V(t0), with the support wheel's slip yS held at 0; the velocity constraints
        C_q q̇ + C_s ṡ = −C_t are then solved with ẏS = 0 (zero velocities when the profile starts at rest).
        An undriven model (``driven=False``) also holds sT at the guess and starts with ṡT = ``speed``.

        Returns
        -------
        q0, s0, dq0, ds0 : numpy.ndarray
            ``(10,)``, ``(7,)``, ``(10,)``, ``(7,)``.
        """
        t0 = self.track.t_range[0] if t0 is None else float(t0)
        p = self.p0 if p is None else np.asarray(p)
        sV = float(self.track.advance(t0)[0])
        qg, sg = self.straight_start_guess(sV)
        xg = np.r_[qg, sg]
        ind = list(self.independent)
        dep = [i for i in range(N_Q + N_S) if i not in ind]
        xd = np.asarray(self._initial_solver(xg[dep], np.r_[t0, xg[ind], p])).ravel()
        x = xg.copy()
        x[dep] = xd
        q0, s0 = x[:N_Q], x[N_Q:]
        res = np.abs(self.constraints(t0, q0, s0, p)).max()
        if not np.isfinite(res) or res > 1e-10:
            raise InputError(f"no consistent initial position near the straight-start guess at s = {sV:.6g} m "
                             f"(residual {res:.3g}); is the start too close to a curve or the track's end?",
                             self.track.source)
        C, C_q, C_s, C_t = (np.asarray(o) for o in self.functions["constraint_jacobians"](t0, q0, s0, p))
        Cx = np.hstack([C_q, C_s])
        dx = np.zeros(N_Q + N_S)
        if not self.driven:
            dx[N_Q + 5] = speed
        rhs = -C_t.ravel() - Cx @ dx
        if np.abs(rhs).max() > 0:
            dx[dep] = np.linalg.solve(Cx[:, dep], rhs)
        return q0, s0, dx[:N_Q], dx[N_Q:]
