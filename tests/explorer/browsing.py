"""Fixtures and helpers of the explorer's browser tests (imported by them; a conftest.py here would shadow
tests/conftest.py): one headless Chromium and one explorer per module, a page opened afresh for each test,
the command line's J for some arguments, and the scripts that read the page."""

import numpy as np
import pytest
from served import running

import main_task2
from benchmarks import headless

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
