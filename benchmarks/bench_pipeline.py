"""Benchmark: the whole pipeline, its start-up and the figures, against an earlier commit in the same run.

Run: python -m benchmarks.bench_pipeline [--baseline 38bfbc3] [--repeat 2] [--figures]

Checks out the baseline commit into a temporary git worktree and runs, with
the same Python and on a warm kernel cache (each command once, untimed,
before it is timed; both trees write into folders of their own), for the
baseline and for this tree in turn:

1. ``run_all.py`` with every study;
2. ``run_all.py --no-studies``;
3. ``main_task2.py --no-plots``, the whole process;
4. with ``--figures``: ``main_task1.py`` to ``main_task4.py`` with and without
   ``--no-plots``; the difference is the time of the figures.

Each is the best wall time of ``--repeat`` runs, with the processor time
(user + system, the command's processes together) of that run, and the
ratio baseline / this tree. The machine is shared: the load average is
printed before and after, with how much of a second core the run gets (two
busy processes against one), and the processor time is the steadier measure
when the cores are taken by other work.
"""

import argparse
import os
import pathlib
import resource
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASELINE = "38bfbc3"  # the code before issue 20


def _spin(n=20_000_000):
    total = 0
    for i in range(n):
        total += i
    return total


def capacity():
    """How many cores this run gets: the time of two CPU-bound processes at once over that of one (1.0: two
    free cores; 2.0: one, the other taken by other work on the machine)."""
    t0 = time.perf_counter()
    _spin()
    one = time.perf_counter() - t0
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:
        _spin()
        os._exit(0)
    _spin()
    os.waitpid(pid, 0)
    return (time.perf_counter() - t0) / one


def _children_cpu():
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(cmd, cwd, repeat):
    """``(best wall time, processor time of that run)`` of ``cmd`` over ``repeat`` runs, after one untimed."""
    subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
    best = (float("inf"), float("nan"))
    for _ in range(repeat):
        cpu0, t0 = _children_cpu(), time.perf_counter()
        subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
        wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
        best = min(best, (wall, cpu))
    return best


def _commands(py, tmp, name):
    out, res = tmp / f"{name}-img", tmp / f"{name}-res"
    common = ["--out", str(out), "--results", str(res)]
    return {"run_all.py, every study": [py, "run_all.py", *common],
            "run_all.py --no-studies": [py, "run_all.py", "--no-studies", *common],
            "main_task2.py --no-plots": [py, "main_task2.py", "--no-plots", *common]}


def _figures(py, tmp, trees, repeat):
    for name, tree in trees:
        total = 0.0
        for task in (1, 2, 3, 4):
            out, res = tmp / f"{name}-fig", tmp / f"{name}-figres"
            cmd = [py, f"main_task{task}.py", "--out", str(out), "--results", str(res)]
            total += timed(cmd, tree, repeat)[0] - timed(cmd + ["--no-plots"], tree, repeat)[0]
        print(f"figures of Tasks 1 to 4, {name}: {total:.2f} s")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default=BASELINE, help=f"commit to compare with (default {BASELINE})")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--figures", action="store_true", help="also time the figures of Tasks 1 to 4")
    args = parser.parse_args()
    py = sys.executable
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    base = tmp / "baseline"
    subprocess.run(["git", "worktree", "add", "--detach", str(base), args.baseline], cwd=ROOT, check=True,
                   capture_output=True)
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; baseline {args.baseline}; "
          f"best of {args.repeat} after a warm-up run; two busy processes take {capacity():.2f}x the time of one "
          "(1.0: both cores free)")
    trees = (("baseline", base), ("this tree", ROOT))
    try:
        times = {}
        for name, tree in trees:
            for label, cmd in _commands(py, tmp, name).items():
                times[name, label] = timed(cmd, tree, args.repeat)
        print(f"{'command':28s} {'baseline wall [s]':>17s} {'cpu':>6s} {'this tree wall [s]':>18s} {'cpu':>6s} "
              f"{'ratio':>6s}")
        for label in _commands(py, tmp, "x"):
            (bw, bc), (tw, tc) = times["baseline", label], times["this tree", label]
            print(f"{label:28s} {bw:17.2f} {bc:6.1f} {tw:18.2f} {tc:6.1f} {bw / tw:5.1f}x")
        if args.figures:
            _figures(py, tmp, trees, args.repeat)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; two busy processes take "
          f"{capacity():.2f}x the time of one")


if __name__ == "__main__":
    main()
