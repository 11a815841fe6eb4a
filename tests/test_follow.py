"""``identify --follow`` (issue 20, item 4): a record read while it grows, rows handed on behind the vehicle, and
at the end the whole record's answer."""

import io
import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from auscultador.errors import InputError
from auscultador.identification.follow import Follower
from auscultador.identification.measurements import Measurements
from auscultador.identification.result import IdentificationResult
from auscultador.io.growing import GrowingRecord

from .synthetic import (
    curved_design,
    ramped_sine_irregularities,
    simulated_record,
    smooth_start_profile,
)


# ---- the growing record ---------------------------------------------------------------------------------------
def test_a_growing_file_is_read_line_by_line_and_ends_when_idle(tmp_path):
    src = tmp_path / "rec.csv"
    src.write_bytes(b"t,a\n0,1\n1,")                    # a line still being written
    rec = GrowingRecord(src, tmp_path / "spool.csv", idle=0.4, poll=0.02).start()
    time.sleep(0.15)
    assert rec.complete_lines == 2 and not rec.ended
    rec.snapshot(tmp_path / "prefix.csv")
    assert (tmp_path / "prefix.csv").read_bytes() == b"t,a\n0,1\n"     # the half line is not in it
    with open(src, "ab") as f:
        f.write(b"2\n2,3")
    time.sleep(0.15)
    assert rec.complete_lines == 3
    assert rec.wait(3.0)                    # idle: ended, the last line (no newline) complete
    assert rec.complete_lines == 4
    rec.snapshot(tmp_path / "prefix.csv")
    assert (tmp_path / "prefix.csv").read_bytes() == src.read_bytes()


def test_a_snapshot_of_the_tail_holds_the_header_and_the_rows_from_the_one_asked_for(tmp_path):
    rows = [f"{k},{2 * k}\n".encode() for k in range(50)]
    rec = GrowingRecord("-", tmp_path / "kept.csv", stream=io.BytesIO(b"t,a\n" + b"".join(rows))).start()
    assert rec.wait(3.0)
    for first in (0, 1, 17, 49):
        n = rec.snapshot(tmp_path / "tail.csv", first_row=first)
        assert (tmp_path / "tail.csv").read_bytes() == b"t,a\n" + b"".join(rows[first:])
        assert n == len(b"t,a\n" + b"".join(rows[first:]))
    rec.snapshot(tmp_path / "tail.csv", first_row=80)        # past the end: the header alone
    assert (tmp_path / "tail.csv").read_bytes() == b"t,a\n"
    # while the record grows, a tail holds complete lines only (not the line under way)
    src = tmp_path / "rec.csv"
    src.write_bytes(b"t,a\n" + b"".join(rows[:20]) + b"20,4")
    rec = GrowingRecord(src, tmp_path / "spool.csv", idle=5.0, poll=0.02).start()
    time.sleep(0.2)
    rec.snapshot(tmp_path / "tail.csv", first_row=5)
    assert (tmp_path / "tail.csv").read_bytes() == b"t,a\n" + b"".join(rows[5:20])
    # a last line without its newline is a row once the record has ended
    rec = GrowingRecord("-", tmp_path / "k2.csv", stream=io.BytesIO(b"t,a\n0,1\n1,2")).start()
    assert rec.wait(3.0)
    rec.snapshot(tmp_path / "tail.csv", first_row=1)
    assert (tmp_path / "tail.csv").read_bytes() == b"t,a\n1,2"


def test_a_stream_ends_at_eof_and_a_shrinking_file_is_refused(tmp_path):
    rec = GrowingRecord("-", tmp_path / "kept.csv", stream=io.BytesIO(b"t,a\n0,1\n1,2")).start()
    assert rec.wait(3.0) and rec.complete_lines == 3
    assert (tmp_path / "kept.csv").read_bytes() == b"t,a\n0,1\n1,2"
    src = tmp_path / "rec.csv"
    src.write_bytes(b"t,a\n0,1\n1,2\n")
    rec = GrowingRecord(src, tmp_path / "spool.csv", idle=5.0, poll=0.02).start()
    time.sleep(0.15)
    src.write_bytes(b"t,a\n")
    with pytest.raises(InputError, match="shrank"):
        rec.wait(3.0)
    with pytest.raises(InputError, match="a CSV record"):
        (tmp_path / "rec.mat").write_bytes(b"")
        GrowingRecord(tmp_path / "rec.mat", tmp_path / "s.csv")


