"""Trajectory generation shared by Tasks 1 and 2, and the nominal of Tasks 3 to 5.

``run_case`` builds the tracking problem of a reference, solves it with
``newton.solve`` from the constant trajectory at ``x_eq1``, writes the result
file of SPEC section 6 and the figures of the report. ``nominal`` returns
Task 2's optimum from ``results/task2.npz``, recomputing it when the file is
missing, corrupt or stale.
"""

import dataclasses
import pathlib
import time

import numpy as np

import newton
import plotting
import reference_curve
import results_io
from cost import TrackingCost
from dynamics import DT, PARAMETER_SETS
from equilibrium import equilibria

TASK2_WEIGHTS = dict(Q=(100.0, 100.0, 1.0, 1.0), R=1.0)


@dataclasses.dataclass(frozen=True)
class Case:
    """One trajectory-generation run and where its outputs go."""

    title: str  # e.g. "Task 1, T = 30.5 s"
    reference: str  # "step" or "smooth"
    T: float  # horizon [s]
    Q: tuple  # diagonal of Q (and QT)
    R: float
    figures: pathlib.Path  # folder of the figures
    results: pathlib.Path  # result file
    armijo_iterations: tuple  # iterations whose line search is plotted


def smooth_window(T):
    """Transition window [s] of the smooth reference: the report's [13, 17.5] s of 30.5 s,
    at the same fractions of the horizon for another ``T``."""
    scale = T / reference_curve.T_DEFAULT
    return reference_curve.T_START * scale, reference_curve.T_END * scale


def build_problem(reference, T, dt, params, Q, R):
    """The tracking cost, ``x0 = x_eq1`` and the constant initial inputs ``u_eq1``."""
    if reference == "step":
        x_ref, u_ref = reference_curve.step_reference(T, dt, params)
    elif reference == "smooth":
        x_ref, u_ref = reference_curve.smooth_reference(T, dt, params, *smooth_window(T))
    else:
        raise ValueError(f"reference must be 'step' or 'smooth', got {reference!r}")
    (x_eq1, u_eq1), _ = equilibria(params)
    cost = TrackingCost(x_ref, u_ref, Q=np.diag(Q), R=[[R]])
    return cost, x_eq1, np.full(cost.N - 1, u_eq1)


def run_case(case, param_set=1, dt=DT, tol=1e-6, max_iter=50, hessian="gauss-newton", plots=True, log=print):
    """Solve ``case``, write its result file and (with ``plots``) its figures.

    Returns the ``NewtonResult``.
    """
    t_start = time.perf_counter()
    params = PARAMETER_SETS[param_set]
    cost, x0, u_init = build_problem(case.reference, case.T, dt, params, case.Q, case.R)
    log(f"{case.title}: N = {cost.N} samples, Q = diag{case.Q}, R = {case.R}, {hessian} Hessian")
    result = newton.solve(cost, x0, u_init, params=params, dt=dt, tol=tol, max_iter=max_iter, hessian=hessian,
                          log=log)
    t = np.arange(cost.N) * dt
    if plots:
        write_figures(case, result, cost, t, params, dt, tol)
    results_io.save(
        case.results,
        t=t, x=result.x, u=result.u, dt=dt, param_set=param_set, params=params.as_array(),
        wall_time_s=time.perf_counter() - t_start,
        x_ref=cost.x_ref, u_ref=cost.u_ref, Q=cost.Q, R=cost.R, QT=cost.QT,
        cost_history=result.cost_history, descent_norm_history=result.descent_norm_history,
        step_sizes=result.step_sizes, converged=result.converged, solve_time_s=result.solve_time_s,
        status=result.status, iterations=result.iterations, hessian=hessian, reference=case.reference, T=case.T,
    )
    return result


def write_figures(case, result, cost, t, params, dt, tol):
    """The report's figures of one run: optimum, evolution, convergence, line searches."""
    folder, tag = case.figures, case.title
    fig, _ = plotting.compare_states(
        t, [("desired", cost.x_ref, "reference"), ("optimal", result.x, "optimal")], (0, 1),
        f"{tag}: optimal vs desired positions and torque",
        input_series=[("desired", t, cost.u_ref, "reference"), ("optimal", t[:-1], result.u, "optimal")],
    )
    plotting.save(fig, folder, "optimal_positions_torque")
    fig, _ = plotting.compare_states(
        t, [("desired", cost.x_ref, "reference"), ("optimal", result.x, "optimal")], (2, 3),
        f"{tag}: optimal vs desired velocities",
    )
    plotting.save(fig, folder, "optimal_velocities")
    fig = plotting.evolution(t, result, (0, 1), f"{tag}: positions and torque over the iterations", True,
                             cost.x_ref, cost.u_ref)
    plotting.save(fig, folder, "evolution_positions_torque")
    fig = plotting.evolution(t, result, (2, 3), f"{tag}: velocities over the iterations", False, cost.x_ref)
    plotting.save(fig, folder, "evolution_velocities")
    fig = plotting.log_history(result.cost_history, f"{tag}: cost", "cost J [-]")
    plotting.save(fig, folder, "cost")
    fig = plotting.log_history(result.descent_norm_history, f"{tag}: norm of the descent direction",
                               r"$\|\Delta u\|_2$ [N m]", tol=tol)
    plotting.save(fig, folder, "descent_norm")
    armijo = newton.default_armijo(result.hessian)
    gammas = np.linspace(0.0, 1.0, 101)
    for k in case.armijo_iterations:
        if k >= len(result.armijo_trials):
            continue  # converged before iteration k
        J_grid = newton.line_search_profile(result, k, cost, gammas, params, dt)
        trials = result.armijo_trials[k]
        accepted = result.step_sizes[k] if k < len(result.step_sizes) else None
        fig = plotting.armijo(gammas, J_grid, result.cost_history[k], result.dJ_history[k], armijo.c, trials,
                              accepted, f"{tag}: Armijo line search at iteration {k}")
        plotting.save(fig, folder, f"armijo_iter{k}")


def nominal(results_dir, param_set=1, dt=DT, T=reference_curve.T_DEFAULT, log=print):
    """Task 2's optimal trajectory ``(data, recomputed)``, the nominal of Tasks 3 to 5.

    Reads ``results_dir/task2.npz``; when it is missing, corrupt, made with
    another parameter set, ``dt`` or horizon, or not converged, says so in
    one line and recomputes it (without figures).
    """
    path = pathlib.Path(results_dir) / "task2.npz"
    N = reference_curve.horizon_samples(T, dt)
    data, reason = results_io.load(path, results_io.TRAJECTORY_KEYS, param_set, dt, N)
    if data is not None and not bool(data["converged"]):
        data, reason = None, f"{path} holds a run that did not converge"
    if data is not None:
        return data, False
    log(f"recomputing Task 2's optimal trajectory: {reason}")
    case = Case("Task 2", "smooth", T, TASK2_WEIGHTS["Q"], TASK2_WEIGHTS["R"], None, path, ())
    result = run_case(case, param_set, dt, plots=False, log=lambda line: None)
    if not result.converged:
        raise RuntimeError(f"Task 2's optimal trajectory did not converge: {result.status}: {result.message}")
    data, reason = results_io.load(path, results_io.TRAJECTORY_KEYS, param_set, dt, N)
    if data is None:
        raise RuntimeError(f"could not read back {path}: {reason}")
    return data, True
