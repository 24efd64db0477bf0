"""Benchmark: the MPC controller of Task 4 against the naive approach of the report's code.

Run: python benchmarks/bench_mpc.py [--naive-steps 100]

Runs the full 6100-step closed loop of Task 4 (Set 1, report perturbation,
horizon 25) and prints the per-step controller time (median, p95, max) and the
loop time. In the same run it measures, over the first ``--naive-steps``
steps, the naive approach: an ``Opti`` problem rebuilt at every step and
solved with IPOPT; it checks that both apply the same torques there and prints
the ratio of the median step times.
"""

import argparse
import pathlib
import sys
import time

import casadi as ca
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import main_task4  # noqa: E402
import tracking  # noqa: E402


def naive_controller(nominal, mpc, Q, R):
    """The report's approach: build and solve an Opti problem with IPOPT at every step."""
    H = mpc.horizon
    A_ext = np.concatenate([nominal.A, np.repeat(mpc.A_pad[None], H, axis=0)])
    B_ext = np.concatenate([nominal.B, np.repeat(mpc.B_pad[None], H, axis=0)])

    def control(t, dx0):
        opti = ca.Opti()
        dx = opti.variable(4, H + 1)
        du = opti.variable(1, H)
        J = 0
        for i in range(H):
            J += 0.5 * (ca.bilin(Q, dx[:, i], dx[:, i]) + R * du[i] ** 2)
            opti.subject_to(dx[:, i + 1] == A_ext[t + i] @ dx[:, i] + B_ext[t + i] @ du[i])
            opti.subject_to(opti.bounded(mpc.qp.lb[t, i], du[i], mpc.qp.ub[t, i]))
        J += 0.5 * ca.bilin(mpc.QT, dx[:, H], dx[:, H])
        opti.subject_to(dx[:, 0] == dx0)
        opti.minimize(J)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-10})
        sol = opti.solve()
        return min(max(nominal.u[t] + float(sol.value(du[0])), mpc.u_min), mpc.u_max), 0

    return control


def main():
    parser = argparse.ArgumentParser(description="MPC step time against the naive Opti + IPOPT approach")
    parser.add_argument("--naive-steps", type=int, default=100)
    args = parser.parse_args()
    run_args = main_task4.parse(["--results", str(ROOT / "results")])
    nominal = tracking.Nominal.load(run_args.results)
    K = tracking.task3_gains(nominal)
    t0 = time.perf_counter()
    mpc = main_task4.build_mpc(nominal, run_args, K)
    print(f"MPC set-up (condensed QPs of all {nominal.T} steps, solver built once): {time.perf_counter() - t0:.3f} s")
    delta = tracking.perturbation("report", "task4")

    tracking.simulate_controller(nominal, mpc, delta)  # warm-up
    t0 = time.perf_counter()
    closed = tracking.simulate_controller(nominal, mpc, delta)
    loop = time.perf_counter() - t0
    us = closed.step_time_s * 1e6
    print(f"fast MPC, {nominal.T} steps: controller median {np.median(us):.1f} us, p95 {np.percentile(us, 95):.1f} us, "
          f"max {us.max():.0f} us; whole closed loop {loop:.3f} s; fallbacks {np.count_nonzero(closed.status)}")

    W = tracking.MPC_WEIGHTS
    naive = naive_controller(nominal, mpc, np.diag(W["Q"]), W["R"])
    n = args.naive_steps
    naive_run = tracking.simulate_controller(nominal.head(n), naive, delta)
    naive_us = naive_run.step_time_s * 1e6
    print(f"naive Opti + IPOPT rebuilt each step, first {n} steps: median {np.median(naive_us) / 1e3:.1f} ms, "
          f"p95 {np.percentile(naive_us, 95) / 1e3:.1f} ms")
    diff = np.abs(naive_run.u - closed.u[:n]).max()
    print(f"largest torque difference between the two over those steps: {diff:.2e} N m")
    print(f"ratio of median step times: {np.median(naive_us) / np.median(us):.0f}x; "
          f"the naive loop would take {np.median(naive_us) * nominal.T / 1e6:.0f} s for {nominal.T} steps")


if __name__ == "__main__":
    main()
