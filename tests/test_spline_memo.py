"""The disk memo of a track's spline arrays (:mod:`auscultador.track.memo`, issue 22 item 4): what it returns is
bit for bit what scipy computes, and a process that finds a track in it imports no scipy."""

import os
import subprocess
import sys

import numpy as np

import auscultador as au
from auscultador.track import memo as memo_mod
from auscultador.track.tables import TrackTable


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _arrays(track):
    return {"design": track.design_coefficients, "p0": track.p0, "profile": track.profile_coefficients,
            "table": TrackTable(track).data, "advance": track.advance_at(track.profile[:, 3])}


def test_memo_gives_scipy_arrays_bit_for_bit(tmp_path, monkeypatch, curved_track_dir):
    import auscultador.track.geometry as geometry
    import auscultador.track.tables as tables

    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path))
    with monkeypatch.context() as m:                               # scipy alone, no memo
        for module in (geometry, tables):
            m.setattr(module, "memo", lambda kind, parts, compute: compute())
        plain = _arrays(au.load_track(curved_track_dir))
    assert not (tmp_path / "splines").exists()
    first = _arrays(au.load_track(curved_track_dir))              # computed by scipy, stored
    entries = sorted(p.name for p in (tmp_path / "splines").glob("*.npy"))
    assert len(entries) == 7, entries                              # 3 fits, 3 Taylor tables, 1 advance
    again = _arrays(au.load_track(curved_track_dir))              # read back
    assert sorted(p.name for p in (tmp_path / "splines").glob("*.npy")) == entries
    for name in plain:
        assert _same(plain[name], first[name]) and _same(plain[name], again[name]), name
    assert not _same(TrackTable(au.load_track(curved_track_dir), plain["p0"] * 2).data, plain["table"])
    assert sorted(p.name for p in (tmp_path / "splines").glob("*.npy")) == entries   # a parametric p: no memo
    loaded = au.load_track(curved_track_dir)
    built = au.Track.from_arrays(loaded.design, loaded.irregularities, loaded.profile)  # as identification does
    TrackTable(built), built.advance_at(built.profile[:, 3] + 0.01)
    assert sorted(p.name for p in (tmp_path / "splines").glob("*.npy")) == entries   # memoized only on request


def test_a_memoized_track_imports_no_scipy(tmp_path, curved_track_dir):
    code = ("import sys, auscultador as au\n"
            "from auscultador.track.tables import TrackTable\n"
            f"t = au.load_track({str(curved_track_dir)!r})\n"
            "TrackTable(t); t.advance_at(t.profile[:, 3])\n"
            "print('scipy' in sys.modules)")
    env = {**os.environ, "AUSCULTADOR_CACHE": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env) for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], runs[-1].stderr
    assert [r.stdout.split()[-1] for r in runs] == ["True", "False"]    # computed once, then read


def test_unwritable_cache_still_computes(tmp_path, monkeypatch, curved_track_dir):
    afile = tmp_path / "a-file"
    afile.write_text("")
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(afile))            # cache_dir() cannot be created
    track = au.load_track(curved_track_dir)
    assert track.design_coefficients.shape[0] == track.design_basis.n_coefficients


def test_memo_is_bounded_and_cleared(tmp_path, monkeypatch):
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path))
    monkeypatch.setattr(memo_mod, "MAX_ENTRIES", 3)
    for i in range(5):
        assert memo_mod.memo("test", (i,), lambda i=i: np.full(2, float(i)))[0] == i
    assert len(list((tmp_path / "splines").glob("*.npy"))) == 3
    assert memo_mod.memo("test", (4,), lambda: np.zeros(2))[0] == 4.0   # a hit: not computed again
    from auscultador.caches import clear_cache

    report = clear_cache(disk=True)
    assert report.get("spline memo") == 3, report
    assert not list((tmp_path / "splines").glob("*.npy"))
