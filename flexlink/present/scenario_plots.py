"""The figures of the disturbance scenarios and the robustness trials (``present.style`` gives their look)."""

import math

import numpy as np

from flexlink.app.trials import NOISE_FACTOR
from flexlink.present.panels import active_intervals, bound_lines, inset
from flexlink.present.style import BAND, ENORM_UNITS, FONT, PALETTE, STYLE, TIME_LABEL, TORQUE_LABEL, figure, legend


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
        if not math.isnan(s.noise_bar):  # the noise-aware criterion's level (an RMS of |e|_2: the scale, not a bound)
            ax.axhline(NOISE_FACTOR * s.noise_bar, color=PALETTE["green"], linestyle="--", linewidth=1.1,
                       label=f"noise-aware: RMS of |e|₂ below {NOISE_FACTOR:g} × {s.noise_bar:.2g} (predicted)")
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
        bound_lines(axes[1], bounds)
        u_all = np.concatenate([np.asarray(c.u, dtype=float) for _, _, c, _ in runs] + [np.asarray(bounds, float)])
        lo, hi = np.nanmin(u_all), np.nanmax(u_all)
        axes[1].set_ylim(lo - 0.08 * (hi - lo), hi + 0.08 * (hi - lo))  # both bounds in view, off the frame
        _saturation_inset(axes[1], t, runs, bounds)
    # below the axes: inside, the legend would cover the rising torque of the transition
    axes[1].legend(loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=2, fontsize=FONT - 2, framealpha=0.9)
    height = fig.get_size_inches()[1]
    entries = len(runs) + (2 if bounds[0] is not None else 0)
    fig.subplots_adjust(bottom=(0.55 + 0.2 * ((entries + 1) // 2)) / height)
    finite = np.concatenate([e[np.isfinite(e)] for e in errors])
    top = 3 * finite.max() if finite.size else 1.0
    axes[0].set_ylim(_floor(errors), top)  # both ends: the autoscale's margin on a log axis spans the floor's decades
    axes[0].set_ylabel(ENORM_UNITS)
    axes[0].grid(True, which="both", alpha=0.3)
    axes[1].set_ylabel(TORQUE_LABEL)
    legend(axes[0])
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def _saturation_inset(ax, t, runs, bounds):
    """A zoom on where a bounded controller's commanded torque first sits on a bound (nothing when none
    does), at the lower right, where the torque has risen to the final equilibrium's."""
    on = np.zeros(len(t) - 1, dtype=bool)
    for _, _, closed, _ in runs:
        u = closed.commanded
        if np.all(u >= bounds[0] - 1e-9) and np.all(u <= bounds[1] + 1e-9):  # a controller that has the bounds
            on |= closed.bound_active(*bounds)
    intervals = active_intervals(t[:-1], on)
    if not intervals:
        return

    def draw(zoom):
        for _, style, closed, _ in runs:
            zoom.plot(t[:-1], closed.commanded, **STYLE[style])
        bound_lines(zoom, bounds, labels=False)

    a = intervals[0][0]
    b = max(end for start, end in intervals if start < a + 2.0)
    zoom = inset(ax, (max(0.0, a - 0.3), min(t[-1], b + 0.6)), draw, where=(0.62, 0.17, 0.35, 0.42), ylabel="τ [N m]")
    zoom.set_title(f"on a bound from t = {a:.2f} s", fontsize=FONT - 1)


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


