"""The studies behind the report's choices: horizon, Hessian, MPC horizon, parameter sets, robustness.

Each study is a function of a configuration that returns a ``Study``: a
title, a table (column names and rows), the arrays its figure needs, and
whether every case succeeded. ``main_studies.py`` prints, saves and draws
them; ``REPORT.md`` embeds their figures.

- ``horizon``: Task 2's optimum against the horizon T (the transition
  window keeps its fractions of T, as ``--T`` does), the evidence for the
  report's T = 30.5 s.
- ``hessians``: Gauss-Newton, the exact Hessian and IPOPT on Task 2, their
  ``||du||`` and ``J - J*`` against the iteration.
- ``mpc_horizon``: Task 4's MPC against its horizon H, for each terminal weight.
- ``parameter_sets``: Tasks 2 to 4 on Sets 1 to 3.
- ``robustness``: seeded trials for every controller, with the pulse,
  mass-mismatch and noise scenarios, and the trials under real conditions
  (angles only with noise, torque noise, a heavier plant, offset-free).

The region of attraction (the attraction study and the basin maps) is in
``regions``; its loops run as ``cells``.
"""

import math
import time
from typing import NamedTuple

import numpy as np

from flexlink.app import config as config_mod
from flexlink.app import optimal_trajectory, pipeline, runs
from flexlink.app import trials as trials_mod
from flexlink.base import executor
from flexlink.loop.metrics import error_norms
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import closed_from, gain_loop, simulate_bank
from flexlink.solvers.newton import HESSIANS
from flexlink.solvers.ocp_ipopt import solve_ipopt
from solver_MPC import TERMINALS

GRIDS = {  # the default grids; --quick uses the second
    "horizon": ((10.0, 15.0, 20.0, 25.0, 27.5, 30.5, 33.0, 35.0, 40.0, 50.0, 60.0), (5.0, 10.0)),
    "mpc_horizon": ((5, 10, 15, 25, 50, 100), (10, 25)),
    "sets": ((1, 2, 3), (2,)),
    "trials": (200, 8),
    "attraction": ((tuple(1.0 + 0.5 * k for k in range(15)), 20), ((1.0, 4.0), 1)),  # (scales, directions)
    "basin": (41, 3),  # cells a side
}
REAL_CONDITIONS = [("tracking.measure", "positions"), ("tracking.noise", (1e-3,)), ("tracking.torque_noise", 0.05),
                   ("tracking.mass_mismatch", 0.05), ("mpc.u_max", 17.0), ("tracking.offset_free", True)]


class Study(NamedTuple):
    """One study's outcome."""

    name: str  # file name: results/<name>.npz, images/Studies/<name>.png
    title: str
    columns: tuple
    rows: list  # tuples of numbers and strings, one per case
    arrays: dict  # what the figure draws (and the result file stores)
    ok: bool  # every case converged (or settled, or did not diverge)
    time_s: float
    timed: tuple = ()  # the columns that hold times: printed, but left out of REPORT.md (they vary by run)
    provenance: tuple = None  # (configuration record, source fingerprint) of a study whose file is read back

    def _kept(self, times):
        keep = [i for i, c in enumerate(self.columns) if times or c not in self.timed]
        return [self.columns[i] for i in keep], [[row[i] for i in keep] for row in self.rows]

    def table(self, times=True):
        """The table as fixed-width text (``times``: with the columns of times)."""
        columns, rows = self._kept(times)
        cells = [[_cell(v) for v in row] for row in rows]
        widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
        lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths))]
        lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in cells]
        return "\n".join(lines)

    def markdown(self, times=False):
        """The table as Markdown, without the columns of times unless ``times`` (a cell's own ``|``, as in
        ``max |e|``, escaped so that it stays one cell)."""
        columns, rows = self._kept(times)
        esc = lambda text: str(text).replace("|", "\\|")  # noqa: E731
        lines = ["| " + " | ".join(esc(c) for c in columns) + " |", "|" + "---|" * len(columns)]
        lines += ["| " + " | ".join(esc(_cell(v)) for v in row) + " |" for row in rows]
        return "\n".join(lines)


def _cell(v):
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


def _set(cfg, *settings):
    return config_mod.build([(path, value, "study") for path, value in settings], base=cfg)


class _Optimum(NamedTuple):
    """What the horizon study reads of a Task 2 optimum (a ``NewtonResult``'s fields, or its result file's)."""

    status: str
    iterations: int
    cost: float
    x: np.ndarray
    u: np.ndarray
    solve_time_s: float


