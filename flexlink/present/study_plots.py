"""The figures of the studies (``app.studies``): the horizon, the Hessians, the MPC's horizon, the
parameter sets, the region of attraction."""

import numpy as np

from flexlink.present.style import FONT, PALETTE, STYLE, figure, legend

TERMINAL_STYLE = {"cost-to-go": dict(color=PALETTE["blue"], marker="o"), "Q": dict(color=PALETTE["vermillion"],
                  marker="s"), "dare": dict(color=PALETTE["green"], marker="^")}


def horizon_study(study, report_T, u_max):
    """Task 2's optimum against the horizon: cost, cost per second, iterations, peaks."""
    a = study.arrays
    fig, axes = figure(2, study.title, height=2.6, cols=2, sharex=True)
    panels = ((a["J"], "J [-]", True), (a["J_per_s"], "J / T [1/s]", True), (a["peak_u"], "peak |u| [N m]", False),
              (a["peak_dth1"], "peak |dθ₁/dt| [rad/s]", False))
    for ax, (values, label, log) in zip(axes, panels):
        (ax.semilogy if log else ax.plot)(a["T"], values, "o-", color=STYLE["optimal"]["color"])
        ax.axvline(report_T, label=f"the report's T = {report_T:g} s", **STYLE["reference"])
        ax.set_ylabel(label)
    axes[2].axhline(u_max, label=f"Task 4's u_max = {u_max:g} N m", **STYLE["bound"])
    legend(axes[0])
    legend(axes[2])
    for ax in axes[2:]:
        ax.set_xlabel("T [s]")
    return fig


def hessian_study(study, tol):
    """``||du||`` and ``J - J*`` against the iteration for Gauss-Newton, the exact Hessian and IPOPT, and
    IPOPT's dynamics defect (its iterates are not feasible trajectories) on an axis of its own."""
    from matplotlib.ticker import MaxNLocator

    a = study.arrays
    fig, axes = figure(1, study.title, height=3.4, width=12.0, cols=3, sharex=False)
    styles = {"gauss-newton": dict(color=PALETTE["orange"], marker="o", label="Newton, Gauss-Newton"),
              "exact": dict(color=PALETTE["blue"], marker="s", label="Newton, exact Hessian")}
    for h, style in styles.items():
        norms = a[f"{h}_norm"]
        axes[0].semilogy(range(len(norms)), norms, "-", **style)
        gap = a[f"{h}_gap"]
        k = np.flatnonzero(gap > 0)
        axes[1].semilogy(k, gap[k], "-", **style)
    axes[0].axhline(tol, label=f"tol = {tol:g}", **STYLE["bound"])
    ip = a["ipopt_gap"]
    k = np.flatnonzero(ip > 0)
    ipopt = dict(color=PALETTE["green"], marker="^")
    axes[1].semilogy(k, ip[k], "-", label="IPOPT |J - J*| (infeasible iterates)", **ipopt)
    defect = a["ipopt_infeasibility"]
    axes[2].semilogy(range(len(defect)), np.maximum(defect, 1e-17), "-", label="IPOPT", **ipopt)
    axes[0].set_ylabel("‖Δu‖₂ [N m]")
    axes[1].set_ylabel("|J − J*| [-]")
    axes[2].set_ylabel("largest dynamics defect [rad, rad/s]")
    axes[2].set_title("Newton's iterates are rollouts: no defect", fontsize=FONT - 1)
    for ax in axes:
        ax.set_xlabel("iteration")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, which="both", alpha=0.3)
        legend(ax, fontsize=FONT - 2)
    return fig


