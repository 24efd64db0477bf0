"""The report's velocity peaks come from a model with M11's term l1 l2 (a public implementation's mistake).

Run from the repository's root (about 10 s):

    python -m benchmarks.wrong_m11

Copies this tree into a temporary folder, writes ``2 l1 l2 cos th2`` where the model has ``2 l1 lc2 cos th2``
in M11, runs main_task1.py and main_task2.py with --no-plots in both trees, and prints the peak speeds of the
three optima: with the mistake they are close to the report's (about 2 and 1.30 rad/s for Task 1, 0.7 for
Task 2), with the right model they are those of REPORT.md.
"""

import pathlib
import shutil
import subprocess
import sys
import tempfile

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
RIGHT, WRONG = "2 * l1 * lc2 * c2 + lc2**2", "2 * l1 * l2 * c2 + lc2**2"
LABELS = (("task1_T10", "Task 1, T = 10 s"), ("task1", "Task 1, T = 30.5 s"), ("task2", "Task 2"))


def peaks(tree, results):
    for script in ("main_task1.py", "main_task2.py"):
        subprocess.run([sys.executable, script, "--no-plots", "--results", str(results)], cwd=tree, check=True,
                       capture_output=True)
    out = {}
    for name, label in LABELS:
        with np.load(results / f"{name}.npz") as d:
            out[label] = (float(np.abs(d["x"][:, 2]).max()), float(np.abs(d["x"][:, 3]).max()))
    return out


def wrong_peaks():
    """``{label: (peak |dth1/dt|, peak |dth2/dt|)}`` of the three optima with ``l1 l2`` in M11 (a copy of this
    tree with that one change, its scripts run with --no-plots)."""
    with tempfile.TemporaryDirectory(prefix="wrong-m11-") as tmp:
        tree = pathlib.Path(tmp) / "tree"
        shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(".venv", ".git", "results", "images", ".ci"))
        source = (tree / "dynamics.py").read_text()
        assert source.count(RIGHT) == 1
        (tree / "dynamics.py").write_text(source.replace(RIGHT, WRONG))
        return peaks(tree, pathlib.Path(tmp) / "wrong")


def table(right, wrong):
    """The benchmark's output: the peaks of the right model against those with ``l1 l2`` in M11."""
    lines = [f"{'optimum':20s}  {'peak |dth1/dt| [rad/s]':>24s}  {'peak |dth2/dt| [rad/s]':>24s}"]
    for label in right:
        lines.append(f"{label:20s}  {right[label][0]:10.3f} (l1 l2: {wrong[label][0]:.3f})  "
                     f"{right[label][1]:10.3f} (l1 l2: {wrong[label][1]:.3f})")
    return "\n".join(lines)


def main():
    with tempfile.TemporaryDirectory(prefix="wrong-m11-") as tmp:
        right = peaks(ROOT, pathlib.Path(tmp) / "right")
    print(table(right, wrong_peaks()))


if __name__ == "__main__":
    main()
