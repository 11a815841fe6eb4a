"""Samples at rest condensed (identification/rest.py): a run that stands still at its mark gives the same
estimate and σ condensed as sample by sample, with unknowns and fronts (bandwidth) that do not grow with the
standstill; the groups' slip dynamics against the chain written out sample by sample."""

import shutil

import numpy as np
import pytest

import auscultador as au
from auscultador.identification import IdentificationOptions, band_pass, identify
from auscultador.identification.problem import group_dynamics, process_weights, slip_transition
from auscultador.identification.rest import RestGroups
from auscultador.identification.result import BANDS
from auscultador.io.track_files import write_track
from auscultador.sensors import add_sensor_columns, write_measurements

from .synthetic import curved_design, ramped_sine_irregularities, smooth_start_profile

BIASES = {"imu_ax": 0.03, "imu_wz": 0.002, "inclinometer": 3e-4}


def _standstill_run(root, vehicle, rest: float):
    """The twin of test_identification (6 m straight, sinusoids after the calibration section) standing
    ``rest`` s at its mark before it sets off."""
    design = curved_design(6.0, s_curve=7.0)
    s = design[:, 0]
    irr = ramped_sine_irregularities(s)
    run = smooth_start_profile(4.5, 0.9, 1.5, 0.5)
    n0 = int(round(rest / 0.01))
    still = np.column_stack([np.full(n0, 0.5), np.zeros(n0), np.zeros(n0), 0.01 * np.arange(n0)])
    run[:, 3] += rest
    write_track(root / "track", design, irr, np.vstack([still, run]))
    model = au.VehicleModel(vehicle, au.load_track(root / "track", blend=False))
    res = au.simulate(model, options=au.SolverOptions(rtol=1e-8, atol=1e-10, compiled=False))
    add_sensor_columns(model, res, noise=True, seed=5)
    for name, b in BIASES.items():
        res.extra[name] = res.extra[name] + b
    write_measurements(res, root / "measurements.csv")
    (root / "design").mkdir()
    shutil.copy(root / "track" / "trackInput.txt", root / "design" / "trackInput.txt")
    return root


@pytest.fixture(scope="module")
def standstill(tmp_path_factory, vehicle):
    return _standstill_run(tmp_path_factory.mktemp("standstill3"), vehicle, 3.0)


def _identify(folder, vehicle, **options):
    return identify(folder / "measurements.csv", folder / "design", start=0.5, vehicle=vehicle,
                    options=IdentificationOptions(verbose=False, **options))


@pytest.fixture(scope="module")
def condensed(standstill, vehicle):
    return _identify(standstill, vehicle)


def test_condensed_standstill_gives_the_sample_by_sample_estimate(standstill, condensed, vehicle):
    """3 s at rest (300 samples, a third of the run) as 3 groups: the estimate within a small fraction of σ,
    σ within 2 %, the band-passed estimate within a tenth of its σ, the biases within a tenth of theirs."""
    ref = _identify(standstill, vehicle, condense_rest=False)
    rest = condensed.stats["rest"]
    # (209 samples condensed: the 0.2 s advance (encoder_spacing) moves from 0.9 s before the vehicle does; 287
    # with 0.1 s)
    assert rest["groups"] >= 3 and rest["samples_condensed"] > 200 and rest["nodes"] < rest["samples"] - 200
    assert ref.stats["rest"]["groups"] == 0
    # a node's two slip states for every sample condensed into another's node
    assert (ref.stats["iterations"][-1]["unknowns"] - condensed.stats["iterations"][-1]["unknowns"]
            == 2 * (rest["samples"] - rest["nodes"]))
    diff = np.abs(condensed.irregularities - ref.irregularities) / ref.sigma
    assert diff.max() < 0.1, diff.max(axis=0)
    np.testing.assert_allclose(condensed.sigma, ref.sigma, rtol=0.02)
    band = BANDS["0.3_2.5m"]
    d_band = band_pass(ref.s, condensed.irregularities, band) - band_pass(ref.s, ref.irregularities, band)
    assert np.abs(d_band / ref.band_sigma["0.3_2.5m"]).max() < 0.1
    # posterior draws, independent between two problems of different sizes: on a 3 m record their RMS scatter
    # by 5-20 % (the 2.5-7 m band has one or two independent values), so only the short band is compared
    v = ref.band_sigma["0.3_2.5m"]
    rms = np.sqrt(np.mean(v**2, axis=0)) / np.sqrt(np.mean(condensed.band_sigma["0.3_2.5m"] ** 2, axis=0))
    np.testing.assert_allclose(rms, 1.0, atol=0.25)
    for name, b in ref.biases.items():
        sd = ref.stats["bias_sigma"][name]
        assert abs(condensed.biases[name] - b) < 0.1 * sd, name
        assert condensed.stats["bias_sigma"][name] == pytest.approx(sd, rel=0.05), name
    # each sample's residual is rebuilt for the robust loss and the fit statistics
    for name, f in ref.stats["fit"].items():
        assert condensed.stats["fit"][name]["rms"] == pytest.approx(f["rms"], abs=0.02), name
        assert condensed.stats["fit"][name]["downweighted"] == pytest.approx(f["downweighted"], abs=3), name


