"""Benchmark cases for the identification: twin experiments built like real runs (issue 9, item 7).

A case is a folder holding

- ``track/``: the full track (``trackInput.txt``, ``trackIrr.txt`` with the isolated defects added,
  ``velProfile.txt``, ``definition.toml``, ``README.txt``): the truth;
- ``design/``: only ``trackInput.txt``, what ``identify`` is given;
- ``measurements.csv``: ``t`` and the nine sensor columns, as ``auscultador simulate --sensors --noise`` writes
  them (the library's sensor functions, the vehicle file's noise), then a constant bias added to each IMU channel
  and to the inclinometer.

What a case has (:class:`CaseSpec`): a track of ``length`` ≥ 40 m at 1:10 with an S-bend (straight start,
clothoid, R = 15 m left arc, reversing clothoid, R = 12 m right arc, clothoid, straight); ERRI B176 irregularities
over 0.1–20 m (scaled 1:10, the track builder's synthesis); a run from rest at the mark ``start`` (G2's arc length
at t = 0) to ``speed`` and held; the first metre ahead of the mark is a calibration section where the
irregularities are zero (they blend in over the next 0.5 m); the data come from a vehicle whose masses, inertias,
spring and friction differ from the nominal one (given to identify) by up to ``mismatch`` (±5 %); an isolated
1 mm vertical dip and a 0.8 mm lateral kink.

Usage::

    from benchmarks.cases import CaseSpec, build_case, hard_cases
    case = build_case(CaseSpec(speed=1.2, seed=3), "/tmp/case")
    est = au.identify(case.measurements_csv, case.track_dir, case.start, vehicle=case.nominal_vehicle)
    err = est.irregularities - case.truth.at(est.s)
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np

#: Irregularity channels, trackIrr.txt's columns 2..5.
CHANNELS = ("alignment", "cross_level", "gauge", "vertical")
#: Bias magnitudes (a few σ of the vehicle file's default noise): accelerometers, gyros, inclinometer.
DEFAULT_BIASES = {"imu_ax": 0.03, "imu_ay": 0.03, "imu_az": 0.03, "imu_wx": 0.004, "imu_wy": 0.004,
                  "imu_wz": 0.004, "inclinometer": 3e-4}
#: Length of the calibration section ahead of the start mark (irregularities zero), m.
CALIBRATION_LENGTH = 1.0
#: Length over which the irregularities then grow to full size, m.
BLEND_LENGTH = 0.5
#: The S-bend's fixed part: (type, length, radius, turn) of the plan after the straight start.
_S_BEND = (("clothoid", 3.0, None, None), ("arc", 8.0, 15.0, "left"), ("clothoid", 4.0, None, None),
           ("arc", 8.0, 12.0, "right"), ("clothoid", 3.0, None, None))
_STRAIGHT_START = 3.0


@dataclass(frozen=True)
class Defect:
    """An isolated defect added to one irregularity channel.

    ``shape`` ``"dip"``: ``depth·(1 − cos)/2`` over ``length`` (negative ``depth`` = down); ``"kink"``: a tent
    of height ``depth`` and base ``length`` (an angle in the rail), its apex rounded over 5 cm.
    """

    channel: str
    position: float         # m, arc length of the centre
    depth: float            # m
    length: float           # m
    shape: str = "dip"

    def profile(self, s: np.ndarray) -> np.ndarray:
        """The defect on the grid ``s`` (uniform), m."""
        x = (np.asarray(s, dtype=float) - self.position) / (0.5 * self.length)
        if self.shape == "dip":
            return np.where(np.abs(x) < 1.0, self.depth * 0.5 * (1.0 + np.cos(np.pi * x)), 0.0)
        tent = self.depth * np.clip(1.0 - np.abs(x), 0.0, None)
        ds = float(s[1] - s[0])
        m = max(int(round(0.05 / ds)), 1)
        w = np.hanning(2 * m + 1)
        return np.convolve(tent, w / w.sum(), mode="same")


@dataclass(frozen=True)
class CaseSpec:
    """What a benchmark case has (see the module docstring).

    Parameters
    ----------
    speed
        Cruise speed, m/s.
    seed
        Seed of the irregularities' phases, the sensor noise, the biases' signs and the mismatch.
    length
        Track length, m (≥ 40).
    mismatch
        Largest relative difference of masses, inertias, spring and friction between the data's vehicle and
        the nominal one (0: same vehicle). Each factor is ``1 ± U(0.4, 1)·mismatch``, signs random.
    biases
        Multiplies :data:`DEFAULT_BIASES` (0: no biases); each bias gets a random sign and ``U(0.5, 1)`` of it.
    noise
        Add the vehicle file's sensor noise.
    defects
        Add the 1 mm vertical dip (on the last straight) and the 0.8 mm lateral kink (in the left arc).
    level, amplitude_factor, wavelength_min, wavelength_max
        ERRI B176 level, amplitude factor (2, as tracks/default.toml: vertical ≈ 1 mm RMS, 2–3 mm peaks) and
        synthesized band (m, on the 1:10 track).
    spectrum, fra_class
        The truth's spectrum: ``"erri_b176"`` (at ``level``; the estimator's prior class has the same formula)
        or ``"fra"`` (of class ``fra_class``: a shape the prior does not assume).
    start
        G2's arc length at t = 0 (at rest), m.
    ramp_time
        Time of the smooth start from rest to ``speed``, s.
    label
        Name of the case (default from the parameters).
    bend_spacing
        0: one S-bend after the first straight, straight to the end (the design places the run only there);
        > 0: the S-bend repeated every ``bend_spacing`` metres, as far as the track goes (a design with curves
        all along, as most lines have).
    """

    speed: float = 1.2
    seed: int = 1
    length: float = 40.0
    mismatch: float = 0.05
    biases: float = 1.0
    noise: bool = True
    defects: bool = True
    level: str = "high"
    amplitude_factor: float = 2.0
    wavelength_min: float = 0.1
    wavelength_max: float = 20.0
    start: float = 0.5
    ramp_time: float = 2.0
    label: str = ""
    bend_spacing: float = 0.0
    spectrum: str = "erri_b176"
    fra_class: int = 4

    @property
    def name(self) -> str:
        """The label, or one made of the parameters."""
        if self.label:
            return self.label
        tags = [f"v{self.speed:g}", f"seed{self.seed}"]
        tags += ["mis" if self.mismatch else "same", "bias" if self.biases else "nobias"]
        tags += ["defects"] if self.defects else []
        tags += [] if self.noise else ["clean"]
        return "_".join(tags)

    def mismatch_factors(self) -> dict[str, float]:
        """The data vehicle's factors on the nominal one (masses, inertias, spring, friction)."""
        rng = np.random.default_rng([int(self.seed), 101])
        out = {}
        for k in ("mass", "inertia", "spring", "friction"):
            mag = rng.uniform(0.4, 1.0) * self.mismatch
            out[k] = float(1.0 + (mag if rng.random() < 0.5 else -mag))
        return out

    def bias_values(self) -> dict[str, float]:
        """The constant bias added to each channel (SI units; 0 for the LVDT and encoder)."""
        rng = np.random.default_rng([int(self.seed), 102])
        out = {}
        for k, b in DEFAULT_BIASES.items():
            mag = rng.uniform(0.5, 1.0) * b * self.biases
            out[k] = float(mag if rng.random() < 0.5 else -mag)
        return out

    def defect_list(self) -> tuple[Defect, ...]:
        """The isolated defects: a vertical dip on the last straight, a lateral kink in the left arc."""
        if not self.defects:
            return ()
        arc_mid = _STRAIGHT_START + _S_BEND[0][1] + 0.5 * _S_BEND[1][1]
        return (Defect("vertical", self.length - 6.0, -1e-3, 0.4, "dip"),
                Defect("alignment", arc_mid, 0.8e-3, 1.0, "kink"))

    def plan(self) -> list[tuple[str, str, float, float | None, str | None]]:
        """The plan's elements as (name, kind, length, radius, turn)."""
        fixed = sum(e[1] for e in _S_BEND)
        names = ("clothoid_1", "arc_left", "clothoid_reverse", "arc_right", "clothoid_2")
        out = [("straight_start", "straight", _STRAIGHT_START, None, None)]
        at, k = _STRAIGHT_START, 0
        while True:
            out += [(f"{n}_{k}" if k else n, kind, length, radius, turn)
                    for n, (kind, length, radius, turn) in zip(names, _S_BEND, strict=True)]
            at += fixed
            k += 1
            gap = self.bend_spacing - fixed
            if self.bend_spacing <= 0 or at + gap + fixed > self.length - 1.0:
                break
            out.append((f"straight_{k}", "straight", gap, None, None))
            at += gap
        out.append(("straight_end", "straight", self.length - at, None, None))
        return out

    def segments(self) -> list[tuple[str, float, float]]:
        """The plan's elements as (name, s0, s1)."""
        plan = self.plan()
        edges = np.cumsum([0.0] + [e[2] for e in plan])
        return [(e[0], float(edges[i]), float(edges[i + 1])) for i, e in enumerate(plan)]


