"""The compiled simulator: once per vehicle (tracks as data), exact track tables, and a cache that heals."""

import warnings

import casadi as ca
import numpy as np
import pytest

import auscultador as au
from auscultador.simulation import Simulator, SolverOptions, compiled

from .synthetic import write_test_track


@pytest.fixture(scope="session")
def other_track(tmp_path_factory):
    # a track never seen by the session's compiled library: sharper curve, other length and speed
    return au.load_track(write_test_track(tmp_path_factory.mktemp("other"), length=10.0, radius=8.0, t_end=6.0,
                                          v=1.2, s_start=0.6))


def test_track_tables_are_the_splines_themselves(model):
    from auscultador.simulation.library import _table_functions
    from auscultador.track.tables import TrackTable

    adv, chan = _table_functions()
    tr = model.track
    table = TrackTable(tr)
    jet = tr.channel_jet(False)
    lo, hi = tr.s_range
    for s in np.linspace(lo + 1e-3, hi - 1e-3, 97):
        J = np.asarray(chan(s, table.address))
        ref = np.column_stack([np.asarray(o).ravel() for o in jet(s, [])])
        b = float(tr.start_blend(s))
        if b not in (0.0, 1.0):
            continue            # inside the blend ramp the product rule applies (checked below through AD)
        ref[6:] *= b
        np.testing.assert_allclose(J, ref, rtol=1e-9, atol=1e-12)
    t = np.linspace(*tr.t_range, 41)
    A = np.array([np.asarray(adv(ti, table.address)).ravel() for ti in t])
    np.testing.assert_allclose(A, tr.advance_at(t), rtol=1e-9, atol=1e-10)
    # forward derivative (hand-written C) against a central difference, across the blend ramp too
    S, T = ca.MX.sym("s"), ca.MX.sym("T")
    dJ = ca.Function("dJ", [S, T], [ca.jacobian(ca.vec(chan(S, T)), S)])
    for s in (0.85, 0.93, 2.3, 5.0):      # not on the ramp's ends, where the blend is only C1
        h = 1e-6
        fd = (np.asarray(chan(s + h, table.address)) - np.asarray(chan(s - h, table.address))).ravel("F") / (2 * h)
        np.testing.assert_allclose(np.asarray(dJ(s, table.address)).ravel(), fd, rtol=1e-5, atol=1e-6)


def test_a_bad_table_address_is_refused_not_crashed():
    from auscultador.simulation.library import _table_functions

    _, chan = _table_functions()
    buf = np.zeros(64)          # readable memory without the magic number
    with pytest.raises(RuntimeError):
        chan(1.0, float(buf.ctypes.data))


def test_new_track_runs_compiled_without_compiler_and_matches_interpreted(model, other_track, vehicle):
    au.simulate(model, t_end=0.5, dt=0.05)              # the vehicle's library exists from here on
    n = len(compiled.EVENTS)
    m2 = au.VehicleModel(vehicle, other_track)
    fast = Simulator(m2, SolverOptions(rtol=1e-9, atol=1e-11))
    assert fast._compiled and len(compiled.EVENTS) == n and fast.compile_time == 0.0
    ref = Simulator(m2, SolverOptions(rtol=1e-9, atol=1e-11, compiled=False))
    a, b = fast.run(t_end=4.0, dt=0.02), ref.run(t_end=4.0, dt=0.02)
    np.testing.assert_allclose(np.c_[a.q, a.s], np.c_[b.q, b.s], atol=1e-8)
    assert np.abs(a.lam - b.lam).max() < 1e-5 * np.abs(b.lam).max()
    for i in range(0, len(a), 25):
        assert np.abs(m2.constraints(a.t[i], a.q[i], a.s[i])).max() < 1e-9


def test_parametric_model_runs_compiled_with_its_p(vehicle, model, rng):
    track = model.track
    mp = au.VehicleModel(vehicle, track, parametric=True)
    p = track.p0 * 1.5 + 2e-4 * rng.standard_normal(track.n_p) * (np.abs(track.p0).max() > 0)
    fast = Simulator(mp, SolverOptions(rtol=1e-9, atol=1e-11))
    ref = Simulator(mp, SolverOptions(rtol=1e-9, atol=1e-11, compiled=False))
    # 1 s: the uncompiled reference at these tolerances takes 4 s for it and 47 s for 3 s; p's effect is already
    # 2.7 mm there, the two agree to 5e-10
    a, b = fast.run(t_end=1.0, dt=0.05, p=p), ref.run(t_end=1.0, dt=0.05, p=p)
    assert fast._compiled
    np.testing.assert_allclose(np.c_[a.q, a.s], np.c_[b.q, b.s], atol=1e-8)
    nominal = fast.run(t_end=1.0, dt=0.05)
    assert np.abs(nominal.q - a.q).max() > 1e-5        # p really reaches the compiled residual


