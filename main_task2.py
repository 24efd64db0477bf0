"""Task 2: optimal transition tracking a smooth trapezoidal-velocity reference.

The reference rests at eq1 until 13 s, moves to eq2 with a trapezoidal
velocity profile on [13, 17.5] s and rests there until T = 30.5 s (for
another --T the window keeps these fractions of the horizon; --window sets
it). Newton's method in closed-loop form (Q = diag(100, 100, 1, 1), R = 1)
gives the optimal trajectory that Tasks 3 to 5 track. Figures go to
images/Task2/, results to results/task2.npz (under a sub-folder named after
the settings when they differ from the defaults).

    python main_task2.py [--set 1] [--T 30.5] [--window 13,17.5] [--hessian exact] [--Q 100,100,1,1]
"""

import sys

from flexlink import cli
from flexlink.app import optimal_trajectory, pipeline
from flexlink.base.errors import NumericalError
from flexlink.present import console, plotting, style

FLAGS = cli.COMMON + cli.TASK2 + cli.NEWTON + cli.weight_flags("task2", cli.WEIGHTS["task2"])


def run(config, out, log=print, drawer=None):
    """Solve Task 2, save its result file and draw its figures (through ``drawer``, see main_task1.run).
    Returns ``(TrajectoryRun, files)``."""
    own = drawer is None
    drawer = plotting.Drawer.for_outputs(out) if own else drawer
    trajectory, path = pipeline.compute_trajectory(config, "task2", out.results, log=log)
    log(optimal_trajectory.summary_line(trajectory))
    if out.plots:
        for part in (0, 1):
            drawer.submit(plotting.trajectory_task_figures, trajectory, config,
                          config.folder(out.out, "task2", "Task2"), out.formats, out.dpi, part)
    return trajectory, [path] + (drawer.wait() if own else [])


def main(argv=None):
    args = cli.build_parser(__doc__, FLAGS).parse_args(argv)
    config = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    cli.check_limits(config, ("task2",))
    style.setup(out.show, out.plots)
    print(console.config_line(config, "task2"))
    trajectory, files = run(config, out)
    style.show()
    console.files_written(map(pipeline.relative, files))
    if not trajectory.result.converged:
        raise NumericalError(trajectory.result.status, f"{trajectory.title}: {trajectory.result.message}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
