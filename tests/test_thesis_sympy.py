"""An independent transcription of the thesis's symbolic pass (auscultador_simbolico.m, eq. 4.1–4.45) in
sympy, on a straight level track without irregularities (rails r_left = [s, L, 0], r_right = [s, −L, 0]),
compared with the CasADi model at random states. Used only here."""

import numpy as np
import pytest

sp = pytest.importorskip("sympy")


def _thesis_functions(v):
    q = sp.symbols("xG2 yG2 zG2 phi2 tet2 psi2 phi3 tet3 psi3 w", real=True)
    dq = sp.symbols("dxG2 dyG2 dzG2 dphi2 dtet2 dpsi2 dphi3 dtet3 dpsi3 dw", real=True)
    s = sp.symbols("yS yT sP sQ sS sT sU", real=True)
    ds = sp.symbols("dyS dyT dsP dsQ dsS dsT dsU", real=True)
    qv, dqv = sp.Matrix(q), sp.Matrix(dq)

    def Rx(a):
        return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])

    def Ry(a):
        return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])

    def Rz(a):
        return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])

    vec = lambda a: sp.Matrix(list(a))  # noqa: E731
    A2 = Rz(q[5]) * Ry(q[4]) * Rx(q[3])
    A3 = Rz(q[8]) * Ry(q[7]) * Rx(q[6])
    rG2 = sp.Matrix(q[0:3])
    rG3 = rG2 + A2 * vec(v.G2G3)
    rG5 = rG3 + A3 * vec(v.G3G5)
    rG4 = rG5 + A3 * sp.Matrix([v.G5G4_xz[0], q[9], v.G5G4_xz[1]])

    def omega(A):
        dA = sp.zeros(3, 3)
        for i in range(10):
            dA += sp.diff(A, q[i]) * dq[i]
        W = A.T * dA
        return sp.Matrix([W[2, 1], W[0, 2], W[1, 0]])

    w2, w3 = omega(A2), omega(A3)
    rows, Mh, Qgh, Qvh = [], [], [], []
    for r, w, m, I in ((rG2, w2, v.masses[2], v.inertia[2]), (rG3, w3, v.masses[3], v.inertia[3]),
                       (rG4, w3, v.masses[4], v.inertia[4]), (rG5, w3, v.masses[5], v.inertia[5])):
        rows += [r.jacobian(qv), w.jacobian(dqv)]
        Mh.append(sp.diag(m, m, m, sp.Matrix(I)))
        Qgh += [0, 0, -m * v.g, 0, 0, 0]
        Iw = sp.Matrix(I) * w
        Qvh += [0, 0, 0] + list(-w.cross(Iw))
    L = sp.Matrix.vstack(*rows)
    Mhat = sp.diag(*Mh)
    l = (L * dqv).jacobian(qv)
    M = L.T * Mhat * L
    Qg = L.T * sp.Matrix(Qgh)
    Qv = L.T * (sp.Matrix(Qvh) - Mhat * l * dqv)
    rC = rG4 + A3 * vec(v.uC)
    rD = rG5 + A3 * vec(v.uD)
    length = sp.sqrt(((rD - rC).T * (rD - rC))[0])
    Qk = -v.k * (length - v.l0) * sp.Matrix([length]).jacobian(qv).T
    R = v.R
    uP = vec(v.G4O3) + sp.Matrix([0, 0, -R[2]])
    uQ = vec(v.G5O4) + sp.Matrix([0, 0, -R[3]])
    uS = vec(v.G4O5) + sp.Matrix([0, 0, -R[4]]) + sp.Matrix([0, s[0], 0])
    uT = vec(v.G2O1) + sp.Matrix([0, 0, -R[0]]) + sp.Matrix([0, s[1], 0])
    uU = vec(v.G2O2) + sp.Matrix([0, 0, -R[1]])
    rP, rQ, rS, rT, rU = rG4 + A3 * uP, rG5 + A3 * uQ, rG4 + A3 * uS, rG2 + A2 * uT, rG2 + A2 * uU
    left = lambda a: sp.Matrix([a, v.L, 0])  # noqa: E731
    right = lambda a: sp.Matrix([a, -v.L, 0])  # noqa: E731
    sTexp = sp.Symbol("sTexp")
    C = sp.Matrix.vstack(sp.Matrix([s[5] - sTexp]), rP - left(s[2]), rQ - right(s[3]), rS - left(s[4]),
                         rT - left(s[5]), rU - right(s[6]))
    x = sp.Matrix(q + s)
    dx = sp.Matrix(dq + ds)
    Cx = C.jacobian(x)
    dCx = (Cx * dx).jacobian(x)
    # Friction (F_roz.m)
    HS = rS.jacobian(qv)
    args = (q, s, dq, ds, sTexp)
    # common subexpressions and no docstring: printing the expressions whole took half of this fixture's 26 s
    f = {name: sp.lambdify(args, expr, "numpy", cse=True, docstring_limit=0) for name, expr in
         dict(M=M, Qg=Qg, Qv=Qv, Qk=Qk, C=C, Cx=Cx, dCx=dCx, HS=HS, A3=A3).items()}
    return f


