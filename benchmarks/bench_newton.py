"""Benchmark: Newton's method against CasADi + IPOPT on the default Task 2 problem.

Run: python benchmarks/bench_newton.py [--repeat 3]

Both solve the same discrete OCP (6100 samples, Set 1, Forward Euler) from the
same initial guess, in the same run. Newton runs to ||du|| <= 1e-6; IPOPT
(exact Hessian, multiple shooting, MUMPS) to its tolerance 1e-10. Times are
the best of ``--repeat`` runs after one warm-up run that builds and compiles
the model and kernels (reported separately). The ratio is IPOPT's solve time
over Newton's; IPOPT's time to build its problem is not counted.
"""

import argparse
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import newton  # noqa: E402
import optimal_trajectory  # noqa: E402
from dynamics import PARAMETER_SETS  # noqa: E402
from ocp_ipopt import solve_ipopt  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description="Newton vs IPOPT on Task 2")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    W = optimal_trajectory.TASK2_WEIGHTS
    cost, x0, u_init = optimal_trajectory.build_problem("smooth", 30.5, 5e-3, PARAMETER_SETS[1], W["Q"], W["R"])
    t0 = time.perf_counter()
    newton.solve(cost, x0, u_init)
    newton.solve(cost, x0, u_init, hessian="exact")
    print(f"warm-up (model derivation, kernel compilation or cache load, first solves): "
          f"{time.perf_counter() - t0:.2f} s")

    rows = []
    for hessian in newton.HESSIANS:
        runs = [newton.solve(cost, x0, u_init, hessian=hessian) for _ in range(args.repeat)]
        best = min(runs, key=lambda r: r.solve_time_s)
        rows.append((f"Newton ({hessian})", best.solve_time_s, best.iterations, best.cost, best.status,
                     best.descent_norm_history[-1]))
    ip_runs = [solve_ipopt(cost, x0, np.tile(x0, (cost.N, 1)), u_init) for _ in range(args.repeat)]
    ip = min(ip_runs, key=lambda r: r.solve_time_s)
    rows.append(("IPOPT (exact Hessian)", ip.solve_time_s, ip.iterations, ip.cost, ip.status, float("nan")))

    print(f"Task 2: N = {cost.N} samples, best of {args.repeat}")
    print(f"{'solver':24s} {'time [s]':>9s} {'iter':>5s} {'cost J':>22s} {'||du||':>10s}  status")
    for name, t, it, J, status, norm in rows:
        print(f"{name:24s} {t:9.3f} {it:5d} {J:22.13f} {norm:10.2e}  {status}")
    print(f"IPOPT problem build: {ip.build_time_s:.3f} s (not counted)")
    for name, t, _, J, _, _ in rows[:2]:
        print(f"{name}: {ip.solve_time_s / t:5.1f}x faster than IPOPT; "
              f"relative cost difference {(J - ip.cost) / ip.cost:+.2e}")


if __name__ == "__main__":
    main()
