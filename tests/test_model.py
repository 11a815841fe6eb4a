"""Physics checks of the model graph: AD against finite differences, structure, the straight start."""

import casadi as ca
import numpy as np
import pytest

import auscultador as au
from auscultador.model import N_Q, N_S


def _state(res, i):
    return res.t[i], res.q[i], res.s[i], res.dq[i], res.ds[i]


def fd_jacobian(fun, x, h=1e-6):
    x = np.asarray(x, float)
    cols = []
    for k in range(len(x)):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.asarray(fun(x + e)).ravel() - np.asarray(fun(x - e)).ravel()) / (2 * h))
    return np.column_stack(cols)


def test_straight_start_is_consistent(straight_model):
    q0, s0, dq0, ds0 = straight_model.initial_state()
    qg, sg = straight_model.straight_start_guess(float(straight_model.track.advance(0.0)[0]))
    assert np.abs(straight_model.constraints(0.0, qg, sg)).max() < 1e-12
    assert np.abs(straight_model.constraints(0.0, q0, s0)).max() < 1e-12
    np.testing.assert_allclose(q0, qg, atol=1e-12)
    assert q0[2] == pytest.approx(0.088) and q0[1] == pytest.approx(-0.0045) and q0[9] == pytest.approx(0.137)
    np.testing.assert_allclose(s0[2:] - q0[0], [0.169, 0.169, 0.120, -0.100, -0.100], atol=1e-12)


def test_initial_state_in_a_curve_on_irregularities(vehicle, curved_track_dir):
    track = au.load_track(curved_track_dir, blend=False)
    model = au.VehicleModel(vehicle, track)
    for t0 in (0.0, 5.0):   # at rest on the start, and moving (v = 1 m/s) inside the clothoid
        q, s, dq, ds = model.initial_state(t0)
        assert np.abs(model.constraints(t0, q, s)).max() < 1e-12
        Cdot = model.functions["velocity_constraints"](t0, q, s, dq, ds, model.p0)
        assert np.abs(np.asarray(Cdot)).max() < 1e-12
    assert np.linalg.norm(dq) > 0.5  # the profile moves at t0 = 5 s


def test_constraint_jacobians_match_finite_differences(model, running_state):
    t, q, s, dq, ds = _state(running_state, -1)
    f = model.functions
    C, C_q, C_s, C_t = (np.asarray(o) for o in f["constraint_jacobians"](t, q, s, model.p0))
    np.testing.assert_allclose(C_q, fd_jacobian(lambda x: f["constraints"](t, x, s, model.p0), q), atol=1e-7)
    np.testing.assert_allclose(C_s, fd_jacobian(lambda x: f["constraints"](t, q, x, model.p0), s), atol=1e-6)
    np.testing.assert_allclose(C_t.ravel(), fd_jacobian(lambda x: f["constraints"](x[0], q, s, model.p0), [t])
                               .ravel(), atol=1e-6)
    assert C_s[0, 5] == 1.0 and np.all(C_q[0] == 0)   # C_mov = sT − sT_exp(t)


def test_constraint_rhs_is_minus_the_velocity_product_of_C(model, running_state):
    # Along any path x(t) = x0 + v t + a t²/2: d²C/dt² = C_x a − γ(x, v). Check γ by a central difference.
    t, q, s, dq, ds = _state(running_state, -1)
    f = model.functions
    rng = np.random.default_rng(0)
    a = rng.normal(size=N_Q + N_S) * 0.1
    x0, v = np.r_[q, s], np.r_[dq, ds]
    h = 1e-4

    def C_at(tau):
        x = x0 + v * tau + 0.5 * a * tau**2
        return np.asarray(f["constraints"](t + tau, x[:N_Q], x[N_Q:], model.p0)).ravel()

    Cdd = (C_at(h) - 2 * C_at(0.0) + C_at(-h)) / h**2
    _, C_q, C_s, _ = (np.asarray(o) for o in f["constraint_jacobians"](t, q, s, model.p0))
    gamma = np.asarray(f["constraint_rhs"](t, q, s, dq, ds, model.p0)).ravel()
    np.testing.assert_allclose(Cdd, np.hstack([C_q, C_s]) @ a - gamma, atol=2e-5)


