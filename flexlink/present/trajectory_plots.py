"""The figures of Tasks 1 and 2 (``present.style`` gives their look): the optimum against its reference,
the Newton iterations, the cost, the descent norm and the line searches."""

import numpy as np

from flexlink.present.style import (
    FONT,
    ITERATION_COLORS,
    PALETTE,
    STATE_LABELS,
    STYLE,
    TIME_LABEL,
    TORQUE_LABEL,
    Writer,
    figure,
    legend,
)
from flexlink.solvers import newton


def compare_states(t, series, rows, title, input_series=None):
    """Axes of the states ``rows`` (indices into x) and optionally the torque.

    ``series`` is a list of ``(label, x (N, 4), style_name)``, drawn in order
    (the last on top); ``input_series`` a list of ``(label, t_u, u, style_name)``.
    """
    n = len(rows) + (1 if input_series else 0)
    fig, axes = figure(n, title)
    for ax, i in zip(axes, rows):
        for label, x, style in series:
            ax.plot(t, x[:, i], label=label, **STYLE[style])
        ax.set_ylabel(STATE_LABELS[i])
    if input_series:
        for label, t_u, u, style in input_series:
            axes[-1].plot(t_u, u, label=label, **STYLE[style])
        axes[-1].set_ylabel(TORQUE_LABEL)
    legend(axes[0])
    axes[-1].set_xlabel(TIME_LABEL)
    return fig, axes


def iteration_picks(k_final, max_lines=6):
    """The iterations drawn in an evolution figure: 0, 1, 2, ... and the final one."""
    return list(range(min(k_final, max_lines - 1))) + [k_final]


def evolution(t, result, rows, title, show_input, x_ref=None, u_ref=None):
    """Trajectories of several Newton iterations: 0, 1, 2, ..., and the final one (bold)."""
    k_final = len(result.x_history) - 1
    fig, axes = figure(len(rows) + (1 if show_input else 0), title)
    for j, k in enumerate(iteration_picks(k_final)):
        final = k == k_final
        style = dict(color=PALETTE["black"], linewidth=2.2, zorder=4) if final else \
            dict(color=ITERATION_COLORS[j % len(ITERATION_COLORS)], linewidth=1.2)
        label = f"iteration {k}" + (" (final)" if final else "")
        for ax, i in zip(axes, rows):
            ax.plot(t, result.x_history[k][:, i], label=label, **style)
        if show_input:
            axes[-1].plot(t[:-1], result.u_history[k], **style)
    if x_ref is not None:
        for ax, i in zip(axes, rows):
            ax.plot(t, x_ref[:, i], label="reference", **{**STYLE["reference"], "color": PALETTE["grey"]})
    if show_input and u_ref is not None:
        axes[-1].plot(t, u_ref, **{**STYLE["reference"], "color": PALETTE["grey"]})
    for ax, i in zip(axes, rows):
        ax.set_ylabel(STATE_LABELS[i])
    if show_input:
        axes[-1].set_ylabel(TORQUE_LABEL)
    legend(axes[0], ncol=2)
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def cost_history(costs, title):
    """``J`` and ``J - J*`` (``J*`` the last) against the iteration, both on log scales."""
    from matplotlib.ticker import MaxNLocator

    costs = np.asarray(costs, dtype=float)
    J_star = costs[-1]
    fig, axes = figure(1, f"{title}: J* = {J_star:.10g}", height=3.2, width=9.0, cols=2, sharex=False)
    k = np.arange(len(costs))
    axes[0].semilogy(k, costs, "o-", color=STYLE["optimal"]["color"])
    axes[0].set_ylabel("cost J [-]")
    gap = costs[:-1] - J_star
    positive = gap > 0
    axes[1].semilogy(k[:-1][positive], gap[positive], "o-", color=STYLE["optimal"]["color"])
    axes[1].set_ylabel("J − J* [-]")
    for ax in axes:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("iteration")
        ax.grid(True, which="both", alpha=0.3)
    return fig


def descent_norm(norms, title, tol):
    """``||du||`` against the iteration on a log scale, with the tolerance."""
    from matplotlib.ticker import MaxNLocator

    fig, (ax,) = figure(1, title, height=3.2, width=7.0)
    ax.semilogy(range(len(norms)), norms, "o-", color=STYLE["optimal"]["color"])
    ax.axhline(tol, label=f"tol = {tol:g}", **STYLE["bound"])
    legend(ax)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration")
    ax.set_ylabel("‖Δu‖₂ [N m]")
    ax.grid(True, which="both", alpha=0.3)
    return fig


