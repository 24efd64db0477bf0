"""Task 1: optimal transition between the equilibria tracking a step reference.

Runs two cases with Newton's method in closed-loop form: the report's final
one (T = 30.5 s, Q = diag(100, 100, 1, 1), R = 1) and its comparison
(T = 10 s, Q = diag(100, 100, 0.1, 0.1), R = 0.1). Figures go to
images/Task1/ and images/Task1_10s/, results to results/task1.npz and
results/task1_T10.npz.

    python main_task1.py [--set 1] [--T 30.5] [--T-compare 10] [--hessian exact] [--show]
"""

import pathlib
import sys

import cli
import newton
import optimal_trajectory
import plotting
from dynamics import PARAMETER_SETS
from equilibrium import equilibria


def parse(argv):
    parser = cli.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_common(parser, "images", "results")
    parser.add_argument("--T", type=cli.positive_float("--T"), default=30.5, help="horizon of the main case [s]")
    parser.add_argument("--T-compare", type=cli.positive_float("--T-compare"), default=10.0,
                        help="horizon of the comparison case [s] (default 10)")
    parser.add_argument("--max-iter", type=cli.int_at_least("--max-iter", 0), default=50,
                        help="at most this many Newton iterations (default 50)")
    parser.add_argument("--tol", type=cli.positive_float("--tol"), default=1e-6,
                        help="stop when ||du||_2 <= tol (default 1e-6)")
    parser.add_argument("--hessian", choices=newton.HESSIANS, default="gauss-newton")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    plotting.setup(args.show)
    out, res = pathlib.Path(args.out), pathlib.Path(args.results)
    _, (x_eq2, u_eq2) = equilibria(PARAMETER_SETS[args.param_set])
    print(f"x_eq1 = [0, 0, 0, 0], u_eq1 = 0 N m; x_eq2 = {x_eq2.round(6).tolist()}, u_eq2 = {u_eq2:.6g} N m")
    cases = [
        optimal_trajectory.Case(f"Task 1, T = {args.T:g} s", "step", args.T, (100.0, 100.0, 1.0, 1.0), 1.0,
                                out / "Task1", res / "task1.npz", (0, 1, 5)),
        optimal_trajectory.Case(f"Task 1, T = {args.T_compare:g} s", "step", args.T_compare,
                                (100.0, 100.0, 0.1, 0.1), 0.1, out / "Task1_10s", res / "task1_T10.npz", (0, 1, 5)),
    ]
    failed = []
    for case in cases:
        result = optimal_trajectory.run_case(case, args.param_set, args.dt, args.tol, args.max_iter, args.hessian,
                                             plots=not args.no_plots)
        print(f"{case.title}: {result.status} after {result.iterations} iterations, "
              f"||du|| = {result.descent_norm_history[-1]:.3e}, J = {result.cost:.10g}, "
              f"{result.solve_time_s:.3f} s")
        if not result.converged:
            failed.append(f"{case.title}: {result.status}")
    plotting.show()
    if failed:
        print("not converged: " + "; ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