def test_standstill_unknowns_and_band_do_not_grow_with_its_length(standstill, condensed, tmp_path, vehicle):
    """Twice as long a standstill adds a few slip states (one per group), and neither the frontal solver's
    largest front nor, with the standstills' own unknowns eliminated, the banded solver's band grows; the
    banded solve with the elimination gives the frontal one's estimate."""
    longer = _standstill_run(tmp_path, vehicle, 6.0)
    est6 = _identify(longer, vehicle)
    it3, it6 = condensed.stats["iterations"][-1], est6.stats["iterations"][-1]
    assert it6["unknowns"] - it3["unknowns"] < 60             # 300 samples more: 2 per group, 7 per drift step
    assert it6["bandwidth"] <= it3["bandwidth"] + 4
    banded3, banded6 = (_identify(f, vehicle, solver="banded") for f in (standstill, longer))
    b3, b6 = banded3.stats["iterations"][-1]["bandwidth"], banded6.stats["iterations"][-1]["bandwidth"]
    assert b6 <= b3 + 8, (b3, b6)
    # the banded solver with the standstills eliminated keeps the file's drift rates: compared with the frontal
    # one on those
    assert not any(r["estimated"] for r in banded3.stats["bias_drift_rate"].values())
    frontal = _identify(standstill, vehicle, drift_rates="file")
    # the two solvers' roundoff through three Gauss-Newton steps, not the elimination (uncondensed their first
    # steps differ by 6e-6 on this run too; their estimates here by 0.011 σ at most)
    assert np.all(np.abs(banded3.irregularities - frontal.irregularities) < 0.03 * frontal.sigma)
    np.testing.assert_allclose(banded3.sigma, frontal.sigma, rtol=1e-3)


