"""REPORT.md's Tasks 1 and 2: the method (the cost, Newton's method in closed-loop form, Armijo, the
references, the horizon and the window), every figure with a caption read from its own run, and a discussion
written from the run's numbers."""

import math

import numpy as np

from flexlink.present.report_figures import diag, figure_md
from flexlink.present.report_figures import math as math_md
from flexlink.present.trajectory_plots import better_rejected
from flexlink.solvers import newton

# (report figure for T = 10 s, for T = 30.5 s, file, what it shows, what to look for: words or a function of
# (run, other run) giving them)
TASK1_FIGURES = [
    ("2.1", "2.2", "optimal_positions_torque", "optimal positions and torque against the step reference", "jump"),
    ("2.3", "2.4", "optimal_velocities", "optimal velocities against the reference's (zero) velocities", "peaks"),
    ("2.5", "2.6", "evolution_positions_torque", "positions and torque over the Newton iterations", "first"),
    ("2.7", "2.8", "evolution_velocities", "velocities over the Newton iterations", "first_speed"),
    ("2.9", "2.10", "cost", "the cost J and J - J* against the iteration (log scales)", "linear"),
    ("2.11", "2.12", "descent_norm", "the norm of the descent direction against the iteration", "stationary"),
    ("2.13", "2.14", "armijo_iter0", "the line search at iteration 0", "armijo"),
    ("2.15", "2.16", "armijo_iter1", "the line search at iteration 1", "armijo"),
    ("2.17", "2.18", "armijo_iter5", "the line search at iteration 5", "armijo"),
]
TASK2_FIGURES = [
    ("3.1", "optimal_positions_torque", "optimal positions and torque against the trapezoidal reference", "smooth"),
    ("3.2", "optimal_velocities", "optimal velocities against the trapezoidal velocity profile", "plateau"),
    ("3.3", "evolution_positions_torque", "positions and torque over the iterations", "first"),
    ("3.4", "evolution_velocities", "velocities over the iterations", "first_speed"),
    ("3.5", "cost", "the cost and J - J* against the iteration", "linear"),
    ("3.6", "descent_norm", "the norm of the descent direction", "stationary"),
    ("3.7", "armijo_iter0", "the line search at iteration 0", "armijo"),
    ("3.8", "armijo_iter1", "the line search at iteration 1", "armijo"),
    ("3.9", "armijo_iter2", "the line search at iteration 2", "armijo"),
]


def peaks(run):
    """``(peak |dth1/dt|, peak |dth2/dt|, time of the first)`` of a trajectory [rad/s, rad/s, s]."""
    x, t = run.result.x, run.t
    k = int(np.argmax(np.abs(x[:, 2])))
    return float(np.abs(x[:, 2]).max()), float(np.abs(x[:, 3]).max()), float(t[k])


def torque_jump(run):
    """``(jump, before, after, t)``: the largest change of the torque in one step [N m] and where [s]."""
    u = run.result.u
    k = int(np.argmax(np.abs(np.diff(u))))
    return float(abs(u[k + 1] - u[k])), float(u[k]), float(u[k + 1]), float(run.t[k + 1])


def ringing(x, t, after, column):
    """``(amplitude, until)``: the largest ``|x[:, column] - x[-1, column]|`` after ``after`` [s], and the time
    from which it stays below a tenth of that."""
    v = np.abs(x[:, column] - x[-1, column])
    late = t >= after
    peak = float(v[late].max())
    above = np.flatnonzero(late & (v > 0.1 * peak))
    return peak, float(t[above[-1]]) if len(above) else after


def convergence_ratio(costs):
    """The median ratio of successive gaps ``(J_k+1 - J*) / (J_k - J*)`` from iteration 2 on (linear
    convergence: a constant ratio)."""
    gap = np.asarray(costs[:-1]) - costs[-1]
    gap = gap[gap > 0]
    ratios = gap[1:] / gap[:-1]
    return float(np.median(ratios[1:])) if len(ratios) > 1 else math.nan


