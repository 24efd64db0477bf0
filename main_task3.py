"""Task 3: TV-LQR tracking of Task 2's optimal trajectory from a perturbed state.

The gains come from the Riccati recursion along (x_opt, u_opt) with Task 2's
weights (--Q, --R, --QT change them), backward from P_{N-1} = QT; the plant
is the non-linear model, started at x_opt_0 + delta. The closed loop ends
settled, not settled (slow for this tuning: exit 0) or diverged (exit 1).
Figures go to images/Task3/, results to results/task3.npz (under a
sub-folder named after the settings when they differ from the defaults).

    python main_task3.py [--perturbation report|random|a,b,c,d] [--trials 200] [--pulse] [--mass-mismatch 0.1]
"""

import sys

from flexlink import cli
from flexlink.app import pipeline, runs, trials
from flexlink.loop.nominal import linearize
from flexlink.present import console, plotting, style

FLAGS = cli.COMMON + cli.NOMINAL + cli.TRACKING + cli.weight_flags("tracking", cli.WEIGHTS["tracking"])


def run(config, out, log=print, drawer=None, pool=None):
    """Task 3: its closed loop, scenarios and trials, its result file and its figures (drawn through
    ``drawer``, see ``main_task1.run``; the trials on ``pool`` when given, a dask cluster). Returns
    ``(TrackingRun, files)``."""
    own = drawer is None
    drawer = plotting.Drawer.for_outputs(out) if own else drawer
    upstream = []
    nominal = pipeline.ensure_nominal(config, out.results, log, upstream)
    lin = linearize(nominal)
    result, path = pipeline.compute_tracking(config, "task3", out.results, nominal, lin)
    conditions = runs.conditions(config)
    log(f"Task 3, TV-LQR, delta = {result.delta.round(4).tolist()}: {result.metrics.status}")
    if conditions:
        log(f"  conditions: {conditions}")
    log(f"  {result.metrics.line()}")
    if conditions:
        log(f"  {result.metrics.noise_line()}")
    groups = trials.COUNTS["task3"] if config.tracking.trials else 0  # one update per controller's trials
    with console.Progress(f"{config.tracking.trials} trials", groups) as bar:
        scenario_runs, summaries = trials.task_studies(config, "task3", nominal, lin, log, out.jobs, bar.update,
                                                             pool)
    if out.plots:
        for part in (0, 1):
            drawer.submit(plotting.tracking_task_figures, result, config, out, scenario_runs, summaries, part)
    written = upstream + [path] + (drawer.wait() if own else [])
    return result, written


def main(argv=None):
    args = cli.build_parser(__doc__, FLAGS).parse_args(argv)
    config = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    cli.check_limits(config, ("task3",))
    style.setup(out.show, out.plots)
    print(console.config_line(config, "task3"))
    with cli.trials_pool(out, config) as pool:
        result, written = run(config, out, pool=pool)
    style.show()
    console.files_written(map(pipeline.relative, written))
    s = config.tracking
    return cli.exit_status(result.metrics, "Task 3", s.settle_tol, s.settle_window)


if __name__ == "__main__":
    sys.exit(cli.run(main))