def _tiny():
    x = ca.SX.sym("x", 2)
    return ca.Function("tiny_cache_probe", [x], [ca.sin(x) * 3])


def test_damaged_library_is_rebuilt_with_a_warning(tmp_path, monkeypatch):
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path / "c"))
    # built but not loaded here: a library mapped by this process must not be truncated under it
    lib = compiled.compile_library(lambda: ([_tiny()], ()), "tiny_cache_probe", "k1", quiet=True)
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 3])             # truncated, as after a full disk
    with pytest.warns(compiled.CacheWarning, match="damaged"):
        again = compiled.compile_library(lambda: ([_tiny()], ()), "tiny_cache_probe", "k1", quiet=True)
    assert again == lib and len(lib.read_bytes()) > len(data) // 2
    g = ca.external("tiny_cache_probe", str(lib))
    np.testing.assert_allclose(np.asarray(g([0.3, 0.4])).ravel(), 3 * np.sin([0.3, 0.4]))
    lib.with_suffix(".json").unlink()                    # a library without its record is not trusted either
    with pytest.warns(compiled.CacheWarning, match="record"):
        compiled.compile_library(lambda: ([_tiny()], ()), "tiny_cache_probe", "k1", quiet=True)
    assert compiled._verified(lib) is None


def test_unusable_cache_falls_back_to_a_temporary_folder(tmp_path, monkeypatch):
    afile = tmp_path / "not_a_folder"
    afile.write_text("x")
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(afile))
    compiled._FALLBACK_WARNED.clear()
    with pytest.warns(compiled.CacheWarning, match="instead"):
        folder = compiled.cache_folder()
    assert folder.is_dir() and afile.read_text() == "x"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", compiled.CacheWarning)
        f = compiled.compile_function(_tiny())
    assert float(np.asarray(f([0.5, 0.0]))[0, 0]) == pytest.approx(3 * np.sin(0.5))


def _own_library(folder, name, size, used):
    import json
    import os

    lib = folder / f"{name}-{'0' * 19}{len(name) % 10}.so"
    lib.write_bytes(b"\0" * size)
    rec = lib.with_suffix(".json")
    rec.write_text(json.dumps({"package": "auscultador", "name": name, "sha256": "0" * 64, "size": size,
                               "created": used, "casadi": "x", "compiler": "cc"}))
    os.utime(rec, (used, used))
    return lib


def test_cache_is_bounded_and_cleared_and_owns_only_what_it_wrote(tmp_path, monkeypatch):
    folder = tmp_path / "c"
    folder.mkdir()
    libs = [_own_library(folder, f"old{i}", size, 1e9 + i) for i, size in enumerate((3000, 2000, 1000))]
    foreign = folder / "user.so"
    foreign.write_bytes(b"\0" * 9000)
    (folder / "notes.json").write_text("{}")
    (folder / "dangling.so").symlink_to(tmp_path / "nowhere")
    removed = compiled.prune(folder, max_bytes=3500)
    assert removed == [libs[0]]       # least recently used first, down to the bound; the foreign file is not counted
    with pytest.warns(compiled.CacheWarning, match="dangling link"):
        info = compiled.cache_info(folder)
    assert info["bytes"] == 3000 and len(info["entries"]) == 2
    with pytest.warns(compiled.CacheWarning, match="not a library of this package"):
        assert compiled.clear_cache(folder) == 2
    assert sorted(p.name for p in folder.iterdir()) == ["dangling.so", "notes.json", "user.so"]


def test_cache_environment_variables_are_validated(monkeypatch, tmp_path):
    from auscultador.cli import main
    from auscultador.io.outputs import DEFAULT_SIZE_LIMIT, size_limit

    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path))
    for bad in ("x", "-1", "inf", "nan"):
        monkeypatch.setenv("AUSCULTADOR_CACHE_MAX_MB", bad)
        assert main(["cache", "info"]) == 2
        compiled._FALLBACK_WARNED.clear()
        with pytest.warns(compiled.CacheWarning, match="AUSCULTADOR_CACHE_MAX_MB"):
            assert compiled.max_cache_bytes() == 512 * 2**20
    monkeypatch.setenv("AUSCULTADOR_CACHE_MAX_MB", "0")
    assert compiled.max_cache_bytes() == 0
    monkeypatch.delenv("AUSCULTADOR_CACHE_MAX_MB")
    for bad in ("abc", "0", "-1"):
        monkeypatch.setenv("AUSCULTADOR_MAX_OUTPUT", bad)
        assert main(["cache", "info"]) == 2
        with pytest.warns(UserWarning, match="AUSCULTADOR_MAX_OUTPUT"):
            assert size_limit() == DEFAULT_SIZE_LIMIT


