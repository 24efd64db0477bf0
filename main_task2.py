"""Task 2: optimal transition tracking a smooth trapezoidal-velocity reference.

The reference rests at eq1 until 13 s, moves to eq2 with a trapezoidal
velocity profile on [13, 17.5] s and rests there until T = 30.5 s (for
another --T, the window keeps the same fractions of the horizon). Newton's
method in closed-loop form (Q = diag(100, 100, 1, 1), R = 1) gives the optimal
trajectory that Tasks 3 to 5 track. Figures go to images/Task2/, results to
results/task2.npz.

    python main_task2.py [--set 1] [--T 30.5] [--hessian exact] [--show]
"""

import pathlib
import sys

import cli
import main_task1
import optimal_trajectory
import plotting

W = optimal_trajectory.TASK2_WEIGHTS


def main(argv=None):
    args = main_task1.parse(argv)
    plotting.setup(args.show)
    case = optimal_trajectory.Case(f"Task 2, T = {args.T:g} s", "smooth", args.T, W["Q"], W["R"],
                                   pathlib.Path(args.out) / "Task2", pathlib.Path(args.results) / "task2.npz",
                                   (0, 1, 2))
    result = optimal_trajectory.run_case(case, args.param_set, args.dt, args.tol, args.max_iter, args.hessian,
                                         plots=not args.no_plots)
    print(f"{case.title}: {result.status} after {result.iterations} iterations, "
          f"||du|| = {result.descent_norm_history[-1]:.3e}, J = {result.cost:.10g}, {result.solve_time_s:.3f} s")
    plotting.show()
    return 0 if result.converged else 1


if __name__ == "__main__":
    sys.exit(cli.run(main))
