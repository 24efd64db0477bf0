"""The page's view of each result, built from the library's own runs and metrics.

Task 2's optimum is ``optimal_trajectory.solve``, Task 1's its two cases, the closed loops ``runs.run_task3``
and ``runs.run_task4``, the robustness trials and the pulse scenario ``app.trials``': the page's numbers are
the command line's for the same configuration.

A view is a ``Result``: a JSON-ready dict of exact scalars (non-finite ones as the strings ``"nan"``,
``"inf"``), whose time series, which the page only draws, are little-endian float32 in one ``blob``;
``result["arrays"]`` gives each one's ``[offset, count]`` in floats.
"""

import math

import numpy as np

import dynamics
from flexlink.app import runs
from flexlink.app import trials as trials_mod
from flexlink.explorer import words
from flexlink.loop.metrics import error_norms
from flexlink.loop.nominal import Nominal, bounds_warning, linearize
from flexlink.present.plotting import active_intervals


def scalar(value):
    """A float for JSON: itself when finite, else ``"nan"``, ``"inf"`` or ``"-inf"`` (JSON has none)."""
    value = float(value)
    return value if math.isfinite(value) else str(value)


def _list(values):
    return [scalar(v) for v in np.asarray(values, dtype=float).ravel()]


class Result(dict):
    """A view for the page: JSON-ready scalars, and its time series in ``blob`` (see the module)."""

    blob = b""
    nominal = None  # Task 2: the Nominal the trackers follow (None when Newton did not converge)
    lin = None  # and its linearization

    @property
    def nbytes(self):
        """The bytes it holds: its series, and Task 2's nominal and linearization."""
        arrays = [] if self.nominal is None else [self.nominal.t, self.nominal.x, self.nominal.u]
        arrays += [] if self.lin is None else [self.lin.A, self.lin.B]
        return len(self.blob) + sum(a.nbytes for a in arrays) + 4096


def _pack(result, **columns):
    """Put the 1-D ``columns`` into ``result.blob`` as float32 and their places into ``result["arrays"]``."""
    index, parts, offset = {}, [], 0
    for name, values in columns.items():
        with np.errstate(over="ignore"):  # beyond float32 (a diverged loop) is inf, which the page skips
            data = np.ascontiguousarray(np.ravel(values), dtype="<f4")
        index[name] = [offset, int(data.size)]
        parts.append(data.tobytes())
        offset += int(data.size)
    result["arrays"] = index
    result.blob = b"".join(parts)
    return result


def _states(prefix, x):
    return {f"{prefix}{i}": x[:, i] for i in range(x.shape[1])}


def _arm(prefix, x, params):
    elbow, tip = dynamics.forward_kinematics(x, params)
    return {f"{prefix}elbow_x": elbow[:, 0], f"{prefix}elbow_y": elbow[:, 1], f"{prefix}tip_x": tip[:, 0],
            f"{prefix}tip_y": tip[:, 1]}


def _newton(run):
    """The scalars of a ``TrajectoryRun`` that the page shows (``summary_line``'s numbers)."""
    r = run.result
    return dict(title=run.title, status=r.status, message=r.message, reason="" if r.converged else r.message,
                J=scalar(r.cost), iterations=int(r.iterations), solve_ms=scalar(1e3 * r.solve_time_s),
                setup_ms=scalar(1e3 * r.setup_time_s), N=int(run.cost.N))


def trajectory_result(run, cfg):
    """The page's view of a Task 2 ``TrajectoryRun``: J (a sum over the N samples), iterations, status and
    its reason, timing, the cost history with ``J - J*``, the optimum and its reference, the optimal arm."""
    r, cost = run.result, run.cost
    J = np.asarray(r.cost_history, dtype=float)
    out = Result(task="task2", fingerprint=cfg.fingerprint("task2"), hessian=r.hessian, dt=cfg.dt,
                 reach=cfg.params.l1 + cfg.params.l2, tol=cfg.newton.tol, cost=_list(J), gap=_list(J[:-1] - J[-1]),
                 descent=_list(r.descent_norm_history), **_newton(run))
    _pack(out, **_states("x", r.x), u=r.u, **_states("ref", cost.x_ref), u_ref=cost.u_ref[: cost.N - 1],
          **_arm("opt_", r.x, cfg.params))
    if r.converged:
        out.nominal = Nominal(t=run.t, x=r.x, u=r.u, params=cfg.params, dt=cfg.dt, method=cfg.method,
                              fingerprint=out["fingerprint"])
        out.lin = linearize(out.nominal)
    return out


def task1_result(main, compare, cfg):
    """Task 1's two cases (``TrajectoryRun``, the step reference): their numbers, positions and torques."""
    out = Result(task="task1", fingerprint=cfg.fingerprint("task1") + cfg.fingerprint("task1_compare"),
                 dt=cfg.dt, cases=[])
    columns = {}
    for name, run in (("main", main), ("compare", compare)):
        r, cost = run.result, run.cost
        out["cases"].append(dict(name=name, T=cfg.case(run.task).T, **_newton(run)))
        columns.update({f"{name}_x0": r.x[:, 0], f"{name}_x1": r.x[:, 1], f"{name}_u": r.u,
                        f"{name}_ref0": cost.x_ref[:, 0], f"{name}_ref1": cost.x_ref[:, 1]})
    return _pack(out, **columns)


