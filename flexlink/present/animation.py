"""Task 5: the closed loop drawn as a planar two-link arm (docs/model.md, "Forward kinematics").

Notation: ``t (N,)`` are the sample times ``k dt``, ``x (N, 4)`` the actual
closed-loop states, ``x_opt (N, 4)`` the optimal nominal. A frame is a sample
index ``k``; the GIF shows every ``skip``-th sample and always the last one.

The arm is drawn like a CAD sketch: links are bars with rounded ends, joints
hubs with a pin, the base a bracket under a hatched ceiling. The optimal arm
at the same time is a faint ghost with a dashed outline over it (so that it
stays visible where the tracking is exact), the end-effector path so far a
thin line. With ``torque`` a narrow bar beside the arm shows the applied
torque (filled bar), the optimal one (marker) and the bounds (dotted lines).

Rendering (``FrameRenderer``): the static part of the figure (axes, grid,
base, legend, title) is drawn once and kept as a pixel copy; every frame
restores that copy and draws only the moving artists over it (blitting), so
each frame costs one partial draw. Every static artist lies below every
moving one (checked when the renderer is built), which makes a blitted frame
the same picture as a full redraw of the scene.

The GIF's palette, timing and file: ``gif``.

The arguments are trusted: the settings were validated where they entered (``AnimationSettings``: the
frame rate, skip, size and dpi, each GIF frame at least 0.01 s), the closed loop is a result file that
``results_io.read`` proved to fit, and the stills' times are the script's own.

Files: the GIF and the stills (``savefig`` in any of ``STILL_FORMATS``) are
written atomically (``base.files.atomic_write``). ``animate`` logs one line
before rendering and shows a progress bar only on a terminal.
"""

import math
import pathlib
import time
from typing import NamedTuple

import numpy as np

import dynamics
from flexlink.present import console, style
from flexlink.present.gif import (
    default_skip,
    frame_delay_cs,
    frame_indices,
    global_palette,
    sample_positions,
    to_palette,
    write_gif,
)

GIF_NAME = "task5_animation.gif"
FONTSIZE = 10  # [pt] of the legend and the time label: 11 px at 80 dpi
SCENE_IN = 5.0  # [in] the smaller side of the figure the scene is laid out on; --size scales it
STILL_FORMATS = style.FIGURE_FORMATS


class Rendered(NamedTuple):
    """What ``animate`` wrote."""

    gif: pathlib.Path
    frames: np.ndarray  # (n_frames,) sample indices shown
    skip: int
    frame_ms: int  # delay of every GIF frame [ms], a multiple of 10
    render_time_s: float  # drawing the frames, choosing the palette and encoding the GIF
    still_files: dict  # name -> tuple of paths, one per format (in the order of the formats)


def _rgba(color, alpha=1.0, shade=1.0):
    import matplotlib.colors as mcolors

    r, g, b, _ = mcolors.to_rgba(color)
    return (r * shade, g * shade, b * shade, alpha)


class Torque(NamedTuple):
    """The torques of the bar beside the arm, one value per sample ``k``: ``(N,)`` each.

    ``u_min``, ``u_max`` are floats (``None`` for no bound) or ``(N,)`` arrays.
    """

    u: np.ndarray
    u_opt: np.ndarray
    u_min: object
    u_max: object

    @classmethod
    def from_arrays(cls, torque, N):
        """``torque = (u, u_opt, u_min, u_max)``: ``u``, ``u_opt`` of shape ``(N - 1,)`` (the input held
        over ``[t_k, t_k+1)``; the last sample repeats the last input) or ``(N,)``; the bounds floats,
        ``None`` or ``+-inf`` for none, or arrays like ``u``."""
        u, u_opt, u_min, u_max = torque

        def samples(a):
            a = np.asarray(a, dtype=float)
            return np.append(a, a[-1]) if a.shape == (N - 1,) else a

        def bound(b):
            if b is None or (np.ndim(b) == 0 and math.isinf(b)):
                return None
            b = float(b) if np.ndim(b) == 0 else samples(b)
            return b if np.ndim(b) == 0 or not np.all(b == b[0]) else float(b[0])

        return cls(samples(u), samples(u_opt), bound(u_min), bound(u_max))

    def span(self):
        """``(low, high)`` of every value shown, and 0."""
        values = [self.u, self.u_opt, [0.0]] + [np.atleast_1d(b) for b in (self.u_min, self.u_max) if b is not None]
        return min(float(np.min(v)) for v in values), max(float(np.max(v)) for v in values)


