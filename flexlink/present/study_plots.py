"""The figures of the studies (``app.studies``, ``app.regions``): the horizon, the Hessians, the MPC's
horizon, the parameter sets, the region of attraction and the basin maps."""

import numpy as np

from flexlink.present.style import BAND, FONT, PALETTE, STYLE, figure, legend

TERMINAL_STYLE = {"cost-to-go": dict(color=PALETTE["blue"], marker="o"), "Q": dict(color=PALETTE["vermillion"],
                  marker="s"), "dare": dict(color=PALETTE["green"], marker="^")}


def horizon_study(study, report_T, u_max):
    """Task 2's optimum against the horizon: cost, cost per second, iterations, peaks."""
    a = study.arrays
    fig, axes = figure(2, study.title, height=2.6, cols=2, sharex=True)
    panels = ((a["J"], "J [-]", False), (a["J_per_s"], "J / T [1/s]", True), (a["peak_u"], "peak |u| [N m]", False),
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
    """The MPC's largest error, last-window error and QP count against its horizon, per terminal weight
    (a diverged case is marked at its horizon, not drawn)."""
    a = study.arrays
    fig, axes = figure(3, study.title, height=2.2)
    horizons = a["H"]
    for k, (term, style) in enumerate(TERMINAL_STYLE.items()):
        diverged = ~np.isfinite(a[f"{term}_last_window_error"])
        keep = lambda v: np.where(diverged, np.nan, v)  # noqa: E731
        axes[0].semilogx(horizons, keep(a[f"{term}_max_error"]), label=f"terminal {term}", **style)
        axes[1].loglog(horizons, keep(a[f"{term}_last_window_error"]), **style)
        axes[2].semilogx(horizons, keep(a[f"{term}_qp_steps"]), **style)
        for H in horizons[diverged]:
            axes[0].annotate(f"{term}: diverged", (H, 0.85 - 0.14 * k), xycoords=("data", "axes fraction"),
                             color=style["color"], ha="left", fontsize=FONT - 1,
                             xytext=(4, 0), textcoords="offset points")
            for ax in axes:
                ax.axvline(H, color=style["color"], linewidth=0.8, alpha=0.4)
    axes[1].axhline(settle_tol, label=f"settled below {settle_tol:g}", **STYLE["bound"])
    axes[0].set_ylabel("max |e| [rad, rad/s]")
    axes[1].set_ylabel("max |e|, last 5 s\n[rad, rad/s]")
    axes[2].set_ylabel("steps that need\nthe QP [steps]")
    axes[2].set_yscale("symlog", linthresh=10)  # tens and thousands both readable, zero included
    axes[2].set_ylim(bottom=0)
    axes[-1].set_xlabel("horizon H [steps] (25 = 0.125 s)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xticks(horizons, [f"{h:g}" for h in horizons])
        ax.minorticks_off()
        ax.set_xticks([], minor=True)
    legend(axes[0])
    legend(axes[1])
    return fig


def parameter_set_study(study, settle_tol):
    """Per parameter set: the last-window error of the MPC against the TV-LQR with the same weights from the
    same perturbation (Task 4's), Task 3's TV-LQR beside them; and the time the MPC spends on a bound."""
    a = study.arrays
    fig, axes = figure(1, study.title, height=3.4, cols=2, sharex=False)
    x = np.arange(len(a["set"]))
    marks = (("tvlqr_mpc_weights_last", "TV-LQR, the MPC's weights and δ", STYLE["tvlqr"]["color"], "o", True),
             ("mpc_last", "MPC (Task 4)", STYLE["mpc"]["color"], "s", True),
             ("tvlqr_last", "TV-LQR of Task 3 (its weights and δ)", STYLE["tvlqr"]["color"], "D", False))
    for k, (key, label, color, marker, filled) in enumerate(marks):  # markers: a bar on a log axis has no base
        axes[0].semilogy(x + 0.2 * (k - 1), a[key], linestyle="none", marker=marker, markersize=8, color=color,
                         markerfacecolor=color if filled else "white", label=label)
        for xi, v in zip(x + 0.2 * (k - 1), a[key]):
            axes[0].plot([xi, xi], [settle_tol, v], color=color, linewidth=0.8, alpha=0.5)
    axes[0].set_xlim(-0.6, len(x) - 0.4)
    axes[0].axhline(settle_tol, label=f"settled below {settle_tol:g}", **STYLE["bound"])
    axes[0].set_ylabel("max |e| over the last 5 s [rad, rad/s]")
    axes[1].bar(x, a["mpc_active_s"], 0.5, color=STYLE["bound"]["color"])
    axes[1].set_ylabel("MPC: time with a bound active [s]")
    for ax in axes:
        ax.set_xticks(x, [f"Set {s}" for s in a["set"]])
    fig.subplots_adjust(bottom=0.27)  # room for the legend below the bars, where it covers none of them
    axes[0].legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=FONT - 2, framealpha=0.9)
    return fig


ATTRACTION_STYLE = {"tvlqr": ("tvlqr", "o"), "ltv": ("mpc", "s"), "rti": ("nmpc", "^"), "sqp": ("sqp", "v")}


def attraction_study(study, settle_tol, settle_window):
    """Along the report's delta: each controller's largest error over the last ``settle_window`` seconds
    against the scale, with the thresholds of settled and lost; along the random directions: the fraction that
    settled against the radius; below, the error and the torque of each loop from the example scale over the
    whole horizon, the last window shaded."""
    a = study.arrays
    fig, axes = figure(2, study.title.split(":")[0], height=3.0, cols=2, sharex=False, titled=True)
    scales, n = a["scales"], len(a["scales"])
    example = float(a["example_scale"])
    for (key, (style, marker)), label in zip(ATTRACTION_STYLE.items(), a["labels"]):
        last = a[f"{key}_last_window_error"][:n]
        axes[0].semilogy(scales, np.where(np.isfinite(last), last, np.nan), marker=marker, label=label,
                         **STYLE[style])
        if f"{key}_success" in a:
            axes[1].plot(a["radii"], 100 * a[f"{key}_success"], marker=marker, label=label, **STYLE[style])
        if f"example_{key}_error" in a:
            axes[2].semilogy(a["t"], np.maximum(a[f"example_{key}_error"], 1e-12), label=label, **STYLE[style])
            axes[3].plot(a["t"][:-1], a[f"example_{key}_u"], label=label, **STYLE[style])
    axes[0].axhline(settle_tol, label=f"settled below {settle_tol:g}", **STYLE["bound"])
    axes[0].plot(scales, 0.5 * scales * a["delta_max"], label="lost above half |δ₀|∞", **STYLE["reference"])
    axes[0].axvline(example, color=PALETTE["black"], linewidth=0.8, alpha=0.4)
    axes[0].set_xlabel("δ = s × the report's Task 4 δ: s [-]")
    axes[0].set_ylabel(f"max |e| over the last {settle_window:g} s\n[rad, rad/s]")
    axes[1].set_xlabel(f"radius r: |δ|₂ = r × {float(a['delta_norm']):.3g} [-]")
    axes[1].set_ylabel(f"settled [%] of {int(a['directions'])} directions")
    axes[1].set_ylim(-5, 105)
    axes[2].axhline(settle_tol, **STYLE["bound"])
    axes[2].set_ylabel("max |e(t)| [rad, rad/s]")
    axes[2].set_title(f"from {example:g} × the report's δ: the error", fontsize=FONT)
    for bound in a["bounds"]:
        axes[3].axhline(bound, **STYLE["bound"])
    axes[3].set_ylabel("applied torque u [N m]")
    axes[3].set_title(f"the torque; dotted: the MPCs' bounds [{a['bounds'][0]:g}, {a['bounds'][1]:g}] N m",
                      fontsize=FONT)
    low = min(a[f"example_{key}_error"].min() for key in ATTRACTION_STYLE if f"example_{key}_error" in a)
    axes[2].set_ylim(bottom=max(0.3 * low, 1e-12))
    t_end = float(a["t"][-1])
    for ax in axes[2:]:
        ax.axvspan(t_end - settle_window, t_end, label=f"the last {settle_window:g} s", **BAND)
        ax.set_xlabel("t [s]")
        ax.set_xlim(0, t_end)
    for ax in axes:
        ax.grid(True, which="major", alpha=0.3)
        legend(ax, fontsize=FONT - 2)
    return fig


BASIN_STYLE = {"tvlqr": "tvlqr", "ltv": "mpc", "rti": "nmpc"}  # each controller's contour
STATUS_COLORS = {"settled": "#A6DBA0", "not_settled": PALETTE["yellow"], "lost": "#BDBDBD",  # pale: the contours show
                 "diverged": PALETTE["black"]}


def basin_study(study):
    """One panel per controller over the plane ``(a, b)``: each cell coloured by its status, the contour of
    every controller's basin (the settled cells) over it, and the report's delta and 4 delta where they lie on
    the plane; the legend gives each controller's share of the plane that settles."""
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    a = study.arrays
    keys = [k for k in BASIN_STYLE if f"{k}_status" in a]
    statuses = [str(s) for s in a["statuses"]]
    names = [str(v) for v in a["plane"]]
    n = len(a["a"])
    title = f"Basin of attraction on the plane of {names[0]} and {names[1]}: {n} × {n} closed loops a controller"
    fig, axes = figure(1, title, height=4.2, width=12.0, cols=len(keys), titled=True)
    fig.subplots_adjust(bottom=0.24, left=0.06, right=0.99, top=0.88, wspace=0.12)
    cmap = ListedColormap([STATUS_COLORS[s] for s in statuses])
    x, y = a["a"], a["b"]
    shares = {k: float(np.mean(a[f"{k}_status"] == "settled")) for k in keys}
    for ax, key, label in zip(axes, keys, a["labels"]):
        index = np.zeros(a[f"{key}_status"].shape, dtype=int)
        for i, s in enumerate(statuses):
            index[a[f"{key}_status"] == s] = i
        ax.pcolormesh(x, y, index, cmap=cmap, vmin=-0.5, vmax=len(statuses) - 0.5, shading="nearest")
        for other in keys:
            settled = (a[f"{other}_status"] == "settled").astype(float)
            if 0 < settled.sum() < settled.size and len(x) > 1:
                ax.contour(x, y, settled, levels=[0.5], colors=STYLE[BASIN_STYLE[other]]["color"],
                           linewidths=2.2 if other == key else 1.2, linestyles="-" if other == key else "--")
        if np.all(np.isfinite(a["delta_ab"])):
            for scale, marker in ((1.0, "o"), (4.0, "s")):
                ax.plot(*(scale * a["delta_ab"]), marker=marker, color="white", markeredgecolor="black",
                        markersize=7, linestyle="none")
        ax.set_title(f"{label}: {100 * shares[key]:.1f} % settles", fontsize=FONT)
        ax.set_xlabel(f"a: along d1 ({names[0]}) [× |δ|₂]")
        ax.set_aspect("equal")
    axes[0].set_ylabel(f"b: along d2 ({names[1]}) [× |δ|₂]")
    handles = [Patch(color=STATUS_COLORS[s], label=s.replace("_", " ")) for s in statuses]
    handles += [Line2D([], [], color=STYLE[BASIN_STYLE[k]]["color"], linewidth=1.8,
                       label=f"{label} basin ({100 * shares[k]:.1f} % of the plane)")
                for k, label in zip(keys, a["labels"])]
    if np.all(np.isfinite(a["delta_ab"])):
        handles += [Line2D([], [], marker=m, color="white", markeredgecolor="black", linestyle="none", label=t)
                    for m, t in (("o", "the report's Task 4 δ"), ("s", "4 δ"))]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=FONT - 1, framealpha=0.9)
    return fig
