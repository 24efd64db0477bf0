"""REPORT.md's Tasks 3 and 5: the TV-LQR's method, its figures with captions read from the closed loop, the
animation, and their discussions (Task 4 is ``report_mpc``)."""

import math
import pathlib

import numpy as np

import dynamics
from flexlink.present.report_figures import diag, figure_md, link
from flexlink.present.report_figures import math as math_md


def settling(m):
    return "not settled" if math.isnan(m.settling_time) else f"{m.settling_time:.2f} s"


def tracking_numbers(run):
    """One sentence of a closed loop's metrics (with the MPC's bound activity for Task 4)."""
    m = run.metrics
    if m.status == "diverged":
        return m.line()
    text = (f"status {m.status}; largest error {m.max_error:.3g}, final error {m.final_error:.1e}, largest error over "
            f"the last {m.window_s:g} s {m.last_window_error:.1e}, settling time (2 %) {settling(m)}")
    if run.mpc is not None:
        active = np.count_nonzero(run.closed.bound_active(*run.bounds))
        text += (f"; a bound is active on {active} steps ({active * run.nominal.dt:.2f} s), {run.mpc.steps_qp} steps "
                 f"needed the QP solver, bound violation {m.bound_violation:.3g} N m")
    return text


def chatter(run, after=1.0):
    """The largest change of the applied torque in one step after ``after`` seconds [N m]."""
    t = run.nominal.t[:-1]
    u = run.closed.u[t >= after]
    return float(np.nanmax(np.abs(np.diff(u)))) if len(u) > 1 else 0.0


def _late(run, rows):
    """The largest error of the states ``rows`` over the last window."""
    t, e = run.nominal.t, np.abs(run.closed.x - run.nominal.x)
    return float(e[t >= t[-1] - run.metrics.window_s][:, list(rows)].max())


def task3_figures(run):
    """``[(number, name, what, look)]`` of Task 3."""
    m = run.metrics
    du = run.closed.u - run.nominal.u
    k = int(np.nanargmax(np.abs(du)))
    e = np.abs(run.closed.x - run.nominal.x).max(axis=1)
    at10 = float(e[np.argmin(np.abs(run.nominal.t - 10.0))])
    return [
        ("4.1", "tracking_positions_torque", "the closed loop (colour) against the optimum (black, dashed): positions "
         "and torque", f"the initial error removed within the settling time (2 %) of {settling(m)}; the corrective "
         f"torque at the start: u − u_opt reaches {du[k]:.3g} N m at t = {run.nominal.t[k]:.2f} s"),
        ("4.2", "tracking_velocities", "the velocities of the closed loop against the optimum",
         f"smooth transients: after the first second the torque changes by at most {chatter(run):.2g} N m in a step "
         "(no chatter)"),
        ("4.3", "position_errors", "the position errors, linear and on a log scale",
         f"the exponential decay of the error: the largest |Δx| is {e[0]:.3g} at t = 0, {at10:.1e} at t = 10 s and "
         f"at most {_late(run, (0, 1)):.1e} rad over the last {m.window_s:g} s"),
        ("4.4", "velocity_errors", "the velocity errors",
         f"they converge to zero too: at most {_late(run, (2, 3)):.1e} rad/s over the last {m.window_s:g} s"),
        ("4.5", "torque_error", "the torque correction u - u_opt",
         f"it vanishes as the arm realigns with the optimum: its peak is {abs(du[k]):.3g} N m, its largest value over "
         f"the last {m.window_s:g} s {_late_du(run):.1e} N m")]


def _late_du(run):
    t = run.nominal.t[:-1]
    return float(np.abs(run.closed.u - run.nominal.u)[t >= t[-1] - run.metrics.window_s].max())


def task3_method(cfg, run):
    Q, R, QT = cfg.tracking.matrices()
    delta = ", ".join(f"{d:.3g}" for d in run.delta)
    return ["### Method\n",
            "With $e_t = x_t - x^{opt}_t$ and $\\delta u_t = u_t - u^{opt}_t$, the error dynamics along Task 2's "
            "optimum are, to first order, $e_{t+1} = A_t e_t + B_t \\delta u_t$ (the Jacobians of Task 0 along the "
            f"nominal). The TV-LQR minimizes $\\tfrac12 \\sum_t (e_t^\\top Q e_t + R\\,\\delta u_t^2) + "
            f"\\tfrac12 e_{{N-1}}^\\top Q_T e_{{N-1}}$ with Q = {diag(Q)}, R = {R[0, 0]:g}, Q_T = {diag(QT)} (the "
            "parameter set's default weights; Set 1's are Task 2's, as in the report), by the Riccati recursion "
            "backward from $P_{N-1} = Q_T$:\n",
            math_md(r"K_t = -\left(R + B_t^\top P_{t+1} B_t\right)^{-1} B_t^\top P_{t+1} A_t, \qquad "
                    r"P_t = Q + A_t^\top P_{t+1} A_t + \left(B_t^\top P_{t+1} A_t\right)^\top K_t"),
            "and the plant, always the non-linear model, runs in closed loop from the perturbed state:\n",
            math_md(r"u_t = u^{opt}_t + K_t (x_t - x^{opt}_t), \qquad x_{t+1} = f_d(x_t, u_t), \qquad "
                    r"x_0 = x^{opt}_0 + \delta"),
            f"with the report's δ = [{delta}] (rad, rad, rad/s, rad/s).\n"]


