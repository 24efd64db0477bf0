"""The weight study's figure and caption (``app.weight_study``): the grid that chose the tracking weights of
Sets 2 and 3, the trackers with Set 1's weights and with the set's, the horizon that Set 1's weights need,
and the slowest closed-loop mode against the error."""

import math

import numpy as np

from flexlink.present.style import FONT, PALETTE, STYLE, figure, legend

SET_STYLE = {2: dict(color=PALETTE["blue"], marker="o"), 3: dict(color=PALETTE["vermillion"], marker="s")}
TRACKER_STYLE = {"TV-LQR (Task 3)": "o", "LTV MPC": "s", "NMPC RTI": "^"}


def rows(study, part, s=None):
    """The table rows of ``part`` (and of set ``s``) as dicts."""
    return [dict(zip(study.columns, r)) for r in study.rows if r[1] == part and (s is None or r[0] == s)]


def _grid_labels(study):
    return [f"{q[1]:.0e}/{q[1] / q[2]:g}/{R:g}".replace("e+0", "e") for q, R in zip(study.arrays["grid_Q"],
                                                                                 study.arrays["grid_R"])]


def weight_study_figure(study, settle_tol):
    """Four panels: the grid, the trackers, the longer horizons, the slowest mode against the error."""
    a = study.arrays
    fig, axes = figure(2, "Sets 2 and 3: the tracking weights", height=3.2, cols=2, sharex=False, titled=True)
    k = np.arange(len(a["grid_R"]))
    for s in a["sets"]:
        style = SET_STYLE.get(int(s), SET_STYLE[2])
        axes[0].semilogy(k, a[f"set{s}_grid_last"], linestyle="none", label=f"Set {s}", **style)
        best = int(np.argmin(a[f"set{s}_grid_last"]))
        axes[0].annotate("chosen", (best, a[f"set{s}_grid_last"][best]), xytext=(0, -14), textcoords="offset points",
                         ha="center", fontsize=FONT - 2, color=style["color"])
        axes[3].semilogx(a[f"set{s}_grid_last"], a[f"set{s}_grid_rate"], linestyle="none", label=f"Set {s}: the grid",
                         **style)
        axes[3].axhline(float(a[f"set{s}_open_rate"]), color=style["color"], linestyle="--", linewidth=1.0,
                        label=f"Set {s}: the swing at x_eq2 without control")
        _trackers(axes[1], study, int(s), style["color"])
        _horizons(axes[2], study, int(s), style["color"])
    axes[0].set_xticks(k, _grid_labels(study), rotation=70, fontsize=FONT - 3)
    axes[0].set_xlabel("candidate: weight of θ₂ / its ratio to dθ₁'s / R")
    axes[0].set_ylabel("TV-LQR: max |e| over the last 5 s\n[rad, rad/s]")
    axes[0].set_title("the grid: Q = diag(1, q, q / ρ, 1), R", fontsize=FONT)
    axes[1].set_ylabel("max |e| over the last 5 s\n[rad, rad/s]")
    axes[1].set_title("T = 30.5 s: Set 1's weights (hollow), the set's (filled)", fontsize=FONT)
    axes[2].set_xlabel("horizon T [s]")
    axes[2].set_ylabel("max |e| over the last 5 s\n[rad, rad/s]")
    axes[2].set_title("Set 1's weights on longer horizons", fontsize=FONT)
    axes[3].set_xlabel("TV-LQR: max |e| over the last 5 s [rad, rad/s]")
    axes[3].set_ylabel("slowest closed-loop mode\nat x_eq2 [1/s]")
    axes[3].set_title("the slowest mode's decay rate does not decide the error", fontsize=FONT)
    for ax in axes[:3]:
        ax.axhline(settle_tol, label=f"settled below {settle_tol:g}", **STYLE["bound"])
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        legend(ax, fontsize=FONT - 3)
    fig.subplots_adjust(hspace=0.75)
    return fig


