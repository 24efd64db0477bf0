"""Compare the default run of this tree with that of another commit: result files and figure bytes.

Run from the repository's root:

    python -m benchmarks.compare_trees [--baseline REV] [--no-studies] [--keep]
    python -m benchmarks.compare_trees --old DIR --new DIR     # two finished runs (their --out/--results parent)

Checks out ``REV`` (default ``HEAD``) into a temporary git worktree, runs
``run_all.py`` there and here with the same Python, each into a folder of its
own, then compares:

- every result file (``results/**/*.npz``): each numeric array to 1e-12
  (``|a - b| <= 1e-12 max(1, |a|)``), except the times (wall, solve and setup
  times, the studies' solve times and the MPC's step times); each string
  (status, configuration, fingerprints), except the studies' tables, which
  hold times;
- every figure and the GIF (``images/**``): byte for byte. Figures that plot
  times (``Studies/mpc_horizon.png``) are expected to differ and are listed
  as such.

Prints one line per difference and a summary; exits 1 when a result or an
unexpected figure differs.
"""

import argparse
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
TOL = 1e-12
# times, and the record of the code (which differs between trees by construction: results_io, "code")
TIMES = ("wall_time_s", "solve_time_s", "setup_time_s", "qp_time_s", "time_s", "table", "solve_s", "code")
TIME_SUFFIXES = ("time_s", "_step_us")  # times, which differ from run to run (the MPC-horizon study's step times)
EXPECTED = ("Studies/mpc_horizon.png",)  # they plot times


def run(tree, folder, studies):
    cmd = [sys.executable, "run_all.py", "--out", str(folder / "images"), "--results", str(folder / "results")]
    if not studies:
        cmd.append("--no-studies")
    done = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
    if done.returncode != 0:
        print(done.stdout[-2000:], done.stderr[-2000:])
        raise SystemExit(f"run_all.py failed in {tree} (exit {done.returncode})")


def compare_arrays(name, a, b):
    """One line per array of ``a`` (npz) that differs from ``b``."""
    lines = []
    for key in sorted(set(a.files) | set(b.files)):
        if key in TIMES or key.endswith(TIME_SUFFIXES):
            continue
        if key not in a.files or key not in b.files:
            lines.append(f"{name}: {key} only in {'the new' if key in b.files else 'the old'} file")
            continue
        x, y = a[key], b[key]
        if x.dtype.kind in "fiub" and y.dtype.kind in "fiub":
            if x.shape != y.shape:
                lines.append(f"{name}: {key} has shape {x.shape}, not {y.shape}")
                continue
            x, y = x.astype(float), y.astype(float)
            same = (x == y) | (np.isnan(x) & np.isnan(y))  # equal infinities and NaNs match
            with np.errstate(invalid="ignore"):
                ratio = np.where(same, 0.0, np.abs(x - y) / np.maximum(1.0, np.abs(x)))
            worst = float(np.max(ratio)) if ratio.size else 0.0
            if not worst <= TOL:
                lines.append(f"{name}: {key} differs by {worst:.2e} (relative)")
        elif x.dtype.kind == "U" and y.dtype.kind == "U":
            if not np.array_equal(x, y):
                lines.append(f"{name}: {key} differs: {str(x)[:80]!r} != {str(y)[:80]!r}")
        else:
            lines.append(f"{name}: {key} has dtype {x.dtype}, not {y.dtype}")
    return lines


def compare(old, new):
    """``(result lines, figure lines, expected figure lines, counts)`` between two finished runs."""
    results, figures, expected = [], [], []
    old_files = sorted(p.relative_to(old / "results") for p in (old / "results").rglob("*.npz"))
    new_files = {p.relative_to(new / "results") for p in (new / "results").rglob("*.npz")}
    for rel in old_files:
        if rel not in new_files:
            results.append(f"{rel}: missing in the new run")
            continue
        with np.load(old / "results" / rel) as a, np.load(new / "results" / rel) as b:
            results += compare_arrays(str(rel), a, b)
    # (a report that run_all writes inside --out is text, not a figure)
    images = sorted(p.relative_to(old / "images") for p in (old / "images").rglob("*")
                    if p.is_file() and p.suffix != ".md")
    same = 0
    for rel in images:
        other = new / "images" / rel
        if not other.exists():
            figures.append(f"{rel}: missing in the new run")
        elif other.read_bytes() != (old / "images" / rel).read_bytes():
            (expected if rel.as_posix() in EXPECTED else figures).append(f"{rel}: bytes differ")
        else:
            same += 1
    return results, figures, expected, (len(old_files), len(images), same)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="HEAD", help="the commit to compare with (default HEAD)")
    parser.add_argument("--no-studies", action="store_true", help="run_all.py --no-studies in both trees")
    parser.add_argument("--old", type=pathlib.Path, help="a finished run to use instead of the baseline's")
    parser.add_argument("--new", type=pathlib.Path, help="a finished run to use instead of this tree's")
    args = parser.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="compare-trees-"))
    old, new = args.old, args.new
    if old is None:
        tree = tmp / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), args.baseline], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            old = tmp / "old"
            run(tree, old, not args.no_studies)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
    if new is None:
        new = tmp / "new"
        run(ROOT, new, not args.no_studies)
    results, figures, expected, (n_results, n_images, same) = compare(old, new)
    for line in results + figures:
        print(line)
    for line in expected:
        print(f"{line} (expected: it plots times)")
    print(f"{n_results} result files: {len(results)} differences; {n_images} figures and the GIF: {same} identical, "
          f"{len(figures)} unexpected differences, {len(expected)} expected")
    return 1 if results or figures else 0


if __name__ == "__main__":
    sys.exit(main())
