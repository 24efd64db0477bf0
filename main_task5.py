"""Task 5: the closed loop of Task 3 (TV-LQR) or Task 4 (MPC) animated as a planar arm.

Replays the closed loop of results/task3.npz (or task4.npz with --source
task4; computed when missing or made with other settings), draws the arm with
its optimal ghost and the end-effector trace, and writes
images/Task5/task5_animation.gif (real-time playback by default) and three
stills: frame_start, frame_transition, frame_end. --size and --gif-dpi make a
larger animation for slides; --torque-bar adds the torque beside the arm.

    python main_task5.py [--source task3|task4] [--set 1] [--skip K] [--fps F] [--size 8,6] [--torque-bar]
"""

import sys

from flexlink import cli
from flexlink.app import pipeline
from flexlink.present import animation, console, gif, style

FLAGS = cli.COMMON + cli.NOMINAL + cli.ANIMATION
CONTROLLERS = {"task3": "TV-LQR", "task4": "MPC"}


def title(config, controller):
    """The GIF's title: the controller, the parameter set, and the settings that differ from the defaults."""
    settings = config.described(config.animation.source, skip=("set",))
    return f"Task 5: {controller} closed loop, parameter set {config.param_set}" + (f"\n({settings})" if settings
                                                                                  else "")


def run(config, out, log=print):
    """Animate the source closed loop; returns ``(animation.Rendered, files)``."""
    s = config.animation
    upstream = []
    data = pipeline.ensure_tracking(config, s.source, out.results, log, upstream)
    t, dt = data["t"], float(data["dt"])
    transition = config.task2.transition
    stills = {"frame_start": t[0], "frame_transition": sum(transition) / 2, "frame_end": t[-1]}
    torque = None
    if s.torque_bar:
        bounds = (float(data["u_min"]), float(data["u_max"])) if "u_min" in data else (None, None)
        torque = (data["u"], data["u_opt"], *bounds)
    controller = CONTROLLERS[s.source]
    rendered = animation.animate(
        t, data["x"], data["x_opt"], config.params, dt, title(config, controller),
        config.folder(out.out, "task5", "Task5"), stills=stills, skip=s.skip, fps=s.fps,
        dpi=s.dpi, size=tuple(s.size), torque=torque, formats=out.formats, still_dpi=out.dpi,
        actual_label=f"actual ({controller})", log=log)
    played = gif.read_playback(rendered.gif)
    T = len(t) * dt
    size_mb = rendered.gif.stat().st_size / 1e6
    log(f"GIF: {len(played.durations_ms)} frames of {rendered.frame_ms} ms, {size_mb:.2f} MB, "
        f"rendered in {rendered.render_time_s:.1f} s; plays {played.total_s:.2f} s for {T:.2f} s simulated "
        f"({100 * (played.total_s / T - 1):+.1f} %)")
    files = upstream + [rendered.gif] + [p for paths in rendered.still_files.values() for p in paths]
    return rendered, files


def main(argv=None):
    args = cli.build_parser(__doc__, FLAGS, plots=False).parse_args(argv)
    config = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    cli.check_limits(config, ("task5", config.animation.source))
    style.setup(out.show)
    print(console.config_line(config, "task5"))
    _, files = run(config, out)
    console.files_written(map(pipeline.relative, files))
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