# ---- the follower's rule, on a stand-in estimation ------------------------------------------------------------
def _prefix(n: int, speed: float = 1.0, dt: float = 0.01) -> Measurements:
    t = dt * np.arange(n)
    channels = {c: np.zeros(n) for c in ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt",
                                         "inclinometer")}
    channels["encoder"] = speed * t
    return Measurements(t=t, channels=channels, source={})


def _stand_in(meas: Measurements, converged: bool = True) -> IdentificationResult:
    """The front wheels 0.17 m ahead of the encoder's advance from s = 0.5, a 1 cm grid, values = s."""
    s = np.round(np.arange(0.67, 0.67 + Follower.advance(meas) + 1e-9, 0.01), 2)
    return IdentificationResult(s=s, irregularities=np.tile(s[:, None], 4), stats={"converged": converged},
                                sigma=np.full((len(s), 4), 1e-4))


def test_the_follower_hands_each_row_on_once_lag_metres_behind_the_vehicle():
    f = Follower(_stand_in, lag=0.5, every=0.25, calibration_length=1.0)
    assert not f.due(_prefix(150))                 # 1.5 m: not yet past calibration + lag + every
    handed = []
    for n in range(175, 600, 20):
        m = _prefix(n)
        if f.due(m):
            u = f.update(m)
            assert len(u.s) == 0 or u.s[-1] <= u.s_vehicle - 0.5 + 1e-9
            assert np.allclose(u.estimate[:, 0], u.s, rtol=0, atol=1e-12) and u.sigma.shape == (len(u.s), 4)
            handed.append(u.s)
    s = np.concatenate(handed)
    assert len(handed) >= 8 and np.all(np.diff(s) > 0)          # in order, none twice
    assert np.allclose(np.diff(s), 0.01)                          # and none skipped
    assert f.handed_to == pytest.approx(0.67 + Follower.advance(_prefix(595)) - 0.5, abs=0.011)
    # a prefix whose fit did not converge hands nothing on
    g = Follower(lambda m: _stand_in(m, converged=False), lag=0.5, every=0.25)
    assert len(g.update(_prefix(400)).s) == 0 and g.handed_to == -np.inf


# ---- the command, on a short twin -------------------------------------------------------------------------------
def _twin(root, vehicle, length: float, s_curve: float, t_end: float, speed: float):
    """A noisy run of the identification twin (sine irregularities after a calibration metre): its measurements'
    path and design folder."""
    design = curved_design(length, s_curve=s_curve)
    s = design[:, 0]
    irr = ramped_sine_irregularities(s)
    meas, folder, _, _ = simulated_record(root, vehicle, design, irr, smooth_start_profile(t_end, speed, 1.5, 0.5))
    return meas, folder


@pytest.fixture(scope="module")
def record(tmp_path_factory, vehicle):
    """A noisy run on a straight 6 m track (the identification twin's), as identify sees it."""
    root = tmp_path_factory.mktemp("follow")
    meas, _ = _twin(root, vehicle, 6.0, 7.0, 4.5, 0.9)
    # the same record through plain identify: what --follow must end with
    _cli(["identify", "--measurements", meas, "--track", root / "design", "--start", "0.5", "--quiet",
          "--out", root / "plain.csv"])
    return {"meas": meas, "design": root / "design", "root": root}


def _logger(source, grow, pause: float = 0.2):
    """A thread that writes ``source``'s lines to ``grow`` at about the real rate (100 rows, 1 s of record, per
    4 ``pause`` s: 0.8 s), the header and a row first (started by the caller)."""
    lines = source.read_bytes().splitlines(keepends=True)
    grow.write_bytes(b"".join(lines[:2]))

    def write():
        for k in range(2, len(lines), 25):
            time.sleep(pause)
            with open(grow, "ab") as f:
                f.write(b"".join(lines[k:k + 25]))

    return threading.Thread(target=write)


def _cli(argv) -> int:
    import contextlib

    from auscultador.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        return main([str(a) for a in argv])


