"""Benchmark: the Task 5 GIF, blitted with one global palette, against matplotlib's FuncAnimation + PillowWriter.

Run: python -m benchmarks.bench_gif [--repeat 3] [--out DIR] [--synthetic]

Both render the default animation (6100 samples, one frame in 18, 340 frames,
5 x 5 in at 80 dpi) of the same ``ArmScene`` in the same run. The trajectory
is ``results/task3.npz`` when it exists (keys t, x, x_opt, dt), else a smooth
synthetic swing. The new way is ``animation.animate`` (best of ``--repeat``);
the old way (a private copy below, run once) is how ``animate`` wrote the GIF
before: ``FuncAnimation.save`` with ``PillowWriter``, which draws the whole
figure twice per frame and lets Pillow choose a palette for every frame.

Reported: the time to render and encode (and of the whole call), the
whole-figure draws (``Figure.draw`` calls), the file sizes, and the pixel differences between the frames of
the two GIFs and between each GIF and a plain full redraw of the scene (RGB
as Pillow reads the files back, absolute differences on 0..255).
"""

import argparse
import pathlib
import sys
import tempfile
import time

import matplotlib
import numpy as np

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from PIL import Image, ImageSequence

from dynamics import PARAMETER_SETS
from flexlink.app import config
from flexlink.present import animation, gif

ROOT = pathlib.Path(__file__).resolve().parents[1]
GIF_DPI, GIF_SIZE = config.DEFAULT.animation.dpi, config.DEFAULT.animation.size
TITLE = "Task 5: TV-LQR closed loop, parameter set 1"
LABEL = "actual (TV-LQR)"


