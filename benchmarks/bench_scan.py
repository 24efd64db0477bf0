"""Benchmark: the window QP's Riccati pass as chunked scans (``ltv_solver_LQR.BoxPass``, ``flexlink.base.scan``)
against the same pass with one kernel of the whole window each way, compiled for its horizon
(``BoxPass(n, H, lengths=(H,))``, what the MPCs did before), in one run.

Run: python -m benchmarks.bench_scan [--horizons 25,100,400,4000] [--repeat 25]

Two measures:

- a pass: the best of ``--repeat`` rounds of 1000 passes on one window (the report's Q and R, a stable
  linearization), the two kinds alternately on the same data; their outputs are checked equal bit for bit;
- a new horizon, in a fresh process on an empty compile cache after a first horizon of 25 (whose build
  compiles: the chunked pass its one library, the whole-window pass its kernel): the chunked pass is then
  built from the loaded library, the whole-window pass compiles a kernel for each horizon (the C compiler's
  run included); and, in a second fresh process on that cache, the first pass of the process at the new
  horizon (the chunked pass generates its C code for the cache's key and loads the library).

Prints the load average before and after, and the ratio of each pair.
"""

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import timeit

import numpy as np

from ltv_solver_LQR import BoxPass, box_layouts

ROOT = pathlib.Path(__file__).resolve().parents[1]
NEW_HORIZON = """
import sys, time
from ltv_solver_LQR import BoxPass
kind, H = sys.argv[1], int(sys.argv[2])
build = (lambda h: BoxPass(4, h)) if kind == "chunked" else (lambda h: BoxPass(4, h, lengths=(h,)))
t0 = time.perf_counter()
if sys.argv[3] == "cold":
    build(25)
t1 = time.perf_counter()
build(H)
print(t1 - t0, time.perf_counter() - t1)
"""


def window(H, seed=0):
    rng = np.random.default_rng(seed)
    L = box_layouts(4)
    A, B = np.eye(4) + 0.01 * rng.standard_normal((H, 4, 4)), 0.01 * rng.standard_normal((H, 4))
    W = np.concatenate([np.tile(np.diag([200.0, 200, 1, 1]).ravel(), (H, 1)), np.zeros((H, 4)), np.full((H, 1), 0.1)],
                       axis=1)
    return dict(lin=L.lin.pack((H,), A=A, B=B, c=0.0), W=W, g=rng.normal(0, 0.1, (H, 5)),
                V_end=L.value.pack(P=100 * np.eye(4), p=np.zeros(4)), x0=np.ones(4), lo=np.full(H, -0.5),
                hi=np.full(H, 0.5), active_lo=(np.arange(H) % 3 == 0) * 1.0, active_hi=np.zeros(H))


def pass_times(H, repeat):
    chunked, whole = BoxPass(4, H), BoxPass(4, H, lengths=(H,))
    for kernel in (chunked, whole):
        for name, value in window(H).items():
            kernel.input(name)[:] = np.ravel(value)
    chunked.evaluate()
    whole.evaluate()
    same = all(np.array_equal(chunked.output(k), whole.output(k)) for k in ("x", "u", "mu", "lam", "next_lo",
                                                                             "next_hi", "changed", "residual"))
    best = [np.inf, np.inf]
    for _ in range(repeat):  # alternately, so that a slow spell of the machine slows both
        for i, kernel in enumerate((chunked, whole)):
            best[i] = min(best[i], timeit.timeit(kernel.evaluate, number=1000))
    times = [1e3 * b for b in best]
    return times, same, len(chunked._back._chunks)


def new_horizon(kind, H):
    """``(first build at H = 25 on an empty cache, then H, H as a fresh process's first on that cache)`` [s]."""
    times = []
    with tempfile.TemporaryDirectory() as folder:
        env = dict(os.environ, FLEXLINK_CACHE=os.path.join(folder, "cache"))
        for cache in ("cold", "warm"):
            done = subprocess.run([sys.executable, "-c", NEW_HORIZON, kind, str(H), cache], cwd=ROOT, env=env,
                                  capture_output=True, text=True, check=True)
            times.append([float(v) for v in done.stdout.split()[-2:]])
    return times[0][0], times[0][1], times[1][1]


def main(argv=None):
    parser = argparse.ArgumentParser(description="The Riccati pass as chunked scans against one whole-window kernel")
    parser.add_argument("--horizons", default="25,100,400,4000")
    parser.add_argument("--repeat", type=int, default=25)
    args = parser.parse_args(argv)
    horizons = [int(h) for h in args.horizons.split(",")]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("one pass (best of rounds of 1000), chunked scans against one whole-window kernel:")
    for H in horizons:
        (c, w), same, chunks = pass_times(H, args.repeat)
        print(f"  H = {H:5d}: chunked {c:8.1f} us ({chunks} chunks a direction), whole window {w:8.1f} us; "
              f"ratio {w / c:4.2f}; outputs {'equal bit for bit' if same else 'DIFFERENT'}", flush=True)
    print("a new horizon: after H = 25 in a fresh process on an empty compile cache; then first in a fresh "
          "process on that cache [ms]:")
    for H in horizons[1:]:
        (c0, c, cw), (w0, w, ww) = new_horizon("chunked", H), new_horizon("whole", H)
        print(f"  H = {H:5d}: chunked {1e3 * c:7.1f} (first compile {1e3 * c0:6.0f}; fresh process {1e3 * cw:6.1f}), "
              f"whole window {1e3 * w:7.1f} (first compile {1e3 * w0:6.0f}; fresh process {1e3 * ww:6.1f}); "
              f"ratio {w / c:5.0f}", flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
