"""Benchmark of the command line's start (issue 22, item 4): whole-process wall times, as a user waits for them.

Usage::

    python benchmarks/startup.py [--repeat N] [--t-end T] [--package-root DIR]

Prints, each the median of ``--repeat`` fresh processes (default 5):

1. ``auscultador --version``, ``auscultador --help``, ``python -c "import auscultador"`` (target ≤ 0.3 s);
2. which heavy libraries each of those imports (none of numpy, scipy, CasADi, matplotlib, pandas, dask, bokeh);
3. a warm ``auscultador simulate --t-end T`` (default 50 s, the default track; the compiled library and the built
   track cached by a first run) as a whole process, against its own work measured inside one process: the
   modules the command imports (those a first process had imported after the command, imported first, timed:
   numpy, CasADi, the model and simulation layers; no scipy since the track's spline arrays are read from their
   memo, :mod:`auscultador.track.memo`) and the command itself (``cli.main``). The difference is what starting
   the process costs beyond the work (target ≤ 0.3 s).

``--package-root DIR`` runs another checkout's package (e.g. ``/path/to/main``) for a before/after comparison.
The machine's load moves every figure: compare runs made together.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HEAVY = ("numpy", "scipy", "casadi", "matplotlib", "pandas", "dask", "bokeh", "h5py", "pyarrow")

# One process: the modules the command imports (as a first process found them), then the command itself, each timed.
_INSIDE = """
import importlib, json, sys, time
names = open(sys.argv[1]).read().split()
t0 = time.perf_counter()
for name in names:
    try:
        importlib.import_module(name)
    except Exception:
        pass
t1 = time.perf_counter()
from auscultador.cli import main
code = main(sys.argv[2:])
t2 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "work": t2 - t1, "code": code}), file=sys.stderr)
"""

# One process: the command, then every module it imported, in their order (what _INSIDE imports first).
_MODULES = """
import sys
from auscultador.cli import main
code = main(sys.argv[1:])
print("modules: " + " ".join(m for m in sys.modules if m != "__main__"), file=sys.stderr)
"""


def _env(root: Path | None) -> dict:
    env = dict(os.environ)
    if root is not None:
        env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _time(cmd: list[str], env: dict, cwd: Path) -> float:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return dt


def _heavy_imports(code: str, env: dict, cwd: Path) -> list[str]:
    probe = (f"import sys\n{code}\nprint('heavy:' + ','.join(m for m in {HEAVY!r} if m in sys.modules), "
             "file=sys.stderr)")
    p = subprocess.run([sys.executable, "-c", probe], env=env, cwd=cwd, capture_output=True, text=True)
    line = next((x for x in p.stderr.splitlines() if x.startswith("heavy:")), "heavy:?")
    return [m for m in line[6:].split(",") if m]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--t-end", type=float, default=50.0)
    ap.add_argument("--package-root", type=Path, default=None)
    a = ap.parse_args()
    env = _env(a.package_root)
    cli = [sys.executable, "-m", "auscultador"]
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        print(f"python {sys.version.split()[0]}, package from {a.package_root or 'the installed auscultador'}, "
              f"median of {a.repeat} processes; load average {os.getloadavg()[0]:.2f}")
        bare = statistics.median(_time([sys.executable, "-c", "pass"], env, cwd) for _ in range(a.repeat))
        print(f"{'bare python':<34} {bare:6.3f} s")
        for label, cmd, probe in (
                ("auscultador --version", [*cli, "--version"], "from auscultador.cli import main; main(['--version'])"),
                ("auscultador --help", [*cli, "--help"], "from auscultador.cli import main; main(['--help'])"),
                ("python -c 'import auscultador'", [sys.executable, "-c", "import auscultador"], "import auscultador")):
            t = statistics.median(_time(cmd, env, cwd) for _ in range(a.repeat))
            heavy = _heavy_imports(probe, env, cwd)
            print(f"{label:<34} {t:6.3f} s   heavy imports: {', '.join(heavy) or 'none'}")
        run = ["simulate", "--t-end", f"{a.t_end:g}", "--out", str(cwd / "run.csv"), "--force", "--quiet"]
        _time([*cli, *run], env, cwd)                                  # warm the caches (compile, build the track)
        p = subprocess.run([sys.executable, "-c", _MODULES, *run], env=env, cwd=cwd, capture_output=True, text=True)
        names = next(x for x in p.stderr.splitlines() if x.startswith("modules: "))[9:].split()
        (cwd / "modules.txt").write_text("\n".join(names))
        heavy = sorted({m.split(".")[0] for m in names} & set(HEAVY))
        whole = statistics.median(_time([*cli, *run], env, cwd) for _ in range(a.repeat))
        inside = []
        for _ in range(a.repeat):
            p = subprocess.run([sys.executable, "-c", _INSIDE, str(cwd / "modules.txt"), *run], env=env, cwd=cwd,
                               capture_output=True, text=True)
            inside.append(json.loads(p.stderr.strip().splitlines()[-1]))
        imports = statistics.median(r["imports"] for r in inside)
        work = statistics.median(r["work"] for r in inside)
        print(f"simulate --t-end {a.t_end:g} (warm), whole process  {whole:6.3f} s   heavy imports: {', '.join(heavy)}")
        print(f"  inside one process: imports it needs {imports:.3f} s, the command {work:.3f} s")
        print(f"  whole process minus the command: {whole - work:.3f} s; minus the command and its imports: "
              f"{whole - work - imports:.3f} s (target <= 0.3 s)")


if __name__ == "__main__":
    main()
