"""Benchmark: the MPC controller of Task 4 against the QP solver on every step and the naive approach.

Run: python -m benchmarks.bench_mpc [--naive-steps 100]

Runs the full 6100-step closed loop of Task 4 (Set 1, the report's
perturbation, horizon 25, terminal cost-to-go) and prints the per-step
controller time (median, p95, max) and how many steps took the unconstrained
fast path. In the same run it replays every step's error through the QP
solver (DAQP) alone, times that path, and checks that both give the same
torque on every step (to 1e-12 N m). Over the first ``--naive-steps`` steps
it also measures the naive approach of the report's code, an ``Opti``
problem rebuilt at every step and solved by IPOPT; its time for the whole
loop is estimated from those steps and labelled so.
"""

import argparse
import pathlib
import time

import casadi as ca
import numpy as np

from flexlink.app import config, pipeline, runs
from flexlink.loop import nominal as nominal_mod
from flexlink.loop import simulate as simulate_mod

ROOT = pathlib.Path(__file__).resolve().parents[1]


def naive_controller(nominal, lin, mpc, Q, R):
    """The report's approach: build and solve an Opti problem with IPOPT at every step."""
    H = mpc.horizon
    A_ext = np.concatenate([lin.A, np.repeat(lin.A_end[None], H, axis=0)])
    B_ext = np.concatenate([lin.B, np.repeat(lin.B_end[None], H, axis=0)])

    def control(t, dx0, shift=None):
        opti = ca.Opti()
        dx = opti.variable(4, H + 1)
        du = opti.variable(1, H)
        J = 0
        for i in range(H):
            J += 0.5 * (ca.bilin(Q, dx[:, i], dx[:, i]) + R * du[i] ** 2)
            opti.subject_to(dx[:, i + 1] == A_ext[t + i] @ dx[:, i] + B_ext[t + i] @ du[i])
            opti.subject_to(opti.bounded(mpc.lb[t, i], du[i], mpc.ub[t, i]))
        J += 0.5 * ca.bilin(mpc.QT[t], dx[:, H], dx[:, H])
        opti.subject_to(dx[:, 0] == dx0)
        opti.minimize(J)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-10})
        sol = opti.solve()
        return min(max(nominal.u[t] + float(sol.value(du[0])), mpc.u_min), mpc.u_max), 0

    return control


def main():
    parser = argparse.ArgumentParser(description="MPC step time against the QP path and the naive approach")
    parser.add_argument("--naive-steps", type=int, default=100)
    parser.add_argument("--results", default=str(ROOT / "results"))
    args = parser.parse_args()
    cfg = config.DEFAULT
    nominal = pipeline.ensure_nominal(cfg, args.results)
    lin = nominal_mod.linearize(nominal)
    t0 = time.perf_counter()
    mpc, _ = runs.build_mpc(cfg, nominal, lin)
    print(f"MPC set-up (unconstrained gains and bounds of all {nominal.steps} windows, solver built once): "
          f"{time.perf_counter() - t0:.3f} s")
    x0 = nominal.x[0] + cfg.tracking.delta("task4")
    simulate_mod.simulate(nominal, mpc, x0)  # warm-up
    mpc.reset()
    t0 = time.perf_counter()
    closed = simulate_mod.simulate(nominal, mpc, x0)
    loop = time.perf_counter() - t0
    us = closed.step_time_s * 1e6
    print(f"fast MPC, {nominal.steps} steps: controller median {np.median(us):.2f} us, p95 "
          f"{np.percentile(us, 95):.2f} us, max {us.max():.0f} us; {mpc.steps_unconstrained} steps unconstrained, "
          f"{mpc.steps_qp} with the QP solver, {mpc.fallbacks} fallbacks; whole closed loop {loop:.3f} s")

    dx = closed.x[:-1] - nominal.x[:-1]
    t0 = time.perf_counter()
    for t in range(nominal.steps):
        mpc.window(t)  # what the former MPC condensed before its loop
    print(f"condensing all {nominal.steps} windows (the former set-up, not needed by the fast path): "
          f"{time.perf_counter() - t0:.2f} s")
    qp_us, worst = np.empty(nominal.steps), 0.0
    for t in range(nominal.steps):
        s0 = time.perf_counter()
        dU, status = mpc.solve_qp(t, dx[t])
        qp_us[t] = (time.perf_counter() - s0) * 1e6
        u_qp = min(max(nominal.u[t] + dU[0], mpc.u_min), mpc.u_max)
        worst = max(worst, abs(u_qp - closed.u[t]))
    print(f"the QP solver on every step: median {np.median(qp_us):.2f} us "
          f"({np.median(qp_us) / np.median(us):.1f}x the fast path's median); "
          f"largest torque difference {worst:.1e} N m ({'<=' if worst <= 1e-12 else '>'} 1e-12)")

    W = cfg.mpc
    Q, R, _ = W.matrices()
    naive = naive_controller(nominal, lin, mpc, Q, float(R[0, 0]))
    n = args.naive_steps
    naive_run = simulate_mod.simulate(nominal.head(n), naive, x0)
    naive_us = naive_run.step_time_s * 1e6
    diff = np.abs(naive_run.u - closed.u[:n]).max()
    print(f"naive Opti + IPOPT rebuilt each step, first {n} steps: median {np.median(naive_us) / 1e3:.1f} ms; "
          f"largest torque difference to the fast MPC there {diff:.1e} N m")
    print(f"ratio of median step times: {np.median(naive_us) / np.median(us):.0f}x; the naive loop would take "
          f"{np.median(naive_us) * nominal.steps / 1e6:.0f} s for {nominal.steps} steps (estimated from {n} steps)")


if __name__ == "__main__":
    main()
