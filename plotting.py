"""Plotting helpers shared by every task: one style, units on every axis.

Colours: the reference is black dashed, the optimal trajectory blue, the
actual (closed-loop) trajectory red, and MPC green when it is compared with
TV-LQR. Figures are written to files; windows open only with ``show()``
after ``setup(show=True)``.
"""

import pathlib

import matplotlib

# Okabe and Ito's colour-blind-safe palette (Okabe and Ito 2008, "Color Universal Design").
PALETTE = dict(black="#000000", orange="#E69F00", sky="#56B4E9", green="#009E73", yellow="#F0E442",
               blue="#0072B2", vermillion="#D55E00", purple="#CC79A7", grey="#7F7F7F")
STYLE = {
    "reference": dict(color=PALETTE["black"], linestyle="--", linewidth=1.2),
    "optimal": dict(color=PALETTE["blue"], linewidth=1.6),
    "nominal": dict(color=PALETTE["black"], linestyle="--", linewidth=1.3),  # the optimum tracked in Tasks 3, 4
    "actual": dict(color=PALETTE["vermillion"], linewidth=1.4),
    "tvlqr": dict(color=PALETTE["orange"], linewidth=1.4),
    "mpc": dict(color=PALETTE["blue"], linewidth=1.4),
    "estimate": dict(color=PALETTE["green"], linewidth=1.1),
    "bound": dict(color=PALETTE["purple"], linestyle=":", linewidth=1.3),
}
STATE_LABELS = (r"$\theta_1$ [rad]", r"$\theta_2$ [rad]", r"$\dot\theta_1$ [rad/s]", r"$\dot\theta_2$ [rad/s]")
TORQUE_LABEL = r"$\tau$ [N m]"
TIME_LABEL = "t [s]"
DPI = 110

_show = [False]


def setup(show=False):
    """Choose the backend: files only (Agg) unless ``show``."""
    if not show:
        matplotlib.use("Agg")
    _show[0] = show


def _plt():
    import matplotlib.pyplot as plt

    return plt


def figure(rows, title, height=2.3, width=9.0, sharex=True):
    """A figure with ``rows`` stacked axes and a title."""
    plt = _plt()
    fig, axes = plt.subplots(rows, 1, figsize=(width, 0.6 + height * rows), sharex=sharex, squeeze=False)
    fig.suptitle(title)
    return fig, list(axes[:, 0])


