"""The frontal factorization of the whole-run normal equations against dense algebra and the banded solver."""

import os

import numpy as np
import pytest
import scipy.sparse as sps

from auscultador.identification.banded import BorderedBandedSystem
from auscultador.identification.frontal import FrontalEquations
from auscultador.identification.linearization import N_CHANNELS
from auscultador.identification.problem import Blocks, CardinalBasis, Layout, NormalEquations

N_BORDER, WIDTH, REACH = 5, 6, 3


def _problem(rng, n_t=160, rest=(40, 100)):
    """Blocks shaped like the identification's: sample k sees z_k, z_k+1, the coefficients of a window that
    advances along the track (it stands still over the samples ``rest``: a standstill), and the border."""
    advance = np.cumsum(np.where((np.arange(n_t) >= rest[0]) & (np.arange(n_t) < rest[1]), 0.0, 0.4))
    lo = np.floor(advance).astype(int)
    basis = CardinalBasis(s0=0.0, h=1.0, n=int(lo.max()) + WIDTH + 2)
    layout = Layout(n_t, basis, lo + WIDTH / 2, N_BORDER)
    k = np.arange(n_t)
    zk = np.minimum(k, n_t - 2)
    z_cols = np.column_stack([2 * zk, 2 * zk + 1, 2 * zk + 2, 2 * zk + 3])
    coeff = layout.coeff_id((lo[:, None] + np.arange(WIDTH))[:, :, None], np.arange(N_CHANNELS)).reshape(n_t, -1)
    cols = np.concatenate([z_cols, coeff, np.broadcast_to(layout.n_A + np.arange(N_BORDER), (n_t, N_BORDER))], axis=1)
    J = rng.standard_normal((n_t, 6, cols.shape[1]))
    blocks = Blocks(J=J, r=rng.standard_normal((n_t, 6)), cols=cols)
    # a banded prior on each channel's coefficients (reach REACH), positive definite
    n = basis.n
    diags = [np.full(n, 4.0)] + [np.full(n - d, 0.5 / d) for d in range(1, REACH + 1)]
    Q = sps.diags(diags + diags[1:], [0] + list(range(1, REACH + 1)) + [-d for d in range(1, REACH + 1)]).tocsr()
    current = rng.standard_normal((n, N_CHANNELS))
    precision = np.full(N_BORDER, 2.0)
    return layout, blocks, Q, current, precision


def _fill(neq, layout, blocks, Q, current, precision):
    neq.add(blocks)
    for c in range(N_CHANNELS):
        neq.add_precision(layout.coeff_id(np.arange(layout.basis.n), c), Q, current[:, c])
    neq.add_precision(np.array([0, 1]), sps.identity(2, format="csr"), np.zeros(2))
    neq.add_corner_prior(precision, np.ones(N_BORDER))
    return neq


