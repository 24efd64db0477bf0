"""The runs of Tasks 3 and 4 from a configuration: the plant, the sensing, the controllers, the closed
loops and their result arrays (docs/model.md, "TV-LQR tracking" and "LTV MPC")."""

import dataclasses
import math
import time
from typing import NamedTuple

import numpy as np

from dynamics import NX
from flexlink.loop import metrics as metrics_mod
from flexlink.loop.nominal import Nominal, linearize, tvlqr
from flexlink.loop.simulate import Closed, Sensing, gain_loop, simulate
from flexlink.solvers.estimator import KF_NOISE_FLOOR, kalman_gains, output_matrix
from flexlink.solvers.nmpc import NonlinearMPC
from ltv_solver_LQR import LQRSolution, dare, solve_lqr
from solver_MPC import LTVMPC, terminal_weights


def plant_params(params, mass_mismatch=None, stiffness_mismatch=None, friction_mismatch=None):
    """The plant: ``params`` with masses and inertias, the stiffness ``k`` and the frictions ``f1, f2``
    larger by the given fractions (``None`` or 0: as modelled; each above -1, as the configuration
    checks)."""
    plant = params
    if mass_mismatch:
        plant = plant.scaled_masses(1 + mass_mismatch)
    if stiffness_mismatch:
        plant = dataclasses.replace(plant, k=plant.k * (1 + stiffness_mismatch))
    if friction_mismatch:
        plant = dataclasses.replace(plant, f1=plant.f1 * (1 + friction_mismatch), f2=plant.f2 * (1 + friction_mismatch))
    return plant


def plant_of(config, params):
    """The plant of ``config``'s closed loops (its mismatch settings applied to ``params``)."""
    s = config.tracking
    return plant_params(params, s.mass_mismatch, s.stiffness_mismatch, s.friction_mismatch)


def _filter_gains(s, lin, C):
    """The Kalman filter of the tracking settings ``s`` along ``lin`` for the output matrix ``C``."""
    assumed = s.sigmas("kf_noise") if s.kf_noise is not None else s.sigmas("noise")
    V = np.diag(np.maximum(assumed, KF_NOISE_FLOOR) ** 2)
    W = np.diag([(1e-2 * s.kf_process) ** 2] * 2 + [s.kf_process ** 2] * 2)
    W = W + s.torque_noise ** 2 * lin.B_end @ lin.B_end.T
    m = C.shape[0]
    # the first estimate takes the measured states from y0 (their sigma) and the others at the nominal
    # (the perturbation's range)
    P0_state = np.full(NX, s.perturbation_high ** 2)
    P0_state[:m] = np.maximum(assumed, KF_NOISE_FLOOR) ** 2
    if s.offset_free:
        W = np.block([[W, np.zeros((NX, 1))], [np.zeros((1, NX)), np.array([[s.kf_disturbance ** 2]])]])
        P0 = np.diag(np.append(P0_state, 1.0))
    else:
        P0 = np.diag(P0_state)
    return kalman_gains(lin.A, lin.B, C, W, V, P0, disturbance=s.offset_free)


def sensing_of(config, nominal, lin):
    """The ``Sensing`` of ``config`` (measurement, noises, Kalman filter), or ``None`` for exact states."""
    s = config.tracking
    if s.measure == "full" and s.noise is None and s.torque_noise == 0 and not s.uses_estimator:
        return None
    C = output_matrix(s.measure)
    gains = _filter_gains(s, lin, C) if s.uses_estimator else None
    return Sensing(C, s.sigmas("noise"), s.torque_noise, gains, nominal.model, s.seed)


def predicted_rms(config, nominal, lin):
    """The RMS of ``|e|_2`` over the last ``settle_window`` seconds that the loop's information allows with
    measurement noise: with the Kalman filter, the RMS of the estimation error that its own covariance predicts
    (``sqrt`` of the mean trace of ``P_post`` over those steps, the four error states); without it, the RMS of
    the measurement noise the controller sees (``sqrt(sum sigma_i^2)``); nan without measurement noise.

    A controller acts on its estimate, so it cannot hold the arm closer to the trajectory than it knows where
    the arm is: a loop within a small factor of this number does as well as its information allows, and one
    far above it has an error of another cause (a transient not yet gone, an offset, amplified noise)."""
    s = config.tracking
    if s.noise is None:
        return math.nan
    sensing = sensing_of(config, nominal, lin)
    if sensing.gains is None:
        return float(np.sqrt(np.sum(np.square(sensing.noise))))
    window = nominal.t[:-1] >= nominal.t[-1] - s.settle_window
    P = sensing.gains.P_post[window][:, :NX, :NX]
    return float(np.sqrt(np.mean(np.trace(P, axis1=1, axis2=2))))


