"""The figures of Tasks 3 and 4 (``present.style`` gives their look): the closed loop against the optimum,
its errors, its torque correction, the MPC against the TV-LQRs, and the state estimate."""

import numpy as np

from flexlink.app.runs import conditions
from flexlink.present.panels import active_intervals, bound_lines, inset, mark_active, shade, zoom_window
from flexlink.present.scenario_plots import study_figures
from flexlink.present.style import (
    BAND,
    ENORM_UNITS,
    ERROR_LABELS,
    FONT,
    PALETTE,
    STYLE,
    TIME_LABEL,
    TORQUE_LABEL,
    Writer,
    figure,
    legend,
)
from flexlink.present.trajectory_plots import compare_states


def _delta_text(delta):
    return "δ = [" + ", ".join(f"{d:.3g}" for d in delta) + "]"


def error_figure(t, e, rows, title, style="actual", intervals=()):
    """The errors of the states ``rows`` (linear) and their norm ``|e|_inf`` (log)."""
    fig, axes = figure(len(rows) + 1, title)
    for ax, i in zip(axes, rows):
        ax.plot(t, e[:, i], **STYLE[style])
        ax.axhline(0.0, color=PALETTE["grey"], linewidth=0.8)
        ax.set_ylabel(ERROR_LABELS[i])
        shade(ax, intervals)
    norm = np.abs(e[:, list(rows)]).max(axis=1)
    axes[-1].semilogy(t, np.maximum(norm, np.finfo(float).tiny), **STYLE[style])
    names = ", ".join(f"|{ERROR_LABELS[i].split(' [')[0]}|" for i in rows)
    units = ", ".join(dict.fromkeys(ERROR_LABELS[i].split(" [")[1].rstrip("]") for i in rows))
    axes[-1].set_ylabel(f"max({names})\n[{units}]")
    axes[-1].grid(True, which="both", alpha=0.3)
    shade(axes[-1], intervals)
    mark_active(axes[-1], intervals, t[-1])
    if intervals:
        legend(axes[-1])
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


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
                bound_lines(ax, bounds, labels=False)
                shade(ax, intervals)

            bound_lines(axes[-1], bounds)
            shade(axes[-1], intervals, f"bound active ({sum(b - a for a, b in intervals):.2f} s)")
            legend(axes[-1], ncol=2, loc="upper left")
            inset(axes[-1], zoom_window(intervals, t[-1]), torques, ylabel="τ [N m]")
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
        zoom = inset(ax, zoom_window(intervals, t[-1]), draw, where=(0.6, 0.14, 0.36, 0.3), ylabel="Δu [N m]")
        zoom.set_ylim(min(-0.3 * span, float(np.nanmin(du[t[:-1] <= 3.0])) * 1.3), 1.3 * span)
    return fig


def controller_comparison(run, writer, terminal, name="LTV MPC"):
    """Task 4: the MPC (``name``) against the TV-LQR with the same weights from the same perturbation, unbounded
    and clipped to the MPC's bounds."""
    nominal = run.nominal
    t = nominal.t
    fig, axes = figure(4, f"Task 4: {name} (terminal {terminal}) against the TV-LQR of the same weights, "
                          f"{_delta_text(run.delta)}")
    loops = [(label, closed, style) for label, closed, style in (
        ("TV-LQR (unbounded)", run.comparison, "tvlqr"), ("TV-LQR, clipped to the bounds", run.clipped, "clipped"),
        (name, run.closed, "mpc")) if closed is not None]
    for label, closed, style in loops:
        e = closed.x - nominal.x
        axes[0].semilogy(t, np.maximum(np.abs(e).max(axis=1), np.finfo(float).tiny), label=label, **STYLE[style])
        axes[1].plot(t, e[:, 0], label=label, **STYLE[style])
        axes[2].plot(t, e[:, 1], label=label, **STYLE[style])
        axes[3].plot(t[:-1], closed.commanded, label=label, **STYLE[style])
    axes[3].plot(t[:-1], nominal.u, label="optimal", **STYLE["nominal"])
    bound_lines(axes[3], run.bounds)
    intervals = active_intervals(t[:-1], run.closed.bound_active(*run.bounds))

    def torques(ax):
        for _, closed, style in loops:
            ax.plot(t[:-1], closed.commanded, **STYLE[style])
        ax.plot(t[:-1], nominal.u, **STYLE["nominal"])
        bound_lines(ax, run.bounds, labels=False)

    inset(axes[3], zoom_window(intervals, t[-1]), torques, ylabel="τ [N m]")
    legend(axes[3], ncol=2, loc="upper left", fontsize=FONT - 2)
    axes[0].set_ylabel(ENORM_UNITS)
    axes[0].grid(True, which="both", alpha=0.3)
    axes[1].set_ylabel(ERROR_LABELS[0])
    axes[2].set_ylabel(ERROR_LABELS[1])
    axes[3].set_ylabel(TORQUE_LABEL)
    legend(axes[0], fontsize=FONT - 2)
    axes[-1].set_xlabel(TIME_LABEL)
    writer(fig, "mpc_vs_tvlqr")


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
    axes[2].set_ylabel("|ê − e|\n[rad, rad/s]")
    axes[2].grid(True, which="both", alpha=0.3)
    legend(axes[2], ncol=4)
    if closed.d_hat is not None:
        axes[3].plot(t, closed.d_hat, label="estimated d", **STYLE["estimate"])
        axes[3].axhline(0.0, color=PALETTE["grey"], linewidth=0.8)
        axes[3].set_ylabel("d (estimate) [N m]")
        legend(axes[3])
    axes[-1].set_xlabel(TIME_LABEL)
    writer(fig, "estimation")

