"""What the scripts print: a progress line for long loops, and the list of files written.

``Progress`` redraws one line in place (carriage return) while a loop runs and
is silent when the stream is not a terminal, so that logs and pipes only get
the lines that matter; a long loop (``milestones``) prints there one plain
line per tenth of its steps instead, and its notes. ``WIDTH`` is the width that every printed line keeps to.
"""

import sys
import time

from flexlink.app.config import short

WIDTH = 100  # columns of every line the scripts print


class Progress:
    """A one-line progress bar: ``with Progress("trials", n) as bar: ... bar.update()``.

    Parameters
    ----------
    label : str
        What is counted, printed before the bar.
    total : int
        Number of steps; with 0 nothing is drawn.
    stream : file, optional
        Default ``sys.stderr``. Nothing is written unless it is a terminal
        (``isatty()``), or ``force`` is true.
    min_interval : float
        Seconds between redraws, so that a fast loop does not spend its time printing.
    milestones : bool
        Off a terminal, print one line each time another tenth of the steps is done (and the notes), so that
        a long loop is not silent in a pipe or a log.
    unit : str, optional
        What a step is (``"cells"``): the lines and the bar then add the steps a second and the time left at
        that rate.
    """

    def __init__(self, label, total, stream=None, force=False, min_interval=0.1, milestones=False, unit=None):
        self.label, self.total = label, max(int(total), 1)
        self.stream = sys.stderr if stream is None else stream
        self.tty = force or bool(getattr(self.stream, "isatty", lambda: False)())
        # nothing to count (total 0) draws nothing
        self.enabled = total > 0 and (self.tty or milestones)
        self.min_interval = min_interval
        self.count = 0
        self.unit = unit
        self._tenth = 0  # the tenths of the steps already printed (off a terminal)
        self._last = -1.0
        self._start = time.perf_counter()

    def __enter__(self):
        self._draw(force=True)
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def update(self, n=1, note=""):
        """Count ``n`` more steps and redraw when due (off a terminal: a line per tenth, with ``note``)."""
        self.count = min(self.count + n, self.total)
        if self.enabled and not self.tty:
            tenth = 10 * self.count // self.total
            if tenth > self._tenth:
                self._tenth = tenth
                elapsed = time.perf_counter() - self._start
                text = f"{self.label}: {self.count}/{self.total} ({100 * self.count / self.total:.0f} %) " \
                       f"after {elapsed:.1f} s" + self._rate(elapsed) + (f": {note}" if note else "")
                self._line(text)
            return
        self._draw(force=self.count == self.total)

    def _rate(self, elapsed):
        """``, 8.4 cells/s, 3 min 20 s left`` (nothing without a unit, or before any step is done)."""
        if self.unit is None or self.count == 0 or elapsed <= 0:
            return ""
        rate = self.count / elapsed
        return f", {rate:.3g} {self.unit}/s, {duration((self.total - self.count) / rate)} left"

    def note(self, text):
        """A line of its own: above the bar on a terminal, as it is off one."""
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r" + " " * (WIDTH + 1) + "\r")
        self._line(text)
        if self.tty:
            self._draw(force=True)

    def _line(self, text):
        self.stream.write(text[:WIDTH] + "\n")
        self.stream.flush()

    def _draw(self, force=False):
        if not (self.enabled and self.tty):
            return
        now = time.perf_counter()
        if not force and now - self._last < self.min_interval:
            return
        self._last = now
        fraction = self.count / self.total
        width = 30
        filled = int(round(width * fraction))
        text = (f"\r{self.label}: [{'#' * filled}{'.' * (width - filled)}] {self.count}/{self.total} "
                f"{100 * fraction:3.0f} % {now - self._start:6.1f} s" + self._rate(now - self._start))
        self.stream.write(text[: WIDTH + 1])
        self.stream.flush()

    def close(self):
        """Finish the line (only when something was drawn)."""
        if self.enabled and self.tty:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
        self.enabled = False


def duration(seconds):
    """``45 s``, ``3 min 20 s`` or ``2 h 5 min``."""
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60} min"


def files_written(paths, log=print):
    """Print ``wrote N files:`` and one path per line (relative paths as given)."""
    paths = [str(p) for p in paths]
    log(f"wrote {len(paths)} file{'s' if len(paths) != 1 else ''}:")
    for p in paths:
        log(f"  {p}")


def config_line(cfg, task):
    """One short line: the fingerprint of ``task``'s slice (``"all"``: the whole run's) and what differs
    from the defaults. A task's fingerprint covers only what it depends on, so it differs from the run's."""
    diffs = cfg.differences(task)
    whose = "" if task == "all" else f"{task} "
    head, tail = f"{whose}config {cfg.fingerprint(task)[:8]}: ", f" (set {cfg.param_set}, dt = {cfg.dt:g} s)"
    items = [f"{k}={short(v)}" for k, v in diffs] or ["defaults"]
    room = WIDTH - len(head) - len(tail)
    text = ", ".join(items)
    while len(text) > room and len(items) > 1:
        items = items[:-1]
        text = ", ".join(items) + f", +{len(diffs) - len(items)} more"
    return head + text[:room] + tail
