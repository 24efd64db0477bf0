"""REPORT.md: the whole run as one document, written by ``run_all.py``.

One section per task in the report's order; every figure embedded with a
caption that gives the report's figure number, what to look for, and the
numbers it shows; the summary table, the studies, the configuration and the
versions of the software. Plain Markdown with relative links, so that it
renders on a repository's web page.
"""

import json
import math
import os
import pathlib
import platform
import sys
import tempfile

import numpy as np

from dynamics import PARAM_NAMES
from equilibrium import equilibria
from flexlink.app import config as config_mod
from flexlink.app.trials import NOISE_FACTOR
from flexlink.base.errors import InputError
from flexlink.base.files import reason, write_text
from flexlink.present import study_captions
from flexlink.present.console import config_line

TASK1_FIGURES = [  # (report figure for T = 10 s, for T = 30.5 s, file, what it shows, what to look for)
    ("2.1", "2.2", "optimal_positions_torque", "optimal positions and torque against the step reference",
     "the optimum anticipates the jump and reaches x_eq2 without the reference's discontinuity"),
    ("2.3", "2.4", "optimal_velocities", "optimal velocities against the reference's (zero) velocities",
     "the velocity peaks: lower with the 30.5 s horizon and R = 1 than with the 10 s one and R = 0.1"),
    ("2.5", "2.6", "evolution_positions_torque", "positions and torque over the Newton iterations",
     "iteration 1 already has the shape of the final optimum (bold)"),
    ("2.7", "2.8", "evolution_velocities", "velocities over the Newton iterations",
     "the acceleration and deceleration phases that the iterations add"),
    ("2.9", "2.10", "cost", "the cost J and J - J* against the iteration (log scales)",
     "the straight line of J - J*: linear convergence of the Gauss-Newton method"),
    ("2.11", "2.12", "descent_norm", "the norm of the descent direction against the iteration",
     "it falls below the tolerance: a stationary point, not only a flat cost"),
    ("2.13", "2.14", "armijo_iter0", "the line search at iteration 0", None),
    ("2.15", "2.16", "armijo_iter1", "the line search at iteration 1",
     "the tangent touches the curve at gamma = 0: the slope dJ is exact"),
    ("2.17", "2.18", "armijo_iter5", "the line search at iteration 5", None),
]
TASK2_FIGURES = [
    ("3.1", "optimal_positions_torque", "optimal positions and torque against the trapezoidal reference",
     "a smoother transition and torque than with the step (Figure 2.2)"),
    ("3.2", "optimal_velocities", "optimal velocities against the trapezoidal velocity profile",
     "the velocity follows the trapezoid (acceleration, constant speed, deceleration)"),
    ("3.3", "evolution_positions_torque", "positions and torque over the iterations",
     "the large correction of the first iteration"),
    ("3.4", "evolution_velocities", "velocities over the iterations",
     "the velocity profile refined iteration by iteration"),
    ("3.5", "cost", "the cost and J - J* against the iteration", "linear convergence to J*"),
    ("3.6", "descent_norm", "the norm of the descent direction", "it falls below the tolerance"),
    ("3.7", "armijo_iter0", "the line search at iteration 0", None),
    ("3.8", "armijo_iter1", "the line search at iteration 1", None),
    ("3.9", "armijo_iter2", "the line search at iteration 2", None),
]
TASK3_FIGURES = [
    ("4.1", "tracking_positions_torque", "the closed loop (colour) against the optimum (black, dashed): positions "
     "and torque", "the initial error removed within the settling time, the corrective torque at the start"),
    ("4.2", "tracking_velocities", "the velocities of the closed loop against the optimum",
     "smooth transients, no chatter"),
    ("4.3", "position_errors", "the position errors, linear and on a log scale", "the exponential decay of the error"),
    ("4.4", "velocity_errors", "the velocity errors", "they converge to zero too"),
    ("4.5", "torque_error", "the torque correction u - u_opt", "it vanishes as the arm realigns with the optimum"),
]
TASK4_FIGURES = [
    ("5.1", "tracking_positions_torque", "the MPC's closed loop against the optimum; the torque against the bounds",
     "the torque stays within the bounds; shaded: where a bound is active, which the inset shows on the start"),
    ("5.2", "tracking_velocities", "the MPC's velocities against the optimum", "no high-frequency chatter"),
    ("5.3", "position_errors", "the MPC's position errors, linear and on a log scale",
     "the exponential decay once no bound is active (the last figure of this section puts the unconstrained "
     "TV-LQR's error beside it)"),
    ("-", "velocity_errors", "the MPC's velocity errors", "they converge too"),
    ("5.4", "torque_correction", "the MPC's correction du against the feasible band",
     "du stays inside the band; the inset shows the start, where it sits on the lower bound"),
    ("-", "mpc_vs_tvlqr", "the MPC against the TV-LQR with the same weights from the same state",
     "the same response wherever no bound is active; the TV-LQR alone leaves the bounds"),
]
TASK5_STILLS = [("6.1", "frame_start", "the arm at t = 0, perturbed"),
                ("6.2", "frame_transition", "the arm in the middle of the transition"),
                ("6.3", "frame_end", "the arm at the final equilibrium")]


