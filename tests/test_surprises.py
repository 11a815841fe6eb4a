"""Issue 22, items 4 and 5: a CLI that starts at once, and the small surprises a new user met.

Lazy imports are checked by what a fresh process has imported (not by timing: the speed figures are in
``benchmarks/startup.py``): ``import auscultador``, ``--version`` and ``--help`` import none of the heavy libraries,
and ``simulate`` none of the layers it does not use.
"""

import json
import subprocess
import sys
import types

import numpy as np
import pandas as pd
import pytest

HEAVY = ("numpy", "scipy", "casadi", "matplotlib", "pandas", "dask", "bokeh")


def _modules_after(code: str) -> set[str]:
    probe = f"import sys, io, contextlib\nwith contextlib.redirect_stdout(io.StringIO()):\n    {code}\n" \
            "print(' '.join(sorted(sys.modules)))"
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return set(p.stdout.split())


@pytest.mark.parametrize("code", ["import auscultador",
                                  "from auscultador.cli import main; main(['--version'])",
                                  "from auscultador.cli import main; main(['--help'])"])
def test_start_imports_nothing_heavy(code):
    mods = _modules_after(code)
    assert not [m for m in HEAVY if m in mods], sorted(m for m in HEAVY if m in mods)


def test_public_names_still_there():
    import auscultador as au

    assert au.load_vehicle().name and callable(au.simulate) and au.InputError.__name__ == "InputError"
    assert {"identify", "Study", "VehicleModel"} <= set(dir(au))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        au.nope  # noqa: B018


def test_simulate_imports_only_its_layers():
    code = ("from auscultador.cli.simulate import run; import auscultador.simulation, auscultador.trackbuilder, "
            "auscultador.model")
    mods = _modules_after(code)
    for layer in ("auscultador.identification", "auscultador.plotting", "auscultador.report", "auscultador.study",
                  "matplotlib", "dask", "pandas", "bokeh"):
        assert layer not in mods, layer


def test_command_help_lines_match_their_modules():
    """The top level lists each command's help without importing it: the table must say what the module says."""
    from auscultador import cli

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    helps = {c.dest: c.help for c in sub._choices_actions}
    assert helps == cli._COMMANDS


def test_noise_without_sensors_is_refused(tmp_path):
    p = subprocess.run([sys.executable, "-m", "auscultador", "simulate", "--noise", "--out", tmp_path / "r.csv"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "error: --noise" in p.stderr and "--sensors" in p.stderr, p.stderr
    assert not (tmp_path / "r.csv").exists()


def test_printed_times_are_never_negative(capsys):
    """A compilation counted in compile_time but started before the simulator's build (the first run) printed
    ``build -0.08 s``."""
    from auscultador.cli.simulate import _print_summary

    class Run:
        t = np.array([0.0, 1.0])
        stats = {"compile_time": 2.5, "build_time": 2.42, "wall_time": 1.0, "steps": 10,
                 "max_position_residual": 1e-12, "max_velocity_residual": 1e-14}

        def __len__(self):
            return 2

    _print_summary(types.SimpleNamespace(out="run.csv"), "track", Run(), 0.1, 0.2)
    out = capsys.readouterr().out
    assert "-0." not in out and "build 0.10 s" in out, out


def test_summary_csv_has_its_sidecar_and_plots_name_units_and_bands(tmp_path, monkeypatch):
    from auscultador.study import summary

    df = pd.DataFrame({"case": ["a", "b", "c"], "noise.scale": [0.5, 1.0, 2.0], "status": ["done"] * 3,
                       "error": [""] * 3, "wall_s": [1.0, 1.1, 1.2], "alignment_band_rms": [1e-5, 2e-5, 4e-5],
                       "gauge_band_max": [3e-5, 5e-5, 9e-5], "vertical_correlation": [0.99, 0.98, 0.95]})
    summary.write_summary(df, tmp_path, ["noise.scale"])
    meta = json.loads((tmp_path / "summary.csv.json").read_text())
    assert list(meta["columns"]) == list(df.columns)
    assert meta["columns"]["alignment_band_rms"]["unit"] == "m"
    assert meta["columns"]["alignment_band_rms"]["band"] == [0.3, 2.5]
    assert meta["columns"]["gauge_band_max"]["band"] == "unfiltered"
    assert meta["columns"]["noise.scale"]["unit"] == "1" and meta["columns"]["wall_s"]["unit"] == "s"
    labels = {}

    def capture(fig, path, **kw):
        ax = fig.axes[0]
        labels[path.name] = (ax.get_xlabel(), ax.get_ylabel(), ax.lines[0].get_ydata().max())
        return path

    monkeypatch.setattr("auscultador.plotting.save_figure", capture)
    summary.plot_summary(tmp_path, figures=["alignment_band_rms", "gauge_band_max", "vertical_correlation"])
    x, y, top = labels["alignment_band_rms_vs_noise.scale.png"]
    assert x == "noise.scale (1)" and y == "alignment_band_rms (mm, 0.3-2.5 m band)" and top == pytest.approx(0.04)
    assert labels["gauge_band_max_vs_noise.scale.png"][1] == "gauge_band_max (mm, unfiltered)"
    assert labels["vertical_correlation_vs_noise.scale.png"][2] == pytest.approx(0.99)    # not scaled to mm


def test_to_xarray_without_xarray_names_the_fix(monkeypatch):
    import builtins

    from auscultador.io.sidecar import to_xarray

    real = builtins.__import__

    def no_xarray(name, *a, **kw):
        if name == "xarray":
            raise ModuleNotFoundError("No module named 'xarray'", name="xarray")
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_xarray)
    with pytest.raises(ImportError, match="pip install xarray"):
        to_xarray({"s": np.arange(3.0)}, {"s": {"unit": "m", "description": "s"}}, "s")