@pytest.fixture(scope="module")
def thesis(vehicle):
    return _thesis_functions(vehicle)


def _random_state(rng, model, t):
    s0 = float(model.track.advance(t)[0])
    qg, sg = model.straight_start_guess(s0)
    q = qg + rng.normal(size=10) * 0.01
    s = sg + rng.normal(size=7) * 0.01
    return q, s, rng.normal(size=10) * 0.2, rng.normal(size=7) * 0.2


def test_generalized_forces_and_mass_matrix_match_thesis(straight_model, thesis, rng):
    f = straight_model.functions
    for _ in range(3):
        q, s, dq, ds = _random_state(rng, straight_model, 1.0)
        args = (q, s, dq, ds, 0.0)
        np.testing.assert_allclose(np.asarray(f["mass_matrix"](q)), thesis["M"](*args), atol=1e-12)
        Qg, Qk, _, Qv, _ = (np.asarray(o).ravel() for o in f["generalized_forces"](q, dq, s))
        np.testing.assert_allclose(Qg, np.ravel(thesis["Qg"](*args)), atol=1e-12)
        np.testing.assert_allclose(Qk, np.ravel(thesis["Qk"](*args)), atol=1e-12)
        np.testing.assert_allclose(Qv, np.ravel(thesis["Qv"](*args)), atol=1e-11)


def test_constraints_and_accelerations_match_thesis(straight_model, thesis, vehicle, rng):
    model = straight_model
    for t in (0.5, 3.0):
        sV, vV, aV = (float(x) for x in model.track.advance(t))
        sTexp = sV + vehicle.G2O1[0]
        q, s, dq, ds = _random_state(rng, model, t)
        args = (q, s, dq, ds, sTexp)
        np.testing.assert_allclose(model.constraints(t, q, s), np.ravel(thesis["C"](*args)), atol=1e-12)
        # eq. 4.45 assembled and solved the thesis's way (EcsMovimiento.m)
        M = thesis["M"](*args)
        Cx = np.asarray(thesis["Cx"](*args), float)
        dCx = np.asarray(thesis["dCx"](*args), float)
        Cq, Cs = Cx[:, :10], Cx[:, 10:]
        dC_t = np.r_[-aV, np.zeros(15)]
        HS = np.asarray(thesis["HS"](*args), float)
        d = np.asarray(thesis["A3"](*args), float) @ np.array([0, 1, 0])
        vdes = (d @ HS @ dq) * d
        nv = np.linalg.norm(vdes)
        F = -vehicle.mu * vehicle.normal_force * vdes / (vehicle.v_lim if nv < vehicle.v_lim else nv)
        Q = (np.ravel(thesis["Qg"](*args)) + np.ravel(thesis["Qk"](*args)) + np.ravel(thesis["Qv"](*args))
             + HS.T @ F)
        A = np.block([[M, np.zeros((10, 7)), Cq.T], [np.zeros((7, 17)), Cs.T], [Cq, Cs, np.zeros((16, 16))]])
        b = np.r_[Q, np.zeros(7), -dCx[:, :10] @ dq - dCx[:, 10:] @ ds - dC_t]
        x = np.linalg.solve(A, b)
        ddq, dds, lam = model.accelerations(t, q, s, dq, ds)
        np.testing.assert_allclose(ddq, x[:10], rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(dds, x[10:17], rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(lam, -x[17:], rtol=1e-7, atol=1e-7)