def test_cache_clear_refuses_an_unusable_configured_folder(monkeypatch, tmp_path):
    from auscultador.cli import main

    afile = tmp_path / "file"
    afile.write_text("x")
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(afile))
    monkeypatch.delenv("AUSCULTADOR_CACHE_MAX_MB", raising=False)
    assert main(["cache", "clear"]) == 0      # AUSCULTADOR_CACHE/compiled does not exist: nothing to clear
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro" / "compiled").write_text("not a folder")
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path / "ro"))
    assert main(["cache", "clear"]) == 2
    assert (tmp_path / "ro" / "compiled").read_text() == "not a folder"


def test_finite_difference_iteration_matrix_gives_the_same_run(model):
    # the iteration matrix only steers Newton: forward differences (default) and AD give the same run
    fd = Simulator(model, SolverOptions()).run(t_end=2.0)
    ad = Simulator(model, SolverOptions(jacobian="ad")).run(t_end=2.0)
    assert max(np.abs(fd.q - ad.q).max(), np.abs(fd.s - ad.s).max()) < 1e-7
    assert fd.stats["max_position_residual"] < 1e-10 and fd.stats["max_velocity_residual"] < 1e-10
    with pytest.raises(au.InputError, match="jacobian"):
        Simulator(model, SolverOptions(jacobian="exact"))


def test_output_rows_shared_by_threads_are_those_of_one(model):
    sim = Simulator(model)
    res = sim.run(t_end=1.0)
    P, _keep = sim._track_parameter(model.p0)
    states = [sim._reduced(np.r_[res.q[i], res.s[i]], np.r_[res.dq[i], res.ds[i]], res.t[i]) for i in range(len(res))]
    xs, zs = np.array([a for a, _ in states]), np.array([b for _, b in states])
    sim._rows.threads = 1
    (one,) = sim._rows(len(res), res.t, xs, zs, P)
    sim._rows.threads = 2
    (two,) = sim._rows(len(res), res.t, xs, zs, P)
    np.testing.assert_array_equal(one, two)
    # the rows are the run's own (projected again: already on the constraints)
    np.testing.assert_allclose(one[:, :10], res.q, atol=1e-12)
    np.testing.assert_allclose(one[:, 34:44], res.ddq, rtol=1e-9, atol=1e-9)


def test_independent_accelerations_solve_the_augmented_system(model, running_state):
    from auscultador.simulation.terms import independent_accelerations

    r = running_state
    t, q, s, dq, ds = r.t[-1], r.q[-1], r.s[-1], r.dq[-1], r.ds[-1]
    A_, b_ = ca.MX.sym("A", 33, 33), ca.MX.sym("b", 33)
    ind, dep = [10], [i for i in range(17) if i != 10]
    f = ca.Function("f", [A_, b_], [independent_accelerations(A_, b_, ind, dep)])
    A, b = model.functions["augmented_system"](t, q, s, dq, ds, [])
    full = np.linalg.solve(np.asarray(A), np.asarray(b).ravel())
    assert float(f(A, b)) == pytest.approx(full[10], rel=1e-10, abs=1e-12)


def test_integrator_build_errors_are_not_retried(model, monkeypatch):
    from auscultador.simulation import simulator

    def unknown(*args, **kwargs):
        raise RuntimeError("options.cpp:255: Unknown option: abstolv\n\nDid you mean ...")

    monkeypatch.setattr(simulator.ca, "integrator", unknown)
    sim = Simulator(model)
    with pytest.raises(au.SimulationError, match="abstolv") as err:
        sim.integrator(7, 0.01)
    assert "casadi >= 3.6.5" in err.value.hint

    def other(*args, **kwargs):
        raise RuntimeError("something else")

    monkeypatch.setattr(simulator.ca, "integrator", other)
    with pytest.raises(RuntimeError, match="something else"):
        sim.integrator(8, 0.01)


def test_compiled_run_builds_no_interpreted_track_graph(vehicle, other_track):
    model = au.VehicleModel(vehicle, other_track)
    assert not dict.__contains__(model.functions, "constraints")      # lazy: not built yet
    sim = Simulator(model)
    res = sim.run(t_end=0.5)
    assert not dict.__contains__(model.functions, "constraints")      # the compiled run did not need it
    # its start is the model's own rule, and the public functions still work (built on first use)
    for a, b in zip(sim._initial_state(0.0 + other_track.t_range[0], sim._track_parameter(model.p0)[0]),
                    model.initial_state(), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert np.abs(model.constraints(res.t[-1], res.q[-1], res.s[-1])).max() < 1e-9
    assert "accelerations" in model.functions and len(model.functions) == 20
