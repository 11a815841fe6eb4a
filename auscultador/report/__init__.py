"""The survey report: an estimate read as a track engineer reads a survey, written into a folder.

:func:`write_report` writes, for an :class:`~auscultador.identification.IdentificationResult`:

- ``irregularities.<fmt>``: design curvature above, then each irregularity along the track, limited to the
  wavelengths the sensors resolve at the run's speed (:func:`~auscultador.observability.trustworthy_band`), with
  the raw estimate, the ±2σ band when the estimate has ``sigma``, and the alert/intervention limits;
- ``residuals.<fmt>``: measured minus predicted for each fitted sensor channel (needs the measurements);
- ``indices.<fmt>``, ``indices.csv``, ``exceedances.csv``: EN 13848-style indices on the 1:N track
  (:mod:`.indices`);
- with a truth (``trackIrr.txt``): ``truth.<fmt>``, ``error_by_band.<fmt>`` and ``error_by_band.csv``, the error
  band by band as notebook 03 computes it;
- ``survey.html``: the interactive survey view (:mod:`.survey_view`: zoom, pan, value and σ under the cursor,
  exceedances linked to their table), self-contained and offline;
- ``summary.json``: the filing summary (:mod:`.filing`: inputs with SHA-256, track, vehicle, start, options,
  version, date, fit per channel, sensor parameters, exceedances counted with their probability);
- ``index.html``, the page that puts them together.

Figures go out in every format asked (``png``, ``pdf``, ``svg``); every CSV gets its JSON sidecar.
"""

from __future__ import annotations

import html
import json
import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from .filing import BAD_FIT_RMS, annotate_exceedances, survey_summary
from .indices import BAND_PASSED, IRREGULARITIES, SurveyLimits, exceedances, section_indices
from .survey_view import band_sigma_column, survey_view_html

FORMATS = ("png", "pdf", "svg")
#: Wavelength bands of the error-by-band table (m), as notebook 03.
TRUTH_BANDS = ((0.1, 0.3), (0.3, 0.6), (0.6, 1.2), (1.2, 2.5), (0.3, 2.5))

log = logging.getLogger(__name__)

__all__ = ["FORMATS", "SurveyLimits", "error_by_band", "parse_formats", "report_files", "report_from_csv", "truth_at",
           "write_report"]


def parse_formats(formats: str | tuple | list) -> tuple[str, ...]:
    """``"png,pdf"`` → ``("png", "pdf")``.

    Raises
    ------
    InputError
        For an empty list or a format other than png, pdf, svg.
    """
    items = formats.split(",") if isinstance(formats, str) else list(formats)
    items = [f.strip().lower().lstrip(".") for f in items if f.strip()]
    bad = [f for f in items if f not in FORMATS]
    if bad or not items:
        raise InputError(f"--format must be png, pdf or svg (comma-separated), got {formats!r}")
    return tuple(dict.fromkeys(items))


def report_files(formats, truth: bool = False) -> list[str]:
    """The names :func:`write_report` may write (to check the folder before any work)."""
    figs = ["irregularities", "residuals", "indices"] + (["truth", "error_by_band"] if truth else [])
    tables = ["indices.csv", "exceedances.csv"] + (["error_by_band.csv"] if truth else [])
    return (["index.html", "survey.html", "summary.json"] + [f"{f}.{x}" for f in figs for x in parse_formats(formats)]
            + tables + [t + ".json" for t in tables])


def sigma_columns(estimate, sigma_table: dict | None = None) -> dict[str, np.ndarray]:
    """σ columns by name (m): the estimate's ``sigma`` (the four irregularities) and, when it has them, its
    band-passed σ (``band_sigma``: ``<name>_0.3_2.5m``, ``<name>_2.5_7m``), overridden by a σ table read from a
    file (``identify --uncertainty``: the same names)."""
    out = {}
    sigma = getattr(estimate, "sigma", None)
    if sigma is not None:
        out.update({n: np.asarray(sigma)[:, j] for j, n in enumerate(IRREGULARITIES)})
    for band, values in (getattr(estimate, "band_sigma", None) or {}).items():
        out.update({f"{n}_{band}": np.asarray(values)[:, j] for j, n in enumerate(IRREGULARITIES)})
    out.update({k: np.asarray(v) for k, v in (sigma_table or {}).items() if k != "s"})
    return out