def test_rest_groups_stay_in_one_drift_step_and_one_second():
    t = 0.01 * np.arange(700)
    s = np.where(t < 3.0, 0.0, 0.5 * (t - 3.0) ** 2)
    jet = np.column_stack([s, np.where(t < 3.0, 0.0, t - 3.0), np.where(t < 3.0, 0.0, 1.0)])
    step = (t // 2.0).astype(int)
    g = RestGroups.from_advance(t, jet, step)
    assert g.count[0] == 1                                    # the first sample alone (the slip's pin)
    big = np.flatnonzero(g.count > 1)
    for k in big:
        members = np.flatnonzero(g.node == k)
        assert np.ptp(t[members]) < 1.0 and len(set(step[members])) == 1 and t[members].max() < 3.0
    assert g.count[big].sum() == 299 and np.all(g.count[g.rep >= 300] == 1)
    r = np.random.default_rng(3).normal(size=(700, 8))
    w = np.random.default_rng(4).uniform(0.5, 2.0, size=(700, 8))
    rn, wn, _ = g.condense(r, w, np.zeros((700, 8, 1)))
    k = big[0]
    m = g.node == k
    np.testing.assert_allclose(wn[k] ** 2, np.sum(w[m] ** 2, axis=0))
    np.testing.assert_allclose(rn[k], np.sum(w[m] ** 2 * r[m], axis=0) / np.sum(w[m] ** 2, axis=0))


def test_node_jacobian_rows_are_the_weighted_means_of_their_samples():
    # the nodes' mean rows made on indexing (any slice or index array) equal the whole-run w²-weighted means
    t = 0.01 * np.arange(700)
    s = np.where(t < 3.0, 0.0, 0.5 * (t - 3.0) ** 2)
    jet = np.column_stack([s, np.where(t < 3.0, 0.0, t - 3.0), np.where(t < 3.0, 0.0, 1.0)])
    g = RestGroups.from_advance(t, jet, (t // 2.0).astype(int))
    rng = np.random.default_rng(5)
    J = rng.normal(size=(700, 8, 3))
    w = rng.uniform(0.5, 2.0, size=(700, 8))
    big = np.flatnonzero(g.count > 1)
    w[g.node == big[1], 2] = 0.0                  # a channel missing in every sample of one node
    _, wn, Jn = g.condense(np.zeros((700, 8)), w, J)
    dense = np.empty((g.n_nodes, 8, 3))
    for k in range(g.n_nodes):
        m = g.node == k
        W2 = np.sum(w[m] ** 2, axis=0)
        dense[k] = np.where(W2[:, None] > 0, np.sum(w[m, :, None] ** 2 * J[m], axis=0)
                            / np.where(W2 > 0, W2, 1.0)[:, None], J[g.rep[k]])
    np.testing.assert_allclose(Jn[0:g.n_nodes], dense, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(Jn[big[0]:big[0] + 5], dense[big[0]:big[0] + 5], rtol=1e-13, atol=1e-15)
    idx = np.array([big[2], 0, big[1], big[2], g.n_nodes - 1])
    np.testing.assert_allclose(Jn[idx], dense[idx], rtol=1e-13, atol=1e-15)
    assert Jn[5:5].shape == (0, 8, 3) and len(Jn) == g.n_nodes


def test_group_dynamics_match_the_chain_sample_by_sample():
    """A group of G samples with one F_z, then the interval to the next block: M, μ, P, g, g′ and the
    covariances of (η̄, η) against the chain z_j+1 = E z_j + Γ u + ε_j written out."""
    dt, sigma, G = 0.01, 1e-3, 7
    Fz = np.array([[-20.5, -28.1], [-30.0, -20.0]])
    dyn = group_dynamics(Fz, np.array([G, 1]), dt, sigma)
    E, Gam = slip_transition(np.repeat(Fz[:1], 2, axis=0), dt)
    E, Gam = E[0], Gam[0]
    Ex, Gx = (x[0] for x in slip_transition(Fz, dt))
    Q = np.diag(1.0 / process_weights(dt, sigma) ** 2)
    A = [np.linalg.matrix_power(E, j) for j in range(G)]
    b = [sum((np.linalg.matrix_power(E, i) @ Gam for i in range(j)), np.zeros(2)) for j in range(G)]
    np.testing.assert_allclose(dyn.M[0], sum(A) / G, rtol=1e-12)
    np.testing.assert_allclose(dyn.mu[0], sum(b) / G, rtol=1e-10, atol=1e-18)
    np.testing.assert_allclose(dyn.P[0], Ex @ A[-1], rtol=1e-12)
    np.testing.assert_allclose(dyn.g[0], Ex @ b[-1] + 0.5 * Gx, rtol=1e-10)
    np.testing.assert_allclose(dyn.g2[0], 0.5 * Gx, rtol=1e-12)
    # η̄ and η as linear maps of the G − 1 inner noises and the last interval's
    maps_mean = [sum((A[j - 1 - i] for j in range(i + 1, G)), np.zeros((2, 2))) / G for i in range(G - 1)]
    maps_next = [Ex @ A[G - 2 - i] for i in range(G - 1)]
    V_mean = sum(Lm @ Q @ Lm.T for Lm in maps_mean)
    V_next = sum(Ln @ Q @ Ln.T for Ln in maps_next) + Q
    C = sum(Lm @ Q @ Ln.T for Lm, Ln in zip(maps_mean, maps_next, strict=True))
    np.testing.assert_allclose(dyn.mean_cov[0], V_mean, rtol=1e-9)
    np.testing.assert_allclose(dyn.step_cov[0], V_next, rtol=1e-9)
    np.testing.assert_allclose(dyn.cross[0], C, rtol=1e-9)
    # a single sample is the plain interval
    np.testing.assert_allclose(dyn.M[1], np.eye(2))
    assert np.all(dyn.mean_cov[1] == 0)


def test_group_dynamics_of_equal_groups_are_each_groups_own():
    """Groups of equal F_z and size are computed once (a settled standstill's): every field as if each were
    alone, mixed with groups of other sizes and single samples."""
    dt, sigma = 0.01, 1e-3
    Fz = np.array([[-20.5, -28.1], [-20.5, -28.1], [-30.0, -20.0], [-20.5, -28.1], [-25.0, -21.0],
                   [-20.5, -28.1]])
    count = np.array([7, 7, 5, 4, 1, 7])
    dyn = group_dynamics(Fz, count, dt, sigma)
    for k in range(len(count) - 1):
        alone = group_dynamics(Fz[k:k + 2], count[k:k + 2], dt, sigma)
        for f in ("M", "mu", "mean_cov"):
            np.testing.assert_allclose(getattr(dyn, f)[k], getattr(alone, f)[0], rtol=1e-12, atol=1e-30)
        for f in ("P", "g", "step_cov", "cross"):
            np.testing.assert_allclose(getattr(dyn, f)[k], getattr(alone, f)[0], rtol=1e-12, atol=1e-30)


def test_nodes_of_equal_rows_take_their_representatives_row():
    """A node whose samples' parameter rows are equal (held nominal rows) is "uniform": its mean row is its
    representative's, the mixed slices and index arrays still the weighted means, and nothing of it is
    spread."""
    from auscultador.identification import sensor_model as sm
    t = 0.01 * np.arange(700)
    s = np.where(t < 3.0, 0.0, 0.5 * (t - 3.0) ** 2)
    jet = np.column_stack([s, np.where(t < 3.0, 0.0, t - 3.0), np.where(t < 3.0, 0.0, 1.0)])
    g = RestGroups.from_advance(t, jet, (t // 2.0).astype(int))
    rng = np.random.default_rng(6)
    y = rng.normal(size=(700, 8))
    big = np.flatnonzero(g.count > 1)
    inside = np.flatnonzero((g.node >= big[1]) & (g.node <= big[2]))     # two nodes of equal rows, and
    held = slice(inside[0] - 3, inside[-1] + 4)                           # the readings' rate's stencil
    y[held] = y[inside[0]]
    params = np.zeros(sm.N_PARAMETERS)
    params[sm.I_ENC_SCALE] = 1.0
    _, J = sm.predict_rows(y, params, 0.01)
    uniform = g.uniform(J)
    assert uniform[big[1]] and uniform[big[2]] and not uniform[big[0]] and not uniform[0]
    w = rng.uniform(0.5, 2.0, size=(700, 8))
    r = rng.normal(size=(700, 8))
    rn, wn, Jn = g.condense(r, w, J)
    from auscultador.identification.rest import NodeJacobian
    plain = NodeJacobian(g, J, w**2, wn**2)                 # every node by its samples' means
    for idx in (slice(0, g.n_nodes), slice(big[1] - 2, big[2] + 3), np.array([big[2], 0, big[1], big[0]])):
        np.testing.assert_allclose(Jn[idx], plain[idx], rtol=1e-12, atol=1e-14)
    dJ, dr = g.spread_rows(r, w, J, rn, Jn)
    dJ_plain, _ = g.spread_rows(r, w, J, rn, plain)
    assert len(dJ) < len(dJ_plain) and np.abs(dJ_plain[np.abs(dJ_plain).max(axis=1) > 1e-12]).size


@pytest.fixture(scope="module")
def long_standstill(tmp_path_factory, vehicle):
    return _standstill_run(tmp_path_factory.mktemp("standstill25"), vehicle, 25.0)


def test_held_nominal_rows_give_the_integrated_estimate(long_standstill, vehicle, monkeypatch):
    """25 s at the mark: the nominal runs hold the standstill's rows once the vehicle has settled (about 14 s
    at the nominal runs' tolerance), and the estimate, its σ and the sensor model are those of nominal runs
    integrated through it."""
    from auscultador.simulation.chunks import ChunkLoop
    held_rows = []
    hold = ChunkLoop._hold

    def counted(self, last, tc, pending):
        held_rows.append(len(tc) - 1)
        return hold(self, last, tc, pending)
    monkeypatch.setattr(ChunkLoop, "_hold", counted)
    held = _identify(long_standstill, vehicle)
    assert len(held_rows) >= 3 and min(held_rows) > 800         # every nominal run held 8 s or more
    monkeypatch.undo()
    full = _identify(long_standstill, vehicle, simulation=au.SolverOptions(rtol=1e-5, atol=1e-7,
                                                                          physical_check="off",
                                                                          hold_at_rest=False))
    # within what the nominal runs' tolerance leaves: cutting the integrated run in chunks of 1000 rows instead of
    # 2500 moves this estimate by 0.033 σ, holding by 0.023 σ (and tolerances a hundredth by 0.012 σ)
    diff = np.abs(held.irregularities - full.irregularities) / full.sigma
    assert diff.max() < 0.05, diff.max(axis=0)
    # σ (its coloured part a Monte Carlo estimate through the residual's spectrum) by 2.6 % at most, the 1000-row
    # chunks by 4.4 %
    np.testing.assert_allclose(held.sigma, full.sigma, rtol=0.04)
    mine, theirs = held.stats["sensor_parameters"], full.stats["sensor_parameters"]
    # (this record's delay is kept in both, 2.04 ± 0.91 ms: a weakly told direction, along which the vehicle's
    # friction moves by 0.055 σ between the two)
    for name, v in mine.items():
        if v["estimated"]:
            assert abs(v["value"] - theirs[name]["value"]) < 0.08 * v["sigma"], name
    assert held.stats["rest"] == full.stats["rest"]


def test_sections_without_a_group_give_the_same_estimate(standstill, condensed, vehicle, monkeypatch):
    """A condensed run made in sections of 150 nodes (the groups in the first few, the rest moving): the
    sections without a group skip the groups' dynamics and sums, and the estimate and σ are the one-section
    run's."""
    from auscultador.identification import estimator
    monkeypatch.setattr(estimator, "SECTION", 150)
    cut = _identify(standstill, vehicle)
    assert cut.stats["rest"] == condensed.stats["rest"]
    d = np.abs(cut.irregularities - condensed.irregularities) / condensed.sigma
    assert d.max() < 1e-3, d.max(axis=0)
    # (the sections' Jacobians are sampled every linearize_every-th node of each: the first step moves by 8e-6
    # of itself, and σ by 1.6e-3 at most on this record, whose 2.5 ms delay (true 0, 2.7 σ) is kept)
    np.testing.assert_allclose(cut.sigma, condensed.sigma, rtol=4e-3)


def test_batch_expm_is_scipys_expm_for_stiff_and_mild_matrices():
    """:func:`batch_expm` (the slip states' transitions, one scaling for the whole stack) against scipy's
    ``expm`` matrix by matrix, for norms from 1e-3 to 300 in one stack."""
    from scipy.linalg import expm

    from auscultador.identification.problem import batch_expm

    rng = np.random.default_rng(3)
    A = rng.standard_normal((60, 3, 3)) * np.logspace(-3, 2.5, 60)[:, None, None]
    A[::7, 1, :2] = [-2e2, -30.0]                   # a stiff, damped slip mode among them
    E = batch_expm(A)
    for a, e in zip(A, E, strict=True):
        ref = expm(a)
        assert np.allclose(e, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max()), (a, e, ref)
    assert batch_expm(np.zeros((0, 3, 3))).shape == (0, 3, 3)
