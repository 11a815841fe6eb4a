"""``identify.py --world``: the identification against sensors that are not the estimator's (issue 19, item 6).

Each run (:data:`RUNS`) is one true vehicle (the nominal one off by ±5 %) on one true track (benchmarks/cases.py's
S-bend, ERRI B176 high × 2 or, for the runs marked ``fra``, the FRA class 4 spectrum that the estimator's prior
does not assume, the 1 mm dip and 0.8 mm kink), simulated ONCE at the sensors' internal rate (400 Hz);
every world (:data:`WORLDS`, :class:`benchmarks.sensor_world.WorldSpec` presets: the estimator's own assumption,
each imperfection alone, all together, all but dropouts) re-measures that same motion, so the differences between
worlds are the sensors' alone. ``identify`` gets the NOMINAL vehicle, ``t`` and the nine channels at 100 Hz, the
design ``trackInput.txt`` and a ``--start`` that is off by the world's start-mark error.

Per world and run it prints: per irregularity and band (0.3–2.5 m, 2.5–7 m; gauge and cross level also
unfiltered) the error RMS and max, the Wiener bound computed with that world's TRUE noise spectrum (coloured
parts, vibration, drift, spikes, quantization, the anti-alias filter and aliasing; lags and the filter in the
signal's gain: :func:`coloured_wiener_bound`) and with the vehicle file's white noise, achieved / bound, RMS error
/ RMS σ and the fraction within ±2σ (unfiltered with ``sigma``; per band where the result has band σ columns),
the estimated sensor parameters against the world's truth ("not estimated" where the result has none), the
residual fit per channel and the fit warnings; then pooled over runs, per world, RMS error / RMS σ and ±2σ per
irregularity and band, and PASS/MISS against issue 19's targets.
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.cases import CaseSpec, build_track_files
from benchmarks.sensor_world import IMU, World, WorldSpec, ideal_channels

IRREGULARITIES = ("alignment", "cross_level", "gauge", "vertical")
BANDS = ((0.3, 2.5), (2.5, 7.0))
TRIM = (0.5, 0.3)
PRIOR = "erri_b176_high"
#: The FRA class of the runs whose truth is not the prior's spectrum (``Run.fra``).
FRA_CLASS = 4
LOGGER_DT = 0.01
INTERNAL_DT = 0.0025
#: The sensor parameters the estimator reports (issue 19), in the world's truth under the same names.
PARAMETER_NAMES = ("encoder_scale", "encoder_offset", *(f"scale_{c}" for c in IMU), "misalignment_x",
                   "misalignment_y", "misalignment_z", "lvdt_offset", "inclinometer_lag", "imu_lag")
#: Worlds: the estimator's assumption, each imperfection alone, together, together without dropouts.
WORLDS = ("as_assumed", "misalignment_scale", "bias_drift", "coloured", "vibration", "lag", "spikes", "dropouts",
          "quantization", "antialias", "lvdt_offset", "encoder", "all", "all_but_dropouts")
QUICK_WORLDS = ("as_assumed", "coloured", "lag", "encoder", "all", "all_but_dropouts")
#: Issue 19's targets (benchmark figures).
TARGETS = {"bound_ratio": 1.2, "max_over_rms": 5.0, "gauge_cross_rms": 0.008e-3,
           "encoder": {"band1_rms": 0.035e-3, "band1_max": 0.15e-3, "band2_rms": 0.15e-3, "scale": 2e-4},
           "sigma_ratio": (0.8, 1.25), "within_2sigma": (0.90, 0.995), "time_per_metre_0.7": 0.5,
           "as_assumed": {"band1_rms": 0.05e-3, "band1_max": 0.2e-3, "band2_rms": 0.25e-3,
                          "gauge_cross_rms": 0.01e-3}}


@dataclass(frozen=True)
class Run:
    """A true run: the case's track and vehicle, its speed and length; ``bends`` > 0: an S-bend every that many
    metres (:attr:`benchmarks.cases.CaseSpec.bend_spacing`), else one at the start and straight to the end;
    ``mismatch``: the data vehicle's largest relative difference from the file's (0: the vehicle is its file, the
    most issue 19's item 7 could give); ``fra``: the truth's irregularities from the FRA spectrum (FRA_CLASS), a
    shape the estimator's prior (ERRI B176) does not assume, and the bound computed with it."""

    speed: float
    length: float
    seed: int
    bends: float = 0.0
    mismatch: float = 0.05
    fra: bool = False

    @property
    def name(self) -> str:
        tail = f"_bends{self.bends:g}" if self.bends > 0 else ""
        if self.mismatch != 0.05:
            tail += f"_mis{self.mismatch:g}"
        if self.fra:
            tail += "_fra"
        return f"v{self.speed:g}_{self.length:g}m_seed{self.seed}{tail}"

    @property
    def truth_class(self) -> str:
        """The track class of the truth's spectrum (what the bound is computed with)."""
        return f"fra_{FRA_CLASS}" if self.fra else PRIOR

    def case(self) -> CaseSpec:
        return CaseSpec(speed=self.speed, seed=self.seed, length=self.length, biases=0.0, label=self.name,
                        bend_spacing=self.bends, mismatch=self.mismatch,
                        spectrum="fra" if self.fra else "erri_b176", fra_class=FRA_CLASS)


def parse_run(item: str) -> Run:
    """``SPEED:LENGTH:SEED[:BENDS][:mMISMATCH][:fra]`` as a :class:`Run`."""
    v, length, seed, *rest = item.split(":")
    mis = [float(x[1:]) for x in rest if x.startswith("m")]
    bends = [float(x) for x in rest if not x.startswith("m") and x != "fra"]
    return Run(float(v), float(length), int(seed), bends[0] if bends else 0.0, mis[0] if mis else 0.05,
               "fra" in rest)


def parse_runs(items: str) -> list[Run]:
    """Comma-separated :func:`parse_run` items, where a SEED may be a range ``A-B`` (both included): one run per
    seed, the same speed, length and design with other irregularities, noise and imperfections. Six runs cannot
    tell an honest σ from one 1.5 × short where the position dominates the error (their pooled RMS error / RMS σ
    is then about the RMS of six z-scores, ±0.3); sixteen tracks make it ±0.18."""
    runs = []
    for item in (x.strip() for x in items.split(",") if x.strip()):
        v, length, seed, *rest = item.split(":")
        lo, sep, hi = seed.partition("-")
        seeds = range(int(lo), int(hi) + 1) if sep else [int(seed)]
        runs.extend(parse_run(":".join([v, length, str(k), *rest])) for k in seeds)
    return runs


def scale_calibration(records: list[dict]) -> dict:
    """Per world: the encoder scale's z-scores (the "auto" test's reading against the world's truth, over its
    σ), their RMS and mean over the runs. Where nothing else places the features, σ's honesty in every band is
    this one's."""
    out: dict = {}
    for rec in records:
        test = rec.get("encoder_test") or {}
        truth = (rec.get("parameters") or {}).get("encoder_scale", {}).get("true")
        if truth is None or not test.get("scale_sigma"):
            continue
        out.setdefault(rec["world"], []).append((float(test["scale"]) - float(truth)) / float(test["scale_sigma"]))
    return {w: {"n": len(z), "rms": float(np.sqrt(np.mean(np.square(z)))), "mean": float(np.mean(z)),
                "z": [float(x) for x in z]} for w, z in out.items()}


# the last two were not tuned on: their worn wheels (0.4 % and 0.37 %) read at 2.6 and 3.0 σ, where a z-test alone
# takes them for true (the encoder's odds, twentieth session)
# and the last three draw their truth from the FRA spectrum, not the prior's own ERRI B176 (twenty-first session:
# a held true encoder's σ 5–50 × the error there, gauge 1.5–2.3 × its bound, a 0.36 % wear read 3.4 σ short)
RUNS = (Run(0.7, 40.0, 1), Run(1.2, 80.0, 2), Run(1.8, 120.0, 3), Run(0.7, 200.0, 4, 50.0), Run(1.5, 90.0, 31),
        Run(1.0, 70.0, 35), Run(0.7, 40.0, 1, fra=True), Run(1.2, 80.0, 2, fra=True), Run(1.5, 90.0, 31, fra=True))
QUICK_RUNS = (Run(1.2, 40.0, 2),)


def label(band) -> str:
    return f"{band[0]:g}-{band[1]:g}"


# ---- the bound with the world's noise ----------------------------------------------------------------------
def coloured_wiener_bound(vehicle, speed: float, world: World, *, duration: float, amplitude_factor: float = 2.0,
                          prior: str = PRIOR, bands=BANDS, points: int = 200) -> dict:
    """The Wiener bound of :func:`auscultador.observability.wiener_bound`, with the world's noise spectrum.

    The package's bound takes white noise of the vehicle file's σ; here each channel j has the world's own
    one-sided noise PSD N_j(f) (:meth:`World.noise_psd`, per Hz, turned per rad/m by V/(2π); spikes left out:
    outliers a robust estimator removes, not Gaussian noise) and its gains H_j
    go through the world's deterministic response G_j(f) (lag, anti-alias filter: :meth:`World.transfer`):
    P(Ω) = (S⁻¹ + Σ_j |G_j|² H_jᴴ H_j / N_j)⁻¹, integrated over each band. Returns ``{name: {band: RMS m}}``.
    """
    from scipy.integrate import trapezoid

    from auscultador.observability import frequency_response
    from auscultador.observability.bound import prior_psd
    from auscultador.observability.linearization import SENSOR_CHANNELS

    psds = [prior_psd(prior, n, amplitude_factor=amplitude_factor) for n in IRREGULARITIES]
    out = {n: {} for n in IRREGULARITIES}
    for band in bands:
        wl = np.geomspace(band[0], band[1], points)
        omega = 2 * np.pi / wl
        f = speed / wl
        H = np.transpose(frequency_response(vehicle, speed, wl)["gains"], (0, 2, 1))     # (n, 8, 4)
        G = np.stack([world.transfer(c, f, LOGGER_DT, INTERNAL_DT) for c in SENSOR_CHANNELS], axis=1)
        N = np.stack([world.noise_psd(c, f, LOGGER_DT, INTERNAL_DT, duration=duration, spikes=False)
                      * speed / (2 * np.pi)
                      for c in SENSOR_CHANNELS], axis=1)                                  # (n, 8)
        Hg = H * G[:, :, None]
        S = np.stack([p(omega) for p in psds], axis=1)
        info = np.einsum("nji,nj,njk->nik", Hg.conj(), 1.0 / N, Hg)
        info[:, range(4), range(4)] += 1.0 / S
        P = np.real(np.diagonal(np.linalg.inv(info), axis1=1, axis2=2))
        order = np.argsort(omega)
        var = trapezoid(P[order], omega[order], axis=0)
        for r, n in enumerate(IRREGULARITIES):
            out[n][label(band)] = float(np.sqrt(max(var[r], 0.0)))
    return out


# ---- metrics -----------------------------------------------------------------------------------------------
def _band_sigma(est, name: str, band) -> np.ndarray | None:
    """The band-passed σ column of ``name`` (``<name>_<lo>_<hi>m``) if the result has it, else None."""
    key = f"{name}_{band[0]:g}_{band[1]:g}m"
    for attr in ("sigma_bands", "band_sigma"):
        d = getattr(est, attr, None)
        if isinstance(d, dict) and key in d:
            return np.asarray(d[key], dtype=float)
    try:
        cols = est.columns()
    except Exception:  # noqa: BLE001 - an older result: no band columns
        cols = {}
    for k in (key, f"sigma_{key}"):
        if k in cols:
            return np.asarray(cols[k], dtype=float)
    sigma = getattr(est, "sigma", None)
    if sigma is not None and np.ndim(sigma) == 2 and np.shape(sigma)[1] >= 12:
        # the sigma table's order: the four unfiltered, then alignment_0.3_2.5m, alignment_2.5_7m, ...
        i = 4 + 2 * IRREGULARITIES.index(name) + [label(b) for b in BANDS].index(label(band))
        return np.asarray(sigma)[:, i]
    return None


def evaluate(est, truth: np.ndarray) -> dict:
    """Errors per irregularity and band (and unfiltered), with the σ figures where the result has σ.

    ``err2``/``sig2``/``inside``/``count`` are sums (for pooling over runs)."""
    from auscultador.identification import band_pass

    s = est.s
    keep = (s >= s[0] + TRIM[0]) & (s <= s[-1] - TRIM[1])
    ss = s[keep]
    sigma = getattr(est, "sigma", None)
    out = {}
    for i, n in enumerate(IRREGULARITIES):
        out[n] = {}
        for band in (None,) + BANDS:
            if band is None:
                e, t = est.irregularities[keep, i], truth[keep, i]
                sg = None if sigma is None else np.asarray(sigma)[keep, i]
                key = "all"
            else:
                e, t = band_pass(ss, est.irregularities[keep, i], band), band_pass(ss, truth[keep, i], band)
                sb = _band_sigma(est, n, band)
                sg = None if sb is None else sb[keep]
                key = label(band)
            err = e - t
            r = {"rms": float(np.sqrt(np.mean(err**2))), "max": float(np.abs(err).max()),
                 "truth_rms": float(np.sqrt(np.mean(t**2))), "count": int(err.size), "err2": float(np.sum(err**2))}
            if sg is not None:
                r.update(sig2=float(np.sum(sg**2)), inside=int(np.sum(np.abs(err) <= 2 * sg)),
                         sigma_ratio=float(np.sqrt(np.mean(err**2) / max(np.mean(sg**2), 1e-300))),
                         within_2sigma=float(np.mean(np.abs(err) <= 2 * sg)))
            out[n][key] = r
    return out


def registration(est, truth_track) -> dict:
    """How much of the error is where the features are: the estimate compared with the truth at
    s + a + b (s − s₀), (a, b) fitted by least squares over the four irregularities in the 0.3–2.5 m band
    (Gauss–Newton on the truth's slopes). A constant a is a start error, b a scale error; what is left is the
    error of the irregularities themselves. A diagnostic only: a field run knows neither."""
    from auscultador.identification import band_pass

    s = np.asarray(est.s, dtype=float)
    keep = (s >= s[0] + TRIM[0]) & (s <= s[-1] - TRIM[1])
    ss, x = s[keep], np.asarray(est.irregularities)[keep]
    p = np.zeros(2)
    h = 1e-4
    for _ in range(6):
        at = ss + p[0] + p[1] * (ss - ss[0])
        T = truth_track.irregularities_at(at)
        dT = (truth_track.irregularities_at(at + h) - truth_track.irregularities_at(at - h)) / (2 * h)
        # in the 0.3-2.5 m band: the long waves' own errors (0.5-1 mm unfiltered) would set the shift
        J = np.concatenate([band_pass(ss, dT, BANDS[0]).ravel()[:, None],
                            band_pass(ss, dT * (ss - ss[0])[:, None], BANDS[0]).ravel()[:, None]], axis=1)
        dp = np.linalg.lstsq(J, band_pass(ss, x - T, BANDS[0]).ravel(), rcond=None)[0]
        p += dp
        if abs(dp[0]) < 1e-6 and abs(dp[1]) < 1e-8:
            break
    T = truth_track.irregularities_at(ss + p[0] + p[1] * (ss - ss[0]))
    out = {"shift_m": float(p[0]), "scale": float(p[1])}
    for i, n in enumerate(IRREGULARITIES):
        out[n] = float(np.sqrt(np.mean((x[:, i] - T[:, i]) ** 2)))
        out[f"{n}_0.3-2.5"] = float(np.sqrt(np.mean((band_pass(ss, x[:, i], BANDS[0])
                                                      - band_pass(ss, T[:, i], BANDS[0])) ** 2)))
    return out


def fit_table(stats: dict) -> dict:
    """Per channel residual RMS (``stats["fit"]`` if there, else the last iteration's ``residual_rms``)."""
    fit = stats.get("fit")
    if isinstance(fit, dict) and fit:
        return {c: dict(v) if isinstance(v, dict) else {"rms": v} for c, v in fit.items()}
    its = stats.get("iterations") or []
    rr = its[-1].get("residual_rms", {}) if its else {}
    return {c: {"rms": float(v)} for c, v in rr.items()}


def parameters_table(stats: dict, truth: dict, biases_est: dict, biases_true: dict) -> dict:
    """Estimated sensor parameters (``stats["sensor_parameters"]``) and biases against the world's truth."""
    sp = stats.get("sensor_parameters") or {}
    out = {}
    for n in PARAMETER_NAMES:
        row = {"true": truth.get(n)}
        if n in sp:
            row.update(value=float(sp[n].get("value")), sigma=float(sp[n].get("sigma", np.nan)),
                       unit=sp[n].get("unit", ""))
        out[n] = row
    for c, b in biases_true.items():
        row = {"true": b}
        if c in (biases_est or {}):
            row["value"] = float(biases_est[c])
            bs = (stats.get("bias_sigma") or {}).get(c)
            if bs is not None:
                row["sigma"] = float(bs)
        out[f"bias_{c}"] = row
    return out


# ---- targets -----------------------------------------------------------------------------------------------
def check(rec: dict) -> dict:
    """PASS/MISS of issue 19's per-case targets for one world on one run."""
    T, b1, b2 = TARGETS, label(BANDS[0]), label(BANDS[1])
    ev, bound, w = rec["errors"], rec["bound"], rec["world"]
    checks = {}

    def put(key, value, limit, ok):
        checks[key] = {"value": value, "limit": limit, "pass": bool(ok)}

    if w == "as_assumed":
        A = T["as_assumed"]
        for n in ("alignment", "vertical"):
            put(f"{n}_{b1}_rms", ev[n][b1]["rms"], A["band1_rms"], ev[n][b1]["rms"] <= A["band1_rms"])
            put(f"{n}_{b1}_max", ev[n][b1]["max"], A["band1_max"], ev[n][b1]["max"] <= A["band1_max"])
            put(f"{n}_{b2}_rms", ev[n][b2]["rms"], A["band2_rms"], ev[n][b2]["rms"] <= A["band2_rms"])
        for n in ("gauge", "cross_level"):
            put(f"{n}_rms", ev[n]["all"]["rms"], A["gauge_cross_rms"], ev[n]["all"]["rms"] <= A["gauge_cross_rms"])
    else:
        for n in ("alignment", "vertical"):
            for b in (b1, b2):
                ratio = ev[n][b]["rms"] / bound[n][b]
                put(f"{n}_{b}_vs_bound", ratio, T["bound_ratio"], ratio <= T["bound_ratio"])
                mr = ev[n][b]["max"] / max(ev[n][b]["rms"], 1e-300)
                put(f"{n}_{b}_max_over_rms", mr, T["max_over_rms"], mr <= T["max_over_rms"])
        for n in ("gauge", "cross_level"):
            v = ev[n]["all"]["rms"]
            put(f"{n}_rms", v, T["gauge_cross_rms"], v <= T["gauge_cross_rms"])
    if w == "encoder":
        E = T["encoder"]
        for n in ("alignment", "vertical"):
            put(f"{n}_{b1}_rms_white", ev[n][b1]["rms"], E["band1_rms"], ev[n][b1]["rms"] <= E["band1_rms"])
            put(f"{n}_{b1}_max_white", ev[n][b1]["max"], E["band1_max"], ev[n][b1]["max"] <= E["band1_max"])
            put(f"{n}_{b2}_rms_white", ev[n][b2]["rms"], E["band2_rms"], ev[n][b2]["rms"] <= E["band2_rms"])
        p = rec["parameters"]["encoder_scale"]
        if "value" in p:
            d = abs(p["value"] - p["true"]) / p["true"]
            put("encoder_scale", d, E["scale"], d <= E["scale"])
        else:
            put("encoder_scale", None, E["scale"], False)
    if abs(rec["speed"] - 0.7) < 1e-9 and "time_per_metre" in rec:
        put("time_per_metre", rec["time_per_metre"], T["time_per_metre_0.7"],
            rec["time_per_metre"] <= T["time_per_metre_0.7"])
    return checks


def pooled(records: list[dict]) -> dict:
    """Per world (and over all worlds), per irregularity and band: pooled RMS error / RMS σ and within ±2σ."""
    groups: dict = {}
    for rec in records:
        if "errors" not in rec:
            continue
        for key in (rec["world"], "ALL"):
            g = groups.setdefault(key, {})
            for n, bands in rec["errors"].items():
                for b, r in bands.items():
                    acc = g.setdefault(n, {}).setdefault(b, {"err2": 0.0, "sig2": 0.0, "inside": 0, "count": 0,
                                                             "with_sigma": 0})
                    if "sig2" in r:
                        acc["err2"] += r["err2"]
                        acc["sig2"] += r["sig2"]
                        acc["inside"] += r["inside"]
                        acc["count"] += r["count"]
                        acc["with_sigma"] += 1
    groups = {k: groups[k] for k in sorted(groups, key=lambda k: k == "ALL")}     # the pool of all worlds last
    out = {}
    lo, hi = TARGETS["sigma_ratio"]
    wlo, whi = TARGETS["within_2sigma"]
    for key, g in groups.items():
        out[key] = {}
        for n, bands in g.items():
            out[key][n] = {}
            for b, acc in bands.items():
                if acc["with_sigma"] == 0:
                    out[key][n][b] = None
                    continue
                ratio = float(np.sqrt(acc["err2"] / max(acc["sig2"], 1e-300)))
                within = acc["inside"] / acc["count"]
                out[key][n][b] = {"sigma_ratio": ratio, "within_2sigma": within,
                                  "pass": bool(lo <= ratio <= hi and wlo <= within <= whi)}
    return out


# ---- running -----------------------------------------------------------------------------------------------
def simulate_run(run: Run, folder: Path) -> dict:
    """Build the run's track and simulate the true vehicle on it at the internal rate."""
    import auscultador as au
    from auscultador.io.track_files import TRACK_INPUT
    from auscultador.vehicle.parameters import load_vehicle

    spec = run.case()
    t0 = time.perf_counter()
    track_dir = build_track_files(spec, folder)
    nominal = load_vehicle()
    true_vehicle = nominal.scaled(**spec.mismatch_factors())
    model = au.VehicleModel(true_vehicle, au.load_track(track_dir))
    result = au.simulate(model, dt=INTERNAL_DT)
    design = folder / "design"
    design.mkdir(exist_ok=True)
    (design / TRACK_INPUT).write_bytes((track_dir / TRACK_INPUT).read_bytes())
    truth_track = au.load_track(track_dir, blend=False)
    return {"run": run, "spec": spec, "result": result, "nominal": nominal, "true_vehicle": true_vehicle,
            "design": design, "truth_track": truth_track, "simulate_time": time.perf_counter() - t0}


#: IdentificationOptions fields every world's ``identify`` gets (``identify.py --identify-options``).
IDENTIFY_OPTIONS: dict = {}


def run_world(sim: dict, world_name: str, folder: Path, verbose: bool = False) -> dict:
    """Measure the run with one world, identify, evaluate."""
    from auscultador.identification import IdentificationOptions, identify
    from auscultador.observability import wiener_bound

    run: Run = sim["run"]
    spec = WorldSpec.preset(world_name, seed=run.seed)
    world = World(spec, sim["nominal"])         # the vehicle FILE's σ: what a datasheet and the estimator know
    if "ideal" not in sim:                      # the physical quantities of the TRUE vehicle, once per run
        sim["ideal"] = {"t": np.asarray(sim["result"].t, dtype=float),
                        **ideal_channels(sim["result"], sim["true_vehicle"])}
    out = world.measure(None, LOGGER_DT, ideal=sim["ideal"])
    csv = out.write_csv(folder / f"{world_name}.csv")
    duration = float(out.t[-1])
    start_given = sim["spec"].start - out.truth["encoder_offset"]
    rec = {"run": run.name, "world": world_name, "speed": run.speed, "length": run.length,
           "truth": out.truth, "events": {k: len(v) for k, v in out.events.items()}, "start_given": start_given,
           "start_true": sim["spec"].start}
    # the unfiltered figures' bound: the band the true irregularities were synthesized in
    whole = (sim["spec"].wavelength_min, sim["spec"].wavelength_max)
    rec["bound"] = coloured_wiener_bound(sim["nominal"], run.speed, world, duration=duration,
                                         amplitude_factor=sim["spec"].amplitude_factor, prior=run.truth_class,
                                         bands=BANDS + (whole,))
    for n in IRREGULARITIES:
        rec["bound"][n]["all"] = rec["bound"][n].pop(label(whole))
    wb = wiener_bound(sim["nominal"], run.speed, run.truth_class, amplitude_factor=sim["spec"].amplitude_factor)
    rec["bound_white"] = {n: {label(r["band"]): r["bound"] for r in rows} for n, rows in wb["irregularities"].items()}
    t0 = time.perf_counter()
    try:
        est = identify(csv, sim["design"], start_given, vehicle=sim["nominal"],
                       options=IdentificationOptions(verbose=verbose, **IDENTIFY_OPTIONS))
    except Exception as exc:  # noqa: BLE001 - a refusal or failure is a figure of the benchmark
        rec["failed"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
        rec["wall"] = time.perf_counter() - t0
        return rec
    rec["wall"] = time.perf_counter() - t0
    rec["time_per_metre"] = rec["wall"] / max(float(est.s[-1] - est.s[0]), 1e-9)
    truth = sim["truth_track"].irregularities_at(np.asarray(est.s, dtype=float))
    rec["errors"] = evaluate(est, truth)
    rec["registered"] = registration(est, sim["truth_track"])
    stats = est.stats
    rec["converged"] = bool(stats.get("converged", False))
    rec["stopped"] = stats.get("stopped")
    rec["iterations"] = len(stats.get("iterations") or [])
    rec["fit"] = fit_table(stats)
    rec["fit_warnings"] = list(stats.get("fit_warnings") or [])
    rec["parameters"] = parameters_table(stats, out.truth, getattr(est, "biases", None) or {}, out.biases)
    # the encoder's "auto" test (its z against a true reading) and the drift rates the estimate used
    rec["encoder_test"] = stats.get("encoder")
    rec["delay_test"] = stats.get("delay")
    rec["encoder_slips"] = stats.get("encoder_slips")
    rec["slip_passes"] = stats.get("slip_passes")
    rec["slips_true"] = [{"t_start": t0_, "duration": d_, "ratio": r_} for t0_, d_, r_ in out.events.get("slip", [])]
    rec["drift_rate"] = stats.get("bias_drift_rate")
    # the world's drift as realized (its increments' RMS per √s), what an estimated rate is compared with
    rec["drift_true"] = {c: float(np.sqrt(np.mean(np.diff(d) ** 2) / LOGGER_DT)) for c, d in out.drift.items()
                         if len(d) > 1}
    rec["targets"] = check(rec)
    rec["pass"] = all(c["pass"] for c in rec["targets"].values())
    return rec


def _mm(v) -> str:
    return f"{v * 1e3:8.4f}" if v is not None and np.isfinite(v) else f"{'-':>8s}"


def print_record(rec: dict) -> None:
    head = f"[{rec['run']} / {rec['world']}]"
    if "failed" in rec:
        print(f"{head} identify FAILED after {rec['wall']:.1f} s: {rec['failed']}", flush=True)
        return
    print(f"{head} identify {rec['wall']:.1f} s = {rec['time_per_metre']:.3f} s/m, {rec['iterations']} iterations, "
          f"converged {rec['converged']}" + (f", stopped: {rec['stopped']}" if rec.get("stopped") else "")
          + f"; events {rec['events']}")
    print(f"  {'irregularity':12s} {'band m':>8s} {'RMS mm':>8s} {'max mm':>8s} {'bound':>8s} {'RMS/bnd':>7s} "
          f"{'white bd':>8s} {'err/σ':>6s} {'±2σ %':>6s}")
    for n in IRREGULARITIES:
        for b, r in rec["errors"][n].items():
            bd = rec["bound"][n].get(b)
            wb = rec["bound_white"][n].get(b)
            ratio = f"{r['rms'] / bd:7.2f}" if bd else f"{'-':>7s}"
            sr = f"{r['sigma_ratio']:6.2f}" if "sigma_ratio" in r else f"{'-':>6s}"
            wi = f"{100 * r['within_2sigma']:6.1f}" if "within_2sigma" in r else f"{'-':>6s}"
            print(f"  {n:12s} {b:>8s} {_mm(r['rms'])} {_mm(r['max'])} {_mm(bd)} {ratio} {_mm(wb)} {sr} {wi}")
    cells = []
    for n, p in rec["parameters"].items():
        if p.get("true") is None or (p["true"] == 0.0 and "value" not in p and not n.startswith("encoder")):
            continue
        if "value" in p:
            sg = f" ± {p['sigma']:.3g}" if "sigma" in p and np.isfinite(p["sigma"]) else ""
            cells.append(f"{n} {p['true']:.4g} / {p['value']:.4g}{sg}")
        else:
            cells.append(f"{n} {p['true']:.4g} / not estimated")
    print("  sensor parameters true / estimated: " + "; ".join(cells))
    enc = rec.get("encoder_test")
    if enc:
        print(f"  encoder test: scale {enc['scale']:.5f} ± {enc['scale_sigma']:.5f}, offset {enc['offset']:.4g} ± "
              f"{enc['offset_sigma']:.2g} m, z {enc['z']}, log odds of a true reading {enc.get('log_odds_true')}, "
              f"pinned {enc['pinned']}")
    reg = rec.get("registered")
    if reg:
        print(f"  registered (truth at s + a + b (s - s0): a {1e3 * reg['shift_m']:.2f} mm, b {reg['scale']:.2e}): "
              + ", ".join(f"{n} {1e3 * reg[n]:.4f}" for n in IRREGULARITIES) + " mm; cross level 0.3-2.5 "
              f"{1e3 * reg['cross_level_0.3-2.5']:.4f} mm")
    dl = rec.get("delay_test")
    if dl:
        print(f"  delay test: {1e3 * dl['value']:.2f} ± {1e3 * dl['sigma']:.2f} ms, z {dl['z']}, pinned {dl['pinned']}"
              f" (true {1e3 * rec['truth'].get('imu_lag', 0.0):.2f} ms)")
    rates = rec.get("drift_rate")
    if rates:
        print("  drift rates (file -> estimated ± σ): " + "; ".join(
            f"{c} {r['file']:.3g} -> {r['rate']:.3g} ± {r['rate_sigma']:.2g}"
            + (f" (true {rec['drift_true'][c]:.3g})" if c in (rec.get("drift_true") or {}) else "")
            for c, r in rates.items()))
    print("  fit (residual RMS, 1 = noise model): " + ", ".join(
        f"{c} {v.get('rms', float('nan')):.2f}" + (f" ({v['downweighted']} down)" if v.get("downweighted") else "")
        for c, v in rec["fit"].items()))
    if rec["fit_warnings"]:
        print("  fit warnings: " + " | ".join(rec["fit_warnings"]))
    miss = [k for k, c in rec["targets"].items() if not c["pass"]]
    print(f"  targets: {len(rec['targets']) - len(miss)}/{len(rec['targets'])} PASS; MISS: "
          + (", ".join(miss) if miss else "none"), flush=True)


def print_summary(records: list[dict], pool: dict, calibration: dict) -> None:
    b1, b2 = label(BANDS[0]), label(BANDS[1])
    print("\nSummary (mm RMS, achieved / coloured-noise bound in brackets; gauge and cross level unfiltered, their "
          "bound over the truth's band):")
    print(f"  {'run / world':40s} {'al ' + b1:>16s} {'vp ' + b1:>16s} {'al ' + b2:>16s} {'vp ' + b2:>16s} "
          f"{'cl':>16s} {'ga':>16s}  targets")
    for rec in records:
        name = f"{rec['run']} / {rec['world']}"
        if "errors" not in rec:
            print(f"  {name:40s} FAILED: {rec['failed']}")
            continue
        ev, bd = rec["errors"], rec["bound"]
        cells = [f"{_mm(ev[n][b]['rms'])} ({ev[n][b]['rms'] / bd[n][b]:5.2f})"
                 for b in (b1, b2) for n in ("alignment", "vertical")]
        npass = sum(c["pass"] for c in rec["targets"].values())
        print(f"  {name:40s} " + " ".join(f"{c:>16s}" for c in cells)
              + "".join(f" {_mm(ev[n]['all']['rms'])} ({ev[n]['all']['rms'] / bd[n]['all']:5.2f})"
                        for n in ("cross_level", "gauge")) + "  "
              f"{npass}/{len(rec['targets'])} {'PASS' if rec['pass'] else 'MISS'}")
    print("\nPooled over runs: RMS error / RMS σ, within ±2σ (targets 0.8-1.25, 90-99.5 %; '-': no σ for it):")
    print(f"  {'world':20s} {'irregularity':12s} " + " ".join(f"{b:>20s}" for b in ("all", b1, b2)))
    for key, g in pool.items():
        for n in IRREGULARITIES:
            cells = []
            for b in ("all", b1, b2):
                r = g.get(n, {}).get(b)
                verdict = "" if r is None else ("PASS" if r["pass"] else "MISS")
                cells.append(f"{'-':>20s}" if r is None else
                             f"{r['sigma_ratio']:6.2f} {100 * r['within_2sigma']:6.1f} % {verdict}")
            print(f"  {key:20s} {n:12s} " + " ".join(cells))
    if calibration:
        print("\nThe encoder scale's z (the test's reading − truth, over its σ) over the runs: RMS (mean), n:")
        for w, c in calibration.items():
            print(f"  {w:20s} {c['rms']:5.2f} ({c['mean']:+.2f}), {c['n']}")


def markdown_table(records: list[dict]) -> str:
    """The figures of every world as a Markdown table (for benchmarks/README.md)."""
    b1, b2 = label(BANDS[0]), label(BANDS[1])
    lines = ["| run | world | al 0.3–2.5 RMS (max) / bound | vp 0.3–2.5 | al 2.5–7 | vp 2.5–7 | cl (all) | ga (all) | "
             "err/σ al, cl, ga, vp | ±2σ % al, cl, ga, vp | s/m |", "|" + "---|" * 11]
    for rec in records:
        if "errors" not in rec:
            lines.append(f"| {rec['run']} | {rec['world']} | refused: {rec['failed'][:90]} |" + " |" * 8)
            continue
        ev, bd = rec["errors"], rec["bound"]

        def cell(n, b, ev=ev, bd=bd):
            r = ev[n][b]
            return f"{r['rms'] * 1e3:.4f} ({r['max'] * 1e3:.3f}) / {bd[n][b] * 1e3:.4f}"

        sr = ", ".join(f"{ev[n]['all']['sigma_ratio']:.2f}" if "sigma_ratio" in ev[n]["all"] else "-"
                       for n in ("alignment", "cross_level", "gauge", "vertical"))
        wi = ", ".join(f"{100 * ev[n]['all']['within_2sigma']:.0f}" if "within_2sigma" in ev[n]["all"] else "-"
                       for n in ("alignment", "cross_level", "gauge", "vertical"))
        lines.append(f"| {rec['run']} | {rec['world']} | {cell('alignment', b1)} | {cell('vertical', b1)} | "
                     f"{cell('alignment', b2)} | {cell('vertical', b2)} | "
                     f"{cell('cross_level', 'all')} | {cell('gauge', 'all')} | {sr} | "
                     f"{wi} | {rec['time_per_metre']:.2f} |")
    return "\n".join(lines)


def main_world(args, tmp_root: Path) -> int:
    """The ``--world`` mode of benchmarks/identify.py; returns the exit code."""
    runs = QUICK_RUNS if args.quick else RUNS
    worlds = QUICK_WORLDS if args.quick else WORLDS
    if args.world_cases:
        want = [w.strip() for w in args.world_cases.split(",") if w.strip()]
        for w in want:
            WorldSpec.preset(w)            # raises on an unknown name
        worlds = tuple(want)
    if args.world_runs:
        runs = parse_runs(args.world_runs)
    print(f"world mode: runs {', '.join(r.name for r in runs)}; worlds {', '.join(worlds)}", flush=True)
    records, failures = [], []
    t_all = time.perf_counter()
    for run in runs:
        folder = tmp_root / run.name
        folder.mkdir(parents=True, exist_ok=True)
        try:
            sim = simulate_run(run, folder)
        except Exception as exc:  # noqa: BLE001 - report and carry on
            traceback.print_exc()
            failures.append({"run": run.name, "error": f"{type(exc).__name__}: {exc}"})
            continue
        print(f"[{run.name}] true run simulated at {INTERNAL_DT:g} s in {sim['simulate_time']:.1f} s "
              f"({len(sim['result'])} rows, {sim['result'].t[-1]:.1f} s)", flush=True)
        for w in worlds:
            try:
                rec = run_world(sim, w, folder, verbose=args.verbose)
            except Exception as exc:  # noqa: BLE001
                traceback.print_exc()
                failures.append({"run": run.name, "world": w, "error": f"{type(exc).__name__}: {exc}"})
                continue
            records.append(rec)
            print_record(rec)
            if args.json:
                args.json.parent.mkdir(parents=True, exist_ok=True)
                args.json.write_text(json.dumps({"records": records, "failures": failures}, indent=1,
                                                default=float))
    pool = pooled(records)
    calibration = scale_calibration(records)
    print_summary(records, pool, calibration)
    print("\n" + markdown_table(records))
    judged = [r for r in records if "targets" in r]
    pool_ok = all(r is not None and r["pass"] for bands in pool.get("ALL", {}).values() for r in bands.values())
    ok = bool(judged) and all(r["pass"] for r in judged) and pool_ok
    refused = [r for r in records if "failed" in r]
    print(f"verdict: {'all targets met' if ok and not refused else 'targets MISSED'}; {len(refused)} world(s) "
          f"refused or failed by identify; total {time.perf_counter() - t_all:.0f} s")
    if args.json:
        args.json.write_text(json.dumps({"records": records, "pooled": pool, "failures": failures,
                                         "scale_z": calibration, "targets": TARGETS}, indent=1,
                                        default=float))
        print(f"json -> {args.json}")
    return 1 if failures else 0