def _optimum(cfg, results_root):
    """Task 2's optimum for ``cfg``: from the run's result file when it fits, else solved."""
    data = None if results_root is None else pipeline.read(cfg, "task2", results_root).data
    if data is not None:
        return _Optimum(str(data["status"]), int(data["iterations"]), float(data["cost_history"][-1]), data["x"],
                        data["u"], float(data["solve_time_s"]))
    r = optimal_trajectory.solve(cfg, "task2").result
    return _Optimum(r.status, r.iterations, r.cost, r.x, r.u, r.solve_time_s)


def horizon(cfg, grid=None, results_root=None):
    """Task 2's optimal cost, iterations, peak torque and peak speed against the horizon ``T`` (the run's own
    horizon from Task 2's result file under ``results_root``, when it fits)."""
    t0 = time.perf_counter()
    grid = GRIDS["horizon"][0] if grid is None else grid
    rows, arrays = [], {k: [] for k in ("T", "J", "J_per_s", "iterations", "peak_u", "peak_dth1", "solve_s")}
    ok = True
    for T in grid:
        r = _optimum(_set(cfg, ("task2.T", T)), results_root if T == cfg.task2.T else None)
        ok &= r.status == "converged"
        values = dict(T=T, J=r.cost, J_per_s=r.cost / T, iterations=r.iterations, peak_u=float(np.abs(r.u).max()),
                      peak_dth1=float(np.abs(r.x[:, 2]).max()), solve_s=r.solve_time_s)
        for k, v in values.items():
            arrays[k].append(v)
        rows.append((f"{T:g}", r.status, r.iterations, r.cost, r.cost / T, values["peak_u"], values["peak_dth1"],
                     r.solve_time_s))
    return Study("horizon", "Task 2 against the horizon T (the transition at the report's fractions of T)",
                 ("T [s]", "status", "iter", "J", "J / T [1/s]", "peak |u| [N m]", "peak |dth1| [rad/s]",
                  "solve [s]"), rows, {k: np.array(v) for k, v in arrays.items()}, ok, time.perf_counter() - t0,
                 timed=("solve [s]",))


def hessians(cfg):
    """Gauss-Newton, the exact Hessian and IPOPT on Task 2: their histories against the iteration."""
    t0 = time.perf_counter()
    runs = {h: optimal_trajectory.solve(_set(cfg, ("newton.hessian", h), ("newton.tol", 1e-10)), "task2").result
            for h in HESSIANS}
    cost, x0, u_init = optimal_trajectory.build_problem(cfg, "task2")
    ip = solve_ipopt(cost, x0, np.tile(x0, (cost.N, 1)), u_init, params=cfg.params, dt=cfg.dt, method=cfg.method,
                     history=True)
    J_star = min(min(r.cost_history) for r in runs.values())
    arrays = {"J_star": np.array(J_star)}
    rows = []
    for h, r in runs.items():
        arrays[f"{h}_norm"] = r.descent_norm_history
        arrays[f"{h}_gap"] = r.cost_history - J_star
        to_tol = int(np.argmax(r.descent_norm_history <= 1e-6))
        rows.append((f"Newton, {h}", r.status, r.iterations, to_tol, r.cost, float(r.descent_norm_history[-1]),
                     r.solve_time_s))
    arrays["ipopt_gap"] = np.abs(np.asarray(ip.objective_history) - J_star)
    arrays["ipopt_infeasibility"] = np.asarray(ip.infeasibility_history)
    rows.append(("IPOPT (exact Hessian)", ip.status, ip.iterations, math.nan, ip.cost, math.nan, ip.solve_time_s))
    ok = all(r.converged for r in runs.values()) and ip.success and abs(ip.cost - J_star) <= 1e-9 * J_star
    return Study("hessians", "Task 2: Gauss-Newton against the exact Hessian against IPOPT (tol 1e-10)",
                 ("solver", "status", "iter", "iter to 1e-6", "J", "final ||du||", "time [s]"), rows, arrays, ok,
                 time.perf_counter() - t0, timed=("time [s]",))


def _mpc_cases(cfg, nominal, lin, lqr, cases):
    """The table rows of the MPC-horizon cases ``[(H, terminal)]``: their closed loops stepped together."""
    configs = [_set(cfg, ("mpc.horizon", H), ("mpc.terminal", terminal)) for H, terminal in cases]
    mpcs = [runs.build_mpc(c, nominal, lin, lqr)[0] for c in configs]
    x0 = np.array([nominal.x[0] + c.tracking.delta("task4") for c in configs])
    rows = []
    for (H, terminal), c, mpc, closed in zip(cases, configs, mpcs, simulate_bank(nominal, mpcs, x0)):
        m = runs.metrics_of(c, nominal, closed, (mpc.u_min, mpc.u_max))
        rows.append((H, terminal, m.status, m.max_error, m.last_window_error, m.settling_time,
                     float(np.median(closed.step_time_s) * 1e6), mpc.steps_qp))
    return rows


