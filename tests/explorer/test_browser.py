"""The explorer in a real headless Chromium (Debian's chromium and chromium-driver, through Selenium): it
loads without a console error, a change of a field re-solves and shows the command line's numbers, a bad
value shows the command line's message and keeps the last good result, the arm plays; every plot is a uPlot
that reads out, zooms together, hides a series and draws a pinned run; the reasons, the history and the
layout at four window sizes. One browser and one server per module, in one worker process (xdist group);
each test opens the page afresh."""

import base64
import json
import threading

import numpy as np
import pytest
from selenium.webdriver.common.action_chains import ActionChains
from served import running

import main_task2
from benchmarks import headless
from flexlink.app import config
from flexlink.explorer import fields

pytestmark = pytest.mark.xdist_group("explorer-browser")
START = "?task2.T=8"  # a short horizon (1,600 steps) keeps the tests quick; the others are the defaults
T8 = 7.995  # its last sample [s]
OUTPUTS = ("J", "iterations", "status", "solve-ms", "tracking-status", "max-error", "tail-error", "violation")
PLOTS = ("positions", "velocities", "cost", "error", "torque")
TIME_PLOTS = ("positions", "velocities", "error", "torque")
SIZES = ((800, 900), (1280, 800), (1400, 1000), (1920, 1080))
# Every plot's uPlot instances, by plot: [[{labels, shown, n}, ...], ...]
PANELS = """const out = {};
for (const [id, plot] of Object.entries(window.explorer.plots())) {
  out[id] = plot.panels.map(p => ({uplot: typeof p.u.setScale === "function" && p.u.root.classList.contains("uplot")
    && p.u.root.parentNode === p.el, labels: p.u.series.slice(1).map(s => s.label),
    shown: p.u.series.slice(1).map(s => s.show), finite: p.u.data.slice(1).map(d => Array.from(d).some(
      v => v !== null && Number.isFinite(v)))}));
}
return out;"""
READOUT = """const u = window.explorer.plots().positions.panels[0].u;
return [u.cursor.idx, u.data[0][u.cursor.idx], [...u.root.querySelectorAll('.u-legend .u-series')]
  .map(r => [r.querySelector('.u-label').textContent, r.querySelector('.u-value').textContent])];"""
SHOWN = """return [...arguments[0]].map(id => { const p = window.explorer.plots()[id];
  return [id, p.visible, p.panels.map(q => [q.u.scales.x.min, q.u.scales.x.max])]; });"""
LEGEND_ENTRY = '//*[@data-testid="panel-{panel}"]//tr[contains(@class, "u-series")][.//div[text()="{label}"]]/th'
ONE_ROW = """const boxes = [...document.querySelectorAll('header > *')].filter(e => e.offsetParent !== null)
  .map(e => e.getBoundingClientRect());
return Math.max(...boxes.map(b => b.top)) < Math.min(...boxes.map(b => b.bottom));"""
RANGE = """return [...arguments[0]].map(id => { const el = document.querySelector(`[data-testid="plot-${id}"]`);
  return [Number(el.dataset.xmin), Number(el.dataset.xmax)]; });"""
# The elements whose text must never be cut: titles, labels, legend entries, header labels, buttons.
CUT = """return [...document.querySelectorAll('h1, h3, legend, label, dt, .u-legend th, button, #progress, .reason')]
  .filter(e => e.offsetParent !== null && e.scrollWidth > e.clientWidth + 1)
  .map(e => e.tagName + ' ' + e.textContent.slice(0, 40) + ': ' + e.scrollWidth + ' > ' + e.clientWidth);"""


@pytest.fixture(scope="module")
def browser():
    try:
        headless.find()
    except LookupError as err:
        pytest.skip(f"no browser for the explorer's browser tests: {err}")
    with headless.chromium() as driver:
        yield driver


@pytest.fixture(scope="module")
def explorer():
    yield from running()


@pytest.fixture
def page(browser, explorer):
    page = headless.Page(browser, explorer.url)
    browser.get("about:blank")
    page.console_errors()  # what an earlier test left
    return page


@pytest.fixture(scope="module")
def command_line(tmp_path_factory):
    """``J*`` of ``main_task2.py`` for some arguments (each run once)."""
    cache = {}

    def J(*args):
        if args not in cache:
            results = tmp_path_factory.mktemp("results")
            assert main_task2.main([*args, "--no-plots", "--results", str(results)]) == 0
            (path,) = results.rglob("task2.npz")
            cache[args] = float(np.load(path)["cost_history"][-1])
        return cache[args]

    return J


