"""Profile of Newton's iteration on Task 2: kernel against numpy against Python, here and in another commit.

Run: python -m benchmarks.profile_newton [--baseline 38bfbc3] [--repeat 30] [--callgrind]

1. Wall time: the best of ``--repeat`` solves (Gauss-Newton and exact Hessian,
   default tolerance, one workspace), split into the time inside the compiled
   kernels (each kernel call timed) and the rest (numpy and Python between
   them), per solve and per iteration.
2. With ``--callgrind``: the instructions of one solve under ``valgrind
   --tool=callgrind`` (the difference between 1 and 4 solves in one process,
   divided by 3), split by where they run: the kernels (their libraries in the
   kernel cache, and libm's sines and cosines they call), numpy, the Python
   interpreter, CasADi's calling code, ctypes. Instruction counts do not
   depend on the machine's load.

With ``--baseline`` the same measures run in a temporary git worktree of that
commit too (its Newton has the same interface), in the same run.
"""

import argparse
import collections
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]

WALL = r"""
import sys, time
import dynamics
from flexlink.app import config, optimal_trajectory
from flexlink.base import fastcall
from flexlink.solvers import newton
hessian, repeat = sys.argv[1], int(sys.argv[2])
cost, x0, u_init = optimal_trajectory.build_problem(config.DEFAULT, "task2")
model = dynamics.model()
ws = newton.Workspace(model, cost.N, hessian)
spent = [0.0]
def timed(fn):
    def call(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t0
    return call
lib = getattr(getattr(ws, "sweeps", None), "lib", None)
if lib is not None:  # the fused C sweeps
    class Timed:
        nk_sweep_backward = staticmethod(timed(lib.nk_sweep_backward))
        nk_sweep_rollout = staticmethod(timed(lib.nk_sweep_rollout))
    ws.sweeps.lib = Timed()
else:  # chunked CasADi kernels
    fastcall._Bound.evaluate = timed(fastcall._Bound.evaluate)
best = None
for _ in range(repeat):
    spent[0] = 0.0
    t0 = time.perf_counter()
    r = newton.solve(model, cost, x0, u_init, hessian=hessian, workspace=ws)
    total = time.perf_counter() - t0
    if best is None or total < best[0]:
        best = (total, spent[0])
print(best[0], best[1], r.iterations)
"""

SOLVES = r"""
import sys
import dynamics
from flexlink.app import config, optimal_trajectory
from flexlink.solvers import newton
hessian, n = sys.argv[1], int(sys.argv[2])
cost, x0, u_init = optimal_trajectory.build_problem(config.DEFAULT, "task2")
model = dynamics.model()
ws = newton.Workspace(model, cost.N, hessian)
for _ in range(n):
    newton.solve(model, cost, x0, u_init, hessian=hessian, workspace=ws)
"""

CATEGORIES = (("kernel", ("/flexlink/", "/.cache/", "FLEXLINK")),  # the libraries of the kernel cache
              ("kernel (libm)", ("libm.so", "libm-", "/math/", "s_sin.c", "fenv_private")),  # their sines, cosines
              ("numpy", ("numpy",)), ("CasADi calls", ("casadi",)), ("ctypes", ("libffi", "_ctypes")),
              ("Python", ("libpython", "python3", "Python-3")), ("libc", ("libc.so", "libc-", "sysdeps")))


def _category(obj):
    for name, marks in CATEGORIES:
        if any(mark in obj for mark in marks):
            return name
    return "other"


def _instructions(tree, hessian, n, folder):
    """Instructions per object file of ``n`` solves in one process (callgrind)."""
    out = folder / f"cg-{hessian}-{n}.out"
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, "-c", SOLVES,
                    hessian, str(n)], cwd=tree, env=env, check=True, capture_output=True)
    text = subprocess.run(["callgrind_annotate", "--threshold=100", "--inclusive=no", str(out)], check=True,
                          capture_output=True, text=True).stdout
    counts = collections.Counter()
    for line in text.splitlines():
        match = re.match(r"\s*([\d,]+) \([^)]*\)\s+(.*)$", line)
        if match and "PROGRAM TOTALS" not in line:
            name = match.group(2)
            obj = name.rsplit("[", 1)[-1] if "[" in name else name
            # libffi's trampoline frames carry the fused loops' own instructions (no symbols of their own)
            counts["kernel" if "libffi" in obj and "0x" in name else _category(obj)] += int(
                match.group(1).replace(",", ""))
    return counts


def _wall(tree, hessian, repeat):
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run([sys.executable, "-c", WALL, hessian, str(repeat)], cwd=tree, env=env, check=True,
                          capture_output=True, text=True)
    total, kernel, iterations = done.stdout.split()
    return float(total), float(kernel), int(iterations)


def _report(label, tree, args, folder):
    for hessian in ("gauss-newton", "exact"):
        total, kernel, iterations = _wall(tree, hessian, args.repeat)
        per = iterations + 1  # the sweeps of the last (converged) iterate too
        print(f"{label:10s} {hessian:13s} solve {1e3 * total:6.2f} ms, {iterations:2d} iterations: kernels "
              f"{1e3 * kernel:6.2f} ms ({100 * kernel / total:3.0f} %), numpy + Python {1e3 * (total - kernel):5.2f} ms"
              f" ({1e6 * (total - kernel) / per:4.0f} us per iteration)")
        if args.callgrind:
            one, four = _instructions(tree, hessian, 1, folder), _instructions(tree, hessian, 4, folder)
            diff = {k: (four[k] - one[k]) / 3 for k in set(one) | set(four)}
            whole = sum(diff.values())
            parts = ", ".join(f"{k} {100 * v / whole:.1f} %" for k, v in sorted(diff.items(), key=lambda kv: -kv[1])
                              if abs(v) / whole >= 0.001)
            print(f"{'':10s} {'':13s} callgrind: {whole / 1e6:.1f} M instructions per solve: {parts}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default=None, help="also profile this commit (e.g. 38bfbc3)")
    parser.add_argument("--repeat", type=int, default=30)
    parser.add_argument("--callgrind", action="store_true", help="count instructions with valgrind")
    args = parser.parse_args()
    folder = pathlib.Path(tempfile.mkdtemp(prefix="profile-newton-"))
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; best of {args.repeat} solves")
    try:
        if args.baseline:
            base = folder / "baseline"
            subprocess.run(["git", "worktree", "add", "--detach", str(base), args.baseline], cwd=ROOT, check=True,
                           capture_output=True)
            try:
                _report(args.baseline, base, args, folder)
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, capture_output=True)
        _report("this tree", ROOT, args, folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