def _armijo_limits(D, dJ, c):
    """The value axis of a line-search plot: the decrease, the Armijo line and a margin; a rollout that
    blows up must not flatten the picture (it is marked at the edge instead)."""
    finite = D[np.isfinite(D)]
    lo = min(finite.min() if len(finite) else dJ, c * dJ, 0.0)
    hi = max(finite.max() if len(finite) else 0.0, 0.0)
    hi = min(hi, abs(lo) * 1.5) if lo < 0 else hi
    span = hi - lo if hi > lo else max(abs(dJ), 1e-300)
    return lo - 0.08 * span, hi + 0.08 * span


def _mark_clipped(ax, gammas, D, points, top, color):
    """Points above the axis drawn at its edge with their value; where the curve leaves the axis, a note."""
    for g, d in points:
        if not d <= top:
            ax.plot([g], [top], "^", color=color, markersize=8, clip_on=False, zorder=5)
            value = "inf" if not np.isfinite(d) else f"{d:.3g}"
            ax.annotate(f"γ = {g:.3g}: {value}", (g, top), textcoords="offset points", xytext=(-4, -14),
                        ha="right", fontsize=FONT - 1, color=color)
    out = np.flatnonzero(~(D <= top))
    if len(out):
        g = gammas[out[0]]
        what = "blows up (not finite)" if not np.all(np.isfinite(D[out])) else "rises above the axis"
        ax.annotate(f"the rollout's cost {what} from γ ≈ {g:.2g}", (g, top), textcoords="offset points",
                    xytext=(-6, -28), ha="right", fontsize=FONT - 1, color=PALETTE["green"])


def armijo(gammas, J_grid, J0, dJ, c, trials, accepted, title):
    """The line search of one iteration: ``J(gamma) - J(0)`` of closed-loop rollouts, the Armijo line,
    the tangent, the rejected and the accepted steps (no axis offset: the values are what they say). A
    trial above the axis is drawn at its edge with its value."""
    fig, (ax,) = figure(1, title, height=3.6, width=7.5, titled=True)
    note = ""
    D = J_grid - J0
    bottom, top = _armijo_limits(D, dJ, c)
    # a finite cost above the axis is drawn leaving it through the top edge (held just above it, so that the
    # renderer never sees a huge value); a non-finite one is not drawn
    shown = np.where(np.isfinite(D), np.minimum(D, top + (top - bottom)), np.nan)
    ax.plot(gammas, shown, color=PALETTE["green"], linewidth=1.8, label="J(γ) − J(0) (closed-loop rollouts)")
    ax.plot(gammas, c * gammas * dJ, "--", color=PALETTE["purple"], label=f"Armijo line c γ dJ, c = {c:g}")
    ax.plot(gammas, gammas * dJ, ":", color=PALETTE["black"], label="tangent γ dJ")
    rejected = trials[trials[:, 0] != accepted] if accepted is not None else trials
    if len(rejected):
        inside = rejected[rejected[:, 1] - J0 <= top]
        if len(inside):
            ax.plot(inside[:, 0], inside[:, 1] - J0, "o", color=PALETTE["orange"], label="rejected steps")
        if len(inside) < len(rejected):
            ax.plot([], [], "^", color=PALETTE["orange"], label="rejected, above the axis (its value)")
        _mark_clipped(ax, gammas, D, [(g, Jg - J0) for g, Jg in rejected], top, PALETTE["orange"])
    if accepted is not None:
        J_acc = trials[trials[:, 0] == accepted][0, 1]
        ax.plot([accepted], [J_acc - J0], "o", color=PALETTE["vermillion"], markersize=8,
                label=f"accepted γ = {accepted:.4g}")
        better = better_rejected(trials, accepted)
        if better is not None:  # in the title: inside the axes it would cover the curves
            g, Jg = better
            note = (f"\nγ = {g:.3g} lowers J by {J0 - Jg:.4g}, more than the accepted γ = {accepted:.3g} "
                    f"({J0 - J_acc:.4g}),\nbut less than the c γ |dJ| = {c * g * abs(dJ):.4g} that the Armijo line "
                    f"asks: c = {c:g} rejects the better step")
    ax.set_ylim(bottom, top)
    ax.set_xlabel("step size γ [-]")
    ax.set_ylabel("J(γ) − J(0) [-]")
    ax.set_title(f"J(0) = {J0:.10g}, dJ = {dJ:.4g}{note}", fontsize=FONT)
    legend(ax)
    return fig


def better_rejected(trials, accepted):
    """``(gamma, J)`` of the rejected trial with the lowest cost when it is below the accepted step's, else
    ``None``: Armijo's test asks for a decrease proportional to the step, so it can reject a better step."""
    J_acc = trials[trials[:, 0] == accepted][0, 1]
    rejected = trials[(trials[:, 0] != accepted) & np.isfinite(trials[:, 1])]
    if not len(rejected) or rejected[:, 1].min() >= J_acc:
        return None
    g, Jg = rejected[int(np.argmin(rejected[:, 1]))]
    return float(g), float(Jg)


