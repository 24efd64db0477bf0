"""Trajectory generation of Tasks 1 and 2: the problem of a case, its solution, and its result arrays.

``build_problem`` turns a ``config.Case`` (reference, horizon, weights) into
a ``cost.TrackingCost``, the initial state ``x_eq1`` and the constant initial
inputs ``u_eq1``; ``solve`` runs Newton's method on it; ``result_arrays``
gives what the result file stores. Saving is ``pipeline``'s job, drawing
``present.plotting``'s.
"""

import time
from typing import NamedTuple

import numpy as np

import dynamics
import reference_curve
from cost import TrackingCost
from equilibrium import equilibria
from flexlink.solvers import newton

TITLES = {"task1": "Task 1", "task1_compare": "Task 1", "task2": "Task 2"}


class TrajectoryRun(NamedTuple):
    """One solved trajectory-generation problem."""

    task: str  # "task1", "task1_compare" or "task2"
    title: str  # e.g. "Task 1, T = 30.5 s"
    cost: TrackingCost
    t: np.ndarray  # (N,) [s]
    model: dynamics.Model
    result: newton.NewtonResult
    wall_time_s: float


def build_problem(config, task):
    """``(cost, x0, u_init)`` of the case ``task`` of ``config``: references, ``x_eq1`` and ``u_eq1``."""
    case = config.case(task)
    params = config.params
    if case.reference == "step":
        x_ref, u_ref = reference_curve.step_reference(case.T, config.dt, params)
    else:
        x_ref, u_ref = reference_curve.smooth_reference(case.T, config.dt, params, *case.transition)
    (x_eq1, u_eq1), _ = equilibria(params)
    Q, R, QT = case.matrices()
    cost = TrackingCost(x_ref, u_ref, Q=Q, R=R, QT=QT)
    return cost, x_eq1, np.full(cost.N - 1, u_eq1)


def solve(config, task, log=None, workspace=None):
    """Solve the case ``task`` of ``config`` with Newton's method from the constant trajectory at eq1.

    Returns a ``TrajectoryRun`` whatever the status; ``run.result.converged`` says whether it converged.
    """
    t_start = time.perf_counter()
    cost, x0, u_init = build_problem(config, task)
    model = dynamics.model(config.params, config.dt, config.method)
    s = config.newton
    result = newton.solve(model, cost, x0, u_init, tol=s.tol, max_iter=s.max_iter, hessian=s.hessian, log=log,
                          workspace=workspace)
    title = f"{TITLES[task]}, T = {config.case(task).T:g} s"
    settings = config.described(task, skip=(f"{task}.T",))
    title += f" ({settings})" if settings else ""
    return TrajectoryRun(task, title, cost, np.arange(cost.N) * config.dt, model, result,
                         time.perf_counter() - t_start)


def result_arrays(run, config):
    """The arrays and scalars of a trajectory result file (``results_io.KINDS["trajectory"]``)."""
    r, cost = run.result, run.cost
    return dict(
        t=run.t, x=r.x, u=r.u, dt=config.dt, param_set=config.param_set, params=config.params.as_array(),
        wall_time_s=run.wall_time_s, x_ref=cost.x_ref, u_ref=cost.u_ref, Q=cost.Q, R=cost.R, QT=cost.QT,
        cost_history=r.cost_history, descent_norm_history=r.descent_norm_history, step_sizes=r.step_sizes,
        converged=r.converged, solve_time_s=r.solve_time_s, setup_time_s=r.setup_time_s, status=r.status,
        iterations=r.iterations, hessian=r.hessian, reference=config.case(run.task).reference,
        T=config.case(run.task).T, dJ_history=r.dJ_history,
    )


def summary_line(run):
    """``Task 2, T = 30.5 s: converged, 13 iterations, ||du|| = ..., J = ..., 0.04 s`` (the solve's time)."""
    r = run.result
    norm = f"{r.descent_norm_history[-1]:.1e}" if len(r.descent_norm_history) else "none (no direction computed)"
    return (f"{run.title}: {r.status}, {r.iterations} iterations, ||du|| = {norm}, "
            f"J = {r.cost:.10g}, {r.solve_time_s:.3f} s")