def _task4_row(cfg, results_root, nominal):
    """The MPC-horizon row of Task 4's own closed loop, from its result file when it fits the run (else None)."""
    data = pipeline.read(cfg, "task4", results_root, nominal).data
    if data is None:
        return None
    return (cfg.mpc.horizon, cfg.mpc.terminal, str(data["status"]), float(data["max_error"]),
            float(data["last_window_error"]), float(data["settling_time_s"]),
            float(np.median(data["qp_time_s"]) * 1e6), int(data["qp_solves"]))


def _balanced(cases):
    """``cases`` ordered so that contiguous halves cost about the same (the long horizons alternate)."""
    ranked = sorted(cases, key=lambda case: -case[0])
    return ranked[0::2] + ranked[1::2][::-1]


def mpc_horizon(cfg, results_root, grid=None, jobs=None):
    """Task 4's MPC against its horizon ``H`` for each terminal weight, from the report's perturbation.

    Task 4's own case comes from its result file; the others are stepped together (``simulate_bank``),
    split over ``jobs`` processes.
    """
    t0 = time.perf_counter()
    grid = GRIDS["mpc_horizon"][0] if grid is None else grid
    nominal = pipeline.ensure_nominal(cfg, results_root)
    lin = linearize(nominal)
    cases = [(H, term) for term in TERMINALS for H in grid]
    known = {}
    if (cfg.mpc.horizon, cfg.mpc.terminal) in cases:
        row = _task4_row(cfg, results_root, nominal)
        known = {} if row is None else {row[:2]: row}
    todo = _balanced([case for case in cases if case not in known])
    lqr = runs.mpc_lqr(cfg, lin)
    parts = executor.split_map(lambda chunk: _mpc_cases(cfg, nominal, lin, lqr, chunk), todo,
                               jobs or executor.cores()) if todo else []
    known.update({row[:2]: row for part in parts for row in part})
    rows = [known[case] for case in cases]
    arrays = {"H": np.array(grid)}
    for term in TERMINALS:
        sel = [r for r in rows if r[1] == term]
        for k, i in (("max_error", 3), ("last_window_error", 4), ("settling_s", 5), ("median_step_us", 6),
                     ("qp_steps", 7)):
            arrays[f"{term}_{k}"] = np.array([r[i] for r in sel], dtype=float)
    ok = True  # a case that diverges is a finding of the study, not a failure of it
    return Study("mpc_horizon", "Task 4: the MPC against its horizon H, for each terminal weight",
                 ("H", "terminal", "status", "max |e|", "last 5 s", "settling [s]", "median step [us]", "QP steps"),
                 rows, arrays, ok, time.perf_counter() - t0, timed=("median step [us]",))


def _saved_loops(c, results_root, nominal):
    """Task 3's closed loop and Task 4's (with its comparison) from their result files, where they fit
    ``c``: ``{"task3": Closed, terminal: Closed, "comparison": Closed}``, as many as there are."""
    loops = {}
    data = pipeline.read(c, "task3", results_root, nominal).data
    if data is not None:
        loops["task3"] = closed_from(nominal, data["x"], data["u"], data["u_cmd"], data.get("e_hat"))
    data = pipeline.read(c, "task4", results_root, nominal).data
    if data is not None:
        loops[c.mpc.terminal] = closed_from(nominal, data["x"], data["u"], data["u_cmd"], data.get("e_hat"))
        loops["comparison"] = closed_from(nominal, data["x_tvlqr"], data["u_tvlqr"])
    return loops


def _set_loops(c, results_root, nominal, lin):
    """``{name: Closed}`` of one parameter set: Task 3's TV-LQR, the MPC with each terminal weight and the
    TV-LQR with the MPC's weights. With the exact state, the loops of Tasks 3 and 4 come from their result
    files (when they fit) and the other MPCs are stepped together; otherwise each is run as its task runs it."""
    if runs.sensing_of(c, nominal, lin) is not None:
        loops, compared = {"task3": runs.run_task3(c, nominal, lin).closed}, runs.baselines(c, nominal, lin)
        for term in TERMINALS:  # the terminal weight leaves the TV-LQR baselines alone
            t4 = runs.run_task4(_set(c, ("mpc.terminal", term)), nominal, lin, compared)
            loops[term], loops["comparison"] = t4.closed, t4.comparison
        return loops
    loops = _saved_loops(c, results_root, nominal)
    if "task3" not in loops:
        loops["task3"] = runs.run_task3(c, nominal, lin).closed
    lqr = runs.mpc_lqr(c, lin)
    x0, plant = nominal.x[0] + c.tracking.delta("task4"), runs.plant_of(c, nominal.params)
    todo = [term for term in TERMINALS if term not in loops]
    mpcs = [runs.build_mpc(_set(c, ("mpc.terminal", term)), nominal, lin, lqr)[0] for term in todo]
    loops.update(zip(todo, simulate_bank(nominal, mpcs, np.tile(x0, (len(todo), 1)), plant)))
    if "comparison" not in loops:
        loops["comparison"] = gain_loop(nominal, lqr.K, x0, plant)
    return loops