def trajectory_figures(run, writer, profiles, armijo_c, tol, part=None):
    """The report's figures of one trajectory run (``optimal_trajectory.TrajectoryRun``).

    ``part`` 0 draws the trajectories (optimum and evolution), 1 the convergence (cost, descent norm,
    line searches), ``None`` both: two workers can draw the halves at once.
    """
    t, cost, result, tag = run.t, run.cost, run.result, run.title
    if part in (None, 1):
        _convergence_figures(run, writer, profiles, armijo_c, tol)
    if part == 1:
        return
    fig, _ = compare_states(
        t, [("reference", cost.x_ref, "reference"), ("optimal", result.x, "optimal")], (0, 1),
        f"{tag}: optimal vs desired positions and torque",
        input_series=[("reference", t, cost.u_ref, "reference"), ("optimal", t[:-1], result.u, "optimal")])
    writer(fig, "optimal_positions_torque")
    fig, _ = compare_states(t, [("reference", cost.x_ref, "reference"), ("optimal", result.x, "optimal")], (2, 3),
                            f"{tag}: optimal vs desired velocities")
    writer(fig, "optimal_velocities")
    writer(evolution(t, result, (0, 1), f"{tag}: positions and torque over the iterations", True, cost.x_ref,
                     cost.u_ref), "evolution_positions_torque")
    writer(evolution(t, result, (2, 3), f"{tag}: velocities over the iterations", False, cost.x_ref),
           "evolution_velocities")


ARMIJO_PLOTS = {"task1": (0, 1, 5), "task1_compare": (0, 1, 5), "task2": (0, 1, 2)}  # the report's figures
GAMMA_GRID = 41  # step sizes of the line-search plots (the curves are smooth)


def line_search_profiles(run, iterations, gammas):
    """``{k: J(gamma) on gammas}`` for the line searches of ``iterations`` that took place."""
    ws = newton.Workspace(run.model, run.cost.N, run.result.hessian)
    return {k: newton.line_search_profile(run.result, k, run.model, run.cost, gammas, ws)
            for k in iterations if k < len(run.result.armijo_trials)}


def trajectory_task_figures(run, config, folder, formats, dpi, part=None):
    """The report's figures of a trajectory run (``optimal_trajectory.TrajectoryRun``) into ``folder``;
    ``part`` as in ``trajectory_figures``. Returns the paths."""
    writer = Writer(folder, formats, dpi)
    profiles = {}
    if part in (None, 1):
        profiles = line_search_profiles(run, ARMIJO_PLOTS[run.task], np.linspace(0.0, 1.0, GAMMA_GRID))
    trajectory_figures(run, writer, profiles, newton.default_armijo(run.result.hessian).c, config.newton.tol, part)
    return writer.paths


def task1_vs_task2(step, smooth, folder, formats, dpi):
    """Task 1's optimum (step reference) beside Task 2's (trapezoidal reference), same horizon and weights:
    positions, speeds and torque, with the peaks in the legend. Returns the paths."""
    writer = Writer(folder, formats, dpi)
    fig, axes = figure(5, "Task 1 (step reference) against Task 2 (trapezoidal reference): the optima", height=1.8)
    for label, run, style in (("Task 1, step", step, "tvlqr"), ("Task 2, trapezoid", smooth, "optimal")):
        x, u, t = run.result.x, run.result.u, run.t
        for ax, i in zip(axes, range(4)):
            peak = np.abs(x[:, i]).max()
            name, unit = STATE_LABELS[i].split(" ")
            ax.plot(t, x[:, i], label=f"{label} (peak |{name}| {peak:.2f} {unit.strip('[]')})", **STYLE[style])
            ax.set_ylabel(STATE_LABELS[i])
        axes[4].plot(t[:-1], u, label=f"{label} (peak |τ| {np.abs(u).max():.2f} N m)", **STYLE[style])
    axes[4].set_ylabel(TORQUE_LABEL)
    for ax in axes:
        legend(ax, fontsize=FONT - 2)
    axes[-1].set_xlabel(TIME_LABEL)
    writer(fig, "task1_vs_task2")
    return writer.paths


def _convergence_figures(run, writer, profiles, armijo_c, tol):
    result, tag = run.result, run.title
    writer(cost_history(result.cost_history, f"{tag}: cost over the iterations"), "cost")
    writer(descent_norm(result.descent_norm_history, f"{tag}: norm of the descent direction", tol), "descent_norm")
    gammas = None
    for k, J_grid in profiles.items():
        gammas = np.linspace(0.0, 1.0, len(J_grid)) if gammas is None else gammas
        accepted = result.step_sizes[k] if k < len(result.step_sizes) else None
        writer(armijo(gammas, J_grid, result.cost_history[k], result.dJ_history[k], armijo_c,
                      result.armijo_trials[k], accepted, f"{tag}: Armijo line search at iteration {k}"),
               f"armijo_iter{k}")

