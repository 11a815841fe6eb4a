"""Issue 22: the interactive survey view, checked in a real headless browser (Debian's Chromium via Selenium).

The page is built from a synthetic 2 km estimate (1 cm grid, 200 000 points a trace) with a known dip, limits
and σ, so that the test is fast and its numbers known: the page must load from file:// with no console error,
draw every trace, keep the dip's depth in its decimated view, change its x range on a wheel zoom and then show
the window at full resolution, switch to the band-passed traces, and jump to an exceedance from its table row.
"""

import contextlib
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from auscultador.report.filing import annotate_exceedances, exceedance_probability
from auscultador.report.indices import SurveyLimits, exceedances
from auscultador.report.survey_view import VIEW_POINTS, decimate, survey_view_html

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = ("chromium", "chromium-browser")
DIP_AT, DIP_DEPTH = 1234.5, -2.5e-3


def _browser_paths():
    browser = next((shutil.which(b) for b in CHROMIUM if shutil.which(b)), None)
    driver = shutil.which("chromedriver")
    if browser is None or driver is None:
        pytest.fail("the survey view's test needs Debian's chromium and chromium-driver "
                    "(apt-get install chromium chromium-driver; .ci/run installs them)")
    return browser, driver


@pytest.fixture(scope="module")
def survey_page(tmp_path_factory):
    """A 2 km survey view written to a file: (path, s, irregularities)."""
    s = np.arange(0.0, 2000.0, 0.01)
    rng = np.random.default_rng(3)
    irr = 0.3e-3 * np.column_stack([np.sin(2 * np.pi * s / L) for L in (1.1, 3.3, 0.7, 1.7)])
    irr += 1e-5 * rng.standard_normal(irr.shape)
    irr[:, 0] += DIP_DEPTH * np.exp(-0.5 * ((s - DIP_AT) / 0.12) ** 2)     # a 0.3 m wide dip, one pixel wide
    sigma = {n: np.full(len(s), 8e-5) for n in ("alignment", "cross_level", "gauge", "vertical")}
    sigma["alignment_0.3_2.5m"] = np.full(len(s), 5e-5)
    lim = SurveyLimits.load(ROOT / "models" / "survey_limits_example.toml")
    over = annotate_exceedances(exceedances(s, irr, lim), s, {"alignment": sigma["alignment_0.3_2.5m"]})
    design = np.zeros((201, 6))
    design[:, 0] = np.linspace(-1.0, 2001.0, 201)
    design[:, 4] = np.where((design[:, 0] > 500) & (design[:, 0] < 900), 1 / 20.0, 0.0)
    path = tmp_path_factory.mktemp("view") / "survey.html"
    path.write_text(survey_view_html(s, irr, sigma=sigma, limits=lim, exceedances=over, design=design,
                                     speed=(s, np.full(len(s), 1.0)), header_html="<h1>Synthetic survey</h1>"),
                    encoding="utf-8")
    return path, s, irr, over


@contextlib.contextmanager
def chromium_driver():
    """A headless Chromium (Debian's, through its chromedriver: nothing downloaded) with its console logged."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    binary, driver = _browser_paths()
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,3200"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    d = webdriver.Chrome(service=Service(driver), options=opts)
    try:
        yield d
    finally:
        d.quit()


@pytest.fixture(scope="module")
def browser():
    with chromium_driver() as d:
        yield d


@pytest.fixture(scope="module")
def opened(browser, survey_page):
    """The browser with the 2 km page loaded once (a 10 MB page: each test restores what it changes)."""
    _open(browser, survey_page[0])
    return browser


def _open(browser, path: Path) -> None:
    browser.get(path.as_uri())
    for _ in range(200):
        if browser.execute_script("return !!(window.Bokeh && Bokeh.documents.length && "
                                  "Bokeh.documents[0].get_model_by_name('irr_alignment') && "
                                  "document.querySelector('.bk-Canvas, canvas, .bk-Figure') !== null)"):
            break
        time.sleep(0.1)
    time.sleep(0.5)


_RENDERERS_JS = """
const out = {};
for (const m of Bokeh.documents[0].all_models) {
  if (m.type !== 'GlyphRenderer' || !m.name) continue;
  const d = m.data_source.data, g = m.glyph;
  const xs = d[g.x && g.x.field ? g.x.field : 'x'] || [];
  const yf = (g.y && g.y.field) || (g.y1 && g.y1.field);
  const ys = yf ? Array.from(d[yf] || []) : [];
  out[m.name] = {visible: m.visible, n: xs.length, finite: ys.filter(Number.isFinite).length,
                 ymin: Math.min(...ys.filter(Number.isFinite)), ymax: Math.max(...ys.filter(Number.isFinite))};
}
return out;
"""


# every element matching a selector, through Bokeh's nested shadow roots
_DEEP_JS = """
const deep = (sel) => { const out = [];
  const walk = (root) => { out.push(...root.querySelectorAll(sel));
    for (const e of root.querySelectorAll('*')) if (e.shadowRoot) walk(e.shadowRoot); };
  walk(document); return out; };