def track_toml(spec: CaseSpec) -> str:
    """The track definition (TOML) of a case."""
    if spec.length < 40.0:
        raise ValueError(f"a benchmark track must be at least 40 m long, got {spec.length}")
    if 0.0 < spec.bend_spacing < sum(e[1] for e in _S_BEND):
        raise ValueError(f"bend_spacing {spec.bend_spacing} m is shorter than the S-bend")
    ramp_dist = 0.5 * spec.speed * spec.ramp_time
    hold = (spec.length - 1.0 - spec.start - ramp_dist) / spec.speed
    lines = [f"# benchmarks/cases.py: case {spec.name}", f'name = "{spec.name}"',
             f'description = "identification benchmark case {spec.name}"', "ds = 0.01", "min_radius = 10.0", ""]
    for _name, kind, length, radius, turn in spec.plan():
        lines += ["[[plan]]", f'type = "{kind}"', f"length = {length:.9g}"]
        if radius is not None:
            lines += [f"radius = {radius}", f'turn = "{turn}"']
        lines.append("")
    lines += [
              "[irregularities]", 'type = "psd"', f'spectrum = "{spec.spectrum}"',
              (f'level = "{spec.level}"' if spec.spectrum == "erri_b176" else f"class = {int(spec.fra_class)}"),
              "scale = 10.0", f"amplitude_factor = {spec.amplitude_factor:g}",
              f"wavelength_min = {spec.wavelength_min:g}", f"wavelength_max = {spec.wavelength_max:g}",
              f"seed = {int(spec.seed)}", f"blend_start = {spec.start + CALIBRATION_LENGTH:.9g}",
              f"blend_length = {BLEND_LENGTH}", "",
              "[velocity]", f"start = {spec.start:g}", "dt = 0.01", "",
              "[[velocity.phases]]", 'type = "ramp"', f"to = {spec.speed:g}", f"duration = {spec.ramp_time:g}", "",
              "[[velocity.phases]]", 'type = "hold"', f"duration = {hold:.9g}", ""]
    return "\n".join(lines)