@pytest.fixture(scope="module")
def systems():
    rng = np.random.default_rng(7)
    layout, blocks, Q, current, precision = _problem(rng)
    clock = np.full(layout.n_A, -1)
    clock[:2 * layout.n_t] = np.repeat(np.arange(layout.n_t) // 8, 2)
    front = _fill(FrontalEquations(layout, clock), layout, blocks, Q, current, precision)
    neq = _fill(NormalEquations(layout, layout.n_A - 1), layout, blocks, Q, current, precision)
    band, border, corner, g, h = neq.matrices()
    nA = layout.n_A
    A = np.zeros((nA, nA))
    for d in range(band.shape[0]):
        idx = np.arange(nA - d)
        A[idx + d, idx] = band[d, :nA - d]
        A[idx, idx + d] = band[d, :nA - d]
    M = np.block([[A, border], [border.T, corner]])
    return {"layout": layout, "front": front, "system": front.factorize(), "M": M, "g": g, "h": h,
            "banded": BorderedBandedSystem(band, border, corner)}


def test_frontal_solve_matches_dense_algebra(systems):
    s = systems
    g, h = s["front"].rhs()
    np.testing.assert_allclose(g, s["g"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(h, s["h"], rtol=1e-12, atol=1e-12)
    x, y = s["system"].solve(g, h)
    ref = np.linalg.solve(s["M"], np.concatenate([s["g"], s["h"]]))
    np.testing.assert_allclose(np.concatenate([x, y]), ref, rtol=1e-9, atol=1e-10)


def test_frontal_covariances_match_the_dense_inverse(systems):
    s, lay = systems, systems["layout"]
    inv = np.linalg.inv(s["M"])
    nA = lay.n_A
    np.testing.assert_allclose(s["system"].corner_covariance(), inv[nA:, nA:], rtol=1e-9, atol=1e-12)
    cov = s["system"].coefficient_covariance(max(REACH, WIDTH - 1))
    n = lay.basis.n
    for c in range(N_CHANNELS):
        for d in sorted({0, 1, REACH, WIDTH - 1}):
            # pairs up to the prior's reach anywhere; wider ones where the samples see both (the last two
            # knots are seen by the prior only)
            ja = np.arange(n - d - (2 if d > REACH else 0))
            pa = lay.position[lay.coeff_id(ja, c)]
            pb = lay.position[lay.coeff_id(ja + d, c)]
            np.testing.assert_allclose(cov(ja, ja + d, c), inv[pa, pb], rtol=1e-8, atol=1e-12)


def test_frontal_draws_have_the_posterior_covariance(systems):
    """The draws are L⁻ᵀ w: with w the identity's columns their outer product is exactly M⁻¹."""
    s, lay = systems, systems["layout"]
    sys_ = s["system"]
    W = sys_._back(np.eye(sys_.n))
    ids_to_pos = np.concatenate([lay.position[:lay.n_A], np.arange(lay.n_A, sys_.n)])
    P = np.empty_like(W)
    P[ids_to_pos] = W
    np.testing.assert_allclose(P @ P.T, np.linalg.inv(s["M"]), rtol=1e-8, atol=1e-12)


def test_frontal_draws_in_id_order_do_not_depend_on_how_many_a_call_takes(systems):
    """``sample_ids`` is ``_back`` on each draw's own normals, in id order: 3 draws are the first 3 of 5; and
    a solve in the right-hand sides' memory is the solve."""
    sys_ = systems["system"]
    five = sys_.sample_ids(np.random.default_rng(3), 5)
    three = sys_.sample_ids(np.random.default_rng(3), 3)
    np.testing.assert_allclose(three, five[:, :3], rtol=1e-10, atol=1e-13)     # the BLAS rounds k columns apart
    rng = np.random.default_rng(3)
    w = np.column_stack([rng.standard_normal(sys_.n) for _ in range(5)])
    np.testing.assert_allclose(five, sys_._back(w), rtol=1e-10, atol=1e-13)
    g = np.random.default_rng(4).standard_normal((sys_.n, 4))
    ref = sys_.solve_ids(g)
    same = g.copy()
    out = sys_.solve_ids(same, overwrite=True)
    assert out is same
    np.testing.assert_allclose(out, ref, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(systems["M"] @ _positions(systems["layout"], sys_.n, ref), _positions(
        systems["layout"], sys_.n, g), rtol=1e-9, atol=1e-9)


def _positions(lay, n, x_ids):
    out = np.empty_like(x_ids)
    out[np.concatenate([lay.position[:lay.n_A], np.arange(lay.n_A, n)])] = x_ids
    return out


def test_frontal_front_does_not_grow_with_a_standstill():
    """A standstill 10x longer leaves the largest front as it is (the band would grow with it)."""
    fronts = []
    for rest in ((40, 60), (40, 240)):
        rng = np.random.default_rng(3)
        layout, blocks, Q, current, precision = _problem(rng, n_t=300, rest=rest)
        clock = np.full(layout.n_A, -1)
        clock[:2 * layout.n_t] = np.repeat(np.arange(layout.n_t) // 8, 2)
        front = _fill(FrontalEquations(layout, clock), layout, blocks, Q, current, precision)
        front.factorize()
        fronts.append((front.bw, NormalEquations.bandwidth(layout, [blocks])))
    assert fronts[1][0] <= fronts[0][0] + 2
    assert fronts[1][1] > 3 * fronts[0][1]


@pytest.mark.parametrize("vectored", [True, False], ids=["preadv", "plain"])
def test_spill_round_trips_records_in_memory_and_on_disk(tmp_path, monkeypatch, vectored):
    """Records come back as written (dtype, shape, values, padding to 8 bytes between arrays), with the
    vectored positional calls and, on a system without them, with plain reads and writes."""
    from auscultador.identification.spill import Spill

    if not vectored:
        for name in ("pwritev", "preadv", "pwrite", "readv"):
            monkeypatch.delattr(os, name, raising=False)

    rng = np.random.default_rng(1)
    records = [(rng.standard_normal((3, 4)), np.arange(5), np.zeros((0, 2)), np.array([True, False]))
               for _ in range(4)]
    store = Spill(threshold=200, folder=tmp_path)       # the first record in memory, the rest on disk
    for r in records:
        store.append(*r)
    assert store.on_disk and len(store) == 4
    for i in (3, 0, 2, 1):
        for a, b in zip(store[i], records[i], strict=True):
            assert a.dtype == b.dtype and a.shape == b.shape
            np.testing.assert_array_equal(a, b)
    # the passes that read several records at once (a chunk smaller than one record, then all of them)
    ahead = store.read_ahead(chunk=150)
    for chunk in (1, 150, 10**6):
        for reverse in (False, True):
            got = list(store.records(reverse=reverse, chunk=chunk))
            want = records[::-1] if reverse else records
            assert len(got) == len(want)
            for g, w in zip(got, want, strict=True):
                for a, b in zip(g, w, strict=True):
                    assert a.dtype == b.dtype and a.shape == b.shape
                    np.testing.assert_array_equal(a, b)
    for i in (1, 2, 3, 0, 3):
        for a, b in zip(ahead[i], records[i], strict=True):
            np.testing.assert_array_equal(a, b)
    # unlinked once open (a killed run leaves no file behind) where the system allows it
    assert len(list(tmp_path.iterdir())) == (0 if os.name == "posix" else 1)
    store.close()
    assert not list(tmp_path.iterdir())


def test_a_run_keeps_in_memory_the_records_that_fit(tmp_path, monkeypatch):
    """Inside run_memory, a kind of store keeps every record in memory when it and the kinds read more often fit
    the run's memory and spills past the default threshold when they do not (a long run keeps only the factor
    in memory, a longer one nothing); AUSCULTADOR_SPILL_MB decides over it, and outside it every store has the
    default threshold."""
    from auscultador.identification import spill

    monkeypatch.delenv("AUSCULTADOR_SPILL_MB", raising=False)
    per_sample = sum(spill.KIND_BYTES.values())
    big = np.zeros(spill.DEFAULT_THRESHOLD // 8 + 1)          # one record above the default threshold

    def kept(kind: str) -> bool:
        store = spill.Spill(folder=tmp_path, kind=kind)
        store.append(big)
        np.testing.assert_array_equal(store[0][0], big)
        in_memory = not store.on_disk
        store.close()
        return in_memory

    short = spill.RUN_IN_MEMORY // per_sample
    only_factor = spill.RUN_IN_MEMORY // spill.KIND_BYTES["factor"]
    with spill.run_memory(short):
        assert all(kept(k) for k in spill.KIND_BYTES)
        assert not kept(None)
        monkeypatch.setenv("AUSCULTADOR_SPILL_MB", "0")
        assert not kept("factor")
        monkeypatch.delenv("AUSCULTADOR_SPILL_MB")
    with spill.run_memory(only_factor):
        assert [kept(k) for k in spill.KIND_BYTES] == [True, False, False]
    with spill.run_memory(only_factor + 1):
        assert not any(kept(k) for k in spill.KIND_BYTES)
        # a standstill's samples condensed: the stores are sized by the nodes, until the run ends
        spill.size_run(short)
        assert all(kept(k) for k in spill.KIND_BYTES)
    assert not kept("factor")
    spill.size_run(short)                  # outside a run: nothing to size
    assert not kept("factor")


def test_frontal_factor_on_disk_is_the_factor_in_memory(systems, monkeypatch):
    monkeypatch.setenv("AUSCULTADOR_SPILL_MB", "0")
    s = systems
    front = s["front"].copy()
    system = front.factorize()
    assert system._factor.on_disk
    g, h = front.rhs()
    np.testing.assert_array_equal(np.concatenate(system.solve(g, h)), np.concatenate(s["system"].solve(g, h)))


def test_frontal_pair_covariances_match_the_dense_inverse(systems):
    """Covariances of any unknown pairs that share a front (the drift rates' steps, :mod:`.drift`), in the
    coefficients' sweep: here each slip state with itself and its next one, and a coefficient with the border."""
    s, lay = systems, systems["layout"]
    inv = np.linalg.inv(s["M"])
    z = np.arange(2 * lay.n_t - 2)
    c = lay.coeff_id(np.arange(lay.basis.n - 2), 1)
    a = np.concatenate([z, z, c])
    b = np.concatenate([z, z + 2, np.full(len(c), lay.n_A)])
    system = FrontalEquations.factorize(s["front"])
    cov = system.coefficient_covariance(max(REACH, WIDTH - 1), (a, b))
    np.testing.assert_allclose(cov.pairs, inv[lay.position[a], lay.position[b]], rtol=1e-8, atol=1e-12)
    # asked again without them: the same sweep's result
    assert system.coefficient_covariance(REACH) is cov
