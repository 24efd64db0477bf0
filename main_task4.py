"""Task 4: MPC with torque bounds, tracking Task 2's optimum.

At each step a condensed QP over the next --horizon steps (default 25,
0.125 s) on the linearized error dynamics, Q = diag(200, 200, 1, 1), R = 0.1
(--Q, --R), with u_min <= u_opt + du <= u_max; only the first correction is
applied to the non-linear plant. The terminal weight is the cost-to-go of
the unconstrained problem with the same weights (--terminal cost-to-go, the
default), Q (the report's code) or the DARE solution. --mpc nonlinear solves
the same window problem on the non-linear model by real-time iteration (one
QP a step, linearized along the previous solution; --sqp-iterations N
iterates to convergence). It is compared with the TV-LQR with the same
weights from the same perturbation, unbounded and clipped to the bounds.
With figures, Task 4's cases follow (app/cases.py): a push that puts both
bounds to work, the MPC with H = 5, 25 and 100 there, and the non-linear
MPC against the LTV MPC and the clipped TV-LQR from the report's
perturbation and four times it (results/task4_cases.npz). The run exits 1
when the closed loop diverged or was lost. Figures go to images/Task4/, results to
results/task4.npz (under a sub-folder named after the settings when they
differ from the defaults).

    python main_task4.py [--perturbation report|random|a,b,c,d] [--horizon 25] [--u-min -1.5] [--u-max 15]
                         [--terminal cost-to-go|Q|dare] [--mpc ltv|nonlinear] [--sqp-iterations 1]
                         [--trials 200] [--pulse] [--mass-mismatch 0.1]
"""

import sys

import numpy as np

from flexlink import cli
from flexlink.app import cases, limits, pipeline, runs, trials
from flexlink.loop.nominal import bounds_warning, linearize
from flexlink.present import case_plots, console, plotting, style

FLAGS = (cli.COMMON + cli.NOMINAL + cli.TRACKING + cli.MPC + cli.MPC_KIND
         + cli.weight_flags("mpc", cli.WEIGHTS["mpc"]))


def _report(result, config, log):
    mpc, m, name = result.mpc, result.metrics, config.mpc.label
    us = result.closed.step_time_s * 1e6
    log(f"Task 4, {name}, delta = {result.delta.round(3).tolist()}: {m.status}")
    log(f"  H = {mpc.horizon}, terminal {mpc.terminal}, bounds [{mpc.u_min:g}, {mpc.u_max:g}] N m")
    log("  (TV-LQR: the MPC's weights, the DARE cost at the end, no bounds, from the same state)")
    conditions = runs.conditions(config)
    if conditions:
        log(f"  conditions: {conditions}")
    log(f"  MPC:    {m.line()}")
    if conditions:
        log(f"          {m.noise_line()}")
    log(f"  TV-LQR: {result.comparison_metrics.line('over the bounds by')}")
    log(f"  MPC steps: {mpc.steps_unconstrained} unconstrained, {mpc.steps_qp} QP ({mpc.solver_name}), "
        f"{mpc.fallbacks} fallbacks; median {np.median(us):.1f} us, max {us.max():.0f} us")
    if config.mpc.kind == "nonlinear":
        log(f"  phases: preparation median {1e6 * np.median(mpc.prep_time_s):.1f} us, feedback median "
            f"{1e6 * np.median(mpc.feedback_time_s):.1f} us; {mpc.iterations.mean():.2f} QPs a step on average")


def run(config, out, log=print, drawer=None, pool=None):
    """Task 4: its closed loop, scenarios and trials, its result file and its figures (drawn through
    ``drawer``, see ``main_task1.run``; the trials on ``pool`` when given, a dask cluster). Returns
    ``(TrackingRun, files)``."""
    own = drawer is None
    drawer = plotting.Drawer.for_outputs(out) if own else drawer
    upstream = []
    nominal = pipeline.ensure_nominal(config, out.results, log, upstream)
    lin = linearize(nominal)
    u_min, u_max = config.torque_bounds()
    for warning in (bounds_warning(nominal, u_min, u_max, lin.u_end), limits.mpc_time_warning(config)):
        if warning:
            log(warning)
    result, path = pipeline.compute_tracking(config, "task4", out.results, nominal, lin)
    _report(result, config, log)
    groups = trials.COUNTS["task4"] if config.tracking.trials else 0  # one update per controller's trials
    with console.Progress(f"{config.tracking.trials} trials", groups) as bar:
        scenario_runs, summaries = trials.task_studies(config, "task4", nominal, lin, log, out.jobs, bar.update,
                                                       pool)
    written = upstream + [path]
    if out.plots:
        for part in (0, 1):
            drawer.submit(plotting.tracking_task_figures, result, config, out, scenario_runs, summaries, part)
        log("Task 4's cases (both bounds at work, the horizons, the non-linear MPC):")
        found = cases.compute(config, nominal, lin, log, result)
        written.append(cases.save(config, out.results, nominal, found))
        result = result._replace(cases=found)
        drawer.submit(case_plots.case_figures, found, nominal, config.task2.transition[0],
                      config.folder(out.out, "task4", "Task4"), out.formats, out.dpi)
    return result, written + (drawer.wait() if own else [])


def main(argv=None):
    args = cli.build_parser(__doc__, FLAGS).parse_args(argv)
    config = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    cli.check_limits(config, ("task4",))
    style.setup(out.show, out.plots)
    print(console.config_line(config, "task4"))
    with cli.trials_pool(out, config) as pool:
        result, written = run(config, out, pool=pool)
    style.show()
    console.files_written(map(pipeline.relative, written))
    s = config.tracking
    return cli.exit_status(result.metrics, "Task 4", s.settle_tol, s.settle_window)


if __name__ == "__main__":
    sys.exit(cli.run(main))
