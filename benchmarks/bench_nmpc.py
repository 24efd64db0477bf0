"""Benchmark: the non-linear MPC (real-time iteration) against the LTV MPC step and an IPOPT NMPC, in one run.

Run: python -m benchmarks.bench_nmpc [--ipopt-steps 200] [--horizons 25,100]

For each horizon, the full 6100-step closed loop of Task 4 (Set 1, terminal cost-to-go, default bounds)
from the report's perturbation and from four times it, with the LTV MPC and the NMPC by real-time
iteration (one QP a step), each run twice (the second timed): the controller's time per step (median,
p95), the NMPC's two phases (preparation, before the state is known; feedback, after), and the steps
that needed the QP solver. Then the NMPC with converged SQP (at most 20 QPs a step) on the same loops,
and, over the first ``--ipopt-steps`` steps of the 4x loop, an IPOPT NMPC: the same window problem as one
NLP (``ocp_ipopt.WindowNLP``, built once, warm-started by the previous solution shifted), which the
converged SQP must reproduce (first moves to 1e-7 N m). Its time for a whole loop is estimated from those
steps and labelled so. The targets are checked at the end.
"""

import argparse
import pathlib
import time

import numpy as np

from flexlink.app import config, pipeline, runs
from flexlink.loop.metrics import metrics
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import simulate
from flexlink.solvers.ocp_ipopt import WindowNLP

ROOT = pathlib.Path(__file__).resolve().parents[1]
TARGETS_US = {25: 30.0, 100: 120.0}  # the medians for the real-time iteration, preparation + feedback
DELTA = np.array(config.REPORT_PERTURBATIONS["task4"])


def timed_loop(nominal, mpc, x0):
    """The closed loop run twice (compiling and loading on the first), the second returned with its time."""
    simulate(nominal, mpc, x0)
    mpc.reset()
    t0 = time.perf_counter()
    closed = simulate(nominal, mpc, x0)
    return closed, time.perf_counter() - t0


def line(name, closed, mpc, seconds, bounds):
    us = closed.step_time_s * 1e6
    m = metrics(nominal_of[0], closed, *bounds)
    text = (f"  {name:14s} median {np.median(us):7.1f} us, p95 {np.percentile(us, 95):7.1f} us, "
            f"{mpc.steps_qp:5d} QP steps, loop {seconds:5.2f} s: {m.status}, last 5 s {m.last_window_error:.1e}")
    if hasattr(mpc, "prep_time_s"):
        text += (f"\n  {'':14s} preparation median {1e6 * np.median(mpc.prep_time_s):6.1f} us, feedback median "
                 f"{1e6 * np.median(mpc.feedback_time_s):6.1f} us, {mpc.iterations.mean():.2f} QPs a step")
    return text


nominal_of = [None]


def ipopt_controller(nominal, nmpc, Q, R, u_min, u_max, log):
    """The window problem of ``nmpc`` solved by IPOPT at every step, warm-started by the previous solution."""
    nlp = WindowNLP(nominal.model, nmpc.horizon, Q, R)
    state = {"guess": None}

    def control(t, dx, shift=None):
        x_ref, u_ref, P = nmpc.reference(t)
        guess = state["guess"]
        if guess is not None:
            guess = (np.vstack([guess.x[1:], guess.x[-1:]]), np.append(guess.u[1:], guess.u[-1]))
        sol = nlp.solve(nominal.x[t] + dx, x_ref, u_ref, P, u_min, u_max, guess)
        state["guess"] = sol
        log.append(sol.solve_time_s)
        return min(max(float(sol.u[0]), u_min), u_max), 0 if sol.success else 1

    return control


