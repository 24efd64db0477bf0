"""Benchmark: the extra time per step of the Kalman filter, in the TV-LQR and in the MPC closed loops.

Run: python -m benchmarks.bench_estimator [--repeat 5]

Runs Task 4's closed loop (Set 1, the report's perturbation) step by step with
the TV-LQR of the MPC's weights and with the MPC, each with the exact state
(the baseline, in the same run) and with the Kalman filter on the angles only
(no noise, so both loops follow the same trajectory up to the filter's
transient). Prints the whole loop's time per step, best of ``--repeat``, the
difference, and the filter's set-up (its gains along the nominal).
"""

import argparse
import pathlib
import time

from flexlink.app import config, pipeline, runs
from flexlink.loop import nominal as nominal_mod
from flexlink.loop import simulate as simulate_mod

ROOT = pathlib.Path(__file__).resolve().parents[1]


def per_step(nominal, controller, x0, sensing, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate_mod.simulate(nominal, controller, x0, sensing=sensing)
        best = min(best, time.perf_counter() - t0)
    return best / nominal.steps * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--results", default=str(ROOT / "results"))
    args = parser.parse_args()
    base = config.DEFAULT
    nominal = pipeline.ensure_nominal(base, args.results)
    lin = nominal_mod.linearize(nominal)
    filtered = config.build([("tracking.measure", "positions", "bench")])
    t0 = time.perf_counter()
    sensing = runs.sensing_of(filtered, nominal, lin)
    print(f"filter gains along the nominal ({nominal.steps} steps): {time.perf_counter() - t0:.3f} s")
    mpc, K = runs.build_mpc(base, nominal, lin)
    x0 = nominal.x[0] + base.tracking.delta("task4")
    for name, controller in (("TV-LQR", simulate_mod.GainController(nominal.u, K)), ("MPC", mpc)):
        plain = per_step(nominal, controller, x0, None, args.repeat)
        with_filter = per_step(nominal, controller, x0, sensing, args.repeat)
        print(f"{name:7s} loop per step: exact state {plain:5.1f} us, with the filter {with_filter:5.1f} us "
              f"(+{with_filter - plain:.1f} us for the filter)")


if __name__ == "__main__":
    main()