def test_follow_writes_rows_behind_the_vehicle_while_the_file_grows_then_the_whole_record(record, tmp_path):
    grow = tmp_path / "growing.csv"
    seen = []
    done = threading.Event()
    logger = _logger(record["meas"], grow)

    def reader():               # what a user tailing --out sees
        while not done.is_set():
            if (tmp_path / "est.csv").exists():
                seen.append((tmp_path / "est.csv").read_text())
            time.sleep(0.05)

    threads = [logger, threading.Thread(target=reader)]
    for th in threads:
        th.start()
    # (--idle 5: the record must not end while the first update, a prefix, runs on a slow machine, or there is
    # no window)
    code = _cli(["identify", "--follow", "--measurements", grow, "--track", record["design"], "--start", "0.5",
                 "--out", tmp_path / "est.csv", "--lag", "0.3", "--every", "0.6", "--idle", "5", "--quiet",
                 "--burn-in", "0.5", "--pace", "0"])
    done.set()
    for th in threads:
        th.join()
    assert code == 0
    # rows were written before the whole record's answer: a head of its grid, the header first
    final = (record["root"] / "plain.csv").read_text()
    streamed = [text for text in seen if text != final and text.count("\n") > 1]
    assert streamed
    head = streamed[-1].splitlines()
    assert head[0] == final.splitlines()[0]
    s_streamed = [float(r.split(",")[0]) for r in head[1:]]
    s_final = [float(r.split(",")[0]) for r in final.splitlines()[1:]]
    # (the prefix's encoder estimate may place the grid's first row a centimetre apart)
    assert abs(s_streamed[0] - s_final[0]) <= 0.02 and np.allclose(np.diff(s_streamed), 0.01)
    assert s_streamed[-1] < s_final[-1]
    assert (tmp_path / "est.csv").read_text() == (record["root"] / "plain.csv").read_text()
    follow = json.loads((tmp_path / "est.csv.json").read_text())["stats"]["follow"]
    ups = [u for u in follow["updates"] if u["rows"]]
    assert ups and all(u["handed_to"] <= u["s_vehicle"] - 0.3 + 1e-9 for u in ups)
    assert "window" in [u["kind"] for u in follow["updates"]], follow["updates"]
    assert not list(tmp_path.glob(".follow-*"))           # the scratch folder is gone


def test_follow_with_marks_passes_each_window_the_marks_within_it(record, tmp_path):
    """Marks by encoder reading (counted from the record's first, as the file gives them) while windows are
    estimated: the run goes through, windows and all, and ends with the whole record's answer with its marks."""
    meas = Measurements.from_csv(record["meas"])
    enc = np.asarray(meas.channels["encoder"], dtype=float)
    reads = enc - enc[0]
    marks = tmp_path / "marks.csv"
    marks.write_text("encoder,s,sigma\n" + "".join(f"{r:.6f},{0.5 + r:.6f},0.003\n"
                                                    for r in np.interp([1.5, 3.0, 4.2], meas.t, reads)))
    # (at half the real rate: on the CI machine, its other worker busy, the first update, a prefix, once took the
    # whole 3.6 s of the record's writing, and no window was left to estimate)
    logger = _logger(record["meas"], tmp_path / "growing.csv", pause=0.4)
    logger.start()
    code = _cli(["identify", "--follow", "--measurements", tmp_path / "growing.csv", "--track", record["design"],
                 "--start", "0.5", "--out", tmp_path / "est.csv", "--lag", "0.3", "--every", "0.6", "--idle", "5",
                 "--quiet", "--burn-in", "0.5", "--pace", "0", "--marks", marks, "--encoder", "estimate"])
    logger.join()
    assert code == 0
    side = json.loads((tmp_path / "est.csv.json").read_text())["stats"]
    assert "window" in [u["kind"] for u in side["follow"]["updates"]]
    enc_fit = side["sensor_parameters"]["encoder_offset"]
    assert abs(enc_fit["value"]) < 3 * max(enc_fit["sigma"], 1e-3)


def test_follow_reads_standard_input_and_keeps_the_record(record, tmp_path):
    out = tmp_path / "est.csv"
    with open(record["meas"], "rb") as stdin:
        p = subprocess.run([sys.executable, "-m", "auscultador", "identify", "--follow", "--measurements", "-",
                            "--track", str(record["design"]), "--start", "0.5", "--out", str(out), "--lag", "50",
                            "--quiet"], stdin=stdin, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "est.record.csv").read_bytes() == record["meas"].read_bytes()
    assert out.read_text() == (record["root"] / "plain.csv").read_text()


