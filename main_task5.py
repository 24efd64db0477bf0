"""Task 5: the closed loop of Task 3 (TV-LQR) or Task 4 (MPC) animated as a planar arm.

Replays results/task3.npz (or task4.npz; recomputed when missing or stale),
draws the arm with its optimal ghost and the end-effector trace, and writes
images/Task5/task5_animation.gif (real-time playback by default) and three
stills: frame_start.png, frame_transition.png, frame_end.png.

    python main_task5.py [--source task3|task4] [--set 1] [--skip K] [--fps F] [--dpi 80] [--show]
"""

import argparse
import importlib
import pathlib
import sys

import animation
import cli
import optimal_trajectory
import plotting
from dynamics import PARAMETER_SETS

SOURCES = {"task3": ("main_task3", "TV-LQR"), "task4": ("main_task4", "MPC")}


def fps_arg(text):
    fps = cli.positive_float("--fps")(text)
    if fps > animation.MAX_FPS:
        raise argparse.ArgumentTypeError(
            f"--fps must be at most {animation.MAX_FPS} (GIF delays are whole 1/100 s), got {text!r}")
    return fps


def parse(argv):
    parser = cli.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_common(parser, "images", "results", plots=False)
    parser.add_argument("--T", type=cli.positive_float("--T"), default=30.5,
                        help="horizon of the nominal (Task 2) trajectory [s] (default 30.5)")
    parser.add_argument("--source", choices=sorted(SOURCES), default="task3",
                        help="closed loop to replay: task3 (TV-LQR, default) or task4 (MPC)")
    parser.add_argument("--skip", type=cli.int_at_least("--skip", 1), default=None, metavar="K",
                        help="use every K-th sample (default: real-time frames of whole 1/100 s, at most "
                             f"{animation.MAX_FRAMES} frames)")
    parser.add_argument("--fps", type=fps_arg, default=None, metavar="F",
                        help="frame rate (default: real time, 1 / (K dt); stored as whole 1/100 s per frame)")
    parser.add_argument("--dpi", type=cli.int_at_least("--dpi", 10), default=animation.DPI,
                        help=f"resolution of the GIF (default {animation.DPI})")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    plotting.setup(args.show)
    module, controller = SOURCES[args.source]
    data = importlib.import_module(module).load_or_run(args.results, args.param_set, args.dt, args.T, log=print)
    t, dt = data["t"], float(data["dt"])
    T = len(t) * dt
    stills = {"frame_start": t[0], "frame_transition": sum(optimal_trajectory.smooth_window(T)) / 2,
              "frame_end": t[-1]}
    r = animation.animate(t, data["x"], data["x_opt"], PARAMETER_SETS[args.param_set], dt,
                          f"Task 5: {controller} closed loop, parameter set {args.param_set}",
                          pathlib.Path(args.out) / "Task5", stills=stills, skip=args.skip, fps=args.fps,
                          dpi=args.dpi, actual_label=f"actual ({controller})")
    played = animation.read_playback(r.gif)
    print(f"wrote {r.gif}: {len(played.durations_ms)} frames of {r.frame_ms} ms, {r.gif.stat().st_size / 1e6:.2f} MB, "
          f"rendered in {r.render_time_s:.1f} s")
    print(f"  plays {played.total_s:.2f} s for {T:.2f} s simulated ({100 * (played.total_s / T - 1):+.1f} %)")
    print(f"  stills: {', '.join(str(p) for p in r.stills.values())}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
