"""Task 1: optimal transition between the equilibria, tracking a step reference.

Solves two cases with Newton's method in closed-loop form: the report's final
one (T = 30.5 s, Q = diag(100, 100, 1, 1), R = 1) and its comparison
(T = 10 s, Q = diag(100, 100, 0.1, 0.1), R = 0.1). --Q, --R and --QT set the
weights of the main case. Figures go to images/Task1/ and images/Task1_10s/,
results to results/task1.npz and results/task1_T10.npz (under a sub-folder
named after the settings when they differ from the defaults).

    python main_task1.py [--set 1] [--T 30.5] [--T-compare 10] [--hessian exact] [--Q 100,100,1,1]
"""

import sys

from flexlink import cli
from flexlink.app import optimal_trajectory, pipeline
from flexlink.base.errors import NumericalError
from flexlink.present import console, plotting, style

FLAGS = cli.COMMON + cli.TASK1 + cli.NEWTON + cli.weight_flags("task1", cli.WEIGHTS["task1"])
CASES = (("task1", "Task1"), ("task1_compare", "Task1_10s"))


def run(config, out, log=print, drawer=None):
    """Solve both cases, save their result files and draw their figures (through ``drawer``, a
    ``plotting.Drawer``; by default one of its own, waited for). Returns ``([TrajectoryRun], files)``."""
    own = drawer is None
    drawer = plotting.Drawer.for_outputs(out) if own else drawer
    runs, files = [], []
    for task, folder in CASES:
        trajectory, path = pipeline.compute_trajectory(config, task, out.results, log=log)
        log(optimal_trajectory.summary_line(trajectory))
        files.append(path)
        if out.plots:
            for part in (0, 1):
                drawer.submit(plotting.trajectory_task_figures, trajectory, config,
                              config.folder(out.out, task, folder), out.formats, out.dpi, part)
        runs.append(trajectory)
    return runs, files + (drawer.wait() if own else [])


def main(argv=None):
    args = cli.build_parser(__doc__, FLAGS).parse_args(argv)
    config = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    cli.check_limits(config, ("task1", "task1_compare"))
    style.setup(out.show, out.plots)
    print(console.config_line(config, "task1"))
    runs, files = run(config, out)
    style.show()
    console.files_written(map(pipeline.relative, files))
    failed = [f"{r.title}: {r.result.status}" for r in runs if not r.result.converged]
    if failed:
        raise NumericalError("not_converged", "; ".join(failed))
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
