"""Benchmark: the start-up of the scripts, phase by phase, here and in an earlier commit, in the same run.

Run: python -m benchmarks.bench_startup [--baseline 38bfbc3] [--repeat 5]

For each tree, in fresh processes (warm kernel cache, warm cache of generated
code; the best of ``--repeat``):

- ``python main_task2.py --no-plots``, the whole process, and ``python -c
  "import run_all"`` (every script's imports);
- the phases of the set-up before the first solve, timed one after the other
  in one process: the imports of numpy and CasADi, of the project (what
  ``main_task2`` imports), the equilibria (the configuration checks them: the
  SymPy derivation of ``G`` before this issue), the model (the derivation and
  its CasADi functions), Newton's workspace (its kernels from the compile
  cache), and pyplot (what a run with figures imports before it forks its
  drawing workers).
"""

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASELINE = "38bfbc3"

PHASES = r"""
import time
t = [time.perf_counter()]
def mark():
    t.append(time.perf_counter())
import numpy, casadi
mark()
import main_task2
mark()
import dynamics, equilibrium
equilibrium.equilibria()
mark()
model = dynamics.model()
mark()
from flexlink.app import config, optimal_trajectory
from flexlink.solvers import newton
cost, x0, u_init = optimal_trajectory.build_problem(config.DEFAULT, "task2")
newton.Workspace(model, cost.N)
mark()
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot
mark()
import sys
print(" ".join(f"{b - a:.4f}" for a, b in zip(t, t[1:])), "sympy" in sys.modules)
"""
NAMES = ("numpy + CasADi", "the project's imports", "equilibria", "model", "Newton's workspace", "pyplot")


def best_of(cmd, cwd, repeat):
    subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)  # warm: caches, disk
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


def phases(cwd, repeat):
    """The best time of each phase over ``repeat`` processes, and whether SymPy was imported."""
    runs = [subprocess.run([sys.executable, "-c", PHASES], cwd=cwd, check=True, capture_output=True,
                           text=True).stdout.split() for _ in range(repeat + 1)][1:]
    return [min(float(r[i]) for r in runs) for i in range(len(NAMES))], runs[-1][-1] == "True"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default=BASELINE)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-startup-"))
    base = tmp / "baseline"
    subprocess.run(["git", "worktree", "add", "--detach", str(base), args.baseline], cwd=ROOT, check=True,
                   capture_output=True)
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; best of {args.repeat}")
    try:
        rows = {}
        for name, tree in (("baseline", base), ("this tree", ROOT)):
            out = ["--out", str(tmp / f"{name}-img"), "--results", str(tmp / f"{name}-res")]
            rows[name] = dict(
                task2=best_of([sys.executable, "main_task2.py", "--no-plots", *out], tree, args.repeat),
                imports=best_of([sys.executable, "-c", "import run_all"], tree, args.repeat),
                phases=phases(tree, args.repeat))
        b, h = rows["baseline"], rows["this tree"]
        print(f"{'':44s} {args.baseline:>10s} {'this tree':>10s}")
        for label, key in (("python main_task2.py --no-plots (whole)", "task2"), ("python -c 'import run_all'",
                                                                                 "imports")):
            print(f"{label:44s} {b[key]:9.2f}s {h[key]:9.2f}s  {b[key] / h[key]:5.1f}x")
        print("set-up before the first solve, phase by phase:")
        for i, name in enumerate(NAMES):
            print(f"  {name:42s} {b['phases'][0][i]:9.3f}s {h['phases'][0][i]:9.3f}s")
        print(f"  {'SymPy imported':42s} {str(b['phases'][1]):>10s} {str(h['phases'][1]):>10s}")
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