def test_standard_input_needs_follow(record, tmp_path):
    import contextlib

    from auscultador.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["identify", "--measurements", "-", "--track", str(record["design"]), "--start", "0.5",
                     "--out", str(tmp_path / "e.csv")])
    assert code != 0 and "--follow" in err.getvalue()


def test_an_update_that_fails_is_skipped_and_the_following_goes_on(tmp_path):
    from auscultador.errors import SimulationError
    from auscultador.identification.follow import follow_record

    class Slow:                  # a logger writing 40 rows every 20 ms
        def __init__(self):
            self.lines = [b"t,encoder\n"] + [f"{0.01 * k:.2f},{0.01 * k:.2f}\n".encode() for k in range(600)]
            self.k = 0

        def read1(self, n):
            time.sleep(0.02)
            out, self.k = b"".join(self.lines[self.k:self.k + 40]), self.k + 40
            return out

    calls = []

    def estimate(meas):
        calls.append(len(meas.t))
        if len(calls) == 2:
            raise SimulationError("the nominal run failed at the prefix's end")
        return _stand_in(meas)

    rec = GrowingRecord("-", tmp_path / "kept.csv", stream=Slow()).start()
    f = Follower(estimate, lag=0.5, every=0.3, calibration_length=1.0)
    got = []
    follow_record(rec, f, lambda p: _prefix(sum(1 for _ in open(p)) - 1), tmp_path / "prefix.csv", got.append,
                  poll=0.01)
    assert len(calls) >= 3 and len(got) == len(calls) - 1         # the failed one wrote nothing, the rest went on
    s = np.concatenate([u.s for u in got])
    assert np.all(np.diff(s) > 0)


# ---- windows: an update whose cost does not grow with the record -----------------------------------------------
def _carry(meas: Measurements, start: float) -> dict:
    from auscultador.identification import sensor_model as sm

    params = np.zeros(sm.N_PARAMETERS)
    params[sm.I_ENC_SCALE] = 1.0
    enc = np.asarray(meas.channels["encoder"], dtype=float)
    return {"t": meas.t, "drift": None, "drift_step": None, "params": params,
            "param_sigma": np.zeros(sm.N_PARAMETERS), "free": np.zeros(sm.N_PARAMETERS, bool), "start": start,
            "s_g2": start + enc - enc[0]}


def _stand_in_carrying(meas: Measurements, start: float = 0.5) -> IdentificationResult:
    """:func:`_stand_in` from ``start`` (rows from the rear wheels, 0.1 m behind G2), with a carry."""
    s = np.round(np.arange(start - 0.1, start + 0.17 + Follower.advance(meas) + 1e-9, 0.01), 2)
    return IdentificationResult(s=s, irregularities=np.tile(s[:, None], 4), stats={"converged": True},
                                sigma=np.full((len(s), 4), 1e-4), carry=_carry(meas, start))


def test_later_updates_are_windows_starting_burn_in_behind_the_last_row_handed_on():
    from auscultador.identification import sensor_model as sm

    windows = []

    def window(meas, start, prior):
        windows.append((start, len(meas.t), prior))
        return _stand_in_carrying(meas, start)

    f = Follower(_stand_in_carrying, lag=0.5, every=0.25, calibration_length=1.0, window=window, burn_in=1.0,
                 pace=0.0)
    handed = []
    for n in range(200, 2000, 25):
        m = _prefix(n)
        if f.due(m):
            before = f.handed_to
            u = f.update(m)
            if u.kind == "window":
                start, rows, prior = windows[-1]
                # the window starts where G2 was burn_in behind the last row handed on (the stand-in's encoder
                # reads true: G2 at 0.5 + the advance), a sample's step apart
                assert start == pytest.approx(before - 1.0, abs=0.011)
                assert prior.mean[sm.I_ENC_SCALE] == 1.0 and not prior.free[sm.I_ENC_SCALE]   # carried, held
            handed.append(u.s)
    kinds = [u["kind"] for u in f.updates]
    # windows from the first whose start leaves out burn_in metres, every one after it too (each update moves on
    # by less than burn_in)
    first = kinds.index("window")
    assert kinds[0] == "prefix" and set(kinds[first:]) == {"window"} and len(kinds) - first >= 10
    s = np.concatenate(handed)
    assert np.all(np.diff(s) > 0) and np.allclose(np.diff(s), 0.01)        # in order, none twice, none skipped
    # a window spans burn_in + lag + what was driven since the last update, however long the record is
    spans = [rows for _, rows, _ in windows]
    assert max(spans) <= (1.0 + 0.5 + 0.25 + 0.3) * 100 and max(spans[-5:]) <= max(spans[:5]) + 30