def mpc_lqr(config, lin):
    """The TV-LQR with the MPC's weights along ``lin``, from the DARE solution at the end (``LQRSolution``):
    the same for every horizon and terminal weight of the MPC."""
    Q, R, _ = config.mpc.matrices()
    P_end = dare(lin.A_end, lin.B_end, Q, R)[0]
    return solve_lqr(lin.A, lin.B, Q, R, P_end)


def build_mpc(config, nominal, lin, lqr=None):
    """Task 4's MPC along ``nominal`` (``mpc.kind``: the ``LTVMPC`` or the ``NonlinearMPC`` of the same window
    problem) and the TV-LQR with the same weights, from the DARE solution at the end (the LTV MPC's fallback
    and the comparison; with the default terminal weight, the LTV MPC's first move wherever no bound is
    active). ``lqr``: that TV-LQR (``mpc_lqr``) when the caller has it already. Returns ``(mpc, K)``."""
    s = config.mpc
    Q, R, QT = s.matrices()
    lqr = mpc_lqr(config, lin) if lqr is None else lqr
    K_end = dare(lin.A_end, lin.B_end, Q, R)[1] if s.kind == "nonlinear" else None
    u_min, u_max = config.torque_bounds()
    QT = QT if s.QT is not None else None
    if s.kind == "nonlinear":
        W = terminal_weights(lin.A, lin.B, Q, float(R[0, 0]), s.horizon, s.terminal, lin.A_end, lin.B_end, QT,
                             lqr.P)
        mpc = NonlinearMPC(nominal.model, nominal.x, nominal.u, Q, float(R[0, 0]), s.horizon, u_min, u_max, W,
                           lqr.K, K_end, lin.u_end, s.sqp_iterations, s.terminal, s.solver)
    else:
        mpc = LTVMPC(lin.A, lin.B, nominal.u, Q, float(R[0, 0]), s.horizon, u_min, u_max, lin.A_end, lin.B_end,
                     lin.u_end, lqr.K, terminal=s.terminal, QT=QT, solver=s.solver, cost_to_go=lqr.P)
    return mpc, lqr.K


def tracking_gains(config, lin):
    """Task 3's TV-LQR gains ``K (N-1, 1, 4)`` with the tracking weights."""
    Q, R, QT = config.tracking.matrices()
    return tvlqr(lin, Q, R, QT).K


class TrackingRun(NamedTuple):
    """Task 3 or 4: the main closed loop from the perturbation, and what it is compared with."""

    task: str  # "task3" or "task4"
    nominal: Nominal
    delta: np.ndarray  # (4,)
    closed: Closed  # the task's controller
    metrics: metrics_mod.Metrics
    K: np.ndarray  # (N-1, 1, 4) TV-LQR gains (Task 3's, or Task 4's comparison with the MPC's weights)
    bounds: tuple  # (u_min, u_max) for Task 4, (None, None) for Task 3
    comparison: Closed = None  # Task 4: the unconstrained TV-LQR with the MPC's weights (DARE cost at the end)
    comparison_metrics: metrics_mod.Metrics = None
    mpc: object = None  # Task 4: the LTVMPC or NonlinearMPC (its counters)
    wall_time_s: float = 0.0
    clipped: Closed = None  # Task 4: that TV-LQR with its torque saturated to the MPC's bounds at each step
    clipped_metrics: metrics_mod.Metrics = None
    cases: object = None  # Task 4: its cases (app.cases.Cases), when they were computed


def metrics_of(config, nominal, closed, bounds=(None, None), e=None):
    """The ``Metrics`` of ``closed`` with the configuration's settle tolerance and window (``e``: its error
    norms, when the caller has them)."""
    s = config.tracking
    return metrics_mod.metrics(nominal, closed, *bounds, s.settle_tol, s.settle_window, e)


def run_task3(config, nominal, lin=None):
    """Task 3: the TV-LQR with the tracking weights from ``x_opt_0 + delta``. Returns ``TrackingRun``."""
    t0 = time.perf_counter()
    lin = linearize(nominal) if lin is None else lin
    K = tracking_gains(config, lin)
    delta = config.tracking.delta("task3")
    closed = gain_loop(nominal, K, nominal.x[0] + delta, plant_of(config, nominal.params),
                       sensing_of(config, nominal, lin))
    m = metrics_of(config, nominal, closed)
    return TrackingRun("task3", nominal, delta, closed, m, K, (None, None), wall_time_s=time.perf_counter() - t0)


