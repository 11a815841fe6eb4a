"""The identification benchmark's cases (benchmarks/cases.py): what the tracks hold, without simulating."""

import numpy as np
import pytest

from auscultador.io.track_files import read_track_input, read_track_irr
from benchmarks.cases import CALIBRATION_LENGTH, CaseSpec, build_track_files, hard_cases


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    spec = CaseSpec(speed=1.2, seed=7)
    return spec, build_track_files(spec, tmp_path_factory.mktemp("case"))


def test_calibration_metre_is_flat_and_the_defects_are_there(built):
    spec, folder = built
    irr = read_track_irr(folder / "trackIrr.txt")
    s = irr[:, 0]
    assert s[-1] >= 40.0 - 1e-9
    flat = s <= spec.start + CALIBRATION_LENGTH
    assert np.abs(irr[flat, 1:]).max() == 0.0
    after = s > spec.start + CALIBRATION_LENGTH + 0.6
    rms = np.sqrt(np.mean(irr[after, 1:] ** 2, axis=0))
    assert 0.6e-3 < rms[3] < 3e-3            # vertical of ERRI high x 2 over 0.1-20 m: about 1 mm RMS
    assert np.all(rms > 0.03e-3)
    # the defects: the difference from the same case without them (same seed, same background)
    from dataclasses import replace

    plain = read_track_irr(build_track_files(replace(spec, defects=False), folder.parent / "plain") / "trackIrr.txt")
    diff = irr[:, 1:] - plain[:, 1:]
    for d in spec.defect_list():
        j = ("alignment", "cross_level", "gauge", "vertical").index(d.channel)
        at = np.argmin(np.abs(s - d.position))
        assert diff[at, j] == pytest.approx(d.depth, rel=0.05)
        assert np.all(diff[np.abs(s - d.position) > 0.5 * d.length + 0.06, j] == 0.0)
    assert np.abs(diff).max() <= 1e-3 + 1e-12


def test_s_bend_and_case_list(built):
    _, folder = built
    design = read_track_input(folder / "trackInput.txt")
    rho = design[:, 4]
    assert rho.max() == pytest.approx(1 / 15.0, rel=1e-3) and rho.min() == pytest.approx(-1 / 12.0, rel=1e-3)
    assert np.all(rho[design[:, 0] < 3.0] == 0.0)       # the start is straight
    specs = hard_cases()
    assert {s.speed for s in specs} == {0.7, 1.2, 1.8}
    assert len({s.name for s in specs}) == len(specs)
    hard = [s for s in specs if s.mismatch and s.biases and s.defects]
    assert {s.speed for s in hard} == {0.7, 1.2, 1.8}
    for s in hard:
        assert all(0.95 <= f <= 1.05 for f in s.mismatch_factors().values())
        assert max(abs(f - 1) for f in s.mismatch_factors().values()) > 0.02
        b = s.bias_values()
        assert 0.015 <= abs(b["imu_az"]) <= 0.03 and 1.5e-4 <= abs(b["inclinometer"]) <= 3e-4


def test_bends_repeat_along_the_track(tmp_path):
    spec = CaseSpec(speed=1.2, seed=7, length=120.0, bend_spacing=40.0, defects=False)
    plan = spec.plan()
    assert sum(e[2] for e in plan) == pytest.approx(120.0)
    assert [e[0] for e in plan].count("straight_1") == 1 and any(e[0] == "arc_left_2" for e in plan)
    design = read_track_input(build_track_files(spec, tmp_path) / "trackInput.txt")
    s, rho = design[:, 0], design[:, 4]
    assert s[-1] == pytest.approx(120.0, abs=0.02)
    for k in range(3):                       # each S-bend: left 1/15 then right 1/12, 40 m after the last
        inside = (s >= 3.0 + 40.0 * k) & (s <= 3.0 + 40.0 * k + 26.0)
        assert rho[inside].max() == pytest.approx(1 / 15.0, rel=1e-3)
        assert rho[inside].min() == pytest.approx(-1 / 12.0, rel=1e-3)
        between = (s > 3.0 + 40.0 * k + 26.0 + 0.05) & (s < 3.0 + 40.0 * (k + 1) - 0.05)
        assert np.all(np.abs(rho[between]) < 1e-9)
    with pytest.raises(ValueError, match="shorter than the S-bend"):
        build_track_files(CaseSpec(length=60.0, bend_spacing=20.0), tmp_path / "short")


def test_a_truth_from_another_spectrum_than_the_priors(built, tmp_path):
    """``spectrum="fra"``: the same case's irregularities from the FRA spectrum (a shape the estimator's ERRI B176
    prior does not assume), and the world benchmark's ``…:fra`` runs ask for it and bound with it."""
    from benchmarks.world_bench import PRIOR, parse_run

    spec, folder = built
    fra = build_track_files(CaseSpec(speed=1.2, seed=7, spectrum="fra", fra_class=4), tmp_path)
    erri_irr, fra_irr = read_track_irr(folder / "trackIrr.txt"), read_track_irr(fra / "trackIrr.txt")
    np.testing.assert_array_equal(read_track_input(folder / "trackInput.txt"), read_track_input(fra / "trackInput.txt"))
    assert erri_irr.shape == fra_irr.shape and not np.allclose(erri_irr[:, 1:], fra_irr[:, 1:])
    # the shapes are not one another's multiples: gauge's share of variance in waves over 2.5 m is 0.53 in ERRI
    # B176 and 0.37 in FRA on this track

    def long_share(x):
        y = x[x[:, 0] > 2.5, 3]
        p = np.abs(np.fft.rfft(y - y.mean())) ** 2
        k = np.fft.rfftfreq(len(y), d=x[1, 0] - x[0, 0])
        return p[(k > 0) & (k < 1 / 2.5)].sum() / p[k > 0].sum()

    assert long_share(erri_irr) - long_share(fra_irr) > 0.1
    run = parse_run("1.0:70:35:fra")
    assert run.fra and run.bends == 0.0 and run.name.endswith("_fra") and run.truth_class == "fra_4"
    assert run.case().spectrum == "fra"
    plain = parse_run("0.7:200:4:50:m0")
    assert not plain.fra and plain.bends == 50.0 and plain.mismatch == 0.0 and plain.truth_class == PRIOR


def test_world_runs_take_a_range_of_seeds_and_the_scales_z_is_summed_up():
    """``--world-runs 1.0:70:50-53`` is four tracks of one design; the summary's z of the encoder scale is the
    test's reading against the world's truth over its σ, per world."""
    from benchmarks.world_bench import parse_runs, scale_calibration

    runs = parse_runs("1.0:70:50-53:fra, 0.7:40:1")
    assert [r.seed for r in runs] == [50, 51, 52, 53, 1]
    assert all(r.fra and r.speed == 1.0 and r.length == 70.0 for r in runs[:4]) and not runs[4].fra
    records = [{"world": "all", "encoder_test": {"scale": 1.0 + z * 1e-3, "scale_sigma": 1e-3},
                "parameters": {"encoder_scale": {"true": 1.0}}} for z in (3.0, -1.0)]
    records.append({"world": "all", "failed": "refused"})
    cal = scale_calibration(records)["all"]
    assert cal["n"] == 2 and np.isclose(cal["rms"], np.sqrt(5.0)) and np.isclose(cal["mean"], 1.0)