def test_kept_up_means_the_updates_cost_does_not_grow():
    f = Follower(_stand_in, lag=0.5, every=0.25, pace=2.0)
    f.updates = [{"margin": m} for m in (1.0, 2.1, 1.9, 2.0, 2.2, 1.95)]
    assert f.summary()["kept_up"] and not f.falling_behind()
    # a prefix's cost grows with the record: each update takes longer than the last, its margin falls short
    f.updates = [{"margin": m} for m in (1.0, 1.5, 1.4, 1.3, 1.2, 1.1)]
    assert not f.summary()["kept_up"] and f.falling_behind()


def _cut(meas, a: float, b: float) -> Measurements:
    """The samples of ``meas`` from ``a`` to ``b`` s."""
    sel = (meas.t >= a - 1e-9) & (meas.t <= b + 1e-9)
    return Measurements(t=meas.t[sel], channels={k: np.asarray(v)[sel] for k, v in meas.channels.items()},
                        source=meas.source)


@pytest.fixture(scope="module")
def long_record(tmp_path_factory, vehicle):
    """A noisy 13 m run on a curved 16 m track: long enough for a window to start well past the calibration."""
    meas, folder = _twin(tmp_path_factory.mktemp("follow_long"), vehicle, 16.0, 8.0, 14.0, 1.0)
    return Measurements.from_csv(meas), folder


def test_a_window_agrees_with_the_whole_record_once_past_its_start(long_record, vehicle):
    """A window of the record from t = 6 s, started from a 9 s prefix's posterior, against the whole record's
    estimate of the same data: cross level and gauge within a fraction of σ from a metre past the window's start,
    σ the whole record's within 15 %. With the vehicle file's prior instead, cross level is off by several σ (a
    window has no calibration section: the inclinometer's bias and a constant cross level trade)."""
    from auscultador.identification import IdentificationOptions, identify
    from auscultador.identification.estimator import Identifier
    from auscultador.identification.follow import window_options, window_prior, window_start
    from auscultador.io.track_files import read_track_input

    meas, folder = long_record
    opts = IdentificationOptions(estimate_encoder=False, verbose=False, band_sigma_draws=0, coloured_sigma_draws=0)

    def cut(a, b):
        return _cut(meas, a, b)

    whole = identify(meas, folder, 0.5, options=opts)
    prefix = identify(cut(0.0, 9.0), folder, 0.5, options=opts)
    t_a = 6.0
    prior, s_a = window_prior(prefix.carry, t_a), window_start(prefix.carry, t_a)
    enc = meas.channels["encoder"]
    assert s_a == pytest.approx(0.5 + np.interp(t_a, meas.t, enc) - enc[0], abs=2e-3)
    design = read_track_input(folder / "trackInput.txt")
    z = {}
    for label, p in (("carried", prior), ("file", None)):
        w = Identifier(vehicle, design, s_a, cut(t_a, meas.t[-1]), window_options(opts, prior), sensor_prior=p).run()
        assert w.stats["converged"]
        i = np.searchsorted(whole.s, w.s[0] - 1e-9)
        assert np.allclose(whole.s[i:i + len(w.s)], w.s)
        inner = (w.s >= s_a + 1.0) & (w.s <= w.s[-1] - 1.0)
        ref, sd = whole.irregularities[i:i + len(w.s)][inner], whole.sigma[i:i + len(w.s)][inner]
        z[label] = (np.abs(w.irregularities[inner] - ref) / sd).max(axis=0)
        if label == "carried":
            ratio = np.median(w.sigma[inner] / sd, axis=0)
            assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    assert z["carried"][1] < 0.2 and z["carried"][2] < 0.3, z      # cross level, gauge
    assert z["carried"][0] < 1.0, z                                 # alignment (its long waves: more data behind)
    assert z["file"][1] > 2.0, z


