"""Task 4: linear time-varying MPC with torque bounds, tracking Task 2's optimum.

At each step a condensed QP over the next --horizon steps (default 25, 0.125 s)
on the linearized error dynamics, Q = diag(200, 200, 1, 1), R = 0.1, terminal
weight Q (or the DARE solution, --terminal dare), with u_min <= u_opt + du <=
u_max; only the first correction is applied to the non-linear plant. It is
compared with Task 3's TV-LQR from the same perturbation. Figures go to
images/Task4/, results to results/task4.npz.

    python main_task4.py [--perturbation report|random|a,b,c,d] [--horizon 25] [--u-min -1.5] [--u-max 15]
                         [--terminal Q|dare] [--trials 200] [--pulse] [--mass-mismatch]
"""

import pathlib
import sys
import time

import numpy as np

import cli
import dynamics
import plotting
import results_io
import tracking
from equilibrium import equilibria
from solver_MPC import SOLVERS, LTVMPC


def parse(argv):
    parser = cli.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_common(parser, "images", "results")
    cli.add_tracking(parser, "Task 4")
    parser.add_argument("--horizon", type=cli.int_at_least("--horizon", 1), default=25,
                        help="prediction horizon [steps] (default 25)")
    parser.add_argument("--u-min", type=cli.finite_float("--u-min"), default=None,
                        help="lower torque bound [N m] (default -1.5 for Set 1, scaled with u_eq2 otherwise)")
    parser.add_argument("--u-max", type=cli.finite_float("--u-max"), default=None,
                        help="upper torque bound [N m] (default 15 for Set 1, scaled with u_eq2 otherwise)")
    parser.add_argument("--terminal", choices=("Q", "dare"), default="Q", help="terminal weight (default Q)")
    parser.add_argument("--solver", choices=SOLVERS, default="daqp", help="CasADi QP plugin (default daqp)")
    args = parser.parse_args(argv)
    u_min, u_max = tracking.default_bounds(args.param_set)
    args.u_min = u_min if args.u_min is None else args.u_min
    args.u_max = u_max if args.u_max is None else args.u_max
    if not args.u_min < args.u_max:
        parser.error(f"--u-min must be below --u-max, got {args.u_min:g} >= {args.u_max:g}")
    return args


def build_mpc(nominal, args, fallback_K):
    """The MPC of ``args`` along ``nominal``, padded with the final equilibrium."""
    _, (x_eq2, u_eq2) = equilibria(nominal.params)
    A_pad, B_pad = dynamics.jacobians(x_eq2, u_eq2, nominal.params, nominal.dt)
    W = tracking.MPC_WEIGHTS
    return LTVMPC(nominal.A, nominal.B, nominal.u, np.diag(W["Q"]), W["R"], args.horizon, args.u_min, args.u_max,
                  A_pad, B_pad, u_eq2, fallback_K, terminal=args.terminal, solver=args.solver)


def main(argv=None):
    args = parse(argv)
    plotting.setup(args.show)
    t_start = time.perf_counter()
    nominal = tracking.Nominal.load(args.results, args.param_set, args.dt, args.T)
    K = tracking.task3_gains(nominal)
    mpc = build_mpc(nominal, args, K)
    delta = tracking.perturbation(args.perturbation, "task4", args.seed)
    closed = tracking.simulate_controller(nominal, mpc, delta)
    fallbacks = mpc.fallbacks
    lqr = tracking.simulate_gains(nominal, K, delta)
    bounds = (args.u_min, args.u_max)
    m = tracking.metrics(nominal, closed, *bounds)
    us = closed.step_time_s * 1e6
    print(f"Task 4, MPC (horizon {args.horizon}, terminal {args.terminal}, {args.solver}, bounds [{args.u_min:g}, "
          f"{args.u_max:g}] N m) from delta = {np.round(delta, 4).tolist()}:\n  MPC:    {m.line()}")
    print(f"  TV-LQR: {tracking.metrics(nominal, lqr, *bounds).line()}")
    print(f"  MPC step time: median {np.median(us):.1f} us, p95 {np.percentile(us, 95):.1f} us, max {us.max():.0f} us; "
          f"loop {closed.step_time_s.sum():.3f} s; QP fallbacks: {fallbacks}")

    simulators = {
        "TV-LQR": lambda d, plant, w: tracking.simulate_gains(nominal, K, d, plant, w),
        f"MPC (terminal {args.terminal})": lambda d, plant, w: tracking.simulate_controller(nominal, mpc, d, plant, w),
    }
    tracking.run_scenarios(nominal, simulators, args.pulse, args.mass_mismatch, *bounds)
    folder = pathlib.Path(args.out) / "Task4"
    if args.trials:
        summaries = tracking.robustness(
            nominal, {name: (lambda d, s=sim: s(d, None, None)) for name, sim in simulators.items()},
            args.trials, args.seed, *bounds)
        if not args.no_plots:
            fig = plotting.trial_error_norms(nominal.t, summaries, f"Task 4: {args.trials} perturbed starts")
            plotting.save(fig, folder, "robustness")
    if not args.no_plots:
        plotting.tracking_figures(folder, "Task 4 (MPC)", nominal, closed, bounds, "torque_correction")
        plotting.save(plotting.controller_comparison(nominal, lqr, closed, bounds), folder, "mpc_vs_tvlqr")
    results_io.save(
        pathlib.Path(args.results) / "task4.npz", t=nominal.t, x=closed.x, u=closed.u, dt=nominal.dt,
        param_set=nominal.param_set, params=nominal.params.as_array(), wall_time_s=time.perf_counter() - t_start,
        x_opt=nominal.x, u_opt=nominal.u, delta=delta, u_min=args.u_min, u_max=args.u_max, horizon=args.horizon,
        qp_time_s=closed.step_time_s, qp_status=closed.status, fallbacks=fallbacks, terminal=args.terminal,
        x_tvlqr=lqr.x, u_tvlqr=lqr.u, max_error=m.max_error, final_error=m.final_error,
    )
    plotting.show()
    return 0


def load_or_run(results_dir, param_set=1, dt=0.005, T=30.5, log=print):
    """Task 4's result arrays; rerun with the defaults (no figures) when missing or stale."""
    return tracking.load_or_rerun("task4", results_io.MPC_KEYS, main, results_dir, param_set, dt, T, log)


if __name__ == "__main__":
    sys.exit(cli.run(main))
