"""The figures of Tasks 1 to 4 (``present.style`` gives their look), and the ``Drawer`` that draws them in
worker processes while the next task computes."""

import math

import numpy as np

from flexlink.app.runs import conditions
from flexlink.base import executor
from flexlink.present.style import (
    BAND,
    ENORM_UNITS,
    ERROR_LABELS,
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

# --------------------------------------------------------------------------
# Tasks 1 and 2.
# --------------------------------------------------------------------------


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
    fig, (ax,) = figure(1, title, height=3.6, width=7.5)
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
    ax.set_ylim(bottom, top)
    ax.set_xlabel("step size γ [-]")
    ax.set_ylabel("J(γ) − J(0) [-]")
    ax.set_title(f"J(0) = {J0:.10g}, dJ = {dJ:.4g}", fontsize=FONT)
    legend(ax)
    return fig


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


# --------------------------------------------------------------------------
# Tasks 3 and 4.
# --------------------------------------------------------------------------


def active_intervals(t, on):
    """``[(t_start, t_end)]`` of the steps where ``on`` (``Closed.bound_active``) holds."""
    edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
    dt = t[1] - t[0]
    return [(t[a], t[b - 1] + dt) for a, b in zip(edges[::2], edges[1::2])]


def _shade(ax, intervals, label=None):
    for i, (a, b) in enumerate(intervals):
        ax.axvspan(a, b, label=label if i == 0 else None, **BAND)


def _delta_text(delta):
    return "δ = [" + ", ".join(f"{d:.3g}" for d in delta) + "]"


def error_figure(t, e, rows, title, style="actual", intervals=()):
    """The errors of the states ``rows`` (linear) and their norm ``|e|_inf`` (log)."""
    fig, axes = figure(len(rows) + 1, title)
    for ax, i in zip(axes, rows):
        ax.plot(t, e[:, i], **STYLE[style])
        ax.axhline(0.0, color=PALETTE["grey"], linewidth=0.8)
        ax.set_ylabel(ERROR_LABELS[i])
        _shade(ax, intervals)
    norm = np.abs(e[:, list(rows)]).max(axis=1)
    axes[-1].semilogy(t, np.maximum(norm, np.finfo(float).tiny), **STYLE[style])
    axes[-1].set_ylabel("max |Δx| of\nthese states")
    axes[-1].grid(True, which="both", alpha=0.3)
    _shade(axes[-1], intervals, "a bound is active" if intervals else None)
    if intervals:
        legend(axes[-1])
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def zoom_window(intervals, t_end):
    """The start of a closed loop worth a closer look: the first second, or until shortly after the last
    interval with a bound active when that is later (at most 3 s)."""
    last = max((b for _, b in intervals), default=0.0)
    return 0.0, min(max(1.0, last + 0.3), 3.0, t_end)


def inset(ax, window, draw, where=(0.6, 0.24, 0.36, 0.42)):
    """A zoomed copy of ``ax`` on the time ``window`` in its corner: ``draw(axes)`` draws the curves again;
    the value axis fits what is inside the window. Returns the inset axes."""
    zoom = ax.inset_axes(where)
    draw(zoom)
    zoom.set_xlim(*window)
    values = [line.get_ydata()[(line.get_xdata() >= window[0]) & (line.get_xdata() <= window[1])]
              for line in zoom.get_lines() if len(np.atleast_1d(line.get_xdata())) > 2]
    values = np.concatenate([v[np.isfinite(v)] for v in values if len(v)]) if values else np.array([])
    if len(values):
        lo, hi = values.min(), values.max()
        pad = 0.12 * (hi - lo) if hi > lo else 1.0
        zoom.set_ylim(lo - pad, hi + pad)
    zoom.tick_params(labelsize=FONT - 2)
    zoom.set_title(f"the first {window[1]:.2g} s", fontsize=FONT - 1)
    zoom.grid(True, alpha=0.3)
    ax.indicate_inset_zoom(zoom, edgecolor=PALETTE["grey"])
    return zoom


def tracking_figures(run, writer, name, part=None):
    """The figures of Task 3 or 4 for ``run`` (``tracking.TrackingRun``); ``name`` e.g. "Task 4 (MPC)".

    ``part`` 0 draws the trajectories, 1 the errors and the torque correction, ``None`` both.
    """
    nominal, closed = run.nominal, run.closed
    t = nominal.t
    bounds = run.bounds if run.bounds[0] is not None else None
    tag = f"{name}, {_delta_text(run.delta)}"
    intervals = [] if bounds is None else active_intervals(t[:-1], closed.bound_active(*bounds))
    series = [("actual", closed.x, "actual"), ("optimal (tracked)", nominal.x, "nominal")]
    inputs = [("actual", t[:-1], closed.u, "actual"), ("optimal (tracked)", t[:-1], nominal.u, "nominal")]
    if part in (None, 0):
        fig, axes = compare_states(t, series, (0, 1), f"{tag}: tracking, positions and torque", inputs)
        if bounds is not None:
            def torques(ax):
                for label, t_u, u, style in inputs:
                    ax.plot(t_u, u, **STYLE[style])
                for b in bounds:
                    ax.axhline(b, **STYLE["bound"])
                _shade(ax, intervals)

            for b, label in zip(bounds, ("u_min", "u_max")):
                axes[-1].axhline(b, label=f"{label} = {b:g} N m", **STYLE["bound"])
            _shade(axes[-1], intervals, f"bound active ({sum(b - a for a, b in intervals):.2f} s)")
            legend(axes[-1], ncol=2, loc="upper left")
            inset(axes[-1], zoom_window(intervals, t[-1]), torques)
        writer(fig, "tracking_positions_torque")
        fig, _ = compare_states(t, series, (2, 3), f"{tag}: tracking, velocities")
        writer(fig, "tracking_velocities")
    if part == 0:
        return
    e = closed.x - nominal.x
    writer(error_figure(t, e, (0, 1), f"{tag}: position errors", intervals=intervals), "position_errors")
    writer(error_figure(t, e, (2, 3), f"{tag}: velocity errors", intervals=intervals), "velocity_errors")
    writer(_correction_figure(t, closed.u - nominal.u, nominal.u, bounds, intervals, tag),
           "torque_correction" if bounds is not None else "torque_error")


def _correction_figure(t, du, u_opt, bounds, intervals, tag):
    """The torque correction ``du = u - u_opt`` against the feasible band ``bounds - u_opt`` (Task 4, with a
    zoom on the start where a bound is active) or alone (Task 3)."""
    fig, (ax,) = figure(1, f"{tag}: torque correction Δu = u − u_opt", height=3.0)

    def draw(axes, labels=False):
        if bounds is not None:
            lo, hi = bounds[0] - u_opt, bounds[1] - u_opt
            axes.fill_between(t[:-1], lo, hi, label="feasible band (bounds - u_opt)" if labels else None, **BAND)
            axes.plot(t[:-1], lo, **STYLE["bound"])
            axes.plot(t[:-1], hi, **STYLE["bound"])
        axes.plot(t[:-1], du, label="Δu" if labels else None, **STYLE["actual"])
        axes.axhline(0.0, color=PALETTE["grey"], linewidth=0.8)

    draw(ax, labels=True)
    span = max(float(np.nanmax(np.abs(du))), 1e-3)
    ax.set_ylim(-1.3 * span, 1.3 * span)
    ax.set_ylabel("Δu [N m]")
    ax.set_xlabel(TIME_LABEL)
    legend(ax, loc="lower left")
    if bounds is not None:  # lower right, where the band has no edge after the transition
        zoom = inset(ax, zoom_window(intervals, t[-1]), draw, where=(0.6, 0.14, 0.36, 0.3))
        zoom.set_ylim(min(-0.3 * span, float(np.nanmin(du[t[:-1] <= 3.0])) * 1.3), 1.3 * span)
    return fig


def controller_comparison(run, writer, terminal, name="LTV MPC"):
    """Task 4: the MPC (``name``) against the TV-LQR with the same weights, from the same perturbation."""
    nominal = run.nominal
    t = nominal.t
    fig, axes = figure(4, f"Task 4: {name} (terminal {terminal}) vs TV-LQR, same weights, {_delta_text(run.delta)}")
    for label, closed, style in (("TV-LQR (unconstrained)", run.comparison, "tvlqr"), (name, run.closed, "mpc")):
        e = closed.x - nominal.x
        axes[0].semilogy(t, np.maximum(np.abs(e).max(axis=1), np.finfo(float).tiny), label=label, **STYLE[style])
        axes[1].plot(t, e[:, 0], label=label, **STYLE[style])
        axes[2].plot(t, e[:, 1], label=label, **STYLE[style])
        axes[3].plot(t[:-1], closed.u, label=label, **STYLE[style])
    axes[3].plot(t[:-1], nominal.u, label="optimal", **STYLE["nominal"])
    for b, label in zip(run.bounds, ("u_min", "u_max")):
        axes[3].axhline(b, label=f"{label} = {b:g} N m", **STYLE["bound"])
    intervals = active_intervals(t[:-1], run.closed.bound_active(*run.bounds))

    def torques(ax):
        for closed, style in ((run.comparison, "tvlqr"), (run.closed, "mpc")):
            ax.plot(t[:-1], closed.u, **STYLE[style])
        ax.plot(t[:-1], nominal.u, **STYLE["nominal"])
        for b in run.bounds:
            ax.axhline(b, **STYLE["bound"])

    inset(axes[3], zoom_window(intervals, t[-1]), torques)
    legend(axes[3], ncol=2, loc="upper left")
    axes[0].set_ylabel(ENORM_UNITS)
    axes[0].grid(True, which="both", alpha=0.3)
    axes[1].set_ylabel(ERROR_LABELS[0])
    axes[2].set_ylabel(ERROR_LABELS[1])
    axes[3].set_ylabel(TORQUE_LABEL)
    legend(axes[0])
    axes[-1].set_xlabel(TIME_LABEL)
    writer(fig, "mpc_vs_tvlqr")


def trial_error_norms(t, summaries, title, settle_tol, settle_window):
    """The error norm of every trial on a log scale, one panel per controller, shared limits; the
    success threshold and the window where it is checked."""
    fig, axes = figure(len(summaries), title, height=2.6, titled=True)
    finite = np.concatenate([s.error_norms[np.isfinite(s.error_norms)] for s in summaries])
    lo = max(1e-12, 0.3 * finite[finite > 0].min()) if np.any(finite > 0) else 1e-12
    hi = 3 * finite.max() if len(finite) else 1.0
    for ax, s in zip(axes, summaries):
        norms = np.where(np.isfinite(s.error_norms), np.maximum(s.error_norms, lo), np.nan)
        ax.semilogy(t, norms.T, color=STYLE["actual"]["color"], alpha=0.12, linewidth=0.7)
        ax.axhline(settle_tol, label=f"success: below {settle_tol:g} over the last {settle_window:g} s",
                   **STYLE["bound"])
        ax.axvspan(t[-1] - settle_window, t[-1], **BAND)
        ax.set_ylim(lo, hi)
        aware = "" if math.isnan(s.noise_success_rate) else f" (noise-aware {100 * s.noise_success_rate:.0f} %)"
        ax.set_title(f"{s.name}: {len(s.error_norms)} trials, success {100 * s.success_rate:.0f} %{aware}, "
                     f"worst last-window error {s.worst_last_window_error:.2e}", fontsize=FONT)
        ax.set_ylabel(ENORM_UNITS)
        ax.grid(True, which="both", alpha=0.3)
        legend(ax, loc="upper right")
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def _floor(errors):
    """The lower end of an error axis: where the data starts to matter (rounding before a disturbance, 1e-16,
    is left below it)."""
    values = np.concatenate([e[np.isfinite(e)] for e in errors])
    big = values.max() if len(values) else 1.0
    late = [e[np.argmax(e > 1e-6 * big):] for e in errors if np.any(e > 1e-6 * big)]
    small = min((float(np.min(v[v > 0])) for v in late if np.any(v > 0)), default=1e-12)
    return max(1e-14, 0.3 * small)


def scenario_figure(t, runs, title, bounds=(None, None)):
    """A scenario (torque pulse, heavier plant, noise): error norms and torques of each controller, with the
    torque bounds of the one that has them.

    ``runs`` is ``[(label, style, Closed, x_opt)]``.
    """
    fig, axes = figure(2, title, height=2.5)
    errors, drawn = [], []
    for label, style, closed, x_opt in runs:
        e = np.abs(closed.x - x_opt).max(axis=1)
        errors.append(e)
        same = next((name for name, u in drawn if u.shape == closed.u.shape
                     and np.allclose(u, closed.u, rtol=0, atol=1e-9)), None)
        look = dict(STYLE[style], linestyle=(0, (4, 3))) if same else STYLE[style]  # dashed over its twin
        drawn.append((label, closed.u))
        shown = f"{label} (the same loop as {same})" if same else label
        axes[0].semilogy(t, np.maximum(e, 1e-300), label=shown, **look)
        axes[1].plot(t[:-1], closed.u, label=shown, **look)
    if bounds[0] is not None:
        for b, name in zip(bounds, ("u_min", "u_max")):
            axes[1].axhline(b, label=f"{name} = {b:g} N m", **STYLE["bound"])
        u_all = np.concatenate([np.asarray(c.u, dtype=float) for _, _, c, _ in runs] + [np.asarray(bounds, float)])
        lo, hi = np.nanmin(u_all), np.nanmax(u_all)
        axes[1].set_ylim(lo - 0.08 * (hi - lo), hi + 0.08 * (hi - lo))  # both bounds in view, off the frame
        legend(axes[1], fontsize=FONT - 2, ncol=2)
    finite = np.concatenate([e[np.isfinite(e)] for e in errors])
    top = 3 * finite.max() if finite.size else 1.0
    axes[0].set_ylim(_floor(errors), top)  # both ends: the autoscale's margin on a log axis spans the floor's decades
    axes[0].set_ylabel(ENORM_UNITS)
    axes[0].grid(True, which="both", alpha=0.3)
    axes[1].set_ylabel(TORQUE_LABEL)
    legend(axes[0])
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def tracking_task_figures(run, config, out, scenario_runs, summaries, part):
    """The figures of Task 3 or 4 (``run.task``) into their folder: ``part`` 0 the trajectories (and for
    Task 4 the comparison with the TV-LQR), 1 the errors, the torque, the studies and the estimation.
    Returns the paths."""
    number = run.task[-1]
    writer = Writer(config.folder(out.out, run.task, f"Task{number}"), out.formats, out.dpi)
    real = conditions(config)
    controller = "TV-LQR" if run.mpc is None else f"{config.mpc.label}, terminal {run.mpc.terminal}"
    settings = config.described(run.task, skip=[key for key, _ in config.differences(run.task)
                                                if key.startswith("tracking.") and key != "tracking.perturbation"
                                                or key in ("mpc.kind", "mpc.sqp_iterations", "mpc.terminal")])
    extra = ", ".join(part for part in (real, settings) if part)
    tracking_figures(run, writer, f"Task {number} ({controller}" + (f", {extra})" if extra else ")"), part)
    if part == 0:
        if run.mpc is not None:
            controller_comparison(run, writer, run.mpc.terminal, config.mpc.label)
        return writer.paths
    study_figures(run.nominal, scenario_runs, summaries, config, writer, f"Task {number}")
    if run.closed.e_hat is not None:
        estimation_figure(run, writer, f"Task {number}" + (f" ({real})" if real else ""))
    return writer.paths


def scenario_runs_figure(nominal, scenario_runs, title):
    """``scenario_figure`` of ``trials.ScenarioRun``s on ``nominal``, with the bounds of the one that has them."""
    runs = [(r.name, r.style, r.closed, nominal.x) for r in scenario_runs]
    bounds = next((r.bounds for r in scenario_runs if r.bounds[0] is not None), (None, None))
    return scenario_figure(nominal.t, runs, title, bounds)


def study_figures(nominal, scenario_runs, summaries, config, writer, task_name):
    """The scenario figures (one per scenario) and the robustness figure of a task's studies."""
    for scenario in scenario_runs:
        writer(scenario_runs_figure(nominal, scenario.runs, f"{task_name}: {scenario.label}, from x_opt(0)"),
               scenario.name)
    if summaries:
        s = config.tracking
        fig = trial_error_norms(nominal.t, summaries, f"{task_name}: {s.trials} perturbed starts "
                                f"(seed {s.seed}, U[0, {s.perturbation_high:g}]^4)", s.settle_tol, s.settle_window)
        writer(fig, "robustness")


def estimation_figure(run, writer, title):
    """The Kalman filter of a run: estimated against true errors, the estimation error, and the
    estimated input disturbance (offset-free mode)."""
    nominal, closed = run.nominal, run.closed
    t = nominal.t[:-1]
    e = (closed.x - nominal.x)[:-1]
    rows = 4 if closed.d_hat is not None else 3
    fig, axes = figure(rows, f"{title}: state estimation, {_delta_text(run.delta)}", height=2.0)
    for ax, i in zip(axes[:2], (0, 1)):
        ax.plot(t, e[:, i], label="true error", **STYLE["actual"])
        ax.plot(t, closed.e_hat[:, i], label="estimated", **{**STYLE["estimate"], "linestyle": "--"})
        ax.set_ylabel(ERROR_LABELS[i])
    legend(axes[0])
    miss = np.abs(closed.e_hat - e)
    for i, name in enumerate(("θ₁", "θ₂", "dθ₁/dt", "dθ₂/dt")):
        axes[2].semilogy(t, np.maximum(miss[:, i], 1e-16), linewidth=0.9, label=name,
                         color=(PALETTE["vermillion"], PALETTE["blue"], PALETTE["green"], PALETTE["orange"])[i])
    axes[2].set_ylabel("|ê − e|")
    axes[2].grid(True, which="both", alpha=0.3)
    legend(axes[2], ncol=4)
    if closed.d_hat is not None:
        axes[3].plot(t, closed.d_hat, label="estimated d", **STYLE["estimate"])
        axes[3].axhline(0.0, color=PALETTE["grey"], linewidth=0.8)
        axes[3].set_ylabel("d (estimate) [N m]")
        legend(axes[3])
    axes[-1].set_xlabel(TIME_LABEL)
    writer(fig, "estimation")


class Drawer:
    """Draws figures through an executor (``base.executor``), so that the next task computes meanwhile.

    ``submit(fn, *args)`` runs ``fn(*args)``, which returns the paths it wrote, in a worker process, at
    most ``jobs`` at a time; ``wait()`` returns every path so far. With ``jobs = 0``, without ``os.fork``,
    or when windows were asked for, ``submit`` draws at once in this process.
    """

    def __init__(self, jobs=None, show=False):
        jobs = executor.cores() if jobs is None else jobs
        self.pool = executor.ForkPool(jobs) if executor.CAN_FORK and jobs > 0 and not show else None
        self._futures = []
        self.paths = []

    @classmethod
    def for_outputs(cls, out):
        """The drawer of a script's ``cli.Outputs``: ``--jobs N`` leaves one core to the computing."""
        return cls(None if out.jobs is None else out.jobs - 1, out.show)

    def submit(self, fn, *args):
        if self.pool is None:
            self.paths += fn(*args)
        else:
            self._futures.append(self.pool.submit(fn, *args))

    def wait(self):
        """Wait for every figure; returns all the paths written so far. A failed figure raises its error
        (``WorkerError`` for a bug, with its traceback above) after the others are done."""
        futures, self._futures = self._futures, []
        failed = None
        for future in futures:
            try:
                self.paths += future.result()
            except Exception as err:  # the first failure is raised once every worker is collected
                failed = failed or err
        if failed is not None:
            raise failed
        return self.paths