def armijo_look(run, k, c):
    """What the line search of iteration ``k`` shows, read from its trials; ``None`` when it did not happen."""
    r = run.result
    if k >= len(r.armijo_trials):
        return None
    trials = r.armijo_trials[k]
    J0, dJ = r.cost_history[k], r.dJ_history[k]
    if k >= len(r.step_sizes):
        return "no step satisfies the Armijo test"
    gamma = r.step_sizes[k]
    numbers = f"J(0) = {J0:.6g}, dJ = {dJ:.3g}, accepted γ = {gamma:.4g} after {len(trials)} trial(s)"
    if len(trials) == 1:
        return f"the full step γ = 1 is accepted at once (below the Armijo line c γ dJ, c = {c:g}); {numbers}"
    J1 = trials[0, 1]
    why = ("the rollout's cost is not finite" if not np.isfinite(J1) else
           f"J(1) − J(0) = {J1 - J0:.4g} > c dJ = {c * dJ:.4g}")
    text = f"the full step γ = 1 is rejected ({why}); {numbers}"
    better = better_rejected(trials, gamma)
    if better is not None:
        g, Jg = better
        J_acc = trials[trials[:, 0] == gamma][0, 1]
        text += (f". The rejected γ = {g:.3g} has the lower cost ({Jg:.6g} against {J_acc:.6g}):"
                 f" c = {c:g} asks for a decrease of at least c γ |dJ| = {c * g * abs(dJ):.4g}, and rejects a better "
                 "step that falls short of it")
    return text


