"""Tests of the track builder: column consistency, PSD synthesis, seeds, scaling, validation, velocity, CLI."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch

from auscultador.errors import InputError
from auscultador.io.track_files import (
    TRACK_INPUT,
    TRACK_IRR,
    VEL_PROFILE,
    read_track_input,
    read_track_irr,
    read_vel_profile,
    write_table,
)
from auscultador.trackbuilder import (
    build_arrays,
    build_track,
    geometry,
    irregularities,
    load_definition,
    shipped_track_dir,
)
from auscultador.trackbuilder.irregularities import ChannelSpec
from auscultador.trackbuilder.velocity import Phase, VelocityProfile

TRACKS = Path(__file__).resolve().parents[1] / "tracks"


def _tangent(T: np.ndarray) -> np.ndarray:
    th, psi = T[:, 2], T[:, 3]
    return np.column_stack([np.cos(th) * np.cos(psi), np.cos(th) * np.sin(psi), -np.sin(th)])


@pytest.fixture(scope="module")
def default_built():
    return build_arrays(load_definition(TRACKS / "default.toml"))


@pytest.fixture(scope="module")
def cant_grade():
    d = load_definition(TRACKS / "cant_grade.toml")
    return d, build_arrays(d)


# --- geometry ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["default", "cant_grade", "straight"])
def test_columns_consistent(name):
    T = build_arrays(load_definition(TRACKS / f"{name}.toml")).track_input
    s, R = T[:, 0], T[:, 8:11]
    h = s[1] - s[0]
    assert np.allclose(np.diff(s), h, rtol=0, atol=1e-12)
    assert np.all(T[0, 1:] == 0.0)                       # starts at the origin, along X, level, uncanted
    t = _tangent(T)
    # Positions integrate the angles: finite differences of R against A_t [1, 0, 0]; and, stronger, Simpson's
    # rule on the tangent over pairs of intervals that contain no joint.
    fd = (R[2:] - R[:-2]) / (2 * h)
    err_fd = np.linalg.norm(fd - t[1:-1], axis=1)
    simpson = (t[:-2:2] + 4 * t[1:-1:2] + t[2::2]) * h / 3
    err_simpson = np.linalg.norm(R[2::2] - R[:-2:2] - simpson, axis=1)
    # Curvatures are the derivatives of the angles (psi is quadratic on an element: the trapezoid is exact).
    err_psi = np.abs(np.diff(T[:, 3]) / h - 0.5 * (T[1:, 4] + T[:-1, 4]))
    err_theta = np.abs(np.diff(T[:, 2]) / h - T[:-1, 5])
    err_phi = np.abs(np.diff(T[:, 1]) / h - T[:-1, 6])
    err_drho = np.abs(np.diff(T[:, 4]) / h - T[:-1, 7])
    # Every shipped track puts its joints on the 1-cm grid. Plan curvature is continuous (clothoids), but a
    # circular vertical curve makes rho_v jump at its ends, where a difference across the joint errs by
    # ~h |jump| / 4: those samples are left out of the difference checks of R.
    rv = T[:, 5]
    smooth_fd = rv[2:] == rv[:-2]
    smooth_pair = (rv[:-2:2] == rv[1:-1:2]) & (rv[1:-1:2] == rv[2::2])
    assert err_fd[smooth_fd].max() < 1e-6          # O(h^2 kappa^2 / 6) truncation of the finite difference
    assert err_fd.max() < 3e-5
    assert err_simpson[smooth_pair].max() < 1e-11
    for e in (err_psi, err_theta, err_phi, err_drho):
        assert e.max() < 1e-9
    # |dR/ds| = 1: the arc length is the centre line's.
    assert np.allclose(np.linalg.norm(np.diff(R, axis=0), axis=1), h, rtol=1e-6)


def test_positions_converge(cant_grade):
    d, built = cant_grade
    rho = geometry.resolve_plan(d.plan, d.min_radius)
    L = rho.length
    th = geometry.resolve_vertical(d.vertical, L, d.min_radius)
    ph = geometry.resolve_cant(d.cant, L)
    fine = geometry.centre_line(rho, th, ph, geometry.sample_grid(L, 0.001))
    assert np.abs(fine[::10, 8:] - built.track_input[:, 8:]).max() < 1e-9


def test_off_grid_joints_are_integrated_exactly():
    # An arc given by its angle ends off the grid: the quadrature still splits at the joint.
    plan = [geometry.PlanElement("straight", 2.0, key="p0"), geometry.PlanElement("clothoid", 1.234, key="p1"),
            geometry.PlanElement("arc", 10.0 * np.pi / 3, 0.1, key="p2"),
            geometry.PlanElement("clothoid", 1.0, key="p3")]
    rho = geometry.resolve_plan(plan, 2.0)
    zero = geometry.resolve_cant([], rho.length)
    coarse = geometry.centre_line(rho, zero, zero, geometry.sample_grid(rho.length, 0.01))
    fine = geometry.centre_line(rho, zero, zero, geometry.sample_grid(rho.length, 0.0005))
    # Both grids end at the same point: the positions there must agree.
    assert np.abs(fine[-1, 8:] - coarse[-1, 8:]).max() < 1e-10
    # Closed form in the arc: the heading after the arc is psi0 + length/R.
    psi_end_clothoid = 0.5 * 0.1 * 1.234
    assert coarse[-1, 3] == pytest.approx(psi_end_clothoid + np.pi / 3 + 0.5 * 0.1 * 1.0, abs=1e-12)


def test_sign_conventions(cant_grade):
    _, built = cant_grade
    T = built.track_input
    left = T[:, 4] > 0
    assert left.any() and np.all(T[left, 1] <= 0)        # left curve, right rail raised: phi <= 0
    up = np.isclose(T[:, 2], -np.arctan(0.02))
    assert up.any() and np.all(np.diff(T[up, 10]) > 0)   # theta < 0 climbs
    assert T[np.argmin(np.abs(T[:, 0] - 27.0)), 5] > 0   # crest: rho_v > 0


# --- irregularities ------------------------------------------------------------------------------------------

def test_psd_matches_target():
    h, L = 0.01, 1200.0
    s = np.arange(int(L / h) + 1) * h
    spec = ChannelSpec("psd", spectrum="erri_b176", level="high", scale=10.0, wavelength_min=0.2,
                       wavelength_max=10.0)
    S = irregularities.target_psd(spec, "vertical")
    z = irregularities.synthesize_psd(s, S, 0.2, 10.0, np.random.default_rng(1))
    nper = 4096
    f, P = welch(z, fs=1 / h, nperseg=nper)             # one-sided, m^2 per (cycle/m)
    P_omega = P / (2 * np.pi)                            # m^2 per (rad/m)
    band = (f >= 0.2) & (f <= 3.0)                       # wavelengths 0.33..5 m, inside the synthesized band
    ratio = P_omega[band] / S(2 * np.pi * f[band])
    k = 2 * len(z) / nper - 1                            # segments averaged (Hann, 50% overlap)
    sigma = 1 / np.sqrt(k / 1.9)                         # relative std of one Welch bin (overlap-corrected)
    assert abs(np.mean(ratio) - 1) < 0.03
    assert np.mean(np.abs(ratio - 1) < 4 * sigma) > 0.97
    # Variance: the band integral of the one-sided PSD.
    w = np.linspace(2 * np.pi / 10, 2 * np.pi / 0.2, 20001)
    target_var = np.trapezoid(S(w), w)
    assert np.var(z) == pytest.approx(target_var, rel=0.05)


def test_seed_reproducible_and_distinct(tmp_path):
    text = (TRACKS / "default.toml").read_text()
    a = build_arrays(load_definition(TRACKS / "default.toml")).track_irr
    b = build_arrays(load_definition(TRACKS / "default.toml")).track_irr
    assert np.array_equal(a, b)
    other = tmp_path / "other.toml"
    other.write_text(text.replace("seed = 2021", "seed = 2022"))
    c = build_arrays(load_definition(other)).track_irr
    assert not np.allclose(a[:, 1:], c[:, 1:])
    # Changing one channel leaves the others' realizations alone.
    one = tmp_path / "one.toml"
    one.write_text(text + '\n[irregularities.gauge]\ntype = "none"\n')
    d = build_arrays(load_definition(one)).track_irr
    assert np.array_equal(d[:, [1, 2, 4]], a[:, [1, 2, 4]]) and np.all(d[:, 3] == 0)


def test_scaling_one_to_ten():
    N = 10.0
    S_full = irregularities.full_scale_psd(ChannelSpec("psd", level="low"), "alignment")
    S_N = irregularities.scaled_psd(S_full, N)
    w = np.array([0.5, 2.0, 8.0])
    assert np.allclose(S_N(w), S_full(w / N) / N**3)
    # A realization: the 1:N track on s/N is the full-size one on s divided by N (same phases).
    n = 20001
    s_full = np.arange(n) * 0.1
    s_scale = np.arange(n) * 0.01
    z_full = irregularities.synthesize_psd(s_full, S_full, 3.0 * 1.0000001, 100.0, np.random.default_rng(5))
    z_scale = irregularities.synthesize_psd(s_scale, S_N, 0.3 * 1.0000001, 10.0, np.random.default_rng(5))
    assert np.allclose(z_scale, z_full / N, rtol=0, atol=1e-12)
    assert np.std(z_scale) == pytest.approx(np.std(z_full) / N, rel=1e-9)


def test_fra_constants_units():
    # FRA tables are in cm^2: class 6 vertical at 1 rad/m, 0.25 * 0.0339 * Oc^2 / (1 + Oc^2) cm^2/(rad/m).
    S = irregularities.full_scale_psd(ChannelSpec("psd", spectrum="fra", fra_class=6), "vertical")
    oc2 = 0.8245**2
    assert S(1.0) == pytest.approx(1e-4 * 0.25 * 0.0339 * oc2 / (1 + oc2))
    assert irregularities.erri_b176(1.0, 1.080e-6) == pytest.approx(1.080e-6 * 0.8246**2 / (
        (1 + 0.0206**2) * (1 + 0.8246**2)))


def test_blend_and_sources(tmp_path):
    s = geometry.sample_grid(20.0, 0.01)
    measured = np.column_stack([s, 1e-3 * np.sin(s), 2e-4 * np.cos(s), 1e-4 * np.ones_like(s), 5e-4 * s / 20])
    write_table(tmp_path / "measured.txt", measured)
    channels = {
        "alignment": ChannelSpec("file", path=tmp_path / "measured.txt"),
        "vertical": ChannelSpec("sinusoids", components=((1e-3, 2.0, 0.3), (2e-4, 0.5, 0.0))),
    }
    irr = irregularities.synthesize(s, channels, 0, 1.0, 0.5)
    assert np.all(irr[s <= 1.0, 1:] == 0.0)
    full = s >= 1.5
    assert np.allclose(irr[full, 1], measured[full, 1], atol=1e-12)
    assert np.allclose(irr[full, 4], 1e-3 * np.sin(2 * np.pi * s[full] / 2.0 + 0.3)
                       + 2e-4 * np.sin(2 * np.pi * s[full] / 0.5), atol=1e-15)
    assert np.all(irr[:, 2] == 0) and np.all(irr[:, 3] == 0)
    # The blend is C2: the steps of its second difference vanish with the grid step (a C1 blend's would not).
    steps = []
    for h in (0.01, 0.005):
        x = np.arange(0.0, 2.0, h)
        d2 = np.diff(irregularities.blend_weight(x, 1.0, 0.5), 2) / h**2
        steps.append(np.abs(np.diff(d2)).max())
    assert steps[1] < 0.6 * steps[0] and steps[0] < 0.25 * 6 / 0.5**2   # C1 (cubic) would jump by 6/L^2


# --- velocity ------------------------------------------------------------------------------------------------

def test_velocity_columns_consistent(cant_grade):
    d, built = cant_grade
    V = built.vel_profile
    s, v, a, t = V.T
    h = t[1] - t[0]
    assert s[0] == d.velocity.start and v[0] == 0 and a[0] == 0
    assert np.all(v >= 0) and v[-1] == pytest.approx(0, abs=1e-15)
    # s integrates v and v integrates a (Simpson's rule on pairs of steps: the phases' joints sit on the grid).
    simpson_v = (v[:-2:2] + 4 * v[1:-1:2] + v[2::2]) * h / 3
    simpson_a = (a[:-2:2] + 4 * a[1:-1:2] + a[2::2]) * h / 3
    assert np.abs(s[2::2] - s[:-2:2] - simpson_v).max() < 1e-9
    assert np.abs(v[2::2] - v[:-2:2] - simpson_a).max() < 1e-9
    # Off the grid too: the closed form's derivative.
    prof = VelocityProfile(0.5, [Phase("ramp", 1.3, 2.0), Phase("hold", 0.7), Phase("ramp", 2.1, 0.5)])
    tt = np.linspace(0.001, prof.duration - 0.001, 997)
    e = 1e-6
    sp, vp, ap = prof.evaluate(tt + e)
    sm, vm, am = prof.evaluate(tt - e)
    s0, v0, a0 = prof.evaluate(tt)
    assert np.abs((sp - sm) / (2 * e) - v0).max() < 1e-7
    assert np.abs((vp - vm) / (2 * e) - a0).max() < 1e-6
    assert prof.end == pytest.approx(prof.evaluate(prof.duration)[0][()])


def test_default_run_fits(default_built):
    V = default_built.vel_profile
    T = default_built.track_input
    assert V[-1, 3] == pytest.approx(50.0)
    assert V[-1, 0] <= T[-1, 0] - 1.0
    assert np.abs(np.diff(V[:, 3]) - 0.01).max() < 1e-12
    assert np.abs(np.diff(T[:, 0]) - 0.01).max() < 1e-12
    rms = np.sqrt(np.mean(default_built.track_irr[T[:, 0] > 1.5, 1:] ** 2, axis=0))
    assert 0.4e-3 < rms[0] < 1e-3 and 0.4e-3 < rms[3] < 1e-3   # millimetre alignment and vertical profile
    assert 1.0 / np.abs(T[:, 4]).max() >= 10.0


# --- validation ----------------------------------------------------------------------------------------------

BASE = """
name = "t"
ds = 0.01