def read_sigma_table(path: str | Path, s: np.ndarray) -> dict[str, np.ndarray]:
    """A σ table (``identify --uncertainty``) as columns by name.

    Raises
    ------
    InputError
        When the file lacks a column of the four irregularities or its grid is not the estimate's.
    """
    from ..simulation.results import read_csv_columns

    cols = read_csv_columns(path, required=("s", *IRREGULARITIES))
    if len(cols["s"]) != len(s) or not np.allclose(cols["s"], s, rtol=0, atol=1e-9):
        raise InputError(f"the σ table's grid ({len(cols['s'])} rows) is not the estimate's ({len(s)} rows)", path,
                         key="s")
    return cols


def truth_at(path: str | Path, s: np.ndarray) -> np.ndarray:
    """The irregularities of a ``trackIrr.txt`` interpolated onto the arc lengths ``s`` (``(n, 4)``, m)."""
    from ..io.track_files import read_track_irr

    irr = read_track_irr(path)
    if s[0] < irr[0, 0] - 1e-9 or s[-1] > irr[-1, 0] + 1e-9:
        raise InputError(f"the truth covers s = {irr[0, 0]:.4g} .. {irr[-1, 0]:.4g} m, the estimate "
                         f"{s[0]:.4g} .. {s[-1]:.4g} m", path)
    return np.column_stack([np.interp(s, irr[:, 0], irr[:, j]) for j in range(1, 5)])


def error_by_band(estimate, truth: np.ndarray, bands=TRUTH_BANDS) -> list[dict]:
    """Notebook 03's comparison: per band, RMS and max error, truth RMS and correlation of alignment and
    vertical (band-passed); gauge and cross level unfiltered (band ``"raw"``). Values in m."""
    from ..identification import compare

    length = estimate.s[-1] - estimate.s[0]
    trim = (min(0.5, 0.25 * length), min(0.3, 0.25 * length))
    rows = []
    for band in bands:
        c = compare(estimate, truth, band=band, trim=trim)
        for name in ("alignment", "vertical"):
            rows.append({"band": f"{band[0]:g}-{band[1]:g}", "irregularity": name, **_errors(c[name])})
    for name in ("gauge", "cross_level"):
        rows.append({"band": "raw", "irregularity": name, **_errors(c[name])})
    return rows


def _errors(c: dict) -> dict:
    return {k: c[k] for k in ("rms", "max", "truth_rms", "correlation")}


def _write_table(path: Path, rows: list[dict], info: dict, kind: str, extra: dict | None = None) -> Path:
    """A CSV of dict rows (text and numbers) and its sidecar."""
    from ..io.outputs import atomic_write_text, written_together
    from ..io.sidecar import write_sidecar

    names = list(info)
    lines = [",".join(names)]
    for r in rows:
        lines.append(",".join("" if r[k] is None else (f"{r[k]:.9g}" if isinstance(r[k], float) else str(r[k]))
                              for k in names))
    with written_together():
        atomic_write_text(path, "\n".join(lines) + "\n")
        write_sidecar(path, info, kind=kind, extra=extra)
    return path


def _column_info(table: str) -> dict[str, dict]:
    """``{column: {"unit", "description"}}`` from a text table of lines ``name unit description`` (``-``: no
    unit), for a CSV's sidecar."""
    info = {}
    for line in table.strip().splitlines():
        name, unit, description = line.split(maxsplit=2)
        info[name] = {"unit": "" if unit == "-" else unit, "description": description}
    return info


