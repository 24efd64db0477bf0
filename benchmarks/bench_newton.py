"""Benchmark: Newton's method against CasADi + IPOPT on the default Task 2 problem.

Run: python -m benchmarks.bench_newton [--repeat 20]

Both solve the same discrete OCP (6100 samples, Set 1, Forward Euler) from the
same initial guess, in the same run. Newton runs to ||du|| <= 1e-6; IPOPT
(exact Hessian, multiple shooting, MUMPS) to its tolerance 1e-10. The
kernels of a new size are built once in a ``newton.Workspace`` before the
timed solves (that time is printed on its own); times are the best of
``--repeat`` solves, with the median beside it. Only the last result of each
solver is kept, as a run keeps one: the results of a solve own some 8 MB
(its iterates and directions), and keeping every one of them would time the
system's mapping of fresh memory as well. IPOPT's time to build its problem
is not counted. The ratio is IPOPT's solve time over Newton's; the machine's
load average is printed before and after.
"""

import argparse
import os
import time

import numpy as np

import dynamics
from flexlink.app import config, optimal_trajectory
from flexlink.solvers import newton
from flexlink.solvers.ocp_ipopt import solve_ipopt


def _load():
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main():
    parser = argparse.ArgumentParser(description="Newton vs IPOPT on Task 2")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    load = _load()
    cost, x0, u_init = optimal_trajectory.build_problem(config.DEFAULT, "task2")
    model = dynamics.model()
    rows = []
    for hessian in newton.HESSIANS:
        t0 = time.perf_counter()
        ws = newton.Workspace(model, cost.N, hessian)
        setup = time.perf_counter() - t0
        times = []
        for _ in range(args.repeat):
            best = newton.solve(model, cost, x0, u_init, hessian=hessian, max_iter=50, workspace=ws)
            times.append(best.solve_time_s)
        rows.append((f"Newton ({hessian})", min(times), float(np.median(times)), best.iterations, best.cost,
                     best.status, best.descent_norm_history[-1], setup))
    ip_times = []
    for _ in range(max(2, args.repeat // 5)):
        ip = solve_ipopt(cost, x0, np.tile(x0, (cost.N, 1)), u_init)
        ip_times.append(ip.solve_time_s)
    ip_best = min(ip_times)
    rows.append(("IPOPT (exact Hessian)", ip_best, float(np.median(ip_times)), ip.iterations, ip.cost, ip.status,
                 float("nan"), ip.build_time_s))

    print(f"Task 2: N = {cost.N} samples; best (median) of {args.repeat} solves, IPOPT of {len(ip_times)}; "
          f"load average before: {load}")
    print(f"{'solver':24s} {'best [ms]':>10s} {'median':>8s} {'iter':>5s} {'cost J':>21s} {'||du||':>9s} "
          f"{'setup [s]':>9s}  status")
    for name, t, med, it, J, status, norm, setup in rows:
        print(f"{name:24s} {1e3 * t:10.1f} {1e3 * med:8.1f} {it:5d} {J:21.13f} {norm:9.1e} {setup:9.2f}  {status}")
    print("setup: Newton's kernels compiled or loaded (fastcall cache); IPOPT's problem build (not counted)")
    for name, t, _, _, J, _, _, _ in rows[:2]:
        print(f"{name}: {ip_best / t:5.1f}x faster than IPOPT (best against best); "
              f"relative cost difference {(J - ip.cost) / ip.cost:+.1e}")
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
