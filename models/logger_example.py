"""Regenerate ``models/logger_example.csv``: the shipped logger example, recorded on the shipped default track.

The record is the package's own: a run on the default track (``tracks/default.toml``, G2 starting at rest at
the profile's first s, 0.5 m; its irregularities begin after the 1 m calibration section, at 1.5 m), simulated
by IDAS at 200 Hz for :data:`T_END` s, its nine virtual sensors with the vehicle file's noise (seed :data:`SEED`),
then written as the logger of ``models/logger_map_example.toml`` writes them (its column names, ms, g, deg/s, mm,
deg, the IMU turned 90° about z and stamped 5 ms early, ``;``). Run it again whenever the default track, the
vehicle or the sensors change::

    python models/logger_example.py            # rewrites models/logger_example.csv
    python models/logger_example.py --check    # exit 1 if the shipped file is not what it would write

and identify it with::

    auscultador identify --measurements models/logger_example.csv --map models/logger_map_example.toml \\
        --track "$(python -c 'import auscultador.trackbuilder as t; print(t.default_track_dir())')"
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
EXAMPLE = HERE / "logger_example.csv"
MAP = HERE / "logger_map_example.toml"
#: Length of the record, s (≈ 3.3 m of track: the calibration metre and ≈ 2 m of irregularities).
T_END = 3.0
#: Sample step, s (the logger's 200 Hz).
DT = 0.005
#: Seed of the sensor noise.
SEED = 22


def logger_columns_of_default_track() -> dict[str, np.ndarray]:
    """The example's columns, as the logger of the example map writes them."""
    import auscultador as au
    from auscultador.sensors import add_sensor_columns
    from auscultador.sensors.logmap import LoggerMap, logger_columns
    from auscultador.sensors.virtual import SENSORS
    from auscultador.trackbuilder import default_track_dir

    vehicle = au.load_vehicle()
    model = au.VehicleModel(vehicle, au.load_track(default_track_dir(), vehicle=vehicle))
    result = au.simulate(model, t_end=T_END, dt=DT)
    add_sensor_columns(model, result, noise=True, seed=SEED)
    return logger_columns(result.t, {c: result.extra[c] for c in SENSORS}, LoggerMap.load(MAP))


def main(argv: list[str] | None = None) -> int:
    from auscultador.io.columnfiles import write_csv
    from auscultador.sensors.logmap import LoggerMap
    from auscultador.simulation.results import read_csv_columns

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the shipped file instead of writing it")
    ap.add_argument("--out", type=Path, default=EXAMPLE, help="where to write (default: the shipped example)")
    args = ap.parse_args(argv)
    cols = logger_columns_of_default_track()
    if args.check:
        shipped = read_csv_columns(EXAMPLE)
        same = list(shipped) == list(cols) and all(
            len(shipped[k]) == len(v) and np.allclose(shipped[k], v, rtol=1e-9, atol=1e-9) for k, v in cols.items())
        print(f"{EXAMPLE}: {'up to date' if same else 'NOT what the default track gives now: regenerate it'}")
        return 0 if same else 1
    write_csv(args.out, cols, delimiter=LoggerMap.load(MAP).delimiter)
    print(f"wrote {args.out}: {len(next(iter(cols.values())))} rows, {T_END:g} s on the default track")
    return 0


if __name__ == "__main__":
    sys.exit(main())