_INDEX_INFO = _column_info("""
section        1  section number from the start of the survey
start          m  arc length of the section's first sample
end            m  arc length of the section's last sample
coverage       1  fraction of the section's length surveyed (1: a full section)
irregularity   -  alignment, cross_level, gauge or vertical
band           m  wavelength band evaluated: lo-hi for alignment and vertical (band-passed), 'unfiltered' otherwise
mean           m  mean over the section
std            m  standard deviation over the section (EN 13848-6 style)
peak           m  largest |value| in the section, with its sign
peak_position  m  arc length of the peak
std_exceeds    -  std above the std_alert limit (empty: no limit set)
""")
_EXCEEDANCE_INFO = _column_info("""
irregularity   -  alignment, cross_level, gauge or vertical
level          -  alert or intervention
limit          m  the |value| limit exceeded
start          m  arc length where the stretch starts
end            m  arc length where the stretch ends
peak           m  largest |value| in the stretch, with its sign
peak_position  m  arc length of the peak
sigma          m  posterior standard deviation at the peak of the signal the limit applies to (empty: no sigma)
probability    1  probability that the true value there exceeds the limit (Gaussian posterior; empty: no sigma)
""")
_BAND_INFO = _column_info("""
band          m  wavelength band compared ('raw': unfiltered)
irregularity  -  alignment, vertical (band-passed), gauge, cross_level (raw)
rms           m  RMS error of the estimate
max           m  largest |error|
truth_rms     m  RMS of the truth in the band
correlation   1  correlation of estimate and truth
""")