def over(page, plot, panel=0):
    """The element of a plot's panel that takes the mouse (uPlot's ``over``)."""
    return page.driver.find_element("css selector", f'[data-testid="panel-{plot}-{panel}"] .u-over')


def test_the_page_loads_with_no_console_error_and_every_field_and_output(page, command_line, tmp_path,
                                                                          record_property):
    """A screenshot is saved with the test's output (the ``screenshot`` property)."""
    page.open(START)
    assert page.console_errors() == []
    ids = page.driver.execute_script(
        "return [...document.querySelectorAll('input, select')].map(e => e.dataset.testid)")
    assert set(fields.FIELDS) <= set(ids)
    assert all(page.value(name) != "" for name in OUTPUTS)
    assert float(page.value("J")) == pytest.approx(command_line("--T", "8"), rel=1e-9)
    assert page.value("status") == "converged" and page.value("tracking-status") != ""
    assert page.element("J-samples").text == "Σ over 1600 samples"  # J is a sum over the samples
    path = page.screenshot(tmp_path / "explorer.png")
    record_property("screenshot", str(path))
    assert path.stat().st_size > 20_000


def test_the_plots_are_uplots_that_read_out_zoom_together_and_hide_a_series(page):
    """One page: every plot is a uPlot with its time range; a hover over the middle of the positions reads
    out the values there; a drag across half the time axis narrows every time plot, a double-click restores
    them, a click moves the arm to its time; a click on a legend entry hides its series."""
    page.open(START)
    js = page.driver.execute_script
    panels = js(PANELS)
    assert set(PLOTS) <= set(panels)
    for plot in PLOTS:
        assert panels[plot] and all(p["uplot"] for p in panels[plot]), plot
    for xmin, xmax in js(RANGE, TIME_PLOTS):
        assert xmin == 0 and xmax == pytest.approx(T8)
    labels = [label for p in panels["torque"] for label in p["labels"]]
    assert {"a bound active", "lower bound -1.5 N m", "upper bound 15 N m"} <= set(labels)  # bands and lines
    assert any(label.startswith("settle window") for p in panels["error"] for label in p["labels"])

    target = over(page, "positions")
    ActionChains(page.driver).move_to_element(target).perform()
    js("return new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    idx, t, rows = js(READOUT)
    assert idx is not None and t == pytest.approx(T8 / 2, abs=0.05)  # the middle of the time axis
    values = dict(rows)
    assert float(values["t [s]"]) == pytest.approx(t, rel=1e-4)
    x0 = js(f"return window.explorer.state.view.task2.a.x0[{idx}]")
    assert float(values["optimal"]) == pytest.approx(x0, rel=1e-4, abs=1e-6)
    assert float(values["reference"]) == pytest.approx(js(f"return window.explorer.state.view.task2.a.ref0[{idx}]"),
                                                       rel=1e-4, abs=1e-6)

    width = target.size["width"]
    ActionChains(page.driver).move_to_element_with_offset(target, -width // 4, 0).click_and_hold() \
        .move_by_offset(width // 2, 0).release().perform()
    pixel = T8 / width
    for xmin, xmax in js(RANGE, TIME_PLOTS):
        assert xmin == pytest.approx(T8 / 4, abs=3 * pixel) and xmax == pytest.approx(3 * T8 / 4, abs=3 * pixel)
    js("return new Promise(r => { let n = 10; const f = () => --n ? requestAnimationFrame(f) : r(); f(); })")
    for plot, visible, scales in js(SHOWN, TIME_PLOTS):  # those on screen have redrawn to that range
        assert not visible or all(s == pytest.approx(js(RANGE, [plot])[0]) for s in scales), plot
    assert js(RANGE, ["cost"])[0][0] == 0  # the iterations are not time
    ActionChains(page.driver).double_click(target).perform()
    for xmin, xmax in js(RANGE, TIME_PLOTS):
        assert xmin == 0 and xmax == pytest.approx(T8)
    ActionChains(page.driver).move_to_element_with_offset(target, width // 4, 0).click().perform()
    assert float(page.value("time")) == pytest.approx(3 * T8 / 4, abs=3 * pixel)  # a click seeks the arm

    before = js("return window.explorer.plots().positions.png()")
    entry = page.driver.find_element("xpath", LEGEND_ENTRY.format(panel="positions-0", label="optimal"))
    entry.click()
    shown = dict(zip(*(js(PANELS)["positions"][0][k] for k in ("labels", "shown"))))
    assert shown["optimal"] is False and shown["reference"] is True
    assert "u-off" in entry.find_element("xpath", "..").get_attribute("class")
    assert js("return window.explorer.plots().positions.png()") != before
    assert page.console_errors() == []


def test_pin_a_run_change_R_then_back_and_forward(page, command_line):
    """Pin, then R = 10: every plot draws the pinned series and the header shows both J; Back restores the
    previous J (from the cache), Forward the next."""
    page.open(START)
    J0 = page.value("J")
    page.element("pin").click()
    page.type("task2.R", "10")
    panels = page.driver.execute_script(PANELS)
    for plot in PLOTS:
        pinned = [(p, i) for p in panels[plot] for i, label in enumerate(p["labels"]) if label.startswith("pinned")]
        assert pinned and all(p["finite"][i] for p, i in pinned), plot
    J1 = page.value("J")
    assert page.value("pinned-J") == J0 and float(J1) == pytest.approx(command_line("--T", "8", "--R", "10"), rel=1e-9)
    delta = float(page.element("pinned-J").get_attribute("data-delta"))
    assert delta == pytest.approx(float(J1) - float(J0), rel=1e-12)
    assert page.element("pinned-J").is_displayed() and page.element("pinned-tracking-status").is_displayed()
    page.element("unpin").click()
    assert not page.element("pinned-J").is_displayed()
    assert "task2.R=10" in page.driver.current_url
    for step, J, R in ((page.driver.back, J0, ""), (page.driver.forward, J1, "10")):
        before = page.seq()
        step()
        page.wait(after=before)
        assert page.value("J") == J and page.element("task2.R").get_attribute("value") == R
        assert page.element("solve-ms").text.endswith("(cached)")  # from the server's cache


@pytest.mark.slow
def test_reset_returns_every_setting_to_its_default(page, command_line):
    page.open(START + "&task2.R=2&overlay=tvlqr")
    before = page.seq()
    page.element("reset").click()
    page.wait(after=before)
    assert page.element("task2.T").get_attribute("value") == "" and "task2" not in page.driver.current_url
    assert not page.element("overlay-tvlqr").is_selected()
    assert float(page.value("J")) == pytest.approx(command_line(), rel=1e-9)


def test_a_lost_loop_says_why_and_the_nmpc_has_its_own_legend_entry(page):
    """At 4 x delta the LTV MPC is lost, and its reason is the command line's; the non-linear MPC's line has
    its entry in the tracking error's legend."""
    delta = ",".join(f"{4 * v:g}" for v in config.REPORT_PERTURBATIONS["task4"])
    page.open(START + "&tracking.perturbation=" + delta)
    assert page.value("tracking-status") == "lost"
    reason = page.element("tracking-reason")
    assert reason.is_displayed() and "is not below half the initial error" in reason.text
    page.choose("tracker", "nmpc")
    label = next(t.label for t in fields.TRACKERS if t.name == "nmpc")
    assert label in page.driver.execute_script(PANELS)["error"][0]["labels"]
    status = page.value("tracking-status")
    assert reason.is_displayed() == (status != "settled")


def test_the_layout_holds_at_every_size(page, browser):
    """At each size: no horizontal scroll and no title or label cut; from 1280 px the header in one row and a
    plot above the fold; below 1000 px the settings beside the results, each scrolling on its own. A run is
    pinned: its numbers are in the header too. Then the introduction closes and a field's help opens."""
    page.open(START)
    page.element("pin").click()
    js = page.driver.execute_script
    try:
        for width, height in SIZES:
            headless.viewport(browser, width, height)
            js("return new Promise(r => setTimeout(r, 120))")  # the plots follow their containers' sizes
            assert js("return document.documentElement.scrollWidth <= innerWidth"), (width, height)
            assert js(CUT) == [], (width, height)
            if width >= 1280:
                assert js(ONE_ROW), width
                assert js("return document.querySelector('[data-testid=\"plot-positions\"] .uplot')"
                          ".getBoundingClientRect().top < innerHeight - 100")  # a plot above the fold
            else:
                settings, results = (js(f"return document.querySelector('{s}').getBoundingClientRect().toJSON()")
                                     for s in ("#settings-panel", "#results"))
                assert settings["right"] <= results["left"] + 1 and results["width"] >= 400
                assert settings["bottom"] <= height + 1 and results["bottom"] <= height + 1
    finally:
        browser.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})
    # the introduction can be closed (and is remembered), and a field says what it is
    if not page.element("intro").is_displayed():
        page.element("help").click()
    assert page.element("intro").is_displayed()
    page.element("intro-close").click()
    assert not page.element("intro").is_displayed()
    assert page.driver.execute_script("return localStorage.getItem('flexlink.intro')") == "closed"
    page.element("help").click()
    assert page.element("intro").is_displayed()
    page.element("help-task2.R").click()
    help_text = page.element("helptext-task2.R")
    assert help_text.is_displayed() and "[per (N m)²]" in help_text.text and "Raising it" in help_text.text
    link = help_text.find_element("css selector", "a").get_attribute("href")
    assert link.endswith("/docs/model#the-optimal-control-problem-tasks-1-and-2")


@pytest.mark.slow
def test_task1_the_trials_and_the_pulse_are_in_the_page(page):
    page.open(START + "&task1.T=8&task1_compare.T=5&show=task1&tracking.trials=4&tracking.pulse=true")
    page.wait_for("return !!window.explorer.state.changes[window.explorer.state.seq].done")
    panels = page.driver.execute_script(PANELS)
    for plot in ("task1", "trials", "pulse"):
        assert panels.get(plot) and all(p["uplot"] for p in panels[plot]), plot
    cases = json.loads(page.element("summary-task1").get_attribute("data-value"))
    assert len(cases) == 2 and all(isinstance(J, float) for J in cases)
    rates = json.loads(page.element("summary-trials").get_attribute("data-value"))
    assert len(rates) == 2 and all(0 <= r <= 1 for r in rates)  # the TV-LQR with the MPC's weights, the MPC
    assert len(json.loads(page.element("summary-pulse").get_attribute("data-value"))) == 2
    assert "show=task1" in page.driver.current_url


def test_changing_T_to_10_shows_the_command_lines_J(page, command_line):
    page.open(START)
    seq, what = page.type("task2.T", "10")
    assert what == "tracking"
    assert float(page.value("J")) == pytest.approx(command_line("--T", "10"), rel=1e-9)
    assert page.element("J").get_attribute("data-seq") == str(seq)
    assert "task2.T=10" in page.driver.current_url
    assert page.console_errors() == []


def test_a_new_k_says_what_is_being_done_dims_the_stale_plots_and_re_solves(page, explorer, command_line):
    """A new parameter value while the solves wait (a job holds the worker): the progress line says that the
    model's kernels will be built, and the stale plots are dimmed; then the new J is the command line's, the
    plots are bright again and the line says how long it took."""
    page.open("?task2.T=10")
    before = page.value("J")
    gate = threading.Event()
    blocker = explorer.app.worker.submit(None, 0, gate.wait)
    try:
        page.element("params.k").send_keys(headless.CONTROL + "a" + headless.RELEASE + headless.BACKSPACE + "0.8"
                                           + headless.ENTER)
        page.wait_for("return document.querySelectorAll('.plot.pending').length >= 5")
        page.wait_for("return document.querySelector('#progress').textContent.includes('building')")
        assert page.element("progress").text.startswith("building the model's kernels for k = 0.8, about ")
        assert page.element("progress").get_attribute("data-state") == "working"
    finally:
        gate.set()
    blocker.result(10)
    page.wait_for("return !!window.explorer.state.changes[window.explorer.state.seq].done")
    assert page.value("J") != before
    assert float(page.value("J")) == pytest.approx(command_line("--T", "10", "--params", "k=0.8"), rel=1e-9)
    assert page.element("tracking-status").get_attribute("data-seq") == str(page.seq())
    assert not page.driver.find_elements("css selector", ".plot.pending")
    assert page.element("progress").text.startswith("done in ")


def test_an_invalid_value_shows_its_message_and_keeps_the_last_good_result(page):
    page.open("?task2.T=10")
    good = {name: page.value(name) for name in OUTPUTS if name != "solve-ms"}
    plot = page.driver.execute_script("return window.explorer.pngs().positions")
    _, what = page.type("task2.T", "-1")
    assert what == "error"
    error = page.element("error:task2.T")
    assert error.is_displayed() and error.text == "--T: task2.T must be > 0, got -1.0"
    assert {name: page.value(name) for name in OUTPUTS if name != "solve-ms"} == good
    assert page.driver.execute_script("return window.explorer.pngs().positions") == plot
    assert "task2.T=10" in page.driver.current_url  # the link still gives the last good result
    _, what = page.type("mpc.horizon", "many")
    assert page.element("error:mpc.horizon").text == "argument --horizon: --horizon must be an integer, got 'many'"
    _, what = page.type("task2.T", "10")  # corrected: the error goes, the results stay
    page.type("mpc.horizon", "")
    assert not page.element("error:task2.T").is_displayed() and page.value("J") == good["J"]


def test_the_arm_plays_and_the_cursor_moves_on_the_plots(page):
    page.open("?task2.T=10")
    js = page.driver.execute_script
    arm = js("return window.explorer.pngs().arm")
    cursor = "return document.querySelector('[data-testid=\"panel-positions-0\"] .time-cursor').style.transform"
    blank = js(cursor)
    page.element("play").click()
    js("return new Promise(r => setTimeout(r, 600))")
    assert js("return window.explorer.pngs().arm") != arm  # the canvas's pixels changed
    assert js(cursor) != blank
    assert float(page.value("time")) > 0 and js("return window.explorer.stats().frames") > 5
    page.element("play").click()  # pause
    paused = float(page.value("time"))
    js("return new Promise(r => setTimeout(r, 200))")
    assert float(page.value("time")) == paused


def test_an_answer_to_a_superseded_change_is_never_drawn(page, command_line):
    page.open("?task2.T=10")
    seq = page.driver.execute_script("""
        const field = document.querySelector('[data-testid="task2.T"]');
        for (const T of ["12", "11"]) { field.value = T; field.dispatchEvent(new Event("change")); }
        return window.explorer.state.seq;""")
    assert page.wait(after=seq - 1) == (seq, "tracking")
    assert set(page.driver.execute_script(f"return window.explorer.state.changes[{seq - 1}]")) <= {"start", "drawn"}
    assert float(page.value("J")) == pytest.approx(command_line("--T", "11"), rel=1e-9)
    assert page.element("J").get_attribute("data-seq") == str(seq)


@pytest.mark.slow
def test_a_link_reproduces_the_view_in_a_second_tab(page, browser):
    query = "?task2.T=10&mpc.horizon=30&tracking.perturbation=0.1,0.3,0,0"
    page.open(query)
    first = {name: page.value(name) for name in OUTPUTS if name != "solve-ms"}
    original = browser.current_window_handle
    browser.switch_to.new_window("tab")
    try:
        second = headless.Page(browser, page.url).open(query)
        assert {name: second.value(name) for name in OUTPUTS if name != "solve-ms"} == first
        second.type("task2.R", "2")
    finally:
        browser.close()
        browser.switch_to.window(original)
    assert {name: page.value(name) for name in OUTPUTS if name != "solve-ms"} == first


def test_export_gives_pngs_and_a_toml_file_for_config(page, tmp_path):
    page.open("?task2.T=10&mpc.terminal=dare")
    pngs = page.driver.execute_script("return window.explorer.pngs()")
    assert set(pngs) == {"arm", *PLOTS}
    for url in pngs.values():
        assert base64.b64decode(url.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    text = page.driver.execute_async_script("""
        const done = arguments[arguments.length - 1];
        fetch("/api/toml", {method: "POST", headers: {"Content-Type": "application/json"},
                            body: JSON.stringify({settings: window.explorer.state.applied})})
          .then(r => r.text()).then(done);""")
    path = tmp_path / "export.toml"
    path.write_text(text)
    expected = config.build([("task2.T", 10.0, "t"), ("mpc.terminal", "dare", "t")])
    assert config.build(toml=path).fingerprint("task4") == expected.fingerprint("task4")
    assert page.driver.execute_script("return window.explorer.state.applied") == {"task2.T": "10",
                                                                                   "mpc.terminal": "dare"}
