"""The explorer's results for a configuration, computed by the scripts' own library functions.

Task 2's optimum is ``optimal_trajectory.solve``, the closed loops are ``runs.run_task3`` and
``runs.run_task4``, the metrics theirs: the page's numbers are the command line's for the same
configuration. Each result is cached under its task and the fingerprint of the configuration's slice of
that task (``Config.fingerprint``), so a change re-solves only the tasks whose slice it changes: a weight
of Task 2 re-solves Task 2 and the tracker, a setting of the MPC only the MPC.

A result is a ``Result``: a JSON-ready dict of exact scalars (non-finite ones as the strings ``"nan"``,
``"inf"``), whose time series, which the page only draws, are little-endian float32 in one ``blob``;
``result["arrays"]`` gives each one's ``[offset, count]`` in floats.
"""

import collections
import math
import threading

import numpy as np

import dynamics
from flexlink.app import optimal_trajectory, pipeline, runs
from flexlink.base.errors import NumericalError
from flexlink.loop.metrics import error_norms
from flexlink.loop.nominal import Nominal, bounds_warning, linearize
from flexlink.present.plotting import active_intervals

CACHE_SIZE = 24  # results kept (a Task 2 entry holds its nominal and linearization, a few MB at 6,100 steps)


def scalar(value):
    """A float for JSON: itself when finite, else ``"nan"``, ``"inf"`` or ``"-inf"`` (JSON has none)."""
    value = float(value)
    return value if math.isfinite(value) else str(value)


def _list(values):
    return [scalar(v) for v in np.asarray(values, dtype=float).ravel()]


class Result(dict):
    """A result for the page: JSON-ready scalars, and its time series in ``blob`` (see the module)."""

    blob = b""
    nominal = None  # Task 2: the Nominal the trackers follow (None when Newton did not converge)
    lin = None  # and its linearization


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


def trajectory_result(run, cfg):
    """The page's view of a Task 2 ``TrajectoryRun``: J, iterations, status, timing, the cost history with
    ``J - J*``, the optimum and its reference, the optimal arm."""
    r, cost = run.result, run.cost
    J = np.asarray(r.cost_history, dtype=float)
    out = Result(
        task="task2", fingerprint=cfg.fingerprint("task2"), title=run.title, status=r.status, message=r.message,
        J=scalar(r.cost), iterations=int(r.iterations), solve_ms=scalar(1e3 * r.solve_time_s),
        setup_ms=scalar(1e3 * r.setup_time_s), hessian=r.hessian, dt=cfg.dt, N=int(cost.N),
        reach=cfg.params.l1 + cfg.params.l2, tol=cfg.newton.tol, cost=_list(J), gap=_list(J[:-1] - J[-1]),
        descent=_list(r.descent_norm_history),
    )
    _pack(out, **_states("x", r.x), u=r.u, **_states("ref", cost.x_ref), u_ref=cost.u_ref[: cost.N - 1],
          **_arm("opt_", r.x, cfg.params))
    if r.converged:
        out.nominal = Nominal(t=run.t, x=r.x, u=r.u, params=cfg.params, dt=cfg.dt, method=cfg.method,
                              fingerprint=out["fingerprint"])
        out.lin = linearize(out.nominal)
    return out


def _metrics(m):
    return dict(status=m.status, max_error=scalar(m.max_error), final_error=scalar(m.final_error),
                tail_error=scalar(m.last_window_error), settling_time=scalar(m.settling_time),
                violation=scalar(m.bound_violation), diverged_at=scalar(m.diverged_at_s),
                rms_tail=scalar(m.rms_last_window), estimator_rms=scalar(m.estimator_rms), line=m.line())