def write_report(estimate, out_dir: str | Path, *, vehicle=None, design: str | Path | None = None,
                 measurements=None, start: float | None = None, truth: str | Path | None = None,
                 limits: str | Path | SurveyLimits | None = None, formats="png,pdf", dpi: int = 150,
                 estimate_path: str | Path | None = None, notes: list[str] | None = None,
                 uncertainty: str | Path | None = None, provenance: dict | None = None,
                 estimate_written: str | None = None) -> Path:
    """Write the survey report of ``estimate`` into ``out_dir``; returns the path of ``index.html``.

    Parameters
    ----------
    estimate
        The :class:`~auscultador.identification.IdentificationResult` (``sigma``, if it has one, draws ±2σ).
    out_dir
        Folder to write (created if needed).
    vehicle
        Nominal vehicle (default: the thesis's): trustworthy band, residuals.
    design
        Folder holding the design ``trackInput.txt``: curvature and residuals (omitted without it).
    measurements, start
        The :class:`~auscultador.identification.Measurements` and G2's start arc length: the residual figure
        (omitted without them).
    truth
        A ``trackIrr.txt`` of the true irregularities: adds the comparison band by band.
    limits
        Limits file or :class:`SurveyLimits` (default: 1:10 track, no limits).
    formats
        Figure formats, e.g. ``"png,pdf"`` or ``("svg",)``.
    dpi
        Figure resolution.
    estimate_path
        The estimate's CSV, named on the page.
    notes
        Lines shown on the page (e.g. why a figure is missing).
    uncertainty
        A σ table (``identify --uncertainty``): its columns replace the estimate's ``sigma`` (band and
        exceedance probabilities).
    provenance
        ``{"inputs": {role: path or sidecar entry}, "options": {...}}`` of the estimate, for the filing summary.
    estimate_written
        When the estimate was written (UTC, from its sidecar).

    Returns
    -------
    pathlib.Path
    """
    from ..io.track_files import TRACK_INPUT, read_track_input
    from ..plotting import save_figure
    from ..vehicle.parameters import load_vehicle
    from . import figures
    from .inputs import check_grid, check_limits_for_grid

    fmts = parse_formats(formats)
    lim = limits if isinstance(limits, SurveyLimits) else SurveyLimits.load(limits)
    step = check_grid(estimate.s, estimate_path)
    check_limits_for_grid(lim, estimate.s, step, estimate_path)
    vehicle = vehicle or load_vehicle()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    notes = list(notes or [])
    s, irr = estimate.s, estimate.irregularities
    sig_cols = sigma_columns(estimate, None if uncertainty is None else read_sigma_table(uncertainty, s))
    sigma = (np.column_stack([sig_cols[n] for n in IRREGULARITIES]) if all(n in sig_cols for n in IRREGULARITIES)
             else None)
    if sigma is None:
        notes.append("no posterior σ (identify --uncertainty, or report --uncertainty sigma.csv): no ±2σ band and "
                     "no exceedance probabilities")
    elif not all(band_sigma_column(n, lim.wavelength_band) in sig_cols for n in BAND_PASSED):
        notes.append("the σ table has no band-passed σ: the band-passed view has no ±2σ band, and the exceedance "
                     "probabilities of alignment and vertical use the unfiltered σ (larger: they understate the "
                     "certainty)")
    geometry = read_track_input(Path(design) / TRACK_INPUT) if design is not None else None
    speed = estimate.stats.get("cruise_speed")
    bands = None
    if speed:
        from ..observability import trustworthy_band

        bands = trustworthy_band(vehicle, speed)
    else:
        notes.append("the run's cruise speed is unknown: irregularities drawn without the trustworthy band")
    figs = {"irregularities": figures.irregularities_figure(s, irr, sigma=sigma, design=geometry, bands=bands,
                                                            limits=lim)}
    resid = None
    if measurements is not None and design is not None and start is not None:
        from .residuals import sensor_residuals

        resid = sensor_residuals(estimate, measurements, design, start, vehicle)
        figs["residuals"] = figures.residuals_figure(resid)
    else:
        notes.append("sensor residuals omitted: they need the measurements, the design folder and the start")
    a, b = lim.wavelength_band
    rows = [{**r, "band": f"{a:g}-{b:g}" if r["irregularity"] in BAND_PASSED else "unfiltered"}
            for r in section_indices(s, irr, lim)]
    over = annotate_exceedances(exceedances(s, irr, lim), s, _limit_sigma(sig_cols, lim.wavelength_band))
    valid = getattr(estimate, "valid", None)
    if valid is not None and not np.all(valid):
        # a section identify could not estimate (its nominal run failed): the prior's values, nothing to report
        ok = np.asarray(valid, dtype=bool)
        over = [r for r in over if ok[int(np.argmin(np.abs(s - r["peak_position"])))]]
        idx = np.flatnonzero(~ok)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        notes.append("not estimated (identify's nominal run failed there; valid = 0 in the estimate, its values and "
                     "σ the prior's): " + ", ".join(f"s = {s[r[0]]:.3f} .. {s[r[-1]]:.3f} m" for r in runs)
                     + "; no exceedance is reported there and its section indices mean nothing")
    figs["indices"] = figures.indices_figure(rows, lim)
    tables = {"indices.csv": _write_table(out / "indices.csv", rows, _INDEX_INFO, "survey indices"),
              "exceedances.csv": _write_table(out / "exceedances.csv", over, _EXCEEDANCE_INFO, "limit exceedances")}
    band_rows = None
    if truth is not None:
        t_irr = truth_at(truth, s)
        band_rows = error_by_band(estimate, t_irr)
        figs["truth"] = figures.truth_figure(s, irr, t_irr)
        figs["error_by_band"] = figures.error_by_band_figure(band_rows)
        tables["error_by_band.csv"] = _write_table(out / "error_by_band.csv", band_rows, _BAND_INFO,
                                                   "error by wavelength band", extra={"truth": str(truth)})
    written = {}
    for name, fig in figs.items():
        written[name] = [save_figure(fig, out / f"{name}.{f}", dpi=dpi) for f in fmts]
    prov = dict(provenance or {})
    inputs = dict(prov.get("inputs") or {})
    for role, path in (("estimate", estimate_path), ("uncertainty", uncertainty), ("truth", truth),
                       ("limits", lim.source)):
        if path is not None:
            inputs[role] = path
    options = dict(prov.get("options") or {})
    summary = survey_summary(estimate, inputs=inputs, options=options, vehicle=vehicle,
                             start=start if start is not None else options.get("start"), limits=lim, exceedances=over,
                             bands=bands, index_band=lim.wavelength_band, notes=notes,
                             estimate_written=estimate_written, residuals=resid)
    from ..io.outputs import atomic_write_text

    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    speed_curve = _speed_curve(measurements, start, design)
    header = f"<style>{_STYLE}</style>" + "\n".join(_html_filing(summary))
    atomic_write_text(out / "survey.html", survey_view_html(
        s, irr, sigma=sig_cols, limits=lim, exceedances=over, design=geometry, speed=speed_curve, residuals=resid,
        header_html=header, title=f"Survey view: {summary.get('track') or 'track'}"))
    page = out / "index.html"
    atomic_write_text(page, _html(estimate, written, rows, over, band_rows, lim, bands, notes, estimate_path,
                                  summary))
    return page


