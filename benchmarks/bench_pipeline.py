"""Benchmark: the whole pipeline and the figures, against an earlier commit in the same run.

Run: python -m benchmarks.bench_pipeline [--baseline 5268e5b] [--repeat 2]

Checks out the baseline commit into a temporary git worktree and runs, with
the same Python and on a warm kernel cache (each command once before it is
timed), in this order:

1. ``run_all.py`` of the baseline and of this tree: the wall time of the
   whole command, best of ``--repeat`` (this tree without its studies, which
   the baseline does not have, and then with them);
2. ``main_task1.py`` to ``main_task4.py`` of both, with and without
   ``--no-plots``: the difference is the time of the figures. This tree's
   scripts draw in forked processes while they compute; ``--jobs 1`` shows
   the time of the same figures drawn one after the other in one process.

Everything is written to temporary folders. Prints the times and the ratios,
and the machine's load average before and after.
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


def timed(cmd, cwd, repeat):
    """Best wall time of ``cmd`` over ``repeat`` runs (after one untimed run)."""
    subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="5268e5b", help="commit to compare with (default: before issue 8)")
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    py = sys.executable
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    base = tmp / "baseline"
    subprocess.run(["git", "worktree", "add", "--detach", str(base), args.baseline], cwd=ROOT, check=True,
                   capture_output=True)
    print(f"load average before: {os.getloadavg()[0]:.2f}; baseline {args.baseline} in {base}")
    try:
        rows = []
        for name, tree, extra in (("baseline", base, []), ("this tree", ROOT, ["--no-studies"]),
                                  ("this tree with the studies", ROOT, [])):
            out, res = tmp / f"{name}-img", tmp / f"{name}-res"
            cmd = [py, "run_all.py", "--out", str(out), "--results", str(res)] + extra
            rows.append((name, timed(cmd, tree, args.repeat)))
        print(f"run_all.py, all figures and the GIF: baseline {rows[0][1]:.1f} s, this tree {rows[1][1]:.1f} s "
              f"({rows[0][1] / rows[1][1]:.1f}x faster); with the studies {rows[2][1]:.1f} s "
              f"({rows[2][1] / rows[1][1]:.1f}x the time without them)")
        figures = {}
        for name, tree, extra in (("baseline", base, []), ("this tree", ROOT, []),
                                  ("this tree, --jobs 1", ROOT, ["--jobs", "1"])):
            total = 0.0
            for task in (1, 2, 3, 4):
                out, res = tmp / f"{name}-fig", tmp / f"{name}-res"
                cmd = [py, f"main_task{task}.py", "--out", str(out), "--results", str(res)] + extra
                with_plots = timed(cmd, tree, args.repeat)
                without = timed(cmd + ["--no-plots"], tree, args.repeat)
                total += with_plots - without
            figures[name] = total
            print(f"figures of Tasks 1 to 4, {name}: {total:.2f} s")
        print(f"figures: {figures['baseline'] / figures['this tree']:.1f}x faster than the baseline "
              f"({figures['baseline'] / figures['this tree, --jobs 1']:.1f}x with --jobs 1)")
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