[[plan]]
type = "straight"
length = 4.0

[[plan]]
type = "clothoid"
length = 2.0

[[plan]]
type = "arc"
radius = 12.0
turn = "left"
length = 5.0

[[plan]]
type = "clothoid"
length = 2.0

[[plan]]
type = "straight"
length = 10.0

[irregularities]
type = "psd"
scale = 10.0
wavelength_min = 0.3
wavelength_max = 10.0

[irregularities.vertical]
level = "low"

[velocity]
start = 0.5
cruise = 1.0
ramp_time = 2.0
duration = 10.0
"""

BAD = [
    # (replace this, by this, entry named, rule named)
    ('length = 4.0', 'length = -4.0', "plan[0].length", "must be > 0"),
    ('length = 2.0\n\n[[plan]]\ntype = "arc"', 'length = 0.0\n\n[[plan]]\ntype = "arc"', "plan[1].length",
     "must be > 0"),
    ('radius = 12.0', 'radius = 1.5', "plan[2].radius", "below the minimum 2"),
    ('ds = 0.01', 'ds = 0.01\nmin_radius = 15.0', "plan[2].radius", "below the minimum 15"),
    ('type = "clothoid"\nlength = 2.0\n\n[[plan]]\ntype = "arc"',
     'type = "clothoid"\nlength = 2.0\nend_curvature = 0.05\n\n[[plan]]\ntype = "arc"',
     "plan[1].end_curvature", "must join its neighbours' curvatures"),
    ('[[plan]]\ntype = "clothoid"\nlength = 2.0\n\n[[plan]]\ntype = "straight"',
     '[[plan]]\ntype = "straight"', "plan[3]", "put a clothoid between them"),
    ('duration = 10.0', 'duration = 30.0', "velocity", "needs 0.2 m beyond its position"),
    ('[irregularities.vertical]\nlevel = "low"', '[irregularities.vertical]\nA = -1e-7',
     "irregularities.vertical.A", "must be >= 0"),
    ('wavelength_min = 0.3', 'wavelength_min = 10.0', "irregularities.wavelength_min",
     "must be smaller than wavelength_max"),
    ('scale = 10.0', 'scale = 0.0', "irregularities.scale", "must be > 0"),
    ('scale = 10.0', 'scale = -10.0', "irregularities.scale", "must be > 0"),
    ('radius = 12.0', 'raduis = 12.0', "plan[2].raduis", "did you mean 'radius'"),
    ('ds = 0.01', 'ds = 0.01\nlenght = 3', "lenght", "unknown key"),
    ('[irregularities.vertical]\nlevel = "low"', '[irregularities.vertical]\nlevel = "medium"',
     "irregularities.vertical.level", "must be one of"),
    ('[irregularities.vertical]\nlevel = "low"', '[irregularities.vertical]\nspectrum = "fra"\nclass = 7',
     "irregularities.vertical.class", "must be one of"),
    ('length = 4.0', 'length = 0.6', "plan[0]", "must lie on a straight"),
    ('wavelength_max = 10.0', 'wavelength_max = 10.0\nblend_start = 0.6', "irregularities.blend_start",
     "inside the vehicle's initial span"),
    ('start = 0.5', 'start = 0.05', "velocity.start", "before the track's start"),
    ('ramp_time = 2.0', 'ramp_time = 0.05', "velocity.ramp_time", "above 20"),
]


@pytest.mark.parametrize(("old", "new", "entry", "rule"), BAD, ids=[b[2] + ":" + b[3][:20] for b in BAD])
def test_bad_definitions_refused(tmp_path, old, new, entry, rule):
    assert old in BASE
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        build_arrays(load_definition(path))
    msg = str(info.value)
    assert str(path) in msg
    assert f"'{entry}'" in msg
    assert rule in msg


def test_base_definition_builds(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(BASE)
    built = build_arrays(load_definition(path))
    assert built.track_input.shape == (2301, 11)
    assert np.all(built.track_irr[:, 1:].any(axis=0))


def test_error_line_numbers(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("radius = 12.0", "radius = 1.5"))
    with pytest.raises(InputError) as info:
        load_definition(path)
    line = info.value.line
    assert line is not None and path.read_text().splitlines()[line - 1].startswith("radius")


# --- files, cache and CLI ------------------------------------------------------------------------------------

def _cli():
    from auscultador.cli import track

    parser = argparse.ArgumentParser(prog="auscultador")
    track.register(parser.add_subparsers(dest="command"))
    return parser


def test_cli_build_and_plot(tmp_path, capsys):
    parser = _cli()
    out = tmp_path / "built"
    args = parser.parse_args(["track", "build", str(TRACKS / "cant_grade.toml"), "--out", str(out)])
    assert args.func(args) == 0
    ti = read_track_input(out / TRACK_INPUT)
    irr = read_track_irr(out / TRACK_IRR)
    vp = read_vel_profile(out / VEL_PROFILE)
    assert ti.shape[1] == 11 and irr.shape[1] == 5 and vp.shape[1] == 4
    assert np.array_equal(ti[:, 0], irr[:, 0])
    # The files hold what was built, to the writer's 12 significant digits.
    built = build_arrays(load_definition(TRACKS / "cant_grade.toml"))
    assert np.allclose(ti, built.track_input, rtol=1e-11, atol=1e-13)
    png = tmp_path / "track.png"
    args = parser.parse_args(["track", "plot", str(out), "--out", str(png)])
    assert args.func(args) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_refusal(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("radius = 12.0", "radius = 1.5"))
    args = _cli().parse_args(["track", "build", str(bad), "--out", str(tmp_path / "x")])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "plan[2].radius" in err and str(bad) in err
    assert not (tmp_path / "x").exists()


def test_shipped_track_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path / "cache"))
    first = shipped_track_dir("straight")
    assert re.fullmatch(r"straight-[0-9a-f]{16}", first.name)
    assert first.parent == tmp_path / "cache" / "tracks"
    stamp = (first / TRACK_INPUT).stat().st_mtime_ns
    again = shipped_track_dir("straight")
    assert again == first and (first / TRACK_INPUT).stat().st_mtime_ns == stamp
    assert not [p for p in first.parent.iterdir() if p.name.startswith(".")]   # no temp folders left
    with pytest.raises(InputError, match="no shipped track named"):
        shipped_track_dir("no_such_track")


def test_build_track_writes_definition_copy(tmp_path):
    out = build_track(TRACKS / "straight.toml", tmp_path / "s")
    assert (out / "definition.toml").read_text() == (TRACKS / "straight.toml").read_text()
    assert not read_track_irr(out / TRACK_IRR)[:, 1:].any()


def test_written_files_are_plain_numbers(tmp_path):
    """The seed's format has no header: any reader (numpy.loadtxt, MATLAB load) takes the files as they are."""
    from auscultador.trackbuilder import build_track, shipped_track_dir

    folder = build_track(shipped_track_dir("straight") / "definition.toml", tmp_path / "t")
    for name, ncol in (("trackInput.txt", 11), ("trackIrr.txt", 5), ("velProfile.txt", 4)):
        data = np.loadtxt(folder / name)
        assert data.ndim == 2 and data.shape[1] == ncol