def _limit_sigma(sig_cols: dict, band: tuple[float, float]) -> dict:
    """σ of the signal each limit applies to: band-passed alignment and vertical (their band's σ column when the
    table has it, else the unfiltered σ, which is larger: the probability is then a conservative one), gauge and
    cross level as estimated."""
    out = {}
    for name in IRREGULARITIES:
        key = band_sigma_column(name, band)
        out[name] = sig_cols.get(key) if name in BAND_PASSED and key in sig_cols else sig_cols.get(name)
    return out


def _speed_curve(measurements, start, design) -> tuple[np.ndarray, np.ndarray] | None:
    """The run's speed against G2's arc length: from the encoder when the measurements are there, else the
    design folder's velocity profile, else ``None``."""
    from ..io.track_files import VEL_PROFILE, read_vel_profile

    if measurements is not None and start is not None:
        enc, t = measurements.channels["encoder"], measurements.t
        if len(t) > 2:
            return start + enc, np.gradient(enc, t)
    if design is not None and (Path(design) / VEL_PROFILE).is_file():
        prof = read_vel_profile(Path(design) / VEL_PROFILE)
        return prof[:, 0], prof[:, 1]
    return None


def report_from_csv(estimate_csv: str | Path, out_dir: str | Path, *, truth: str | Path | None = None,
                    limits=None, formats="png,pdf", dpi: int = 150, design: str | Path | None = None,
                    uncertainty: str | Path | None = None) -> Path:
    """The report of an estimate CSV, finding its inputs (measurements, map, design, vehicle, start) in its
    sidecar ``<estimate_csv>.json``; residuals are left out, with a note, when those inputs are gone or
    changed since (their SHA-256 differs). ``uncertainty`` is the σ table (``identify --uncertainty``); without
    it the one the sidecar names (``options.uncertainty_file``) is used when it is still there."""
    from ..identification import IdentificationResult, Measurements
    from ..io.sidecar import changed_inputs, read_sidecar
    from ..vehicle.parameters import load_vehicle
    from .inputs import check_grid, check_kind, sidecar_fields

    meta = read_sidecar(estimate_csv) or {}
    if not isinstance(meta, dict):
        log.warning("%s.json: not a JSON table; ignored", estimate_csv)
        meta = {}
    check_kind(meta, estimate_csv)
    est = IdentificationResult.from_csv(estimate_csv)
    check_grid(est.s, estimate_csv)
    fields = sidecar_fields(meta, estimate_csv)
    est.stats = fields["stats"]
    est.biases = fields["biases"]
    notes = []
    inputs = fields["inputs"]
    changed = changed_inputs({**meta, "inputs": inputs}) if meta else []
    if changed:
        notes.append(f"inputs changed or missing since the estimate was written: {', '.join(changed)}")
    vehicle = load_vehicle(inputs["vehicle"]["path"] if "vehicle" in inputs and "vehicle" not in changed else None)
    if design is None and "design" in inputs and "design" not in changed:
        design = Path(inputs["design"]["path"]).parent
    meas, start = None, fields["start"]
    if "measurements" in inputs and not {"measurements", "map"} & set(changed):
        map_path = inputs.get("map", {}).get("path")
        meas = Measurements.from_file(inputs["measurements"]["path"], map=map_path, resample=fields["resample"])
    if not meta:
        notes.append(f"no sidecar {Path(estimate_csv).name}.json: the report has the estimate only")
    # the options as the page shows them: a table, its start the checked one (sidecar_fields warned of the rest)
    options = dict(meta.get("options")) if isinstance(meta.get("options"), dict) else {}
    options["start"] = fields["start"]
    if uncertainty is None and isinstance(options.get("uncertainty_file"), str) and options["uncertainty_file"]:
        found = Path(options["uncertainty_file"])
        if found.is_file():
            uncertainty = found
        else:
            notes.append(f"the σ table the estimate's sidecar names is gone: {found}")
    for n in notes:
        log.warning("%s", n)
    return write_report(est, out_dir, vehicle=vehicle, design=design, measurements=meas, start=start, truth=truth,
                        limits=limits, formats=formats, dpi=dpi, estimate_path=estimate_csv, notes=notes,
                        uncertainty=uncertainty, provenance={"inputs": inputs, "options": options},
                        estimate_written=meta.get("written_utc"))