def _link(report_dir, path):
    return pathlib.Path(os.path.relpath(path, report_dir)).as_posix()


def _alt(text):
    """Image alt text without the brackets that would end it early."""
    return text.replace("[", "(").replace("]", ")")


def _armijo_look(run, k):
    """What the line search of iteration ``k`` shows, read from its trials."""
    r = run.result
    trials = r.armijo_trials[k]
    if k >= len(r.step_sizes):
        return "no step satisfies the Armijo test"
    gamma = r.step_sizes[k]
    if len(trials) == 1 and gamma == 1:
        return "the full step gamma = 1 is accepted at once (below the Armijo line)"
    return (f"the full step gamma = 1 is rejected (above the Armijo line, marked at the top edge when it is off "
            f"the axis); gamma = {gamma:.4g} is accepted after {len(trials)} trials")


def _peaks(run):
    """``peak |dth1/dt|, |dth2/dt|`` of a trajectory [rad/s] and the time of the first."""
    x, t = run.result.x, run.t
    k = int(np.argmax(np.abs(x[:, 2])))
    return float(np.abs(x[:, 2]).max()), float(np.abs(x[:, 3]).max()), float(t[k])


def _ringing(run, after):
    """The largest ``|dth2/dt|`` after ``after`` seconds, and when it falls for good below 1/10 of it."""
    v = np.abs(run.result.x[:, 3])
    late = run.t >= after
    peak = float(v[late].max())
    above = np.flatnonzero(late & (v > 0.1 * peak))
    return peak, float(run.t[above[-1]]) if len(above) else after


def _figure(report_dir, folder, name, number, what, look, numbers=""):
    label = f"Figure {number}" if number != "-" else "Extra figure"
    path = pathlib.Path(folder) / f"{name}.png"
    caption = f"**{label}**: {what}. Look for: {look}."
    if numbers:  # a sentence of its own
        caption += f" {numbers[0].upper()}{numbers[1:]}."
    return f"![{_alt(label + ': ' + what)}]({_link(report_dir, path)})\n\n{caption}\n"


def _trajectory_numbers(run):
    r = run.result
    return f"J* = {r.cost:.6f}, {r.iterations} iterations, final ||du|| = {r.descent_norm_history[-1]:.1e}"


def _trajectory_figure_numbers(run, name, transition=None):
    """The numbers of a Task 1 or 2 figure's caption; ``None`` for a line search that did not happen."""
    d = run.result
    if name in ("cost", "descent_norm"):
        return _trajectory_numbers(run)
    if name == "optimal_velocities":
        v1, v2, when = _peaks(run)
        return f"peak |dθ₁/dt| = {v1:.2f} rad/s (at t = {when:.2f} s), peak |dθ₂/dt| = {v2:.2f} rad/s"
    if name == "optimal_positions_torque" and transition is not None:
        peak, until = _ringing(run, transition[1])
        return (f"after the transition (t > {transition[1]:g} s) θ₂ still rings: |dθ₂/dt| up to {peak:.2f} rad/s, "
                f"below a tenth of that from t = {until:.1f} s; peak |u| = {np.abs(d.u).max():.2f} N m")
    if not name.startswith("armijo"):
        return ""
    k = int(name[len("armijo_iter"):])
    if k >= len(d.armijo_trials):
        return None
    step = f"accepted gamma = {d.step_sizes[k]:.4g}" if k < len(d.step_sizes) else "no step accepted"
    return (f"J = {d.cost_history[k]:.6g}, dJ = {d.dJ_history[k]:.3g}, {step} after {len(d.armijo_trials[k])} "
            f"trial(s)")