def mpc_horizon_study(study, settle_tol):
    """The MPC's largest error, last-window error and step time against its horizon, per terminal weight."""
    a = study.arrays
    fig, axes = figure(3, study.title, height=2.2)
    for term, style in TERMINAL_STYLE.items():
        diverged = ~np.isfinite(a[f"{term}_last_window_error"])
        keep = lambda v: np.where(diverged, np.nan, v)  # noqa: E731
        axes[0].semilogx(a["H"], keep(a[f"{term}_max_error"]), label=f"terminal {term}", **style)
        axes[1].loglog(a["H"], keep(a[f"{term}_last_window_error"]), **style)
        axes[2].loglog(a["H"], keep(a[f"{term}_median_step_us"]), **style)
        for H in a["H"][diverged]:
            axes[0].annotate(f"{term}: diverged", (H, 0.5), xycoords=("data", "axes fraction"), color=style["color"],
                             ha="center", fontsize=FONT - 1)
    axes[1].axhline(settle_tol, label=f"settled below {settle_tol:g}", **STYLE["bound"])
    axes[0].set_ylabel("max |e|")
    axes[1].set_ylabel("max |e|, last 5 s")
    axes[2].set_ylabel("median step [µs]")
    axes[-1].set_xlabel("horizon H [steps] (25 = 0.125 s)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    legend(axes[0])
    legend(axes[1])
    return fig


def parameter_set_study(study, settle_tol):
    """The last-window error of the TV-LQR and the MPC on each parameter set, and the MPC's bound activity."""
    a = study.arrays
    fig, axes = figure(1, study.title, height=3.2, cols=2, sharex=False)
    x = np.arange(len(a["set"]))
    axes[0].bar(x - 0.2, a["tvlqr_last"], 0.4, label="TV-LQR (Task 3)", color=STYLE["tvlqr"]["color"])
    axes[0].bar(x + 0.2, a["mpc_last"], 0.4, label="MPC (Task 4)", color=STYLE["mpc"]["color"])
    axes[0].set_yscale("log")
    axes[0].axhline(settle_tol, label=f"settled below {settle_tol:g}", **STYLE["bound"])
    axes[0].set_ylabel("max |e| over the last 5 s")
    axes[1].bar(x, a["mpc_active_s"], 0.5, color=STYLE["bound"]["color"])
    axes[1].set_ylabel("time with a bound active [s]")
    for ax in axes:
        ax.set_xticks(x, [f"Set {s}" for s in a["set"]])
    legend(axes[0])
    return fig


ATTRACTION_STYLE = {"tvlqr": ("tvlqr", "o"), "ltv": ("mpc", "s"), "rti": ("nmpc", "^"), "sqp": ("sqp", "v")}


def attraction_study(study, settle_tol):
    """Along the report's delta: each controller's largest error over the last 5 s against the scale, with the
    thresholds of settled and lost; along the random directions: the fraction that settled against the radius."""
    a = study.arrays
    fig, axes = figure(1, study.title.split(":")[0], height=3.4, cols=2, sharex=False)
    scales, n = a["scales"], len(a["scales"])
    for (key, (style, marker)), label in zip(ATTRACTION_STYLE.items(), a["labels"]):
        last = a[f"{key}_last_window_error"][:n]
        axes[0].semilogy(scales, np.where(np.isfinite(last), last, np.nan), marker=marker, label=label,
                         **STYLE[style])
        if f"{key}_success" in a:
            axes[1].plot(a["radii"], 100 * a[f"{key}_success"], marker=marker, label=label, **STYLE[style])
    axes[0].axhline(settle_tol, label=f"settled below {settle_tol:g}", **STYLE["bound"])
    axes[0].plot(scales, 0.5 * scales * a["delta_max"], label="lost above half |δ₀|∞", **STYLE["reference"])
    axes[0].set_xlabel("δ = s × the report's Task 4 δ: s [-]")
    axes[0].set_ylabel("max |e| over the last 5 s")
    axes[1].set_xlabel(f"radius r: |δ|₂ = r × {float(a['delta_norm']):.3g} [-]")
    axes[1].set_ylabel(f"settled [%] of {int(a['directions'])} directions")
    axes[1].set_ylim(-5, 105)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        legend(ax, fontsize=FONT - 2)
    return fig