def horizon_case(nominal, H, args, results):
    cfg = config.build([("mpc.horizon", H, "bench")])
    lin = linearize(nominal)
    bounds = cfg.torque_bounds()
    ltv, _ = runs.build_mpc(cfg, nominal, lin)
    rti, _ = runs.build_mpc(config.build([("mpc.kind", "nonlinear", "bench")], base=cfg), nominal, lin)
    sqp, _ = runs.build_mpc(config.build([("mpc.kind", "nonlinear", "bench"), ("mpc.sqp_iterations", 20, "bench")],
                                         base=cfg), nominal, lin)
    print(f"\nH = {H} ({H * nominal.dt:g} s)")
    for scale in (1, 4):
        x0 = nominal.x[0] + scale * DELTA
        print(f" from {scale} x the report's delta:")
        for name, mpc in (("LTV MPC", ltv), ("NMPC RTI", rti), ("NMPC SQP 20", sqp)):
            closed, seconds = timed_loop(nominal, mpc, x0)
            print(line(name, closed, mpc, seconds, bounds))
            results[H, scale, name] = (closed, mpc)
    return cfg, sqp


def ipopt_case(nominal, cfg, sqp, results, steps):
    """The IPOPT NMPC over the first ``steps`` steps of the 4x loop, against the converged SQP."""
    Q, R, _ = cfg.mpc.matrices()
    u_min, u_max = cfg.torque_bounds()
    solves = []
    control = ipopt_controller(nominal, sqp, Q, float(R[0, 0]), u_min, u_max, solves)
    x0 = nominal.x[0] + 4 * DELTA
    closed = simulate(nominal.head(steps), control, x0)
    sqp_closed = results[cfg.mpc.horizon, 4, "NMPC SQP 20"][0]
    rti_closed = results[cfg.mpc.horizon, 4, "NMPC RTI"][0]
    ms = closed.step_time_s * 1e3
    diff = np.abs(closed.u - sqp_closed.u[:steps]).max()
    print(f"  IPOPT NMPC, first {steps} steps of the 4x loop: median {np.median(ms):.2f} ms a step "
          f"(IPOPT alone {1e3 * np.median(solves):.2f} ms); the whole loop would take "
          f"{np.median(ms) * nominal.steps / 1e3:.0f} s (estimated from {steps} steps)")
    print(f"  largest torque difference over those steps: to the converged SQP {diff:.1e} N m, to the RTI "
          f"{np.abs(closed.u - rti_closed.u[:steps]).max():.1e} N m")
    return np.median(ms) * 1e3, diff


def main():
    parser = argparse.ArgumentParser(description="NMPC step time against the LTV MPC and an IPOPT NMPC")
    parser.add_argument("--ipopt-steps", type=int, default=200)
    parser.add_argument("--horizons", default="25,100")
    parser.add_argument("--results", default=str(ROOT / "results"))
    args = parser.parse_args()
    nominal = nominal_of[0] = pipeline.ensure_nominal(config.DEFAULT, args.results)
    results, checks = {}, []
    for H in (int(h) for h in args.horizons.split(",")):
        cfg, sqp = horizon_case(nominal, H, args, results)
        ipopt_us, diff = ipopt_case(nominal, cfg, sqp, results, args.ipopt_steps)
        rti = results[H, 1, "NMPC RTI"][0]
        median = 1e6 * np.median(rti.step_time_s)
        ltv = 1e6 * np.median(results[H, 1, "LTV MPC"][0].step_time_s)
        checks.append((f"NMPC RTI, H = {H}, median step (report's delta)", f"{median:.1f} us",
                       f"<= {TARGETS_US.get(H, float('nan')):g} us", median <= TARGETS_US.get(H, np.inf),
                       f"LTV MPC {ltv:.1f} us, IPOPT NMPC {ipopt_us / 1e3:.1f} ms, same run"))
        checks.append((f"converged SQP = IPOPT, H = {H}", f"{diff:.1e} N m", "<= 1e-7 N m", diff <= 1e-7, ""))
    print("\ntargets:")
    for what, value, target, ok, note in checks:
        print(f"  {'PASS' if ok else 'MISS'}  {what}: {value} ({target}){'; ' + note if note else ''}")


if __name__ == "__main__":
    main()
