"""REPORT.md's Task 4: the MPCs' method (the window QP, the terminal weight and why, the QP solver, the real-time
iteration, the clipped TV-LQR, the cases), the figures of its closed loop and of its cases with captions read
from them, and a discussion written from their numbers."""

import numpy as np

from flexlink.loop.simulate import ACTIVE_TOL
from flexlink.present.case_plots import bound_intervals
from flexlink.present.report_figures import diag, figure_md
from flexlink.present.report_figures import math as math_md
from flexlink.present.report_tracking import chatter, settling, tracking_numbers

STEP_TIMES = "Step times of this run"  # the one sentence of REPORT.md that changes from run to run


def method(cfg, run):
    s = cfg.mpc
    lo, hi = run.bounds
    push = run.cases.push if run.cases is not None else None
    amp = float(np.max(np.abs(push))) if push is not None else 0.0
    return ["### Method\n",
            f"**The window problem** (`solver_MPC.py`). At step t, with the measured error δx₀ = x_t − x_opt_t, over "
            f"the next H = {s.horizon} steps ({s.horizon * cfg.dt:g} s):\n",
            math_md(r"\min_{\delta u_0..\delta u_{H-1}} \sum_{i=0}^{H-1} \tfrac12\left(\delta x_i^\top Q\,\delta x_i"
                    r" + R\,\delta u_i^2\right) + \tfrac12\,\delta x_H^\top P_{t+H}\,\delta x_H \quad \text{s.t.} \quad"
                    r" \delta x_{i+1} = A_{t+i}\delta x_i + B_{t+i}\delta u_i, \quad u_{min} \le u^{opt}_{t+i} + "
                    r"\delta u_i \le u_{max}"),
            f"with Q = {diag(s.Q)}, R = {s.R:g} (the set's defaults; Set 1's are the report's) and the bounds "
            f"[{lo:g}, {hi:g}] N m (the report's for Set 1, scaled with u_eq2 on the others); only δu₀ is applied, "
            "and windows past the end are padded with the final equilibrium. **The terminal weight** $P_{t+H}$ "
            "is the cost-to-go of the unconstrained "
            f"problem with these weights along the nominal (`--terminal {s.terminal}`; Riccati backward from the DARE "
            "solution at x_eq2). By dynamic programming the MPC's first move is then the TV-LQR's of its own "
            "weights wherever no bound is active, so the short window sees the slow elastic mode through its "
            "terminal cost; with the report's P = Q it does not (the MPC-horizon study, Figure 7.3). **The QP "
            "solver**: the window's unconstrained minimizer $G_t \\delta x_0$ comes from a batched Riccati "
            "recursion over all windows before the loop; when it satisfies every bound it is the QP's solution "
            "(the QP is strictly convex, R > 0). Only otherwise is the window's QP solved"
            + (", by active sets of Riccati passes (`--solver " + s.solver + "`): the inputs of the active set "
               "held at their bounds leave an LQR in the others, one backward and one forward pass of O(H), whose "
               "multipliers say which bounds to free or add; warm-started from the step before, a QP takes one or "
               "two passes (docs/model.md, \"Fast path and the window's QP\")" if s.solver in ("auto", "riccati")
               else f", condensed to a dense H × H problem, by {s.solver.upper()} through CasADi's `conic`")
            + "; a failure would apply the clipped TV-LQR move and count a fallback. "
            "**The non-linear MPC** "
            "(`--mpc nonlinear`, `flexlink/solvers/nmpc.py`) solves the same window problem on the non-linear "
            "model by a real-time iteration: it shifts the previous solution by one step, linearizes the model "
            "along it and builds the window's affine LQR solution before the state is measured (preparation), "
            "then embeds the measured state and solves one QP (feedback).\n",
            "**The baselines.** The TV-LQR with the MPC's weights (its cost-to-go is the MPC's terminal weight), "
            "unbounded, and the same law **clipped**: $u_t = \\mathrm{clip}(u^{opt}_t + K_t (x_t - x^{opt}_t), "
            "u_{min}, u_{max})$ at each step, which shows what the MPC adds where a bound is active.\n",
            "**Task 4's cases** (`flexlink/app/cases.py`). The report's δ saturates the torque for only the first "
            f"steps, so a second case adds a push of {amp:g} N m on the plant for {np.count_nonzero(push) * cfg.dt:g} "
            f"s as the transition starts (t = {cfg.task2.transition[0]:g} s): the arm is thrown ahead where u_opt ≈ "
            "0, so braking needs torque below u_min, and it then lags where u_opt sits just under u_max at the end "
            "of the transition. The push runs with the MPC at H = 5, 25 and 100 too, and the NMPC runs against the "
            "LTV MPC and the clipped TV-LQR from the report's δ and from four times it.\n"]


def _on(closed, bounds, dt):
    """Time [s] on ``u_min`` and on ``u_max``."""
    u = closed.commanded
    return (np.count_nonzero(np.abs(u - bounds[0]) <= ACTIVE_TOL) * dt,
            np.count_nonzero(np.abs(u - bounds[1]) <= ACTIVE_TOL) * dt)


