"""REPORT.md: the whole run as one document, written by ``run_all.py``.

One section per task in the report's order; every figure embedded with a
caption that gives the report's figure number, what to look for, and the
numbers it shows; the summary table, the studies, the configuration and the
versions of the software. Plain Markdown with relative links, so that it
renders on a repository's web page.
"""

import datetime
import json
import math
import os
import pathlib
import platform
import sys

import numpy as np

from flexlink.app import config as config_mod
from flexlink.base.files import write_text
from flexlink.present.console import config_line

TASK1_FIGURES = [  # (report figure for T = 10 s, for T = 30.5 s, file, what it shows, what to look for)
    ("2.1", "2.2", "optimal_positions_torque", "optimal positions and torque against the step reference",
     "the optimum anticipates the jump and reaches x_eq2 without the reference's discontinuity"),
    ("2.3", "2.4", "optimal_velocities", "optimal velocities against the reference's (zero) velocities",
     "the velocity peaks: lower with the 30.5 s horizon and R = 1"),
    ("2.5", "2.6", "evolution_positions_torque", "positions and torque over the Newton iterations",
     "iteration 1 already has the shape of the final optimum (bold)"),
    ("2.7", "2.8", "evolution_velocities", "velocities over the Newton iterations",
     "the acceleration and deceleration phases that the iterations add"),
    ("2.9", "2.10", "cost", "the cost J and J - J* against the iteration (log scales)",
     "the straight line of J - J*: linear convergence of the Gauss-Newton method"),
    ("2.11", "2.12", "descent_norm", "the norm of the descent direction against the iteration",
     "it falls below the tolerance: a stationary point, not only a flat cost"),
    ("2.13", "2.14", "armijo_iter0", "the line search at iteration 0",
     "J(gamma) - J(0) of closed-loop rollouts against the Armijo line and the tangent"),
    ("2.15", "2.16", "armijo_iter1", "the line search at iteration 1",
     "the tangent touches the curve at gamma = 0: the slope dJ is exact"),
    ("2.17", "2.18", "armijo_iter5", "the line search at iteration 5",
     "near the optimum the full step is accepted"),
]
TASK2_FIGURES = [
    ("3.1", "optimal_positions_torque", "optimal positions and torque against the trapezoidal reference",
     "smoother transition and torque than with the step, no residual oscillations"),
    ("3.2", "optimal_velocities", "optimal velocities against the trapezoidal velocity profile",
     "the velocity follows the trapezoid (acceleration, constant speed, deceleration)"),
    ("3.3", "evolution_positions_torque", "positions and torque over the iterations",
     "the large correction of the first iteration"),
    ("3.4", "evolution_velocities", "velocities over the iterations",
     "the velocity profile refined iteration by iteration"),
    ("3.5", "cost", "the cost and J - J* against the iteration", "linear convergence to J*"),
    ("3.6", "descent_norm", "the norm of the descent direction", "it falls below the tolerance"),
    ("3.7", "armijo_iter0", "the line search at iteration 0", "a large step is accepted at once"),
    ("3.8", "armijo_iter1", "the line search at iteration 1", "the full step gamma = 1 is accepted"),
    ("3.9", "armijo_iter2", "the line search at iteration 2", "the full step again"),
]
TASK3_FIGURES = [
    ("4.1", "tracking_positions_torque", "the closed loop (colour) against the optimum (black, dashed): positions "
     "and torque", "the initial error removed within about 10 s, the corrective torque at the start"),
    ("4.2", "tracking_velocities", "the velocities of the closed loop against the optimum",
     "smooth transients, no chatter"),
    ("4.3", "position_errors", "the position errors, linear and on a log scale", "the exponential decay of the error"),
    ("4.4", "velocity_errors", "the velocity errors", "they converge to zero too"),
    ("4.5", "torque_error", "the torque correction u - u_opt", "it vanishes as the arm realigns with the optimum"),
]
TASK4_FIGURES = [
    ("5.1", "tracking_positions_torque", "the MPC's closed loop against the optimum; the torque against the bounds",
     "the torque stays within the bounds; shaded: where a bound is active"),
    ("5.2", "tracking_velocities", "the MPC's velocities against the optimum", "no high-frequency chatter"),
    ("5.3", "position_errors", "the MPC's position errors, linear and on a log scale",
     "the error converges as fast as the unconstrained TV-LQR's once no bound is active"),
    ("-", "velocity_errors", "the MPC's velocity errors", "they converge too"),
    ("5.4", "torque_correction", "the MPC's correction du against the feasible band", "du stays inside the band"),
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


def _figure(report_dir, folder, name, number, what, look, numbers=""):
    label = f"Figure {number}" if number != "-" else "Extra figure"
    path = pathlib.Path(folder) / f"{name}.png"
    caption = f"**{label}**: {what}. Look for: {look}."
    if numbers:
        caption += f" {numbers}."
    return f"![{_alt(label + ': ' + what)}]({_link(report_dir, path)})\n\n{caption}\n"


def _trajectory_numbers(run):
    r = run.result
    return (f"J* = {r.cost:.6f}, {r.iterations} iterations, final ||du|| = {r.descent_norm_history[-1]:.1e}, "
            f"solve {r.solve_time_s:.3f} s")


def _trajectory_figure_numbers(run, name):
    """The numbers of a Task 1 or 2 figure's caption; ``None`` for a line search that did not happen."""
    d = run.result
    if name in ("cost", "descent_norm"):
        return _trajectory_numbers(run)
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


def report_path(cfg, out_root):
    """``REPORT.md`` beside the figures' root for the default configuration, else ``REPORT-<hash>.md``."""
    parent = pathlib.Path(out_root).resolve().parent
    default = cfg.tag("all") == "" and cfg.tag("task5") == ""
    return parent / ("REPORT.md" if default else f"REPORT-{config_mod.fingerprint(cfg.to_dict())[:8]}.md")


def _header(cfg, summary_table, total_s):
    stamp = datetime.datetime.now().strftime("%Y-%m-%d")
    return ["# Flexible link: the results of `python run_all.py`\n",
            f"Written by `run_all.py` on {stamp}" + (f" in {total_s:.1f} s" if total_s else "") +
            f". Configuration {cfg.fingerprint('all')[:8]}: {config_line(cfg, 'all').split(': ', 1)[1]}. The model, "
            "the problems and the methods are described in [docs/model.md](docs/model.md); each figure's caption "
            "gives the number of the corresponding figure of the course report.\n",
            "## Summary\n", "```\n" + summary_table + "\n```\n"]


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
            numbers = _trajectory_figure_numbers(run, name)
            if numbers is not None:
                out.append(_figure(here, folder, name, number, f"{run.title}, {what}", look, numbers))
    return out


def _task2(cfg, out_root, here, run):
    w = cfg.task2.transition
    out = ["## Task 2: a smooth trapezoidal reference (report, chapter 3)\n",
           f"The reference rests at eq1, moves to eq2 with a trapezoidal velocity on [{w[0]:g}, {w[1]:g}] s and "
           f"rests there; {_trajectory_numbers(run)}. This optimum is the nominal of Tasks 3 to 5.\n"]
    folder = cfg.folder(out_root, "task2", "Task2")
    for number, name, what, look in TASK2_FIGURES:
        numbers = _trajectory_figure_numbers(run, name)
        if numbers is not None:
            out.append(_figure(here, folder, name, number, f"{run.title}, {what}", look, numbers))
    return out


def _tracking(cfg, out_root, here, task, run):
    figures, chapter, title = {"task3": (TASK3_FIGURES, 4, "TV-LQR tracking"),
                               "task4": (TASK4_FIGURES, 5, "MPC with torque bounds")}[task]
    delta = ", ".join(f"{d:.3g}" for d in run.delta)
    intro = f"From x_opt(0) + delta, delta = [{delta}]: {_tracking_numbers(run)}."
    if run.mpc is not None:
        m = run.comparison_metrics
        intro += (f" Horizon {run.mpc.horizon} steps, terminal weight {run.mpc.terminal}, bounds "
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
    out = ["## Studies\n", "`python main_studies.py` (run by `run_all.py` unless `--no-studies`); each study's "
           "table, and its figure.\n"]
    folder = cfg.folder(study_out, "all", "Studies")
    for study in study_results:
        out += [f"### {study.title}\n", study.markdown() + "\n",
                f"![{_alt(study.title)}]({_link(here, folder / (study.name + '.png'))})\n"]
        if study.name == "robustness":
            for scenario in ("pulse", "mass_mismatch", "noise"):
                out.append(f"![Scenario: {scenario}]({_link(here, folder / ('scenario_' + scenario + '.png'))})\n")
    return out


def write(cfg, out_root, runs, summary_table, study_results=(), study_out=None, total_s=None):
    """Write the report; ``runs`` maps ``task1``, ``task2``, ``task3``, ``task4``, ``task5`` to what
    ``run_all`` got (``[TrajectoryRun, TrajectoryRun]``, ``TrajectoryRun``, ``TrackingRun``, ``TrackingRun``,
    ``animation.Rendered``); missing tasks are left out. Returns the path."""
    path = report_path(cfg, out_root)
    here = path.parent
    out = _header(cfg, summary_table, total_s)
    if "task1" in runs:
        out += _task1(cfg, out_root, here, runs["task1"])
    if "task2" in runs:
        out += _task2(cfg, out_root, here, runs["task2"])
    for task in ("task3", "task4"):
        if task in runs:
            out += _tracking(cfg, out_root, here, task, runs[task])
    if "task5" in runs:
        out += _task5(cfg, here, runs["task5"])
    if study_results:
        out += _studies(cfg, here, study_results, study_out)
    out += ["## Configuration\n", "The configuration of the run, as `--config FILE.toml` would give it (JSON):\n",
            "```json\n" + json.dumps(cfg.to_dict(), indent=1) + "\n```\n", "## Versions\n",
            "\n".join(f"- {k}: {v}" for k, v in versions().items()) + "\n"]
    write_text(path, "\n".join(out))
    return path
