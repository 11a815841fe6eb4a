"""The options every command takes (``--quiet``, ``--verbose``, before or after the command name), ``--version``,
and the library's log lines on stderr through the CLI's handler."""

from __future__ import annotations

import logging

import pytest

import auscultador as au
from auscultador import cli


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"auscultador {au.__version__}"


@pytest.mark.parametrize("argv", [["--quiet", "cache", "info"], ["cache", "info", "--quiet"],
                                  ["--verbose", "cache", "info"], ["cache", "--verbose", "info"]])
def test_output_options_before_or_after_the_command(argv, monkeypatch, tmp_path):
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path))
    seen = {}

    def spy(quiet=False, verbose=False):
        seen.update(quiet=quiet, verbose=verbose)
        return configure(quiet, verbose)

    configure = cli.configure_logging
    monkeypatch.setattr(cli, "configure_logging", spy)
    assert cli.main(argv) == 0
    assert seen == {"quiet": "--quiet" in argv, "verbose": "--verbose" in argv}


def test_every_command_lists_the_output_options():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert {"--quiet", "--verbose"} <= set(p._option_string_actions), name


def test_library_lines_reach_stderr_as_before(capsys):
    logger = cli.configure_logging()
    try:
        logging.getLogger("auscultador.simulation.compiled").info("compiling %s (%s) ...", "x", "why")
        logging.getLogger("auscultador.plotting.run").warning("animation skipped: it needs the vehicle model")
        logging.getLogger("auscultador.simulation.compiled").debug("not shown by default")
        err = capsys.readouterr().err
        assert err == "compiling x (why) ...\nwarning: animation skipped: it needs the vehicle model\n"
        cli.configure_logging(quiet=True)
        logging.getLogger("auscultador.simulation.compiled").info("hidden")
        assert capsys.readouterr().err == ""
    finally:
        for h in list(logger.handlers):
            logger.removeHandler(h)
        logger.setLevel(logging.NOTSET)


def test_clear_cache_empties_the_owned_caches(straight_model, tmp_path, monkeypatch):
    from auscultador import caches
    from auscultador.sensors import sensor_function
    from auscultador.simulation import simulator

    f = sensor_function(straight_model.vehicle)
    assert sensor_function(straight_model.vehicle) is f
    au.simulate(straight_model, t_end=0.02, dt=0.01)
    assert len(simulator._SIMULATORS) >= 1
    removed = au.clear_cache()
    assert removed["sensor functions"] >= 1 and removed["simulators"] >= 1
    assert len(simulator._SIMULATORS) == 0 and sensor_function(straight_model.vehicle) is not f
    # bounded: the oldest entry goes first
    cache = caches.BoundedCache("test entries", 2)
    for k in range(3):
        cache.get(k, lambda k=k: k * 10)
    assert 0 not in cache and len(cache) == 2 and cache.get(2, lambda: None) == 20
    # disk=True empties the on-disk caches too (here an empty cache folder of the test's own)
    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path))
    import auscultador.trackbuilder.cache  # noqa: F401  (registers the built tracks)

    removed = au.clear_cache(disk=True)
    assert removed["compiled libraries"] == 0 and removed["built tracks"] == 0


def test_the_built_tracks_cache_is_bounded(tmp_path, monkeypatch):
    from auscultador.trackbuilder import cache

    monkeypatch.setenv("AUSCULTADOR_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "MAX_BUILT", 1)
    first = cache.shipped_track_dir("straight")
    second = cache.shipped_track_dir("default")
    assert second.is_dir() and not first.exists()
    assert cache.clear_built_tracks() == 1 and not second.exists()


@pytest.mark.parametrize("flag, attr, want, bad", [
    ([], "pinned_weight", "full", ["--held-sigma", "half"]),
    (["--held-sigma", "odds"], "pinned_weight", "odds", ["--held-sigma", "half"]),
    ([], "pinned_value", "averaged", ["--held-value", "one"]),
    (["--held-value", "nominal"], "pinned_value", "nominal", ["--held-value", "one"])])
def test_held_flags_reach_the_options(flag, attr, want, bad):
    """`identify --held-sigma` sets IdentificationOptions.pinned_weight (the default "full") and `--held-value`
    its pinned_value (the default "averaged"); anything else is argparse's refusal."""
    from auscultador.cli.identify import _options

    parser = cli.build_parser("identify")
    args = parser.parse_args(["identify", "--measurements", "m.csv", "--track", "t", *flag])
    args.quiet, args.verbose = True, False
    assert getattr(_options(args), attr) == want
    with pytest.raises(SystemExit):
        parser.parse_args(["identify", "--measurements", "m.csv", *bad])