def _cost(nominal, run, Q, R):
    """The tracking cost of a ``ScenarioRun``'s loop with the MPC's weights (its error and torque correction)."""
    e = run.closed.x - nominal.x
    du = run.closed.commanded - nominal.u
    return float(0.5 * np.einsum("ti,i,ti->", e, np.asarray(Q), e) + 0.5 * R * np.nansum(du ** 2))


def main_figures(run, terminal):
    """``[(number, name, what, look)]`` of Task 4's closed loop."""
    lo, hi = run.bounds
    t = run.nominal.t[:-1]
    on = bound_intervals(run.closed, run.bounds, t)
    when = ", ".join(f"[{a:.2f}, {b:.2f}] s" for a, b in on[0] + on[1]) or "no interval"
    m, free = run.metrics, run.comparison_metrics
    same = float(np.nanmax(np.abs(run.closed.commanded - run.clipped.commanded))) if run.clipped is not None else 0
    return [
        ("5.1", "tracking_positions_torque", "the MPC's closed loop against the optimum; the torque against the bounds",
         f"the torque stays within [{lo:g}, {hi:g}] N m (largest violation {m.bound_violation:.3g} N m); shaded: "
         f"where a bound is active ({when}), which the inset shows"),
        ("5.2", "tracking_velocities", "the MPC's velocities against the optimum",
         f"no high-frequency chatter: after the first second the torque changes by at most {chatter(run):.2g} N m "
         "in a step"),
        ("5.3", "position_errors", "the MPC's position errors, linear and on a log scale",
         f"the exponential decay, settling (2 %) at {settling(m)}; the bottom strip marks where a bound is active "
         f"({when})"),
        ("-", "velocity_errors", "the MPC's velocity errors", f"they converge too; the final error is "
         f"{m.final_error:.1e}"),
        ("5.4", "torque_correction", "the MPC's correction du against the feasible band",
         "du stays inside the band; the inset shows the start, where it sits on the lower bound "
         f"({when})"),
        ("-", "mpc_vs_tvlqr", f"the MPC (terminal {terminal}) against the TV-LQR with the same weights from the same "
         "state, unbounded and clipped to the bounds",
         f"the unbounded TV-LQR leaves the bounds by {free.bound_violation:.3g} N m (largest error "
         f"{free.max_error:.3g}, the MPC's {m.max_error:.3g}); the clipped TV-LQR's torque differs from the MPC's by "
         f"at most {same:.2g} N m")]


def case_figures(cfg, run):
    """``[(number, name, what, look)]`` of Task 4's cases (empty when they were not computed)."""
    if run.cases is None:
        return []
    by = {s.name: s for s in run.cases.scenarios}
    dt, Q, R = cfg.dt, cfg.mpc.Q, cfg.mpc.R
    out = []
    if "push" in by:
        mpc, clipped, free = by["push"].runs
        lower, upper = _on(mpc.closed, run.cases.bounds, dt)
        out.append(("-", "bounds_push", f"both bounds at work: {by['push'].label}; the MPC, the TV-LQR clipped to the "
                    "bounds and the unbounded TV-LQR",
                    f"the MPC sits on u_min for {lower:.2f} s while it brakes the push and on u_max for {upper:.2f} s "
                    "as the arm catches up late in the transition; the unbounded TV-LQR brakes down to "
                    f"{np.nanmin(free.closed.commanded):.3g} N m. Over the last 5 s the errors are "
                    f"{mpc.metrics.last_window_error:.2e} (MPC), {clipped.metrics.last_window_error:.2e} (clipped) and "
                    f"{free.metrics.last_window_error:.2e} (unbounded); the closed-loop costs with the MPC's weights "
                    f"{_cost(run.nominal, mpc, Q, R):.6g}, {_cost(run.nominal, clipped, Q, R):.6g} and "
                    f"{_cost(run.nominal, free, Q, R):.6g}"))
    if "horizons" in by:
        runs = by["horizons"].runs
        ref = runs[-1]
        gaps = " and ".join(f"{np.nanmax(np.abs(r.closed.commanded - ref.closed.commanded)):.2g} N m "
                            f"({r.name.split(', ')[-1]})" for r in runs[:-1])
        lasts = ", ".join(f"{r.metrics.last_window_error:.2e} ({r.name.split(', ')[-1]})" for r in runs)
        first = [bound_intervals(r.closed, run.cases.bounds, run.nominal.t[:-1])[1] for r in runs]
        starts = ", ".join(f"{f[0][0]:.3f} s ({r.name.split(', ')[-1]})" for r, f in zip(runs, first) if f)
        apart = np.flatnonzero(np.abs(runs[0].closed.commanded - ref.closed.commanded) > 1e-9)
        since = f"t = {run.nominal.t[apart[0]]:.2f} s" if len(apart) else "never"
        out.append(("-", "bounds_horizons", "the MPC with H = 5, 25 and 100 steps on the push: the torque around it, "
                    "its difference from H = 100's, and the distance of the loops from H = 100's",
                    f"the horizons give the same torque until u_max enters the longest window (they part at {since}), "
                    f"and then differ from H = 100's by at most {gaps}; u_max is first reached at {starts}: the "
                    f"longer window sees it coming; the largest errors over the last 5 s: {lasts}"))
    nmpc = [s for s in run.cases.scenarios if s.name.startswith("nmpc_")]
    if nmpc:
        words = "; ".join(f"from {s.label}: " + ", ".join(f"{r.name} {r.metrics.status} "
                                                           f"({r.metrics.last_window_error:.2g})" for r in s.runs)
                          for s in nmpc)
        out.append(("-", "nmpc", "the non-linear MPC (real-time iteration) against the LTV MPC and the clipped "
                    "TV-LQR, from the report's δ and from four times it", f"the statuses and the largest errors over "
                    f"the last 5 s: {words}"))
    return out