def _metrics(m, cfg):
    return dict(status=m.status, max_error=scalar(m.max_error), final_error=scalar(m.final_error),
                tail_error=scalar(m.last_window_error), settling_time=scalar(m.settling_time),
                violation=scalar(m.bound_violation), diverged_at=scalar(m.diverged_at_s),
                rms_tail=scalar(m.rms_last_window), estimator_rms=scalar(m.estimator_rms), line=m.line(),
                reason=words.tracking_reason(m, cfg.tracking.settle_tol, cfg.task2.T))


def tracking_result(run, cfg, tracker, lin):
    """The page's view of a ``TrackingRun`` along ``lin``: the closed loop that the tracker names
    (``tracker.part``: ``closed``, the task's controller, or another loop of the run with its ``_metrics``),
    its metrics and the reason of its status, its states, errors and torque with the bounds and the
    intervals where one is active, and (Task 4) the TV-LQR with the same weights and the warning
    ``main_task4`` prints when the bounds cannot hold the nominal torque, with that warning in a sentence."""
    nominal, closed = run.nominal, getattr(run, tracker.part)
    metrics = run.metrics if tracker.part == "closed" else getattr(run, tracker.part + "_metrics")
    bounds = run.bounds if run.bounds[0] is not None else None
    out = Result(task=run.task, tracker=tracker.name, label=tracker.label, style=tracker.style,
                 fingerprint=cfg.fingerprint(run.task), nominal=nominal.fingerprint, delta=_list(run.delta),
                 wall_ms=scalar(1e3 * run.wall_time_s), settle_tol=cfg.tracking.settle_tol,
                 settle_window=cfg.tracking.settle_window, bounds=None if bounds is None else _list(bounds),
                 config_bounds=_list(cfg.torque_bounds()), conditions=runs.conditions(cfg),
                 active=[] if bounds is None else
                 [[scalar(a), scalar(b)] for a, b in active_intervals(nominal.t[:-1], closed.bound_active(*bounds))],
                 **_metrics(metrics, cfg))
    columns = dict(**_states("x", closed.x), u=closed.u, u_cmd=closed.commanded, e=error_norms(nominal, closed),
                   **_arm("cl_", closed.x, nominal.params))
    if run.comparison is not None:
        columns["e_cmp"] = error_norms(nominal, run.comparison)
        columns["u_cmp"] = run.comparison.commanded
        out["comparison"] = _metrics(run.comparison_metrics, cfg)
    if run.mpc is not None:
        mpc = run.mpc
        out.update(horizon=mpc.horizon, terminal=mpc.terminal, qp_steps=int(mpc.steps_qp),
                   fallbacks=int(mpc.fallbacks), warning=bounds_warning(nominal, *bounds, lin.u_end),
                   sentence=words.bounds_sentence(nominal, *bounds, lin.u_end))
    return _pack(out, **columns)


def trials_result(summaries, cfg, tracker, styles):
    """The robustness trials (``[TrialSummary]``, one per controller of the tracker's task, drawn in
    ``styles``): each one's success rate, counts and line, and the largest error of each trial over the last
    settle window."""
    s = cfg.tracking
    out = Result(task="trials", tracker=tracker.name, trials=s.trials, high=s.perturbation_high, seed=s.seed,
                 settle_tol=s.settle_tol, settle_window=s.settle_window, controllers=[])
    columns = {}
    for i, summary in enumerate(summaries):
        e = summary.error_norms
        window = np.arange(e.shape[1]) * cfg.dt >= (e.shape[1] - 1) * cfg.dt - s.settle_window
        with np.errstate(invalid="ignore"):
            tail = np.where(np.isfinite(e).all(axis=1), np.nanmax(e[:, window], axis=1), np.inf)
        columns[f"tail{i}"] = tail
        out["controllers"].append(dict(name=summary.name, style=styles[i], success_rate=scalar(summary.success_rate),
                                       settled=int(np.sum(tail <= s.settle_tol)), lost=int(summary.lost),
                                       diverged=int(summary.diverged), line=summary.line()))
    return _pack(out, **columns)


def pulse_result(scenario, cfg, tracker, nominal):
    """The pulse scenario (``trials.Scenario``): each controller's status, reason, error norms and torque."""
    out = Result(task="pulse", tracker=tracker.name, label=scenario.label, dt=cfg.dt, runs=[],
                 start=cfg.task2.transition[0], duration=cfg.tracking.pulse_duration)
    columns = {}
    for i, run in enumerate(scenario.runs):
        columns[f"e{i}"] = error_norms(nominal, run.closed)
        columns[f"u{i}"] = run.closed.commanded
        out["runs"].append(dict(name=run.name, style=run.style, **_metrics(run.metrics, cfg)))
    return _pack(out, **columns)


def trials_of(cfg, task, nominal, lin):
    """``([TrialSummary], [style])`` of ``cfg``'s trials for every controller of ``task``, in this process
    (the explorer's one worker thread forks nothing)."""
    items = trials_mod.controllers(cfg, task, nominal, lin)
    return trials_mod.trials(cfg, nominal, items, log=lambda line: None, jobs=1, lin=lin), [c.style for c in items]


def pulse_of(cfg, task, nominal, lin):
    """The pulse scenario of ``cfg`` for every controller of ``task``."""
    items = trials_mod.controllers(cfg, task, nominal, lin)
    return trials_mod.pulse_scenario(cfg, nominal, items, log=lambda line: None)