def _set_rows(cfg, results_root, s):
    """The rows of set ``s`` in the parameter-set table, and its values of the figure's arrays."""
    c = _set(cfg, ("set", s))
    nominal = pipeline.ensure_nominal(c, results_root)
    lin = linearize(nominal)
    with np.load(pipeline.result_path(c, "task2", results_root)) as data:
        J = float(data["cost_history"][-1])
    loops = _set_loops(c, results_root, nominal, lin)
    bounds = c.torque_bounds()
    names = [("TV-LQR (Task 3)", "task3", False)] + [(f"MPC, terminal {term}", term, True) for term in TERMINALS]
    names.insert(2, ("TV-LQR, MPC weights", "comparison", True))  # after the MPC of the default terminal
    rows, metrics = [], {}
    for name, key, bounded in names:
        closed = loops[key]
        m = metrics[key] = runs.metrics_of(c, nominal, closed, bounds if bounded else (None, None))
        active = np.count_nonzero(closed.bound_active(*bounds)) * c.dt if key in TERMINALS else math.nan
        rows.append((s, J if key == "task3" else math.nan, name, m.status, m.max_error, m.last_window_error,
                     m.settling_time, m.bound_violation, active))
    values = dict(set=s, J=J, tvlqr_last=metrics["task3"].last_window_error,
                  mpc_last=metrics[c.mpc.terminal].last_window_error,
                  tvlqr_mpc_weights_last=metrics["comparison"].last_window_error,
                  mpc_active_s=next(r[-1] for r in rows if r[2] == f"MPC, terminal {c.mpc.terminal}"))
    return rows, values


def parameter_sets(cfg, results_root, sets=None, jobs=None):
    """Tasks 2 to 4 on each parameter set from the report's perturbations: Task 2's cost, Task 3's TV-LQR,
    the MPC with each terminal weight and the TV-LQR with the MPC's weights (no bounds). The run's own
    loops come from its result files; the sets are split over ``jobs`` processes."""
    t0 = time.perf_counter()
    sets = GRIDS["sets"][0] if sets is None else sets
    parts = executor.split_map(lambda chunk: [_set_rows(cfg, results_root, s) for s in chunk], list(sets),
                               jobs or executor.cores())
    done = [one for part in parts for one in part]
    rows = [row for set_rows, _ in done for row in set_rows]
    keys = ("set", "J", "tvlqr_last", "mpc_last", "tvlqr_mpc_weights_last", "mpc_active_s")
    arrays = {k: np.array([values[k] for _, values in done]) for k in keys}
    return Study("parameter_sets", "Tasks 2 to 4 on each parameter set, from the report's perturbations",
                 ("set", "J (Task 2)", "controller", "status", "max |e|", "last 5 s", "settling [s]",
                  "violation [N m]", "bound active [s]"), rows, arrays, True, time.perf_counter() - t0)


class Robustness(NamedTuple):
    """The robustness study and what its figures draw."""

    study: Study
    summaries: list  # [(case label, trials.TrialSummary)]
    scenarios: list  # [(file name, label, [trials.ScenarioRun])]
    nominal: object  # the Nominal the trials track


SCENARIOS = (("pulse", [("tracking.pulse", True)]),
             ("mass_mismatch", [("tracking.mass_mismatch", 0.1), ("mpc.u_max", 17.0)]),
             ("noise", [("tracking.measure", "positions"), ("tracking.noise", (1e-3,))]))


def _group(config, task, nominal, lin, jobs, pool, first=0, count=None):
    """The trials of ``count`` (default: all the rest) of ``task``'s controllers from index ``first`` on
    (``trials.controllers``), their loops through ``pool`` when it is a cluster's (else forked as the trials are)."""
    items = trials_mod.controllers(config, task, nominal, lin)[first:None if count is None else first + count]
    return trials_mod.trials(config, nominal, items, lambda line: None, jobs, pool=pool, lin=lin, task=task,
                             first=first)