def task3_section(cfg, out_root, here, run):
    folder = cfg.folder(out_root, "task3", "Task3")
    m = run.metrics
    du = np.abs(run.closed.u - run.nominal.u)
    out = ["## Task 3: TV-LQR tracking (report, chapter 4)\n"] + task3_method(cfg, run)
    out.append(f"### Results\n\nFrom x_opt(0) + δ: {tracking_numbers(run)}.\n")
    out += [figure_md(here, folder, name, number, what, look) for number, name, what, look in task3_figures(run)]
    transition = cfg.task2.transition[0]
    out += ["### Discussion\n",
            f"The TV-LQR removes the report's perturbation (largest error {m.max_error:.3g}) well before the "
            f"transition starts at {transition:g} s: the error falls below 2 % of its largest value at "
            f"{settling(m)}, within the report's 'about 10 s', and ends at {m.final_error:.1e}. It needs a "
            f"correction of up to {np.nanmax(du):.3g} N m at the start, which is why Task 4 bounds the torque. "
            f"Over the last {m.window_s:g} s the error is {m.last_window_error:.1e}, far below the tolerance "
            f"{cfg.tracking.settle_tol:g}: the loop settles. The linear design holds on the non-linear plant here "
            "because the errors stay where the linearization is accurate; the region of attraction (Figure 7.9) "
            "shows where it stops holding.\n"]
    return out


TASK5_STILLS = [("6.1", "frame_start", "the arm at t = 0, perturbed"),
                ("6.2", "frame_transition", "the arm in the middle of the transition"),
                ("6.3", "frame_end", "the arm at the final equilibrium")]


def _tip_gap(run, time_s):
    """The distance [m] between the arm's tip and its optimal ghost's at the sample nearest ``time_s``."""
    t = run.nominal.t
    k = int(np.argmin(np.abs(t - time_s)))
    _, tip = dynamics.forward_kinematics(run.closed.x[k], run.nominal.params)
    _, ghost = dynamics.forward_kinematics(run.nominal.x[k], run.nominal.params)
    return float(np.linalg.norm(tip - ghost)), float(t[k])


def task5_section(cfg, here, rendered, source_run=None):
    gif = link(here, rendered.gif)
    source = 3 if cfg.animation.source == "task3" else 4
    duration = len(rendered.frames) * rendered.frame_ms / 1000
    out = ["## Task 5: the animation (report, chapter 6)\n", "### Method\n",
           f"`main_task5.py` replays Task {source}'s closed loop as a planar arm: the links as thick bars from the "
           "forward kinematics $p_1 = l_1 [\\sin\\theta_1, -\\cos\\theta_1]$, $p_2 = p_1 + l_2 [\\sin(\\theta_1 + "
           "\\theta_2), -\\cos(\\theta_1 + \\theta_2)]$, the joints as circles, the tip's trace, the time, and the "
           f"optimum as a dashed ghost. Every {rendered.skip}-th sample is a frame of {rendered.frame_ms} ms "
           f"({rendered.skip} × {cfg.dt * 1000:g} ms of motion), so that it plays in real time; it is written with "
           "Pillow as one GIF with one palette, and three stills with matplotlib.\n",
           f"![The closed loop of Task {source} as a planar arm]({gif})\n\n"
           f"The GIF: {len(rendered.frames)} frames of {rendered.frame_ms} ms, {duration:.2f} s of playback.\n"]
    folder = pathlib.Path(rendered.gif).parent
    times = {"frame_start": 0.0, "frame_transition": sum(cfg.task2.transition) / 2, "frame_end": float("inf")}
    for number, name, what in TASK5_STILLS:
        look = "the arm (colour) against its optimal ghost (dashed)"
        if source_run is not None:
            gap, at = _tip_gap(source_run, min(times[name], source_run.nominal.t[-1]))
            look += f": the tips are {gap:.3g} m apart at t = {at:.2f} s"
        out.append(figure_md(here, folder, name, number, what, look))
    gaps = ""
    if source_run is not None:
        (g0, _), (g1, t1) = _tip_gap(source_run, 0.0), _tip_gap(source_run, times["frame_transition"])
        gaps = (f": the tip starts {g0:.3g} m from its ghost's and is {g1:.2g} m from it in the middle of the "
                f"transition (t = {t1:.2f} s)")
    out += ["### Discussion\n",
            f"The animation shows what Task {source}'s numbers say{gaps}. At {rendered.frame_ms} ms a frame it plays "
            f"{duration:.2f} s for {cfg.task2.T:g} s of motion (GIF delays are whole centiseconds).\n"]
    return out