"""


def _x_range(browser):
    return browser.execute_script("const r = Bokeh.documents[0].get_model_by_name('irr_alignment').x_range;"
                                  "return [r.start, r.end];")


def _wait_redraw(browser, before: int) -> None:
    for _ in range(100):
        if (browser.execute_script("return window.auscultadorRedraws || 0") or 0) > before:
            return
        time.sleep(0.05)
    raise AssertionError("the view was not re-decimated after the range changed")


def test_decimation_keeps_every_peak():
    x = np.linspace(0, 100, 100_001)
    y = np.sin(x)
    y[54_321] = -5.0
    sig = np.full_like(x, 0.1)
    out = decimate(x, {"y": y, "sig": sig}, bands=(("y", "sig"),), buckets=500)
    assert len(out["x"]) == 1000 and np.all(np.diff(out["x"]) >= 0)
    assert out["y"].min() == -5.0 and np.isclose(out["y"].max(), y.max())
    assert np.isclose(out["y_band_lo"].min(), -5.2) and np.isclose(out["y_band_hi"].max(), y.max() + 0.2)
    short = decimate(x[:800], {"y": y[:800]}, buckets=500)
    assert np.array_equal(short["y"], y[:800])


def test_exceedance_probability():
    assert exceedance_probability(1.5e-3, 1.0e-3, None) is None
    assert exceedance_probability(1.0e-3, 1.0e-3, 1e-4) == pytest.approx(0.5, abs=1e-6)
    assert exceedance_probability(-1.3e-3, 1.0e-3, 1e-4) > 0.998
    assert exceedance_probability(0.7e-3, 1.0e-3, 1e-4) < 0.002


def test_page_loads_offline_and_draws_every_trace(opened, survey_page):
    browser = opened
    path, s, irr, over = survey_page
    text = path.read_text(encoding="utf-8")
    assert "cdn.bokeh.org" not in text and "<script src=" not in text    # inlined: works from file:// offline
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert not errors, errors
    traces = browser.execute_script(_RENDERERS_JS)
    names = {f"trace_{n}{suffix}" for n in ("alignment", "cross_level", "gauge", "vertical") for suffix in ("", "_bp")}
    names |= {"trace_alignment_band", "trace_alignment_bp_band", "trace_rho_h", "trace_rho_v", "trace_speed"}
    assert names <= set(traces), sorted(names - set(traces))
    for name, t in traces.items():
        if name.startswith("trace_"):
            assert 0 < t["n"] <= 2 * VIEW_POINTS and t["finite"] == t["n"], (name, t)
    # the decimated view keeps the dip's depth (a 0.3 m dip on 2 km: one pixel, not lost)
    assert traces["trace_alignment"]["ymin"] == pytest.approx(1e3 * irr[:, 0].min(), rel=1e-5)
    assert traces["trace_alignment"]["visible"] and not traces["trace_alignment_bp"]["visible"]
    # the dip exceeds both limits: one marker each, on the alignment plot
    assert [r["level"] for r in over] == ["alert", "intervention"]
    assert all(r["peak_position"] == pytest.approx(DIP_AT) and r["probability"] > 0.5 for r in over)
    assert traces["exceedances_alignment"]["n"] == len(over)
    # every figure's canvas is drawn on (not blank)
    drawn = browser.execute_script(_DEEP_JS + """
        return deep('canvas').filter(c => c.width > 300 && c.height > 100).map(c => {
          const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
          let k = 0; for (let i = 0; i < d.length; i += 4 * 7) if (d[i + 3] > 0 && d[i] < 200) k++; return k; });""")
    # each figure has a primary canvas and an overlay one (empty until a tool draws on it): six figures here
    assert sum(k > 100 for k in drawn) == 6, drawn


def test_zoom_changes_range_and_shows_full_resolution(opened, survey_page):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin

    browser = opened
    path, s, irr, _ = survey_page
    x0 = _x_range(browser)
    assert x0 == pytest.approx([s[0], s[-1]])
    fig = browser.execute_script("const v = Bokeh.index; for (const id in v) { for (const c of v[id].child_views "
                                 "|| []) { if (c.model.name === 'irr_alignment') return c.el; } } return null;")
    assert fig is not None
    before = browser.execute_script("return window.auscultadorRedraws || 0")
    ActionChains(browser).scroll_from_origin(ScrollOrigin.from_element(fig), 0, -400).perform()
    _wait_redraw(browser, before)
    x1 = _x_range(browser)
    assert x1[1] - x1[0] < 0.9 * (x0[1] - x0[0]), (x0, x1)
    # zoom in programmatically to 10 m around the dip: the view is the full-resolution data there
    before = browser.execute_script("return window.auscultadorRedraws || 0")
    browser.execute_script(f"const r = Bokeh.documents[0].get_model_by_name('irr_alignment').x_range;"
                           f"r.setv({{start: {DIP_AT - 5}, end: {DIP_AT + 5}}});")
    _wait_redraw(browser, before)
    view = browser.execute_script("const d = Bokeh.documents[0].get_model_by_name('trace_alignment').data_source.data;"
                                  "return [Array.from(d.x), Array.from(d.alignment)];")
    vx, vy = np.array(view[0]), np.array(view[1])
    inside = (vx >= DIP_AT - 5) & (vx <= DIP_AT + 5)
    assert inside.sum() >= 1000 and np.allclose(np.diff(vx[inside]), 0.01, atol=1e-6)
    k = np.searchsorted(s, vx[inside][0])
    assert np.allclose(vy[inside], 1e3 * irr[k:k + inside.sum(), 0], atol=1e-6)
    _reset(browser, s)


def _reset(browser, s) -> None:
    before = browser.execute_script("return window.auscultadorRedraws || 0")
    browser.execute_script(f"Bokeh.documents[0].get_model_by_name('irr_alignment').x_range.setv("
                           f"{{start: {s[0]}, end: {s[-1]}}});")
    _wait_redraw(browser, before)


def test_switch_and_table_jump(opened, survey_page):
    browser = opened
    path, s, irr, over = survey_page
    browser.execute_script("Bokeh.documents[0].get_model_by_name('filter_switch').active = 1;")
    traces = browser.execute_script(_RENDERERS_JS)
    assert traces["trace_alignment_bp"]["visible"] and not traces["trace_alignment"]["visible"]
    assert traces["trace_alignment_bp_band"]["visible"]
    # a click on the exceedance's row zooms to its stretch
    rows = browser.execute_script(_DEEP_JS + "return deep('.slick-row');")
    assert len(rows) == len(over)
    rows[-1].find_elements("css selector", ".slick-cell")[1].click()
    time.sleep(0.3)
    r = over[-1]
    x = _x_range(browser)
    assert x[0] < r["start"] and x[1] > r["end"] and x[1] - x[0] < 20, (x, r)
    browser.execute_script("Bokeh.documents[0].get_model_by_name('filter_switch').active = 0;")
    _reset(browser, s)