def save(fig, folder, name):
    """Write ``fig`` to ``folder/name.png``; close it unless windows were asked for."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    path = folder / f"{name}.png"
    fig.savefig(path, dpi=DPI)
    if not _show[0]:
        _plt().close(fig)
    return path


def show():
    """Open the windows of all figures that are still open (only after ``setup(show=True)``)."""
    if _show[0]:
        _plt().show()


def compare_states(t, series, rows, title, input_series=None):
    """Axes of the states ``rows`` (indices into x) and optionally the torque.

    ``series`` is a list of ``(label, x (N, 4), style_name)``;
    ``input_series`` a list of ``(label, t_u, u, style_name)``.
    """
    n = len(rows) + (1 if input_series else 0)
    fig, axes = figure(n, title)
    for ax, i in zip(axes, rows):
        for label, x, style in series:
            ax.plot(t, x[:, i], label=label, **STYLE[style])
        ax.set_ylabel(STATE_LABELS[i])
        ax.grid(alpha=0.3)
    if input_series:
        ax = axes[-1]
        for label, t_u, u, style in input_series:
            ax.plot(t_u, u, label=label, **STYLE[style])
        ax.set_ylabel(TORQUE_LABEL)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel(TIME_LABEL)
    return fig, axes


def iteration_colors(n):
    """``n`` distinct colours from light to dark."""
    cmap = _plt().get_cmap("viridis")
    return [cmap(v) for v in ([0.0] if n == 1 else [i / (n - 1) for i in range(n)])]


def evolution(t, result, rows, title, show_input, x_ref=None, u_ref=None, max_lines=7):
    """Trajectories of several Newton iterations: 0, 1, 2, ..., and the final one."""
    k_final = len(result.x_history) - 1
    picks = list(range(min(k_final, max_lines - 1))) + [k_final]
    fig, axes = figure(len(rows) + (1 if show_input else 0), title)
    colors = iteration_colors(len(picks))
    for color, k in zip(colors, picks):
        label = f"iteration {k}" + (" (final)" if k == k_final else "")
        for ax, i in zip(axes, rows):
            ax.plot(t, result.x_history[k][:, i], color=color, linewidth=1.2, label=label)
        if show_input:
            axes[-1].plot(t[:-1], result.u_history[k], color=color, linewidth=1.2)
    if x_ref is not None:
        for ax, i in zip(axes, rows):
            ax.plot(t, x_ref[:, i], label="reference", **STYLE["reference"])
    if show_input and u_ref is not None:
        axes[-1].plot(t, u_ref, **STYLE["reference"])
    for ax, i in zip(axes, rows):
        ax.set_ylabel(STATE_LABELS[i])
        ax.grid(alpha=0.3)
    if show_input:
        axes[-1].set_ylabel(TORQUE_LABEL)
        axes[-1].grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=7, ncol=2)
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def log_history(values, title, ylabel, tol=None):
    """A semilog plot of a history against the iteration."""
    fig, (ax,) = figure(1, title, height=3.4, width=7.0)
    ax.semilogy(range(len(values)), values, "o-", color=STYLE["optimal"]["color"])
    if tol is not None:
        ax.axhline(tol, label=f"tol = {tol:g}", **STYLE["bound"])
        ax.legend(loc="best", fontsize=8)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    return fig


def armijo(gammas, J_grid, J0, dJ, c, trials, accepted, title):
    """The line search of one iteration: true cost, Armijo line, tangent, trials."""
    import numpy as np

    fig, (ax,) = figure(1, title, height=3.8, width=7.5)
    ax.plot(gammas, J_grid, color="tab:green", linewidth=1.8, label=r"$J(\gamma)$ (closed-loop rollouts)")
    ax.plot(gammas, J0 + c * gammas * dJ, "--", color="tab:purple",
            label=rf"Armijo line $J + c\,\gamma\,dJ$, c = {c:g}")
    ax.plot(gammas, J0 + gammas * dJ, ":", color="black", label=r"tangent $J + \gamma\,dJ$")
    tried = trials[trials[:, 0] != accepted] if accepted is not None else trials
    if len(tried):
        ax.plot(tried[:, 0], tried[:, 1], "o", color="tab:orange", label="rejected steps")
    if accepted is not None:
        J_acc = trials[trials[:, 0] == accepted][0, 1]
        ax.plot([accepted], [J_acc], "o", color="tab:red", markersize=8, label=rf"accepted $\gamma$ = {accepted:.4g}")
    finite = J_grid[np.isfinite(J_grid)]
    lo = min(finite.min(), J0 + c * dJ) if len(finite) else J0 + dJ
    hi = max(J0, finite.max() if len(finite) else J0)
    span = hi - lo if hi > lo else abs(J0) * 1e-12 + 1e-300
    ax.set_ylim(lo - 0.1 * span, hi + 0.1 * span)
    ax.set_xlabel(r"step size $\gamma$ [-]")
    ax.set_ylabel("cost J [-]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def tracking_figures(folder, tag, nominal, closed, bounds=None, correction_name="torque_error"):
    """The tracking figures of Tasks 3 and 4 for one closed loop ``closed`` (``tracking.Closed``)."""
    import numpy as np

    t = nominal.t
    series = [("optimal", nominal.x, "optimal"), ("actual", closed.x, "actual")]
    inputs = [("optimal", t[:-1], nominal.u, "optimal"), ("actual", t[:-1], closed.u, "actual")]
    fig, axes = compare_states(t, series, (0, 1), f"{tag}: tracking vs optimal, positions and torque", inputs)
    if bounds is not None:
        for b, name in zip(bounds, ("u_min", "u_max")):
            axes[-1].axhline(b, label=f"{name} = {b:g} N m", **STYLE["bound"])
        axes[-1].legend(loc="best", fontsize=8)
    paths = [save(fig, folder, "tracking_positions_torque")]
    fig, _ = compare_states(t, series, (2, 3), f"{tag}: tracking vs optimal, velocities")
    paths.append(save(fig, folder, "tracking_velocities"))
    e = closed.x - nominal.x
    for rows, name, what in (((0, 1), "position_errors", "position"), ((2, 3), "velocity_errors", "velocity")):
        fig, axes = figure(len(rows), f"{tag}: {what} tracking errors")
        for ax, i in zip(axes, rows):
            ax.plot(t, e[:, i], **STYLE["actual"])
            ax.axhline(0.0, **STYLE["reference"])
            ax.set_ylabel("error " + STATE_LABELS[i])
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel(TIME_LABEL)
        paths.append(save(fig, folder, name))
    fig, (ax,) = figure(1, f"{tag}: torque correction " + r"$\Delta u = u - u^{opt}$", height=3.2)
    ax.plot(t[:-1], closed.u - nominal.u, **STYLE["actual"])
    ax.axhline(0.0, **STYLE["reference"])
    if bounds is not None:
        ax.plot(t[:-1], bounds[0] - nominal.u, label="u_min - u_opt", **STYLE["bound"])
        ax.plot(t[:-1], bounds[1] - nominal.u, label="u_max - u_opt", **STYLE["bound"])
        du = closed.u - nominal.u
        span = max(np.abs(du).max(), 1e-3)
        ax.set_ylim(-1.3 * span, 1.3 * span)
        ax.legend(loc="best", fontsize=8)
    ax.set_ylabel(r"$\Delta u$ [N m]")
    ax.set_xlabel(TIME_LABEL)
    ax.grid(alpha=0.3)
    paths.append(save(fig, folder, correction_name))
    return paths


def trial_error_norms(t, summaries, title):
    """The error norm of every trial on a log scale, one panel per controller."""
    import numpy as np

    fig, axes = figure(len(summaries), title, height=3.0)
    for ax, s in zip(axes, summaries):
        floor = np.finfo(float).tiny
        for norms in s.error_norms:
            ax.semilogy(t, np.maximum(norms, floor), color=STYLE["actual"]["color"], alpha=0.15, linewidth=0.8)
        ax.set_ylim(max(1e-12, 0.3 * s.error_norms[:, -1].min()), None)
        ax.set_title(f"{s.name}: {len(s.error_norms)} trials, success {100 * s.success_rate:.0f} %", fontsize=9)
        ax.set_ylabel(r"$\|x - x^{opt}\|_\infty$ [rad, rad/s]")
        ax.grid(alpha=0.3, which="both")
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def controller_comparison(nominal, closed_lqr, closed_mpc, bounds):
    """MPC against TV-LQR from the same perturbation: error norms, position errors, torques vs bounds."""
    import numpy as np

    t = nominal.t
    fig, axes = figure(4, "Task 4: MPC vs TV-LQR from the same perturbation")
    runs = (("TV-LQR", closed_lqr, "actual"), ("MPC", closed_mpc, "mpc"))
    for name, closed, style in runs:
        e = closed.x - nominal.x
        axes[0].semilogy(t, np.maximum(np.abs(e).max(axis=1), np.finfo(float).tiny), label=name, **STYLE[style])
        axes[1].plot(t, e[:, 0], label=name, **STYLE[style])
        axes[2].plot(t, e[:, 1], label=name, **STYLE[style])
        axes[3].plot(t[:-1], closed.u, label=name, **STYLE[style])
    axes[3].plot(t[:-1], nominal.u, label="optimal", **STYLE["reference"])
    for b, name in zip(bounds, ("u_min", "u_max")):
        axes[3].axhline(b, label=f"{name} = {b:g} N m", **STYLE["bound"])
    axes[0].set_ylabel(r"$\|x - x^{opt}\|_\infty$" + "\n[rad, rad/s]")
    axes[1].set_ylabel("error " + STATE_LABELS[0])
    axes[2].set_ylabel("error " + STATE_LABELS[1])
    axes[3].set_ylabel(TORQUE_LABEL)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel(TIME_LABEL)
    return fig
