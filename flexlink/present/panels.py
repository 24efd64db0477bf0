"""Helpers of the panels of several figures: the intervals where a bound is active, their marks, and zoomed
insets with their own axis labels."""

import numpy as np

from flexlink.present.style import BAND, FONT, PALETTE, STYLE, TIME_LABEL


def active_intervals(t, on):
    """``[(t_start, t_end)]`` of the steps where ``on`` (``Closed.bound_active``) holds."""
    edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
    dt = t[1] - t[0]
    return [(t[a], t[b - 1] + dt) for a, b in zip(edges[::2], edges[1::2])]


def bound_lines(ax, bounds, labels=True):
    """The torque bounds ``(u_min, u_max)`` as horizontal lines, labelled with their values (``labels``)."""
    for b, name in zip(bounds, ("u_min", "u_max")):
        ax.axhline(b, label=f"{name} = {b:g} N m" if labels else None, **STYLE["bound"])


def shade(ax, intervals, label=None):
    for i, (a, b) in enumerate(intervals):
        ax.axvspan(a, b, label=label if i == 0 else None, **BAND)


MARK_WIDTH = 0.01  # of the time axis: the narrowest mark of an interval with a bound active (0.12 s is 0.4 %)


def mark_active(ax, intervals, t_end, label=True):
    """The intervals with a bound active as a strip along the bottom of ``ax``, each at least ``MARK_WIDTH``
    of the axis wide so that a short one shows; the legend says when (a few) or how long in all (many)."""
    width = MARK_WIDTH * t_end
    total = sum(b - a for a, b in intervals)
    when = (" on " + ", ".join(f"[{a:.2f}, {b:.2f}] s" for a, b in intervals) if len(intervals) <= 3 else
            f" for {total:.2f} s in all")
    wide = f", marked at least {width:.2g} s wide" if any(b - a < width for a, b in intervals) else ""
    for i, (a, b) in enumerate(intervals):
        text = f"a bound is active{when}{wide}" if label and i == 0 else None
        ax.axvspan(a, max(b, a + width), ymin=0.0, ymax=0.07, color=PALETTE["purple"], alpha=0.85, linewidth=0,
                   label=text)


def zoom_window(intervals, t_end):
    """The start of a closed loop worth a closer look: the first second, or until shortly after the last
    interval with a bound active when that is later (at most 3 s)."""
    last = max((b for _, b in intervals), default=0.0)
    return 0.0, min(max(1.0, last + 0.3), 3.0, t_end)


def inset(ax, window, draw, where=(0.6, 0.24, 0.36, 0.42), ylabel=None):
    """A zoomed copy of ``ax`` on the time ``window`` in its corner, with its own axis labels (time in s,
    ``ylabel`` or the axes' own): ``draw(axes)`` draws the curves again; the value axis fits what is inside the
    window. Returns the inset axes."""
    zoom = ax.inset_axes(where)
    draw(zoom)
    zoom.set_xlim(*window)
    values = [line.get_ydata()[(line.get_xdata() >= window[0]) & (line.get_xdata() <= window[1])]
              for line in zoom.get_lines() if len(np.atleast_1d(line.get_xdata())) > 2]
    values = np.concatenate([v[np.isfinite(v)] for v in values if len(v)]) if values else np.array([])
    if len(values):
        lo, hi = values.min(), values.max()
        pad = 0.12 * (hi - lo) if hi > lo else 1.0
        zoom.set_ylim(lo - pad, hi + pad)
    zoom.tick_params(labelsize=FONT - 2)
    zoom.set_xlabel(TIME_LABEL, fontsize=FONT - 2, labelpad=1)
    zoom.set_ylabel(ylabel or ax.get_ylabel() or "", fontsize=FONT - 2, labelpad=1)
    zoom.set_title(f"the first {window[1]:.2g} s", fontsize=FONT - 1)
    zoom.grid(True, alpha=0.3)
    ax.indicate_inset_zoom(zoom, edgecolor=PALETTE["grey"])
    return zoom