def _html(estimate, written, rows, over, band_rows, lim, bands, notes, estimate_path, summary) -> str:
    """The report's HTML page: its summary, the figures, then the indices', exceedances' and bands' tables."""
    parts = (_html_summary(estimate, lim, bands, notes, estimate_path, summary) + _html_figures(written)
             + _html_indices(rows, lim) + _html_exceedances(over, lim, summary) + _html_bands(band_rows))
    names = ", ".join(IRREGULARITIES)
    parts.append(f"<p>Irregularities: {names}, in mm on the scaled track. Alignment and vertical profile are "
                 "not observable at long wavelengths (a constant offset or slope reads nothing on inertial "
                 "sensors): outside the trustworthy band they come from the identification's prior.</p>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


_STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
          "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}img{max-width:100%}"
          ".warn{color:#a00}.alert{background:#fff0d0}.intervention{background:#ffd6d6;font-weight:bold}"
          "td.name{text-align:left}")


def _html_filing(summary: dict) -> list[str]:
    """What a filed report must say: the survey's inputs with their SHA-256, track, vehicle, start, version and
    dates, then the fit per channel (bad fits as warnings) and the estimated sensor parameters with σ."""
    esc = html.escape
    veh = summary.get("vehicle") or {}
    sv = summary["survey"]
    start = summary.get("start")
    parts = ["<h2>Survey</h2><table>",
             f"<tr><th>track</th><td class='name'>{esc(str(summary.get('track') or 'unknown'))}"
             f" ({esc(str(summary.get('track_folder') or 'no design folder'))})</td></tr>",
             f"<tr><th>vehicle</th><td class='name'>{esc(str(veh.get('name') or 'unknown'))}"
             f" ({esc(str(veh.get('file') or ''))})</td></tr>",
             f"<tr><th>start mark</th><td class='name'>"
             f"{'unknown' if start is None else f'{start:.4f} m (G2 at t = 0)'}</td></tr>",
             f"<tr><th>surveyed</th><td class='name'>s = {sv['s_first']:.3f} .. {sv['s_last']:.3f} m "
             f"({sv['length']:.2f} m, {sv['points']} points)</td></tr>",
             f"<tr><th>package</th><td class='name'>auscultador {esc(summary['version'])}</td></tr>",
             f"<tr><th>report written</th><td class='name'>{esc(summary['report_written_utc'])} (UTC)</td></tr>"]
    if summary.get("estimate_written_utc"):
        parts.append(f"<tr><th>estimate written</th><td class='name'>{esc(summary['estimate_written_utc'])} (UTC)"
                     "</td></tr>")
    parts.append("</table><h3>Input files</h3><table><tr><th>role</th><th>file</th><th>SHA-256</th></tr>")
    for role, entry in summary["inputs"].items():
        parts.append(f"<tr><td class='name'>{esc(role)}</td><td class='name'>{esc(str(entry.get('path')))}</td>"
                     f"<td class='name'><code>{esc(str(entry.get('sha256') or 'unreadable'))}</code></td></tr>")
    parts.append("</table>")
    opts = summary.get("options") or {}
    shown = {k: v for k, v in opts.items() if k != "measurements_source" and not isinstance(v, dict | list)}
    if shown:
        parts.append("<p>Options: " + ", ".join(f"{esc(k)} = {esc(str(v))}" for k, v in shown.items()) + ".</p>")
    fit = summary.get("fit") or {}
    if fit:
        parts.append(f"<h3>Fit per channel</h3><p>{summary.get('iterations', 0)} Gauss–Newton iterations"
                     f"{'' if summary.get('converged') is not False else ', not converged'}. Whitened residual "
                     "RMS: 1 = the noise model.</p><table><tr><th>channel</th><th>RMS</th><th>noise σ</th>"
                     "<th>down-weighted</th><th>missing</th></tr>")
        for c, v in fit.items():
            rms = v.get("rms")
            bad = rms is not None and rms > BAD_FIT_RMS
            row = "<tr class='warn'>" if bad else "<tr>"
            parts.append(f"{row}<td class='name'>{esc(c)}</td>"
                         f"<td>{_num(rms)}</td><td>{_num(v.get('noise_sigma'))}</td>"
                         f"<td>{_num(v.get('downweighted'))}</td><td>{_num(v.get('missing'))}</td></tr>")
        parts.append("</table>")
    for w in summary.get("fit_warnings") or []:
        parts.append(f"<p class='warn'>warning: {esc(w)}</p>")
    params = summary.get("sensor_parameters") or {}
    if params:
        parts.append("<h3>Estimated sensor parameters</h3><table><tr><th>parameter</th><th>value</th>"
                     "<th>σ</th><th>unit</th></tr>")
        for k, v in params.items():
            parts.append(f"<tr><td class='name'>{esc(k)}</td><td>{_num(v.get('value'))}</td>"
                         f"<td>{_num(v.get('sigma'))}</td><td class='name'>{esc(str(v.get('unit') or ''))}</td></tr>")
        parts.append("</table>")
    return parts


