"""The explorer in a real headless Chromium (Debian's chromium and chromium-driver, through Selenium): it
loads without a console error, a change of a field re-solves and shows the command line's numbers, a bad
value shows the command line's message and keeps the last good result, a new model says what is being done,
the arm plays, an old answer is never drawn, the exports. One browser and one server per module, in one
worker process (xdist group; test_browser_views.py is another, so that two workers share them); each test
opens the page afresh."""

import base64
import threading

import pytest
from browsing import (
    OUTPUTS,
    PLOTS,
    START,
    browser,
    command_line,
    explorer,
    page,
)

from benchmarks import headless
from flexlink.app import config
from flexlink.explorer import fields

pytestmark = pytest.mark.xdist_group("explorer-browser")
__all__ = ["browser", "command_line", "explorer", "page"]  # the fixtures, imported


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
