"""REPORT.md's definitions, and the course report's stated numbers beside this run's with the reason for each
difference (the report's own words quoted; the mass matrix's typo measured by ``benchmarks/wrong_m11.py``)."""

import math

from equilibrium import equilibria
from flexlink.app.trials import CLIPPED, NOISE_FACTOR
from flexlink.present.report_trajectory import peaks
from flexlink.solvers import newton


def definitions(cfg):
    s = cfg.tracking
    w, tol = s.settle_window, s.settle_tol
    return ["## Definitions\n",
            "- **Error**: `e_t = x_t - x_opt_t`; its size is `max_i |e_t,i|` over the four states, in rad and rad/s "
            "(an angle and a rate side by side: 0.1 means 0.1 rad or 0.1 rad/s, whichever is larger).\n"
            "- **Largest error**: `max_t` of that size; **final error**: its value at the last sample.\n"
            f"- **Last {w:g} s**: the samples of the last {w:g} s of the horizon, `t >= T - {w:g} s`.\n"
            f"- **Settled**: the largest error over the last {w:g} s is at most `settle_tol = {tol:g}`; **not "
            "settled**: above it, but below half the initial error (it came back, slowly); **lost**: the largest "
            f"error over the last {w:g} s and the final error are at least half the initial error (it never came "
            "back); **diverged**: the state became non-finite or the error passed `max(π, 10 |e_0|)`.\n"
            f"- **RMS error over the last {w:g} s**: the root mean square of the Euclidean norm `|e_t|_2` over those "
            "samples (so it can exceed the largest `max_i |e_t,i|`); the **estimator RMS** is the same for the "
            "estimate's error `e_hat_t - e_t`.\n"
            "- **Settling time (2 %)**: the time from which the error stays below 2 % of its largest value.\n"
            "- **Bound violation**: by how much the commanded torque leaves `[u_min, u_max]` [N m]; **a bound is "
            "active** where the commanded torque is within 1e-9 N m of one.\n"
            f"- **{CLIPPED}**: the TV-LQR with the MPC's weights, its torque saturated to the MPC's bounds at each "
            "step.\n"
            f"- **Success** of a trial: it settled (largest error over the last {w:g} s at most {tol:g}).\n"
            f"- **Noise-aware success** (with measurement noise, where no trial can settle below {tol:g}): the RMS "
            f"error over the last {w:g} s is at most {NOISE_FACTOR:g} times the RMS that the loop's information "
            "predicts: the Kalman filter's own covariance of the estimation error over those samples "
            "(`sqrt(mean trace P)`), or, without a filter, the RMS of the measurement noise. A controller acts on its "
            "estimate and cannot hold the arm closer than it knows where the arm is; a trial fails when its error "
            "has another cause: a transient not yet gone, an offset (a heavier plant without offset-free control), "
            "amplified noise.\n"]


# the course report's words, quoted, and where
REPORT_SAYS = {
    "u_eq2": ("τ = 14.715 N m", "2.1"),
    "task1_10": ("θ̇₁'s peak 'decreases from approximately 2' (T = 10 s) ...", "2.4.1"),
    "task1_30": ("... 'to about 1.30' (T = 30.5 s); and in chapter 3 'from approximately 1.25 rad/s'", "2.4.1, 3.4.1"),
    "task2": ("'... to 0.7 rad/s' with the trapezoid", "3.4.1"),
    "trapezoid": ("'a clear trapezoidal shape (acceleration, constant speed, deceleration)'", "3.4.1"),
    "armijo0": ("iteration 0 of Task 2: 'accepted with a large γ (close to or equal to 1)'", "3.4.4"),
    "quadratic": ("'the full step γ = 1 is already accepted from Iteration 1, indicating quadratic convergence'",
                  "3.4.4"),
    "first": ("iteration 1 brings 'the system close to the final optimal shape'", "2.4.2"),
    "max_iter": ("'the maximum number of Newton's method iterations is set to 20'", "2.3.2"),
    "task3": ("'back to the optimal path within the first 10 s'", "4.3.1"),
    "bounds": ("u_max = 15 N m, u_min = -1.5 N m; N = 25 steps (0.125 s)", "5.1.2, 5.2"),
}


def _row(key, this, why):
    said, where = REPORT_SAYS[key]
    return f"| {said} ({where}) | {this} | {why} |"


