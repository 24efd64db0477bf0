"""Task 3: TV-LQR tracking of Task 2's optimal trajectory from a perturbed state.

The gains come from the Riccati recursion along (x_opt, u_opt) with Task 2's
weights, backward from P_{N-1} = QT; the plant is the non-linear model,
started at x_opt_0 + delta. Figures go to images/Task3/, results to
results/task3.npz.

    python main_task3.py [--perturbation report|random|a,b,c,d] [--trials 200] [--pulse] [--mass-mismatch]
"""

import pathlib
import sys
import time

import numpy as np

import cli
import plotting
import results_io
import tracking


def parse(argv):
    parser = cli.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_common(parser, "images", "results")
    cli.add_tracking(parser, "Task 3")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    plotting.setup(args.show)
    t_start = time.perf_counter()
    nominal = tracking.Nominal.load(args.results, args.param_set, args.dt, args.T)
    K = tracking.task3_gains(nominal)
    delta = tracking.perturbation(args.perturbation, "task3", args.seed)
    closed = tracking.simulate_gains(nominal, K, delta)
    m = tracking.metrics(nominal, closed)
    print(f"Task 3, TV-LQR from delta = {np.round(delta, 4).tolist()}: {m.line()}")
    tracking.run_scenarios(nominal, {"TV-LQR": lambda d, plant, w: tracking.simulate_gains(nominal, K, d, plant, w)},
                           args.pulse, args.mass_mismatch)
    if args.trials:
        (summary,) = tracking.robustness(nominal, {"TV-LQR": lambda d: tracking.simulate_gains(nominal, K, d)},
                                         args.trials, args.seed)
        if not args.no_plots:
            fig = plotting.trial_error_norms(nominal.t, [summary], f"Task 3: {args.trials} perturbed starts")
            plotting.save(fig, pathlib.Path(args.out) / "Task3", "robustness")
    if not args.no_plots:
        plotting.tracking_figures(pathlib.Path(args.out) / "Task3", "Task 3 (TV-LQR)", nominal, closed)
    save(pathlib.Path(args.results) / "task3.npz", nominal, closed, delta, K, m, time.perf_counter() - t_start)
    plotting.show()
    return 0


def save(path, nominal, closed, delta, K, m, wall_time):
    results_io.save(
        path, t=nominal.t, x=closed.x, u=closed.u, dt=nominal.dt, param_set=nominal.param_set,
        params=nominal.params.as_array(), wall_time_s=wall_time, x_opt=nominal.x, u_opt=nominal.u, delta=delta,
        K=K, max_error=m.max_error, final_error=m.final_error, settling_time_s=m.settling_time,
    )


def load_or_run(results_dir, param_set=1, dt=0.005, T=30.5, log=print):
    """Task 3's result arrays; rerun with the defaults (no figures) when missing or stale."""
    return tracking.load_or_rerun("task3", results_io.TRACKING_KEYS, main, results_dir, param_set, dt, T, log)


if __name__ == "__main__":
    sys.exit(cli.run(main))
