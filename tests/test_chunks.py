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