def test_velocity_product_term_against_time_derivative(model, rng):
    # d/dt (L(q) q̇) = L q̈ + l q̇ along q(t) = q0 + q̇ t + q̈ t²/2
    f = model.functions
    q0 = rng.normal(size=N_Q) * 0.3
    dq0 = rng.normal(size=N_Q)
    ddq = rng.normal(size=N_Q)
    h = 1e-5

    def Lqd(tau):
        q = q0 + dq0 * tau + 0.5 * ddq * tau**2
        return np.asarray(f["transformation"](q)) @ (dq0 + ddq * tau)

    deriv = (Lqd(h) - Lqd(-h)) / (2 * h)
    L = np.asarray(f["transformation"](q0))
    ldq = np.asarray(f["velocity_product"](q0, dq0)).ravel()
    np.testing.assert_allclose(deriv, L @ ddq + ldq, atol=1e-7)


def test_mass_matrix_symmetric_positive_definite(model, rng):
    f = model.functions["mass_matrix"]
    for _ in range(5):
        M = np.asarray(f(rng.normal(size=N_Q) * 0.5))
        np.testing.assert_allclose(M, M.T, atol=1e-15)
        assert np.linalg.eigvalsh(M).min() > 0


def test_kinetic_energy_matches_mass_matrix(model, rng):
    q, dq = rng.normal(size=N_Q) * 0.3, rng.normal(size=N_Q)
    T, _, _ = model.functions["energies"](q, dq)
    M = np.asarray(model.functions["mass_matrix"](q))
    assert float(T) == pytest.approx(0.5 * dq @ M @ dq, rel=1e-12)


def test_conservative_forces_are_gradients_of_potentials(model, rng):
    f = model.functions
    q = rng.normal(size=N_Q) * 0.3
    q[9] = 0.137
    s = np.zeros(N_S)
    Q_g, Q_k, _, _, _ = (np.asarray(o).ravel() for o in f["generalized_forces"](q, np.zeros(N_Q), s))
    V = lambda x: float(f["energies"](x, np.zeros(N_Q))[1])  # noqa: E731
    U = lambda x: float(f["energies"](x, np.zeros(N_Q))[2])  # noqa: E731
    np.testing.assert_allclose(Q_g, -fd_jacobian(V, q).ravel(), atol=1e-6)
    np.testing.assert_allclose(Q_k, -fd_jacobian(U, q).ravel(), atol=1e-7)
    assert np.abs(Q_k).max() > 0.1  # the spring is loaded at w = 0.137


def test_friction_opposes_lateral_slip_and_is_creep_coulomb(model, vehicle):
    f = model.functions
    q = np.r_[0, 0, 0.088, 0, 0, 0, 0, 0, 0, 0.137]
    s = np.zeros(N_S)
    for v_lat, expected in ((0.01, -vehicle.mu * vehicle.normal_force * 0.01 / vehicle.v_lim),
                            (0.2, -vehicle.mu * vehicle.normal_force)):
        dq = np.zeros(N_Q)
        dq[1] = v_lat   # chassis and guide move along Y: S slips along the guide's Y axis
        Q_roz = np.asarray(f["generalized_forces"](q, dq, s)[2]).ravel()
        slip = float(f["slip_velocity"](q, dq, s))
        assert slip == pytest.approx(v_lat)
        assert Q_roz[1] == pytest.approx(expected, rel=1e-12)   # H_S's yG2 column is [0, 1, 0]


def test_rotations_orthonormal_and_angular_velocity(model, rng):
    frames = model.functions["body_frames"]
    wfun = model.functions["angular_velocities"]
    q, dq = rng.normal(size=N_Q), rng.normal(size=N_Q)
    h = 1e-6
    A2, A3 = (np.asarray(a) for a in frames(q)[4:])
    for A in (A2, A3):
        np.testing.assert_allclose(A.T @ A, np.eye(3), atol=1e-14)
        assert np.linalg.det(A) == pytest.approx(1.0)
    Ap = np.asarray(frames(q + h * dq)[5])
    Am = np.asarray(frames(q - h * dq)[5])
    W = A3.T @ (Ap - Am) / (2 * h)
    w3 = np.asarray(wfun(q, dq)[1]).ravel()
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], w3, atol=1e-8)
    np.testing.assert_allclose(W + W.T, 0, atol=1e-8)