class ArmScene:
    """The figure of the animation and its moving artists; ``draw(k)`` shows sample ``k``.

    ``t (N,)``, ``x (N, 4)``, ``x_opt (N, 4)``; ``params`` gives ``l1``, ``l2``;
    ``torque`` (optional) a ``Torque`` or ``(u, u_opt, u_min, u_max)``, shown
    as a bar beside the arm. ``draw(k)`` then ``fig.canvas.draw()`` is a
    plain full redraw; ``FrameRenderer`` draws the same pictures faster.
    """

    def __init__(self, t, x, x_opt, params, title, figsize, actual_label="actual", torque=None):
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        self.t = t
        if torque is not None and not isinstance(torque, Torque):
            torque = Torque.from_arrays(torque, len(t))
        self.torque = torque
        p1, p2 = dynamics.forward_kinematics(x, params)
        q1, q2 = dynamics.forward_kinematics(x_opt, params)
        zero = np.zeros_like(p1)
        # (N, 3, 2): base, elbow, tip of each arm
        self.actual = np.stack([zero, p1, p2], axis=1)
        self.optimal = np.stack([zero, q1, q2], axis=1)
        reach = params.l1 + params.l2
        width = 0.07 * reach  # of a link bar [m]
        red, blue = style.STYLE["actual"]["color"], style.STYLE["optimal"]["color"]

        ax = self._axes(figsize, torque is not None, 1.15 * reach, title)
        self._base(ax, width)

        # zorders: the static artists (grid 1.5, spines 2.5, base 4, legend 4.5) lie below every moving one
        # (trace 4.8 and up), so that blitting the moving artists over the static picture is exact
        ghost = dict(face=_rgba(blue, 0.18), edge=_rgba(blue, 0.85), zorder=5.5, linestyle=(0, (3, 2)))
        solid = dict(face=_rgba(red, 0.9), edge=_rgba(red, 1.0, shade=0.55), zorder=5)
        self.ghost_links = [self._link(ax, length, width, **ghost) for length in (params.l1, params.l2)]
        self.ghost_hubs = [self._hub(ax, 0.55 * width, **ghost) for _ in range(2)]
        (self.trace,) = ax.plot([], [], color=red, linewidth=1.0, alpha=0.75, zorder=4.8)
        self.links = [self._link(ax, length, width, **solid) for length in (params.l1, params.l2)]
        hub_face, hub_edge = (0.93, 0.93, 0.93, 1.0), (0.2, 0.2, 0.2, 1.0)
        self.hubs = [self._hub(ax, 0.55 * width, hub_face, hub_edge, 6) for _ in range(2)]
        self.pins = [self._hub(ax, 0.17 * width, hub_edge, hub_edge, 7) for _ in range(2)]
        self.tip = self._hub(ax, 0.3 * width, solid["edge"], solid["edge"], 7)
        self.label = ax.text(0.03, 0.97, "", transform=ax.transAxes, va="top", family="monospace",
                             fontsize=FONTSIZE, zorder=8,
                             bbox=dict(facecolor="white", edgecolor="0.7", alpha=0.85, boxstyle="round"))
        handles = [Patch(facecolor=solid["face"], edgecolor=solid["edge"], label=actual_label),
                   Patch(facecolor=ghost["face"], edgecolor=ghost["edge"], linestyle=ghost["linestyle"],
                         label="optimal (ghost)"),
                   Line2D([], [], color=red, linewidth=1.0, alpha=0.75, label="end-effector trace")]
        self.torque_artists = []
        if torque is not None:
            handles += self._torque_bar(self.torque_ax, torque, solid, blue)
        legend = ax.legend(handles=handles, loc="upper right", fontsize=FONTSIZE, framealpha=0.85,
                           handlelength=1.6, borderpad=0.35, labelspacing=0.3)
        legend.set_zorder(4.5)
        self.fig.tight_layout()
        if self.torque_ax is not None:
            # the bar as tall as the square axes of the arm, close beside it
            ax.apply_aspect()
            arm, bar = ax.get_position(), self.torque_ax.get_position()
            self.torque_ax.set_position([arm.x1 + 0.03, arm.y0, bar.width, arm.height])

    def _axes(self, figsize, with_bar, lim, title):
        """The figure, the square axes of the arm (returned) and the axes of the torque bar (or None)."""
        plt = style.pyplot()

        if not with_bar:
            self.fig, ax = plt.subplots(figsize=figsize)
            self.torque_ax = None
        else:
            self.fig, (ax, self.torque_ax) = plt.subplots(1, 2, figsize=figsize,
                                                          gridspec_kw=dict(width_ratios=(1, 0.06)))
        self.ax = ax
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        # fixed positions of the title and axis labels: matplotlib would otherwise place them again on every
        # full redraw from the tick label boxes
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.xaxis.set_label_coords(0.5, -0.08)
        ax.yaxis.set_label_coords(-0.1, 0.5)
        ax.set_title(title, fontsize=10, y=1.01)
        ax.grid(alpha=0.25)
        return ax

    def _torque_bar(self, tax, torque, solid, blue):
        """The axes beside the arm: a bar from 0 to ``u``, a marker at ``u_opt``, the bounds; legend handles."""
        from matplotlib.lines import Line2D
        from matplotlib.patches import Rectangle
        from matplotlib.ticker import MaxNLocator

        low, high = torque.span()
        pad = 0.08 * max(high - low, 1e-6)
        tax.set_xlim(0, 1)
        tax.set_ylim(low - pad, high + pad)
        tax.set_xticks([])
        tax.yaxis.tick_right()
        tax.yaxis.set_label_position("right")
        tax.set_ylabel(style.TORQUE_LABEL, fontsize=FONTSIZE)
        tax.tick_params(axis="y", labelsize=FONTSIZE - 1)
        tax.yaxis.set_major_locator(MaxNLocator(nbins=6))
        tax.grid(axis="y", alpha=0.25)
        tax.axhline(0.0, color="0.35", linewidth=0.8, zorder=1.8)
        # static: grid 1.5, zero line 1.8, constant bounds 2, empty title 3; moving: varying bounds 3.1, bar 3.2,
        # optimal marker 4 (the bar hides a constant bound only where it covers it, the line is wider than the bar)
        bound_style = dict(style.STYLE["bound"], zorder=2, linewidth=2.0)
        self.torque_bounds = []  # (line, values (N,)) of time-varying bounds, moving artists
        bottom, top = tax.get_ylim()
        for b, outside, name in ((torque.u_min, (bottom, torque.u_min), "u_min"),
                                 (torque.u_max, (torque.u_max, top), "u_max")):
            if b is None:
                continue
            if np.ndim(b) == 0:  # a constant bound: the torques beyond it shaded, and its name
                tax.axhline(b, **bound_style)
                tax.axhspan(*outside, color=style.PALETTE["purple"], alpha=0.18, linewidth=0, zorder=1.6)
                tax.text(0.5, b, name, transform=tax.get_yaxis_transform(), ha="center",
                         va="bottom" if name == "u_max" else "top", fontsize=FONTSIZE - 3,
                         color=style.PALETTE["purple"], zorder=2.5)
            else:
                (line,) = tax.plot([0, 1], [b[0], b[0]], **dict(bound_style, zorder=3.1))
                self.torque_bounds.append((line, b))
        self.torque_fill = tax.add_patch(Rectangle((0.22, 0.0), 0.56, 0.0, facecolor=solid["face"],
                                                   edgecolor=solid["edge"], linewidth=1.0, zorder=3.2))
        (self.torque_marker,) = tax.plot([0.05, 0.95], [0.0, 0.0], color=blue, linewidth=2.2,
                                         solid_capstyle="butt", zorder=4)
        self.torque_artists = [line for line, _ in self.torque_bounds] + [self.torque_fill, self.torque_marker]
        handles = [Line2D([], [], color=blue, linewidth=2.2, label="optimal torque")]
        if torque.u_min is not None or torque.u_max is not None:
            handles.append(Line2D([], [], **dict(style.STYLE["bound"], label="torque bounds")))
        return handles

    @staticmethod
    def _base(ax, width):
        """A bracket from the pivot up to a hatched ceiling plate (the arm hangs at theta = 0)."""
        from matplotlib.patches import Polygon, Rectangle

        h, b = 2.2 * width, 1.1 * width
        ax.add_patch(Polygon([(0, 0), (-b, h), (b, h)], closed=True, facecolor="0.75", edgecolor="0.25",
                             linewidth=1.0, zorder=4))
        ax.add_patch(Rectangle((-2 * b, h), 4 * b, 0.45 * h, facecolor="0.9", edgecolor="0.25", hatch="////",
                               linewidth=1.0, zorder=4))

    @staticmethod
    def _link(ax, length, width, face, edge, zorder, linestyle="solid"):
        """A bar from (0, 0) to (length, 0) with semicircular ends; placed by its transform's ``Affine2D``."""
        from matplotlib.patches import FancyBboxPatch
        from matplotlib.transforms import Affine2D

        place = Affine2D()
        bar = FancyBboxPatch((0, 0), length, 0, boxstyle=f"round,pad={width / 2}", facecolor=face, edgecolor=edge,
                             linewidth=1.2, linestyle=linestyle, zorder=zorder, transform=place + ax.transData)
        ax.add_patch(bar)
        return bar, place

    @staticmethod
    def _hub(ax, radius, face, edge, zorder, linestyle="solid"):
        from matplotlib.patches import Circle

        return ax.add_patch(Circle((0, 0), radius, facecolor=face, edgecolor=edge, linewidth=1.0, linestyle=linestyle,
                                   zorder=zorder))

    @staticmethod
    def _pose(links, points):
        """Place the bars between consecutive rows of ``points (3, 2)``."""
        for (bar, place), a, b in zip(links, points[:-1], points[1:]):
            place.clear().rotate(math.atan2(b[1] - a[1], b[0] - a[0])).translate(*a)
            bar.stale = True

    @staticmethod
    def _place(circles, points):
        """Centre the circles on the first rows of ``points (3, 2)``."""
        for circle, p in zip(circles, points):
            circle.set_center(p)

    def artists(self):
        """The moving artists (those ``draw`` changes)."""
        return [bar for bar, _ in self.ghost_links + self.links] + self.ghost_hubs + self.hubs + self.pins + [
            self.trace, self.tip, self.label] + self.torque_artists

    def draw(self, k):
        """Show sample ``k``; returns the artists that changed (for blitting)."""
        self._pose(self.ghost_links, self.optimal[k])
        self._pose(self.links, self.actual[k])
        self._place(self.ghost_hubs, self.optimal[k])
        self._place(self.hubs, self.actual[k])
        self._place(self.pins, self.actual[k])
        self.tip.set_center(self.actual[k, 2])
        self.trace.set_data(self.actual[: k + 1, 2, 0], self.actual[: k + 1, 2, 1])
        self.label.set_text(f"t = {self.t[k]:5.2f} s")
        if self.torque is not None:
            self.torque_fill.set_height(self.torque.u[k])
            self.torque_marker.set_ydata([self.torque.u_opt[k]] * 2)
            for line, values in self.torque_bounds:
                line.set_ydata([values[k]] * 2)
        return self.artists()


