"""Benchmark: a basin map on the fork pool and on a dask LocalCluster, with 1 and 2 workers.

Run: python -m benchmarks.bench_basin [--grid 21] [--T 30.5] [--skip-one]

The baseline, measured in the same run, is the fork pool with 2 processes (``--executor fork --jobs 2``).
Against it: a dask ``LocalCluster`` of 2 worker processes (target: at least 0.9x its cells a second), and
each pool with 1 worker (target: 2 workers at least 1.8x faster than 1). The cluster's start-up is timed
apart (it is paid once per run, not per map). Every map is checked equal to the baseline's
(``np.array_equal`` on every status and error). Then the cells a second per worker of each controller (its
loops over the worker-seconds they took), from which docs/scaling.md sizes a cluster. The load average is
printed before and after: on a shared machine every ratio is only as good as the quiet it was measured in.
"""

import argparse
import pathlib
import time

import numpy as np

from flexlink.app import config, pipeline, regions
from flexlink.base import executor

ROOT = pathlib.Path(__file__).resolve().parents[1]


def load():
    return pathlib.Path("/proc/loadavg").read_text().split()[:3] if pathlib.Path("/proc/loadavg").exists() else "?"


def timed_map(cfg, results, n, pool):
    t0 = time.perf_counter()
    study = regions.basin(cfg, results, n, pool=pool, log=lambda line: None)
    return study, time.perf_counter() - t0


def same(a, b):
    return all(np.array_equal(a.arrays[f"{k}_{name}"], b.arrays[f"{k}_{name}"])
               for k in regions.BASIN_CONTROLLERS for name in ("status", "last_window_error", "max_error"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grid", type=int, default=21, help="cells a side (default 21)")
    parser.add_argument("--T", type=float, default=None, help="Task 2's horizon (default the report's 30.5 s)")
    parser.add_argument("--skip-one", action="store_true", help="leave out the runs with 1 worker")
    parser.add_argument("--results", default=str(ROOT / "results"))
    args = parser.parse_args()
    cfg = config.DEFAULT if args.T is None else config.build([("task2.T", args.T, "bench")])
    n, cells = args.grid, len(regions.BASIN_CONTROLLERS) * args.grid ** 2
    pipeline.ensure_nominal(cfg, args.results)
    print(f"basin {n} x {n} x {len(regions.BASIN_CONTROLLERS)} controllers = {cells} loops of "
          f"{round(cfg.task2.T / cfg.dt)} steps; load average before: {' '.join(load())}")
    base, base_s = timed_map(cfg, args.results, n, executor.ForkPool(2))
    rows = [("fork, 2 processes (baseline)", base_s, 1.0, True)]
    t0 = time.perf_counter()
    with executor.open_pool("dask", 2) as pool:
        start_s = time.perf_counter() - t0
        study, seconds = timed_map(cfg, args.results, n, pool)
        rows.append(("dask LocalCluster, 2 workers", seconds, base_s / seconds, same(base, study)))
    if not args.skip_one:
        study, one_s = timed_map(cfg, args.results, n, executor.SerialPool())
        rows.append(("fork, 1 process (this one)", one_s, base_s / one_s, same(base, study)))
        with executor.open_pool("dask", 1) as pool:
            study, seconds = timed_map(cfg, args.results, n, pool)
            rows.append(("dask LocalCluster, 1 worker", seconds, base_s / seconds, same(base, study)))
    print(f"\n{'pool':32s} {'wall [s]':>9s} {'cells/s':>8s} {'x baseline':>10s}  same map")
    for name, seconds, ratio, equal in rows:
        print(f"{name:32s} {seconds:9.1f} {cells / seconds:8.2f} {ratio:10.2f}  {equal}")
    print(f"(the LocalCluster of 2 started in {start_s:.1f} s, not counted above)")
    if not args.skip_one:
        print(f"2 workers against 1: fork {one_s / base_s:.2f}x, dask {rows[3][1] / rows[1][1]:.2f}x faster "
              "(target at least 1.8x)")
    print(f"dask against fork, 2 workers each: {rows[1][2]:.2f}x the fork's cells a second (target at least 0.9x)")
    print("\ncells a second per worker, by controller (its loops over its worker-seconds, baseline run):")
    for key, label in zip(regions.BASIN_CONTROLLERS, base.arrays["labels"]):
        print(f"  {label:10s} {n * n / float(base.arrays[f'{key}_time_s']):8.2f}")
    per_cell = sum(float(base.arrays[f"{key}_time_s"]) for key in regions.BASIN_CONTROLLERS) / (n * n)
    print(f"  all three: {per_cell:.3f} worker-seconds a cell of the plane")
    print(f"load average after: {' '.join(load())}")


if __name__ == "__main__":
    main()
