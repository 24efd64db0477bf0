"""The figures of Task 4's cases (``app.cases``): both bounds at work against the clipped and the unbounded
TV-LQR, the MPC's horizon where the bounds are active, and the non-linear MPC against the linear trackers."""

import numpy as np

from flexlink.present.panels import active_intervals, bound_lines, shade
from flexlink.present.style import (
    BAND,
    ENORM_UNITS,
    FONT,
    PALETTE,
    STYLE,
    TIME_LABEL,
    TORQUE_LABEL,
    Writer,
    figure,
    legend,
)

TINY = 1e-14  # the floor of the log axes of errors and differences


def bound_intervals(closed, bounds, t):
    """``(lower, upper)``: the intervals ``[(t0, t1)]`` where the commanded torque sits on ``u_min`` and on
    ``u_max`` (``t`` the samples of the torque, ``(N-1,)``)."""
    u = closed.commanded
    on = closed.bound_active(*bounds)
    return (active_intervals(t, on & (np.abs(u - bounds[0]) <= np.abs(u - bounds[1]))),
            active_intervals(t, on & (np.abs(u - bounds[1]) < np.abs(u - bounds[0]))))


def zoom(intervals, start, t_end, margin=0.6):
    """The time window around a disturbance at ``start`` and the intervals where a bound is active from
    then on."""
    later = [(a, b) for a, b in intervals if b > start]
    last = max((b for a, b in later), default=start + 1.0)
    return max(0.0, start - margin), min(t_end, last + margin)


def push_figure(nominal, scenario, push, bounds, start):
    """The ``push`` case: the error norm and the torque of each loop over the whole horizon (left) and around
    the push (right), the intervals where the MPC has a bound active shaded."""
    t = nominal.t
    fig, axes = figure(2, f"Task 4: both bounds at work: {scenario.label.split(', as')[0]}", height=2.6, cols=2,
                       sharex=False, titled=True)
    mpc = scenario.runs[0].closed
    lower, upper = bound_intervals(mpc, bounds, t[:-1])
    window = zoom(lower + upper, start, t[-1])
    for r in scenario.runs:
        e = np.maximum(np.abs(r.closed.x - nominal.x).max(axis=1), TINY)
        for col in (0, 1):
            axes[col].semilogy(t, e, label=r.name, **STYLE[r.style])
            axes[2 + col].plot(t[:-1], r.closed.commanded, label=r.name, **STYLE[r.style])
    for ax in axes[2:]:
        ax.plot(t[:-1], nominal.u, label="u_opt", **STYLE["nominal"])
        ax.plot(t[:-1], nominal.u - push, color=PALETTE["grey"], linewidth=0.9, label="u_opt − push (cancels it)")
        bound_lines(ax, bounds)
        ax.set_ylabel(TORQUE_LABEL + " (commanded)")
    for ax in (axes[1], axes[3]):
        ax.set_xlim(*window)
        shade(ax, lower, f"MPC on u_min ({sum(b - a for a, b in lower):.2f} s)")
        shade(ax, upper, None)
        for a, b in upper:
            ax.axvspan(a, b, color=PALETTE["orange"], alpha=0.12, linewidth=0)
    axes[3].plot([], [], color=PALETTE["orange"], alpha=0.4, linewidth=6,
                 label=f"MPC on u_max ({sum(b - a for a, b in upper):.2f} s)")
    shown = np.concatenate([r.closed.commanded[(t[:-1] >= window[0]) & (t[:-1] <= window[1])] for r in scenario.runs]
                           + [np.asarray(bounds, dtype=float)])
    lo, hi = np.nanmin(shown), np.nanmax(shown)
    axes[3].set_ylim(lo - 0.08 * (hi - lo), hi + 0.45 * (hi - lo))  # room for the legend above the curves
    axes[0].set_title("the whole horizon", fontsize=FONT)
    axes[1].set_title(f"around the push: [{window[0]:.1f}, {window[1]:.1f}] s", fontsize=FONT)
    for ax in axes[:2]:
        ax.set_ylabel(ENORM_UNITS)
        ax.grid(True, which="both", alpha=0.3)
    legend(axes[0], fontsize=FONT - 2, loc="lower left")
    axes[3].legend(loc="upper left", fontsize=FONT - 2, ncol=2, framealpha=0.9)
    for ax in axes[2:]:
        ax.set_xlabel(TIME_LABEL)
    return fig


