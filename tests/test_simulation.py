"""Forward simulation: residuals, the physics of the run, energy conservation, files, failures, CLI."""

import subprocess
import sys

import numpy as np
import pytest

import auscultador as au
from auscultador.simulation import RUN_COLUMNS, SimulationResult, Simulator, SolverOptions


@pytest.fixture(scope="session")
def run(model):
    return au.simulate(model, t_end=6.0, dt=0.01)


def test_short_run_holds_the_constraints(model, run):
    assert run.stats["max_position_residual"] < 1e-9
    assert run.stats["max_velocity_residual"] < 1e-9
    # recomputed independently with the public constraint function
    for i in range(0, len(run), 60):
        assert np.abs(model.constraints(run.t[i], run.q[i], run.s[i])).max() < 1e-9
    assert run.t[0] == 0.0 and run.t[-1] == pytest.approx(6.0) and len(run) == 601


def test_driving_constraint_follows_the_profile(model, run):
    sV = model.track.advance_at(run.t)[:, 0]
    np.testing.assert_allclose(run["sT"], sV + model.vehicle.G2O1[0], atol=1e-9)


def test_guide_follows_gauge_and_cross_level(model, run):
    L = model.vehicle.L
    irr = model.track.irregularities_at(run["sP"])
    gauge, cross = irr[:, 2], irr[:, 1]
    moving = run.t > 2.5   # irregularities are blended in from s = 0.7 m
    assert np.abs(gauge[moving]).max() > 2e-4
    # w − w0 is the gauge deviation (the suspensions' wheels P, Q sit on the rails)
    np.testing.assert_allclose(run["w"][moving] - 0.137, gauge[moving], atol=5e-5)
    # φ3 follows the cross level over 2L (φt = 0 here)
    np.testing.assert_allclose(run["phi3"][moving], cross[moving] / (2 * L), atol=0.1 * np.abs(cross).max() / (2 * L))


def test_chassis_follows_centre_line(model, run):
    s_g2 = run["sT"] - model.vehicle.G2O1[0]
    centre = model.track.centre(s_g2)
    psi = model.track.design_angles(s_g2)[:, 2]
    normal = np.column_stack([-np.sin(psi), np.cos(psi)])
    lateral = np.sum((np.column_stack([run["xG2"], run["yG2"]]) - centre[:, :2]) * normal, axis=1)
    np.testing.assert_allclose(lateral, -0.0045, atol=2e-3)
    np.testing.assert_allclose(run["zG2"] - centre[:, 2], 0.088, atol=2e-3)


def test_energy_is_conserved_without_friction_and_driving(vehicle, curved_track_dir):
    track = au.load_track(curved_track_dir)
    model = au.VehicleModel(vehicle.scaled(friction=0.0), track, driven=False)
    sim = Simulator(model, SolverOptions(rtol=1e-9, atol=1e-11, compiled=False))
    q0, s0, dq0, ds0 = model.initial_state(2.0, speed=1.0)
    res = sim.run(t_start=2.0, t_end=4.0, dt=0.02, initial=(q0, s0, dq0, ds0))
    energies = model.functions["energies"].map(len(res))
    E = np.asarray(sum(energies(res.q.T, res.dq.T))).ravel()
    T0 = float(model.functions["energies"](q0, dq0)[0])
    assert res["sT"][-1] - res["sT"][0] > 1.5          # it coasted over the irregularities
    assert np.abs(E - E[0]).max() < 1e-6 * T0
    assert res.stats["max_position_residual"] < 1e-9