def step_times(run):
    """The one sentence of measured times (median controller step of each loop of the NMPC cases)."""
    if run.cases is None:
        return ""
    parts = []
    for s in run.cases.scenarios:
        if s.name.startswith("nmpc_"):
            parts.append(f"from {s.label}: " + ", ".join(f"{r.name} {1e6 * np.median(r.closed.step_time_s):.3g} µs"
                                                         for r in s.runs))
    return (f"{STEP_TIMES} (the median of each loop's controller steps; they change from run to run, and nothing "
            "else in this file does): " + "; ".join(parts) + ".")


def discussion(cfg, run):
    m, free = run.metrics, run.comparison_metrics
    lo, hi = run.bounds
    same = (run.clipped is not None
            and np.nanmax(np.abs(run.closed.commanded - run.clipped.commanded)) <= 1e-9)
    text = (f"From the report's δ a bound is active for "
            f"{np.count_nonzero(run.closed.bound_active(lo, hi)) * cfg.dt:.2f} s only, and the MPC's loop "
            f"{'equals' if same else 'is close to'} the clipped TV-LQR's (largest error {m.max_error:.3g}, settling "
            f"at {settling(m)}); the unbounded TV-LQR "
            f"would leave the bounds by {free.bound_violation:.3g} N m for a largest error of {free.max_error:.3g}. ")
    if run.cases is not None:
        by = {s.name: s for s in run.cases.scenarios}
        mpc, clipped, unbounded = by["push"].runs
        Q, R = cfg.mpc.Q, cfg.mpc.R
        J = [_cost(run.nominal, r, Q, R) for r in (mpc, clipped, unbounded)]
        hor = by["horizons"].runs
        text += (f"With the push both bounds work, and respecting them costs: the bounded loops' cost is "
                 f"{J[0]:.6g} (MPC) and {J[1]:.6g} (clipped) against {J[2]:.6g} unbounded. The MPC adds little over "
                 f"clipping: {100 * (J[1] - J[0]) / J[1]:.2g} % of the cost at H = {cfg.mpc.horizon}, and "
                 f"{100 * (J[1] - _cost(run.nominal, hor[-1], Q, R)) / J[1]:.2g} % at H = 100. With one input and "
                 "the cost-to-go as "
                 "terminal weight, the MPC's first move is the TV-LQR's clipped unless a later move of the window "
                 "also hits a bound; only a long window sees the upper bound coming and acts earlier. ")
        four = by.get("nmpc_4")
        if four is not None:
            statuses = ", ".join(f"{r.name} {r.metrics.status}" for r in four.runs)
            text += (f"What a model adds is seen from four times the report's δ ({statuses}): the linearization along "
                     "the nominal is wrong that far out, and the NMPC's linearization along its own prediction is "
                     "not. ")
    times = step_times(run)  # a paragraph of its own: the one line of the file that changes from run to run
    return ["### Discussion\n", text + "\n"] + ([times + "\n"] if times else [])


def section(cfg, out_root, here, run):
    """Task 4's section: Method, the closed loop's figures, the cases' figures, Discussion."""
    folder = cfg.folder(out_root, "task4", "Task4")
    out = ["## Task 4: MPC with torque bounds (report, chapter 5)\n"] + method(cfg, run)
    out.append(f"### Results\n\nThe MPC: {cfg.mpc.label}, horizon {run.mpc.horizon} steps, terminal weight "
               f"{run.mpc.terminal}, bounds [{run.bounds[0]:g}, {run.bounds[1]:g}] N m. From x_opt(0) + δ, δ = ["
               + ", ".join(f"{d:.3g}" for d in run.delta) + f"]: {tracking_numbers(run)}.\n")
    out += [figure_md(here, folder, name, number, what, look)
            for number, name, what, look in main_figures(run, run.mpc.terminal) + case_figures(cfg, run)]
    return out + discussion(cfg, run)
