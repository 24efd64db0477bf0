"""Headless Chromium on the explorer's page: for its browser tests, its benchmark and its screenshots.

It lives beside the benchmarks, not in the ``flexlink`` package: nothing that runs the explorer imports
Selenium.

Debian's ``chromium`` and ``chromium-driver`` (``apt-get install chromium chromium-driver``), driven by
Selenium (``pip install selenium``, in requirements.txt). ``find`` locates them (``FLEXLINK_CHROMIUM`` and
``FLEXLINK_CHROMEDRIVER`` override the search); ``Page`` opens the explorer, types into its fields and
waits for its results. Nothing is downloaded: on this closed network the browser starts with a fresh
profile and without its background services.
"""

import contextlib
import os
import shutil
import tempfile
import time

from flexlink.base.files import atomic_write

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
DRIVERS = ("chromedriver",)
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
         "--hide-scrollbars")
INSTALL = "apt-get install chromium chromium-driver"
CONTROL, RELEASE, BACKSPACE, ENTER = "\ue009", "\ue000", "\ue003", "\ue007"  # WebDriver's keys


def _which(env, names):
    path = os.environ.get(env)
    if path:
        return path if os.access(path, os.X_OK) else None
    for name in names:
        found = shutil.which(name) or (f"/usr/bin/{name}" if os.access(f"/usr/bin/{name}", os.X_OK) else None)
        if found:
            return found
    return None


def find():
    """``(browser, driver)`` paths; raises ``LookupError`` saying what is missing and how to install it."""
    browser, driver = _which("FLEXLINK_CHROMIUM", BROWSERS), _which("FLEXLINK_CHROMEDRIVER", DRIVERS)
    missing = [name for name, path in (("Chromium", browser), ("ChromeDriver", driver)) if path is None]
    if missing:
        raise LookupError(f"no {' and no '.join(missing)} found: install them with `{INSTALL}` (Debian), "
                          f"or set FLEXLINK_CHROMIUM and FLEXLINK_CHROMEDRIVER")
    return browser, driver


@contextlib.contextmanager
def chromium(size=(1600, 1200)):
    """A headless Chromium (a Selenium ``WebDriver``) with a fresh profile, closed and removed on exit."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    browser, driver_path = find()
    with tempfile.TemporaryDirectory(prefix="flexlink-chromium-") as profile:
        options = webdriver.ChromeOptions()
        options.binary_location = browser
        for flag in FLAGS + (f"--window-size={size[0]},{size[1]}", f"--user-data-dir={profile}"):
            options.add_argument(flag)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        driver = webdriver.Chrome(service=Service(driver_path), options=options)
        try:
            yield driver
        finally:
            driver.quit()


# The latest change of the page, once its results are on screen or refused: (seq, what), else null.
_DONE = """const s = window.explorer && window.explorer.state;
if (!s || !s.changes[s.seq]) return null;
const c = s.changes[s.seq];
return c.tracking ? [s.seq, "tracking"] : c.error ? [s.seq, "error"] : null;"""


def viewport(driver, width, height):
    """Make the page's viewport exactly ``width`` x ``height`` CSS pixels (``innerWidth``, ``innerHeight``),
    whatever the window around it."""
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           dict(width=width, height=height, deviceScaleFactor=1, mobile=False))


class Page:
    """The explorer's page at ``url`` in ``driver``."""

    def __init__(self, driver, url):
        self.driver, self.url = driver, url

    def open(self, query="", timeout=60.0):
        """Load the page (``query``: ``?task2.T=10&...``) and wait for its first results; returns self."""
        self.driver.get(self.url + query)
        self.wait(timeout)
        return self

    def wait(self, timeout=60.0, after=0):
        """Wait until the latest change (a number above ``after``) is drawn or refused: ``(seq, what)``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            done = self.driver.execute_script(_DONE)
            if done and done[0] > after:
                return tuple(done)
            time.sleep(0.01)
        raise TimeoutError(f"the page drew no result within {timeout:g} s")

    def wait_for(self, script, timeout=60.0):
        """Wait until ``script`` (the body of a function) returns a true value; returns it."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = self.driver.execute_script(script)
            if value:
                return value
            time.sleep(0.01)
        raise TimeoutError(f"not true within {timeout:g} s: {script}")

    def seq(self):
        return int(self.driver.execute_script("return window.explorer.state.seq"))

    def element(self, testid):
        return self.driver.find_element("css selector", f'[data-testid="{testid}"]')

    def value(self, testid):
        """The ``data-value`` of an output."""
        return self.element(testid).get_attribute("data-value")

    def type(self, key, text, timeout=60.0):
        """Replace the text of the field ``key``, press Enter and wait: ``(seq, "tracking" | "error")``."""
        before = self.seq()
        # select all and type over it, as a user does (WebDriver's clear() would fire a change of its own)
        self.element(key).send_keys(CONTROL + "a" + RELEASE + BACKSPACE + text + ENTER)
        return self.wait(timeout, after=before)

    def choose(self, key, value, timeout=60.0):
        """Pick ``value`` in the select ``key`` and wait."""
        from selenium.webdriver.support.ui import Select

        before = self.seq()
        Select(self.element(key)).select_by_value(value)
        return self.wait(timeout, after=before)

    def console_errors(self):
        """The browser console's entries of level SEVERE since the last call."""
        return [e for e in self.driver.get_log("browser") if e.get("level") == "SEVERE"]

    def screenshot(self, path):
        """Write a PNG of the window to ``path`` (atomically)."""
        png = self.driver.get_screenshot_as_png()
        return atomic_write(path, lambda fh: fh.write(png))
