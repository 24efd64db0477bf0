"""Scan: Newton's method on Sets 1 to 3, ten horizons, both Hessians and both references, against IPOPT.

Run: python -m benchmarks.scan_newton [--sets 1,2,3] [--T 2,5,...] [--no-ipopt] [--jobs 2] [--markdown]

Each case is the trajectory problem of Task 1 (step reference) or Task 2
(smooth reference, transition window at the report's fractions of T) with
the default weights, solved by ``newton.solve`` from the constant trajectory
at eq1 to ``||du|| <= 1e-6`` (at most 50 iterations), and by CasADi + IPOPT
(exact Hessian, multiple shooting) from the same initial guess. A case
passes when Newton converges and its cost equals IPOPT's to 1e-9 relative;
otherwise the table gives the status and the reason. Prints one row per case
and a count; ``--markdown`` prints the table as Markdown (for the README).
"""

import argparse
import concurrent.futures
import multiprocessing
import sys
import time

import numpy as np

from flexlink.app import config, optimal_trajectory
from flexlink.solvers.ocp_ipopt import solve_ipopt

HORIZONS = (2.0, 5.0, 10.0, 30.5, 60.0, 100.0, 150.0, 200.0, 300.0, 500.0)
REL_TOL = 1e-9


def case_config(param_set, reference, T, hessian):
    task = "task1" if reference == "step" else "task2"
    return task, config.build([("set", param_set, "scan"), (f"{task}.T", T, "scan"),
                               ("newton.hessian", hessian, "scan")])


def run_case(args):
    """One case: ``dict`` of its numbers (picklable, for the process pool)."""
    param_set, reference, T, hessian, with_ipopt = args
    task, cfg = case_config(param_set, reference, T, hessian)
    run = optimal_trajectory.solve(cfg, task)
    r = run.result
    row = dict(set=param_set, reference=reference, T=T, hessian=hessian, N=run.cost.N, status=r.status,
               iterations=r.iterations, J=r.cost, norm=float(r.descent_norm_history[-1]), newton_s=r.solve_time_s,
               ipopt_s=np.nan, J_ipopt=np.nan, rel=np.nan, ipopt_status="", passed=False, reason="")
    if with_ipopt:
        cost, x0, u_init = optimal_trajectory.build_problem(cfg, task)
        ip = solve_ipopt(cost, x0, np.tile(x0, (cost.N, 1)), u_init, params=cfg.params, dt=cfg.dt,
                         max_iter=3000)
        row.update(ipopt_s=ip.solve_time_s, J_ipopt=ip.cost, ipopt_status=ip.status,
                   rel=(r.cost - ip.cost) / abs(ip.cost))
    if not r.converged:
        row["reason"] = r.message
    elif with_ipopt and not row["ipopt_status"].startswith("Solve_Succeeded"):
        row["reason"] = f"IPOPT: {row['ipopt_status']}"
    elif with_ipopt and not abs(row["rel"]) <= REL_TOL:
        row["reason"] = f"cost differs from IPOPT's by {row['rel']:.1e} relative"
    else:
        row["passed"] = True
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sets", default="1,2,3")
    parser.add_argument("--T", default=",".join(f"{T:g}" for T in HORIZONS))
    parser.add_argument("--no-ipopt", action="store_true", help="Newton only (fast)")
    parser.add_argument("--jobs", type=int, default=multiprocessing.cpu_count())
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args()
    sets = [int(s) for s in args.sets.split(",")]
    horizons = [float(T) for T in args.T.split(",")]
    cases = [(s, ref, T, h, not args.no_ipopt) for s in sets for ref in ("step", "smooth") for T in horizons
             for h in config.HESSIANS]
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("fork")
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
        rows = list(pool.map(run_case, cases))
    print(f"{len(cases)} cases in {time.perf_counter() - t0:.0f} s ({args.jobs} processes)")
    header = ("set", "reference", "T [s]", "Hessian", "status", "iter", "J", "rel. to IPOPT", "Newton [s]",
              "IPOPT [s]", "reason")
    lines = []
    for r in rows:
        lines.append((str(r["set"]), r["reference"], f"{r['T']:g}", r["hessian"], r["status"], str(r["iterations"]),
                      f"{r['J']:.10g}", f"{r['rel']:+.1e}", f"{r['newton_s']:.3f}", f"{r['ipopt_s']:.2f}",
                      r["reason"] or "-"))
    if args.markdown:
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for line in lines:
            print("| " + " | ".join(line) + " |")
    else:
        widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
        print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
        for line in lines:
            print("  ".join(c.ljust(w) for c, w in zip(line, widths)))
    passed = sum(r["passed"] for r in rows)
    print(f"{passed} of {len(rows)} cases converged"
          + ("" if args.no_ipopt else f" to IPOPT's cost within {REL_TOL:g} relative"))
    return 0 if passed == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