@dataclass
class Truth:
    """What the estimate is compared with, and how the case was made."""

    spec: CaseSpec
    track_dir: Path                       # the full track (with trackIrr.txt)
    true_vehicle: object                  # VehicleParameters that made the data
    mismatch: dict
    biases: dict
    defects: tuple
    build_time: float = 0.0
    simulate_time: float = 0.0
    rows: int = 0
    extra: dict = field(default_factory=dict)

    @cached_property
    def track(self):
        """The true track as the model saw it (its splines), without the start blend."""
        from auscultador import load_track

        return load_track(self.track_dir, blend=False)

    def at(self, s: np.ndarray) -> np.ndarray:
        """The true irregularities ``(n, 4)`` (alignment, cross level, gauge, vertical) at arc lengths ``s``, m."""
        return self.track.irregularities_at(np.asarray(s, dtype=float))

    def describe(self) -> dict:
        """A JSON-able summary."""
        return {"spec": asdict(self.spec), "name": self.spec.name, "mismatch": self.mismatch, "biases": self.biases,
                "defects": [asdict(d) for d in self.defects], "build_time": self.build_time,
                "simulate_time": self.simulate_time, "rows": self.rows, **self.extra}


class Case(NamedTuple):
    """A built case: what ``identify`` gets (design folder, measurements, start, nominal vehicle) and the truth."""

    track_dir: Path            # design folder: trackInput.txt only
    measurements_csv: Path
    start: float
    nominal_vehicle: object
    truth: Truth


