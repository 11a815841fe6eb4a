"""The chunk loop: output rows computed while IDAS integrates the next chunk give the same run, the same partial
results on a failure and the same lift-off error as chunk by chunk in order."""

import numpy as np
import pytest

import auscultador as au
from auscultador.simulation import Simulator, SolverOptions
from auscultador.simulation.chunks import ChunkLoop, chunk_plan
from auscultador.simulation.results import first_rows

FIELDS = ("t", "q", "s", "dq", "ds", "ddq", "dds", "lam")


@pytest.mark.parametrize("n,chunk,plan", [
    (5000, 2500, [2500, 1500, 1000]), (5000, 5000, [5000]), (1000, 2500, [1000]), (3, 1, [1, 1, 1]),
    (10, 4, [4, 4, 1, 1]), (0, 10, []), (2600, 2500, [1600, 1000]), (12000, 2500, [2500] * 4 + [1000, 1000]),
])
def test_chunk_plan_covers_the_run_and_ends_short(n, chunk, plan):
    assert chunk_plan(n, chunk) == plan and sum(plan) == n and all(0 < k <= chunk for k in plan)


def _same(a, b):
    for k in FIELDS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


@pytest.fixture()
def sequential(monkeypatch):
    """Runs with each chunk post-processed before the next is integrated."""
    def run(sim, **kw):
        with monkeypatch.context() as m:
            m.setattr(ChunkLoop, "overlap", False)
            return sim.run(**kw)
    return run


def test_overlapped_rows_are_the_sequential_rows(model, sequential):
    sim = Simulator(model, SolverOptions(chunk=120))
    assert sim._compiled
    a, b = sim.run(t_end=5.0), sequential(sim, t_end=5.0)
    _same(a, b)
    assert len(a) == 501 and np.all(np.diff(a.t) > 0) and a.stats["max_position_residual"] < 1e-9


class _FailsOnCall(Simulator):
    """IDAS failing on a given integrator call (a compiled run: the earlier chunks' rows are in the worker)."""

    fail_on = 4

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = 0

    def integrator(self, n_out, dt):
        self.calls += 1
        if self.calls != self.fail_on:
            return super().integrator(n_out, dt)

        def fail(**kwargs):
            raise RuntimeError("Error in Function::call for 'vehicle_run' [IdasInterface]: IDA_CONV_FAIL")

        return fail


def test_failure_in_a_later_chunk_keeps_every_earlier_row_in_order(model, sequential):
    good = Simulator(model, SolverOptions(chunk=100)).run(t_end=6.0)
    sim = _FailsOnCall(model, SolverOptions(chunk=100))
    with pytest.raises(au.SimulationError) as err:
        sim.run(t_end=6.0)
    part = err.value.partial
    # the start, three chunks of 100 rows, and the fourth salvaged up to the row before its end (no IDAS time)
    assert len(part) == 400 and part.t[-1] == pytest.approx(3.99) and err.value.t_fail == pytest.approx(3.99)
    np.testing.assert_allclose(np.diff(part.t), 0.01, rtol=1e-9)
    _same(first_rows(part, 301), first_rows(good, 301))
    sim_seq = _FailsOnCall(model, SolverOptions(chunk=100))
    with pytest.raises(au.SimulationError) as err_seq:
        sequential(sim_seq, t_end=6.0)
    _same(part, err_seq.value.partial)
    assert err.value.t_fail == err_seq.value.t_fail


@pytest.fixture(scope="module")
def lift_off_track_dir(tmp_path_factory):
    # as in test_simulation: 4 m/s into an R = 3 m curve, a wheel pulled at t ~ 2.5 s
    from .synthetic import write_test_track

    return write_test_track(tmp_path_factory.mktemp("liftoff"), length=40.0, v=4.0, radius=3.0, t_end=9.0)


def test_lift_off_in_an_early_chunk_is_the_same_error(vehicle, lift_off_track_dir, sequential):
    model = au.VehicleModel(vehicle, au.load_track(lift_off_track_dir))
    sim = Simulator(model, SolverOptions(chunk=60))
    with pytest.raises(au.SimulationError, match="lifts off") as err:
        sim.run(t_end=4.0)
    with pytest.raises(au.SimulationError, match="lifts off") as err_seq:
        sequential(sim, t_end=4.0)
    assert str(err.value) == str(err_seq.value)
    _same(err.value.partial, err_seq.value.partial)
    assert err.value.partial.t[-1] == pytest.approx(err.value.t_fail)


