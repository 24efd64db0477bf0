"""Task 5: the closed loop drawn as a planar two-link arm (SPEC section 5).

Notation: ``t (N,)`` are the sample times ``k dt``, ``x (N, 4)`` the actual
closed-loop states, ``x_opt (N, 4)`` the optimal nominal. A frame is a sample
index ``k``; the GIF shows every ``skip``-th sample and always the last one.

The arm is drawn like a CAD sketch: links are bars with rounded ends, joints
hubs with a pin, the base a bracket under a hatched ceiling. The optimal arm
at the same time is a faint ghost with a dashed outline over it (so that it
stays visible where the tracking is exact), the end-effector path so far a
thin line.

GIF timing: a frame delay is a whole number of centiseconds. ``PillowWriter``
stores ``int(1000 / fps)`` ms and Pillow then ``int(ms / 10)`` cs, so both
truncations are steered here (``writer_fps``) to give the intended delay.
"""

import math
import pathlib
import time
from typing import NamedTuple

import numpy as np

import dynamics
import plotting

MAX_FRAMES = 350  # keeps the GIF small and the rendering short
MIN_DELAY_CS = 2  # browsers play shorter GIF delays (0 or 1 cs) as 10 cs
MAX_FPS = 100  # one frame per centisecond, the finest GIF delay
FIGSIZE = (5.0, 5.0)  # [in]
DPI = 80
GIF_NAME = "task5_animation.gif"


class Rendered(NamedTuple):
    """What ``animate`` wrote."""

    gif: pathlib.Path
    stills: dict  # name -> path of the PNG
    frames: np.ndarray  # (n_frames,) sample indices shown
    skip: int
    frame_ms: int  # delay of every GIF frame [ms], a multiple of 10
    render_time_s: float  # drawing and encoding the GIF


class Playback(NamedTuple):
    """The timing stored in a GIF file."""

    durations_ms: list  # one per frame
    total_s: float


def frame_indices(N, skip):
    """The samples shown: ``0, skip, 2 skip, ...`` and ``N - 1`` as the last. ``(n_frames,)`` ints."""
    k = np.arange(0, N, skip)
    return k if k[-1] == N - 1 else np.append(k, N - 1)


def default_skip(N, dt, max_frames=MAX_FRAMES):
    """The smallest ``K`` whose frame time ``K dt`` is a whole number (at least ``MIN_DELAY_CS``) of
    centiseconds with at most ``max_frames`` frames, so that the GIF can play in real time.

    When ``dt`` admits no such ``K``, the smallest one whose frame time rounds to centiseconds within 1 %.
    """
    for rel_tol in (1e-9, 0.01):
        for K in range(1, N + 1):
            centis = 100 * K * dt
            if (centis >= MIN_DELAY_CS * (1 - 1e-9) and abs(centis - round(centis)) <= rel_tol * centis
                    and len(frame_indices(N, K)) <= max_frames):
                return K
    return N  # a horizon too short for a real-time GIF: the first and the last sample


