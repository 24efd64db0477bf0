"""The explorer's views in a real headless Chromium: every plot is a uPlot that reads out, zooms together,
hides a series and draws a pinned run; the reasons, the history, the layout at four window sizes, the
introduction and the help; Task 1, the trials and the pulse (slow). One browser and one server per module,
in a worker process of their own (xdist group), beside test_browser.py's."""

import json

import pytest
from browsing import (
    CUT,
    LEGEND_ENTRY,
    ONE_ROW,
    PANELS,
    PLOTS,
    RANGE,
    READOUT,
    SHOWN,
    SIZES,
    START,
    T8,
    TIME_PLOTS,
    browser,
    command_line,
    explorer,
    over,
    page,
)
from selenium.webdriver.common.action_chains import ActionChains

from benchmarks import headless
from flexlink.app import config
from flexlink.explorer import fields

pytestmark = pytest.mark.xdist_group("explorer-browser-views")
__all__ = ["browser", "command_line", "explorer", "page"]  # the fixtures, imported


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
    assert len(rates) >= 2 and all(0 <= r <= 1 for r in rates)  # the TV-LQR with the MPC's weights, the MPC, ...
    assert len(json.loads(page.element("summary-pulse").get_attribute("data-value"))) >= 2
    assert "show=task1" in page.driver.current_url
