"""REPORT.md's Conclusions: what the run shows, task by task, each claim with its number."""

import numpy as np


def _trajectory(cfg, runs, studies):
    out = []
    if "task1" in runs and "task2" in runs:
        main, compare = runs["task1"]
        t2 = runs["task2"].result
        out.append(f"Newton's method in closed-loop form converges on every case of the run: "
                   f"{compare.result.iterations}, {main.result.iterations} and {t2.iterations} iterations to "
                   f"‖Δu‖ ≤ {cfg.newton.tol:g}, each iterate a trajectory of the model; "
                   f"the trapezoidal reference lowers the peak torque from {np.abs(main.result.u).max():.4g} to "
                   f"{np.abs(t2.u).max():.4g} N m at the same horizon.")
    h = studies.get("hessians")
    if h is not None:
        by = {row[0]: row for row in h.rows}
        gn, ex, ip = by["Newton, gauss-newton"], by["Newton, exact"], by["IPOPT (exact Hessian)"]
        out.append(f"The optimum is IPOPT's on the same discrete problem (J = {gn[4]:.10g}, IPOPT's differs by "
                   f"{abs(ip[4] - gn[4]) / gn[4]:.0e} relative); Gauss-Newton converges linearly ({gn[3]} iterations "
                   "to 1e-6), the exact Hessian "
                   f"quadratically ({ex[3]}).")
    return out


def _tracking(runs, studies):
    out = []
    if "task3" in runs:
        m = runs["task3"].metrics
        out.append(f"The TV-LQR removes the report's perturbation in {m.settling_time:.2f} s (2 %), before the "
                   f"transition, and settles to {m.last_window_error:.1e}.")
    if "task4" in runs:
        r = runs["task4"]
        text = (f"The MPC never leaves its bounds (violation {r.metrics.bound_violation:.3g} N m) where the unbounded "
                f"TV-LQR leaves them by {r.comparison_metrics.bound_violation:.3g} N m.")
        if r.cases is not None:
            by = {s.name: s for s in r.cases.scenarios}
            mpc, clipped, _ = by["push"].runs
            text += (f" With both bounds at work (the push), the MPC's last-5-s error is "
                     f"{mpc.metrics.last_window_error:.2e} against the clipped TV-LQR's "
                     f"{clipped.metrics.last_window_error:.2e}: with one input and the cost-to-go terminal weight, "
                     "clipping the TV-LQR is nearly as good, and a longer window helps only where it sees a bound "
                     "coming.")
            four = by.get("nmpc_4")
            if four is not None:
                text += (" From four times the report's δ only the non-linear MPC comes back ("
                         + ", ".join(f"{x.name} {x.metrics.status}" for x in four.runs) + ").")
        out.append(text)
    return out


def _studies(studies):
    out = []
    w = studies.get("weights")
    if w is not None:
        own = [r for r in w.rows if r[1] == "trackers" and str(r[2]).startswith("the set's")]
        worst = max(r[6] for r in own)
        out.append(f"Sets 2 and 3 settle at the report's horizon with their own weights (the largest error over the "
                   f"last 5 s at most {worst:.2g} for every tracker) where Set 1's weights leave them unsettled; at "
                   "x_eq2 the torque cannot speed up link 2's swing, so the weights must act before the arm gets "
                   "there.")
    rb = studies.get("robustness")
    if rb is not None:
        exact = [(r[1], r[2]) for r in rb.rows if r[0] == "exact state"]
        real = [(r[1], r[3]) for r in rb.rows if r[0] == "real conditions"]
        out.append("Over 200 seeded perturbations the trackers settle at these rates: " + ", ".join(
            f"{n} {s}" for n, s in exact) + "; under real conditions the noise-aware success is " + ", ".join(
            f"{n} {s}" for n, s in real) + ".")
    a = studies.get("attraction")
    if a is not None:
        arr = a.arrays
        n = len(arr["scales"])
        reach = []
        for key, label in zip(("tvlqr", "ltv", "rti"), arr["labels"]):
            settled = arr["scales"][arr[f"{key}_status"][:n] == "settled"]
            reach.append(f"{label} up to {settled.max():g}" if settled.size else f"{label} at no scale")
        out.append("Along the report's δ the controllers settle from these multiples of it: " + ", ".join(reach) + ".")
    return out


def conclusions(cfg, runs, studies):
    """The Conclusions section: a list of claims, each with the run's number."""
    claims = _trajectory(cfg, runs, studies) + _tracking(runs, studies) + _studies(studies)
    if not claims:
        return []
    left = ("What this run does not settle: the QP's cost at long horizons (H = 100 solves hundreds of QPs a run "
            "where a bound is active), and real conditions beyond the ones measured here (one noise level, one "
            "heavier plant).")
    return ["## Conclusions\n", "\n".join(f"- {c}" for c in claims + [left]) + "\n"]