def frame_delay_cs(fps):
    """The GIF frame delay [cs] nearest to ``1 / fps``; ``fps`` in ``(0, MAX_FPS]``."""
    if not (isinstance(fps, (int, float, np.floating, np.integer)) and math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ValueError(f"fps must be a number in (0, {MAX_FPS}] (GIF delays are whole 1/100 s), got {fps!r}")
    return max(1, round(100 / fps))


def writer_fps(delay_cs):
    """The ``fps`` to hand ``PillowWriter`` so that the GIF stores ``delay_cs``.

    It stores ``int(int(1000 / fps) / 10)`` cs; a plain ``fps = 100 / delay_cs``
    can land just under a whole millisecond (``1000 / (1 / 0.03) =
    29.999999999999996``, stored as 20 ms), so aim half a millisecond above.
    """
    return 1000 / (10 * delay_cs + 0.5)


def read_playback(path):
    """Frame durations stored in the GIF at ``path``, as Pillow reads them back."""
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        durations = [frame.info["duration"] for frame in ImageSequence.Iterator(im)]
    return Playback(durations, sum(durations) / 1000)


def _rgba(color, alpha=1.0, shade=1.0):
    import matplotlib.colors as mcolors

    r, g, b, _ = mcolors.to_rgba(color)
    return (r * shade, g * shade, b * shade, alpha)


class ArmScene:
    """The figure of the animation and its moving artists; ``draw(k)`` shows sample ``k``.

    ``t (N,)``, ``x (N, 4)``, ``x_opt (N, 4)``; ``params`` gives ``l1``, ``l2``.
    """

    def __init__(self, t, x, x_opt, params, title, actual_label="actual", figsize=FIGSIZE):
        import matplotlib.pyplot as plt
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        self.t = t
        p1, p2 = dynamics.forward_kinematics(x, params)
        q1, q2 = dynamics.forward_kinematics(x_opt, params)
        zero = np.zeros_like(p1)
        # (N, 3, 2): base, elbow, tip of each arm
        self.actual = np.stack([zero, p1, p2], axis=1)
        self.optimal = np.stack([zero, q1, q2], axis=1)
        reach = params.l1 + params.l2
        width = 0.07 * reach  # of a link bar [m]
        red, blue = plotting.STYLE["actual"]["color"], plotting.STYLE["optimal"]["color"]

        self.fig, ax = plt.subplots(figsize=figsize)
        self.ax = ax
        lim = 1.15 * reach
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        # fixed positions of the title and axis labels: matplotlib would otherwise place them again on every
        # frame from the tick label boxes (a quarter of the drawing time)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.xaxis.set_label_coords(0.5, -0.08)
        ax.yaxis.set_label_coords(-0.1, 0.5)
        ax.set_title(title, fontsize=10, y=1.01)
        ax.grid(alpha=0.25)
        self._base(ax, width)

        ghost = dict(face=_rgba(blue, 0.18), edge=_rgba(blue, 0.85), zorder=5.5, linestyle=(0, (3, 2)))
        solid = dict(face=_rgba(red, 0.9), edge=_rgba(red, 1.0, shade=0.55), zorder=5)
        self.ghost_links = [self._link(ax, length, width, **ghost) for length in (params.l1, params.l2)]
        self.ghost_hubs = [self._hub(ax, 0.55 * width, **ghost) for _ in range(2)]
        (self.trace,) = ax.plot([], [], color=red, linewidth=1.0, alpha=0.75, zorder=3)
        self.links = [self._link(ax, length, width, **solid) for length in (params.l1, params.l2)]
        hub_face, hub_edge = (0.93, 0.93, 0.93, 1.0), (0.2, 0.2, 0.2, 1.0)
        self.hubs = [self._hub(ax, 0.55 * width, hub_face, hub_edge, 6) for _ in range(2)]
        self.pins = [self._hub(ax, 0.17 * width, hub_edge, hub_edge, 7) for _ in range(2)]
        self.tip = self._hub(ax, 0.3 * width, solid["edge"], solid["edge"], 7)
        self.label = ax.text(0.03, 0.97, "", transform=ax.transAxes, va="top", family="monospace", fontsize=9,
                             zorder=8, bbox=dict(facecolor="white", edgecolor="0.7", alpha=0.85, boxstyle="round"))
        ax.legend(handles=[Patch(facecolor=solid["face"], edgecolor=solid["edge"], label=actual_label),
                           Patch(facecolor=ghost["face"], edgecolor=ghost["edge"], linestyle=ghost["linestyle"],
                                 label="optimal (ghost)"),
                           Line2D([], [], color=red, linewidth=1.0, alpha=0.75, label="end-effector trace")],
                  loc="upper right", fontsize=7, framealpha=0.85)
        self.fig.tight_layout()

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
        return [bar for bar, _ in self.ghost_links + self.links] + self.ghost_hubs + self.hubs + self.pins + [
            self.trace, self.tip, self.label]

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
        return self.artists()


def _check(t, x, x_opt, dt):
    t, x, x_opt = (np.asarray(a, dtype=float) for a in (t, x, x_opt))
    N = t.shape[0] if t.ndim == 1 else -1
    if N < 2:
        raise ValueError(f"t must have shape (N,) with N >= 2, got {t.shape}")
    for name, a in (("x", x), ("x_opt", x_opt)):
        if a.shape != (N, 4):
            raise ValueError(f"{name} must have shape ({N}, 4) like t, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    return t, x, x_opt


def animate(t, x, x_opt, params, dt, title, folder, *, stills=None, skip=None, fps=None, dpi=DPI,
            actual_label="actual", log=print):
    """Write ``folder/task5_animation.gif`` and the PNG ``stills``.

    ``t (N,)``, ``x (N, 4)`` actual, ``x_opt (N, 4)`` optimal, ``params`` a
    ``dynamics.Params``. ``stills`` maps a file name to a time [s] (the
    nearest sample is drawn). ``skip`` defaults to ``default_skip(N, dt)``,
    ``fps`` to real time, ``1 / (skip dt)``; the GIF stores the nearest whole
    centisecond. Prints a progress line every ~10 % of the frames.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    t, x, x_opt = _check(t, x, x_opt, dt)
    N = t.shape[0]
    skip = default_skip(N, dt) if skip is None else skip
    if isinstance(skip, bool) or not isinstance(skip, (int, np.integer)) or skip < 1:
        raise ValueError(f"skip must be an integer >= 1, got {skip!r}")
    if fps is None and 100 * skip * dt < 1 - 1e-9:
        raise ValueError(f"skip = {skip} gives frames of {skip * dt:g} s, shorter than the 0.01 s a GIF can show; "
                         f"choose skip >= {math.ceil(0.01 / dt - 1e-9)} or an fps")
    delay_cs = frame_delay_cs(1 / (skip * dt) if fps is None else fps)
    still_samples = {}
    for name, time_s in (stills or {}).items():
        if not t[0] <= time_s <= t[-1]:
            raise ValueError(f"still {name!r} at t = {time_s!r} s is outside [{t[0]:g}, {t[-1]:g}] s")
        still_samples[name] = int(np.argmin(np.abs(t - time_s)))

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scene = ArmScene(t, x, x_opt, params, title, actual_label)
    frames = frame_indices(N, skip)
    paths = {}
    for name, k in still_samples.items():
        scene.draw(k)
        paths[name] = folder / f"{name}.png"
        scene.fig.savefig(paths[name], dpi=plotting.DPI)

    step = max(1, math.ceil(len(frames) / 10))

    def progress(i, n):
        if (i + 1) % step == 0 or i + 1 == n:
            log(f"  frame {i + 1:4d}/{n} ({100 * (i + 1) / n:3.0f} %)")

    log(f"rendering {len(frames)} frames (one in {skip} of {N} samples, {10 * delay_cs} ms each) at {dpi} dpi")
    anim = FuncAnimation(scene.fig, scene.draw, frames=frames, init_func=lambda: scene.draw(0), blit=True,
                         interval=10 * delay_cs)
    gif = folder / GIF_NAME
    t_start = time.perf_counter()
    anim.save(gif, writer=PillowWriter(fps=writer_fps(delay_cs)), dpi=dpi, progress_callback=progress)
    render_time = time.perf_counter() - t_start
    plotting.show()  # a no-op unless plotting.setup(show=True)
    plt.close(scene.fig)
    return Rendered(gif, paths, frames, skip, 10 * delay_cs, render_time)
