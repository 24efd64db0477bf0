"""Mutation testing by hand: apply small mistakes to the numerics, one at a time, and see whether the tests
catch each.

Run from the repository's root (takes a few minutes):

    python tests/mutations.py [--only NAME,...] [--jobs N]

Each mutation replaces one exact piece of source in a fresh copy of the tree (in a temporary folder) and
runs the tests named beside it; a mutation is *caught* when they fail. Prints one line per mutation and
the count; exits 1 when a mutation is missed. Add a line to MUTATIONS for every mistake worth guarding.
"""

import argparse
import pathlib
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
CORE, SOLVERS = "tests/core", "tests/solvers"
MUTATIONS = [  # (name, file, source, mutated source, tests)
    ("gravity of link 1 with m2", "dynamics.py", "g * lc1 * m1 * sp.sin(th1)", "g * lc1 * m2 * sp.sin(th1)", CORE),
    ("M11 with l1 l2 (a public implementation's bug)", "dynamics.py", "2 * l1 * lc2 * c2 + lc2**2",
     "2 * l1 * l2 * c2 + lc2**2", CORE),
    ("elastic torque 2 k", "dynamics.py", "3 * k * s2 * c2**2", "2 * k * s2 * c2**2", CORE),
    ("friction of the wrong sign", "dynamics.py", "- C * qd - F * qd - G", "- C * qd + F * qd - G", CORE),
    ("half an Euler step", "dynamics.py", "f_euler = x + dt * f", "f_euler = x + 0.5 * dt * f", CORE),
    ("Coriolis term C21 of the wrong sign", "dynamics.py", "[h * dth1, 0]", "[-h * dth1, 0]", CORE),
    ("Riccati without its feedback term", "ltv_solver_LQR.py", "P_new = Q + A.T @ P @ A + Hux.T @ K",
     "P_new = Q + A.T @ P @ A", CORE),
    ("Riccati feed-forward of the wrong sign", "ltv_solver_LQR.py", "K, sigma = -Hux / Huu, -hu / Huu",
     "K, sigma = -Hux / Huu, hu / Huu", f"{CORE} {SOLVERS}"),
    ("DARE doubling step", "ltv_solver_LQR.py", "H_new = Hk + Ak.T @ Hk @ W @ Ak", "H_new = Hk + Ak.T @ W @ Ak",
     CORE),
    ("Armijo's c 0.05", "flexlink/solvers/newton.py", "    c: float = 0.5", "    c: float = 0.05", SOLVERS),
    ("Armijo's beta 0.5", "flexlink/solvers/newton.py", "    beta: float = 0.7", "    beta: float = 0.5",
     SOLVERS),
    ("a large rounding slack", "flexlink/solvers/newton.py", "ROUNDING_SLACK = 1e-14", "ROUNDING_SLACK = 1e-6",
     SOLVERS),
    ("the trapezoid's top speed", "reference_curve.py", "v_max = 1.5", "v_max = 1.4", CORE),
    ("the MPC's fast path 1 N m loose", "solver_MPC.py", "self._hi = self.ub + BOUND_TOL",
     "self._hi = self.ub + BOUND_TOL + 1.0", CORE),
    ("the MPC's cost-to-go one step early", "solver_MPC.py", "ends = np.minimum(np.arange(steps) + horizon, steps)",
     "ends = np.minimum(np.arange(steps) + horizon - 1, steps)", CORE),
    ("the Kalman correction scaled by 0.9", "flexlink/solvers/estimator.py",
     "self.z = self.z + innovation @ self.gains.L[t].T", "self.z = self.z + 0.9 * innovation @ self.gains.L[t].T",
     SOLVERS),
    ("the filter's prediction without the disturbance", "flexlink/solvers/estimator.py",
     "u = np.atleast_1d(u_cmd) + (self.z[:, NX] if self.gains.disturbance else 0.0)", "u = np.atleast_1d(u_cmd)",
     SOLVERS),
    ("the settle window's mean instead of its largest error", "flexlink/loop/metrics.py",
     "last = float(e[window].max())", "last = float(e[window].mean())", "tests/loop"),
    ("divergence at 100 times the initial error", "flexlink/loop/metrics.py", "DIVERGENCE_FACTOR = 10.0",
     "DIVERGENCE_FACTOR = 100.0", "tests/loop"),
    ("mpc.kind dropped from Task 4's fingerprint", "flexlink/app/config.py",
     'return {**upstream, "mpc": full["mpc"]}',
     'return {**upstream, "mpc": {k: v for k, v in full["mpc"].items() if k != "kind"}}', "tests/app"),
    ("a result file's code record not checked", "flexlink/app/results_io.py",
     'code = code_version.changed(values["code"], kind)', "code = None", "tests/app"),
]


def copy_tree(folder):
    ignore = shutil.ignore_patterns(".venv", ".git", "results", "images", "__pycache__", ".pytest_cache", ".ci")
    shutil.copytree(ROOT, folder, ignore=ignore)


def run(name, file, old, new, tests, jobs):
    with tempfile.TemporaryDirectory(prefix="mutation-") as tmp:
        tree = pathlib.Path(tmp) / "tree"
        copy_tree(tree)
        path = tree / file
        source = path.read_text()
        if source.count(old) != 1:
            return f"NOT APPLIED ({old!r} occurs {source.count(old)} times in {file})"
        path.write_text(source.replace(old, new))
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-n", str(jobs), *tests.split()]
        done = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
        return "caught" if done.returncode != 0 else "MISSED"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default="", help="names (or parts of names) of mutations, separated by commas")
    parser.add_argument("--jobs", type=int, default=2, help="pytest workers per mutation (default 2)")
    args = parser.parse_args()
    wanted = [w.strip() for w in args.only.split(",") if w.strip()]
    chosen = [m for m in MUTATIONS if not wanted or any(w in m[0] for w in wanted)]
    outcomes = []
    for name, file, old, new, tests in chosen:
        outcome = run(name, file, old, new, tests, args.jobs)
        outcomes.append(outcome)
        print(f"{outcome:8s}  {name}  ({file}; {tests})", flush=True)
    caught = outcomes.count("caught")
    print(f"{caught} of {len(chosen)} mutations caught")
    return 0 if caught == len(chosen) else 1


if __name__ == "__main__":
    sys.exit(main())