def _trial_summaries(base, nominal, lin, jobs, note, pool=None):
    """``[(case label, TrialSummary)]``: Task 3's TV-LQR, the MPC with each terminal weight, and both
    controllers of Task 4 under the real conditions (``note`` gets a line as each group is done)."""
    out = [("exact state", s) for s in _group(base, "task3", nominal, lin, jobs, pool)]
    note(f"trials of the TV-LQR done (1 of {2 + len(TERMINALS)} groups)")
    for k, term in enumerate(TERMINALS):
        c = _set(base, ("mpc.terminal", term))
        out += [("exact state", s) for s in _group(c, "task4", nominal, lin, jobs, pool, first=1, count=1)]  # the MPC
        note(f"trials of the MPC, terminal {term} done ({k + 2} of {2 + len(TERMINALS)} groups)")
    real = _set(base, *REAL_CONDITIONS)
    out += [("real conditions", s) for s in _group(real, "task4", nominal, lin, jobs, pool)]
    note(f"trials under real conditions done ({2 + len(TERMINALS)} of {2 + len(TERMINALS)} groups)")
    return out


def _scenario(cfg, name, settings, nominal, lin):
    """``(name, label, [ScenarioRun])`` of one scenario: each controller of Task 4 from ``x_opt_0``."""
    c = _set(cfg, *settings)
    items = trials_mod.controllers(c, "task4", nominal, lin)
    if name == "pulse":
        return name, "pulse", trials_mod.pulse_scenario(c, nominal, items, lambda line: None).runs
    scenario_runs = []
    for item in items:
        closed = item.simulate(nominal.x[0])
        scenario_runs.append(trials_mod.ScenarioRun(item.name, item.style, closed,
                                                    runs.metrics_of(c, nominal, closed, item.bounds), item.bounds))
    return name, runs.conditions(c), scenario_runs


def robustness(cfg, results_root, trials=None, jobs=None, note=None, pool=None):
    """Seeded trials of every controller, the scenarios, and trials under real conditions (``note``, if given,
    gets a line as each group of trials is done; the trials' loops through ``pool`` when it is a cluster's)."""
    t0 = time.perf_counter()
    trials = GRIDS["trials"][0] if trials is None else trials
    base = _set(cfg, ("tracking.trials", trials))
    nominal = pipeline.ensure_nominal(base, results_root)
    lin = linearize(nominal)
    summaries = _trial_summaries(base, nominal, lin, jobs, note or (lambda line: None), pool)
    rows, arrays = [], {"t": nominal.t}
    for i, (label, summary) in enumerate(summaries):
        noise_aware = "-" if math.isnan(summary.noise_success_rate) else f"{100 * summary.noise_success_rate:.1f} %"
        rows.append((label, summary.name, f"{100 * summary.success_rate:.1f} %", noise_aware, summary.lost,
                     summary.diverged,
                     summary.worst_error, summary.worst_last_window_error, summary.rms_last_window,
                     summary.max_bound_violation, summary.estimator_rms))
        arrays[f"{i}_error_norms"] = summary.error_norms
        arrays[f"{i}_noise_bar"] = np.array(summary.noise_bar)  # the noise-aware criterion's RMS (nan: none)
    scenarios = [_scenario(cfg, name, settings, nominal, lin) for name, settings in SCENARIOS]
    for name, _, scenario_runs in scenarios:
        for r in scenario_runs:
            m = r.metrics
            rows.append((f"scenario: {name}", r.name, m.status, "-", "-", "-", m.max_error, m.last_window_error,
                         m.rms_last_window, m.bound_violation, m.estimator_rms))
            arrays[f"scenario_{name}_{r.name}_error"] = error_norms(nominal, r.closed)
            u = np.asarray(r.closed.u, dtype=float)
            arrays[f"scenario_{name}_{r.name}_u_range"] = np.array([np.nanmin(u), np.nanmax(u)])
            if r.bounds[0] is not None:
                arrays[f"scenario_{name}_bounds"] = np.array(r.bounds, dtype=float)
    ok = True  # diverged trials are counted in the table: a finding, not a failure of the study
    study = Study("robustness", f"{trials} seeded perturbations from U[0, 0.5]^4 per controller, and scenarios",
                  ("case", "controller", "success", "noise-aware success", "lost", "diverged", "worst max |e|",
                   "worst last 5 s",
                   "worst RMS last 5 s", "violation [N m]", "estimator RMS"), rows, arrays, ok,
                  time.perf_counter() - t0)
    return Robustness(study, summaries, scenarios, nominal)