def horizons_figure(nominal, scenario, bounds, start):
    """The ``horizons`` case: around the push, each horizon's torque, its difference from the longest
    horizon's, and the distance of its states from the longest horizon's loop over the whole horizon."""
    t = nominal.t
    fig, axes = figure(3, "Task 4: the MPC's horizon H where the bounds are active (the push of the case above)",
                       height=2.2, sharex=False, titled=True)
    ref = scenario.runs[-1]
    lower, upper = bound_intervals(ref.closed, bounds, t[:-1])
    window = zoom(lower + upper, start, t[-1])
    colors = (PALETTE["orange"], PALETTE["blue"], PALETTE["black"])
    widths = (2.2, 1.5, 0.9)
    for r, color, width in zip(scenario.runs, colors, widths):
        axes[0].plot(t[:-1], r.closed.commanded, color=color, linewidth=width, label=r.name)
        if r is not ref:
            axes[1].plot(t[:-1], r.closed.commanded - ref.closed.commanded, color=color, linewidth=1.2,
                         label=f"{r.name} − {ref.name}")
            gap = np.maximum(np.abs(r.closed.x - ref.closed.x).max(axis=1), TINY)
            axes[2].semilogy(t, gap, color=color, linewidth=1.2, label=f"{r.name} against {ref.name}")
    bound_lines(axes[0], bounds)
    for ax in axes[:2]:
        ax.set_xlim(*window)
        shade(ax, lower + upper)
    axes[0].set_ylabel(TORQUE_LABEL + " (commanded)")
    axes[1].set_ylabel("torque difference\n[N m]")
    axes[2].set_ylabel("‖x_H − x_100‖∞\n[rad, rad/s]")
    axes[2].set_ylim(bottom=1e-8)
    axes[2].grid(True, which="both", alpha=0.3)
    axes[0].set_title(f"around the push, [{window[0]:.1f}, {window[1]:.1f}] s (shaded: the longest horizon's MPC on a "
                      "bound)", fontsize=FONT)
    axes[2].set_title("the whole horizon: how far the loops of the shorter horizons end from the longest's",
                      fontsize=FONT)
    for ax in axes:
        ax.set_xlabel(TIME_LABEL)
        legend(ax, fontsize=FONT - 2, loc="upper right" if ax is not axes[2] else "lower left")
    return fig


def nmpc_figure(nominal, scenarios, bounds):
    """The ``nmpc_<scale>`` cases side by side: the error norm and the applied torque of the NMPC, the LTV
    MPC and the clipped TV-LQR, each column one perturbation."""
    t = nominal.t
    fig, axes = figure(2, "Task 4: the non-linear MPC against the LTV MPC and the clipped TV-LQR", height=2.6,
                       cols=len(scenarios), sharex=False, titled=True)
    n = len(scenarios)
    for col, s in enumerate(scenarios):
        for r in s.runs:
            e = np.maximum(np.abs(r.closed.x - nominal.x).max(axis=1), TINY)
            label = f"{r.name}: {r.metrics.status}"
            axes[col].semilogy(t, np.where(np.isfinite(e), e, np.nan), label=label, **STYLE[r.style])
            axes[n + col].plot(t[:-1], r.closed.commanded, label=r.name, **STYLE[r.style])
        bound_lines(axes[n + col], bounds, labels=col == 0)
        axes[n + col].plot(t[:-1], nominal.u, label="u_opt" if col == 0 else None, **STYLE["nominal"])
        axes[col].set_title(f"from x_opt(0) + {s.label}", fontsize=FONT)
        axes[col].axvspan(t[-1] - 5.0, t[-1], **BAND)
        axes[col].grid(True, which="both", alpha=0.3)
        legend(axes[col], fontsize=FONT - 2, loc="lower left")
        axes[n + col].set_xlabel(TIME_LABEL)
    for col in range(n):
        axes[col].set_ylabel(ENORM_UNITS)
        axes[n + col].set_ylabel(TORQUE_LABEL + " (commanded)")
    legend(axes[n], fontsize=FONT - 2, loc="lower right")
    return fig


def case_figures(cases, nominal, start, folder, formats, dpi):
    """The figures of ``app.cases.Cases`` into ``folder`` (``start``: the push's start [s]). Returns the paths."""
    writer = Writer(folder, formats, dpi)
    by = {s.name: s for s in cases.scenarios}
    if "push" in by:
        writer(push_figure(nominal, by["push"], cases.push, cases.bounds, start), "bounds_push")
    if "horizons" in by:
        writer(horizons_figure(nominal, by["horizons"], cases.bounds, start), "bounds_horizons")
    nmpc = [s for s in cases.scenarios if s.name.startswith("nmpc_")]
    if nmpc:
        writer(nmpc_figure(nominal, nmpc, cases.bounds), "nmpc")
    return writer.paths