def test_rows_after_the_last_handed_on_are_faded_in_from_the_last_estimate():
    """Each stand-in update reads 1 mm higher than the last: handed on as they come, the series would step by
    1 mm at every seam; faded in over the blend, it rises smoothly and reaches the update's own value after it."""
    calls = []

    def rising(meas):
        calls.append(1)
        res = _stand_in(meas)
        res.irregularities = np.zeros_like(res.irregularities) + 1e-3 * len(calls)
        return res

    for blend, most in ((0.0, 1e-3), (0.4, 1e-4)):
        calls.clear()
        f = Follower(rising, lag=0.5, every=0.25, blend=blend, pace=0.0)
        rows = []
        for n in range(175, 900, 25):
            m = _prefix(n)
            if f.due(m):
                u = f.update(m)
                rows.append(u.estimate[:, 0])
        series = np.concatenate(rows)
        steps = np.abs(np.diff(series)).max()
        assert steps == pytest.approx(most) if blend == 0 else steps < most
        # the rows follow the updates: within one update's change of the last one's value (its own beyond the
        # blend, which these updates, 0.25 m apart, never pass)
        assert 1e-3 * (len(calls) - 1) <= rows[-1][-1] <= 1e-3 * len(calls) + 1e-12


def test_a_window_carries_what_the_held_encoder_may_miss_in_its_sigma(long_record, vehicle):
    """With the encoder's "auto" test holding a true encoder, the whole record's σ carries what the held reading
    may miss (cross level and gauge most: their σ is otherwise a few µm). A window started from a prefix that
    held it holds it too; its σ carries the prefix's miss, moved to the window's start (window_held): where the two
    overlap, cross level's and gauge's are the prefix's own σ to 2 % (alignment's and the vertical's wider: the
    window has no data behind it), and not below the whole record's (whose test read the encoder
    with more data); without it the window's cross level σ is a tenth of the whole record's."""
    from dataclasses import replace

    from auscultador.identification import IdentificationOptions, identify
    from auscultador.identification import sensor_model as sm
    from auscultador.identification.estimator import Identifier
    from auscultador.identification.follow import window_options, window_prior, window_start
    from auscultador.io.track_files import read_track_input

    meas, folder = long_record
    opts = IdentificationOptions(estimate_encoder="auto", verbose=False, band_sigma_draws=0, coloured_sigma_draws=0)

    def cut(a, b):
        return _cut(meas, a, b)

    whole = identify(meas, folder, 0.5, options=opts)
    prefix = identify(cut(0.0, 9.0), folder, 0.5, options=opts)
    assert whole.stats["encoder"]["pinned"] and prefix.stats["encoder"]["pinned"]
    key = (sm.I_ENC_SCALE, sm.I_ENC_OFFSET)
    assert key in prefix.carry["held"]
    t_a = 6.0
    prior, s_a = window_prior(prefix.carry, t_a), window_start(prefix.carry, t_a)
    assert not prior.free[list(key)].any()
    run = (s_a - prefix.carry["s_g2"][0]) / prefix.carry["params"][sm.I_ENC_SCALE]
    m, mw = prefix.carry["held"][key], prior.held[key]
    assert mw[1, 1] == pytest.approx(m[1, 1] + 2 * run * m[0, 1] + run**2 * m[0, 0], rel=1e-9)
    design = read_track_input(folder / "trackInput.txt")
    ratio, to_prefix = {}, None
    for label, p in (("carried", prior), ("without", replace(prior, held=None))):
        w = Identifier(vehicle, design, s_a, cut(t_a, meas.t[-1]), window_options(opts, p), sensor_prior=p).run()
        i = np.searchsorted(whole.s, w.s[0] - 1e-9)
        inner = (w.s >= s_a + 1.0) & (w.s <= w.s[-1] - 1.0)
        ratio[label] = np.median(w.sigma[inner] / whole.sigma[i:i + len(w.s)][inner], axis=0)
        if label == "carried":
            both = (w.s >= s_a + 1.0) & (w.s <= prefix.s[-1] - 1.0)
            j = np.searchsorted(prefix.s, w.s[both] - 1e-9)
            assert np.allclose(prefix.s[j], w.s[both])
            to_prefix = np.median(w.sigma[both] / prefix.sigma[j], axis=0)
    assert np.all(np.abs(to_prefix[1:3] - 1.0) < 0.02), to_prefix        # cross level, gauge: the same miss
    assert np.all(to_prefix > 0.95), to_prefix              # alignment, vertical: no data behind the window
    assert np.all(ratio["carried"] > 0.8), ratio
    assert ratio["without"][1] < 0.2 and ratio["carried"][1] > 5 * ratio["without"][1], ratio