def test_csv_round_trip_and_mat(run, tmp_path):
    path = run.to_csv(tmp_path / "run.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header) == RUN_COLUMNS
    back = SimulationResult.from_csv(path)
    for name in ("t", "xG2", "dpsi3", "ddw", "lambda16"):
        np.testing.assert_allclose(back[name], run[name], rtol=1e-14, atol=1e-300)
    from scipy.io import loadmat

    mat = loadmat(run.to_mat(tmp_path / "run.mat"))
    np.testing.assert_allclose(mat["psi3"].ravel(), run["psi3"])
    assert mat["q"].shape == (len(run), 10)


class _FailingSimulator(Simulator):
    """IDAS that fails on its third chunk, as it would on a track the vehicle cannot run."""

    calls = 0

    def integrator(self, n_out, dt):
        self.calls += 1
        if self.calls < 3:
            return super().integrator(n_out, dt)

        def fail(**kwargs):
            raise RuntimeError("Error in Function::call for 'vehicle_run' [IdasInterface]: IDA_CONV_FAIL")

        return fail


def test_failed_run_keeps_what_was_computed(model):
    sim = _FailingSimulator(model, SolverOptions(chunk=50, compiled=False))
    with pytest.raises(au.SimulationError) as err:
        sim.run(t_end=6.0)
    e = err.value
    assert e.t_fail == pytest.approx(1.0) and "hint" in str(e) and "Newton" in str(e)
    assert e.partial is not None and len(e.partial) > 1 and e.partial.t[-1] == pytest.approx(e.t_fail)
    assert e.partial.stats["max_position_residual"] < 1e-9


def test_bad_arguments_are_refused(model):
    with pytest.raises(au.InputError, match="past the velocity profile"):
        au.simulate(model, t_end=1e3)
    with pytest.raises(au.InputError, match="dt must be positive"):
        au.simulate(model, t_end=1.0, dt=0.0)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "auscultador", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_simulate_writes_the_run(curved_track_dir, tmp_path):
    out = tmp_path / "r.csv"
    proc = _cli("simulate", "--track", str(curved_track_dir), "--out", str(out), "--t-end", "1.0", "--dt", "0.05")
    assert proc.returncode == 0, proc.stderr
    assert "max |C|" in proc.stdout and "IDAS steps" in proc.stdout
    assert all(w in proc.stdout for w in ("build", "compile", "integrate", "write"))
    back = SimulationResult.from_csv(out)
    assert len(back) == 21


@pytest.mark.parametrize("args,message", [
    (["--dt", "-1"], "--dt must be positive"),
    (["--track", "/nonexistent/folder"], "not found"),
    (["--t-end", "1e6"], "past the velocity profile"),
])
def test_cli_simulate_bad_arguments(curved_track_dir, tmp_path, args, message):
    base = ["simulate", "--out", str(tmp_path / "x.csv")]
    if "--track" not in args:
        base += ["--track", str(curved_track_dir)]
    proc = _cli(*base, *args)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_cli_simulate_default_track_in_the_working_folder(tmp_path):
    # the README's main job, shortened: no --track runs the shipped default track and writes ./run.csv
    proc = _cli("simulate", "--t-end", "0.5", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    back = SimulationResult.from_csv(tmp_path / "run.csv")
    assert len(back) == 51 and back.stats == {}
    assert "default" in proc.stdout


def test_idas_failure_keeps_rows_up_to_its_own_failure_time(model):
    # too few steps allowed per output interval: IDAS gives up mid-run, inside the first chunk
    sim = Simulator(model, SolverOptions(max_num_steps=12))
    with pytest.raises(au.SimulationError) as err:
        sim.run(t_end=6.0)
    e = err.value
    assert 0.05 < e.t_fail < 6.0 and abs(e.t_fail / 0.01 - round(e.t_fail / 0.01)) > 1e-6   # IDAS's, not a row's
    assert e.partial.t[-1] <= e.t_fail < e.partial.t[-1] + 0.01 + 1e-12
    assert len(e.partial) == int(np.floor(e.t_fail / 0.01 + 1e-9)) + 1
    assert "IDA_TOO_MUCH_WORK" in str(e) and "yS =" in str(e)
    assert e.partial.stats["max_position_residual"] < 1e-9


@pytest.fixture(scope="session")
def lift_off_track_dir(tmp_path_factory):
    # 4 m/s into an R = 3 m curve: the inner rear wheel is pulled, not pushed, at t ~ 2.5 s
    from .synthetic import write_test_track

    return write_test_track(tmp_path_factory.mktemp("liftoff"), length=40.0, v=4.0, radius=3.0, t_end=9.0)


def test_lift_off_stops_the_run_naming_contact_time_and_force(vehicle, lift_off_track_dir):
    model = au.VehicleModel(vehicle, au.load_track(lift_off_track_dir))
    with pytest.raises(au.SimulationError, match=r"contact [PQSTU] lifts off at t = [0-9.]+ s.*lambda\d+ = -") as err:
        au.simulate(model, t_end=4.0)
    e = err.value
    part = e.partial
    assert part.t[-1] == pytest.approx(e.t_fail) and len(part) > 100
    vertical = part.lam[:, [3, 6, 9, 12, 15]]
    assert (vertical[:-1] > 0).all() and (vertical[-1] < 0).any()     # compressive until the last row
    with pytest.warns(au.simulation.PhysicalWarning, match="lifts off"):
        res = au.simulate(model, t_end=3.0, options=SolverOptions(physical_check="warn"))
    assert res.t[-1] == pytest.approx(3.0)


def test_cli_failed_run_writes_partial_next_to_out_and_keeps_out(lift_off_track_dir, tmp_path):
    out = tmp_path / "good.csv"
    out.write_text("an earlier good result\n")
    proc = _cli("simulate", "--track", str(lift_off_track_dir), "--out", str(out), "--t-end", "4", "--quiet")
    assert proc.returncode == 3 and "lifts off" in proc.stderr and "Traceback" not in proc.stderr
    assert out.read_text() == "an earlier good result\n"
    partial = SimulationResult.from_csv(tmp_path / "good.partial.csv")
    assert 2.0 < partial.t[-1] < 4.0 and "good.partial.csv" in proc.stderr
    proc = _cli("simulate", "--track", str(lift_off_track_dir), "--out", str(out), "--t-end", "3", "--quiet",
                "--allow-lift-off")
    assert proc.returncode == 0 and len(SimulationResult.from_csv(out)) == 301


def test_cli_cache_info_and_clear(tmp_path):
    import json
    import os

    env = {**os.environ, "AUSCULTADOR_CACHE": str(tmp_path)}
    (tmp_path / "compiled").mkdir()
    lib = tmp_path / "compiled" / f"x-{'0' * 20}.so"
    lib.write_bytes(b"\0" * 2048)
    lib.with_suffix(".json").write_text(json.dumps({"package": "auscultador", "name": "x", "sha256": "0" * 64,
                                                    "size": 2048, "created": 1e9, "casadi": "x", "compiler": "cc"}))
    (tmp_path / "compiled" / "theirs.so").write_bytes(b"\0" * 100)      # not the package's: never removed
    info = subprocess.run([sys.executable, "-m", "auscultador", "cache", "info"], capture_output=True, text=True,
                          env=env)
    assert info.returncode == 0 and "1 entries" in info.stdout and lib.name in info.stdout
    assert "theirs.so is not a library of this package" in info.stderr
    clear = subprocess.run([sys.executable, "-m", "auscultador", "cache", "clear"], capture_output=True, text=True,
                           env=env)
    assert clear.returncode == 0 and "removed 1" in clear.stdout
    assert [p.name for p in (tmp_path / "compiled").iterdir()] == ["theirs.so"]


def test_held_rows_lie_on_the_constraints_where_the_run_is(model, running_state):
    """Rows held on the constraints without integrating (what fills a stretch a nominal run of identification
    could not integrate): positions and velocities consistent to the Newton tolerance, the contacts and the body
    where the integrated run has them (the support wheel's slip aside, held at the reference), compiled and
    interpreted alike."""
    from auscultador.simulation import Simulator, SolverOptions

    run = running_state
    sel = slice(60, 70)
    for compiled in (True, False):
        rows, last = Simulator(model, SolverOptions(compiled=compiled)).held_rows(run.t[sel])
        assert rows.stats["max_position_residual"] < 1e-10 and rows.stats["max_velocity_residual"] < 1e-9
        assert np.abs(rows.s - run.s[sel]).max() < 2e-3
        assert np.abs(rows.q[:, :8] - run.q[sel, :8]).max() < 1e-3
        np.testing.assert_allclose(last, np.r_[rows.q[-1], rows.s[-1]])