def _trackers(ax, study, s, color):
    names = list(TRACKER_STYLE)
    for r in rows(study, "trackers", s):
        x = names.index(r["controller"]) + (0.12 if s == 3 else -0.12)
        own = r["weights"].startswith("the set's")
        ax.semilogy([x], [r["last 5 s"]], linestyle="none", marker=TRACKER_STYLE[r["controller"]], color=color,
                    markerfacecolor=color if own else "white", markersize=7,
                    label=f"Set {s}" if own and r["controller"] == names[0] else None)
    ax.set_xticks(range(len(names)), names)
    ax.set_xlim(-0.5, len(names) - 0.5)


def _horizons(ax, study, s, color):
    for name, line in (("TV-LQR (Task 3)", "-"), ("LTV MPC", "--")):
        own = [r for r in rows(study, "trackers", s) if r["controller"] == name and r["weights"].startswith("Set 1")]
        longer = [r for r in rows(study, "horizon", s) if r["controller"] == name]
        T = [own[0]["T [s]"]] + [r["T [s]"] for r in longer]
        e = [own[0]["last 5 s"]] + [r["last 5 s"] for r in longer]
        ax.semilogy(T, e, line, marker=TRACKER_STYLE[name], color=color, label=f"Set {s}, {name}")


def _fmt(v):
    return f"{v:.1e}"


def caption(study, cfg):
    """``[(figure name, what, look for)]`` of the weight study, its numbers from the study's table."""
    a = study.arrays
    parts = []
    for s in a["sets"]:
        s = int(s)
        tr = {(r["controller"], r["weights"].startswith("Set 1")): r for r in rows(study, "trackers", s)}
        ratios = ", ".join(f"{name} {_fmt(tr[(name, True)]['last 5 s'])} → {_fmt(tr[(name, False)]['last 5 s'])} "
                           f"({tr[(name, True)]['last 5 s'] / tr[(name, False)]['last 5 s']:.0f}x)"
                           for name in TRACKER_STYLE if (name, True) in tr)
        settles = _settling(study, s)
        grid = rows(study, "grid", s)
        chosen = min(grid, key=lambda r: r["last 5 s"]) if grid else None
        asks = (f"; the chosen weights' unbounded TV-LQR asks up to {chosen['peak |du| [N m]']:.3g} N m at the start, "
                "which the MPCs clip to their bounds" if chosen else "")
        parts.append(f"Set {s}: {ratios}{asks}; with Set 1's weights {settles}; the swing at x_eq2 decays at "
                     f"{float(a[f'set{s}_open_rate']):.3g} 1/s without control and at most "
                     f"{float(np.max(a[f'set{s}_grid_rate'])):.3g} 1/s in the closed loops of the grid")
    best = next(r for r in rows(study, "trackers") if r["weights"].startswith("the set's"))
    look = ("the grid's least error is the set's default (" + best["weights"].split(": ", 1)[1] + "); " +
            "; ".join(parts) + ". The torque cannot speed up link 2's swing at x_eq2 (M12 = M22 there), so the "
            "weights on θ₂ and dθ₁ act before the arm gets there: they leave less of the perturbation in that mode")
    return [("weights", "Sets 2 and 3: Task 3's TV-LQR over the grid of weights (top left), the trackers with Set 1's "
             "weights and with the set's (top right), Set 1's weights on longer horizons (bottom left), and the "
             "slowest closed-loop mode at x_eq2 against the error (bottom right)", look)]


def _settling(study, s):
    """Words: the horizon from which Set 1's weights settle, per tracker."""
    out = []
    for name in ("TV-LQR (Task 3)", "LTV MPC"):
        settled = [r["T [s]"] for r in rows(study, "horizon", s)
                   if r["controller"] == name and r["status"] == "settled"]
        longest = max((r["T [s]"] for r in rows(study, "horizon", s)), default=math.nan)
        out.append(f"the {name} settles from T = {min(settled):g} s" if settled else
                   f"the {name} does not settle by T = {longest:g} s")
    return " and ".join(out)