def look(kind, run, other, c, window=None):
    """The look-for text of a figure of kind ``kind`` (``TASK1_FIGURES``) for ``run``; ``other`` the run of the
    other horizon (Task 1) or Task 1's step optimum (Task 2); ``window`` the smooth reference's transition [s];
    ``c`` Armijo's constant."""
    r = run.result
    if kind == "jump":
        jump, before, after, when = torque_jump(run)
        t_step = run.t[run.cost.N // 2]
        start = float(run.t[np.argmax(r.x[:, 0] > 0.02 * r.x[-1, 0])])
        return (f"the positions anticipate the step at t = {t_step:g} s (θ₁ passes 2 % of its rise at t = "
                f"{start:.2f} s); the torque does not anticipate it: it jumps by {jump:.3g} N m, from "
                f"{before:.3g} to {after:.3g} N m, at t = {when:.2f} s, where u_ref jumps (R weighs u − u_ref)")
    if kind == "peaks":
        v1, v2, when = peaks(run)
        o1, _, _ = peaks(other)
        return (f"peak |dθ₁/dt| = {v1:.3g} rad/s (at t = {when:.2f} s), peak |dθ₂/dt| = {v2:.3g} rad/s; the other "
                f"horizon's optimum peaks at |dθ₁/dt| = {o1:.3g} rad/s")
    if kind == "first":
        x1, xf = r.x_history[1][:, 0], r.x[:, 0]
        return (f"iteration 1 already moves the arm, but only part of the way: θ₁ peaks at {x1.max():.3g} rad and "
                f"ends at {x1[-1]:.3g} rad, where the optimum (bold) ends at {xf[-1]:.4g} rad; the next iterations "
                "add the rest")
    if kind == "first_speed":
        return (f"the acceleration and deceleration that the iterations add to the initial guess (at rest): "
                f"peak |dθ₁/dt| {np.abs(r.x_history[1][:, 2]).max():.3g} rad/s at iteration 1, "
                f"{np.abs(r.x[:, 2]).max():.3g} rad/s at the optimum")
    if kind == "linear":
        return (f"the straight line of J − J*: linear convergence of the Gauss-Newton method, the gap shrinking by "
                f"a ratio of about {convergence_ratio(r.cost_history):.2g} per iteration; {numbers(run)}")
    if kind == "stationary":
        return f"it falls below the tolerance: a stationary point, not only a flat cost; {numbers(run)}"
    if kind == "smooth":
        jump, _, _, when = torque_jump(run)
        amp, until = ringing(r.x, run.t, window[1], 1)
        return (f"a smoother torque than with the step (Figure 2.2): peak |τ| {np.abs(r.u).max():.4g} against "
                f"{np.abs(other.result.u).max():.4g} N m, and its largest change in one step {jump:.2g} N m against "
                f"{torque_jump(other)[0]:.3g}; after the transition (t > {window[1]:g} s) θ₂ still swings "
                f"about its final value by up to {amp:.2g} rad, below a tenth of that from t = {until:.1f} s")
    if kind == "plateau":
        v1, v2, when = peaks(run)
        a, b = window
        plateau = 1.5 / (b - a) * abs(run.cost.x_ref[-1, 0] - run.cost.x_ref[0, 0])  # ds/dtau = 3/2 on the middle
        amp, until = ringing(r.x, run.t, b, 3)
        return (f"the optimum has no constant-speed phase: dθ₁/dt peaks at {v1:.3g} rad/s at t = {when:.2f} s, "
                f"{100 * (v1 / plateau - 1):.0f} % above the reference's plateau of {plateau:.3g} rad/s, and rises "
                f"and falls through it; after the transition dθ₂/dt still rings, up to {amp:.2g} rad/s, below a "
                f"tenth of that from t = {until:.1f} s; peak |dθ₂/dt| = {v2:.3g} rad/s")
    if kind == "armijo":
        raise ValueError("the line searches' look is armijo_look's")
    raise ValueError(kind)


def numbers(run):
    r = run.result
    return f"J* = {r.cost:.6f}, {r.iterations} iterations, final ‖Δu‖ = {r.descent_norm_history[-1]:.1e}"


def _why_horizon(cfg, horizon_study):
    """The horizon study's reasons for the report's T, in a sentence ("" without the study)."""
    if horizon_study is None:
        return ""
    arr = horizon_study.arrays
    best = int(np.argmin(arr["J"]))
    at = int(np.argmin(np.abs(arr["T"] - cfg.task2.T)))
    u_max = cfg.torque_bounds()[1]
    over = arr["T"][arr["peak_u"] > u_max]
    return (f" The horizon study (Figure 7.1) gives the reasons for T = {cfg.task2.T:g} s: Task 2's J is least "
            f"at T = {arr['T'][best]:g} s ({arr['J'][best]:.6g}) and only "
            f"{100 * (arr['J'][at] / arr['J'][best] - 1):.1f} % higher at T = {cfg.task2.T:g} s, and its peak torque "
            f"({arr['peak_u'][at]:.4g} N m) stays below Task 4's u_max = {u_max:g} N m, which the optima of T = "
            + ", ".join(f"{v:g}" for v in over) + " s exceed.")


def method(cfg, runs, task2=None, settling=None, horizon_study=None):
    """The Method of Tasks 1 and 2 (one text: the same solver on two references); ``task2`` its run,
    ``settling`` Task 3's settling time [s], ``horizon_study`` the horizon study, when there are."""
    main, compare = runs
    peak_u = float(np.abs((task2 or main).result.u).max())
    a, b = cfg.task2.transition
    armijo = newton.default_armijo(cfg.newton.hessian)
    why_T = _why_horizon(cfg, horizon_study)
    return ["### Method\n",
            "Tasks 1 and 2 solve the same discrete optimal control problem with two references: follow "
            "$(x^{ref}, u^{ref})$ from x_eq1 with the non-linear model as the constraint.\n",
            math_md(r"\min_{u_0,\dots,u_{N-2}} J = \sum_{k=0}^{N-2}\left[\tfrac12 (x_k - x^{ref}_k)^\top Q "
                    r"(x_k - x^{ref}_k)"
                  r" + \tfrac12 R (u_k - u^{ref}_k)^2\right] + \tfrac12 (x_{N-1} - x^{ref}_{N-1})^\top Q_T "
                  r"(x_{N-1} - x^{ref}_{N-1}) \quad \text{s.t.} \quad x_{k+1} = f_d(x_k, u_k),\ x_0 = x_{eq1}"),
            f"with Q = {diag(main.cost.Q)}, R = {main.cost.R[0, 0]:g}, Q_T = Q (T = {cfg.task1.T:g} s) and, for the "
            f"report's comparison, Q = {diag(compare.cost.Q)}, R = {compare.cost.R[0, 0]:g} on T = "
            f"{cfg.task1_compare.T:g} s. **Newton's method in closed-loop form** (`flexlink/solvers/newton.py`) "
            "starts from the constant trajectory at x_eq1. At the iterate $(x^k, u^k)$ it linearizes the step "
            "($A_t$, $B_t$) and the cost (gradients $q_t = Q(x_t - x^{ref}_t)$, $r_t = R(u_t - u^{ref}_t)$, "
            f"$q_T$), and solves the affine LQR of the direction by the Riccati recursion backward from "
            "$P_{N-1} = Q_T$, $p_{N-1} = q_T$ (`ltv_solver_LQR.py`; the Gauss-Newton Hessian: the cost's):\n",
            math_md(r"H_t = R + B_t^\top P_{t+1} B_t, \quad K_t = -H_t^{-1} B_t^\top P_{t+1} A_t, \quad \sigma_t = "
                  r"-H_t^{-1} (r_t + B_t^\top p_{t+1}), \quad P_t = Q + A_t^\top P_{t+1} A_t + (B_t^\top P_{t+1} "
                  r"A_t)^\top K_t, \quad p_t = q_t + A_t^\top p_{t+1} + (B_t^\top P_{t+1} A_t)^\top \sigma_t"),
            "The trial iterate is the rollout of the **non-linear** model under the affine law, so every iterate "
            "is a trajectory of the model and J its true cost:\n",
            math_md(r"u_t = u^k_t + \gamma\,\sigma_t + K_t (x_t - x^k_t), \qquad x_{t+1} = f_d(x_t, u_t), \qquad "
                  r"x_0 = x_{eq1}"),
            f"**Armijo**: from γ₀ = {armijo.gamma0:g}, γ is multiplied by β = {armijo.beta:g} until "
            f"$J(\\gamma) - J(0) \\le c\\,\\gamma\\,dJ + \\varepsilon |J(0)|$ with c = {armijo.c:g} "
            f"(ε = {newton.ROUNDING_SLACK:g}, the rounding of a rollout), at most {armijo.max_backtracks} times; dJ "
            "is the slope of J along the closed-loop update, $dJ = \\sum_t (q_t^\\top \\delta x_t + r_t \\delta u_t) "
            "+ q_T^\\top \\delta x_{N-1}$ with $\\delta u_t = \\sigma_t + K_t \\delta x_t$, "
            "$\\delta x_{t+1} = A_t \\delta x_t + B_t \\delta u_t$, $\\delta x_0 = 0$. **Stopping**: when "
            f"‖Δu‖₂ ≤ {cfg.newton.tol:g} N m (converged), or after {cfg.newton.max_iter} iterations (`max_iter`). "
            f"(The report sets 20 iterations; the 10 s comparison needs {compare.result.iterations}.)\n",
            "**References.** Task 1's is a step: (x_eq1, u_eq1) on the first N/2 samples, (x_eq2, u_eq2) after "
            f"(at t = {cfg.task1.T / 2:g} s for T = {cfg.task1.T:g} s). Task 2's rests at x_eq1, moves on the window "
            f"[{a:g}, {b:g}] s with a trapezoidal velocity, and rests at x_eq2: with τ = (t − {a:g} s) / "
            f"{b - a:g} s clipped to [0, 1],\n",
            math_md(r"s(\tau) = \begin{cases} \tfrac94 \tau^2 & 0 \le \tau \lt \tfrac13 \\ \tfrac14 + \tfrac32 (\tau - "
                  r"\tfrac13) & \tfrac13 \le \tau \le \tfrac23 \\ 1 - \tfrac94 (1 - \tau)^2 & \tfrac23 \lt \tau \le 1"
                  r"\end{cases}, \quad q^{ref} = q_{eq1} + s (q_{eq2} - q_{eq1}), \quad \dot q^{ref} = "
                  r"\frac{ds/d\tau}{t_e - t_s} (q_{eq2} - q_{eq1}), \quad u^{ref} = u_{eq1} + s (u_{eq2} - u_{eq1})"),
            f"so that θ₁'s reference speed has a plateau of 1.5 × (π/2) / {b - a:g} s = "
            f"{1.5 * math.pi / 2 / (b - a):.4g} rad/s. **Why this window**: the {a:g} s at rest before it leave Tasks "
            "3 and 4 time to remove their initial perturbation before the arm moves"
            + (f" (Task 3's TV-LQR settles, to 2 %, in {settling:.1f} s)" if settling else "")
            + f", and the {cfg.task2.T - b:g} s at rest after it hold the last {cfg.tracking.settle_window:g} s in "
            "which a closed loop is judged (Definitions) and the time for the slow swing at x_eq2 to decay; over "
            f"{b - a:g} s the optimum needs at most {peak_u:.4g} N m, under Task 4's u_max = "
            f"{cfg.torque_bounds()[1]:g} N m." + why_T + "\n"]




def _figures(here, folder, run, other, rows, c, window=None):
    """The captioned figures of one run: ``rows`` of ``(number, name, what, kind)``."""
    out = []
    for number, name, what, kind in rows:
        if kind == "armijo":
            text = armijo_look(run, int(name[len("armijo_iter"):]), c)
            if text is None:  # that line search did not happen: no figure
                continue
        else:
            text = look(kind, run, other, c, window)
        out.append(figure_md(here, folder, name, number, f"{run.title}, {what}", text))
    return out


def task1_section(cfg, out_root, here, runs, task2=None, settling=None, horizon_study=None):
    """Task 1's section: the Method of Tasks 1 and 2, its figures, its Discussion."""
    main, compare = runs
    c = newton.default_armijo(cfg.newton.hessian).c
    out = ["## Task 1: a step reference (report, chapter 2)\n"] + method(cfg, runs, task2, settling, horizon_study)
    out.append(f"### Results\n\n{compare.title}: {numbers(compare)}; {main.title}: {numbers(main)}.\n")
    folders = {"compare": cfg.folder(out_root, "task1_compare", "Task1_10s"), "main": cfg.folder(out_root, "task1",
                                                                                               "Task1")}
    for n10, n30, name, what, kind in TASK1_FIGURES:
        out += _figures(here, folders["compare"], compare, main, [(n10, name, what, kind)], c)
        out += _figures(here, folders["main"], main, compare, [(n30, name, what, kind)], c)
    return out + trajectory_discussion(runs, c)


def trajectory_discussion(runs, c):
    """Task 1's Discussion, from its two runs."""
    main, compare = runs
    full = [k for k, tr in enumerate(main.result.armijo_trials) if len(tr) == 1]
    lines = []
    for run in (compare, main):
        r = run.result
        jump = torque_jump(run)
        lines.append(f"{run.title}: {r.iterations} iterations to ‖Δu‖ = {r.descent_norm_history[-1]:.1e}, the gap "
                     f"J − J* shrinking by a ratio of about {convergence_ratio(r.cost_history):.2g} an iteration "
                     f"(linear: Gauss-Newton), peak |dθ₁/dt| {peaks(run)[0]:.3g} rad/s, a torque jump of "
                     f"{jump[0]:.3g} N m at the step")
    better = [n for n10, n30, name, _, kind in TASK1_FIGURES if kind == "armijo"
              for n, run in ((n10, compare), (n30, main)) if _better(run, int(name[len("armijo_iter"):]))]
    rejects = (f"on Figure{'s' if len(better) > 1 else ''} {' and '.join(better)} it rejects a full step that lowers "
               f"J more than the step it accepts, because c = {c:g} asks for that fraction of the linear prediction "
               "and the full step falls short of it" if better else "it never rejects a step better than the one it "
               "accepts")
    return ["### Discussion\n",
            "; ".join(lines) + ". The longer horizon with the larger R moves more slowly and needs fewer "
            "iterations. The optimum cannot follow the step: it starts moving before it, because the cost of "
            "arriving late outweighs the cost of leaving early, but its torque keeps a jump where u_ref jumps, "
            "since R weighs u − u_ref at every step. Armijo with c = "
            f"{c:g} takes γ = 1 from iteration {full[0] if full else '-'} on at {main.title.split(', ')[1]}; before "
            f"that it backtracks, and {rejects}. Convergence is linear, not quadratic: with the exact Hessian "
            "Newton's method converges quadratically (the Hessian study, Figure 7.2).\n"]


def _better(run, k):
    r = run.result
    return k < len(r.step_sizes) and better_rejected(r.armijo_trials[k], r.step_sizes[k]) is not None


def task2_section(cfg, out_root, here, run, step=None):
    """Task 2's section: the figures (the method is Task 1's) and its Discussion."""
    c = newton.default_armijo(cfg.newton.hessian).c
    window = cfg.task2.transition
    folder = cfg.folder(out_root, "task2", "Task2")
    out = ["## Task 2: a smooth trapezoidal reference (report, chapter 3)\n",
           "### Method\n",
           f"Task 1's problem and solver (its Method) with the trapezoidal reference on [{window[0]:g}, "
           f"{window[1]:g}] s and the same weights; {numbers(run)}. This optimum is the nominal of Tasks 3 to 5.\n"]
    if step is not None:
        v_step, v_smooth = peaks(step), peaks(run)
        out.append(figure_md(here, folder, "task1_vs_task2", "-", "Task 1's optimum (step reference) against Task "
                             "2's (trapezoidal reference), the same horizon and weights",
                             "the trapezoid lowers every peak and spreads the motion over its window: peak |dθ₁/dt| "
                             f"{v_step[0]:.3g} against {v_smooth[0]:.3g} rad/s, peak |dθ₂/dt| {v_step[1]:.3g} against "
                             f"{v_smooth[1]:.3g} rad/s, peak |τ| {np.abs(step.result.u).max():.4g} against "
                             f"{np.abs(run.result.u).max():.4g} N m"))
    rows = [(number, name, what, kind) for number, name, what, kind in TASK2_FIGURES]
    out += _figures(here, folder, run, step if step is not None else run, rows, c, window)
    return out + task2_discussion(cfg, run, step)


def task2_discussion(cfg, run, step):
    r = run.result
    a, b = cfg.task2.transition
    v1, _, _ = peaks(run)
    plateau = 1.5 / (b - a) * abs(run.cost.x_ref[-1, 0] - run.cost.x_ref[0, 0])
    lo, hi = cfg.torque_bounds()
    compared = ""
    if step is not None:
        compared = (" Against the step (same T and weights) the peak torque falls from "
                    f"{np.abs(step.result.u).max():.4g}"
                    f" to {np.abs(r.u).max():.4g} N m and the peak |dθ₁/dt| from {peaks(step)[0]:.3g} to {v1:.3g} "
                    f"rad/s; J* is {r.cost:.6g} against {step.result.cost:.6g}.")
    return ["### Discussion\n",
            f"The smooth reference is one the arm can nearly follow, so {r.iterations} iterations reach "
            f"‖Δu‖ = {r.descent_norm_history[-1]:.1e}.{compared} The optimum is not the trapezoid: the passive link "
            f"lags and swings, and the optimum trades position errors against torque, so dθ₁/dt overshoots the "
            f"plateau of {plateau:.3g} rad/s by {100 * (v1 / plateau - 1):.0f} % instead of holding it. Its torque "
            f"lies in [{r.u.min():.3g}, {r.u.max():.4g}] N m, inside Task 4's bounds [{lo:g}, {hi:g}] N m, so that "
            "the MPC can hold the nominal itself.\n"]