class FrameRenderer:
    """Frames of ``scene`` at ``dpi`` by blitting: ``frame(k)`` is a Pillow RGB image of sample ``k``.

    Draws the static picture once (the moving artists hidden) and keeps its
    pixels; ``frame(k)`` restores them and draws only the moving artists, in
    the order a full redraw would (by axes, then zorder, then insertion).
    """

    def __init__(self, scene, dpi):
        fig = scene.fig
        self.scene, self.canvas = scene, fig.canvas
        fig.set_dpi(dpi)
        moving = scene.artists()
        axes = list(fig.axes)
        order = {id(a): (axes.index(a.axes), a.get_zorder(), a.axes.get_children().index(a)) for a in moving}
        self.moving = sorted(moving, key=lambda a: order[id(a)])
        for ax in {a.axes for a in moving}:
            top = max((c.get_zorder() for c in ax.get_children() if c.get_visible() and id(c) not in order),
                      default=-math.inf)
            bottom = min(a.get_zorder() for a in moving if a.axes is ax)
            if top >= bottom:
                raise RuntimeError(f"a static artist (zorder {top}) lies above a moving one (zorder {bottom}): "
                                   "blitting would draw them in the wrong order")
        for a in self.moving:
            a.set_visible(False)
        try:
            self.canvas.draw()
        finally:
            for a in self.moving:
                a.set_visible(True)
        self.background = self.canvas.copy_from_bbox(fig.bbox)
        self.size = self.canvas.get_width_height()

    def frame(self, k):
        from PIL import Image

        self.scene.draw(k)
        self.canvas.restore_region(self.background)
        for a in self.moving:
            a.axes.draw_artist(a)
        rgba = Image.frombuffer("RGBA", self.size, self.canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
        return rgba.convert("RGB")  # a copy: the canvas buffer is drawn over by the next frame


def animate(t, x, x_opt, params, dt, title, folder, *, dpi, size, stills=None, skip=None, fps=None,
            torque=None, formats=("png",), still_dpi=None, actual_label="actual", log=print):
    """Write ``folder/task5_animation.gif`` and the ``stills``.

    ``t (N,)``, ``x (N, 4)`` actual, ``x_opt (N, 4)`` optimal, ``params`` a
    ``dynamics.Params``. ``stills`` maps a file name to a time [s] (the
    nearest sample is drawn); each still is written as ``name.<format>`` for
    every one of ``formats`` (``"png"``, ``"pdf"``, ``"svg"``) at
    ``still_dpi`` (default ``style.DPI``). ``skip`` defaults to
    ``default_skip(N, dt)``, ``fps`` to real time, ``1 / (skip dt)``; the GIF
    stores the nearest whole centisecond. ``size`` is the figure size [in],
    ``dpi`` the GIF's resolution: the GIF has ``size * dpi`` pixels.
    ``torque = (u, u_opt, u_min, u_max)`` adds the torque bar (see
    ``Torque.from_arrays``); the stills' times lie in ``[t[0], t[-1]]``. Every file is written atomically. Logs one line
    before rendering and shows a progress bar on a terminal.
    """
    plt = style.pyplot()

    N = len(t)
    skip = default_skip(N, dt) if skip is None else skip
    delay_cs = frame_delay_cs(1 / (skip * dt) if fps is None else fps)
    still_dpi = style.DPI if still_dpi is None else still_dpi
    if torque is not None and not isinstance(torque, Torque):
        torque = Torque.from_arrays(torque, N)
    still_samples = {name: int(np.argmin(np.abs(t - time_s))) for name, time_s in (stills or {}).items()}

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # the scene is laid out on a figure whose smaller side is SCENE_IN and drawn at a dpi scaled to give the
    # requested pixels: a larger --size scales the arm, the lines and the text alike
    scale = min(size) / SCENE_IN
    scene = ArmScene(t, x, x_opt, params, title, (size[0] / scale, size[1] / scale), actual_label, torque=torque)
    try:
        frames = frame_indices(N, skip)
        still_files = {}
        for name, k in still_samples.items():
            scene.draw(k)
            still_files[name] = tuple(style.write_figure(scene.fig, folder / f"{name}.{fmt}", fmt, still_dpi * scale)
                                      for fmt in formats)

        log(f"rendering {len(frames)} frames (one in {skip} of {N} samples, {10 * delay_cs} ms each) at {dpi} dpi")
        t_start = time.perf_counter()
        gif = folder / GIF_NAME
        with console.Progress("GIF frames", len(frames)) as bar:
            renderer = FrameRenderer(scene, dpi * scale)
            positions = sample_positions(len(frames))
            samples = {}
            for i in positions:
                samples[i] = renderer.frame(frames[i])
                bar.update()
            palette = global_palette(samples.values())

            def quantized():
                for i, k in enumerate(frames):
                    image = samples.pop(i, None)
                    if image is None:
                        image = renderer.frame(k)
                        bar.update()
                    yield to_palette(image, palette)

            write_gif(gif, quantized(), [10 * delay_cs] * len(frames), palette)
        render_time = time.perf_counter() - t_start
        style.show()  # a no-op unless style.setup(show=True)
    finally:
        plt.close(scene.fig)
    return Rendered(gif, frames, skip, 10 * delay_cs, render_time, still_files)