def build_track_files(spec: CaseSpec, folder: str | Path) -> Path:
    """Write the case's track definition and build it into ``folder/track``, defects added; returns that folder."""
    from auscultador.io.track_files import TRACK_IRR, atomic_write_text, read_track_irr, write_table
    from auscultador.trackbuilder import build_track

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    toml = folder / "track.toml"
    atomic_write_text(toml, track_toml(spec))
    track_dir = build_track(toml, folder / "track")
    defects = spec.defect_list()
    if defects:
        irr = read_track_irr(track_dir / TRACK_IRR)
        for d in defects:
            irr[:, 1 + CHANNELS.index(d.channel)] += d.profile(irr[:, 0])
        write_table(track_dir / TRACK_IRR, irr)
        note = track_dir / "README.txt"
        old = note.read_text() if note.exists() else ""
        atomic_write_text(note, old + "trackIrr.txt has isolated defects added by benchmarks/cases.py: "
                          + "; ".join(f"{d.shape} of {d.depth * 1e3:g} mm on {d.channel} at s = {d.position:g} m "
                                      f"over {d.length:g} m" for d in defects) + "\n")
    return track_dir


def build_case(spec: CaseSpec, folder: str | Path, nominal=None, options=None) -> Case:
    """Build a case folder: track, run, sensor columns with noise and biases.

    Parameters
    ----------
    spec
        The case.
    folder
        Folder to write (created).
    nominal
        Nominal vehicle (default: the thesis's); the data's vehicle is it scaled by ``spec.mismatch_factors()``.
    options
        :class:`auscultador.SolverOptions` of the run (default: the simulator's, as ``auscultador simulate``).

    Returns
    -------
    Case
        ``(track_dir, measurements_csv, start, nominal_vehicle, truth)``; ``track_dir`` is the design folder.
    """
    import shutil

    import auscultador as au
    from auscultador.io.track_files import TRACK_INPUT
    from auscultador.sensors import add_sensor_columns, write_measurements
    from auscultador.vehicle.parameters import load_vehicle

    folder = Path(folder)
    t0 = time.perf_counter()
    track_dir = build_track_files(spec, folder)
    defects = spec.defect_list()
    build_time = time.perf_counter() - t0

    nominal = nominal or load_vehicle()
    factors = spec.mismatch_factors() if spec.mismatch else {}
    true_vehicle = nominal.scaled(**factors) if factors else nominal
    t0 = time.perf_counter()
    model = au.VehicleModel(true_vehicle, au.load_track(track_dir))
    result = au.simulate(model, options=options)
    simulate_time = time.perf_counter() - t0
    add_sensor_columns(model, result, noise=spec.noise, seed=spec.seed)
    biases = spec.bias_values() if spec.biases else {}
    for name, b in biases.items():
        result.extra[name] = result.extra[name] + b
    meas = folder / "measurements.csv"
    write_measurements(result, meas)
    design = folder / "design"
    design.mkdir(exist_ok=True)
    shutil.copy2(track_dir / TRACK_INPUT, design / TRACK_INPUT)
    truth = Truth(spec, track_dir, true_vehicle, factors, biases, defects, build_time, simulate_time, len(result),
                  {"t_end": float(result.t[-1]), "s_end": float(result.s[-1, 5] - result.s[0, 5] + spec.start)})
    return Case(design, meas, spec.start, nominal, truth)


def hard_cases(quick: bool = False) -> list[CaseSpec]:
    """The benchmark's cases: every speed with mismatch, biases and defects; plus easier references.

    ``quick``: the 0.7 and 1.8 m/s hard cases only.
    """
    hard = [CaseSpec(speed=v, seed=i + 1) for i, v in enumerate((0.7, 1.2, 1.8))]
    if quick:
        return [hard[0], hard[2]]
    return hard + [CaseSpec(speed=0.7, seed=4, biases=0.0), CaseSpec(speed=1.8, seed=5, biases=0.0, defects=False),
                   CaseSpec(speed=1.2, seed=6, mismatch=0.0, biases=0.0, noise=False, defects=False)]