def _num(v) -> str:
    """A table cell's number (4 significant digits; empty for none)."""
    if v is None:
        return ""
    return str(v) if isinstance(v, int) else f"{v:.4g}"


def _html_summary(estimate, lim, bands, notes, estimate_path, summary) -> list[str]:
    """The page's head and its opening paragraphs: the survey, the filing table, the bands, the notes."""
    esc = html.escape
    title = f"Survey report: {summary.get('track') or 'track'}"
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{esc(title)}</title>",
             f"<style>{_STYLE}</style></head><body>",
             f"<h1>{esc(title)}</h1>",
             f"<p>Estimate {esc(str(estimate_path or ''))}; track 1:{lim.scale:g}, sections of "
             f"{lim.section_length:.3g} m; limits: {esc(str(lim.source or 'none set'))}. "
             "<a href='survey.html'>Interactive survey view</a> (zoom, pan, values and σ under the cursor) · "
             "<a href='summary.json'>summary.json</a>.</p>"]
    st = estimate.stats
    if st.get("cruise_speed"):
        parts.append(f"<p>Cruise speed {st['cruise_speed']:.3f} m/s.</p>")
    parts += _html_filing(summary)
    if bands:
        parts.append("<p>Trustworthy wavelengths at this speed:</p><ul>"
                     + "".join(f"<li>{esc(b.describe())}</li>" for b in bands.values()) + "</ul>")
    for n in notes:
        parts.append(f"<p class='warn'>{esc(n)}</p>")
    return parts


def _html_figures(written) -> list[str]:
    """A section a figure: its caption, the PNG or SVG shown, links to each format written."""
    esc = html.escape
    parts = []
    captions = {"irregularities": "Irregularities along the track", "residuals": "Sensor residuals",
                "indices": "Indices per section", "truth": "Estimate against the truth",
                "error_by_band": "Error by wavelength band"}
    for name, paths in written.items():
        parts.append(f"<h2>{captions.get(name, name)}</h2>")
        shown = next((p for p in paths if p.suffix in (".png", ".svg")), None)
        if shown is not None:
            parts.append(f"<img src='{esc(shown.name)}' alt='{esc(name)}'>")
        parts.append("<p>" + " · ".join(f"<a href='{esc(p.name)}'>{esc(p.suffix[1:].upper())}</a>" for p in paths)
                     + "</p>")
    return parts