def test_augmented_system_solution(model, running_state):
    t, q, s, dq, ds = _state(running_state, -1)
    f = model.functions
    A, b = (np.asarray(o) for o in f["augmented_system"](t, q, s, dq, ds, model.p0))
    ddq, dds, lam = model.accelerations(t, q, s, dq, ds)
    np.testing.assert_allclose(A @ np.r_[ddq, dds, -lam], b.ravel(), atol=1e-9)
    np.testing.assert_allclose(A, A.T, atol=1e-14)
    # λ1 is the driving force, the contact forces carry the weight: ΣF_z ≈ m g (slow, gentle curve)
    m_total = sum(model.vehicle.masses.values())
    vertical = lam[[3, 6, 9, 12, 15]].sum()
    assert vertical == pytest.approx(m_total * model.vehicle.g, rel=0.02)


def test_dae_jacobian_through_spline_jets_is_exact(model, running_state):
    # The SX core sees the rails through local Taylor jets; the MX chain rule must still give exact
    # derivatives of the acceleration-level terms with respect to the contact arc lengths.
    t, q, s, dq, ds = _state(running_state, -1)
    f = model.functions
    ms = ca.MX.sym("s", N_S)
    g = ca.Function("g", [ms], [f["constraint_rhs"](t, q, ms, dq, ds, model.p0)])
    J = ca.Function("J", [ms], [ca.jacobian(g(ms), ms)])
    np.testing.assert_allclose(np.asarray(J(s)), fd_jacobian(g, s, h=1e-6), atol=1e-4, rtol=1e-6)


def test_accelerations_shapes_and_names(model, running_state):
    t, q, s, dq, ds = _state(running_state, -1)
    ddq, dds, lam = model.accelerations(t, q, s, dq, ds)
    assert ddq.shape == (10,) and dds.shape == (7,) and lam.shape == (16,)
    fn = model.functions["accelerations"]
    assert [fn.name_in(i) for i in range(fn.n_in())] == ["t", "q", "s", "dq", "ds", "p"]
    assert [fn.name_out(i) for i in range(fn.n_out())] == ["ddq", "dds", "lam"]


def test_contact_outside_track_is_refused(model):
    q, s, _, _ = model.initial_state()
    s = s.copy()
    s[2] = 1e3
    with pytest.raises(au.InputError, match="leave the track"):
        model.constraints(0.0, q, s)


def test_thesis_start_over_the_first_point(vehicle, tmp_path):
    # The thesis puts G2 over s = 0: the rear wheels sit 0.1 m before the data; the rails continue straight.
    from .synthetic import write_test_track

    folder = write_test_track(tmp_path / "seed_like", length=6.0, t_end=3.0, s_start=0.0)
    track = au.load_track(folder)
    assert track.s_range[0] < -0.1 < track.data_range[0] + 1e-12
    model = au.VehicleModel(vehicle, track)
    q0, s0, _, _ = model.initial_state()
    np.testing.assert_allclose(s0[5:], [-0.1, -0.1], atol=1e-12)
    assert np.abs(model.constraints(0.0, q0, s0)).max() < 1e-12
    # the continuation is the straight tangent: the left rail 0.1 m before the start is at [-0.1, L, 0]
    left, _ = model.track.rails(vehicle.L)(-0.1, np.zeros(0))
    np.testing.assert_allclose(np.asarray(left).ravel(), [-0.1, vehicle.L, 0.0], atol=1e-12)


def test_rail_jets_layout(model):
    # G's columns are each contact's [g, g', g''] side by side; its irregularity entries [contact, order, channel]
    import casadi as ca

    from auscultador.model.kinematics import CONTACT_S_INDEX, CONTACTS
    from auscultador.model.rail_jets import RailJets

    _, s, _, _ = model.initial_state()
    s = s + np.array([0, 0, 2.0, 2.01, 2.02, 2.03, 2.04])   # on the irregularities, past the start blend
    _, G = model.functions["track_jets"](0.0, s, model.p0)
    G = np.asarray(G)
    assert G.shape == RailJets.SHAPE
    jet = model.track.channel_jet(False)
    for k, name in enumerate(CONTACTS):
        expect = np.column_stack([np.asarray(j).ravel() for j in jet(s[CONTACT_S_INDEX[name]], np.zeros(0))])
        np.testing.assert_allclose(G[:, RailJets.columns(k)], expect)
        np.testing.assert_allclose(np.asarray(ca.DM(RailJets.taylor(ca.DM(G), k, 0.0))).ravel(), expect[:, 0])
    entries = np.asarray(ca.DM(RailJets.irregularity_entries(ca.DM(G)))).ravel()
    rows = G[RailJets.IRREGULARITY_ROWS]
    np.testing.assert_allclose(entries, rows.reshape(4, 5, 3).transpose(1, 2, 0).ravel())
    assert np.abs(rows).max() > 0