def test_integrators_are_bounded(model):
    sim = Simulator(model)
    for n in range(1, Simulator.MAX_GRIDS + 3):
        sim.integrator(n, 0.01)
    assert len(sim._integrators) == Simulator.MAX_GRIDS
    assert (Simulator.MAX_GRIDS + 2, 0.01) in sim._integrators


def _stop_profile(rest: float, v0: float = 0.5, ramp: float = 1.0, s0: float = 0.5, dt: float = 0.01):
    """velProfile columns: up to ``v0`` in ``ramp`` s, 0.5 s at speed, down to rest in ``ramp`` s, ``rest`` s
    standing, up again and 1 s at speed (quintic smoothsteps, their exact integrals)."""
    def up(t):
        u = np.clip(t / ramp, 0, 1)
        v = v0 * u**3 * (10 - 15 * u + 6 * u**2)
        a = v0 / ramp * 30 * u**2 * (1 - u) ** 2
        s = np.where(t < ramp, v0 * ramp * (2.5 * u**4 - 3 * u**5 + u**6), v0 * (t - ramp / 2))
        return s, v, a
    t = np.arange(0.0, 2 * ramp + 0.5 + ramp + rest + ramp + 1.0 + 1e-9, dt)
    s1, v1, a1 = up(t)
    t_down = ramp + 0.5
    s2, v2, a2 = up(t - t_down)
    t_up = t_down + ramp + rest
    s3, v3, a3 = up(t - t_up)
    return np.column_stack([s0 + s1 - s2 + s3, v1 - v2 + v3, a1 - a2 + a3, t])


@pytest.fixture(scope="module")
def stop_model(vehicle, tmp_path_factory):
    from auscultador.io.track_files import write_track

    from .synthetic import curved_design, sine_irregularities
    design = curved_design(8.0, s_curve=20.0)
    write_track(tmp_path_factory.mktemp("stop"), design, sine_irregularities(design[:, 0]), _stop_profile(30.0))
    return au.VehicleModel(vehicle, au.load_track(tmp_path_factory.getbasetemp() / "stop0", blend=False))


def test_rest_spans_are_the_standstills_only():
    from auscultador.simulation.chunks import rest_spans
    dt = 0.01
    adv = np.zeros((1000, 3))
    adv[:300, 1] = 0.5                      # moving
    adv[300:700, 0] = 1.0                   # 4 s still
    adv[700:800, 1] = 1e-7                  # creeping: integrated
    adv[800:, 0] = 2.0
    adv[850, 2] = 1e-3                      # a bump: splits the last stretch below the minimum length
    assert rest_spans(adv, dt) == [(300, 700)]
    adv[300:700, 0] += np.linspace(0, 1e-6, 400)    # a standstill that moves a micrometre is not one
    assert rest_spans(adv, dt) == []


def test_a_standstill_is_held_once_settled_and_gives_the_integrated_run(stop_model):
    """30 s standing: the rows integrated until every rate is within atol (~15 s of the slip's decay), the rest
    held; the held rows on the constraints, at equilibrium, and the whole run the integrated one within IDAS's
    accuracy (tighter than a reading's noise)."""
    t_end = float(stop_model.track.t_range[1])
    held = Simulator(stop_model, SolverOptions()).run(t_end=t_end)
    full = Simulator(stop_model, SolverOptions(hold_at_rest=False)).run(t_end=t_end)
    assert full.stats["held_rows"] == 0 and 800 < held.stats["held_rows"] < 2800
    assert len(held) == len(full) and np.array_equal(held.t, full.t)
    k = np.flatnonzero(np.all(np.diff(held.q, axis=0) == 0, axis=1))        # rows equal to the one before
    assert len(k) >= held.stats["held_rows"] - 1
    atol = SolverOptions().atol
    for f in ("dq", "ds", "ddq", "dds"):
        assert np.abs(getattr(held, f)[k + 1]).max() <= atol
    assert held.stats["max_position_residual"] < 1e-9
    np.testing.assert_allclose(held.q, full.q, atol=2e-5)
    np.testing.assert_allclose(held.dq, full.dq, atol=1e-4)
    # after driving off (the last 1.5 s): the same motion
    off = held.t > t_end - 1.5
    np.testing.assert_allclose(held.q[off], full.q[off], atol=2e-5)