def _tracking_numbers(run):
    m = run.metrics
    if m.status == "diverged":
        return m.line()
    settling = "not settled" if math.isnan(m.settling_time) else f"{m.settling_time:.2f} s"
    text = (f"status {m.status}; largest error {m.max_error:.3f}, final error {m.final_error:.1e}, "
            f"largest error over the last window {m.last_window_error:.1e}, settling time (2 %) {settling}")
    if run.mpc is not None:
        active = np.count_nonzero(run.closed.bound_active(run.mpc.u_min, run.mpc.u_max))
        text += (f"; a bound is active on {active} steps ({active * run.nominal.dt:.2f} s), "
                 f"{run.mpc.steps_qp} steps needed the QP solver, bound violation {m.bound_violation:.3g} N m")
    return text


def _version(package):
    """The installed version of ``package``, without importing it (a run with a warm cache imports no SymPy)."""
    import importlib.metadata

    module = sys.modules.get(package)
    if module is not None and hasattr(module, "__version__"):
        return module.__version__
    return importlib.metadata.version(package)


def versions():
    """The versions that made the run."""
    return {"Python": platform.python_version(), "NumPy": np.__version__, "CasADi": _version("casadi"),
            "SymPy": _version("sympy"), "SciPy": _version("scipy"), "Matplotlib": _version("matplotlib"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores"}


MARKER = "# Flexible link: the results of `python run_all.py`"  # the first line of every report written here
DEFAULT_OUT = pathlib.Path("images")  # the figures' root of a default run: its report sits beside it


def report_path(cfg, out_root, report=None):
    """Where the report goes: ``report`` when given; else, for the default figures' root ``images``, beside it
    (the repository's ``REPORT.md``), and for any other root inside it, beside the figures it links (never
    in a folder the user did not name). Named ``REPORT.md`` for the default configuration, else
    ``REPORT-<hash>.md``."""
    if report is not None:
        return pathlib.Path(report)
    default = cfg.tag("all") == "" and cfg.tag("task5") == ""
    name = "REPORT.md" if default else f"REPORT-{config_mod.fingerprint(cfg.to_dict())[:8]}.md"
    out_root = pathlib.Path(out_root)
    return (out_root.parent if out_root == DEFAULT_OUT else out_root) / name


def check_report_path(path, flag):
    """Refuse, before anything is computed, a report ``path`` that cannot be written or that holds a file this
    code did not write (its first line is not ``MARKER``): ``InputError`` naming ``flag``."""
    path = pathlib.Path(path)
    try:
        if path.is_dir():
            raise InputError(f"{flag}: {path} is a folder, not a file")
        if path.exists():
            with open(path, encoding="utf-8", errors="replace") as fh:
                first = fh.readline().rstrip("\n")
            if first != MARKER:
                raise InputError(f"{flag}: {path} exists and was not written by run_all.py (its first line is not "
                                 f"{MARKER!r}); it is not overwritten: choose another path or remove it")
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".write-check."):
            pass
    except OSError as err:
        raise InputError(f"{flag}: cannot write {path} ({reason(err)})") from None
    return path


def _header(cfg, summary_table):
    return [MARKER + "\n",
            "Written by `run_all.py`; the same code and configuration write the same file (the run's times are "
            "in `results/timings.json`)"
            f". Configuration {cfg.fingerprint('all')[:8]}: {config_line(cfg, 'all').split(': ', 1)[1]}. The model, "
            "the problems and the methods are described in [docs/model.md](docs/model.md); each figure's caption "
            "gives the number of the corresponding figure of the course report.\n",
            "## Summary\n", "```\n" + summary_table + "\n```\n"]


UNITS = {"m1": "kg", "m2": "kg", "l1": "m", "l2": "m", "lc1": "m", "lc2": "m", "I1": "kg m²", "I2": "kg m²",
         "f1": "N m s/rad", "f2": "N m s/rad", "k": "N m/rad", "g": "m/s²"}
MEANING = {"m1": "mass of link 1", "m2": "mass of link 2", "l1": "length of link 1", "l2": "length of link 2",
           "lc1": "joint 1 to the centre of mass of link 1", "lc2": "joint 2 to the centre of mass of link 2",
           "I1": "inertia of link 1 about its centre of mass", "I2": "inertia of link 2 about its centre of mass",
           "f1": "viscous friction of joint 1", "f2": "viscous friction of joint 2",
           "k": "stiffness of the elastic joint", "g": "gravity"}


def _task0(cfg):
    """The model in brief, the parameters with units, the equilibria and the discretization."""
    p = cfg.params
    (x1, u1), (x2, u2) = equilibria(p)
    rows = "\n".join(f"| `{name}` | {MEANING[name]} | {getattr(p, name):g} | {UNITS[name]} |" for name in PARAM_NAMES)
    step = ("Forward Euler, `x[k+1] = x[k] + dt f(x[k], u[k])`" if cfg.method == "euler" else
            "fourth-order Runge-Kutta on `f`")
    deg = lambda x: ", ".join(f"{v:g}°" for v in np.degrees(x[:2]).round(4))  # noqa: E731
    return ["## Task 0: the model (report, chapter 1)\n",
            "A planar arm of two links; joint 1 is driven by the torque `u = τ` [N m], joint 2 is passive with "
            "a non-linear spring. The state is `x = [θ₁, θ₂, dθ₁/dt, dθ₂/dt]` (rad, rad, rad/s, rad/s): θ₁ from "
            "the downward vertical, θ₂ relative to link 1. The equations of motion are "
            "`M(q) q̈ + C(q, q̇) q̇ + F q̇ + G(q) = [u, 0]` with "
            "`M11 = I1 + I2 + lc1² m1 + m2 (l1² + 2 l1 lc2 cos θ₂ + lc2²)`, "
            "`M12 = M21 = I2 + lc2 m2 (l1 cos θ₂ + lc2)`, `M22 = I2 + lc2² m2`, `F = diag(f1, f2)` and the "
            "elastic torque `3 k sin θ₂ cos² θ₂` in `G2` (the gradient of the potential `-k cos³ θ₂`); "
            "[docs/model.md](docs/model.md) has them all. SymPy derives `f(x, u)`, the discrete step and its "
            "Jacobians once.\n",
            f"Parameter set {cfg.param_set}:\n",
            "| parameter | meaning | value | unit |\n|---|---|---|---|\n" + rows + "\n",
            f"Equilibria: `x_eq1 = [{deg(x1)}, 0, 0]` with `u_eq1 = {u1:g} N m` (Newton on the static equations "
            f"from θ₁ = 45°), and `x_eq2 = [{deg(x2)}, 0, 0]` with `u_eq2 = {u2:.6g} N m` (θ₁ = 90° given, θ₂ "
            f"from `G2 = 0`). Discretization: {step}, `dt = {cfg.dt:g} s`; a horizon `T` has "
            f"`N = round(T / dt)` samples (6100 for T = 30.5 s).\n"]


def _definitions(cfg):
    s = cfg.tracking
    return ["## Definitions\n",
            f"- **Error**: `e_t = x_t - x_opt_t`; its size is `max_i |e_t,i|` over the four states, in rad and rad/s "
            f"(an angle and a rate side by side: 0.1 means 0.1 rad or 0.1 rad/s, whichever is larger).\n"
            f"- **Largest error**: `max_t` of that size; **final error**: its value at the last sample.\n"
            f"- **Last {s.settle_window:g} s**: the samples of the last {s.settle_window:g} s of the horizon, "
            f"`t >= T - {s.settle_window:g} s`.\n"
            f"- **Settled**: the largest error over the last {s.settle_window:g} s is below "
            f"`settle_tol = {s.settle_tol:g}`; **not settled**: it came back, slowly; **diverged**: the state "
            f"became non-finite or the error passed `max(π, 10 |e_0|)`.\n"
            f"- **RMS error over the last {s.settle_window:g} s**: the root mean square of the Euclidean norm "
            f"`|e_t|_2` over those samples (so it can exceed the largest `max_i |e_t,i|`); the **estimator RMS** is "
            f"the same for the estimate's error `e_hat_t - e_t`.\n"
            f"- **Settling time (2 %)**: the time from which the error stays below 2 % of its largest value.\n"
            f"- **Bound violation**: by how much the commanded torque leaves `[u_min, u_max]` [N m].\n"
            f"- **Lost**: the largest error over the last {s.settle_window:g} s and the final error are at least "
            f"half the initial error: the loop never came back to the trajectory.\n"
            f"- **Success** of a trial: it settled (largest error over the last {s.settle_window:g} s below "
            f"{s.settle_tol:g}).\n"
            f"- **Noise-aware success** (with noise only, where no trial can settle below {s.settle_tol:g}): the "
            f"RMS error over the last {s.settle_window:g} s is at most {NOISE_FACTOR:g} times that of the same "
            f"controller started on the optimum (δ = 0) under the same noise and seeds.\n"]


def _compared(cfg, runs):
    """The report's stated numbers beside this run's, with why they differ (a table), or ``[]``."""
    if "task1" not in runs or "task2" not in runs or cfg.tag("all"):  # the report's numbers are Set 1's defaults
        return []
    main, compare = runs["task1"]
    _, (_, u2) = equilibria(cfg.params)
    rows = [("u_eq2", "14.715 N m", f"{u2:.6g} N m", ""),
            ("peak dθ₁/dt, Task 1, T = 10 s (Figure 2.3)", "about 2 rad/s", f"{_peaks(compare)[0]:.2f} rad/s", "*"),
            ("peak dθ₁/dt, Task 1, T = 30.5 s (Figure 2.4)", "about 1.30 rad/s", f"{_peaks(main)[0]:.2f} rad/s", "*"),
            ("peak dθ₁/dt, Task 2 (Figure 3.2)", "about 0.7 rad/s", f"{_peaks(runs['task2'])[0]:.2f} rad/s", "*")]
    if "task3" in runs:
        m = runs["task3"].metrics
        rows.append(("Task 3: the error removed (Figure 4.1)", "within about 10 s",
                     "settling (2 %) " + ("not settled" if math.isnan(m.settling_time) else
                                         f"{m.settling_time:.1f} s"), ""))
    if "task4" in runs:
        rows.append(("Task 4's torque bounds", "-1.5 and 15 N m", f"{runs['task4'].mpc.u_min:g} and "
                     f"{runs['task4'].mpc.u_max:g} N m", ""))
    table = "| quantity | the report | this run | |\n|---|---|---|---|\n" + "\n".join(
        f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows)
    return ["## The report's numbers beside this run's\n", table + "\n",
            "\\* The report's velocity peaks come from a model whose M11 has the term `2 l1 l2 cos θ₂` where the "
            "dynamics have `2 l1 lc2 cos θ₂` (a public implementation of this assignment writes it so): with "
            "that term the same optima peak at 2.11, 1.33 and 0.66 rad/s, the report's numbers "
            "(`python -m benchmarks.wrong_m11` computes both). This run uses the right mass matrix, checked "
            "against the link kinematics and the energy balance in the tests.\n"]


def _trajectory_figure(here, folder, run, name, number, what, look, transition=None):
    """The captioned figure ``name`` of a Task 1 or 2 run, as a list (empty for a line search that did not
    happen); ``look`` ``None``: the line search's own words."""
    numbers = _trajectory_figure_numbers(run, name, transition)
    if numbers is None:
        return []
    seen = look or _armijo_look(run, int(name[len("armijo_iter"):]))
    return [_figure(here, folder, name, number, f"{run.title}, {what}", seen, numbers)]


def _task1(cfg, out_root, here, runs):
    main, compare = runs
    out = ["## Task 1: a step reference (report, chapter 2)\n",
           f"Newton's method in closed-loop form from the constant trajectory at eq1, on two cases: "
           f"{compare.title} with Q = diag{compare.cost.Q.diagonal().tolist()}, R = {compare.cost.R[0, 0]:g} "
           f"({_trajectory_numbers(compare)}), and {main.title} with Q = diag{main.cost.Q.diagonal().tolist()}, "
           f"R = {main.cost.R[0, 0]:g} ({_trajectory_numbers(main)}).\n"]
    folders = (cfg.folder(out_root, "task1_compare", "Task1_10s"), cfg.folder(out_root, "task1", "Task1"))
    for n10, n30, name, what, look in TASK1_FIGURES:
        for number, run, folder in ((n10, compare, folders[0]), (n30, main, folders[1])):
            out += _trajectory_figure(here, folder, run, name, number, what, look)
    return out


def _task2(cfg, out_root, here, run, step=None):
    w = cfg.task2.transition
    out = ["## Task 2: a smooth trapezoidal reference (report, chapter 3)\n",
           f"The reference rests at eq1, moves to eq2 with a trapezoidal velocity on [{w[0]:g}, {w[1]:g}] s and "
           f"rests there; {_trajectory_numbers(run)}. This optimum is the nominal of Tasks 3 to 5.\n"]
    folder = cfg.folder(out_root, "task2", "Task2")
    if step is not None:
        v_step, v_smooth = _peaks(step), _peaks(run)
        out.append(_figure(here, folder, "task1_vs_task2", "-", "Task 1's optimum (step reference) against Task 2's "
                           "(trapezoidal reference), the same horizon and weights",
                           "the trapezoid lowers every peak and spreads the motion over its window",
                           f"peak |dθ₁/dt| {v_step[0]:.2f} rad/s against {v_smooth[0]:.2f} rad/s, peak |dθ₂/dt| "
                           f"{v_step[1]:.2f} against {v_smooth[1]:.2f} rad/s, peak |τ| "
                           f"{np.abs(step.result.u).max():.2f} against {np.abs(run.result.u).max():.2f} N m"))
    for number, name, what, look in TASK2_FIGURES:
        out += _trajectory_figure(here, folder, run, name, number, what, look, w)
    return out


def _tracking(cfg, out_root, here, task, run):
    figures, chapter, title = {"task3": (TASK3_FIGURES, 4, "TV-LQR tracking"),
                               "task4": (TASK4_FIGURES, 5, "MPC with torque bounds")}[task]
    delta = ", ".join(f"{d:.3g}" for d in run.delta)
    intro = f"From x_opt(0) + delta, delta = [{delta}]: {_tracking_numbers(run)}."
    if run.mpc is not None:
        m = run.comparison_metrics
        intro += (f" The MPC: {cfg.mpc.label} (`--mpc {cfg.mpc.kind}`). Horizon {run.mpc.horizon} steps, terminal "
                  f"weight {run.mpc.terminal}, bounds "
                  f"[{run.mpc.u_min:g}, {run.mpc.u_max:g}] N m. The TV-LQR with the same weights from the same "
                  f"state: largest error {m.max_error:.3f}, last 5 s {m.last_window_error:.1e}, and it would "
                  f"exceed the bounds by {m.bound_violation:.3g} N m.")
    folder = cfg.folder(out_root, task, f"Task{task[-1]}")
    return [f"## Task {task[-1]}: {title} (report, chapter {chapter})\n", intro + "\n"] + [
        _figure(here, folder, name, number, what, look) for number, name, what, look in figures]


def _task5(cfg, here, rendered):
    gif = _link(here, rendered.gif)
    out = ["## Task 5: the animation (report, chapter 6)\n",
           f"![The closed loop of Task {3 if cfg.animation.source == 'task3' else 4} as a planar arm]({gif})\n\n"
           f"The GIF: {len(rendered.frames)} frames of {rendered.frame_ms} ms (one sample in {rendered.skip}), "
           f"real-time playback.\n"]
    folder = pathlib.Path(rendered.gif).parent
    out += [_figure(here, folder, name, number, what, "the arm (colour) against its optimal ghost (dashed)")
            for number, name, what in TASK5_STILLS]
    return out


def _studies(cfg, here, study_results, study_out):
    out = [STUDIES, "`python main_studies.py` (run by `run_all.py` unless `--no-studies`); each study's "
           "table (its times are in `results/timings.json` and the console, not here: they change from run to "
           "run), and its figures.\n"]
    folder = cfg.folder(study_out, "all", "Studies")
    number = 0
    for study in study_results:
        out += [f"### {study.title}\n", study.markdown() + "\n"]
        if study.name == "attraction":
            out.append("A loop is `lost` when its largest error over the last 5 s and its final error are at least "
                       "half its initial error (Definitions); the cells of the random directions count "
                       "settled/not settled/lost/diverged.\n")
        if study.name.startswith("basin"):
            fine = folder / "basin.png"  # the default 41 x 41 map, when main_studies.py --only basin drew it
            link = f" ([the fine map]({_link(here, fine)}))" if study.name != "basin" and fine.exists() else ""
            out.append("Each cell is one closed loop, its status as in Definitions; `run_all.py` draws a coarse map, "
                       f"`python main_studies.py --only basin` the fine one of 41 × 41{link} (docs/scaling.md: on a "
                       "cluster with `--executor dask`).\n")
        for name, what, look in study_captions.captions(study, cfg):
            number += 1
            out.append(_figure(here, folder, name, f"7.{number}", what, look))
    return out


STUDIES = "## Studies\n"


def _kept_studies(path):
    """The Studies section of the report already at ``path`` (up to the next section), or ``[]``."""
    try:
        text = path.read_text()
    except OSError:
        return []
    if STUDIES not in text:
        return []
    section = text.split(STUDIES, 1)[1]
    end = section.find("\n## ")
    return [STUDIES + (section if end < 0 else section[: end + 1]).rstrip("\n") + "\n"]


def write(cfg, out_root, runs, summary_table, study_results=(), study_out=None, keep_studies=False, path=None):
    """Write the report; ``runs`` maps ``task1``, ``task2``, ``task3``, ``task4``, ``task5`` to what
    ``run_all`` got (``[TrajectoryRun, TrajectoryRun]``, ``TrajectoryRun``, ``TrackingRun``, ``TrackingRun``,
    ``animation.Rendered``); missing tasks are left out. With ``keep_studies`` and no ``study_results``, the
    Studies section of the report already there is kept as it is. ``path``: where (default ``report_path``).
    Returns the path."""
    path = report_path(cfg, out_root) if path is None else pathlib.Path(path)
    here = path.parent
    out = _header(cfg, summary_table) + _task0(cfg) + _definitions(cfg) + _compared(cfg, runs)
    if "task1" in runs:
        out += _task1(cfg, out_root, here, runs["task1"])
    if "task2" in runs:
        step = runs["task1"][0] if "task1" in runs and cfg.task1.T == cfg.task2.T else None
        out += _task2(cfg, out_root, here, runs["task2"], step)
    for task in ("task3", "task4"):
        if task in runs:
            out += _tracking(cfg, out_root, here, task, runs[task])
    if "task5" in runs:
        out += _task5(cfg, here, runs["task5"])
    if study_results:
        out += _studies(cfg, here, study_results, study_out)
    elif keep_studies:
        out += _kept_studies(path)
    out += ["## Configuration\n", "The configuration of the run, as `--config FILE.toml` would give it (JSON):\n",
            "```json\n" + json.dumps(cfg.to_dict(), indent=1) + "\n```\n", "## Versions\n",
            "\n".join(f"- {k}: {v}" for k, v in versions().items()) + "\n"]
    write_text(path, "\n".join(out))
    return path
