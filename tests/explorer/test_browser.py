"""The explorer in a real headless Chromium (Debian's chromium and chromium-driver, through Selenium): it
loads without a console error, a change of a field re-solves and shows the command line's numbers, a bad
value shows the command line's message and keeps the last good result, the arm plays. One browser and one
server per module, in one worker process (xdist group); each test opens the page afresh."""

import base64

import numpy as np
import pytest
from served import running

import main_task2
from flexlink.app import config
from flexlink.explorer import fields, headless

pytestmark = pytest.mark.xdist_group("explorer-browser")
START = "?task2.T=8"  # a short horizon (1,600 steps) keeps the tests quick; the others are the defaults
OUTPUTS = ("J", "iterations", "status", "solve-ms", "tracking-status", "max-error", "tail-error", "violation")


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


def test_changing_k_re_solves(page, command_line):
    page.open("?task2.T=10")
    before = page.value("J")
    seq, _ = page.type("params.k", "0.8")
    assert page.value("J") != before
    assert float(page.value("J")) == pytest.approx(command_line("--T", "10", "--params", "k=0.8"), rel=1e-9)
    assert page.element("tracking-status").get_attribute("data-seq") == str(seq)


def test_an_invalid_value_shows_its_message_and_keeps_the_last_good_result(page):
    page.open("?task2.T=10")
    good = {name: page.value(name) for name in OUTPUTS}
    plot = page.driver.execute_script("return window.explorer.pngs().positions")
    _, what = page.type("task2.T", "-1")
    assert what == "error"
    error = page.element("error:task2.T")
    assert error.is_displayed() and error.text == "--T: task2.T must be > 0, got -1.0"
    assert {name: page.value(name) for name in OUTPUTS} == good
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
    cursor = "return document.querySelector('[data-testid=\"chart-positions\"] canvas.overlay').toDataURL()"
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
    assert page.driver.execute_script(f"return window.explorer.state.changes[{seq - 1}]").keys() == {"start"}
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
    assert set(pngs) == {"arm", "positions", "velocities", "cost", "errors", "torque"}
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
