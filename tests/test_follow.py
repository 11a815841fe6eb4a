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
from auscultador.trackbuilder.irregularities import blend_weight

from .synthetic import curved_design, simulated_record, sine_irregularities, smooth_start_profile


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
            assert np.array_equal(u.estimate[:, 0], u.s) and u.sigma.shape == (len(u.s), 4)
            handed.append(u.s)
    s = np.concatenate(handed)
    assert len(handed) >= 8 and np.all(np.diff(s) > 0)          # in order, none twice
    assert np.allclose(np.diff(s), 0.01)                          # and none skipped
    assert f.handed_to == pytest.approx(0.67 + Follower.advance(_prefix(595)) - 0.5, abs=0.011)
    # a prefix whose fit did not converge hands nothing on
    g = Follower(lambda m: _stand_in(m, converged=False), lag=0.5, every=0.25)
    assert len(g.update(_prefix(400)).s) == 0 and g.handed_to == -np.inf


# ---- the command, on a short twin -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def record(tmp_path_factory, vehicle):
    """A noisy run on a straight 6 m track (the identification twin's), as identify sees it."""
    root = tmp_path_factory.mktemp("follow")
    design = curved_design(6.0, s_curve=7.0)
    s = design[:, 0]
    irr = sine_irregularities(s)
    irr[:, 1:] *= blend_weight(s, 1.5, 0.4)[:, None]
    meas, _, _, _ = simulated_record(root, vehicle, design, irr, smooth_start_profile(4.5, 0.9, 1.5, 0.5))
    # the same record through plain identify: what --follow must end with
    _cli(["identify", "--measurements", meas, "--track", root / "design", "--start", "0.5", "--quiet",
          "--out", root / "plain.csv"])
    return {"meas": meas, "design": root / "design", "root": root}


def _cli(argv) -> int:
    import contextlib

    from auscultador.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        return main([str(a) for a in argv])


def test_follow_writes_rows_behind_the_vehicle_while_the_file_grows_then_the_whole_record(record, tmp_path):
    lines = record["meas"].read_bytes().splitlines(keepends=True)
    grow = tmp_path / "growing.csv"
    grow.write_bytes(b"".join(lines[:2]))
    seen = []
    done = threading.Event()

    def logger():               # about the real rate: 100 rows (1 s of record) per 0.8 s
        for k in range(2, len(lines), 25):
            time.sleep(0.2)
            with open(grow, "ab") as f:
                f.write(b"".join(lines[k:k + 25]))

    def reader():               # what a user tailing --out sees
        while not done.is_set():
            if (tmp_path / "est.csv").exists():
                seen.append((tmp_path / "est.csv").read_text())
            time.sleep(0.05)

    threads = [threading.Thread(target=logger), threading.Thread(target=reader)]
    for th in threads:
        th.start()
    code = _cli(["identify", "--follow", "--measurements", grow, "--track", record["design"], "--start", "0.5",
                 "--out", tmp_path / "est.csv", "--lag", "0.3", "--every", "0.6", "--idle", "1.5", "--quiet"])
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
    assert not list(tmp_path.glob(".follow-*"))           # the scratch folder is gone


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
