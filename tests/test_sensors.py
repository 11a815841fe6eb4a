"""Virtual sensors: definitions checked against independent computations on a simulated run."""

import subprocess
import sys

import numpy as np
import pytest

import auscultador as au
from auscultador.sensors import SENSORS, add_noise, ideal_readings, sensor_function


@pytest.fixture(scope="module")
def readings(vehicle, run_for_sensors):
    return ideal_readings(vehicle, run_for_sensors)


@pytest.fixture(scope="module")
def run_for_sensors(model):
    # tight tolerances: the test differentiates positions twice
    return au.simulate(model, t_end=5.0, dt=0.01, options=au.SolverOptions(rtol=1e-10, atol=1e-12))


def test_guide_at_rest_reads_gravity(vehicle):
    f = sensor_function(vehicle)
    q = np.r_[0, 0, 0.088, 0, 0, 0, 0, 0, 0, 0.137]
    y = np.asarray(f(q, np.zeros(10), np.zeros(10), np.zeros(7))).ravel()
    np.testing.assert_allclose(y[:3], [0, 0, 9.81], atol=1e-12)
    np.testing.assert_allclose(y[3:6], 0, atol=1e-15)
    assert y[6] == pytest.approx(0.137) and y[7] == 0.0
    q[6] = 0.01   # roll the guide: the inclinometer reads the roll, gravity tilts into +y
    y = np.asarray(f(q, np.zeros(10), np.zeros(10), np.zeros(7))).ravel()
    assert y[7] == pytest.approx(0.01) and y[1] == pytest.approx(9.81 * np.sin(0.01))


def test_accelerometer_matches_second_difference_of_the_imu_point(model, vehicle, run_for_sensors, readings):
    # Along q(τ) = q + q̇ τ + q̈ τ²/2 through a state of the run, d²r/dτ² at τ = 0 is the IMU point's
    # acceleration: an independent check of f = A3ᵀ(r̈ − g) by central differences of positions only.
    res = run_for_sensors
    frames = model.functions["body_frames"]
    h = 1e-4

    def imu(q):
        out = frames(q)
        return np.asarray(out[1]).ravel() + np.asarray(out[5]) @ vehicle.imu_position

    for i in (50, 200, 333, 480):
        q, dq, ddq = res.q[i], res.dq[i], res.ddq[i]
        acc = (imu(q + dq * h + 0.5 * ddq * h**2) - 2 * imu(q) + imu(q - dq * h + 0.5 * ddq * h**2)) / h**2
        A3 = np.asarray(frames(q)[5])
        f = A3.T @ (acc - np.array([0, 0, -vehicle.g]))
        meas = [readings[c][i] for c in ("imu_ax", "imu_ay", "imu_az")]
        np.testing.assert_allclose(meas, f, atol=1e-5)
    assert np.abs(readings["imu_ax"]).max() > 0.1   # the run accelerates


def test_gyro_lvdt_inclinometer_encoder(model, run_for_sensors, readings):
    res = run_for_sensors
    w3 = np.asarray(model.functions["angular_velocities"].map(len(res))(res.q.T, res.dq.T)[1]).T
    np.testing.assert_allclose(np.column_stack([readings[c] for c in ("imu_wx", "imu_wy", "imu_wz")]), w3)
    # yaw rate integrates to the guide's yaw change when it stays level
    dpsi = np.cumsum(readings["imu_wz"][1:] + readings["imu_wz"][:-1]) * 0.005
    np.testing.assert_allclose(dpsi, res["psi3"][1:] - res["psi3"][0], atol=2e-4)
    np.testing.assert_allclose(readings["lvdt"], res["w"])
    np.testing.assert_allclose(readings["inclinometer"], np.arcsin(np.cos(res["theta3"]) * np.sin(res["phi3"])))
    assert readings["encoder"][0] == 0.0
    np.testing.assert_allclose(readings["encoder"], res["sT"] - res["sT"][0])


def test_noise_model_statistics_and_seed(vehicle, readings):
    a = add_noise(readings, vehicle, seed=7)
    b = add_noise(readings, vehicle, seed=7)
    c = add_noise(readings, vehicle, seed=8)
    for name in SENSORS:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["imu_ax"], c["imu_ax"])
    sigma = np.std(a["imu_ax"] - readings["imu_ax"])
    assert sigma == pytest.approx(vehicle.noise["imu_ax"].sigma, rel=0.1)
    step = vehicle.noise["encoder"].quantization
    np.testing.assert_allclose(a["encoder"] / step, np.round(a["encoder"] / step), atol=1e-9)
    assert np.abs(a["encoder"] - readings["encoder"]).max() <= step / 2 + 1e-12


def test_cli_simulate_with_sensors(curved_track_dir, tmp_path):
    out = tmp_path / "s.csv"
    proc = subprocess.run([sys.executable, "-m", "auscultador", "simulate", "--track", str(curved_track_dir),
                           "--out", str(out), "--t-end", "1.0", "--sensors", "--noise", "--seed", "3"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    header = out.read_text().splitlines()[0].split(",")
    assert header[-9:] == list(SENSORS)


def test_repeated_rows_read_as_each_row_alone(vehicle, run_for_sensors):
    """Rows equal to the one before (a standstill's held rows) are evaluated once: the readings are every row's
    own."""
    from auscultador.simulation.results import SimulationResult
    r = run_for_sensors
    k = np.r_[np.arange(50), np.full(300, 50), np.arange(51, 80), np.full(5, 80), 81]
    rep = SimulationResult(t=0.01 * np.arange(len(k)), **{f: getattr(r, f)[k] for f in
                                                          ("q", "s", "dq", "ds", "ddq", "dds", "lam")})
    got = ideal_readings(vehicle, rep)
    f = sensor_function(vehicle)
    for i in (0, 49, 50, 200, 349, 350, 380, len(k) - 1):
        y = np.asarray(f(r.q[k[i]], r.dq[k[i]], r.ddq[k[i]], r.s[k[i]])).ravel()
        np.testing.assert_array_equal([got[c][i] for c in SENSORS[:8]], y)
