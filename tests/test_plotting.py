"""Run plots (auscultador.plotting) and the ``plot`` command: files written, figure data, refused inputs."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

import auscultador as au
from auscultador import plotting
from auscultador.cli import plot as plot_cli
from auscultador.errors import InputError
from auscultador.simulation import simulate

from .synthetic import write_test_track

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="session")
def plot_track_dir(tmp_path_factory):
    # straight (the curve starts at s = 4 m) with the sine irregularities; G2 reaches s = 2.5 m in 3 s
    return write_test_track(tmp_path_factory.mktemp("plot_track"), length=4.0, t_end=3.0)


@pytest.fixture(scope="session")
def plot_model(plot_track_dir):
    return au.VehicleModel(au.load_vehicle(), au.load_track(plot_track_dir))


@pytest.fixture(scope="session")
def plot_run_result(plot_model):
    return simulate(plot_model, t_end=3.0, dt=0.01)


@pytest.fixture(scope="session")
def run_csv(plot_run_result, tmp_path_factory):
    return plot_run_result.to_csv(tmp_path_factory.mktemp("plot_run") / "run.csv")


def _line(fig, gid):
    lines = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == gid]
    assert len(lines) == 1, f"expected one line with gid {gid!r}, found {len(lines)}"
    return lines[0]


def _parser():
    parser = argparse.ArgumentParser(prog="auscultador")
    plot_cli.register(parser.add_subparsers(dest="command"))
    return parser


def test_plot_run_writes_every_figure(plot_run_result, plot_model, tmp_path):
    paths = plotting.plot_run(plot_run_result, plot_model.track, tmp_path / "figs", model=plot_model,
                              animate=True, max_frames=4, dpi=60)
    names = [p.name for p in paths]
    assert names[:len(plotting.FIGURES)] == [f"{n}.png" for n in plotting.FIGURES]
    for p in paths:
        assert p.is_file() and p.stat().st_size > 1000
    for p in paths[:len(plotting.FIGURES)]:
        assert p.read_bytes()[:8] == PNG_MAGIC
    assert names[-1] == "vehicle.gif" and paths[-1].read_bytes()[:4] == b"GIF8"
    assert not list((tmp_path / "figs").glob("*.tmp")), "temporary files left behind"


def test_without_model_the_residuals_are_omitted(plot_run_result, plot_model, tmp_path):
    paths = plotting.plot_run(plot_run_result, plot_model.track, tmp_path, dpi=40)
    assert "constraint_residuals.png" not in [p.name for p in paths]
    assert len(paths) == len(plotting.FIGURES) - 1


def test_w_follows_the_gauge(plot_run_result, plot_model):
    res, track = plot_run_result, plot_model.track
    fig = plotting.w_gauge_figure(res, track)
    w_line, gauge_line = _line(fig, "w_deviation"), _line(fig, "gauge_at_sP")
    np.testing.assert_allclose(w_line.get_xdata(), res.t)
    np.testing.assert_allclose(w_line.get_ydata(), 1e3 * (res["w"] - 0.137), rtol=0, atol=1e-12)
    np.testing.assert_allclose(gauge_line.get_ydata(), 1e3 * track.irregularities_at(res["sP"])[:, 2], atol=1e-12)
    # physics (thesis fig. 5.13): w - 0.137 is the gauge deviation under the front wheels, within 0.05 mm
    assert np.abs(gauge_line.get_ydata()).max() > 0.2
    assert np.abs(w_line.get_ydata() - gauge_line.get_ydata()).max() < 0.05


def test_phi3_follows_cross_level(plot_run_result, plot_model):
    res = plot_run_result
    fig = plotting.phi3_cross_level_figure(res, plot_model.track)
    phi3, ref = _line(fig, "phi3").get_ydata(), _line(fig, "cross_level_roll").get_ydata()
    np.testing.assert_allclose(phi3, 1e3 * res["phi3"], atol=1e-12)
    cl = plot_model.track.irregularities_at(res["sP"])[:, 1]
    np.testing.assert_allclose(ref, 1e3 * cl / (2 * 0.0675), atol=1e-12)  # design roll is 0 on this track
    assert np.abs(ref).max() > 2.0  # mrad: the irregularities are under the vehicle
    assert np.abs(phi3 - ref).max() < 0.1 * np.abs(ref).max()


def test_g2_follows_the_centre_line(plot_run_result, plot_model):
    res = plot_run_result
    fig = plotting.g2_trajectory_figure(res, plot_model.track)
    plan = _line(fig, "g2_plan")
    np.testing.assert_allclose(plan.get_xdata(), res["xG2"])
    np.testing.assert_allclose(plan.get_ydata(), res["yG2"])
    offset = _line(fig, "g2_lateral_offset").get_ydata()
    assert offset[0] == pytest.approx(-4.5, abs=1e-6)  # L - G2O1y below the centre line at the start, mm
    assert np.abs(offset + 4.5).max() < 2.0  # irregularities of 1 mm amplitude
    s, off = plotting.centre_line_offset(plot_model.track, res.q[:, :3], plotting.g2_arc_length(res))
    assert np.abs(off[:, 0]).max() < 1e-9  # foot points found: no longitudinal offset left
    np.testing.assert_allclose(s, res["sT"] + 0.1, atol=5e-3)


def test_body_angles_and_guide_deviation_data(plot_run_result, plot_model):
    res, track = plot_run_result, plot_model.track
    for body in (2, 3):
        fig = plotting.body_angles_figure(res, track, body)
        np.testing.assert_allclose(_line(fig, f"phi{body}").get_ydata(), 1e3 * res[f"phi{body}"])
        np.testing.assert_allclose(_line(fig, f"theta{body}").get_ydata(), 1e3 * res[f"theta{body}"])
        np.testing.assert_allclose(_line(fig, f"psi{body}").get_ydata(), res[f"psi{body}"])
    fig = plotting.guide_deviation_figure(res, track)
    design = track.design_angles(res["sT"] + 0.1)
    np.testing.assert_allclose(_line(fig, "psi3_deviation").get_ydata(), 1e3 * (res["psi3"] - design[:, 2]))
    np.testing.assert_allclose(_line(fig, "theta3_deviation").get_ydata(), 1e3 * (res["theta3"] - design[:, 1]))
    with pytest.raises(ValueError, match="station"):
        plotting.guide_deviation_figure(res, track, station="sX")


def test_plotted_residuals_are_small(plot_run_result, plot_model):
    res = plot_run_result
    C, Cdot = plotting.constraint_residuals(res, plot_model)
    i = len(res) // 2
    np.testing.assert_allclose(C[i], plot_model.constraints(res.t[i], res.q[i], res.s[i]), atol=1e-15)
    fig = plotting.constraint_residuals_figure(res, plot_model)
    for group in ("C_mov", "P", "Q", "S", "T", "U"):
        assert _line(fig, f"C_{group}").get_ydata().max() < 1e-9
        assert _line(fig, f"Cdot_{group}").get_ydata().max() < 1e-9


def test_multipliers_data(plot_run_result):
    fig = plotting.multipliers_figure(plot_run_result)
    np.testing.assert_allclose(_line(fig, "lambda1").get_ydata(), plot_run_result["lambda1"])
    for k in range(5):  # vertical components of P, Q, S, T, U: the wheels carry the weight
        assert np.all(_line(fig, f"lambda{4 + 3 * k}").get_ydata() != 0)


def test_figures_draw_into_the_callers_axes_and_figure(plot_run_result, plot_model):
    # a one-axes figure draws in the given axes; a several-axes one fills the given (empty) figure; both return it
    from matplotlib.figure import Figure

    track = plot_model.track
    host = Figure()
    left, right = host.subplots(1, 2)
    assert plotting.w_gauge_figure(plot_run_result, track, ax=right) is host
    assert _line(host, "w_deviation") in right.get_lines() and not left.get_lines()
    empty = Figure()
    assert plotting.body_angles_figure(plot_run_result, track, 3, fig=empty) is empty
    assert len(empty.axes) == 3 and _line(empty, "psi3") is not None
    assert plotting.multipliers_figure(plot_run_result, fig=Figure()).axes


def test_run_on_another_track_is_refused(plot_run_result, tmp_path):
    other = au.load_track(write_test_track(tmp_path / "short", length=1.0, t_end=0.5))
    with pytest.raises(InputError, match="outside the track"):
        plotting.run_figures(plot_run_result, other)


def test_cli_plots_a_run(run_csv, plot_track_dir, tmp_path, capsys):
    args = _parser().parse_args(["plot", str(run_csv), "--out", str(tmp_path / "cli"), "--track", str(plot_track_dir)])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    for name in plotting.FIGURES:
        path = tmp_path / "cli" / f"{name}.png"
        assert path.is_file() and path.stat().st_size > 0
        assert str(path) in out


def test_cli_bad_csv_returns_2(run_csv, plot_track_dir, tmp_path, capsys):
    lines = run_csv.read_text().splitlines()
    header = lines[0].split(",")
    j = header.index("psi3")
    bad = tmp_path / "bad_run.csv"
    bad.write_text("\n".join(",".join(f for i, f in enumerate(line.split(",")) if i != j) for line in lines) + "\n")
    args = _parser().parse_args(["plot", str(bad), "--out", str(tmp_path / "never"), "--track", str(plot_track_dir)])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(bad) in err and "psi3" in err
    assert not (tmp_path / "never").exists()


def test_cli_missing_track_returns_2(run_csv, tmp_path, capsys):
    args = _parser().parse_args(["plot", str(run_csv), "--out", str(tmp_path), "--track", str(tmp_path / "nope")])
    assert args.func(args) == 2
    assert "track folder not found" in capsys.readouterr().err