def trajectory(synthetic=False):
    """``(t, x, x_opt, dt, source)``: Task 3's closed loop, or a smooth synthetic swing of 6100 samples."""
    path = ROOT / "results" / "task3.npz"
    if path.exists() and not synthetic:
        with np.load(path, allow_pickle=False) as d:
            return d["t"], d["x"], d["x_opt"], float(d["dt"]), str(path.relative_to(ROOT))
    dt, N = 0.005, 6100
    t = np.arange(N) * dt
    s = np.clip((t - 0.3 * t[-1]) / (0.3 * t[-1]), 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    x = np.zeros((N, 4))
    x[:, 0] = 0.4 * np.exp(-t / 3) * np.cos(2 * t) * (1 - s) + s * np.pi / 2
    x[:, 1] = -s * np.pi / 2
    x[:, 2:] = np.gradient(x[:, :2], dt, axis=0)
    x_opt = x.copy()
    x_opt[:, 0] += 0.03 * np.sin(t)
    return t, x, x_opt, dt, "synthetic trajectory"


class DrawCounter:
    """Counts full figure draws (``Figure.draw``) of every figure created while it is active."""

    def __init__(self):
        self.count = 0
        self._original = None

    def __enter__(self):
        from matplotlib.figure import Figure

        self._original = Figure.draw
        counter = self

        def draw(fig, renderer):
            counter.count += 1
            return counter._original(fig, renderer)

        Figure.draw = draw
        return self

    def __exit__(self, *exc):
        from matplotlib.figure import Figure

        Figure.draw = self._original
        return False


def writer_fps(delay_cs):
    """The ``fps`` to hand matplotlib's ``PillowWriter`` so that the GIF stores ``delay_cs``.

    ``PillowWriter`` stores ``int(int(1000 / fps) / 10)`` cs; a plain ``fps = 100 / delay_cs`` can land just
    under a whole millisecond (``1000 / (1 / 0.03) = 29.999999999999996``, stored as 20 ms), so aim half a
    millisecond above.
    """
    return 1000 / (10 * delay_cs + 0.5)


def old_animate(t, x, x_opt, params, dt, folder, dpi=GIF_DPI):
    """The previous ``animate`` without stills: ``FuncAnimation.save`` with ``PillowWriter``.

    Returns ``(gif path, render time [s], whole call [s])``.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    t_call = time.perf_counter()
    N = len(t)
    skip = gif.default_skip(N, dt)
    delay_cs = gif.frame_delay_cs(1 / (skip * dt))
    scene = animation.ArmScene(t, x, x_opt, params, TITLE, GIF_SIZE, LABEL)
    frames = gif.frame_indices(N, skip)
    anim = FuncAnimation(scene.fig, scene.draw, frames=frames, init_func=lambda: scene.draw(0), blit=True,
                         interval=10 * delay_cs)
    old = pathlib.Path(folder) / "old.gif"
    t_start = time.perf_counter()
    anim.save(old, writer=PillowWriter(fps=writer_fps(delay_cs)), dpi=dpi)
    render = time.perf_counter() - t_start
    plt.close(scene.fig)
    return old, render, time.perf_counter() - t_call


def read_frames(path):
    with Image.open(path) as im:
        return [np.asarray(frame.convert("RGB"), dtype=np.int16) for frame in ImageSequence.Iterator(im)]


def full_redraws(t, x, x_opt, params, ks, dpi=GIF_DPI):
    """Plain full redraws of the scene at the samples ``ks``: the reference pictures."""
    scene = animation.ArmScene(t, x, x_opt, params, TITLE, GIF_SIZE, LABEL)
    scene.fig.set_dpi(dpi)
    out = []
    for k in ks:
        scene.draw(k)
        scene.fig.canvas.draw()
        out.append(np.asarray(scene.fig.canvas.buffer_rgba())[..., :3].astype(np.int16))
    plt.close(scene.fig)
    return out


def stats(a_frames, b_frames):
    """Mean and max absolute difference over all pixels and channels, and the worst frame's mean."""
    diffs = [np.abs(a - b) for a, b in zip(a_frames, b_frames)]
    return (float(np.mean([d.mean() for d in diffs])), int(max(d.max() for d in diffs)),
            float(max(d.mean() for d in diffs)))


def main():
    parser = argparse.ArgumentParser(description="Task 5 GIF: blitting + global palette vs FuncAnimation")
    parser.add_argument("--repeat", type=int, default=3, help="runs of the new renderer (best is reported)")
    parser.add_argument("--out", default=None, help="keep the two GIFs in this folder (default: a temporary one)")
    parser.add_argument("--synthetic", action="store_true", help="a synthetic trajectory even if task3.npz exists")
    args = parser.parse_args()
    t, x, x_opt, dt, source = trajectory(args.synthetic)
    params = PARAMETER_SETS[1]
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(args.out or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        runs = []
        for _ in range(max(1, args.repeat)):
            with DrawCounter() as new_draws:
                t_call = time.perf_counter()
                r = animation.animate(t, x, x_opt, params, dt, TITLE, folder / "new", dpi=GIF_DPI, size=GIF_SIZE,
                                      actual_label=LABEL, log=lambda line: None)
                runs.append((r.render_time_s, time.perf_counter() - t_call, new_draws.count))
        new_render, new_call, new_count = min(runs)
        new_gif = folder / "new.gif"
        r.gif.replace(new_gif)
        (folder / "new").rmdir()
        with DrawCounter() as old_draws:
            old_gif, old_render, old_call = old_animate(t, x, x_opt, params, dt, folder)

        new_frames, old_frames = read_frames(new_gif), read_frames(old_gif)
        assert len(new_frames) == len(old_frames) == len(r.frames), (len(new_frames), len(old_frames))
        sample = np.unique(np.linspace(0, len(r.frames) - 1, 12).round().astype(int))
        truth = full_redraws(t, x, x_opt, params, r.frames[sample])
        both = stats(new_frames, old_frames)
        new_err = stats([new_frames[i] for i in sample], truth)
        old_err = stats([old_frames[i] for i in sample], truth)
        new_size, old_size = new_gif.stat().st_size, old_gif.stat().st_size
        new_play, old_play = gif.read_playback(new_gif), gif.read_playback(old_gif)

    N = len(t)
    print(f"Task 5 GIF: {source}, N = {N} samples, dt = {dt:g} s, {len(r.frames)} frames of {r.frame_ms} ms "
          f"(one in {r.skip}), {new_frames[0].shape[1]} x {new_frames[0].shape[0]} px")
    print(f"{'':34s}{'render+encode [s]':>18s}{'whole call [s]':>16s}{'Figure.draw':>12s}{'size [MB]':>11s}"
          f"{'plays [s]':>11s}")
    print(f"{'new: blit + global palette':34s}{new_render:18.2f}{new_call:16.2f}{new_count:12d}"
          f"{new_size / 1e6:11.3f}{new_play.total_s:11.2f}   (best of {len(runs)})")
    print(f"{'old: FuncAnimation + PillowWriter':34s}{old_render:18.2f}{old_call:16.2f}{old_draws.count:12d}"
          f"{old_size / 1e6:11.3f}{old_play.total_s:11.2f}")
    print("  Figure.draw: whole-figure draws. The old way makes three per frame (FuncAnimation's draw_idle,\n"
          "  savefig's layout pass without pixels, savefig's rendering); the new one draws the background once.")
    print(f"speed-up (old / new): render+encode {old_render / new_render:.1f}x, whole call {old_call / new_call:.1f}x; "
          f"size new / old {new_size / old_size:.2f}; simulated {N * dt:.2f} s")
    print(f"pixels, new vs old GIF, all {len(new_frames)} frames: mean |diff| {both[0]:.3f}, max {both[1]}, "
          f"worst frame mean {both[2]:.3f}")
    print(f"pixels vs a full redraw, {len(sample)} frames: new GIF mean {new_err[0]:.3f} max {new_err[1]}; "
          f"old GIF mean {old_err[0]:.3f} max {old_err[1]}")
    if args.out:
        print(f"kept {new_gif} and {old_gif}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