def compared(cfg, runs, wrong=None, wrong_text=None):
    """The report's numbers beside this run's, with the reason for each difference; ``wrong``: the optima's
    peaks with ``l1 l2`` in M11 (``benchmarks.wrong_m11.wrong_peaks``) and ``wrong_text`` its printed table.
    ``[]`` for a configuration other than the defaults (the report's numbers are Set 1's)."""
    if "task1" not in runs or "task2" not in runs or cfg.tag("all"):
        return []
    main, compare = runs["task1"]
    task2 = runs["task2"]
    _, (_, u2) = equilibria(cfg.params)
    p10, p30, p2 = peaks(compare)[0], peaks(main)[0], peaks(task2)[0]
    w = wrong or {}
    w10, w30, w2 = (w.get(k, (math.nan,))[0] for k in ("Task 1, T = 10 s", "Task 1, T = 30.5 s", "Task 2"))
    m11 = "the report's M₁₁ has `2 l1 l2 cos θ₂` where the kinematics give `2 l1 lc2 cos θ₂`; with that term"
    a, b = cfg.task2.transition
    plateau = 1.5 / (b - a) * math.pi / 2
    r2 = task2.result
    armijo = newton.default_armijo(cfg.newton.hessian)
    J1 = r2.armijo_trials[0][0, 1]
    rows = [_row("u_eq2", f"{u2:.6g} N m", "the same"),
            _row("task1_10", f"{p10:.3g} rad/s", f"{m11} the same optimum peaks at {w10:.3g} rad/s, the report's "
                 f"'about 2'; the right model's is {100 * (p10 / w10 - 1):.0f} % higher"),
            _row("task1_30", f"{p30:.3g} rad/s", f"the same term: {w30:.3g} rad/s, the report's 1.30; its own 1.25 "
                 "of chapter 3 is another reading of the same peak (the report gives two)"),
            _row("task2", f"{p2:.3g} rad/s", f"with the same term {w2:.3g} rad/s, {100 * abs(w2 / 0.7 - 1):.0f} % "
                 f"{'below' if w2 < 0.7 else 'above'} the report's 0.7: close, not equal (the report reads it off a "
                 "figure); the right model's is below both"),
            _row("trapezoid", f"dθ₁/dt peaks at {p2:.3g} rad/s, {100 * (p2 / plateau - 1):.0f} % above the "
                 f"reference's plateau of {plateau:.3g} rad/s",
                 "the optimum never holds a constant speed (Figure 3.2): "
                 "the passive link lags and the optimum overshoots the plateau"),
            _row("armijo0", f"γ = {r2.step_sizes[0]:.3g} after {len(r2.armijo_trials[0])} trials: "
                 f"J(1) − J(0) = {J1 - r2.cost_history[0]:.4g} > c dJ = {armijo.c * r2.dJ_history[0]:.4g}",
                 "the full step overshoots on the right model (Figure 3.7)"),
            _row("quadratic", f"γ = 1 from iteration {_first_full(r2)}, and J − J* shrinks by a constant ratio: "
                 f"linear, {r2.iterations} iterations", "full steps do not make Gauss-Newton quadratic; the exact "
                 "Hessian does (Figure 7.2)"),
            _row("first", f"iteration 1 ends at θ₁ = {main.result.x_history[1][-1, 0]:.3g} rad of "
                 f"{main.result.x[-1, 0]:.4g} (T = {cfg.task1.T:g} s)", "part of the way only (Figure 2.6)"),
            _row("max_iter", f"{compare.result.iterations} iterations at T = {cfg.task1_compare.T:g} s, "
                 f"{main.result.iterations} at {cfg.task1.T:g} s (at most {cfg.newton.max_iter} here)",
                 "20 would just do for the 10 s case; the limit here leaves room")]
    if "task3" in runs:
        m = runs["task3"].metrics
        rows.append(_row("task3", "settling (2 %) " + ("not settled" if math.isnan(m.settling_time) else
                                                       f"{m.settling_time:.2f} s"), "the same"))
    if "task4" in runs:
        r4 = runs["task4"]
        rows.append(_row("bounds", f"{r4.bounds[0]:g} and {r4.bounds[1]:g} N m, H = {r4.mpc.horizon}", "the same"))
    table = "| the report says | this run | why |\n|---|---|---|\n" + "\n".join(rows)
    out = ["## The report's numbers beside this run's\n", table + "\n"]
    if wrong_text:
        out.append("The velocity peaks with the mass matrix's cross term `2 l1 lc2 cos θ₂` (this run) and with the "
                   "report's `2 l1 l2 cos θ₂`, from `python -m benchmarks.wrong_m11` (it copies the tree, changes that "
                   "one term, and runs Tasks 1 and 2 there):\n")
        out.append("```\n" + wrong_text + "\n```\n")
    out.append("The right M₁₁ is checked against the link kinematics and by the energy balance in the tests; the "
               "report's numbers that differ are reproduced by the wrong term, to within its reading of its figures.\n")
    return out


def _first_full(result):
    full = [k for k, tr in enumerate(result.armijo_trials) if len(tr) == 1]
    return full[0] if full else "-"