class Baselines(NamedTuple):
    """What Task 4's MPC is compared with: the TV-LQR with its weights (``mpc_lqr``) and that TV-LQR's loops
    from the perturbed state, unbounded and clipped to the bounds. They depend on the MPC's weights and bounds,
    and not on its horizon, terminal weight, solver or kind: a caller that varies only those (the explorer)
    computes them once."""

    lqr: LQRSolution
    unbounded: Closed
    clipped: Closed
    sensing: Sensing  # the loops' (sensing_of), which the MPC's loop shares


def baselines(config, nominal, lin):
    """Task 4's ``Baselines`` along ``nominal`` (``lin``: its linearization)."""
    lqr = mpc_lqr(config, lin)
    x0 = nominal.x[0] + config.tracking.delta("task4")
    plant, sensing = plant_of(config, nominal.params), sensing_of(config, nominal, lin)
    return Baselines(lqr, gain_loop(nominal, lqr.K, x0, plant, sensing),
                     gain_loop(nominal, lqr.K, x0, plant, sensing, bounds=config.torque_bounds()), sensing)


def run_task4(config, nominal, lin=None, compared=None):
    """Task 4: the MPC from ``x_opt_0 + delta``, and from the same state the TV-LQR with the MPC's weights,
    unbounded and clipped to the MPC's bounds (``compared``: those ``Baselines``, when the caller has them)."""
    t0 = time.perf_counter()
    lin = linearize(nominal) if lin is None else lin
    compared = baselines(config, nominal, lin) if compared is None else compared
    mpc, K = build_mpc(config, nominal, lin, compared.lqr)
    delta = config.tracking.delta("task4")
    closed = simulate(nominal, mpc, nominal.x[0] + delta, plant_of(config, nominal.params), sensing=compared.sensing)
    bounds = (mpc.u_min, mpc.u_max)
    lqr, clipped = compared.unbounded, compared.clipped
    return TrackingRun("task4", nominal, delta, closed, metrics_of(config, nominal, closed, bounds), K, bounds, lqr,
                       metrics_of(config, nominal, lqr, bounds), mpc, time.perf_counter() - t0, clipped,
                       metrics_of(config, nominal, clipped, bounds))


def result_arrays(run, config):
    """The arrays and scalars of a Task 3 (``tracking``) or Task 4 (``mpc``) result file."""
    nominal, closed, m = run.nominal, run.closed, run.metrics
    arrays = dict(
        t=nominal.t, x=closed.x, u=closed.u, u_cmd=closed.commanded,
        dt=nominal.dt, param_set=config.param_set,
        params=nominal.params.as_array(), wall_time_s=run.wall_time_s, x_opt=nominal.x, u_opt=nominal.u,
        delta=run.delta, status=m.status, max_error=m.max_error, final_error=m.final_error,
        last_window_error=m.last_window_error, settling_time_s=m.settling_time, rms_last_window=m.rms_last_window,
        estimator_rms=m.estimator_rms,
    )
    if closed.e_hat is not None:
        arrays.update(e_hat=closed.e_hat)
    if closed.d_hat is not None:
        arrays.update(d_hat=closed.d_hat)
    if run.task == "task3":
        arrays.update(K=run.K)
    else:
        mpc = run.mpc
        path = mpc.paths.copy()
        arrays.update(u_min=mpc.u_min, u_max=mpc.u_max, horizon=mpc.horizon, qp_time_s=closed.step_time_s,
                      qp_status=closed.status, qp_path=path, fallbacks=mpc.fallbacks, terminal=mpc.terminal,
                      qp_solves=mpc.steps_qp, x_tvlqr=run.comparison.x, u_tvlqr=run.comparison.u,
                      x_clipped=run.clipped.x, u_clipped=run.clipped.commanded,
                      mpc_kind=config.mpc.kind, mpc_name=config.mpc.label,
                      sqp_iterations=config.mpc.sqp_iterations)
        if config.mpc.kind == "nonlinear":
            arrays.update(prep_time_s=mpc.prep_time_s, feedback_time_s=mpc.feedback_time_s,
                          qp_iterations=mpc.iterations)
    return arrays


def conditions(config):
    """A short text of the non-default measurement and plant settings, for titles ("" when none)."""
    s = config.tracking
    parts = []
    if s.measure != "full":
        parts.append(f"measured: {s.measure}")
    if s.noise is not None:
        parts.append("noise " + ",".join(f"{v:g}" for v in s.noise))
    if s.torque_noise:
        parts.append(f"torque noise {s.torque_noise:g} N m")
    for name, label in (("mass_mismatch", "masses"), ("stiffness_mismatch", "k"), ("friction_mismatch", "f")):
        value = getattr(s, name)
        if value:
            parts.append(f"plant {label} x{1 + value:g}")
    if s.uses_estimator:
        parts.append("offset-free KF" if s.offset_free else "KF")
    return ", ".join(parts)