def tracking_result(run, cfg, tracker, lin):
    """The page's view of a ``TrackingRun`` along ``lin``: its metrics, its closed loop, its errors, its
    torque with the bounds and the intervals where one is active, and (Task 4) the TV-LQR with the same
    weights and the warning ``main_task4`` prints when the bounds cannot hold the nominal torque."""
    nominal, closed = run.nominal, run.closed
    bounds = run.bounds if run.bounds[0] is not None else None
    out = Result(task=run.task, tracker=tracker.name, label=tracker.label, fingerprint=cfg.fingerprint(run.task),
               nominal=nominal.fingerprint, delta=_list(run.delta), wall_ms=scalar(1e3 * run.wall_time_s),
               settle_tol=cfg.tracking.settle_tol, settle_window=cfg.tracking.settle_window,
               bounds=None if bounds is None else [scalar(b) for b in bounds],
               config_bounds=[scalar(b) for b in cfg.torque_bounds()], conditions=runs.conditions(cfg),
               active=[] if bounds is None else
               [[scalar(a), scalar(b)] for a, b in active_intervals(nominal.t[:-1], closed.bound_active(*bounds))],
               **_metrics(run.metrics))
    columns = dict(**_states("x", closed.x), u=closed.u, u_cmd=closed.commanded, e=error_norms(nominal, closed),
                   **_arm("cl_", closed.x, nominal.params))
    if run.comparison is not None:
        columns["e_cmp"] = error_norms(nominal, run.comparison)
        columns["u_cmp"] = run.comparison.commanded
        out["comparison"] = _metrics(run.comparison_metrics)
    if run.mpc is not None:
        mpc = run.mpc
        out.update(horizon=mpc.horizon, terminal=mpc.terminal, qp_steps=int(mpc.steps_qp),
                   fallbacks=int(mpc.fallbacks), warning=bounds_warning(nominal, *bounds, lin.u_end))
    return _pack(out, **columns)


def not_run(tracker, cfg, status, message):
    """A tracker's result when it could not run (its nominal did not converge, or a numerical failure)."""
    return Result(task=tracker.task, tracker=tracker.name, label=tracker.label,
                  fingerprint=cfg.fingerprint(tracker.task), status=status, message=message)


class Engine:
    """Results by fingerprint: ``trajectory(cfg)`` and ``tracking(cfg, tracker)``, each computed at most once
    while it stays among the ``size`` most recently used. ``computed`` lists ``(task, fingerprint)`` of every
    computation, in order (what a change re-solved)."""

    def __init__(self, size=CACHE_SIZE):
        self.size = size
        self._cache = collections.OrderedDict()
        self._lock = threading.Lock()
        self.computed = []

    def _get(self, key):
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        return None

    def _put(self, key, value):
        with self._lock:
            self._cache[key] = value
            while len(self._cache) > self.size:
                self._cache.popitem(last=False)
            self.computed.append(key)

    def trajectory(self, cfg):
        """``(Result, cached)`` of Task 2 for ``cfg``."""
        key = ("task2", cfg.fingerprint("task2"))
        hit = self._get(key)
        if hit is not None:
            return hit, True
        solved = trajectory_result(optimal_trajectory.solve(cfg, "task2"), cfg)
        self._put(key, solved)
        return solved, False

    def tracking(self, cfg, tracker):
        """``(result, cached)`` of ``tracker``'s closed loop for ``cfg`` (Task 2 solved first if needed)."""
        key = (tracker.task, cfg.fingerprint(tracker.task))
        hit = self._get(key)
        if hit is not None:
            return hit, True
        solved, _ = self.trajectory(cfg)
        if solved.nominal is None:  # the command line stops here too (pipeline.ensure_nominal)
            message = f"{pipeline.LABELS['task2']} did not converge: {solved['message']}"
            result = not_run(tracker, cfg, "not_run", f"{solved['status']}: {message}")
        else:
            run = runs.run_task3 if tracker.task == "task3" else runs.run_task4
            try:
                result = tracking_result(run(cfg, solved.nominal, solved.lin), cfg, tracker, solved.lin)
            except NumericalError as err:
                result = not_run(tracker, cfg, err.status, str(err))
        self._put(key, result)
        return result, False
