"""Benchmark: the 200-trial robustness study of Task 4 (TV-LQR and MPC), batched, against one trial at a time.

Run: python -m benchmarks.bench_trials [--trials 200] [--baseline-trials 5]

The study advances all trials of a controller together: the plant steps as
one compiled sweep over the batch, the MPC applies its unconstrained move
wherever the window's bounds hold and calls the QP solver only for the trials
whose window has an active bound, and the trials are split over the cores
(``--jobs``). In the same run the baseline is the former approach: one trial
after another, the QP solver at every step; its time for all trials is
estimated from ``--baseline-trials`` trials and labelled so. Both give the
same torques (checked on the baseline's trials, to 1e-12 N m).
"""

import argparse
import pathlib
import time

import numpy as np

from flexlink.app import config, pipeline
from flexlink.app import trials as trials_mod
from flexlink.base import executor as workers
from flexlink.loop import nominal as nominal_mod
from flexlink.loop import simulate as simulate_mod

ROOT = pathlib.Path(__file__).resolve().parents[1]


def qp_every_step(mpc):
    """The former controller: the QP solver at every step, one trial at a time."""
    def control(t, dx, shift=None):
        dU, status = mpc.solve_qp(t, dx)
        return min(max(mpc.u_nom[t] + dU[0], mpc.u_min), mpc.u_max), status
    return control


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--baseline-trials", type=int, default=5)
    parser.add_argument("--results", default=str(ROOT / "results"))
    args = parser.parse_args()
    cfg = config.build([("tracking.trials", args.trials, "bench")])
    nominal = pipeline.ensure_nominal(cfg, args.results)
    lin = nominal_mod.linearize(nominal)
    items = trials_mod.controllers(cfg, "task4", nominal, lin)
    trials_mod.trials(config.build([("tracking.trials", 4, "bench")]), nominal, items, log=lambda line: None)
    print(f"{args.trials} trials, Set 1, {nominal.steps} steps each, {workers.cores()} cores")
    results = {}
    for jobs in (1, workers.cores()):
        t0 = time.perf_counter()
        summaries = trials_mod.trials(cfg, nominal, items, log=lambda line: None, jobs=jobs)
        total = time.perf_counter() - t0
        results[jobs] = total
        text = ", ".join(f"{s.name} {s.time_s:.2f} s" for s in summaries)
        print(f"batched, {jobs} process{'es' if jobs > 1 else ''}: {total:.2f} s ({text})")
        for s in summaries:
            print(f"  {s.line()}")
    mpc = items[1][4]
    for t in range(nominal.steps):
        mpc.window(t)  # the former MPC condensed every window before its loop: not timed
    deltas = simulate_mod.trial_perturbations(args.trials, cfg.tracking.seed,
                                              cfg.tracking.perturbation_high)[: args.baseline_trials]
    t0 = time.perf_counter()
    worst = 0.0
    for d in deltas:
        old = simulate_mod.simulate(nominal, qp_every_step(mpc), nominal.x[0] + d)
        new = simulate_mod.simulate(nominal, mpc, nominal.x[0] + d)
        worst = max(worst, float(np.max(np.abs(old.u - new.u))))
    per_trial = (time.perf_counter() - t0) / len(deltas)  # includes the fast run, removed below
    t0 = time.perf_counter()
    for d in deltas:
        simulate_mod.simulate(nominal, mpc, nominal.x[0] + d)
    per_trial -= (time.perf_counter() - t0) / len(deltas)
    estimate = per_trial * args.trials
    K_items = items[0]
    t0 = time.perf_counter()
    for d in deltas:
        K_items[2](nominal.x[0] + d)
    lqr = (time.perf_counter() - t0) / len(deltas) * args.trials
    print(f"baseline, one trial at a time, QP at every step: {per_trial:.2f} s per MPC trial; "
          f"{estimate + lqr:.1f} s for the study (estimated from {len(deltas)} trials)")
    print(f"largest torque difference between the two MPC paths on those trials: {worst:.1e} N m")
    best = min(results.values())
    print(f"speed-up of the batched study: {(estimate + lqr) / best:.0f}x")


if __name__ == "__main__":
    main()