def _html_indices(rows, lim) -> list[str]:
    """The indices per section and channel, in mm, with the band each is evaluated in."""
    a, b = lim.wavelength_band
    parts = [f"<h2>Indices (mm)</h2><p>Alignment and vertical profile band-passed to {a:g}–{b:g} m (EN 13848's "
             f"D1 band at 1:{lim.scale:g}); cross level and gauge unfiltered.</p>"
             "<table><tr><th>section</th><th>s (m)</th><th>irregularity</th><th>band (m)</th>"
             "<th>std</th><th>|peak|</th><th>at s (m)</th><th>std over limit</th></tr>"]
    for r in rows:
        flag = "" if r["std_exceeds"] is None else ("yes" if r["std_exceeds"] else "no")
        part = "" if r["coverage"] > 0.99 else f" ({100 * r['coverage']:.0f} % of a section)"
        band = f"{a:g}–{b:g}" if r["irregularity"] in BAND_PASSED else "unfiltered"
        cell = "<td class='warn'>" if r["std_exceeds"] else "<td>"
        parts.append(f"<tr><td>{r['section']}</td><td>{r['start']:.2f}-{r['end']:.2f}{part}</td>"
                     f"<td>{r['irregularity']}</td><td>{band}</td><td>{1e3 * r['std']:.3f}</td>"
                     f"<td>{1e3 * abs(r['peak']):.3f}</td><td>{r['peak_position']:.2f}</td>"
                     f"{cell}{flag}</td></tr>")
    parts.append("</table><p><a href='indices.csv'>indices.csv</a></p>")
    return parts


def _html_exceedances(over, lim, summary) -> list[str]:
    """The stretches over a limit, counted by level and coloured by it, each with the probability that it truly
    exceeds its limit; or why there are none."""
    parts = ["<h2>Exceedances</h2>"]
    if not any(lim.limits.values()):
        parts.append("<p>No limits set (pass a limits file: --limits).</p>")
    elif not over:
        parts.append("<p>No value exceeds the limits.</p>")
    else:
        counts = summary["exceedance_counts"]
        parts.append("<p>" + ", ".join(f"<span class='{lv}'>{counts[lv]['total']} {lv}</span>" for lv in counts)
                     + " (an intervention stretch is counted at both levels: it exceeds the alert limit too). "
                     "P: probability, from the posterior σ at the peak, that the true value exceeds the limit.</p>")
        parts.append("<table><tr><th>irregularity</th><th>level</th><th>limit (mm)</th><th>from s (m)</th>"
                     "<th>to s (m)</th><th>peak (mm)</th><th>at s (m)</th><th>σ (mm)</th><th>P</th></tr>")
        for r in over:
            sd = "" if r.get("sigma") is None else f"{1e3 * r['sigma']:.3f}"
            pr = "" if r.get("probability") is None else f"{r['probability']:.2f}"
            parts.append(f"<tr class='{r['level']}'><td>{r['irregularity']}</td><td>{r['level']}</td>"
                         f"<td>{1e3 * r['limit']:.3g}</td><td>{r['start']:.2f}</td><td>{r['end']:.2f}</td>"
                         f"<td>{1e3 * r['peak']:.3f}</td><td>{r['peak_position']:.2f}</td><td>{sd}</td>"
                         f"<td>{pr}</td></tr>")
        parts.append("</table>")
    parts.append("<p><a href='exceedances.csv'>exceedances.csv</a></p>")
    return parts


def _html_bands(band_rows) -> list[str]:
    """The error by wavelength band (against the truth), when there is one."""
    parts = []
    if band_rows:
        parts.append("<h2>Error by band (mm)</h2><table><tr><th>band (m)</th><th>irregularity</th><th>RMS error</th>"
                     "<th>max error</th><th>truth RMS</th><th>correlation</th></tr>")
        for r in band_rows:
            parts.append(f"<tr><td>{r['band']}</td><td>{r['irregularity']}</td><td>{1e3 * r['rms']:.4f}</td>"
                         f"<td>{1e3 * r['max']:.4f}</td><td>{1e3 * r['truth_rms']:.4f}</td>"
                         f"<td>{r['correlation']:.3f}</td></tr>")
        parts.append("</table><p><a href='error_by_band.csv'>error_by_band.csv</a></p>")
    return parts
